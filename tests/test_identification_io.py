"""Identification's inputs and outputs under stress (issue 21): ragged CSV rows, time columns in
another unit, gaps in the time stamps, absurd magnitudes, solves that overflow, Ctrl-C after a
solve, and ``kill -9`` while the results are written. Short logs (2 s at 100 Hz) on the rigid
plant keep every identification here to about a second."""

from __future__ import annotations

import functools
import hashlib
import importlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import omnictrl as oc
from omnictrl import fileio
from omnictrl._interrupt import interruptible
from omnictrl.cli import main
from omnictrl.errors import SolverFailed
from omnictrl.identification import Log, identify, record
from omnictrl.plants import RigidPlant

from .conftest import one_line_error

TRUTH = oc.RobotParams(friction=0.02)
PRIOR = TRUTH.scaled(mass=1.2, Iz=0.8, J=1.3, friction=0.01)
identify_module = importlib.import_module("omnictrl.identification.identify")  # the module (its function shadows it)
result_module = importlib.import_module("omnictrl.identification.result")  # Identification.write's module
ENV = os.environ | {"MPLBACKEND": "Agg"}


def _sines(T: float = 2.0, dt: float = 0.01, amp: float = 0.25) -> np.ndarray:
    t = np.arange(int(round(T / dt))) * dt
    return amp * np.sin(2 * np.pi * np.array([0.7, 1.1, 1.7]) * t[:, None] + np.array([0.0, 1.0, 2.0]))


@functools.cache
def _log(noise: bool = False) -> Log:
    """2 s of three sines on the rigid plant: every channel, noise-free (or with sensor noise)."""
    kw = {"noise": {"wheel_angles": 1e-3, "wheel_speeds": 1e-2, "gyro": 1e-3, "pose": 1e-3}, "seed": 1} if noise else {}
    return record(RigidPlant(TRUTH), _sines(), 0.01, name="sines", **kw)


def _variant(log: Log, *, t=None, tau=None, meta=None, channels=("wheel_angles", "wheel_speeds", "gyro", "pose")) -> Log:
    kw = {c: getattr(log, c) for c in ("wheel_speeds", "gyro", "pose") if c in channels}
    return Log(log.t if t is None else t, log.tau if tau is None else tau, log.wheel_angles, meta=log.meta if meta is None else meta, **kw)


def _undeclared(log: Log) -> dict:
    return {k: v for k, v in log.meta.items() if k != "dt"}


_one_line = one_line_error


# ------------------------------------------------------------------------------ CSV rows
@pytest.mark.parametrize("change, cells", [("extra", 15), ("missing", 13)], ids=["a cell too many", "a cell missing"])
def test_from_csv_refuses_a_ragged_row_naming_its_line_and_the_count(tmp_path, change, cells):
    _log(True).to_csv(tmp_path / "log.csv")
    lines = (tmp_path / "log.csv").read_text().splitlines()
    assert lines[0].startswith("# omnictrl log") and lines[1].count(",") == 13  # 14 columns, data from line 3
    # Line 9 is data row 6; a blank line before it is skipped and does not shift the count.
    lines[8] = lines[8] + ",0.5" if change == "extra" else lines[8].rsplit(",", 1)[0]
    lines.insert(5, "")
    (tmp_path / "bad.csv").write_text("\n".join(lines) + "\n")
    _one_line(lambda: Log.from_csv(tmp_path / "bad.csv"), "line 10 (data row 6)", f"{cells} cells", "must be 14 cells")


def test_from_csv_names_the_file_line_of_a_bad_cell_after_blank_lines(tmp_path):
    _log(True).to_csv(tmp_path / "log.csv")
    lines = (tmp_path / "log.csv").read_text().splitlines()
    lines.insert(4, "")
    lines[10] = lines[10].replace(lines[10].split(",")[1], "x", 1)  # data row 7, file line 11
    (tmp_path / "bad.csv").write_text("\n".join(lines) + "\n")
    _one_line(lambda: Log.from_csv(tmp_path / "bad.csv"), "column 'tau1[N m]' row 7 (line 11)")
    back = Log.from_csv(tmp_path / "log.csv")
    assert back.row_text(0) == "row 0 (line 3)" and back.meta["dt"] == 0.01  # the dt= of the comment line


# ------------------------------------------------------------------------------ time scale
@pytest.mark.parametrize("scale", [10.0, 0.1], ids=["tenths of s read as s", "10x too fine"])
def test_a_time_column_in_another_unit_is_refused(scale):
    log = _log(True)
    t = log.t * scale
    period = f"sample period (s) = {0.01 * scale:.4g}"
    # Declared dt (record's, or the '# omnictrl log dt=' line): measured against expected.
    _one_line(lambda: identify(PRIOR, _variant(log, t=t)), period, "the declared 0.01 s")
    # Nothing declared: the wheel speeds against the wheel angles' rate ...
    _one_line(lambda: identify(PRIOR, _variant(log, t=t, meta=_undeclared(log))), period, "about 0.01 s", "wheel speeds")
    # ... the gyro against the pose's heading ...
    _one_line(lambda: identify(PRIOR, _variant(log, t=t, meta=_undeclared(log), channels=("gyro", "pose"))), period, "about 0.01 s",
              "the gyro")
    # ... and the gyro against the yaw rate of the wheel angles (the wheel layout is known).
    _one_line(lambda: identify(PRIOR, _variant(log, t=t, meta=_undeclared(log), channels=("gyro",))), period, "about 0.01 s",
              "yaw rate of the wheel angles")


def test_the_time_scale_checks_pass_real_sensor_logs():
    """No false alarm: quantised encoders, a noisy gyro, a 10 Hz pose fix with latency, a slow log."""
    sensors = [oc.Encoders(2048), oc.Gyro(), oc.PoseFix(rate=10.0, latency=0.05)]
    for amp in (0.25, 0.03):
        log = record(RigidPlant(TRUTH), _sines(amp=amp), 0.01, sensors, seed=3)
        log.check_timing()
        identify_module._check_log(_variant(log, meta=_undeclared(log), channels=("gyro", "pose")), PRIOR, "logs[0]")
    _log(True).check_timing()


def test_from_csv_dt_declares_the_period(tmp_path):
    log = _log(True)
    _variant(log, t=log.t * 10, meta=_undeclared(log), channels=()).to_csv(tmp_path / "tenths.csv")
    plain = Log.from_csv(tmp_path / "tenths.csv")
    assert "dt" not in plain.meta  # nothing declared, and no channel that sees the time scale
    _one_line(lambda: identify(PRIOR, Log.from_csv(tmp_path / "tenths.csv", dt=0.01)), "sample period (s) = 0.1", "declared 0.01 s")
    _one_line(lambda: Log.from_csv(tmp_path / "tenths.csv", dt=0), "dt")


# ------------------------------------------------------------------------------ gaps
def test_a_log_with_a_gap_is_split_there_and_identifies_as_the_intact_one(tmp_path):
    """A 1 s logger drop-out (before: every RK4 interval split as finely as the gap needed, the
    solve ran into its time limit). Now the log is split at the gap: no step spans it, the part
    after it starts from its own fitted state, and the noise-free log still gives the truth."""
    log = _log()
    t = log.t.copy()
    t[121:] += 1.0
    gap = _variant(log, t=t, meta=log.meta | {"name": "gap"})
    assert gap.gaps() == [(120, pytest.approx(1.2), pytest.approx(1.01))]
    ident = identify(PRIOR, gap, method="multiple-shooting")
    assert ident.converged, ident.message
    for nm in ("m", "Iz", "J", "friction"):
        assert ident.values[nm] == pytest.approx(getattr(TRUTH, nm), rel=1e-6), nm
    assert ident.gaps == [{"log": "gap", "use": "estimation", "row": 120, "t [s]": pytest.approx(1.2), "gap [s]": pytest.approx(1.01)}]
    assert "1 gap in the time stamps" in ident.message and 121 in ident.predictions[0]["starts"]
    ident.write(tmp_path, figures=False)
    assert "Gaps in the time stamps" in (tmp_path / "report.md").read_text()
    assert json.loads((tmp_path / "summary.json").read_text())["gaps"][0]["row"] == 120
    # The same with simulation error: each gap-free stretch from one initial state.
    sim = identify(PRIOR, gap, method="simulation-error")
    assert sim.converged and sorted(sim.predictions[0]["starts"]) == [0, 121]
    # And with prediction error, on the log with its sensor noise: no window spans the gap, one
    # starts right after it, and the smoother restarts there (before, it carried the motion
    # across the gap: 1.5 cm/s off after it, and m, Iz, J 6-7 std off).
    noisy = _log(True)
    pem = identify(PRIOR, _variant(noisy, t=t, meta=noisy.meta | {"name": "gap"}), horizon=0.5, folds=1)
    assert pem.converged and "1 gap(s) in the time stamps: no window spans one" in pem.message
    assert 121 in pem.predictions[0]["starts"] and all(not (a < 121 < a + 51) for a in pem.predictions[0]["starts"])
    for nm in ("m", "Iz", "J", "friction"):
        assert abs(pem.values[nm] - getattr(TRUTH, nm)) <= 3 * pem.std[nm], nm


def test_segments_never_cross_a_break():
    from omnictrl.identification._nlp import segments

    assert segments(10, 4) == [(0, 4), (4, 6)]
    assert segments(12, 4, [3]) == [(0, 3), (3, 4), (7, 5)]
    assert segments(10, None, [3, 4]) == [(0, 3), (3, 1), (4, 6)]


# ------------------------------------------------------------------------------ magnitudes
def test_absurd_torques_and_wheel_angle_jumps_are_refused_naming_column_and_row():
    log = _log()
    _one_line(lambda: identify(PRIOR, _variant(log, tau=log.tau * 1e6)), "column tau2 row 0 = 210368 N m", "100x the robot's torque limit")
    th = log.wheel_angles.copy()
    th[57:, 1] += 2 * np.pi * 32  # a 16-bit counter of a 2048-count encoder that wrapped
    jump = Log(log.t, log.tau, th, meta=log.meta)
    _one_line(lambda: identify(PRIOR, jump), "column theta2 row 56", "wrapped")


def test_a_prediction_that_overflows_is_a_clear_error_not_a_linalg_crash():
    """Torques a robot with (absurdly) large limits may give, on a prior that cannot carry them:
    the RK4 prediction overflows. Before: ``LinAlgError: SVD did not converge`` and a LAPACK
    line on stderr."""
    log = _log()
    big = PRIOR.replace(limits=oc.Limits(tau_max=1e9, omega_max=1e9))
    _one_line(lambda: identify(big, _variant(log, tau=log.tau * 1e6)), "not finite", "units", error=SolverFailed)


def test_a_linear_algebra_failure_is_a_clear_error(monkeypatch):
    def broken(*args, **kwargs):
        raise np.linalg.LinAlgError("SVD did not converge in Linear Least Squares")

    monkeypatch.setattr(identify_module.np.linalg, "eigh", broken)
    _one_line(lambda: identify(PRIOR, _log()), "linear algebra on the fit failed", "SVD did not converge", error=SolverFailed)


# ------------------------------------------------------------------------------ Ctrl-C
def _interrupt_on_call(monkeypatch, n: int) -> None:
    real = identify_module._solve
    calls = []

    def solve(*args, **kwargs):
        calls.append(1)
        if len(calls) == n:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(identify_module, "_solve", solve)


def test_ctrl_c_after_the_first_solve_saves_it_marked_partial(tmp_path, monkeypatch, capsys):
    _log(True).to_csv(tmp_path / "log.csv")
    _interrupt_on_call(monkeypatch, 2)
    out = tmp_path / "out"
    assert main(["identify", str(tmp_path / "log.csv"), "--method", "multiple-shooting", "--noise", "estimate", "--out", str(out)]) == 130
    err = capsys.readouterr().err
    text = "interrupted: partial result of solve 1 of up to 5"
    assert text in err and "saved in" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"].startswith(text) and summary["status"] == "converged" and summary["solves"] == 1
    assert text in (out / "report.md").read_text() and f"# {text}" in (out / "robot.toml").read_text()
    assert oc.RobotParams.from_toml(out / "robot.toml").m == pytest.approx(summary["values"]["m"])
    # In the API: an IdentificationInterrupted (a KeyboardInterrupt) carrying the partial result.
    _interrupt_on_call(monkeypatch, 2)
    with pytest.raises(KeyboardInterrupt) as info:
        identify(PRIOR, _log(True), validate=_log(True), method="multiple-shooting")
    assert info.value.partial.interrupted.startswith("interrupted: partial result of solve 1 of 3")


def test_ctrl_c_during_the_prediction_error_fits_saves_the_last_finished_one(tmp_path, monkeypatch, capsys):
    from omnictrl.identification import _pem_run

    real, calls = _pem_run._fit_all, []

    def fit_all(*args, **kwargs):
        calls.append(1)
        if len(calls) == stop_at[0]:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(_pem_run, "_fit_all", fit_all)
    _log(True).to_csv(tmp_path / "log.csv")
    out = tmp_path / "out"
    # The second fit (a fold of the first horizon's cross-validation): the first horizon's fit
    # on all the windows is the partial result.
    stop_at = [2]
    assert main(["identify", str(tmp_path / "log.csv"), "--noise", "estimate", "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert "interrupted: partial result after 1 fit(s): the cross-validation cut short (horizon 0.5 s fitted" in err and "saved in" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"].startswith("interrupted: partial result after 1 fit(s)") and summary["horizon [s]"] == 0.5
    assert oc.RobotParams.from_toml(out / "robot.toml").m == pytest.approx(summary["values"]["m"])
    # Ctrl-C in the very first fit: nothing to give.
    calls.clear()
    stop_at = [1]
    with pytest.raises(KeyboardInterrupt) as info:
        identify(PRIOR, _log(True))
    assert not hasattr(info.value, "partial")
    # In the re-weighting, with a validation log: the fit before it, and no validation.
    calls.clear()
    stop_at = [2]  # one horizon, no cross-validation: the second fit is the first re-weighted one
    with pytest.raises(KeyboardInterrupt) as info:
        identify(PRIOR, _log(True), noise="estimate", validate=_log(True), horizon=0.5, folds=1)
    part = info.value.partial
    assert "no re-weighting by the estimated noise, no validation" in part.interrupted and part.fit["validation"] == []
    assert part.noise == "declared" and part.converged


def test_ctrl_c_before_any_solve_finished_says_nothing_was_saved_and_removes_the_new_folder(tmp_path, monkeypatch, capsys):
    _log(True).to_csv(tmp_path / "log.csv")
    _interrupt_on_call(monkeypatch, 1)
    out = tmp_path / "new" / "out"
    assert main(["identify", str(tmp_path / "log.csv"), "--method", "multiple-shooting", "--out", str(out)]) == 130
    assert "interrupted before a result was complete: nothing saved" in capsys.readouterr().err
    assert not out.exists() and (tmp_path / "new").is_dir()


def test_ctrl_c_while_writing_leaves_the_earlier_run(tmp_path, monkeypatch, capsys):
    _log(True).to_csv(tmp_path / "log.csv")
    out = tmp_path / "out"
    identify(PRIOR, _log(True)).write(out, figures=False)
    before = _digest(out)

    def stopped(path, obj):
        raise KeyboardInterrupt

    monkeypatch.setattr(result_module, "write_json", stopped)
    assert main(["identify", str(tmp_path / "log.csv"), "--out", str(out)]) == 130
    assert "interrupted while writing the results: nothing saved" in capsys.readouterr().err
    assert _digest(out) == before and sorted(p.name for p in tmp_path.iterdir()) == ["log.csv", "out"]


def test_a_signal_casadi_swallows_is_raised_again():
    """CasADi ends a solve interrupted by Ctrl-C as a failed one (NonIpopt_Exception_Thrown) and
    returns normally; inside the identification it comes out as KeyboardInterrupt."""

    class Objective(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.calls = 0
            self.construct("objective", {"enable_fd": True})

        def get_n_in(self):
            return 1

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(2)

        def eval(self, arg):
            self.calls += 1
            if self.calls == 3:
                os.kill(os.getpid(), signal.SIGINT)
            return [(arg[0][0] - 1) ** 2 + (arg[0][1] - 2) ** 2]

    f = Objective()
    x = ca.MX.sym("x", 2)
    solver = ca.nlpsol("toy", "ipopt", {"x": x, "f": f(x)}, {"ipopt.print_level": 0, "print_time": 0,
                                                             "ipopt.hessian_approximation": "limited-memory"})
    solver(x0=[0, 0])
    assert not solver.stats()["success"]  # swallowed: a "failed" solve
    f.calls = 0
    with pytest.raises(KeyboardInterrupt), interruptible():
        solver(x0=[0, 0])
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


# ------------------------------------------------------------------------------ kill -9
def _digest(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_kill_9_while_writing_leaves_the_earlier_run_or_the_new_one(tmp_path):
    """Before: the folder was left with a 0-byte temporary PNG, the earlier robot.toml,
    report.md and summary.json gone."""
    _log(True).to_csv(tmp_path / "log.csv")
    out = tmp_path / "out"
    identify(PRIOR, _log(True)).write(out)  # the earlier, complete run
    (out / "notes.txt").write_text("mine")  # and the user's own files
    (out / "logs").mkdir()
    (out / "logs" / "a.csv").write_text("1,2\n")
    before = _digest(out)
    proc = subprocess.Popen([sys.executable, "-m", "omnictrl", "identify", str(tmp_path / "log.csv"), "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV)
    try:
        # Kill it as soon as it starts writing: a temporary folder beside --out appears (or,
        # writing in place, the earlier robot.toml goes).
        while proc.poll() is None:
            if any(p.name.startswith(".out.omnictrl-tmp-") for p in tmp_path.iterdir()) or not (out / "robot.toml").exists():
                proc.send_signal(signal.SIGKILL)
                break
            time.sleep(0.002)
    finally:
        proc.wait(timeout=300)
    now = _digest(out)
    if now != before:  # then it must be the complete new run
        assert {"robot.toml", "report.md", "summary.json", "notes.txt", "logs/a.csv"} <= set(now), sorted(now)
        json.loads((out / "summary.json").read_text())
    assert (out / "notes.txt").read_text() == "mine" and (out / "logs" / "a.csv").read_text() == "1,2\n"
    leftovers = [p for p in tmp_path.iterdir() if p.name.startswith(".out.")]
    assert all(p.name.startswith(".out.omnictrl-tmp-") for p in leftovers), leftovers
    # The next run removes the leftover (its process ended, its marker is there) and swaps in.
    assert main(["identify", str(tmp_path / "log.csv"), "--out", str(out)]) == 0
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.")]
    assert (out / "notes.txt").read_text() == "mine" and (out / "logs" / "a.csv").read_text() == "1,2\n"
    assert not (out / fileio.TEMP_MARKER).exists()


# ------------------------------------------------------------------------------ replaced_dir
def _owned(name: str) -> bool:
    return name in ("result.txt", "done.txt")


def _write(folder: Path, text: str) -> None:
    fileio.write_text(folder / "result.txt", text)
    fileio.write_text(folder / "done.txt", text)


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2 exchange", "two renames"])
def test_replaced_dir_swaps_keeps_other_files_and_rolls_back(tmp_path, monkeypatch, exchange):
    if not exchange:
        monkeypatch.setattr(fileio, "_exchange", lambda a, b: False)
    out = tmp_path / "out"
    with fileio.replaced_dir(out, owned=_owned, last="done.txt") as d:
        assert d.parent == tmp_path and d.name.startswith(".out.omnictrl-tmp-") and (d / fileio.TEMP_MARKER).is_file()
        _write(d, "one")
    assert sorted(p.name for p in out.iterdir()) == ["done.txt", "result.txt"]
    (out / "mine.txt").write_text("mine")
    (out / "old.txt").write_text("x")
    with fileio.replaced_dir(out, owned=lambda n: _owned(n) or n == "old.txt", last="done.txt") as d:
        fileio.write_text(d / "result.txt", "two")
        assert (out / "result.txt").read_text() == "one"  # the earlier run stays until the end
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt", "result.txt"]
    assert (out / "result.txt").read_text() == "two" and (out / "mine.txt").read_text() == "mine"
    with pytest.raises(RuntimeError), fileio.replaced_dir(out, owned=_owned) as d:
        _write(d, "three")
        raise RuntimeError("writer failed")
    assert (out / "result.txt").read_text() == "two" and sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_replaced_dir_removes_only_leftovers_that_are_provably_its_own(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True).stdout.strip()
    mine = tmp_path / f".out.omnictrl-tmp-{dead}-abc"
    unmarked = tmp_path / f".out.omnictrl-tmp-{dead}-def"
    alive = tmp_path / f".out.omnictrl-tmp-{os.getppid()}-ghi"
    other = tmp_path / ".out.something-else"
    # Killed between making its folder and marking it: empty, so nothing is lost removing it
    # (a kill -9 test met it: the leftover stayed for good).
    empty = tmp_path / f".out.omnictrl-tmp-{dead}-jkl"
    empty.mkdir()
    for p in (mine, unmarked, alive, other):
        p.mkdir()
        (p / "x").write_text("x")
    for p in (mine, alive, other):
        (p / fileio.TEMP_MARKER).write_text("omnictrl")
    with fileio.replaced_dir(out, owned=_owned) as d:
        _write(d, "one")
    assert not mine.exists() and unmarked.exists() and alive.exists() and other.exists() and not empty.exists()


def test_replaced_dir_writes_the_working_folder_in_place(tmp_path, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()
    (out / "result.txt").write_text("old")
    (out / "done.txt").write_text("old")
    (out / "mine.txt").write_text("mine")
    monkeypatch.chdir(out)
    with fileio.replaced_dir(".", owned=_owned, last="done.txt") as d:
        assert d == out and not (out / "done.txt").exists() and not (out / "result.txt").exists()  # the earlier run first
        _write(d, "new")
    assert sorted(p.name for p in out.iterdir()) == ["done.txt", "mine.txt", "result.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_log_that_identifies_nothing_exits_3(tmp_path, capsys):
    """A 4-row log 'converged' with every parameter not identified and exited 0 (found trying it
    as a user): the result is written, and the exit status says it is not usable."""
    from omnictrl.identification import record
    from omnictrl.plants import RigidPlant

    log = record(RigidPlant(oc.RobotParams()), 0.2 * np.ones((4, 3)), 0.01)
    log.to_csv(tmp_path / "short.csv")
    assert main(["identify", str(tmp_path / "short.csv"), "--method", "multiple-shooting", "--out", str(tmp_path / "out")]) == 3
    err = capsys.readouterr().err
    assert "none of m, Iz, J, friction could be identified" in err and (tmp_path / "out" / "robot.toml").is_file()
    # The default method needs two windows of its shortest horizon: a one-line error, exit 2.
    assert main(["identify", str(tmp_path / "short.csv"), "--out", str(tmp_path / "out2")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "duration (s) = 0.04" in err[0] and "method='multiple-shooting'" in err[0]
