"""The fully converged NMPC backend: the same multiple-shooting problem as RTI, as an NLP.

Same step Function, cost and constraints as :mod:`omnictrl.mpc.rti`, laid out stage by stage
(``x_0, u_0, x_1, ..., x_N``; per stage the gap-closing equality first) by
:class:`omnictrl.ocp.StagewiseNLP`, so that FATROP's structure detection applies; IPOPT and
CasADi's sqpmethod take it as is. A solve that fails names the constraints its last iterate
violates most (``BackendSolution.message``).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..model import OmniRobot
from ..ocp import FATROP_MU_INIT, Deadline, StagewiseNLP, describe_violations
from ..params import Limits
from .base import Backend, BackendSolution, MPCOptions, MPCWeights

__all__ = ["NLPSolver", "FATROP_MU_INIT"]

#: How many of the worst violated constraints a failed solve's message names.
VIOLATIONS_NAMED = 3
#: Parameters per obstacle slot and node (ObstacleSnapshot.slot_table).
_SLOT = 7


class NLPSolver:
    """A converged NMPC solve per sample (IPOPT, FATROP or sqpmethod).

    Parameters
    ----------
    robot : OmniRobot
    N : int
        Horizon (intervals).
    dt : float
        Interval length (s).
    weights : MPCWeights
    limits : Limits
        Torque bounds on the inputs; wheel-speed bounds on the nodes after the first.
    options : MPCOptions
        :meth:`MPCOptions.nlp_options` (tolerance, iteration cap, time limit, compiled, raw
        nlpsol options applied last) and ``substeps``.
    backend : Backend
        ``IPOPT``, ``FATROP`` or ``SQP``.
    """

    def __init__(self, robot: OmniRobot, N: int, dt: float, weights: MPCWeights, limits: Limits, options: MPCOptions, backend: Backend) -> None:
        self.N, self.n = N, robot.nu
        self.backend = backend
        o = options.nlp_options()
        self.time_limit = o.time_limit
        nlp = StagewiseNLP("SX")
        M = self.n_obstacles = int(options.obstacles)
        for k in range(N + 1):
            nlp.add_variables(k, f"x{k}", 6, label=f"state (node {k})")
            if k < N:
                nlp.add_variables(k, f"u{k}", self.n, -limits.tau_max, limits.tau_max, label=f"torque (interval {k})")
                if M:
                    nlp.add_variables(k, f"s{k}", M, 0.0, math.inf, label=f"obstacle slack (interval {k})")
        X = [nlp[f"x{k}"] for k in range(N + 1)]
        U = [nlp[f"u{k}"] for k in range(N)]
        S = [nlp[f"s{k}"] for k in range(N)] if M else []
        x0 = ca.SX.sym("x0", 6)
        Xr = ca.SX.sym("xref", 6, N + 1)
        Ur = ca.SX.sym("uref", self.n, N)
        dist = ca.SX.sym("d", self.n)  # estimated torque offset of the plant (zero unless offset-free)
        # per node and slot: a circle's centre and clearance radius, a wall's normal and offset,
        # and which of the two (ObstacleSnapshot.slot_table)
        obs = ca.SX.sym("obstacles", _SLOT * M * (N + 1))
        nlp.parameters(x0, ca.vec(Xr), ca.vec(Ur), dist, *([obs] if M else []))
        F = robot.discrete(dt, "rk4", options.substeps)
        clear = self._obstacle_rows(F, X, U, S, dist, ca.reshape(obs, _SLOT * M, N + 1), M) if M else None
        self._add_constraints(nlp, robot, F, X, U, x0, dist, limits, clear)
        cost = self._cost(weights, X, U, Xr, Ur, dist)
        if M:
            cost += options.obstacle_penalty * ca.sum1(ca.vertcat(*S))
        # The time limit: IPOPT's own; sqpmethod's by a Deadline callback (60 s per solve were
        # seen without it); FATROP has none: max_iter bounds it, and NMPC refuses the far-out
        # states on which a first iteration was seen never to end.
        opts = nlp.options(backend.value, deadline_name="nmpc_deadline", **o.nlp_keywords(backend.value))
        self._nlp = nlp
        self.solver = nlp.build(f"nmpc_{N}", backend.value, cost, opts, compiled=bool(o.compiled))
        self._x = [nlp.block(f"x{k}") for k in range(N + 1)]
        self._u = [nlp.block(f"u{k}") for k in range(N)]
        self._s = [nlp.block(f"s{k}") for k in range(N)] if M else []
        #: Largest slack of the last solve's obstacle rows (about m of clearance; 0 without).
        self.last_slack = 0.0

    @property
    def _deadline(self) -> Deadline | None:
        """sqpmethod's wall-time callback (None for the other solvers, or when replaced)."""
        return self._nlp.deadline

    @staticmethod
    def _add_constraints(nlp: StagewiseNLP, robot: OmniRobot, F: ca.Function, X, U, x0, dist, limits: Limits, clear=None) -> None:
        """Per stage: the gap ``x_{k+1} = F(x_k, u_k + d)``, then the initial state (stage 0)
        or the wheel-speed limits (the later nodes; the first is measured, not decided), the
        motor's supply, and the obstacle rows ``clear(k)`` (see :meth:`_obstacle_rows`)."""
        N, n = len(U), robot.nu
        speed = math.isfinite(limits.omega_max)
        for k in range(N + 1):
            if k < N:
                nlp.add_constraint(X[k + 1] - F(X[k], U[k] + dist), 0.0, 0.0, f"dynamics (interval {k})", stage=k)
            if k == 0:
                nlp.add_constraint(X[0] - x0, 0.0, 0.0, "initial state", stage=k)
            elif speed:
                nlp.add_constraint(robot.wheel_speeds(X[k]), [-limits.omega_max] * n, [limits.omega_max] * n, f"wheel speed (node {k})", stage=k)
            if k < N and limits.voltage_limited:
                # The motor's supply with the held torque at both ends of the interval; the end's
                # speeds through the model (equal to x_{k+1}'s at a solution), so that the row
                # depends on stage k alone (FATROP's structure).
                mot = limits.motor
                x_end = F(X[k], U[k] + dist)
                volts = ca.vertcat(mot.voltage(U[k], robot.wheel_speeds(X[k])), mot.voltage(U[k], robot.wheel_speeds(x_end)))
                nlp.add_constraint(volts, [-mot.v_bus] * (2 * n), [mot.v_bus] * (2 * n), f"motor voltage (interval {k})", stage=k)
            if k < N and clear is not None:
                nlp.add_constraint(clear(k), 0.0, math.inf, f"obstacle clearance (interval {k})", stage=k)

    @staticmethod
    def _obstacle_rows(F: ca.Function, X, U, S, dist, table, M: int):
        """``k -> rows >= 0`` of interval ``k`` for each obstacle slot (see
        :mod:`omnictrl.obstacles`), at both ends of the segment from node ``k`` to the
        model's next node, with one slack: a circle's ``(|p - c|^2 - R^2 - L^2 / 4) / (2 R)``
        (``L`` the length of the relative motion ``p - c`` over the interval)
        (about the clearance in m near the circle), a wall's ``n . p - b`` (m, exact on the
        segment). The next node through the model, so the rows belong to stage ``k``
        (FATROP's structure)."""

        def slot_row(p, L2, col, j):
            c, R = col[_SLOT * j : _SLOT * j + 2], col[_SLOT * j + 2]
            nrm, b, w = col[_SLOT * j + 3 : _SLOT * j + 5], col[_SLOT * j + 5], col[_SLOT * j + 6]
            return w * (ca.sumsqr(p - c) - R**2 - L2 / 4) / (2 * R) + (1 - w) * (ca.dot(nrm, p) - b)

        def rows(k: int):
            p0, p1 = X[k][:2], F(X[k], U[k] + dist)[:2]
            out = []
            for j in range(M):
                c0, c1 = table[_SLOT * j : _SLOT * j + 2, k], table[_SLOT * j : _SLOT * j + 2, k + 1]
                # the corner term of the relative motion: the segment of p - c (a moving circle)
                L2 = ca.sumsqr((p1 - c1) - (p0 - c0))
                # Not the measured start (nothing to decide there, and a slack it needed would
                # leave the end row that much free)
                out += ([slot_row(p0, L2, table[:, k], j) + S[k][j]] if k else []) + [slot_row(p1, L2, table[:, k + 1], j) + S[k][j]]
            return ca.vertcat(*out)

        return rows

    @staticmethod
    def _cost(weights: MPCWeights, X, U, Xr, Ur, dist):
        """Tracking cost: ``sum |x_k - xref_k|_Q^2 + |u_k + d - uref_k|_R^2`` and the terminal term."""
        N, n = len(U), int(dist.numel())
        Q = ca.DM(list(weights.Q))
        R = ca.DM(list(weights.R_diag(n)))
        Qf = weights.terminal * Q
        cost = 0
        for k in range(N + 1):
            e = X[k] - Xr[:, k]
            if k < N:
                du = U[k] + dist - Ur[:, k]
                cost += ca.dot(e * Q, e) + ca.dot(du * R, du)
            else:
                cost += ca.dot(e * Qf, e)
        return cost

    def reset(self) -> None:
        """Nothing to forget: every solve starts from the guess it is given."""

    def solve(self, x0, xbar, ubar, xref, uref, d=None, obstacles=None) -> BackendSolution:
        """Solve from measured ``x0``, guess ``(xbar, ubar)``, reference ``(xref, uref)`` and
        torque offset ``d`` (N m); see :class:`~omnictrl.mpc.base.MPCBackend`. ``obstacles``:
        with ``MPCOptions.obstacles`` slots, an :class:`~omnictrl.obstacles.ObstacleSnapshot`
        at the horizon's N + 1 node times (None: none)."""
        N, n, nlp = self.N, self.n, self._nlp
        d = np.zeros(n) if d is None else d
        w0 = np.zeros(nlp.nw)
        for k in range(N + 1):
            w0[self._x[k]] = xbar[k]
            if k < N:
                w0[self._u[k]] = ubar[k]
        p = [x0, xref.ravel(), uref.ravel(), d]
        if self.n_obstacles:
            from ..obstacles import snapshot

            snap = snapshot([], np.zeros(N + 1), 0.0) if obstacles is None else obstacles
            p.append(snap.slot_table(self.n_obstacles).reshape(-1))  # node by node, slot by slot
        p = np.concatenate(p)
        wopt, st = nlp.solve(np.clip(w0, nlp.lbw, nlp.ubw), p)
        xs = np.array([wopt[b] for b in self._x])
        us = np.array([wopt[b] for b in self._u])
        self.last_slack = float(max((wopt[b].max() for b in self._s), default=0.0))
        ok = bool(st.get("success", False))
        return BackendSolution(xs, us, ok, "" if ok else self._failure(st, wopt, p), int(st.get("iter_count", 0)))

    def _failure(self, st: dict, wopt: np.ndarray, p: np.ndarray) -> str:
        """Why a solve failed: the solver's status and the worst violated constraints (and
        torque bounds: a failed sqpmethod may return torques beyond them)."""
        rs, urs = st.get("return_status", "failed"), st.get("unified_return_status", "")
        if rs == "User_Requested_Stop" and self._deadline is not None:
            rs = f"stopped at the wall-time limit of {self.time_limit:g} s (MPCOptions.time_limit, or its nlp.time_limit)"
        msg = f"{self.backend.value}: {rs}" + (f" ({urs})" if urs and urs != "SOLVER_RET_UNKNOWN" else "")
        viol = self._nlp.violations(wopt, p, top=VIOLATIONS_NAMED)
        return msg + (f"; violated: {describe_violations(viol, VIOLATIONS_NAMED)}" if viol else "; no constraint violated at the last iterate")
