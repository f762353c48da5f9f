"""The real-time package without a second process: the packet format and every reason a
datagram is dropped, the loopback rule, UDPIO on real loopback sockets against a hand-driven
peer, and the fixed-rate loop on an in-process plant (tracking, watchdog, Ctrl-C)."""

from __future__ import annotations

import dataclasses
import socket
import struct
import time
import zlib

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.errors import ConfigError
from omnictrl.realtime import UDPIO, LocalIO, PlantServer, Receiver, check_host, parse_url, run
from omnictrl.realtime import packet as P

ROBOT = oc.OmniRobot(oc.RobotParams())
REF = oc.Lemniscate()
X = np.array([0.1, -0.2, 0.3, 0.4, -0.5, 0.6])


def _measurement(seq=1, stamp=None, n=3, sensors=(), t=None):
    """A measurement; its plant time advances with ``seq`` (1.25 s at seq 7) unless given."""
    t = 1.25 + 0.002 * (seq - 7) if t is None else t
    return P.encode_measurement(seq, time.monotonic() if stamp is None else stamp, t, X, np.arange(n) + 0.5, -np.arange(n) - 0.25, sensors)


# ----------------------------------------------------------------------------------- packets
def test_measurement_round_trip_with_sensors():
    blocks = (P.SensorBlock("encoders", 1.0, np.array([10.0, -20.0, 30.0])), P.SensorBlock("gyro", 1.1, np.array([0.5])), P.SensorBlock("pose", 0.9, X[:3]))
    data = _measurement(seq=7, stamp=123.5, sensors=blocks)
    p = P.decode(data)
    assert (p.kind, p.seq, p.stamp) == (P.MEASUREMENT, 7, 123.5)
    t, x, om, u, got = P.parse_measurement(p, 3)
    assert t == 1.25 and np.array_equal(x, X) and np.array_equal(om, [0.5, 1.5, 2.5]) and np.array_equal(u, [-0.25, -1.25, -2.25])
    assert [b.kind for b in got] == ["encoders", "gyro", "pose"]
    assert all(np.array_equal(a.value, b.value) and a.t_taken == b.t_taken for a, b in zip(got, blocks))
    # header 28 + payload (4 + 8 * (7 + 6)) + blocks (12 + 24, 12 + 8, 12 + 24) + crc 4
    assert len(data) == 28 + 4 + 8 * 13 + 36 + 20 + 36 + 4


def test_command_hello_bye_round_trip():
    u = np.array([0.1, -0.2, 0.3, 0.05])
    assert np.array_equal(P.parse_command(P.decode(P.encode_command(3, 1.0, u)), 4), u)
    assert np.array_equal(P.parse_hello(P.decode(P.encode_hello(1, 2.0, X))), X)
    assert P.parse_hello(P.decode(P.encode_hello(1, 2.0))) is None
    b = P.decode(P.encode(P.BYE, 9, 3.0))
    assert (b.kind, b.seq, b.payload) == (P.BYE, 9, b"")


def _recrc(body: bytes) -> bytes:
    return body + struct.pack("<I", zlib.crc32(body))


def _malformed():
    good = P.encode_command(5, time.monotonic(), np.array([0.1, 0.2, 0.3]))
    body = good[:-4]
    flip = bytearray(good)
    flip[30] ^= 0x01
    return {
        "bad_size": good[:20],
        "bad_magic": _recrc(b"XXXX" + body[4:]),
        "bad_version": _recrc(body[:4] + bytes([2]) + body[5:]),
        "bad_length": good[:-12] + good[-4:],
        "bad_crc": bytes(flip),
        "bad_kind": _recrc(body[:5] + bytes([9]) + body[6:]),
    }


@pytest.mark.parametrize("reason", ["bad_size", "bad_magic", "bad_version", "bad_length", "bad_crc", "bad_kind"])
def test_decode_refuses_malformed(reason):
    with pytest.raises(P.PacketError) as info:
        P.decode(_malformed()[reason])
    assert info.value.reason == reason


def test_bad_payloads_are_refused():
    nan_cmd = P.encode(P.COMMAND, 1, 0.0, np.array([0.1, np.nan, 0.0]).tobytes())
    with pytest.raises(P.PacketError, match="non-finite"):
        P.parse_command(P.decode(nan_cmd))
    with pytest.raises(P.PacketError, match="expected 4"):
        P.parse_command(P.decode(P.encode_command(1, 0.0, np.zeros(3))), 4)
    with pytest.raises(P.PacketError, match="trailing"):
        P.parse_measurement(P.decode(P.encode(P.MEASUREMENT, 1, 0.0, P.decode(_measurement()).payload + b"\0" * 8)))


# ---------------------------------------------------------------------------------- receiver
PEER = ("127.0.0.1", 5600)


def _recv(**kw):
    return Receiver(peer=PEER, kinds=(P.MEASUREMENT,), max_age=0.1, **kw)


def test_receiver_drops_each_kind_and_acts_on_none_of_them():
    r = _recv()
    now = time.monotonic()
    assert r.accept(_measurement(seq=5, stamp=now), PEER, now, P.parse_measurement)[0].seq == 5
    cases = [
        ("unexpected_peer", _measurement(seq=6, stamp=now), ("127.0.0.1", 5601)),
        ("duplicate", _measurement(seq=5, stamp=now), PEER),
        ("out_of_order", _measurement(seq=4, stamp=now), PEER),
        ("stale", _measurement(seq=6, stamp=now - 1.0), PEER),
        ("bad_kind", P.encode_command(6, now, np.zeros(3)), PEER),
        ("bad_payload", P.encode(P.MEASUREMENT, 6, now, b"\x03\x00\x00\x00"), PEER),
        *[(k, v, PEER) for k, v in _malformed().items()],
    ]
    for reason, data, addr in cases:
        before = dict(r.dropped)
        assert r.accept(data, addr, now, P.parse_measurement) is None, reason
        assert r.dropped[reason] == before[reason] + 1 and sum(r.dropped.values()) == sum(before.values()) + 1, reason
    # None of those moved the sequence on: the next valid packet is still accepted.
    assert r.last_seq == 5 and r.accepted == 1
    p, (t, x, *_rest) = r.accept(_measurement(seq=9, stamp=now), PEER, now, P.parse_measurement)
    assert p.seq == 9 and np.array_equal(x, X)
    assert r.missing == 3  # 6, 7, 8 never arrived (the stale 6 was dropped)
    assert r.total_dropped == len(cases)


def test_stale_without_a_shared_clock_uses_the_fastest_delivery():
    r = _recv(shared_clock=False)
    # The sender's clock is 1000 s ahead: ages are measured from the fastest delivery seen.
    assert r.accept(_measurement(seq=1, stamp=1000.0), PEER, 0.002) is not None
    assert r.accept(_measurement(seq=2, stamp=1000.01), PEER, 0.013) is not None  # 1 ms slower
    assert r.accept(_measurement(seq=3, stamp=1000.02), PEER, 0.222) is None  # 200 ms slower
    assert r.dropped["stale"] == 1


# ------------------------------------------------------------------------------ loopback rule
@pytest.mark.parametrize("host", ["127.0.0.1", "localhost", "127.0.0.2", "::1"])
def test_loopback_hosts_are_accepted(host):
    assert ":" in check_host("host", host) or check_host("host", host).startswith("127.")


@pytest.mark.parametrize("host", ["192.0.2.1", "10.0.0.1", "0.0.0.0", "example.com", "", "2001:db8::1"])
def test_other_hosts_are_refused(host):
    with pytest.raises(ConfigError, match="host"):
        check_host("host", host)


def test_allow_remote_and_urls():
    assert check_host("host", "192.0.2.1", allow_remote=True) == "192.0.2.1"
    assert parse_url("udp://127.0.0.1:5600") == ("127.0.0.1", 5600)
    assert parse_url("udp://[::1]:7") == ("::1", 7)
    for bad in ("tcp://127.0.0.1:1", "udp://127.0.0.1", "udp://127.0.0.1:0", "udp://127.0.0.1:70000", "127.0.0.1:5600", "udp://127.0.0.1:5/x"):
        with pytest.raises(ConfigError, match="--connect"):
            parse_url(bad)
    with pytest.raises(ConfigError, match="loopback"):
        parse_url("udp://192.0.2.1:5600")
    with pytest.raises(ConfigError, match="host"):
        UDPIO("192.0.2.1", 5600)
    with pytest.raises(ConfigError, match="host"):
        PlantServer(oc.RigidPlant(ROBOT), host="192.0.2.1")


# ---------------------------------------------------------------------- UDPIO on real sockets
def test_udpio_on_loopback_sockets_drops_what_it_must():
    srv = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    srv.bind(("127.0.0.1", 0))
    other.bind(("127.0.0.1", 0))
    srv.settimeout(2.0)
    try:
        with UDPIO("127.0.0.1", srv.getsockname()[1], x0=X) as io:
            assert io.read() is None  # sends the hello
            hello, client = srv.recvfrom(4096)
            assert client[0] == "127.0.0.1" and np.array_equal(P.parse_hello(P.decode(hello)), X)
            now = time.monotonic()
            srv.sendto(_measurement(seq=2, stamp=now), client)
            other.sendto(_measurement(seq=3, stamp=now), client)  # another peer
            srv.sendto(_measurement(seq=2, stamp=now), client)  # duplicate
            srv.sendto(_measurement(seq=1, stamp=now), client)  # out of order
            srv.sendto(_measurement(seq=4, stamp=now - 5.0), client)  # stale
            srv.sendto(_malformed()["bad_crc"], client)
            srv.sendto(_measurement(seq=5, stamp=now), client)
            deadline = time.monotonic() + 2.0
            got = []
            while sum(io.dropped.values()) < 5 or len(io.log) < 2:
                m = io.read()
                if m is not None:
                    got.append(m)
                assert time.monotonic() < deadline, io.dropped
                time.sleep(0.001)
            assert [m.seq for m in io.log] == [2, 5] and got[-1].seq == 5 and np.array_equal(got[-1].x, X)
            d = io.dropped
            assert (d["unexpected_peer"], d["duplicate"], d["out_of_order"], d["stale"], d["bad_crc"]) == (1, 1, 1, 1, 1)
            io.write(np.array([0.1, 0.2, 0.3]))
            cmd = P.decode(srv.recvfrom(4096)[0])
            assert cmd.kind == P.COMMAND and np.array_equal(P.parse_command(cmd, 3), [0.1, 0.2, 0.3])
        bye = P.decode(srv.recvfrom(4096)[0])
        assert bye.kind == P.BYE and bye.seq > cmd.seq > 1
        assert io._sock is None
    finally:
        srv.close()
        other.close()


# ------------------------------------------------------------------------ the loop, in-process
def test_local_loop_tracks_like_the_simulation():
    rate, T = 50.0, 1.0
    loop = oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=1 / rate)
    io = LocalIO(ROBOT, x0=REF.state(0.0))
    res = run(loop, io, rate, T, reference=REF)
    sim = oc.closed_loop(ROBOT, oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=1 / rate), REF, T)
    rt = res.realtime
    assert rt.outcome == "completed" and len(res.status) == 50 and res.trajectory.t[-1] == pytest.approx(T)
    np.testing.assert_allclose(res.reference, sim.reference, atol=1e-12)
    assert res.position_max_error < 0.01
    # The torques are the simulation's (feed-forward dominated), to well within the limit.
    assert np.max(np.abs(res.commanded - sim.commanded)) < 0.1 * ROBOT.params.limits.tau_max
    assert np.array_equal(io._u, np.zeros(3))  # zero torques written at the end
    assert rt.jitter.min() >= 0 and rt.compute.size == 50 and np.all(rt.fresh)
    s = res.summary()["realtime"]
    assert s["outcome"] == "completed" and s["samples"] == 50 and s["last torques [N m]"] == [0.0, 0.0, 0.0]


class _Recording(LocalIO):
    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.written = []

    def write(self, u):
        super().write(u)
        self.written.append(np.array(u, dtype=float))


def test_watchdog_stops_within_k_periods():
    rate, k = 50.0, 3
    io = _Recording(ROBOT, x0=REF.state(0.0), fail_after=0.3)
    res = run(oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=1 / rate), io, rate, 5.0, reference=REF, watchdog_periods=k)
    rt = res.realtime
    assert rt.outcome == "watchdog" and res.status[-1] == "stop" and "watchdog" in res.messages[-1]
    assert np.array_equal(io.written[-1], np.zeros(3)) and np.array_equal(rt.safe_torque, np.zeros(3))
    last_fresh = int(np.flatnonzero(rt.fresh)[-1])
    assert len(res.status) - 1 - last_fresh <= k + 1  # samples held before the stop
    assert len(res.status) < 250  # not the 5 s asked for


class _Braking(oc.VelocityLoop):
    def brake(self, x):
        return np.array([5.0, -5.0, 0.01])  # beyond the limit: clipped


def test_watchdog_brakes_within_the_limit_when_the_controller_offers_it():
    io = _Recording(ROBOT, x0=REF.state(0.0), fail_after=0.1)
    res = run(_Braking(ROBOT, oc.PIGains(0.2, 2.5), dt=0.02), io, 50.0, 5.0, reference=REF, watchdog_periods=2)
    tmax = ROBOT.params.limits.tau_max
    assert res.realtime.outcome == "watchdog"
    np.testing.assert_array_equal(io.written[-1], [tmax, -tmax, 0.01])
    np.testing.assert_array_equal(res.trajectory.u[-1], [tmax, -tmax, 0.01])


class _Flaky(_Braking):
    """Raises at 0.1 s, returns NaN torques at 0.2 s, refuses the measurement of 0.3 s."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)

        class _Validity:
            calls = 0

            def check(self_, x):  # called once per new measurement (the first at the start)
                self_.calls += 1
                if self_.calls == 16:
                    raise ConfigError.field("x[X, Y]", list(x[:2]), "within the test's region")

        self.validity = _Validity()

    def step(self, x, t):
        if abs(t - 0.1) < 1e-9:
            raise RuntimeError("solver crashed")
        out = super().step(x, t)
        if abs(t - 0.2) < 1e-9:
            out = dataclasses.replace(out, u=np.full(3, np.nan))
        return out


def test_a_controller_that_raises_or_a_refused_state_is_a_fault_not_an_exception():
    """Before: the loop raised out of realtime.run (SolverFailed on NaN torques, whatever the
    controller raised). Now each is a "fault" sample with the braking torques, and the run goes
    on; a measurement outside the controller's validity is dropped and counted (the sample holds
    the last usable one)."""
    io = _Recording(ROBOT, x0=REF.state(0.0))
    ctrl = _Flaky(ROBOT, oc.PIGains(0.2, 2.5), dt=0.02)
    res = run(ctrl, io, 50.0, 1.0, reference=REF)
    tmax = ROBOT.params.limits.tau_max
    faults = [k for k, s in enumerate(res.status) if s == "fault"]
    assert res.realtime.outcome == "completed" and len(res.status) == 50
    assert faults == [5, 10] and "RuntimeError" in res.messages[5] and "finite" in res.messages[10]
    assert not res.realtime.fresh[15] and res.realtime.dropped["bad_state"] == 1 and res.status[15] != "fault"
    np.testing.assert_array_equal(res.commanded[5], [tmax, -tmax, 0.01])
    assert res.fallback_counts["fault"] == len(faults)


class _Interrupting(oc.VelocityLoop):
    def step(self, x, t):
        if t >= 0.1 - 1e-9:
            raise KeyboardInterrupt
        return super().step(x, t)


def test_ctrl_c_writes_zero_and_returns_the_result(tmp_path):
    io = _Recording(ROBOT, x0=REF.state(0.0))
    res = run(_Interrupting(ROBOT, oc.PIGains(0.2, 2.5), dt=0.02), io, 50.0, 5.0, reference=REF)
    assert res.realtime.outcome == "interrupted" and len(res.status) == 5 and res.realtime.stop_time == pytest.approx(0.1)
    assert np.array_equal(io.written[-1], np.zeros(3)) and np.any(io.written[-2])
    back = oc.ClosedLoopResult.from_npz(res.to_npz(tmp_path / "interrupted.npz"))
    assert back.status == res.status and back.trajectory.K == 5


def test_run_refuses_bad_arguments():
    loop = oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=0.02, reference=REF)
    io = LocalIO(ROBOT)
    with pytest.raises(ConfigError, match="controller.dt"):
        run(loop, io, 100.0, 1.0)
    with pytest.raises(ConfigError, match="T = 0.013"):
        run(loop, io, 50.0, 0.013)
    with pytest.raises(ConfigError, match="rate_hz"):
        run(loop, io, 0.0, 1.0)
    with pytest.raises(ConfigError, match="watchdog_periods"):
        run(loop, io, 50.0, 1.0, watchdog_periods=0)
    with pytest.raises(ConfigError, match="io"):
        run(loop, object(), 50.0, 1.0)


def test_timing_figure_and_files(tmp_path):
    from omnictrl.realtime import plot_timing

    res = run(oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=0.02), LocalIO(ROBOT, x0=REF.state(0.0)), 50.0, 0.4, reference=REF)
    fig, axes = plot_timing(res)
    assert len(axes) == 3 and "jitter" in axes[0].get_xlabel()
    back = oc.ClosedLoopResult.from_npz(res.to_npz(tmp_path / "r.npz"))
    np.testing.assert_array_equal(back.trajectory.x, res.trajectory.x)
    t = np.load(res.timing_to_npz(tmp_path / "timing.npz"))
    np.testing.assert_array_equal(t["compute"], res.realtime.compute)


# ------------------------------------------------------------------- the plant server, threaded
def _wait_for(io, cond, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = io.read()
        if m is not None and cond(m):
            return m
        time.sleep(0.001)
    raise AssertionError("no such measurement arrived")


def test_plant_server_applies_clips_times_out_and_ignores_strangers():
    import threading

    from omnictrl.sensors import SensorSuite, parse_sensors

    plant = oc.RigidPlant(ROBOT)
    srv = PlantServer(plant, rate_hz=500.0, sensors=SensorSuite(parse_sensors("encoders,gyro"), 1 / 500, seed=0), command_timeout=0.05)
    port = srv.open()
    events = []
    th = threading.Thread(target=srv.serve, kwargs=dict(duration=20.0, once=True, events=events.append))
    th.start()
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tmax = ROBOT.params.limits.tau_max
    try:
        with UDPIO("127.0.0.1", port, x0=np.zeros(6)) as io:
            first = _wait_for(io, lambda m: True)
            # The session's first samples, nothing applied yet (read returns the newest that
            # arrived: on a busy machine the t = 0 one may already have a successor queued).
            assert np.array_equal(first.u_applied, np.zeros(3)) and 0.0 <= first.t < 0.05
            assert first.t * 500.0 == pytest.approx(round(first.t * 500.0), abs=1e-6)  # on the plant's 2 ms grid
            stranger.sendto(P.encode_command(10**6, time.monotonic(), np.full(3, -0.3)), ("127.0.0.1", port))
            io.write([10.0, -10.0, 0.1])
            m = _wait_for(io, lambda m: np.any(m.u_applied))
            np.testing.assert_array_equal(m.u_applied, [tmax, -tmax, 0.1])  # clipped by the plant's drive
            kinds = {b.kind for mm in io.log for b in mm.sensors}
            assert kinds == {"encoders", "gyro"}
            # No command for longer than the timeout: zero torque again.
            m = _wait_for(io, lambda m: m.t > 0.2 and not np.any(m.u_applied))
            assert all(np.array_equal(mm.u_applied, [tmax, -tmax, 0.1]) or not np.any(mm.u_applied) for mm in io.log)
            ts = np.array([mm.t for mm in io.log])
            assert np.all(np.diff(ts) > 0) and np.allclose(ts * 500, np.round(ts * 500), atol=1e-6)
    finally:
        stranger.close()
        th.join(20)
        srv.close()
    assert not th.is_alive()
    st = srv.stats
    assert st.sessions == 1 and st.command_timeouts >= 1 and st.commands == 1 and st.dropped["unexpected_peer"] == 1
    assert events[0].startswith("session 1: client 127.0.0.1:") and events[-1].endswith("ended (bye)")


# ------------------------------------------------- the plant checked, held states, the figure
def test_a_plant_with_other_wheels_or_a_lower_torque_limit_is_refused_before_the_loop():
    four = oc.OmniRobot(oc.RobotParams.four_wheel())
    io = _Recording(ROBOT, x0=REF.state(0.0))  # 3 wheels
    with pytest.raises(ConfigError, match=r"^the plant has 3 wheels, the controller 4: "):
        run(oc.VelocityLoop(four, oc.PIGains(0.2, 2.5), dt=0.02), io, 50.0, 1.0, reference=REF)
    assert io.written == []  # refused before any command
    io4 = _Recording(four, x0=REF.state(0.0))
    with pytest.raises(ConfigError, match=r"^the plant has 4 wheels, the controller 3: "):
        run(oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=0.02), io4, 50.0, 1.0, reference=REF)
    # The plant's stated torque limit: a controller assuming more is refused, less is fine.
    tmax = ROBOT.params.limits.tau_max
    weak = _Recording(ROBOT, x0=REF.state(0.0))
    weak.plant_info = oc.realtime.PlantInfo(3, 0.5 * tmax, 1000.0)
    with pytest.raises(ConfigError, match=rf"plant's torque limit is {0.5 * tmax:g} N m, the controller's {tmax:g} N m"):
        run(oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=0.02), weak, 50.0, 1.0, reference=REF)
    strong = LocalIO(ROBOT, x0=REF.state(0.0))
    strong.plant_info = oc.realtime.PlantInfo(3, 2 * tmax, 1000.0)
    assert run(oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=0.02), strong, 50.0, 0.1, reference=REF).realtime.outcome == "completed"


def test_plant_hello_round_trip_and_urls():
    p = P.decode(P.encode_plant_hello(4, 1.5, 3, 0.6, 500.0))
    assert p.kind == P.HELLO and P.parse_plant_hello(p) == (3, 0.6, 500.0)
    with pytest.raises(P.PacketError, match="plant hello"):
        P.parse_plant_hello(P.decode(P.encode_hello(1, 2.0, X)))  # a client's hello
    from omnictrl.realtime import format_url

    assert format_url("::1", 5641) == "udp://[::1]:5641" and format_url("127.0.0.1", 5641) == "udp://127.0.0.1:5641"
    assert parse_url(format_url("::1", 5641)) == ("::1", 5641)



def _vline_at(line, t: float) -> bool:
    x = np.asarray(line.get_xdata(), dtype=float)
    return x.shape == (2,) and np.allclose(x, t)


def test_an_interrupt_in_the_sleep_leaves_the_held_end_state_out_of_the_metrics(tmp_path):
    from omnictrl.realtime import plot_run

    def stop(k, K):
        if k == 10:
            raise KeyboardInterrupt

    rate = 50.0
    res = run(oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=1 / rate), LocalIO(ROBOT, x0=REF.state(0.0)), rate, 5.0, reference=REF, on_sample=stop)
    rt = res.realtime
    assert rt.outcome == "interrupted" and len(res.status) == 10 and rt.stop_time == pytest.approx(0.2)
    # The end state is the measurement of the last sample again, compared with the reference
    # one period later: the held state is left out, the other 10 states are in.
    np.testing.assert_array_equal(res.trajectory.x[10], res.trajectory.x[9])
    assert rt.tracked.tolist() == [True] * 10 + [False] and rt.last_measurement_time == pytest.approx(0.18)
    pe = res.position_error
    assert pe[10] > 5 * pe[:10].max()  # what the false last sample was (the lemniscate moves ~ 4 mm a period)
    assert res.position_rmse == pytest.approx(np.sqrt(np.mean(pe[:10] ** 2)), rel=1e-12) and res.position_max_error == pytest.approx(pe[:10].max())
    s = res.summary()
    assert s["position RMSE [m]"] == res.position_rmse and s["realtime"]["states with a new measurement (the tracking metrics are over them)"] == 10
    assert np.array_equal(np.load(res.timing_to_npz(tmp_path / "t.npz"))["tracked"], rt.tracked)
    # The figure: drawn up to the last measurement, the interrupt marked, the last torque dashed.
    fig, axes = plot_run(res, ROBOT.params)
    ax_e, ax_t = axes[1], axes[2]
    assert max(line.get_xdata()[-1] for line in ax_e.get_lines() if len(line.get_xdata()) > 2) == pytest.approx(0.18)
    assert any(_vline_at(line, 0.2) for line in ax_e.get_lines())
    assert "interrupted at 0.200 s" in ax_e.get_legend_handles_labels()[1]
    assert "commanded (not measured) (shaded)" in ax_t.get_legend_handles_labels()[1]


def test_a_watchdog_stop_reports_the_error_up_to_the_last_measurement():
    from omnictrl.realtime import plot_run

    rate = 50.0
    io = LocalIO(ROBOT, x0=REF.state(0.0), fail_after=0.3)
    res = run(oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=1 / rate), io, rate, 5.0, reference=REF, watchdog_periods=3)
    rt = res.realtime
    assert rt.outcome == "watchdog"
    held = ~rt.tracked
    assert held[-1] and held.sum() >= 4 and np.array_equal(rt.tracked[:-1], rt.fresh)
    pe = res.position_error
    assert pe[held].max() > 3 * pe[~held].max()  # the held states show an error the plant never had
    assert res.position_max_error == pytest.approx(pe[~held].max())
    last = int(np.flatnonzero(rt.tracked)[-1])
    assert rt.last_measurement_time == pytest.approx(res.trajectory.t[last])
    # The plant's own record ends at its last measurement: its error is over that range only.
    assert rt.plant_max_error < 0.01
    fig, axes = plot_run(res, ROBOT.params)
    ax_t = axes[2]
    assert "commanded (no plant) (shaded)" in ax_t.get_legend_handles_labels()[1]
    assert any(t.startswith("watchdog: safe stop") for t in ax_t.get_legend_handles_labels()[1])
    assert any(_vline_at(line, rt.stop_time) for line in ax_t.get_lines())


def test_the_plant_server_answers_the_hello_with_its_wheels_and_limit():
    import threading

    four = oc.OmniRobot(oc.RobotParams.four_wheel())
    srv = PlantServer(oc.RigidPlant(four), rate_hz=500.0)
    port = srv.open()
    th = threading.Thread(target=srv.serve, kwargs=dict(duration=20.0, once=True))
    th.start()
    try:
        with UDPIO("127.0.0.1", port) as io:
            first = _wait_for(io, lambda m: True)
            assert io.plant_info == oc.realtime.PlantInfo(4, four.params.limits.tau_max, 500.0) and first.omega.size == 4
            assert io.dropped["bad_kind"] == 0 and "4 wheels" in repr(srv)
    finally:
        th.join(20)
        srv.close()
    assert srv.stats.line().startswith("1 session, ")


def test_run_makes_no_out_folder_when_it_fails(tmp_path, capsys):
    from omnictrl.cli import main

    # Nothing listens on this port: the hello goes unanswered.
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    url = f"udp://127.0.0.1:{port}"
    cases = [
        (["--controller", "velocity", "--startup-timeout", "0.3"], "no measurement arrived"),
        (["--controller", "c"], "--library"),
        (["--controller", "rti", "--library", str(tmp_path)], "--library"),
        (["--controller", "velocity", "--horizon", "10"], "--horizon"),
        (["--controller", "rti", "--bandwidth", "5"], "--bandwidth"),
    ]
    for args, what in cases:
        out = tmp_path / "new" / "deeper"
        assert main(["run", "--connect", url, "--out", str(out), *args]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and what in err[0], err
        assert not (tmp_path / "new").exists(), args
