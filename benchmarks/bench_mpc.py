"""NMPC benchmark: the lemniscate (amplitude 1 m, period 20 s), perfect model, 20 s closed loop,
horizon 20, dt = 50 ms, the same weights and limits, against do-mpc (the `bench` extra).

do-mpc is set up the way its users would: orthogonal collocation (its default, Radau, degree
2) and IPOPT, the tracking cost with the reference as a time-varying parameter, the same
torque bounds and wheel-speed constraints. Every controller runs through oc.closed_loop on
the same plant (RK4 at 5 ms), so step times and errors are measured identically.

RTI runs with the limits on (the robot's: 0.6 N m, 25 rad/s; task D: 60 rad/s) and off (none),
which must not matter where no limit is reached, and also with OSQP every sample, unpolished
(MPCOptions(rti_riccati=False, osqp_polishing=False)): the algorithm of before issue 13 in the
same run, except that its wheel-speed rows are now scaled to unit norm.
"""

from __future__ import annotations

import math
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, table

import omnictrl as oc
from omnictrl.mpc import ControlStep, MPCOptions, MPCWeights
from omnictrl.ocp import NLPOptions

N, DT, T = 20, 0.05, 20.0
NO_LIMITS = oc.Limits(tau_max=math.inf, omega_max=math.inf)
SPEED_60 = oc.Limits(tau_max=0.6, omega_max=60.0)
#: RTI as it was before issue 13: OSQP (eps 1e-3) every sample, unpolished.
OSQP_ONLY = MPCOptions(rti_riccati=False, osqp_polishing=False, rti_qp="osqp")


class _Iterations:
    """A controller behind the same protocol that records each step's iteration count."""

    def __init__(self, ctrl) -> None:
        self.ctrl, self.dt, self.nu, self.iterations = ctrl, ctrl.dt, ctrl.nu, []

    @property
    def reference(self):
        return self.ctrl.reference

    def set_reference(self, reference, T=None):
        self.ctrl.set_reference(reference, T)

    def reset(self):
        self.ctrl.reset()
        self.iterations = []

    def step(self, x, t):
        s = self.ctrl.step(x, t)
        self.iterations.append(s.iterations)
        return s


class DoMPCController:
    """do-mpc's MPC behind omnictrl's controller protocol.

    ``obstacles`` (circles, static or at a constant velocity; ``pad`` m added to each radius):
    the same soft rows as omnictrl's converged backend at the nodes, ``|p - c|^2 >= R^2``, as
    do-mpc's soft nonlinear constraints (an L1 slack with ``penalty`` per unit), the centres
    as time-varying parameters."""

    def __init__(self, robot: oc.OmniRobot, weights: MPCWeights, reference: oc.Reference, *, obstacles=(), pad: float = 0.0,
                 penalty: float = 1e5, horizon: int | None = None) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import do_mpc
        import casadi as ca

        self.robot, self.dt, self.nu, self.reference = robot, DT, robot.nu, reference
        self.N = N if horizon is None else horizon
        self.obstacles, self.pad = list(obstacles), pad
        model = do_mpc.model.Model("continuous")
        x = model.set_variable("_x", "x", (6, 1))
        u = model.set_variable("_u", "tau", (robot.nu, 1))
        model.set_variable("_tvp", "xref", (6, 1))
        model.set_variable("_tvp", "uref", (robot.nu, 1))
        cs = [model.set_variable("_tvp", f"c{j}", (2, 1)) for j in range(len(self.obstacles))]
        model.set_rhs("x", robot.forward_dynamics(x, u))
        model.setup()
        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = self.N
        mpc.settings.t_step = DT
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0}
        Q = ca.DM(list(weights.Q))
        R = ca.DM(list(weights.R_diag(robot.nu)))
        e = model.x["x"] - model.tvp["xref"]
        du = model.u["tau"] - model.tvp["uref"]
        mpc.set_objective(lterm=ca.dot(e * Q, e) + ca.dot(du * R, du), mterm=weights.terminal * ca.dot(e * Q, e))
        mpc.set_rterm(tau=0.0)
        lim = robot.params.limits
        mpc.bounds["lower", "_u", "tau"] = -lim.tau_max
        mpc.bounds["upper", "_u", "tau"] = lim.tau_max
        om = robot.wheel_speeds(model.x["x"])
        mpc.set_nl_cons("omega_hi", om, ub=lim.omega_max)
        mpc.set_nl_cons("omega_lo", -om, ub=lim.omega_max)
        for j, (o, c) in enumerate(zip(self.obstacles, cs)):
            R = o.radius + pad
            mpc.set_nl_cons(f"obstacle{j}", R**2 - ca.sumsqr(model.x["x"][:2] - c), ub=0.0, soft_constraint=True, penalty_term_cons=penalty)
        self._tvp = mpc.get_tvp_template()
        self._t = 0.0
        mpc.set_tvp_fun(self._tvp_fun)
        mpc.setup()
        self.mpc = mpc
        self._started = False

    def _tvp_fun(self, t_now):
        ts = t_now + np.arange(self.N + 1) * DT
        X = self.reference.state(ts)
        U = oc.inverse_torques(self.robot, self.reference, ts + 0.5 * DT)
        C = [o.centre(ts) for o in self.obstacles]
        for k in range(self.N + 1):
            self._tvp["_tvp", k, "xref"] = X[k]
            self._tvp["_tvp", k, "uref"] = U[k]
            for j, c in enumerate(C):
                self._tvp["_tvp", k, f"c{j}"] = c[k]
        return self._tvp

    def set_reference(self, reference, T=None):
        self.reference = reference

    def reset(self):
        self._started = False

    def step(self, x, t):
        if not self._started:
            self.mpc.t0 = t
            self.mpc.x0 = x
            self.mpc.set_initial_guess()
            self._started = True
        t0 = time.perf_counter()
        u = np.asarray(self.mpc.make_step(np.asarray(x).reshape(-1, 1))).ravel()
        return ControlStep(u, "ok", time.perf_counter() - t0)


def _controllers(robot, ref, w):
    """The controllers of tasks A-C by name (each a factory), and the factory of RTI variants."""

    def rti(limits=None, options=None):
        return lambda: oc.NMPC(robot, horizon=N, dt=DT, weights=w, backend="rti", limits=limits, options=options)

    ctrls = [
        ("do-mpc 5 (collocation, IPOPT)", lambda: DoMPCController(robot, w, ref)),
        ("omnictrl RTI", rti()),
        ("omnictrl RTI, limits off", rti(NO_LIMITS)),
        ("omnictrl RTI, OSQP every sample (before)", rti(None, OSQP_ONLY)),
        ("omnictrl RTI, OSQP every sample (before), limits off", rti(NO_LIMITS, OSQP_ONLY)),
        ("omnictrl RTI, OSQP every sample, osqp_eps 1e-6", rti(None, MPCOptions(rti_riccati=False, osqp_polishing=False, osqp_eps=1e-6, rti_qp="osqp"))),
        ("omnictrl RTI, offset-free 0.2", lambda: oc.NMPC(robot, horizon=N, dt=DT, weights=w, backend="rti", options=MPCOptions(offset_free=0.2))),
        ("omnictrl IPOPT (VM)", lambda: oc.NMPC(robot, horizon=N, dt=DT, weights=w, backend="ipopt")),
        ("omnictrl FATROP (VM)", lambda: oc.NMPC(robot, horizon=N, dt=DT, weights=w, backend="fatrop")),
        ("omnictrl sqpmethod (VM)", lambda: oc.NMPC(robot, horizon=N, dt=DT, weights=w, backend="sqpmethod")),
        ("omnictrl FATROP (compiled)", lambda: oc.NMPC(robot, horizon=N, dt=DT, weights=w, backend="fatrop", options=MPCOptions(nlp=NLPOptions(compiled=True)))),
        ("omnictrl sqpmethod (compiled)", lambda: oc.NMPC(robot, horizon=N, dt=DT, weights=w, backend="sqpmethod", options=MPCOptions(nlp=NLPOptions(compiled=True)))),
    ]
    return ctrls, rti


def _tasks(robot, ref, w, ctrls, rti) -> list:
    """Tasks A-D: title, start state (None: on the reference), plant, disturbances, controllers."""
    plant = oc.OmniRobot(robot.params.scaled(mass=1.2, Iz=1.2, friction=2e-3))
    noise = oc.Disturbances(noise_std=(1e-3, 1e-3, 2e-3, 5e-3, 5e-3, 1e-2), seed=1)
    tasks = [
        ("A: perfect model, start 5 cm, 5 cm and 0.1 rad off the reference", ref.state(0.0) + np.array([0.05, -0.05, 0.1, 0, 0, 0]), robot, None, ctrls),
        ("B: perfect model, start on the reference", None, robot, None, ctrls),
        (
            "C: plant with +20 % mass and Iz, wheel friction 2e-3 N m s/rad, sensor noise, start on the reference",
            None,
            plant,
            noise,
            [c for c in ctrls if c[0].startswith(("do-mpc", "omnictrl RTI", "omnictrl FATROP (compiled)")) and "1e-6" not in c[0]],
        ),
        (
            "D: plant with small unmodelled wheel losses (friction 6e-4 N m s/rad), start on the reference; "
            "RTI with a wheel-speed limit of 60 rad/s (never reached) and without",
            None,
            oc.OmniRobot(robot.params.scaled(friction=6e-4)),
            None,
            [
                ctrls[0],
                ("omnictrl RTI, 60 rad/s", rti(SPEED_60)),
                ("omnictrl RTI, 60 rad/s, limits off", rti(NO_LIMITS)),
                ("omnictrl RTI, OSQP every sample (before), 60 rad/s", rti(SPEED_60, OSQP_ONLY)),
                ("omnictrl RTI, OSQP every sample (before), 60 rad/s, limits off", rti(NO_LIMITS, OSQP_ONLY)),
                ("omnictrl FATROP (compiled), 60 rad/s", lambda: oc.NMPC(robot, horizon=N, dt=DT, weights=w, backend="fatrop", limits=SPEED_60, options=MPCOptions(nlp=NLPOptions(compiled=True)))),
            ],
        ),
    ]
    return tasks


def main() -> str:
    robot = oc.OmniRobot(oc.RobotParams())
    ref = oc.Lemniscate(amplitude=1.0, period=20.0)
    w = MPCWeights()
    ctrls, rti = _controllers(robot, ref, w)
    tasks = _tasks(robot, ref, w, ctrls, rti)
    load0 = os.getloadavg()
    parts = []
    for title, x0, plant_k, dist, cs in tasks:
        parts.append(f"Task {title}\n\n" + _run(robot, ref, cs, x0, plant_k, dist))
    load1 = os.getloadavg()
    parts.append(fallback_table())
    return (
        f"NMPC on the lemniscate, N = {N}, dt = {DT * 1e3:.0f} ms, {T:.0f} s ({machine()}; load average "
        f"{load0[0]:.1f} at the start, {load1[0]:.1f} at the end); times per control step excluding the first, "
        f"times are noisy. 'limits on vs off': the RMSE change from removing every limit (same controller, "
        f"previous row). 'iterations': QP iterations of the first step / median of the others (a Riccati "
        f"step counts 1).\n\n" + "\n\n".join(parts) + "\n"
    )


def _run(robot, ref, ctrls, x0, plant, disturbances) -> str:
    rows, base, prev = [], None, None
    for name, make in ctrls:
        ctrl = _Iterations(make())
        res = oc.closed_loop(plant, ctrl, ref, T, x0=x0, dt_plant=DT / 10, disturbances=disturbances)
        st = res.solve_times[1:]  # the first step of each includes one-off set-up work
        med = float(np.median(st))
        if base is None:
            base = (med, res.position_rmse)
        rmse = res.position_rmse
        on_off = f"{(prev / rmse - 1) * 100:+.2f} %" if name.endswith("limits off") and prev else ""
        prev = rmse
        its = ctrl.iterations
        iters = f"{its[0]} / {np.median(its[1:]):.0f}" if name.startswith("omnictrl") else ""
        rows.append(
            [
                name,
                f"{med * 1e3:.3f}",
                f"{np.percentile(st, 95) * 1e3:.3f}",
                f"{st.max() * 1e3:.3f}",
                f"{rmse * 1e3:.4f} ({rmse / base[1]:.3f}x)",
                f"{res.heading_rmse:.2e}",
                on_off,
                iters,
                res.fallbacks,
                f"{base[0] / med:.1f}x",
            ]
        )
    headers = ["controller", "median [ms]", "p95 [ms]", "max [ms]", "position RMSE [mm] (vs do-mpc)", "heading RMSE [rad]"]
    return table([*headers, "limits on vs off", "iterations", "failures", "speed-up vs do-mpc"], rows)


def fallback_table() -> str:
    """Issue 13, finding 2: the closed loop under a QP that fails every sample against
    feed-forward alone (plant +20 % mass and Iz, friction 2e-3 N m s/rad, 20 s lemniscate).

    Before the fix the shifted plan was reused forever, repeating its last torque: 399
    fallbacks, RMSE 3.33 m, max 7.55 m, against 0.437 m for feed-forward alone.
    """
    robot = oc.OmniRobot(oc.RobotParams())
    plant = oc.OmniRobot(robot.params.scaled(mass=1.2, Iz=1.2, friction=2e-3))
    ref = oc.Lemniscate(amplitude=1.0, period=20.0)
    failing = dict(osqp_max_iter=1, rti_riccati=False, rti_qp="osqp")  # OSQP stops after one iteration, no shortcut
    ctrls = [
        ("feed-forward only (clipped)", lambda: oc.FeedForward(robot, dt=DT)),
        ("RTI, healthy QP", lambda: oc.NMPC(robot, horizon=N, dt=DT)),
        ("RTI, QP failing (default chain: plan for N - 1 samples, then feed-forward)", lambda: oc.NMPC(robot, horizon=N, dt=DT, options=MPCOptions(**failing))),
        ("RTI, QP failing, fallback_samples = 5", lambda: oc.NMPC(robot, horizon=N, dt=DT, options=MPCOptions(fallback_samples=5, **failing))),
        ("RTI, QP failing, safe_stop_after = 2 s", lambda: oc.NMPC(robot, horizon=N, dt=DT, options=MPCOptions(safe_stop_after=2.0, **failing))),
    ]
    rows, ff = [], None
    for name, make in ctrls:
        res = oc.closed_loop(plant, make(), ref, T)
        rmse = res.position_rmse
        ff = rmse if ff is None else ff
        xe = res.trajectory.x[-1]
        rows.append(
            [
                name,
                f"{res.fallbacks} ({res.fallback_counts['fallback']} / {res.fallback_counts['safe']} / {res.fallback_counts['stop']})",
                f"{rmse:.4f}",
                f"{res.position_max_error:.4f}",
                f"{rmse / ff:.3f}x",
                f"{math.hypot(xe[3], xe[4]):.2e}",
            ]
        )
    head = "Fallback under a QP that fails every sample (issue 13, finding 2; plant +20 % m and Iz, friction 2e-3, 20 s)\n\n"
    return head + table(["controller", "fallbacks (plan / feed-forward / stop)", "position RMSE [m]", "max error [m]", "RMSE vs feed-forward", "final speed [m/s]"], rows)


if __name__ == "__main__":
    print(main())
