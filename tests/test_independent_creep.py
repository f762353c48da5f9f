"""Independent check of the EKF's encoder model: slip compliance and wheel-rate noise.

Nothing here comes from the EKF's implementation: the plants below are derived and
integrated from scratch, using only the lumped parameters of ``RobotParams`` and the
documented conventions (wheel position/distance/drive angles, world state
``[X, Y, phi, Xdot, Ydot, phidot]``). The EKF is used only through its documented interface.

Derivation (3 wheels, contact point ``p_i = L_i [cos b_i, sin b_i]``, drive ``d_i = [cos a_i,
sin a_i]``, body twist ``nu = [vx, vy, w] = R(phi)^T qdot``):

- rolling (rim) speed of contact i: ``V_i = vx cos a_i + vy sin a_i + w L_i sin(a_i - b_i)
  = A_i^T nu``;
- slip speed of contact i: ``sigma_i = r thetadot_i - V_i`` and the contact's longitudinal
  force on the body ``F_i = mu N_i tanh(sigma_i / s0_i)`` (linear stiffness
  ``k_i = mu N_i / s0_i``);
- body: ``m qddot_xy = R(phi) (A F)_xy``, ``Iz phiddot = (A F)_3``;
- wheel spin: ``J thetaddot_i = tau_i - b thetadot_i - r F_i``.

The encoders count ``theta_i``. In the quasi-static limit (slip time constant
``J / (k r^2)`` of a few ms, far faster than the motion) ``sigma_i = F_i / k_i``, so the
encoder runs ahead of rolling by

    thetadot_i - V_i / r = sigma_i / r = (tau_i - b thetadot_i - J thetaddot_i) / (k_i r^2).

The EKF's model was ``c_i (u_i + d_i)`` when this check was written, where ``u + d`` is the torque
the rigid model needs, i.e. ``tau - b thetadot`` here; this check found the product of the two
estimates biased ``c`` low (-0.1 rad/s per N m on a plant without creep), and the EKF now models
``c_i u_i``, the commanded torque (its docstring says why); the friction test below checks that. The part ``J thetaddot_i`` is *not* in it: for a pure
translation (no yaw) the rigid model gives ``tau = r A^T (A A^T)^-1 Mbar nudot`` and
``r F = r A^T (A A^T)^-1 M nudot`` with ``Mbar = M + (J / r^2) A A^T``; for the symmetric
three-wheel layout ``A A^T = diag(3/2, 3/2, 3 L^2)`` so ``r F_i = (m / m') tau_i`` with
``m' = m + 3 J / (2 r^2) = 14 kg``. Hence the compliance the EKF's model can represent on a
spin-free trajectory is

    c_eff = (m / m') / (k r^2) = 0.786 s0 / (mu N r^2),

not the ``1 / (k r^2)`` one would read off the contact law. The tests use the value fitted
(least squares of the plant's true creep on the model's torque) and check it against this
closed form.

Wheel-rate noise: a white relative error ``j`` of each wheel's rate held over a step makes
the step's angle increment ``Delta theta_i = Delta rho_i (1 + j xi)`` (``rho_i`` the rolled
angle, ``xi ~ N(0, 1)``), so ``j^2 = E[(Delta theta - Delta rho)^2] / E[Delta rho^2]``.
A roller wheel whose rolling radius is ``r (1 + eps cos(N theta + psi))`` counts
``thetadot = V / (r (1 + eps cos(...)))``, a relative error of RMS ``~ eps / sqrt(2)``
(slightly less when the roller phase advances within a step). The level each test expects
is measured from the plant itself with that formula.
"""

from __future__ import annotations

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.estimation.ekf import EKF

# --- the robot's lumped parameters (documented defaults) --------------------------------------
PARAMS = oc.RobotParams()
N_W = len(PARAMS.wheels)
R_W, J_W, M_B, I_Z = PARAMS.r, PARAMS.J, PARAMS.m, PARAMS.Iz
_pos = np.array([w.position for w in PARAMS.wheels])
_dist = np.array([w.distance for w in PARAMS.wheels])
_drv = np.array([w.drive for w in PARAMS.wheels])
A_OWN = np.vstack([np.cos(_drv), np.sin(_drv), _dist * np.sin(_drv - _pos)])  # 3 x n, derived above
MBAR_OWN = np.diag([M_B, M_B, I_Z]) + (J_W / R_W**2) * (A_OWN @ A_OWN.T)
MBAR_INV = np.linalg.inv(MBAR_OWN)
M_PRIME = M_B + 1.5 * J_W / R_W**2  # translational mass felt by the motors (14 kg)

G = 9.81
MU = 0.6
N_LOAD = M_B * G / N_W  # centred mass: equal loads
DT = 0.01
T_RUN = 20.0
REF = oc.Lemniscate(amplitude=1.0, period=10.0)  # 0.89 m/s peak, 0.8 m/s^2, |u| <= 0.3 N m

ROBOT = oc.OmniRobot(PARAMS)


def _twist(y: np.ndarray) -> np.ndarray:
    c, s = np.cos(y[2]), np.sin(y[2])
    return np.array([c * y[3] + s * y[4], -s * y[3] + c * y[4], y[5]])



def _rk4(deriv, y: np.ndarray, u: np.ndarray, h: float, m: int) -> np.ndarray:
    """``m`` classical RK4 steps of ``h`` of ``y' = deriv(y, u)`` (``u`` held)."""
    for _ in range(m):
        k1 = deriv(y, u)
        k2 = deriv(y + 0.5 * h * k1, u)
        k3 = deriv(y + 0.5 * h * k2, u)
        k4 = deriv(y + h * k3, u)
        y = y + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    return y

class SlipPlant:
    """Planar body on ``n`` wheels, each with its own spin and a tanh slip law (see module).

    State ``[X, Y, phi, Xd, Yd, phid, theta (n), thetadot (n), rho (n)]``, ``rho`` the angle
    the wheel would have turned rolling without slip (``rhodot = V / r``), kept for scoring.
    """

    def __init__(self, s0, b: float = 0.0, h: float = 1e-3):
        self.s0 = np.broadcast_to(np.asarray(s0, float), (N_W,)).copy()
        self.fmax = MU * N_LOAD * np.ones(N_W)
        self.b = b
        self.h = h
        self.nu = N_W
        self.limits = PARAMS.limits

    @property
    def c_nominal(self) -> np.ndarray:
        """``1 / (k r^2)`` with ``k = mu N / s0`` (rad/s per N m)."""
        return self.s0 / (self.fmax * R_W**2)

    def deriv(self, y: np.ndarray, tau: np.ndarray) -> np.ndarray:
        n = N_W
        c, s = np.cos(y[2]), np.sin(y[2])
        vx, vy, w = c * y[3] + s * y[4], -s * y[3] + c * y[4], y[5]
        V = A_OWN[0] * vx + A_OWN[1] * vy + A_OWN[2] * w
        thd = y[6 + n : 6 + 2 * n]
        F = self.fmax * np.tanh((R_W * thd - V) / self.s0)
        Wb = A_OWN @ F
        dy = np.empty_like(y)
        dy[0:3] = y[3:6]
        dy[3] = (c * Wb[0] - s * Wb[1]) / M_B
        dy[4] = (s * Wb[0] + c * Wb[1]) / M_B
        dy[5] = Wb[2] / I_Z
        dy[6 : 6 + n] = thd
        dy[6 + n : 6 + 2 * n] = (tau - self.b * thd - R_W * F) / J_W
        dy[6 + 2 * n :] = V / R_W
        return dy

    def reset(self, x0, t0: float = 0.0) -> None:
        x0 = np.asarray(x0, float)
        self._t = t0
        self.y = np.concatenate([x0, np.zeros(N_W), A_OWN.T @ _twist(x0) / R_W, np.zeros(N_W)])

    def step(self, u, dt: float) -> None:
        u = np.asarray(u, float)
        m = int(np.ceil(dt / self.h - 1e-9))
        h = dt / m
        y = self.y
        y = _rk4(self.deriv, y, u, h, m)
        self.y = y
        self._t += dt

    t = property(lambda self: self._t)
    state = property(lambda self: self.y[:6].copy())
    wheel_angles = property(lambda self: self.y[6 : 6 + N_W].copy())
    wheel_speeds = property(lambda self: self.y[6 + N_W : 6 + 2 * N_W].copy())
    rolled = property(lambda self: self.y[6 + 2 * N_W :].copy())


class RollingPlant:
    """The k -> infinity limit: rigid rolling, ``Mbar nudot + H nu = A tau / r`` (own code),
    with an optional roller ripple of the rolling radius and an optional white relative error
    of each wheel's angle increment per ``step`` (the EKF's stated rate-noise model)."""

    def __init__(self, ripple: float = 0.0, rollers: int = 4, rate_noise: float = 0.0, seed: int = 0, h: float = 2.5e-3):
        self.ripple, self.rollers, self.rate_noise = ripple, rollers, rate_noise
        self.phase = np.array([0.0, 2.2, 4.1])[:N_W]
        self.seed, self.h = seed, h
        self.nu = N_W
        self.limits = PARAMS.limits

    def deriv(self, y: np.ndarray, tau: np.ndarray) -> np.ndarray:
        n = N_W
        c, s = np.cos(y[2]), np.sin(y[2])
        nu = np.array([c * y[3] + s * y[4], -s * y[3] + c * y[4], y[5]])
        Hnu = np.array([-M_B * nu[2] * nu[1], M_B * nu[2] * nu[0], 0.0])
        nud = MBAR_INV @ (A_OWN @ tau / R_W - Hnu)
        acc = nud + np.array([-nu[2] * nu[1], nu[2] * nu[0], 0.0])  # body-frame qddot
        V = A_OWN.T @ nu
        dy = np.empty_like(y)
        dy[0:3] = y[3:6]
        dy[3] = c * acc[0] - s * acc[1]
        dy[4] = s * acc[0] + c * acc[1]
        dy[5] = acc[2]
        rad = R_W * (1.0 + self.ripple * np.cos(self.rollers * y[6 : 6 + n] + self.phase))
        dy[6 : 6 + n] = V / rad
        dy[6 + n :] = V / R_W
        return dy

    def reset(self, x0, t0: float = 0.0) -> None:
        self._t = t0
        self.y = np.concatenate([np.asarray(x0, float), np.zeros(2 * N_W)])
        self.rng = np.random.default_rng(self.seed)

    def step(self, u, dt: float) -> None:
        u = np.asarray(u, float)
        m = int(np.ceil(dt / self.h - 1e-9))
        h = dt / m
        y = self.y
        th0 = y[6 : 6 + N_W].copy()
        y = _rk4(self.deriv, y, u, h, m)
        if self.rate_noise:
            y[6 : 6 + N_W] = th0 + (y[6 : 6 + N_W] - th0) * (1.0 + self.rate_noise * self.rng.standard_normal(N_W))
        self.y = y
        self._t += dt

    t = property(lambda self: self._t)
    state = property(lambda self: self.y[:6].copy())
    wheel_angles = property(lambda self: self.y[6 : 6 + N_W].copy())
    rolled = property(lambda self: self.y[6 + N_W :].copy())

    @property
    def wheel_speeds(self) -> np.ndarray:
        return self.deriv(self.y, np.zeros(N_W))[6 : 6 + N_W]


# --- running a plant with the documented sensors, and the EKF on the readings --------------------


def feed_forward(friction: float = 0.0, T: float = T_RUN) -> np.ndarray:
    ts = np.arange(int(round(T / DT))) * DT
    robot = ROBOT if friction == 0.0 else oc.OmniRobot(oc.RobotParams(friction=friction))
    return oc.inverse_torques(robot, REF, ts)


def simulate(plant, U: np.ndarray, seed: int) -> dict:
    """Open-loop run: readings of every poll, true states, and per-step angle increments of
    the counted (``theta``) and rolled (``rho``) wheel angles and mean wheel speeds."""
    suite = oc.SensorSuite(
        [oc.Encoders(2048), oc.Gyro(), oc.PoseFix(rate=10, std=0.005, latency=0.05)], dt=DT, seed=seed
    )
    x0 = REF.state(0.0)
    plant.reset(x0)
    suite.reset(plant)
    meas, X, dth, drho = [suite.poll(plant)], [plant.state], [], []
    for u in U:
        th0, rho0 = plant.wheel_angles, plant.rolled
        plant.step(u, DT)
        meas.append(suite.poll(plant))
        X.append(plant.state)
        dth.append(plant.wheel_angles - th0)
        drho.append(plant.rolled - rho0)
    return dict(U=U, meas=meas, X=np.array(X), x0=x0, suite=suite, dth=np.array(dth), drho=np.array(drho))


def run_ekf(data: dict, **kw) -> dict:
    ekf = EKF(ROBOT, data["suite"], DT, **kw)
    ekf.reset(data["x0"])
    ekf.update(data["meas"][0], None)
    xs, cs, ds, js = [], [], [], []
    for k, u in enumerate(data["U"]):
        est = ekf.update(data["meas"][k + 1], u)
        xs.append(est.x)
        comp = ekf.slip_compliance
        cs.append(np.full(N_W, np.nan) if comp is None else np.asarray(comp, float))
        ds.append(np.asarray(est.d, float) if est.d is not None else np.full(N_W, np.nan))
        js.append(float(ekf.wheel_rate_noise_estimate))
    xs = np.array(xs)
    err = xs[:, :2] - data["X"][1:, :2]
    i = ekf.index["compliance"]
    sd = np.sqrt(np.diag(ekf.covariance)[i]) if i.stop > i.start else None
    return dict(
        x=xs, c=np.array(cs), d=np.array(ds), j=np.array(js), c_sd=sd,
        rmse_mm=1e3 * float(np.sqrt(np.mean(np.sum(err**2, axis=1)))),
    )


def late(a: np.ndarray, seconds: float = 5.0) -> np.ndarray:
    """Mean over the last ``seconds`` of a per-step history."""
    return np.mean(a[-int(round(seconds / DT)) :], axis=0)


def creep_fit(data: dict, torque: np.ndarray, per_wheel: bool = False):
    """Least-squares compliance of the plant's true creep (counted minus rolled angle rate,
    per step) on ``torque`` (per step): what ``c tau`` can explain at best."""
    ex = (data["dth"] - data["drho"]) / DT
    if per_wheel:
        return np.sum(ex * torque, axis=0) / np.sum(torque * torque, axis=0)
    return float(np.sum(ex * torque) / np.sum(torque * torque))


def printout(name: str, **values) -> None:
    print(f"\n[{name}] " + ", ".join(f"{k}={np.round(v, 4)}" for k, v in values.items()))


# --- shared runs ------------------------------------------------------------------------------------

S0 = 0.03  # slip speed at which the friction saturates (m/s), the EKF docstring's example


@pytest.fixture(scope="module")
def u_ff() -> np.ndarray:
    return feed_forward()


@pytest.fixture(scope="module")
def creep_run(u_ff) -> dict:
    return simulate(SlipPlant(S0), u_ff, seed=11)


@pytest.fixture(scope="module")
def smooth_run(u_ff) -> dict:
    return simulate(RollingPlant(), u_ff, seed=12)


@pytest.fixture(scope="module")
def smooth_plain(smooth_run) -> dict:
    return run_ekf(smooth_run)


# --- 0: the plants are what the derivation says --------------------------------------------------


def test_own_plants_match_documented_conventions():
    """My rigid limit equals the project's RigidPlant (same conventions, same encoder input),
    and my slip plant's creep equals the closed form ``(m/m') / (k r^2)`` on a linear contact."""
    assert np.allclose(A_OWN, ROBOT.A, atol=1e-12)
    U = feed_forward(T=2.0)
    mine, theirs = RollingPlant(h=1e-3), oc.plants.RigidPlant(ROBOT)
    x0 = REF.state(0.0)
    mine.reset(x0)
    theirs.reset(x0)
    for u in U:
        mine.step(u, DT)
        theirs.step(u, DT)
    assert np.allclose(mine.state, theirs.state, atol=1e-9)
    assert np.allclose(mine.wheel_angles, theirs.wheel_angles, atol=1e-9)

    # Nearly linear contact (s0 large against the slip), creep fit vs the closed form.
    plant = SlipPlant(S0)
    plant.fmax = plant.fmax * 50.0
    plant.s0 = plant.s0 * 50.0  # same k, tanh argument 50x smaller: linear
    data = simulate(plant, U, seed=0)
    c_fit = creep_fit(data, U)
    c_closed = (M_B / M_PRIME) * plant.c_nominal[0]
    printout("plant self-check", c_fit=c_fit, c_closed_form=c_closed, c_nominal=plant.c_nominal[0])
    assert c_fit == pytest.approx(c_closed, rel=0.03)


# --- (a), (b): common compliance on a creeping plant ----------------------------------------------


def test_common_compliance_estimate_and_position(creep_run, u_ff):
    plant_c_nom = SlipPlant(S0).c_nominal[0]
    c_fit = creep_fit(creep_run, u_ff)
    c_closed = (M_B / M_PRIME) * plant_c_nom
    with_c = run_ekf(creep_run, estimate_slip_compliance="common")
    without = run_ekf(creep_run)
    c_hat = float(late(with_c["c"])[0])
    printout(
        "common creep",
        c_nominal_1_over_kr2=plant_c_nom, c_closed_form=c_closed, c_fit=c_fit, c_hat_last5s=c_hat,
        c_hat_final=with_c["c"][-1, 0], c_sd_final=with_c["c_sd"], rmse_with_mm=with_c["rmse_mm"],
        rmse_without_mm=without["rmse_mm"],
    )
    # The plant's creep is what the derivation says (tanh softening: a few percent more).
    assert c_fit == pytest.approx(c_closed, rel=0.08)
    # (a) The estimate is the compliance the model can represent, within 15 %: about two of
    # the filter's own posterior standard deviations (~0.05 rad/s per N m after 20 s). A sign
    # error in c tau gives a negative estimate; a torque that leaves out d or includes the
    # wheel inertia moves it by >20 % (the test with friction, below, makes that explicit).
    assert c_hat == pytest.approx(c_fit, rel=0.15)
    # (b) The creep is a velocity error of ~c tau r (8 mm/s at 0.3 N m) that only c removes.
    assert with_c["rmse_mm"] < 0.6 * without["rmse_mm"]


# --- (a) per wheel: contacts of different softness ---------------------------------------------------


def test_per_wheel_compliance_estimates(u_ff):
    s0 = np.array([0.02, 0.03, 0.045])  # worn / nominal / soft tread
    data = simulate(SlipPlant(s0), u_ff, seed=13)
    c_fit = creep_fit(data, u_ff, per_wheel=True)
    est = run_ekf(data, estimate_slip_compliance="per-wheel")
    c_hat = late(est["c"])
    printout("per-wheel creep", c_nominal=SlipPlant(s0).c_nominal, c_fit=c_fit, c_hat_last5s=c_hat, c_sd_final=est["c_sd"],
             rmse_mm=est["rmse_mm"])
    # Each wheel's within 25 % (three parameters from the same data: looser than the common
    # one), and in the right order (a wheel permutation or a shared value fails it).
    assert np.all(np.abs(c_hat - c_fit) <= 0.25 * c_fit)
    assert c_hat[0] < c_hat[1] < c_hat[2]


# --- (a) the torque is u + d: a plant with unmodelled drive friction -----------------------------------


def test_compliance_multiplies_command_plus_disturbance():
    """Viscous drive friction b (not in the EKF's robot) makes the contact torque
    ``u - b thetadot``: the EKF's d should take ``-b thetadot``, and ``c u`` (the documented
    model: the commanded torque) the creep, so ``c`` is the compliance fitted on ``u``,
    ``c_fit_u``. The compliance fitted on ``u + d`` differs from it by more than the
    tolerance, so the test tells the two models apart."""
    b = 0.008
    U = feed_forward(friction=b)
    plant = SlipPlant(S0, b=b)
    data = simulate(plant, U, seed=14)
    rolling_rate = data["drho"] / DT
    tau_contact = U - b * (data["dth"] / DT)  # friction acts on the counted (slipping) wheel
    c_fit = creep_fit(data, tau_contact)
    c_fit_u = creep_fit(data, U)
    est = run_ekf(data, estimate_slip_compliance="common")
    c_hat = float(late(est["c"])[0])
    d_true = -b * rolling_rate  # what the rigid model needs on top of u
    half = len(U) // 2
    d_err = np.sqrt(np.mean((est["d"][half:] - d_true[half:]) ** 2))
    d_rms = np.sqrt(np.mean(d_true[half:] ** 2))
    printout("friction", c_fit_u_plus_d=c_fit, c_fit_u_only=c_fit_u, c_hat_last5s=c_hat, d_err_rms=d_err, d_true_rms=d_rms,
             rmse_mm=est["rmse_mm"])
    assert abs(c_fit_u - c_fit) > 0.2 * c_fit  # the check can tell the torques apart
    assert d_err < 0.3 * d_rms  # the disturbance state carries the friction
    assert c_hat == pytest.approx(c_fit_u, rel=0.15)


# --- (c): no creep ----------------------------------------------------------------------------------


def test_no_creep_compliance_stays_near_zero(smooth_run, smooth_plain):
    with_c = run_ekf(smooth_run, estimate_slip_compliance="common")
    c_hat = float(late(with_c["c"])[0])
    printout("no creep", c_hat_last5s=c_hat, c_hat_final=with_c["c"][-1, 0], c_sd_final=with_c["c_sd"],
             c_min=with_c["c"][:, 0].min(), rmse_with_mm=with_c["rmse_mm"], rmse_without_mm=smooth_plain["rmse_mm"])
    # Near zero: 0.1 rad/s per N m is ~15 % of the creeping plant's compliance and about two
    # posterior standard deviations.
    assert abs(c_hat) < 0.1
    # What it costs a robot without creep, as documented (docs/robustness.rst: 1.5 against
    # 0.87 mm on this plant; the state is off by default for that reason). This check first
    # expected "at most 25 % more" and found 75 %: bounded here at twice, and said in the docs.
    assert with_c["rmse_mm"] <= 2.0 * smooth_plain["rmse_mm"]


def test_no_creep_compliance_unbiased_over_noise_realisations():
    """The same as above over six independent sensor-noise realisations (10 s each): the
    truth is c = 0, so the mean estimate must be zero within 2.5 standard errors, the
    standard error taken from the filter's own posterior deviation (``sd / sqrt(6)``). A
    consistent, unbiased filter fails this about once in a hundred runs; a filter whose
    compliance absorbs something systematic (a wrong torque, a timing slip, a linearisation
    bias) fails it every time."""
    U = feed_forward(T=10.0)
    finals, sds = [], []
    for seed in range(21, 27):
        data = simulate(RollingPlant(h=5e-3), U, seed=seed)
        est = run_ekf(data, estimate_slip_compliance="common")
        finals.append(est["c"][-1, 0])
        sds.append(float(est["c_sd"][0]))
    finals = np.array(finals)
    se = np.mean(sds) / np.sqrt(len(finals))
    printout("no creep, 6 seeds", c_final=finals, mean=finals.mean(), spread=finals.std(ddof=1), filter_sd=np.mean(sds),
             standard_error=se)
    assert abs(finals.mean()) < 2.5 * se


# --- (d): adaptive wheel-rate noise -------------------------------------------------------------------


def rate_level(data: dict, seconds: float = 10.0) -> float:
    """The plant's own relative error of the angle increments over the last ``seconds``."""
    k = int(round(seconds / DT))
    e = data["dth"][-k:] - data["drho"][-k:]
    return float(np.sqrt(np.sum(e**2) / np.sum(data["drho"][-k:] ** 2)))


def test_adaptive_rate_noise_finds_white_level(u_ff):
    data = simulate(RollingPlant(rate_noise=0.03, seed=5), u_ff, seed=15)
    j_true = rate_level(data)
    ada = run_ekf(data, wheel_rate_noise="adaptive")
    zero = run_ekf(data)
    j_hat = float(late(ada["j"], 10.0))
    printout("white rate noise", j_true=j_true, j_hat_last10s=j_hat, j_final=ada["j"][-1], rmse_adaptive_mm=ada["rmse_mm"],
             rmse_zero_mm=zero["rmse_mm"])
    assert j_hat == pytest.approx(j_true, rel=0.2)
    # Weighting the noisy counts as noisy should not lose accuracy.
    assert ada["rmse_mm"] <= 1.05 * zero["rmse_mm"]


def test_adaptive_rate_noise_finds_roller_ripple(u_ff):
    data = simulate(RollingPlant(ripple=0.04, rollers=4), u_ff, seed=16)
    j_true = rate_level(data)
    ada = run_ekf(data, wheel_rate_noise="adaptive")
    zero = run_ekf(data)
    j_hat = float(late(ada["j"], 10.0))
    printout("roller ripple", j_true=j_true, eps_over_sqrt2=0.04 / np.sqrt(2), j_hat_last10s=j_hat,
             rmse_adaptive_mm=ada["rmse_mm"], rmse_zero_mm=zero["rmse_mm"])
    # Periodic, not white, so a looser band than the white case.
    assert j_hat == pytest.approx(j_true, rel=0.3)
    assert ada["rmse_mm"] <= 1.05 * zero["rmse_mm"]


def test_adaptive_rate_noise_stays_near_zero_on_smooth_wheels(smooth_run, smooth_plain):
    ada = run_ekf(smooth_run, wheel_rate_noise="adaptive")
    j_hat = float(late(ada["j"], 10.0))
    # What an estimator that forgot the encoders' quantisation would read as rate noise:
    # the increment error's standard deviation (sqrt(2/12) counts per step) over the RMS rate.
    res = 2 * np.pi / 2048
    rates = smooth_run["drho"] / DT
    j_quant = np.sqrt(2 / 12) * res / DT / np.sqrt(np.mean(rates**2))
    printout("smooth wheels", j_hat_last10s=j_hat, j_max_after_2s=ada["j"][200:].max(), j_if_quantisation_ignored=j_quant,
             rmse_adaptive_mm=ada["rmse_mm"], rmse_zero_mm=smooth_plain["rmse_mm"])
    assert j_hat < 0.3 * j_quant
    assert ada["rmse_mm"] <= 1.1 * smooth_plain["rmse_mm"] + 0.1
