"""Compiled C vs the CasADi VM, for every compiled path, build and load time included.

Each path is built twice against an empty private cache: the first construction compiles
(build time), the second loads the verified entry (load time); then the per-call time is the
median over repeated calls. The VM construction and call are measured in the same run.

- plan: the minimum-time planner of bench_plan (a) (N = 50, one obstacle), FATROP and IPOPT,
  one solve from the same cold start; the time is the solver's (``PlanResult.solve_time``),
  without the 1 ms replay check that follows it and costs the same either way.
- NMPC converged: FATROP backend, horizon 20, one warm-started step on the lemniscate.
- RTI stage: the mapped linearisation of the 20 stages (one call per RTI sample).

Usage: ``python benchmarks/bench_codegen.py [-O0 | -O1 | -O2 ...]`` (default: the library's
DEFAULT_FLAGS). Times are wall-clock medians on a noisy machine; compare ratios.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import fmt_time, machine, table

import omnictrl as oc
from omnictrl import codegen
from omnictrl.ocp import NLPOptions
from omnictrl.planning import Obstacle, Planner, PlanProblem


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def _median_calls(fn, repeat):
    fn()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def _median_solver_time(planner, repeat):
    """Median solver time of a plan (the replay check after it is the same in both)."""
    planner.solve()
    return statistics.median(planner.solve().solve_time for _ in range(repeat))


def _row(name, vm_build, vm_call, c_build, c_load, c_call, flags):
    ratio = vm_call / c_call
    pays = "yes" if ratio >= 1.3 else "no"
    return [name, " ".join(flags), fmt_time(vm_build), fmt_time(vm_call), fmt_time(c_build), fmt_time(c_load), fmt_time(c_call), f"{ratio:.2f}x", pays]


def plan_rows(robot, flags, repeat=7):
    pr = PlanProblem(start=[0, 0, 0], goal=[2, 1, 1.57], objective="time", N=50, obstacles=(Obstacle(1.0, 0.5, 0.2),))
    rows = []
    for solver in ("fatrop", "ipopt"):
        vm, vm_build = _timed(lambda: Planner(robot, pr, solver=solver, options=NLPOptions(compiled=False)))
        vm_call = _median_solver_time(vm, repeat)
        opts = NLPOptions(compiled=True, jit_flags=flags)
        _, c_build = _timed(lambda: Planner(robot, pr, solver=solver, options=opts))
        c, c_load = _timed(lambda: Planner(robot, pr, solver=solver, options=opts))
        c_call = _median_solver_time(c, repeat)
        rows.append(_row(f"plan N=50 ({solver})", vm_build, vm_call, c_build, c_load, c_call, flags))
    return rows


def nmpc_rows(robot, flags, steps=30):
    ref = oc.Lemniscate()
    rows = []
    for backend in ("fatrop",):

        def make(compiled):
            return oc.NMPC(robot, horizon=20, dt=0.05, backend=backend, reference=ref, options=oc.MPCOptions(nlp=oc.NLPOptions(compiled=compiled)))

        def run(ctrl):
            ctrl.reset()
            q, qd, _ = ref.evaluate(np.array([0.0]))
            x = np.concatenate([np.ravel(q), np.ravel(qd)])
            ts = []
            for k in range(steps):
                s = ctrl.step(x, k * 0.05)
                ts.append(s.solve_time)
                x = np.asarray(robot.discrete(0.05)(x, s.u)).ravel()
            return statistics.median(ts[1:])

        vm, vm_build = _timed(lambda: make(False))
        vm_call = run(vm)
        _, c_build = _timed(lambda: make(True))
        c, c_load = _timed(lambda: make(True))
        c_call = run(c)
        rows.append(_row(f"NMPC {backend} H=20 step", vm_build, vm_call, c_build, c_load, c_call, flags))
    return rows


def rti_rows(robot, flags, repeat=2000):
    """The RTI linearisation as built in omnictrl/mpc/rti.py: one stage Function, mapped."""
    import casadi as ca

    F = robot.discrete(0.05, "rk4", 1)
    n = robot.nu
    zc = ca.SX.sym("z", 6 + n + 6)
    x, u, xn = zc[:6], zc[6 : 6 + n], zc[6 + n :]
    Fx = F(x, u)
    om = robot.wheel_speeds(xn)
    out = ca.vertcat(Fx, ca.jacobian(Fx, x).nz[:], ca.jacobian(Fx, u).nz[:], om, ca.jacobian(om, xn).nz[:])
    lin = ca.Function("rti_stage", [zc], [out]).map(20)
    z = np.random.default_rng(0).normal(size=(6 + n + 6, 20)) * 0.1
    vm_build = 0.0
    vm_call = _median_calls(lambda: lin(z), repeat)
    _, c_build = _timed(lambda: codegen.compile_function(lin, flags=flags))
    c, c_load = _timed(lambda: codegen.compile_function(lin, flags=flags))
    c_call = _median_calls(lambda: c(z), repeat)
    err = float(np.max(np.abs(np.asarray(c(z)) - np.asarray(lin(z)))))
    assert err < 1e-12, err
    return [_row("RTI stage map (20 stages)", vm_build, vm_call, c_build, c_load, c_call, flags)]


def main(flags=None) -> str:
    flags = tuple(flags or codegen.DEFAULT_FLAGS)
    robot = oc.OmniRobot(oc.RobotParams())
    old = os.environ.get("OMNICTRL_CACHE")
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["OMNICTRL_CACHE"] = tmp
        try:
            rows = rti_rows(robot, flags) + nmpc_rows(robot, flags) + plan_rows(robot, flags)
        finally:
            if old is None:
                os.environ.pop("OMNICTRL_CACHE", None)
            else:
                os.environ["OMNICTRL_CACHE"] = old
    head = ["path", "flags", "VM build", "VM call", "C build (1st)", "C load (2nd)", "C call", "VM/C", "pays off"]
    return f"## Compiled vs VM ({machine()})\n\n" + table(head, rows) + "\n"


if __name__ == "__main__":
    print(main(sys.argv[1:] or None))
