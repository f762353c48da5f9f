"""Independent check: the sensor-fed loop (EKF -> offset-free RTI NMPC) on a slip plant the
project did not build.

The plant (:class:`SlipPlant`) is derived here from scratch; it shares no code with
``omnictrl.model``, ``omnictrl.plants`` or the MuJoCo family. From the project it reads only
the *layout* (``RobotParams.wheels``: position angle, distance, drive angle of each wheel; the
numbers ``m, Iz, r, J``, the viscous wheel friction ``b`` and the drive limits) and it
implements the plant protocol of ``omnictrl/plants/base.py`` (``nu``, ``limits``,
``reset(x0, t0)``, ``step(u, dt)``, ``t``, ``state``, ``wheel_angles``, ``wheel_speeds``).

Model (own derivation)
----------------------
Bodies: a planar chassis of mass ``m`` (wheels' mass included) and yaw inertia ``Iz`` about its
centre of mass, and ``n`` wheels, each its *own* rotational degree of freedom ``theta_i`` with
spin inertia ``J`` (rotor reflected through the gear) about its axle. Body frame: twist
``nu = [vx, vy, w]``; wheel ``i`` touches the floor at ``p_i = L_i (cos b_i, sin b_i)`` and drives
along ``d_i = (cos a_i, sin a_i)`` (``b_i`` = ``Wheel.position``, ``a_i`` = ``Wheel.drive``).

* Velocity of the chassis at contact ``i`` along ``d_i``:
  ``v_i = d_i . (v + w z x p_i) = cos a_i vx + sin a_i vy + L_i sin(a_i - b_i) w``.
* Slip velocity along the drive direction: ``s_i = r Omega_i - v_i`` (``Omega_i = thetadot_i``;
  ``s_i > 0``: the rim turns faster than the wheel rolls).
* Contact force on the chassis along ``+d_i`` (regularised Coulomb friction, opposing the
  rim's sliding over the floor): ``F_i = mu N tanh(s_i / s0)``, ``N = m g / n`` (equal static
  loads: the centre of mass at the centre of a symmetric layout; load transfer neglected, the
  model is planar). The rollers are free: **no force across** ``d_i``.
* Wheel ``i`` (reaction ``-r F_i`` at the rim, viscous bearing ``b``):
  ``J Omegadot_i = tau_i - r F_i - b Omega_i``.
* Chassis, Newton-Euler in the rotating body frame:
  ``m (vxdot - w vy) = sum_i F_i cos a_i``,  ``m (vydot + w vx) = sum_i F_i sin a_i``,
  ``Iz wdot = sum_i F_i L_i sin(a_i - b_i)``.
* Kinematics: ``Xdot = cos phi vx - sin phi vy``, ``Ydot = sin phi vx + cos phi vy``,
  ``phidot = w``, ``thetadot_i = Omega_i``. World state ``[X, Y, phi, Xdot, Ydot, w]``.

Integration: fixed-step classical RK4 on ``z = [X, Y, phi, vx, vy, w, theta_1..n,
Omega_1..n]``, written out below. The slip is stiff: linearised, ``sdot = -W dF/ds s + ...``
with ``W = (r^2/J) I + A^T diag(1/m, 1/m, 1/Iz) A`` (``A`` the 3 x n matrix of the
``[cos a_i, sin a_i, L_i sin(a_i - b_i)]``, here computed from the wheels) and
``dF/ds <= mu N / s0``; the substep is ``h = min(max_step, 1 / (mu N / s0 lambda_max(W)))``, so
``|h lambda| <= 1``, well inside RK4's stability interval (2.78) and accurate there.

Rigid limit (what the test checks numerically): for ``mu N / s0 -> inf`` the slip vanishes,
``r Omega_i = v_i``, hence ``r Omegadot_i = A_i^T nudot`` (A is constant in the body frame) and
``F = (tau - b Omega - J Omegadot) / r``; substituting gives
``(diag(m, m, Iz) + (J/r^2) A A^T) nudot + m [-w vy, w vx, 0] = A (tau - b Omega) / r``:
the project's model, *including* the chassis-mass-only Coriolis term. (Substituting the
non-holonomic rolling constraint into the Lagrangian instead would put ``m + (J/r^2)(A A^T)_xx``
there; ``test_rigid_limit_discriminates_the_coriolis_term`` shows the check sees the
difference.)

Own checks of the plant: rigid-limit agreement with ``oc.simulate`` (paper cases 1-3, and
1 + 2 together) with a residual that halves when the contact compliance ``s0 / mu`` halves;
that this check would see the wrong Coriolis term; wheels that spin up at low friction; a
converged integration; energy that friction only dissipates.

What the loop tests assert is only what must hold on *any* plant: ``closed_loop`` returns
(never raises), the estimate stays finite, and the estimation RMSE stays under a physical
bound (see :func:`estimation_bound`). How well the loop tracks on this plant is measured, not
asserted: ``benchmarks/bench_independent_slip.py`` (on 12 members the EKF's position error
grows with ``s0 / mu``, the creep its rigid encoder model does not know: 1.2 mm at
12 mm/s, 5.8 mm at 108 mm/s on the 20 s lemniscate, NEES medians 8-194).
"""

from __future__ import annotations

import functools
import math
import time

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.params import Limits, RobotParams

G = 9.81
#: Control period of the loop (s) and the project's start-up allowance before scoring (s).
DT = 0.05
SETTLE = 4.0


# ============================================================================ the plant
class SlipPlant:
    """A rigid chassis on ``n`` omni wheels, each wheel its own degree of freedom, with a
    regularised-Coulomb slip contact along each drive direction and free rollers across
    (equations in the module docstring).

    Parameters
    ----------
    params : RobotParams
        Layout (wheels), ``m``, ``Iz``, ``r``, ``J``, viscous wheel friction ``friction`` and
        drive ``limits`` of the plant.
    mu : float
        Floor friction coefficient.
    s0 : float
        Slip-speed scale of the regularisation (m/s): ``F = mu N tanh(s / s0)`` (76 % of
        ``mu N`` at ``s = s0``).
    g : float
        Gravity (m/s^2).
    max_step : float
        Longest RK4 substep (s); the stiffness may ask for a shorter one.
    """

    def __init__(self, params: RobotParams, *, mu: float, s0: float, g: float = G, max_step: float = 5e-4) -> None:
        if not (mu > 0 and s0 > 0 and g > 0 and max_step > 0):
            raise ValueError("mu, s0, g and max_step must be positive")
        self.params = params
        self.nu = n = len(params.wheels)
        self.limits: Limits = params.limits
        self.m, self.Iz, self.r, self.J, self.b = float(params.m), float(params.Iz), float(params.r), float(params.J), float(params.friction)
        if self.J <= 0:
            raise ValueError("SlipPlant needs a wheel inertia J > 0 (each wheel is a degree of freedom)")
        self.mu, self.s0, self.g = float(mu), float(s0), float(g)
        self.N = self.m * g / n
        # Geometry from the wheel fields, our own way.
        self.dx = [math.cos(w.drive) for w in params.wheels]
        self.dy = [math.sin(w.drive) for w in params.wheels]
        self.c = [w.distance * math.sin(w.drive - w.position) for w in params.wheels]
        A = self.layout_matrix()
        W = (self.r**2 / self.J) * np.eye(n) + A.T @ np.diag([1 / self.m, 1 / self.m, 1 / self.Iz]) @ A
        self.stiff_rate = self.mu * self.N / self.s0 * float(np.linalg.eigvalsh(W).max())  # 1/s
        self.h_max = min(float(max_step), 1.0 / self.stiff_rate)
        self.reset(np.zeros(6))

    def __repr__(self) -> str:
        return f"SlipPlant(mu={self.mu:.3g}, s0={self.s0:.3g} m/s, m={self.m:.3g} kg, J={self.J:.3g} kg m^2, h={self.h_max * 1e3:.3g} ms)"

    def layout_matrix(self) -> np.ndarray:
        """The 3 x n matrix of ``[cos a_i, sin a_i, L_i sin(a_i - b_i)]`` (own geometry)."""
        return np.array([self.dx, self.dy, self.c], dtype=float)

    # ------------------------------------------------------------------ dynamics
    def _rhs(self, z: list, tau: list) -> list:
        n, r, J, b, m, Iz = self.nu, self.r, self.J, self.b, self.m, self.Iz
        muN, s0, dx, dy, c = self.mu * self.N, self.s0, self.dx, self.dy, self.c
        phi, vx, vy, w = z[2], z[3], z[4], z[5]
        out = [0.0] * (6 + 2 * n)
        fx = fy = mz = 0.0
        for i in range(n):
            Om = z[6 + n + i]
            s = r * Om - (dx[i] * vx + dy[i] * vy + c[i] * w)
            F = muN * math.tanh(s / s0)
            fx += dx[i] * F
            fy += dy[i] * F
            mz += c[i] * F
            out[6 + i] = Om
            out[6 + n + i] = (tau[i] - r * F - b * Om) / J
        cp, sp = math.cos(phi), math.sin(phi)
        out[0] = cp * vx - sp * vy
        out[1] = sp * vx + cp * vy
        out[2] = w
        out[3] = w * vy + fx / m
        out[4] = -w * vx + fy / m
        out[5] = mz / Iz
        return out

    def _rk4(self, z: list, tau: list, h: float, k: int) -> list:
        f = self._rhs
        h2, h6 = 0.5 * h, h / 6.0
        for _ in range(k):
            k1 = f(z, tau)
            k2 = f([a + h2 * b for a, b in zip(z, k1)], tau)
            k3 = f([a + h2 * b for a, b in zip(z, k2)], tau)
            k4 = f([a + h * b for a, b in zip(z, k3)], tau)
            z = [a + h6 * (p + 2.0 * q + 2.0 * s + u) for a, p, q, s, u in zip(z, k1, k2, k3, k4)]
        return z

    # ------------------------------------------------------------------ plant protocol
    def reset(self, x0, t0: float = 0.0) -> None:
        """Start at world state ``x0`` rolling without slip (wheel speeds of the twist), wheel
        angles zero, at time ``t0``."""
        x0 = np.asarray(x0, dtype=float).reshape(6)
        if not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be finite, got {x0}")
        cp, sp = math.cos(x0[2]), math.sin(x0[2])
        vx, vy = cp * x0[3] + sp * x0[4], -sp * x0[3] + cp * x0[4]
        w = x0[5]
        n = self.nu
        Om = [(self.dx[i] * vx + self.dy[i] * vy + self.c[i] * w) / self.r for i in range(n)]
        self._z = [float(x0[0]), float(x0[1]), float(x0[2]), vx, vy, float(w)] + [0.0] * n + Om
        self._t = float(t0)

    def step(self, u, dt: float) -> None:
        """Apply wheel torques ``u`` (N m, clipped at the drives' ``tau_max``) for ``dt`` s."""
        dt = float(dt)
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        a = np.asarray(u, dtype=float).reshape(self.nu)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"torques must be finite, got {a}")
        tm = self.limits.tau_max
        tau = [min(max(float(v), -tm), tm) for v in a]
        k = max(1, math.ceil(dt / self.h_max - 1e-9))
        z = self._rk4(self._z, tau, dt / k, k)
        if not all(math.isfinite(v) for v in z):
            raise FloatingPointError(f"SlipPlant state became non-finite at t = {self._t:.4g} s")
        self._z = z
        self._t += dt

    @property
    def t(self) -> float:
        return self._t

    @property
    def state(self) -> np.ndarray:
        z = self._z
        cp, sp = math.cos(z[2]), math.sin(z[2])
        return np.array([z[0], z[1], z[2], cp * z[3] - sp * z[4], sp * z[3] + cp * z[4], z[5]])

    @property
    def wheel_angles(self) -> np.ndarray:
        return np.array(self._z[6:6 + self.nu])

    @property
    def wheel_speeds(self) -> np.ndarray:
        return np.array(self._z[6 + self.nu:])

    # ------------------------------------------------------------------ diagnostics
    @property
    def rolling_speeds(self) -> np.ndarray:
        """Wheel speeds a no-slip wheel would have at the current twist (rad/s)."""
        z = self._z
        return np.array([(self.dx[i] * z[3] + self.dy[i] * z[4] + self.c[i] * z[5]) / self.r for i in range(self.nu)])

    @property
    def slip(self) -> np.ndarray:
        """Slip velocity ``s_i = r Omega_i - v_i`` of each wheel (m/s)."""
        return self.r * (self.wheel_speeds - self.rolling_speeds)

    @property
    def kinetic_energy(self) -> float:
        """Chassis translation and yaw plus wheel spin (J)."""
        z, n = self._z, self.nu
        return 0.5 * (self.m * (z[3] ** 2 + z[4] ** 2) + self.Iz * z[5] ** 2 + self.J * sum(v * v for v in z[6 + n:]))

    @property
    def traction_use(self) -> np.ndarray:
        """``|F_i| / (mu N)`` of each wheel: 1 is a fully sliding wheel."""
        return np.abs(np.tanh(self.slip / self.s0))


# ============================================================================ the family
#: Ranges of the seeded family.
MU_RANGE = (0.3, 1.2)
MASS_RANGE = (0.8, 1.2)       # factor on m and on Iz (a payload spread like the chassis)
S0_RANGE = (0.01, 0.05)       # m/s, log-uniform
J_RANGE = (0.7, 1.3)          # factor on the wheel inertia


def family_member(k: int, seed: int = 0) -> dict:
    """Member ``k`` of the seeded family: ``{"mu", "mass", "s0", "J"}`` (a factor for mass and J)."""
    rng = np.random.default_rng([seed, k])
    return {
        "mu": float(rng.uniform(*MU_RANGE)),
        "mass": float(rng.uniform(*MASS_RANGE)),
        "s0": float(math.exp(rng.uniform(math.log(S0_RANGE[0]), math.log(S0_RANGE[1])))),
        "J": float(rng.uniform(*J_RANGE)),
    }


def member_plant(member: dict, nominal: RobotParams | None = None) -> SlipPlant:
    """The :class:`SlipPlant` of a family member on the nominal layout."""
    p = nominal or oc.RobotParams()
    p = p.replace(m=p.m * member["mass"], Iz=p.Iz * member["mass"], J=p.J * member["J"])
    return SlipPlant(p, mu=member["mu"], s0=member["s0"])


# ============================================================================ the loop
def make_loop(pipeline: str, seed: int, *, wheel_scale: str | bool = "per-wheel", ekf_options: dict | None = None):
    """``(controller, estimator)`` on the *nominal* model: the offset-free RTI NMPC of the
    brief and, for ``"ekf"``, an EKF on encoders (2048), a gyro and a 10 Hz pose fix of
    2 mm / 5 mrad arriving 50 ms late (``estimate_wheel_scale="per-wheel"``, as the project's
    own robustness runs, ``omnictrl.robustness.make_estimator``; ``ekf_options``: more EKF
    keywords); ``"truth"``: no estimator."""
    robot = oc.OmniRobot(oc.RobotParams())
    ctrl = oc.NMPC(robot, horizon=20, dt=DT, backend="rti", options=oc.MPCOptions(offset_free=0.2))
    if pipeline == "truth":
        return ctrl, None
    if pipeline != "ekf":
        raise ValueError(pipeline)
    suite = oc.SensorSuite([oc.Encoders(2048), oc.Gyro(), oc.PoseFix(rate=10, std=(2e-3, 2e-3, 5e-3), latency=0.05)], DT, seed=seed)
    return ctrl, oc.EKF(robot, suite, DT, estimate_wheel_scale=wheel_scale, **(ekf_options or {}))


def estimation_bound(res, fix_period: float = 0.1, latency: float = 0.05, fix_std: float = 2e-3) -> float:
    """A generous bound on the position estimation RMSE (m) that must hold on any plant.

    Whatever the wheels do, the filter receives an absolute pose fix every ``fix_period``
    seconds, ``latency`` seconds old, with ``fix_std`` noise per axis. An estimator that merely
    *held the latest fix* would be off by at most the distance travelled since that fix was
    taken, ``v_max (fix_period + latency)``, plus the fix noise; a filter that also has
    encoders and a gyro must not do worse than that crude one in the RMS sense. ``v_max``:
    the largest true speed of the run.
    """
    v = np.hypot(res.fine.x[:, 3], res.fine.x[:, 4]).max()
    return float(v * (fix_period + latency) + 3.0 * math.sqrt(2.0) * fix_std)


def run_loop(plant, pipeline: str, period: float, T: float, seed: int = 0, *, wheel_scale: str | bool = "per-wheel",
             ekf_options: dict | None = None) -> dict:
    """One loop from rest on ``plant`` (a :class:`SlipPlant`, or any plant as a baseline)
    against ``Lemniscate(amplitude=1, period=period)``; never raises (what the run raised is
    ``"raised"``). Returns plain numbers (and the ``ClosedLoopResult`` under ``"result"``)."""
    out = {"pipeline": pipeline, "period": period, "T": T, "raised": None, "rmse": math.nan, "rmse_all": math.nan, "max_err": math.nan,
           "est_rmse": None, "est_max": None, "est_finite": None, "est_bound": None, "nees": None, "fallbacks": 0, "faults": 0,
           "events": {}, "rejected": {}, "slide_share": math.nan, "peak_slip": math.nan, "wall": 0.0, "result": None}
    slide = []
    slipmax = [0.0]

    def watch(k, K):
        if not isinstance(plant, SlipPlant):  # e.g. the project's RigidPlant as a baseline
            return
        use = plant.traction_use
        slide.append(bool(np.any(use > 0.96)))  # |s| > 2 s0: that wheel slides at full traction
        slipmax[0] = max(slipmax[0], float(np.abs(plant.slip).max()))

    try:
        ctrl, est = make_loop(pipeline, seed, wheel_scale=wheel_scale, ekf_options=ekf_options)
        ref = oc.Lemniscate(amplitude=1.0, period=period)
        t0 = time.perf_counter()
        res = oc.closed_loop(plant, ctrl, ref, T, x0=np.zeros(6), estimator=est, progress=watch)
        out["wall"] = time.perf_counter() - t0
        out["result"] = res
        pe = res.position_error
        k0 = int(round(min(SETTLE, T / 2) / DT))
        out["rmse"] = float(np.sqrt(np.mean(pe[k0:] ** 2)))
        out["rmse_all"] = float(res.position_rmse)
        out["max_err"] = float(pe.max())
        out["fallbacks"] = int(res.fallbacks)
        out["faults"] = int(res.fallback_counts.get("fault", 0))
        es = res.estimation
        if es is not None:
            err = np.hypot(*(es.x[:, :2] - es.truth[:, :2]).T)
            out["est_finite"] = bool(np.all(np.isfinite(es.x)) and np.all(np.isfinite(err)))
            out["est_rmse"] = float(np.sqrt(np.mean(err**2)))
            out["est_max"] = float(err.max())
            out["est_bound"] = estimation_bound(res)
            nees = es.nees
            out["nees"] = None if nees is None else float(np.median(nees))
            out["events"] = {str(k): int(v) for k, v in (getattr(es, "events", {}) or {}).items()}
            out["rejected"] = {str(k): int(v) for k, v in (es.rejected or {}).items()}
    except Exception as exc:  # measured, never hidden: the tests assert it is None
        out["raised"] = f"{type(exc).__name__}: {' '.join(str(exc).split())[:300]}"
    out["slide_share"] = float(np.mean(slide)) if slide else math.nan
    out["peak_slip"] = slipmax[0]
    return out


# ============================================================================ rigid-limit helpers
def rollout(plant: SlipPlant, x0, tau, T: float, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """States (K+1, 6), wheel speeds and rolling speeds (K+1, n) of ``plant`` under constant torques."""
    plant.reset(x0)
    K = int(round(T / dt))
    X, Wh, Ro = [plant.state], [plant.wheel_speeds], [plant.rolling_speeds]
    for _ in range(K):
        plant.step(tau, dt)
        X.append(plant.state)
        Wh.append(plant.wheel_speeds)
        Ro.append(plant.rolling_speeds)
    return np.array(X), np.array(Wh), np.array(Ro)


#: The rigid-limit contact: high friction and a stiff contact (slip stiffness ``mu N / s0`` =
#: 36 kN s/m per wheel for the default robot).
RIGID_MU, RIGID_S0 = 20.0, 0.02


def rigid_limit_plant(params: RobotParams | None = None, mu: float = RIGID_MU, s0: float = RIGID_S0) -> SlipPlant:
    """The slip plant at high friction and a stiff contact (default ``mu = 20``, ``s0 = 0.02 m/s``)."""
    return SlipPlant(params or oc.RobotParams(), mu=mu, s0=s0)


@functools.cache
def rigid_limit_case(k: int, T: float = 1.0, mu: float = RIGID_MU, s0: float = RIGID_S0) -> dict:
    """Paper case ``k`` (1, 2, 3; or 4: the sum of cases 1 and 2, translation *and* rotation)
    for ``T`` s on the stiff slip plant against ``oc.simulate`` of the project's model (1 ms RK4)."""
    robot = oc.OmniRobot(oc.RobotParams())
    if k == 4:
        c1, c2 = oc.paper_case(1, robot), oc.paper_case(2, robot)
        x0, tau = c1.x0, c1.tau + c2.tau
    else:
        c = oc.paper_case(k, robot)
        x0, tau = c.x0, c.tau
    traj = oc.simulate(robot, x0, tau, T=T, dt=1e-3)
    X, Wh, Ro = rollout(rigid_limit_plant(mu=mu, s0=s0), x0, tau, T)
    wheel_rigid = np.asarray(robot.wheel_speeds.map(traj.x.shape[0])(traj.x.T)).T
    travel = float(np.hypot(*(traj.x[-1, :2] - traj.x[0, :2])))
    return {
        "case": k,
        "pos_diff": float(np.hypot(*(X[:, :2] - traj.x[:, :2]).T).max()),
        "heading_diff": float(np.abs(X[:, 2] - traj.x[:, 2]).max()),
        "vel_diff": float(np.abs(X[:, 3:5] - traj.x[:, 3:5]).max()),
        "yawrate_diff": float(np.abs(X[:, 5] - traj.x[:, 5]).max()),
        "wheel_diff": float(np.abs(Wh - wheel_rigid).max()),
        "max_slip": float(0.04 * np.abs(Wh - Ro).max()),
        "travel": travel,
        "turn": float(abs(traj.x[-1, 2] - traj.x[0, 2])),
        "X": X, "rigid": traj.x,
    }


def vakonomic_rollout(params: RobotParams, x0, tau, T: float, dt: float = 1e-3) -> np.ndarray:
    """The *wrong* alternative: the rolling constraint substituted into the Lagrangian,
    ``M(phi) qddot + Mdot qdot - dT/dq = R A tau / r`` with ``M = diag(m, m, Iz) + (J/r^2) R A A^T R^T``
    (RK4, numpy). Only used to show that the rigid-limit check can tell the Coriolis terms apart."""
    A = np.array([[math.cos(w.drive), math.sin(w.drive), w.distance * math.sin(w.drive - w.position)] for w in params.wheels]).T
    m, Iz, J, r = params.m, params.Iz, params.J, params.r
    S = (J / r**2) * A @ A.T

    def R(phi):
        c, s = math.cos(phi), math.sin(phi)
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])

    def f(x):
        phi, qd = x[2], x[3:]
        Rm = R(phi)
        M = np.diag([m, m, Iz]) + Rm @ S @ Rm.T
        # d/dt and d/dphi of the wheel part: T_w = 1/2 qd^T R S R^T qd
        dR = np.array([[-math.sin(phi), -math.cos(phi), 0], [math.cos(phi), -math.sin(phi), 0], [0, 0, 0.0]])
        dM = dR @ S @ Rm.T + Rm @ S @ dR.T  # dM/dphi
        rhs = Rm @ A @ np.asarray(tau) / r - dM @ qd * qd[2] + np.array([0, 0, 0.5 * qd @ dM @ qd])
        return np.concatenate([qd, np.linalg.solve(M, rhs)])

    x = np.asarray(x0, dtype=float)
    out = [x]
    for _ in range(int(round(T / dt))):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(x)
    return np.array(out)


# ============================================================================ tests: the plant itself
def test_plant_implements_the_protocol_and_its_own_geometry_is_the_layout():
    """The plant satisfies ``omnictrl.plants.Plant``; our contact geometry, computed from the
    wheel fields, is the layout the project's model uses (read, not its dynamics)."""
    p = oc.RobotParams()
    plant = SlipPlant(p, mu=0.8, s0=0.02)
    assert isinstance(plant, oc.plants.Plant)
    np.testing.assert_allclose(plant.layout_matrix(), oc.OmniRobot(p).A, atol=1e-15)
    x0 = np.array([0.3, -0.2, 0.7, 0.2, -0.1, 0.5])
    plant.reset(x0, 2.0)
    np.testing.assert_allclose(plant.state, x0, atol=1e-15)
    assert plant.t == 2.0 and np.all(plant.wheel_angles == 0) and np.abs(plant.slip).max() < 1e-15
    plant.step(np.zeros(3), 0.01)
    assert abs(plant.t - 2.01) < 1e-12 and plant.wheel_angles.shape == (3,)
    # The substep respects the stiffness bound.
    assert plant.h_max * plant.stiff_rate <= 1.0 + 1e-12


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_rigid_limit_agrees_with_the_projects_model(k):
    """High friction (mu = 20, s0 = 0.02 m/s) and the paper's small torques: the slip plant
    rolls like the project's rigid model. Paper cases 1-3 and case 4 = cases 1 + 2 (the
    robot translates and turns, so the Coriolis term matters), 1 s, against ``oc.simulate``
    at 1 ms. Measured: position <= 3.3 um, heading and yaw rate <= 1.2e-4 rad (rad/s),
    velocity <= 6.3 um/s, wheel speeds <= 1.1e-3 rad/s, slip <= 63 um/s; bounds 2.5-3x that."""
    d = rigid_limit_case(k)
    assert d["pos_diff"] < 1e-5, d
    assert d["heading_diff"] < 3e-4 and d["yawrate_diff"] < 3e-4, d
    assert d["vel_diff"] < 2e-5, d
    assert d["wheel_diff"] < 3e-3, d
    assert d["max_slip"] < 2e-4, d
    # Not vacuous: the robot moved (case 2 only turns, in place).
    assert d["travel"] > 0.02 or d["turn"] > 0.5, d


def test_rigid_limit_residual_is_the_contact_compliance():
    """The residual against the project's model is the contact's finite stiffness, not a
    model difference: halving the compliance ``s0 / mu`` halves every difference (first-order
    convergence to the rigid model; a wrong term would leave a floor)."""
    a, b = rigid_limit_case(4), rigid_limit_case(4, s0=RIGID_S0 / 2)
    for key in ("pos_diff", "heading_diff", "yawrate_diff", "wheel_diff"):
        assert 1.8 < a[key] / b[key] < 2.2, (key, a[key], b[key])


def test_rigid_limit_discriminates_the_coriolis_term():
    """On case 4 the Lagrangian-substitution model (effective mass in the Coriolis term)
    differs from the project's model by far more than our plant does: the agreement above
    confirms the chassis-mass-only term, it is not blind to it."""
    d = rigid_limit_case(4)
    robot = oc.OmniRobot(oc.RobotParams())
    c1, c2 = oc.paper_case(1, robot), oc.paper_case(2, robot)
    wrong = vakonomic_rollout(robot.params, c1.x0, c1.tau + c2.tau, 1.0)
    wrong_diff = float(np.hypot(*(wrong[:, :2] - d["rigid"][:, :2]).T).max())
    assert wrong_diff > 50 * max(d["pos_diff"], 1e-7), (wrong_diff, d["pos_diff"])


def test_low_friction_wheels_spin_up():
    """mu = 0.3 (the family's lowest) and full torque on wheels 1 and 3 (the drive wants
    15 N per wheel, the floor gives at most mu N = 10.8 N): the wheels slide at full traction
    and spin well beyond their rolling speed; with mu = 20 and the same torques they do not."""
    p = oc.RobotParams()
    tau = np.array([0.6, 0.0, -0.6])
    low = SlipPlant(p, mu=0.3, s0=0.02)
    high = rigid_limit_plant(p)
    _, Wl, Rl = rollout(low, np.zeros(6), tau, 0.5)
    _, Wh, Rh = rollout(high, np.zeros(6), tau, 0.5)
    excess_low = np.abs(Wl[-1] - Rl[-1])[[0, 2]]
    excess_high = np.abs(Wh[-1] - Rh[-1])[[0, 2]]
    assert np.all(excess_low > 5.0), excess_low              # rad/s beyond rolling
    assert np.all(low.traction_use[[0, 2]] > 0.99)
    assert np.all(excess_high < 0.05), excess_high
    # Spinning, not driving: the low-friction robot is slower than the gripping one.
    assert np.hypot(*low.state[3:5]) < np.hypot(*high.state[3:5])


@pytest.mark.parametrize("mu,s0", [(0.3, 0.01), (1.2, 0.01)])
def test_own_integration_is_converged(mu, s0):
    """A turning, sliding rollout (one wheel at full traction at mu = 0.3) at the plant's
    substep and at a quarter of it agree to 1e-6 m / rad (m/s) and 1e-4 rad/s at the wheels:
    the loop runs below are the plant's dynamics, not its integration error."""
    p = oc.RobotParams()
    tau, x0 = np.array([0.6, -0.2, -0.5]), np.array([0.0, 0.0, 0.3, 0.4, -0.2, 1.0])
    a = SlipPlant(p, mu=mu, s0=s0)
    b = SlipPlant(p, mu=mu, s0=s0, max_step=a.h_max / 4)
    Xa, Wa, _ = rollout(a, x0, tau, 1.0, dt=0.005)
    Xb, Wb, _ = rollout(b, x0, tau, 1.0, dt=0.005)
    assert np.abs(Xa - Xb).max() < 1e-6 and np.abs(Wa - Wb).max() < 1e-4


def test_friction_only_dissipates():
    """Power balance: with the torques off, ``dE/dt = -sum F_i s_i - b sum Omega_i^2 <= 0``
    (``F_i`` has the sign of ``s_i``): after a sliding spin-up the kinetic energy never
    increases while the wheels are brought back to rolling, and they are."""
    plant = SlipPlant(oc.RobotParams(), mu=0.3, s0=0.02)
    plant.reset(np.zeros(6))
    for _ in range(40):
        plant.step(np.array([0.6, -0.6, 0.3]), 0.005)
    assert plant.traction_use.max() > 0.99
    E = [plant.kinetic_energy]
    for _ in range(200):
        plant.step(np.zeros(3), 0.005)
        E.append(plant.kinetic_energy)
    dE = np.diff(E)
    assert np.all(dE <= 1e-12 * max(E)), dE.max()
    assert E[-1] < 0.99 * E[0], (E[0], E[-1])
    assert np.abs(plant.slip).max() < 1e-3, plant.slip


def test_family_is_seeded_and_in_range():
    a, b = family_member(3, seed=0), family_member(3, seed=0)
    assert a == b and family_member(4, seed=0) != a
    for k in range(20):
        m = family_member(k)
        assert MU_RANGE[0] <= m["mu"] <= MU_RANGE[1] and MASS_RANGE[0] <= m["mass"] <= MASS_RANGE[1]
        assert S0_RANGE[0] <= m["s0"] <= S0_RANGE[1] and J_RANGE[0] <= m["J"] <= J_RANGE[1]


# ============================================================================ tests: the loop on the plant
#: Test members: family member 0 of seed 0, and the family's worst corner (lowest floor
#: friction, lightest robot, softest contact, heaviest wheels: the most slip per torque).
LOOP_MEMBERS = {
    "member0": family_member(0),
    "corner": {"mu": MU_RANGE[0], "mass": MASS_RANGE[0], "s0": S0_RANGE[1], "J": J_RANGE[1]},
}


@pytest.mark.parametrize("period,T", [(8.0, 8.0), (20.0, 4.0)])
@pytest.mark.parametrize("name", list(LOOP_MEMBERS))
def test_ekf_fed_loop_holds_on_the_slip_plant(name, period, T):
    """What must hold on any plant, from rest against ``Lemniscate(amplitude=1, period)``:
    ``closed_loop`` returns (an estimator or controller failure is a counted fault, never an
    exception), every estimate is finite, and the position estimation RMSE is below
    :func:`estimation_bound` (no worse than holding the latest 10 Hz, 50 ms-late pose fix).
    Tracking quality is reported by the benchmark, not asserted here. Measured (seed 1):
    member 0 estimation RMSE 1.9 / 1.5 mm (P = 8 / 20) against bounds of 166 / 84 mm; the
    corner 34 / 9.3 mm (max 102 mm; 50 of 80 pose fixes gated out, 18 recoveries) against
    167 / 83 mm: far from the bound, yet on the corner far from the 2 mm the fix alone gives."""
    plant = member_plant(LOOP_MEMBERS[name])
    run = run_loop(plant, "ekf", period, T, seed=1)
    assert run["raised"] is None, run["raised"]
    assert run["est_finite"], run
    assert np.all(np.isfinite(run["result"].estimation.P)), "the estimate's covariance must stay finite"
    assert run["est_rmse"] < run["est_bound"], (run["est_rmse"], run["est_bound"])
    res = run["result"]
    assert np.all(np.isfinite(res.trajectory.x)) and len(res.status) == int(round(T / DT))
    assert np.all(np.abs(res.trajectory.u) <= plant.limits.tau_max * (1 + 1e-9))
