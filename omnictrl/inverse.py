"""Wheel torques from desired motions and forces (MODEL.md eqs. 23-27)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ConfigError
from .model import OmniRobot
from .params import Limits
from .references import Reference
from .trajectory import STATE_NAMES, STATE_UNITS

__all__ = ["force_analysis", "inverse_torques", "feedforward_torques", "FeasibilityReport", "check_feasibility"]


def _times(t: object) -> np.ndarray:
    ta = np.asarray(t, dtype=float).reshape(-1) if np.ndim(t) <= 1 else None
    if ta is None or ta.size == 0 or not np.all(np.isfinite(ta)):
        raise ConfigError.field("t", t if np.ndim(t) == 0 else f"shape {np.shape(t)}", "a non-empty 1-D array of finite times (s)")
    return ta


def inverse_torques(robot: OmniRobot, reference: Reference, t: object) -> np.ndarray:
    """Wheel torques that make ``robot`` follow ``reference`` exactly, at times ``t``.

    Evaluates ``robot.inverse_dynamics`` over all samples in one mapped call.

    Parameters
    ----------
    robot : OmniRobot
    reference : Reference
        Any desired trajectory (see :mod:`omnictrl.references`).
    t : array_like, shape (K,)
        Times (s).

    Returns
    -------
    numpy.ndarray, shape (K, n)
        Torques (N m); least-norm for more than three wheels.
    """
    if not isinstance(reference, Reference):
        raise ConfigError.field("reference", type(reference).__name__, "a Reference (omnictrl.references)")
    ta = _times(t)
    s = reference.evaluate(ta)
    X = np.hstack([s.q, s.qd])
    return np.asarray(robot.mapped("inverse_dynamics", ta.size)(X.T, s.qdd.T)).T


def feedforward_torques(robot: OmniRobot, reference: Reference, T: float, dt: float) -> np.ndarray:
    """Piecewise-constant torques for an open-loop replay of ``reference`` over ``[0, T]``.

    Sample ``k`` holds the inverse-dynamics torque at the interval's midpoint
    ``(k + 1/2) dt``, which makes the zero-order hold second-order accurate in ``dt``
    (sampling at ``k dt`` would lag by half a sample, a first-order error).

    Returns
    -------
    numpy.ndarray, shape (K, n)
        ``K = T / dt`` torques (N m), ready for :func:`omnictrl.simulate`.
    """
    K = int(round(T / dt))
    if K < 1 or abs(K * dt - T) > 1e-9 * max(T, 1.0):
        raise ConfigError.field("T", T, f"a positive whole multiple of dt = {dt} s")
    return inverse_torques(robot, reference, (np.arange(K) + 0.5) * dt)


def force_analysis(robot: OmniRobot, phi: float | np.ndarray, F_w: object) -> np.ndarray:
    """The paper's force analysis: wheel torques for a desired world force and torque.

    ``tau = r A^+ R(phi)^T F_w`` (eqs. 23-27), i.e. the torques whose generalised body wrench
    ``B tau`` equals ``R(phi)^T F_w``. The reflected wheel inertia is part of ``Mbar``, so the
    resulting acceleration is ``Mbar^-1 B tau``. For three wheels ``A^+ = A^-1`` (eq. 23);
    for more wheels ``A^+`` is the least-norm right inverse ``A^T (A A^T)^-1``, the smallest
    torques (in the 2-norm) that produce the wrench.

    Parameters
    ----------
    robot : OmniRobot
        The robot (its ``A`` and wheel radius).
    phi : float or array_like, shape (K,)
        Heading (rad).
    F_w : array_like, shape (3,) or (K, 3)
        ``[F_wx, F_wy, tau_m]`` in the world frame (N, N, N m).

    Returns
    -------
    numpy.ndarray, shape (n,) or (K, n)
        Wheel torques (N m).
    """
    Fw = np.asarray(F_w, dtype=float)
    ph = np.asarray(phi, dtype=float)
    if Fw.shape[-1:] != (3,) or Fw.ndim > 2:
        raise ConfigError.field("F_w", f"shape {Fw.shape}", "shape (3,) or (K, 3): [F_wx, F_wy, tau_m]")
    if ph.ndim > 1:
        raise ConfigError.field("phi", f"shape {ph.shape}", "a scalar or shape (K,)")
    if not (np.all(np.isfinite(Fw)) and np.all(np.isfinite(ph))):
        raise ConfigError.field("F_w/phi", "non-finite values", "finite")
    c, s = np.cos(ph), np.sin(ph)
    # Body wrench R(phi)^T F_w, broadcast over samples.
    fx = c * Fw[..., 0] + s * Fw[..., 1]
    fy = -s * Fw[..., 0] + c * Fw[..., 1]
    wrench = np.stack(np.broadcast_arrays(fx, fy, Fw[..., 2]), axis=-1)
    if robot.nu == 3:
        return np.linalg.solve(robot.B, wrench.T).T
    B = robot.B
    return wrench @ np.linalg.solve(B @ B.T, B)


def _intervals(t: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    """Maximal runs of ``mask`` as ``(first time, last time)`` pairs."""
    if not mask.any():
        return []
    m = np.concatenate([[False], mask, [False]]).astype(int)
    d = np.diff(m)
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends)]


@dataclass(frozen=True)
class FeasibilityReport:
    """Whether a reference is within the motors' limits, sample by sample.

    Attributes
    ----------
    t : numpy.ndarray, shape (K,)
        Sample times (s).
    x : numpy.ndarray, shape (K, 6)
        Reference states.
    qdd : numpy.ndarray, shape (K, 3)
        Reference accelerations.
    tau : numpy.ndarray, shape (K, n)
        Inverse-dynamics torques (N m).
    omega : numpy.ndarray, shape (K, n)
        Wheel speeds (rad/s).
    limits : Limits
        The limits checked against.
    peak_torque, peak_speed : numpy.ndarray, shape (n,)
        Largest ``|tau_i|`` (N m) and ``|omega_i|`` (rad/s) per wheel.
    torque_violations, speed_violations : list of (float, float)
        Time intervals (first, last sample, s) where some wheel exceeds a limit.
    name : str
        The reference's name.
    """

    t: np.ndarray
    x: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    omega: np.ndarray
    limits: Limits
    peak_torque: np.ndarray
    peak_speed: np.ndarray
    torque_violations: list
    speed_violations: list
    name: str = ""

    @property
    def feasible(self) -> bool:
        """No sample exceeds either limit."""
        return not self.torque_violations and not self.speed_violations

    @property
    def torque_usage(self) -> float:
        """Peak torque over the limit (1 = at the limit)."""
        return float(self.peak_torque.max() / self.limits.tau_max)

    @property
    def speed_usage(self) -> float:
        """Peak wheel speed over the limit (1 = at the limit)."""
        return float(self.peak_speed.max() / self.limits.omega_max)

    @property
    def verdict(self) -> str:
        """One sentence: feasible or not, and by how much."""
        lt, lw = self.limits.tau_max, self.limits.omega_max
        use = f"peak torque {self.peak_torque.max():.4g} N m of {lt:g} ({100 * self.torque_usage:.0f} %), " f"peak wheel speed {self.peak_speed.max():.4g} rad/s of {lw:g} ({100 * self.speed_usage:.0f} %)"
        if self.feasible:
            return f"FEASIBLE: {use}"
        parts = []
        if self.torque_violations:
            parts.append("torque limit exceeded during " + _fmt_intervals(self.torque_violations))
        if self.speed_violations:
            parts.append("wheel-speed limit exceeded during " + _fmt_intervals(self.speed_violations))
        hint = "slow the reference down (longer period or duration) or lower its amplitude"
        return f"INFEASIBLE: {'; '.join(parts)}; {use}. Hint: {hint}"

    def to_dict(self) -> dict:
        """The summary as plain data (JSON-ready)."""
        return {
            "reference": self.name,
            "feasible": self.feasible,
            "verdict": self.verdict,
            "tau_max [N m]": self.limits.tau_max,
            "omega_max [rad/s]": self.limits.omega_max if math.isfinite(self.limits.omega_max) else None,
            "peak torque per wheel [N m]": self.peak_torque.tolist(),
            "peak speed per wheel [rad/s]": self.peak_speed.tolist(),
            "torque violations [s]": self.torque_violations,
            "speed violations [s]": self.speed_violations,
        }

    def to_json(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=2))
        return path

    def to_csv(self, path: str | Path) -> Path:
        """One row per sample: t, state, acceleration, torques, wheel speeds."""
        path = Path(path)
        n = self.tau.shape[1]
        head = (
            ["t[s]"]
            + [f"{a}[{u}]" for a, u in zip(STATE_NAMES, STATE_UNITS)]
            + ["Xdd[m/s^2]", "Ydd[m/s^2]", "phidd[rad/s^2]"]
            + [f"tau{i + 1}[N m]" for i in range(n)]
            + [f"omega{i + 1}[rad/s]" for i in range(n)]
        )
        data = np.column_stack([self.t, self.x, self.qdd, self.tau, self.omega])
        np.savetxt(path, data, delimiter=",", header=",".join(head), comments="", fmt="%.17g")
        return path


def _fmt_intervals(iv: list[tuple[float, float]], most: int = 4) -> str:
    s = ", ".join(f"[{a:.3f}, {b:.3f}] s" for a, b in iv[:most])
    return s + (f" and {len(iv) - most} more" if len(iv) > most else "")


def check_feasibility(robot: OmniRobot, reference: Reference, t: object, limits: Limits | None = None) -> FeasibilityReport:
    """Inverse-dynamics torques and wheel speeds of ``reference`` against the limits.

    Parameters
    ----------
    robot : OmniRobot
    reference : Reference
    t : array_like, shape (K,)
        Sample times (s); use a step well below the reference's fastest time scale.
    limits : Limits, optional
        Defaults to ``robot.params.limits``.
    """
    lim = robot.params.limits if limits is None else limits
    if not isinstance(lim, Limits):
        raise ConfigError.field("limits", lim, "a Limits")
    ta = _times(t)
    s = reference.evaluate(ta)
    X = np.hstack([s.q, s.qd])
    tau = inverse_torques(robot, reference, ta)
    omega = np.asarray(robot.mapped("wheel_speeds", ta.size)(X.T)).T
    at, aw = np.abs(tau), np.abs(omega)
    return FeasibilityReport(
        t=ta,
        x=X,
        qdd=s.qdd,
        tau=tau,
        omega=omega,
        limits=lim,
        peak_torque=at.max(axis=0),
        peak_speed=aw.max(axis=0),
        torque_violations=_intervals(ta, (at > lim.tau_max).any(axis=1)),
        speed_violations=_intervals(ta, (aw > lim.omega_max).any(axis=1)),
        name=reference.name,
    )
