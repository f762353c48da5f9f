"""The EKF's CasADi side: the augmented model (one RK4 step, its Jacobians, the process noise),
the measurement models, and the step kernels, each one filter step (a prediction and the fusion
of a sequence of measurements) as one CasADi Function bound to numpy buffers (see
*Implementation* in the :class:`~omnictrl.estimation.EKF` notes)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import casadi as ca
import numpy as np

__all__ = ["EKFKernels"]

#: Step Functions a filter builds on demand, at most (beyond, a step is split into the
#: prediction and one fusion per measurement, which are always there).
_MAX_KERNELS = 32


def _wrap_sx(a: ca.SX) -> ca.SX:
    """:func:`wrap_angle` in CasADi, operation for operation: numpy's float ``mod`` is C's
    ``fmod`` moved into ``[0, 2 pi)`` when negative."""
    two_pi = 2.0 * math.pi
    m = ca.fmod(math.pi - a, two_pi)
    return math.pi - ca.if_else(m < 0, m + two_pi, m)


def _mirrored(A: ca.SX) -> ca.SX:
    """The symmetric matrix with ``A``'s upper triangle (dense): ``A``'s lower triangle is
    never evaluated, which halves the cost of a symmetric product."""
    n = A.shape[0]
    return ca.densify(ca.reshape(ca.vertcat(*[A[min(i, j), max(i, j)] for j in range(n) for i in range(n)]), n, n))


class _Kernel:
    """A step Function bound to numpy buffers: one input vector ``[z, P, u, y, thresholds]``
    and one output vector ``[z_prior, P_prior, z, P, nis]`` (no DM conversion on the way in or
    out, which is most of the cost of a Python call of a Function this size).

    ``P`` goes in in C order (the Function reads it transposed and transposes it back), ``u``
    only if the Function predicts, the thresholds only for its gated measurements; the prior
    comes out only if it predicts, the posterior and the NIS only if it fuses.
    """

    __slots__ = ("fn", "predict", "n", "gated", "slips", "_buffer", "_eval", "_in", "_out", "_nz", "_slices", "_zv", "_Pv", "_uv", "_yv", "_tv", "_rate", "_nu")

    def __init__(self, fn: ca.Function, predict: bool, nz: int, nu: int, sizes: Sequence[int], gated: Sequence[int], slips: Sequence[int] = (),
                 rate: np.ndarray | None = None) -> None:
        self.fn, self.predict, self.n, self.gated, self._nz = fn, predict, len(sizes), tuple(gated), nz
        # The wheel-rate noise variance (one value the filter updates), read after ``u`` when it predicts.
        self._rate = rate if predict else None
        self._nu = nu
        nu = nu + (1 if self._rate is not None else 0)
        #: Positions of the measurements (encoders) whose slipping-wheel count follows the NIS.
        self.slips = tuple(slips)
        nn = nz * nz
        self._in = np.zeros(fn.nnz_in(0))
        self._out = np.zeros(fn.nnz_out(0))
        self._buffer, self._eval = fn.buffer()
        self._buffer.set_arg(0, memoryview(self._in))
        self._buffer.set_res(0, memoryview(self._out))
        # Views of the input vector, written in place (slice assignment is the cheapest copy).
        self._zv, self._Pv = self._in[:nz], self._in[nz : nz + nn].reshape(nz, nz)
        o = nz + nn
        self._uv = self._in[o : o + nu] if predict else None
        o += nu if predict else 0
        self._yv = []
        for size in sizes:
            self._yv.append(self._in[o : o + size])
            o += size
        self._tv = self._in[o:]
        o, sl = 0, []
        for size in ([nz, nn] if predict else []) + ([nz, nn, len(sizes) + len(self.slips)] if sizes else []):
            sl.append(slice(o, o + size))
            o += size
        self._slices = sl

    def __call__(self, z: np.ndarray, P: np.ndarray, u: np.ndarray | None, ys: Sequence[np.ndarray], thr: Sequence[float]):
        """``(z_prior, P_prior, z, P, nis)`` of the step: views of one fresh array (the prior
        is the input when the Function does not predict, the posterior the prior when it fuses
        nothing). ``nis`` lists the NIS of each measurement, then the number of slipping
        wheels of each encoder reading (:attr:`slips`)."""
        nz = self._nz
        self._zv[:] = z
        self._Pv[:] = P
        if self.predict:
            if self._rate is None:
                self._uv[:] = u
            else:
                self._uv[: self._nu] = u
                self._uv[self._nu] = self._rate[0]
        for v, y in zip(self._yv, ys):
            v[:] = y
        if self.gated:
            self._tv[:] = [thr[i] for i in self.gated]
        self._eval()
        out = self._out.copy()
        sl = self._slices
        if self.predict:
            zp, Pp = out[sl[0]], out[sl[1]].reshape(nz, nz)
            sl = sl[2:]
        else:
            zp, Pp = z, P
        if not self.n:
            return zp, Pp, zp, Pp, ()
        return zp, Pp, out[sl[0]], out[sl[1]].reshape(nz, nz), out[sl[2]].tolist()


class EKFKernels:
    """The construction and the calls of the EKF's CasADi Functions (a mixin of
    :class:`~omnictrl.estimation.EKF`, whose settings it reads)."""

    def _build(self) -> None:
        """The model Functions and the step Functions' parts, built once."""
        n, nz, ix = self.nu, self.nz, self.index
        z = ca.SX.sym("z", nz)
        u = ca.SX.sym("u", n)
        fd, ws = self.robot.forward_dynamics, self.robot.wheel_speeds
        tau = u + z[ix["d"]] if self.estimate_disturbance else u
        zeros = ca.SX.zeros(nz - 6 - n)
        sc, cc = ix["scale"], ix["compliance"]

        def ode(zz):
            w = ws(zz[:6]) * (1 + zz[sc]) if self.estimate_wheel_scale else ws(zz[:6])
            if self.estimate_slip_compliance:
                w = w + zz[cc] * u  # the commanded torque: c * d would be a product of two estimates
            return ca.vertcat(fd(zz[:6], tau), w, zeros)

        h = self.dt / self.substeps
        zn = z
        for _ in range(self.substeps):
            k1 = ode(zn)
            k2 = ode(zn + h / 2 * k1)
            k3 = ode(zn + h / 2 * k2)
            k4 = ode(zn + h * k3)
            zn = zn + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        F = ca.jacobian(zn, z)
        G = ca.jacobian(zn, u)
        #: ``(z[nz], u[nu]) -> z_next[nz]``: one step of the augmented model (RK4).
        self.transition = ca.Function("ekf_transition", [z, u], [zn], ["z", "u"], ["z_next"])
        #: ``(z, u) -> (F, G)``: its Jacobians with respect to the state and the torque.
        self.transition_jacobians = ca.Function("ekf_jacobians", [z, u], [F, G], ["z", "u"], ["F", "G"])
        Qc = np.zeros((nz, nz))
        if self.estimate_gyro_bias:
            Qc[ix["bias"], ix["bias"]] = self.gyro.bias_random_walk**2 * self.dt
        if self.estimate_disturbance:
            Qc[ix["d"], ix["d"]] = np.eye(n) * self.disturbance_noise**2 * self.dt
        if self.estimate_wheel_scale:
            Qc[ix["scale"], ix["scale"]] = np.eye(ix["scale"].stop - ix["scale"].start) * self.wheel_scale_noise**2 * self.dt
        if self.estimate_slip_compliance:
            Qc[ix["compliance"], ix["compliance"]] = np.eye(ix["compliance"].stop - ix["compliance"].start) * self.slip_compliance_noise**2 * self.dt
        # The wheel rates' white error, proportional to the speed (on the angles' diagonal), of
        # relative variance j2 (an input: the adaptive filter updates it).
        j2 = ca.SX.sym("j2")
        Qw = ca.SX(nz, nz)
        th = np.arange(nz)[ix["theta"]]
        for i, v in zip(th, ca.vertsplit(ws(z[:6]))):
            Qw[int(i), int(i)] = j2 * (self.dt * v) ** 2
        on = self.wheel_rate_noise != 0.0 and self.encoders is not None
        self._Qw = ca.Function("ekf_rate_noise", [z, j2], [Qw]) if on else None
        #: The wheel-rate noise's relative variance the prediction uses (the adaptive estimate).
        self._rate_var = np.array([self._j2_fixed])
        #: The process noise covariance of one step, ``Q(z, u) = G sigma^2 G^T + Q_c (+ Q_w(z))``
        #: (see the class and ``wheel_rate_noise``; ``"adaptive"``: Q_w at no rate noise).
        Q = self.process_noise**2 * (G @ G.T) + Qc + (ca.substitute(Qw, j2, self._j2_fixed) if on else 0)
        self.process_covariance = ca.Function("ekf_process_noise", [z, u], [Q], ["z", "u"], ["Q"])
        self._Qc, self._s2 = Qc, self.process_noise**2
        # The step and both Jacobians from one expression graph (sparse F and G), inlined into
        # the step Functions.
        self._model = ca.Function("ekf_model", [z, u], [zn, F, G])

        models = {}
        if self.encoders is not None:
            models["encoders"] = z[ix["theta"]]
        if self.gyro is not None:
            models["gyro"] = z[5] + (z[ix["bias"]] if self.estimate_gyro_bias else 0)
        if self.pose is not None:
            models["pose"] = z[:3]
        #: ``kind -> Function (z) -> (y_pred, H)``: each measurement model with its Jacobian.
        self.measurement_models = {k: ca.Function(f"h_{k}", [z], [e, ca.jacobian(e, z)], ["z"], ["y", "H"]) for k, e in models.items()}
        # A model whose Jacobian does not depend on z is affine, y = H z + c (all of them here).
        self._affine: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for k, e in models.items():
            if not ca.depends_on(ca.jacobian(e, z), z):
                c, H = self.measurement_models[k](np.zeros(nz))
                self._affine[k] = (np.asarray(H, dtype=float), np.asarray(c, dtype=float).ravel())

        self._kernels: dict[tuple[bool, tuple[str, ...]], _Kernel] = {}
        if self.compiled:
            # Compiled at construction (and cached on disk), never in the middle of a run: the
            # usual steps and the pieces any other step is split into.
            keys = [(True, ()), (True, self._common), (False, self._common)] + [(False, (k,)) for k in self._R]
            for key in dict.fromkeys(k for k in keys if k[0] or k[1]):
                self._kernels[key] = self._make_kernel(*key)

    def _ysize(self, kind: str) -> int:
        """Values a ``kind`` measurement takes in a kernel: its own, and for the encoders with
        the slip model one more, the reading's slip bound (see :meth:`_slip_bound`)."""
        return self._R[kind].shape[0] + (1 if kind == "encoders" and self.slip_threshold is not None else 0)

    def _make_kernel(self, predict: bool, kinds: tuple[str, ...]) -> _Kernel:
        """The step Function of one sequence: predict (if ``predict``), then fuse ``kinds`` in
        order, the gated kinds behind ``q > threshold`` (an input: ``inf`` fuses unconditionally)."""
        nz, n, ix = self.nz, self.nu, self.index
        sizes = [self._ysize(k) for k in kinds]
        gated = [i for i, k in enumerate(kinds) if k in self._thr]
        rate = predict and self._Qw is not None
        n_in = nz + nz * nz + (n + (1 if rate else 0) if predict else 0) + sum(sizes) + len(gated)
        w = ca.SX.sym("in", n_in)
        z = w[:nz]
        o = nz + nz * nz
        zc, Pc = z, ca.reshape(w[nz:o], nz, nz).T  # numpy passes P in C order
        outs = []
        if predict:
            u = w[o : o + n]
            o += n
            zn, F, G = self._model(z, u)
            Pn = ca.mtimes(ca.mtimes(F, Pc), F.T) + self._s2 * ca.mtimes(G, G.T) + ca.sparsify(ca.DM(self._Qc))
            if rate:
                Pn = Pn + self._Qw(z, w[o])
                o += 1
            zc, Pc = zn, _mirrored(Pn)
            outs += [zc, ca.vec(Pc)]
        y = w[o : o + sum(sizes)]
        thr = w[o + sum(sizes) :]
        qs, slips, slip_pos = [], [], []
        eye = ca.DM.eye(nz)
        o = 0
        for i, kind in enumerate(kinds):
            m = self._R[kind].shape[0]
            yp, H = self.measurement_models[kind](zc)
            nu = y[o : o + m] - yp
            c = y[o + m] if sizes[i] > m else None  # the encoders' slip bound (inf: no slip)
            o += sizes[i]
            if kind == "pose":
                nu[2] = _wrap_sx(nu[2])
            R = ca.sparsify(ca.DM(self._R[kind]))
            PHt = ca.mtimes(Pc, H.T)
            Sm = ca.mtimes(H, PHt) + R
            Si = 1.0 / Sm if m == 1 else ca.inv(Sm)
            q = ca.bilin(Si, nu, nu)
            if c is not None:
                # Slip: on a reading the kinematic test flagged (c finite), a wheel whose count is
                # further from the rigid model's angle than c standard deviations turned by more
                # than the body moved. Its
                # angle state is re-opened (variance raised until the innovation is exactly at
                # the threshold: a slip increment as process noise), so the count re-anchors
                # that angle and moves the velocities by at most a threshold's worth.
                c2 = c * c
                s_ii = ca.diag(Sm)
                grow = ca.fmax(0.0, nu * nu / c2 - s_ii)
                th = ix["theta"]
                Pc = Pc + ca.diagcat(ca.SX.zeros(th.start, th.start), ca.diag(grow), ca.SX.zeros(nz - th.stop, nz - th.stop))
                PHt = ca.mtimes(Pc, H.T)
                Sm = ca.mtimes(H, PHt) + R
                Si = ca.inv(Sm)
                slips.append(ca.sum1(grow > 0))
                slip_pos.append(i)
            K = ca.mtimes(PHt, Si)
            IKH = eye - ca.mtimes(K, H)
            Pj = _mirrored(ca.mtimes(ca.mtimes(IKH, Pc), IKH.T) + ca.mtimes(ca.mtimes(K, R), K.T))
            zj = zc + ca.mtimes(K, nu)
            if i in gated:
                rejected = q > thr[gated.index(i)]
                zj, Pj = ca.if_else(rejected, zc, zj), ca.if_else(rejected, Pc, Pj)
            zc, Pc = zj, Pj
            qs.append(q)
        if kinds:
            outs += [zc, ca.vec(Pc), ca.vertcat(*qs, *slips)]
        name = "ekf_step_" + ("predict_" if predict else "") + "_".join(kinds)
        # Common subexpressions merged (identical operations: the same values, fewer of them).
        fn = ca.Function(name, [w], [ca.densify(ca.cse(ca.vertcat(*outs)))])
        if self.compiled:
            from ..codegen import compile_function

            fn = compile_function(fn)
        return _Kernel(fn, predict, nz, n, sizes, gated, slip_pos, self._rate_var if rate else None)

    def _kernel(self, predict: bool, kinds: tuple[str, ...], *, build: bool = False) -> _Kernel | None:
        key = (predict, kinds)
        kern = self._kernels.get(key)
        if kern is None and (build or (not self.compiled and len(self._kernels) < _MAX_KERNELS)):
            kern = self._kernels[key] = self._make_kernel(predict, kinds)
        return kern

    def _run(self, z, P, u, kinds: tuple[str, ...], ys: list, thr: list):
        """``(z_prior, P_prior, z, P, nis)`` of one step sequence: one Function call, or the
        pieces that are built when there is no Function for the whole sequence. The slipping
        wheels of each encoder reading are added to :attr:`_slips` by position."""
        if u is None and not kinds:
            return z, P, z, P, []
        kern = self._kernels.get((u is not None, kinds)) or self._kernel(u is not None, kinds)
        if kern is not None:
            zp, Pp, z, P, q = kern(z, P, u, ys, thr)
            return zp, Pp, z, P, self._split_slips(q, len(kinds), kern.slips, 0)
        zp, Pp, q, pos, c = z, P, [], 0, self._common
        while u is not None or pos < len(kinds):
            rest = kinds[pos:]
            if c and rest[: len(c)] == c:
                key = (u is not None, c)
            else:
                key = (u is not None, () if u is not None else rest[:1])
            m = len(key[1])
            kern = self._kernel(*key, build=True)
            zp_, Pp_, z, P, qi = kern(z, P, u, ys[pos : pos + m], thr[pos : pos + m])
            if u is not None:
                zp, Pp = zp_, Pp_
            q += self._split_slips(qi, m, kern.slips, pos)
            pos += m
            u = None
        return zp, Pp, z, P, q

    def _split_slips(self, q, m: int, slips: tuple, offset: int) -> list:
        """The first ``m`` values of a kernel's NIS output; the slipping-wheel counts that
        follow are recorded in :attr:`_slips` at the measurements' positions (plus ``offset``)."""
        q = list(q)
        for j, pos in enumerate(slips):
            self._slips[offset + pos] = q[m + j]
        return q[:m]
