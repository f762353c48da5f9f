"""The MHE's window problem, built once: the process noise of each interval and its weights, the
NLP's variables, parameters, model constraints and cost, the Gauss-Newton step of the real-time
iteration, and the covariance recursion of one node (see :class:`~omnictrl.estimation.MHE`)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..codegen import compile_function
from ..ocp import StagewiseNLP
from ._common import KINDS

__all__ = ["MHEWindow"]


class MHEWindow:
    """The construction of the MHE's window problem (a mixin of :class:`~omnictrl.estimation.MHE`,
    whose settings and EKF it reads)."""

    def _noise_layout(self) -> None:
        """The process noise per interval, ``w = [w_tau (n), w_b, w_d (n), w_s, w_c]``, and its weights."""
        ekf, n, ix = self._ekf, self.nu, self.index
        var = [self.process_noise**2] * n
        E = []  # where each random-walk component enters the state
        if self.estimate_gyro_bias and ekf.gyro.bias_random_walk > 0:
            var.append(ekf.gyro.bias_random_walk**2 * self.dt)
            E.append(ix["bias"].start)
        if self.estimate_disturbance and ekf.disturbance_noise > 0:
            var += [ekf.disturbance_noise**2 * self.dt] * n
            E += list(range(ix["d"].start, ix["d"].stop))
        for key, sigma in (("scale", ekf.wheel_scale_noise), ("compliance", ekf.slip_compliance_noise)):
            if ix[key].stop > ix[key].start and sigma > 0:
                var += [sigma**2 * self.dt] * (ix[key].stop - ix[key].start)
                E += list(range(ix[key].start, ix[key].stop))
        #: Where the wheel angles' noise sits in ``w`` (its weights are parameters), if any.
        self._w_theta = slice(len(var), len(var) + (n if self._rate_on else 0))
        if self._rate_on:
            var += [1.0] * n  # placeholders: the weights are parameters
            E += list(range(ix["theta"].start, ix["theta"].stop))
        self.nw = len(var)
        self._w_var = np.array(var)
        self._E = np.zeros((self.nz, self.nw))
        for j, row in enumerate(E):
            self._E[row, n + j] = 1.0

    def _window_nlp(self) -> tuple[StagewiseNLP, ca.SX]:
        """The window's NLP (nodes, noises, parameters, model constraints) and its cost."""
        self._noise_layout()
        N, n, nz, nw, ix = self.horizon, self.nu, self.nz, self.nw, self.index
        ekf = self._ekf
        # Bounds on the nodes: velocities and the disturbance.
        lbz, ubz = np.full(nz, -np.inf), np.full(nz, np.inf)
        ubz[3:5], ubz[5] = self.max_speed, self.max_yaw_rate
        ubz[ix["d"]] = self.max_disturbance
        lbz[3:6], lbz[ix["d"]] = -ubz[3:6], -ubz[ix["d"]]
        self._lbz, self._ubz = lbz, ubz

        nlp = StagewiseNLP("SX")
        for k in range(N + 1):
            nlp.add_variables(k, f"z{k}", nz, lbz, ubz)
            if k < N:
                nlp.add_variables(k, f"w{k}", nw)
        Z = [nlp[f"z{k}"] for k in range(N + 1)]
        W = [nlp[f"w{k}"] for k in range(N)]
        U = ca.SX.sym("u", n, N)
        Ye = ca.SX.sym("y_enc", n, N + 1)
        Yg = ca.SX.sym("y_gyro", 1, N + 1)
        Yp = ca.SX.sym("y_pose", 3, N + 1)
        M = ca.SX.sym("mask", 3, N + 1)
        zbar = ca.SX.sym("zbar", nz)
        Wa = ca.SX.sym("Pa_inv", nz, nz)
        nt = n if self._rate_on else 0
        TW = ca.SX.sym("theta_iw", nt, N)
        nlp.parameters(ca.vec(U), ca.vec(Ye), ca.vec(Yg), ca.vec(Yp), ca.vec(M), zbar, ca.vec(Wa), ca.vec(TW))
        self._p_slices = {}
        o = 0
        for name, size in (("u", n * N), ("enc", n * (N + 1)), ("gyro", N + 1), ("pose", 3 * (N + 1)), ("mask", 3 * (N + 1)), ("zbar", nz), ("Wa", nz * nz),
                           ("theta_iw", nt * N)):
            self._p_slices[name] = slice(o, o + size)
            o += size
        self._np = o

        z, u, w = ca.SX.sym("z", nz), ca.SX.sym("u", n), ca.SX.sym("w", nw)
        zn = ekf.transition(z, u + w[:n]) + self._E @ w
        #: ``(z, u, w) -> z_next``: the EKF's RK4 step with the process noise added.
        self.step = ca.Function("mhe_step", [z, u, w], [zn], ["z", "u", "w"], ["z_next"])
        for k in range(N):
            nlp.add_constraint(Z[k + 1] - self.step(Z[k], U[:, k], W[k]), 0.0, 0.0, f"model (interval {k})", stage=k)

        Re, Rg, Rp = (np.linalg.inv(self._R[s]) if s in self._R else None for s in KINDS)
        e0 = Z[0] - zbar
        cost = ca.bilin(Wa, e0, e0)
        iw = 1.0 / self._w_var
        wt = self._w_theta
        keep = np.ones(nw)
        keep[wt] = 0.0
        for k in range(N):
            cost += ca.sum1(keep * iw * W[k] ** 2)
            if nt:
                cost += ca.sum1(TW[:, k] * W[k][wt.start : wt.stop] ** 2)
        for k in range(N + 1):
            zk = Z[k]
            if Re is not None:
                r = Ye[:, k] - zk[ix["theta"]]
                cost += M[0, k] * ca.bilin(Re, r, r)
            if Rg is not None:
                r = Yg[0, k] - ekf.measurement_models["gyro"](zk)[0]
                cost += M[1, k] * Rg[0, 0] * r**2
            if Rp is not None:
                dphi = Yp[2, k] - zk[2]
                r = ca.vertcat(Yp[0, k] - zk[0], Yp[1, k] - zk[1], ca.atan2(ca.sin(dphi), ca.cos(dphi)))
                cost += M[2, k] * ca.bilin(Rp, r, r)
        return nlp, cost

    def _build_rti(self, nlp: StagewiseNLP, cost) -> None:
        """One Gauss-Newton SQP step as one Function ``(w, p) -> w_next``: the KKT system of the
        QP with the cost's (constant) Hessian and the linearised model, solved by CasADi's sparse
        QR linsol (the structure is analysed once). Bounds are enforced by projecting the step."""
        w, p = nlp.w, nlp.p
        data = ca.Function("mhe_gn_data", [w, p], [ca.hessian(cost, w)[0], ca.gradient(cost, w), nlp.g, ca.jacobian(nlp.g, w)])
        if self.options.compiled:
            data = compile_function(data)
        W, Pm = ca.MX.sym("w", nlp.nw), ca.MX.sym("p", p.numel())
        H, gr, g, J = data(W, Pm)
        # Equilibrated: the weights span 1e0..1e13 (fine encoders, precise fixes), which left
        # the plain KKT matrix numerically singular. Variables scaled by 1/sqrt(H_ii) (where
        # H_ii > 1), model rows to unit norm.
        sv = 1.0 / ca.sqrt(ca.fmax(ca.diag(H), 1.0))
        Sv = ca.diag(sv)
        Js = ca.mtimes(J, Sv)
        sr = 1.0 / ca.sqrt(ca.fmax(ca.sum2(Js * Js), 1e-300))
        Js = ca.mtimes(ca.diag(sr), Js)
        K = ca.blockcat([[ca.mtimes([Sv, H, Sv]), Js.T], [Js, ca.MX(nlp.ng, nlp.ng)]])
        # Sparse QR: exact on this saddle-point matrix (an LDL^T without pivoting meets zero
        # pivots on it, and regularising it changed the RMSE by 0.6 %).
        dw = sv * ca.solve(K, -ca.vertcat(sv * gr, sr * g), "qr")[: nlp.nw]
        self._rti = ca.Function("mhe_rti", [W, Pm], [W + dw], ["w", "p"], ["w_next"])
    def _build_covariance(self) -> None:
        """The window's covariance recursion, one node's step as a Function: fuse the node's
        masked measurements (Joseph form), then predict one step."""
        ekf, n, nz = self._ekf, self.nu, self.nz
        z, u, m = ca.SX.sym("z", nz), ca.SX.sym("u", n), ca.SX.sym("m", 3)
        P = ca.SX.sym("P", nz, nz)
        eye = ca.DM.eye(nz)
        Pp = P
        for j, kind in enumerate(KINDS):
            if kind not in self._R:
                continue
            H, R = self._H[kind], self._R[kind]
            Si = ca.inv(H @ Pp @ H.T + R)
            K = m[j] * (Pp @ H.T @ Si)
            IKH = eye - K @ H
            Pp = IKH @ Pp @ IKH.T + K @ R @ K.T
        Pp = 0.5 * (Pp + Pp.T)
        F, G = ekf.transition_jacobians(z, u)
        Q = ekf.process_covariance(z, u)
        j2 = ca.SX.sym("j2")
        if self._rate_on:
            # The wheel angles' noise of the interval (the EKF's without it: its level is ours).
            th = np.arange(nz)[self.index["theta"]]
            ws = ca.vertsplit(self.robot.wheel_speeds(z[:6]))
            Q = Q + ca.sparsify(ca.SX(ca.Sparsity.triplet(nz, nz, [int(i) for i in th], [int(i) for i in th]),
                                      ca.vertcat(*[j2 * (self.dt * v) ** 2 for v in ws])))
        Pn = F @ Pp @ F.T + Q
        Pn = 0.5 * (Pn + Pn.T)
        #: ``(P_prior, z, u, mask, j2) -> (P_prior of the next node, P_post)`` of one node.
        self._cov_node = ca.Function("mhe_cov_node", [P, z, u, m, j2], [Pn, Pp], ["P", "z", "u", "m", "j2"], ["P_next", "P_post"])
