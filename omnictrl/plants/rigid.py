"""The project's own rigid-body model as a plant."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .. import validation as V
from ..errors import ConfigError, SolverFailed
from ..integrators import rk4
from ..model import OmniRobot
from ..params import Limits, RobotParams
from ..simulate import check_state

__all__ = ["RigidPlant"]

#: Step Functions kept per plant (one per distinct step length used).
MAX_CACHED_STEPS = 16


class RigidPlant:
    """The project's own rigid-body model as a plant (RK4 on the Euler-Lagrange dynamics).

    Parameters
    ----------
    robot : OmniRobot or RobotParams
        The plant's true parameters (they may differ from a controller's model, e.g.
        ``params.scaled(mass=1.2, Iz=1.2)``).
    friction : float, optional
        Viscous wheel friction ``b`` (N m s/rad) of the plant, replacing ``robot``'s own.
    max_step : float
        Longest RK4 step (s): ``step(u, dt)`` takes ``ceil(dt / max_step)`` equal steps
        (default 1 ms: the closed loop's default plant step is a tenth of a 5 ms sample).

    Notes
    -----
    A robot with a motor (``params.limits.motor``) is driven through it: ``u`` is in the motor's
    command unit (volts for ``command="voltage"``, amperes, or N m) and the wheel torque is the
    drive's, :meth:`~omnictrl.drives.Motor.drive_torque`, inside the RK4 stages.

    The wheel angles are integrated with the state, by the same RK4 stages, from the wheel
    speeds of the rigid model (no slip). ``closed_loop(robot, ...)`` wraps an ``OmniRobot``
    in a ``RigidPlant`` and gives the same numbers as before the plant interface existed.
    """

    def __init__(self, robot: OmniRobot | object, *, friction: float | None = None, max_step: float = 1e-3) -> None:
        if isinstance(robot, RobotParams):
            robot = OmniRobot(robot)
        if not isinstance(robot, OmniRobot):
            raise ConfigError.field("robot", type(robot).__name__, "an OmniRobot or RobotParams")
        if friction is not None:
            robot = OmniRobot(robot.params.scaled(friction=V.nonnegative("friction", friction, unit="N m s/rad")))
        self.robot = robot
        self.nu = robot.nu
        self.limits: Limits = robot.params.limits
        self.max_step = V.positive("max_step", max_step, unit="s")
        self._steps: dict[tuple, ca.Function] = {}
        self._last_dt: tuple[float, ca.Function | None] = (math.nan, None)
        self.reset(np.zeros(6))

    def __repr__(self) -> str:
        return f"RigidPlant({self.robot.params.name!r}, nu={self.nu}, t={self._t:.6g} s)"

    def _step_fn(self, h: float, m: int) -> ca.Function:
        """``(x[6], theta[n], tau[n]) -> (x_next, theta_next, omega_next)``: ``m`` RK4 steps of
        ``h`` seconds on the state and the wheel angles; built once per ``(h, m)``."""
        key = (h, m)
        f = self._steps.get(key)
        if f is None:
            if len(self._steps) >= MAX_CACHED_STEPS:
                self._steps.clear()
            n = self.nu
            x0, th0, tau = ca.SX.sym("x", 6), ca.SX.sym("theta", n), ca.SX.sym("tau", n)
            fd, ws = self.robot.forward_dynamics, self.robot.wheel_speeds

            motor = self.robot.params.motor
            if motor is None:
                def ode(z):
                    return ca.vertcat(fd(z[:6], tau), ws(z[:6]))
            else:
                # The drive inside the ODE: the torque follows the wheel speed within the step
                # (a voltage through the back-EMF; a torque or current clipped to the envelope).
                def ode(z):
                    w = ws(z[:6])
                    return ca.vertcat(fd(z[:6], motor.drive_torque(tau, w)), w)

            z = rk4(ode, ca.vertcat(x0, th0), h, m)
            f = ca.Function("rigid_plant_step", [x0, th0, tau], [z[:6], z[6:], ws(z[:6])])
            self._steps[key] = f
        return f

    def reset(self, x0: object, t0: float = 0.0) -> None:
        """Start at world state ``x0`` (6 values) at time ``t0`` (s), wheel angles zero."""
        self._x = check_state(x0, "x0")
        self._theta = np.zeros(self.nu)
        self._w = np.asarray(self.robot.wheel_speeds(self._x)).ravel()
        self._t = V.finite("t0", t0)

    def step(self, u: object, dt: float) -> None:
        """Apply torques ``u`` (N m, ``nu`` values, held; with a motor, its commands) for ``dt`` seconds (RK4)."""
        key = self._last_dt
        if dt != key[0]:
            dt = V.positive("dt", dt, unit="s")
            m = max(1, int(np.ceil(dt / self.max_step - 1e-9)))
            key = self._last_dt = (dt, self._step_fn(dt / m, m))
        a = np.asarray(u, dtype=float)
        if a.shape != (self.nu,) or not np.all(np.isfinite(a)):
            a = V.vector("u", u, self.nu, unit="N m")
        x, th, w = key[1](self._x, self._theta, a)
        x = np.asarray(x).ravel()
        if not np.all(np.isfinite(x)):
            raise SolverFailed(f"the plant state became non-finite at t = {self._t:.4g} s; the torques were {a}")
        self._x, self._theta, self._w = x, np.asarray(th).ravel(), np.asarray(w).ravel()
        self._t += dt

    def advance(self, u: object, h: float, m: int) -> tuple[np.ndarray, np.ndarray]:
        """``m`` plant steps of ``h`` seconds under torques ``u`` in one call (the
        :class:`~omnictrl.plants.SteppedPlant` extension that ``closed_loop`` uses).

        Returns
        -------
        states : numpy.ndarray, shape (m, 6)
            The true state after each step.
        wheel_speeds : numpy.ndarray, shape (m, nu)
            The true wheel speeds after each step (rad/s).
        """
        h = V.positive("h", h, unit="s")
        m = V.integer("m", m, minimum=1)
        a = V.vector("u", u, self.nu, unit="N m")
        return self._rows(np.tile(a, (m, 1)), h, f"; the torques were {a}")

    def replay(self, U: object, h: float) -> tuple[np.ndarray, np.ndarray]:
        """Row ``k`` of ``U`` (the torques, or a motor's commands) held for ``h`` seconds, one row
        after the other, in one call (a mapped step: no Python loop over the rows).

        Returns
        -------
        states : numpy.ndarray, shape (K, 6)
            The true state after each row.
        wheel_speeds : numpy.ndarray, shape (K, nu)
            The true wheel speeds after each row (rad/s).
        """
        h = V.positive("h", h, unit="s")
        A = np.asarray(U, dtype=float) if not isinstance(U, (str, bytes)) else U
        if not isinstance(A, np.ndarray) or A.ndim != 2 or A.shape[1] != self.nu or A.shape[0] < 1 or not np.all(np.isfinite(A)):
            raise ConfigError.field("U", V.shown(U), f"an array (K, {self.nu}) of finite numbers, K >= 1")
        return self._rows(A, h)

    def _rows(self, A: np.ndarray, h: float, said: str = "") -> tuple[np.ndarray, np.ndarray]:
        """Each row of ``A`` held for ``h`` seconds (checked inputs), by one cached mapped step
        (:meth:`advance` and :meth:`replay`); ``said`` ends the message of a non-finite state."""
        K = A.shape[0]
        key = ("rows", h, K)
        F = self._steps.get(key)
        if F is None:
            if len(self._steps) >= MAX_CACHED_STEPS:
                self._steps.clear()
            k = max(1, int(np.ceil(h / self.max_step - 1e-9)))
            F = self._step_fn(h / k, k).mapaccum("rigid_plant_rows", K, 2)
            self._steps[key] = F
        X, TH, W = F(self._x, self._theta, A.T)
        X, TH, W = np.asarray(X).T, np.asarray(TH).T, np.asarray(W).T
        if not np.all(np.isfinite(X)):
            raise SolverFailed(f"the plant state became non-finite after t = {self._t:.4g} s{said}")
        self._x, self._theta, self._w = X[-1].copy(), TH[-1].copy(), W[-1].copy()
        self._t += K * h
        return X, W

    @property
    def t(self) -> float:
        """The plant's time (s)."""
        return self._t

    @property
    def state(self) -> np.ndarray:
        """True world state ``[X, Y, phi, Xdot, Ydot, phidot]`` (a copy)."""
        return self._x.copy()

    @property
    def wheel_angles(self) -> np.ndarray:
        """True wheel angles since ``reset`` (rad, a copy)."""
        return self._theta.copy()

    @property
    def wheel_speeds(self) -> np.ndarray:
        """True wheel speeds (rad/s), from the rigid model (no slip)."""
        return self._w.copy()
