"""The EKF and the odometry baseline (omnictrl.estimation): consistency, late fixes, the
disturbance estimate, Jacobians, outlier gating, drift and bad inputs.

The simulated truth is drawn from the filter's own model wherever consistency is checked: the
initial error from P0, the gyro bias, the torque disturbance and the wheels' kinematic scale
errors from their priors, a white torque
noise of the filter's ``process_noise`` on top of the feed-forward torques of a lemniscate.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

import omnictrl as oc
from omnictrl.estimation import EKF, Odometry
from omnictrl.plants import RigidPlant
from omnictrl.sensors import Encoders, Gyro, Measurement, PoseFix, SensorSuite

from .conftest import constrained_dynamics

DT = 0.01
SIGMA = 0.02  # N m: the torque noise the plant receives, equal to the filter's process_noise
SIGMA_DEFAULT = 0.02  # N m: the EKF's default process_noise
REF = oc.Lemniscate(amplitude=1.0, period=8.0, spin=0.3)
P0 = np.diag([0.01] * 6) ** 2


def _torques(robot: oc.OmniRobot, T: float) -> np.ndarray:
    K = int(round(T / DT))
    return oc.inverse_torques(robot, REF, (np.arange(K) + 0.5) * DT)


def _run(robot, seed, *, T=2.5, pose=None, noise=SIGMA, offset=None, bias_std=1e-3, draw_prior=True, counts=2048, creep=None, jitter=None, **ekf_kw):
    """One seeded run of plant + suite + EKF; returns the NEES, errors and what was seen.
    ``creep``: a constant slip compliance of the plant's contacts (rad/s per N m, per wheel);
    ``jitter``: a white relative error of the wheels' rates, held over each step.

    The disturbance prior is 0.02 N m (``disturbance_std``) unless given: drawn from the 0.1 N m
    default, the open-loop plant would spin away from the figure eight."""
    ekf_kw.setdefault("disturbance_std", 0.02)
    rng = np.random.default_rng(10_000 + seed)
    U = _torques(robot, T)
    x0 = REF.state(np.array([0.0]))[0]
    bias = rng.normal() * bias_std if draw_prior else 0.0
    pose = PoseFix(rate=10.0, std=0.01, latency=0.05) if pose is None else pose
    suite = SensorSuite([Encoders(counts), Gyro(initial_bias=bias), pose], DT, seed=seed)
    ekf = EKF(robot, suite, DT, process_noise=SIGMA, **ekf_kw)
    n = robot.nu
    d = np.zeros(n) if offset is None else np.asarray(offset, dtype=float)
    if draw_prior and ekf.estimate_disturbance:
        d = d + rng.normal(size=n) * ekf.disturbance_std
    plant = RigidPlant(robot)
    plant.reset(x0)
    if draw_prior and ekf.estimate_wheel_scale:  # a separate stream: the other draws stay as they were
        srng = np.random.default_rng(20_000 + seed)
        plant = _ScaledWheels(plant, srng.normal(size=n) * ekf.wheel_scale_std, ekf.wheel_scale_noise, DT, srng)
    if draw_prior and ekf.estimate_slip_compliance:
        crng = np.random.default_rng(30_000 + seed)
        nc = ekf.index["compliance"].stop - ekf.index["compliance"].start
        plant = _CreptWheels(plant, crng.normal(size=nc) * ekf.slip_compliance_std, ekf.slip_compliance_noise, DT, crng)
    if creep is not None:
        plant = _CreptWheels(plant, creep, 0.0, DT, None)
    if jitter is not None:
        plant = _JitteryWheels(plant, jitter, np.random.default_rng(40_000 + seed))
    suite.reset(plant)
    xe0 = x0 + (rng.normal(size=6) * np.sqrt(np.diag(P0)) if draw_prior else 0.0)
    ekf.reset(xe0, P0)
    ekf.update(suite.poll(plant), None)
    K = U.shape[0]
    nees, err, dest = np.empty(K), np.empty((K, 6)), []
    truth = [plant.state]
    fixes, nis = [], []
    for k in range(K):
        w = rng.normal(size=n) * noise
        plant.step(U[k] + d + w, DT)
        if draw_prior and ekf.estimate_disturbance:
            d = d + rng.normal(size=n) * ekf.disturbance_noise * np.sqrt(DT)
        truth.append(plant.state)
        ms = suite.poll(plant)
        fixes += [(m.value, truth[int(round(m.t_taken / DT))]) for m in ms if m.kind == "pose"]
        e = ekf.update(ms, U[k])
        nis += [q for q in e.nis if q[0] == "pose"]
        ex = e.x - plant.state
        nees[k] = ex @ np.linalg.solve(e.P, ex)
        err[k] = ex
        dest.append(e.d)
    return {"nees": nees, "err": err, "d": np.array(dest) if ekf.estimate_disturbance else None, "d_true": d, "ekf": ekf, "fixes": fixes, "nis": nis,
            "c": ekf.slip_compliance, "j": ekf.wheel_rate_noise_estimate}


class _ScaledWheels:
    """The rigid plant as its encoders see it with a per-wheel kinematic scale error ``s`` (a
    random walk, the EKF's own model of a rolling-radius error): each wheel's angle advances by
    ``(1 + s_i)`` times the plant's. Everything else is the plant's."""

    def __init__(self, plant, s0, noise, dt, rng):
        self._p, self.s, self._noise, self._dt, self._rng = plant, np.array(s0, dtype=float), noise, dt, rng
        self._last = plant.wheel_angles.copy()
        self.wheel_angles = self._last.copy()

    def step(self, u, dt):
        self._p.step(u, dt)
        new = self._p.wheel_angles
        self.wheel_angles = self.wheel_angles + (new - self._last) * (1.0 + self.s)
        self._last = new.copy()
        self.s = self.s + self._rng.normal(size=self.s.size) * self._noise * np.sqrt(self._dt)

    def __getattr__(self, name):
        return getattr(self._p, name)


class _CreptWheels:
    """The plant as its encoders see it with contacts of slip compliance ``c`` (rad/s per N m,
    a random walk, one per wheel or one for all: the EKF's own creep model): each wheel's angle
    advances by ``c_i tau_i dt`` more than the plant's, ``tau`` the torque it received over
    the step. Everything else is the plant's."""

    def __init__(self, plant, c0, noise, dt, rng):
        self._p, self.c, self._noise, self._dt, self._rng = plant, np.array(c0, dtype=float), noise, dt, rng
        self.wheel_angles = plant.wheel_angles.copy()
        self._last = self.wheel_angles.copy()

    def step(self, u, dt):
        self._p.step(u, dt)
        new = self._p.wheel_angles
        self.wheel_angles = self.wheel_angles + (new - self._last) + self.c * np.asarray(u) * dt
        self._last = new.copy()
        if self._noise:
            self.c = self.c + self._rng.normal(size=self.c.size) * self._noise * np.sqrt(self._dt)

    def __getattr__(self, name):
        return getattr(self._p, name)


class _JitteryWheels:
    """The plant as its encoders see it with wheels that roll unevenly: each step, each wheel's
    angle advances by ``1 + j n_i`` times the plant's (``n_i`` standard normal, drawn per step):
    the EKF's ``wheel_rate_noise`` model."""

    def __init__(self, plant, j, rng):
        self._p, self.j, self._rng = plant, float(j), rng
        self.wheel_angles = plant.wheel_angles.copy()
        self._last = self.wheel_angles.copy()

    def step(self, u, dt):
        self._p.step(u, dt)
        new = self._p.wheel_angles
        self.wheel_angles = self.wheel_angles + (new - self._last) * (1.0 + self.j * self._rng.normal(size=new.size))
        self._last = new.copy()

    def __getattr__(self, name):
        return getattr(self._p, name)


_GOOD: dict[int, dict] = {}


def _good_run(robot, seed: int, scale=False) -> dict:
    """:func:`_run` with the defaults (and ``estimate_wheel_scale=scale``; ``"creep"``: with
    the per-wheel scale and slip compliance), computed once per seed (tests 1 and 2 share them)."""
    key = (seed, scale)
    if key not in _GOOD:
        # The creep prior narrower than the default 1 rad/s per N m: with the truth drawn from
        # that wide a prior, the bilinear creep c u (and the plant's c d) is beyond what the filter's
        # linearisation keeps consistent (measured: a 12-run NEES average of 8.3 against its
        # band's 7.9; with 0.2 rad/s per N m, 5.4).
        kw = ({"estimate_wheel_scale": "per-wheel", "estimate_slip_compliance": "per-wheel", "slip_compliance_std": 0.3} if scale == "creep"
              else {"estimate_wheel_scale": scale})
        _GOOD[key] = _run(robot, seed, **kw)
    return _GOOD[key]


def _pose_error(fix: np.ndarray, x: np.ndarray) -> np.ndarray:
    e = fix - x[:3]
    e[2] = np.angle(np.exp(1j * e[2]))
    return e


def _pos_rmse(runs) -> float:
    return float(np.sqrt(np.mean([np.mean(r["err"][:, :2] ** 2) for r in runs])))


# --- 1. consistency ------------------------------------------------------------------------------


@pytest.mark.parametrize("scale", [False, "per-wheel", "creep"])
def test_nees_inside_its_95_percent_band_over_50_runs(robot3, scale):
    """50 seeded runs of 2.5 s (25 with the wheel scales or the creep): the 50-run average NEES
    (6 dof) lies in the two-sided 95 % band chi2(6 * 50) / 50 = [5.08, 7.00] (chi2(6 * 25) / 25
    = [4.68, 7.44] for 25), both averaged over time and at (nearly) every step.

    The band is that of a 50-run average at one time step (Bar-Shalom's test); the time average
    is checked against the same band, not a narrower one, because successive NEES values of a
    run are strongly correlated (a narrower band would assume 300 independent samples per run).
    The pose fixes' NIS (3 dof) is checked in its band too. With the wheel-scale state, the
    encoders' scale errors are drawn from its prior too; with the slip compliance (``"creep"``),
    the contacts' compliances as well."""
    N = 50 if scale is False else 25  # the augmented variants on half the runs, their band wider to match (the suite's time)
    runs = [_good_run(robot3, s, scale) for s in range(N)]
    nees = np.array([r["nees"] for r in runs])
    lo, hi = chi2.ppf([0.025, 0.975], 6 * N) / N
    avg = nees.mean(axis=0)
    assert lo < avg.mean() < hi, (avg.mean(), lo, hi)
    assert np.mean((avg > lo) & (avg < hi)) > 0.9
    q = np.array([x[1] for r in runs for x in r["nis"]])
    lo3, hi3 = chi2.ppf([0.025, 0.975], 3 * q.size) / q.size
    assert lo3 < q.mean() < hi3, (q.mean(), lo3, hi3)
    # False alarms of the 99.9 % gate on the (outlier-free) fixes: about 0.1 % of them.
    assert sum(r["ekf"].rejected["pose"] for r in runs) <= 0.005 * q.size
    if scale:
        return
    # A filter told a tenth of the true process noise is overconfident: the same test fails.
    bad = np.array([_run(robot3, s, noise=10 * SIGMA)["nees"] for s in range(10)])
    assert bad.mean() > chi2.ppf(0.975, 60) / 10


# --- 2. delayed fixes ----------------------------------------------------------------------------


def test_late_fix_rolled_back_equals_the_same_fix_on_time(robot3):
    """A fix fused 5 steps late through the buffer gives exactly the estimate of a filter that
    received it on time (same encoders and gyro), not only a similar one."""
    suite = SensorSuite([Encoders(2048), Gyro(), PoseFix(rate=10.0, latency=0.05)], DT, seed=3)
    a, b = EKF(robot3, suite, DT), EKF(robot3, suite, DT)
    U = _torques(robot3, 0.2)
    plant = RigidPlant(robot3)
    x0 = REF.state(np.array([0.0]))[0]
    plant.reset(x0)
    suite.reset(plant)
    a.reset(x0 + 0.005)
    b.reset(x0 + 0.005)
    fix = None
    for k in range(U.shape[0]):
        plant.step(U[k], DT)
        ms = [m for m in suite.poll(plant) if m.kind != "pose"]
        now = list(ms)
        if k == 7:  # a fix taken now, delivered to b five steps later
            fix = Measurement(plant.t, plant.t + 0.05, "pose", plant.state[:3] + np.array([0.01, -0.008, 0.004]))
            now.append(fix)
        late = ms + ([fix] if k == 12 else [])
        ea, eb = a.update(now, U[k]), b.update(late, U[k])
        if 7 <= k < 12:
            assert np.linalg.norm(ea.x - eb.x) > 1e-4  # b has not seen the fix yet
    assert ea.nis and eb.nis
    np.testing.assert_allclose(eb.x, ea.x, atol=1e-12)
    np.testing.assert_allclose(eb.P, ea.P, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(b.z, a.z, atol=1e-12)


def test_ignoring_the_latency_is_measurably_worse(robot3):
    """Fusing the 50 ms-late fixes as if they were current: position RMSE several times larger
    and NEES far above its band; the correct fusion stays consistent."""
    good = [_good_run(robot3, s) for s in range(10)]
    naive = [_run(robot3, s, assume_no_latency=True) for s in range(10)]
    rg, rn = _pos_rmse(good), _pos_rmse(naive)
    assert rn > 3 * rg, (rg, rn)
    hi = chi2.ppf(0.975, 60) / 10
    assert np.mean([r["nees"] for r in good]) < hi
    assert np.mean([r["nees"] for r in naive]) > 3 * hi
    # A filter with a buffer too short for its suite would drop the fixes; this one dropped none.
    assert all(r["ekf"].dropped == 0 for r in good)


# --- 3. disturbance ------------------------------------------------------------------------------


def test_constant_torque_offset_is_estimated(robot3):
    """The plant receives u + d with a constant d the filter does not know: its estimate of d
    converges to it (within 10 mN m), and without the d state the velocity is worse and the
    filter inconsistent (the encoders and fixes still hold the position)."""
    d_true = np.array([0.06, -0.04, 0.03])
    r = _run(robot3, 0, T=4.0, offset=d_true, noise=0.0, draw_prior=False)
    d_end = r["d"][-50:].mean(axis=0)
    np.testing.assert_allclose(d_end, d_true, atol=0.01)
    assert np.linalg.norm(r["d"][20] - d_true) > 2 * np.linalg.norm(d_end - d_true)
    without = _run(robot3, 0, T=4.0, offset=d_true, noise=0.0, draw_prior=False, estimate_disturbance=False)
    assert without["d"] is None
    vel = [float(np.sqrt(np.mean(x["err"][:, 3:5] ** 2))) for x in (r, without)]
    assert vel[1] > 1.5 * vel[0], vel
    assert r["nees"].mean() < chi2.ppf(0.975, 6) < without["nees"].mean()


def test_contact_creep_is_estimated(robot3):
    """Encoders that count ``c u_i`` more than the wheels roll (a loaded contact's creep, known
    per wheel): the per-wheel slip compliance converges to it (within 0.1 rad/s per N m, from a
    zero prior mean), and the position estimate is several times better than the rigid encoder
    model's, whose velocity follows the over-counting wheels. With 2 mm fixes (those of the
    robustness runs): the creep the three wheels share is told apart from the torque
    disturbance by the fixes alone, and with 1 cm fixes it takes longer than 4 s (measured:
    each compliance 0.33 low after 4 s, 0.2 after 10 s)."""
    c_true = np.array([1.5, 0.8, 1.1])
    kw = dict(T=4.0, noise=0.0, draw_prior=False, creep=c_true, pose=PoseFix(rate=10.0, std=0.002, latency=0.05))
    r = _run(robot3, 0, estimate_slip_compliance="per-wheel", **kw)
    rigid = _run(robot3, 0, **kw)
    np.testing.assert_allclose(r["c"], c_true, atol=0.1)
    assert rigid["c"] is None
    assert _pos_rmse([rigid]) > 3 * _pos_rmse([r]), (_pos_rmse([rigid]), _pos_rmse([r]))
    # A filter that knows the creep is consistent; one that does not, far outside its band.
    assert r["nees"][100:].mean() < chi2.ppf(0.975, 6) < rigid["nees"][100:].mean()


def test_adaptive_wheel_rate_noise_finds_uneven_wheels(robot3):
    """Wheels that roll 3 % unevenly (a white rate error per step, the filter's own model):
    ``wheel_rate_noise="adaptive"`` finds the level from the kinematic residual alone (within
    25 %), its position estimate beats the filter that assumes even wheels and its NEES is in
    the 95 % band where the other's is not; on even wheels the adaptive level stays below 0.5 %
    and costs nothing measurable (within 5 % of the filter without it)."""
    kw = dict(T=4.0, noise=0.0, draw_prior=False)
    ad = _run(robot3, 0, jitter=0.03, wheel_rate_noise="adaptive", **kw)
    even = _run(robot3, 0, jitter=0.03, **kw)
    assert 0.0225 < ad["j"] < 0.0375, ad["j"]
    assert even["j"] == 0.0
    assert _pos_rmse([even]) > 1.3 * _pos_rmse([ad]), (_pos_rmse([even]), _pos_rmse([ad]))
    hi = chi2.ppf(0.975, 6)
    assert ad["nees"][100:].mean() < hi < even["nees"][100:].mean()
    smooth = _run(robot3, 0, wheel_rate_noise="adaptive", **kw)
    plain = _run(robot3, 0, **kw)
    assert smooth["j"] < 0.005, smooth["j"]
    assert _pos_rmse([smooth]) < 1.05 * _pos_rmse([plain]), (_pos_rmse([smooth]), _pos_rmse([plain]))


def test_gate_lockout_is_broken(robot3):
    """Gating the encoders of a filter whose model is off (an unmodelled torque offset) locks it
    out of its data: it rejects nearly every reading and drifts away. After max_rejections in a
    row the next reading is fused past the gate, and the filter stays within millimetres."""
    # The gate alone: without the disturbance state the wheel-scale state would take part of the
    # unmodelled torque as a rolling-radius error (measured: 15 mm position RMSE with it, 2.7 mm
    # without; the scale belongs with the disturbance state), and the slip model would let most
    # of the readings through bounded instead of rejecting them.
    kw = dict(T=4.0, offset=np.array([0.06, -0.04, 0.03]), noise=0.0, draw_prior=False, estimate_disturbance=False,
              estimate_wheel_scale=False, slip_threshold=None, gate_kinds=("encoders", "pose"))
    locked = _run(robot3, 0, max_rejections=10**9, **kw)
    guarded = _run(robot3, 0, **kw)
    assert locked["ekf"].rejected["encoders"] > 300 and locked["ekf"].forced == 0
    assert guarded["ekf"].forced > 0
    assert _pos_rmse([locked]) > 0.05 and _pos_rmse([guarded]) < 0.01


# --- 4. Jacobians --------------------------------------------------------------------------------


def _rk4_augmented(params: oc.RobotParams, z: np.ndarray, u: np.ndarray, dt: float, nb: int) -> np.ndarray:
    """The augmented step in numpy on the independent Lagrange-multiplier model of conftest;
    ``z = [x, theta, bias (nb), d, s]`` or ``[..., s, c]``, each wheel turning ``1 + s_i`` times
    its rolling speed, plus ``c_i u_i`` (its contact's creep under the command) when ``c`` is there."""
    n = params.n_wheels
    A = np.array([[np.cos(w.drive), np.sin(w.drive), w.distance * np.sin(w.drive - w.position)] for w in params.wheels]).T

    def f(zz):
        x = zz[:6]
        tau = u + zz[6 + n + nb : 6 + 2 * n + nb]
        c, s = np.cos(x[2]), np.sin(x[2])
        twist = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) @ x[3:]
        out = np.zeros_like(zz)
        out[:3] = x[3:]
        out[3:6] = constrained_dynamics(params, x, tau)
        out[6 : 6 + n] = A.T @ twist / params.r * (1.0 + zz[6 + 2 * n + nb : 6 + 3 * n + nb])
        if zz.size > 6 + 3 * n + nb:
            out[6 : 6 + n] += zz[6 + 3 * n + nb :] * u  # the creep of the commanded torque
        return out

    k1 = f(z)
    k2 = f(z + dt / 2 * k1)
    k3 = f(z + dt / 2 * k2)
    k4 = f(z + dt * k3)
    return z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@pytest.mark.parametrize("which", ["robot3", "robot4"])
@pytest.mark.parametrize("creep", [False, True])
def test_transition_and_jacobians_against_independent_model(which, creep, request):
    robot = request.getfixturevalue(which)
    n = robot.nu
    suite = SensorSuite([Encoders(2048), Gyro(), PoseFix()], DT, seed=0)
    ekf = EKF(robot, suite, DT, estimate_wheel_scale="per-wheel", estimate_slip_compliance="per-wheel" if creep else False)
    rng = np.random.default_rng(5)
    for _ in range(3):
        z = np.concatenate([rng.uniform(-1, 1, 3), rng.uniform(-1.5, 1.5, 3), rng.uniform(-3, 3, n), [0.01], rng.uniform(-0.1, 0.1, n), rng.uniform(-0.03, 0.03, n),
                            rng.uniform(0.0, 2.0, n if creep else 0)])
        u = rng.uniform(-0.5, 0.5, n)
        zn = np.asarray(ekf.transition(z, u)).ravel()
        np.testing.assert_allclose(zn, _rk4_augmented(robot.params, z, u, DT, 1), rtol=1e-9, atol=1e-11)
        F, G = (np.asarray(m) for m in ekf.transition_jacobians(z, u))
        h = 1e-6
        Ffd = np.column_stack([(_rk4_augmented(robot.params, z + h * e, u, DT, 1) - _rk4_augmented(robot.params, z - h * e, u, DT, 1)) / (2 * h) for e in np.eye(z.size)])
        Gfd = np.column_stack([(_rk4_augmented(robot.params, z, u + h * e, DT, 1) - _rk4_augmented(robot.params, z, u - h * e, DT, 1)) / (2 * h) for e in np.eye(n)])
        np.testing.assert_allclose(F, Ffd, atol=1e-7)
        np.testing.assert_allclose(G, Gfd, atol=1e-7)
        Q = np.asarray(ekf.process_covariance(z, u))
        np.testing.assert_allclose(Q[:6 + n, :6 + n], SIGMA_DEFAULT**2 * G[:6 + n] @ G[:6 + n].T, rtol=1e-9, atol=1e-18)
    # The measurement models' Jacobians: y_pose = z[:3], y_gyro = phidot + b.
    yp, Hp = ekf.measurement_models["pose"](z)
    np.testing.assert_allclose(np.asarray(Hp), np.eye(ekf.nz)[:3])
    yg, Hg = ekf.measurement_models["gyro"](z)
    assert float(yg) == pytest.approx(z[5] + z[ekf.index["bias"]][0])
    np.testing.assert_allclose(np.asarray(Hg).ravel(), np.eye(ekf.nz)[5] + np.eye(ekf.nz)[ekf.index["bias"].start])



def test_prediction_matches_the_rigid_plant(robot3):
    """Without noise, the filter's one-step prediction is the plant's step (same RK4 sub-steps)."""
    suite = SensorSuite([Encoders(2048)], DT, seed=0)
    ekf = EKF(robot3, suite, DT, substeps=10, estimate_disturbance=False, estimate_wheel_scale=False)
    plant = RigidPlant(robot3, max_step=DT / 10)
    x0 = np.array([0.1, -0.2, 0.3, 0.4, -0.3, 1.0])
    plant.reset(x0)
    u = np.array([0.2, -0.1, 0.3])
    plant.step(u, DT)
    zn = np.asarray(ekf.transition(np.concatenate([x0, np.zeros(3)]), u)).ravel()
    np.testing.assert_allclose(zn, np.concatenate([plant.state, plant.wheel_angles]), rtol=1e-12, atol=1e-14)


def test_compiled_filter_gives_the_same_estimates(robot3):
    """``compiled=True`` (the step and its Jacobians in C) changes the speed, not the numbers."""
    suite = SensorSuite([Encoders(2048), Gyro(), PoseFix(rate=10.0, latency=0.05)], DT, seed=4)
    a, b = EKF(robot3, suite, DT), EKF(robot3, suite, DT, compiled=True)
    U = _torques(robot3, 0.3)
    plant = RigidPlant(robot3)
    x0 = REF.state(np.array([0.0]))[0]
    plant.reset(x0)
    suite.reset(plant)
    for f in (a, b):
        f.reset(x0)
    for k in range(U.shape[0]):
        plant.step(U[k], DT)
        ms = suite.poll(plant)
        ea, eb = a.update(ms, U[k]), b.update(ms, U[k])
    assert a.fused == b.fused > 2 * U.shape[0]
    np.testing.assert_allclose(eb.x, ea.x, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(eb.P, ea.P, rtol=1e-8, atol=1e-16)


# --- 5. outliers ---------------------------------------------------------------------------------


def test_gate_rejects_outliers_and_stays_consistent(robot3):
    """With 10 % outliers (20x the noise) the 99.9 % gate rejects nearly all of them and few
    inliers, and the NEES stays in its band; without the gate the position RMSE is far worse."""
    pose = PoseFix(rate=10.0, std=0.01, latency=0.05, outlier_rate=0.1)
    gated = [_run(robot3, s, pose=pose) for s in range(8)]
    open_ = [_run(robot3, s, pose=pose, gate=None) for s in range(8)]
    big = sum(int(np.any(np.abs(_pose_error(v, t)) > 0.05)) for r in gated for v, t in r["fixes"])
    nfix = sum(len(r["fixes"]) for r in gated)
    rejected = sum(r["ekf"].rejected["pose"] for r in gated)
    assert big >= 0.05 * nfix  # the outliers are there
    assert 0.8 * big <= rejected <= big + 0.02 * nfix, (big, rejected, nfix)
    assert all(r["ekf"].rejected["encoders"] == 0 and r["ekf"].forced == 0 for r in gated)
    lo, hi = chi2.ppf([0.025, 0.975], 6 * 8) / 8
    assert lo < np.mean([r["nees"] for r in gated]) < hi
    assert all(sum(r["ekf"].rejected.values()) == 0 for r in open_)
    assert _pos_rmse(open_) > 2 * _pos_rmse(gated)


# --- 6. odometry ---------------------------------------------------------------------------------


def _odometry_run(robot, T, sensors, seed=0):
    U = _torques(robot, T)
    suite = SensorSuite(sensors, DT, seed=seed)
    odo = Odometry(robot, suite, DT)
    plant = RigidPlant(robot)
    x0 = REF.state(np.array([0.0]))[0]
    plant.reset(x0)
    suite.reset(plant)
    odo.reset(x0)
    odo.update(suite.poll(plant), None)
    err, var = [], []
    for k in range(U.shape[0]):
        plant.step(U[k], DT)
        e = odo.update(suite.poll(plant), U[k])
        err.append(np.linalg.norm(e.x[:2] - plant.state[:2]))
        var.append(np.trace(e.P[:2, :2]))
    return np.array(err), np.array(var), e, plant.state


def test_odometry_is_exact_without_noise(robot3):
    """Fine encoders and a noise-free, unbiased gyro: dead reckoning of a 2 s lemniscate with
    rotation is within 1 mm (midpoint integration and the gyro's trapezoid are second order)."""
    err, var, e, x = _odometry_run(robot3, 2.0, [Encoders(2**24), Gyro(noise_density=0.0, bias_random_walk=0.0)])
    assert err.max() < 1e-3
    assert abs(e.x[2] - x[2]) < 1e-4
    np.testing.assert_allclose(e.x[3:], x[3:], atol=0.02)
    err_enc, *_ = _odometry_run(robot3, 2.0, [Encoders(2**24)])
    assert err_enc.max() < 1e-3  # encoders alone, heading from the wheels


def test_odometry_drifts(robot3):
    """A biased gyro (0.005 rad/s) and 2048-count encoders: the position error grows with time,
    and the covariance grows with it."""
    err, var, e, x = _odometry_run(robot3, 6.0, [Encoders(2048), Gyro(initial_bias=0.005)])
    assert err[-100:].mean() > 5 * err[:100].mean()
    assert err[-100:].mean() > 0.01
    assert abs(e.x[2] - x[2]) == pytest.approx(0.005 * 6.0, rel=0.05)  # the bias, integrated
    # The covariance grows from its start, and faster later (an unknown bias: heading ~ t, position ~ t^2).
    assert var[-1] > 5 * var[0] and var[-100:].min() > var[:300].max()
    assert var[-1] - var[-101] > 5 * (var[100] - var[0])
    assert e.d is None and e.nis == ()


# --- 7. bad inputs -------------------------------------------------------------------------------


def _suite(*sensors):
    return SensorSuite(list(sensors) or [Encoders(2048), Gyro(), PoseFix()], DT, seed=0)


def _ready(robot, est="ekf", **kw):
    suite = kw.pop("suite", None) or _suite()
    f = EKF(robot, suite, DT, **kw) if est == "ekf" else Odometry(robot, suite, DT)
    f.reset(np.zeros(6))
    return f


M = Measurement
BAD = [
    ("sensors", lambda r: EKF(r, [Encoders(2048)], DT)),
    ("sensors", lambda r: Odometry(r, "encoders", DT)),
    ("sensors", lambda r: Odometry(r, _suite(Gyro()), DT)),
    ("robot", lambda r: EKF(r.params, _suite(), DT)),
    ("dt", lambda r: EKF(r, _suite(), -0.01)),
    ("dt", lambda r: Odometry(r, _suite(), 0.0)),
    ("gate", lambda r: EKF(r, _suite(), DT, gate=1.5)),
    ("process_noise", lambda r: EKF(r, _suite(), DT, process_noise=-1.0)),
    ("estimate_disturbance", lambda r: EKF(r, _suite(), DT, estimate_disturbance=1)),
    ("gate_kinds", lambda r: EKF(r, _suite(), DT, gate_kinds="pose")),
    ("gate_kinds", lambda r: EKF(r, _suite(), DT, gate_kinds=("lidar",))),
    ("max_rejections", lambda r: EKF(r, _suite(), DT, max_rejections=0)),
    ("P0", lambda r: EKF(r, _suite(), DT, P0=np.eye(5))),
    ("P0", lambda r: EKF(r, _suite(), DT, P0=-np.eye(6))),
    ("x0", lambda r: _ready(r).reset(np.zeros(5))),
    ("u", lambda r: _ready(r).update([], np.zeros(2))),
    ("measurements", lambda r: _ready(r).update(M(0.0, 0.0, "gyro", np.zeros(1)), None)),
    ("measurements[0]", lambda r: _ready(r).update([(0.0, 0.0, "gyro", np.zeros(1))], None)),
    ("measurements[0].kind", lambda r: _ready(r).update([M(0.0, 0.0, "lidar", np.zeros(3))], None)),
    ("measurements[0].kind", lambda r: _ready(r, suite=_suite(Encoders(2048))).update([M(0.0, 0.0, "pose", np.zeros(3))], None)),
    ("measurements[0].value (encoders)", lambda r: _ready(r).update([M(0.0, 0.0, "encoders", np.zeros(2, dtype=int))], None)),
    ("measurements[0].value (encoders)", lambda r: _ready(r).update([M(0.0, 0.0, "encoders", np.zeros(3))], None)),
    ("measurements[0].value (gyro)", lambda r: _ready(r).update([M(0.0, 0.0, "gyro", np.zeros(2))], None)),
    ("measurements[0].value (pose)", lambda r: _ready(r).update([M(0.0, 0.0, "pose", np.array([0.0, np.nan, 0.0]))], None)),
    ("measurements[0].t_taken (pose)", lambda r: _ready(r).update([M(0.05, 0.05, "pose", np.zeros(3))], np.zeros(3))),
    ("measurements[0].t_taken", lambda r: _ready(r).update([M(float("nan"), 0.0, "gyro", np.zeros(1))], None)),
    ("measurements[0].value (gyro)", lambda r: _ready(r, "odometry").update([M(0.0, 0.0, "gyro", np.array([np.inf]))], None)),
    ("EKF.update", lambda r: EKF(r, _suite(), DT).update([], None)),
]


@pytest.mark.parametrize("field,call", BAD, ids=[f"{i}-{b[0]}" for i, b in enumerate(BAD)])
def test_bad_inputs_are_one_line_config_errors(robot3, field, call):
    with pytest.raises(oc.ConfigError) as ei:
        call(robot3)
    msg = str(ei.value)
    assert "\n" not in msg and msg.startswith(field), msg


def test_covariance_that_stops_being_positive_definite_is_reset_and_counted(robot3):
    ekf = _ready(robot3)
    ekf._P = -np.eye(ekf.nz)  # what a numerical breakdown leaves behind
    e = ekf.update([], np.zeros(3))
    assert ekf.covariance_resets == 1
    np.testing.assert_allclose(e.P, ekf._P0[:6, :6])
    assert np.all(np.linalg.eigvalsh(ekf.P_full) > 0)
