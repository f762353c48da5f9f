"""The closed loop a real robot has: plant, sensors, estimator, controller.

What the issue asks to be shown, on the project's own plant under +20 % mass and Iz and
wheel friction (lemniscate, 20 s, RTI NMPC every 50 ms), and the plumbing of
``closed_loop(sensors=..., estimator=...)``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.errors import ConfigError
from omnictrl.estimation import Estimate

DT, T = 0.05, 20.0


@pytest.fixture(scope="module")
def robot():
    return oc.OmniRobot(oc.RobotParams())


@pytest.fixture(scope="module")
def plant(robot):
    return oc.OmniRobot(robot.params.scaled(mass=1.2, Iz=1.2, friction=2e-3))


def _suite(std=0.01, seed=1):
    return oc.SensorSuite([oc.Encoders(2048), oc.Gyro(), oc.PoseFix(rate=10.0, latency=0.05, std=std)], dt=DT, seed=seed)


def _nmpc(robot, offset_free=0.2):
    return oc.NMPC(robot, horizon=20, dt=DT, backend="rti", options=oc.MPCOptions(offset_free=offset_free))


@pytest.fixture(scope="module")
def truth_offset_free(robot, plant):
    """Today's offset-free NMPC (its own one-step offset estimator) on the true state."""
    return oc.closed_loop(plant, _nmpc(robot), oc.Lemniscate(), T)


def test_the_ekf_disturbance_estimate_beats_the_internal_offset_estimator(robot, plant, truth_offset_free):
    """Same controller, same true state: the EKF's disturbance estimate (observe='truth')
    tracks at least as well as the NMPC's own offset estimator; without any offset-free
    action the error is several times larger (the comparison is not vacuous)."""
    plain = oc.closed_loop(plant, _nmpc(robot, 0.0), oc.Lemniscate(), T)
    fed = oc.closed_loop(plant, _nmpc(robot), oc.Lemniscate(), T, estimator=oc.EKF(robot, _suite(), DT), observe="truth")
    assert fed.estimation is not None and fed.estimation.d is not None
    assert plain.position_rmse > 3 * truth_offset_free.position_rmse
    assert fed.position_rmse <= truth_offset_free.position_rmse
    # The measured state the controller saw is the truth in this mode.
    np.testing.assert_allclose(fed.measured, fed.trajectory.x[:-1], atol=0)


def test_tracking_through_the_ekf_within_1_5x_of_the_true_state(robot, plant, truth_offset_free):
    """Encoders, gyro and a 10 Hz pose fix 50 ms late with a motion-capture-grade 2 mm noise:
    the loop that sees only the EKF's estimate tracks within 1.5x of the true-state loop.
    (With a 1 cm fix the estimate's own error, about 2.7 mm RMS, is larger than the whole
    true-state tracking error: the sensors, not the loop, then bound the tracking.)"""
    res = oc.closed_loop(plant, _nmpc(robot), oc.Lemniscate(), T, estimator=oc.EKF(robot, _suite(std=0.002), DT))
    es = res.estimation
    assert res.position_rmse <= 1.5 * truth_offset_free.position_rmse, (res.position_rmse, truth_offset_free.position_rmse)
    # The controller saw the estimate, not the truth.
    np.testing.assert_allclose(res.measured, es.x, atol=0)
    assert np.max(np.abs(res.measured - res.trajectory.x[:-1])) > 1e-5
    # A consistent filter: average NEES near 6 (a loose single-run check; the 50-run test is in test_ekf).
    assert 3.0 < float(np.mean(es.nees)) < 10.0
    summary = res.summary()["estimation"]
    assert summary["estimator"] == "EKF" and "pose fix 10 Hz 50 ms late" in summary["sensors"]
    # Fixes taken at 0, 0.1, ..., 19.9 s; the last arrives at 19.95 s, the last sample.
    assert summary["NIS by kind"]["pose"]["fused"] == int(T * 10)


class Recorder:
    """An estimator that records what closed_loop gives it and returns a shifted truth-free
    guess (the last pose fix, zero velocity), so that the plumbing can be checked."""

    def __init__(self, suite):
        self.sensors, self.dt = suite, suite.dt
        self.calls: list[tuple[list, object]] = []

    def reset(self, x0, P0=None, t0=0.0):
        self.x, self.t = np.asarray(x0, dtype=float).copy(), t0
        self.resets = getattr(self, "resets", 0) + 1

    def update(self, measurements, u):
        self.calls.append((list(measurements), None if u is None else np.array(u)))
        if u is not None:
            self.t += self.dt
        for m in measurements:
            if m.kind == "pose":
                self.x = np.r_[m.value, 0.0, 0.0, 0.0]
        return Estimate(t=self.t, x=self.x.copy(), P=np.eye(6) * 1e-4)


def test_the_loop_feeds_the_estimator_what_a_robot_would(robot):
    rec = Recorder(oc.SensorSuite([oc.Encoders(1024), oc.PoseFix(rate=10.0, latency=0.1, std=0.001)], dt=DT, seed=3))
    res = oc.closed_loop(robot, oc.FeedForward(robot, dt=DT), oc.Lemniscate(), 2.0, estimator=rec)
    K = 40
    assert rec.resets == 1 and len(rec.calls) == K
    assert rec.calls[0][1] is None  # no time passes before the first estimate
    for k in range(1, K):
        np.testing.assert_allclose(rec.calls[k][1], res.commanded[k - 1])  # the torque sent over the last period
    for k, (ms, _) in enumerate(rec.calls):
        t = k * DT
        assert all(m.t_arrived <= t + 1e-9 and m.t_taken <= m.t_arrived for m in ms)
        poses = [m for m in ms if m.kind == "pose"]
        assert len(poses) == (1 if k >= 2 and k % 2 == 0 else 0)  # taken every 0.1 s, 0.1 s late
        for m in poses:
            assert m.t_taken == pytest.approx(t - 0.1)
        enc = [m for m in ms if m.kind == "encoders"]
        assert len(enc) == 1 and enc[0].t_taken == pytest.approx(t)
    np.testing.assert_allclose(res.measured, res.estimation.x)


def test_estimation_record_round_trips_and_json_is_strict(tmp_path, robot):
    suite = oc.SensorSuite([oc.Encoders(2048), oc.Gyro(), oc.PoseFix(rate=10.0, latency=0.05)], dt=DT, seed=0)
    res = oc.closed_loop(robot, _nmpc(robot, 0.0), oc.Lemniscate(), 3.0, estimator=oc.Odometry(robot, oc.SensorSuite([oc.Encoders(2048), oc.Gyro()], dt=DT), DT))
    back = oc.ClosedLoopResult.from_npz(res.to_npz(tmp_path / "r.npz"))
    for a in ("x", "P", "truth", "t", "nis_value"):
        np.testing.assert_array_equal(getattr(back.estimation, a), getattr(res.estimation, a))
    assert back.estimation.sensors == res.estimation.sensors == "encoders 2048 counts/rev, gyro"
    json.loads(res.to_json(tmp_path / "s.json").read_text())  # strict JSON: no NaN, even without NEES
    ekf = oc.closed_loop(robot, _nmpc(robot), oc.Lemniscate(), 3.0, estimator=oc.EKF(robot, suite, DT))
    back = oc.ClosedLoopResult.from_npz(ekf.to_npz(tmp_path / "e.npz"))
    np.testing.assert_array_equal(back.estimation.d, ekf.estimation.d)
    assert back.estimation.summary() == ekf.estimation.summary()
    assert "estimation (EKF)" in repr(ekf)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(sensors="encoders"), "sensors"),
        (dict(estimator="ekf"), "estimator"),
        (dict(estimator="suite-dt"), "estimator.dt"),
        (dict(estimator="ekf-ok", disturbances=oc.Disturbances(noise_std=1e-3)), "disturbances.noise_std"),
        (dict(estimator="ekf-ok", observe="both"), "observe"),
        (dict(estimator="ekf-ok", sensors=42), "sensors"),
        (dict(estimator="ekf-ok", sensors=oc.SensorSuite([oc.Gyro()], dt=0.1)), "sensors.dt"),
        (dict(estimator="ekf-ok", x0_estimate=[0, 0, 0]), "x0_estimate"),
    ],
)
def test_bad_inputs(robot, kwargs, field):
    if kwargs.get("estimator") == "ekf-ok":
        kwargs["estimator"] = oc.EKF(robot, _suite(), DT)
    elif kwargs.get("estimator") == "suite-dt":
        kwargs["estimator"] = oc.EKF(robot, oc.SensorSuite([oc.Encoders()], dt=0.01), 0.01)
    with pytest.raises(ConfigError) as e:
        oc.closed_loop(robot, oc.FeedForward(robot, dt=DT), oc.Lemniscate(), 1.0, **kwargs)
    assert str(e.value).startswith(field) and "\n" not in str(e.value)


@pytest.mark.parametrize("make", [lambda r, s: oc.EKF(r, s, 0.01), lambda r, s: oc.MHE(r, s, 0.01), lambda r, s: oc.Odometry(r, s, 0.01)])
def test_an_estimator_runs_at_its_suites_period(robot, make):
    """An estimator updated once per poll must have the suite's period: a mismatch would run
    its clock ahead of the plant's (seen: 47 m off after 3 s in a hand-written loop)."""
    with pytest.raises(ConfigError) as e:
        make(robot, oc.SensorSuite([oc.Encoders(), oc.Gyro()], dt=DT))
    assert str(e.value).startswith("dt = 0.01") and "0.05 s" in str(e.value)


def test_cli_estimation_outputs(tmp_path, capsys):
    from omnictrl.cli import main

    out = tmp_path / "run"
    assert main(["mpc", "--T", "2", "--horizon", "10", "--estimator", "ekf", "--offset-free", "0.2", "--out", str(out)]) == 0
    assert (out / "estimation.png").exists()
    s = json.loads((out / "summary.json").read_text())
    assert s["run"]["estimator"] == "ekf" and s["run"]["offset-free gain"] == 0.2 and "pose fix" in s["run"]["sensors"]
    assert s["estimation"]["estimator"] == "EKF"
    line = capsys.readouterr().out
    assert "EKF: estimation RMSE" in line and "estimation.png" in line
    # A later run without an estimator in the same folder leaves no stale estimation figure.
    assert main(["mpc", "--T", "2", "--horizon", "10", "--out", str(out)]) == 0
    assert not (out / "estimation.png").exists()
    assert json.loads((out / "summary.json").read_text())["estimation"] is None
    capsys.readouterr()
    # The default sensors at a period they do not fit: named, before any solver is built.
    assert main(["mpc", "--estimator", "ekf", "--dt", "0.03", "--T", "3", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--sensors (default 'encoders,gyro,pose@10Hz+50ms') at a control period of 0.03 s" in err
    assert main(["mpc", "--estimator", "mhe", "--sensors", "encoders,pose@10Hz+2000ms", "--out", str(out)]) == 2
    assert "--mhe-horizon" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["ekf", "mhe"])
def test_encoder_model_contact_builds_the_estimator_the_robustness_runs_use(kind, robot):
    """``--encoder-model contact`` gives the EKF or MHE exactly the options of
    ``omnictrl.estimation.CONTACT_ENCODERS`` (what the robustness runs use); ``rigid`` the
    defaults; with the true state or odometry it is a one-line refusal naming the flag."""
    import argparse

    from omnictrl.cli import closed_loop as cli_closed_loop
    from omnictrl.estimation import CONTACT_ENCODERS

    def built(model, estimator=kind):
        args = argparse.Namespace(estimator=estimator, sensors=None, noise=0.0, mhe_horizon=20, seed=0, encoder_model=model)
        make = cli_closed_loop._estimation(args, robot, [0.05])
        return None if make is None else make(0.05)

    contact, rigid = built("contact"), built("rigid")
    # The attribute each option is kept under (the MHE keeps the state options in its EKF).
    where = {"estimate_wheel_scale": "wheel_scale_kind", "estimate_slip_compliance": "slip_compliance_kind",
             "wheel_rate_noise": "wheel_rate_noise", "slip_threshold": "slip_threshold"}
    for key, value in CONTACT_ENCODERS[type(contact).__name__].items():
        owner = contact._ekf if kind == "mhe" and key.startswith("estimate_") else contact
        assert getattr(owner, where[key]) == value, key
        assert getattr(rigid._ekf if kind == "mhe" and key.startswith("estimate_") else rigid, where[key]) != value, key
    assert contact.nz == rigid.nz + 4  # three wheel scales and one compliance
    for other in ("truth", "odometry"):
        with pytest.raises(oc.ConfigError, match="--encoder-model"):
            built("contact", other)


def test_the_period_is_stated_once(robot, plant):
    # The estimator gives its period to a suite built without one: the same run as a suite built
    # with it (same seed, same readings).
    free = oc.SensorSuite([oc.Encoders(2048), oc.Gyro(), oc.PoseFix(rate=10.0, latency=0.05, std=0.01)], seed=1)
    a = oc.closed_loop(plant, _nmpc(robot), oc.Lemniscate(), 2.0, estimator=oc.EKF(robot, free, DT))
    b = oc.closed_loop(plant, _nmpc(robot), oc.Lemniscate(), 2.0, estimator=oc.EKF(robot, _suite(), DT))
    assert free.dt == DT
    np.testing.assert_array_equal(a.measured, b.measured)
    np.testing.assert_array_equal(a.trajectory.u, b.trajectory.u)
    # Stated twice and different: one line naming the field and the period it must be.
    with pytest.raises(ConfigError, match=rf"^estimator.dt = 0.025: must be the control period {DT} s$"):
        oc.closed_loop(plant, _nmpc(robot), oc.Lemniscate(), 2.0, estimator=oc.EKF(robot, oc.SensorSuite([oc.Encoders(2048)], 0.025)))
    # record() gives a suite without a period the log's.
    log = oc.identification.record(oc.RigidPlant(robot), np.zeros((10, 3)), 0.02, sensors=oc.SensorSuite([oc.Encoders(2048)]))
    assert np.allclose(np.diff(log.t), 0.02)


def test_the_loops_sensors_are_the_kinds_the_estimator_fuses(robot, plant):
    # Coarser encoders than the estimator assumes: a mismatch to study, allowed. A pose fix the
    # estimator does not know: refused in one line before the run (it was 5 silent faults).
    ekf = oc.EKF(robot, oc.SensorSuite([oc.Encoders(2048), oc.Gyro()], DT), DT)
    coarse = oc.SensorSuite([oc.Encoders(512), oc.Gyro()], DT)
    res = oc.closed_loop(plant, _nmpc(robot), oc.Lemniscate(), 0.5, estimator=ekf, sensors=coarse)
    assert res.estimation is not None
    with pytest.raises(ConfigError, match=r"^sensors = 'encoders, gyro, pose': must be the kinds of sensors the estimator fuses: encoders, gyro$"):
        oc.closed_loop(plant, _nmpc(robot), oc.Lemniscate(), 0.5, estimator=ekf, sensors=_suite())
