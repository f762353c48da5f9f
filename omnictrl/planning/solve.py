"""Which solver runs a plan: NLP assembly, IPOPT / FATROP, results and diagnosis.

The NLP is laid out stage by stage, ``s_0, v_0, s_1, v_1, ..., s_N``, and its constraints
likewise: for each stage first the gap-closing equality ``s_{k+1} - gap(s_k, v_k)``, then the
stage's own constraints. FATROP's structure detection needs exactly that order; IPOPT does
not care. A free final time is carried as a stage state (``T_{k+1} = T_k``, each interval
``T / N`` long), so the cost and all constraints stay stage-wise.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Sequence

import casadi as ca
import numpy as np

from ..codegen import JIT_OPTIONS, build_nlpsol
from ..errors import ConfigError, SolverFailed
from ..model import OmniRobot
from ..params import Limits
from ..plotting import footprint_radius
from ..references import TrajectoryReference
from ..simulate import simulate
from ..trajectory import Trajectory
from .problem import Objective, Obstacle, PlanProblem
from .transcription import DirectCollocation, MultipleShooting, Stage, Transcription

__all__ = ["Solver", "SolverOptions", "PlanStatus", "PlanResult", "Planner", "plan"]

log = logging.getLogger(__name__)


class Solver(str, Enum):
    """NLP solvers shipped with the casadi wheel."""

    IPOPT = "ipopt"
    #: Structure-exploiting interior point for optimal control (Riccati-based linear algebra).
    FATROP = "fatrop"


class PlanStatus(str, Enum):
    """Outcome of a plan."""

    SOLVED = "solved"
    INFEASIBLE = "infeasible"
    MAX_ITER = "max_iter"
    FAILED = "failed"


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
    jit_flags: tuple[str, ...] = ("-O2",)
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

    @property
    def success(self) -> bool:
        return self.status is PlanStatus.SOLVED

    def summary(self) -> dict:
        """Plain-data summary (JSON-ready)."""
        tr = self.trajectory
        return {
            "status": self.status.value,
            "success": self.success,
            "message": self.message,
            "objective": self.problem.objective.value,
            "cost": self.cost,
            "T [s]": self.T,
            "N": self.problem.N,
            "solver": self.solver,
            "method": self.method,
            "iterations": self.iterations,
            "solve time [s]": self.solve_time,
            "build time [s]": self.build_time,
            "peak torque [N m]": float(np.abs(tr.u).max()) if tr.K else 0.0,
            "peak wheel speed [rad/s]": float(np.abs(tr.omega).max()),
            "violations": self.violations,
        }

    def to_json(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(json.dumps(self.summary(), indent=2))
        return path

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


#: Extra clearance (m) planned beyond ``PlanProblem.margin``: path constraints are enforced
#: at nodes and check points only, and between them the path may cut a circle by the sagitta
#: of a short arc (measured: ~5e-5 m at N = 50); 2 mm keeps the stated margin everywhere.
CLEARANCE_BUFFER = 0.002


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
        How to transcribe (default multiple shooting with 2 RK4 substeps).
    solver : Solver or str
        ``"ipopt"`` or ``"fatrop"``.
    options : SolverOptions
    """

    def __init__(
        self,
        robot: OmniRobot,
        problem: PlanProblem,
        *,
        method: MultipleShooting | DirectCollocation | Transcription | str = "multiple-shooting",
        solver: Solver | str = Solver.IPOPT,
        options: SolverOptions | None = None,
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
        self.robot, self.problem, self.method = robot, problem, method
        self.options = options or SolverOptions()
        self.limits: Limits = problem.limits or robot.params.limits
        t0 = time.perf_counter()
        self._build()
        self.build_time = time.perf_counter() - t0

    # ------------------------------------------------------------------ build
    def _build(self) -> None:
        pr, robot = self.problem, self.robot
        N, n = pr.N, robot.nu
        free = pr.free_time
        stage: Stage = self.method.build_stage(robot, free_time=free, h_fixed=None if free else pr.T / N, N=N)
        self.stage = stage
        ns, nv = stage.ns, stage.nv
        M, W = len(pr.obstacles), len(pr.waypoints)
        self._off = [k * (ns + nv) for k in range(N + 1)]
        nw = N * (ns + nv) + ns
        w = ca.MX.sym("w", nw)
        p = ca.MX.sym("p", 12 + 3 * M + 3 * W)
        start, goal = p[:6], p[6:12]
        obs = ca.reshape(p[12 : 12 + 3 * M], 3, M) if M else None
        wps = ca.reshape(p[12 + 3 * M :], 3, W) if W else None
        S = ca.horzcat(*[w[o : o + ns] for o in self._off])
        V = ca.horzcat(*[w[o + ns : o + ns + nv] for o in self._off[:N]])

        # Path constraints at a robot state: obstacle clearances (squared distance minus
        # squared clearance radius, >= 0) at nodes and interior check points; wheel speeds at
        # the nodes (they vary smoothly in between, and checking them at the midpoints too
        # costs a fifth more iterations for violations of order h^2).
        xs = ca.SX.sym("x", 6)
        osym = ca.SX.sym("o", 3, M) if M else None
        rc = _clearance_radius(robot, pr)
        clear = [(xs[0] - osym[0, j]) ** 2 + (xs[1] - osym[1, j]) ** 2 - (osym[2, j] + rc) ** 2 for j in range(M)]
        speed_limited = math.isfinite(self.limits.omega_max)
        node_rows = clear + ([robot.wheel_speeds_body(xs[3:])] if speed_limited else [])
        oargs = [osym] if M else []
        node_fn = ca.Function("path_node", [xs] + oargs, [ca.vertcat(*node_rows) if node_rows else ca.SX(0, 1)])
        point_fn = ca.Function("path_point", [xs] + oargs, [ca.vertcat(*clear) if clear else ca.SX(0, 1)])
        node_lb = [0.0] * M + ([-self.limits.omega_max] * n if speed_limited else [])
        node_ub = [ca.inf] * M + ([self.limits.omega_max] * n if speed_limited else [])

        G = stage.gap.map(N)(S[:, :N], V)
        E = stage.eq.map(N)(S[:, :N], V)
        ne = stage.eq.size1_out(0)
        P = stage.points.map(N)(S[:, :N], V)
        mpts = stage.points.size2_out(0)
        ob = [obs] if M else []
        path_nodes = node_fn.map(N + 1)(S[:6, :], *ob) if node_rows else None
        path_pts = point_fn.map(N * mpts)(P, *ob) if (M and mpts) else None
        I = stage.integrals.map(N)(S[:, :N], V)

        g, lbg, ubg, eqf, names = [], [], [], [], []

        def add(expr, lb, ub, name):
            size = expr.size1()
            if size == 0:
                return
            g.append(expr)
            lbg.extend(lb if isinstance(lb, list) else [lb] * size)
            ubg.extend(ub if isinstance(ub, list) else [ub] * size)
            eqf.extend([a == b for a, b in zip(lbg[-size:], ubg[-size:])])
            names.append((name, size))

        wp_nodes = pr.waypoint_nodes()
        for k in range(N + 1):
            if k < N:
                add(S[:, k + 1] - G[:, k], 0.0, 0.0, f"dynamics (interval {k})")
                if ne:
                    add(E[:, k], 0.0, 0.0, f"collocation (interval {k})")
            if k == 0:
                add(S[:6, 0] - start, 0.0, 0.0, "start")
            if path_nodes is not None:
                add(path_nodes[:, k], node_lb, node_ub, f"path (node {k})")
            if pr.fixed_heading is not None and 0 < k < N:
                add(S[2, k] - pr.fixed_heading, 0.0, 0.0, f"fixed heading (node {k})")
            for j, kw in enumerate(wp_nodes):
                if kw == k:
                    wp = pr.waypoints[j]
                    add(S[0:2, k] - wps[0:2, j], 0.0, 0.0, f"waypoint {j} (node {k})")
                    if wp.phi is not None:
                        add(S[2, k] - wps[2, j], 0.0, 0.0, f"waypoint {j} heading (node {k})")
            if path_pts is not None and k < N:
                for j in range(mpts):
                    add(path_pts[:, k * mpts + j], 0.0, ca.inf, f"obstacle clearance (interval {k}, point {j + 1})")
            if k == N:
                add(S[:6, N] - goal, 0.0, 0.0, "goal")
        self._names = names
        self._lbg, self._ubg = np.array(lbg, float), np.array(ubg, float)

        wts = self._weights()
        c = float(pr.copper_loss)
        cost = 0
        if wts["time"]:
            cost += wts["time"] * (ca.sum2(S[6, :N]) / N if free else pr.T)
        if wts["effort"]:
            cost += wts["effort"] * ca.sum2(I[0, :])
        if wts["energy"]:
            cost += wts["energy"] * (ca.sum2(I[1, :]) + c * ca.sum2(I[0, :]))
        self._cost_fn = ca.Function("cost", [w, p], [cost])

        lbw, ubw = [], []
        tmax = self.limits.tau_max
        for k in range(N + 1):
            lbw += [-ca.inf] * 6
            ubw += [ca.inf] * 6
            if free:
                lbw.append(pr.T_bounds[0])
                ubw.append(pr.T_bounds[1])
            if k < N:
                lbw += [-tmax] * n + [-ca.inf] * (nv - n)
                ubw += [tmax] * n + [ca.inf] * (nv - n)
        self._lbw, self._ubw = np.array(lbw, float), np.array(ubw, float)

        nlp = {"x": w, "p": p, "f": cost, "g": ca.vertcat(*g)}
        self._g_fn = ca.Function("g", [w, p], [nlp["g"]])
        opts = self._solver_options(eqf)
        self._solver = build_nlpsol("plan", self.solver_kind.value, nlp, opts, compiled=self.options.compiled)

    def _weights(self) -> dict:
        o = self.problem.objective
        if o is Objective.TIME:
            return {"time": 1.0, "effort": 0.0, "energy": 0.0}
        if o is Objective.EFFORT:
            return {"time": 0.0, "effort": 1.0, "energy": 0.0}
        if o is Objective.ENERGY:
            return {"time": 0.0, "effort": 0.0, "energy": 1.0}
        return {k: self.problem.weights.get(k, 0.0) for k in ("time", "effort", "energy")}

    def _solver_options(self, eqf: list[bool]) -> dict:
        o = self.options
        common: dict = {"print_time": False, "expand": not o.compiled}
        if o.compiled:
            common.update(JIT_OPTIONS(o.jit_flags))
        if self.solver_kind is Solver.IPOPT:
            common.update(
                {
                    "ipopt.print_level": 5 if o.verbose else 0,
                    "ipopt.sb": "yes",
                    "ipopt.tol": o.tol,
                    "ipopt.max_iter": o.max_iter,
                    "ipopt.mu_init": o.mu_init,
                }
            )
        else:
            common.update(
                {
                    "structure_detection": "auto",
                    "equality": eqf,
                    "fatrop.print_level": 10 if o.verbose else -1,
                    "fatrop.tol": o.tol,
                    "fatrop.max_iter": o.max_iter,
                    "fatrop.mu_init": o.mu_init,
                }
            )
        common.update(o.extra)
        return common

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
        guess: "PlanResult | Trajectory | None" = None,
    ) -> PlanResult:
        """Solve for the given (or the problem's) start, goal and obstacles.

        Parameters
        ----------
        guess : PlanResult or Trajectory, optional
            Warm start; by default a straight line deflected around the obstacles.
        """
        p = self.parameters(start, goal, obstacles)
        st, gl = self._endpoints(start, goal)
        obs = [Obstacle(*p[12 + 3 * j : 15 + 3 * j]) for j in range(len(self.problem.obstacles))]
        pre = self._precheck(st, gl, obs)
        if pre is not None:
            return self._result(None, PlanStatus.INFEASIBLE, pre, 0, 0.0, p, [], start=st)
        w0 = self._guess(st, gl, obs, guess)
        t0 = time.perf_counter()
        sol = self._solver(x0=w0, p=p, lbx=self._lbw, ubx=self._ubw, lbg=self._lbg, ubg=self._ubg)
        dt = time.perf_counter() - t0
        stats = self._solver.stats()
        wopt = np.asarray(sol["x"]).ravel()
        viol = self._violations(wopt, p)
        iters = int(stats.get("iter_count", -1))
        ok = bool(stats.get("success", False))
        raw = str(stats.get("return_status", ""))
        worst = viol[0]["amount"] if viol else 0.0
        if ok and worst < 1e-5:
            status, msg = PlanStatus.SOLVED, f"solved by {self.solver_kind.value} in {iters} iterations ({dt * 1e3:.1f} ms)"
        else:
            status, msg = self._diagnose(raw, iters, viol)
        return self._result(wopt, status, msg, iters, dt, p, viol)

    # ------------------------------------------------------------------ pieces
    def _precheck(self, st, gl, obs) -> str | None:
        rc = _clearance_radius(self.robot, self.problem)
        named = [("start", st[:2]), ("goal", gl[:2])] + [(f"waypoint {j}", np.array([w.x, w.y])) for j, w in enumerate(self.problem.waypoints)]
        for j, o in enumerate(obs):
            for what, pt in named:
                d = math.hypot(pt[0] - o.x, pt[1] - o.y)
                if d < o.radius + rc:
                    return (
                        f"infeasible: the {what} ({pt[0]:.3g}, {pt[1]:.3g}) lies within {o.radius + rc:.3g} m of "
                        f"obstacle {j} at ({o.x:.3g}, {o.y:.3g}) (obstacle radius {o.radius:.3g} m + robot radius and "
                        f"margin {rc:.3g} m), {d:.3g} m from its centre: no plan can {'end' if what == 'goal' else 'be'} there. "
                        f"Hint: move the {what} or the obstacle, or reduce the margin."
                    )
        return None

    def _violations(self, wopt: np.ndarray, p: np.ndarray, top: int = 5) -> list[dict]:
        g = np.asarray(self._g_fn(wopt, p)).ravel()
        v = np.maximum(np.maximum(self._lbg - g, g - self._ubg), 0.0)
        out, i = [], 0
        for name, size in self._names:
            amt = float(v[i : i + size].max())
            if amt > 1e-6:
                out.append({"name": name, "amount": amt})
            i += size
        out.sort(key=lambda d: -d["amount"])
        return out[:top]

    def _diagnose(self, raw: str, iters: int, viol: list[dict]) -> tuple[PlanStatus, str]:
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
        worst = ", ".join(f"{v['name']} by {v['amount']:.3g}" for v in viol[:3])
        kinds = " ".join(v["name"] for v in viol)
        if "path" in kinds and self.problem.obstacles:
            hint = "an obstacle or the wheel-speed limit blocks the motion: allow more time, move the obstacle, or lower the margin"
        elif "goal" in kinds or "waypoint" in kinds:
            hint = "the goal is out of reach within the limits: allow more time (T or T_bounds) or raise the torque limit"
        elif "path" in kinds:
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
            h = (self.problem.T or 1.0) / N
            cost = math.nan
        else:
            X, U, _, h = self._unpack(wopt)
            cost = float(self._cost_fn(wopt, p))
        t = np.arange(N + 1) * h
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
        )

    def _guess(self, st, gl, obs, guess) -> np.ndarray:
        pr, N = self.problem, self.problem.N
        if isinstance(guess, PlanResult):
            if guess.raw is not None and guess.raw.size == self._lbw.size and guess.method == self.method.name:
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
            T, X = _straight_line(self.robot, pr, st, gl, obs, self.limits)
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
        return np.clip(np.array(w, float), self._lbw, self._ubw)


def _straight_line(robot: OmniRobot, pr: PlanProblem, st, gl, obs, limits: Limits) -> tuple[float, np.ndarray]:
    """A quintic straight line from start to goal pose, pushed out of the inflated obstacles,
    and a duration from a bang-bang estimate with a third of the weakest direction's force."""
    N = pr.N
    q0, q1 = np.asarray(st[:3]), np.asarray(gl[:3])
    D = float(np.hypot(*(q1 - q0)[:2]))
    dphi = abs(q1[2] - q0[2])
    if pr.free_time:
        Bp = np.linalg.pinv(robot.B)
        dirs = np.linspace(0, np.pi, 37)
        fmin = min(limits.tau_max / np.abs(Bp @ np.array([math.cos(a), math.sin(a), 0.0])).max() for a in dirs)
        a_lin = fmin / robot.Mbar[0, 0] / 3.0
        a_rot = limits.tau_max / np.abs(Bp @ np.array([0, 0, 1.0])).max() / robot.Mbar[2, 2] / 3.0
        T = max(2 * math.sqrt(max(D, 1e-3) / a_lin), 2 * math.sqrt(dphi / a_rot), pr.T_bounds[0])
        if math.isfinite(limits.omega_max):
            vmax = limits.omega_max * robot.params.r / np.abs(robot.A).max()
            T = max(T, 1.9 * D / vmax)
        T = min(T, pr.T_bounds[1])
    else:
        T = pr.T
    s = np.linspace(0, 1, N + 1)
    ss = s**3 * (10 - 15 * s + 6 * s**2)
    q = q0 + np.outer(ss, q1 - q0)
    # Push nodes out of inflated obstacles, sideways to the line, on the side away from the centre.
    rc = _clearance_radius(robot, pr) * 1.1
    if D > 1e-9:
        line = (q1 - q0)[:2] / D
        perp = np.array([-line[1], line[0]])
        for o in obs:
            c = np.array([o.x, o.y])
            R = o.radius + rc
            side = -np.sign((c - q0[:2]) @ perp) or 1.0
            for k in range(N + 1):
                d = q[k, :2] - c
                if np.hypot(*d) < R:
                    along = d @ line
                    q[k, :2] = c + along * line + side * perp * math.sqrt(max(R**2 - along**2, 0.0))
    t = np.linspace(0, T, N + 1)
    qd = np.gradient(q, t, axis=0)
    qd[0], qd[-1] = st[3:], gl[3:]  # the boundary velocities are given
    return T, np.hstack([q, qd])


def plan(
    robot: OmniRobot,
    problem: PlanProblem,
    *,
    method: MultipleShooting | DirectCollocation | Transcription | str = "multiple-shooting",
    solver: Solver | str = Solver.IPOPT,
    options: SolverOptions | None = None,
    guess: "PlanResult | Trajectory | None" = None,
    strict: bool = False,
) -> PlanResult:
    """Plan a motion: build the NLP of ``problem`` and solve it once.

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

    Returns
    -------
    PlanResult
    """
    res = Planner(robot, problem, method=method, solver=solver, options=options).solve(guess=guess)
    if strict and not res.success:
        raise SolverFailed(res.message)
    return res
