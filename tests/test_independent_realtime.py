"""Independent check of the real-time loop's whole-run statistics, against a plant of our own.

Written from the documentation only (docs/realtime.rst, the wire format in the docstring of
omnictrl/realtime/packet.py, the docstrings of ``omnictrl.realtime.run``, ``RealtimeStats``,
``RealtimeResult``, ``UDPIO`` and ``PlantMeasurement``), not from the code that computes the
statistics.

The plant (``_FakePlant``, below) is a UDP socket on 127.0.0.1 in a thread. It answers the
client's first hello with a plant hello (3 wheels, 0.6 N m, 250 Hz) and then sends a
measurement every 4 ms on absolute deadlines of ``time.monotonic()``. Measurement ``j`` has
plant time exactly ``t_j = j / 250`` and the state ``x(t_j) = ref.state(t_j - DELTA)``: the
reference (a lemniscate) delayed by ``DELTA = 50 ms``, with the wheel speeds this state gives
(``robot.wheel_speeds``). The plant ignores the commands, so its error is known in closed form
whatever the controller does. It also injects faults the documentation says are dropped:

* ``bad_state`` (dropped by the loop): a measurement at X = 5e6 m (the documented validity
  region is positions within 1e6 m). The loop checks only the newest measurement of each
  sample, so after each one the plant sends nothing for 40 ms (two loop periods): exactly one
  read returns it as the newest. Both runs set a 10-period watchdog (200 ms): the default 3
  periods leave 20 ms beyond the 40 ms gap, which a loaded CI machine once exceeded (the
  watchdog stopped the run at 0.54 s). The watchdog is not under test here.
* ``bad_time``: an extra measurement whose plant time equals the previous one's.
* ``future``: an extra measurement stamped 0.5 s ahead of the shared monotonic clock.
* ``bad_sequence``: an extra measurement numbered 10**9 beyond the last, far beyond the
  documented ``1000 + 50 000 / s`` any sender can go.

The last three are dropped by the IO as they arrive, so every one counts. ``_RecordingUDPIO``
is a ``UDPIO`` that only records what each ``read()`` returned and when ``write()`` was
called; from that record and the plant's own log the expected statistics are derived here:

* Samples: ``T * rate = 150`` over the whole run; the arrays hold the newest ``keep * rate =
  50``; the trajectory holds 51 states (the last one for the end of the run).
* As measured (``measured_rmse``, ``measured_max_error``, ``measured_states``,
  ``held_samples``, the window's ``position_rmse`` and ``tracked``): the documentation says the
  loop calls ``read()`` once per period and the trajectory has ``K + 1`` states, so the
  ``k``-th read from the first one that returned a measurement (the one that starts the
  clock) is state ``k``. A state is fresh when that read returned a measurement that is not a
  ``bad_state`` one; its error is ``|p_ref(k / rate) - p_ref(t_m - DELTA)|`` with ``t_m`` the
  plant time of the measurement used (from the plant's own log). These must match exactly.
* The plant's error at the sample times (``plant_rmse``, ``plant_max_error``): the plant's
  record is "on the plant's clock shifted to the loop's start", and ``start`` is "when the
  first measurement arrived". On one machine the clock is shared: plant time ``t_1`` was
  stamped at ``s_1``, so at loop time ``tau`` (monotonic ``start + tau``) the plant is at
  plant time ``tau + c`` with ``c = start - (s_1 - t_1)``. The start is not reported, but it is
  bracketed by what we observe: no earlier than the first measurement's ``received`` and no
  later than the first ``write()`` (sample 0's command goes out after its deadline). The shift
  ``c`` used by the result is read off ``result.fine`` (documented as that record) and must lie
  in the bracket. With that ``c``, the plant error at sample ``k`` is
  ``|p_ref(k / rate) - p_ref(k / rate + c - DELTA)|``; the reported value is an interpolation of
  the plant's record (every 4 ms, 44 ms across a ``bad_state`` gap, where the bad measurement
  itself must not count), so they agree within the linear-interpolation bound
  ``h**2 / 8 * max|p''|`` with ``h`` the record's interval around each sample. The sample
  times are the ``K`` times ``k / rate``, ``k = 0 .. K - 1`` (the end state is a state, not a
  sample: it is in the as-measured statistics, documented "over the states").
* Sequence gaps (``missing``): each dropped packet that took a number of our sequence is a
  skipped number between accepted measurements.
* Timing: only relations, no values. The whole run's maximum is exact, so it is >= the
  window's; the percentiles come from a histogram within 1.2 %, so ``p50 <= p99 <= max``
  within that, and the whole-run p99 (150 samples) is at least the window's third largest
  value (at most 1.5 of 150 samples lie above a p99); the whole-run p50 lies within the
  window's range (same distribution; a loose check). A second, 1 s run with ``keep=None``
  compares the histogram percentiles with the exact ones of the same samples (1.2 %).
"""

from __future__ import annotations

import math
import socket
import threading
import time

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.realtime import packet as P
from omnictrl.realtime import run
from omnictrl.realtime.io import UDPIO

DELTA = 0.05  # the plant's state is the reference DELTA seconds ago (s)
PLANT_HZ = 250.0
RATE = 50.0
T = 3.0
KEEP = 1.0
K = round(T * RATE)  # 150 samples; K + 1 states
N_KEPT = round(KEEP * RATE)  # 50 samples in the window
HIST = 0.012  # documented accuracy of the whole-run percentiles

REF = oc.Lemniscate(amplitude=0.5, period=20.0)
ROBOT = oc.OmniRobot()

# Plant steps j (plant time j / 250 s) where faults are injected.
BAD_STATE_AT = (125, 625)  # 0.5 s, and 2.5 s inside the kept window
BAD_STATE_GAP = 10  # steps j+1 .. j+9 are not sent: the next good one is 40 ms later
BAD_TIME_AT = (200, 700)
FUTURE_AT = (300, 350, 650)
BAD_SEQ_AT = (400, 450)
EXPECTED_DROPS = {"bad_state": len(BAD_STATE_AT), "bad_time": len(BAD_TIME_AT), "future": len(FUTURE_AT), "bad_sequence": len(BAD_SEQ_AT)}


def _pos(t) -> np.ndarray:
    return np.asarray(REF.state(np.asarray(t, dtype=float)))[..., :2]


def _plant_state(t: float) -> np.ndarray:
    return np.asarray(REF.state(t - DELTA), dtype=float).reshape(6)


class _FakePlant(threading.Thread):
    """Our own plant server (see the module docstring). ``good`` logs every measurement that
    must be accepted and used, ``seq -> (t, x, stamp)``; ``bad_state_seqs`` the numbers of the
    out-of-region ones."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.stop = threading.Event()
        self.good: dict[int, tuple[float, np.ndarray, float]] = {}
        self.bad_state_seqs: set[int] = set()
        self.sent = {k: 0 for k in EXPECTED_DROPS}
        self.error: BaseException | None = None

    def _recv(self, timeout: float):
        self.sock.settimeout(max(timeout, 1e-4))
        try:
            data, addr = self.sock.recvfrom(4096)
        except TimeoutError:
            return None, None
        try:
            return P.decode(data), addr
        except P.PacketError:
            return None, addr

    def run(self) -> None:
        try:
            self._serve()
        except BaseException as e:  # reported by the test
            self.error = e
        finally:
            self.sock.close()

    def _serve(self) -> None:
        peer = None
        give_up = time.monotonic() + 10.0
        while peer is None and not self.stop.is_set() and time.monotonic() < give_up:
            p, addr = self._recv(0.05)
            if p is not None and p.kind == P.HELLO:
                peer = addr
        if peer is None:
            return
        seq = 1
        self.sock.sendto(P.encode_plant_hello(seq, time.monotonic(), 3, 0.6, PLANT_HZ), peer)
        seq += 1
        zeros = np.zeros(3)
        s0 = time.monotonic()
        skip_until = -1
        n_steps = int((T + 3.0) * PLANT_HZ)
        for j in range(n_steps):
            deadline = s0 + j / PLANT_HZ
            while not self.stop.is_set():
                now = time.monotonic()
                if now >= deadline:
                    break
                p, _ = self._recv(deadline - now)
                if p is not None and p.kind == P.BYE:
                    self.stop.set()
            if self.stop.is_set():
                return
            if j < skip_until:
                continue
            t = j / PLANT_HZ
            t_prev = (j - 1) / PLANT_HZ
            x = _plant_state(t)
            om = np.asarray(ROBOT.wheel_speeds(x), dtype=float).reshape(-1)
            if j in BAD_TIME_AT:  # plant time did not advance: equal to the last one's
                xp = _plant_state(t_prev)
                om_p = np.asarray(ROBOT.wheel_speeds(xp), dtype=float).reshape(-1)
                self.sock.sendto(P.encode_measurement(seq, time.monotonic(), t_prev, xp, om_p, zeros), peer)
                seq += 1
                self.sent["bad_time"] += 1
            if j in FUTURE_AT:  # stamped 0.5 s ahead of the shared clock (otherwise valid)
                tm = t_prev + 0.5 / PLANT_HZ
                self.sock.sendto(P.encode_measurement(seq, time.monotonic() + 0.5, tm, _plant_state(tm), om, zeros), peer)
                seq += 1
                self.sent["future"] += 1
            if j in BAD_SEQ_AT:  # a corrupt sequence number; ours goes on from seq
                tm = t_prev + 0.5 / PLANT_HZ
                self.sock.sendto(P.encode_measurement(seq + 10**9, time.monotonic(), tm, _plant_state(tm), om, zeros), peer)
                self.sent["bad_sequence"] += 1
            if j in BAD_STATE_AT:  # outside the validity region (|X| > 1e6 m), then silence
                xb = x.copy()
                xb[0] = 5e6
                self.sock.sendto(P.encode_measurement(seq, time.monotonic(), t, xb, om, zeros), peer)
                self.bad_state_seqs.add(seq)
                seq += 1
                self.sent["bad_state"] += 1
                skip_until = j + BAD_STATE_GAP
                continue
            stamp = time.monotonic()
            self.sock.sendto(P.encode_measurement(seq, stamp, t, x, om, zeros), peer)
            self.good[seq] = (t, x, stamp)
            seq += 1


class _RecordingUDPIO(UDPIO):
    """A UDPIO that records what each ``read()`` returned and when ``write()`` was called."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.reads: list = []
        self.writes: list[float] = []

    def read(self):
        m = super().read()
        self.reads.append(m)
        return m

    def write(self, u) -> None:
        self.writes.append(time.monotonic())
        super().write(u)


#: Attempts of the session: the fake plant's injection of a bad state between two reads is timed
#: by our own thread, and a busy machine can let a read pass it (the read then sees no or two
#: bad states). That breaks the experiment, not the loop: it is repeated, at most this often.
ATTEMPTS = 3
#: The loop's watchdog, in periods, for these runs (module docstring: not the default 3).
WATCHDOG = 10


@pytest.fixture(scope="module")
def session():
    """One 3 s run (keep = 1 s) against the fake plant, and what we derive from our own logs;
    repeated (at most :data:`ATTEMPTS` times) while our injection timing failed."""
    for _ in range(ATTEMPTS):
        out = _session()
        if out["bad_state_seen"] == EXPECTED_DROPS["bad_state"]:
            break
    return out


def _session():
    plant = _FakePlant()
    plant.start()
    io = _RecordingUDPIO("127.0.0.1", plant.port, x0=REF.state(0.0))
    try:
        res = run(oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=1.0 / RATE), io, RATE, T, reference=REF, keep=KEEP, watchdog_periods=WATCHDOG)
    finally:
        io.close()
        plant.stop.set()
        plant.join(timeout=5.0)
    assert plant.error is None, f"the fake plant failed: {plant.error!r}"
    assert plant.sent == EXPECTED_DROPS

    # The k-th read from the first that returned a measurement is state k (module docstring).
    i0 = next(i for i, m in enumerate(io.reads) if m is not None)
    reads = io.reads[i0:]
    assert len(reads) == K + 1, f"{len(reads)} reads from the first measurement: the docs say one per period plus the end state"
    tau = np.arange(K + 1) / RATE
    fresh = np.zeros(K + 1, dtype=bool)
    used = np.zeros((K + 1, 6))
    used_t = np.zeros(K + 1)
    bad_state_seen = 0
    last = None
    for k, m in enumerate(reads):
        if m is not None and m.seq in plant.bad_state_seqs:
            bad_state_seen += 1
        elif m is not None:
            assert m.seq in plant.good, f"read returned a measurement we did not send as good (seq {m.seq})"
            last = plant.good[m.seq]
            fresh[k] = True
        assert last is not None, "the first measurement used must be a good one"
        used_t[k], used[k] = last[0], last[1]
    first = reads[0]
    s1 = plant.good[first.seq][2] - plant.good[first.seq][0]  # monotonic time of plant time 0
    return {
        "res": res,
        "plant": plant,
        "tau": tau,
        "fresh": fresh,
        "used": used,
        "used_t": used_t,
        "bad_state_seen": bad_state_seen,
        "c_lo": first.received - s1,
        "c_hi": io.writes[0] - s1,
    }


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def test_sample_counts_whole_run_vs_window(session):
    """150 samples over the run; the arrays and the trajectory hold only the newest second."""
    res, rt = session["res"], session["res"].realtime
    assert rt.outcome == "completed"
    assert rt.windowed
    assert rt.samples == K
    assert rt.jitter.size == rt.compute.size == rt.cycle.size == rt.age.size == rt.fresh.size == N_KEPT
    assert rt.whole["samples"] == K
    assert rt.whole["first kept sample"] == K - N_KEPT
    assert res.trajectory.t.size == N_KEPT + 1
    np.testing.assert_allclose(res.trajectory.t, session["tau"][K - N_KEPT :], atol=1e-12)
    s = rt.summary()
    assert s["samples"] == K
    assert s["samples kept in the result (the newest)"] == N_KEPT


def test_as_measured_statistics_match_our_derivation(session):
    """As measured: exact, from which measurement each read returned and the plant's log."""
    res, rt = session["res"], session["res"].realtime
    tau, fresh, used, used_t = session["tau"], session["fresh"], session["used"], session["used_t"]
    err = np.linalg.norm(_pos(tau) - _pos(used_t - DELTA), axis=-1)
    mine_rmse, mine_max = _rms(err[fresh]), float(np.max(err[fresh]))
    assert rt.measured_states == int(fresh.sum())
    assert rt.held_samples == int((~fresh[:K]).sum())
    assert rt.measured_rmse == pytest.approx(mine_rmse, rel=1e-9, abs=1e-12)
    assert rt.measured_max_error == pytest.approx(mine_max, rel=1e-9, abs=1e-12)
    assert rt.heading_rmse == pytest.approx(0.0, abs=1e-12)  # the lemniscate keeps phi = 0, and so do we
    s = rt.summary()
    assert s["as-measured position RMSE over the whole run [m]"] == pytest.approx(mine_rmse, rel=1e-9)
    assert s["samples without a new measurement"] == int((~fresh[:K]).sum())
    # The window: the states used, which of them are fresh, and the top-level metrics over them.
    w = slice(K - N_KEPT, K + 1)
    np.testing.assert_array_equal(res.trajectory.x, used[w])
    np.testing.assert_array_equal(np.asarray(rt.tracked, dtype=bool), fresh[w])
    fw = fresh[w]
    assert res.position_rmse == pytest.approx(_rms(err[w][fw]), rel=1e-9)
    assert res.position_max_error == pytest.approx(float(np.max(err[w][fw])), rel=1e-9)


def test_plant_error_at_the_sample_times(session):
    """The plant's own error at the sample times: the delayed-reference error, put on the loop's
    clock by the shift ``c`` the result's record uses, which must lie in the bracket we observe."""
    res, rt, plant = session["res"], session["res"].realtime, session["plant"]
    tau = session["tau"][:K]  # the K sample times k / rate (the end state is not a sample)
    # The shift the result's record uses: fine.t = t_plant - c; our plant times are on a 4 ms
    # grid, so c is known modulo 4 ms; the states we sent pick the multiple.
    ft, fx = np.asarray(res.fine.t), np.asarray(res.fine.x)
    frac = (-ft) % (1.0 / PLANT_HZ)
    assert np.ptp(frac) < 1e-9 or np.ptp((frac + 0.5 / PLANT_HZ) % (1.0 / PLANT_HZ)) < 1e-9, "fine.t is not one constant shift of our plant times"
    c0 = float(frac[0])
    cands = [c0 + n / PLANT_HZ for n in range(-3, 4)]
    miss = [float(np.median(np.linalg.norm(fx[:, :2] - _pos(ft + c - DELTA), axis=-1))) for c in cands]
    c = cands[int(np.argmin(miss))]
    assert min(miss) < 1e-9
    assert session["c_lo"] - 1e-9 <= c <= session["c_hi"] + 1e-9, (session["c_lo"], c, session["c_hi"])
    assert np.all(np.abs(fx[:, 0]) < 10.0), "the out-of-region measurement is in the plant's record"

    err = np.linalg.norm(_pos(tau) - _pos(tau + c - DELTA), axis=-1)
    # Linear-interpolation bound per sample, from our record's interval around each plant time.
    tg = np.array(sorted(v[0] for v in plant.good.values()))
    grid = np.linspace(-0.2, T + 0.2, 40001)
    acc = np.gradient(np.asarray(REF.state(grid))[:, 3:5], grid, axis=0)
    a_max = float(np.max(np.linalg.norm(acc, axis=-1))) * 1.05
    i = np.searchsorted(tg, tau + c)
    h = tg[np.clip(i, 0, tg.size - 1)] - tg[np.clip(i - 1, 0, tg.size - 1)]
    bound = h**2 / 8.0 * a_max
    tol_rmse = _rms(bound) + 1e-12
    tol_max = float(np.max(bound)) + 1e-12
    assert abs(rt.plant_rmse - _rms(err)) <= tol_rmse, (rt.plant_rmse, _rms(err), tol_rmse)
    assert abs(rt.plant_max_error - float(np.max(err))) <= tol_max, (rt.plant_max_error, float(np.max(err)), tol_max)
    s = rt.summary()
    assert s["plant position RMSE at the samples [m]"] == pytest.approx(rt.plant_rmse, rel=1e-12)
    assert s["plant position max error at the samples [m]"] == pytest.approx(rt.plant_max_error, rel=1e-12)


def test_dropped_by_reason_are_what_we_sent(session):
    """Every fault we injected is counted under its reason, and nothing else is dropped."""
    rt = session["res"].realtime
    assert session["bad_state_seen"] == EXPECTED_DROPS["bad_state"], "the injection timing failed: a read saw no or two bad states"
    for reason in P.DROP_REASONS:
        assert rt.dropped.get(reason, 0) == EXPECTED_DROPS.get(reason, 0), (reason, rt.dropped)
    s = rt.summary()
    assert s["dropped packets"] == EXPECTED_DROPS
    assert s["dropped packets total"] == sum(EXPECTED_DROPS.values())
    assert rt.whole["bad measurements"] == EXPECTED_DROPS["bad_state"]
    assert s["bad measurements dropped (wheel count, validity)"] == EXPECTED_DROPS["bad_state"]


def test_sequence_gaps_count_the_dropped_numbers(session):
    """``missing``: "sequence numbers skipped between accepted measurements: lost on the way or
    dropped". Each bad_time and future packet took one of our numbers and was dropped by the IO
    (UDPIO's docstring: "a measurement ... whose plant time does not advance" is dropped), so
    each is a skipped number; the bad_sequence ones carried a corrupt number, not one of ours.
    A bad_state one is accepted by the IO and dropped by the loop: the docs do not say at which
    end "accepted" is meant, so both readings are allowed (nothing is lost on loopback)."""
    rt = session["res"].realtime
    io_level = EXPECTED_DROPS["bad_time"] + EXPECTED_DROPS["future"]
    assert rt.missing in (io_level, io_level + EXPECTED_DROPS["bad_state"]), (
        f"missing = {rt.missing}; we sent {EXPECTED_DROPS['bad_time']} bad_time and {EXPECTED_DROPS['future']} future "
        f"packets with numbers of our own sequence (and {EXPECTED_DROPS['bad_state']} bad_state ones)"
    )


@pytest.mark.parametrize("key", ["jitter", "compute", "cycle", "age"])
def test_whole_run_percentiles_vs_window(session, key):
    """Relations only (no timing values): see the module docstring."""
    rt = session["res"].realtime
    p50, p99, mx = rt.whole[key]
    window = np.sort(np.asarray(getattr(rt, key), dtype=float))
    s = rt.summary()[f"{'measurement age' if key == 'age' else key} [ms]"]
    assert (s["p50"], s["p99"], s["max"]) == pytest.approx((p50 * 1e3, p99 * 1e3, mx * 1e3), rel=1e-12)
    assert mx >= window[-1]  # the maximum is exact, over a superset of the window
    assert p99 <= mx * (1 + HIST)
    assert p50 <= p99 * (1 + HIST) / (1 - HIST)
    assert p99 >= window[-(math.ceil(0.01 * K) + 1)] * (1 - HIST)
    assert window[0] * (1 - HIST) <= p50 <= window[-1] * (1 + HIST)


def _order_bracket(a: np.ndarray, q: float) -> tuple[float, float]:
    """The order statistics between which any usual definition of the q-quantile of ``a``
    lies (0-based ranks from ``q (N - 1)`` to ``q N``)."""
    a = np.sort(a)
    n = a.size
    return float(a[math.floor(q * (n - 1))]), float(a[min(math.ceil(q * n), n - 1)])


def test_histogram_percentiles_within_documented_accuracy():
    """A second, short run with ``keep=None``: the arrays hold every sample, so the whole-run
    percentiles (from a histogram, "within 1.2 %, the maximum exact") can be compared with the
    exact ones of the very same samples, within 1.2 % of the order statistics around the rank."""
    plant = _FakePlant()
    plant.start()
    io = UDPIO("127.0.0.1", plant.port, x0=REF.state(0.0))
    try:
        res = run(oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=1.0 / RATE), io, RATE, 1.0, reference=REF, keep=None, watchdog_periods=WATCHDOG)
    finally:
        io.close()
        plant.stop.set()
        plant.join(timeout=5.0)
    rt = res.realtime
    assert not rt.windowed and rt.samples == rt.jitter.size == round(RATE)
    assert rt.whole is not None  # the docs: the whole run's statistics are kept whatever keep is
    for key in ("jitter", "compute", "cycle", "age"):
        a = np.asarray(getattr(rt, key), dtype=float)
        p50, p99, mx = rt.whole[key]
        assert mx == pytest.approx(float(a.max()), rel=1e-12), key
        for q, v in ((0.5, p50), (0.99, p99)):
            lo, hi = _order_bracket(a, q)
            assert lo * (1 - HIST) <= v <= hi * (1 + HIST), (key, q, lo, v, hi)
