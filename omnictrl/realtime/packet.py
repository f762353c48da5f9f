"""The wire format of the real-time link: small, versioned, checksummed UDP datagrams.

Every datagram is one packet (little-endian, :mod:`struct`)::

    offset  size  field
    0       4     magic      b"OCRT"
    4       1     version    1
    5       1     kind       1 hello, 2 measurement, 3 command, 4 bye
    6       2     flags      0 (reserved)
    8       8     sequence   uint64, per sender, starts at 1 and only increases
    16      8     stamp      float64: the sender's monotonic clock when the content was made (s)
    24      4     length     payload bytes
    28      L     payload    (below)
    28+L    4     crc32      zlib.crc32 of bytes 0 .. 28+L

Payloads (float64 unless said):

- ``hello`` from the client: empty, or 6 values: the start state ``x0`` a *simulated* plant
  is reset to (a real robot ignores it).
- ``hello`` from the plant (its answer to each hello, before the first measurement; a bridge
  may send none): 3 values: the wheel count, the torque limit (N m) and the plant's rate
  (Hz), so that the client checks them before its loop starts (a measurement carries the
  wheel count too).
- ``command``: ``n`` wheel torques (N m), ``1 <= n <= MAX_WHEELS``.
- ``measurement``: ``uint8 n, uint8 blocks, uint16 0``; the plant time (s); the state
  ``[X, Y, phi, Xdot, Ydot, phidot]``; ``n`` wheel speeds (rad/s); the ``n`` torques the plant
  applied over the last step (N m); then ``blocks`` sensor readings, each ``uint8 kind``
  (1 encoders, 2 gyro, 3 pose), ``uint8 count``, ``uint16 0``, the time it was taken (s, plant
  time) and ``count`` values (encoder counts, yaw rate in rad/s, or ``[X, Y, phi]``).
- ``bye``: empty.
- ``refuse`` from the plant (its answer to a hello it will not act on, e.g. a start state
  outside what the plant can be put in): a UTF-8 reason, at most 512 bytes.

:func:`decode` refuses anything else (:class:`PacketError` with a reason); a
:class:`Receiver` also drops what is valid but must not be acted on (from another peer,
duplicated, out of order, stale) and counts every drop by its reason.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "BYE",
    "COMMAND",
    "DROP_REASONS",
    "HELLO",
    "MAGIC",
    "MAX_PACKET",
    "MAX_WHEELS",
    "MEASUREMENT",
    "REFUSE",
    "VERSION",
    "Packet",
    "PacketError",
    "Receiver",
    "SensorBlock",
    "decode",
    "encode",
    "encode_command",
    "encode_hello",
    "encode_measurement",
    "encode_plant_hello",
    "encode_refuse",
    "parse_command",
    "parse_hello",
    "parse_measurement",
    "parse_plant_hello",
    "parse_refuse",
]

MAGIC = b"OCRT"
VERSION = 1
HELLO, MEASUREMENT, COMMAND, BYE, REFUSE = 1, 2, 3, 4, 5
KIND_NAMES = {HELLO: "hello", MEASUREMENT: "measurement", COMMAND: "command", BYE: "bye", REFUSE: "refuse"}
#: Most wheels a command or a measurement carries.
MAX_WHEELS = 16
#: Largest datagram sent or accepted (bytes): far above a measurement with every sensor.
MAX_PACKET = 2048
#: A sequence number may run ahead of the last accepted one by at most this many, plus
#: :data:`MAX_SEQ_RATE` per second since it was accepted: no sender sends faster, so a larger
#: jump (a corrupt or forged number such as 2**64 - 1) is refused instead of making every
#: later packet of the peer look out of order.
MAX_SEQ_JUMP = 1000
#: The largest sequence number a first packet may carry: a sender starts at 1, and at 10 kHz
#: would take 900 years to get here (2**64 - 1 as a first number is corrupt or forged).
MAX_FIRST_SEQ = 2**48
#: Packets per second a sender is assumed never to exceed (the loop and plant rates are at
#: most 10 kHz).
MAX_SEQ_RATE = 50_000.0
#: A packet stamped this far (s) ahead of the receiver's clock (when the clocks are shared) is
#: refused as from the future: a monotonic clock on one machine is one clock.
FUTURE_TOLERANCE = 1e-3

_HEADER = struct.Struct("<4sBBHQdI")
_CRC = struct.Struct("<I")
_MEAS_HEAD = struct.Struct("<BBH")
_BLOCK_HEAD = struct.Struct("<BBHd")
SENSOR_CODES = {"encoders": 1, "gyro": 2, "pose": 3}
SENSOR_KINDS = {v: k for k, v in SENSOR_CODES.items()}

#: Why a receiver dropped a datagram (the keys of :attr:`Receiver.dropped`).
DROP_REASONS = (
    "unexpected_peer",  # from another address than the peer's
    "bad_size",  # shorter than a header and a checksum, or longer than MAX_PACKET
    "bad_magic",
    "bad_version",
    "bad_length",  # the length field does not match the datagram
    "bad_crc",
    "bad_kind",  # an unknown kind, or one this end does not expect
    "bad_payload",  # a payload of the wrong shape or with non-finite values
    "duplicate",  # sequence number equal to the last accepted
    "out_of_order",  # sequence number below the last accepted
    "stale",  # older than the receiver's max_age
    "bad_sequence",  # a sequence number further ahead of the last accepted than any sender can go (MAX_SEQ_JUMP)
    "future",  # stamped ahead of the receiver's clock (shared clock), or its clock ran ahead of the receiver's by more than max_age
    "bad_time",  # a measurement whose plant time did not advance past the last accepted one
    "bad_state",  # a measurement the controller must not act on (wheel count, outside the model's validity), dropped by the loop
    "bad_hello",  # a hello a plant server refused (its start state), answered with a refuse
)


class PacketError(ValueError):
    """A datagram that is not a valid packet; ``reason`` is one of :data:`DROP_REASONS`."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


@dataclass(frozen=True)
class Packet:
    """A decoded packet: its header fields and raw payload (see the module)."""

    kind: int
    seq: int
    stamp: float
    payload: bytes

    @property
    def kind_name(self) -> str:
        return KIND_NAMES.get(self.kind, str(self.kind))


@dataclass(frozen=True)
class SensorBlock:
    """One sensor reading carried by a measurement: ``kind`` ("encoders", "gyro", "pose"),
    the plant time it was taken (s) and its values (counts, rad/s, or m, m, rad)."""

    kind: str
    t_taken: float
    value: np.ndarray


def encode(kind: int, seq: int, stamp: float, payload: bytes = b"") -> bytes:
    """One datagram: header, payload and CRC32."""
    if kind not in KIND_NAMES:
        raise ValueError(f"packet kind {kind!r}: must be one of {sorted(KIND_NAMES)}")
    if not 0 <= int(seq) < 2**64:
        raise ValueError(f"sequence number {seq!r}: must be in [0, 2**64)")
    head = _HEADER.pack(MAGIC, VERSION, kind, 0, int(seq), float(stamp), len(payload))
    body = head + payload
    if len(body) + _CRC.size > MAX_PACKET:
        raise ValueError(f"packet of {len(body) + _CRC.size} bytes: must be at most {MAX_PACKET}")
    return body + _CRC.pack(zlib.crc32(body))


def decode(data: bytes) -> Packet:
    """The packet in a datagram, checked (size, magic, version, length, CRC, kind); a
    :class:`PacketError` naming the first check that fails."""
    n = len(data)
    if n < _HEADER.size + _CRC.size or n > MAX_PACKET:
        raise PacketError("bad_size", f"{n} bytes")
    magic, version, kind, _flags, seq, stamp, length = _HEADER.unpack_from(data, 0)
    if magic != MAGIC:
        raise PacketError("bad_magic", repr(magic))
    if version != VERSION:
        raise PacketError("bad_version", str(version))
    if _HEADER.size + length + _CRC.size != n:
        raise PacketError("bad_length", f"length field {length}, datagram {n} bytes")
    (crc,) = _CRC.unpack_from(data, n - _CRC.size)
    if zlib.crc32(data[: n - _CRC.size]) != crc:
        raise PacketError("bad_crc")
    if kind not in KIND_NAMES:
        raise PacketError("bad_kind", str(kind))
    if not math.isfinite(stamp):
        raise PacketError("bad_payload", "non-finite time stamp")
    return Packet(kind, seq, stamp, bytes(data[_HEADER.size : n - _CRC.size]))


def _floats(payload: bytes, what: str) -> np.ndarray:
    if len(payload) % 8:
        raise PacketError("bad_payload", f"{what}: {len(payload)} bytes is not a whole number of float64")
    a = np.frombuffer(payload, dtype="<f8").astype(float)
    if not np.all(np.isfinite(a)):
        raise PacketError("bad_payload", f"{what}: non-finite values")
    return a


def encode_hello(seq: int, stamp: float, x0: np.ndarray | None = None) -> bytes:
    """A hello, optionally asking a simulated plant to start at ``x0`` (6 values)."""
    payload = b"" if x0 is None else np.asarray(x0, dtype="<f8").reshape(6).tobytes()
    return encode(HELLO, seq, stamp, payload)


def parse_hello(p: Packet) -> np.ndarray | None:
    """The start state a hello asks for (None: none)."""
    a = _floats(p.payload, "hello")
    if a.size not in (0, 6):
        raise PacketError("bad_payload", f"hello: {a.size} values (0 or 6)")
    return a if a.size else None


def encode_plant_hello(seq: int, stamp: float, n_wheels: int, tau_max: float, rate_hz: float) -> bytes:
    """The plant's answer to a hello: its wheel count, torque limit (N m) and rate (Hz)."""
    a = np.array([n_wheels, tau_max, rate_hz], dtype="<f8")
    if not (1 <= n_wheels <= MAX_WHEELS and np.all(np.isfinite(a)) and tau_max > 0 and rate_hz > 0):
        raise ValueError(f"plant hello {a.tolist()}: must be 1 to {MAX_WHEELS} wheels, a positive torque limit and rate")
    return encode(HELLO, seq, stamp, a.tobytes())


def parse_plant_hello(p: Packet) -> tuple[int, float, float]:
    """``(n_wheels, tau_max, rate_hz)`` of the plant's hello, checked."""
    a = _floats(p.payload, "plant hello")
    if a.size != 3 or a[0] != round(a[0]) or not 1 <= a[0] <= MAX_WHEELS or a[1] <= 0 or a[2] <= 0:
        raise PacketError("bad_payload", f"plant hello: {a.tolist()} (3 values: wheel count, torque limit > 0, rate > 0)")
    return int(a[0]), float(a[1]), float(a[2])


def encode_refuse(seq: int, stamp: float, reason: str) -> bytes:
    """The plant's refusal of a hello, with its reason (UTF-8, cut to 512 bytes)."""
    return encode(REFUSE, seq, stamp, str(reason).encode("utf-8", "replace")[:512])


def parse_refuse(p: Packet) -> str:
    """The reason a plant gave for refusing the hello."""
    if len(p.payload) > 512:
        raise PacketError("bad_payload", f"refuse: {len(p.payload)} bytes (at most 512)")
    return p.payload.decode("utf-8", "replace")


def encode_command(seq: int, stamp: float, u: np.ndarray) -> bytes:
    """A command of wheel torques (N m)."""
    a = np.asarray(u, dtype="<f8").reshape(-1)
    if not 1 <= a.size <= MAX_WHEELS or not np.all(np.isfinite(a)):
        raise ValueError(f"command of {a.size} torques: must be 1 to {MAX_WHEELS} finite values")
    return encode(COMMAND, seq, stamp, a.tobytes())


def parse_command(p: Packet, n: int | None = None) -> np.ndarray:
    """The torques of a command, checked (finite; ``n`` of them when given)."""
    a = _floats(p.payload, "command")
    if not 1 <= a.size <= MAX_WHEELS or (n is not None and a.size != n):
        raise PacketError("bad_payload", f"command: {a.size} torques (expected {n if n is not None else f'1 to {MAX_WHEELS}'})")
    return a


def encode_measurement(
    seq: int, stamp: float, t: float, x: np.ndarray, omega: np.ndarray, u: np.ndarray, sensors: list[SensorBlock] | tuple = ()
) -> bytes:
    """A measurement: plant time, state, wheel speeds, applied torques, sensor readings."""
    omega = np.asarray(omega, dtype="<f8").reshape(-1)
    n = omega.size
    parts = [_MEAS_HEAD.pack(n, len(sensors), 0), np.concatenate([[t], np.reshape(x, 6), omega, np.reshape(u, n)]).astype("<f8").tobytes()]
    for b in sensors:
        v = np.asarray(b.value, dtype="<f8").reshape(-1)
        parts.append(_BLOCK_HEAD.pack(SENSOR_CODES[b.kind], v.size, 0, float(b.t_taken)) + v.tobytes())
    return encode(MEASUREMENT, seq, stamp, b"".join(parts))


def parse_measurement(p: Packet, n: int | None = None) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, tuple[SensorBlock, ...]]:
    """``(t, x, omega, u, sensors)`` of a measurement, checked (shapes, finite values)."""
    b = p.payload
    if len(b) < _MEAS_HEAD.size:
        raise PacketError("bad_payload", "measurement: no header")
    nw, nb, _ = _MEAS_HEAD.unpack_from(b, 0)
    if not 1 <= nw <= MAX_WHEELS or (n is not None and nw != n):
        raise PacketError("bad_payload", f"measurement: {nw} wheels (expected {n if n is not None else f'1 to {MAX_WHEELS}'})")
    off = _MEAS_HEAD.size
    size = 8 * (7 + 2 * nw)
    if len(b) < off + size:
        raise PacketError("bad_payload", "measurement: too short for its wheels")
    a = _floats(b[off : off + size], "measurement")
    off += size
    blocks = []
    for _ in range(nb):
        if len(b) < off + _BLOCK_HEAD.size:
            raise PacketError("bad_payload", "measurement: sensor block cut short")
        code, count, _, t_taken = _BLOCK_HEAD.unpack_from(b, off)
        off += _BLOCK_HEAD.size
        if code not in SENSOR_KINDS or len(b) < off + 8 * count or not math.isfinite(t_taken):
            raise PacketError("bad_payload", f"measurement: bad sensor block (kind {code}, {count} values)")
        blocks.append(SensorBlock(SENSOR_KINDS[code], t_taken, _floats(b[off : off + 8 * count], "sensor block")))
        off += 8 * count
    if off != len(b):
        raise PacketError("bad_payload", f"measurement: {len(b) - off} trailing bytes")
    return float(a[0]), a[1:7], a[7 : 7 + nw], a[7 + nw :], tuple(blocks)


@dataclass
class Receiver:
    """The acceptance rules of one end of the link; counts every datagram it drops.

    Parameters
    ----------
    peer : tuple or None
        The only address accepted (``(host, port)``); ``None`` until :meth:`bind_peer`
        (e.g. a server before the first hello): then any address is accepted.
    kinds : tuple of int
        The packet kinds this end acts on; others are dropped as ``"bad_kind"``.
    max_age : float
        Packets older than this (s) are dropped as ``"stale"``.
    shared_clock : bool
        The sender's stamps are on this machine's monotonic clock (same host, the loopback):
        the age is ``now - stamp``, and a stamp more than :data:`FUTURE_TOLERANCE` ahead of
        ``now`` is refused as ``"future"``. Otherwise the age is measured from the fastest
        delivery seen (``now - stamp - min(now - stamp)``), which needs no common clock; a
        packet whose stamp ran ahead of the last accepted one's by more than the time that
        passed here plus ``max_age`` is refused as ``"future"`` (it would make every later
        packet look stale).

    Notes
    -----
    :attr:`missing` counts the sequence numbers skipped between accepted packets (lost on
    the way, or dropped here). Sequence numbers only increase: a packet whose number equals the last accepted one is a
    duplicate, one below it is out of order; neither is acted on (a late packet carries an
    older state or command than one already used). A number further ahead than any sender
    can go since the last accepted packet (:data:`MAX_SEQ_JUMP` plus :data:`MAX_SEQ_RATE`
    per second) is refused as ``"bad_sequence"`` and not taken, so that one corrupt number
    cannot lock the peer out. :meth:`reset` forgets the sequence (a new session after a
    hello).
    """

    peer: tuple | None = None
    kinds: tuple = (MEASUREMENT,)
    max_age: float = 0.1
    shared_clock: bool = True
    dropped: dict = field(default_factory=lambda: dict.fromkeys(DROP_REASONS, 0))
    accepted: int = 0
    missing: int = 0
    last_seq: int = 0
    _min_delay: float = math.inf
    _last_at: float = -math.inf  # when the last packet was accepted (this clock, s)
    _last_stamp: float = -math.inf  # its stamp (the sender's clock, s)

    def bind_peer(self, peer: tuple | None) -> None:
        """Accept packets from ``peer`` only (None: from anyone) and restart the sequence."""
        self.peer = peer
        self.reset()

    def reset(self) -> None:
        """Forget the last sequence number and the delay estimate (a new session)."""
        self.last_seq = 0
        self._min_delay = math.inf
        self._last_at = self._last_stamp = -math.inf

    def take(self, seq: int, now: float, stamp: float) -> None:
        """Continue the sequence from a packet accepted elsewhere (a server's hello, before
        :meth:`bind_peer` reset it): number ``seq``, received at ``now``, stamped ``stamp``."""
        self.last_seq = int(seq)
        self._last_at, self._last_stamp = float(now), float(stamp)

    def drop(self, reason: str) -> None:
        self.dropped[reason] += 1

    def accept(self, data: bytes, addr: tuple, now: float, parse=None):
        """The packet in ``data`` from ``addr`` received at ``now`` (monotonic s) if it may be
        acted on; otherwise None, with the reason counted in :attr:`dropped`.

        With ``parse`` (a function of the packet, e.g. :func:`parse_measurement`, raising
        :class:`PacketError`), returns ``(packet, parse(packet))`` or None: a packet whose
        payload does not parse is dropped as ``"bad_payload"`` before its sequence number is
        taken."""
        if self.peer is not None and tuple(addr[:2]) != tuple(self.peer[:2]):
            self.drop("unexpected_peer")
            return None
        try:
            p = decode(data)
        except PacketError as exc:
            self.drop(exc.reason)
            return None
        if p.kind not in self.kinds:
            self.drop("bad_kind")
            return None
        if p.seq == self.last_seq:
            self.drop("duplicate")
            return None
        if p.seq < self.last_seq:
            self.drop("out_of_order")
            return None
        if (p.seq > MAX_FIRST_SEQ if not self.last_seq else p.seq - self.last_seq > MAX_SEQ_JUMP + MAX_SEQ_RATE * max(0.0, now - self._last_at)):
            self.drop("bad_sequence")
            return None
        delay = now - p.stamp
        if self.shared_clock:
            if delay < -FUTURE_TOLERANCE:
                self.drop("future")
                return None
            age = delay
        else:
            if p.stamp - self._last_stamp > (now - self._last_at) + self.max_age:
                self.drop("future")
                return None
            age = delay - min(self._min_delay, delay)
        if age > self.max_age:
            self.drop("stale")
            return None
        content = None
        if parse is not None:
            try:
                content = parse(p)
            except PacketError as exc:
                self.drop(exc.reason)
                return None
        if self.last_seq:
            self.missing += p.seq - self.last_seq - 1
        self.last_seq = p.seq
        self._last_at, self._last_stamp = now, p.stamp
        if not self.shared_clock:
            self._min_delay = min(self._min_delay, delay)
        self.accepted += 1
        return p if parse is None else (p, content)

    @property
    def total_dropped(self) -> int:
        return int(sum(self.dropped.values()))
