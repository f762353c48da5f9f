"""Planning benchmark.

(a) Minimum time, rest to rest from (0, 0, 0) to (2, 1, 1.57) around one obstacle, N = 50,
    each solver, in the CasADi VM and compiled (the compiled solver is loaded from the disk
    cache after its first build). Cold start every solve, from the same straight-line guess.
(b) Fixed-time minimum effort, (0, 0, 0) to (1, 0.5, 0.8) in 3 s, N = 20, torque limits,
    against python-control's control.optimal.solve_ocp on the same discrete-time model (the
    same RK4 step as a control.nlsys with dt = T / N), same cost sum_k h |u_k|^2.
(c) Walls (issue 13, finding 1): minimum time from (0, 0, 0) to (3, 0, 0) past a wall of
    circles of radius 0.3 at x = 1.5, N = 50, each solver; the plan's own check (1 ms replay
    of the torques as held): largest node-to-replay distance, least clearance on the replay
    (must be >= the 0.05 m margin), worst torque / wheel-speed ratio; median time of
    solve + check (including any refinement) over cold solves of one built planner.
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import fmt_time, machine, table

import omnictrl as oc
from omnictrl.ocp import NLPOptions
from omnictrl.planning import Obstacle, Planner, PlanProblem


def _solves(planner, repeat=9):
    res = planner.solve()
    times = []
    for _ in range(repeat):
        r = planner.solve()
        times.append(r.solve_time)
    return res, statistics.median(times)


def part_a(robot) -> str:
    pr = PlanProblem(start=[0, 0, 0], goal=[2, 1, 1.57], objective="time", N=50, obstacles=(Obstacle(1.0, 0.5, 0.2),))
    rows = []
    for solver in ("ipopt", "fatrop"):
        for compiled in (False, True):
            t0 = time.perf_counter()
            planner = Planner(robot, pr, solver=solver, options=NLPOptions(compiled=compiled))
            build = time.perf_counter() - t0
            res, med = _solves(planner)
            rows.append(
                [
                    solver,
                    "compiled C" if compiled else "CasADi VM",
                    res.status.value,
                    f"{res.T:.5f}",
                    res.iterations,
                    fmt_time(med),
                    f"{build:.2f} s",
                ]
            )
    return table(["solver", "evaluation", "status", "T [s]", "iterations", "median solve", "build (or cache load)"], rows)


def part_b(robot) -> str:
    import control as ct
    import control.optimal as opt

    T, N = 3.0, 20
    h = T / N
    goal = np.array([1.0, 0.5, 0.8, 0.0, 0.0, 0.0])
    pr = PlanProblem(start=[0, 0, 0], goal=goal, objective="effort", T=T, N=N)
    rows = []
    results, medians = {}, {}
    for solver in ("ipopt", "fatrop"):
        planner = Planner(robot, pr, solver=solver)
        res, med = _solves(planner, repeat=7)
        results[solver], medians[solver] = res, med
        rows.append([f"omnictrl {solver} (VM)", res.status.value, f"{res.cost:.8f}", res.iterations, fmt_time(med)])

    F = robot.discrete(h)

    def update(t, x, u, params):
        return np.asarray(F(x, u)).ravel()

    sys_d = ct.nlsys(update, None, inputs=3, outputs=6, states=6, dt=h, name="omni")
    timepts = np.arange(N + 1) * h
    cost = lambda x, u: h * float(u @ u)  # noqa: E731
    cons = [opt.input_range_constraint(sys_d, [-0.6] * 3, [0.6] * 3)]
    term = [opt.state_range_constraint(sys_d, goal, goal)]
    t0 = time.perf_counter()
    sol = opt.solve_ocp(sys_d, timepts, np.zeros(6), cost, cons, terminal_constraints=term, print_summary=False)
    t_pc = time.perf_counter() - t0
    u = np.asarray(sol.inputs)
    J_pc = h * float(np.sum(u[:, :N] ** 2))
    x_end = np.asarray(sol.states)[:, -1]
    rows.append(["python-control solve_ocp (SLSQP)", "success" if sol.success else "failed", f"{J_pc:.8f}", sol.nit if hasattr(sol, "nit") else "-", fmt_time(t_pc)])
    ours = results["fatrop"]
    med_i, med_f = medians["ipopt"], medians["fatrop"]
    note = (
        f"Optimum: python-control {J_pc:.6f} vs omnictrl {ours.cost:.6f} (relative difference "
        f"{abs(J_pc - ours.cost) / ours.cost:.2e}); python-control's final-state error {np.abs(x_end - goal).max():.1e}. "
        f"Speed ratio python-control / omnictrl: {t_pc / med_i:.0f}x (IPOPT), {t_pc / med_f:.0f}x (FATROP)."
    )
    return table(["planner", "status", "cost [N^2 m^2 s]", "iterations", "median solve"], rows) + "\n\n" + note


WALLS = {
    "5 circles, gaps 0.2 m (the issue's wall)": [-1.0, -0.5, 0.0, 0.5, 1.0],
    "25 circles, y = -6 .. 6, no gap": list(np.arange(-6.0, 6.01, 0.5)),
    "24 circles, one gap of 0.5 m": list(np.arange(-6.0, -0.49, 0.5)) + list(np.arange(0.6, 6.11, 0.5)),
    "12 circles round the goal, closed": None,
}


def part_c(robot, repeat: int = 5) -> str:
    rows = []
    for name, ys in WALLS.items():
        if ys is None:
            ang = np.linspace(0, 2 * np.pi, 12, endpoint=False)
            obs = tuple(Obstacle(3 + np.cos(a), np.sin(a), 0.3) for a in ang)
        else:
            obs = tuple(Obstacle(1.5, float(y), 0.3) for y in ys)
        pr = PlanProblem(start=[0, 0, 0], goal=[3, 0, 0], objective="time", N=50, obstacles=obs)
        for solver in ("fatrop", "ipopt"):
            t0 = time.perf_counter()
            planner = Planner(robot, pr, solver=solver)
            build = time.perf_counter() - t0
            times = []
            for _ in range(repeat):
                t0 = time.perf_counter()
                res = planner.solve()
                times.append(time.perf_counter() - t0)
            v = res.verification
            rows.append(
                [
                    name,
                    solver,
                    res.status.value,
                    f"{res.T:.3f}" if v is not None else "-",
                    f"{res.problem.N} / {res.substeps}",
                    res.refinements,
                    "-" if v is None else f"{v.max_deviation:.1e}",
                    "-" if v is None else f"{v.min_clearance:.4f}",
                    "-" if v is None else f"{v.worst_limit_ratio:.4f}",
                    res.iterations,
                    fmt_time(statistics.median(times)),
                    f"{build:.2f} s",
                ]
            )
    return table(
        ["wall", "solver", "status", "T [s]", "N / substeps", "refinements", "max replay dev [m]", "min clearance [m]", "worst limit ratio", "iterations", "median solve + check", "build"],
        rows,
    )


def main() -> str:
    robot = oc.OmniRobot(oc.RobotParams())
    a = part_a(robot)
    b = part_b(robot)
    c = part_c(robot)
    load = " ".join(f"{v:.1f}" for v in os.getloadavg())
    return (
        f"Planning ({machine()}, load average {load}); medians over repeated cold solves, times are noisy.\n\n"
        f"(a) Minimum time around one obstacle, N = 50\n\n{a}\n\n"
        f"(b) Fixed-time minimum effort, N = 20, against python-control\n\n{b}\n\n"
        f"(c) Walls: minimum time (0, 0, 0) -> (3, 0, 0), N = 50, the plan's own check (1 ms replay)\n\n{c}\n"
    )


if __name__ == "__main__":
    print(main())
