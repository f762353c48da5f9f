"""The estimator protocol and its result type, shared by every estimator (EKF, MHE, odometry,
truth) and by :func:`omnictrl.closed_loop`."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from .. import _display as _d
from ..sensors import Measurement

__all__ = ["Estimate", "EstimationRecord", "Estimator"]


@dataclass(frozen=True)
class Estimate:
    """An estimator's belief at time ``t``.

    Attributes
    ----------
    t : float
        Time of the estimate (s).
    x : numpy.ndarray, shape (6,)
        Estimated world state ``[X, Y, phi, Xdot, Ydot, phidot]`` (m, rad, m/s, rad/s).
    P : numpy.ndarray, shape (6, 6)
        Covariance of ``x`` (units squared); ``inf`` on the diagonal where the estimator
        does not know (odometry has no bound on its drift).
    d : numpy.ndarray or None, shape (n,)
        Estimated wheel-torque disturbance (N m): the plant behaves as if it received
        ``u + d``. ``None`` when the estimator does not estimate it.
    gyro_bias : float or None
        Estimated gyro bias (rad/s), if estimated.
    nis : tuple of (str, float, int)
        ``(kind, NIS, dof)`` of every new reading this update weighed (normalised innovation
        squared and its degrees of freedom), the rejected ones included.
    rejected : tuple of str
        Kinds of the measurements gated out as outliers by this update.
    events : tuple of str
        What else this update did to stay sound, one entry each (e.g. ``"slip"``: the
        encoders disagreed with each other and the gyro and a slipping wheel was
        down-weighted; ``"recovery"``: the belief was re-opened, on the pose fix after a run of
        rejections or on the encoders when they kept contradicting the velocity;
        ``"implausible encoders"``: a reading no drive can produce was dropped); see each
        estimator.
    """

    t: float
    x: np.ndarray
    P: np.ndarray
    d: np.ndarray | None = None
    gyro_bias: float | None = None
    nis: tuple = field(default_factory=tuple)
    rejected: tuple = field(default_factory=tuple)
    events: tuple = field(default_factory=tuple)

    def __repr__(self) -> str:
        """Time, state, standard deviations and what this update fused, in a few lines."""
        sd = np.sqrt(np.maximum(np.diag(np.asarray(self.P, dtype=float))[:6], 0.0))
        lines = [
            f"x = {_d.nums(self.x[:3], '')} m, m, rad; velocities {_d.nums(self.x[3:], '')} m/s, m/s, rad/s",
            f"std {_d.nums(sd[:3], '')} (pose), {_d.nums(sd[3:], '')} (velocities)",
            f"d = {_d.nums(self.d, 'N m')}" if self.d is not None else "",
            f"gyro bias {_d.num(self.gyro_bias, 'rad/s')}" if self.gyro_bias is not None else "",
            ("fused " + ", ".join(f"{k} (NIS {v:.3g}, {n} dof)" for k, v, n in self.nis)) if self.nis else "",
            f"rejected {', '.join(self.rejected)}" if self.rejected else "",
            f"events {', '.join(self.events)}" if self.events else "",
        ]
        return _d.block(f"Estimate at t = {_d.num(self.t, 's')}", lines)


@runtime_checkable
class Estimator(Protocol):
    """What :func:`omnictrl.closed_loop` asks for the state.

    ``reset`` sets the initial belief; each ``update`` advances the belief by ``dt`` under the
    torques ``u`` applied over that period (``u=None``: no time passes, only fuse) and fuses
    the measurements that arrived in the meantime, including late ones (``t_taken`` before the
    present: fused at the time they were taken).
    """

    dt: float

    def reset(self, x0: np.ndarray, P0: np.ndarray | None = None, t0: float = 0.0) -> None: ...

    def update(self, measurements: Sequence[Measurement], u: np.ndarray | None) -> Estimate: ...


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class EstimationRecord:
    """What an estimator believed during a closed-loop run, against the truth.

    Attributes
    ----------
    estimator : str
        The estimator's kind (``"EKF"``, ``"MHE"``, ``"Odometry"``).
    t : numpy.ndarray, shape (K,)
        Sample times (s).
    x : numpy.ndarray, shape (K, 6)
        Estimates of the world state at the samples.
    P : numpy.ndarray, shape (K, 6, 6)
        Their covariances (``inf`` on the diagonal where the estimator does not bound its error).
    truth : numpy.ndarray, shape (K, 6)
        The plant's true state at the samples.
    d : numpy.ndarray or None, shape (K, n)
        Estimated wheel-torque disturbance (N m), if the estimator has one.
    nis_t : numpy.ndarray, shape (M,)
        Time (s) of the update that weighed each reading (the rejected ones included).
    nis_value : numpy.ndarray, shape (M,)
        Its normalised innovation squared.
    nis_kind : numpy.ndarray of str, shape (M,)
        Its kind (``"encoders"``, ``"gyro"``, ``"pose"``).
    nis_dof : numpy.ndarray of int, shape (M,)
        Its degrees of freedom.
    rejected : dict
        Measurements gated out as outliers, counted by kind.
    sensors : str
        What was measured (:func:`omnictrl.sensors.describe`).
    events : dict
        The estimator's events (:attr:`Estimate.events`) counted by kind, and, from
        :func:`omnictrl.closed_loop`, ``"fault: ..."`` samples whose estimate the controller
        did not get (the estimator raised, or its estimate was not usable).
    """

    estimator: str
    t: np.ndarray
    x: np.ndarray
    P: np.ndarray
    truth: np.ndarray
    d: np.ndarray | None = None
    nis_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    nis_value: np.ndarray = field(default_factory=lambda: np.zeros(0))
    nis_kind: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=str))
    nis_dof: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    rejected: dict = field(default_factory=dict)
    sensors: str = ""
    events: dict = field(default_factory=dict)

    def __repr__(self) -> str:
        """Estimator, sensors, errors, NEES and outliers in a few lines (the arrays are
        attributes; :meth:`summary` is the JSON form)."""
        nees = self.nees
        ne = f"NEES mean {float(np.mean(nees)):.3g} (6 if consistent), {100 * self.nees_inside():.0f} % inside chi2(6) 95 %" if nees is not None else "no finite covariance (NEES undefined)"
        rej = sum(self.rejected.values())
        lines = [
            f"sensors: {self.sensors}" if self.sensors else "",
            f"position RMSE {_d.num(self.position_rmse * 1e3, 'mm')}, heading RMSE {_d.num(self.heading_rmse * 1e3, 'mrad')}, "
            f"velocity RMSE {_d.num(self.velocity_rmse * 1e3, 'mm/s')}",
            f"{ne}; {len(self.nis_value)} readings weighed, {rej} rejected as outliers",
            ("events: " + ", ".join(f"{k} {v}" for k, v in sorted(self.events.items()))) if self.events else "",
        ]
        return _d.block(f"EstimationRecord ({self.estimator}): {len(self.t)} samples", lines)

    @property
    def error(self) -> np.ndarray:
        """Estimate minus truth at each sample, heading wrapped to (-pi, pi] (K x 6)."""
        e = np.asarray(self.x, dtype=float) - np.asarray(self.truth, dtype=float)
        e[:, 2] = _wrap(e[:, 2])
        return e

    @property
    def position_rmse(self) -> float:
        """RMS of the position estimation error (m)."""
        e = self.error
        return float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2)))

    @property
    def heading_rmse(self) -> float:
        """RMS of the heading estimation error (rad)."""
        return float(np.sqrt(np.mean(self.error[:, 2] ** 2)))

    @property
    def velocity_rmse(self) -> float:
        """RMS of the translational velocity estimation error (m/s)."""
        e = self.error
        return float(np.sqrt(np.mean(e[:, 3] ** 2 + e[:, 4] ** 2)))

    @property
    def bounded(self) -> bool:
        """Whether every covariance is finite (NEES is defined when they are also regular)."""
        return bool(np.all(np.isfinite(self.P)))

    @property
    def nees(self) -> np.ndarray | None:
        """Normalised estimation error squared ``e^T P^-1 e`` per sample (6 dof for a
        consistent estimator), or None when a covariance is not finite."""
        if not self.bounded:
            return None
        e = self.error
        try:
            return np.array([float(ei @ np.linalg.solve(Pi, ei)) for ei, Pi in zip(e, self.P)])
        except np.linalg.LinAlgError:
            return None  # a singular covariance: the estimator claims certainty it cannot have

    def nees_band(self, probability: float = 0.95) -> tuple[float, float]:
        """Two-sided ``probability`` interval of the time-averaged NEES of a consistent
        estimator, treating the K samples as independent (chi-square with 6 K dof, over K).

        Successive estimation errors of one run are correlated, so this band is too narrow
        for a single run; over many independent runs (the mean of their averages) it holds."""
        from scipy.stats import chi2

        K = len(self.t)
        a = (1.0 - probability) / 2
        return float(chi2.ppf(a, 6 * K) / K), float(chi2.ppf(1 - a, 6 * K) / K)

    def nees_inside(self, probability: float = 0.95) -> float | None:
        """Fraction of the samples whose NEES lies inside the two-sided ``probability``
        interval of chi-square with 6 dof (about ``probability`` for a consistent estimator)."""
        from scipy.stats import chi2

        nees = self.nees
        if nees is None:
            return None
        a = (1.0 - probability) / 2
        lo, hi = chi2.ppf(a, 6), chi2.ppf(1 - a, 6)
        return float(np.mean((nees >= lo) & (nees <= hi)))

    def nis_mean(self) -> dict:
        """Mean NIS and its expected value (the dof) by measurement kind."""
        out = {}
        for kind in sorted(set(str(k) for k in self.nis_kind)):
            sel = self.nis_kind == kind
            out[kind] = {"mean NIS": float(np.mean(self.nis_value[sel])), "dof": float(np.mean(self.nis_dof[sel])), "fused": int(sel.sum())}
        return out

    def summary(self) -> dict:
        """Estimation errors, NEES, NIS and outliers (JSON-ready, strict: no NaN)."""
        nees = self.nees
        return {
            "estimator": self.estimator,
            "sensors": self.sensors,
            "position RMSE [m]": self.position_rmse,
            "heading RMSE [rad]": self.heading_rmse,
            "velocity RMSE [m/s]": self.velocity_rmse,
            "NEES mean": None if nees is None else float(np.mean(nees)),
            "NEES samples inside chi2(6) 95% [%]": None if nees is None else 100.0 * self.nees_inside(),
            "NIS by kind": self.nis_mean(),
            "outliers rejected": {str(k): int(v) for k, v in self.rejected.items()},
            "events": {str(k): int(v) for k, v in sorted(self.events.items())},
        }
