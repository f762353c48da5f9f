"""Two real processes over real loopback sockets: ``omnictrl serve-plant`` and ``omnictrl run``.

Every address is 127.0.0.1; the server picks a free port (``--port 0``) and prints it. The
checks are on numbers (tracking against the simulation of the same plant, sequence gaps
under loss, the watchdog's stop, zero torques), not on how fast the machine is.
"""

from __future__ import annotations

import json
import os
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.tuning import design_pi

ENV = os.environ | {"MPLBACKEND": "Agg", "PYTHONUNBUFFERED": "1"}
ROBOT = oc.OmniRobot(oc.RobotParams())
REF = oc.Lemniscate()


def _omnictrl(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "omnictrl", *args], env=ENV, text=True, **kw)


def _wait_line(proc: subprocess.Popen, pattern: str, timeout: float = 60.0) -> re.Match:
    """The first stdout line of ``proc`` matching ``pattern`` (read with a bounded wait)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        r, _, _ = select.select([proc.stdout], [], [], 0.5)
        if r:
            line = proc.stdout.readline()
            m = re.search(pattern, line)
            if m:
                return m
            if not line and proc.poll() is not None:
                break
    raise AssertionError(f"no line matching {pattern!r} from {proc.args} (exit {proc.poll()})")


def _wait_samples(out: Path, n: int, timeout: float = 60.0) -> None:
    """Until ``run``'s streamed record in ``out`` holds ``n`` sample rows (flushed once a second)."""
    partial = out / "closed_loop.partial.csv"
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if partial.exists() and len(partial.read_text().splitlines()) > n:
            return
        time.sleep(0.05)
    raise AssertionError(f"no {n} samples in {partial} within {timeout:g} s")


class Server:
    def __init__(self, *args: str) -> None:
        self.proc = _omnictrl("serve-plant", "--port", "0", "--duration", "120", *args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        m = _wait_line(self.proc, r"\((\d+) wheels, torque limit [\d.]+ N m\) on udp://127\.0\.0\.1:(\d+) .*stops after 120 s")
        self.wheels, self.port = int(m.group(1)), int(m.group(2))
        self.url = f"udp://127.0.0.1:{self.port}"

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self.proc.stdout.close()
        self.proc.stderr.close()


@pytest.fixture
def server(request):
    s = Server(*getattr(request, "param", ()))
    yield s
    s.stop()


def _run(server: Server, out: Path, *args: str, timeout: float = 180.0) -> subprocess.CompletedProcess:
    argv = [sys.executable, "-m", "omnictrl", "run", "--connect", server.url, "--out", str(out), *args]
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout, env=ENV)


def _check_tracks(out: Path, rate: float, T: float, *, rmse: float, du_rms: float) -> oc.ClosedLoopResult:
    """The run tracked and its numbers are those of the same plant and controller.

    Timing on a shared machine moves the numbers (a measurement 20 ms late is 9 mm behind on
    this lemniscate), so the bounds on tracking and on the torques against the simulation are
    loose; the plant's record is checked exactly: every step it reports is the rigid model's
    step under the torque it reports, and every state the controller used is one of them.
    """
    res = oc.ClosedLoopResult.from_npz(out / "result.npz")
    rt = json.loads((out / "summary.json").read_text())["realtime"]
    sim = oc.closed_loop(ROBOT, oc.VelocityLoop(ROBOT, design_pi(ROBOT, 20.0, 60.0), dt=1 / rate), REF, T)
    assert rt["outcome"] == "completed" and len(res.status) == round(T * rate)
    # The same time base and reference as the simulation; the plant tracks it.
    np.testing.assert_allclose(res.reference, sim.reference, atol=1e-12)
    plant_rmse = rt["plant position RMSE at the samples [m]"]
    assert plant_rmse < rmse and res.position_rmse < 2 * rmse, (plant_rmse, res.position_rmse)
    # The torques against the simulation's, sample by sample (fractions of the limit).
    du = np.abs(res.commanded - sim.commanded) / ROBOT.params.limits.tau_max
    assert np.sqrt(np.mean(du**2)) < du_rms, (du.max(), np.sqrt(np.mean(du**2)))
    # The plant's record: on its 2 ms grid; each single step is the rigid model's under the
    # reported torque (float64 all the way through the packets).
    fine, plant = res.fine, oc.RigidPlant(ROBOT)
    dt = np.diff(fine.t)
    assert np.allclose(dt / 0.002, np.round(dt / 0.002), atol=1e-6) and np.min(dt) > 0
    single = np.flatnonzero(np.abs(dt - 0.002) < 1e-9)
    assert single.size > 0.5 * dt.size
    for i in single[:: max(1, single.size // 200)]:
        plant.reset(fine.x[i])
        plant.step(fine.u[i], 0.002)
        np.testing.assert_allclose(plant.state, fine.x[i + 1], rtol=0, atol=1e-9)
    used = {tuple(x) for x in fine.x}
    assert all(tuple(x) in used for x in res.trajectory.x[:-1])
    assert rt["last torques [N m]"] == [0.0, 0.0, 0.0]
    return res


def test_two_processes_track_like_the_simulation(server, tmp_path):
    out = tmp_path / "run"
    p = _run(server, out, "--controller", "velocity", "--rate", "20", "--T", "3")
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr and "position RMSE" in p.stdout
    # Measured here: RMSE 7.4 um (the simulation 7.6 um), torques within 1e-4 N m of it on an
    # idle machine; under load (measurements up to 22 ms late) plant RMSE 0.28 mm, torques
    # within 8.6 % of the limit (RMS 1.6 %).
    _check_tracks(out, 20.0, 3.0, rmse=5e-3, du_rms=0.1)
    for f in ("closed_loop.png", "timing.png", "closed_loop.csv", "timing.npz"):
        assert (out / f).stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["realtime"]["dropped packets total"] == 0 and summary["realtime"]["measurements missing (sequence gaps)"] == 0


@pytest.mark.parametrize("server", [("--loss", "0.05", "--delay", "2ms", "--seed", "3")], indirect=True)
def test_tracks_with_loss_and_delay(server, tmp_path):
    out = tmp_path / "lossy"
    p = _run(server, out, "--controller", "velocity", "--rate", "20", "--T", "3")
    assert p.returncode == 0, p.stderr
    # Measured here: RMSE 2.3 mm; a lost command holds the last torque for another period,
    # so the torques differ from the simulation's by up to 0.13 N m (RMS 0.03 N m).
    _check_tracks(out, 20.0, 3.0, rmse=0.02, du_rms=0.2)
    rt = json.loads((out / "summary.json").read_text())["realtime"]
    # About 5 % of ~1500 measurements lost on the way: seen as gaps in the sequence.
    assert 20 <= rt["measurements missing (sequence gaps)"] <= 200, rt
    assert rt["measurement age [ms]"]["p50"] >= 2.0  # the 2 ms delay is in every measurement


def test_killing_the_plant_trips_the_watchdog(server, tmp_path):
    out = tmp_path / "killed"
    run = _omnictrl("run", "--connect", server.url, "--controller", "velocity", "--rate", "20", "--T", "60", "--watchdog", "3",
                    "--out", str(out), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        _wait_line(server.proc, r"client 127\.0\.0\.1:\d+ connected")
        _wait_samples(out, 5)  # the loop is running (its streamed record has rows)
        server.proc.kill()
        server.proc.wait(10)
        _, err = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait(10)
    assert run.returncode == 3, err
    assert "Traceback" not in err and "watchdog" in err
    summary = json.loads((out / "summary.json").read_text())
    rt = summary["realtime"]
    assert rt["outcome"] == "watchdog" and rt["last torques [N m]"] == [0.0, 0.0, 0.0]
    res = oc.ClosedLoopResult.from_npz(out / "result.npz")
    assert res.status[-1] == "stop" and np.array_equal(res.trajectory.u[-1], np.zeros(3))
    timing = np.load(out / "timing.npz")
    fresh, tracked = timing["fresh"], timing["tracked"]
    assert len(fresh) - 1 - np.flatnonzero(fresh)[-1] <= 3 + 1  # stopped within k (+ the check's sample)
    assert len(res.status) < 60 * 20
    # The headline is over the states with a new measurement, not the held ones after the
    # plant died (each a period further from the reference); the plant's own error up to its end.
    pe = res.position_error
    assert not tracked[-1] and np.array_equal(tracked[:-1], fresh)
    assert summary["position RMSE [m]"] == pytest.approx(np.sqrt(np.mean(pe[tracked] ** 2)), rel=1e-9)
    assert summary["position max error [m]"] == pytest.approx(pe[tracked].max(), rel=1e-9)
    assert pe[~tracked].max() > pe[tracked].max()
    assert rt["plant position RMSE at the samples [m]"] < 5e-3 and rt["last new measurement at [s]"] < rt["stop time [s]"]


def test_ctrl_c_of_run_exits_cleanly_with_its_result(server, tmp_path):
    out = tmp_path / "interrupted"
    run = _omnictrl("run", "--connect", server.url, "--controller", "velocity", "--rate", "20", "--T", "60",
                    "--out", str(out), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        _wait_line(server.proc, r"client 127\.0\.0\.1:\d+ connected")
        _wait_samples(out, 5)  # the loop is running (its streamed record has rows)
        run.send_signal(signal.SIGINT)
        _, err = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait(10)
    assert run.returncode in (0, 130), err
    assert "Traceback" not in err and "interrupted" in err
    rt = json.loads((out / "summary.json").read_text())["realtime"]
    assert rt["outcome"] == "interrupted" and rt["last torques [N m]"] == [0.0, 0.0, 0.0]
    res = oc.ClosedLoopResult.from_npz(out / "result.npz")
    assert 0 < len(res.status) < 60 * 20
    # The end state, if held (Ctrl-C in the sleep), is left out of the metrics.
    tracked = np.load(out / "timing.npz")["tracked"]
    pe = res.position_error
    assert tracked.shape == (len(res.status) + 1,) and tracked[:-1].all()
    assert json.loads((out / "summary.json").read_text())["position RMSE [m]"] == pytest.approx(np.sqrt(np.mean(pe[tracked] ** 2)), rel=1e-9)
    # The server saw the client go: a bye after the zero torques.
    _wait_line(server.proc, r"ended \(bye\)", timeout=10)


def test_the_exported_c_controller_drives_the_plant(server, tmp_path):
    """``run --controller c``: the C-exported velocity loop over the link tracks like the Python
    one in simulation (skipped without a C compiler)."""
    from omnictrl import export
    from omnictrl.codegen import find_compiler

    if find_compiler()[0] is None and not os.environ.get("CI"):  # CI has one: there this fails instead
        pytest.skip(f"no C compiler: {find_compiler()[1]}")
    lib = tmp_path / "cvel"
    export.export_c(oc.VelocityLoop(ROBOT, design_pi(ROBOT, 20.0, 60.0), dt=0.05), lib)
    out = tmp_path / "c"
    # Options of the exported controller are its own; the rate is 1 / its period.
    for args, msg in ((["--rate", "10"], "--rate = 10.0: must be 20 Hz"), (["--rate", "20", "--bandwidth", "5"], "not read with --controller c")):
        p = _run(server, out, "--controller", "c", "--library", str(lib), *args)
        assert p.returncode == 2 and msg in p.stderr and not out.exists(), p.stderr
    p = _run(server, out, "--controller", "c", "--library", str(lib), "--rate", "20", "--T", "3")
    assert p.returncode == 0, p.stderr
    _check_tracks(out, 20.0, 3.0, rmse=5e-3, du_rms=0.1)
    assert json.loads((out / "summary.json").read_text())["run"]["controller"] == "C export of VelocityLoop"


@pytest.mark.parametrize("server", [("--four-wheel",)], indirect=True)
def test_a_wheel_count_mismatch_is_one_line_before_the_loop(server, tmp_path):
    """A 4-wheel plant and a 3-wheel controller: refused at the first measurement, nothing written."""
    assert server.wheels == 4
    out = tmp_path / "mismatch"
    p = _run(server, out, "--controller", "velocity", "--rate", "20", "--T", "2")
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().splitlines() == [
        "omnictrl run: error: the plant has 4 wheels, the controller 3: give both ends the same robot "
        "(--four-wheel or --params for serve-plant and for run, or the robot of the export)"
    ]
    assert not out.exists()
    # The plant got no command: its session ended with the bye.
    server.proc.send_signal(signal.SIGINT)
    rest = server.proc.communicate(timeout=10)[0]
    assert "ended (bye)" in rest and "1 session, " in rest and " 0 commands applied" in rest, rest
