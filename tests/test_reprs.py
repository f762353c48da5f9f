"""Every result prints as a few readable lines with its status and key figures, not as a
dataclass dump of whole arrays (``print(report)`` once wrote thousands of numbers)."""

from __future__ import annotations

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.inverse import replay_feedforward
from omnictrl.mpc import ControlStep
from omnictrl.tuning import analyse_loop, design_pi


def shown(obj: object, kind: str) -> str:
    text = repr(obj)
    assert str(obj) == text
    assert text.startswith(kind), text
    lines = text.splitlines()
    assert len(lines) < 15 and len(text) < 1500, text
    assert max(len(ln) for ln in lines) < 300, text
    assert "array(" not in text and "..., " not in text, text
    return text


def g(v: float, digits: int = 4) -> str:
    return f"{v:.{digits}g}"


@pytest.fixture(scope="module")
def robot():
    return oc.OmniRobot(oc.RobotParams())


def test_trajectory(robot):
    case = oc.paper_case(2, robot)
    tr = oc.simulate(robot, case.x0, case.tau, T=case.T, dt=1e-3, name="case2")  # 10001 samples
    text = shown(tr, "Trajectory 'case2'")
    for figure in ("10001 samples", "dt 0.001 s", "3 wheels", f"phi {tr.x[-1, 2]:.4f} rad", f"{g(np.abs(tr.omega).max())} rad/s", f"{g(np.abs(tr.u).max())} N m"):
        assert figure in text, (figure, text)


def test_feasibility_report_and_replay(robot):
    fast = oc.Lemniscate(amplitude=1.0, period=6.0)
    rep = oc.check_feasibility(robot, fast, fast.grid(0.01))
    text = shown(rep, "FeasibilityReport 'lemniscate': INFEASIBLE")
    assert f"peak torque {g(rep.peak_torque.max())} of 0.6 N m ({100 * rep.torque_usage:.0f} %)" in text
    assert f"peak wheel speed {g(rep.peak_speed.max())} of 25 rad/s" in text
    assert "wheel-speed limit exceeded during [0.000, " in text
    slow = oc.Lemniscate(amplitude=1.0, period=20.0)
    assert "FEASIBLE (2001 samples, t = 0 .. 20 s)" in shown(oc.check_feasibility(robot, slow, slow.grid(0.01)), "FeasibilityReport")

    replay = replay_feedforward(robot, fast, 2.0)
    text = shown(replay, "ReplayResult (saturated at tau_max)")
    assert f"max deviation {g(replay.position_deviation.max(), 3)} m" in text
    assert "LIMITS VIOLATED: wheel speed over 25 rad/s" in text


def test_limit_report_and_check(robot):
    case = oc.paper_case(2, robot)
    tr = oc.simulate(robot, case.x0, case.tau, T=case.T, dt=1e-3)
    rep = oc.limits.limit_report(tr, robot.params.limits)
    text = shown(rep, "LimitReport: LIMITS VIOLATED")
    assert "wheel speed over 25 rad/s in" in text and f"worst {rep.speed.ratio_text}" in text
    assert "torque within 0.6 N m" in text
    assert shown(rep.torque, "LimitCheck(limit: torque within 0.6 N m")


def test_plan_result_and_verification(robot):
    problem = oc.PlanProblem(start=[0, 0, 0], goal=[1, 0.5, 0.5], objective="time", N=10, obstacles=(oc.Obstacle(0.5, 0.35, 0.1),))
    res = oc.plan(robot, problem, solver="ipopt")
    assert res.success
    text = shown(res, "PlanResult: solved")
    for figure in (f"T = {g(res.T)} s", f"N = {res.problem.N}", "objective time, cost", "ipopt, multiple-shooting", f"{res.iterations} iterations", "replay check passed", f"min clearance {g(res.min_clearance)} m"):
        assert figure in text, (figure, text)
    text = shown(res.verification, "Verification: passed on a ")
    assert f"max deviation {g(res.max_replay_deviation, 3)} m" in text and "obstacle 0" in text
    assert f"worst limit ratio {res.worst_limit_ratio:.4f}" in text

    short = oc.plan(robot, oc.PlanProblem(start=[0, 0, 0], goal=[2, 1, 1.57], objective="energy", N=10, T=0.3))
    text = shown(short, "PlanResult: infeasible, no plan computed")
    assert "message: the duration is too short" in text


def test_closed_loop_result_and_control_step(robot):
    ctrl = oc.NMPC(robot, horizon=5, dt=0.05)
    res = oc.closed_loop(robot, ctrl, oc.Lemniscate(), 0.5)
    text = shown(res, "ClosedLoopResult 'NMPC (rti) on lemniscate': 10 samples over 0.5 s")
    rmse = np.sqrt(np.mean(res.position_error**2)) * 1e3
    assert f"position RMSE {g(rmse)} mm" in text and "fallbacks 0" in text and "limits ok" in text
    assert "solve time median" in text and " ms" in text

    step = ctrl.step(np.zeros(6), 0.0)
    text = shown(step, f"ControlStep {step.status}: u = [")
    assert f"{g(step.u[0])}" in text and "N m" in text and "prediction over 5 steps" in text
    text = shown(ControlStep(u=np.zeros(3), status="safe", message="OSQP: primal infeasible " * 20), "ControlStep safe: u = [0, 0, 0] N m")
    assert "message: OSQP: primal infeasible" in text


def test_loop_report(robot):
    gains = design_pi(robot, 20, 60)
    rep = analyse_loop(robot, gains)
    text = shown(rep, "LoopReport: kp")
    assert f"kp {g(gains.kp)} N m s/rad, ki {g(gains.ki)} N m/rad" in text
    assert f"PM {rep.phase_margins[0]:.1f} deg at {rep.crossovers[0]:.3g} rad/s" in text
    assert f"Ms {rep.Ms:.3f}" in text and "overshoot" in text


def test_paper_case(robot):
    case = oc.paper_case(1, robot)
    text = shown(case, "PaperCase 1: Case 1: 1 N along X")
    assert f"{g(case.tau[2])}" in text and "N m for 10 s" in text and "expected: motion along X only" in text
