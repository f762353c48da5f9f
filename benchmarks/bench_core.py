"""Core benchmark: model evaluation and a 10 s rollout at dt = 1 ms.

Peers, in the same run: a NumPy implementation of the same equations (evaluation), and
scipy.integrate.solve_ivp (RK45 and DOP853, NumPy right-hand side, dense output on the same
1 ms grid) at matched accuracy: the loosest tolerance, in decades, whose error against a
1e-13 DOP853 reference is no larger than omnictrl's RK4 error.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import fmt_time, machine, table, timeit

import omnictrl as oc
from omnictrl.codegen import compile_function

robot = oc.OmniRobot(oc.RobotParams())
Minv = np.linalg.inv(robot.Mbar)
B, m = robot.B, robot.params.m
X0 = np.array([0.0, 0.0, 0.0, 0.3, 0.1, 0.5])
TAU = np.array([0.05, -0.02, 0.03])  # spins up and drifts: a spiral, all states coupled
T, DT = 10.0, 1e-3


def rhs_numpy(t, x, tau=TAU):
    """The same model in NumPy (world frame, MODEL.md), for the peers."""
    c, s = np.cos(x[2]), np.sin(x[2])
    vx = c * x[3] + s * x[4]
    vy = -s * x[3] + c * x[4]
    om = x[5]
    nud = Minv @ (B @ tau - np.array([-m * om * vy, m * om * vx, 0.0]))
    ax, ay = nud[0] - om * vy, nud[1] + om * vx
    return np.array([x[3], x[4], x[5], c * ax - s * ay, s * ax + c * ay, nud[2]])


def rhs_numpy_batch(X, U):
    c, s = np.cos(X[:, 2]), np.sin(X[:, 2])
    vx = c * X[:, 3] + s * X[:, 4]
    vy = -s * X[:, 3] + c * X[:, 4]
    om = X[:, 5]
    w = U @ B.T - np.stack([-m * om * vy, m * om * vx, 0 * om], axis=1)
    nud = w @ Minv.T
    ax, ay = nud[:, 0] - om * vy, nud[:, 1] + om * vx
    return np.stack([X[:, 3], X[:, 4], X[:, 5], c * ax - s * ay, s * ax + c * ay, nud[:, 2]], axis=1)


def main() -> str:
    rows = []
    f = robot.forward_dynamics
    rng = np.random.default_rng(0)
    x1, u1 = rng.normal(size=6), rng.normal(size=3)
    assert np.allclose(np.asarray(f(x1, u1)).ravel(), rhs_numpy(0, x1, u1), atol=1e-12)
    t_ca = timeit(lambda: f(x1, u1), number=2000)
    t_np = timeit(lambda: rhs_numpy(0, x1, u1), number=2000)
    rows.append(["forward_dynamics, 1 state", fmt_time(t_ca), "NumPy rhs", fmt_time(t_np), f"{t_np / t_ca:.2f}"])

    N = 10_000
    Xb, Ub = rng.normal(size=(N, 6)), rng.normal(size=(N, 3))
    fm = f.map(N)
    assert np.allclose(np.asarray(fm(Xb.T, Ub.T)).T, rhs_numpy_batch(Xb, Ub), atol=1e-10)
    t_ca = timeit(lambda: fm(Xb.T, Ub.T), number=20)
    t_np = timeit(lambda: rhs_numpy_batch(Xb, Ub), number=20)
    rows.append([f"forward_dynamics.map, {N} states (VM)", fmt_time(t_ca), "NumPy vectorised", fmt_time(t_np), f"{t_np / t_ca:.2f}"])
    fmc = compile_function(fm)
    t_cc = timeit(lambda: fmc(Xb.T, Ub.T), number=20)
    rows.append([f"forward_dynamics.map, {N} states (compiled C)", fmt_time(t_cc), "NumPy vectorised", fmt_time(t_np), f"{t_np / t_cc:.2f}"])

    F = robot.discrete(DT)
    Fj = F.jacobian()  # noqa: F841 - building it once shows the SX Jacobian is cheap to get
    grid = np.arange(int(round(T / DT)) + 1) * DT
    # Reference: DOP853 at the tightest tolerance it takes (2.3e-14); the peers below use at
    # most 1e-13, so none of them is compared with itself. (RK4 with 0.1 ms steps is no better
    # a reference: 1e5 steps accumulate ~4e-11 of round-off.)
    Xref = solve_ivp(rhs_numpy, (0, T), X0, method="DOP853", rtol=2.3e-14, atol=1e-14, t_eval=grid).y.T
    ref_check = np.abs(oc.simulate(robot, X0, TAU, T=T, dt=DT, substeps=4).x - Xref).max()
    traj = oc.simulate(robot, X0, TAU, T=T, dt=DT)
    err_oc = np.abs(traj.x - Xref).max()
    t_oc = timeit(lambda: oc.simulate(robot, X0, TAU, T=T, dt=DT), repeat=7)
    oc.simulate(robot, X0, TAU, T=T, dt=DT, compiled=True)  # compile (or load from the disk cache)
    t_occ = timeit(lambda: oc.simulate(robot, X0, TAU, T=T, dt=DT, compiled=True), repeat=7)
    rows.append([f"rollout 10 s, dt 1 ms, RK4 mapaccum (VM), err {err_oc:.1e}", fmt_time(t_oc), "", "", ""])
    rows.append([f"rollout 10 s, dt 1 ms, RK4 mapaccum (compiled C), err {err_oc:.1e}", fmt_time(t_occ), "", "", ""])
    for meth in ("RK45", "DOP853"):
        for tol in 10.0 ** -np.arange(4, 14):  # 1e-4 ... 1e-13
            sol = solve_ivp(rhs_numpy, (0, T), X0, method=meth, rtol=tol, atol=tol, t_eval=grid)
            err = np.abs(sol.y.T - Xref).max()
            if err <= err_oc:
                break
        t_sp = timeit(lambda: solve_ivp(rhs_numpy, (0, T), X0, method=meth, rtol=tol, atol=tol, t_eval=grid), repeat=5)
        rows.append(
            [
                f"  vs solve_ivp {meth} rtol=atol={tol:.0e}, err {err:.1e}",
                "",
                f"solve_ivp {meth}",
                fmt_time(t_sp),
                f"{t_sp / t_oc:.2f} (VM), {t_sp / t_occ:.1f} (C)",
            ]
        )
    out = table(["task", "omnictrl", "peer", "peer time", "peer / omnictrl"], rows)
    return (
        f"Core model and rollout ({machine()}); medians, times are noisy.\n"
        f"Errors: max |x - reference| over the 1 ms grid, reference DOP853 at rtol 2.3e-14 "
        f"(RK4 with 4 substeps per ms agrees with it to {ref_check:.1e}). Matched accuracy: the "
        f"loosest tolerance (in decades) whose error is at most omnictrl's.\n\n{out}\n"
    )


if __name__ == "__main__":
    print(main())
