"""Real-time iteration: Gauss-Newton SQP steps on the multiple-shooting QP, solved by OSQP.

The QP is in deviations ``(dx_0..dx_N, du_0..du_{N-1})`` from a linearisation trajectory
``(xbar, ubar)``. Its sparsity is fixed once; each sample updates the numeric values in place
(``OSQP.update(q=, l=, u=, Ax=)``) and warm-starts. All linearisations of the horizon
(``F(xbar_k, ubar_k)``, its Jacobians, the wheel speeds and their Jacobian) come from one
call of a mapped, compiled Function.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import osqp
import scipy.sparse as sp

from ..codegen import compile_function
from ..model import OmniRobot
from ..params import Limits
from .base import MPCOptions, MPCWeights

__all__ = ["RTISolver"]

# OSQP's status strings (stable across osqp 1.x; the SolverStatus enum arrived in 1.0.x later).
_SOLVED = ("solved", "solved inaccurate")


class RTISolver:
    """The QP workspace of the RTI backend (built once per NMPC)."""

    def __init__(self, robot: OmniRobot, N: int, dt: float, weights: MPCWeights, limits: Limits, options: MPCOptions) -> None:
        self.N, self.n = N, robot.nu
        n = self.n
        self.limits, self.options = limits, options
        F = robot.discrete(dt, "rk4", options.substeps)
        # One input column [x_k; u_k; x_{k+1}] and one output column [F, vec A, vec B, omega,
        # vec W] per stage: a single NumPy<->DM conversion each way per sample.
        zc = ca.SX.sym("z", 6 + n + 6)
        x, u, xn = zc[:6], zc[6 : 6 + n], zc[6 + n :]
        Fx = F(x, u)
        om = robot.wheel_speeds(xn)
        JA, JB, JW = ca.jacobian(Fx, x), ca.jacobian(Fx, u), ca.jacobian(om, xn)
        # Only structural nonzeros enter the QP (the model does not depend on X and Y, so most
        # of their columns are exactly zero): a sparser KKT matrix for OSQP.
        pat = [np.array(J.sparsity().get_triplet()).T for J in (JA, JB, JW)]  # (nnz, 2) row, col
        out = ca.vertcat(Fx, JA.nz[:], JB.nz[:], om, JW.nz[:])
        stage = ca.Function("rti_stage", [zc], [out], ["z"], ["lin"])
        lin = stage.map(N)
        self._cut = np.cumsum([0, 6, len(pat[0]), len(pat[1]), n, len(pat[2])])
        self.lin = compile_function(lin) if options.compiled else lin
        self.F = F
        self.speed_limited = math.isfinite(limits.omega_max)

        nxv = 6 * (N + 1)
        self.nz = nxv + n * N
        self._ucol = lambda k: nxv + n * k
        rows, cols, vals = [], [], []

        def entry(r, c, v):
            rows.append(r)
            cols.append(c)
            vals.append(v)

        for i in range(6):
            entry(i, i, 1.0)
        r_dyn = 6
        r_in = r_dyn + 6 * N
        r_w = r_in + n * N
        self.m = r_w + (n * N if self.speed_limited else 0)
        for k in range(N):
            for i in range(6):
                entry(r_dyn + 6 * k + i, 6 * (k + 1) + i, 1.0)
        s0 = len(vals)
        for k in range(N):
            for i, j in pat[0]:
                entry(r_dyn + 6 * k + i, 6 * k + j, 0.0)
        self._sA = slice(s0, len(vals))
        s0 = len(vals)
        for k in range(N):
            for i, j in pat[1]:
                entry(r_dyn + 6 * k + i, self._ucol(k) + j, 0.0)
        self._sB = slice(s0, len(vals))
        for k in range(N):
            for i in range(n):
                entry(r_in + n * k + i, self._ucol(k) + i, 1.0)
        self._sW = slice(len(vals), len(vals))
        if self.speed_limited:
            s0 = len(vals)
            for k in range(N):
                for i, j in pat[2]:
                    entry(r_w + n * k + i, 6 * (k + 1) + j, 0.0)
            self._sW = slice(s0, len(vals))
        self._vals = np.array(vals)
        ids = np.arange(1, len(vals) + 1, dtype=float)
        A_ids = sp.coo_matrix((ids, (rows, cols)), shape=(self.m, self.nz)).tocsc()
        self._perm = A_ids.data.astype(int) - 1
        A0 = sp.csc_matrix((self._vals[self._perm], A_ids.indices, A_ids.indptr), shape=(self.m, self.nz))
        self._rows = dict(dyn=r_dyn, inp=r_in, w=r_w)

        Q = np.asarray(weights.Q)
        R = weights.R_diag(n)
        Qf = weights.terminal * Q
        self._Q, self._Qf, self._R = Q, Qf, R
        pdiag = np.concatenate([np.tile(Q, N), Qf, np.tile(R, N)])
        P = sp.diags(pdiag).tocsc()
        settings = dict(
            verbose=False,
            warm_starting=True,
            polishing=False,
            # No Ruiz scaling: OSQP would redo it on every matrix update, and this QP (states of
            # order one, weights chosen per unit) converges in fewer iterations without it.
            scaling=0,
            check_termination=options.osqp_check_termination,
            eps_abs=options.osqp_eps,
            eps_rel=options.osqp_eps,
            max_iter=options.osqp_max_iter,
        )
        settings.update(options.extra)
        self.qp = osqp.OSQP()
        self.qp.setup(P, np.zeros(self.nz), A0, -np.ones(self.m), np.ones(self.m), **settings)
        self._l = np.empty(self.m)
        self._u = np.empty(self.m)
        self._y: np.ndarray | None = None
        # Zero-copy evaluation of the linearisation (Function.buffer): CasADi reads and writes
        # these flat arrays in place (column-major views), which saves ~80 us per sample of
        # NumPy<->DM conversion against ~6 us of evaluation.
        nrow = int(self._cut[-1])
        self._zflat = np.zeros((12 + n) * N)
        self._rflat = np.zeros(nrow * N)
        self._Z = self._zflat.reshape(12 + n, N, order="F")
        self._L = self._rflat.reshape(nrow, N, order="F")
        self._buf, self._eval = self.lin.buffer()
        self._buf.set_arg(0, memoryview(self._zflat))
        self._buf.set_res(0, memoryview(self._rflat))
        self._q = np.empty(self.nz)
        self._x0 = np.zeros(self.nz)

    def _y_guess(self, it: int) -> np.ndarray:
        """Duals for the warm start: the previous sample's, shifted one stage like the plan
        (on the first SQP iteration of a sample), or the last iteration's as they are."""
        y = self._y
        if it > 0 or y is None:
            return np.zeros(self.m) if y is None else y
        N, n, r = self.N, self.n, self._rows
        out = np.empty_like(y)
        dyn = y[r["dyn"] : r["inp"]].reshape(N, 6)
        out[:6] = dyn[0]  # the old x_1 constraint becomes the new initial-state constraint
        out[r["dyn"] : r["inp"]] = np.vstack([dyn[1:], dyn[-1:]]).ravel()
        for a, b in ((r["inp"], r["w"]), (r["w"], self.m)):
            if b > a:
                blk = y[a:b].reshape(N, n)
                out[a:b] = np.vstack([blk[1:], blk[-1:]]).ravel()
        return out

    def reset(self) -> None:
        """Forget the duals of the previous sample."""
        self._y = None

    def solve(self, x0, xbar, ubar, xref, uref, iterations: int | None = None, d=None):
        """SQP iterations from ``(xbar, ubar)``; ``d`` is an estimated torque offset that the
        plant adds to every command (the prediction uses ``u + d``).

        Returns
        -------
        (xbar, ubar, ok, message, qp_iterations)
        """
        N, n = self.N, self.n
        d = np.zeros(n) if d is None else d
        it_max = iterations or self.options.rti_iterations
        lim = self.limits
        qp_iters = 0
        for it in range(it_max):
            Z = self._Z
            Z[:6] = xbar[:N].T
            Z[6 : 6 + n] = (ubar + d).T
            Z[6 + n :] = xbar[1:].T
            self._eval()
            L = self._L.T  # (N, rows)
            c = self._cut
            Fk = L[:, c[0] : c[1]]
            vals = self._vals
            vals[self._sA] = -L[:, c[1] : c[2]].ravel()
            vals[self._sB] = -L[:, c[2] : c[3]].ravel()
            l, u = self._l, self._u
            l[:6] = u[:6] = x0 - xbar[0]
            r = self._rows
            gap = (Fk - xbar[1:]).ravel()
            l[r["dyn"] : r["inp"]] = gap
            u[r["dyn"] : r["inp"]] = gap
            l[r["inp"] : r["w"]] = (-lim.tau_max - ubar).ravel()
            u[r["inp"] : r["w"]] = (lim.tau_max - ubar).ravel()
            if self.speed_limited:
                vals[self._sW] = L[:, c[4] : c[5]].ravel()
                omk = L[:, c[3] : c[4]].ravel()
                l[r["w"] :] = -lim.omega_max - omk
                u[r["w"] :] = lim.omega_max - omk
            q = self._q
            nxN = 6 * N
            q[:nxN] = ((xbar[:N] - xref[:N]) * self._Q).ravel()
            q[nxN : nxN + 6] = (xbar[N] - xref[N]) * self._Qf
            q[nxN + 6 :] = ((ubar + d - uref) * self._R).ravel()
            self.qp.update(q=q, l=l, u=u, Ax=vals[self._perm])
            self.qp.warm_start(x=self._x0, y=self._y_guess(it))
            res = self.qp.solve(raise_error=False)
            self._y = res.y
            qp_iters += int(res.info.iter)
            if res.info.status not in _SOLVED:
                return xbar, ubar, False, f"OSQP: {res.info.status}", qp_iters
            z = res.x
            dx = z[: 6 * (N + 1)].reshape(N + 1, 6)
            du = z[6 * (N + 1) :].reshape(N, n)
            xbar = xbar + dx
            ubar = ubar + du
            if it_max > 1 and max(np.abs(dx).max(), np.abs(du).max()) < self.options.rti_tol:
                break
        return xbar, ubar, True, "", qp_iters
