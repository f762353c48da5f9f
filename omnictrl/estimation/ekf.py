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

import casadi as ca
import numpy as np
from scipy.linalg.lapack import dpotrf
from scipy.stats import chi2

from .. import sensors as S
from .. import validation as V
from ..errors import ConfigError
from ..model import OmniRobot
from .base import Estimate

__all__ = ["EKF", "RateNoiseEstimate", "check_measurements", "wrap_angle"]

log = logging.getLogger(__name__)

#: Default standard deviations of the initial world state (m, m, rad, m/s, m/s, rad/s).
_STD0 = np.array([0.01, 0.01, 0.01, 0.01, 0.01, 0.01])

#: Sizes of the measurement kinds other than the encoders (whose size is the wheel count).
_SIZES = {"gyro": 1, "pose": 3}

#: Step Functions a filter builds on demand, at most (beyond, a step is split into the
#: prediction and one fusion per measurement, which are always there).
_MAX_KERNELS = 32

_INF = math.inf

#: Memory (s) of the adaptive wheel-rate noise's averages, and its cap (relative).
_RATE_MEMORY = 1.0
_RATE_CAP = 0.1


class RateNoiseEstimate:
    """The adaptive wheel-rate noise (``wheel_rate_noise="adaptive"`` of the EKF and the MHE):
    the relative variance ``j2`` of a white error of each wheel's rate, from the kinematic
    residual of the encoder readings.

    The residual ``v`` of one reading (what no body twist and the gyro explain,
    :meth:`EKF.kinematic_residual`) has the expected square ``tr(Sv)``, of which
    ``j2 * sum_i rates_i^2 |C_i|^2`` is the rate noise; ``j2`` is the ratio of their moments,
    each averaged over the last ``memory`` seconds, and capped at ``cap`` squared. The
    residual leaves out the dynamics, so an estimator whose own velocity is off does not read
    its error as noise."""

    __slots__ = ("memory", "cap", "num", "den")

    def __init__(self, memory: float = _RATE_MEMORY, cap: float = _RATE_CAP) -> None:
        self.memory, self.cap = float(memory), float(cap)
        self.num = self.den = 0.0

    def reset(self) -> None:
        self.num = self.den = 0.0

    def update(self, v: np.ndarray, Sv: np.ndarray, Cw: np.ndarray, rates: np.ndarray, j2: float, span: float) -> float:
        """Fold one reading in (``Sv`` computed with the level ``j2`` in use, ``span`` its
        time span in s); returns the new ``j2``."""
        w = float(np.sum(rates**2 * np.sum(Cw * Cw, axis=1)))
        num = float(v @ v) - (float(np.trace(Sv)) - j2 * w)
        a = min(1.0, span / self.memory)
        self.num += a * (num - self.num)
        self.den += a * (w - self.den)
        return min(max(self.num / self.den, 0.0), self.cap**2) if self.den > 0.0 else 0.0
_F64, _I64 = np.dtype(np.float64), np.dtype(np.int64)


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """``a`` wrapped into (-pi, pi] (rad)."""
    return math.pi - np.mod(math.pi - a, 2.0 * math.pi)


def _wrap_sx(a: ca.SX) -> ca.SX:
    """:func:`wrap_angle` in CasADi, operation for operation: numpy's float ``mod`` is C's
    ``fmod`` moved into ``[0, 2 pi)`` when negative."""
    two_pi = 2.0 * math.pi
    m = ca.fmod(math.pi - a, two_pi)
    return math.pi - ca.if_else(m < 0, m + two_pi, m)


def _state_kind(name: str, value: object) -> str | bool:
    """An ``estimate_*`` option of an augmented state: False (none), True (``"common"``),
    ``"common"`` or ``"per-wheel"``; anything else is a one-line ConfigError naming them all."""
    if value is False or value is True:
        return "common" if value else False
    if isinstance(value, str) and value in ("common", "per-wheel"):
        return value
    raise ConfigError.field(name, V.shown(value), "False, True (= 'common'), 'common' or 'per-wheel'")


def _finite(a: np.ndarray) -> bool:
    """Whether every entry of the small array ``a`` is finite (faster than numpy's ufuncs on a
    few values)."""
    return all(map(math.isfinite, a.ravel().tolist()))


def check_measurements(measurements: object, suite: S.SensorSuite, n: int, t_now: float, dt: float) -> list[S.Measurement]:
    """The measurements of one update, checked: each a :class:`~omnictrl.sensors.Measurement`
    of a kind the suite has, of the right size, finite, and not taken after ``t_now`` (s).

    Raises a one-line ConfigError naming the offending measurement otherwise. It runs at every
    update of an estimator, so the common case (a list of float or integer arrays, float
    times) takes the short path of each check.
    """
    if type(measurements) is not list and (
        isinstance(measurements, (S.Measurement, str, bytes)) or not isinstance(measurements, Sequence)
    ):
        raise ConfigError.field("measurements", V.shown(measurements), "a list of Measurement (what SensorSuite.poll returns)")
    if not measurements:
        return []
    have = [s.kind for s in suite.sensors]
    limit = t_now + 1e-6 * dt
    for i, m in enumerate(measurements):
        if not isinstance(m, S.Measurement):
            raise ConfigError.field(f"measurements[{i}]", V.shown(m), "a Measurement")
        kind = m.kind
        if kind not in have:
            raise ConfigError.field(f"measurements[{i}].kind", kind, f"one of the suite's kinds {have}")
        a = m.value
        if type(a) is not np.ndarray:
            a = np.asarray(a)
        if kind == "encoders":
            if a.dtype.kind not in "iu" or a.shape != (n,):
                raise ConfigError.field(f"measurements[{i}].value ({kind})", V.shown(m.value), f"{n} integer encoder counts")
        else:
            size = _SIZES[kind]
            if a.dtype.kind not in "iuf" or a.size != size or a.ndim > 1 or not _finite(a):
                units = "rad/s" if kind == "gyro" else "m, m, rad"
                raise ConfigError.field(f"measurements[{i}].value ({kind})", V.shown(m.value), f"{size} finite numbers ({units})")
        t = m.t_taken
        if type(t) is not float:
            t = V.real(f"measurements[{i}].t_taken", t)
        if not math.isfinite(t):
            raise ConfigError.field(f"measurements[{i}].t_taken", m.t_taken, "a finite time (s)")
        if t > limit:
            raise ConfigError.field(f"measurements[{i}].t_taken ({kind})", t, f"at or before the estimator's time {t_now:.6g} s (not from the future)")
    return list(measurements)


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


def _mirrored(A: ca.SX) -> ca.SX:
    """The symmetric matrix with ``A``'s upper triangle (dense): ``A``'s lower triangle is
    never evaluated, which halves the cost of a symmetric product."""
    n = A.shape[0]
    return ca.densify(ca.reshape(ca.vertcat(*[A[min(i, j), max(i, j)] for j in range(n) for i in range(n)]), n, n))


def _left_null(rows: np.ndarray) -> np.ndarray:
    """An orthonormal basis (columns) of the vectors ``c`` with ``c^T rows = 0``."""
    u, sv, _ = np.linalg.svd(rows, full_matrices=True)
    rank = int(np.sum(sv > 1e-12 * max(sv.max(), 1.0)))
    return u[:, rank:]


class _Kernel:
    """A step Function bound to numpy buffers: one input vector ``[z, P, u, y, thresholds]``
    and one output vector ``[z_prior, P_prior, z, P, nis]`` (no DM conversion on the way in or
    out, which is most of the cost of a Python call of a Function this size).

    ``P`` goes in in C order (the Function reads it transposed and transposes it back), ``u``
    only if the Function predicts, the thresholds only for its gated measurements; the prior
    comes out only if it predicts, the posterior and the NIS only if it fuses.
    """

    __slots__ = ("fn", "predict", "n", "gated", "slips", "_buffer", "_eval", "_in", "_out", "_nz", "_slices", "_zv", "_Pv", "_uv", "_yv", "_tv", "_rate", "_nu")

    def __init__(self, fn: ca.Function, predict: bool, nz: int, nu: int, sizes: Sequence[int], gated: Sequence[int], slips: Sequence[int] = (),
                 rate: np.ndarray | None = None) -> None:
        self.fn, self.predict, self.n, self.gated, self._nz = fn, predict, len(sizes), tuple(gated), nz
        # The wheel-rate noise variance (one value the filter updates), read after ``u`` when it predicts.
        self._rate = rate if predict else None
        self._nu = nu
        nu = nu + (1 if self._rate is not None else 0)
        #: Positions of the measurements (encoders) whose slipping-wheel count follows the NIS.
        self.slips = tuple(slips)
        nn = nz * nz
        self._in = np.zeros(fn.nnz_in(0))
        self._out = np.zeros(fn.nnz_out(0))
        self._buffer, self._eval = fn.buffer()
        self._buffer.set_arg(0, memoryview(self._in))
        self._buffer.set_res(0, memoryview(self._out))
        # Views of the input vector, written in place (slice assignment is the cheapest copy).
        self._zv, self._Pv = self._in[:nz], self._in[nz : nz + nn].reshape(nz, nz)
        o = nz + nn
        self._uv = self._in[o : o + nu] if predict else None
        o += nu if predict else 0
        self._yv = []
        for size in sizes:
            self._yv.append(self._in[o : o + size])
            o += size
        self._tv = self._in[o:]
        o, sl = 0, []
        for size in ([nz, nn] if predict else []) + ([nz, nn, len(sizes) + len(self.slips)] if sizes else []):
            sl.append(slice(o, o + size))
            o += size
        self._slices = sl

    def __call__(self, z: np.ndarray, P: np.ndarray, u: np.ndarray | None, ys: Sequence[np.ndarray], thr: Sequence[float]):
        """``(z_prior, P_prior, z, P, nis)`` of the step: views of one fresh array (the prior
        is the input when the Function does not predict, the posterior the prior when it fuses
        nothing). ``nis`` lists the NIS of each measurement, then the number of slipping
        wheels of each encoder reading (:attr:`slips`)."""
        nz = self._nz
        self._zv[:] = z
        self._Pv[:] = P
        if self.predict:
            if self._rate is None:
                self._uv[:] = u
            else:
                self._uv[: self._nu] = u
                self._uv[self._nu] = self._rate[0]
        for v, y in zip(self._yv, ys):
            v[:] = y
        if self.gated:
            self._tv[:] = [thr[i] for i in self.gated]
        self._eval()
        out = self._out.copy()
        sl = self._slices
        if self.predict:
            zp, Pp = out[sl[0]], out[sl[1]].reshape(nz, nz)
            sl = sl[2:]
        else:
            zp, Pp = z, P
        if not self.n:
            return zp, Pp, zp, Pp, ()
        return zp, Pp, out[sl[0]], out[sl[1]].reshape(nz, nz), out[sl[2]].tolist()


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
        if not isinstance(robot, OmniRobot):
            raise ConfigError.field("robot", type(robot).__name__, "an OmniRobot")
        if not isinstance(sensors, S.SensorSuite):
            raise ConfigError.field("sensors", V.shown(sensors), "a SensorSuite (omnictrl.sensors)")
        self.robot, self.sensors = robot, sensors
        self.dt = V.positive("dt", dt, unit="s")
        if abs(self.dt - sensors.dt) > 1e-9 * self.dt:
            raise ConfigError.field("dt", self.dt, f"the sensor suite's poll period, {sensors.dt:g} s (one update per poll)")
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
        estimate_wheel_scale = _state_kind("estimate_wheel_scale", estimate_wheel_scale)
        #: ``"common"``, ``"per-wheel"`` or None (no scale state).
        self.wheel_scale_kind = estimate_wheel_scale or None
        self.wheel_scale_std = V.in_range("wheel_scale_std", wheel_scale_std, 0.0, 0.5, lo_open=True, unit="relative")
        self.wheel_scale_noise = V.nonnegative("wheel_scale_noise", wheel_scale_noise, unit="1/sqrt(s)")
        estimate_slip_compliance = _state_kind("estimate_slip_compliance", estimate_slip_compliance)
        #: ``"common"``, ``"per-wheel"`` or None (no slip-compliance state).
        self.slip_compliance_kind = estimate_slip_compliance or None
        self.slip_compliance_std = V.positive("slip_compliance_std", slip_compliance_std, unit="rad/s per N m")
        self.slip_compliance_noise = V.nonnegative("slip_compliance_noise", slip_compliance_noise, unit="rad/s per N m per sqrt(s)")
        if isinstance(wheel_rate_noise, str) and wheel_rate_noise == "adaptive":
            self.wheel_rate_noise: float | str = "adaptive"
            self._j2_fixed = 0.0
        else:
            self.wheel_rate_noise = V.in_range("wheel_rate_noise", wheel_rate_noise, 0.0, 1.0, unit="relative, or 'adaptive'")
            self._j2_fixed = float(self.wheel_rate_noise) ** 2
        self._adaptive = self.wheel_rate_noise == "adaptive"
        self.slip_threshold = None if slip_threshold is None else V.in_range("slip_threshold", slip_threshold, 1.0, 1e3, unit="standard deviations, or None")
        if self._adaptive and (self.slip_threshold is None or (robot.nu <= 3 and self.gyro is None)):
            raise ConfigError.field("wheel_rate_noise", "adaptive", "a number here: the adaptive level comes from the slip test's residual, "
                                    "which needs slip_threshold and a redundant reading (four wheels, or a gyro)")
        om = float(robot.params.limits.omega_max)
        if plausible_speed is None:
            plausible_speed = 10.0 * om if math.isfinite(om) else 1000.0
        self.plausible_speed = V.positive("plausible_speed", plausible_speed, unit="rad/s")
        # The largest yaw rate wheel speeds of plausible_speed can turn the body at (rad/s).
        r, L = float(robot.params.r), min(w.distance for w in robot.params.wheels)
        self.plausible_yaw_rate = self.plausible_speed * r / L
        # Wheel rates of a body twist [vx, vy, omega] (rad/s; the kinematic slip test).
        self._twist_rows = np.asarray(robot.params.A, dtype=float).T / r
        # Left null spaces of the slip test's rows (wheels; wheels and gyro): what no twist explains.
        self._slip_null = {g: _left_null(np.vstack([self._twist_rows, [[0.0, 0.0, 1.0]]]) if g else self._twist_rows) for g in (False, True)}
        # The one-dof case as floats: the null vector (wheels, then gyro) and the sum of the wheels' squares.
        self._slip_c1 = {g: tuple(float(v) for v in C[:, 0]) if C.shape[1] == 1 else () for g, C in self._slip_null.items()}
        self._slip_c1sq = {g: float(np.sum(C[: robot.nu, 0] ** 2)) if C.shape[1] == 1 else 0.0 for g, C in self._slip_null.items()}
        self._slip_bound1 = float(chi2.ppf(chi2.cdf(self.slip_threshold**2, 1), 1)) if self.slip_threshold is not None else math.inf
        self._slip_chi2: dict[int, float] = {}
        # Body speeds a velocity recovery re-opens the belief by (m/s, rad/s): the drives' own.
        self._recovery_speed = (om if math.isfinite(om) else 25.0) * r
        self._recovery_yaw = self._recovery_speed / L
        self.substeps = V.integer("substeps", substeps, minimum=1)
        self.assume_no_latency = V.flag("assume_no_latency", assume_no_latency)
        self.compiled = V.flag("compiled", compiled)
        self._told: set[str] = set()  # recoveries already logged at their level (once per filter)
        self.encoders, self.pose = sensors.get("encoders"), sensors.get("pose")
        # Variance of a wheel rate from two counts, times the span squared (rad^2).
        self._enc_rate_var = 2.0 * self.encoders.angle_variance if self.encoders is not None else 0.0

        n = self.nu = robot.nu
        nb = 1 if self.estimate_gyro_bias else 0
        nd = n if self.estimate_disturbance else 0
        ns = (n if self.wheel_scale_kind == "per-wheel" else 1) if self.wheel_scale_kind and self.encoders is not None else 0
        self.estimate_wheel_scale = ns > 0
        if not self.estimate_wheel_scale:
            self.wheel_scale_kind = None
        nc = (n if self.slip_compliance_kind == "per-wheel" else 1) if self.slip_compliance_kind and self.encoders is not None else 0
        self.estimate_slip_compliance = nc > 0
        if not self.estimate_slip_compliance:
            self.slip_compliance_kind = None
        self.nz = 6 + n + nb + nd + ns + nc
        #: Slices of the augmented state: "x", "theta", "bias", "d", "scale", "compliance" (the
        #: last four may be empty).
        o = 6 + n + nb + nd
        self.index = {"x": slice(0, 6), "theta": slice(6, 6 + n), "bias": slice(6 + n, 6 + n + nb), "d": slice(6 + n + nb, o),
                      "scale": slice(o, o + ns), "compliance": slice(o + ns, self.nz)}
        self._P0 = self._initial_covariance(P0, "P0")

        lat = max([s.latency for s in sensors.sensors] + [0.0])
        #: Steps of history kept for late measurements (the suite's largest latency, in steps).
        self.buffer_steps = 0 if self.assume_no_latency else int(math.ceil(lat / self.dt - 1e-9)) + 1
        self._R: dict[str, np.ndarray] = {}
        if self.encoders is not None:
            self._R["encoders"] = self.encoders.angle_variance * np.eye(n)
            self._resolution = self.encoders.resolution
        if self.gyro is not None:
            self._R["gyro"] = np.array([[self.gyro.variance(sensors.period("gyro"))]])
        if self.pose is not None:
            self._R["pose"] = np.asarray(self.pose.variance, dtype=float).reshape(3, 3)
        self._thr = {} if self.gate is None else {k: float(chi2.ppf(self.gate, R.shape[0])) for k, R in self._R.items() if k in self.gate_kinds}
        # An encoder NIS beyond this, on readings that fit no slip, is the filter's error (a recovery).
        self._enc_bound = float(chi2.ppf(0.999, n))
        # The kinds read at every poll without latency, in the order a poll returns them: the
        # measurements of a step, after its prediction, in the usual case.
        self._common = tuple(s.kind for s in sensors.sensors if s.latency == 0.0 and sensors.period(s.kind) <= self.dt * (1 + 1e-9))
        self._build()
        self._rate_est = RateNoiseEstimate()
        self._t0 = 0.0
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
        if self.estimate_wheel_scale:
            full[ix["scale"], ix["scale"]] = np.eye(ix["scale"].stop - ix["scale"].start) * self.wheel_scale_std**2
        if self.estimate_slip_compliance:
            full[ix["compliance"], ix["compliance"]] = np.eye(ix["compliance"].stop - ix["compliance"].start) * self.slip_compliance_std**2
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
        """The model Functions and the step Functions' parts, built once."""
        n, nz, ix = self.nu, self.nz, self.index
        z = ca.SX.sym("z", nz)
        u = ca.SX.sym("u", n)
        fd, ws = self.robot.forward_dynamics, self.robot.wheel_speeds
        tau = u + z[ix["d"]] if self.estimate_disturbance else u
        zeros = ca.SX.zeros(nz - 6 - n)
        sc, cc = ix["scale"], ix["compliance"]

        def ode(zz):
            w = ws(zz[:6]) * (1 + zz[sc]) if self.estimate_wheel_scale else ws(zz[:6])
            if self.estimate_slip_compliance:
                w = w + zz[cc] * u  # the commanded torque: c * d would be a product of two estimates
            return ca.vertcat(fd(zz[:6], tau), w, zeros)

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
        if self.estimate_wheel_scale:
            Qc[ix["scale"], ix["scale"]] = np.eye(ix["scale"].stop - ix["scale"].start) * self.wheel_scale_noise**2 * self.dt
        if self.estimate_slip_compliance:
            Qc[ix["compliance"], ix["compliance"]] = np.eye(ix["compliance"].stop - ix["compliance"].start) * self.slip_compliance_noise**2 * self.dt
        # The wheel rates' white error, proportional to the speed (on the angles' diagonal), of
        # relative variance j2 (an input: the adaptive filter updates it).
        j2 = ca.SX.sym("j2")
        Qw = ca.SX(nz, nz)
        th = np.arange(nz)[ix["theta"]]
        for i, v in zip(th, ca.vertsplit(ws(z[:6]))):
            Qw[int(i), int(i)] = j2 * (self.dt * v) ** 2
        on = self.wheel_rate_noise != 0.0 and self.encoders is not None
        self._Qw = ca.Function("ekf_rate_noise", [z, j2], [Qw]) if on else None
        #: The wheel-rate noise's relative variance the prediction uses (the adaptive estimate).
        self._rate_var = np.array([self._j2_fixed])
        #: The process noise covariance of one step, ``Q(z, u) = G sigma^2 G^T + Q_c (+ Q_w(z))``
        #: (see the class and ``wheel_rate_noise``; ``"adaptive"``: Q_w at no rate noise).
        Q = self.process_noise**2 * (G @ G.T) + Qc + (ca.substitute(Qw, j2, self._j2_fixed) if on else 0)
        self.process_covariance = ca.Function("ekf_process_noise", [z, u], [Q], ["z", "u"], ["Q"])
        self._Qc, self._s2 = Qc, self.process_noise**2
        # The step and both Jacobians from one expression graph (sparse F and G), inlined into
        # the step Functions.
        self._model = ca.Function("ekf_model", [z, u], [zn, F, G])

        models = {}
        if self.encoders is not None:
            models["encoders"] = z[ix["theta"]]
        if self.gyro is not None:
            models["gyro"] = z[5] + (z[ix["bias"]] if self.estimate_gyro_bias else 0)
        if self.pose is not None:
            models["pose"] = z[:3]
        #: ``kind -> Function (z) -> (y_pred, H)``: each measurement model with its Jacobian.
        self.measurement_models = {k: ca.Function(f"h_{k}", [z], [e, ca.jacobian(e, z)], ["z"], ["y", "H"]) for k, e in models.items()}
        # A model whose Jacobian does not depend on z is affine, y = H z + c (all of them here).
        self._affine: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for k, e in models.items():
            if not ca.depends_on(ca.jacobian(e, z), z):
                c, H = self.measurement_models[k](np.zeros(nz))
                self._affine[k] = (np.asarray(H, dtype=float), np.asarray(c, dtype=float).ravel())

        self._kernels: dict[tuple[bool, tuple[str, ...]], _Kernel] = {}
        if self.compiled:
            # Compiled at construction (and cached on disk), never in the middle of a run: the
            # usual steps and the pieces any other step is split into.
            keys = [(True, ()), (True, self._common), (False, self._common)] + [(False, (k,)) for k in self._R]
            for key in dict.fromkeys(k for k in keys if k[0] or k[1]):
                self._kernels[key] = self._make_kernel(*key)

    def _ysize(self, kind: str) -> int:
        """Values a ``kind`` measurement takes in a kernel: its own, and for the encoders with
        the slip model one more, the reading's slip bound (see :meth:`_slip_bound`)."""
        return self._R[kind].shape[0] + (1 if kind == "encoders" and self.slip_threshold is not None else 0)

    def _make_kernel(self, predict: bool, kinds: tuple[str, ...]) -> _Kernel:
        """The step Function of one sequence: predict (if ``predict``), then fuse ``kinds`` in
        order, the gated kinds behind ``q > threshold`` (an input: ``inf`` fuses unconditionally)."""
        nz, n, ix = self.nz, self.nu, self.index
        sizes = [self._ysize(k) for k in kinds]
        gated = [i for i, k in enumerate(kinds) if k in self._thr]
        rate = predict and self._Qw is not None
        n_in = nz + nz * nz + (n + (1 if rate else 0) if predict else 0) + sum(sizes) + len(gated)
        w = ca.SX.sym("in", n_in)
        z = w[:nz]
        o = nz + nz * nz
        zc, Pc = z, ca.reshape(w[nz:o], nz, nz).T  # numpy passes P in C order
        outs = []
        if predict:
            u = w[o : o + n]
            o += n
            zn, F, G = self._model(z, u)
            Pn = ca.mtimes(ca.mtimes(F, Pc), F.T) + self._s2 * ca.mtimes(G, G.T) + ca.sparsify(ca.DM(self._Qc))
            if rate:
                Pn = Pn + self._Qw(z, w[o])
                o += 1
            zc, Pc = zn, _mirrored(Pn)
            outs += [zc, ca.vec(Pc)]
        y = w[o : o + sum(sizes)]
        thr = w[o + sum(sizes) :]
        qs, slips, slip_pos = [], [], []
        eye = ca.DM.eye(nz)
        o = 0
        for i, kind in enumerate(kinds):
            m = self._R[kind].shape[0]
            yp, H = self.measurement_models[kind](zc)
            nu = y[o : o + m] - yp
            c = y[o + m] if sizes[i] > m else None  # the encoders' slip bound (inf: no slip)
            o += sizes[i]
            if kind == "pose":
                nu[2] = _wrap_sx(nu[2])
            R = ca.sparsify(ca.DM(self._R[kind]))
            PHt = ca.mtimes(Pc, H.T)
            Sm = ca.mtimes(H, PHt) + R
            Si = 1.0 / Sm if m == 1 else ca.inv(Sm)
            q = ca.bilin(Si, nu, nu)
            if c is not None:
                # Slip: on a reading the kinematic test flagged (c finite), a wheel whose count is
                # further from the rigid model's angle than c standard deviations turned by more
                # than the body moved. Its
                # angle state is re-opened (variance raised until the innovation is exactly at
                # the threshold: a slip increment as process noise), so the count re-anchors
                # that angle and moves the velocities by at most a threshold's worth.
                c2 = c * c
                s_ii = ca.diag(Sm)
                grow = ca.fmax(0.0, nu * nu / c2 - s_ii)
                th = ix["theta"]
                Pc = Pc + ca.diagcat(ca.SX.zeros(th.start, th.start), ca.diag(grow), ca.SX.zeros(nz - th.stop, nz - th.stop))
                PHt = ca.mtimes(Pc, H.T)
                Sm = ca.mtimes(H, PHt) + R
                Si = ca.inv(Sm)
                slips.append(ca.sum1(grow > 0))
                slip_pos.append(i)
            K = ca.mtimes(PHt, Si)
            IKH = eye - ca.mtimes(K, H)
            Pj = _mirrored(ca.mtimes(ca.mtimes(IKH, Pc), IKH.T) + ca.mtimes(ca.mtimes(K, R), K.T))
            zj = zc + ca.mtimes(K, nu)
            if i in gated:
                rejected = q > thr[gated.index(i)]
                zj, Pj = ca.if_else(rejected, zc, zj), ca.if_else(rejected, Pc, Pj)
            zc, Pc = zj, Pj
            qs.append(q)
        if kinds:
            outs += [zc, ca.vec(Pc), ca.vertcat(*qs, *slips)]
        name = "ekf_step_" + ("predict_" if predict else "") + "_".join(kinds)
        # Common subexpressions merged (identical operations: the same values, fewer of them).
        fn = ca.Function(name, [w], [ca.densify(ca.cse(ca.vertcat(*outs)))])
        if self.compiled:
            from ..codegen import compile_function

            fn = compile_function(fn)
        return _Kernel(fn, predict, nz, n, sizes, gated, slip_pos, self._rate_var if rate else None)

    def _kernel(self, predict: bool, kinds: tuple[str, ...], *, build: bool = False) -> _Kernel | None:
        key = (predict, kinds)
        kern = self._kernels.get(key)
        if kern is None and (build or (not self.compiled and len(self._kernels) < _MAX_KERNELS)):
            kern = self._kernels[key] = self._make_kernel(predict, kinds)
        return kern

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
        if a is None or a.shape != (nz, nz) or not _finite(a):
            raise ConfigError.field("P", V.shown(P), f"a finite ({nz}, {nz}) covariance matrix")
        return z, a

    def _torque(self, u: object) -> np.ndarray:
        """``u`` as ``nu`` finite floats (a copy): the short path for a float array, the full
        check otherwise."""
        if type(u) is np.ndarray and u.dtype is _F64 and u.shape == (self.nu,) and _finite(u):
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

    def _plausible(self, m: S.Measurement, y: np.ndarray, t_next: float) -> bool:
        """Whether ``m`` (``y``: its value in the model's units) is a reading a drive can produce
        (see *Plausibility* in the class notes); an implausible one is counted, and an
        implausible encoder count re-anchors its wheels."""
        kind = m.kind
        if kind == "gyro":
            if abs(float(y[0])) <= self.plausible_yaw_rate:
                return True
        elif kind == "encoders":
            th = self.index["theta"]
            # The belief is at the previous step; the reading at most one step and its age later.
            span = max(t_next - self.t, 0.0) + max(t_next - float(m.t_taken), 0.0) + self.dt
            d = np.abs(y - self._z[th])
            lim = self.plausible_speed * span + 10.0 * self._resolution
            if d.max() <= lim:
                return True
            bad = d > lim
            z, P = self._z.copy(), self._P.copy()
            idx = np.arange(th.start, th.stop)[bad]
            z[idx] = y[bad]
            self._enc_prev = None
            P[idx, :] = 0.0
            P[:, idx] = 0.0
            P[idx, idx] = self.encoders.angle_variance
            self._z, self._P = z, P
            last = self._buf[-1]
            last.z_post, last.P_post = z, P
        else:
            return True
        self.implausible[kind] += 1
        self._events.append(f"implausible {kind}")
        log.debug("EKF: an implausible %s reading at %.4g s was dropped", kind, float(m.t_taken))
        return False

    def _note_encoders(self, q: float, y: np.ndarray) -> None:
        """Track the run of encoder readings that fit no slip yet are far from the belief (NIS
        beyond the 99.9 % quantile): the filter's velocity, not the floor, is then wrong."""
        slip_free = self.slip_threshold is None or not math.isfinite(float(y[-1])) or y.size == self.nu
        if slip_free and q > self._enc_bound:
            self._enc_streak += 1
        else:
            self._enc_streak = 0

    def _after_update(self) -> None:
        """Count this update's slip (an update with a slipping wheel counts once). Then a
        *velocity recovery* when the filter, not the floor, is wrong: ``max_rejections``
        slip-free encoder readings in a row far from the belief, or a wheel scale estimate
        beyond three prior standard deviations (a rim that far off is a velocity error the scale
        absorbed). The velocities are re-opened by the drives' own speed, the scales reset
        to their prior and the slip compliances' variances re-opened to theirs, so the next
        readings put the velocity where the encoders say."""
        if "slip" in self._events:
            self.slips += 1
        z = self._z
        wild = None
        if self.estimate_wheel_scale:
            sc = np.arange(self.nz)[self.index["scale"]]
            wild = sc[np.abs(z[sc]) > 3.0 * self.wheel_scale_std]
        if self._enc_streak < self.max_rejections and (wild is None or wild.size == 0):
            return
        why = "a wheel scale beyond 3 prior standard deviations" if wild is not None and wild.size else f"{self.max_rejections} slip-free encoder readings in a row far from the belief"
        self._enc_streak = 0
        self.forced += 1
        self._events.append("recovery")
        # Once per filter (not per reset): a start-up slip re-opens the velocities routinely.
        (log.info if "velocity" not in self._told else log.debug)(
            "EKF: %s at t = %.4g s; re-opening the velocities (counted in forced and as a 'recovery' event)", why, self.t,
        )
        self._told.add("velocity")
        P = self._P.copy()
        if wild is not None and wild.size:
            z = z.copy()
            z[wild] = 0.0
            P[wild, :] = 0.0
            P[:, wild] = 0.0
            self._z = z
        P[3, 3] += self._recovery_speed**2
        P[4, 4] += self._recovery_speed**2
        P[5, 5] += self._recovery_yaw**2
        if self.estimate_wheel_scale:
            sc = np.arange(self.nz)[self.index["scale"]]
            P[sc, sc] = np.maximum(P[sc, sc], self.wheel_scale_std**2)
        if self.estimate_slip_compliance:
            cc = np.arange(self.nz)[self.index["compliance"]]
            P[cc, cc] = np.maximum(P[cc, cc], self.slip_compliance_std**2)
        self._P = P
        last = self._buf[-1]
        last.z_post, last.P_post = self._z, P

    # --- internals ---------------------------------------------------------------------------

    def _with_slip_bound(self, prepared: tuple[str, np.ndarray], m: S.Measurement, gyro_now: tuple[float, float] | None) -> tuple[str, np.ndarray]:
        """An encoder reading with its slip bound appended (the kinematic test of *Slip*): the
        ``slip_threshold`` when its wheel rates and the gyro (``gyro_now``: the update's
        reading, time and value) are no one body twist, ``inf`` (no slip) when they are or the
        test cannot be made."""
        kind, y = prepared
        if self.slip_threshold is None:
            return prepared
        n = self.nu
        out = np.empty(n + 1)
        out[:n] = y
        t = float(m.t_taken)
        g_now = gyro_now[1] if gyro_now is not None and abs(gyro_now[0] - t) <= 0.5 * self.dt else None
        prev, g_prev = self._enc_prev, self._gyro_prev
        self._enc_prev, self._gyro_prev = (t, y), g_now
        if n <= 3 and self.gyro is None:
            out[n] = self.slip_threshold  # no redundancy: the innovation alone
            return kind, out
        out[n] = _INF
        if prev is None or not 0.0 < t - prev[0] <= 3.0 * self.dt:
            return kind, out
        span = t - prev[0]
        C = self._slip_null[g_now is not None]
        dof = C.shape[1]
        if dof <= 0:
            return kind, out
        if dof == 1 and not self.estimate_wheel_scale and not self.estimate_slip_compliance and not self.wheel_rate_noise:
            # The common case (three wheels and a gyro) in plain floats: a few microseconds.
            c = self._slip_c1[g_now is not None]
            v = sum(ci * (a - b) for ci, a, b in zip(c, y.tolist(), prev[1].tolist())) / span
            Sv = self._slip_c1sq[g_now is not None] * self._enc_rate_var / (span * span)
            if g_now is not None:
                ib = self.index["bias"].start
                b, vb = (float(self._z[ib]), float(self._P[ib, ib])) if self.estimate_gyro_bias else (0.0, 0.0)
                rg = float(self._R["gyro"][0, 0])
                g, vg = (g_now, rg) if g_prev is None else (0.5 * (g_now + g_prev), 0.5 * rg)
                v += c[n] * (g - b)
                Sv += c[n] * c[n] * (vg + vb)
            if v * v / Sv > self._slip_bound1:
                out[n] = self.slip_threshold
            return kind, out
        rates = (y - prev[1]) / span
        var = np.full(n, self._enc_rate_var / (span * span))
        if self.estimate_slip_compliance:
            # What the contacts' creep adds to the rates under the step's torque.
            u_last = self._buf[-1].u
            if u_last is not None:
                cc = self.index["compliance"]
                rates = rates - self._z[cc] * u_last
                var = var + u_last**2 * np.diag(self._P)[cc]
        if self.estimate_wheel_scale:
            sc = self.index["scale"]
            rates = rates / (1.0 + self._z[sc])
            var = var + rates**2 * np.diag(self._P)[sc]
        j2 = float(self._rate_var[0])
        if j2:
            var = var + j2 * rates**2
        # The weighted least-squares residual of [rates, gyro] = rows @ twist: with C a basis of
        # the left null space of the rows, chi2 = v^T (C^T diag(var) C)^-1 v, v = C^T [rates,
        # gyro] (exact, and no least-squares solve per reading).
        yaw, yaw_var = None, 0.0
        if g_now is not None:
            ib = self.index["bias"]
            b, vb = (float(self._z[ib.start]), float(self._P[ib.start, ib.start])) if self.estimate_gyro_bias else (0.0, 0.0)
            rg = self._R["gyro"][0, 0]
            g, vg = (g_now, rg) if g_prev is None else (0.5 * (g_now + g_prev), 0.5 * rg)
            yaw, yaw_var = g - b, vg + vb
        v, Sv, Cw = self.kinematic_residual(rates, var, yaw, yaw_var)
        q = float(v[0] * v[0] / Sv[0, 0]) if dof == 1 else float(v @ np.linalg.solve(Sv, v))
        if self._adaptive:
            self._adapt_rate_noise(v, Sv, Cw, rates, j2, span)
        bound = self._slip_chi2.get(dof)
        if bound is None:
            bound = self._slip_chi2[dof] = float(chi2.ppf(chi2.cdf(self.slip_threshold**2, 1), dof))
        if q > bound:
            out[n] = self.slip_threshold
        return kind, out

    def _adapt_rate_noise(self, v: np.ndarray, Sv: np.ndarray, Cw: np.ndarray, rates: np.ndarray, j2: float, span: float) -> None:
        """One reading's update of the adaptive wheel-rate noise (see :class:`RateNoiseEstimate`)."""
        self._rate_var[0] = self._rate_est.update(v, Sv, Cw, rates, j2, span)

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

    def _reopen(self, z: np.ndarray, P: np.ndarray, kind: str, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The belief ``(z, P)`` re-opened for a recovery on a ``kind`` measurement ``y`` (see
        :meth:`_step_gated`); counted in :attr:`forced` and as a ``"recovery"`` event."""
        self.forced += 1
        self._events.append("recovery")
        (log.warning if kind not in self._told else log.debug)(
            "EKF: %d %s measurements rejected in a row at t = %.4g s; re-opening the belief and fusing the next one "
            "(counted in forced and as a 'recovery' event; said once per filter)",
            self._streak[kind], kind, self.t,
        )
        self._told.add(kind)
        if kind != "pose":
            return z, P
        nu = np.asarray(y, dtype=float) - z[:3]
        nu[2] = wrap_angle(nu[2])
        gap = max(self.t - self._last_fused.get(kind, self._t0), self.dt)
        P = P.copy()
        grow = np.zeros(self.nz)
        grow[:3] = nu**2
        grow[3:5] = (nu[0] ** 2 + nu[1] ** 2) / gap**2
        grow[5] = nu[2] ** 2 / gap**2
        P[np.diag_indices(self.nz)] += grow
        return z, P

    def _run(self, z, P, u, kinds: tuple[str, ...], ys: list, thr: list):
        """``(z_prior, P_prior, z, P, nis)`` of one step sequence: one Function call, or the
        pieces that are built when there is no Function for the whole sequence. The slipping
        wheels of each encoder reading are added to :attr:`_slips` by position."""
        if u is None and not kinds:
            return z, P, z, P, []
        kern = self._kernels.get((u is not None, kinds)) or self._kernel(u is not None, kinds)
        if kern is not None:
            zp, Pp, z, P, q = kern(z, P, u, ys, thr)
            return zp, Pp, z, P, self._split_slips(q, len(kinds), kern.slips, 0)
        zp, Pp, q, pos, c = z, P, [], 0, self._common
        while u is not None or pos < len(kinds):
            rest = kinds[pos:]
            if c and rest[: len(c)] == c:
                key = (u is not None, c)
            else:
                key = (u is not None, () if u is not None else rest[:1])
            m = len(key[1])
            kern = self._kernel(*key, build=True)
            zp_, Pp_, z, P, qi = kern(z, P, u, ys[pos : pos + m], thr[pos : pos + m])
            if u is not None:
                zp, Pp = zp_, Pp_
            q += self._split_slips(qi, m, kern.slips, pos)
            pos += m
            u = None
        return zp, Pp, z, P, q

    def _split_slips(self, q, m: int, slips: tuple, offset: int) -> list:
        """The first ``m`` values of a kernel's NIS output; the slipping-wheel counts that
        follow are recorded in :attr:`_slips` at the measurements' positions (plus ``offset``)."""
        q = list(q)
        for j, pos in enumerate(slips):
            self._slips[offset + pos] = q[m + j]
        return q[:m]

    def _check_covariance(self) -> None:
        if _finite(self._z) and _is_pd(self._P):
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


def _is_pd(P: np.ndarray) -> bool:
    """Whether the symmetric ``P`` is positive definite: LAPACK's Cholesky factorisation (the
    one ``numpy.linalg.cholesky`` runs, without its per-call overhead) succeeds."""
    return dpotrf(P, lower=1)[1] == 0
