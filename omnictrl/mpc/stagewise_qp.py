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
HPIPM_MODE = "speed"
#: HPIPM's residual tolerances (its res_g_max, res_b_max, res_d_max, res_m_max).
HPIPM_TOL = 1e-6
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
        self._A = np.zeros((self.na, self.nv))
        for k in range(N):
            self._A[np.arange(self._r_dyn[k], self._r_dyn[k] + 6), self._xi[k + 1]] = -1.0
        self.last_iterations = 0

    def solve(self, *, A, B, W, gap, omega, w_scale, omega_max, hp, xbar, Fk, x0, tau_lo, tau_hi, q):
        """One QP: returns ``(z, ok, message)``, ``z`` in the OSQP layout (dx, du, s).

        ``A``, ``B``: (N, 6, 6), (N, 6, n) Jacobians; ``W``: (N, n, 6) wheel-speed Jacobians
        at the next nodes, ``omega`` (N, n) their values; ``gap`` (N, 6) ``F_k - xbar_{k+1}``;
        ``hp``: the half-planes (normals (N, S, 2), b0, b1 (N, S)); ``Fk`` (N, 6) the model's
        next states; ``x0`` the measured state; ``tau_lo``, ``tau_hi`` (N, n) bounds of
        ``du``; ``q`` the linear cost in the OSQP layout.
        """
        N, n, S = self.N, self.n, self.S
        ns = n if self.speed else 0
        M = self._A
        lba, uba = np.zeros(self.na), np.zeros(self.na)
        nrm, b0, b1, _ = hp
        for k in range(N):
            r = self._r_dyn[k]
            M[r : r + 6, self._xi[k]] = A[k]
            M[r : r + 6, self._ui[k]] = B[k]
            lba[r : r + 6] = uba[r : r + 6] = -gap[k]
            g = self._r_gen[k]
            if ns:
                if k:
                    M[g : g + ns, self._xi[k]] = W[k - 1] * w_scale[:, None]
                    lba[g : g + ns] = (-omega_max - omega[k - 1]) * w_scale
                    uba[g : g + ns] = (omega_max - omega[k - 1]) * w_scale
                else:
                    lba[g : g + ns], uba[g : g + ns] = -_INF, _INF
            g += ns
            # interval k's start (node k) and end (node k + 1, through the dynamics)
            M[g : g + S, self._xi[k][:2]] = nrm[k]
            M[g : g + S, self._si[k]] = 1.0
            lba[g : g + S] = (b0[k] - nrm[k] @ xbar[k, :2]) if k else -_INF
            uba[g : g + 2 * S] = _INF
            M[g + S : g + 2 * S, self._xi[k]] = nrm[k] @ A[k][:2]
            M[g + S : g + 2 * S, self._ui[k]] = nrm[k] @ B[k][:2]
            M[g + S : g + 2 * S, self._si[k]] = 1.0
            lba[g + S : g + 2 * S] = b1[k] - nrm[k] @ Fk[k, :2]
        if ns:
            e = self._r_end
            M[e : e + ns, self._xi[N]] = W[N - 1] * w_scale[:, None]
            lba[e : e + ns] = (-omega_max - omega[N - 1]) * w_scale
            uba[e : e + ns] = (omega_max - omega[N - 1]) * w_scale
        lbx, ubx = np.full(self.nv, -_INF), np.full(self.nv, _INF)
        lbx[self._xi[0]] = ubx[self._xi[0]] = x0 - xbar[0]
        lbx[self._ui] = tau_lo
        ubx[self._ui] = tau_hi
        lbx[self._si] = 0.0
        g = np.zeros(self.nv)
        g[self._order] = q
        a = ca.DM(self._sp_a, M[self._a_rows, self._a_cols])
        sol = self.solver(h=ca.DM(self._sp_h, self._h), g=g, a=a, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
        st = self.solver.stats()
        self.last_iterations = int(st.get("iter_count", 0) or 0)
        ok = bool(st.get("success", False))
        x = np.asarray(sol["x"], dtype=float).ravel()
        z = x[self._order]
        if not (ok and np.all(np.isfinite(z))):
            return z, False, f"HPIPM: {st.get('return_status', 'failed')} after {self.last_iterations} iterations"
        return z, True, ""
