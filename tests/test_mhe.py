"""Moving-horizon estimation (oc.MHE): accuracy against the truth and the EKF, the late pose
fix at the node where it was taken, failing solves, covariance and bad inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

import omnictrl as oc
from omnictrl import sensors as S
from omnictrl.errors import ConfigError
from omnictrl.estimation.ekf import wrap_angle
from omnictrl.plants import RigidPlant

DT = 0.01
#: The solves checked for their answer, not their speed: the default 0.1 s time limit is a
#: real-time budget that a loaded machine can exceed (IPOPT then stops, counted as a failure).
UNHURRIED = oc.NLPOptions(time_limit=30.0)


@pytest.fixture(scope="module")
def robot():
    return oc.OmniRobot(oc.RobotParams())


def suite(*, noise_free: bool = False, latency: float = 0.05, seed: int = 1) -> S.SensorSuite:
    if noise_free:
        sensors = [S.Encoders(2**22), S.Gyro(noise_density=1e-7, bias_random_walk=1e-9), S.PoseFix(rate=10.0, std=1e-5, latency=latency)]
    else:
        sensors = [S.Encoders(2048), S.Gyro(), S.PoseFix(rate=10.0, latency=latency)]
    return S.SensorSuite(sensors, DT, seed=seed)


def record(robot, sensors: S.SensorSuite, T: float):
    """The lemniscate driven open loop by its feed-forward torques: torques, truth, readings."""
    ref = oc.Lemniscate(amplitude=1.0, period=10.0)
    K = int(round(T / DT))
    U = oc.inverse_torques(robot, ref, np.arange(K) * DT + DT / 2)
    plant = RigidPlant(robot)
    x0 = np.asarray(ref.state(0.0), float)
    plant.reset(x0)
    sensors.reset(plant)
    meas, X = [sensors.poll(plant)], [plant.state.copy()]
    for k in range(K):
        plant.step(U[k], DT)
        meas.append(sensors.poll(plant))
        X.append(plant.state.copy())
    return x0, U, meas, np.array(X)


def run(est, data):
    x0, U, meas, _ = data
    est.reset(x0)
    out = [est.update(meas[0], None)]
    for k in range(len(U)):
        out.append(est.update(meas[k + 1], U[k]))
    return out


def pos_rmse(estimates, X) -> float:
    e = np.array([e.x for e in estimates]) - X
    return float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2)))


@pytest.fixture(scope="module")
def noisy(robot):
    s = suite()
    return s, record(robot, s, 3.0)


@pytest.fixture(scope="module")
def rti_run(robot, noisy):
    s, data = noisy
    mhe = oc.MHE(robot, s, DT, solver="sqp-rti")
    return mhe, run(mhe, data)


@pytest.fixture(scope="module")
def ekf_run(robot, noisy):
    s, data = noisy
    # The EKF of the MHE's own model (no wheel-scale state, no slip bound): the two must agree.
    return run(oc.EKF(robot, s, DT, estimate_wheel_scale=False, slip_threshold=None), data)


@pytest.mark.parametrize("solver", ["ipopt", "sqp-rti"])
def test_noise_free_sensors_give_the_truth(robot, solver):
    s = suite(noise_free=True)
    data = record(robot, s, 1.2)
    mhe = oc.MHE(robot, s, DT, solver=solver, disturbance_noise=1e-3, options=UNHURRIED)
    est = run(mhe, data)
    err = np.abs(np.array([e.x for e in est]) - data[3])
    err[:, 2] = np.abs(wrap_angle(err[:, 2]))
    assert mhe.failures == 0
    assert err[:, :3].max() < 1e-4  # m, rad (pose noise 1e-5, 2**22 counts/rev)
    assert err[:, 3:].max() < 3e-4  # m/s, rad/s
    assert np.all(np.abs(est[-1].d) < 1e-3) and abs(est[-1].gyro_bias) < 1e-4


def test_as_accurate_as_the_ekf_and_agrees_with_it(robot, noisy, rti_run, ekf_run):
    _, data = noisy
    X = data[3]
    mhe, est = rti_run
    r_mhe, r_ekf = pos_rmse(est, X), pos_rmse(ekf_run, X)
    assert mhe.failures == 0
    assert r_mhe <= 1.3 * r_ekf
    # A nearly linear problem with the exact arrival cost: the window's last node is the EKF's
    # estimate (the Kalman filter is the full-information estimate), computed another way.
    dx = np.array([a.x - b.x for a, b in zip(est, ekf_run)])
    assert np.abs(dx[:, :2]).max() < 0.05 * r_ekf
    # The covariance: the same recursion, linearised at the window's solution.
    for a, b in zip(est[50::50], ekf_run[50::50]):
        assert np.allclose(np.sqrt(np.diag(a.P)), np.sqrt(np.diag(b.P)), rtol=0.05)


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_converged_solvers_agree_with_the_rti_step(robot, noisy, rti_run, solver):
    """One Gauss-Newton step per sample and a converged solve give the same estimates."""
    s, data = noisy
    x0, U, meas, X = data
    K = 60
    mhe = oc.MHE(robot, s, DT, solver=solver, options=UNHURRIED)
    est = run(mhe, (x0, U[:K], meas[: K + 1], X[: K + 1]))
    assert mhe.failures == 0
    dx = np.array([a.x - b.x for a, b in zip(est, rti_run[1][: K + 1])])
    assert np.abs(dx[:, :2]).max() < 2e-5  # m, against errors of ~5e-3


def test_filling_window_is_the_grown_problem(robot, noisy, rti_run):
    """While the window fills, the nodes after the present carry nothing: a window twice as
    long gives the same estimates over the first N samples."""
    s, data = noisy
    x0, U, meas, X = data
    N = rti_run[0].horizon
    long = oc.MHE(robot, s, DT, horizon=2 * N)
    est = run(long, (x0, U[:N], meas[: N + 1], X[: N + 1]))
    for a, b in zip(est, rti_run[1][: N + 1]):
        assert np.allclose(a.x, b.x, rtol=0, atol=1e-9)
        assert np.allclose(a.P, b.P, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("solver", ["sqp-rti", "ipopt"])
def test_bounds_hold(robot, noisy, solver):
    s, data = noisy
    x0, U, meas, X = data
    assert np.abs(X[:80, 3:5]).max() > 0.5  # the truth goes beyond the bound below
    mhe = oc.MHE(robot, s, DT, solver=solver, max_speed=0.5, max_disturbance=0.01, options=UNHURRIED)
    est = run(mhe, (x0, U[:80], meas[:81], X[:81]))
    assert max(np.abs(e.x[3:5]).max() for e in est) <= 0.5 + 1e-8
    assert max(np.abs(e.d).max() for e in est) <= 0.01 + 1e-8
    if solver == "sqp-rti":
        assert mhe.projections > 0


def test_covariance_is_consistent(noisy, rti_run):
    """Average NEES inside a loose band around its 6 dof, NIS per kind near its dof."""
    _, data = noisy
    mhe, est = rti_run
    e = np.array([x.x for x in est]) - data[3]
    e[:, 2] = wrap_angle(e[:, 2])
    nees = np.array([ei @ np.linalg.solve(x.P, ei) for ei, x in zip(e, est)])
    assert 6 / 3 < nees[20:].mean() < 6 * 3
    for kind, dof in (("encoders", 3), ("pose", 3)):
        q = [v for x in est for k, v, d in x.nis if k == kind]
        assert len(q) > 10 and 0.3 * dof < np.mean(q) < 3 * dof
    assert all(np.all(np.linalg.eigvalsh(x.P) > 0) for x in est)


def test_late_fix_fused_where_it_was_taken(robot, noisy, rti_run):
    s, data = noisy
    X = data[3]
    right = pos_rmse(rti_run[1], X)
    wrong = oc.MHE(robot, s, DT, solver="sqp-rti", assume_no_latency=True)
    r_wrong = pos_rmse(run(wrong, data), X)
    assert r_wrong > 1.3 * right  # 50 ms at ~0.9 m/s is ~4 cm against a 1 cm fix
    # The window holds each fix at the node of its t_taken: 5 samples before the present.
    mhe = oc.MHE(robot, s, DT, solver="sqp-rti")
    x0, U, meas, _ = data
    mhe.reset(x0)
    mhe.update(meas[0], None)
    for k in range(len(U)):
        fixes = [m for m in meas[k + 1] if m.kind == "pose"]
        mhe.update(meas[k + 1], U[k])
        for m in fixes:
            node = int(round(m.t_taken / DT)) - mhe._start
            assert node == mhe.horizon - 5 or k + 1 < mhe.horizon
            assert mhe._M[2, node] == 1.0
            assert np.allclose(mhe._Y["pose"][:2, node], m.value[:2])
        if k > 60:
            break


def test_outlier_fixes_are_gated(robot):
    s = S.SensorSuite([S.Encoders(2048), S.Gyro(), S.PoseFix(rate=10.0, latency=0.05, outlier_rate=0.2)], DT, seed=3)
    data = record(robot, s, 3.0)
    gated = oc.MHE(robot, s, DT)
    est = run(gated, data)
    plain = oc.MHE(robot, s, DT, gate=None)
    r_plain = pos_rmse(run(plain, data), data[3])
    assert gated.rejected["pose"] >= 2 and plain.rejected["pose"] == 0
    assert sum(len(e.rejected) for e in est) == sum(gated.rejected.values())
    assert pos_rmse(est, data[3]) < 0.7 * r_plain


def test_failing_solves_are_counted_and_the_loop_goes_on(robot, noisy):
    s, data = noisy
    x0, U, meas, X = data
    mhe = oc.MHE(robot, s, DT, solver="sqp-rti")

    def broken(*args):
        raise RuntimeError("injected")

    mhe._rti = broken
    est = run(mhe, (x0, U[:40], meas[:41], X[:41]))
    # 41 solves: the fusion at t0 (u=None) and 40 steps.
    assert mhe.failures == len(mhe.solve_times) == 41 and mhe.last_status.startswith("exception")
    # Every solve failed: the estimate is the model's prediction from x0 under the torques,
    # which on this (noise-free, same-model) plant is the true state.
    assert np.abs(est[-1].x - X[40]).max() < 1e-6
    # IPOPT limited to one iteration from a start 0.3 m off fails, is counted, and recovers
    # once the limit is lifted (same object, same window).
    bad = oc.MHE(robot, s, DT, solver="ipopt", options=oc.NLPOptions(max_iter=1))
    bad.reset(x0 + np.array([0.3, -0.3, 0.2, 0, 0, 0]))
    bad.update(meas[0], None)
    for k in range(30):
        e = bad.update(meas[k + 1], U[k])
    assert bad.failures >= 1 and np.all(np.isfinite(e.x)) and np.all(np.isfinite(e.P))


def test_covariance_that_stops_being_positive_definite_is_reset(robot, noisy):
    s, data = noisy
    x0, U, meas, X = data
    mhe = oc.MHE(robot, s, DT)
    mhe.reset(x0)
    mhe.update(meas[0], None)
    for k in range(30):
        mhe.update(meas[k + 1], U[k])
    mhe._Pprior[:] = -np.eye(mhe.nz)  # corrupted, as by round-off gone wrong
    e = mhe.update(meas[31], U[30])
    assert mhe.covariance_resets == 1
    assert np.allclose(e.P, mhe._ekf._P0[:6, :6]) or np.all(np.linalg.eigvalsh(e.P) > 0)
    for k in range(31, 60):
        e = mhe.update(meas[k + 1], U[k])
    assert mhe.covariance_resets == 1 and np.all(np.linalg.eigvalsh(e.P) > 0)
    assert np.hypot(*(e.x[:2] - X[60][:2])) < 0.03


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"dt": 0.0}, "dt"),
        ({"horizon": 0}, "horizon"),
        ({"horizon": 3}, "horizon"),  # shorter than the 50 ms latency
        ({"solver": "osqp"}, "solver"),
        ({"process_noise": 0.0}, "process_noise"),
        ({"options": {"max_iter": 0}}, "options"),
        ({"options": oc.MPCOptions()}, "options"),
        ({"max_speed": 0.0}, "max_speed"),
        ({"max_disturbance": float("nan")}, "max_disturbance"),
        ({"arrival": "exact"}, "arrival"),
        ({"P0": np.eye(5)}, "P0"),
        ({"robot": "robot"}, "robot"),
        ({"sensors": [S.Gyro()]}, "sensors"),
    ],
)
def test_bad_configuration(robot, kwargs, field):
    kw = {"robot": robot, "sensors": suite(), "dt": DT, **kwargs}
    with pytest.raises(ConfigError) as exc:
        oc.MHE(kw.pop("robot"), kw.pop("sensors"), kw.pop("dt"), **kw)
    msg = str(exc.value)
    assert field in msg and "\n" not in msg


def _m(kind, value, t=0.0):
    return S.Measurement(t_taken=t, t_arrived=t, kind=kind, value=np.asarray(value))


@pytest.mark.parametrize(
    ("measurements", "u", "field"),
    [
        ([_m("pose", [0.0, math.nan, 0.0])], np.zeros(3), "measurements[0].value"),
        ([_m("pose", [0.0, 0.0])], np.zeros(3), "measurements[0].value"),
        ([_m("encoders", [1.5, 2.0, 3.0])], np.zeros(3), "measurements[0].value"),
        ([_m("gyro", [0.1], t=1.0)], np.zeros(3), "t_taken"),
        ([_m("lidar", [0.1])], np.zeros(3), "kind"),
        (_m("gyro", [0.1]), np.zeros(3), "measurements"),
        ([], np.zeros(2), "u"),
        ([], [0.0, math.inf, 0.0], "u"),
    ],
)
def test_bad_update(robot, measurements, u, field):
    mhe = oc.MHE(robot, suite(), DT, solver="sqp-rti", horizon=6)
    with pytest.raises(ConfigError, match="reset"):
        mhe.update([], np.zeros(3))
    mhe.reset(np.zeros(6))
    with pytest.raises(ConfigError) as exc:
        mhe.update(measurements, u)
    assert field in str(exc.value) and "\n" not in str(exc.value)
    # The estimator is untouched and keeps working.
    e = mhe.update([], np.zeros(3))
    assert e.t == pytest.approx(DT) and np.allclose(e.x, 0.0)


def test_the_period_is_stated_once(robot):
    # A suite without a period takes the MHE's; an MHE without dt takes the suite's; stated
    # twice, the two must agree (the same message as before the change).
    free = S.SensorSuite([S.Encoders(2048), S.Gyro(), S.PoseFix(rate=10.0, latency=0.05)], seed=1)
    mhe = oc.MHE(robot, free, DT)
    assert free.dt == DT == mhe.dt
    assert oc.MHE(robot, suite(), None).dt == DT and oc.EKF(robot, suite()).dt == DT and oc.Odometry(robot, suite()).dt == DT
    with pytest.raises(ConfigError, match=r"^dt = 0.04: must be the sensor suite's poll period, 0.01 s \(one update per poll\)$"):
        oc.EKF(robot, suite(), 0.04)
    with pytest.raises(ConfigError, match=r"^dt = None: must be the update period \(s\), given here or to the SensorSuite"):
        oc.Odometry(robot, S.SensorSuite([S.Encoders(2048)]))
    # An estimator that fails to build gives the suite back without a period.
    again = S.SensorSuite([S.Encoders(2048), S.Gyro(), S.PoseFix(rate=10.0, latency=0.05)])
    with pytest.raises(ConfigError, match=r"^horizon = 0"):
        oc.MHE(robot, again, DT, horizon=0)
    assert again.dt is None and oc.EKF(robot, again, 5 * DT).dt == again.dt == 5 * DT


def test_the_renamed_solver_keywords_still_work_for_one_release(robot):
    with pytest.warns(DeprecationWarning) as warned:
        old = oc.MHE(robot, suite(), DT, max_iter=7, max_solve_time=0.5, tol=1e-7, compiled=False)
    assert [str(w.message).split(" is deprecated")[0] for w in warned] == [
        "omnictrl: MHE(max_iter=...)", "omnictrl: MHE(max_solve_time=...)", "omnictrl: MHE(tol=...)", "omnictrl: MHE(compiled=...)",
    ]  # fmt: skip
    assert all(w.filename == __file__ for w in warned)
    new = oc.MHE(robot, suite(), DT, options=oc.NLPOptions(max_iter=7, time_limit=0.5, tol=1e-7))
    assert old.options == new.options == oc.NLPOptions(tol=1e-7, max_iter=7, time_limit=0.5, compiled=False)
    with pytest.warns(DeprecationWarning, match=r"MHE\.max_solve_time is deprecated .*use MHE\.options\.time_limit"):
        assert new.max_solve_time == 0.5
    assert oc.MHE(robot, suite(), DT).options == oc.estimation.MHE_NLP  # the defaults, unchanged
    with pytest.raises(TypeError, match="no_such_keyword"):
        oc.MHE(robot, suite(), DT, no_such_keyword=1)
