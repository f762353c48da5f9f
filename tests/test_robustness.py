"""Robustness (issue 20): an estimator that survives bad starts, outliers, implausible
readings and slip; a loop (closed_loop, and realtime.run in test_realtime) that never raises
because of a bad estimate; the robustness runs on family members.

The family-wide numbers (every member, every pipeline) are the benchmark's
(``benchmarks/bench_robustness.py``); here: what is exact, and one run of each failure mode.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.estimation import EKF, Estimate
from omnictrl.plants import PlantFamily, RigidPlant
from omnictrl.sensors import Encoders, Gyro, Measurement, PoseFix, SensorSuite

DT = 0.01
REF = oc.Lemniscate(amplitude=1.0, period=8.0)


@pytest.fixture(scope="module")
def robot():
    return oc.OmniRobot()


# --- the estimator -------------------------------------------------------------------------------


def _suite(seed=0):
    return SensorSuite([Encoders(2048), Gyro(), PoseFix(rate=10.0, std=(2e-3, 2e-3, 5e-3), latency=0.05)], DT, seed=seed)


def _ekf_run(robot, *, T=3.0, start=None, corrupt=None, seed=0, cls=EKF, **kw):
    """The EKF (or ``cls``, e.g. the MHE) on the rigid plant along the 8 s lemniscate
    (feed-forward torques); ``start`` offsets the filter's initial state, ``corrupt(k, t, ms)``
    edits the readings. Returns the time, the position error norm and the filter."""
    suite = _suite(seed)
    ekf = cls(robot, suite, DT, **kw)
    K = int(round(T / DT))
    U = oc.inverse_torques(robot, REF, (np.arange(K) + 0.5) * DT)
    plant = RigidPlant(robot)
    x0 = REF.state(np.array([0.0]))[0]
    plant.reset(x0)
    suite.reset(plant)
    ekf.reset(x0 + (0.0 if start is None else np.asarray(start, dtype=float)))
    err, events = np.empty(K), []
    for k in range(K):
        plant.step(U[k], DT)
        ms = suite.poll(plant)
        if corrupt is not None:
            ms = corrupt(k, plant.t, ms)
        e = ekf.update(ms, U[k])
        events += list(e.events)
        err[k] = np.hypot(*(e.x[:2] - plant.state[:2]))
    return (np.arange(K) + 1) * DT, err, ekf, events


def test_recovers_from_a_bad_start_within_a_second(robot):
    """Started 0.3 m and 0.5 m/s off with the default P0 (1 cm, 1 cm/s: 30 and 50 sigma): within
    5 mm of the truth after 1 s, the recoveries counted. (Before: 23 mm after 1 s, the velocity
    error absorbed by the filter for most of a second.)"""
    t, err, ekf, events = _ekf_run(robot, start=[0.3, 0.0, 0.0, 0.5, 0.0, 0.0])
    assert err[0] > 0.25
    assert err[t >= 1.0].max() < 0.005, err[t >= 1.0].max()
    assert ekf.forced >= 1 and "recovery" in events


def test_a_100_m_outlier_is_gated_and_forgotten(robot):
    hit = {}

    def corrupt(k, t, ms):
        if "t" not in hit and t > 1.0 and any(m.kind == "pose" for m in ms):
            hit["t"] = t
            return [Measurement(m.t_taken, m.t_arrived, m.kind, m.value + np.array([100.0, 0.0, 0.0])) if m.kind == "pose" else m for m in ms]
        return ms

    t, err, ekf, _ = _ekf_run(robot, corrupt=corrupt)
    assert ekf.rejected["pose"] >= 1
    assert err[t >= hit["t"] + 0.5].max() < 0.005
    assert err.max() < 0.01


def test_implausible_readings_are_never_fused(robot):
    """An encoder jumping by 1e9 counts and a gyro reading 1e6 rad/s: dropped and counted; the
    jumped encoder keeps counting from where it jumped to, and the estimate does not notice."""
    jumped = {"enc": 0}

    def corrupt(k, t, ms):
        out = []
        for m in ms:
            if m.kind == "encoders" and k >= 100:
                v = np.array(m.value, dtype=np.int64)
                v[1] += 10**9
                m = Measurement(m.t_taken, m.t_arrived, m.kind, v)
                jumped["enc"] += k == 100
            if m.kind == "gyro" and k == 150:
                m = Measurement(m.t_taken, m.t_arrived, m.kind, np.array([1e6]))
            out.append(m)
        return out

    _, err, ekf, events = _ekf_run(robot, corrupt=corrupt)
    assert ekf.implausible["encoders"] == 1 and ekf.implausible["gyro"] == 1
    assert "implausible encoders" in events and "implausible gyro" in events
    assert err.max() < 0.005


def _slipping_wheel():
    """A ``corrupt`` for :func:`_ekf_run`: wheel 0's encoder runs 20 rad/s ahead of the wheel
    from sample 100 to 130 (0.3 s; it spins on the floor) and keeps the offset after."""
    state = {"extra": 0.0}
    res = 2 * np.pi / 2048

    def corrupt(k, t, ms):
        if 100 <= k < 130:
            state["extra"] += 20.0 * DT
        out = []
        for m in ms:
            if m.kind == "encoders" and state["extra"]:
                v = np.array(m.value, dtype=np.int64)
                v[0] += int(round(state["extra"] / res))
                m = Measurement(m.t_taken, m.t_arrived, m.kind, v)
            out.append(m)
        return out
    return corrupt


@pytest.mark.parametrize("wheels", [3, 4])
def test_slip_on_one_wheel_is_detected_and_bounded(wheels):
    """One wheel's encoder runs 20 rad/s ahead of the wheel for 0.3 s (it spins on the floor): the
    kinematic test against the other wheels and the gyro flags it and the filter keeps within
    1 cm; fused as the no-slip model predicts it (``slip_threshold=None``) the estimate runs off."""
    robot = oc.OmniRobot() if wheels == 3 else oc.OmniRobot(oc.RobotParams.four_wheel())  # one and two redundant dof
    _, err, ekf, events = _ekf_run(robot, corrupt=_slipping_wheel())
    _, err0, ekf0, _ = _ekf_run(robot, corrupt=_slipping_wheel(), slip_threshold=None)
    assert ekf.slips >= 20 and "slip" in events
    assert ekf0.slips == 0
    assert err.max() < 0.01 and err0.max() > 3 * err.max(), (err.max(), err0.max())


@pytest.mark.parametrize("wheels", [3, 4])
def test_mhe_slip_on_one_wheel_is_bounded_in_the_window_and_the_arrival(wheels):
    """The same slipping wheel under the MHE with ``slip_threshold=4``: the 30 slipping readings
    are flagged, the wheel's angle noise over those intervals lets the count re-anchor it, and
    the arrival filter takes that noise along when the intervals leave the window, so the
    estimate stays within 1 cm; the rigid window (no slip bound) runs 13-23 cm off."""
    robot = oc.OmniRobot() if wheels == 3 else oc.OmniRobot(oc.RobotParams.four_wheel())
    _, err, mhe, _ = _ekf_run(robot, corrupt=_slipping_wheel(), cls=oc.MHE, slip_threshold=4.0)
    _, err0, mhe0, _ = _ekf_run(robot, corrupt=_slipping_wheel(), cls=oc.MHE)
    assert mhe.slips == 30 and mhe0.slips == 0
    assert err.max() < 0.01 and err0.max() > 0.1, (err.max(), err0.max())
    # No false slip on the rigid plant.
    _, err1, mhe1, _ = _ekf_run(robot, T=4.0, cls=oc.MHE, slip_threshold=4.0)
    assert mhe1.slips == 0 and err1.max() < 0.005


def test_mhe_gate_lockout_is_broken(robot):
    """The MHE started 0.3 m and 0.5 m/s off: its pose fixes are gated out as outliers, five in
    a row; the next is placed past the gate with the arrival re-opened (counted in ``forced``),
    and the estimate is within 5 mm after 1 s. With no recovery (``max_rejections`` huge) every
    fix is gated out and it stays tens of centimetres off."""
    start = [0.3, 0.0, 0.0, 0.5, 0.0, 0.0]
    t, err, mhe, _ = _ekf_run(robot, start=start, cls=oc.MHE)
    assert err[0] > 0.25 and mhe.forced >= 1
    assert err[t >= 1.0].max() < 0.005, err[t >= 1.0].max()
    t, err0, mhe0, _ = _ekf_run(robot, start=start, cls=oc.MHE, max_rejections=10**9)
    assert mhe0.forced == 0 and mhe0.rejected["pose"] > 20 and err0[t >= 1.0].min() > 0.1, (mhe0.rejected, err0[t >= 1.0].min())


def test_no_false_slip_on_the_rigid_plant(robot):
    _, err, ekf, _ = _ekf_run(robot, T=4.0)
    assert ekf.slips == 0 and ekf.forced == 0 and err.max() < 0.005


# --- the loop never raises because of a bad estimate ---------------------------------------------


class _Flaky:
    """An estimator that wraps the EKF and raises, or returns a non-finite or absurd estimate,
    at the given samples."""

    def __init__(self, ekf, raise_at=(), nan_at=(), absurd_at=(), short_at=(), bad_d_at=()):
        self.ekf, self.k = ekf, 0
        self.raise_at, self.nan_at, self.absurd_at = set(raise_at), set(nan_at), set(absurd_at)
        self.short_at, self.bad_d_at = set(short_at), set(bad_d_at)
        self.sensors, self.dt, self.resets = ekf.sensors, ekf.dt, 0

    def reset(self, x0, P0=None, t0=0.0, wheel_angles=None):
        self.resets += 1
        self.ekf.reset(x0, P0, t0, wheel_angles=wheel_angles)

    def update(self, ms, u):
        self.k += 1
        e = self.ekf.update(ms, u)
        if self.k in self.raise_at:
            raise RuntimeError("sensor driver gave up")
        if self.k in self.nan_at:
            return Estimate(t=e.t, x=np.full(6, np.nan), P=e.P)
        if self.k in self.absurd_at:
            return Estimate(t=e.t, x=np.array([0.0, 0.0, 0.0, 12.0, -28.0, -24.0]), P=e.P)
        if self.k in self.short_at:
            return Estimate(t=e.t, x=e.x[:5], P=e.P)
        if self.k in self.bad_d_at:
            return Estimate(t=e.t, x=e.x, P=e.P, d=np.full(3, np.nan))
        return e

    def __getattr__(self, name):
        return getattr(self.ekf, name)


def test_closed_loop_never_raises_on_a_bad_estimate(robot):
    """Before: an estimate outside the NMPC's validity region ended the run with a ConfigError
    raised from inside it. Now every bad estimate is a counted "fault" sample that brakes on
    the encoders within the torque limit; the run completes and tracks again afterwards."""
    dt = 0.05
    suite = SensorSuite([Encoders(2048), Gyro(), PoseFix(rate=10.0, latency=0.05)], dt, seed=2)
    est = _Flaky(EKF(robot, suite, dt), raise_at=set(range(40, 50)), nan_at={60}, absurd_at={80, 81}, short_at={90}, bad_d_at={95})
    nmpc = oc.NMPC(robot, horizon=10, dt=dt, options=oc.MPCOptions(offset_free=0.2))
    ref = oc.Lemniscate(amplitude=1.0, period=20.0)
    res = oc.closed_loop(robot, nmpc, ref, 8.0, estimator=est)
    status = np.array(res.status)
    # Ten samples in a row raised: the estimator is restarted at the loop's time each time and
    # works again the sample after the last (before: it was restarted at its own frozen time and
    # refused every later reading as "from the future").
    assert list(np.flatnonzero(status == "fault")) == [*range(39, 49), 59, 79, 80, 89, 94]
    assert res.fallback_counts["fault"] == 15 and res.summary()["fault samples (estimate or controller)"] == 15
    assert np.all(np.abs(res.commanded) <= robot.params.limits.tau_max + 1e-9)
    assert "estimate fault" in res.messages[39] and "RuntimeError" in res.messages[39]
    assert est.resets >= 2  # the estimator restarted after it raised
    assert res.position_error[-40:].max() < 0.02
    assert res.estimation.events["fault: estimator raised"] == 10 and res.estimation.events["fault: unusable estimate"] == 5
    assert "must be 3 finite numbers" in res.messages[94]


# --- the robustness runs -------------------------------------------------------------------------


def test_family_run_scores_what_the_loop_did_and_plots_the_spread(mujoco_available):
    """family_run's numbers are the closed-loop result's own, recomputed here; the run's JSON
    is strict; the spread figure draws one line per run."""
    from omnictrl.plotting import plot_family_spread
    from omnictrl.robustness import SETTLE, family_run

    fam = PlantFamily(seed=0)
    runs = [family_run(fam, 0, pipe, "rti-of", "p2p", keep=True) for pipe in ("truth", "ekf")]
    for run, res in runs:
        assert run.raised is None and res is not None
        pe = np.hypot(*(res.trajectory.x[:, :2] - res.reference[:, :2]).T)
        k0 = int(round(SETTLE / 0.05))
        assert run.rmse == pytest.approx(float(np.sqrt(np.mean(pe[k0:] ** 2))), rel=1e-12)
        json.loads(json.dumps(run.to_dict(), allow_nan=False))
    ekf_run, ekf_res = runs[1]
    err = np.hypot(*(ekf_res.estimation.x[:, :2] - ekf_res.estimation.truth[:, :2]).T)
    assert ekf_run.est_max == pytest.approx(err.max()) and ekf_run.diverged == bool(err.max() > 0.05)
    assert runs[0][0].est_rmse is None and runs[0][0].diverged is None
    fig, axes = plot_family_spread(runs)
    assert len(axes[0].get_lines()) >= 2 and len(axes[1].get_lines()) == 1


def test_the_8s_divergence_on_family_members(mujoco_available):
    """The 8 s lemniscate from rest, EKF-fed offset-free RTI NMPC. Member 8 (floor 0.98, 9 ms
    torque delay, payload +9 % at 23 mm): before, the estimate ran 62 mm off; now it holds to
    a few millimetres. Member 29 (floor 0.30, 29 % less mass): its floor cannot carry this
    reference, the plant slides away and the estimate with it; before, the run ended with a
    ConfigError raised from inside closed_loop; now the run completes, every command within the
    torque limit, and any unusable estimate is a counted fault (with the rigid encoder model
    there were some; with the creep and rate-noise model the estimate stays usable, if wrong,
    and there are none: the fault path itself is checked exactly above)."""
    from omnictrl.robustness import family_run

    fam = PlantFamily(seed=0)
    run = family_run(fam, 8, "ekf", "rti-of", "lem8")
    assert run.raised is None and run.est_max < 0.025, run
    run, res = family_run(fam, 29, "ekf", "rti-of", "lem8", keep=True)
    assert run.raised is None and res is not None and run.diverged
    status = np.array(res.status)
    assert run.faults == int(np.sum(status == "fault")) == res.summary()["fault samples (estimate or controller)"]
    tmax = fam.nominal.limits.tau_max
    assert np.all(np.isfinite(res.commanded)) and np.all(np.abs(res.commanded) <= tmax + 1e-9)


def test_the_slip_statistic_is_the_weighted_least_squares_residual():
    """The EKF's slip test computes chi2 through the left null space of its rows; it is the
    weighted least-squares residual of an independent solve."""
    from omnictrl.estimation._kinematic import _left_null

    rng = np.random.default_rng(0)
    for m in (4, 5):
        H, y, var = rng.normal(size=(m, 3)), rng.normal(size=m), rng.uniform(0.1, 2.0, m)
        w = 1.0 / np.sqrt(var)
        sol = np.linalg.lstsq(H * w[:, None], y * w, rcond=None)[0]
        C = _left_null(H)
        v = C.T @ y
        assert C.shape == (m, m - 3)
        assert v @ np.linalg.solve((C.T * var) @ C, v) == pytest.approx(np.sum(((y - H @ sol) * w) ** 2), rel=1e-12)


class _FlakyController(oc.FeedForward):
    """Raises at sample 10 and returns NaN torques at sample 20."""

    def step(self, x, t):
        k = int(round(t / self.dt))
        if k == 10:
            raise RuntimeError("QP workspace corrupted")
        out = super().step(x, t)
        if k == 20:
            return dataclasses.replace(out, u=np.full(3, np.nan))
        return out


def test_closed_loop_never_raises_on_a_failing_controller(robot):
    """Before: a controller that raised ended the run with its exception. Now it is a fault
    sample that brakes within the limit, like an unusable estimate, and the run completes."""
    res = oc.closed_loop(robot, _FlakyController(robot, dt=0.05), oc.Lemniscate(amplitude=1.0, period=20.0), 2.0)
    status = np.array(res.status)
    assert list(np.flatnonzero(status == "fault")) == [10, 20]
    assert "controller fault" in res.messages[10] and "RuntimeError" in res.messages[10]
    assert "finite" in res.messages[20]
    assert np.all(np.isfinite(res.commanded)) and np.all(np.abs(res.commanded) <= robot.params.limits.tau_max + 1e-12)
    assert res.summary()["fault samples (estimate or controller)"] == 2
