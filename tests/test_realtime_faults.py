"""Issue 21, findings 1-4: a fake plant that speaks the wire format injects each fault, and
the loop drops and counts it, keeps running and writes its result; the plant server survives
any datagram; memory stays bounded however long the loop runs.

Each test failed on the code before the fix: the 1e7 m state ended the run with a ConfigError
(exit 2, nothing written), 4 wheels on a 3-wheel session raised a ValueError, a sequence
number of 2**64 - 1 an OverflowError, a future stamp or a plant time running backwards was
used, a hello with x0 = [0, 0, 0, 1e6, 0, 1e6] stopped the server, a command numbered
2**64 - 1 made it drop every later one, and the result held every sample and measurement.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
import tracemalloc

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.errors import SolverFailed
from omnictrl.realtime import UDPIO, LocalIO, PlantServer, run
from omnictrl.realtime import packet as P
from omnictrl.realtime._tape import Quantiles

ROBOT = oc.OmniRobot(oc.RobotParams())
REF = oc.Lemniscate(amplitude=0.5, period=20.0)
ENV = os.environ | {"MPLBACKEND": "Agg", "PYTHONUNBUFFERED": "1"}


class FakePlant:
    """A plant on a loopback socket that speaks the wire format: answers the hello with its
    wheel count, then sends a measurement every ``h`` seconds (the reference's state, so a
    loop tracking it has nothing to do) and lets ``inject(i, fields)`` change measurement i:
    its state, wheel count, sequence number, stamp or plant time. ``bad_after`` makes every
    measurement from then on carry a state of 1e7 m."""

    def __init__(self, inject=None, *, h: float = 0.005, T: float = 30.0, bad_after: int | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.inject, self.h, self.T, self.bad_after = inject, h, T, bad_after
        self.commands: list[np.ndarray] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        client = None
        end = time.monotonic() + self.T
        while client is None and time.monotonic() < end and not self.stop.is_set():
            try:
                data, client = self.sock.recvfrom(4096)
            except TimeoutError:
                continue
        if client is None:
            return
        self.sock.sendto(P.encode_plant_hello(1, time.monotonic(), 3, ROBOT.params.limits.tau_max, 1 / self.h), client)
        self.sock.setblocking(False)
        t0 = time.monotonic()
        i = 0
        while time.monotonic() < end and not self.stop.is_set():
            i += 1
            t = i * self.h
            f = {"seq": i + 1, "stamp": time.monotonic(), "t": t, "x": REF.state(t), "n": 3}
            if self.bad_after is not None and i >= self.bad_after:
                f["x"] = np.full(6, 1e7)
            if self.inject is not None:
                f = self.inject(i, f) or f
            n = f["n"]
            self.sock.sendto(P.encode_measurement(f["seq"], f["stamp"], f["t"], f["x"], f.get("omega", np.zeros(n)), np.zeros(n)), client)
            while True:
                try:
                    data, _ = self.sock.recvfrom(4096)
                except (BlockingIOError, InterruptedError):
                    break
                try:
                    p = P.decode(data)
                    if p.kind == P.COMMAND:
                        self.commands.append(P.parse_command(p))
                except P.PacketError:
                    pass
            delay = t0 + i * self.h - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        self.sock.close()


def _faults(i: int, f: dict) -> dict:
    """One of each fault of finding 2 and 3, well apart (the loop reads the newest of about
    four measurements per sample: the bad state lasts six, so that a sample reads it)."""
    if 40 <= i < 46:  # outside the model's validity, for longer than a loop period
        f["x"] = np.array([1e7, 0.0, 0.0, 0.0, 0.0, 0.0])
    elif i == 60:
        f["n"] = 4  # 4 wheels on a 3-wheel session
    elif i == 80:
        f["seq"] = 2**64 - 1  # a corrupt sequence number
    elif i == 100:
        f["stamp"] = time.monotonic() + 1e6  # from the future
    elif i == 120:
        f["t"] = 0.01  # the plant's time running backwards
    elif 140 <= i < 146:  # wheel speeds of 1e5 rad/s with a state at rest
        f["omega"] = np.array([0.0, 0.0, 1e5])
    return f


def test_each_bad_measurement_is_dropped_counted_and_the_run_completes():
    fake = FakePlant(_faults)
    try:
        loop = oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=0.02)
        with UDPIO("127.0.0.1", fake.port, x0=REF.state(0.0)) as io:
            res = run(loop, io, 50.0, 1.5, reference=REF)
    finally:
        fake.close()
    rt = res.realtime
    assert rt.outcome == "completed" and len(res.status) == 75 and "fault" not in res.status
    d = rt.dropped
    assert 2 <= d["bad_state"] <= 4 and d["bad_payload"] == 1 and d["bad_sequence"] == 1 and d["future"] == 1 and d["bad_time"] == 1, d
    assert np.all(np.abs(res.trajectory.x[:, :2]) < 10.0)  # the 1e7 m state never reached the controller
    assert np.all(np.abs(res.trajectory.omega) < 1e3) and np.all(np.abs(res.fine.omega) < 1e3)  # nor the 1e5 rad/s, nor the record
    assert rt.measured_rmse < 5e-3 and rt.received >= 250  # the reference itself, a few ms old
    assert len(fake.commands) >= 75 and all(np.all(np.isfinite(c)) for c in fake.commands)


def test_a_run_of_bad_measurements_trips_the_watchdog_and_the_cli_writes_the_result(tmp_path):
    fake = FakePlant(bad_after=100)
    try:
        p = subprocess.run(
            [sys.executable, "-m", "omnictrl", "run", "--connect", f"udp://127.0.0.1:{fake.port}", "--controller", "velocity", "--rate", "50",
             "--T", "3", "--reference", "lemniscate", "--amplitude", "0.5", "--period", "20", "--out", str(tmp_path / "rt")],
            capture_output=True, text=True, timeout=180, env=ENV,
        )
    finally:
        fake.close()
    assert p.returncode == 3, p.stderr  # the watchdog's exit code
    assert "Traceback" not in p.stderr and "watchdog" in p.stderr
    import json

    s = json.loads((tmp_path / "rt" / "summary.json").read_text())
    rt = s["realtime"]
    assert rt["outcome"] == "watchdog" and 0.45 < rt["stop time [s]"] < 0.7
    assert rt["dropped packets"]["bad_state"] >= 3 and rt["bad measurements dropped (wheel count, validity)"] >= 3
    for f in ("closed_loop.csv", "closed_loop.png", "timing.png", "result.npz", "timing.npz"):
        assert (tmp_path / "rt" / f).is_file(), f
    assert not (tmp_path / "rt" / "closed_loop.partial.csv").exists()


def _serve(srv: PlantServer, events: list, duration: float = 30.0) -> threading.Thread:
    th = threading.Thread(target=srv.serve, kwargs=dict(duration=duration, events=events.append), daemon=True)
    th.start()
    return th


def _recv_kind(sock: socket.socket, kind: int, timeout: float = 3.0) -> P.Packet:
    end = time.monotonic() + timeout
    sock.settimeout(0.1)
    while time.monotonic() < end:
        try:
            data, _ = sock.recvfrom(4096)
        except TimeoutError:
            continue
        p = P.decode(data)
        if p.kind == kind:
            return p
    raise AssertionError(f"no packet of kind {kind}")


def test_no_hello_stops_the_plant_server_and_a_bad_one_is_refused_with_a_reason():
    srv = PlantServer(oc.RigidPlant(ROBOT), rate_hz=200.0)
    port = srv.open()
    events: list[str] = []
    th = _serve(srv, events)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", 0))
    try:
        for x0 in ([0, 0, 0, 1e6, 0, 1e6], [1e9, 0, 0, 0, 0, 0]):
            raw.sendto(P.encode_hello(1, time.monotonic(), np.array(x0, dtype=float)), ("127.0.0.1", port))
            why = P.parse_refuse(_recv_kind(raw, P.REFUSE))
            assert "start state" in why and ("wheel speeds" in why or "within" in why), why
        assert th.is_alive()
        # The client sees the refusal at once, as one reason (not a timeout).
        with UDPIO("127.0.0.1", port, x0=[0, 0, 0, 1e6, 0, 1e6]) as io, pytest.raises(SolverFailed, match="refused the hello: start state"):
            run(oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=0.02), io, 50.0, 1.0, reference=REF, startup_timeout=3.0)
        # And a good session still runs on the same server.
        with UDPIO("127.0.0.1", port, x0=REF.state(0.0)) as io:
            res = run(oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=0.02), io, 50.0, 1.0, reference=REF)
        assert res.realtime.outcome == "completed" and res.realtime.plant_rmse < 5e-3
    finally:
        raw.close()
        srv.stop()
        th.join(10)
        srv.close()
    assert srv.stats.refused_hellos == 3 and srv.stats.sessions == 1 and srv.stats.dropped["bad_hello"] == 3
    assert sum("refused a hello" in e for e in events) == 3


def test_forged_commands_are_dropped_and_later_ones_still_applied():
    """A command numbered 2**64 - 1 made the server drop every later command; one stamped
    1e6 s ahead was applied."""
    srv = PlantServer(oc.RigidPlant(ROBOT), rate_hz=200.0, command_timeout=1.0)
    port = srv.open()
    events: list[str] = []
    th = _serve(srv, events)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    addr = ("127.0.0.1", port)
    try:
        sock.sendto(P.encode_hello(1, time.monotonic(), np.zeros(6)), addr)
        _recv_kind(sock, P.MEASUREMENT)
        sock.sendto(P.encode_command(2**64 - 1, time.monotonic(), np.full(3, 0.5)), addr)
        sock.sendto(P.encode_command(3, time.monotonic() + 1e6, np.full(3, 0.5)), addr)
        sock.sendto(P.encode_command(4, time.monotonic(), np.array([0.1, -0.1, 0.05])), addr)
        end = time.monotonic() + 3.0
        applied = None
        while time.monotonic() < end:
            p = _recv_kind(sock, P.MEASUREMENT)
            u = P.parse_measurement(p)[3]
            if np.any(u):
                applied = u
                break
        np.testing.assert_allclose(applied, [0.1, -0.1, 0.05])
        # A hello after commands starts a new session (it was silently ignored).
        sock.sendto(P.encode_hello(5, time.monotonic(), np.zeros(6)), addr)
        end = time.monotonic() + 3.0
        while srv.stats.restarts == 0 and time.monotonic() < end:  # until the server has taken it
            time.sleep(0.005)
    finally:
        sock.sendto(P.encode(P.BYE, 6, time.monotonic()), addr)
        sock.close()
        srv.stop()
        th.join(10)
        srv.close()
    st = srv.stats
    assert st.dropped["bad_sequence"] == 1 and st.dropped["future"] == 1 and st.commands == 1, st
    assert st.restarts == 1 and st.sessions == 2 and any("a new hello from the client" in e for e in events)


class _FailingPlant(oc.RigidPlant):
    """Its state becomes NaN at 0.2 s of each session."""

    def step(self, u, dt):
        super().step(u, dt)
        if self.t > 0.2:
            self._x = np.full(6, np.nan)


def test_a_plant_that_fails_ends_the_session_not_the_server():
    srv = PlantServer(_FailingPlant(ROBOT), rate_hz=200.0)
    port = srv.open()
    events: list[str] = []
    th = _serve(srv, events)
    try:
        for _ in range(2):
            with UDPIO("127.0.0.1", port, x0=np.zeros(6)) as io:
                res = run(oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=0.02), io, 50.0, 1.0, reference=REF)
            assert res.realtime.outcome == "watchdog" and 0.2 < res.realtime.stop_time < 0.4
    finally:
        srv.stop()
        th.join(10)
        srv.close()
    assert srv.stats.plant_faults == 2 and srv.stats.sessions == 2
    assert sum("the plant failed" in e for e in events) == 2


# ----------------------------------------------------------------------- bounded memory
def _growth(keep, log_size: int, T: float = 4.0, rate: float = 200.0) -> float:
    """Bytes allocated (tracemalloc) between 1 s into the loop and its end."""
    io = LocalIO(ROBOT, x0=REF.state(0.0), dt_plant=1e-3, log_size=log_size)
    loop = oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=1 / rate)
    mark = {}

    def on_sample(k, K):
        if k == int(1.0 * rate):
            mark["a"] = tracemalloc.get_traced_memory()[0]

    tracemalloc.start()
    try:
        res = run(loop, io, rate, T, reference=REF, keep=keep, on_sample=on_sample)
        end = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    assert res.realtime.samples == int(T * rate)
    del res
    return end - mark["a"]


def test_memory_stays_bounded_however_long_the_loop_runs():
    """Before: every sample and every measurement was kept (0.37 MB/s at 20 Hz against a
    500 Hz plant). Time-compressed: 200 Hz for 4 s against a 1 kHz plant, growth after 1 s.
    Kept unbounded (keep=None, a large log) the same loop grows by megabytes: the
    measurement would see a leak."""
    bounded = _growth(keep=0.5, log_size=100)  # both rings full before the mark
    unbounded = _growth(keep=None, log_size=1_000_000)
    print(f"allocated after 1 s: bounded {bounded / 1e6:.3f} MB, unbounded {unbounded / 1e6:.3f} MB")
    assert unbounded > 0.3e6, unbounded  # about 0.7 kB a sample: the leak the measurement must see
    assert bounded < 0.2 * unbounded and bounded < 0.08e6, (bounded, unbounded)


def test_a_long_run_keeps_its_newest_samples_and_whole_run_statistics(tmp_path):
    io = LocalIO(ROBOT, x0=REF.state(0.0), dt_plant=1e-3, log_size=400)
    loop = oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=0.01)
    res = run(loop, io, 100.0, 3.0, reference=REF, keep=1.0, record=tmp_path / "rec.csv")
    rt = res.realtime
    assert rt.windowed and rt.samples == 300 and rt.jitter.size == 100 and res.trajectory.t[0] == pytest.approx(2.0)
    assert res.trajectory.x.shape == (101, 6) and np.all(np.diff(res.trajectory.t) > 0)
    s = rt.summary()
    assert s["samples"] == 300 and s["samples kept in the result (the newest)"] == 100 and s["record"]["rows"] == 300
    rows = np.genfromtxt(tmp_path / "rec.csv", delimiter=",", skip_header=1, usecols=range(16))
    assert rows.shape == (300, 16)
    np.testing.assert_allclose(rows[-100:, 0], res.trajectory.t[:-1], atol=1e-12)
    np.testing.assert_allclose(rows[-100:, 1:7], res.trajectory.x[:-1], atol=0, rtol=0)
    assert rt.plant_rmse < 2e-3 and np.isfinite(rt.measured_rmse)


def test_the_streamed_record_is_the_results_csv_when_every_sample_is_kept(tmp_path):
    io = LocalIO(ROBOT, x0=REF.state(0.0), dt_plant=1e-3)
    res = run(oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=0.02), io, 50.0, 1.0, reference=REF, record=tmp_path / "rec.csv")
    res.to_csv(tmp_path / "res.csv")
    a = np.genfromtxt(tmp_path / "rec.csv", delimiter=",", skip_header=1, usecols=range(16))
    b = np.genfromtxt(tmp_path / "res.csv", delimiter=",", skip_header=1, usecols=range(16))
    np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-15)
    assert (tmp_path / "rec.csv").read_text().splitlines()[0] == (tmp_path / "res.csv").read_text().splitlines()[0]
    assert abs(res.realtime.measured_rmse - res.position_rmse) < 1e-12


def test_histogram_percentiles_are_within_their_stated_accuracy():
    rng = np.random.default_rng(3)
    for data in (rng.lognormal(-8, 1.0, 20_000), rng.uniform(1e-4, 2e-3, 5_000), np.r_[rng.exponential(1e-4, 999), 0.2]):
        q = Quantiles()
        for v in data:
            q.add(v)
        for pct in (50, 99):
            exact = float(np.percentile(data, pct))
            assert abs(q.quantile(pct) - exact) <= 0.012 * exact + 1e-12, (pct, q.quantile(pct), exact)
        assert q.max == data.max()


def test_kill_9_of_run_leaves_the_streamed_samples_and_the_earlier_result(tmp_path):
    from .test_realtime_link import Server

    srv = Server()
    out = tmp_path / "rt"
    try:
        argv = [sys.executable, "-m", "omnictrl", "run", "--connect", srv.url, "--controller", "velocity", "--rate", "100", "--out", str(out)]
        first = subprocess.run([*argv, "--T", "1"], capture_output=True, text=True, timeout=180, env=ENV)
        assert first.returncode == 0, first.stderr
        before = {f: (out / f).read_bytes() for f in ("summary.json", "closed_loop.csv")}
        proc = subprocess.Popen([*argv, "--T", "30"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV)
        partial = out / "closed_loop.partial.csv"
        end = time.monotonic() + 120
        while time.monotonic() < end and not (partial.exists() and len(partial.read_text().splitlines()) > 250):
            time.sleep(0.2)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        srv.stop()
    rows = partial.read_text().splitlines()
    assert len(rows) > 250 and rows[0].startswith("t[s],X[m]")
    assert all(len(r.split(",")) == len(rows[0].split(",")) for r in rows[1:-1])  # whole rows up to the last flush
    assert {f: (out / f).read_bytes() for f in before} == before  # the earlier run is intact
    # The next run keeps the killed run's record aside instead of overwriting it.
    srv = Server()
    try:
        again = subprocess.run([*argv[:5], srv.url, *argv[6:], "--T", "0.5"], capture_output=True, text=True, timeout=180, env=ENV)
    finally:
        srv.stop()
    assert again.returncode == 0 and "was left by a run that did not finish" in again.stderr, again.stderr
    kept = list(out.glob("closed_loop.killed-*.csv"))
    assert len(kept) == 1 and kept[0].read_text().splitlines() == rows


def test_a_first_packet_with_an_absurd_sequence_number_is_refused():
    r = P.Receiver(peer=None, kinds=(P.HELLO,))
    now = time.monotonic()
    assert r.accept(P.encode_hello(2**64 - 1, now), ("127.0.0.1", 1), now) is None and r.dropped["bad_sequence"] == 1
    assert r.accept(P.encode_hello(1, now), ("127.0.0.1", 1), now) is not None  # the peer is not locked out


def test_a_link_slower_than_max_age_says_so_at_start_up():
    """Every measurement dropped as stale said "is the plant running?" (found trying it)."""
    srv = PlantServer(oc.RigidPlant(ROBOT), rate_hz=100.0, delay=0.15, max_age=0.3)
    port = srv.open()
    th = _serve(srv, [], duration=10.0)
    try:
        with UDPIO("127.0.0.1", port, x0=REF.state(0.0)) as io, pytest.raises(SolverFailed, match=r"dropped \(.*stale \d+.*raise --max-age"):
            run(oc.VelocityLoop(ROBOT, oc.PIGains(0.2, 2.5), dt=0.02), io, 50.0, 1.0, reference=REF, startup_timeout=1.5)
    finally:
        srv.stop()
        th.join(10)
        srv.close()


def test_a_controller_set_up_for_an_hour_tabulates_its_reference_a_chunk_at_a_time():
    """The reference window tabulated the whole run at once (an hour at 200 Hz: the velocity
    loop's run process took 451 MB at start against 188 MB for the NMPC at 20 Hz). Now a chunk
    at a time, with the same values as the whole table."""
    from omnictrl.controller import ReferenceWindow

    w = ReferenceWindow(ROBOT, REF, 0.005, 20, 60.0)
    X, U = w.tables(int(round(60.0 / 0.005)) + 21)
    for k in (0, 1, 4095, 4096, 4097, 8191, 11999):
        a, b = w.at(k * 0.005)
        assert np.array_equal(a, X[k : k + 21]) and np.array_equal(b, U[k : k + 20]), k
    tracemalloc.start()
    try:
        hour = ReferenceWindow(ROBOT, REF, 0.005, 20, 3600.0)
        for k in (0, 300_000, 719_000):
            hour.at(k * 0.005)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 10e6, peak
