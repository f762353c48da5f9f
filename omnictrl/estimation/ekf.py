"""Extended Kalman filter on the CasADi model, with delayed pose fixes and outlier gating.

The filter's state is the robot's world state augmented with what the sensors need:

``z = [X, Y, phi, Xdot, Ydot, phidot, theta_1..theta_n, b, d_1..d_n]``

- ``theta`` (rad): the wheel angles, which the encoders count directly; their rate is the rigid
  model's wheel speed ``robot.wheel_speeds(x)`` (no slip).
- ``b`` (rad/s, optional): the gyro bias, a random walk (the gyro's ``bias_random_walk``).
- ``d`` (N m, optional): a wheel-torque disturbance, a random walk: the plant behaves as if it
  received ``u + d``. An offset-free controller uses it (``Estimate.d``).

The prediction is one RK4 step of this augmented model, a CasADi Function built once, and its
Jacobians come from ``casadi.jacobian`` of that Function's expression (never by hand). The
measurement models are CasADi Functions with their Jacobians, too.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.stats import chi2

from .. import sensors as S
from .. import validation as V
from ..errors import ConfigError
from ..model import OmniRobot
from .base import Estimate

__all__ = ["EKF", "check_measurements", "wrap_angle"]

log = logging.getLogger(__name__)

#: Default standard deviations of the initial world state (m, m, rad, m/s, m/s, rad/s).
_STD0 = np.array([0.01, 0.01, 0.01, 0.01, 0.01, 0.01])


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """``a`` wrapped into (-pi, pi] (rad)."""
    return math.pi - np.mod(math.pi - a, 2.0 * math.pi)


def check_measurements(measurements: object, suite: S.SensorSuite, n: int, t_now: float, dt: float) -> list[S.Measurement]:
    """The measurements of one update, checked: each a :class:`~omnictrl.sensors.Measurement`
    of a kind the suite has, of the right size, finite, and not taken after ``t_now`` (s).

    Raises a one-line ConfigError naming the offending measurement otherwise.
    """
    if isinstance(measurements, S.Measurement) or isinstance(measurements, (str, bytes)) or not isinstance(measurements, Sequence):
        raise ConfigError.field("measurements", V.shown(measurements), "a list of Measurement (what SensorSuite.poll returns)")
    sizes = {"encoders": n, "gyro": 1, "pose": 3}
    have = [s.kind for s in suite.sensors]
    tol = 1e-6 * dt
    for i, m in enumerate(measurements):
        name = f"measurements[{i}]"
        if not isinstance(m, S.Measurement):
            raise ConfigError.field(name, V.shown(m), "a Measurement")
        if m.kind not in have:
            raise ConfigError.field(f"{name}.kind", m.kind, f"one of the suite's kinds {have}")
        a = np.asarray(m.value)
        if m.kind == "encoders":
            ok = a.dtype.kind in "iu" and a.shape == (n,)
            what = f"{n} integer encoder counts"
        else:
            ok = a.dtype.kind in "iuf" and a.size == sizes[m.kind] and a.ndim <= 1 and bool(np.all(np.isfinite(a)))
            what = f"{sizes[m.kind]} finite numbers ({'rad/s' if m.kind == 'gyro' else 'm, m, rad'})"
        if not ok:
            raise ConfigError.field(f"{name}.value ({m.kind})", V.shown(m.value), what)
        t = V.real(f"{name}.t_taken", m.t_taken)
        if not math.isfinite(t):
            raise ConfigError.field(f"{name}.t_taken", m.t_taken, "a finite time (s)")
        if t > t_now + tol:
            raise ConfigError.field(f"{name}.t_taken ({m.kind})", t, f"at or before the estimator's time {t_now:.6g} s (not from the future)")
    return list(measurements)


@dataclass
class _Step:
    """One step of the filter's history: its prior (before any fusion at this step), the
    torque that led to it, and the measurements accepted at it (kind, value, covariance)."""

    k: int
    u: np.ndarray | None
    z: np.ndarray
    P: np.ndarray
    meas: list = field(default_factory=list)


class EKF:
    """Extended Kalman filter for an omnidirectional robot, on the robot's CasADi model.

    Parameters
    ----------
    robot : OmniRobot
        The model the filter predicts with.
    sensors : SensorSuite
        What the robot measures (:mod:`omnictrl.sensors`): the filter takes its noise figures
        (encoder resolution, gyro noise and bias walk, pose-fix covariance and latency) from it.
    dt : float
        Update period (s): each ``update(measurements, u)`` advances the belief by ``dt``.
    process_noise : float
        Standard deviation of a white wheel-torque noise (N m), independent per wheel and held
        over each step, that the plant receives on top of ``u`` (and ``d``): the process noise
        model. Its covariance enters through the input Jacobian, ``Q = G diag(sigma^2) G^T``,
        so it acts on the velocities and, through them, on pose and wheel angles as the
        dynamics couple them (a body-frame acceleration noise of rank 3). Default 0.02 N m
        (~3 % of a 0.6 N m drive).
    estimate_disturbance : bool
        Augment the state with the wheel-torque disturbance ``d`` (N m).
    disturbance_noise : float
        Random-walk intensity of ``d`` (N m/sqrt(s)): ``d`` changes by ``sigma sqrt(dt)`` per step.
    disturbance_std : float
        Initial standard deviation of ``d`` (N m), its mean being zero.
    estimate_gyro_bias : bool
        Augment the state with the gyro bias (rad/s), a random walk of the gyro's
        ``bias_random_walk``; its initial standard deviation is ``max(|initial_bias|, 1e-3)``
        rad/s. Ignored when the suite has no gyro.
    gate : float or None
        Probability of the Mahalanobis (chi-square) gate: a measurement whose normalised
        innovation squared exceeds the ``gate`` quantile of chi-square with its size as degrees
        of freedom is rejected and counted (:attr:`rejected`). ``None``: no gating.
    gate_kinds : sequence of str
        The kinds gated (default the pose fix, the one sensor with outliers; the encoders and
        the gyro have none, and gating them would only lock a filter out of its best data
        when its model is off).
    max_rejections : int
        After this many consecutive rejections of one kind, the next measurement of that kind
        is fused without the gate (counted in :attr:`forced`): a filter that has drifted away
        would otherwise reject every fix from then on (gate lock-out).
    P0 : array_like or None
        Default initial covariance: ``(6, 6)`` for the world state (the augmented states take
        their defaults) or the full ``(nz, nz)``. ``None``: ``diag(0.01**2)`` (m^2, rad^2, ...).
    substeps : int
        RK4 steps per ``dt`` in the prediction.
    assume_no_latency : bool
        Fuse every measurement as if it were taken now (ignore its ``t_taken``): wrong for late
        pose fixes, offered to measure what the correct fusion gains.
    compiled : bool
        Compile the prediction step and its Jacobians to C with
        :func:`omnictrl.codegen.compile_function` (cached on disk; the first build takes about
        2 s): same values, a faster step.

    Notes
    -----
    *Delayed measurements.* The filter keeps the last ``L + 1`` steps (prior state, covariance,
    torque, accepted measurements), ``L`` the largest latency of the suite in steps. A
    measurement taken at step ``j < k`` (``j = round((t_taken - t0) / dt)``) rolls the filter
    back to step ``j``, fuses it there (after the measurements already fused at ``j``), and
    re-propagates to the present with the stored torques, re-fusing the stored later
    measurements: the result is what the filter would hold had the fix arrived on time. A
    measurement older than the buffer is dropped and counted (:attr:`dropped`).

    *Update.* Sequential per measurement, Joseph form ``(I - K H) P (I - K H)^T + K R K^T``,
    symmetrised; the pose fix's heading innovation is wrapped to (-pi, pi]. The encoders count
    the wheel angles (mid-bin angles, variance ``resolution**2 / 12``), the gyro measures
    ``phidot + b`` (its scale error is not modelled), the pose fix ``[X, Y, phi]``. The
    encoders' quantisation is treated as white noise, which holds while the wheels turn by
    more than a count or so per step; at a standstill successive errors are equal and the
    filter is somewhat overconfident about the velocity. If the covariance stops being positive
    definite, it is reset to its initial value, logged and counted (:attr:`covariance_resets`).

    *Gating.* ``Estimate.nis`` lists every new measurement with its NIS (accepted or not),
    ``Estimate.rejected`` the kinds gated out; :attr:`rejected` counts them per kind since the
    reset, :attr:`forced` the fusions past the gate that break a lock-out.

    The attributes ``transition``, ``transition_jacobians``, ``process_covariance`` and
    ``measurement_models`` are the CasADi Functions the filter runs on (the MHE reuses them).
    """

    def __init__(
        self,
        robot: OmniRobot,
        sensors: S.SensorSuite,
        dt: float,
        *,
        process_noise: float = 0.02,
        estimate_disturbance: bool = True,
        disturbance_noise: float = 0.05,
        disturbance_std: float = 0.1,
        estimate_gyro_bias: bool = True,
        gate: float | None = 0.999,
        gate_kinds: Sequence[str] = ("pose",),
        max_rejections: int = 5,
        P0: object = None,
        substeps: int = 1,
        assume_no_latency: bool = False,
        compiled: bool = False,
    ) -> None:
        if not isinstance(robot, OmniRobot):
            raise ConfigError.field("robot", type(robot).__name__, "an OmniRobot")
        if not isinstance(sensors, S.SensorSuite):
            raise ConfigError.field("sensors", V.shown(sensors), "a SensorSuite (omnictrl.sensors)")
        self.robot, self.sensors = robot, sensors
        self.dt = V.positive("dt", dt, unit="s")
        self.process_noise = V.nonnegative("process_noise", process_noise, unit="N m")
        self.estimate_disturbance = V.flag("estimate_disturbance", estimate_disturbance)
        self.disturbance_noise = V.nonnegative("disturbance_noise", disturbance_noise, unit="N m/sqrt(s)")
        self.disturbance_std = V.positive("disturbance_std", disturbance_std, unit="N m")
        self.gyro = sensors.get("gyro")
        self.estimate_gyro_bias = V.flag("estimate_gyro_bias", estimate_gyro_bias) and self.gyro is not None
        self.gate = None if gate is None else V.in_range("gate", gate, 0.0, 1.0, lo_open=True, hi_open=True)
        if isinstance(gate_kinds, (str, bytes)) or not isinstance(gate_kinds, Sequence):
            raise ConfigError.field("gate_kinds", V.shown(gate_kinds), "a sequence of kinds among 'encoders', 'gyro', 'pose'")
        self.gate_kinds = tuple(V.choice("gate_kinds", k, ["encoders", "gyro", "pose"]) for k in gate_kinds)
        self.max_rejections = V.integer("max_rejections", max_rejections, minimum=1)
        self.substeps = V.integer("substeps", substeps, minimum=1)
        self.assume_no_latency = V.flag("assume_no_latency", assume_no_latency)
        self.compiled = V.flag("compiled", compiled)
        self.encoders, self.pose = sensors.get("encoders"), sensors.get("pose")

        n = self.nu = robot.nu
        nb = 1 if self.estimate_gyro_bias else 0
        nd = n if self.estimate_disturbance else 0
        self.nz = 6 + n + nb + nd
        #: Slices of the augmented state: "x", "theta", "bias", "d" (the last two may be empty).
        self.index = {"x": slice(0, 6), "theta": slice(6, 6 + n), "bias": slice(6 + n, 6 + n + nb), "d": slice(6 + n + nb, self.nz)}
        self._P0 = self._initial_covariance(P0, "P0")
        self._eye = np.eye(self.nz)
        self._build()

        lat = max([s.latency for s in sensors.sensors] + [0.0])
        #: Steps of history kept for late measurements (the suite's largest latency, in steps).
        self.buffer_steps = 0 if self.assume_no_latency else int(math.ceil(lat / self.dt - 1e-9)) + 1
        self._R = {}
        if self.encoders is not None:
            self._R["encoders"] = self.encoders.angle_variance * np.eye(n)
        if self.gyro is not None:
            self._R["gyro"] = np.array([[self.gyro.variance(sensors.period("gyro"))]])
        if self.pose is not None:
            self._R["pose"] = np.asarray(self.pose.variance, dtype=float).reshape(3, 3)
        self._thr = {} if self.gate is None else {k: float(chi2.ppf(self.gate, R.shape[0])) for k, R in self._R.items() if k in self.gate_kinds}
        self._k: int | None = None
        self._zero_counters()

    # --- construction ------------------------------------------------------------------------

    def _initial_covariance(self, P0: object, name: str) -> np.ndarray:
        n, nz = self.nu, self.nz
        full = np.zeros((nz, nz))
        full[:6, :6] = np.diag(_STD0**2)
        ix = self.index
        full[ix["theta"], ix["theta"]] = np.eye(n) * (self.encoders.angle_variance if self.encoders is not None else 1e-6)
        if self.estimate_gyro_bias:
            full[ix["bias"], ix["bias"]] = max(abs(self.gyro.initial_bias), 1e-3) ** 2
        if self.estimate_disturbance:
            full[ix["d"], ix["d"]] = np.eye(n) * self.disturbance_std**2
        if P0 is None:
            return full
        try:
            a = np.asarray(P0, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError.field(name, V.shown(P0), f"a (6, 6) or ({nz}, {nz}) covariance matrix") from None
        if a.shape == (6, 6):
            full[:6, :6] = a
        elif a.shape == (nz, nz):
            full = a.copy()
        else:
            raise ConfigError.field(name, V.shown(P0), f"a (6, 6) or ({nz}, {nz}) covariance matrix")
        if not np.all(np.isfinite(full)) or not np.allclose(full, full.T, rtol=1e-9, atol=1e-15) or not _is_pd(full):
            raise ConfigError.field(name, V.shown(P0), "a finite, symmetric, positive definite matrix")
        return full

    def _build(self) -> None:
        """The prediction and measurement Functions, built once."""
        n, nz, ix = self.nu, self.nz, self.index
        z = ca.SX.sym("z", nz)
        u = ca.SX.sym("u", n)
        fd, ws = self.robot.forward_dynamics, self.robot.wheel_speeds
        tau = u + z[ix["d"]] if self.estimate_disturbance else u
        zeros = ca.SX.zeros(nz - 6 - n)

        def ode(zz):
            return ca.vertcat(fd(zz[:6], tau), ws(zz[:6]), zeros)

        h = self.dt / self.substeps
        zn = z
        for _ in range(self.substeps):
            k1 = ode(zn)
            k2 = ode(zn + h / 2 * k1)
            k3 = ode(zn + h / 2 * k2)
            k4 = ode(zn + h * k3)
            zn = zn + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        F = ca.jacobian(zn, z)
        G = ca.jacobian(zn, u)
        #: ``(z[nz], u[nu]) -> z_next[nz]``: one step of the augmented model (RK4).
        self.transition = ca.Function("ekf_transition", [z, u], [zn], ["z", "u"], ["z_next"])
        #: ``(z, u) -> (F, G)``: its Jacobians with respect to the state and the torque.
        self.transition_jacobians = ca.Function("ekf_jacobians", [z, u], [F, G], ["z", "u"], ["F", "G"])
        Qc = np.zeros((nz, nz))
        if self.estimate_gyro_bias:
            Qc[ix["bias"], ix["bias"]] = self.gyro.bias_random_walk**2 * self.dt
        if self.estimate_disturbance:
            Qc[ix["d"], ix["d"]] = np.eye(n) * self.disturbance_noise**2 * self.dt
        #: The process noise covariance of one step, ``Q(z, u) = G sigma^2 G^T + Q_c`` (see the class).
        Q = self.process_noise**2 * (G @ G.T) + Qc
        self.process_covariance = ca.Function("ekf_process_noise", [z, u], [Q], ["z", "u"], ["Q"])
        self._Qc, self._s2 = Qc, self.process_noise**2
        # One evaluation per prediction gives the step and both Jacobians (dense, column-major);
        # the covariance products are cheaper in numpy than as a Function of a symbolic P.
        self._step = ca.Function("ekf_step", [z, u], [zn, ca.densify(F), ca.densify(G)], ["z", "u"], ["z_next", "F", "G"])
        if self.compiled:
            from ..codegen import compile_function

            self._step = compile_function(self._step)
        # Evaluated through a buffer bound to numpy arrays: no DM conversion on the way in or
        # out, which is most of the cost of a Python call of a Function this small.
        self._io = (np.zeros(nz), np.zeros(n)), (np.zeros(nz), np.zeros(nz * nz), np.zeros(nz * n))
        self._buffer, self._eval = self._step.buffer()
        for i, a in enumerate(self._io[0]):
            self._buffer.set_arg(i, memoryview(a))
        for i, a in enumerate(self._io[1]):
            self._buffer.set_res(i, memoryview(a))

        models = {}
        if self.encoders is not None:
            models["encoders"] = z[ix["theta"]]
        if self.gyro is not None:
            models["gyro"] = z[5] + (z[ix["bias"]] if self.estimate_gyro_bias else 0)
        if self.pose is not None:
            models["pose"] = z[:3]
        #: ``kind -> Function (z) -> (y_pred, H)``: each measurement model with its Jacobian.
        self.measurement_models = {k: ca.Function(f"h_{k}", [z], [e, ca.jacobian(e, z)], ["z"], ["y", "H"]) for k, e in models.items()}
        # A model whose Jacobian does not depend on z is affine, y = H z + c: evaluated in numpy
        # from its Function's H and c, which saves a Function call per measurement.
        self._affine: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for k, e in models.items():
            if not ca.depends_on(ca.jacobian(e, z), z):
                c, H = self.measurement_models[k](np.zeros(nz))
                self._affine[k] = (np.asarray(H, dtype=float), np.asarray(c, dtype=float).ravel())

    def __repr__(self) -> str:
        parts = ["world state", "wheel angles"] + [a for a, on in (("gyro bias", self.estimate_gyro_bias), ("disturbance", self.estimate_disturbance)) if on]
        return f"EKF(nz={self.nz}: {', '.join(parts)}; dt={self.dt:g} s, gate={self.gate}, buffer={self.buffer_steps} steps)"

    # --- the estimator protocol --------------------------------------------------------------

    def reset(self, x0: object, P0: object = None, t0: float = 0.0) -> None:
        """Start at world state ``x0`` (6 values; wheel angles zero, bias and ``d`` zero) with
        covariance ``P0`` (``(6, 6)`` or ``(nz, nz)``; None: the constructor's) at ``t0`` (s)."""
        x0 = V.vector("x0", x0, 6, unit="m, m, rad, m/s, m/s, rad/s")
        P = self._P0.copy() if P0 is None else self._initial_covariance(P0, "P0")
        self._t0 = V.finite("t0", t0)
        z = np.zeros(self.nz)
        z[:6] = x0
        self._z, self._P, self._k = z, P, 0
        self._buf: deque[_Step] = deque([_Step(0, None, z.copy(), P.copy())], maxlen=self.buffer_steps + 1)
        self._zero_counters()

    def _zero_counters(self) -> None:
        #: Measurements rejected by the gate, per kind, since the last reset.
        self.rejected: dict[str, int] = {k: 0 for k in self._R}
        #: Measurements dropped because they were older than the buffer.
        self.dropped = 0
        #: Times the covariance stopped being positive definite and was reset.
        self.covariance_resets = 0
        #: Measurements fused (accepted by the gate) since the last reset.
        self.fused = 0
        #: Measurements fused past the gate after ``max_rejections`` consecutive rejections.
        self.forced = 0
        self._streak: dict[str, int] = {k: 0 for k in self._R}

    @property
    def t(self) -> float:
        """Time of the current belief (s)."""
        return self._t0 + (self._k or 0) * self.dt

    @property
    def z(self) -> np.ndarray:
        """The full augmented state (a copy; see :attr:`index`)."""
        return self._z.copy()

    @property
    def P_full(self) -> np.ndarray:
        """The full augmented covariance (a copy)."""
        return self._P.copy()

    def update(self, measurements: Sequence[S.Measurement], u: object) -> Estimate:
        """Advance by ``dt`` under torque ``u`` (N m, ``nu`` values; None: no time passes), then
        fuse ``measurements`` (late ones at the step they were taken, see the class Notes)."""
        if self._k is None:
            raise ConfigError("EKF.update: call reset(x0) first")
        if u is not None:
            u = V.vector("u", u, self.nu, unit="N m")
        t_next = self.t + (self.dt if u is not None else 0.0)
        ms = check_measurements(measurements, self.sensors, self.nu, t_next, self.dt)
        if u is not None:
            self._z, self._P = self._predict_step(self._z, self._P, u)
            self._k += 1
            self._buf.append(_Step(self._k, u, self._z.copy(), self._P.copy()))
        k, first = self._k, self._buf[0].k
        groups: dict[int, list] = {}
        for m in ms:
            j = k if self.assume_no_latency else min(k, int(round((m.t_taken - self._t0) / self.dt)))
            if j < first:
                self.dropped += 1
                log.warning("EKF: a %s measurement taken at %.4g s is older than the buffer (%d steps); dropped", m.kind, m.t_taken, self.buffer_steps)
                continue
            groups.setdefault(j, []).append(self._prepared(m))
        nis: list[tuple[str, float, int]] = []
        rejected: list[str] = []
        if groups:
            start = min(groups)
            if start == k:
                z, P = self._fuse_new(self._z, self._P, groups[k], self._buf[-1], nis, rejected)
            else:
                steps = list(self._buf)[start - first:]
                z, P = steps[0].z, steps[0].P
                for st in steps:
                    if st.k > start:
                        z, P = self._predict_step(z, P, st.u)
                        st.z, st.P = z.copy(), P.copy()
                    for kind, y, R in st.meas:
                        z, P, _, _ = self._fuse(z, P, kind, y, R, gated=False)
                    if st.k in groups:
                        z, P = self._fuse_new(z, P, groups[st.k], st, nis, rejected)
            self._z, self._P = z, P
        self._check_covariance()
        return self._estimate(tuple(nis), tuple(rejected))

    # --- internals ---------------------------------------------------------------------------

    def _predict_step(self, z: np.ndarray, P: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        (zi, ui), (zo, Fo, Go) = self._io
        zi[:] = z
        ui[:] = u
        self._eval()
        nz = self.nz
        F, G = Fo.reshape(nz, nz).T, Go.reshape(self.nu, nz).T  # column-major outputs
        Pn = F @ P @ F.T + self._s2 * (G @ G.T) + self._Qc
        return zo.copy(), 0.5 * (Pn + Pn.T)

    def _prepared(self, m: S.Measurement) -> tuple[str, np.ndarray, np.ndarray]:
        if m.kind == "encoders":
            y = self.encoders.angles(m.value)
        else:
            y = np.asarray(m.value, dtype=float).reshape(-1)
        return m.kind, y, self._R[m.kind]

    def _fuse_new(self, z, P, items, step: _Step, nis: list, rejected: list):
        for kind, y, R in items:
            gated = kind in self._thr and self._streak[kind] < self.max_rejections
            if kind in self._thr and not gated:
                self.forced += 1
                (log.warning if self.forced == 1 else log.debug)(
                    "EKF: %d %s measurements rejected in a row at t = %.4g s; fusing the next one past the gate (%d so far)", self._streak[kind], kind, self.t, self.forced
                )
            z, P, q, ok = self._fuse(z, P, kind, y, R, gated=gated)
            nis.append((kind, q, R.shape[0]))
            if ok:
                step.meas.append((kind, y, R))
                self.fused += 1
                self._streak[kind] = 0
            else:
                rejected.append(kind)
                self.rejected[kind] += 1
                self._streak[kind] += 1
        return z, P

    def _fuse(self, z: np.ndarray, P: np.ndarray, kind: str, y: np.ndarray, R: np.ndarray, *, gated: bool):
        """One measurement's Joseph-form update; returns ``(z, P, NIS, accepted)``."""
        aff = self._affine.get(kind)
        if aff is not None:
            H, c = aff
            nu = y - (H @ z + c)
        else:
            yp, H = self.measurement_models[kind](z)
            H = np.asarray(H)
            nu = y - np.asarray(yp).ravel()
        if kind == "pose":
            nu[2] = wrap_angle(nu[2])
        PHt = P @ H.T
        Sm = H @ PHt + R
        Si = 1.0 / Sm if Sm.shape == (1, 1) else np.linalg.inv(Sm)
        q = float(nu @ Si @ nu)
        if gated and q > self._thr.get(kind, math.inf):
            return z, P, q, False
        K = PHt @ Si
        IKH = self._eye - K @ H
        P = IKH @ P @ IKH.T + K @ R @ K.T
        return z + K @ nu, 0.5 * (P + P.T), q, True

    def _check_covariance(self) -> None:
        if np.all(np.isfinite(self._z)) and _is_pd(self._P):
            return
        self.covariance_resets += 1
        log.warning("EKF: the covariance stopped being positive definite at t = %.4g s; reset to its initial value (%d so far)", self.t, self.covariance_resets)
        if not np.all(np.isfinite(self._z)):
            self._z = self._buf[0].z.copy() if np.all(np.isfinite(self._buf[0].z)) else np.zeros(self.nz)
        self._P = self._P0.copy()
        self._buf = deque([_Step(self._k, None, self._z.copy(), self._P.copy())], maxlen=self.buffer_steps + 1)

    def _estimate(self, nis: tuple, rejected: tuple) -> Estimate:
        ix = self.index
        return Estimate(
            t=self.t,
            x=self._z[:6].copy(),
            P=self._P[:6, :6].copy(),
            d=self._z[ix["d"]].copy() if self.estimate_disturbance else None,
            gyro_bias=float(self._z[ix["bias"]][0]) if self.estimate_gyro_bias else None,
            nis=nis,
            rejected=rejected,
        )


def _is_pd(P: np.ndarray) -> bool:
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        return False
    return True
