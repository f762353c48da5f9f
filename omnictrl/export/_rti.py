"""The sources of an exported RTI NMPC: CasADi-generated model code and the data tables of
the fixed C step (``templates/omnictrl_rti.c``).

What is generated (``omnictrl_rti_gen.c``, one CasADi ``CodeGenerator`` file):

- ``oc_lin``: every stage's linearisation in one call (the same mapped Function the Python
  RTI evaluates: ``F(x_k, u_k)``, ``dF/dx``, ``dF/du``, the wheel speeds and their Jacobian);
- ``oc_lq``: the bound-free QP solved exactly by a Riccati recursion (the Python RTI's);
- ``oc_qp``: the full QP with its torque and wheel-speed bounds, by CasADi's ``qrqp`` (a
  primal-dual active-set method that ships as source with CasADi: exact at its solution, like
  the Python RTI's polished OSQP, and free of heap use);
- ``oc_invdyn``: the inverse dynamics, for the braking step of the safe stop.

The QP's constraint matrix is assembled in C from the linearisation by two tables written
here (``OC_A_SRC``, ``OC_A_COEF``: each nonzero is a constant or a signed entry of ``oc_lin``'s
output), so its sparsity, and that of ``qrqp``'s KKT system, is fixed at export.
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import scipy.sparse as sp

from ..errors import ConfigError
from ..mpc.base import Backend
from ..mpc.rti import RTISolver

#: qrqp settings of the exported QP: the tolerances of an exact active-set solution.
QP_MAX_ITER = 200
QP_TOL = 1e-10


@dataclasses.dataclass
class Sources:
    """What the C sources of one exported RTI NMPC are made of."""

    functions: list  # CasADi Functions to generate
    defines: dict  # name -> int or float (macros of the data header)
    tables: dict  # name -> (C type, numpy array)
    summary: dict  # for the manifest (JSON)


def _check_controller(ctrl) -> None:
    from ..mpc.nmpc import NMPC

    if not isinstance(ctrl, NMPC):
        raise ConfigError.field("controller", type(ctrl).__name__, "an NMPC (backend 'rti') or a VelocityLoop")
    if ctrl.backend is not Backend.RTI:
        raise ConfigError.field("controller.backend", ctrl.backend.value, "'rti' (the converged backends are not exported to C)")
    o = ctrl.options
    if o.offset_free > 0:
        raise ConfigError.field(
            "controller.options.offset_free", o.offset_free, "0 (the exported C step takes a torque offset from your estimator: omnictrl_rti_set_disturbance)"
        )
    if not o.rti_riccati:
        raise ConfigError.field("controller.options.rti_riccati", o.rti_riccati, "True (the exported step solves the bound-free QP by Riccati first)")
    if o.time_budget is not None:
        raise ConfigError.field("controller.options.time_budget", o.time_budget, "None (the fixed-rate loop keeps the deadline: omnictrl.realtime)")
    if o.obstacles:
        # The half-planes change every sample (omnictrl.obstacles): the exported QP's
        # constraint matrix is assembled from oc_lin's output by fixed tables; issue 26's
        # bounded QP is to carry them as per-stage parameters.
        raise ConfigError.field(
            "controller.options.obstacles", o.obstacles, "0: the exported C step does not carry obstacles yet (the Python NMPC does, backend 'rti' or 'ipopt')"
        )
    if ctrl.limits.voltage_limited:
        # Tried: the supply's rows in qrqp's QP. It failed on 10 of 65 active-set samples of a
        # lemniscate where the supply binds (and claimed success 0.1 outside the rows at unit
        # row norm): issue 26's bounded QP is to carry them.
        raise ConfigError.field(
            "controller.limits.motor", f"a {ctrl.limits.motor.v_bus:g} V supply",
            "a motor without a voltage bound (v_bus = inf) or none: the exported C step keeps the torque and speed bounds only, "
            "not yet the motor's voltage envelope (the Python NMPC keeps it)",
        )


def build(ctrl) -> Sources:
    """The generated Functions and data tables of ``ctrl`` (an NMPC with the RTI backend)."""
    _check_controller(ctrl)
    N = ctrl.horizon
    opts = dataclasses.replace(ctrl.options, compiled=False)
    s = RTISolver(ctrl.robot, N, ctrl.dt, ctrl.weights, ctrl.limits, opts)
    speed = math.isfinite(ctrl.limits.omega_max)
    lay = _layout(s, N, ctrl.nu, speed)
    Q, R, Qf = s.cost_diagonals
    oc_qp = _qp_function(lay, np.concatenate([np.tile(Q, N), Qf, np.tile(R, N)]))
    lin, lq, invdyn = _model_functions(s, ctrl.robot)
    defines, tables, summary = _data(ctrl, s, lay, speed)
    return Sources([lin, lq, oc_qp, invdyn], defines, tables, summary)


@dataclasses.dataclass
class _Layout:
    """The exported QP's sizes and how the C step assembles its constraint matrix."""

    cut: list  # row offsets of one stage's column of oc_lin's output (RTISolver.cut)
    nz: int  # variables: the states, then the torques
    na: int  # constraint rows
    sparsity: ca.Sparsity  # of the constraint matrix
    a_src: np.ndarray  # per nonzero (column-major): its entry of oc_lin's output, -1 a constant
    a_coef: np.ndarray  # per nonzero: the constant, or the factor of that entry
    a_row: np.ndarray  # per nonzero: its row (the C step checks the QP's claim, row by row)
    a_colptr: np.ndarray  # column pointers (nz + 1) of the column-major nonzeros


def _layout(s: RTISolver, N: int, n: int, speed: bool) -> _Layout:
    """The constraint matrix of the QP as the C step assembles it (``OC_A_SRC``, ``OC_A_COEF``)."""
    cut = [int(c) for c in s.cut]
    nrow = cut[-1]
    nxv = 6 * (N + 1)
    nz = nxv + n * N
    spA, spB, spW = s.sparsity
    pA = np.array(spA.get_triplet()).T
    pB = np.array(spB.get_triplet()).T
    pW = np.array(spW.get_triplet()).T
    w_scale = s.w_scale

    # Constraint rows of the QP (torques are simple bounds): the initial state, the dynamics and,
    # with a finite limit, the scaled wheel speeds. value = coef * (1 if src < 0 else L[src]),
    # L the output of oc_lin (nrow x N, column-major).
    rows, cols, src, coef = [], [], [], []

    def entry(r, c, sidx, cf):
        rows.append(r)
        cols.append(c)
        src.append(sidx)
        coef.append(cf)

    for i in range(6):
        entry(i, i, -1, 1.0)
    for k in range(N):
        for i in range(6):
            entry(6 + 6 * k + i, 6 * (k + 1) + i, -1, 1.0)
        for e, (i, j) in enumerate(pA):
            entry(6 + 6 * k + i, 6 * k + j, k * nrow + cut[1] + e, -1.0)
        for e, (i, j) in enumerate(pB):
            entry(6 + 6 * k + i, nxv + n * k + j, k * nrow + cut[2] + e, -1.0)
    na = 6 * (N + 1)
    if speed:
        for k in range(N):
            for e, (i, j) in enumerate(pW):
                entry(na + n * k + i, 6 * (k + 1) + j, k * nrow + cut[4] + e, float(w_scale[i]))
        na += n * N
    ids = np.arange(1, len(rows) + 1, dtype=float)
    csc = sp.coo_matrix((ids, (rows, cols)), shape=(na, nz)).tocsc()
    order = csc.data.astype(int) - 1
    spAqp = ca.Sparsity(na, nz, csc.indptr.tolist(), csc.indices.tolist())
    return _Layout(cut, nz, na, spAqp, np.array(src, dtype=np.int64)[order], np.array(coef, dtype=float)[order],
                   np.asarray(csc.indices, dtype=np.int64), np.asarray(csc.indptr, dtype=np.int64))


def _qp_function(lay: _Layout, hdiag: np.ndarray) -> ca.Function:
    """``oc_qp``: the bounded QP by qrqp, of the data that changes per sample (H is constant)."""
    nz, na, spAqp = lay.nz, lay.na, lay.sparsity
    qp = ca.conic(
        "oc_qp_solver",
        "qrqp",
        {"h": ca.Sparsity.diag(nz), "a": spAqp},
        {
            "print_iter": False,
            "print_header": False,
            "print_info": False,
            "error_on_fail": False,
            "max_iter": QP_MAX_ITER,
            "constr_viol_tol": QP_TOL,
            "dual_inf_tol": QP_TOL,
        },
    )
    # One Function of the data that changes per sample: H is constant (a table), A's nonzeros,
    # the gradient, the bounds and the warm start come from the C step.
    g = ca.MX.sym("g", nz)
    anz = ca.MX.sym("a", spAqp.nnz())
    lba, uba = ca.MX.sym("lba", na), ca.MX.sym("uba", na)
    lbx, ubx = ca.MX.sym("lbx", nz), ca.MX.sym("ubx", nz)
    x0, lx0, la0 = ca.MX.sym("x0", nz), ca.MX.sym("lam_x0", nz), ca.MX.sym("lam_a0", na)
    sol = qp(h=ca.DM(ca.Sparsity.diag(nz), hdiag), g=g, a=ca.MX(spAqp, anz), lba=lba, uba=uba, lbx=lbx, ubx=ubx, x0=x0, lam_x0=lx0, lam_a0=la0)
    return ca.Function(
        "oc_qp", [g, anz, lba, uba, lbx, ubx, x0, lx0, la0], [sol["x"], sol["lam_x"], sol["lam_a"]],
        ["g", "a", "lba", "uba", "lbx", "ubx", "x0", "lam_x0", "lam_a0"], ["x", "lam_x", "lam_a"],
    )


def _model_functions(s: RTISolver, robot) -> tuple[ca.Function, ca.Function, ca.Function]:
    """``oc_lin`` (every stage's linearisation), ``oc_lq`` (the Riccati step) and ``oc_invdyn``."""
    lin = s.lin
    zin = lin.mx_in(0)
    lin = ca.Function("oc_lin", [zin], [lin(zin)], ["z"], ["lin"])
    lqin = s.lq.mx_in()
    lq = ca.Function("oc_lq", lqin, s.lq.call(lqin), ["zbar", "lin", "q", "e0"], ["z", "lam", "omega"])
    xs, qdd = ca.SX.sym("x", 6), ca.SX.sym("qdd", 3)
    invdyn = ca.Function("oc_invdyn", [xs, qdd], [robot.inverse_dynamics(xs, qdd)], ["x", "qdd"], ["tau"])
    return lin, lq, invdyn


def _data(ctrl, s: RTISolver, lay: _Layout, speed: bool) -> tuple[dict, dict, dict]:
    """The macros and tables of the data header, and the manifest's summary of the controller."""
    N, n, dt, limits, cut, nz, na = ctrl.horizon, ctrl.nu, ctrl.dt, ctrl.limits, lay.cut, lay.nz, lay.na
    Q, R, Qf = s.cost_diagonals
    nnz = int(lay.sparsity.nnz())
    o = ctrl.options
    fb = N - 1 if o.fallback_samples is None else min(o.fallback_samples, N - 1)
    defines = {
        "OC_N": N, "OC_NU": n, "OC_NROW": cut[-1], "OC_NZ": nz, "OC_NA": na, "OC_NNZ_A": nnz,
        "OC_SPEED_LIMITED": int(speed), "OC_RTI_ITERATIONS": o.rti_iterations,
        "OC_CUT0": cut[0], "OC_CUT1": cut[1], "OC_CUT3": cut[3], "OC_CUT4": cut[4],
        "OC_FALLBACK_SAMPLES": fb,
    }
    fdefines = {
        "OC_DT": float(dt), "OC_TAU_MAX": float(limits.tau_max), "OC_OMEGA_MAX": float(limits.omega_max) if speed else 0.0,
        "OC_RTI_TOL": float(o.rti_tol), "OC_SAFE_STOP_AFTER": -1.0 if o.safe_stop_after is None else float(o.safe_stop_after),
        "OC_BRAKE_PERIODS": 2.0, "OC_TIME_RTOL": 1e-9,
    }
    tables = {
        "OC_Q": ("double", Q), "OC_QF": ("double", Qf), "OC_R": ("double", R),
        "OC_W_SCALE": ("double", np.asarray(s.w_scale, dtype=float)),
        "OC_A_SRC": ("int", lay.a_src), "OC_A_COEF": ("double", lay.a_coef),
        "OC_A_ROW": ("int", lay.a_row), "OC_A_COLPTR": ("int", lay.a_colptr),
    }
    p = ctrl.robot.params
    summary = {
        "kind": "rti", "N": N, "nu": n, "dt": dt, "tau_max": limits.tau_max, "omega_max": limits.omega_max if speed else None,
        "rti_iterations": o.rti_iterations, "substeps": o.substeps, "fallback_samples": fb,
        "safe_stop_after": o.safe_stop_after, "weights": {"Q": list(map(float, Q)), "R": list(map(float, R)), "terminal": float(ctrl.weights.terminal)},
        "model": {"name": p.name, "m": p.m, "Iz": p.Iz, "J": p.J, "r": p.r, "friction": p.friction},
        "qp": {"solver": "qrqp (CasADi, generated)", "variables": nz, "rows": na, "nnz_A": nnz, "max_iter": QP_MAX_ITER, "tol": QP_TOL},
    }
    return {**defines, **fdefines}, tables, summary
