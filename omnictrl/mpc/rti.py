"""Real-time iteration: Gauss-Newton SQP steps on the multiple-shooting QP.

The QP is in deviations ``(dx_0..dx_N, du_0..du_{N-1})`` from a linearisation trajectory
``(xbar, ubar)``. All linearisations of the horizon (``F(xbar_k, ubar_k)``, its Jacobians, the
wheel speeds and their Jacobian) come from one call of a mapped, compiled Function.

Each sample first solves the QP without its bounds exactly, by a compiled Riccati recursion
(20-50 us). If that step keeps every torque and linearised wheel-speed bound, it *is* the QP's
solution, to machine precision, whatever bounds exist; otherwise OSQP solves the full QP
(sparsity fixed once, values updated in place with ``OSQP.update(q=, l=, u=, Ax=)``),
warm-started from the Riccati step and its costates, with the wheel-speed rows scaled to unit
norm and the result polished. Before, OSQP ran every sample and its tolerance (1e-3) was the
accuracy floor: 0.32 mm RMSE on a perfect model where the converged NLP gives 0.7 um, and
results that moved by 15-20 % when a never-reached speed limit was added.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import osqp
import scipy.sparse as sp

from ..codegen import compile_function
from ..errors import ConfigError
from ..geometry import body_twist_of, wheel_speeds_of
from ..model import OmniRobot
from ..params import Limits
from .base import BackendSolution, MPCOptions, MPCWeights

__all__ = ["RTISolver"]

# OSQP's status strings (stable across osqp 1.x; the SolverStatus enum arrived in 1.0.x later).
_SOLVED = ("solved", "solved inaccurate")

#: Floor of a wheel-speed row's norm before it is divided by it: a guard against a wheel whose
#: speed does not depend on the state (never the case for a wheel of nonzero radius; the norm is
#: ~1/r, about 25 s/rad here), far below any real norm so it never changes a real scale.
_MIN_ROW_NORM = 1e-12
#: Refinement steps of OSQP's polish (see ``RTISolver._setup_osqp``).
_POLISH_REFINE_ITER = 10
#: Tolerance of the continued solve when OSQP's polish failed (see ``_finish_unpolished``).
_FINISH_EPS = 1e-9
#: The obstacle slacks' quadratic weight, as a fraction of their L1 penalty (per m^2 against
#: per m): the QP's Hessian stays positive definite; the penalty stays exact (the quadratic's
#: gradient is zero at s = 0).
_SLACK_CURVATURE = 1e-2


def _riccati_backward_step(spA: ca.Sparsity, spB: ca.Sparsity, cut: np.ndarray, n: int, Q: np.ndarray, R: np.ndarray) -> ca.Function:
    """One backward Riccati step ``(P_{k+1}, p_{k+1}), stage column -> (P_k, p_k), (K_k, k_k)``.

    The stage column is ``[lin_k; x_{k+1}; qx_k; qu_k]`` (the linearisation, the next
    linearisation state and the cost gradients); the accumulator ``[vec P; p]`` (42 values).
    """
    nrow = int(cut[-1])
    col = ca.SX.sym("col", nrow + 12 + n)
    Lk, xn, qx, qu = col[:nrow], col[nrow : nrow + 6], col[nrow + 6 : nrow + 12], col[nrow + 12 :]
    A = ca.SX(spA, Lk[int(cut[1]) : int(cut[2])])
    B = ca.SX(spB, Lk[int(cut[2]) : int(cut[3])])
    gap = Lk[:6] - xn
    acc = ca.SX.sym("acc", 42)
    P, p = ca.reshape(acc[:36], 6, 6), acc[36:]
    Pg = P @ gap + p
    PB = P @ B
    H = ca.diag(ca.DM(R)) + B.T @ PB
    G = PB.T @ A
    h = qu + B.T @ Pg
    C = ca.chol(H)  # upper triangular, H = C^T C; NaN when H is not positive definite
    KK = -ca.solve(C, ca.solve(C.T, ca.horzcat(G, h)))
    K, kff = KK[:, :6], KK[:, 6]
    Pk = ca.diag(ca.DM(Q)) + A.T @ P @ A + G.T @ K
    Pk = 0.5 * (Pk + Pk.T)
    pk = qx + A.T @ Pg + G.T @ kff
    return ca.Function("rti_bw", [acc, col], [ca.vertcat(ca.vec(Pk), pk), ca.vertcat(ca.vec(K), kff)])


def _riccati_forward_step(spA: ca.Sparsity, spB: ca.Sparsity, spW: ca.Sparsity, cut: np.ndarray, n: int) -> ca.Function:
    """One forward step ``dx_k -> dx_{k+1}``, with ``du_k``, the costate ``P_k dx_k + p_k``
    and the linearised wheel speeds ``omega_k + W dx_{k+1}``; the stage column is
    ``[vec K_k; k_k; lin_k; x_{k+1}; vec P_k; p_k]``."""
    nrow = int(cut[-1])
    dx = ca.SX.sym("dx", 6)
    fcol = ca.SX.sym("fcol", 7 * n + nrow + 6 + 42)
    K = ca.reshape(fcol[: 6 * n], n, 6)
    kff = fcol[6 * n : 7 * n]
    Lk = fcol[7 * n : 7 * n + nrow]
    xn = fcol[7 * n + nrow : 7 * n + nrow + 6]
    P, p = ca.reshape(fcol[7 * n + nrow + 6 : -6], 6, 6), fcol[-6:]
    A = ca.SX(spA, Lk[int(cut[1]) : int(cut[2])])
    B = ca.SX(spB, Lk[int(cut[2]) : int(cut[3])])
    W = ca.SX(spW, Lk[int(cut[4]) : int(cut[5])])
    du = K @ dx + kff
    dxn = A @ dx + B @ du + Lk[:6] - xn
    om = Lk[int(cut[3]) : int(cut[4])] + W @ dxn
    return ca.Function("rti_fw", [dx, fcol], [dxn, ca.vertcat(du, P @ dx + p, om)])


class RTISolver:
    """The QP workspace of the RTI backend (built once per NMPC).

    ``solve`` reports one iteration per Riccati step and OSQP's iteration count otherwise.
    """

    def __init__(self, robot: OmniRobot, N: int, dt: float, weights: MPCWeights, limits: Limits, options: MPCOptions) -> None:
        self.N, self.n = N, robot.nu
        self.limits, self.options = limits, options
        self.speed_limited = math.isfinite(limits.omega_max)
        # The motor's supply, |a tau + c thetadot| <= V_bus (docs/drives.rst): the torque sent now
        # at the measured speeds, and each interval's held torque at the speeds it ends at;
        # n (N + 1) more rows, linear in (du, dx).
        self.voltage_limited = limits.voltage_limited
        # Obstacles (omnictrl.obstacles): per interval the half-planes of its nearest few,
        # with one slack per interval (m) and an exact L1 penalty; the QP with them is solved by
        # HPIPM (omnictrl.mpc.stagewise_qp) when the Riccati step does not keep clear.
        self.n_obstacles = int(options.obstacles)
        self.obstacle_rows = min(int(options.obstacle_nearest), self.n_obstacles)
        if self.obstacle_rows and self.voltage_limited:
            raise ConfigError.field("MPCOptions.obstacles", self.n_obstacles,
                                    "0 for the 'rti' backend with a voltage-limited motor (its QP with obstacles does not carry the supply's rows yet; backend 'ipopt' does)")
        self._hp = None  # this iteration's half-planes (normals, b0, b1, which)
        #: Largest obstacle slack of the last solve (m; 0 when the Riccati step kept clear).
        self.last_slack = 0.0
        self._wheel_matrix = np.asarray(robot.A, dtype=float).T / float(robot.params.r)
        if self.voltage_limited:
            m_ = limits.motor
            self._volt = (m_.volts_per_torque, m_.volts_per_speed, m_.v_bus)
            self._vbuf = (np.empty(N * self.n), np.empty(N * self.n))
            self._wheel_rows = [tuple(float(v) for v in row) for row in self._wheel_matrix]
        pattern = self._build_linearisation(robot, N, dt, options)
        A0 = self._build_constraint_matrix(N, self.n, pattern)
        self._setup_osqp(N, self.n, weights, A0, options)
        self._bind_buffers(N, self.n)
        self.riccati = options.rti_riccati
        if self.riccati:
            self._build_riccati(N, self.n, self._cut)
        # The bounded interior point (omnictrl.mpc.ipqp, the exported step's QP), compiled:
        # with rti_qp="ip"; with "auto" where the linearisation is compiled too (compiled=False:
        # nothing is compiled). Without a working compiler (one warning) OSQP and HPIPM as with
        # "osqp".
        self._ip = None
        if options.rti_qp == "ip" or (options.rti_qp == "auto" and options.compiled):
            self._ip = self._build_ip(N, self.n, options)
        if self.obstacle_rows and self._ip is None:
            from .stagewise_qp import StagewiseObstacleQP

            hdiag = np.concatenate([np.tile(self._Q, N), self._Qf, np.tile(self._R, N), np.full(N, 2 * _SLACK_CURVATURE * options.obstacle_penalty)])
            self._obstacle_qp = StagewiseObstacleQP(N, self.n, self.obstacle_rows, self.speed_limited, hdiag)

    def _build_ip(self, N: int, n: int, options: MPCOptions):
        """The RTI's QP on the compiled interior point, or None without a working compiler."""
        from .ipqp import RTIQP, StagewiseIP

        speed, volt, S = self.speed_limited, bool(self.voltage_limited), self.obstacle_rows
        rows = (n if speed else 0) + (2 * n if volt else 0) + 2 * S
        ip = StagewiseIP.create(N, n, rows)
        if ip is None:
            return None
        return RTIQP(ip, N, n, speed=speed, voltage=volt, S=S, Q=self._Q, Qf=self._Qf, R=self._R, obstacle_penalty=options.obstacle_penalty)

    def _build_linearisation(self, robot: OmniRobot, N: int, dt: float, options: MPCOptions) -> list[np.ndarray]:
        """The mapped Function ``self.lin`` giving every stage's linearisation in one call,
        and the scaling of the wheel-speed rows.

        Returns
        -------
        list of numpy.ndarray
            The structural nonzeros ``(row, col)``, shape (nnz, 2), of the Jacobians
            ``A = dF/dx``, ``B = dF/du`` and ``W = d omega / dx``.
        """
        n = self.n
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
        self._sparsity = tuple(J.sparsity() for J in (JA, JB, JW))
        self._pat = pat
        out = ca.vertcat(Fx, JA.nz[:], JB.nz[:], om, JW.nz[:])
        stage = ca.Function("rti_stage", [zc], [out], ["z"], ["lin"])
        lin = stage.map(N)
        self._cut = np.cumsum([0, 6, len(pat[0]), len(pat[1]), n, len(pat[2])])
        self.lin = compile_function(lin) if options.compiled else lin
        # Wheel-speed rows divided by their norm (~1/r, 25 here): unscaled, OSQP's one rho for
        # every bound row made the ADMM take 4-12x the iterations whenever a torque bound was
        # active (the first step from task A's start: 770, now 60), and its absolute tolerance
        # meant 25x more in these rows than in the others.
        w0 = np.asarray(ca.Function("jw", [xn], [JW])(np.zeros(6)))
        self._w_scale = 1.0 / np.maximum(np.linalg.norm(w0, axis=1), _MIN_ROW_NORM)  # per wheel (s/rad)
        self._w_scale_nz = np.tile(self._w_scale[pat[2][:, 0]], N)
        self._w_scale_rows = np.tile(self._w_scale, N)
        if self.voltage_limited:
            # Voltage rows scaled like the speed rows: by the inverse of their norm at rest.
            mot = self.limits.motor
            a, c = mot.volts_per_torque, mot.volts_per_speed
            self._v_scale = 1.0 / np.maximum(np.hypot(a, c * np.linalg.norm(w0, axis=1)), _MIN_ROW_NORM)  # per wheel (1/V)
            self._v_scale_nz = np.tile(self._v_scale[pat[2][:, 0]] * c, N)  # W's entries in the end rows
            self._v_scale_rows = np.tile(self._v_scale, N + 1)
        return pat

    def _build_constraint_matrix(self, N: int, n: int, pat: list[np.ndarray]) -> sp.csc_matrix:
        """The constraint matrix's sparsity, fixed once: rows of the initial state, the
        dynamics, the torque bounds and (with a finite speed limit) the wheel-speed bounds.

        Records where the values of ``A``, ``B`` and ``W`` go (``self._sA``, ``_sB``, ``_sW``
        into ``self._vals``, permuted to CSC order by ``self._perm``) so that each sample
        updates them in place. Returns the matrix with the Jacobian entries zero.
        """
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
        r_v = r_w + (n * N if self.speed_limited else 0)
        self.m = r_v + (n * (N + 1) if self.voltage_limited else 0)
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
        self._sVe = slice(len(vals), len(vals))
        if self.voltage_limited:
            av = self.limits.motor.volts_per_torque * self._v_scale
            # End rows (n k + i): a du_k + c W_k dx_{k+1}; then the start row of stage 0
            # (n N + i): a du_0, at the measured speeds (dx_0 is fixed).
            for k in range(N):
                for i in range(n):
                    entry(r_v + n * k + i, self._ucol(k) + i, float(av[i]))
            for i in range(n):
                entry(r_v + n * N + i, self._ucol(0) + i, float(av[i]))
            s0 = len(vals)
            for k in range(N):
                for i, j in pat[2]:
                    entry(r_v + n * k + i, 6 * (k + 1) + j, 0.0)
            self._sVe = slice(s0, len(vals))
        self._vals = np.array(vals)
        ids = np.arange(1, len(vals) + 1, dtype=float)
        A_ids = sp.coo_matrix((ids, (rows, cols)), shape=(self.m, self.nz)).tocsc()
        self._perm = A_ids.data.astype(int) - 1
        self._rows = dict(dyn=r_dyn, inp=r_in, w=r_w, v=r_v)
        return sp.csc_matrix((self._vals[self._perm], A_ids.indices, A_ids.indptr), shape=(self.m, self.nz))

    def _setup_osqp(self, N: int, n: int, weights: MPCWeights, A0: sp.csc_matrix, options: MPCOptions) -> None:
        """The diagonal cost and the OSQP workspace ``self.qp`` (bounds set each sample)."""
        Q = np.asarray(weights.Q)
        R = weights.R_diag(n)
        Qf = weights.terminal * Q
        self._Q, self._Qf, self._R = Q, Qf, R
        pdiag = np.concatenate([np.tile(Q, N), Qf, np.tile(R, N)])
        P = sp.diags(pdiag).tocsc()
        settings = dict(
            verbose=False,
            warm_starting=True,
            polishing=options.osqp_polishing,
            # Iterative refinement of the polished solution: OSQP's default 3 steps left up to
            # 1.6e-6 N m against the exact solution (qrqp's, then the exported C step's) in
            # saturated samples; 10 leave 1e-13, at a few back-substitutions more.
            polish_refine_iter=_POLISH_REFINE_ITER,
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

    def _bind_buffers(self, N: int, n: int) -> None:
        """Zero-copy evaluation of the linearisation (Function.buffer): CasADi reads and writes
        these flat arrays in place (column-major views), which saves ~80 us per sample of
        NumPy<->DM conversion against ~6 us of evaluation."""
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
        self._e0 = np.zeros(6)

    def _build_riccati(self, N: int, n: int, cut: np.ndarray) -> None:
        """The QP without its inequality rows, solved exactly by a Riccati recursion.

        When its solution keeps every torque and (linearised) wheel-speed bound, it is the
        solution of the full QP too (a convex QP whose unconstrained minimiser is feasible), to
        machine precision and independent of which bounds exist. One compiled call: a backward
        ``mapaccum`` over the stages (cost-to-go ``P_k, p_k`` and the feedback ``K_k, k_k``) and a
        forward one (the steps, the costates that warm-start OSQP's duals, the linearised wheel
        speeds that the bounds are checked on).
        """
        spA, spB, spW = self._sparsity
        nrow = int(cut[-1])
        Q, R, Qf = (np.asarray(v, dtype=float) for v in (self._Q, self._R, self._Qf))
        bw = _riccati_backward_step(spA, spB, cut, n, Q, R)
        fw = _riccati_forward_step(spA, spB, spW, cut, n)

        Zm = ca.MX.sym("zbar", 12 + n, N)
        Lm = ca.MX.sym("lin", nrow, N)
        qm = ca.MX.sym("q", self.nz)
        e0 = ca.MX.sym("e0", 6)
        qxN = qm[6 * N : 6 * N + 6]
        cols = ca.vertcat(Lm, Zm[6 + n :, :], ca.reshape(qm[: 6 * N], 6, N), ca.reshape(qm[6 * N + 6 :], n, N))
        rev = list(range(N - 1, -1, -1))
        Pp, KK = bw.mapaccum("rti_bw_acc", N)(ca.vertcat(ca.vec(ca.DM(np.diag(Qf))), qxN), cols[:, rev])
        # after backward step j come P_{N-1-j}, p_{N-1-j}: put them in stage order
        fcols = ca.vertcat(KK[:, rev], Lm, Zm[6 + n :, :], Pp[:, rev])
        dxs, outs = fw.mapaccum("rti_fw_acc", N)(e0, fcols)
        lamN = ca.DM(Qf) * dxs[:, N - 1] + qxN
        z = ca.vertcat(e0, ca.vec(dxs), ca.vec(outs[:n, :]))
        lam = ca.vertcat(ca.vec(outs[n : n + 6, :]), lamN)
        f = ca.Function("rti_riccati", [Zm, Lm, qm, e0], [z, lam, ca.vec(outs[n + 6 :, :])], ["zbar", "lin", "q", "e0"], ["z", "lam", "omega"])
        self.lq = compile_function(f) if self.options.compiled else f
        self._bind_riccati_buffers(N, n)

    def _bind_riccati_buffers(self, N: int, n: int) -> None:
        """Zero-copy evaluation of the Riccati step: it reads the linearisation's buffers and
        writes the step ``z``, the costates and the linearised wheel speeds in place."""
        self._lq_z = np.zeros(self.nz)
        self._lq_lam = np.zeros(6 * (N + 1))
        self._lq_om = np.zeros(n * N)
        self._lq_buf, self._lq_eval = self.lq.buffer()
        for i, a in enumerate((self._zflat, self._rflat, self._q, self._e0)):
            self._lq_buf.set_arg(i, memoryview(a))
        for i, a in enumerate((self._lq_z, self._lq_lam, self._lq_om)):
            self._lq_buf.set_res(i, memoryview(a))

    def _osqp_update(self, x0, xbar, ubar) -> None:
        """Load the QP of the current linearisation into OSQP (values in place)."""
        lim, r = self.limits, self._rows
        L = self._L.T  # (N, rows)
        c = self._cut
        vals = self._vals
        vals[self._sA] = -L[:, c[1] : c[2]].ravel()
        vals[self._sB] = -L[:, c[2] : c[3]].ravel()
        lo, u = self._l, self._u
        lo[:6] = u[:6] = x0 - xbar[0]
        gap = (L[:, c[0] : c[1]] - xbar[1:]).ravel()
        lo[r["dyn"] : r["inp"]] = gap
        u[r["dyn"] : r["inp"]] = gap
        lo[r["inp"] : r["w"]] = (-lim.tau_max - ubar).ravel()
        u[r["inp"] : r["w"]] = (lim.tau_max - ubar).ravel()
        if self.speed_limited:
            vals[self._sW] = L[:, c[4] : c[5]].ravel() * self._w_scale_nz
            omk = L[:, c[3] : c[4]].ravel()
            lo[r["w"] : r["v"]] = (-lim.omega_max - omk) * self._w_scale_rows
            u[r["w"] : r["v"]] = (lim.omega_max - omk) * self._w_scale_rows
        if self.voltage_limited:
            self._voltage_rows(x0, ubar, L, lo, u)
        self.qp.update(q=self._q, l=lo, u=u, Ax=vals[self._perm])

    def _measured_speeds(self, x0: np.ndarray) -> np.ndarray:
        """The wheel speeds (rad/s) of the measured state ``x0`` (world frame)."""
        return wheel_speeds_of(self._wheel_matrix, x0)

    def _volts_ok(self, x0: np.ndarray, ubar: np.ndarray, du: np.ndarray) -> bool:
        """Whether the Riccati step keeps the supply: each interval's torque at its end's
        linearised speeds, and the first at the measured speeds (few NumPy calls: this runs
        on every sample)."""
        a, b, vb = self._volt
        v, w = self._vbuf
        np.add(ubar.reshape(-1), du, out=v)
        vx, vy, om = body_twist_of(x0)
        for tau, (ax, ay, aw) in zip(v[: self.n].tolist(), self._wheel_rows):
            if abs(a * tau + b * (ax * vx + ay * vy + aw * om)) > vb:
                return False
        np.multiply(v, a, out=v)
        np.multiply(self._lq_om, b, out=w)
        v += w
        np.abs(v, out=v)
        return not v.max() > vb

    def _voltage_rows(self, x0, ubar, L, lo, u) -> None:
        """The envelope rows' values and bounds for this linearisation (see the constructor)."""
        c = self._cut
        mot, r = self.limits.motor, self._rows
        self._vals[self._sVe] = L[:, c[4] : c[5]].ravel() * self._v_scale_nz
        a, b = mot.volts_per_torque, mot.volts_per_speed
        v0 = np.concatenate([(a * ubar + b * L[:, c[3] : c[4]]).ravel(), a * ubar[0] + b * self._measured_speeds(x0)])
        sc = self._v_scale_rows
        lo[r["v"] :] = (-mot.v_bus - v0) * sc
        u[r["v"] :] = (mot.v_bus - v0) * sc

    def _clear_ok(self, xbar, z) -> bool:
        """Whether the Riccati step keeps every obstacle row (interval k's start for k >= 1,
        each interval's end)."""
        nrm, b0, b1, _ = self._hp
        P = xbar[:, :2] + z[: 6 * (self.N + 1)].reshape(-1, 6)[:, :2]
        return bool(np.all(np.einsum("kic,kc->ki", nrm[1:], P[1:-1]) >= b0[1:]) and np.all(np.einsum("kic,kc->ki", nrm, P[1:]) >= b1))

    def _jacobians(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every stage's ``A = dF/dx``, ``B = dF/du`` and ``W = d omega / dx`` as dense arrays,
        shapes (N, 6, 6), (N, 6, n), (N, n, 6), from the linearisation's nonzeros."""
        N, n, c, L = self.N, self.n, self._cut, self._L.T
        out = []
        for (lo, hi), shape, pat in zip(((c[1], c[2]), (c[2], c[3]), (c[4], c[5])), ((6, 6), (6, n), (n, 6)), self._pat):
            J = np.zeros((N, *shape))
            J[:, pat[:, 0], pat[:, 1]] = L[:, lo:hi]
            out.append(J)
        return tuple(out)

    def _solve_obstacle_qp(self, x0, xbar, ubar) -> tuple[np.ndarray, bool, str, int]:
        """The QP with the obstacle rows, by HPIPM (see :mod:`omnictrl.mpc.stagewise_qp`)."""
        A, B, W = self._jacobians()
        c, L, lim = self._cut, self._L.T, self.limits
        F = L[:, c[0] : c[1]]
        q = np.concatenate([self._q, np.full(self.N, self.options.obstacle_penalty)])
        z, ok, msg = self._obstacle_qp.solve(
            A=A, B=B, W=W, gap=F - xbar[1:], omega=L[:, c[3] : c[4]], w_scale=self._w_scale, omega_max=lim.omega_max, hp=self._hp,
            xbar=xbar, Fk=F, x0=x0, tau_lo=-lim.tau_max - ubar, tau_hi=lim.tau_max - ubar, q=q,
        )
        return z, ok, msg, 1  # one QP solve (HPIPM's iterations are not reported through the buffered call)

    def _solve_ip(self, x0, xbar, ubar, obstacles_set: bool) -> tuple[np.ndarray, bool, str, int]:
        """The bounded QP by the compiled interior point (see :mod:`omnictrl.mpc.ipqp`): started
        as the exported step starts it (the Riccati step's torques; with obstacles set, the
        linearisation's, du = 0), used only when its residuals certify it."""
        from . import ipqp
        from .ipqp import FLAG_TEXT, IP_TOL, QP_SOLVED

        A, B, W = self._jacobians()
        c, L, lim = self._cut, self._L.T, self.limits
        n, N = self.n, self.N
        start = None
        if self.riccati and not obstacles_set:
            start = np.nan_to_num(self._lq_z[6 * (N + 1) :].reshape(N, n), nan=0.0, posinf=0.0, neginf=0.0)
        volt = None
        if self.voltage_limited:
            a, b, vb = self._volt
            volt = (a, b, vb, self._v_scale, self._measured_speeds(x0))
        z, flag, st = self._ip.solve(
            A=A, B=B, W=W, F=L[:, c[0] : c[1]], xbar=xbar, ubar=ubar, x0=x0, q=self._q, tau_max=lim.tau_max,
            omega=L[:, c[3] : c[4]], w_scale=self._w_scale, omega_max=lim.omega_max, volt=volt, hp=self._hp, start=start,
        )
        iters = int(st["iterations"])
        if flag != QP_SOLVED:
            return z, False, f"interior-point QP: {FLAG_TEXT.get(flag, flag).format(cap=ipqp.IP_MAX_ITER)}", iters
        du = z[6 * (N + 1) :]
        if not np.all(np.isfinite(z)) or np.abs(ubar.ravel() + du).max() > lim.tau_max * (1 + 10 * IP_TOL):
            return z, False, "interior-point QP: its solution leaves the torque bounds", iters
        self.last_slack = max(self.last_slack, float(st["max_slack"]))
        return z, True, "", iters

    def _solve_lq(self, x0, xbar, ubar) -> np.ndarray | None:
        """The Riccati step if it keeps every bound (then it is the QP's exact solution, and
        its costates are the duals OSQP warm-starts from next time), else None."""
        self._e0[:] = x0 - xbar[0]
        self._lq_eval()
        z = self._lq_z
        if not np.all(np.isfinite(z)):
            return None
        lim = self.limits
        nxv = 6 * (self.N + 1)
        if np.abs(ubar.ravel() + z[nxv:]).max() > lim.tau_max:
            return None
        if self.speed_limited and np.abs(self._lq_om).max() > lim.omega_max:
            return None
        if self.voltage_limited:
            if not self._volts_ok(x0, ubar, z[nxv:]):
                return None
        if self.obstacle_rows and not self._clear_ok(xbar, z):
            return None
        self._y = self._lam_duals()
        return z.copy()

    def _lam_duals(self) -> np.ndarray:
        """OSQP's duals of the Riccati step: minus the costates on the initial-state and
        dynamics rows, zero on the bounds (none is active)."""
        y = np.zeros(self.m)
        y[: self._rows["inp"]] = -self._lq_lam
        return y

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
        for a in range(r["inp"], self.m - n * N + 1, n * N):  # torque, speed and voltage blocks, n N rows each
            blk = y[a : a + n * N].reshape(N, n)
            out[a : a + n * N] = np.vstack([blk[1:], blk[-1:]]).ravel()
        if self.voltage_limited:  # the first stage's start rows: the old second stage's end rows
            rv = r["v"]
            out[rv + n * N :] = y[rv : rv + n]
        return out

    def _finish_unpolished(self, res):
        """A solve whose polish failed (its guess of the active bounds was wrong) is only
        ``osqp_eps`` accurate: 2e-3 N m off the exact solution was seen with a wheel-speed bound
        active. Continue it, warm-started, at a tolerance of ``_FINISH_EPS`` (then polished
        again), within the same iteration and time limits. Returns the better result and the
        extra iterations."""
        eps = self.options.extra.get("eps_abs", self.options.osqp_eps), self.options.extra.get("eps_rel", self.options.osqp_eps)
        self.qp.update_settings(eps_abs=_FINISH_EPS, eps_rel=_FINISH_EPS)
        try:
            self.qp.warm_start(x=res.x, y=res.y)
            res2 = self.qp.solve(raise_error=False)
        finally:
            self.qp.update_settings(eps_abs=eps[0], eps_rel=eps[1])
        return (res2 if res2.info.status in _SOLVED else res), int(res2.info.iter)

    def reset(self) -> None:
        """Forget the duals of the previous sample."""
        self._y = None

    @property
    def cut(self) -> np.ndarray:
        """Row offsets of one stage's column of ``lin``'s output (read-only copy).

        ``[0, 6, 6 + nnz(A), ... ]``: the next state ``F`` is rows ``cut[0]:cut[1]``, the
        nonzeros of ``A = dF/dx`` ``cut[1]:cut[2]``, of ``B = dF/du`` ``cut[2]:cut[3]``, the
        wheel speeds ``cut[3]:cut[4]`` and the nonzeros of ``W = d omega / dx``
        ``cut[4]:cut[5]``; ``cut[-1]`` is the rows per stage.
        """
        return self._cut.copy()

    @property
    def sparsity(self) -> tuple[ca.Sparsity, ca.Sparsity, ca.Sparsity]:
        """The structural sparsity of the Jacobians ``A = dF/dx``, ``B = dF/du`` and
        ``W = d omega / dx`` (CasADi Sparsity, read-only), in the order of their nonzeros
        in ``lin``'s output."""
        return self._sparsity

    @property
    def w_scale(self) -> np.ndarray:
        """The factor of each wheel's speed rows in the QP (s/rad, one per wheel; read-only
        copy): the inverse of the row's norm at rest."""
        return self._w_scale.copy()

    @property
    def v_scale(self) -> np.ndarray:
        """The factor of each wheel's supply rows in the QP (1/V, one per wheel; read-only
        copy), the inverse of the row's norm at rest; a ValueError without a voltage bound."""
        if not self.voltage_limited:
            raise ValueError("v_scale: the limits have no voltage bound")
        return self._v_scale.copy()

    @property
    def cost_diagonals(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The diagonal weights ``(Q, R, Qf)`` of the QP's cost: per state, per wheel, and
        of the terminal state (read-only copies, in the units of the weights)."""
        return tuple(np.array(v, dtype=float) for v in (self._Q, self._R, self._Qf))

    def solve(self, x0, xbar, ubar, xref, uref, d=None, obstacles=None) -> BackendSolution:
        """SQP iterations from ``(xbar, ubar)``; ``d`` is an estimated torque offset that the
        plant adds to every command (the prediction uses ``u + d``); ``obstacles``, with
        ``MPCOptions.obstacles`` slots, an :class:`~omnictrl.obstacles.ObstacleSnapshot`
        at the horizon's N + 1 node times (None: none).

        Returns
        -------
        BackendSolution
            The plan, whether the QP was solved, why not, and the QP iterations.
        """
        N, n = self.N, self.n
        d = np.zeros(n) if d is None else d
        it_max = self.options.rti_iterations
        qp_iters = 0
        self.last_slack = 0.0
        for it in range(it_max):
            if self.obstacle_rows:
                from ..obstacles import halfplanes, snapshot

                snap = snapshot([], np.zeros(N + 1), 0.0) if obstacles is None else obstacles
                self._hp = halfplanes(snap, xbar[:, :2], self.obstacle_rows)
            Z = self._Z
            Z[:6] = xbar[:N].T
            Z[6 : 6 + n] = (ubar + d).T
            Z[6 + n :] = xbar[1:].T
            self._eval()
            q = self._q
            nxN = 6 * N
            q[:nxN] = ((xbar[:N] - xref[:N]) * self._Q).ravel()
            q[nxN : nxN + 6] = (xbar[N] - xref[N]) * self._Qf
            q[nxN + 6 :] = ((ubar + d - uref) * self._R).ravel()
            z = self._solve_lq(x0, xbar, ubar) if self.riccati else None
            if z is not None:
                qp_iters += 1
            elif self._ip is not None:
                z, ok, msg, iters = self._solve_ip(x0, xbar, ubar, obstacles is not None and obstacles.count > 0)
                qp_iters += iters
                if not ok:
                    return BackendSolution(xbar, ubar, False, msg, qp_iters)
                self._y = None  # OSQP's duals no longer match the plan
            elif self.obstacle_rows:
                z, ok, msg, iters = self._solve_obstacle_qp(x0, xbar, ubar)
                qp_iters += iters
                if not ok:
                    return BackendSolution(xbar, ubar, False, msg, qp_iters)
                self.last_slack = max(self.last_slack, float(z[6 * (N + 1) + n * N :].max()))
                self._y = None  # OSQP's duals no longer match the plan
            else:
                self._osqp_update(x0, xbar, ubar)
                if self.riccati:
                    # The bound-free step: the QP's solution but for the bounds it breaks; its
                    # costates are the duals on the first sample (none to shift yet). 15-20
                    # OSQP iterations where starting from zero took 20-25.
                    y = self._lam_duals() if self._y is None else self._y_guess(it)
                    self.qp.warm_start(x=self._lq_z, y=y)
                else:
                    self.qp.warm_start(x=self._x0, y=self._y_guess(it))
                res = self.qp.solve(raise_error=False)
                qp_iters += int(res.info.iter)
                if self.options.osqp_polishing and res.info.status in _SOLVED and res.info.status_polish != 1:
                    res, more = self._finish_unpolished(res)
                    qp_iters += more
                self._y = res.y
                if res.info.status not in _SOLVED:
                    return BackendSolution(xbar, ubar, False, f"OSQP: {res.info.status}", qp_iters)
                z = res.x
            dx = z[: 6 * (N + 1)].reshape(N + 1, 6)
            du = z[6 * (N + 1) : 6 * (N + 1) + n * N].reshape(N, n)
            xbar = xbar + dx
            ubar = ubar + du
            if it_max > 1 and max(np.abs(dx).max(), np.abs(du).max()) < self.options.rti_tol:
                break
        return BackendSolution(xbar, ubar, True, "", qp_iters)
