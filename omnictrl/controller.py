"""The controller protocol, shared by every controller (the NMPC, the wheel-velocity loop,
feed-forward) and by what drives them (``closed_loop``): one control step, the measured state,
and the reference handling over a preview window.

Nothing here depends on a particular controller, so ``closedloop`` and ``velocity_loop`` need
not import the MPC package.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from . import _display as _d
from .errors import ConfigError
from .inverse import inverse_torques
from .references import Reference, TrajectoryReference
from .trajectory import Trajectory

__all__ = ["ControlStep", "Controller", "DisturbanceAware", "ReferenceWindow", "TrackingController", "check_controller", "check_measurement"]


@dataclass(frozen=True)
class ControlStep:
    """What a controller returns for one sample.

    Attributes
    ----------
    u : numpy.ndarray, shape (n,)
        Torques to apply (N m).
    status : str
        ``"ok"``; otherwise the solve failed, raised or was late and a fallback was used:
        ``"fallback"`` (the previous good plan, for at most its remaining horizon or
        ``MPCOptions.fallback_samples``); ``"safe"`` (no plan left: the reference's
        feed-forward torque, clipped; with obstacles set, braking instead); ``"stop"``
        (``MPCOptions.safe_stop_after`` seconds without a good solve: braking to rest within
        the torque limit; or acting for an obstacle rather than tracking: braking where no
        motion was found that keeps clear, holding when blocked, or following the plan of least
        intrusion where standing would be run into; :mod:`omnictrl.obstacles`). In a
        :class:`~omnictrl.closedloop.ClosedLoopResult` also ``"fault"``: the estimate could
        not be used and the wheels were braked on the encoders (the controller was not called).
    solve_time : float
        Wall time of the step (s).
    x_pred : numpy.ndarray or None, shape (N+1, 6)
        Predicted states over the horizon (MPC only; on ``"fallback"`` the rest of the previous
        plan, shifted and padded with its last node).
    u_pred : numpy.ndarray or None, shape (N, n)
        Predicted torques.
    iterations : int
        Solver iterations (QP iterations for RTI).
    message : str
        Why a fallback happened, if one did (the solver's status or the exception raised).
    """

    u: np.ndarray
    status: str = "ok"
    solve_time: float = 0.0
    x_pred: np.ndarray | None = None
    u_pred: np.ndarray | None = None
    iterations: int = 0
    message: str = ""

    def __repr__(self) -> str:
        """Status, torques, time and iterations; the prediction's length; why a fallback."""
        u = _d.nums(self.u, "N m") if self.u is not None else "none"
        head = f"ControlStep {self.status}: u = {u}, {_d.num(self.solve_time * 1e3, 'ms', 3)}, {self.iterations} iterations"
        pred = f"prediction over {len(self.x_pred) - 1} steps" if self.x_pred is not None else ""
        return _d.block(head, [pred, f"message: {_d.clip(self.message)}" if self.message else ""])


@runtime_checkable
class Controller(Protocol):
    """What :func:`omnictrl.closed_loop` drives: a sampled controller with a reference."""

    dt: float
    nu: int
    reference: Reference | None

    def set_reference(self, reference: Reference, T: float | None = None) -> None: ...

    def reset(self) -> None: ...

    def step(self, x: np.ndarray, t: float) -> ControlStep: ...


@runtime_checkable
class DisturbanceAware(Protocol):
    """A controller that can use an estimator's wheel-torque disturbance estimate (N m; the
    plant acts as if it received ``u + d``): :func:`omnictrl.closed_loop` passes the estimate
    of an estimator that has one before every step (the NMPC uses it when it is offset-free)."""

    def set_disturbance(self, d: np.ndarray | None) -> None: ...


def check_controller(controller: object) -> Controller:
    """``controller`` if it meets the :class:`Controller` protocol, else a ConfigError naming
    every member the protocol asks for (what :func:`omnictrl.closed_loop` and
    :func:`omnictrl.realtime.run` drive)."""
    if not isinstance(controller, Controller):
        raise ConfigError.field("controller", type(controller).__name__, "a controller with dt, nu, reference, set_reference, reset and step (omnictrl.controller.Controller)")
    return controller


def check_measurement(x: object, nx: int = 6) -> np.ndarray:
    """The measured state as a finite float vector, or a ConfigError saying what is wrong."""
    try:
        a = np.asarray(x, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigError.field("x", x, f"a state of {nx} numbers") from None
    if a.size != nx:
        raise ConfigError.field("x", f"{a.size} values", f"{nx} values [X, Y, phi, Xdot, Ydot, phidot]")
    if not np.all(np.isfinite(a)):
        raise ConfigError.field("x", a.tolist(), "finite: the measurement contains NaN or inf (sensor fault?)")
    return a


class ReferenceWindow:
    """Reference states and feed-forward torques over a horizon, tabulated on the control grid
    a chunk at a time, so that each sample only slices arrays (off-grid times are evaluated).

    The tables hold :data:`CHUNK` samples plus the horizon at a time, so that a controller
    set up for a run of hours keeps a bounded memory (tabulating an hour at 200 Hz at once
    took about 300 MB); each chunk is computed when the samples reach it.
    """

    #: Control samples tabulated at a time.
    CHUNK = 4096

    def __init__(self, robot, reference: Reference, dt: float, N: int, T: float | None = None) -> None:
        self.robot, self.reference, self.dt, self.N = robot, reference, dt, N
        self._K = int(math.ceil((T if T is not None else reference.duration) / dt)) + N + 1
        self._k0: int | None = None
        self._X = self._U = None

    def tables(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The states at ``k dt`` for ``k = 0..n`` and the torques at the midpoints ``(k + 1/2) dt``
        for ``k = 0..n-1``: ``(n + 1, 6)`` and ``(n, nu)``."""
        t = np.arange(int(n) + 1) * self.dt
        return self.reference.state(t), inverse_torques(self.robot, self.reference, t[:-1] + 0.5 * self.dt)

    def _load(self, kr: int) -> None:
        k0 = (kr // self.CHUNK) * self.CHUNK
        k1 = min(self._K, k0 + self.CHUNK + self.N)
        t = np.arange(k0, k1 + 1) * self.dt
        self._X = self.reference.state(t)
        self._U = inverse_torques(self.robot, self.reference, t[:-1] + 0.5 * self.dt)
        self._k0 = k0

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        k = t / self.dt
        kr = int(round(k))
        N = self.N
        if abs(k - kr) < 1e-9 and 0 <= kr and kr + N < self._K:
            if self._k0 is None or not (self._k0 <= kr < self._k0 + self.CHUNK):
                self._load(kr)
            i = kr - self._k0
            return self._X[i : i + N + 1], self._U[i : i + N]
        tt = t + np.arange(N + 1) * self.dt
        return self.reference.state(tt), inverse_torques(self.robot, self.reference, tt[:-1] + 0.5 * self.dt)


class TrackingController:
    """Reference handling shared by the controllers (NMPC, VelocityLoop, FeedForward).

    A subclass sets ``robot``, ``dt`` and ``_preview`` (samples of reference it looks ahead),
    defines ``reset()``, calls ``_init_reference`` at the end of its constructor and reads the
    reference with ``_reference_at(t)``.
    """

    _preview: int = 1

    def _init_reference(self, reference) -> None:
        self.reference: Reference | None = None
        self._window: ReferenceWindow | None = None
        if reference is not None:
            self.set_reference(reference)

    def set_reference(self, reference: Reference | Trajectory, T: float | None = None) -> None:
        """Track ``reference`` (a Trajectory is interpolated); ``T`` sizes the lookup table."""
        if isinstance(reference, Trajectory):
            reference = TrajectoryReference(reference)
        if not isinstance(reference, Reference):
            raise ConfigError.field("reference", type(reference).__name__, "a Reference or a Trajectory")
        self.reference = reference
        self._window = ReferenceWindow(self.robot, reference, self.dt, self._preview, T)
        self.reset()

    def _reference_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        if self._window is None:
            raise ConfigError.field("reference", None, f"set ({type(self).__name__}(reference=...) or set_reference) before step()")
        return self._window.at(float(t))
