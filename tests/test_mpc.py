"""NMPC and closed-loop simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.mpc import MPCOptions, MPCWeights

NO_SPEED_LIMIT = oc.Limits(tau_max=0.6, omega_max=math.inf)


@pytest.mark.parametrize("backend", ["rti", "fatrop"])
@pytest.mark.parametrize("k", [1, 2, 3])
def test_tracks_the_paper_cases(robot3, backend, k):
    """From the case's initial state the MPC reproduces the open-loop motion, and its torques
    are the case's torques (the reference's feed-forward is exactly the case torque)."""
    robot = oc.OmniRobot(robot3.params.replace(limits=NO_SPEED_LIMIT))  # case 2 spins past 25 rad/s
    case = oc.paper_case(k, robot)
    ref = case.reference(robot)
    ctrl = oc.NMPC(robot, horizon=20, dt=0.05, backend=backend, options=MPCOptions(osqp_eps=1e-6))
    res = oc.closed_loop(robot, ctrl, ref, case.T, x0=case.x0)
    x = res.trajectory.x
    assert res.summary()["solver failures"] == 0
    assert res.position_error.max() < 1e-5 and np.abs(res.heading_error).max() < 1e-5
    if k == 1:
        assert np.abs(x[:, [1, 2]]).max() < 1e-6  # Y and phi stay at zero
    if k == 2:
        assert np.abs(x[:, [0, 1]]).max() < 1e-6 and x[-1, 2] > 100  # spins in place
    if k == 3:
        phi0 = case.x0[2]
        off = -(x[:, 0] - 1) * math.sin(phi0) + (x[:, 1] - 1) * math.cos(phi0)
        assert np.abs(off).max() < 1e-6 and np.abs(x[:, 2] - phi0).max() < 1e-6
    np.testing.assert_allclose(res.trajectory.u[-20:], np.tile(case.tau, (20, 1)), atol=1e-4 * np.abs(case.tau).max())


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["rti", "ipopt"])
def test_lemniscate_under_mismatch_noise_and_friction(robot3, backend):
    plant = oc.OmniRobot(robot3.params.scaled(mass=1.2, Iz=1.2, friction=2e-3))
    ref = oc.Lemniscate(amplitude=1.0, period=20.0)
    ctrl = oc.NMPC(robot3, horizon=20, dt=0.05, backend=backend)
    noise = oc.Disturbances(noise_std=(1e-3, 1e-3, 2e-3, 5e-3, 5e-3, 1e-2), seed=3, saturate=False)
    res = oc.closed_loop(plant, ctrl, ref, 20.0, x0=ref.state(0.0) + np.array([0.05, -0.05, 0.1, 0, 0, 0]), disturbances=noise)
    s = res.summary()
    assert s["solver failures"] == 0
    # Bounded error: the initial 7 cm offset is removed and the model error leaves millimetres.
    assert s["position RMSE [m]"] < 0.02 and res.position_error[40:].max() < 0.015
    assert np.abs(res.heading_error[40:]).max() < 0.01
    # The torque limit holds at every sample although the plant does not saturate.
    assert np.abs(res.commanded).max() <= robot3.params.limits.tau_max * (1 + 1e-6)
    assert s["torque limit violations [samples]"] == 0


def test_torque_limit_active_and_respected(robot3):
    """Far from the reference the MPC saturates at the limit, never beyond."""
    ref = oc.Hold([1.0, 0.5, 0.0])
    ctrl = oc.NMPC(robot3, horizon=20, dt=0.05, reference=ref, limits=oc.Limits(tau_max=0.2, omega_max=25.0))
    res = oc.closed_loop(robot3, ctrl, ref, 6.0, x0=np.zeros(6), disturbances=oc.Disturbances(saturate=False))
    assert np.abs(res.commanded).max() == pytest.approx(0.2, rel=1e-3)
    assert np.abs(res.commanded).max() <= 0.2 * (1 + 1e-6)
    assert res.position_error[-1] < 1e-3


def test_rti_iterated_to_convergence_agrees_with_ipopt(robot3):
    ref = oc.Lemniscate(amplitude=1.0, period=20.0)
    x = ref.state(3.0) + np.array([0.3, -0.2, 0.4, 0.1, 0.0, 0.2])  # far enough for active limits
    rti = oc.NMPC(robot3, horizon=20, dt=0.05, backend="rti", reference=ref, options=MPCOptions(rti_iterations=30, rti_tol=1e-11, osqp_eps=1e-8, osqp_max_iter=200000, extra={"scaling": 10, "polishing": True}))
    nlp = oc.NMPC(robot3, horizon=20, dt=0.05, backend="ipopt", reference=ref, options=MPCOptions(nlp=oc.NLPOptions(tol=1e-12)))
    a, b = rti.step(x, 3.0), nlp.step(x, 3.0)
    assert a.status == b.status == "ok"
    assert np.abs(a.u).max() == pytest.approx(0.6, rel=1e-6)  # the torque limit is active
    np.testing.assert_allclose(a.u, b.u, atol=1e-7)
    np.testing.assert_allclose(a.x_pred, b.x_pred, atol=1e-7)
    # One RTI step from this far off is visibly not converged: the iteration did matter.
    one = oc.NMPC(robot3, horizon=20, dt=0.05, backend="rti", reference=ref).step(x, 3.0)
    assert np.abs(one.u - b.u).max() > 1e-2


def test_forced_solver_failures_fall_back_and_the_loop_finishes(robot3, monkeypatch):
    ref = oc.Lemniscate(amplitude=1.0, period=20.0)
    ctrl = oc.NMPC(robot3, horizon=20, dt=0.05)
    real = ctrl._solver.solve
    calls = {"n": 0}

    def flaky(*a, **kw):
        calls["n"] += 1
        if 20 <= calls["n"] < 25:
            return a[1], a[2], False, "injected failure", 0
        if calls["n"] == 30:
            raise RuntimeError("injected crash")
        return real(*a, **kw)

    monkeypatch.setattr(ctrl._solver, "solve", flaky)
    res = oc.closed_loop(robot3, ctrl, ref, 4.0)
    st = res.status
    assert st[19:24] == ["fallback"] * 5 and st[29] == "fallback"
    assert st.count("ok") == len(st) - 6
    assert res.summary()["fallbacks"] == 6 and res.summary()["solver failures"] == 6
    assert res.position_error.max() < 1e-3  # the shifted plan carries the robot through


def test_late_solves_without_a_plan_use_the_safe_torque(robot3):
    ref = oc.Circle(center=(0, 0), radius=0.5, period=10.0)
    ctrl = oc.NMPC(robot3, horizon=10, dt=0.05, options=MPCOptions(time_budget=0.0))
    res = oc.closed_loop(robot3, ctrl, ref, 1.0)
    assert set(res.status) == {"safe"}
    # The safe torque is the clipped feed-forward: the robot still follows, open loop.
    assert res.position_error.max() < 1e-3


def test_bad_measurements_and_arguments(robot3):
    ctrl = oc.NMPC(robot3, horizon=10, dt=0.05, reference=oc.Hold([0, 0, 0]))
    with pytest.raises(oc.ConfigError, match="NaN or inf"):
        ctrl.step([0, 0, np.nan, 0, 0, 0], 0.0)
    with pytest.raises(oc.ConfigError, match="x = '5 values'"):
        ctrl.step(np.zeros(5), 0.0)
    with pytest.raises(oc.ConfigError, match="backend = 'osqp'"):
        oc.NMPC(robot3, backend="osqp")
    with pytest.raises(oc.ConfigError, match="reference"):
        oc.NMPC(robot3, horizon=10).step(np.zeros(6), 0.0)
    with pytest.raises(oc.ConfigError, match="T = 1.01"):
        oc.closed_loop(robot3, ctrl, oc.Hold([0, 0, 0]), 1.01)
    with pytest.raises(oc.ConfigError, match="controller.nu"):
        oc.closed_loop(oc.OmniRobot(oc.RobotParams.four_wheel()), ctrl, oc.Hold([0, 0, 0]), 1.0)


def test_delay_noise_and_reproducibility(robot3):
    ref = oc.Circle(center=(0, 0), radius=0.5, period=10.0)
    dist = oc.Disturbances(noise_std=1e-3, seed=7, input_delay=True)
    a = oc.closed_loop(robot3, oc.NMPC(robot3, horizon=10, dt=0.05), ref, 2.0, disturbances=dist)
    b = oc.closed_loop(robot3, oc.NMPC(robot3, horizon=10, dt=0.05), ref, 2.0, disturbances=dist)
    np.testing.assert_array_equal(a.measured, b.measured)
    np.testing.assert_allclose(a.trajectory.x, b.trajectory.x, atol=1e-9)
    np.testing.assert_array_equal(a.trajectory.u[0], np.zeros(3))
    np.testing.assert_allclose(a.trajectory.u[1:], a.commanded[:-1])
    assert np.std(a.measured - a.trajectory.x[:-1]) == pytest.approx(1e-3, rel=0.2)
    assert a.position_error.max() < 0.02


def test_weights_validation():
    with pytest.raises(oc.ConfigError, match=r"MPCWeights\.Q"):
        MPCWeights(Q=(1, 2, 3))
    with pytest.raises(oc.ConfigError, match=r"MPCWeights\.R"):
        MPCWeights(R=-1.0).R_diag(3)


def test_closed_loop_files(robot3, tmp_path):
    ref = oc.Circle(center=(0, 0), radius=0.5, period=10.0)
    res = oc.closed_loop(robot3, oc.NMPC(robot3, horizon=10, dt=0.05), ref, 1.0)
    path = res.to_csv(tmp_path / "cl.csv")
    lines = path.read_text().splitlines()
    head, rows = lines[0].split(","), [r.split(",") for r in lines[1:]]
    assert len(rows) == 20 and head[-2:] == ["status", "solve_time[s]"]
    assert [r[-2] for r in rows] == list(res.status) and set(res.status) == {"ok"}
    taus = np.array([[float(v) for v in r[head.index("tau1[N m]") : head.index("tau3[N m]") + 1]] for r in rows])
    np.testing.assert_allclose(taus, res.trajectory.u, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose([float(r[0]) for r in rows], np.arange(20) * 0.05, atol=1e-12)
    s = res.to_json(tmp_path / "cl.json").read_text()
    assert "position RMSE [m]" in s


def test_plant_step_must_divide_the_control_period(robot3):
    ctrl = oc.NMPC(robot3, horizon=10, dt=0.05)
    with pytest.raises(oc.ConfigError, match="dt_plant = 0.003"):
        oc.closed_loop(robot3, ctrl, oc.Hold([0, 0, 0]), 1.0, dt_plant=0.003)


@pytest.mark.parametrize("backend", ["rti", "fatrop"])
def test_offset_free_mode_removes_most_of_the_model_error_bias(robot3, backend):
    plant = oc.OmniRobot(robot3.params.scaled(mass=1.2, Iz=1.2, friction=2e-3))
    ref = oc.Lemniscate(amplitude=1.0, period=20.0)
    noise = oc.Disturbances(noise_std=(1e-3, 1e-3, 2e-3, 5e-3, 5e-3, 1e-2), seed=1)
    plain = oc.closed_loop(plant, oc.NMPC(robot3, horizon=20, dt=0.05, backend=backend), ref, 20.0, disturbances=noise)
    ctrl = oc.NMPC(robot3, horizon=20, dt=0.05, backend=backend, options=MPCOptions(offset_free=0.2))
    free = oc.closed_loop(plant, ctrl, ref, 20.0, disturbances=noise)
    assert free.summary()["solver failures"] == 0
    assert free.summary()["position RMSE [m]"] < plain.summary()["position RMSE [m]"] / 3
    assert np.abs(ctrl.offset).max() > 1e-3  # it did estimate something


def test_offset_estimate_stays_zero_on_a_perfect_model(robot3):
    ref = oc.Lemniscate(amplitude=1.0, period=20.0)
    ctrl = oc.NMPC(robot3, horizon=20, dt=0.05, options=MPCOptions(offset_free=0.5))
    res = oc.closed_loop(robot3, ctrl, ref, 5.0, dt_plant=0.05)  # plant = the prediction model
    assert np.abs(ctrl.offset).max() < 1e-9
    assert res.position_error.max() < 1e-3
    with pytest.raises(oc.ConfigError, match="offset_free"):
        MPCOptions(offset_free=2.0)


@pytest.mark.parametrize("backend", ["rti", "ipopt", "fatrop", "sqpmethod"])
def test_every_backend_follows_the_backend_protocol(robot3, backend):
    from omnictrl.mpc.base import BackendSolution, MPCBackend

    ctrl = oc.NMPC(robot3, horizon=5, dt=0.05, backend=backend, reference=oc.Hold([0.1, 0, 0]))
    assert isinstance(ctrl._solver, MPCBackend)
    xref = np.tile([0.1, 0, 0, 0, 0, 0], (6, 1))
    uref = np.zeros((5, 3))
    sol = ctrl._solver.solve(np.zeros(6), xref.copy(), uref.copy(), xref, uref)
    assert isinstance(sol, BackendSolution) and sol.ok and sol.x.shape == (6, 6) and sol.u.shape == (5, 3)
    assert sol.iterations >= 1 and np.abs(sol.x[0]).max() < 1e-8  # the plan starts at the measurement
    ctrl._solver.reset()
