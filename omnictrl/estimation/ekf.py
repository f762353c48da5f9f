"""Extended Kalman filter on the CasADi model, with delayed pose fixes and outlier gating.

The filter's state is the robot's world state augmented with what the sensors need:

``z = [X, Y, phi, Xdot, Ydot, phidot, theta_1..theta_n, b, d_1..d_n, s, c]``

- ``theta`` (rad): the wheel angles, which the encoders count directly; their rate is the rigid
  model's wheel speed ``robot.wheel_speeds(x)`` times ``1 + s_i`` (no slip but a scale), plus
  ``c_i u_i`` (the creep of a loaded contact under the commanded torque ``u``, below).
- ``s`` (optional, off by default): the wheels' kinematic scale error, a slow random walk: a
  rolling radius off its nominal ``r`` (tread wear, tyre compression under a payload: a wheel 2 %
  larger counts 2 % fewer radians per metre) and steady longitudinal creep of a soft contact.
  One per wheel (``estimate_wheel_scale="per-wheel"``: ``s_1..s_n``) or one shared by every
  wheel (``"common"``: what a payload or a wheel set's wear changes alike). Observable from the
  gyro while the robot turns and from the pose fixes while it moves.
- ``c`` (rad/s per N m, optional, off by default): the contacts' slip compliance, a slow random
  walk. A wheel that pushes turns faster than it rolls: a contact of friction ``mu``, load
  ``N`` and slip scale ``s0`` (the slip speed at which the friction saturates, ``F = mu N
  tanh(slip / s0)``, and the soft contacts of a simulator alike) creeps by ``slip ~ s0 F /
  (mu N)``, so the encoder over-counts by ``c u_i``: with the traction force ``F = (u - J
  thetaddot) / r``, ``c = kappa s0 / (mu N r^2)``, ``kappa`` the share of the torque that
  reaches the floor (``m / (m + 3 J / (2 r^2))`` = 0.79 for the default robot translating;
  less while it turns). ``s0 / (mu N r^2)`` is about 0.9 rad/s per N m for 30 mm/s, mu 0.6 and
  a third of 11 kg on each 40 mm wheel. It is largest at start-up, where the torque is high and
  the speed low, so no scale ``s`` can absorb it. The commanded torque, not ``u + d``: with
  the disturbance in it, the product of two estimates biased ``c`` by -0.12 rad/s per N m on a
  robot without creep (an independent check's filter, and this one). One shared by every wheel
  (``"common"``) or one per wheel (``"per-wheel"``: loads differ with a payload off centre).
- ``b`` (rad/s, optional): the gyro bias, a random walk (the gyro's ``bias_random_walk``).
- ``d`` (N m, optional): a wheel-torque disturbance, a random walk: the plant behaves as if it
  received ``u + d``. An offset-free controller uses it (``Estimate.d``).

The prediction is one RK4 step of this augmented model, a CasADi Function built once, and its
Jacobians come from ``casadi.jacobian`` of that Function's expression (never by hand). The
measurement models are CasADi Functions with their Jacobians, too. A filter step (the
prediction with its covariance, then the Joseph-form fusion of the measurements of that step,
with their NIS and the gate) is one call of one CasADi Function (see :class:`EKF`, Notes).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .. import sensors as S
from .. import validation as V
from ..errors import ConfigError
from ..model import OmniRobot
from ._common import all_finite, check_gating, check_measurements, is_pd, unbinds_on_failure, wrap_angle
from ._ekf_kernels import EKFKernels
from ._ekf_options import EKFOptions
from ._ekf_recovery import EKFRecovery
from ._kinematic import EKFSlipTest, RateNoiseEstimate
from .base import Estimate

__all__ = ["EKF", "RateNoiseEstimate", "check_measurements", "wrap_angle"]

log = logging.getLogger(__name__)

_INF = math.inf

_F64, _I64 = np.dtype(np.float64), np.dtype(np.int64)


@dataclass
class _Step:
    """One step of the filter's history: its prior (before any fusion at this step), the
    torque that led to it, the measurements accepted at it (kind, value), and its posterior
    (the prior with those fused, in order). The arrays are never changed in place (they are
    shared with the filter's state)."""

    k: int
    u: np.ndarray | None
    z: np.ndarray | None
    P: np.ndarray | None
    meas: list = field(default_factory=list)
    z_post: np.ndarray | None = None
    P_post: np.ndarray | None = None


# The filter's parts live in the modules of its mixins: the checks of its settings and its state's
# layout (_ekf_options), its CasADi Functions (_ekf_kernels), the kinematic slip test (_kinematic),
# the plausibility checks and recoveries (_ekf_recovery). Its protocol and the fusion are here.
class EKF(EKFOptions, EKFKernels, EKFSlipTest, EKFRecovery):
    """Extended Kalman filter for an omnidirectional robot, on the robot's CasADi model.

    Parameters
    ----------
    robot : OmniRobot
        The model the filter predicts with.
    sensors : SensorSuite
        What the robot measures (:mod:`omnictrl.sensors`): the filter takes its noise figures
        (encoder resolution, gyro noise and bias walk, pose-fix covariance and latency) from it.
    dt : float or None
        Update period (s): each ``update(measurements, u)`` advances the belief by ``dt``.
        None: the suite's. The period is stated once, here or in the SensorSuite (a suite
        without one takes this); given in both, they must agree.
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
        After this many consecutive rejections of one kind (default 5), the belief is re-opened
        where the next measurement of that kind says it is wrong and that measurement is fused
        without the gate (a *recovery*, counted in :attr:`forced` and as an event): a filter
        that has drifted away would otherwise reject every fix from then on (gate lock-out).
    P0 : array_like or None
        Default initial covariance: ``(6, 6)`` for the world state (the augmented states take
        their defaults) or the full ``(nz, nz)``. ``None``: ``diag(0.01**2)`` (m^2, rad^2, ...).
    substeps : int
        RK4 steps per ``dt`` in the prediction.
    assume_no_latency : bool
        Fuse every measurement as if it were taken now (ignore its ``t_taken``): wrong for late
        pose fixes, offered to measure what the correct fusion gains.
    compiled : bool
        Compile the filter's step Functions to C with :func:`omnictrl.codegen.compile_function`
        (cached on disk; the first build takes several seconds, at construction): same values,
        a faster step.
    estimate_wheel_scale : bool or {"common", "per-wheel"}
        Augment the state with the wheels' kinematic scale error ``s`` (see the module): one
        per wheel (``"per-wheel"``) or one shared by every wheel (``"common"``, or True);
        default False: none. Ignored when the suite has no encoders. Turn it on for a robot
        whose wheels are not exactly the nominal radius (every real one): on the plant family
        (radius +-2 %) the estimation error of two members with radii 1.7 % and 1.3 % off fell from
        6.2 to 1.1 and 0.7 mm RMS with ``"per-wheel"`` (20 s lemniscate).
        It is not the default because it costs a robot whose radius *is* nominal: the scale
        is pinned only slowly by the pose fixes and weakens what the encoders say about the
        velocity meanwhile (the rigid plant with +20 % mass, 2 mm fixes: 0.79 instead of
        0.53 mm RMS; ``"common"``: 0.76). Keep it with ``estimate_disturbance``: without the
        disturbance state an unmodelled torque is partly taken as a scale error (an unmodelled
        0.06 N m offset: 15 mm position RMSE with the scale, 2.7 mm without).
    wheel_scale_std : float
        Initial standard deviation of ``s`` (default 0.03: 3 % of radius).
    wheel_scale_noise : float
        Random-walk intensity of ``s`` (1/sqrt(s); default 1e-3).
    estimate_slip_compliance : bool or {"common", "per-wheel"}
        Augment the state with the contacts' slip compliance ``c`` (see the module): the
        encoders then count ``c u_i`` more than the wheel rolls. Default False: none.
        Ignored when the suite has no encoders.
    slip_compliance_std : float
        Initial standard deviation of ``c`` (rad/s per N m; default 1), its mean being zero.
    slip_compliance_noise : float
        Random-walk intensity of ``c`` (rad/s per N m per sqrt(s); default 0.01).
    wheel_rate_noise : float or "adaptive"
        Relative standard deviation of a white error of each wheel's rate, held over a step
        (default 0: none): the angle's increment over a step is off by ``wheel_rate_noise
        |w_i| dt`` (``w_i`` the wheel speed). A wheel whose rollers make its rolling radius
        vary as it turns (few rollers, gaps between them) rolls unevenly by a few percent at
        the roller-pass frequency, faster than any scale state follows. ``"adaptive"``: the
        level is estimated online (:attr:`wheel_rate_noise_estimate`) from the encoders'
        kinematic residual, what no body twist and the gyro explain (the slip test's; a moment
        match averaged over the last second, capped at 10 %): it needs ``slip_threshold`` and
        a suite with a redundant reading (four wheels, or a gyro). On the plant family's
        four-roller wheels the position estimate went from 5.6 to 1.9 mm RMS (20 s lemniscate);
        on smooth wheels it stays near zero and changes nothing.
    slip_threshold : float or None
        Slip detection and bound, in standard deviations (default 4): an encoder reading whose
        wheel rates disagree with each other and the gyro by more than this (the equivalent
        chi-square quantile) is a slip, and on such a reading each wheel whose innovation is
        beyond this many standard deviations has its angle re-opened before the count is fused
        (see *Slip*). ``None``: every count is fused as the rigid no-slip model predicts it.
    plausible_speed : float or None
        Wheel speed (rad/s) beyond which an encoder reading is implausible (no drive turns a
        wheel that fast): it is dropped, the wheel's angle re-anchored on it, and counted
        (:attr:`implausible`). The gyro's bound is the yaw rate such wheel speeds give,
        ``plausible_speed r / L``. Default ``10 omega_max`` (1000 rad/s without a limit).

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
    symmetric by construction; the pose fix's heading innovation is wrapped to (-pi, pi]. The
    encoders count the wheel angles (mid-bin angles, variance ``resolution**2 / 12``), the gyro
    measures ``phidot + b`` (its scale error is not modelled), the pose fix ``[X, Y, phi]``.
    The encoders' quantisation is treated as white noise, which holds while the wheels turn by
    more than a count or so per step; at a standstill successive errors are equal and the
    filter is somewhat overconfident about the velocity. If the covariance stops being positive
    definite (a Cholesky factorisation fails) or the state is not finite, the covariance is
    reset to its initial value, logged and counted (:attr:`covariance_resets`).

    *Gating.* ``Estimate.nis`` lists every new measurement with its NIS (accepted or not),
    ``Estimate.rejected`` the kinds gated out; :attr:`rejected` counts them per kind since the
    reset, :attr:`forced` the recoveries that break a lock-out.

    *Slip.* The encoders count the wheels, and a wheel that slips turns by more than the body
    moves: fused as the no-slip model predicts it, its count would drag the velocity with it
    (on a slippery floor at start-up the estimate ran off by tens of cm/s, the pose fixes were
    then gated out, and the loop diverged). The filter treats an encoder innovation beyond
    ``slip_threshold`` standard deviations as a slip increment of that wheel's angle, a process
    noise on the angle alone whose variance is just what makes the innovation
    ``slip_threshold`` standard deviations (a Huber-like bounded influence): the count re-anchors
    the angle, the velocities move by at most a threshold's worth, and the gyro and the pose fix
    carry the motion. Each such update is a ``"slip"`` event (:attr:`slips`).

    The bound applies only to readings that are *kinematically* inconsistent: the wheel rates
    of the count increments, with the gyro's yaw rate (the average of its readings at both
    ends of the increment, less the bias estimate), must be one body twist; the weighted
    least-squares residual (``n + 1 - 3`` degrees of freedom; without a gyro ``n - 3``) beyond
    the ``slip_threshold`` quantile is a slip. The test does not involve the dynamics, so a
    filter whose velocity is wrong (a bad start, an unmodelled push) still fuses its encoders in
    full and converges on them within a few samples, instead of mistaking its own error for
    slip (an innovation test alone made a 0.5 m/s start-up error last for seconds). A robot with
    three wheels and no gyro has no redundancy to test: its innovation alone decides. A slip
    that keeps the wheels consistent with a twist and the gyro (all wheels spinning together in
    a translation) passes, and is left to the pose fixes and their recovery.

    *Recovery.* A filter can be wrong beyond its own covariance (a bad start with a tight
    ``P0``, a slip the test missed). Three things re-open it, each counted in :attr:`forced` and
    as a ``"recovery"`` event: ``max_rejections`` gated readings of one kind rejected in a row
    (the pose and heading variances grow by the next fix's innovation squared, the velocities by
    the drift over the gap; that fix is fused past the gate); ``max_rejections`` slip-free
    encoder readings in a row with a NIS beyond its 99.9 % quantile; a wheel scale estimate
    beyond three prior standard deviations (a rim that far off is a velocity error the scale
    absorbed; the scale is reset to its prior). The last two re-open the velocities by the
    drives' own top speed, so the next encoder readings put the velocity where they say.
    Started 0.3 m and 0.5 m/s off with the default ``P0``, the estimate is within 1.6 mm after
    1 s (without the recoveries: 23 mm).

    *Plausibility.* A reading no drive can produce (a wheel faster than ``plausible_speed``, a
    yaw rate beyond what such wheel speeds give) is never fused; it is counted in
    :attr:`implausible` and as an ``"implausible <kind>"`` event. An implausible encoder count
    re-anchors its wheel's angle (an encoder that jumped keeps counting from where it jumped to).

    *Implementation.* One filter step, the prediction ``z' = f(z, u)``,
    ``P' = F P F^T + G sigma^2 G^T + Q_c`` and the fusion of that step's measurements one after
    the other (each with its NIS, the gate a comparison inside the Function), is one call of
    one CasADi SX Function, bound to preallocated numpy buffers: no numpy linear algebra and
    no DM conversion per step. The symmetric products are formed on their upper triangle only.
    A Function is built at the first step that needs it (some 50 ms each, in the CasADi
    virtual machine), one per sequence met (usually three: the first fusion at the reset time,
    the prediction followed by the sensors read at every poll, e.g. encoders and gyro, and the
    late pose fix fused after them), at most 32 per filter; beyond, and in the compiled filter
    (whose Functions are built at construction) for a sequence other than the usual ones, the
    step is split into the prediction and one call per measurement. A roll-back starts from the
    stored posterior of the step the late measurement was taken at and costs one call per
    re-propagated step. Results equal those of a filter that fuses one measurement at a time
    with numpy to round-off (about 1e-12 m on a 20 s run).

    The attributes ``transition``, ``transition_jacobians``, ``process_covariance`` and
    ``measurement_models`` are the CasADi Functions the filter runs on; :meth:`predict`,
    :meth:`fuse`, :meth:`measurement_noise` and :meth:`measurement_matrix` give its prediction,
    its fusion and its noise figures for any belief (the MHE's arrival cost uses them).
    """

    @unbinds_on_failure
    def __init__(
        self,
        robot: OmniRobot,
        sensors: S.SensorSuite,
        dt: float | None = None,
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
        slip_threshold: float | None = 4.0,
        plausible_speed: float | None = None,
        estimate_wheel_scale: bool | str = False,
        wheel_scale_std: float = 0.03,
        wheel_scale_noise: float = 1e-3,
        estimate_slip_compliance: bool | str = False,
        slip_compliance_std: float = 1.0,
        slip_compliance_noise: float = 0.01,
        wheel_rate_noise: float | str = 0.0,
    ) -> None:
        self._check_inputs(robot, sensors, dt)
        self._check_noise(process_noise, estimate_disturbance, disturbance_noise, disturbance_std, estimate_gyro_bias)
        self.gate, self.gate_kinds, self.max_rejections = check_gating(gate, gate_kinds, max_rejections)
        self._check_wheel_model(estimate_wheel_scale, wheel_scale_std, wheel_scale_noise, estimate_slip_compliance, slip_compliance_std,
                                slip_compliance_noise, wheel_rate_noise, slip_threshold)
        self._drive_limits(plausible_speed)
        self._init_slip_test()
        self.substeps = V.integer("substeps", substeps, minimum=1)
        self.assume_no_latency = V.flag("assume_no_latency", assume_no_latency)
        self.compiled = V.flag("compiled", compiled)
        self._told: set[str] = set()  # recoveries already logged at their level (once per filter)
        self.encoders, self.pose = sensors.get("encoders"), sensors.get("pose")
        # Variance of a wheel rate from two counts, times the span squared (rad^2).
        self._enc_rate_var = 2.0 * self.encoders.angle_variance if self.encoders is not None else 0.0
        self._layout_state()
        self._P0 = self._initial_covariance(P0, "P0")
        self._init_measurements()
        self._build()
        self._rate_est = RateNoiseEstimate()
        self._t0 = 0.0
        self._k: int | None = None
        self._zero_counters()

    def __repr__(self) -> str:
        parts = ["world state", "wheel angles"] + [a for a, on in (("gyro bias", self.estimate_gyro_bias), ("disturbance", self.estimate_disturbance),
                                                                     ("wheel scale", self.estimate_wheel_scale),
                                                                     ("slip compliance", self.estimate_slip_compliance)) if on]
        return f"EKF(nz={self.nz}: {', '.join(parts)}; dt={self.dt:g} s, gate={self.gate}, buffer={self.buffer_steps} steps)"

    # --- the estimator protocol --------------------------------------------------------------

    def reset(self, x0: object, P0: object = None, t0: float = 0.0, wheel_angles: object = None) -> None:
        """Start at world state ``x0`` (6 values; bias and ``d`` zero) with covariance ``P0``
        (``(6, 6)`` or ``(nz, nz)``; None: the constructor's) at ``t0`` (s). The wheel angles
        start at ``wheel_angles`` (rad, what the encoders read at ``t0``; default zero, the
        encoders' own start): a restart in the middle of a run must give them, or the first
        count after it would read as the whole distance driven in one sample."""
        x0 = V.vector("x0", x0, 6, unit="m, m, rad, m/s, m/s, rad/s")
        P = self._P0.copy() if P0 is None else self._initial_covariance(P0, "P0")
        self._t0 = V.finite("t0", t0)
        z = np.zeros(self.nz)
        z[:6] = x0
        if wheel_angles is not None:
            z[self.index["theta"]] = V.vector("wheel_angles", wheel_angles, self.nu, unit="rad")
        self._z, self._P, self._k = z, P, 0
        self._buf: deque[_Step] = deque([_Step(0, None, z, P, [], z, P)], maxlen=self.buffer_steps + 1)
        self._rate_est.reset()
        self._rate_var[0] = self._j2_fixed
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
        #: Recoveries: the belief re-opened after ``max_rejections`` consecutive rejections of a
        #: kind (its next measurement fused past the gate).
        self.forced = 0
        #: Updates in which an encoder count was taken as slip.
        self.slips = 0
        #: Readings dropped as physically implausible, per kind.
        self.implausible: dict[str, int] = {k: 0 for k in self._R}
        self._streak: dict[str, int] = {k: 0 for k in self._R}
        self._last_fused: dict[str, float] = {}
        self._enc_prev: tuple[float, np.ndarray] | None = None
        self._enc_streak = 0
        self._gyro_prev: float | None = None
        self._events: list[str] = []
        self._slips: dict[int, float] = {}

    @property
    def t(self) -> float:
        """Time of the current belief (s)."""
        return self._t0 + (self._k or 0) * self.dt

    @property
    def t0(self) -> float:
        """Time of the last :meth:`reset` (s; 0 before the first): step ``k`` is at ``t0 + k dt``."""
        return self._t0

    @property
    def state(self) -> np.ndarray:
        """The full augmented state ``z`` (a copy, ``nz`` values; see :attr:`index` for its parts)."""
        self._ready()
        return self._z.copy()

    def _ready(self) -> None:
        if self._k is None:
            raise ConfigError("EKF: call reset(x0) first (the filter has no belief yet)")

    @property
    def wheel_scale(self) -> np.ndarray | None:
        """The estimated kinematic scale error of each wheel (``s``: ``+0.02`` counts 2 % more
        radians per metre than the nominal radius gives; ``nu`` values, equal with a common
        scale), or None when not estimated."""
        self._ready()
        if not self.estimate_wheel_scale:
            return None
        return np.broadcast_to(self._z[self.index["scale"]], (self.nu,)).copy()

    @property
    def wheel_rate_noise_estimate(self) -> float:
        """The relative wheel-rate noise the prediction uses now: ``wheel_rate_noise``, or its
        current estimate when adaptive (0: even wheels)."""
        return math.sqrt(float(self._rate_var[0]))

    @property
    def slip_compliance(self) -> np.ndarray | None:
        """The estimated slip compliance of each wheel's contact (``c``, rad/s per N m: the
        encoder counts ``c u_i`` faster than the wheel rolls), or None when not estimated."""
        self._ready()
        if not self.estimate_slip_compliance:
            return None
        return np.broadcast_to(self._z[self.index["compliance"]], (self.nu,)).copy()

    @property
    def covariance(self) -> np.ndarray:
        """The full augmented covariance (a copy, ``(nz, nz)``, units of :attr:`state` squared)."""
        self._ready()
        return self._P.copy()

    @property
    def z(self) -> np.ndarray:
        """The full augmented state (a copy; the same as :attr:`state`)."""
        self._ready()
        return self._z.copy()

    @property
    def P_full(self) -> np.ndarray:
        """The full augmented covariance (a copy; the same as :attr:`covariance`)."""
        self._ready()
        return self._P.copy()

    @property
    def initial_covariance(self) -> np.ndarray:
        """The constructor's initial covariance of the full augmented state (a copy, ``(nz, nz)``):
        what :meth:`reset` starts from without ``P0``, and what a covariance reset restores."""
        return self._P0.copy()

    @property
    def measurement_kinds(self) -> tuple[str, ...]:
        """The kinds of measurement the filter fuses (its suite's), in the suite's order of kinds
        ``"encoders"``, ``"gyro"``, ``"pose"``."""
        return tuple(self._R)

    def measurement_noise(self, kind: str) -> np.ndarray:
        """Covariance ``R`` of one ``kind`` of measurement, in the units of the model's ``y``
        (a copy): ``resolution**2 / 12`` times the identity for the encoders (rad^2), the gyro's
        white-noise variance at its sample period (rad^2/s^2), the pose fix's ``diag(std**2)``."""
        return self._R[self._kind(kind)].copy()

    def measurement_matrix(self, kind: str) -> tuple[np.ndarray, np.ndarray]:
        """``(H, c)`` of one ``kind`` of measurement (copies): its model is affine,
        ``y = H z + c`` (``H`` of shape ``(m, nz)``, ``c`` of ``m`` values)."""
        H, c = self._affine[self._kind(kind)]
        return H.copy(), c.copy()

    def _kind(self, kind: object) -> str:
        if not isinstance(kind, str) or kind not in self._R:
            raise ConfigError.field("kind", V.shown(kind), f"one of the filter's measurement kinds {list(self._R)}")
        return kind

    def predict(self, z: object, P: object, u: object) -> tuple[np.ndarray, np.ndarray]:
        """One prediction step of the belief ``(z, P)`` (``nz`` values, ``(nz, nz)``) under torque
        ``u`` (N m, ``nu`` values): ``(f(z, u), F P F^T + Q)``, what :meth:`update` does before it
        fuses. The filter's own belief is not changed."""
        z, P = self._belief(z, P)
        u = self._torque(u)
        zp, Pp, *_ = self._kernel(True, (), build=True)(z, P, u, (), ())
        return zp, Pp

    def fuse(self, z: object, P: object, kind: str, y: object) -> tuple[np.ndarray, np.ndarray, float]:
        """The belief ``(z, P)`` after fusing one measurement ``y`` of ``kind``, in the model's
        units (wheel angles in rad for the encoders, not counts; rad/s; m, m, rad), with the
        filter's noise ``R`` and Joseph-form update, ungated: ``(z_post, P_post, NIS)``. The
        filter's own belief is not changed."""
        z, P = self._belief(z, P)
        kind = self._kind(kind)
        y = V.vector(f"y ({kind})", y, self._R[kind].shape[0])
        if self._ysize(kind) > y.size:
            y = np.append(y, _INF)
        _, _, zf, Pf, q = self._kernel(False, (kind,), build=True)(z, P, None, (y,), (_INF,))
        return zf, Pf, q[0]

    def _belief(self, z: object, P: object) -> tuple[np.ndarray, np.ndarray]:
        nz = self.nz
        z = V.vector("z", z, nz)
        try:
            a = np.asarray(P, dtype=float)
        except (TypeError, ValueError):
            a = None
        if a is None or a.shape != (nz, nz) or not all_finite(a):
            raise ConfigError.field("P", V.shown(P), f"a finite ({nz}, {nz}) covariance matrix")
        return z, a

    def _torque(self, u: object) -> np.ndarray:
        """``u`` as ``nu`` finite floats (a copy): the short path for a float array, the full
        check otherwise."""
        if type(u) is np.ndarray and u.dtype is _F64 and u.shape == (self.nu,) and all_finite(u):
            return u.copy()
        return V.vector("u", u, self.nu, unit="N m")

    def update(self, measurements: Sequence[S.Measurement], u: object) -> Estimate:
        """Advance by ``dt`` under torque ``u`` (N m, ``nu`` values; None: no time passes), then
        fuse ``measurements`` (late ones at the step they were taken, see the class Notes)."""
        if self._k is None:
            raise ConfigError("EKF.update: call reset(x0) first")
        if u is not None:
            u = self._torque(u)
        t_next = self._t0 + self._k * self.dt + (self.dt if u is not None else 0.0)
        ms = check_measurements(measurements, self.sensors, self.nu, t_next, self.dt)
        self._events = []
        # Each reading converted once; the implausible ones dropped (and counted).
        ready = [(m, p) for m in ms for p in (self._prepared(m),) if self._plausible(m, p[1], t_next)] if ms else []
        gyro_now = next(((float(m.t_taken), float(p[1][0])) for m, p in ready if p[0] == "gyro"), None)
        if u is not None:
            self._k += 1
            self._buf.append(_Step(self._k, u, None, None))  # its prior and posterior: below
        k, first = self._k, self._buf[0].k
        groups: dict[int, list] = {}
        for m, prep in ready:
            j = k if self.assume_no_latency else min(k, int(round((m.t_taken - self._t0) / self.dt)))
            if j < first:
                self.dropped += 1
                log.warning("EKF: a %s measurement taken at %.4g s is older than the buffer (%d steps); dropped", m.kind, m.t_taken, self.buffer_steps)
                continue
            g = groups.get(j)
            if g is None:
                g = groups[j] = []
            g.append(self._with_slip_bound(prep, m, gyro_now) if prep[0] == "encoders" else prep)
        nis: list[tuple[str, float, int]] = []
        rejected: list[str] = []
        start = min(groups) if groups else k
        if start == k:
            if u is not None or groups:
                self._z, self._P = self._step(self._z, self._P, u, self._buf[-1], groups.get(k, ()), nis, rejected)
        else:
            # Roll back to the step the oldest new measurement was taken at: from its posterior
            # (its prior with its stored measurements fused, as they were), fuse the new ones
            # there, then re-propagate with the stored torques and measurements.
            steps = list(self._buf)[start - first :]
            st = steps[0]
            z, P = self._step(st.z_post, st.P_post, None, st, groups[start], nis, rejected, refuse=False)
            for st in steps[1:]:
                z, P = self._step(z, P, st.u, st, groups.get(st.k, ()), nis, rejected)
            self._z, self._P = z, P
        self._after_update()
        self._check_covariance()
        return self._estimate(tuple(nis), tuple(rejected))

    # --- internals ---------------------------------------------------------------------------
    def kinematic_residual(self, rates: np.ndarray, rate_var: np.ndarray, yaw_rate: float | None = None, yaw_var: float = 0.0):
        """What no body twist explains in the wheel rates ``rates`` (rad/s, ``nu`` values, of
        variances ``rate_var``) and the gyro's yaw rate (rad/s, bias removed; None: none):
        ``(v, Sv, Cw)``, the residual ``v = C^T [rates, yaw_rate]`` on a basis ``C`` of the left
        null space of the twist rows (as the slip test), its covariance and ``C``'s wheel rows.
        Empty when the reading has no redundancy (three wheels, no gyro)."""
        n = self.nu
        C = self._slip_null[yaw_rate is not None]
        Cw = C[:n]
        v = Cw.T @ rates
        Sv = (Cw.T * rate_var) @ Cw
        if yaw_rate is not None:
            cg = C[n]
            v = v + cg * yaw_rate
            Sv = Sv + np.outer(cg, cg) * yaw_var
        return v, Sv, Cw

    def _prepared(self, m: S.Measurement) -> tuple[str, np.ndarray]:
        """A checked measurement in the model's units (the encoders' mid-bin angles, as
        :meth:`omnictrl.sensors.Encoders.angles` computes them)."""
        v = m.value
        if m.kind == "encoders":
            v = np.asarray(v)
            return "encoders", ((v if v.dtype is _I64 else v.astype(np.int64)) + 0.5) * self._resolution
        if type(v) is np.ndarray and v.dtype is _F64 and v.ndim == 1:
            return m.kind, v
        return m.kind, np.asarray(v, dtype=float).reshape(-1)

    def _step(self, z, P, u, step: _Step, new: Sequence, nis: list, rejected: list, *, refuse: bool = True):
        """Step ``step.k`` from ``(z, P)``, the posterior of the step before (or, with
        ``refuse=False``, this step's own): predict (unless ``u`` is None; the prior is stored
        in ``step``), re-fuse the measurements ``step`` holds (if ``refuse``), fuse and gate the
        ``new`` ones (stored in ``step`` when accepted). Stores and returns the posterior."""
        old = step.meas if refuse else ()
        kinds = [m[0] for m in old]
        ys = [m[1] for m in old]
        gates = self._thr
        if not any(m[0] in gates for m in new):
            # The usual case, nothing to gate: one call.
            for kind, y in new:
                kinds.append(kind)
                ys.append(y)
            self._slips = {}
            zp, Pp, z, P, q = self._run(z, P, u, tuple(kinds), ys, [_INF] * len(kinds))
            if u is not None:
                step.z, step.P = zp, Pp
            for i in range(len(old), len(kinds)):
                nis.append((kinds[i], q[i], self._R[kinds[i]].shape[0]))
                if self._slips.get(i, 0) > 0:
                    self._events.append("slip")
                if kinds[i] == "encoders":
                    self._note_encoders(q[i], ys[i])
            step.meas.extend(new)
            self.fused += len(new)
        else:
            z, P = self._step_gated(z, P, u, step, kinds, ys, new, nis, rejected)
        step.z_post, step.P_post = z, P
        return z, P

    def _step_gated(self, z, P, u, step: _Step, kinds: list, ys: list, new: Sequence, nis: list, rejected: list):
        """:meth:`_step` with new measurements to gate (``kinds``, ``ys``: the stored ones).

        A gated kind rejected ``max_rejections`` times in a row is *recovered*: before its next
        measurement the belief is re-opened where that measurement says it is wrong (the
        pose and heading variances raised by the innovation squared, the velocity variances by
        the drift over the time since the last accepted one, explained as a velocity error),
        and the measurement is fused past the gate. A filter that has drifted (a bad start,
        a slip the encoders hid) thereby re-converges on the absolute sensor instead of
        rejecting it for ever (gate lock-out); a lone outlier never reaches the streak."""
        gates = self._thr
        nold = len(kinds)
        thr = [_INF] * nold
        todo = list(new)
        while True:
            chunk: list[str] = []
            recover = False
            # A gated kind met twice among the new measurements: its second gate depends on the
            # first's outcome (the rejection streak), so it goes to the next call. So does a
            # recovery, which re-opens the belief that the measurements before it left.
            while todo and not (todo[0][0] in gates and todo[0][0] in chunk):
                kind, y = todo[0]
                t = _INF
                if kind in gates:
                    if self._streak[kind] < self.max_rejections:
                        t = gates[kind]
                    elif chunk:
                        break
                    else:
                        recover = True
                todo.pop(0)
                chunk.append(kind)
                kinds.append(kind)
                ys.append(y)
                thr.append(t)
                if recover:
                    break
            if recover:
                z, P = self._reopen(z, P, kinds[-1], ys[-1])
            self._slips = {}
            zp, Pp, z, P, q = self._run(z, P, u, tuple(kinds), ys, thr)
            if u is not None:
                step.z, step.P = zp, Pp
            for i in range(nold, len(kinds)):
                kind, qi = kinds[i], q[i]
                nis.append((kind, qi, self._R[kind].shape[0]))
                if self._slips.get(i, 0) > 0:
                    self._events.append("slip")
                if qi > thr[i]:
                    rejected.append(kind)
                    self.rejected[kind] += 1
                    self._streak[kind] += 1
                else:
                    step.meas.append((kind, ys[i]))
                    self.fused += 1
                    self._streak[kind] = 0
                    self._last_fused[kind] = self.t
            if not todo:
                return z, P
            u, kinds, ys, thr, nold = None, [], [], [], 0

    def _check_covariance(self) -> None:
        if all_finite(self._z) and is_pd(self._P):
            return
        self.covariance_resets += 1
        log.warning("EKF: the covariance stopped being positive definite at t = %.4g s; reset to its initial value (%d so far)", self.t, self.covariance_resets)
        if not np.all(np.isfinite(self._z)):
            self._z = self._buf[0].z.copy() if np.all(np.isfinite(self._buf[0].z)) else np.zeros(self.nz)
        self._P = self._P0.copy()
        self._buf = deque([_Step(self._k, None, self._z, self._P, [], self._z, self._P)], maxlen=self.buffer_steps + 1)

    def _estimate(self, nis: tuple, rejected: tuple) -> Estimate:
        z = self._z
        return Estimate(
            t=self._t0 + self._k * self.dt,
            x=z[:6].copy(),
            P=self._P[:6, :6].copy(),
            d=z[self.index["d"]].copy() if self.estimate_disturbance else None,
            gyro_bias=z.item(self.index["bias"].start) if self.estimate_gyro_bias else None,
            nis=nis,
            rejected=rejected,
            events=tuple(self._events),
        )
