"""The fully converged NMPC backend: the same multiple-shooting problem as RTI, as an NLP.

Same step Function, cost and constraints as :mod:`omnictrl.mpc.rti`, laid out stage by stage
(``x_0, u_0, x_1, ..., x_N``; per stage the gap-closing equality first) so that FATROP's
structure detection applies; IPOPT and CasADi's sqpmethod take it as is.
"""

from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from ..codegen import JIT_OPTIONS, build_nlpsol
from ..model import OmniRobot
from ..params import Limits
from .base import Backend, BackendSolution, MPCOptions, MPCWeights

__all__ = ["NLPSolver"]


class _Deadline(ca.Callback):
    """An nlpsol ``iteration_callback`` that asks the solver to stop once a wall-clock deadline
    has passed: the time limit of solvers that have none of their own (sqpmethod). It is
    checked between iterations, so a solve ends at most one iteration after the deadline.
    Its repr names only its signature, so compiled solvers keep a stable cache key."""

    def __init__(self, nx: int, ng: int, npar: int) -> None:
        ca.Callback.__init__(self)
        self._dims = {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "lam_p": npar, "f": 1}
        self.t_end = math.inf
        self.construct("nmpc_deadline", {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "stop"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self._dims[ca.nlpsol_out(i)], 1)

    def eval(self, arg):
        return [1 if time.perf_counter() > self.t_end else 0]


class NLPSolver:
    """A converged NMPC solve per sample (IPOPT, FATROP or sqpmethod)."""

    def __init__(self, robot: OmniRobot, N: int, dt: float, weights: MPCWeights, limits: Limits, options: MPCOptions, backend: Backend) -> None:
        self.N, self.n = N, robot.nu
        self.max_solve_time = options.max_solve_time
        self._deadline: _Deadline | None = None
        n = self.n
        F = robot.discrete(dt, "rk4", options.substeps)
        Q = ca.DM(list(weights.Q))
        R = ca.DM(list(weights.R_diag(n)))
        Qf = weights.terminal * Q
        X = [ca.SX.sym(f"x{k}", 6) for k in range(N + 1)]
        U = [ca.SX.sym(f"u{k}", n) for k in range(N)]
        x0 = ca.SX.sym("x0", 6)
        Xr = ca.SX.sym("xref", 6, N + 1)
        Ur = ca.SX.sym("uref", n, N)
        dist = ca.SX.sym("d", n)  # estimated torque offset of the plant (zero unless offset-free)
        w, g, lbg, ubg, eq, lbw, ubw = [], [], [], [], [], [], []
        speed = math.isfinite(limits.omega_max)
        cost = 0
        for k in range(N + 1):
            w.append(X[k])
            lbw += [-ca.inf] * 6
            ubw += [ca.inf] * 6
            if k < N:
                w.append(U[k])
                lbw += [-limits.tau_max] * n
                ubw += [limits.tau_max] * n
        for k in range(N + 1):
            if k < N:
                g.append(X[k + 1] - F(X[k], U[k] + dist))
                lbg += [0.0] * 6
                ubg += [0.0] * 6
                eq += [True] * 6
            if k == 0:
                g.append(X[0] - x0)
                lbg += [0.0] * 6
                ubg += [0.0] * 6
                eq += [True] * 6
            elif speed:
                g.append(robot.wheel_speeds(X[k]))
                lbg += [-limits.omega_max] * n
                ubg += [limits.omega_max] * n
                eq += [False] * n
            e = X[k] - Xr[:, k]
            if k < N:
                du = U[k] + dist - Ur[:, k]
                cost += ca.dot(e * Q, e) + ca.dot(du * R, du)
            else:
                cost += ca.dot(e * Qf, e)
        nlp = {"x": ca.vertcat(*w), "p": ca.vertcat(x0, ca.vec(Xr), ca.vec(Ur), dist), "f": cost, "g": ca.vertcat(*g)}
        opts: dict = {"print_time": False}
        if backend is Backend.IPOPT:
            opts.update(
                {
                    "ipopt.print_level": 0,
                    "ipopt.sb": "yes",
                    "ipopt.tol": options.nlp_tol,
                    "ipopt.max_iter": options.nlp_max_iter,
                    "ipopt.max_wall_time": options.max_solve_time,
                    "ipopt.max_cpu_time": options.max_solve_time,
                }
            )
        elif backend is Backend.FATROP:
            # FATROP has no time limit option ("Fatrop option not supported: max_wall_time"):
            # max_iter bounds its iterations (main loop and line search), and NMPC refuses the
            # far-out states on which a first iteration was seen never to end.
            opts.update(
                {
                    "structure_detection": "auto",
                    "equality": eq,
                    "fatrop.print_level": -1,
                    "fatrop.tol": options.nlp_tol,
                    "fatrop.max_iter": options.nlp_max_iter,
                    "fatrop.mu_init": 1e-2,
                }
            )
        else:
            # sqpmethod has no time option (casadi 3.7/3.8): max_iter bounds its iterations,
            # 200 qrqp iterations each QP (qrqp's default 1000 let one SQP iteration take ~0.7 s
            # far outside the wheel-speed limit; the tracking results are the same), and the
            # deadline callback its time (60 s per solve were seen without it).
            self._deadline = _Deadline(sum(int(v.numel()) for v in w), sum(int(v.numel()) for v in g), int(nlp["p"].numel()))
            opts.update(
                {
                    "qpsol": "qrqp",
                    "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False, "max_iter": 200},
                    "print_iteration": False,
                    "print_header": False,
                    "print_status": False,
                    "tol_du": options.nlp_tol,
                    "tol_pr": options.nlp_tol,
                    "max_iter": options.nlp_max_iter,
                    "iteration_callback": self._deadline,
                }
            )
        if options.compiled_nlp:
            opts.update(JIT_OPTIONS())
        opts.update(options.extra)
        if opts.get("iteration_callback") is not self._deadline:
            self._deadline = None  # the user's own callback replaced it
        self.backend = backend
        self.solver = build_nlpsol(f"nmpc_{N}", backend.value, nlp, opts, compiled=options.compiled_nlp)
        self._lbw, self._ubw = np.array(lbw), np.array(ubw)
        self._lbg, self._ubg = np.array(lbg), np.array(ubg)
        self._off = [k * (6 + n) for k in range(N + 1)]

    def reset(self) -> None:
        """Nothing to forget: every solve starts from the guess it is given."""

    def solve(self, x0, xbar, ubar, xref, uref, d=None) -> BackendSolution:
        N, n = self.N, self.n
        d = np.zeros(n) if d is None else d
        w0 = np.empty(self._lbw.size)
        for k in range(N + 1):
            o = self._off[k]
            w0[o : o + 6] = xbar[k]
            if k < N:
                w0[o + 6 : o + 6 + n] = ubar[k]
        p = np.concatenate([x0, xref.ravel(), uref.ravel(), d])
        if self._deadline is not None:
            self._deadline.t_end = time.perf_counter() + self.max_solve_time
        sol = self.solver(x0=np.clip(w0, self._lbw, self._ubw), p=p, lbx=self._lbw, ubx=self._ubw, lbg=self._lbg, ubg=self._ubg)
        st = self.solver.stats()
        wopt = np.asarray(sol["x"]).ravel()
        xs = np.array([wopt[o : o + 6] for o in self._off])
        us = np.array([wopt[o + 6 : o + 6 + n] for o in self._off[:N]])
        ok = bool(st.get("success", False))
        msg = ""
        if not ok:
            rs, urs = st.get("return_status", "failed"), st.get("unified_return_status", "")
            if rs == "User_Requested_Stop" and self._deadline is not None:
                rs = f"stopped at the wall-time limit of {self.max_solve_time:g} s (MPCOptions.max_solve_time)"
            msg = f"{self.backend.value}: {rs}" + (f" ({urs})" if urs and urs != "SOLVER_RET_UNKNOWN" else "")
        return BackendSolution(xs, us, ok, msg, int(st.get("iter_count", 0)))
