"""The NMPC's options, weights and backends (the controller protocol itself is in
:mod:`omnictrl.controller`, re-exported here)."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from enum import Enum
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from .. import validation as _V
from .._deprecation import renamed
from ..controller import Controller, ControlStep, ReferenceWindow, TrackingController, check_measurement
from ..errors import ConfigError
from ..ocp import NLPOptions

__all__ = ["DEFAULT_HORIZON", "MPC_NLP", "BackendSolution", "MPCBackend", "ControlStep", "Controller", "MPCWeights", "MPCOptions", "Backend", "ReferenceWindow", "StateValidity", "TrackingController", "check_measurement"]


#: The NMPC's default horizon (intervals): 20 intervals of 50 ms look 1 s ahead.
DEFAULT_HORIZON = 20

#: Defaults of the converged backends' NLP options (:class:`~omnictrl.ocp.NLPOptions`); the
#: time limit, when left at None, is :attr:`MPCOptions.time_limit`.
MPC_NLP = NLPOptions(tol=1e-8, max_iter=200, compiled=False)

#: Renamed MPCOptions keywords (deprecated): old name -> where the value now goes.
_RENAMED = {"nlp_tol": "nlp.tol", "nlp_max_iter": "nlp.max_iter", "compiled_nlp": "nlp.compiled", "max_solve_time": "time_limit"}


class BackendSolution(NamedTuple):
    """What one solve of an NMPC backend returns."""

    x: np.ndarray  #: predicted states, shape (N+1, 6)
    u: np.ndarray  #: predicted torques (N m), shape (N, n)
    ok: bool  #: converged (RTI: the QP was solved) and usable
    message: str  #: why not, when not ok
    iterations: int  #: solver iterations (QP iterations for RTI)


@runtime_checkable
class MPCBackend(Protocol):
    """An NMPC backend: solves the tracking problem from a guess, keeps its own warm start."""

    def solve(
        self, x0: np.ndarray, xbar: np.ndarray, ubar: np.ndarray, xref: np.ndarray, uref: np.ndarray, d: np.ndarray | None = None
    ) -> BackendSolution:
        """The plan from measured state ``x0``, guess ``(xbar, ubar)``, reference ``(xref, uref)``
        and estimated torque offset ``d`` (N m)."""
        ...

    def reset(self) -> None:
        """Forget the warm start (duals, previous solution)."""
        ...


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


#: ``MPCOptions.rti_qp``'s values.
RTI_QP_SOLVERS = ("auto", "ip", "osqp")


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
        OSQP absolute and relative tolerance (with ``rti_qp="osqp"``, or ``"auto"`` without
        a compiled linearisation). OSQP runs only in samples where a torque or
        wheel-speed bound is active (see ``rti_riccati``); with ``osqp_polishing`` its result is
        then exact once the active bounds are identified, so 1e-3 suffices.
    osqp_check_termination : int
        Check OSQP's termination every this many iterations.
    osqp_max_iter : int
    osqp_polishing : bool
        Polish OSQP's solution (one reduced KKT solve with the active bounds as equalities):
        exact where ADMM alone stops at ``osqp_eps``. OSQP runs only in samples where the
        Riccati step is not feasible (``rti_riccati``), so this costs little.
    rti_riccati : bool
        RTI: solve the QP without its bounds by a compiled Riccati recursion first (20-50 us);
        if that step keeps every torque and wheel-speed bound it is the QP's exact solution and
        OSQP is skipped (the step then counts as one QP iteration). Exact steps are what let
        RTI track to micrometres on a good model and make results independent of bounds that
        are never reached. ``False``: OSQP every sample, as before.
    nlp : NLPOptions or None
        Options of the converged backends' NLP: ``tol`` (default 1e-8), ``max_iter`` (200),
        ``compiled`` (compile the NLP to C: first build tens of seconds, then cached; default
        False), ``time_limit`` (default :attr:`time_limit`); see :data:`MPC_NLP`. Replaces
        ``nlp_tol``, ``nlp_max_iter`` and ``compiled_nlp``, accepted for one release with a
        DeprecationWarning.
    compiled : bool
        Compile the RTI linearisation to C (once, cached on disk; ~1 s).
    time_budget : float or None
        Seconds a solve may take; a later solve is discarded and the fallback used, as a real
        controller would have to (``None``: no budget).
    offset_free : float
        Gain in [0, 1] of an offset estimator (0: off). Each sample the one-step prediction
        error of the velocities is mapped back to a constant torque offset ``d`` that the
        plant adds to every command (unmodelled friction, mass error), filtered with this gain;
        the prediction then uses ``u + d`` and the cost penalises ``u + d - tau_ref``. This
        gives the controller integral action against model error. With an estimator in the
        loop that estimates ``d`` (``closed_loop(..., estimator=EKF(...))``), its estimate
        replaces this one (see :meth:`NMPC.set_disturbance`); any gain > 0 turns that on.
    fallback_samples : int or None
        After a failed solve, the previous good plan is followed for at most this many samples
        (``None``: its remaining horizon, ``horizon - 1``; larger values are cut to that, since
        beyond its horizon a plan only repeats its last torque; 0: never). After it, the
        reference's feed-forward torque, clipped to the limit.
    safe_stop_after : float or None
        Seconds without a good solve after which the controller brakes to rest (within the
        torque limit, decelerating without reversing, so the wheel speeds fall towards zero)
        instead of using feed-forward; ``None``: never stop. The first good solve resumes
        tracking.
    time_limit : float
        Wall-time limit of one solver call (s; formerly ``max_solve_time``, accepted for one
        release with a DeprecationWarning): IPOPT ``max_wall_time`` and ``max_cpu_time``,
        OSQP ``time_limit`` (the RTI's interior point, ``rti_qp``, is bounded by its iteration
        cap instead); sqpmethod, which has no time option, through an iteration callback
        (checked between iterations, so it can end one iteration late; its QPs are capped at
        200 qrqp iterations). FATROP has no time option and does not call the callback: it is
        bounded by ``nlp.max_iter`` and by the measurement checks below, which keep out the
        states on which it was seen not to return. A late solve is a fallback like any other
        failure; ``time_budget`` is the (softer) real-time deadline.
    valid_position : float
        Largest ``|X|``, ``|Y|`` accepted in a measurement (m); beyond it ``step`` raises a
        ConfigError before solving (a sensor or units fault, not a state to control).
    valid_heading : float
        Largest ``|phi|`` accepted (rad); 1e6 rad is ~160 000 turns, and beyond ~1e15 the
        heading has no digits left below one turn.
    valid_speed_factor : float
        Largest measured wheel speed accepted, as a multiple of ``Limits.omega_max`` (10:
        10 m/s at the rim for the default 25 rad/s and r = 0.04 m, far beyond what the drives
        can do). Wheel speeds bound the body twist (``A`` has full row rank).
    valid_wheel_speed : float
        The same bound in rad/s when ``omega_max`` is infinite (no wheel-speed limit).
    extra : dict
        Raw solver settings, given as they are: OSQP settings for RTI (they override the
        defaults above), nlpsol options for the converged backends.
    obstacles : int
        Obstacle slots (circles and walls; :meth:`NMPC.set_obstacles`,
        :mod:`omnictrl.obstacles`), 0 to 64; 0 (the default) builds the problem without
        them. The RTI and IPOPT backends take them; FATROP and sqpmethod do not.
    obstacle_margin : float
        Clearance kept between the robot's footprint and an obstacle (m), >= 0.
    obstacle_penalty : float
        Weight of the obstacle rows' L1 slacks (per m of clearance given up), > 0: large
        enough that a motion keeping clear is never traded for tracking.
    obstacle_nearest : int
        RTI: each interval carries the rows of its this many nearest obstacles (by the
        linearisation's clearance), 1 to 64, so the QP's size does not grow with the count;
        the plan is then checked against all of them.
    rti_qp : {"auto", "ip", "osqp"}
        RTI: the solver of the QP with its bounds, where the Riccati step breaks one.
        ``"ip"``: the exported C step's interior point (:mod:`omnictrl.mpc.ipqp`), compiled
        once into the cache: its iterations capped (30), each costing the same whatever is
        active, certified by its KKT residuals, the wheel-speed and supply rows soft with an
        exact penalty (so it stays solvable where a state is already beyond a bound), the
        step's torques those of ``omnictrl.export.to_c``. It has no time limit: its
        iteration cap bounds it. ``"osqp"``: OSQP (speed rows hard; ``osqp_*`` and
        ``time_limit`` apply), and HPIPM through CasADi for the obstacle rows. ``"auto"``
        (default): the interior point where the linearisation is compiled (``compiled``, the
        default), ``"osqp"`` with ``compiled=False``. Without a working C compiler (one
        warning) ``"ip"`` and ``"auto"`` are ``"osqp"``.
    """

    substeps: int = 1
    rti_iterations: int = 1
    rti_tol: float = 1e-8
    osqp_eps: float = 1e-3
    osqp_check_termination: int = 5
    osqp_max_iter: int = 4000
    osqp_polishing: bool = True
    rti_riccati: bool = True
    nlp: NLPOptions | None = None
    compiled: bool = True
    time_budget: float | None = None
    offset_free: float = 0.0
    fallback_samples: int | None = None
    safe_stop_after: float | None = None
    time_limit: float = 1.0
    valid_position: float = 1e6
    valid_heading: float = 1e6
    valid_speed_factor: float = 10.0
    valid_wheel_speed: float = 1000.0
    extra: dict = field(default_factory=dict)
    obstacles: int = 0
    obstacle_margin: float = 0.05
    obstacle_penalty: float = 1e5
    obstacle_nearest: int = 4
    rti_qp: str = "auto"

    def __post_init__(self) -> None:
        for f in ("substeps", "rti_iterations", "osqp_max_iter", "osqp_check_termination"):
            object.__setattr__(self, f, _V.integer(f"MPCOptions.{f}", getattr(self, f), minimum=1))
        if self.nlp is None:
            object.__setattr__(self, "nlp", NLPOptions())
        elif not isinstance(self.nlp, NLPOptions):
            raise ConfigError.field("MPCOptions.nlp", _V.shown(self.nlp), "an NLPOptions (omnictrl.ocp.NLPOptions) or None")
        for f in ("rti_tol", "osqp_eps"):
            object.__setattr__(self, f, _V.positive(f"MPCOptions.{f}", getattr(self, f)))
        for f in ("osqp_polishing", "rti_riccati"):
            object.__setattr__(self, f, _V.flag(f"MPCOptions.{f}", getattr(self, f)))
        object.__setattr__(self, "offset_free", _V.in_range("MPCOptions.offset_free", self.offset_free, 0.0, 1.0, unit="gain, 0: off"))
        if self.time_budget is not None:
            object.__setattr__(self, "time_budget", _V.nonnegative("MPCOptions.time_budget", self.time_budget, unit="s, or None"))
        if self.fallback_samples is not None:
            object.__setattr__(self, "fallback_samples", _V.integer("MPCOptions.fallback_samples", self.fallback_samples, minimum=0))
        if self.safe_stop_after is not None:
            object.__setattr__(self, "safe_stop_after", _V.nonnegative("MPCOptions.safe_stop_after", self.safe_stop_after, unit="s, or None"))
        for f, unit in (("time_limit", "s"), ("valid_position", "m"), ("valid_heading", "rad"), ("valid_wheel_speed", "rad/s")):
            object.__setattr__(self, f, _V.positive(f"MPCOptions.{f}", getattr(self, f), unit=unit))
        object.__setattr__(self, "valid_speed_factor", _V.in_range("MPCOptions.valid_speed_factor", self.valid_speed_factor, 1.0, 1e6, unit="multiple of omega_max"))
        object.__setattr__(self, "obstacles", _V.integer("MPCOptions.obstacles", self.obstacles, minimum=0, maximum=64))
        object.__setattr__(self, "obstacle_margin", _V.nonnegative("MPCOptions.obstacle_margin", self.obstacle_margin, unit="m"))
        object.__setattr__(self, "obstacle_penalty", _V.positive("MPCOptions.obstacle_penalty", self.obstacle_penalty, unit="per m of slack"))
        object.__setattr__(self, "obstacle_nearest", _V.integer("MPCOptions.obstacle_nearest", self.obstacle_nearest, minimum=1, maximum=64))
        if self.rti_qp not in RTI_QP_SOLVERS:
            raise ConfigError.field("MPCOptions.rti_qp", _V.shown(self.rti_qp), " or ".join(repr(v) for v in RTI_QP_SOLVERS))

    def nlp_options(self) -> NLPOptions:
        """The converged backends' NLP options with every default filled in: :attr:`nlp` over
        :data:`MPC_NLP`, the time limit :attr:`time_limit` unless ``nlp`` sets one, and
        :attr:`extra` under ``nlp.extra``."""
        resolved = self.nlp.with_defaults(replace(MPC_NLP, time_limit=self.time_limit))
        return replace(resolved, extra={**self.extra, **(resolved.extra or {})})

    def __getattr__(self, name: str):
        """The deprecated names, read (``options.nlp_tol`` is ``options.nlp_options().tol``)."""
        if name in _RENAMED:
            renamed(f"MPCOptions.{name}", f"MPCOptions.{_RENAMED[name]}")
            return self.time_limit if name == "max_solve_time" else getattr(self.nlp_options(), _RENAMED[name].split(".")[1])
        raise AttributeError(f"'MPCOptions' object has no attribute {name!r}")


def _accepting_renamed(init):
    """``MPCOptions.__init__`` taking the deprecated keywords (:data:`_RENAMED`) for one release."""

    @functools.wraps(init)
    def __init__(self, *args, **kwargs) -> None:
        nlp_kw = {}
        nlp = kwargs.get("nlp")
        for old in [k for k in kwargs if k in _RENAMED and _RENAMED[k].startswith("nlp.")]:
            f = _RENAMED[old].split(".")[1]
            if isinstance(nlp, NLPOptions) and getattr(nlp, f) is not None:
                raise ConfigError.field(f"MPCOptions.{old}", _V.shown(kwargs[old]), f"left out when nlp sets {f} (it is that field's old name)")
        for old in [k for k in kwargs if k in _RENAMED]:
            value, new = kwargs.pop(old), _RENAMED[old]
            if old == "max_solve_time":
                renamed("MPCOptions(max_solve_time=...)", "MPCOptions(time_limit=...)")
                if "time_limit" in kwargs:
                    raise ConfigError.field("MPCOptions.max_solve_time", value, "left out when time_limit is given (it is its old name)")
                kwargs["time_limit"] = value
            else:
                renamed(f"MPCOptions({old}=...)", f"MPCOptions(nlp=NLPOptions({new.split('.')[1]}=...))")
                nlp_kw[new.split(".")[1]] = value
        if nlp_kw:
            if nlp is not None and not isinstance(nlp, NLPOptions):
                raise ConfigError.field("MPCOptions.nlp", _V.shown(nlp), "an NLPOptions (omnictrl.ocp.NLPOptions) or None")
            kwargs["nlp"] = replace(nlp or NLPOptions(), **nlp_kw)
        init(self, *args, **kwargs)

    return __init__


MPCOptions.__init__ = _accepting_renamed(MPCOptions.__init__)


class StateValidity:
    """The range of measured states the prediction model is fit for: far outside it a state is
    a sensor or units fault, and solvers can fail to return on it (FATROP did not return at
    speeds of 1e5 m/s and beyond, at |X| = 1e9 m or at phi = 1e300 rad), so it is refused
    before any solve.

    Parameters
    ----------
    robot : OmniRobot
        Gives the wheel layout ``A`` and the wheel radius ``r`` (wheel speeds
        ``omega = (R(phi) A)^T qdot / r``, rad/s).
    limits : Limits
        ``omega_max`` scales the speed bound.
    options : MPCOptions
        ``valid_position`` (m), ``valid_heading`` (rad), ``valid_speed_factor``,
        ``valid_wheel_speed`` (rad/s, used when ``omega_max`` is infinite).
    """

    def __init__(self, robot, limits, options: MPCOptions) -> None:
        # Rows of A^T / r as Python floats: for 3-4 wheels plain arithmetic is several times
        # faster than a NumPy product, and this runs every sample.
        self._rows = [tuple(float(v) for v in row) for row in np.asarray(robot.A, dtype=float).T / float(robot.params.r)]
        self.position, self.heading = options.valid_position, options.valid_heading
        om = float(limits.omega_max)
        if math.isfinite(om):
            self.wheel_speed = options.valid_speed_factor * om
            self._why = f"{options.valid_speed_factor:g} x the wheel-speed limit {om:g} rad/s"
        else:
            self.wheel_speed = options.valid_wheel_speed
            self._why = "MPCOptions.valid_wheel_speed (no wheel-speed limit set)"

    def check(self, x: np.ndarray) -> None:
        """Raise a ConfigError naming the bound that the finite state ``x`` breaks."""
        if abs(float(x[0])) > self.position or abs(float(x[1])) > self.position:
            raise ConfigError.field("x[X, Y]", [float(x[0]), float(x[1])], f"within +-{self.position:g} m (MPCOptions.valid_position)")
        if abs(x[2]) > self.heading:
            raise ConfigError.field("x[phi]", float(x[2]), f"within +-{self.heading:g} rad (MPCOptions.valid_heading)")
        phi, xd, yd, wz = float(x[2]), float(x[3]), float(x[4]), float(x[5])
        c, s = math.cos(phi), math.sin(phi)
        vx, vy = c * xd + s * yd, -s * xd + c * yd  # R(phi)^T qdot
        w = max(abs(a * vx + b * vy + d * wz) for a, b, d in self._rows)
        if not w <= self.wheel_speed:
            raise ConfigError.field(
                "x[Xdot, Ydot, phidot]",
                [float(v) for v in x[3:]],
                f"wheel speeds within {self.wheel_speed:g} rad/s ({self._why}); these give {w:.3g} rad/s",
            )
