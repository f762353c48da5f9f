"""Sweeps you can resume and trust: fingerprinted rows, refused foreign tables, retried failures,
torn lines dropped, typed rows, workers that die with their parent, a clean Ctrl-C."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import omnictrl as oc
from omnictrl.cli import main
from omnictrl.sweep import (
    COLUMNS,
    SweepMismatch,
    SweepTask,
    grid_points,
    monte_carlo_points,
    read_table,
    run_sweep,
)

TASK = SweepTask(T=0.2)
GRID = grid_points([10.0, 20.0, 40.0], [60.0], mass=1.2, Iz=1.2, friction=2e-3)
ROOT = Path(__file__).resolve().parents[1]


def _run(points, path, task=TASK, **kw):
    seen: list[int] = []
    rows = run_sweep(points, task, path, max_workers=1, progress=lambda k, n, r: seen.append(r["id"]), **kw)
    return rows, sorted(seen)


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """The uninterrupted table of GRID under TASK."""
    path = tmp_path_factory.mktemp("full") / "sweep.csv"
    _run(GRID, path)
    return path.read_text()


def test_another_sweep_in_the_folder_is_refused_unless_fresh(tmp_path, full):
    path = tmp_path / "sweep.csv"
    path.write_text(full)
    other = grid_points([80.0], [75.0], mass=1.2, Iz=1.2, friction=2e-3)
    with pytest.raises(SweepMismatch, match=r"point 0 changed: bandwidth 10.0 -> 80.0"):
        run_sweep(other, TASK, path, max_workers=1)
    _run(GRID, path)  # writes the task record beside the table
    with pytest.raises(SweepMismatch, match=r"task changed: T 0.2 -> 0.3"):
        run_sweep(GRID, SweepTask(T=0.3), path, max_workers=1)
    with pytest.raises(SweepMismatch, match="params.m 11.0 -> 12.0"):
        run_sweep(GRID, SweepTask(T=0.2, params=oc.RobotParams(m=12.0)), path, max_workers=1)
    assert path.read_text() == full  # refused: nothing touched
    rows, seen = _run(other, path, fresh=True)
    assert seen == [0] and [(r["bandwidth"], r["phase_margin"]) for r in rows] == [(80.0, 75.0)]
    assert len(path.read_text().splitlines()) == 2


def test_cli_refuses_another_sweep_with_one_line_and_fresh_replaces_it(tmp_path, capsys):
    base = ["sweep", "--phase-margin", "60", "--T", "0.2", "--workers", "1", "--out", str(tmp_path)]
    assert main(base + ["--bandwidth", "10"]) == 0
    capsys.readouterr()
    assert main(base + ["--bandwidth", "40"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "holds another sweep" in err and "--fresh" in err and "Traceback" not in err
    assert main(base + ["--bandwidth", "40", "--fresh"]) == 0
    assert [r["bandwidth"] for r in read_table(tmp_path / "sweep.csv")] == [40.0]


def test_monte_carlo_with_another_seed_or_T_reuses_nothing(tmp_path):
    path = tmp_path / "mc.csv"
    mc0 = monte_carlo_points(2, bandwidth=20.0, phase_margin=60.0, seed=0)
    mc1 = monte_carlo_points(2, bandwidth=20.0, phase_margin=60.0, seed=1)
    _run(mc0, path)
    with pytest.raises(SweepMismatch, match="point 0 changed: mass"):
        run_sweep(mc1, TASK, path, max_workers=1)
    with pytest.raises(SweepMismatch, match="T 0.2 -> 0.25"):
        run_sweep(mc0, SweepTask(T=0.25), path, max_workers=1)
    rows, seen = _run(mc1, path, fresh=True)
    assert seen == [0, 1] and [r["mass"] for r in rows] == [p.mass for p in mc1]
    rows, seen = _run(mc1, path)  # the same command again: everything reused
    assert seen == [] and len(rows) == 2


def test_failed_rows_are_retried(tmp_path, full):
    lines = full.splitlines(keepends=True)
    cols = lines[0].strip().split(",")
    bad = lines[2].strip().split(",")
    for k, c in enumerate(cols):
        if c in ("kp", "ki", "Ms", "rmse_position_m"):
            bad[k] = "nan"
    bad[cols.index("status")] = "error: RuntimeError: a transient failure"
    path = tmp_path / "sweep.csv"
    path.write_text("".join(lines[:2]) + ",".join(bad) + "\n" + "".join(lines[3:]))
    rows, seen = _run(GRID, path)
    assert seen == [1]
    assert [r["status"] for r in rows] == ["ok"] * 3 and path.read_text() == full


def test_torn_or_malformed_lines_are_dropped_and_recomputed(tmp_path, full):
    lines = full.splitlines(keepends=True)
    path = tmp_path / "sweep.csv"
    # a malformed complete line, then the last row cut mid-write (no newline)
    path.write_text(lines[0] + lines[1] + "1,20.0,60.0,1.2\n" + lines[3][: len(lines[3]) // 2])
    rows, seen = _run(GRID, path)
    assert seen == [1, 2]
    assert path.read_text() == full  # nothing spliced: exactly the uninterrupted table
    for line in path.read_text().splitlines():
        assert len(line.split(",")) == len(COLUMNS)


def test_rows_come_back_typed(tmp_path, full):
    path = tmp_path / "sweep.csv"
    path.write_text(full)
    rows, seen = _run(GRID, path)
    assert seen == []
    for rows_ in (rows, read_table(path)):
        r = rows_[0]
        assert type(r["id"]) is int and r["id"] == 0
        for c in ("bandwidth", "mass", "kp", "Ms", "rmse_position_m", "peak_torque_Nm", "min_gain_margin"):
            assert type(r[c]) is float and not math.isnan(r[c])
        assert r["status"] == "ok" and len(r["task_fingerprint"]) == 16
    # the progress row is typed too
    got = []
    run_sweep(GRID[:1], TASK, tmp_path / "one.csv", max_workers=1, progress=lambda k, n, r: got.append(r))
    assert type(got[0]["rmse_position_m"]) is float and type(got[0]["id"]) is int


def _children(pid: int) -> list[int]:
    kids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(d.name))
    return kids


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has exited (only its parent has not reaped it)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="uses /proc")
def test_pool_workers_exit_when_the_parent_is_killed(tmp_path):
    code = (
        "import sys\n"
        "from omnictrl.sweep import SweepTask, grid_points, run_sweep\n"
        "run_sweep(grid_points([10.0, 20.0], [60.0]), SweepTask(T=60.0), sys.argv[1], max_workers=2)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code, str(tmp_path / "s.csv")], cwd=ROOT)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while len(workers) < 2 and time.monotonic() < deadline and proc.poll() is None:
            workers = _children(proc.pid)
            time.sleep(0.2)
        assert len(workers) == 2, "the pool did not start"
        proc.kill()
        proc.wait()
        deadline = time.monotonic() + 30
        while any(_running(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [w for w in workers if _running(w)], "workers outlived their parent"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for w in workers:
            if _running(w):
                os.kill(w, signal.SIGKILL)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="POSIX process groups")
def test_ctrl_c_saves_what_finished_exits_130_and_the_rerun_resumes(tmp_path):
    out = tmp_path / "sw"
    # T = 20 s makes each point take ~1.5 s, so Ctrl-C sent after the first row reliably lands
    # before the last one (with T = 2 s a loaded machine could finish all three first).
    cmd = [sys.executable, "-m", "omnictrl", "sweep", "--bandwidth", "10,20,40", "--phase-margin", "60", "--T", "20", "--workers", "1", "--out", str(out)]
    # Ctrl-C in a terminal reaches the whole process group, the workers too
    # As from a terminal: SIGINT at its default (a shell without job control starts background
    # jobs, CI's included, with SIGINT ignored, and Python then rightly keeps ignoring it).
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        deadline = time.monotonic() + 120
        table = out / "sweep.csv"
        while time.monotonic() < deadline and proc.poll() is None:
            if table.exists() and len(table.read_text().splitlines()) >= 2:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        os.killpg(proc.pid, signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    saved = len(read_table(out / "sweep.csv"))
    assert proc.returncode == 130, stderr
    assert f"interrupted: {saved} of 3 points saved; rerun the same command to resume" in stderr
    assert "Traceback" not in stderr + stdout and 1 <= saved < 3
    rerun = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert f"3 of 3 points in {out / 'sweep.csv'} ({3 - saved} computed, {saved} reused, 0 failed)" in rerun.stdout


@pytest.mark.parametrize(
    "argv, field",
    [
        (["sweep", "--workers", "-1"], "--workers"),
        (["sweep", "--workers", "0"], "--workers"),
        (["sweep", "--T", "nan"], "--T"),
        (["sweep", "--bandwidth", "-5"], "--bandwidth"),
        (["sweep", "--phase-margin", "95"], "--phase-margin"),
        (["montecarlo", "--mass-std", "-1"], "--mass-std"),
        (["montecarlo", "--friction-max", "-1"], "--friction-max"),
        (["montecarlo", "--samples", "0"], "--samples"),
        (["montecarlo", "--seed", "-1"], "--seed"),
        (["montecarlo", "--workers", "0"], "--workers"),
    ],
)
def test_bad_sweep_arguments_are_one_line_errors(tmp_path, capsys, argv, field):
    assert main(argv + ["--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and field in err and "Traceback" not in err
    assert not (tmp_path / "o" / "sweep.csv").exists()


@pytest.mark.parametrize(
    "call, field",
    [
        (lambda: run_sweep(GRID, TASK, "unused.csv", max_workers=0), "max_workers"),
        (lambda: monte_carlo_points(2, bandwidth=20.0, phase_margin=60.0, mass_std=-1), "mass_std"),
        (lambda: monte_carlo_points(2, bandwidth=20.0, phase_margin=60.0, friction_max=-1), "friction_max"),
        (lambda: monte_carlo_points(True, bandwidth=20.0, phase_margin=60.0), "n"),
        (lambda: monte_carlo_points(2, bandwidth=20.0, phase_margin=60.0, seed=-1), "seed"),
        (lambda: SweepTask(T=float("nan")), "SweepTask.T"),
    ],
)
def test_bad_sweep_values_in_python_are_config_errors(call, field):
    with pytest.raises(oc.ConfigError, match=f"^{field} = "):
        call()
