"""The exported C controllers (issue 14, section 2) against the Python ones, same run.

- RTI NMPC, N = 20, dt = 50 ms, the default lemniscate (20 s, 400 samples), perfect model:
  the C step (linearise + Riccati or qrqp + shift) timed inside the C harness
  (clock_gettime around ``omnictrl_rti_step``, its closed loop on the exported model), and the
  same C step through ctypes (``load_c``, the wall time of the call) in ``oc.closed_loop``;
  the Python RTI (``NMPC.step``'s own solve time, compiled linearisation) in the same closed
  loop. Median, p99 and max over all samples of ``REPEAT`` runs.
- The same with the bounds active: a start 0.36 m off the reference and tau_max = 0.3 N m
  (13 samples need the bounded QP; qrqp in C, polished OSQP in Python).
- The VelocityLoop (200 Hz, 10 s): C (harness) against Python.
- The export itself: generating and compiling the library and the harness.

Run: ``python benchmarks/bench_export.py`` (about a minute). Times are noisy; ratios are of
medians measured in the same run.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, table  # noqa: E402

import omnictrl as oc  # noqa: E402

REPEAT = 5
REF = oc.Lemniscate()


def stats(us: np.ndarray) -> tuple[float, float, float]:
    return float(np.median(us)), float(np.percentile(us, 99)), float(np.max(us))


def harness_times(folder: Path, repeat: int = REPEAT) -> np.ndarray:
    """Per-sample times from the harness: it prints only the summary, so run it with a small
    wrapper reading median/p99/max per run and pool by taking each run's figures."""
    meds, p99s, maxs = [], [], []
    for _ in range(repeat):
        r = subprocess.run([str(folder / "harness"), str(folder / "reference.txt")], capture_output=True, text=True, check=True)
        v = dict(line.split() for line in r.stdout.splitlines())
        meds.append(float(v["step_us_median"]))
        p99s.append(float(v["step_us_p99"]))
        maxs.append(float(v["step_us_max"]))
    return np.array([np.median(meds), np.median(p99s), np.max(maxs)])


def closed_loop_times(robot, ctrl, T: float, x0=None, repeat: int = REPEAT) -> tuple[np.ndarray, float]:
    ts, err = [], 0.0
    for _ in range(repeat):
        ctrl.reset()
        res = oc.closed_loop(robot, ctrl, REF, T, x0=x0)
        ts.append(np.asarray(res.solve_times) * 1e6)
        err = res.position_rmse
    return np.concatenate(ts), err


def main() -> None:
    rows, build_rows = [], []
    with tempfile.TemporaryDirectory(prefix="omnictrl-bench-export-") as tmp:
        tmp = Path(tmp)
        cases = {
            "lemniscate (Riccati every sample)": (oc.RobotParams(), None),
            "bounds active (0.36 m off, tau_max 0.3)": (oc.RobotParams().replace(limits=oc.Limits(tau_max=0.3, omega_max=25.0)), np.array([0.3, -0.2, 0.5, 0, 0, 0])),
        }
        for i, (name, (params, x0)) in enumerate(cases.items()):
            robot = oc.OmniRobot(params)
            t0 = time.perf_counter()
            oc.export_c(oc.NMPC(robot, horizon=20, dt=0.05, reference=REF), tmp / f"rti{i}")
            build_rows.append([f"RTI N = 20 ({name})", f"{time.perf_counter() - t0:.1f} s"])
            c = oc.load_c(tmp / f"rti{i}", reference=REF)
            py = oc.NMPC(robot, horizon=20, dt=0.05, reference=REF)
            closed_loop_times(robot, py, 2.0, x0, repeat=1)  # warm-up (compiled code loaded)
            t_py, e_py = closed_loop_times(robot, py, 20.0, x0)
            t_c, e_c = closed_loop_times(robot, c, 20.0, x0)
            h = harness_times(tmp / f"rti{i}") if x0 is None else None
            p = stats(t_py)
            for label, s in [("Python RTI (NMPC.step)", p), ("C step through ctypes (load_c)", stats(t_c))] + ([("C step in the C harness", tuple(h))] if h is not None else []):
                rows.append([name, label, f"{s[0]:.1f}", f"{s[1]:.1f}", f"{s[2]:.1f}", f"{p[0] / s[0]:.1f}x"])
            rows.append([name, "position RMSE, Python / C", f"{e_py * 1e3:.4f} mm", f"{e_c * 1e3:.4f} mm", "", ""])
        robot = oc.OmniRobot()
        gains = oc.PIGains(kp=0.05, ki=0.8)
        t0 = time.perf_counter()
        oc.export_c(oc.VelocityLoop(robot, gains, dt=0.005, reference=REF), tmp / "vel", T=10.0)
        build_rows.append(["VelocityLoop", f"{time.perf_counter() - t0:.1f} s"])
        t_py, _ = closed_loop_times(robot, oc.VelocityLoop(robot, gains, dt=0.005, reference=REF), 10.0)
        t_c, _ = closed_loop_times(robot, oc.load_c(tmp / "vel", reference=REF), 10.0)
        h = harness_times(tmp / "vel")
        p = stats(t_py)
        for label, s in [("Python VelocityLoop.step", p), ("C step through ctypes", stats(t_c)), ("C step in the C harness", tuple(h))]:
            rows.append(["velocity loop, 200 Hz", label, f"{s[0]:.2f}", f"{s[1]:.2f}", f"{s[2]:.2f}", f"{p[0] / s[0]:.1f}x"])
    print(f"Exported controllers ({machine()}); step times in us over {REPEAT} closed loops (harness: median of run medians, p99 of run p99s, max):")
    print()
    print(table(["task", "controller", "median us", "p99 us", "max us", "Python / this (median)"], rows))
    print()
    print(table(["export (generate + compile library and harness)", "time"], build_rows))


if __name__ == "__main__":
    main()
