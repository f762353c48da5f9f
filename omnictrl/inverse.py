"""Wheel torques from desired motions and forces (MODEL.md eqs. 23-27)."""

from __future__ import annotations

import numpy as np

from .errors import ConfigError
from .model import OmniRobot

__all__ = ["force_analysis"]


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
    return wrench @ np.linalg.pinv(robot.B).T
