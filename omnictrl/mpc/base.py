"""Types shared by the controllers: the controller protocol, one control step, MPC options."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import ConfigError
from ..references import Reference, TrajectoryReference
from ..trajectory import Trajectory

__all__ = ["ControlStep", "Controller", "MPCWeights", "MPCOptions", "Backend", "ReferenceWindow", "TrackingController", "check_measurement"]


@dataclass(frozen=True)
class ControlStep:
    """What a controller returns for one sample.

    Attributes
    ----------
    u : numpy.ndarray, shape (n,)
        Torques to apply (N m).
    status : str
        ``"ok"``; ``"fallback"`` (the solve failed or was late: the shifted previous plan is
        used); ``"safe"`` (no plan left: the reference's feed-forward torque, clipped).
    solve_time : float
        Wall time of the step (s).
    x_pred : numpy.ndarray or None, shape (N+1, 6)
        Predicted states over the horizon (MPC only).
    u_pred : numpy.ndarray or None, shape (N, n)
        Predicted torques.
    iterations : int
        Solver iterations (QP iterations for RTI).
    message : str
        Why a fallback happened, if one did.
    """

    u: np.ndarray
    status: str = "ok"
    solve_time: float = 0.0
    x_pred: np.ndarray | None = None
    u_pred: np.ndarray | None = None
    iterations: int = 0
    message: str = ""


@runtime_checkable
class Controller(Protocol):
    """What :func:`omnictrl.closed_loop` drives: a sampled controller with a reference."""

    dt: float
    nu: int
    reference: Reference | None

    def set_reference(self, reference: Reference, T: float | None = None) -> None: ...

    def reset(self) -> None: ...

    def step(self, x: np.ndarray, t: float) -> ControlStep: ...


class Backend(str, Enum):
    """How the NMPC solves its problem each sample."""

    #: Real-time iteration: one Gauss-Newton SQP step on the multiple-shooting QP, by OSQP.
    RTI = "rti"
    #: Fully converged NLP, IPOPT.
    IPOPT = "ipopt"
    #: Fully converged NLP, FATROP (structure-exploiting interior point).
    FATROP = "fatrop"
    #: Fully converged NLP, CasADi's SQP method with the qrqp QP solver.
    SQP = "sqpmethod"


def _diag(name: str, value, n: int) -> tuple[float, ...]:
    a = np.broadcast_to(np.asarray(value, dtype=float), (n,)) if np.ndim(value) == 0 else np.asarray(value, dtype=float).reshape(-1)
    if a.size != n or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ConfigError.field(name, value, f"{n} non-negative finite weights (or one for all)")
    return tuple(float(v) for v in a)


@dataclass(frozen=True)
class MPCWeights:
    """Tracking weights of the NMPC cost.

    Stage cost ``(x - x_ref)^T Q (x - x_ref) + (tau - tau_ref)^T R (tau - tau_ref)``, terminal
    ``terminal * (x_N - x_ref,N)^T Q (x_N - x_ref,N)``; ``tau_ref`` is the reference's
    inverse-dynamics torque, so R damps deviation from the feed-forward, not torque itself.

    Parameters
    ----------
    Q : float or sequence of 6 float
        State weights for ``[X, Y, phi, Xdot, Ydot, phidot]`` (1/m^2, 1/rad^2, s^2/m^2, ...).
    R : float or sequence of n float
        Torque weights (1/(N m)^2).
    terminal : float
        Terminal weight as a multiple of Q; 0 drops the terminal cost.
    """

    Q: tuple = (400.0, 400.0, 200.0, 4.0, 4.0, 2.0)
    R: float | tuple = 20.0
    terminal: float = 10.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "Q", _diag("MPCWeights.Q", self.Q, 6))
        if not (math.isfinite(float(self.terminal)) and float(self.terminal) >= 0):
            raise ConfigError.field("MPCWeights.terminal", self.terminal, "a non-negative multiple of Q")

    def R_diag(self, n: int) -> np.ndarray:
        return np.array(_diag("MPCWeights.R", self.R, n))


@dataclass(frozen=True)
class MPCOptions:
    """Numerical options of the NMPC.

    Parameters
    ----------
    substeps : int
        RK4 steps per control period in the prediction model.
    rti_iterations : int
        SQP iterations per sample for the RTI backend (1 is real-time iteration proper; more
        iterate towards the converged solution).
    rti_tol : float
        Stop RTI iterations early when the largest step is below this.
    osqp_eps : float
        OSQP absolute and relative tolerance (1e-3: the RTI step is itself inexact; on the
        lemniscate the tracking error is the same as with 1e-5, at 0.6 of the time).
    osqp_check_termination : int
        Check OSQP's termination every this many iterations.
    osqp_max_iter : int
    nlp_tol : float
        Tolerance of the converged backends.
    nlp_max_iter : int
    compiled : bool
        Compile the RTI linearisation to C (once, cached on disk; ~1 s).
    compiled_nlp : bool
        Compile the converged backends' NLP to C (first build tens of seconds, then cached).
    time_budget : float or None
        Seconds a solve may take; a later solve is discarded and the fallback used, as a real
        controller would have to (``None``: no budget).
    offset_free : float
        Gain in [0, 1] of an offset estimator (0: off). Each sample the one-step prediction
        error of the velocities is mapped back to a constant torque offset ``d`` that the
        plant adds to every command (unmodelled friction, mass error), filtered with this gain;
        the prediction then uses ``u + d`` and the cost penalises ``u + d - tau_ref``. This
        gives the controller integral action against model error.
    extra : dict
        Raw solver settings, given as they are: OSQP settings for RTI (they override the
        defaults above), nlpsol options for the converged backends.
    """

    substeps: int = 1
    rti_iterations: int = 1
    rti_tol: float = 1e-8
    osqp_eps: float = 1e-3
    osqp_check_termination: int = 5
    osqp_max_iter: int = 4000
    nlp_tol: float = 1e-8
    nlp_max_iter: int = 200
    compiled: bool = True
    compiled_nlp: bool = False
    time_budget: float | None = None
    offset_free: float = 0.0
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        for f in ("substeps", "rti_iterations", "osqp_max_iter", "nlp_max_iter", "osqp_check_termination"):
            v = getattr(self, f)
            if not isinstance(v, int) or v < 1:
                raise ConfigError.field(f"MPCOptions.{f}", v, "an integer >= 1")
        for f in ("rti_tol", "osqp_eps", "nlp_tol"):
            v = getattr(self, f)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError.field(f"MPCOptions.{f}", v, "positive")
        if not (0.0 <= self.offset_free <= 1.0):
            raise ConfigError.field("MPCOptions.offset_free", self.offset_free, "a gain in [0, 1] (0: off)")
        if self.time_budget is not None and not (self.time_budget >= 0):
            raise ConfigError.field("MPCOptions.time_budget", self.time_budget, "None or a non-negative time (s)")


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
    """Reference states and feed-forward torques over a horizon, tabulated once on the
    control grid so that each sample only slices arrays (off-grid times are evaluated)."""

    def __init__(self, robot, reference: Reference, dt: float, N: int, T: float | None = None) -> None:
        from ..inverse import inverse_torques

        self.robot, self.reference, self.dt, self.N = robot, reference, dt, N
        K = int(math.ceil((T if T is not None else reference.duration) / dt)) + N + 1
        t = np.arange(K + 1) * dt
        self._X = reference.state(t)
        self._U = inverse_torques(robot, reference, t[:-1] + 0.5 * dt)
        self._K = K

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        from ..inverse import inverse_torques

        k = t / self.dt
        kr = int(round(k))
        N = self.N
        if abs(k - kr) < 1e-9 and 0 <= kr and kr + N < self._K:
            return self._X[kr : kr + N + 1], self._U[kr : kr + N]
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
