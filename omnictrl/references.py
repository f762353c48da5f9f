"""Desired trajectories with exact pose, velocity and acceleration at any time.

Every reference implements one protocol, :class:`Reference`: ``ref.evaluate(t)`` returns
``(q, qd, qdd)`` in the world frame (m, rad; m/s, rad/s; m/s^2, rad/s^2), vectorised over an
array of times. Inverse dynamics, planning, the MPC and the velocity loop all consume these
objects; a simulated or planned :class:`~omnictrl.trajectory.Trajectory` becomes one through
:class:`TrajectoryReference`.

Outside its time span a finite reference is extrapolated at constant velocity from its end
(zero acceleration); a reference that ends at rest therefore holds its end pose.
Periodic ones (circle, lemniscate) simply continue.

Options are keyword-only (``Lemniscate(amplitude=1.0, period=20.0)``); only a reference's
defining data (poses, waypoints and times, a line's duration) may be given by position.
"""

from __future__ import annotations

import functools
import inspect
import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from enum import Enum
from typing import NamedTuple

import numpy as np

from .errors import ConfigError
from .trajectory import Trajectory
from .validation import finite, flag, in_range, positive, sample_count, shown, vector

__all__ = [
    "RefSample",
    "Reference",
    "Hold",
    "Line",
    "TimingLaw",
    "Circle",
    "Lemniscate",
    "PointToPoint",
    "Spline",
    "ConstantAcceleration",
    "TrajectoryReference",
]


class RefSample(NamedTuple):
    """Pose, velocity and acceleration, each shape (3,) or (K, 3)."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


class Reference(ABC):
    """The protocol of every desired trajectory.

    Attributes
    ----------
    name : str
        Label for files and plots.
    duration : float
        Natural length (s): the motion's duration, or one period of a periodic reference.
    """

    name: str = "reference"
    duration: float = 0.0

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if "__init__" in cls.__dict__:
            cls.__init__ = _keyword_only_options(cls.__init__, cls.__name__)

    @abstractmethod
    def _evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q, qd, qdd)``, each (K, 3), for a 1-D float array ``t``."""

    def evaluate(self, t: float | np.ndarray) -> RefSample:
        """Pose, velocity and acceleration at time(s) ``t`` (s).

        Returns shape (3,) arrays for a scalar ``t``, (K, 3) arrays for an array of K times.
        """
        ta = np.asarray(t)
        if ta.dtype.kind not in "iuf":
            raise ConfigError.field("t", shown(t), "a time or a 1-D array of times (s)")
        ta = ta.astype(float)
        if ta.ndim > 1:
            raise ConfigError.field("t", f"shape {ta.shape}", "a scalar or a 1-D array of times")
        if not np.all(np.isfinite(ta)):
            raise ConfigError.field("t", "non-finite times", "finite")
        q, qd, qdd = self._evaluate(np.atleast_1d(ta))
        if ta.ndim == 0:
            return RefSample(q[0], qd[0], qdd[0])
        return RefSample(q, qd, qdd)

    def state(self, t: float | np.ndarray) -> np.ndarray:
        """The reference state ``[q, qd]``, shape (6,) or (K, 6)."""
        s = self.evaluate(t)
        return np.concatenate([s.q, s.qd], axis=-1)

    def grid(self, dt: float, T: float | None = None) -> np.ndarray:
        """Sample times ``0, dt, ..., T`` (``T`` defaults to :attr:`duration`)."""
        dt = positive("dt", dt)
        T = self.duration if T is None else positive("T", T)
        sample_count(f"{type(self).__name__}.grid(dt, T)", T, dt)
        K = int(round(T / dt))
        if K < 1:
            raise ConfigError.field("T", T, f"at least one step dt = {dt}")
        return np.arange(K + 1) * dt

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, duration={self.duration:g})"


def _keyword_only_options(init, cls_name: str):
    """``init`` refusing extra positional arguments with a message that names the keyword-only
    options (Python's own "takes 1 positional argument but 3 were given" does not)."""
    params = list(inspect.signature(init).parameters.values())[1:]
    if any(p.kind is p.VAR_POSITIONAL for p in params):
        return init
    positional = [p.name for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    options = [p.name for p in params if p.kind is p.KEYWORD_ONLY]

    @functools.wraps(init)
    def checked(self, *args, **kwargs):
        if len(args) > len(positional):
            takes = f"takes {len(positional)} positional argument{'s' if len(positional) != 1 else ''}"
            takes += f" ({', '.join(positional)})" if positional else ""
            example = ", ".join(f"{o}=..." for o in options[:2])
            raise TypeError(
                f"{cls_name}() {takes} but {len(args)} were given: its options "
                f"{', '.join(options)} are keyword-only, e.g. {cls_name}({'..., ' if positional else ''}{example})"
            )
        init(self, *args, **kwargs)

    return checked


def _numbers(name: str, value: object, allowed: str) -> np.ndarray:
    """A float array of any shape from numbers only (strings and booleans refused)."""
    try:
        a = np.asarray(value)
    except (TypeError, ValueError):
        raise ConfigError.field(name, shown(value), allowed) from None
    if a.dtype.kind not in "iuf":
        raise ConfigError.field(name, shown(value), allowed)
    return a.astype(float)


def _extrapolated(t: np.ndarray, t0: float, t1: float, inside) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluate ``inside`` on [t0, t1] and continue at constant velocity outside."""
    tc = np.clip(t, t0, t1)
    q, qd, qdd = inside(tc)
    q, qd, qdd = q.copy(), qd.copy(), qdd.copy()
    out = (t < t0) | (t > t1)
    if np.any(out):
        dt = (t - tc)[out, None]
        q[out] += qd[out] * dt
        qdd[out] = 0.0
    return q, qd, qdd


# ---------------------------------------------------------------------- timing laws
class TimingLaw(str, Enum):
    """Progress profiles ``s(t)`` from 0 to 1 for :class:`Line`."""

    #: ``10 tau^3 - 15 tau^4 + 6 tau^5``: zero velocity and acceleration at both ends.
    QUINTIC = "quintic"
    #: Constant acceleration, cruise, constant deceleration (acceleration jumps).
    TRAPEZOID = "trapezoid"


def quintic_progress(t: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rest-to-rest quintic ``s(t)``, ``s'(t)``, ``s''(t)`` on ``[0, T]``, clamped outside."""
    u = np.clip(t / T, 0.0, 1.0)
    s = u**3 * (10 - 15 * u + 6 * u**2)
    sd = 30 * u**2 * (1 - u) ** 2 / T
    sdd = 60 * u * (1 - u) * (1 - 2 * u) / T**2
    return s, sd, sdd


def trapezoid_progress(t: np.ndarray, T: float, accel_fraction: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Trapezoidal-velocity ``s(t)``: accelerate for ``accel_fraction * T``, cruise, brake."""
    ta = accel_fraction * T
    v = 1.0 / (T - ta)
    a = v / ta
    tc = np.clip(t, 0.0, T)
    s = np.where(tc < ta, 0.5 * a * tc**2, np.where(tc <= T - ta, 0.5 * a * ta**2 + v * (tc - ta), 1.0 - 0.5 * a * (T - tc) ** 2))
    sd = np.where(tc < ta, a * tc, np.where(tc <= T - ta, v, a * (T - tc)))
    sdd = np.where(tc < ta, a, np.where(tc <= T - ta, 0.0, -a))
    inside = (t >= 0) & (t <= T)
    return s, np.where(inside, sd, 0.0), np.where(inside, sdd, 0.0)


# ---------------------------------------------------------------------- references
class Hold(Reference):
    """Stay at ``pose = [X, Y, phi]``."""

    def __init__(self, pose: Sequence[float], *, duration: float = 1.0, name: str = "hold") -> None:
        self.pose = vector("pose", pose, 3)
        self.duration = positive("duration", duration)
        self.name = name

    def _evaluate(self, t):
        K = t.size
        return np.tile(self.pose, (K, 1)), np.zeros((K, 3)), np.zeros((K, 3))


class Line(Reference):
    """Straight line from ``start`` to ``goal`` poses (heading interpolated too).

    Parameters
    ----------
    start, goal : sequence of 3 float
        Poses ``[X, Y, phi]`` (m, m, rad).
    duration : float
        Time to go (s); rest at both ends.
    profile : {"quintic", "trapezoid"}
        Timing law along the line.
    accel_fraction : float
        Trapezoid only: share of ``duration`` spent accelerating (and again braking), in
        (0, 0.5]; 0.5 is a triangular profile.
    """

    def __init__(
        self,
        start: Sequence[float],
        goal: Sequence[float],
        duration: float,
        *,
        profile: TimingLaw | str = TimingLaw.QUINTIC,
        accel_fraction: float = 0.25,
        name: str = "line",
    ) -> None:
        self.start = vector("start", start, 3)
        self.goal = vector("goal", goal, 3)
        self.duration = positive("duration", duration)
        try:
            self.profile = TimingLaw(profile)
        except ValueError:
            raise ConfigError.field("profile", profile, f"one of {[p.value for p in TimingLaw]}") from None
        f = finite("accel_fraction", accel_fraction)
        if not 0.0 < f <= 0.5:
            raise ConfigError.field("accel_fraction", accel_fraction, "in (0, 0.5]")
        self.accel_fraction = f
        self.name = name

    def _evaluate(self, t):
        if self.profile is TimingLaw.QUINTIC:
            s, sd, sdd = quintic_progress(t, self.duration)
        else:
            s, sd, sdd = trapezoid_progress(t, self.duration, self.accel_fraction)
        d = self.goal - self.start
        return self.start + np.outer(s, d), np.outer(sd, d), np.outer(sdd, d)


class _Periodic(Reference):
    def _heading(self, t):
        K = t.size
        return self.phi0 + self.spin * t, np.full(K, self.spin), np.zeros(K)


class Circle(_Periodic):
    """Constant-speed circle, heading ``phi0 + spin t``.

    Parameters
    ----------
    center : sequence of 2 float
        Centre (m).
    radius : float
        Radius (m).
    period : float
        Time per lap (s).
    clockwise : bool
        Direction of travel (counter-clockwise by default).
    phase : float
        Polar angle of the start point (rad).
    phi0 : float
        Heading at t = 0 (rad).
    spin : float
        Heading rate (rad/s). 0: no rotation (translation only). ``rate`` with
        ``phi0 = phase + pi/2`` (counter-clockwise) keeps the robot's x_m on the tangent.
    """

    def __init__(
        self,
        *,
        center: Sequence[float] = (0.0, 0.0),
        radius: float = 1.0,
        period: float = 20.0,
        clockwise: bool = False,
        phase: float = 0.0,
        phi0: float = 0.0,
        spin: float = 0.0,
        name: str = "circle",
    ) -> None:
        self.clockwise = flag("clockwise", clockwise)
        self.center = vector("center", center, 2)
        self.radius = positive("radius", radius)
        self.duration = self.period = positive("period", period)
        self.phase = finite("phase", phase)
        self.phi0 = finite("phi0", phi0)
        self.spin = finite("spin", spin)
        self.name = name

    @property
    def rate(self) -> float:
        """Polar angular rate (rad/s), negative when clockwise."""
        return (-1.0 if self.clockwise else 1.0) * 2 * math.pi / self.period

    def _evaluate(self, t):
        w, rho = self.rate, self.radius
        th = self.phase + w * t
        c, s = np.cos(th), np.sin(th)
        ph, phd, phdd = self._heading(t)
        q = np.column_stack([self.center[0] + rho * c, self.center[1] + rho * s, ph])
        qd = np.column_stack([-rho * w * s, rho * w * c, phd])
        qdd = np.column_stack([-rho * w**2 * c, -rho * w**2 * s, phdd])
        return q, qd, qdd


class Lemniscate(_Periodic):
    """Figure eight (lemniscate of Gerono) through ``center``, heading ``phi0 + spin t``.

    ``X = cx + a sin(w t)``, ``Y = cy + (a / 2) sin(2 w t)``, ``w = 2 pi / period``: the robot
    starts at the centre moving at 45 deg with speed ``sqrt(2) a w``.

    Parameters
    ----------
    center : sequence of 2 float
        Crossing point (m).
    amplitude : float
        Half-width ``a`` along X (m); the half-height along Y is ``a / 2``.
    period : float
        Time per figure eight (s).
    phi0, spin : float
        Heading at t = 0 (rad) and heading rate (rad/s).
    """

    def __init__(
        self,
        *,
        center: Sequence[float] = (0.0, 0.0),
        amplitude: float = 1.0,
        period: float = 20.0,
        phi0: float = 0.0,
        spin: float = 0.0,
        name: str = "lemniscate",
    ) -> None:
        self.center = vector("center", center, 2)
        self.amplitude = positive("amplitude", amplitude)
        self.duration = self.period = positive("period", period)
        self.phi0 = finite("phi0", phi0)
        self.spin = finite("spin", spin)
        self.name = name

    def _evaluate(self, t):
        a, w = self.amplitude, 2 * math.pi / self.period
        s1, c1 = np.sin(w * t), np.cos(w * t)
        s2, c2 = np.sin(2 * w * t), np.cos(2 * w * t)
        ph, phd, phdd = self._heading(t)
        q = np.column_stack([self.center[0] + a * s1, self.center[1] + 0.5 * a * s2, ph])
        qd = np.column_stack([a * w * c1, a * w * c2, phd])
        qdd = np.column_stack([-a * w**2 * s1, -2 * a * w**2 * s2, phdd])
        return q, qd, qdd


class PointToPoint(Reference):
    """Quintic in each of X, Y, phi from ``start`` to ``goal`` in ``duration`` seconds.

    Boundary velocities and accelerations are free to choose (default rest to rest): each
    coordinate is the unique quintic that meets position, velocity and acceleration at both
    ends.
    """

    def __init__(
        self,
        start: Sequence[float],
        goal: Sequence[float],
        duration: float,
        *,
        v0: Sequence[float] = (0, 0, 0),
        v1: Sequence[float] = (0, 0, 0),
        a0: Sequence[float] = (0, 0, 0),
        a1: Sequence[float] = (0, 0, 0),
        name: str = "point-to-point",
    ) -> None:
        self.start = vector("start", start, 3)
        self.goal = vector("goal", goal, 3)
        # At least a microsecond: the quintic's boundary system is singular in floating point
        # for durations near 1e-100 s and below (a LinAlgError, before).
        self.duration = T = in_range("duration", duration, 1e-6, 1e9, unit="s")
        b = np.vstack([self.start, vector("v0", v0, 3), vector("a0", a0, 3), self.goal, vector("v1", v1, 3), vector("a1", a1, 3)])
        # Rows: q(0), q'(0), q''(0), q(T), q'(T), q''(T) of sum_j c_j t^j, j = 0..5.
        M = np.array(
            [
                [1, 0, 0, 0, 0, 0],
                [0, 1, 0, 0, 0, 0],
                [0, 0, 2, 0, 0, 0],
                [1, T, T**2, T**3, T**4, T**5],
                [0, 1, 2 * T, 3 * T**2, 4 * T**3, 5 * T**4],
                [0, 0, 2, 6 * T, 12 * T**2, 20 * T**3],
            ]
        )
        self._c = np.linalg.solve(M, b)  # (6, 3)
        self.name = name

    def _inside(self, t):
        P = np.vander(t, 6, increasing=True)
        j = np.arange(6)
        D = np.zeros_like(P)
        D[:, 1:] = P[:, :-1] * j[1:]
        DD = np.zeros_like(P)
        DD[:, 2:] = P[:, :-2] * (j[2:] * (j[2:] - 1))
        return P @ self._c, D @ self._c, DD @ self._c

    def _evaluate(self, t):
        return _extrapolated(t, 0.0, self.duration, self._inside)


#: Closest two spline knots may be (s): closer, the second derivatives overflow (1e-300 s apart
#: gave infinite accelerations, accepted silently).
MIN_KNOT_SPACING = 1e-6


class Spline(Reference):
    """C2 cubic spline through waypoints ``[X, Y, phi]`` at given times.

    Clamped: velocities ``v0`` at the first and ``v1`` at the last waypoint (rest by default).

    Parameters
    ----------
    waypoints : array_like, shape (M, 3)
        Poses (m, m, rad), M >= 2.
    times : array_like, shape (M,)
        Strictly increasing times (s); the reference starts at ``times[0]``.
    """

    def __init__(
        self,
        waypoints: object,
        times: object,
        *,
        v0: Sequence[float] = (0, 0, 0),
        v1: Sequence[float] = (0, 0, 0),
        name: str = "spline",
    ) -> None:
        W = _numbers("waypoints", waypoints, "an array of poses, shape (M, 3)")
        tk = _numbers("times", times, "an array of times (s)").reshape(-1)
        if W.ndim != 2 or W.shape[1] != 3 or W.shape[0] < 2:
            raise ConfigError.field("waypoints", f"shape {W.shape}", "shape (M, 3) with M >= 2")
        if tk.shape != (W.shape[0],):
            raise ConfigError.field("times", f"shape {tk.shape}", f"shape ({W.shape[0]},), one per waypoint")
        if not (np.all(np.isfinite(W)) and np.all(np.isfinite(tk))):
            raise ConfigError.field("waypoints/times", "non-finite values", "finite")
        if np.any(np.diff(tk) < MIN_KNOT_SPACING):
            raise ConfigError.field("times", tk.tolist(), f"strictly increasing, at least {MIN_KNOT_SPACING:g} s apart")
        self.waypoints, self.times = W, tk
        self.duration = float(tk[-1] - tk[0])
        self.name = name
        v0a, v1a = vector("v0", v0, 3), vector("v1", v1, 3)
        h = np.diff(tk)
        M = W.shape[0]
        # Second derivatives at the knots, clamped end conditions.
        S = np.zeros((M, M))
        rhs = np.zeros((M, 3))
        S[0, 0], S[0, 1] = 2 * h[0], h[0]
        rhs[0] = 6 * ((W[1] - W[0]) / h[0] - v0a)
        S[-1, -2], S[-1, -1] = h[-1], 2 * h[-1]
        rhs[-1] = 6 * (v1a - (W[-1] - W[-2]) / h[-1])
        for i in range(1, M - 1):
            S[i, i - 1], S[i, i], S[i, i + 1] = h[i - 1], 2 * (h[i - 1] + h[i]), h[i]
            rhs[i] = 6 * ((W[i + 1] - W[i]) / h[i] - (W[i] - W[i - 1]) / h[i - 1])
        self._m = np.linalg.solve(S, rhs)
        if not np.all(np.isfinite(self._m)):
            raise ConfigError.field("waypoints/times", "a spline whose accelerations overflow", "waypoints the times allow reaching (finite accelerations)")
        self._h = h

    def _inside(self, t):
        tk, W, m, h = self.times, self.waypoints, self._m, self._h
        i = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, len(h) - 1)
        u = (t - tk[i])[:, None]
        hi = h[i][:, None]
        mi, mj = m[i], m[i + 1]
        b = (W[i + 1] - W[i]) / hi - hi * (2 * mi + mj) / 6
        q = W[i] + b * u + mi / 2 * u**2 + (mj - mi) / (6 * hi) * u**3
        qd = b + mi * u + (mj - mi) / (2 * hi) * u**2
        qdd = mi + (mj - mi) * u / hi
        return q, qd, qdd

    def _evaluate(self, t):
        return _extrapolated(t, self.times[0], self.times[-1], self._inside)


class ConstantAcceleration(Reference):
    """``q(t) = q0 + qd0 t + qdd t^2 / 2``: the motion of the paper's open-loop cases."""

    def __init__(self, q0: Sequence[float], qd0: Sequence[float], qdd: Sequence[float], *, duration: float = 10.0, name: str = "constant acceleration") -> None:
        self.q0 = vector("q0", q0, 3)
        self.qd0 = vector("qd0", qd0, 3)
        self.qdd = vector("qdd", qdd, 3)
        self.duration = positive("duration", duration)
        self.name = name

    def _evaluate(self, t):
        tt = t[:, None]
        return self.q0 + self.qd0 * tt + 0.5 * self.qdd * tt**2, self.qd0 + self.qdd * tt, np.tile(self.qdd, (t.size, 1))


class TrajectoryReference(Reference):
    """A sampled :class:`Trajectory` as a reference: cubic Hermite interpolation of the poses
    with the sampled velocities (C1, fourth-order accurate), whose second derivative gives the
    acceleration (piecewise linear)."""

    def __init__(self, traj: Trajectory, *, name: str | None = None) -> None:
        if not isinstance(traj, Trajectory):
            raise ConfigError.field("traj", type(traj).__name__, "a Trajectory")
        if traj.K < 1:
            raise ConfigError.field("traj", "a single sample", "at least two samples")
        self.traj = traj
        self.duration = traj.T
        self.name = name or traj.name or "trajectory"

    def _inside(self, t):
        tk, X = self.traj.t, self.traj.x
        i = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, tk.size - 2)
        h = (tk[i + 1] - tk[i])[:, None]
        s = (t - tk[i])[:, None]
        s = s / h
        q0, q1, v0, v1 = X[i, :3], X[i + 1, :3], X[i, 3:], X[i + 1, 3:]
        q = (2 * s**3 - 3 * s**2 + 1) * q0 + (s**3 - 2 * s**2 + s) * h * v0 + (-2 * s**3 + 3 * s**2) * q1 + (s**3 - s**2) * h * v1
        qd = ((6 * s**2 - 6 * s) * q0 + (3 * s**2 - 4 * s + 1) * h * v0 + (-6 * s**2 + 6 * s) * q1 + (3 * s**2 - 2 * s) * h * v1) / h
        qdd = ((12 * s - 6) * q0 + (6 * s - 4) * h * v0 + (-12 * s + 6) * q1 + (6 * s - 2) * h * v1) / h**2
        return q, qd, qdd

    def _evaluate(self, t):
        return _extrapolated(t, self.traj.t[0], self.traj.t[-1], self._inside)
