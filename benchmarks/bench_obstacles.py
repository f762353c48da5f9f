"""Obstacles in the loop (issue 25): the NMPC keeping clear of static and moving obstacles.

A scenario suite, each run in closed loop on a RigidPlant and replayed at its 1 ms step to
measure the true clearance (the footprint's gap to the nearest obstacle; negative is a
collision), for the RTI backend (its obstacle QP on the compiled interior point, the default
``rti_qp="auto"``), the exported C step (``omnictrl.export.to_c`` of the same NMPC) and the IPOPT
backend (N = 20, dt = 0.05 s, margin 0.05 m):

1. static: a 0.1 m circle on the default lemniscate (period 20 s), 8 s;
2. crossing: a person-sized circle (0.25 m) crossing the lemniscate at 1 m/s, 6 s;
3. head-on: a 0.25 m circle coming exactly head-on at 0.5 m/s, and at 2 m/s, along a straight 3 m
   line driven at 0.4 m/s;
4. corridor: two walls 0.8 m apart along the line, a 0.08 m obstacle inside;
5. dead end: a wall across the line at 1 m (the reference runs through it): the robot must stop
   clear and say it is blocked;
6. cluster: 10 random static circles (seed 1, radii 0.05-0.15 m) near a 4 m line.

A collision-free motion exists wherever a run keeps clear (the run is the witness); for the
cluster the planner's verified plan is one too.

Then: global and local together (a plan around a known obstacle as the reference, a second
obstacle the plan did not know put on its path); do-mpc 5 (orthogonal collocation, IPOPT) on
the same problem (the same soft rows at the nodes, the same weights, N and dt) against the RTI
and IPOPT backends, in the same run; the step's time with 10 obstacle slots against none; and
the torques without obstacles against the NMPC built without slots (nothing changes). The step
with 10 obstacles also for the RTI on HPIPM (``rti_qp="osqp"``, the solver before). Times are
wall times on this machine, noisy; medians, p99 and max; the C step's are of its ctypes call.

Run: ``.venv/bin/python benchmarks/bench_obstacles.py`` (about 5 minutes on 2 cores; do-mpc from
the ``bench`` extra, its rows left out without it).
"""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, table

import omnictrl as oc
from omnictrl.mpc import MPCOptions, MPCWeights
from omnictrl.obstacles import MovingObstacle, Wall, clearance

MARGIN = 0.05
LEM = oc.Lemniscate(period=20.0)


def _cluster(seed: int = 1, n: int = 10) -> list:
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        x, y, r = rng.uniform(0.6, 3.6), rng.uniform(-0.7, 0.7), rng.uniform(0.05, 0.15)
        # not on the start or the goal, and not overlapping another
        if np.hypot(x, y) < 0.6 or np.hypot(x - 4.0, y) < 0.6 or any(np.hypot(x - o.x, y - o.y) < r + o.radius + 0.05 for o in out):
            continue
        out.append(MovingObstacle(x, y, r))
    return out


def scenarios() -> list[tuple]:
    c = LEM.state(np.array([2.5]))[0][:2]
    c3 = LEM.state(np.array([3.0]))[0][:2]
    line = oc.Line((0.0, 0.0, 0.0), (3.0, 0.0, 0.0), duration=7.5)
    corridor = oc.Line((0.0, 0.0, 0.0), (2.6, 0.0, 0.0), duration=6.0)
    return [
        ("static", LEM, [MovingObstacle(c[0], c[1], 0.1)], 8.0, True),
        ("crossing 1 m/s", LEM, [MovingObstacle(c3[0], c3[1] - 3.0, 0.25, vy=1.0)], 6.0, True),
        ("head-on 0.5 m/s", line, [MovingObstacle(4.0, 0.0, 0.25, vx=-0.5)], 8.0, True),
        ("head-on 2 m/s", line, [MovingObstacle(6.0, 0.0, 0.25, vx=-2.0)], 8.0, True),
        ("corridor 0.8 m + obstacle", corridor, [Wall(0.0, 1.0, -0.4), Wall(0.0, -1.0, -0.4), MovingObstacle(1.2, 0.12, 0.08)], 7.0, True),
        ("dead end", oc.Line((0.0, 0.0, 0.0), (2.0, 0.0, 0.0), duration=5.0), [Wall(-1.0, 0.0, -1.0)], 8.0, False),
        ("cluster of 10", oc.Line((0.0, 0.0, 0.0), (4.0, 0.0, 0.0), duration=10.0), _cluster(), 11.0, True),
    ]


_C_BUILDS: dict = {}


def controller(robot, who: str, slots: int, **opts):
    """An NMPC (``who`` a backend) or, for ``"c"``, the exported C step of the RTI NMPC (one
    build per slot count, reset for each run)."""
    o = MPCOptions(obstacles=slots, obstacle_margin=MARGIN, **opts)
    if who != "c":
        return oc.NMPC(robot, horizon=20, dt=0.05, backend=who, options=o)
    if slots not in _C_BUILDS:
        _C_BUILDS[slots] = oc.export.to_c(oc.NMPC(robot, horizon=20, dt=0.05, backend="rti", options=o))
    c = _C_BUILDS[slots]
    c.reset()
    c.set_obstacles([])
    return c


def run_suite(robot) -> tuple[list, float]:
    rows, worst = [], np.inf
    for name, ref, obs, T, free in scenarios():
        for backend in ("rti", "c", "ipopt"):
            ctrl = controller(robot, backend, len(obs))
            t0 = time.perf_counter()
            res = oc.closed_loop(robot, ctrl, ref, T=T, dt_plant=0.001, obstacles=obs)
            wall = time.perf_counter() - t0
            st = np.asarray(res.solve_times) * 1e3
            cmin = float(res.clearance.min())
            if free:
                worst = min(worst, cmin)
            stops = [m for s, m in zip(res.status, res.messages) if s == "stop"]
            why = (stops[-1].split(":")[0] if stops else "")
            rows.append([name, backend, f"{cmin * 1e3:.1f}", int(np.sum(res.clearance < 0)), res.fallback_counts["fallback"] + res.fallback_counts["safe"],
                         len(stops), why or "-", f"{res.position_error[-1] * 1e3:.1f}",
                         f"{np.median(st):.2f} / {np.percentile(st, 99):.2f} / {st.max():.2f}", f"{wall:.1f}"])
            print(" | ".join(map(str, rows[-1])), flush=True)
    return rows, worst


def planner_witness(robot) -> str:
    """The planner's verified plan through the cluster: a collision-free motion exists."""
    from omnictrl.planning import Obstacle, PlanProblem

    pb = PlanProblem(start=(0.0, 0.0, 0.0), goal=(4.0, 0.0, 0.0), objective="time", N=60, margin=MARGIN,
                     obstacles=tuple(Obstacle(o.x, o.y, o.radius) for o in _cluster()))
    res = oc.plan(robot, pb)
    return f"{res.status.value}, T = {res.T:.2f} s" if res.trajectory is not None else res.status.value


def global_and_local(robot) -> list:
    """A minimum-effort plan in 8 s around a known circle; a second circle, unknown to the plan,
    on the planned path at its 60 % point: the NMPC tracks the plan, deviates and rejoins."""
    from omnictrl.planning import Obstacle, PlanProblem

    known = MovingObstacle(1.5, 0.05, 0.15)
    pb = PlanProblem(start=(0.0, 0.0, 0.0), goal=(3.0, 0.0, 0.0), objective="effort", T=8.0, N=80, margin=MARGIN,
                     obstacles=(Obstacle(known.x, known.y, known.radius),))
    pl = oc.plan(robot, pb)
    ref = pl.trajectory
    p = ref.x[int(0.6 * (len(ref.t) - 1)), :2]
    new = MovingObstacle(p[0], p[1], 0.1)
    rows = []
    for backend in ("rti", "c", "ipopt"):
        res = oc.closed_loop(robot, controller(robot, backend, 2), ref, T=9.0, dt_plant=0.001, obstacles=[known, new])
        plan_gap = float(clearance(ref, [new], robot).min())
        rows.append([backend, pl.status.value, f"{plan_gap * 1e3:.0f}", f"{res.clearance.min() * 1e3:.1f}", res.fallbacks,
                     f"{res.position_error.max() * 1e3:.0f}", f"{res.position_error[-1] * 1e3:.2f}"])
    return rows


def versus_dompc(robot) -> list:
    """do-mpc against omnictrl on the crossing person and on the cluster, same run."""
    try:
        import do_mpc  # noqa: F401
        from bench_mpc import DoMPCController
    except ImportError:
        return []
    from omnictrl.geometry import footprint_radius

    pad = footprint_radius(robot.params) + MARGIN
    rows = []
    for name, ref, obs, T, _ in scenarios():
        if name not in ("crossing 1 m/s", "cluster of 10"):
            continue
        runs = {}
        for who in ("do-mpc", "rti", "c", "ipopt"):
            if who == "do-mpc":
                ctrl = DoMPCController(robot, MPCWeights(), ref, obstacles=obs, pad=pad)
                res = oc.closed_loop(robot, ctrl, ref, T=T, dt_plant=0.001)
                gap = clearance(res, obs, robot)
            else:
                res = oc.closed_loop(robot, controller(robot, who, len(obs)), ref, T=T, dt_plant=0.001, obstacles=obs)
                gap = res.clearance
            st = np.asarray(res.solve_times) * 1e3
            runs[who] = (st, float(np.min(gap)))
        base = np.median(runs["do-mpc"][0])
        for who, (st, g) in runs.items():
            rows.append([name, who, f"{g * 1e3:.1f}", f"{np.median(st):.2f}", f"{np.percentile(st, 99):.2f}", f"{st.max():.2f}",
                         f"{base / np.median(st):.1f}x"])
            print(" | ".join(map(str, rows[-1])), flush=True)
    return rows


def step_times(robot) -> list:
    """The step with 10 obstacle slots (the cluster, on its line) against none: the RTI on the
    interior point (the default), on HPIPM (before), and the C step."""
    ref = oc.Line((0.0, 0.0, 0.0), (4.0, 0.0, 0.0), duration=10.0)
    rows = []
    cases = (("RTI, no obstacles (no slots)", "rti", None, {}), ("RTI, 10 obstacles, interior point (rti_qp auto)", "rti", _cluster(), {}),
             ("RTI, 10 obstacles, HPIPM (rti_qp osqp: before)", "rti", _cluster(), {"rti_qp": "osqp"}),
             ("C step, no obstacles (no slots)", "c", None, {}), ("C step, 10 obstacles", "c", _cluster(), {}))
    for label, who, obs, opts in cases:
        ctrl = controller(robot, who, len(obs) if obs else 0, **opts)
        res = oc.closed_loop(robot, ctrl, ref, T=11.0, dt_plant=0.001, obstacles=obs)
        st = np.asarray(res.solve_times) * 1e3
        rows.append([label, f"{res.clearance.min() * 1e3:.1f}" if obs else "-", f"{np.median(st):.3f}", f"{np.percentile(st, 99):.2f}", f"{st.max():.2f}"])
        print(" | ".join(map(str, rows[-1])), flush=True)
    return rows


def unchanged(robot) -> tuple[float, float]:
    """The largest torque difference (N m) between 10 slots without obstacles and none: RTI, C step."""
    out = []
    for who in ("rti", "c"):
        a = oc.closed_loop(robot, controller(robot, who, 0), LEM, T=4.0)
        b = oc.closed_loop(robot, controller(robot, who, 10), LEM, T=4.0, obstacles=[])
        out.append(float(np.abs(a.commanded - b.commanded).max()))
    return out[0], out[1]


def main() -> None:
    import logging

    logging.disable(logging.WARNING)  # the stops' warnings: counted in the table
    robot = oc.OmniRobot()
    print(f"# bench_obstacles on {machine()}\n")
    rows, worst = run_suite(robot)
    print()
    print(table(["scenario", "backend", "min clearance [mm]", "collisions [1 ms samples]", "fallbacks", "stops", "last stop says",
                 "final error [mm]", "step median / p99 / max [ms]", "wall [s]"], rows))
    print(f"\nleast clearance over the collision-free scenarios: {worst * 1e3:.1f} mm = {worst / MARGIN:.0%} of the {MARGIN * 1e3:g} mm margin")
    print(f"the planner through the cluster (minimum time, N = 60): {planner_witness(robot)}")
    print()
    print(table(["global + local", "plan", "plan's gap to the new obstacle [mm]", "min clearance [mm]", "fallbacks",
                 "max deviation [mm]", "final error [mm]"], global_and_local(robot)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # do-mpc's own (CasADi's NumPy notice, its optional features)
        vs = versus_dompc(robot)
    if vs:
        print()
        print(table(["scenario", "controller", "min clearance [mm]", "step median [ms]", "p99 [ms]", "max [ms]", "do-mpc median / this median"], vs))
    else:
        print("\ndo-mpc is not installed (pip install -e '.[bench]'): its comparison is left out")
    print()
    print(table(["N = 20, the cluster's line, 11 s", "min clearance [mm]", "step median [ms]", "p99 [ms]", "max [ms]"], step_times(robot)))
    d_rti, d_c = unchanged(robot)
    print(f"\nwithout obstacles, 10 slots against none (lemniscate, 4 s): largest torque difference RTI {d_rti:.1e} N m, C step {d_c:.1e} N m")


if __name__ == "__main__":
    main()
