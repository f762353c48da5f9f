"""The wheel-velocity loop, its tuning with python-control, sweeps and the comparison."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

import omnictrl as oc
from omnictrl.sweep import SweepTask, grid_points, monte_carlo_points, read_table, run_sweep
from omnictrl.tuning import analyse_loop, body_step_response, design_pi, linearize, nonlinear_step_response, robot_nlsys
from omnictrl.velocity_loop import FeedForward, PIGains, VelocityLoop


@pytest.fixture(scope="module")
def free_robot():
    return oc.OmniRobot(oc.RobotParams(limits=oc.Limits(omega_max=math.inf)))


@pytest.fixture(scope="module")
def gains(free_robot):
    return design_pi(free_robot, 20.0, 60.0)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_wheel_speed_profiles_of_the_paper_cases(free_robot, gains, k):
    """Set-points = the case's wheel-speed profile, no pose loop, no feed-forward: the loop
    alone reproduces the motion; the quantities the paper says stay put do, to round-off."""
    robot = free_robot
    case = oc.paper_case(k, robot)
    loop = VelocityLoop(robot, gains, dt=0.005, pose_gain=None, feedforward=False)
    res = oc.closed_loop(robot, loop, case.reference(robot), case.T, x0=case.x0)
    x = res.trajectory.x
    if k == 1:
        assert np.abs(x[:, [1, 2]]).max() < 1e-12 and res.position_error.max() < 1e-3
    if k == 2:
        assert np.abs(x[:, [0, 1]]).max() < 1e-12 and np.abs(res.heading_error).max() < 0.02
    if k == 3:
        phi0 = case.x0[2]
        off = -(x[:, 0] - 1) * math.sin(phi0) + (x[:, 1] - 1) * math.cos(phi0)
        assert np.abs(off).max() < 1e-12 and np.abs(x[:, 2] - phi0).max() < 1e-12 and res.position_error.max() < 1e-3
    # Wheel speeds follow the profile: error of a type-2 loop on a ramp decays to zero.
    w_ref = np.asarray(robot.mapped("wheel_speeds", x.shape[0])(res.reference.T)).T
    assert np.abs(res.trajectory.omega - w_ref)[-100:].max() < 1e-3


def test_step_settles_as_designed_in_the_nonlinear_loop(free_robot, gains):
    lin = body_step_response(free_robot, gains)["info"]
    nl = nonlinear_step_response(free_robot, gains, v=0.05, dt=1e-3)
    assert np.abs(nl["result"].trajectory.u).max() < 0.6  # the check is in the linear range
    info = nl["info"]
    assert info["RiseTime"] == pytest.approx(lin["RiseTime"], rel=0.05)
    assert info["SettlingTime"] == pytest.approx(lin["SettlingTime"], rel=0.05)
    assert info["Overshoot"] == pytest.approx(lin["Overshoot"], abs=2.0)


def test_margins_agree_with_an_independent_frequency_sweep(free_robot, gains):
    rep = analyse_loop(free_robot, gains)
    P = linearize(free_robot)
    A, B, C = P.A, P.B, P.C
    w = np.logspace(-1, 3, 200001)
    for i in range(rep.modes.shape[1]):
        v = rep.modes[:, i]
        # Plant along the mode, C (jw I - A)^-1 B, evaluated with numpy.
        bi, ci = B @ v, v @ C
        Pj = np.array([ci @ np.linalg.solve(1j * wk * np.eye(A.shape[0]) - A, bi) for wk in w[::50]])
        Pj = np.interp(w, w[::50], Pj.real) + 1j * np.interp(w, w[::50], Pj.imag)
        L = (gains.kp + gains.ki / (1j * w)) * Pj
        k = np.flatnonzero(np.diff(np.sign(np.abs(L) - 1.0)))[0]
        wc = w[k]
        pm = 180.0 + np.degrees(np.angle(L[k]))
        assert wc == pytest.approx(rep.crossovers[i], rel=1e-3)
        assert pm == pytest.approx(rep.phase_margins[i], abs=0.05)
        assert np.all(np.degrees(np.angle(L)) > -180.0)  # never crosses -180: infinite gain margin
    assert np.all(np.isinf(rep.gain_margins))
    assert rep.coupling < 1e-12  # identical PIs on a symmetric layout: the modes decouple
    assert 1.0 < rep.Ms < 1.5


def test_design_reaches_the_requested_margin_on_a_diagonal_loop(free_robot, gains):
    """The design is exact for the loop it was made for: P_11 times the PI."""
    P = linearize(free_robot)
    L11 = ct.series(ct.tf([gains.kp, gains.ki], [1, 0]), ct.tf(P[0, 0]))
    gm, pm, _, wc = ct.margin(L11)
    assert wc == pytest.approx(20.0, rel=1e-6) and pm == pytest.approx(60.0, abs=1e-6)
    with pytest.raises(oc.ConfigError, match="phase_margin = 95"):
        design_pi(free_robot, 20.0, 95.0)
    with pytest.raises(oc.ConfigError, match="bandwidth"):
        design_pi(free_robot, -1.0, 60.0)
    with pytest.raises(oc.ConfigError, match=r"PIGains\.kp"):
        PIGains(kp=-1.0, ki=1.0)


def test_antiwindup_limits_the_overshoot_of_a_saturated_step(free_robot, gains):
    ref = oc.ConstantAcceleration([0, 0, 0], [0.8, 0, 0], [0, 0, 0], duration=2.0)

    def overshoot(aw):
        loop = VelocityLoop(free_robot, gains, dt=1e-3, pose_gain=None, feedforward=False, antiwindup=aw)
        res = oc.closed_loop(free_robot, loop, ref, 2.0, x0=np.zeros(6), dt_plant=2e-4)
        assert np.abs(res.trajectory.u).max() == pytest.approx(0.6)  # saturated
        return res.fine.x[:, 3].max() / 0.8 - 1.0

    with_aw, without = overshoot(True), overshoot(False)
    assert with_aw < 0.5 * without


def test_nlsys_export_simulates_like_omnictrl(robot3):
    sys = robot_nlsys(robot3)
    t = np.linspace(0, 1.0, 101)
    tau = np.array([0.05, -0.02, 0.03])
    x0 = np.array([0, 0, 0.2, 0.1, 0.0, 0.3])
    resp = ct.input_output_response(sys, t, np.tile(tau, (101, 1)).T, x0, solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-12})
    ours = oc.simulate(robot3, x0, tau, T=1.0, dt=0.01)
    np.testing.assert_allclose(np.asarray(resp.states).T, ours.x, atol=1e-8)
    np.testing.assert_allclose(np.asarray(resp.outputs).T, ours.omega, atol=1e-7)


def test_pose_loop_and_feedforward_under_mismatch(robot3, gains):
    plant = oc.OmniRobot(robot3.params.scaled(mass=1.2, Iz=1.2, friction=2e-3))
    ref = oc.Lemniscate(amplitude=1.0, period=20.0)
    loop = oc.closed_loop(plant, VelocityLoop(robot3, gains, dt=0.005), ref, 20.0)
    ff = oc.closed_loop(plant, FeedForward(robot3, dt=0.005), ref, 20.0)
    assert loop.summary()["position RMSE [m]"] < 1e-3
    assert ff.summary()["position RMSE [m]"] > 0.1  # open loop drifts: feedback is needed
    assert np.abs(loop.trajectory.u).max() <= robot3.params.limits.tau_max


@pytest.mark.slow
def test_interrupted_sweep_resumes_to_the_same_table(tmp_path):
    pts = grid_points([10.0, 20.0], [45.0, 60.0]) + [p for p in monte_carlo_points(2, bandwidth=20.0, phase_margin=60.0, seed=1)]
    pts = [oc.sweep.SweepPoint(i, p.bandwidth, p.phase_margin, p.mass, p.Iz, p.friction) for i, p in enumerate(pts)]
    task = SweepTask(T=2.0)
    full = tmp_path / "full.csv"
    run_sweep(pts, task, full, max_workers=2)

    part = tmp_path / "part.csv"

    class Interrupt(Exception):
        pass

    def stop_after_two(done, total, row):
        if done == 2:
            raise Interrupt

    with pytest.raises(Interrupt):
        run_sweep(pts, task, part, max_workers=2, progress=stop_after_two)
    partial_rows = part.read_text().splitlines()
    assert 3 <= len(partial_rows) < len(pts) + 1  # header + what finished before the interrupt
    seen = []
    run_sweep(pts, task, part, max_workers=2, progress=lambda d, t, r: seen.append(r["id"]))
    assert len(seen) == len(pts) - (len(partial_rows) - 1)  # only the missing points ran
    assert part.read_text() == full.read_text()  # byte for byte, in the same order
    rows = read_table(full)
    assert [r["id"] for r in rows] == [p.id for p in pts] and all(r["status"] == "ok" for r in rows)


@pytest.mark.slow
def test_sweep_on_a_dask_local_cluster(tmp_path):
    import dask.distributed as distributed
    pts = grid_points([10.0, 20.0], [60.0])
    task = SweepTask(T=2.0)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            rows = run_sweep(pts, task, tmp_path / "dask.csv", executor=client.get_executor())
    local = run_sweep(pts, task, tmp_path / "local.csv", max_workers=2)
    assert (tmp_path / "dask.csv").read_text() == (tmp_path / "local.csv").read_text()
    assert [r["status"] for r in rows] == ["ok", "ok"] and len(local) == 2
