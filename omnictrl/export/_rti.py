"""The sources of an exported RTI NMPC: CasADi-generated model code and the data tables of
the fixed C step (``templates/omnictrl_rti.c``) and its QP (``omnictrl/mpc/csrc/omnictrl_qp.c``).

What is generated (``omnictrl_rti_gen.c``, one CasADi ``CodeGenerator`` file):

- ``oc_lin``: every stage's linearisation in one call (the same mapped Function the Python
  RTI evaluates: ``F(x_k, u_k)``, ``dF/dx``, ``dF/du``, the wheel speeds and their Jacobian);
- ``oc_lq``: the bound-free QP solved exactly by a Riccati recursion (the Python RTI's);
- ``oc_speeds``: the wheel speeds of a state (the supply's rows at the measured state);
- ``oc_invdyn``: the inverse dynamics, for the braking step of the safe stop.

The QP with its bounds is solved by the interior point of ``omnictrl_qp.c`` (fixed C, not
generated): the torque bounds hard, the wheel-speed rows and the motor supply's rows soft
with an exact L1 penalty (:data:`SOFT_PENALTY`), so it is always feasible; its iterations are
capped (:data:`QP_MAX_ITER`), and each costs the same whatever is active, so the step's worst
case is bounded by construction. The C step fills its stagewise data from ``oc_lin``'s output
through the nonzero tables written here (``OC_SPA_IDX`` and the like: each nonzero's place in
the dense stage matrix).

Obstacles (``MPCOptions.obstacles`` slots) are carried by ``omnictrl_obs.c`` (fixed C): the
Python RTI's half-planes of each interval's nearest ``obstacle_nearest`` obstacles, as soft rows
of the same QP (penalty ``obstacle_penalty`` per metre, one slack per row where the Python
RTI's QP shares one per interval: the same solution wherever the rows can be kept), and the
Python NMPC's judgement of a solved plan (follow, brake, evade, hold; the escape round a
circle), with its constants (``OC_OBS_*``, ``OC_ESCAPE_TURN``, ``OC_BLOCKED_*``).
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np

from ..errors import ConfigError
from ..mpc.base import Backend
from ..mpc.ipqp import IP_MAX_ITER, IP_TOL
from ..mpc.ipqp import SOFT_PENALTY as IP_SOFT_PENALTY
from ..mpc.rti import RTISolver

#: Iteration cap of the exported QP (Mehrotra predictor-corrector iterations; each is one
#: factorisation and two solves, whatever is active): the step's worst case is this many. The
#: Python RTI's interior point (omnictrl.mpc.ipqp) is the same solver with the same settings.
QP_MAX_ITER = IP_MAX_ITER
#: KKT tolerance of the exported QP (double precision): the residuals of stationarity
#: (relative to the gradient's and the multipliers' scale), of the rows and of the mean
#: complementarity (x 1e-3) it stops at.
QP_TOL = IP_TOL
#: The float build's tolerance (single precision cannot certify 1e-9).
QP_TOL_FLOAT = 1e-5
#: Penalty of the soft rows per unit of row (rows scaled to unit norm at rest: wheel speeds
#: in rad/s times the wheel's scale, the supply in V times its scale). It exceeds the rows'
#: multipliers wherever they can be kept, so there it changes nothing (an exact penalty).
SOFT_PENALTY = IP_SOFT_PENALTY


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


def build(ctrl) -> Sources:
    """The generated Functions and data tables of ``ctrl`` (an NMPC with the RTI backend)."""
    _check_controller(ctrl)
    N = ctrl.horizon
    opts = dataclasses.replace(ctrl.options, compiled=False)
    s = RTISolver(ctrl.robot, N, ctrl.dt, ctrl.weights, ctrl.limits, opts)
    speed = math.isfinite(ctrl.limits.omega_max)
    lin, lq, speeds, invdyn = _model_functions(s, ctrl.robot)
    defines, tables, summary = _data(ctrl, s, speed)
    return Sources([lin, lq, speeds, invdyn], defines, tables, summary)


def _dense_index(sp: ca.Sparsity) -> np.ndarray:
    """Each nonzero's place (column-major) in the dense matrix, in CasADi's nonzero order."""
    r, c = sp.get_triplet()
    return np.asarray(r, dtype=np.int64) + sp.size1() * np.asarray(c, dtype=np.int64)


def _model_functions(s: RTISolver, robot) -> tuple[ca.Function, ca.Function, ca.Function, ca.Function]:
    """``oc_lin`` (every stage's linearisation), ``oc_lq`` (the Riccati step), ``oc_speeds`` and ``oc_invdyn``."""
    lin = s.lin
    zin = lin.mx_in(0)
    lin = ca.Function("oc_lin", [zin], [lin(zin)], ["z"], ["lin"])
    lqin = s.lq.mx_in()
    lq = ca.Function("oc_lq", lqin, s.lq.call(lqin), ["zbar", "lin", "q", "e0"], ["z", "lam", "omega"])
    xs, qdd = ca.SX.sym("x", 6), ca.SX.sym("qdd", 3)
    invdyn = ca.Function("oc_invdyn", [xs, qdd], [robot.inverse_dynamics(xs, qdd)], ["x", "qdd"], ["tau"])
    speeds = ca.Function("oc_speeds", [xs], [robot.wheel_speeds(xs)], ["x"], ["omega"])
    return lin, lq, speeds, invdyn


def _data(ctrl, s: RTISolver, speed: bool) -> tuple[dict, dict, dict]:
    """The macros and tables of the data header, and the manifest's summary of the controller."""
    N, n, dt, limits = ctrl.horizon, ctrl.nu, ctrl.dt, ctrl.limits
    cut = [int(c) for c in s.cut]
    Q, R, Qf = s.cost_diagonals
    o = ctrl.options
    volt = bool(limits.voltage_limited)
    fb = N - 1 if o.fallback_samples is None else min(o.fallback_samples, N - 1)
    spA, spB, spW = s.sparsity
    # rows per stage: the speeds at the stage's state (stages 1..N), the supply at the end of
    # the stage's interval (0..N-1) and, at stage 0, at the measured speeds
    rows = (n if speed else 0) + (2 * n if volt else 0)
    S = s.obstacle_rows  # half-planes per interval: at its start and at its end
    rows += 2 * S
    defines = {
        "OC_N": N, "OC_NU": n, "OC_NROW": cut[-1], "OC_NZ": 6 * (N + 1) + n * N,
        "OC_SPEED_LIMITED": int(speed), "OC_VOLTAGE_LIMITED": int(volt), "OC_RTI_ITERATIONS": o.rti_iterations,
        "OC_CUT0": cut[0], "OC_CUT1": cut[1], "OC_CUT2": cut[2], "OC_CUT3": cut[3], "OC_CUT4": cut[4],
        "OC_NNZ_A": int(spA.nnz()), "OC_NNZ_B": int(spB.nnz()), "OC_NNZ_W": int(spW.nnz()),
        "OC_FALLBACK_SAMPLES": fb, "OC_QP_ROWS": rows, "OC_QP_MAX_ITER": QP_MAX_ITER,
        "OC_OBS": int(o.obstacles), "OC_OBS_ROWS": S,
    }
    mot = limits.motor if volt else None
    fdefines = {
        "OC_DT": float(dt), "OC_TAU_MAX": float(limits.tau_max), "OC_OMEGA_MAX": float(limits.omega_max) if speed else 0.0,
        "OC_RTI_TOL": float(o.rti_tol), "OC_SAFE_STOP_AFTER": -1.0 if o.safe_stop_after is None else float(o.safe_stop_after),
        "OC_BRAKE_PERIODS": 2.0, "OC_TIME_RTOL": 1e-9,
        "OC_QP_TOL_DOUBLE": QP_TOL, "OC_QP_TOL_FLOAT": QP_TOL_FLOAT, "OC_SOFT_PENALTY": SOFT_PENALTY,
        "OC_V_PER_TORQUE": float(mot.volts_per_torque) if volt else 0.0, "OC_V_PER_SPEED": float(mot.volts_per_speed) if volt else 0.0,
        "OC_V_BUS": float(mot.v_bus) if volt else 0.0,
        **_obstacle_defines(ctrl),
    }
    tables = {
        "OC_Q": ("double", Q), "OC_QF": ("double", Qf), "OC_R": ("double", R),
        "OC_W_SCALE": ("double", np.asarray(s.w_scale, dtype=float)),
        "OC_V_SCALE": ("double", np.asarray(s.v_scale, dtype=float) if volt else np.zeros(n)),
        "OC_SPA_IDX": ("int", _dense_index(spA)), "OC_SPB_IDX": ("int", _dense_index(spB)), "OC_SPW_IDX": ("int", _dense_index(spW)),
    }
    p = ctrl.robot.params
    summary = {
        "kind": "rti", "N": N, "nu": n, "dt": dt, "tau_max": limits.tau_max, "omega_max": limits.omega_max if speed else None,
        "rti_iterations": o.rti_iterations, "substeps": o.substeps, "fallback_samples": fb,
        "safe_stop_after": o.safe_stop_after, "weights": {"Q": list(map(float, Q)), "R": list(map(float, R)), "terminal": float(ctrl.weights.terminal)},
        "model": {"name": p.name, "m": p.m, "Iz": p.Iz, "J": p.J, "r": p.r, "friction": p.friction},
        "motor": None if not volt else {"volts_per_torque": float(mot.volts_per_torque), "volts_per_speed": float(mot.volts_per_speed), "v_bus": float(mot.v_bus)},
        "obstacles": None if not o.obstacles else {"slots": int(o.obstacles), "nearest": S, "margin": float(o.obstacle_margin),
                                                   "pad": float(_obstacle_defines(ctrl)["OC_OBS_PAD"]), "penalty": float(o.obstacle_penalty)},
        "qp": {"solver": "omnictrl interior point (Mehrotra on the Riccati recursion, omnictrl_qp.c)", "rows_per_stage": rows,
               "max_iter": QP_MAX_ITER, "tol": QP_TOL, "tol_float": QP_TOL_FLOAT, "soft_penalty": SOFT_PENALTY},
    }
    return {**defines, **fdefines}, tables, summary


def _obstacle_defines(ctrl) -> dict:
    """The obstacles' constants of the data header: the Python NMPC's (omnictrl.mpc.nmpc,
    omnictrl.obstacles), so that the C step judges a plan as it does."""
    from ..geometry import footprint_radius
    from ..mpc import nmpc
    from ..obstacles import THROUGH

    o = ctrl.options
    margin = float(o.obstacle_margin)
    return {
        "OC_OBS_PAD": float(footprint_radius(ctrl.robot.params)) + margin, "OC_OBS_MARGIN_M": margin,
        "OC_OBS_PENALTY": float(o.obstacle_penalty), "OC_OBS_TOL": max(nmpc.OBSTACLE_TOL_FRACTION * margin, nmpc.OBSTACLE_TOL_MIN),
        "OC_OBS_THROUGH": THROUGH, "OC_ESCAPE_TURN": float(nmpc.ESCAPE_TURN), "OC_BLOCKED_SPEED": nmpc.BLOCKED_SPEED,
        "OC_BLOCKED_DISTANCE": nmpc.BLOCKED_DISTANCE, "OC_BLOCKED_FRACTION": nmpc.BLOCKED_FRACTION,
    }
