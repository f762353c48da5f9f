"""Open-loop rollouts of the robot."""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from . import validation as V
from .errors import ConfigError, SolverFailed
from .integrators import Method
from .model import OmniRobot
from .trajectory import Trajectory

__all__ = ["simulate", "check_state"]

log = logging.getLogger(__name__)

TorqueInput = np.ndarray | Callable[[float, np.ndarray], np.ndarray]


def check_state(x: object, name: str = "x0", nx: int = 6) -> np.ndarray:
    """A finite state vector of length ``nx``, or a ConfigError naming ``name``."""
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError):
        arr = np.asarray(None)
    if arr.dtype.kind not in "iuf":
        raise ConfigError.field(name, V.shown(x), f"a sequence of {nx} numbers")
    arr = arr.astype(float).reshape(-1)
    if arr.size != nx:
        raise ConfigError.field(name, f"{arr.size} values", f"{nx} values [X, Y, phi, Xdot, Ydot, phidot]")
    if not np.all(np.isfinite(arr)):
        raise ConfigError.field(name, arr.tolist(), "finite (no NaN or inf)")
    return arr


def _steps(T: float, dt: float, where: str = "simulate") -> tuple[int, float, float]:
    """``(K, T, dt)`` for a duration that is a whole number ``K`` of steps, refused before
    allocating when ``K`` is more than :data:`~omnictrl.validation.MAX_SAMPLES`."""
    T = V.positive("T", T, unit="s")
    dt = V.positive("dt", dt, unit="s")
    V.sample_count(f"{where}(T, dt)", T, dt)
    K = int(round(T / dt))
    if K < 1 or abs(K * dt - T) > 1e-9 * max(T, 1.0):
        raise ConfigError.field("T", T, f"a whole multiple of dt = {dt} s")
    return K, T, dt


def simulate(
    robot: OmniRobot,
    x0: object,
    u: TorqueInput,
    T: float = 10.0,
    dt: float = 1e-3,
    *,
    method: Method | str = "rk4",
    substeps: int = 1,
    compiled: bool = False,
    name: str = "",
) -> Trajectory:
    """Roll the robot out from ``x0`` under wheel torques ``u``.

    Parameters
    ----------
    robot : OmniRobot
        The plant.
    x0 : array_like, shape (6,)
        Initial state ``[X, Y, phi, Xdot, Ydot, phidot]``.
    u : array_like or callable
        Wheel torques (N m): constant, shape ``(n,)``; a schedule, shape ``(K, n)`` with
        ``K = T / dt``; or a feedback ``u(t, x) -> (n,)`` called once per step.
    T : float
        Duration (s), a whole multiple of ``dt``.
    dt : float
        Sample period (s); torques are held constant over each sample.
    method, substeps
        Discretisation, see :meth:`OmniRobot.discrete`.
    compiled : bool
        Run the RK4 step as compiled C (:meth:`OmniRobot.compiled_discrete`).
    name : str
        Label of the result.

    Returns
    -------
    Trajectory
        ``K + 1`` states and wheel speeds, ``K`` torques.

    Notes
    -----
    When the torques are known in advance the whole rollout is one call of the step Function
    accumulated with ``mapaccum``: no Python loop over CasADi calls.
    """
    if not isinstance(robot, OmniRobot):
        raise ConfigError.field("robot", type(robot).__name__, "an OmniRobot")
    x0 = check_state(x0)
    K, T, dt = _steps(T, dt)
    method = V.choice("method", method, Method)
    substeps = V.integer("substeps", substeps, minimum=1)
    compiled = V.flag("compiled", compiled)
    name = V.text("name", name)
    n = robot.nu
    t = np.arange(K + 1) * dt

    if callable(u):
        if compiled and Method.parse(method) is not Method.RK4:
            raise ConfigError.field("method", method, "'rk4' when compiled=True")
        F = robot.compiled_discrete(dt, substeps) if compiled else robot.discrete(dt, method, substeps)
        X = np.empty((K + 1, 6))
        U = np.empty((K, n))
        X[0] = x0
        for k in range(K):
            tau = np.asarray(u(float(t[k]), X[k].copy()))
            if tau.dtype.kind not in "iuf":
                raise ConfigError.field("u(t, x)", V.shown(tau), f"{n} finite torques (at t = {t[k]:.6g} s)")
            tau = tau.astype(float).reshape(-1)
            if tau.size != n or not np.all(np.isfinite(tau)):
                raise ConfigError.field(
                    "u(t, x)", tau.tolist(), f"{n} finite torques (at t = {t[k]:.6g} s)"
                )
            U[k] = tau
            X[k + 1] = np.asarray(F(X[k], tau)).reshape(-1)
            if not np.all(np.isfinite(X[k + 1])):
                _blowup(t[k + 1], dt)
    else:
        try:
            U = np.asarray(u)
        except (TypeError, ValueError):
            U = np.asarray(None)
        if U.dtype.kind not in "iuf":
            raise ConfigError.field("u", V.shown(u), "numbers: an array (n,) or (K, n), or a callable u(t, x)")
        U = U.astype(float)
        if U.shape == (n,):
            U = np.tile(U, (K, 1))
        elif U.shape != (K, n):
            raise ConfigError.field("u", f"shape {U.shape}", f"shape ({n},) or ({K}, {n}), or a callable")
        if not np.all(np.isfinite(U)):
            raise ConfigError.field("u", "non-finite torques", "finite (no NaN or inf)")
        Xn = np.asarray(robot.rollout(dt, K, method, substeps, compiled=compiled)(x0, U.T)).T
        X = np.vstack([x0, Xn])
        bad = ~np.all(np.isfinite(X), axis=1)
        if bad.any():
            _blowup(t[int(np.argmax(bad))], dt)

    omega = np.asarray(robot.mapped("wheel_speeds", K + 1)(X.T)).T
    log.debug("simulated %d steps of %g s with %s", K, dt, method)
    return Trajectory(t=t, x=X, u=U, omega=omega, name=name)


def _blowup(t: float, dt: float) -> None:
    raise SolverFailed(
        f"the state became non-finite at t = {t:.6g} s: the torques are too large for the "
        f"step dt = {dt} s, or the input is wrong; try a smaller dt or more substeps"
    )
