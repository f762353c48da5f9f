"""The bounded QP's interior point (``csrc/omnictrl_qp.c``) for the Python RTI: the exported C
step's own QP solver, compiled once into the verified cache (:func:`omnictrl.codegen.compile_c`)
and called through ctypes on NumPy views of its data.

The problem (``omnictrl_qp.h``), in the deviations ``x_k`` (``x_0`` given) and ``u_k``::

    min  sum_k 1/2 x_k' diag(Qd_k) x_k + q_k' x_k + 1/2 u_k' diag(Rd_k) u_k + r_k' u_k
         + sum over soft rows rho (s_lo + s_hi)
    s.t. x_{k+1} = A_k x_k + B_k u_k + b_k,   ulo_k <= u_k <= uhi_k,
         glo_kj - s_lo <= C_kj x_k + D_kj u_k <= ghi_kj + s_hi,  s >= 0

Mehrotra's predictor-corrector on the Riccati recursion: each iteration costs one
factorisation and two solves whatever is active, so a solve's worst case is its iteration cap
times one iteration, and it is certified by its own KKT residuals (a solve that does not reach
the tolerance within the cap is reported, never used).

:class:`RTIQP` writes the RTI's QP into it with the exported step's rows, in the same order:
per stage the wheel speeds (nodes 1..N), the motor supply (each interval's end, and the first
torque at the measured speeds), and the obstacles' half-planes (each interval's start and end),
all soft; a row that a stage does not have has both sides infinite (it is then no row at all).
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

__all__ = ["StagewiseIP", "RTIQP", "qp_struct", "SOFT_PENALTY", "IP_MAX_ITER", "IP_TOL", "QP_SOLVED"]

#: The C sources (shared with omnictrl.export).
CSRC = Path(__file__).resolve().parent / "csrc"
#: Penalty of the soft wheel-speed and supply rows per unit of the unit-norm row (the exported
#: step's; it exceeds their multipliers wherever they can be kept: an exact penalty).
SOFT_PENALTY = 1e4
#: Iteration cap of one solve (the exported step's default).
IP_MAX_ITER = 30
#: KKT tolerance (relative stationarity, rows, dynamics; mean complementarity x 1e-3).
IP_TOL = 1e-9
#: ``oc_qp_solve``'s return codes.
QP_SOLVED, QP_CAPPED, QP_NONFINITE, QP_STALLED = 0, 1, 2, 3
FLAG_TEXT = {QP_CAPPED: "not certified within {cap} iterations", QP_NONFINITE: "a non-finite value in its data or iterate",
             QP_STALLED: "its Newton system lost definiteness"}


def qp_struct(real, N: int, nu: int, rows: int) -> type:
    """The data and iterate at the head of ``oc_qp`` (omnictrl_qp.h) as a ctypes Structure."""
    M, NX = max(rows, 1), 6

    def arr(*shape):
        t = real
        for s in reversed(shape):
            t = t * s
        return t

    class _QP(ctypes.Structure):
        _fields_ = [("A", arr(N, NX * NX)), ("B", arr(N, NX * nu)), ("b", arr(N, NX)), ("Qd", arr(N + 1, NX)), ("q", arr(N + 1, NX)),
                    ("Rd", arr(N, nu)), ("r", arr(N, nu)), ("ulo", arr(N, nu)), ("uhi", arr(N, nu)), ("nrow", ctypes.c_int * (N + 1)),
                    ("C", arr(N + 1, M, NX)), ("D", arr(N + 1, M, nu)), ("glo", arr(N + 1, M)), ("ghi", arr(N + 1, M)), ("rho", arr(N + 1, M)),
                    ("x0", arr(NX)), ("x", arr(N + 1, NX)), ("u", arr(N, nu))]

    return _QP


class _Stats(ctypes.Structure):
    _fields_ = [("iterations", ctypes.c_int), ("res_stat", ctypes.c_double), ("res_eq", ctypes.c_double), ("res_ineq", ctypes.c_double),
                ("mu", ctypes.c_double), ("max_slack", ctypes.c_double)]


def _wrapper(N: int, nu: int, rows: int) -> str:
    return (
        "/* The bounded QP of omnictrl_qp.c at fixed sizes, for omnictrl.mpc.ipqp. */\n"
        "typedef double oc_real;\n#define OC_QP_STANDALONE 1\n"
        f"#define OC_N {N}\n#define OC_NU {nu}\n#define OC_QP_ROWS {rows}\n"
        '#include "omnictrl_qp.c"\n'
        "long oc_qp_sizeof(void) { return (long)sizeof(oc_qp); }\n"
        "const oc_qp_stats* oc_qp_get_stats(const oc_qp* p) { return &p->stats; }\n"
    )


def _library(N: int, nu: int, rows: int):
    """The compiled QP of these sizes from the cache (None without a working compiler)."""
    from ..codegen import compile_c

    files = {n: (CSRC / n).read_text() for n in ("omnictrl_qp.c", "omnictrl_qp.h")}
    files["ipqp.c"] = _wrapper(N, nu, rows)
    return compile_c(f"omnictrl_qp_N{N}_nu{nu}_rows{rows}", files, "ipqp.c", what=f"the RTI's bounded QP (N = {N}, {rows} rows a stage)",
                     instead="the RTI's bounded QP is solved by OSQP instead (and HPIPM for obstacle rows)")


class StagewiseIP:
    """One ``oc_qp`` of ``N`` stages, ``nu`` inputs and ``rows`` rows a stage, in memory owned
    here, with NumPy views of its data (row-major shapes: ``A`` (N, 6, 6), ``B`` (N, 6, nu),
    ``b`` (N, 6), ``Qd``, ``q`` (N + 1, 6), ``Rd``, ``r``, ``ulo``, ``uhi`` (N, nu), ``nrow``
    (N + 1), ``C`` (N + 1, rows, 6), ``D`` (N + 1, rows, nu), ``glo``, ``ghi``, ``rho``
    (N + 1, rows), ``x0`` (6)) and of its iterate (``x`` (N + 1, 6), ``u`` (N, nu): the
    starting guess before :meth:`solve`, the solution after).

    Use :meth:`create`, which returns None where no C compiler works.
    """

    def __init__(self, lib, N: int, nu: int, rows: int) -> None:
        self.N, self.nu, self.rows = N, nu, rows
        lib.oc_qp_sizeof.restype, lib.oc_qp_sizeof.argtypes = ctypes.c_long, []
        lib.oc_qp_solve.restype, lib.oc_qp_solve.argtypes = ctypes.c_int, [ctypes.c_void_p, ctypes.c_int, ctypes.c_double]
        lib.oc_qp_get_stats.restype, lib.oc_qp_get_stats.argtypes = ctypes.POINTER(_Stats), [ctypes.c_void_p]
        self._lib = lib
        head = qp_struct(ctypes.c_double, N, nu, rows)
        self._mem = ctypes.create_string_buffer(max(int(lib.oc_qp_sizeof()), ctypes.sizeof(head)))
        self._addr = ctypes.addressof(self._mem)
        q = head.from_buffer(self._mem)
        view = lambda name: np.ctypeslib.as_array(getattr(q, name))  # noqa: E731
        # column-major in C: A[k][i + 6 j] is A_k[i, j]
        self.A = view("A").reshape(N, 6, 6).transpose(0, 2, 1)
        self.B = view("B").reshape(N, nu, 6).transpose(0, 2, 1)
        for name in ("b", "Qd", "q", "Rd", "r", "ulo", "uhi", "nrow", "C", "D", "glo", "ghi", "rho", "x0", "x", "u"):
            setattr(self, name, view(name))
        self._stats = lib.oc_qp_get_stats(self._addr).contents
        self.nrow[:] = rows

    @classmethod
    def create(cls, N: int, nu: int, rows: int) -> StagewiseIP | None:
        """The QP of these sizes, compiled (or loaded from the cache); None without a working
        C compiler.

        Raises
        ------
        ConfigError
            If ``N`` (stages) or ``nu`` (inputs) is not an integer of at least 1, or ``rows`` (a
            stage's rows) not one of at least 0.
        """
        from .. import validation as V

        N = V.integer("N", N, minimum=1, maximum=10000)
        nu = V.integer("nu", nu, minimum=1, maximum=64)
        rows = V.integer("rows", rows, minimum=0, maximum=10000)
        lib = _library(N, nu, rows)
        return None if lib is None else cls(lib, N, nu, rows)

    def solve(self, max_iter: int | None = None, tol: float | None = None) -> int:
        """Solve from the iterate in ``x``, ``u``: at most ``max_iter`` iterations (default
        :data:`IP_MAX_ITER`); the return code (:data:`QP_SOLVED` when every KKT residual is
        below ``tol``, default :data:`IP_TOL`)."""
        cap = IP_MAX_ITER if max_iter is None else int(max_iter)
        return int(self._lib.oc_qp_solve(self._addr, cap, float(IP_TOL if tol is None else tol)))

    @property
    def stats(self) -> dict:
        """The last solve's iterations, KKT residuals and largest soft slack."""
        s = self._stats
        return {f: getattr(s, f) for f, _ in s._fields_}


class RTIQP:
    """The RTI's bounded QP on :class:`StagewiseIP`, with the exported step's rows (module notes).

    Parameters
    ----------
    N, n : int
        Stages and torques.
    speed, voltage : bool
        Whether the wheel-speed rows, the motor supply's rows are present.
    S : int
        Obstacle half-planes per interval (0: none).
    Q, Qf, R : numpy.ndarray
        The cost's diagonals.
    obstacle_penalty : float
        The obstacle rows' penalty per metre.
    """

    def __init__(self, ip: StagewiseIP, N: int, n: int, *, speed: bool, voltage: bool, S: int, Q, Qf, R, obstacle_penalty: float) -> None:
        self.ip, self.N, self.n, self.S = ip, N, n, S
        self._sp = slice(0, n if speed else 0)
        o = self._sp.stop
        self._ve = slice(o, o + (n if voltage else 0))
        self._vm = slice(self._ve.stop, self._ve.stop + (n if voltage else 0))
        o = self._vm.stop
        self._os = o + 2 * np.arange(S)  # interval k's start rows (node k), interleaved with
        self._oe = self._os + 1  # its end rows (node k + 1, through the dynamics), as in C
        ip.Qd[:N] = Q
        ip.Qd[N] = Qf
        ip.Rd[:] = R
        ip.C[:] = 0.0
        ip.D[:] = 0.0
        ip.glo[:] = -np.inf
        ip.ghi[:] = np.inf
        ip.rho[:] = 0.0
        ip.rho[:, : self._vm.stop] = SOFT_PENALTY
        ip.rho[:, o:] = obstacle_penalty

    def solve(self, *, A, B, W, F, xbar, ubar, x0, q, tau_max, omega, w_scale, omega_max, volt=None, hp=None, start=None, max_iter=None):
        """One QP: returns ``(z, flag, stats)`` with ``z`` the step in the OSQP layout
        ``[dx_0..dx_N, du_0..du_{N-1}]``.

        ``A``, ``B``: (N, 6, 6), (N, 6, n); ``W`` (N, n, 6) the wheel-speed Jacobians at the
        interval ends and ``omega`` (N, n) their values; ``F`` (N, 6) the model's next states;
        ``q`` the linear cost in the OSQP layout; ``volt``: ``(a, b, v_bus, v_scale,
        om_meas)`` of the supply ``|a tau + b omega| <= v_bus``; ``hp``: the half-planes
        (normals (N, S, 2), b0, b1 (N, S)); ``start``: the starting torques' deviations
        (N, n), default zero; ``max_iter``: the cap (default :data:`IP_MAX_ITER`).
        """
        ip, N, n = self.ip, self.N, self.n
        ip.A[:] = A
        ip.B[:] = B
        ip.b[:] = F - xbar[1:]
        ip.q[:] = q[: 6 * (N + 1)].reshape(N + 1, 6)
        ip.r[:] = q[6 * (N + 1) :].reshape(N, n)
        ip.ulo[:] = -tau_max - ubar
        ip.uhi[:] = tau_max - ubar
        ip.x0[:] = x0 - xbar[0]
        if self._sp.stop:  # the speeds at node k (k >= 1), linearised at interval k - 1's end
            ip.C[1:, self._sp] = W * w_scale[None, :, None]
            ip.glo[1:, self._sp] = (-omega_max - omega) * w_scale
            ip.ghi[1:, self._sp] = (omega_max - omega) * w_scale
        if volt is not None:
            self._supply(A, B, W, ubar, omega, volt)
        if self.S and hp is not None:
            self._halfplanes(A, B, F, xbar, hp)
        ip.u[:] = 0.0 if start is None else start
        ip.x[:] = 0.0
        flag = ip.solve(IP_MAX_ITER if max_iter is None else max_iter)
        z = np.concatenate([ip.x.ravel(), ip.u.ravel()])
        return z, flag, ip.stats

    def _supply(self, A, B, W, ubar, omega, volt) -> None:
        """The supply at interval k's end: ``a (ubar + du) + b (om + W dx_{k+1})`` with
        ``dx_{k+1} = A dx_k + B du_k + gap``; at stage 0 also the first torque at the measured speeds."""
        ip, N, n = self.ip, self.N, self.n
        a, b, vb, vs, om_meas = volt
        v0 = a * ubar + b * omega + b * np.einsum("kij,kj->ki", W, ip.b)
        ip.C[:N, self._ve] = vs[None, :, None] * b * np.einsum("kij,kjc->kic", W, A)
        ip.D[:N, self._ve] = vs[None, :, None] * (b * np.einsum("kij,kjc->kic", W, B) + a * np.eye(n)[None])
        ip.glo[:N, self._ve] = (-vb - v0) * vs
        ip.ghi[:N, self._ve] = (vb - v0) * vs
        v00 = a * ubar[0] + b * om_meas
        ip.D[0, self._vm] = vs[:, None] * a * np.eye(n)
        ip.glo[0, self._vm] = (-vb - v00) * vs
        ip.ghi[0, self._vm] = (vb - v00) * vs

    def _halfplanes(self, A, B, F, xbar, hp) -> None:
        """Interval k's half-planes at its start (node k, k >= 1) and, through the linearised
        dynamics, at its end: ``n . (A dx_k + B du_k) >= b1 - n . F_k``; unused ones (no
        obstacle) left out."""
        ip, N = self.ip, self.N
        nrm, b0, b1, which = hp
        used = which >= 0
        os_, oe = self._os, self._oe
        ip.C[:N, os_, :2] = nrm
        lo0 = b0 - np.einsum("kic,kc->ki", nrm, xbar[:N, :2])
        lo0[0] = -np.inf  # node 0 is the measured state
        ip.glo[:N, os_] = np.where(used, lo0, -np.inf)
        ip.C[:N, oe] = np.einsum("kic,kcj->kij", nrm, A[:, :2])
        ip.D[:N, oe] = np.einsum("kic,kcj->kij", nrm, B[:, :2])
        ip.glo[:N, oe] = np.where(used, b1 - np.einsum("kic,kc->ki", nrm, F[:, :2]), -np.inf)
