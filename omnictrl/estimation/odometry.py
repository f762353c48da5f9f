"""Dead reckoning from the wheel encoders and the gyro: the baseline every estimator beats."""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np

from .. import sensors as S
from .. import validation as V
from ..errors import ConfigError
from ..model import OmniRobot, rotation_matrix
from ._common import STD0, check_measurements, suite_period, unbinds_on_failure
from .base import Estimate

__all__ = ["Odometry"]


#: Variance of the extrapolated end-of-interval velocity over that of one interval's mean:
#: (1.5^2 + 2^2 + 0.5^2) / (1^2 + 1^2) for independent quantisation errors of the readings.
EXTRAPOLATION_VARIANCE = 6.5 / 2.0


class Odometry:
    """Wheel odometry (with the gyro's yaw rate when the suite has one), integrated to the pose.

    Each encoder reading gives the wheel-angle increments ``dtheta`` since the previous one; the
    body displacement is their least-squares fit ``ds = pinv(A^T / r) dtheta`` (exact for three
    wheels, the best fit for more). With a gyro, the heading change is the gyro's yaw rate
    integrated over the interval (trapezoid of its two latest samples) instead of the encoders'
    ``ds[2]``. The pose advances by ``ds`` rotated at the interval's mid heading; the velocity is
    the displacement over the interval, extrapolated to the interval's end from the previous
    interval's (the mean lags by half an interval under acceleration); the yaw rate is the
    gyro's latest sample. Pose fixes are
    ignored: the drift is the point.

    Parameters
    ----------
    robot : OmniRobot
        Gives ``A`` and ``r``.
    sensors : SensorSuite
        Must have encoders; a gyro is used when present and ``use_gyro``.
    dt : float or None
        Update period (s); None: the suite's (give the period to one of the two).
    use_gyro : bool
        Take the heading from the gyro when the suite has one.

    Notes
    -----
    *Covariance* (a simple model, propagated with the CasADi Jacobians of the increment map):
    each encoder increment is the difference of two quantised readings, with variance
    ``2 resolution**2 / 12`` per wheel, treated as independent from one interval to the next
    (conservative: quantisation errors partly cancel over consecutive intervals). The gyro's
    white noise adds ``variance(period) dt^2`` to each heading increment, and its bias, which
    odometry does not know (taken as zero), is carried as a zero-mean state of standard
    deviation ``max(|initial_bias|, 1e-3)`` rad/s that walks with ``bias_random_walk``: it makes
    the heading variance grow as ``t^2`` and the position's faster. The velocity's covariance is
    that of one interval's increment over ``dt^2`` (no correlation with the pose is kept).
    Wheel slip, which the encoders cannot see, is not in the model.
    """

    @unbinds_on_failure
    def __init__(self, robot: OmniRobot, sensors: S.SensorSuite, dt: float | None = None, *, use_gyro: bool = True) -> None:
        if not isinstance(robot, OmniRobot):
            raise ConfigError.field("robot", type(robot).__name__, "an OmniRobot")
        if not isinstance(sensors, S.SensorSuite):
            raise ConfigError.field("sensors", V.shown(sensors), "a SensorSuite (omnictrl.sensors)")
        self.encoders = sensors.get("encoders")
        if self.encoders is None:
            raise ConfigError.field("sensors", S.describe(sensors) or "no sensors", "a SensorSuite with Encoders (odometry integrates the wheel angles)")
        self.robot, self.sensors = robot, sensors
        self.dt = suite_period(sensors, dt)
        self.gyro = sensors.get("gyro") if V.flag("use_gyro", use_gyro) else None
        n = self.nu = robot.nu
        #: Least-squares body displacement from wheel increments: ``pinv(A^T / r)``, (3, n).
        self.twist_map = np.linalg.pinv(robot.A.T / robot.params.r)

        pose = ca.SX.sym("pose", 3)
        dth = ca.SX.sym("dtheta", n)
        dphi = ca.SX.sym("dphi", 1)
        ds = ca.DM(self.twist_map) @ dth
        yaw = dphi if self.gyro is not None else ds[2]
        mid = rotation_matrix(pose[2] + yaw / 2)
        nxt = pose + mid @ ca.vertcat(ds[0], ds[1], 0) + ca.vertcat(0, 0, yaw)
        #: ``(pose[3], dtheta[n], dphi) -> (pose_next, J_pose, J_dtheta, J_dphi)``: one interval.
        self.increment = ca.Function(
            "odometry_increment", [pose, dth, dphi], [nxt, ca.jacobian(nxt, pose), ca.jacobian(nxt, dth), ca.jacobian(nxt, dphi)],
            ["pose", "dtheta", "dphi"], ["pose_next", "J_pose", "J_dtheta", "J_dphi"],
        )
        # Dense outputs evaluated through a buffer bound to numpy arrays (no DM conversions).
        dense = ca.Function("odometry_increment_dense", [pose, dth, dphi], [ca.densify(o) for o in self.increment(pose, dth, dphi)])
        self._io = (np.zeros(3), np.zeros(n), np.zeros(1)), (np.zeros(3), np.zeros(9), np.zeros(3 * n), np.zeros(3))
        self._buffer, self._eval = dense.buffer()
        self._dense = dense
        for i, a in enumerate(self._io[0]):
            self._buffer.set_arg(i, memoryview(a))
        for i, a in enumerate(self._io[1]):
            self._buffer.set_res(i, memoryview(a))
        self._var_dth = 2.0 * self.encoders.angle_variance
        if self.gyro is not None:
            self._var_g = self.gyro.variance(sensors.period("gyro"))
            self._var_b0 = max(abs(self.gyro.initial_bias), 1e-3) ** 2
        self._t0: float | None = None

    def __repr__(self) -> str:
        return f"Odometry(encoders{' + gyro' if self.gyro is not None else ''}, dt={self.dt:g} s)"

    def reset(self, x0: object, P0: object = None, t0: float = 0.0) -> None:
        """Start at world state ``x0`` (6 values) with covariance ``P0`` (``(6, 6)``; None: the
        EKF's default ``diag(0.01**2)``) at ``t0`` (s); the wheel angles are zero at the reset,
        as the plant's."""
        x0 = V.vector("x0", x0, 6, unit="m, m, rad, m/s, m/s, rad/s")
        C = np.zeros((4, 4))
        C[:3, :3] = np.diag(STD0[:3] ** 2)
        if P0 is not None:
            try:
                a = np.asarray(P0, dtype=float)
            except (TypeError, ValueError):
                raise ConfigError.field("P0", V.shown(P0), "a (6, 6) covariance matrix") from None
            if a.shape != (6, 6) or not np.all(np.isfinite(a)) or not np.allclose(a, a.T):
                raise ConfigError.field("P0", V.shown(P0), "a finite symmetric (6, 6) covariance matrix")
            C[:3, :3] = a[:3, :3]
        if self.gyro is not None:
            C[3, 3] = self._var_b0
        self._t0 = V.finite("t0", t0)
        self._k = 0
        self._pose, self._vel = x0[:3].copy(), x0[3:].copy()
        self._C = C
        self._Pv = np.diag(STD0[3:] ** 2) if P0 is None else np.asarray(P0, dtype=float)[3:, 3:].copy()
        self._theta = self.encoders.angles(np.zeros(self.nu, dtype=np.int64))
        self._t_enc = self._t0
        self._gyro: tuple[float, float] | None = None
        self._dphi = 0.0
        self._vmid: np.ndarray | None = None

    @property
    def t(self) -> float:
        """Time of the current estimate (s)."""
        return (self._t0 or 0.0) + getattr(self, "_k", 0) * self.dt

    def update(self, measurements: Sequence[S.Measurement], u: object) -> Estimate:
        """Advance by ``dt`` (``u`` only marks that time passes: odometry does not use the
        torques; None: no time passes) and integrate the encoder and gyro readings."""
        if self._t0 is None:
            raise ConfigError("Odometry.update: call reset(x0) first")
        if u is not None:
            V.vector("u", u, self.nu, unit="N m")
            self._k += 1
        ms = check_measurements(measurements, self.sensors, self.nu, self.t, self.dt)
        for m in sorted(ms, key=lambda m: (m.t_taken, m.kind != "gyro")):
            if m.kind == "gyro" and self.gyro is not None:
                g = float(np.asarray(m.value, dtype=float).ravel()[0])
                if self._gyro is not None:
                    self._dphi += 0.5 * (self._gyro[1] + g) * (m.t_taken - self._gyro[0])
                self._gyro = (m.t_taken, g)
            elif m.kind == "encoders":
                self._integrate(self.encoders.angles(m.value), m.t_taken)
        return self._estimate()

    def _integrate(self, theta: np.ndarray, t: float) -> None:
        h = t - self._t_enc
        dth = theta - self._theta
        self._theta, self._t_enc = theta, t
        if h <= 0.0:
            return
        dphi = self._dphi
        self._dphi = 0.0
        (pi, ti, gi), (po, Jpo, Jto, Jgo) = self._io
        pi[:], ti[:], gi[0] = self._pose, dth, dphi
        self._eval()
        nxt, Jp, Jt, Jg = po.copy(), Jpo.reshape(3, 3).T, Jto.reshape(self.nu, 3).T, Jgo.reshape(3, 1)  # column-major
        J = np.eye(4)
        J[:3, :3] = Jp
        Qn = self._var_dth * (Jt @ Jt.T)
        Q = np.zeros((4, 4))
        Q[:3, :3] = Qn
        if self.gyro is not None:
            # The unknown bias b enters the heading increment as -b h.
            J[:3, 3] = -h * Jg.ravel()
            Qg = self._var_g * h**2 * (Jg @ Jg.T)
            Q[:3, :3] += Qg
            Q[3, 3] = self.gyro.bias_random_walk**2 * h
        self._C = J @ self._C @ J.T + Q
        self._C = 0.5 * (self._C + self._C.T)
        # The increment gives the mean velocity over the interval, which lags the velocity at
        # its end by a h / 2 under an acceleration a: extrapolate linearly from the previous
        # interval's mean, v_end = v_k + (v_k - v_{k-1}) / 2 (error O(jerk h^2)). It weighs
        # three quantised readings by (1.5, -2, 0.5) / h instead of two by (1, -1) / h:
        # EXTRAPOLATION_VARIANCE times the variance of one interval's mean.
        vmid = (nxt - self._pose) / h
        prev, self._vmid = self._vmid, vmid
        self._vel = vmid if prev is None else vmid + 0.5 * (vmid - prev)
        Pv = (Qn + (Qg if self.gyro is not None else 0.0)) / h**2 * (1.0 if prev is None else EXTRAPOLATION_VARIANCE)
        if self.gyro is not None:
            self._vel[2] = self._gyro[1] if self._gyro is not None else self._vel[2]
            Pv[2, :] = Pv[:, 2] = 0.0
            Pv[2, 2] = self._var_g + self._C[3, 3]
        self._Pv = Pv
        self._pose = nxt

    def _estimate(self) -> Estimate:
        P = np.zeros((6, 6))
        P[:3, :3] = self._C[:3, :3]
        P[3:, 3:] = self._Pv
        return Estimate(t=self.t, x=np.concatenate([self._pose, self._vel]), P=P)
