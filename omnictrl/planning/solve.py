"""Which solver runs a plan: NLP assembly, IPOPT / FATROP, results and diagnosis.

The NLP is laid out stage by stage, ``s_0, v_0, s_1, v_1, ..., s_N``, and its constraints
likewise: for each stage first the gap-closing equality ``s_{k+1} - gap(s_k, v_k)``, then the
stage's own constraints. FATROP's structure detection needs exactly that order; IPOPT does
not care. A free final time is carried as a stage state (``T_{k+1} = T_k``, each interval
``T / N`` long), so the cost and all constraints stay stage-wise. The NLP is assembled by
:class:`omnictrl.ocp.StagewiseNLP`, as the converged NMPC's is.

A converged NLP is not yet a plan: :meth:`Planner.solve` returns ``solved`` only after the
plan passes its own check (:mod:`omnictrl.planning.verify`: a fine replay of the torques as
held, within tolerance of the nodes, clear of every obstacle by the margin, within every
limit), refining and re-solving when it fails; infeasibility that can be proven before
solving (no gap between obstacles, too short a duration) is reported without a solve
(:mod:`omnictrl.planning.freespace`).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from enum import Enum
from pathlib import Path
from typing import NamedTuple

import casadi as ca
import numpy as np

from .. import _display as _d
from ..codegen import DEFAULT_FLAGS
from ..errors import ConfigError, SolverFailed
from ..fileio import dumps, savez, write_json
from ..fileio import strict as _strict_json
from ..geometry import footprint_radius
from ..model import OmniRobot
from ..ocp import StagewiseNLP, describe_violations
from ..params import Limits
from ..references import TrajectoryReference
from ..simulate import simulate
from ..trajectory import RESULT_KIND_KEY, Trajectory, read_npz
from .freespace import FreeSpacePath, MotionBounds, free_space_path
from .problem import Objective, Obstacle, PlanProblem, Waypoint
from .transcription import DirectCollocation, MultipleShooting, Stage, Transcription
from .verify import Verification, VerifyOptions, verify_plan

__all__ = ["Solver", "SolverOptions", "PlanStatus", "PlanResult", "Planner", "plan", "VerifyOptions", "Verification"]

log = logging.getLogger(__name__)


class Solver(str, Enum):
    """NLP solvers shipped with the casadi wheel."""

    IPOPT = "ipopt"
    #: Structure-exploiting interior point for optimal control (Riccati-based linear algebra).
    FATROP = "fatrop"


class PlanStatus(str, Enum):
    """Outcome of a plan.

    ``SOLVED`` means the solver converged *and* the plan passed its own check
    (:func:`~omnictrl.planning.verify.verify_plan`: fine replay within tolerance, every
    clearance and limit kept); ``VERIFICATION_FAILED`` means the solver converged but the plan
    failed that check even after refinement: the message says what failed, when and where.
    """

    SOLVED = "solved"
    INFEASIBLE = "infeasible"
    MAX_ITER = "max_iter"
    FAILED = "failed"
    VERIFICATION_FAILED = "verification_failed"


@dataclass(frozen=True)
class SolverOptions:
    """Options of the NLP solve.

    Parameters
    ----------
    tol : float
        Convergence tolerance of the solver.
    max_iter : int
        Iteration limit.
    compiled : bool
        Compile the NLP's functions to C (JIT) and keep the compiled solver in the disk cache
        (:func:`omnictrl.codegen.default_cache_dir`): the first build of a problem structure
        takes 10-30 s, later builds load in well under a second, and each solve is several
        times faster.
    verbose : bool
        Print the solver's iteration log.
    mu_init : float
        Initial barrier parameter of both interior-point solvers. 1e-2 (instead of the
        solvers' 1e-1) saves about a third of the iterations on the planning problems here.
    jit_flags : tuple of str
        C compiler flags for ``compiled=True``.
    extra : dict
        Raw options for the CasADi nlpsol, passed as given (e.g. ``{"ipopt.linear_solver":
        "ma27"}``), for what the fields above do not cover.
    """

    tol: float = 1e-7
    max_iter: int = 1000
    compiled: bool = False
    verbose: bool = False
    mu_init: float = 1e-2
    jit_flags: tuple[str, ...] = DEFAULT_FLAGS
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tol) and self.tol > 0):
            raise ConfigError.field("SolverOptions.tol", self.tol, "positive")
        if not isinstance(self.max_iter, int) or self.max_iter < 1:
            raise ConfigError.field("SolverOptions.max_iter", self.max_iter, "an integer >= 1")


@dataclass(frozen=True)
class PlanResult:
    """A plan: the trajectory and how the solve went.

    Attributes
    ----------
    trajectory : Trajectory
        States at the N + 1 nodes, the N torques held over each interval, wheel speeds.
    status : PlanStatus
    message : str
        What happened, in words; for a failure, which constraints could not be met and a hint.
    iterations : int
    solve_time : float
        Wall time of the NLP solve (s), without building.
    build_time : float
        Wall time to build (or load) the solver (s).
    cost : float
        Objective value at the returned point.
    T : float
        Final time (s).
    violations : list of dict
        The worst constraint violations at the returned point (``name``, ``amount``).
    solver, method : str
    problem : PlanProblem
        The problem actually solved (after refinement its ``N`` may exceed the one asked for).
    verification : Verification or None
        The figures of the plan's self-check on a fine replay (None when no plan was
        computed, e.g. an infeasibility proven before solving).
    refinements : int
        How many times the plan was refined and solved again after failing its check.
    substeps : int or None
        RK4 substeps per interval of the returned plan (multiple shooting).
    """

    trajectory: Trajectory
    status: PlanStatus
    message: str
    iterations: int
    solve_time: float
    build_time: float
    cost: float
    T: float
    violations: list
    solver: str
    method: str
    problem: PlanProblem
    raw: np.ndarray = field(repr=False, default=None)  # the NLP's primal solution (warm start)
    verification: Verification | None = None
    refinements: int = 0
    substeps: int | None = None

    def __repr__(self) -> str:
        """Status, T, cost, the solver's effort and the self-check's figures in a few lines."""
        head = f"PlanResult: {self.status.value}"
        if self.raw is None:
            return _d.block(head + ", no plan computed", [f"message: {_d.clip(self.message)}"])
        pr = self.problem
        head += f", T = {_d.num(self.T, 's')}, N = {pr.N}, objective {pr.objective.value}, cost {_d.num(self.cost)}"
        effort = (
            f"{self.solver}, {self.method}: {self.iterations} iterations, solve {_d.num(self.solve_time, 's', 3)}, "
            f"build {_d.num(self.build_time, 's', 3)}, refinements {self.refinements}"
        )
        v = self.verification
        check = "not verified" if v is None else (
            f"replay check {'passed' if v.passed else 'FAILED'}: deviation {_d.num(v.max_deviation, 'm', 3)}, "
            + ("no obstacles" if v.clearance_obstacle is None else f"min clearance {_d.num(v.min_clearance, 'm')}")
            + f", worst limit ratio {v.worst_limit_ratio:.4f} ({v.worst_limit})"
        )
        # A solved plan's message says what the lines above say; a failure's is the diagnosis.
        return _d.block(head, [effort, check, "" if self.success else f"message: {_d.clip(self.message)}"])

    @property
    def success(self) -> bool:
        return self.status is PlanStatus.SOLVED

    @property
    def max_replay_deviation(self) -> float | None:
        """Largest node-to-replay distance (m) of the self-check, None without one."""
        return None if self.verification is None else self.verification.max_deviation

    @property
    def min_clearance(self) -> float | None:
        """Smallest footprint-to-obstacle gap (m) on the fine replay, None without a check."""
        return None if self.verification is None else self.verification.min_clearance

    @property
    def worst_limit_ratio(self) -> float | None:
        """Largest torque or wheel-speed ratio to its limit on the replay, None without a check."""
        return None if self.verification is None else self.verification.worst_limit_ratio

    def line(self) -> str:
        """Status, T and the verification figures in one line."""
        if self.raw is None:
            return f"{self.status.value}: no plan computed"
        v = "not verified" if self.verification is None else self.verification.line()
        return f"{self.status.value}: T = {self.T:.4f} s, N = {self.problem.N}, {v}"

    def summary(self) -> dict:
        """Plain-data summary (strict-JSON-ready: a cost that does not exist is None, with the reason)."""
        tr = self.trajectory
        ver = self.verification.summary() if self.verification is not None else None
        out = {
            "status": self.status.value,
            "success": self.success,
            "message": self.message,
            "objective": self.problem.objective.value,
            "cost": self.cost if math.isfinite(self.cost) else None,
            "T [s]": self.T,
            "N": self.problem.N,
            "substeps": self.substeps,
            "refinements": self.refinements,
            "solver": self.solver,
            "method": self.method,
            "iterations": self.iterations,
            "solve time [s]": self.solve_time,
            "build time [s]": self.build_time,
            "peak torque [N m]": float(np.abs(tr.u).max()) if tr.K else 0.0,
            "peak wheel speed [rad/s]": float(np.abs(tr.omega).max()),
            "violations": self.violations,
            "max replay deviation [m]": None if ver is None else ver["max replay deviation [m]"],
            "min clearance on replay [m]": None if ver is None else ver["min clearance on replay [m]"],
            "worst limit ratio": None if ver is None else ver["worst limit ratio"],
            "verification": ver if ver is not None else {"passed": False, "reason": "no plan was computed"},
        }
        if not math.isfinite(self.cost):
            out["cost reason"] = "no plan was computed" if self.raw is None else "the objective is not finite at the returned point"
        return _strict_json(out)

    def to_json(self, path: str | Path) -> Path:
        """Write :meth:`summary` to ``path`` (strict JSON, atomically)."""
        return write_json(path, self.summary())

    def to_npz(self, path: str | Path) -> Path:
        """Write the whole result to a NumPy ``.npz`` file (atomically, no pickled objects).

        The file holds the trajectory under the keys of :meth:`Trajectory.to_npz` (so
        ``Trajectory.from_npz`` reads it too), the solve's figures, the problem (start, goal,
        obstacles, margin, limits, ...), the verification with its fine replay, the NLP's
        primal solution and :meth:`summary` as strict JSON text (``summary_json``). ``.npz``
        is appended to a name without it. :meth:`from_npz` reads it back.
        """
        path = Path(path)
        path = path if path.suffix == ".npz" else path.with_name(path.name + ".npz")
        tr, pb = self.trajectory, self.problem
        a: dict[str, np.ndarray] = {
            RESULT_KIND_KEY: np.array("PlanResult"),
            "format": np.array(1),
            "t": tr.t, "x": tr.x, "u": tr.u, "omega": tr.omega, "name": np.array(tr.name),
            "status": np.array(self.status.value),
            "message": np.array(self.message),
            "iterations": np.array(int(self.iterations)),
            "solve_time": np.array(float(self.solve_time)),
            "build_time": np.array(float(self.build_time)),
            "cost": np.array(float(self.cost)),
            "T": np.array(float(self.T)),
            "violation_names": np.array([str(v["name"]) for v in self.violations], dtype=str).reshape(-1),
            "violation_amounts": np.array([float(v["amount"]) for v in self.violations], dtype=float),
            "solver": np.array(self.solver),
            "method": np.array(self.method),
            "refinements": np.array(int(self.refinements)),
            "problem.start": np.array(pb.start), "problem.goal": np.array(pb.goal),
            "problem.objective": np.array(pb.objective.value),
            "problem.N": np.array(pb.N),
            "problem.T_bounds": np.array(pb.T_bounds),
            "problem.obstacles": np.array([[o.x, o.y, o.radius] for o in pb.obstacles], dtype=float).reshape(-1, 3),
            "problem.margin": np.array(pb.margin),
            # A waypoint without a heading has phi NaN.
            "problem.waypoints": np.array([[w.x, w.y, math.nan if w.phi is None else w.phi, w.at] for w in pb.waypoints], dtype=float).reshape(-1, 4),
            "problem.weight_names": np.array(list(pb.weights), dtype=str).reshape(-1),
            "problem.weight_values": np.array(list(pb.weights.values()), dtype=float),
            "problem.copper_loss": np.array(pb.copper_loss),
            "summary_json": np.array(dumps(self.summary())),
        }
        # Optional values are absent keys (None).
        for key, v in (("substeps", self.substeps), ("raw", self.raw), ("problem.T", pb.T), ("problem.robot_radius", pb.robot_radius), ("problem.fixed_heading", pb.fixed_heading)):
            if v is not None:
                a[key] = np.asarray(v)
        if pb.limits is not None:
            a["problem.tau_max"], a["problem.omega_max"] = np.array(pb.limits.tau_max), np.array(pb.limits.omega_max)
        ver = self.verification
        if ver is not None:
            for f in fields(ver):
                v = getattr(ver, f.name)
                if f.name == "replay" or v is None:
                    continue
                a[f"verification.{f.name}"] = np.array(v, dtype=str).reshape(-1) if isinstance(v, list) else np.asarray(v)
            if ver.replay is not None:
                rp = ver.replay
                a |= {"replay.t": rp.t, "replay.x": rp.x, "replay.u": rp.u, "replay.omega": rp.omega, "replay.name": np.array(rp.name)}
        return savez(path, **a)

    @classmethod
    def from_npz(cls, path: str | Path) -> PlanResult:
        """Read a file written by :meth:`to_npz`.

        Raises
        ------
        ConfigError
            The file is missing, unreadable, or not a plan result written by :meth:`to_npz`.
        """
        d = read_npz(path, name="PlanResult.from_npz(path)")
        kind = str(d[RESULT_KIND_KEY]) if RESULT_KIND_KEY in d else "no result type (not written by PlanResult.to_npz)"
        if kind != "PlanResult":
            raise ConfigError.field(f"{path}: {RESULT_KIND_KEY}", kind, "'PlanResult' (a file written by PlanResult.to_npz)")

        def opt(key):
            return d[key].item() if key in d else None

        limits = Limits(tau_max=float(d["problem.tau_max"]), omega_max=float(d["problem.omega_max"])) if "problem.tau_max" in d else None
        problem = PlanProblem(
            start=d["problem.start"], goal=d["problem.goal"], objective=str(d["problem.objective"]), T=opt("problem.T"),
            N=int(d["problem.N"]), T_bounds=tuple(float(v) for v in d["problem.T_bounds"]), limits=limits,
            obstacles=tuple(Obstacle(*map(float, o)) for o in d["problem.obstacles"]), robot_radius=opt("problem.robot_radius"),
            margin=float(d["problem.margin"]),
            waypoints=tuple(Waypoint(float(x), float(y), None if math.isnan(p) else float(p), float(at)) for x, y, p, at in d["problem.waypoints"]),
            fixed_heading=opt("problem.fixed_heading"),
            weights={str(k): float(v) for k, v in zip(d["problem.weight_names"], d["problem.weight_values"])},
            copper_loss=float(d["problem.copper_loss"]),
        )
        verification = None
        if "verification.passed" in d:
            kw = {}
            for f in fields(Verification):
                key = f"verification.{f.name}"
                if key in d:
                    v = d[key]
                    kw[f.name] = v.item() if v.ndim == 0 else (v.tolist() if v.dtype.kind == "U" else tuple(v.tolist()))
            if "replay.t" in d:
                kw["replay"] = Trajectory(t=d["replay.t"], x=d["replay.x"], u=d["replay.u"], omega=d["replay.omega"], name=str(d["replay.name"]))
            verification = Verification(**kw)
        return cls(
            trajectory=Trajectory(t=d["t"], x=d["x"], u=d["u"], omega=d["omega"], name=str(d["name"])),
            status=PlanStatus(str(d["status"])),
            message=str(d["message"]),
            iterations=int(d["iterations"]),
            solve_time=float(d["solve_time"]),
            build_time=float(d["build_time"]),
            cost=float(d["cost"]),
            T=float(d["T"]),
            violations=[{"name": str(n), "amount": float(v)} for n, v in zip(d["violation_names"], d["violation_amounts"])],
            solver=str(d["solver"]),
            method=str(d["method"]),
            problem=problem,
            raw=d.get("raw"),
            verification=verification,
            refinements=int(d["refinements"]),
            substeps=opt("substeps"),
        )

    def replay(self, robot: OmniRobot, dt: float = 1e-3) -> tuple[Trajectory, float]:
        """Simulate the plan's torques at a finer step and compare with the planned nodes.

        Each interval of length ``h`` is split into ``m = ceil(h / dt)`` RK4 steps.

        Returns
        -------
        (Trajectory, float)
            The fine rollout, and the largest deviation from the planned node states
            (max-norm over the state, mixed units m, rad, m/s, rad/s).
        """
        tr = self.trajectory
        h = tr.t[1] - tr.t[0]
        m = max(1, math.ceil(h / dt - 1e-9))
        U = np.repeat(tr.u, m, axis=0)
        fine = simulate(robot, tr.x[0], U, T=h * tr.K, dt=h / m, name="replay")
        dev = float(np.abs(fine.x[::m] - tr.x).max())
        return fine, dev


#: Extra clearance (m) planned beyond ``PlanProblem.margin``: the polyline through the check
#: points is kept clear, and the true path departs from it by the sagitta of a short arc
#: (~5e-5 m at N = 50); 2 mm keeps the stated margin everywhere, and the plan's fine replay
#: checks that it does.
CLEARANCE_BUFFER = 0.002


#: A converged solve is accepted (before its self-check) only when no constraint is violated by
#: more than this (in the row's units: m, rad, rad/s ...), well above the solver's tolerance.
SOLVED_VIOLATION_TOL = 1e-5

#: Violations above this are listed in ``PlanResult.violations`` (smaller is round-off).
VIOLATION_REPORT_TOL = 1e-6

#: Relative slack of the duration precheck: a duration is "too short" only when the least
#: time the limits allow exceeds it by more than round-off.
PRECHECK_REL_TOL = 1e-9

#: With a free time, the interval the RK4 substeps are sized on is this many times the least
#: duration the limits allow along the way (a plan needs more for its turns and curves).
T_ESTIMATE_FACTOR = 1.25

#: A free final time at least this fraction of its upper bound counts as pressed against it
#: when a failure is diagnosed.
T_PRESSED_FRACTION = 0.99

#: The duration is named as the likely cause of an infeasibility when the time available is
#: less than this many times the least time the limits need (a lower bound).
DURATION_CAUSE_FACTOR = 2.0

#: Interval wheel-speed rows may exceed the limit by this fraction of the check's
#: ``VerifyOptions.limit_tol`` (see :meth:`Planner._path_rows`).
INTERVAL_SPEED_SLACK = 0.5

#: The default guess's duration assumes accelerations from only a 1 / GUESS_FORCE_DIVISOR
#: share of the weakest direction's force (and yaw torque): deliberately slow, so that the
#: guess stays within the torque limits and the solver shortens it.
GUESS_FORCE_DIVISOR = 3.0

#: Directions (over half a turn) searched for the weakest direction's force in the guess.
GUESS_DIRECTIONS = 37

#: The default guess's duration is at least this many times the way (m) over the top speed
#: the wheel-speed limit allows (m/s).
GUESS_SPEED_FACTOR = 1.9

#: The least way (m) the guess's bang-bang duration estimate assumes (avoids a zero duration).
GUESS_MIN_DISTANCE = 1e-3

#: Shortest ways around the obstacles kept per planner (cleared when exceeded).
PATH_CACHE_SIZE = 32


class _PathRows(NamedTuple):
    """The symbolic path constraints of :meth:`Planner._path_rows`."""

    node_fn: ca.Function | None  #: ``x[6] -> wheel speeds`` at a node, None without a speed limit
    node_lb: list  #: its bounds (rad/s)
    node_ub: list
    s: ca.SX  #: the interval's stage state symbol
    v: ca.SX  #: and its stage variables
    osym: ca.SX | None  #: obstacles ``[x, y, radius]`` as columns, None without
    iv: list  #: interval rows: n_main clearances, the goal's clearances, then wheel speeds
    n_main: int  #: clearance rows of the node and interior points
    n_clear: int  #: ... and with those of the next node (kept for the last interval only)
    iv_lb: list  #: bounds of the interval's wheel-speed rows (rad/s)
    iv_ub: list


def _clearance_radius(robot: OmniRobot, problem: PlanProblem) -> float:
    rr = footprint_radius(robot.params) if problem.robot_radius is None else float(problem.robot_radius)
    return rr + float(problem.margin) + CLEARANCE_BUFFER


class Planner:
    """A planning problem's NLP, built once and solvable many times.

    Parameters
    ----------
    robot : OmniRobot
    problem : PlanProblem
        Its structure (N, objective, number of obstacles and waypoints, limits) is fixed at
        build time; start, goal, obstacle positions and waypoint values can change per solve.
    method : MultipleShooting, DirectCollocation, Transcription or str
        How to transcribe (default multiple shooting, its RK4 substeps chosen from the
        expected interval length ``T / N``, see :class:`MultipleShooting`).
    solver : Solver or str
        ``"ipopt"`` or ``"fatrop"``.
    options : SolverOptions
    verify : VerifyOptions
        What a plan must pass to be returned as solved (fine replay tolerance, clearances,
        limits) and how often a failing plan is refined and solved again.

    Notes
    -----
    Obstacles are kept clear along the whole polyline through the nodes and the interior
    check points of each interval, not only at the points: for a segment from ``a`` to ``b``
    of length ``L``, ``|p - c|^2 >= R^2 + L^2 / 4`` at both ends keeps every point of the
    segment outside the circle of radius ``R`` about ``c`` (a smooth, conservative condition).
    """

    def __init__(
        self,
        robot: OmniRobot,
        problem: PlanProblem,
        *,
        method: MultipleShooting | DirectCollocation | Transcription | str = "multiple-shooting",
        solver: Solver | str = Solver.IPOPT,
        options: SolverOptions | None = None,
        verify: VerifyOptions | None = None,
    ) -> None:
        if not isinstance(robot, OmniRobot):
            raise ConfigError.field("robot", type(robot).__name__, "an OmniRobot")
        if not isinstance(problem, PlanProblem):
            raise ConfigError.field("problem", type(problem).__name__, "a PlanProblem")
        if isinstance(method, str):
            try:
                method = Transcription(method).make()
            except ValueError:
                raise ConfigError.field("method", method, f"one of {[t.value for t in Transcription]}") from None
        if not isinstance(method, (MultipleShooting, DirectCollocation)):
            raise ConfigError.field("method", method, "MultipleShooting(), DirectCollocation() or their names")
        try:
            self.solver_kind = Solver(solver)
        except ValueError:
            raise ConfigError.field("solver", solver, f"one of {[s.value for s in Solver]}") from None
        if verify is not None and not isinstance(verify, VerifyOptions):
            raise ConfigError.field("verify", verify, "a VerifyOptions or None")
        self.robot, self.problem = robot, problem
        self.options = options or SolverOptions()
        self.verify_options = verify or VerifyOptions()
        self.limits: Limits = problem.limits or robot.params.limits
        self.bounds = MotionBounds.of(robot, self.limits)
        t0 = time.perf_counter()
        if isinstance(method, MultipleShooting) and method.substeps is None:
            # Sized on the interval this problem is expected to have (the guess's duration).
            # With a free time: a little above the least time the limits allow along the way
            # around the obstacles (the guess's own duration is deliberately slow).
            st, gl = np.asarray(problem.start), np.asarray(problem.goal)
            if problem.T is not None:
                T_est = problem.T
            else:
                L = self._way_length(st, gl, list(problem.obstacles))
                T_need = self._needed_time(st, gl, L) if math.isfinite(L) else 0.0
                T_est = T_ESTIMATE_FACTOR * T_need if T_need > 0 else self._initial_path(st, gl, list(problem.obstacles))[0]
                T_est = min(max(T_est, problem.T_bounds[0]), problem.T_bounds[1])
            method = replace(method, substeps=method.substeps_for(T_est / problem.N, self.bounds.w_max))
        self.method = method
        self._children: dict = {}
        self._build()
        self.build_time = time.perf_counter() - t0

    # ------------------------------------------------------------------ build
    def _build(self) -> None:
        """Assemble the NLP stage by stage (:class:`~omnictrl.ocp.StagewiseNLP`) and build its solver."""
        pr, N = self.problem, self.problem.N
        free = pr.free_time
        self.stage: Stage = self.method.build_stage(self.robot, free_time=free, h_fixed=None if free else pr.T / N, N=N)
        M, W = len(pr.obstacles), len(pr.waypoints)
        nlp = StagewiseNLP("MX", vector="w")
        self._declare_variables(nlp)
        p = nlp.parameters(ca.MX.sym("p", 12 + 3 * M + 3 * W))
        obs = ca.reshape(p[12 : 12 + 3 * M], 3, M) if M else None
        S = ca.horzcat(*[nlp[f"s{k}"] for k in range(N + 1)])
        V = ca.horzcat(*[nlp[f"v{k}"] for k in range(N)])
        rows = self._path_rows()
        G, E, path_iv, I_iv = self._stage_function(rows).map(N)(S[:, :N], V, *([obs] if M else []))
        path_nodes = rows.node_fn.map(N + 1)(S[:6, :]) if rows.node_fn is not None else None
        self._add_constraints(nlp, S, G, E, path_nodes, path_iv if rows.iv else None, rows)
        cost = self._cost(S, I_iv)
        self._nlp = nlp
        self._off = [nlp.block(f"s{k}").start for k in range(N + 1)]
        self._cost_fn = nlp.function("cost", cost)
        o = self.options
        opts = nlp.options(
            self.solver_kind.value, tol=o.tol, max_iter=o.max_iter, mu_init=o.mu_init, verbose=o.verbose,
            compiled=o.compiled, jit_flags=o.jit_flags, expand=not o.compiled, extra=o.extra,
        )
        self._solver = nlp.build("plan", self.solver_kind.value, cost, opts, compiled=o.compiled)

    def _declare_variables(self, nlp: StagewiseNLP) -> None:
        """The stage states ``s_k`` (body-frame state, and T with a free time) and stage
        variables ``v_k`` (torques first, then the transcription's own), with their bounds."""
        pr, stage, n = self.problem, self.stage, self.robot.nu
        tmax = self.limits.tau_max
        s_lb = [-ca.inf] * 6 + ([pr.T_bounds[0]] if pr.free_time else [])
        s_ub = [ca.inf] * 6 + ([pr.T_bounds[1]] if pr.free_time else [])
        v_lb = [-tmax] * n + [-ca.inf] * (stage.nv - n)
        v_ub = [tmax] * n + [ca.inf] * (stage.nv - n)
        for k in range(pr.N + 1):
            nlp.add_variables(k, f"s{k}", stage.ns, s_lb, s_ub, label=f"state and duration (node {k})")
            if k < pr.N:
                nlp.add_variables(k, f"v{k}", stage.nv, v_lb, v_ub, label=f"torque (interval {k})")

    def _path_rows(self) -> _PathRows:
        """The path constraints of a node and of an interval, symbolically.

        Wheel speeds at the nodes and at every interior check point. Obstacles along the
        polyline node - check points - next node of each interval: for each point p and
        obstacle (c, R), ``|p - c|^2 - R^2 - (L_before^2 + L_after^2) / 4 >= 0`` with L the
        lengths of the adjacent segments, which keeps each whole segment outside the circle
        (on a segment ``|p(s) - c|^2 >= min(ends) - L^2 / 4``): no tunnelling between check
        points, however long the interval.
        """
        robot, stage, n = self.robot, self.stage, self.robot.nu
        M = len(self.problem.obstacles)
        xs = ca.SX.sym("x", 6)
        osym = ca.SX.sym("o", 3, M) if M else None
        rc = _clearance_radius(robot, self.problem)
        speed_limited = math.isfinite(self.limits.omega_max)
        wmax = self.limits.omega_max
        node_fn = ca.Function("path_node", [xs], [robot.wheel_speeds_body(xs[3:])]) if speed_limited else None
        s_sym, v_sym = ca.SX.sym("s", stage.ns), ca.SX.sym("v", stage.nv)
        Pk = stage.points(s_sym, v_sym)
        mpts = Pk.size2()
        chain = [s_sym[:2]] + [Pk[:2, j] for j in range(mpts)] + [stage.gap(s_sym, v_sym)[:2]]
        L2 = [ca.sumsqr(chain[j + 1] - chain[j]) for j in range(len(chain) - 1)]
        # Rows for the node and the interior points of the interval; the next node is the next
        # interval's first point (constraining it here too would repeat a row, and repeated
        # active rows cost the interior-point solvers dearly), so a node's row pads for its
        # segment before with the one after, of nearly the same length (the motion is smooth
        # across nodes; the 2 mm buffer and the fine replay cover the difference). The goal
        # node gets its own rows, kept for the last interval only.
        iv = []
        for jo in range(M):
            R2 = (osym[2, jo] + rc) ** 2
            for j, q in enumerate(chain[:-1]):
                pad = (L2[j - 1] if j > 0 else L2[0]) + L2[j]
                iv.append(ca.sumsqr(q - osym[:2, jo]) - R2 - pad / 4)
        n_main = len(iv)
        for jo in range(M):
            iv.append(ca.sumsqr(chain[-1] - osym[:2, jo]) - (osym[2, jo] + rc) ** 2 - L2[-1] / 4)
        n_clear = len(iv)
        wi = math.inf
        if speed_limited:
            # A little above the limit (INTERVAL_SPEED_SLACK of the check's tolerance): where
            # the speed cruises at the limit the interior points equal the nodes, and the same
            # row twice (degenerate active constraints) costs the interior-point solvers their
            # warm start (FATROP: 52 iterations from the optimum instead of 16); where it bulges
            # between nodes the row caps the bulge.
            wi = wmax * (1 + INTERVAL_SPEED_SLACK * self.verify_options.limit_tol)
            iv += [robot.wheel_speeds_body(Pk[3:, j]) for j in range(mpts)]
        return _PathRows(node_fn, [-wmax] * n, [wmax] * n, s_sym, v_sym, osym, iv, n_main, n_clear, [-wi] * (n * mpts), [wi] * (n * mpts))

    def _stage_function(self, rows: _PathRows) -> ca.Function:
        """One Function per interval for the gap, the collocation equations, the path rows and
        the integrals, with common subexpressions merged: the RK4 (or collocation) states are
        computed once, not once per output (the NLP's derivatives, built after expansion, grow
        with the expression)."""
        stage, s, v = self.stage, rows.s, rows.v
        outs = [stage.gap(s, v), stage.eq(s, v), ca.vertcat(*rows.iv) if rows.iv else ca.SX(0, 1), stage.integrals(s, v)]
        return ca.Function("interval", [s, v] + ([rows.osym] if rows.osym is not None else []), ca.cse(outs))

    def _add_constraints(self, nlp: StagewiseNLP, S, G, E, path_nodes, path_iv, rows: _PathRows) -> None:
        """The constraints, stage by stage: the gap (and collocation equations) of interval k
        first, then the start, node k's wheel speeds, heading and waypoints, interval k's
        clearances and wheel speeds, and the goal at the last node."""
        pr, N = self.problem, self.problem.N
        M, W = len(pr.obstacles), len(pr.waypoints)
        p = nlp.p
        start, goal = p[:6], p[6:12]
        wps = ca.reshape(p[12 + 3 * M :], 3, W) if W else None
        ne = self.stage.eq.size1_out(0)
        n_clear, n_main = rows.n_clear, rows.n_main
        wp_nodes = pr.waypoint_nodes()
        for k in range(N + 1):
            def add(expr, lb, ub, name, k=k):
                nlp.add_constraint(expr, lb, ub, name, stage=k)

            if k < N:
                add(S[:, k + 1] - G[:, k], 0.0, 0.0, f"dynamics (interval {k})")
                if ne:
                    add(E[:, k], 0.0, 0.0, f"collocation (interval {k})")
            if k == 0:
                add(S[:6, 0] - start, 0.0, 0.0, "start")
            if path_nodes is not None:
                add(path_nodes[:, k], rows.node_lb, rows.node_ub, f"wheel speed (node {k})")
            if pr.fixed_heading is not None and 0 < k < N:
                add(S[2, k] - pr.fixed_heading, 0.0, 0.0, f"fixed heading (node {k})")
            for j, kw in enumerate(wp_nodes):
                if kw == k:
                    add(S[0:2, k] - wps[0:2, j], 0.0, 0.0, f"waypoint {j} (node {k})")
                    if pr.waypoints[j].phi is not None:
                        add(S[2, k] - wps[2, j], 0.0, 0.0, f"waypoint {j} heading (node {k})")
            if path_iv is not None and k < N:
                if n_clear:
                    add(path_iv[: n_clear if k == N - 1 else n_main, k], 0.0, ca.inf, f"obstacle clearance (interval {k})")
                if len(rows.iv) > n_clear:
                    add(path_iv[n_clear:, k], rows.iv_lb, rows.iv_ub, f"wheel speed (interval {k})")
            if k == N:
                add(S[:6, N] - goal, 0.0, 0.0, "goal")

    def _cost(self, S, I_iv):
        """The objective: weighted duration, effort (integral of sum tau^2) and energy."""
        pr, N = self.problem, self.problem.N
        wts = self._weights()
        c = float(pr.copper_loss)
        cost = 0
        if wts["time"]:
            cost += wts["time"] * (ca.sum2(S[6, :N]) / N if pr.free_time else pr.T)
        if wts["effort"]:
            cost += wts["effort"] * ca.sum2(I_iv[0, :])
        if wts["energy"]:
            cost += wts["energy"] * (ca.sum2(I_iv[1, :]) + c * ca.sum2(I_iv[0, :]))
        return cost

    def _weights(self) -> dict:
        o = self.problem.objective
        if o is Objective.TIME:
            return {"time": 1.0, "effort": 0.0, "energy": 0.0}
        if o is Objective.EFFORT:
            return {"time": 0.0, "effort": 1.0, "energy": 0.0}
        if o is Objective.ENERGY:
            return {"time": 0.0, "effort": 0.0, "energy": 1.0}
        return {k: self.problem.weights.get(k, 0.0) for k in ("time", "effort", "energy")}

    # ------------------------------------------------------------------ solve
    def _endpoints(self, start, goal) -> tuple[np.ndarray, np.ndarray]:
        pr = self.problem
        st = np.asarray(pr.start if start is None else PlanProblem(start=start, goal=pr.goal).start)
        gl = np.asarray(pr.goal if goal is None else PlanProblem(start=pr.start, goal=goal).goal)
        return st, gl

    def parameters(self, start=None, goal=None, obstacles: Sequence[Obstacle] | None = None) -> np.ndarray:
        """The NLP parameter vector for a solve (defaults: the problem's own values).

        Start and goal enter in body coordinates (the NLP's), obstacles as ``x, y, radius``.
        """
        pr = self.problem
        st, gl = self._endpoints(start, goal)
        obs = pr.obstacles if obstacles is None else tuple(obstacles)
        if len(obs) != len(pr.obstacles):
            raise ConfigError.field("obstacles", f"{len(obs)} obstacles", f"{len(pr.obstacles)}, as the problem was built with")
        o = [v for ob in obs for v in (ob.x, ob.y, ob.radius)]
        wp = [v for w in pr.waypoints for v in (w.x, w.y, 0.0 if w.phi is None else w.phi)]
        zs = np.asarray(self.robot.to_body(st)).ravel()
        zg = np.asarray(self.robot.to_body(gl)).ravel()
        return np.concatenate([zs, zg, o, wp]).astype(float)

    def solve(
        self,
        *,
        start=None,
        goal=None,
        obstacles: Sequence[Obstacle] | None = None,
        guess: PlanResult | Trajectory | None = None,
    ) -> PlanResult:
        """Solve for the given (or the problem's) start, goal and obstacles, and check the plan.

        The plan is returned as ``solved`` only if it passes :func:`verify_plan` (see
        :class:`VerifyOptions`). A converged plan that fails is refined, more RK4 substeps
        when the replay departs from it, more intervals when a clearance or a limit fails
        between check points, and solved again warm-started from the previous plan
        interpolated onto the new grid, at most ``VerifyOptions.max_refinements`` times; if it
        still fails the status is ``verification_failed`` and the message says what failed,
        when and where. Before solving, a proven infeasibility is reported at once: start,
        goal or a waypoint inside an obstacle, obstacles that close every way through (no
        gap), or a duration shorter than the limits allow.

        Parameters
        ----------
        guess : PlanResult or Trajectory, optional
            Warm start; by default a shortest way around the obstacles (on a grid), timed
            from the torque and speed limits.
        """
        p = self.parameters(start, goal, obstacles)
        st, gl = self._endpoints(start, goal)
        obs = [Obstacle(*p[12 + 3 * j : 15 + 3 * j]) for j in range(len(self.problem.obstacles))]
        pre = self._precheck(st, gl, obs)
        if pre is not None:
            msg, viol = pre
            return self._result(None, PlanStatus.INFEASIBLE, msg, 0, 0.0, p, viol, start=st)
        res = self._solve_once(p, st, gl, obs, guess)
        if res.status is not PlanStatus.SOLVED:
            return res
        vo = self.verify_options
        planner, total_time, total_iters, history = self, res.solve_time, res.iterations, []
        for r in range(vo.max_refinements + 1):
            ver = verify_plan(self.robot, res.trajectory, res.problem, self.limits, self._robot_radius(), vo)
            if ver.passed:
                note = f" after {r} refinement{'s' * (r != 1)} ({'; '.join(history)})" if r else ""
                msg = f"{res.message}{note}; verified on a {ver.dt * 1e3:.3g} ms replay: {ver.line()[len('replay: '):]}"
                return replace(res, message=msg, verification=ver, refinements=r, solve_time=total_time, iterations=total_iters, build_time=self._total_build_time())
            nxt = planner._refined(ver, res) if r < vo.max_refinements else None
            if nxt is None:
                break
            step = f"N {planner.problem.N} -> {nxt.problem.N}"
            if _substeps(planner.method) is not None:
                step += f", substeps {_substeps(planner.method)} -> {_substeps(nxt.method)}"
            history.append(step)
            log.info("plan failed its check (%s); refining: %s", "; ".join(ver.failures), history[-1])
            planner = nxt
            res = planner._solve_once(p, st, gl, obs, res.trajectory)
            total_time += res.solve_time
            total_iters += res.iterations
            if res.status is not PlanStatus.SOLVED:
                return replace(res, message=f"{res.message} (after refinement: {'; '.join(history)})", refinements=r + 1, solve_time=total_time, iterations=total_iters, build_time=self._total_build_time())
        refined = f" after {len(history)} refinement{'s' * (len(history) != 1)} ({'; '.join(history)})" if history else ""
        msg = (
            f"the plan ({self.solver_kind.value} converged) failed its own check{refined}: "
            + "; ".join(ver.failures)
            + ". Hint: allow more intervals (N) or RK4 substeps (MultipleShooting(substeps=...)), a larger "
            "VerifyOptions.max_refinements, or more margin."
        )
        return replace(res, status=PlanStatus.VERIFICATION_FAILED, message=msg, verification=ver, refinements=len(history), solve_time=total_time, iterations=total_iters, build_time=self._total_build_time())

    def _solve_once(self, p, st, gl, obs, guess) -> PlanResult:
        """One NLP solve, diagnosed, not yet verified."""
        w0 = self._guess(st, gl, obs, guess)
        t0 = time.perf_counter()
        wopt, stats = self._nlp.solve(w0, p)
        dt = time.perf_counter() - t0
        # Constraint rows only: IPOPT and FATROP keep their iterates within the variable bounds
        # (up to IPOPT's relative bound relaxation), and the self-check checks the torques.
        viol = self._nlp.violations(wopt, p, tol=VIOLATION_REPORT_TOL, bounds=False)
        iters = int(stats.get("iter_count", -1))
        ok = bool(stats.get("success", False))
        raw = str(stats.get("return_status", ""))
        worst = viol[0]["amount"] if viol else 0.0
        if ok and worst < SOLVED_VIOLATION_TOL:
            status, msg = PlanStatus.SOLVED, f"solved by {self.solver_kind.value} in {iters} iterations ({dt * 1e3:.1f} ms)"
        else:
            status, msg = self._diagnose(raw, iters, viol, wopt, st, gl, obs)
        return self._result(wopt, status, msg, iters, dt, p, viol)

    def _robot_radius(self) -> float:
        pr = self.problem
        return footprint_radius(self.robot.params) if pr.robot_radius is None else float(pr.robot_radius)

    def _total_build_time(self) -> float:
        return self.build_time + sum(c._total_build_time() for c in self._children.values())

    def _refined(self, ver: Verification, res: PlanResult) -> Planner | None:
        """The planner one refinement finer, for what ``ver`` found; None when at the bounds.

        A replay that departs from the plan means the integration is too coarse: more RK4
        substeps, sized on the solved interval length (collocation: more intervals). A
        clearance or a limit that fails between check points: twice the intervals.
        """
        vo, pr, method = self.verify_options, self.problem, self.method
        h = res.T / pr.N
        N, sub = pr.N, _substeps(method)
        coarse = ver.max_deviation > vo.position_tol or ver.max_heading_deviation > vo.heading_tol
        between = ver.min_clearance < pr.margin - vo.clearance_tol or ver.worst_limit_ratio > 1 + vo.limit_tol
        if coarse and isinstance(method, MultipleShooting):
            want = max(2 * sub, replace(method, substeps=None).substeps_for(h, self.bounds.w_max))
            sub = min(want, vo.max_substeps)
            if sub == _substeps(method):
                N = min(2 * N, vo.max_N)
        elif coarse:
            N = min(2 * N, vo.max_N)
        if between:
            N = min(2 * N, vo.max_N)
        if N == pr.N and sub == _substeps(method):
            return None
        key = (N, sub)
        if key not in self._children:
            m2 = replace(method, substeps=sub) if isinstance(method, MultipleShooting) else method
            child = Planner(self.robot, replace(pr, N=N), method=m2, solver=self.solver_kind, options=self.options, verify=vo)
            child._path_cache = self.__dict__.setdefault("_path_cache", {})
            self._children[key] = child
        return self._children[key]

    # ------------------------------------------------------------------ pieces
    def _free_path(self, st, gl, obs) -> FreeSpacePath:
        """Shortest way around the obstacles, inflated by the footprint radius and the margin
        (the clearance the plan must keep; the planner's small extra buffer is left out, so
        that ``blocked`` is a statement about the problem as posed)."""
        pr = self.problem
        key = (tuple(np.round(st[:2], 12)), tuple(np.round(gl[:2], 12)), tuple((o.x, o.y, o.radius) for o in obs))
        cache = self.__dict__.setdefault("_path_cache", {})
        if key not in cache:
            rr = self._robot_radius() + float(pr.margin)
            C = np.array([[o.x, o.y] for o in obs]).reshape(-1, 2)
            R = np.array([o.radius + rr for o in obs])
            if len(cache) > PATH_CACHE_SIZE:
                cache.clear()
            cache[key] = free_space_path(st[:2], gl[:2], C, R)
        return cache[key]

    def _way_length(self, st, gl, obs) -> float:
        """Length (m) of the way from start through the waypoints to the goal: straight legs
        without obstacles (a lower bound), the grid's shortest way round them with (inf when
        blocked)."""
        legs = [np.asarray(st, float)[:2]] + [np.array([w.x, w.y]) for w in self.problem.waypoints] + [np.asarray(gl, float)[:2]]
        if not obs:
            return float(sum(np.hypot(*(b - a)) for a, b in zip(legs[:-1], legs[1:])))
        return float(sum(self._free_path(a, b, obs).length for a, b in zip(legs[:-1], legs[1:])))

    def _time_available(self) -> tuple[float, str]:
        pr = self.problem
        return (pr.T, f"the fixed T = {pr.T:.4g} s") if pr.T is not None else (pr.T_bounds[1], f"the upper bound T_bounds[1] = {pr.T_bounds[1]:.4g} s")

    def _needed_time(self, st, gl, distance: float) -> float:
        rest = not np.any(np.asarray(st[3:])) and not np.any(np.asarray(gl[3:]))
        return self.bounds.min_duration(distance, float(gl[2] - st[2]), rest_to_rest=rest)

    def _precheck(self, st, gl, obs) -> tuple[str, list] | None:
        """A proven infeasibility, in words, with a ``violations`` entry; None if none is found."""
        pr = self.problem
        rc = _clearance_radius(self.robot, pr)
        named = [("start", st[:2]), ("goal", gl[:2])] + [(f"waypoint {j}", np.array([w.x, w.y])) for j, w in enumerate(pr.waypoints)]
        for j, o in enumerate(obs):
            for what, pt in named:
                d = math.hypot(pt[0] - o.x, pt[1] - o.y)
                if d < o.radius + rc:
                    return (
                        f"infeasible: the {what} ({pt[0]:.3g}, {pt[1]:.3g}) lies within {o.radius + rc:.3g} m of "
                        f"obstacle {j} at ({o.x:.3g}, {o.y:.3g}) (obstacle radius {o.radius:.3g} m + robot radius, margin and "
                        f"a {CLEARANCE_BUFFER * 1e3:.3g} mm planning buffer {rc:.3g} m), {d:.3g} m from its centre: no plan can {'end' if what == 'goal' else 'be'} there. "
                        f"Hint: move the {what} or the obstacle, or reduce the margin.",
                        [{"name": f"{what} inside obstacle {j}", "amount": o.radius + rc - d}],
                    )
        if obs:
            legs = [st[:2]] + [np.array([w.x, w.y]) for w in pr.waypoints] + [gl[:2]]
            for i in range(len(legs) - 1):
                fp = self._free_path(legs[i], legs[i + 1], obs)
                if fp.blocked:
                    names = ", ".join(str(j) for j in fp.barrier) or "all"
                    what = "start and goal" if len(legs) == 2 else f"leg {i} ({'start' if i == 0 else f'waypoint {i - 1}'} to {'goal' if i == len(legs) - 2 else f'waypoint {i}'})"
                    clr = self._robot_radius() + float(pr.margin)
                    return (
                        f"no gap: obstacles {names}, each grown by the robot radius and margin "
                        f"({clr:.3g} m), overlap into a closed wall between {what}; no way through is at least "
                        f"{2 * clr:.3g} m wide (a gap must exceed 2 x (robot radius + margin)). "
                        f"Hint: remove or move an obstacle, or reduce the margin or the robot radius.",
                        [{"name": "no gap between obstacles " + names, "amount": 1.0}],
                    )
        T_av, which = self._time_available()
        D = self._way_length(st, gl, [])  # straight legs through the waypoints: a lower bound
        T_lb = self._needed_time(st, gl, D)
        if T_lb > T_av * (1 + PRECHECK_REL_TOL):
            b = self.bounds
            return (
                f"the duration is too short: {D:.3g} m{' (through the waypoints)' if pr.waypoints else ''} and a turn of {abs(gl[2] - st[2]):.3g} rad take at least "
                f"{T_lb:.4g} s at the limits (top speed {b.v_max:.3g} m/s, acceleration {b.a_max:.3g} m/s^2, yaw rate "
                f"{b.w_max:.3g} rad/s), more than {which}. Hint: allow more time (T or T_bounds), or raise the torque or "
                f"wheel-speed limit.",
                [{"name": "duration", "amount": T_lb - T_av}],
            )
        return None

    def _diagnose(self, raw: str, iters: int, viol: list[dict], wopt=None, st=None, gl=None, obs=()) -> tuple[PlanStatus, str]:
        if iters >= self.options.max_iter or "Maximum_Iterations" in raw:
            return PlanStatus.MAX_ITER, (
                f"{self.solver_kind.value} stopped at the iteration limit ({self.options.max_iter}) "
                f"({raw}). Hint: raise SolverOptions.max_iter or warm-start from a previous plan."
            )
        if not viol:
            return PlanStatus.FAILED, (
                f"{self.solver_kind.value} did not converge (return status {raw}), although its last iterate "
                f"meets every constraint: .trajectory is a feasible plan, not proven optimal. Hint: solve "
                f"again without a warm start (interior-point solvers restart poorly from another problem's "
                f"solution), or with the other solver."
            )
        worst = describe_violations(viol, 3)
        kinds = " ".join(v["name"] for v in viol)
        pr = self.problem
        # Is the duration the cause? The time is fixed, or free and pressed against its upper
        # bound, and not much more than the least the limits allow along the way around the
        # obstacles (a lower bound; real plans need more, with turns and curves).
        T_av, which = self._time_available()
        T_sol = T_av if pr.T is not None or wopt is None else float(self._unpack(wopt)[3]) * pr.N
        tight = pr.T is not None or T_sol >= T_PRESSED_FRACTION * T_av
        L = self._way_length(st, gl, obs) if st is not None else math.nan
        T_need = self._needed_time(st, gl, L) if st is not None and math.isfinite(L) else math.nan
        duration = tight and math.isfinite(T_need) and T_av < DURATION_CAUSE_FACTOR * T_need
        if duration:
            hint = (
                f"the duration is the likely cause: {which} is close to the {T_need:.3g} s that the limits need at least "
                f"for the {L:.3g} m way {'around the obstacles' if obs else 'there'} (more with turns and curves): allow "
                f"more time (T or T_bounds) or raise the torque or wheel-speed limit"
            )
        elif "obstacle" in kinds:
            hint = "an obstacle or the wheel-speed limit blocks the motion: allow more time, move the obstacle, or lower the margin"
        elif "goal" in kinds or "waypoint" in kinds or "start" in kinds:
            hint = "the goal is out of reach within the limits: allow more time (T or T_bounds) or raise the torque limit"
        elif "wheel speed" in kinds:
            hint = "the wheel-speed limit cannot be met: allow more time"
        else:
            hint = "the dynamics could not be closed: increase N or give a better initial guess"
        return PlanStatus.INFEASIBLE, f"no feasible plan found ({self.solver_kind.value}: {raw}); violated: {worst}. Hint: {hint}."

    def _unpack(self, wopt: np.ndarray):
        ns, nv, N, n = self.stage.ns, self.stage.nv, self.problem.N, self.robot.nu
        S = np.array([wopt[o : o + ns] for o in self._off])
        V = np.array([wopt[o + ns : o + ns + nv] for o in self._off[:N]])
        h = S[0, 6] / N if self.problem.free_time else self.problem.T / N
        X = np.asarray(self.robot.mapped("to_world", N + 1)(S[:, :6].T)).T
        return X, V[:, :n], V, float(h)

    def _result(self, wopt, status, msg, iters, dt, p, viol, start=None) -> PlanResult:
        N = self.problem.N
        if wopt is None:
            X = np.tile(start, (N + 1, 1))
            U = np.zeros((N, self.robot.nu))
            h = math.nan  # no plan was computed: T and the times are NaN (null in JSON)
            cost = math.nan
        else:
            X, U, _, h = self._unpack(wopt)
            cost = float(self._cost_fn(wopt, p))
        # Without a plan the trajectory only holds the start pose, on a unit time axis (T is NaN).
        t = np.arange(N + 1) * (1.0 / N if math.isnan(h) else h)
        omega = np.asarray(self.robot.mapped("wheel_speeds", N + 1)(X.T)).T
        traj = Trajectory(t=t, x=X, u=U, omega=omega, name="plan")
        return PlanResult(
            trajectory=traj,
            status=status,
            message=msg,
            iterations=iters,
            solve_time=dt,
            build_time=self.build_time,
            cost=cost,
            T=float(h * N),
            violations=viol,
            solver=self.solver_kind.value,
            method=self.method.name,
            problem=self.problem,
            raw=wopt,
            substeps=_substeps(self.method),
        )

    def _guess(self, st, gl, obs, guess) -> np.ndarray:
        pr, N = self.problem, self.problem.N
        if isinstance(guess, PlanResult):
            if guess.raw is not None and guess.raw.size == self._nlp.nw and guess.method == self.method.name:
                return guess.raw.copy()
            guess = guess.trajectory
        if isinstance(guess, Trajectory):
            T = guess.T if pr.free_time else pr.T
            t = np.linspace(0, T, N + 1)
            ref = TrajectoryReference(guess)
            X = ref.state(t * guess.T / T)
            X[:, 3:] *= guess.T / T
            idx = np.clip(np.searchsorted(guess.t, t[:-1] * guess.T / T, side="right") - 1, 0, guess.K - 1)
            U = guess.u[idx]
        else:
            T, X = self._initial_path(st, gl, obs)
            qdd = np.gradient(X[:, 3:], T / N, axis=0)
            U = np.asarray(self.robot.mapped("inverse_dynamics", N + 1)(X.T, qdd.T)).T[:N]
        U = np.clip(U, -self.limits.tau_max, self.limits.tau_max)
        X = np.asarray(self.robot.mapped("to_body", N + 1)(X.T)).T
        w = []
        for k in range(N + 1):
            w.extend(X[k])
            if pr.free_time:
                w.append(T)
            if k < N:
                w.extend(self.stage.v_guess(X[k], X[k + 1], U[k]))
        return np.clip(np.array(w, float), self._nlp.lbw, self._nlp.ubw)

    def _initial_path(self, st, gl, obs) -> tuple[float, np.ndarray]:
        """The default initial guess: a shortest way around the obstacles (through the
        waypoints), traversed with a quintic time scaling, and a duration from a bang-bang
        estimate with a third of the weakest direction's force."""
        robot, pr, limits, N = self.robot, self.problem, self.limits, self.problem.N
        st, gl = np.asarray(st, float), np.asarray(gl, float)
        legs = [st[:2]] + [np.array([w.x, w.y]) for w in pr.waypoints] + [gl[:2]]
        poly = [legs[0]]
        for i in range(len(legs) - 1):
            fp = self._free_path(legs[i], legs[i + 1], obs) if obs else None
            pts = fp.points if fp is not None and fp.points is not None else np.array([legs[i], legs[i + 1]])
            poly.extend(pts[1:])
        poly = np.array(poly)
        seg = np.hypot(*np.diff(poly, axis=0).T)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        D = float(cum[-1])
        dphi = abs(gl[2] - st[2])
        if pr.free_time:
            Bp = np.linalg.pinv(robot.B)
            dirs = np.linspace(0, np.pi, GUESS_DIRECTIONS)
            fmin = min(limits.tau_max / np.abs(Bp @ np.array([math.cos(a), math.sin(a), 0.0])).max() for a in dirs)
            a_lin = fmin / robot.Mbar[0, 0] / GUESS_FORCE_DIVISOR
            a_rot = limits.tau_max / np.abs(Bp @ np.array([0, 0, 1.0])).max() / robot.Mbar[2, 2] / GUESS_FORCE_DIVISOR
            T = max(2 * math.sqrt(max(D, GUESS_MIN_DISTANCE) / a_lin), 2 * math.sqrt(dphi / a_rot), pr.T_bounds[0])
            if math.isfinite(limits.omega_max):
                vmax = limits.omega_max * robot.params.r / np.abs(robot.A).max()
                T = max(T, GUESS_SPEED_FACTOR * D / vmax)
            T = min(T, pr.T_bounds[1])
        else:
            T = pr.T
        s = np.linspace(0, 1, N + 1)
        ss = s**3 * (10 - 15 * s + 6 * s**2)
        q = np.empty((N + 1, 3))
        if D > 1e-12:
            q[:, 0] = np.interp(ss * D, cum, poly[:, 0])
            q[:, 1] = np.interp(ss * D, cum, poly[:, 1])
        else:
            q[:, :2] = st[:2]
        q[:, 2] = st[2] + ss * (gl[2] - st[2])
        t = np.linspace(0, T, N + 1)
        qd = np.gradient(q, t, axis=0)
        qd[0], qd[-1] = st[3:], gl[3:]  # the boundary velocities are given
        return T, np.hstack([q, qd])


def _substeps(method) -> int | None:
    return int(method.substeps) if isinstance(method, MultipleShooting) and method.substeps is not None else None


def plan(
    robot: OmniRobot,
    problem: PlanProblem,
    *,
    method: MultipleShooting | DirectCollocation | Transcription | str = "multiple-shooting",
    solver: Solver | str = Solver.IPOPT,
    options: SolverOptions | None = None,
    guess: PlanResult | Trajectory | None = None,
    strict: bool = False,
    verify: VerifyOptions | None = None,
) -> PlanResult:
    """Plan a motion: build the NLP of ``problem``, solve it and check the plan (refining
    it if its check fails, see :meth:`Planner.solve`).

    Parameters
    ----------
    robot : OmniRobot
    problem : PlanProblem
    method : transcription, see :class:`Planner`
    solver : {"ipopt", "fatrop"}
    options : SolverOptions
    guess : PlanResult or Trajectory, optional
        Warm start.
    strict : bool
        Raise :class:`~omnictrl.errors.SolverFailed` instead of returning a failed result.
    verify : VerifyOptions, optional
        What the plan must pass to be ``solved``.

    Returns
    -------
    PlanResult
    """
    res = Planner(robot, problem, method=method, solver=solver, options=options, verify=verify).solve(guess=guess)
    if strict and not res.success:
        raise SolverFailed(res.message)
    return res
