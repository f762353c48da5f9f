"""A plan is "solved" only if it passes its own check (issue 13, finding 1; finding 8's hint).

Every check here is independent of the planner's own verification code where it matters: the
replay is re-simulated with ``oc.simulate`` and clearances are recomputed from the replay.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.geometry import footprint_radius
from omnictrl.planning import MultipleShooting, Obstacle, PlanProblem, PlanStatus, VerifyOptions, plan, verify_plan

WALL = tuple(Obstacle(1.5, y, 0.3) for y in (-1.0, -0.5, 0.0, 0.5, 1.0))


def _replay(robot, res, dt=1e-3):
    """Independent 1 ms replay of the plan's torques, held over each interval."""
    tr = res.trajectory
    h = tr.t[1] - tr.t[0]
    m = math.ceil(h / dt - 1e-9)
    return oc.simulate(robot, tr.x[0], np.repeat(tr.u, m, axis=0), T=h * tr.K, dt=h / m), m


def _clearances(x, obstacles, rr):
    return np.array([np.hypot(x[:, 0] - o.x, x[:, 1] - o.y) - o.radius - rr for o in obstacles])


def test_wall_without_a_gap_is_passed_around_and_the_plan_checks_itself(robot3):
    """The issue's wall: 5 circles of radius 0.3 with 0.2 m gaps, robot radius 0.156 + margin
    0.05: no gap is wide enough (0.412 m needed), but the wall ends at |y| = 1.3, so the way
    round it is the answer. Before: "solved", T = 56 s, the replay 1.1 m off and through the
    obstacles."""
    pr = PlanProblem(start=[0, 0, 0], goal=[3, 0, 0], objective="time", N=30, obstacles=WALL)
    res = plan(robot3, pr, solver="fatrop")
    assert res.status is PlanStatus.SOLVED, res.message
    ver = res.verification
    assert ver is not None and ver.passed and not ver.failures
    fine, m = _replay(robot3, res)
    rr = footprint_radius(robot3.params)
    # The replay follows the plan, keeps the margin from every obstacle and all limits.
    assert np.hypot(*(fine.x[::m, :2] - res.trajectory.x[:, :2]).T).max() < 1e-3
    assert _clearances(fine.x, WALL, rr).min() >= pr.margin - 1e-9
    assert np.abs(fine.omega).max() <= robot3.params.limits.omega_max * (1 + 1e-3)
    # It goes round the end of the wall, in a time of the right size: the proven lower bound
    # for the way round (~4.4 m at 1.33 m/s top speed) is ~4 s.
    assert np.abs(fine.x[:, 1]).max() > 1.3 + rr + pr.margin
    assert 3.9 < res.T < 6.0
    # The figures are in the result and its summary.
    s = res.summary()
    assert s["max replay deviation [m]"] == pytest.approx(ver.max_deviation) and ver.max_deviation < 1e-3
    assert s["min clearance on replay [m]"] == pytest.approx(_clearances(ver.replay.x, WALL, rr).min())
    assert 0.9 < s["worst limit ratio"] <= 1 + 1e-3
    json.dumps(s, allow_nan=False)


def test_wall_with_a_real_gap_is_passed_through_the_gap(robot3):
    """Gap 0.5 m between circle edges (centres at -0.5 and 0.6), more than the 0.412 m the
    robot and its margin need; the way round would be twice as long."""
    obs = tuple(Obstacle(1.5, y, 0.3) for y in (-2.0, -1.5, -1.0, -0.5, 0.6, 1.1, 1.6, 2.1))
    pr = PlanProblem(start=[0, 0, 0], goal=[3, 0, 0], objective="time", N=30, obstacles=obs)
    res = plan(robot3, pr, solver="fatrop")
    assert res.success and res.verification.passed, res.message
    fine, _ = _replay(robot3, res)
    rr = footprint_radius(robot3.params)
    assert _clearances(fine.x, obs, rr).min() >= pr.margin - 1e-9
    k = np.argmin(np.abs(fine.x[:, 0] - 1.5))
    assert -0.2 < fine.x[k, 1] < 0.3  # through the gap
    assert res.T < 4.0


@pytest.mark.parametrize("gap_deg", [0.0, 50.0])
def test_closed_wall_is_infeasible_and_named(robot3, gap_deg):
    """Circles all round the goal, overlapping, or with one gap (0.25 m between edges)
    narrower than the robot and its margin need (0.41 m): no plan exists, and the message says
    so before any solve."""
    if gap_deg == 0:
        ang = np.radians(np.linspace(0.0, 360.0, 12, endpoint=False))
    else:
        ang = np.radians(np.linspace(gap_deg / 2, 360 - gap_deg / 2, 11))
    obs = tuple(Obstacle(3 + 1.0 * math.cos(a), 1.0 * math.sin(a), 0.3) for a in ang)
    pr = PlanProblem(start=[0, 0, 0], goal=[3, 0, 0], objective="time", N=10, obstacles=obs)
    res = plan(robot3, pr)
    assert res.status is PlanStatus.INFEASIBLE and res.iterations == 0
    assert "no gap" in res.message and "obstacles 0, 1" in res.message and "Hint" in res.message
    assert res.verification is None
    json.dumps(res.summary(), allow_nan=False)


def test_a_plan_failing_its_check_is_refined_or_reported(robot3):
    """One RK4 step over 1.2 s intervals while spinning 20 rad is not the dynamics: the NLP
    converges, the replay ends metres away. Without refinement that is a failure that says
    what and when; with it, more substeps and a warm-started re-solve give a checked plan."""
    pr = PlanProblem(start=[0, 0, 0], goal=[2, 1, 20], objective="effort", T=12.0, N=10)
    coarse = MultipleShooting(substeps=1)
    bad = plan(robot3, pr, method=coarse, solver="fatrop", verify=VerifyOptions(max_refinements=0))
    assert bad.status is PlanStatus.VERIFICATION_FAILED and not bad.success
    assert "departs from the plan by" in bad.message and "t = " in bad.message
    assert bad.verification.max_deviation > 0.1
    with pytest.raises(oc.SolverFailed, match="failed its own check"):
        plan(robot3, pr, method=coarse, solver="fatrop", verify=VerifyOptions(max_refinements=0), strict=True)
    good = plan(robot3, pr, method=coarse, solver="fatrop")
    assert good.success and good.refinements >= 1 and good.substeps > 1
    fine, m = _replay(robot3, good)
    assert np.hypot(*(fine.x[::m, :2] - good.trajectory.x[:, :2]).T).max() < 1e-3
    np.testing.assert_allclose(fine.x[-1, :3], [2, 1, 20], atol=1e-3)


def test_substeps_follow_the_interval_length(robot3):
    """The default transcription sizes its RK4 steps from T / N (here 24 s / 10 intervals)."""
    from omnictrl.planning import Planner

    pr = PlanProblem(start=[0, 0, 0], goal=[1, 0, 0], objective="effort", T=24.0, N=10)
    planner = Planner(robot3, pr)
    w_max = oc.planning.freespace.MotionBounds.of(robot3, robot3.params.limits).w_max
    assert planner.method.substeps == math.ceil(2.4 / (1.0 / w_max))
    assert Planner(robot3, PlanProblem(start=[0, 0, 0], goal=[1, 0, 0], objective="effort", T=2.0, N=20)).method.substeps == 1


def test_verify_plan_finds_a_cut_through_an_obstacle_between_nodes(robot3):
    """A plan whose nodes all clear an obstacle but whose motion cuts it: named, with when."""
    free = plan(robot3, PlanProblem(start=[0, 0, 0], goal=[2, 0, 0], objective="effort", T=3.0, N=4), strict=True)
    # Nodes at x = 0, 0.31, 1, 1.69, 2: an obstacle at x = 0.62 lies between two of them.
    rr = footprint_radius(robot3.params)
    o = Obstacle(0.62, 0.0, 0.05)
    assert (_clearances(free.trajectory.x, (o,), rr) > 0.05).all()
    pr = PlanProblem(start=[0, 0, 0], goal=[2, 0, 0], objective="effort", T=3.0, N=4, obstacles=(o,))
    ver = verify_plan(robot3, free.trajectory, pr, robot3.params.limits, rr, VerifyOptions())
    assert not ver.passed and ver.clearance_obstacle == 0 and ver.min_clearance < 0
    assert "overlaps obstacle 0" in ver.failures[0] and "t = " in ver.failures[0]


def test_segments_between_check_points_stay_clear(robot3):
    """Long intervals and no midpoints: the segments joining the nodes, not only the nodes,
    keep the clearance (before: the chord between two nodes cut into the margin)."""
    o = Obstacle(1.0, 0.0, 0.05)
    pr = PlanProblem(start=[0, 0, 0], goal=[2, 0, 0], objective="time", N=6, obstacles=(o,))
    res = plan(robot3, pr, solver="ipopt", method=MultipleShooting(substeps=1, check_midpoints=False), verify=VerifyOptions(max_refinements=0))
    assert res.raw is not None and not res.violations  # the NLP itself converged
    X, c = res.trajectory.x[:, :2], np.array([o.x, o.y])
    rr = footprint_radius(robot3.params)
    for a, b in zip(X[:-1], X[1:]):
        s = np.clip((c - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        assert np.hypot(*(a + s * (b - a) - c)) - o.radius - rr >= pr.margin


def test_too_short_a_duration_is_named_as_the_cause(robot3):
    """Finding 8: 3 m in 2.9 s is just above the proven bound (2.87 s) but below what the
    wheels can do; IPOPT fails on the dynamics rows, and the hint used to say "increase N"."""
    pr = PlanProblem(start=[0, 0, 0], goal=[3, 0, 0], objective="effort", T=2.9, N=20)
    res = plan(robot3, pr, solver="ipopt")
    assert res.status is PlanStatus.INFEASIBLE
    assert "duration" in res.message and "increase N" not in res.message
    # Below the proven bound: reported before solving, with the bound.
    short = plan(robot3, PlanProblem(start=[0, 0, 0], goal=[3, 0, 0], objective="effort", T=2.5, N=20))
    assert short.status is PlanStatus.INFEASIBLE and short.iterations == 0
    assert "duration is too short" in short.message and "2.87" in short.message
    s = short.summary()
    assert s["cost"] is None and s["cost reason"] and s["verification"]["passed"] is False
    json.dumps(s, allow_nan=False)


def test_cli_plan_reports_the_check(tmp_path, capsys):
    from omnictrl.cli import main

    out = tmp_path / "p"
    rc = main(["plan", "--goal", "1.5,0,0", "--N", "20", "--obstacle", "0.75,0.3,0.1", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0 and "min clearance" in text and "worst limit ratio" in text and "deviation" in text
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "solved" and s["verification"]["passed"] is True
    assert s["max replay deviation [m]"] < 1e-3 and s["min clearance on replay [m]"] >= 0.05 and s["worst limit ratio"] <= 1.001
    assert (out / "plan.png").stat().st_size > 0
