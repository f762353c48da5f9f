"""Trajectory optimisation against analytic optima and independent checks."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.geometry import footprint_radius
from omnictrl.planning import (
    DirectCollocation,
    MultipleShooting,
    Obstacle,
    Planner,
    PlanProblem,
    PlanStatus,
    Waypoint,
    plan,
)

NO_SPEED_LIMIT = oc.Limits(tau_max=0.6, omega_max=math.inf)


def _max_force_along(robot, d, tau_max):
    """Largest body force along unit d with no torque and |tau_i| <= tau_max: an LP."""
    from scipy.optimize import linprog

    n = robot.nu
    # variables (tau, F): maximise F s.t. B tau = F [d, 0].
    A_eq = np.hstack([robot.B, -np.array([[d[0]], [d[1]], [0.0]])])
    res = linprog(np.r_[np.zeros(n), -1.0], A_eq=A_eq, b_eq=np.zeros(3), bounds=[(-tau_max, tau_max)] * n + [(0, None)])
    assert res.status == 0
    return res.x[-1]


@pytest.mark.parametrize("robot_name, goal", [("robot3", (1.5, 0.8)), ("robot3", (0.0, 1.2)), ("robot4", (1.0, -1.0))])
def test_minimum_time_straight_line_is_the_bang_bang_optimum(request, robot_name, goal):
    """Rest to rest at fixed heading, torque limit only: accelerate at the largest force the
    layout's force hexagon gives along the line for half the time, then brake.

    With the heading fixed, H = 0 and the body obeys mbar qdd = F, F in the (rotated) force
    polytope {B tau : |tau_i| <= tau_max, no torque}. For a double integrator with a convex
    symmetric control set the rest-to-rest minimum time over a distance D is 2 sqrt(D / a_max)
    with a_max the largest acceleration along the line (a support-function argument), hence
    T* = 2 sqrt(D mbar / F_max(d)). For three wheels F_max(d) = tau_max / max_i |(B^-1 [d, 0])_i|;
    in general an LP.
    """
    robot = request.getfixturevalue(robot_name)
    D = math.hypot(*goal)
    d = np.array(goal) / D
    F = _max_force_along(robot, d, 0.6)
    if robot.nu == 3:
        assert F == pytest.approx(0.6 / np.abs(np.linalg.solve(robot.B, [d[0], d[1], 0.0])).max(), rel=1e-9)
    T_star = 2 * math.sqrt(D * robot.Mbar[0, 0] / F)
    pr = PlanProblem(start=[0, 0, 0], goal=[*goal, 0.0], objective="time", N=40, limits=NO_SPEED_LIMIT, fixed_heading=0.0)
    res = plan(robot, pr, solver="ipopt", strict=True)
    assert res.T == pytest.approx(T_star, rel=0.01)
    # Bang-bang: the limiting wheel sits at the torque bound all the way.
    assert np.abs(res.trajectory.u).max() == pytest.approx(0.6, rel=1e-4)


def test_obstacles_are_cleared_by_the_margin_everywhere(robot3):
    obs = (Obstacle(1.0, 0.5, 0.2), Obstacle(1.6, 1.2, 0.15))
    pr = PlanProblem(start=[0, 0, 0], goal=[2.2, 1.6, 1.0], objective="time", N=40, obstacles=obs, margin=0.05)
    res = plan(robot3, pr, solver="fatrop", strict=True)
    fine, dev = res.replay(robot3, dt=1e-3)
    assert dev < 1e-4
    rr = footprint_radius(robot3.params)
    for o in obs:
        for x in (res.trajectory.x, fine.x):
            clearance = np.hypot(x[:, 0] - o.x, x[:, 1] - o.y) - o.radius - rr
            assert clearance.min() >= 0.05
    # The obstacles matter: the unobstructed plan is faster.
    free = plan(robot3, PlanProblem(start=[0, 0, 0], goal=[2.2, 1.6, 1.0], objective="time", N=40), strict=True)
    assert free.T < res.T


def test_transcriptions_and_solvers_agree(robot3):
    pr_e = PlanProblem(start=[0, 0, 0], goal=[1.0, 0.5, 0.8], objective="effort", T=3.0, N=20, obstacles=(Obstacle(0.5, 0.3, 0.1),))
    pr_t = PlanProblem(start=[0, 0, 0], goal=[1.0, 0.5, 0.8], objective="time", N=20, obstacles=(Obstacle(0.5, 0.3, 0.1),))
    costs, times = [], []
    for method in (MultipleShooting(), DirectCollocation()):
        for solver in ("ipopt", "fatrop"):
            costs.append(plan(robot3, pr_e, method=method, solver=solver, strict=True).cost)
            times.append(plan(robot3, pr_t, method=method, solver=solver, strict=True).T)
    # Same transcription, either solver: the same optimum to solver tolerance.
    assert costs[0] == pytest.approx(costs[1], rel=1e-5) and costs[2] == pytest.approx(costs[3], rel=1e-5)
    assert times[0] == pytest.approx(times[1], rel=1e-5) and times[2] == pytest.approx(times[3], rel=1e-5)
    # Across transcriptions: the same continuous optimum up to discretisation error.
    assert costs[0] == pytest.approx(costs[2], rel=0.01)
    assert times[0] == pytest.approx(times[2], rel=0.005)


def test_goal_inside_an_obstacle_is_reported_infeasible(robot3):
    pr = PlanProblem(start=[0, 0, 0], goal=[2, 1, 0], objective="time", N=20, obstacles=(Obstacle(2.05, 1.0, 0.3),))
    res = plan(robot3, pr)
    assert res.status is PlanStatus.INFEASIBLE and not res.success
    assert "goal" in res.message and "obstacle 0" in res.message and "Hint" in res.message
    with pytest.raises(oc.SolverFailed, match="goal"):
        plan(robot3, pr, strict=True)


def test_too_short_fixed_time_is_diagnosed(robot3):
    # 3 m in 0.5 s needs ~10x the torque limit.
    pr = PlanProblem(start=[0, 0, 0], goal=[3, 0, 0], objective="effort", T=0.5, N=20)
    res = plan(robot3, pr, options=oc.NLPOptions(max_iter=200))
    assert not res.success
    assert res.status in (PlanStatus.INFEASIBLE, PlanStatus.MAX_ITER)
    assert res.violations and "Hint" in res.message


def test_the_planners_nlp_options(robot3):
    # NLPOptions fields left at None take the planner's defaults; the deprecated SolverOptions
    # gives the same options (it warns); a time limit reaches IPOPT and fails the plan, said so.
    pr = PlanProblem(start=[0, 0, 0], goal=[1, 0, 0], objective="energy", T=2.0, N=10)
    planner = oc.Planner(robot3, pr, options=oc.NLPOptions(max_iter=200))
    assert planner.options == oc.NLPOptions(tol=1e-7, max_iter=200, time_limit=math.inf, compiled=False, verbose=False, mu_init=1e-2,
                                            jit_flags=oc.planning.PLAN_NLP.jit_flags, extra={})  # fmt: skip
    with pytest.warns(DeprecationWarning, match=r"^omnictrl: SolverOptions\(\.\.\.\) is deprecated .*use NLPOptions") as warned:
        old = oc.planning.SolverOptions(max_iter=200)
    assert warned[0].filename == __file__
    assert oc.Planner(robot3, pr, options=old).options == planner.options
    with pytest.raises(oc.ConfigError, match=r"^options = .*must be an NLPOptions"):
        oc.Planner(robot3, pr, options={"max_iter": 200})
    late = plan(robot3, pr, options=oc.NLPOptions(time_limit=1e-9))
    assert late.status is PlanStatus.TIME_LIMIT and not late.success
    assert re.match(r"ipopt stopped at the time limit \(1e-09 s\) after \d+ iterations \(Maximum_(Wall|Cpu)Time_Exceeded\)", late.message)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_planning_a_paper_case_recovers_its_torques(robot3, k):
    """Minimum effort between a case's start and its state after T: constant torques.

    The double integrator's minimum-norm controls are affine in time, u = a + b (T - t); the
    case's constant torques reach the end state with b = 0, so they are the optimum.
    """
    case = oc.paper_case(k, robot3)
    x_end = case.closed_form(robot3, [case.T])[0]
    pr = PlanProblem(start=case.x0, goal=x_end, objective="effort", T=case.T, N=20, limits=oc.Limits(tau_max=1.0, omega_max=math.inf))
    res = plan(robot3, pr, strict=True)
    np.testing.assert_allclose(res.trajectory.u, np.tile(case.tau, (20, 1)), rtol=0, atol=1e-6 * np.abs(case.tau).max() + 1e-9)


def test_energy_objective_accounts_power_correctly(robot3):
    """Rest to rest without friction the mechanical work integrates to the kinetic-energy
    change, zero, so the electrical energy is c x effort and both objectives pick one plan."""
    kw = dict(start=[0, 0, 0], goal=[1.0, 0.4, 0.5], T=3.0, N=30)
    eff = plan(robot3, PlanProblem(objective="effort", **kw), strict=True)
    en = plan(robot3, PlanProblem(objective="energy", **kw), strict=True)
    c = oc.planning.DEFAULT_COPPER_LOSS
    assert en.cost == pytest.approx(c * eff.cost, rel=1e-3)
    np.testing.assert_allclose(en.trajectory.u, eff.trajectory.u, atol=2e-3 * np.abs(eff.trajectory.u).max())


def test_waypoints_fixed_heading_and_warm_start(robot3):
    wp = Waypoint(1.0, 1.0, at=0.5)
    pr = PlanProblem(start=[0, 0, 0], goal=[2, 0, 0], objective="time", N=30, waypoints=(wp,), fixed_heading=0.0)
    planner = Planner(robot3, pr, solver="fatrop")
    cold = planner.solve()
    assert cold.success
    np.testing.assert_allclose(cold.trajectory.x[15, :2], [1.0, 1.0], atol=1e-7)
    assert np.abs(cold.trajectory.x[:, 2]).max() < 1e-7
    # From its own optimum the solve is no longer than cold (interior-point solvers gain little
    # there: the many active path rows, on the nodes and between them, must be re-approached).
    warm = planner.solve(guess=cold)
    assert warm.success and warm.iterations <= cold.iterations
    assert warm.T == pytest.approx(cold.T, rel=1e-6)
    # Replanning to a new goal with the same built solver.
    moved = planner.solve(goal=[2.5, 0.5, 0.0])
    assert moved.success and moved.trajectory.x[-1, 0] == pytest.approx(2.5, abs=1e-8)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(objective="fastest"), "objective = 'fastest'"),
        (dict(objective="time", T=2.0), r"PlanProblem\.T = 2\.0.*None"),
        (dict(N=1), r"PlanProblem\.N = 1"),
        (dict(goal=[1, 2]), r"PlanProblem\.goal"),
        (dict(objective="mix", weights={"speed": 1.0}), "weights"),
        (dict(fixed_heading=0.5), r"PlanProblem\.start.*fixed_heading"),
        (dict(obstacles=((1, 1, 0.2),)), r"obstacles\[0\]"),
    ],
)
def test_problem_validation(kwargs, match):
    base = dict(start=[0, 0, 0], goal=[1, 1, 0])
    base.update(kwargs)
    with pytest.raises(oc.ConfigError, match=match):
        PlanProblem(**base)


def test_mix_objective_trades_time_for_effort(robot3):
    kw = dict(start=[0, 0, 0], goal=[1.5, 0.5, 0.0], N=25)
    fast = plan(robot3, PlanProblem(objective="mix", weights={"time": 1.0, "effort": 1.0}, **kw), strict=True)
    slow = plan(robot3, PlanProblem(objective="mix", weights={"time": 1.0, "effort": 100.0}, **kw), strict=True)
    assert slow.T > fast.T
    assert np.sum(slow.trajectory.u**2) * slow.T / 25 < np.sum(fast.trajectory.u**2) * fast.T / 25
