"""The RTI's QP with obstacle rows, stage by stage, solved by HPIPM (an interior point on the
Riccati recursion, shipped with CasADi).

OSQP (the RTI's QP solver otherwise) took hundreds to thousands of iterations on the obstacle
rows, whose multipliers run to 1e3-1e4 against the tracking cost, and did not converge within
4000 where the slacks had to give way (measured; see docs/mpc.rst). An interior point's
iterations do not depend on which rows are active: HPIPM solved the same QPs in 9-15.

The layout is HPIPM's (CasADi's ``conic("hpipm")`` with its structure given): per stage ``k``
the variables ``[dx_k, du_k, s_k]`` (the last stage ``dx_N``) and the rows: the linearised
dynamics ``A_k dx_k + B_k du_k - dx_{k+1} = -(F_k - xbar_{k+1})``, then the stage's general
rows, which depend on stage ``k``'s variables only:

- the wheel speeds at node ``k`` (from the previous stage's linearisation, ``k >= 1``), scaled
  to unit norm like the OSQP QP's;
- the obstacle half-planes at node ``k`` (interval ``k``'s start, ``k >= 1``);
- the half-planes at node ``k + 1`` (the interval's end) through the linearised dynamics,
  ``n . (A_k dx_k + B_k du_k)[:2] + s_k >= b1 - n . F_k[:2]``, which equals the row on
  ``dx_{k+1}`` at any point of the QP (the dynamics rows are equalities).

The initial state, the torque bounds and ``s_k >= 0`` are bounds on the variables.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["StagewiseObstacleQP", "HPIPM_MAX_ITER"]

#: HPIPM's iteration cap per QP: each iteration is one Riccati
#: factorisation, whatever the active set, so the cap bounds the solve.
HPIPM_MAX_ITER = 50
#: HPIPM's mode ("speed": fewer iterations than "balance" on these QPs, measured).
HPIPM_MODE = "balance"
#: HPIPM's residual tolerances (its res_g_max, res_b_max, res_d_max, res_m_max).
HPIPM_TOL = 1e-6
#: A solution is accepted when its KKT residuals (:meth:`StagewiseObstacleQP.residuals`) are
#: below this: primal in the rows' units (m for the obstacle rows, N m for torques), dual
#: and complementarity relative to the cost's gradient.
CHECK_TOL = 1e-6
#: Bounds beyond this are infinite for the QP interface.
_INF = 1e20


class StagewiseObstacleQP:
    """The RTI QP of ``N`` stages of ``n`` torques with ``S`` obstacle rows per interval end.

    Parameters
    ----------
    N, n, S : int
        Stages, torques, half-planes per interval.
    speed : bool
        Whether the wheel-speed rows are present (a finite ``omega_max``).
    hdiag : numpy.ndarray
        The cost's diagonal in the OSQP layout ``[x_0..x_N, u_0..u_{N-1}, s_0..s_{N-1}]``.

    Notes
    -----
    HPIPM has no time option: :data:`HPIPM_MAX_ITER` bounds each solve.
    """

    def __init__(self, N: int, n: int, S: int, speed: bool, hdiag: np.ndarray) -> None:
        self.N, self.n, self.S, self.speed = N, n, S, speed
        ns = n if speed else 0
        self.ng = ns + 2 * S
        nvk = 6 + n + 1
        self.nv = nvk * N + 6
        ngs = [self.ng] * N + [ns]
        self.na = 6 * N + sum(ngs)
        # Variable indices of the OSQP layout in this one: x_k, u_k, s_k
        self._xi = np.array([[nvk * k + i for i in range(6)] for k in range(N + 1)])
        self._ui = np.array([[nvk * k + 6 + i for i in range(n)] for k in range(N)])
        self._si = np.array([nvk * k + 6 + n for k in range(N)])
        osqp_order = np.concatenate([self._xi.ravel(), self._ui.ravel(), self._si])
        self._h = np.zeros(self.nv)
        self._h[osqp_order] = hdiag
        self._order = osqp_order
        # Row offsets: stage k's dynamics rows, then its general rows
        self._r_dyn = np.array([(6 + self.ng) * k for k in range(N)])
        self._r_gen = self._r_dyn + 6
        self._r_end = (6 + self.ng) * N
        mask = np.zeros((self.na, self.nv), dtype=bool)
        for k in range(N):
            r, c = self._r_dyn[k], nvk * k
            mask[r : r + 6, c : c + 6 + n] = True  # A_k, B_k
            mask[np.arange(r, r + 6), self._xi[k + 1]] = True  # -I
            mask[self._r_gen[k] : self._r_gen[k] + self.ng, c : c + nvk] = True
        if ns:
            mask[self._r_end : self._r_end + ns, self._xi[N]] = True
        sp_a = ca.Sparsity.triplet(self.na, self.nv, *[list(map(int, v)) for v in np.nonzero(mask)])
        self._a_rows, self._a_cols = (np.asarray(v) for v in sp_a.get_triplet())  # CasADi's nonzero order
        self._sp_a = sp_a
        self._sp_h = ca.Sparsity.diag(self.nv)
        opts = dict(
            N=N, nx=[6] * (N + 1), nu=[n + 1] * N + [0], ng=ngs, error_on_fail=False, print_problem=False,
            hpipm=dict(iter_max=HPIPM_MAX_ITER, mode=HPIPM_MODE, res_g_max=HPIPM_TOL, res_b_max=HPIPM_TOL, res_d_max=HPIPM_TOL, res_m_max=HPIPM_TOL),
        )
        self.solver = ca.conic("rti_obstacles", "hpipm", {"h": self._sp_h, "a": sp_a}, opts)
        self._index(N, n, S, ns)
        self._bind()
        #: KKT residuals of the last solve (primal, dual, complementarity).
        self.last_residuals = (0.0, 0.0, 0.0)

    def _index(self, N: int, n: int, S: int, ns: int) -> None:
        """Where each block's entries go in the nonzeros of ``a`` (CasADi's order), and in the
        row bounds: fixed once, so that a solve fills them with a few NumPy assignments."""
        nz = -np.ones((self.na, self.nv), dtype=int)
        nz[self._a_rows, self._a_cols] = np.arange(self._a_rows.size)
        rd, rg = self._r_dyn[:, None], self._r_gen[:, None]
        six = np.arange(6)
        self._iA = nz[(rd + six)[:, :, None], self._xi[:N][:, None, :]]  # (N, 6, 6)
        self._iB = nz[(rd + six)[:, :, None], self._ui[:, None, :]]  # (N, 6, n)
        self._iI = nz[rd + six, self._xi[1:]]  # (N, 6): the -I on dx_{k+1}
        self._r_dyn_rows = (rd + six).ravel()
        rs = rg + np.arange(S)  # interval k's start rows (N, S)
        re = rs + S  # its end rows
        self._r_start, self._r_endrows = rs + ns, re + ns
        self._iS = nz[self._r_start[:, :, None], self._xi[:N, :2][:, None, :]]  # (N, S, 2)
        self._iEx = nz[self._r_endrows[:, :, None], self._xi[:N][:, None, :]]  # (N, S, 6)
        self._iEu = nz[self._r_endrows[:, :, None], self._ui[:, None, :]]  # (N, S, n)
        self._iSl = np.concatenate([nz[self._r_start, self._si[:, None]], nz[self._r_endrows, self._si[:, None]]], axis=1)  # (N, 2S)
        if ns:
            rw = np.vstack([rg[1:] + np.arange(ns), self._r_end + np.arange(ns)[None, :]])  # nodes 1..N
            self._r_speed = rw  # (N, ns)
            self._iW = nz[rw[:, :, None], self._xi[1:][:, None, :]]  # (N, ns, 6)
            self._r_speed0 = self._r_gen[0] + np.arange(ns)
        self._vals = np.zeros(self._a_rows.size)
        self._vals[self._iI] = -1.0
        self._vals[self._iSl] = 1.0

    def _bind(self) -> None:
        """Zero-copy evaluation of the QP solver on these arrays: the conic wrapped in a
        Function of flat nonzeros, evaluated through ``Function.buffer`` (0.38 ms against 1.4 ms
        for a call with NumPy arrays, whose conversion to DM took the difference; measured).
        The conic's own buffer gave wrong solutions and a segmentation fault (its memory is not
        set up that way), so it is not used directly."""
        self._hv = self._h.copy()
        self._g, self._lba, self._uba = np.zeros(self.nv), np.zeros(self.na), np.zeros(self.na)
        self._lbx, self._ubx = np.full(self.nv, -_INF), np.full(self.nv, _INF)
        self._x, self._lam_a, self._lam_x = np.zeros(self.nv), np.zeros(self.na), np.zeros(self.nv)
        hv, av = ca.MX.sym("h", self._sp_h.nnz()), ca.MX.sym("a", self._sp_a.nnz())
        g, lba, uba, lbx, ubx = (ca.MX.sym(nm, k) for nm, k in (("g", self.nv), ("lba", self.na), ("uba", self.na), ("lbx", self.nv), ("ubx", self.nv)))
        sol = self.solver(h=ca.MX(self._sp_h, hv), g=g, a=ca.MX(self._sp_a, av), lba=lba, uba=uba, lbx=lbx, ubx=ubx)
        self._wrapped = ca.Function("rti_obstacles_flat", [hv, av, g, lba, uba, lbx, ubx], [sol["x"], sol["lam_a"], sol["lam_x"]])
        self._buf, self._eval = self._wrapped.buffer()
        for i, a in enumerate((self._hv, self._vals, self._g, self._lba, self._uba, self._lbx, self._ubx)):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate((self._x, self._lam_a, self._lam_x)):
            self._buf.set_res(i, memoryview(a))

    def solve(self, *, A, B, W, gap, omega, w_scale, omega_max, hp, xbar, Fk, x0, tau_lo, tau_hi, q):
        """One QP: returns ``(z, ok, message)``, ``z`` in the OSQP layout (dx, du, s).

        ``A``, ``B``: (N, 6, 6), (N, 6, n) Jacobians; ``W``: (N, n, 6) wheel-speed Jacobians
        at the next nodes, ``omega`` (N, n) their values; ``gap`` (N, 6) ``F_k - xbar_{k+1}``;
        ``hp``: the half-planes (normals (N, S, 2), b0, b1 (N, S)); ``Fk`` (N, 6) the model's
        next states; ``x0`` the measured state; ``tau_lo``, ``tau_hi`` (N, n) bounds of
        ``du``; ``q`` the linear cost in the OSQP layout.
        """
        v, lba, uba = self._vals, self._lba, self._uba
        nrm, b0, b1, _ = hp
        v[self._iA] = A
        v[self._iB] = B
        lba[self._r_dyn_rows] = uba[self._r_dyn_rows] = -gap.ravel()
        # interval k's start (node k; none at the measured node 0) and end (through the dynamics)
        v[self._iS] = nrm
        lba[self._r_start[1:]] = b0[1:] - np.einsum("kic,kc->ki", nrm[1:], xbar[1:-1, :2])
        lba[self._r_start[0]] = -_INF
        v[self._iEx] = np.einsum("kic,kcj->kij", nrm, A[:, :2])
        v[self._iEu] = np.einsum("kic,kcj->kij", nrm, B[:, :2])
        lba[self._r_endrows] = b1 - np.einsum("kic,kc->ki", nrm, Fk[:, :2])
        uba[self._r_start] = uba[self._r_endrows] = _INF
        if self.speed:
            v[self._iW] = W * w_scale[:, None]
            lba[self._r_speed] = (-omega_max - omega) * w_scale
            uba[self._r_speed] = (omega_max - omega) * w_scale
            lba[self._r_speed0], uba[self._r_speed0] = -_INF, _INF
        self._lbx[self._xi[0]] = self._ubx[self._xi[0]] = x0 - xbar[0]
        self._lbx[self._ui] = tau_lo
        self._ubx[self._ui] = tau_hi
        self._lbx[self._si] = 0.0
        self._g[self._order] = q
        self._eval()
        z = self._x[self._order]
        res = self.residuals()
        self.last_residuals = res
        if not np.all(np.isfinite(z)):
            return z, False, "HPIPM returned a non-finite solution"
        if max(res) > CHECK_TOL:
            # Not a solution (the cap reached, or a claim that is wrong): the KKT conditions,
            # checked here, certify one (a convex QP); HPIPM's own status is not trusted alone
            return z, False, f"HPIPM: no solution within {HPIPM_MAX_ITER} iterations (KKT residuals primal {res[0]:.2g}, dual {res[1]:.2g}, complementarity {res[2]:.2g})"
        return z, True, ""

    def residuals(self) -> tuple[float, float, float]:
        """The last solution's KKT residuals: primal (how far outside a row or bound, in their
        units), dual (stationarity) and complementarity, the last two relative to
        ``1 + |g|``."""
        x, la, lx, v = self._x, self._lam_a, self._lam_x, self._vals
        ax = np.bincount(self._a_rows, weights=v * x[self._a_cols], minlength=self.na)
        primal = float(max(np.max(self._lba - ax), np.max(ax - self._uba), np.max(self._lbx - x), np.max(x - self._ubx), 0.0))
        grad = self._hv * x + self._g + np.bincount(self._a_cols, weights=v * la[self._a_rows], minlength=self.nv) + lx
        scale = 1.0 + float(np.max(np.abs(self._g)))
        # multipliers: positive on an active upper bound, negative on a lower one
        gap_a = np.where(la > 0, self._uba - ax, ax - self._lba)
        gap_x = np.where(lx > 0, self._ubx - x, x - self._lbx)
        comp = max(float(np.max(np.abs(la) * np.minimum(np.abs(gap_a), _INF))), float(np.max(np.abs(lx) * np.minimum(np.abs(gap_x), _INF))))
        return primal, float(np.max(np.abs(grad))) / scale, comp / scale

