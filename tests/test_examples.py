"""Every script in examples/ runs as documented and writes what it says it writes.

Each runs in a fresh process with ``OMNICTRL_EXAMPLE_SHORT=1`` (the examples' own switch for a
quick run) in a temporary working folder: most into their default output folder, the sweep
into one given on its command line, on a dask cluster.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

#: Default OUT_DIR of each example (relative to the working folder), as its docstring says.
DEFAULT_OUT = {
    "paper_cases.py": "out/examples/paper_cases",
    "inverse_dynamics.py": "out/examples/inverse",
    "planning.py": "out/examples/planning",
    "mpc_closed_loop.py": "out/examples/mpc",
    "tune_velocity_loop.py": "out/examples/tuning",
    "sweep_velocity_loop.py": "out/examples/sweep",
    "estimation_closed_loop.py": "out/examples/estimation",
    "robot_bridge_adapter.py": "out/examples/bridge",
    "drives.py": "out/examples/drives",
    "obstacles.py": "out/examples/obstacles",
}

#: What each example says (in its docstring and last line) that it writes into OUT_DIR.
WRITES = {
    "paper_cases.py": ["case1.png", "case2.png", "case3.png"],
    "inverse_dynamics.py": ["lemniscate.png", "spline.png"],
    "planning.py": ["minimum_time.png", "minimum_energy.png"],
    "mpc_closed_loop.py": ["mpc_rti.png", "mpc_fatrop.png"],
    "tune_velocity_loop.py": ["bode.png", "step.png"],
    "sweep_velocity_loop.py": ["grid.csv", "montecarlo.csv", "grid.png", "montecarlo.png"],
    "estimation_closed_loop.py": ["ekf.png", "mhe.png", "odometry.png"],
    "robot_bridge_adapter.py": ["bridge.png", "timing.png"],
    "drives.py": ["envelope.png", "box_plan.png", "nmpc_voltage.png"],
    "obstacles.py": ["crossing.png", "corridor.png", "global_local.png", "crossing.gif"],
}


def run_example(name: str, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMNICTRL_EXAMPLE_SHORT="1", MPLBACKEND="Agg")
    return subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600
    )


def check_run(proc: subprocess.CompletedProcess, out: Path, name: str, said: str) -> None:
    assert proc.returncode == 0, f"{name} exited {proc.returncode}:\n{proc.stderr[-3000:]}"
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    for f in WRITES[name]:
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f"{name} did not write {f}"
        assert f in proc.stdout, f"{name} does not say that it writes {f}"
    assert proc.stdout.splitlines()[-1].endswith(f" in {said}"), "the last line says where the output is"


def test_every_example_is_run():
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == sorted(WRITES) == sorted(DEFAULT_OUT)
    for name, out in DEFAULT_OUT.items():
        doc = " ".join((EXAMPLES / name).read_text().split())
        assert f"default {out})" in doc and "OMNICTRL_EXAMPLE_SHORT=1" in doc and 'if __name__ == "__main__":' in doc, name


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(set(WRITES) - {"sweep_velocity_loop.py"}))
def test_example_runs(name, tmp_path):
    proc = run_example(name, tmp_path)  # as documented: ``python examples/NAME.py``
    out = tmp_path / DEFAULT_OUT[name]
    check_run(proc, out, name, DEFAULT_OUT[name])
    # Nothing but the output folder is written to the working folder.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


@pytest.mark.slow
def test_sweep_example_on_dask(tmp_path):
    """``--dask`` starts a LocalCluster (whose workers import the script again: the main guard)
    without distributed's INFO lines on the terminal."""
    name = "sweep_velocity_loop.py"
    out = tmp_path / "out"
    proc = run_example(name, tmp_path, str(out), "--dask")
    check_run(proc, out, name, str(out))
    assert "distributed" not in proc.stderr and "INFO" not in proc.stderr, proc.stderr[-3000:]
    assert proc.stdout.count(": id ") == 4  # 2 grid and 2 Monte Carlo points, each reported once
    for f in ("grid.csv", "montecarlo.csv"):
        with open(out / f) as fh:
            rows = list(csv.DictReader(fh))
        assert len(rows) == 2 and all(r["status"] == "ok" for r in rows), rows
