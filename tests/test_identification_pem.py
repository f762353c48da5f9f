"""The floor's slope in the model, and identify(method="prediction-error") (issue 23)."""

from __future__ import annotations

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.errors import ConfigError
from omnictrl.identification.log import record

DT = 0.01
NOISE = {"wheel_angles": 1e-5, "gyro": 1e-5, "pose": 1e-5}
EST = ("m", "Iz", "J", "friction", "slope")


def test_free_roll_on_a_slope_is_the_analytic_acceleration():
    # At rest with no torque the robot rolls downhill: (m + J/r^2 (A A^T)_xx) a = m g_s (the
    # paper's layout has A A^T = 1.5 I in x, y), in the world frame whatever the heading.
    p = oc.RobotParams(slope_x=0.17, slope_y=-0.05)
    r = oc.OmniRobot(p)
    meff = p.m + 1.5 * p.J / p.r**2
    for phi in (0.0, 0.7, -2.5):
        xd = np.asarray(r.forward_dynamics(np.array([0, 0, phi, 0, 0, 0]), np.zeros(3))).ravel()
        np.testing.assert_allclose(xd[3:5], p.m * np.array([0.17, -0.05]) / meff, rtol=1e-12)
        assert abs(xd[5]) < 1e-14


def test_inverse_dynamics_holds_the_robot_against_the_slope():
    p = oc.RobotParams(slope_x=-0.3, slope_y=0.2)
    r = oc.OmniRobot(p)
    x = np.array([0.2, -0.1, 0.9, 0.3, -0.2, 0.4])
    tau = np.array([0.1, -0.25, 0.05])
    qdd = np.asarray(r.forward_dynamics(x, tau)).ravel()[3:]
    np.testing.assert_allclose(np.asarray(r.inverse_dynamics(x, qdd)).ravel(), tau, atol=1e-12)
    # And the body-coordinate dynamics agree with the world ones.
    z = np.asarray(r.to_body(x)).ravel()
    zd = np.asarray(r.body_dynamics(z, tau)).ravel()
    xw = np.asarray(r.to_world(z + 1e-7 * zd)).ravel()
    np.testing.assert_allclose((xw - x) / 1e-7, np.asarray(r.forward_dynamics(x, tau)).ravel(), atol=1e-5)


def test_a_level_floor_is_the_model_without_the_term(tmp_path):
    a, b = oc.OmniRobot(oc.RobotParams()), oc.OmniRobot(oc.RobotParams(slope_x=0.0, slope_y=0.0))
    assert str(a.forward_dynamics) == str(b.forward_dynamics)
    assert "slope" not in oc.RobotParams().to_toml()
    p = oc.RobotParams(slope_x=0.125, slope_y=-0.0625)
    assert oc.RobotParams.from_toml(tmp_path / "r.toml") == p if p.to_toml(tmp_path / "r.toml") else False


@pytest.mark.parametrize("field,value", [("slope_x", float("nan")), ("slope_y", 10.0), ("slope_x", "steep")])
def test_bad_slopes_are_one_line_errors(field, value):
    with pytest.raises(ConfigError) as e:
        oc.RobotParams(**{field: value})
    assert field in str(e.value) and "\n" not in str(e.value)


def _sloped_logs():
    truth = oc.RobotParams(m=12.5, Iz=0.24, J=2.8e-3, friction=1.5e-3, slope_x=0.15, slope_y=-0.08)
    robot = oc.OmniRobot(oc.RobotParams())
    U = oc.excitation(robot, 12.0, kind="multisine", dt=DT, seed=3).tau
    U2 = oc.excitation(robot, 12.0, kind="multisine", dt=DT, seed=4).tau
    plant = oc.OmniRobot(truth)
    return truth, record(plant, U, DT, noise=NOISE, seed=1, name="est"), record(plant, U2, DT, noise=NOISE, seed=2, name="val")


@pytest.fixture(scope="module")
def sloped():
    truth, log, vlog = _sloped_logs()
    idn = oc.identify(oc.RobotParams(), log, EST, method="prediction-error", validate=vlog)
    return truth, log, vlog, idn


def test_prediction_error_recovers_the_rigid_truth_and_the_slope(sloped):
    truth, _, _, idn = sloped
    assert idn.converged and idn.method == "prediction-error"
    for nm in ("m", "Iz", "J", "slope_x", "slope_y"):
        assert idn.values[nm] == pytest.approx(getattr(truth, nm), rel=0.02), nm
    assert idn.values["friction"] == pytest.approx(truth.friction, abs=3e-4)
    assert idn.params.slope_x == idn.values["slope_x"]
    # Cross-validation chose the horizon with the smallest held-out error, and says how it
    # compares with the prior on the same held-back windows.
    c = idn.cv["candidates"]
    assert idn.horizon == min(c, key=lambda h: c[h]["held-out"])
    assert c[idn.horizon]["held-out"] < 0.1 * c[idn.horizon]["prior"]
    assert idn.fit["validation"][0]["NRMSE %"] < idn.fit["validation, prior"][0]["NRMSE %"]


def test_the_identified_model_predicts_another_run_far_better_than_the_prior(sloped):
    truth, _, vlog, idn = sloped

    def err(p):
        r, t = oc.OmniRobot(p), oc.OmniRobot(truth)
        x0 = np.array([0, 0, 0, 0, 0, 0.0])
        U = vlog.tau[:200]
        a = oc.simulate(r, x0, U, T=2.0, dt=DT).x[-1, :2]
        b = oc.simulate(t, x0, U, T=2.0, dt=DT).x[-1, :2]
        return float(np.linalg.norm(a - b))

    assert err(idn.params) < 0.05 * err(oc.RobotParams())


def test_summary_and_report_carry_the_horizon_and_the_cross_validation(sloped, tmp_path):
    import json

    *_, idn = sloped
    idn.write(tmp_path / "out", figures=False)
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["horizon [s]"] == idn.horizon and set(s["cross-validation"]["candidates"]) == {"0.5", "1", "2"}
    assert "Prediction error" in (tmp_path / "out" / "report.md").read_text()
    assert "slope_x" in (tmp_path / "out" / "robot.toml").read_text()


@pytest.mark.parametrize("kw,needle", [
    (dict(method="prediction-error", folds=1), "horizon"),
    (dict(method="prediction-error", horizon=-1.0), "horizon"),
    (dict(method="prediction-error", folds=0), "folds"),
    (dict(method="prediction-error", channels="wheels"), "channels"),
    (dict(method="prediction-error", horizon=5.0), "duration"),
])
def test_bad_prediction_error_arguments_are_one_line_errors(kw, needle):
    _, log, _ = _sloped_logs()
    with pytest.raises(ConfigError) as e:
        oc.identify(oc.RobotParams(), log, EST, **kw)
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_the_slope_needs_a_pose_channel():
    robot = oc.OmniRobot(oc.RobotParams())
    U = oc.excitation(robot, 4.0, kind="multisine", dt=DT, seed=3).tau
    log = record(robot, U, DT, noise={"wheel_angles": 1e-4, "gyro": 1e-4}, seed=1)
    with pytest.raises(ConfigError, match="pose channel"):
        oc.identify(oc.RobotParams(), log, ("m", "slope"), method="prediction-error")
    with pytest.raises(ConfigError, match="pose channel"):
        oc.identify(oc.RobotParams(slope_x=0.1), log, ("m",))


def test_a_short_log_cross_validates_only_the_horizons_it_holds():
    # Found by a new-user check: a 2 s log reached SciPy with an empty fold (a traceback).
    _, log, _ = _sloped_logs()
    short = oc.Log(log.t[:201], log.tau[:201], log.wheel_angles[:201], gyro=log.gyro[:201], pose=log.pose[:201], meta=dict(log.meta))
    idn = oc.identify(oc.RobotParams(), short, ("m", "Iz", "J"), method="prediction-error")
    assert set(idn.cv["candidates"]) == {0.5} and idn.horizon == 0.5


@pytest.fixture(scope="module")
def sensed_rigid():
    """A model-exact robot read by ordinary sensors (encoders, a gyro, a 10 Hz pose fix 50 ms
    late): the smoother's states are off by mm/s, the model is not."""
    from omnictrl.plants import RigidPlant
    from omnictrl.robustness import default_sensors

    p = oc.RobotParams()
    U = oc.excitation(oc.OmniRobot(p), 20.0, kind="multisine", dt=DT, seed=0).tau
    log = record(RigidPlant(oc.OmniRobot(p)), U, DT, default_sensors(DT, seed=0), seed=0)
    return p, log


def test_smoothed_initial_states_do_not_bias_the_estimates(sensed_rigid):
    # Taken as exact, the smoothed states' errors read as dynamics: Iz and J came out 3.7 std
    # off (m 10.49 +- 0.17 against 11). With each window's initial state corrected under the
    # smoother's covariance, the truth is inside the intervals.
    p, log = sensed_rigid
    est = ("m", "Iz", "J", "friction")
    idn = oc.identify(p, log, est, method="prediction-error")
    assert idn.converged
    for nm in est:
        assert abs(idn.values[nm] - getattr(p, nm)) <= 3.0 * idn.std[nm], (nm, idn.values[nm], idn.std[nm])
    assert idn.std["m"] < 0.03 * p.m


def test_window_sensitivities_are_the_finite_differences_and_compiled_equals_the_vm(sensed_rigid):
    from omnictrl.identification import _pem
    from omnictrl.identification._model import param_vector
    from omnictrl.identification._smoother import smooth

    p, log = sensed_rigid
    sm = smooth(p, log)
    ws = _pem.windows(p, log, sm, 0.5, 2.0, 0.01, compiled=False)
    P = param_vector(p.replace(friction=2e-3, yaw_damping=0.05, slope_x=0.1), 8)
    Y, D = _pem._evaluate(p, ws, P)
    ns = ws.S0.shape[0]
    vec = _pem._per_window(ws, Y)
    for j, h in ((0, 1e-4), (1, 1e-6), (2, 1e-8), (3, 1e-7), (6, 1e-6)):  # m, Iz, J, friction, slope_x
        Pp, Pm = P.copy(), P.copy()
        Pp[j] += h
        Pm[j] -= h
        fd = (_pem._per_window(ws, _pem._evaluate(p, ws, Pp, jac=False)[0]) - _pem._per_window(ws, _pem._evaluate(p, ws, Pm, jac=False)[0])) / (2 * h)
        assert np.allclose(D[:, :, ns + j], fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max()), j
    for k in (0, 2, ns - 1):  # vx, omega, phi of the initial state
        S0 = ws.S0.copy()
        S0[k] += 1e-6
        moved = _pem._evaluate(p, _pem.Windows(**{**ws.__dict__, "S0": S0}), P, jac=False)[0]
        assert np.allclose(D[:, :, k], (_pem._per_window(ws, moved) - vec) / 1e-6, rtol=1e-3, atol=1e-5), k
    if _pem._compiler():
        Yc, Dc = _pem._evaluate(p, _pem.Windows(**{**ws.__dict__, "compiled": True}), P)
        assert np.max(np.abs(Yc - Y)) <= 1e-12 * max(1.0, np.abs(Y).max())
        assert np.max(np.abs(Dc - D)) <= 1e-10 * np.abs(D).max()


def test_the_one_pass_smoother_is_the_two_pass_one_and_a_gap_restarts_it(sensed_rigid, monkeypatch):
    # All eight intensity pairs filtered at once and the pass back on the likeliest, against a
    # grid pass then a smoothing pass of the chosen pair (what longer logs get).
    from omnictrl.identification import _smoother

    p, log = sensed_rigid
    one = _smoother.smooth(p, log)
    monkeypatch.setattr(_smoother, "KEEP_BYTES", 0)
    two = _smoother.smooth(p, log)
    assert (one.jerk, one.slip) == (two.jerk, two.slip)
    assert np.max(np.abs(one.twist - two.twist)) < 1e-12 and np.max(np.abs(one.cov - two.cov)) < 1e-12
    # A gap: each part smoothed on its own, so the part after it is the smoothing of that part
    # alone (the rows before it do not reach across).
    t = np.asarray(log.t).copy()
    t[1001:] += 1.0
    gap = oc.Log(t, log.tau, log.wheel_angles, meta=log.meta, gyro=log.gyro, pose=log.pose)
    after = oc.Log(t[1001:] - t[1001], log.tau[1001:], log.wheel_angles[1001:], meta=log.meta, gyro=log.gyro[1001:], pose=log.pose[1001:])
    sg = _smoother.smooth(p, gap, intensities=(one.jerk, one.slip))
    sa = _smoother.smooth(p, after, intensities=(one.jerk, one.slip))
    assert np.max(np.abs(sg.twist[1001:] - sa.twist)) < 1e-9 and np.max(np.abs(sg.pose[1001:] - sa.pose)) < 1e-9


def test_a_fit_without_the_slope_on_a_tilted_floor_says_estimating_it_would_help():
    # A tilt (0.15, -0.08 m/s^2) and the default estimate, without the slope: the held-out error
    # with the slope estimated too is far below this fit's, and the message says to add it.
    _, log, _ = _sloped_logs()
    idn = oc.identify(oc.RobotParams(), log, ("m", "Iz", "J", "friction"))
    hint = idn.cv["with slope"]
    assert hint["ratio"] < 0.3 and "add 'slope' to estimate" in idn.message
    # On a level floor the check finds nothing to gain and says nothing.
    level = record(oc.OmniRobot(oc.RobotParams(m=12.5)), log.tau[:-1], DT, noise=NOISE, seed=1)
    flat = oc.identify(oc.RobotParams(), level, ("m", "Iz", "J", "friction"))
    assert flat.cv["with slope"]["ratio"] > 0.8 and "slope" not in flat.message
    # Estimated, or with a slope in the prior: no check.
    assert "with slope" not in oc.identify(oc.RobotParams(), log, EST).cv


def _pose_variant(log, **cols):
    pose = np.array(log.pose, dtype=float)
    for j, k in cols.items():
        pose[:, {"X": 0, "Y": 1, "phi": 2}[j]] *= k
    return oc.Log(log.t, log.tau, log.wheel_angles, meta=log.meta, gyro=log.gyro, pose=pose)


@pytest.mark.parametrize("cols,needle", [
    (dict(X=1e3, Y=1e3), "columns X, Y: the pose moves 997x as far as the wheel angles say"),
    (dict(phi=180 / np.pi), "column phi: the heading jumps by more than 1 rad"),
])
def test_a_pose_in_other_units_is_a_one_line_error(sensed_rigid, cols, needle):
    # Found trying it: X, Y in mm and phi in degrees identified silently, into a wrong robot.toml.
    p, log = sensed_rigid
    with pytest.raises(ConfigError) as e:
        oc.identify(p, _pose_variant(log, **cols))
    assert needle in str(e.value) and "\n" not in str(e.value) and ("'mm'" in str(e.value) or "'deg'" in str(e.value))


def test_short_logs_and_gaps_are_cross_validated_or_refused(sensed_rigid):
    p, log = sensed_rigid
    # A 3 s log in 3 folds: the yardstick shortens to one fold (1 s), every fold is scored
    # (before: the last fold held no 1.5 s window, the held-out error was NaN).
    short = oc.Log(log.t[:301], log.tau[:301], log.wheel_angles[:301], meta=log.meta, gyro=log.gyro[:301], pose=log.pose[:301])
    idn = oc.identify(p, short)
    c = idn.cv["candidates"][idn.horizon]
    assert idn.cv["score_horizon"] == pytest.approx(1.0) and c["folds scored"] == 3 and np.isfinite(c["held-out"])
    # Stretches between gaps too short for two windows of the horizon: a one-line error.
    t = np.asarray(log.t).copy()
    t += np.floor(t / 0.3) * 1.0  # a 1 s gap every 0.3 s
    cut = oc.Log(t, log.tau, log.wheel_angles, meta=log.meta, gyro=log.gyro, pose=log.pose)
    with pytest.raises(ConfigError) as e:
        oc.identify(p, cut)
    assert "stretches between gaps" in str(e.value) and "method='multiple-shooting'" in str(e.value)


def test_a_model_worse_than_the_prior_on_the_held_out_blocks_is_flagged(sensed_rigid, tmp_path, capsys):
    from omnictrl.cli import main

    p, log = sensed_rigid
    idn = oc.identify(p, log, horizon=0.5)
    c = idn.cv["candidates"][idn.horizon]
    idn.cv["candidates"][idn.horizon] = {**c, "held-out": 1.05 * c["prior"]}
    assert not idn.worse_than_prior  # within the folds' noise
    idn.cv["candidates"][idn.horizon] = {**c, "held-out": 1.2 * c["prior"]}
    assert idn.worse_than_prior
    # The CLI exits 3 on it and says why (a far-off excitation of a 2x heavier prior on a tilt
    # is not needed: the property is what the CLI reads).
    log.to_csv(tmp_path / "log.csv")
    from omnictrl.identification import result as result_module

    orig = result_module.Identification.worse_than_prior
    try:
        result_module.Identification.worse_than_prior = property(lambda self: True)
        assert main(["identify", str(tmp_path / "log.csv"), "--horizon", "0.5", "--out", str(tmp_path / "out")]) == 3
    finally:
        result_module.Identification.worse_than_prior = orig
    assert "worse than the prior" in capsys.readouterr().err and (tmp_path / "out" / "robot.toml").is_file()
