"""The exported RTI step's worst case (issue 26): saturated cold starts, in the C harness,
through ctypes, interleaved with MuJoCo steps, and the Python RTI in the same run.

The task (the issue's): tau_max = 0.3 N m, dt = 0.05 s, horizon N = 20 and N = 50, on the
rigid model. ``STARTS`` seeded cold starts (the controller reset before each) up to 0.5 m,
0.6 rad and 0.3 m/s off the reference, each run for 6 s (120 samples), on two references: the
1 m lemniscate of period 10 s, and the paper's case 2 motion (it spins the robot up past the
wheel-speed bound). So most starts saturate the torques for a second or more.

Measured per step, over all starts (median, p99, p99.9, max, in us):

- **C, harness**: ``omnictrl_rti_step`` timed with clock_gettime inside the exported harness
  (its cold-start mode), the plant stepped by the exported model between calls;
- **C, ctypes**: the same library through ``load_c`` (``CController.step``'s own timing of the
  C call), the plant stepped in Python;
- **Python RTI**: ``NMPC.step``'s solve time (compiled linearisation and Riccati step, then the
  bounded QP: the exported step's interior point, the default ``rti_qp="auto"`` with a
  compiler), on the first ``PY_STARTS`` of the same starts; and with ``rti_qp="osqp"`` (OSQP
  polished where bounds bind, the solver before) on the first ``PY_OSQP_STARTS`` (its failing
  solves at N = 50 take up to 70 ms each: all of them would take an hour);
- **interleaved with MuJoCo**: ``closed_loop`` on the MuJoCo plant (1 ms physics steps between
  samples: cold caches), C through ctypes against the Python RTI, ``MUJOCO_STARTS`` starts on
  the lemniscate.

Also: the bounded QP's iterations per step (a histogram; 0 where the Riccati step kept every
bound), the largest difference between the C step's QP solution and an independent solve of
the same QP (qpOASES to 1e-12, ``omnictrl.export.reference_qp_solution``) over the first
``EXACT_STARTS`` starts (at most ``EXACT_QPS`` QPs), and between the C and the Python torques on the same states while
both have reported "ok" since the start (then their warm starts are the same), the Python RTI
there on OSQP at 1e-8 (an independent solver of the same QP).

Run: ``python benchmarks/bench_worstcase.py [--quick] [--task "N = 50, paper case 2"]`` (about
20 minutes; --quick: 20 starts; --task: one task alone).
Times are noisy; ratios are of medians measured in the same run.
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
from omnictrl.export import export_c, load_c, reference_qp_solution  # noqa: E402

QUICK = "--quick" in sys.argv
STARTS = 20 if QUICK else 200
EXACT_STARTS = 5 if QUICK else 10
#: The Python RTI runs on the first this many starts (at N = 50 on the paper's case 2 its failing
#: OSQP solves take 5-70 ms each: all 200 starts would take an hour).
PY_STARTS = 10 if QUICK else 40
PY_OSQP_STARTS = 5 if QUICK else 10
#: At most this many QPs per task are checked against qpOASES (dense: at N = 50 one solve takes
#: seconds, and case 2 needs a QP at nearly every sample).
EXACT_QPS = 40 if QUICK else 200
#: Before the measured harness run: a discarded run of this many starts, then this pause (s).
SETTLE_STARTS, SETTLE_S = 40, 20.0
#: ``--task "N = 50, paper case 2"``: run that task alone.
ONLY = sys.argv[sys.argv.index("--task") + 1] if "--task" in sys.argv else None
MUJOCO_STARTS = 3 if QUICK else 10
J = 120  # samples per start (6 s)
DT = 0.05
T_REF = 20.0  # s of reference exported (k0 + J <= 400)
LIMITS = oc.Limits(tau_max=0.3)


def starts(ref, n: int, seed: int) -> list[tuple[int, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        k0 = int(rng.integers(0, int(T_REF / DT) - J))
        dx = np.r_[rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.6, 0.6), rng.uniform(-0.3, 0.3, 2), 0.0]
        out.append((k0, ref.state(np.array([k0 * DT]))[0] + dx))
    return out


def pct(us) -> list[str]:
    a = np.asarray(us, dtype=float)
    return [f"{np.median(a):.1f}", f"{np.percentile(a, 99):.1f}", f"{np.percentile(a, 99.9):.1f}", f"{a.max():.1f}"]


def harness_run(folder: Path, st: list) -> dict:
    f = folder / "starts.txt"
    f.write_text(f"{len(st)} {J}\n" + "".join(f"{k0} " + " ".join(repr(float(v)) for v in x) + "\n" for k0, x in st))
    r = subprocess.run([str(folder / "harness"), str(folder / "reference.txt"), "", str(f)], capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        raise RuntimeError(r.stdout + r.stderr)
    return dict(line.split(" ", 1) for line in r.stdout.splitlines())


def ctypes_and_python(robot, folder: Path, ref, st: list, N: int) -> dict:
    """The C step through ctypes and the Python RTI, each on its own closed loop from every
    start (plant: the rigid model), and both on the C loop's states for the comparison."""
    F = robot.discrete(DT, "rk4", 1)
    c = load_c(folder, reference=ref)
    py = oc.NMPC(robot, horizon=N, dt=DT, limits=LIMITS, reference=ref)
    twin = oc.NMPC(robot, horizon=N, dt=DT, limits=LIMITS, reference=ref, options=oc.MPCOptions(osqp_eps=1e-8, rti_qp="osqp"))
    old = oc.NMPC(robot, horizon=N, dt=DT, limits=LIMITS, reference=ref, options=oc.MPCOptions(rti_qp="osqp"))
    out = {"c": [], "py": [], "py_osqp": [], "iters": [], "exact": 0.0, "exact_n": 0, "diff": 0.0, "diff_n": 0, "c_notok": 0, "py_notok": 0,
           "py_osqp_notok": 0}
    for i, (k0, x0) in enumerate(st):
        c.reset()
        py.reset()
        twin.reset()
        old.reset()
        x, xp, xo = x0.copy(), x0.copy(), x0.copy()
        both_ok = True  # the C step and its Python twin "ok" at every sample since the reset
        for j in range(J):
            t = (k0 + j) * DT
            s = c.step(x, t)
            out["c"].append(s.solve_time * 1e6)
            info = c.info()
            out["iters"].append(info["qp_iterations"])
            out["c_notok"] += s.status != "ok"
            if i < EXACT_STARTS:
                if info["used_qp"] and s.status == "ok" and out["exact_n"] < EXACT_QPS:
                    qp = c.last_qp()
                    u_ref, _ = reference_qp_solution(qp)
                    out["exact"] = max(out["exact"], float(np.abs(qp["u"] - u_ref).max()))
                    out["exact_n"] += 1
                w = twin.step(x, t)
                both_ok = both_ok and w.status == "ok" and s.status == "ok"
                if both_ok:  # the same warm start: the same QP
                    out["diff"] = max(out["diff"], float(np.abs(w.u - s.u).max()))
                    out["diff_n"] += 1
            if i < PY_STARTS:
                p = py.step(xp, t)
                out["py"].append(p.solve_time * 1e6)
                out["py_notok"] += p.status != "ok"
                xp = np.asarray(F(xp, p.u)).ravel()
            if i < PY_OSQP_STARTS:
                o = old.step(xo, t)
                out["py_osqp"].append(o.solve_time * 1e6)
                out["py_osqp_notok"] += o.status != "ok"
                xo = np.asarray(F(xo, o.u)).ravel()
            x = np.asarray(F(x, s.u)).ravel()
    return out


def mujoco_interleaved(robot, folder: Path, ref, st: list, N: int) -> tuple[list, list]:
    from omnictrl.plants import MujocoPlant

    c_t, p_t = [], []
    for k0, x0 in st:
        x0 = ref.state(np.array([0.0]))[0] + (x0 - ref.state(np.array([k0 * DT]))[0])  # the same offset, from t = 0
        c = load_c(folder, reference=ref)
        r = oc.closed_loop(MujocoPlant(robot), c, ref, J * DT, x0=x0)
        c_t += list(r.solve_times * 1e6)
        py = oc.NMPC(robot, horizon=N, dt=DT, limits=LIMITS, reference=ref)
        r = oc.closed_loop(MujocoPlant(robot), py, ref, J * DT, x0=x0)
        p_t += list(r.solve_times * 1e6)
    return c_t, p_t


def main() -> None:
    robot = oc.OmniRobot(oc.RobotParams().replace(limits=LIMITS))
    pc = oc.paper_case(2, robot)
    from omnictrl.references import TrajectoryReference

    refs = {"lemniscate": oc.Lemniscate(), "paper case 2": TrajectoryReference(oc.simulate(robot, pc.x0, pc.tau, T=T_REF + 5.0))}
    print(f"# Worst case of the exported RTI step ({machine()}; {STARTS} cold starts x {J} samples per reference)\n")
    rows, iters_rows, exact_rows, mj_rows = [], [], [], []
    with tempfile.TemporaryDirectory(prefix="omnictrl-bench-worst-") as tmp:
        for N in (20, 50):
            for name, ref in refs.items():
                if ONLY is not None and ONLY != f"N = {N}, {name}":
                    continue
                folder = Path(tmp) / f"N{N}_{name.replace(' ', '_')}"
                export_c(oc.NMPC(robot, horizon=N, dt=DT, limits=LIMITS, reference=ref), folder, T=T_REF)
                st = starts(ref, STARTS, seed=26 + N)
                # Right after a build the first harness runs were measured 1.6x slower (47 us
                # median against 28 us on the same starts a minute later): a discarded run first
                harness_run(folder, st[:SETTLE_STARTS])
                time.sleep(SETTLE_S)
                h = harness_run(folder, st)
                hv = [h["step_us_median"], h["step_us_p99"], h["step_us_p999"], h["step_us_max"]]
                rows.append([f"N = {N}, {name}", "C, harness", *[f"{float(v):.1f}" for v in hv], h["not_ok"]])
                out = ctypes_and_python(robot, folder, ref, st, N)
                rows.append(["", "C, ctypes", *pct(out["c"]), out["c_notok"]])
                rows.append(["", f"Python RTI, interior point ({PY_STARTS} starts)", *pct(out["py"]), out["py_notok"]])
                rows.append(["", f"Python RTI, OSQP: before ({PY_OSQP_STARTS} starts)", *pct(out["py_osqp"]), out["py_osqp_notok"]])
                rows.append(["", "ratio Python (interior point) / C harness (median)", f"{np.median(out['py']) / float(h['step_us_median']):.1f}x", "", "", "", ""])
                iters_rows.append([f"N = {N}, {name}", h["qp_iterations_histogram"]])
                exact_rows.append([f"N = {N}, {name}", f"{out['exact']:.1e} ({out['exact_n']} QPs)", f"{out['diff']:.1e} ({out['diff_n']} samples)"])
                if name == "lemniscate":
                    c_t, p_t = mujoco_interleaved(robot, folder, ref, st[:MUJOCO_STARTS], N)
                    mj_rows.append([f"N = {N}", *pct(c_t), *pct(p_t)[:1], f"{np.median(p_t) / np.median(c_t):.1f}x"])
                print(f"  done: N = {N}, {name}: {rows[-5:]} {iters_rows[-1]} {exact_rows[-1]} {mj_rows[-1:] if name == 'lemniscate' else ''}", file=sys.stderr, flush=True)
    print(table(["task", "step", "median us", "p99 us", "p99.9 us", "max us", "not ok"], rows))
    print("\nBounded-QP iterations per step (iterations:steps; 0 = the Riccati step kept every bound)\n")
    print(table(["task", "histogram"], iters_rows))
    print(f"\nExactness (first {EXACT_STARTS} starts): C QP against qpOASES, and C against the Python RTI (OSQP at 1e-8) on the same states where both are ok\n")
    print(table(["task", "max |u_C - u_qpOASES| (N m)", "max |u_C - u_Python| (N m)"], exact_rows))
    print(f"\nInterleaved with MuJoCo (closed_loop on MujocoPlant, {MUJOCO_STARTS} starts on the lemniscate, {J} samples each)\n")
    print(table(["task", "C median us", "C p99", "C p99.9", "C max", "Python median us", "ratio"], mj_rows))


if __name__ == "__main__":
    main()
