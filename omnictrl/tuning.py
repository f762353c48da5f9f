"""Tuning the wheel-velocity loop with python-control.

The plant seen by the inner loop is the linearisation of the robot, from wheel torques to
wheel speeds, about an operating point (CasADi Jacobians). At rest it is
``P(s) = G (s I + b G)^-1`` with ``G = B^T Mbar^-1 B`` (per radian of wheel speed per N m),
an n x n *coupled* plant: a torque on one wheel accelerates the body and so turns the others.
``G`` is symmetric positive definite, so its eigenvectors (the body's modes seen from the
wheels: two translations and the rotation for three wheels) decouple the plant and a PI loop
with the same gains on every wheel exactly. The design uses one diagonal entry of ``P``; the
analysis then reports the margins of every mode of the coupled loop, which is what the real
loop has.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import casadi as ca
import control as ct
import numpy as np

from . import validation as V
from .errors import ConfigError
from .model import OmniRobot
from .velocity_loop import PIGains

__all__ = ["linearize", "design_pi", "LoopReport", "analyse_loop", "robot_nlsys", "pi_tf", "body_step_response"]


def linearize(robot: OmniRobot, nu_op: object | None = None, u_op: object | None = None) -> ct.StateSpace:
    """The robot linearised about a body twist ``nu_op``: torques to wheel speeds.

    In body coordinates the twist dynamics do not depend on the pose, so the map from torques
    to wheel speeds is exactly the 3-state twist subsystem (minimal, valid at any pose): CasADi
    Jacobians of ``OmniRobot.body_dynamics`` and ``wheel_speeds_body``.

    Parameters
    ----------
    nu_op : array_like, shape (3,), optional
        Operating body twist ``[vx, vy, omega]`` (m/s, rad/s); rest by default.
    u_op : array_like, shape (n,), optional
        Operating torques (the dynamics are affine in them, so they do not change A or B).

    Returns
    -------
    control.StateSpace
        States ``vx, vy, omega``, inputs ``tau1..n`` (N m), outputs ``omega1..n`` (rad/s).
    """
    _check_robot(robot)
    nu0 = np.zeros(3) if nu_op is None else V.vector("nu_op", nu_op, 3, unit="m/s, m/s, rad/s")
    u0 = np.zeros(robot.nu) if u_op is None else V.vector("u_op", u_op, robot.nu, unit="N m")
    zs, us = ca.SX.sym("z", 6), ca.SX.sym("u", robot.nu)
    zd = robot.body_dynamics(zs, us)[3:]
    w = robot.wheel_speeds_body(zs[3:])
    J = ca.Function("J", [zs, us], [ca.jacobian(zd, zs[3:]), ca.jacobian(zd, us), ca.jacobian(w, zs[3:])])
    A, B, C = (np.asarray(m) for m in J(np.concatenate([np.zeros(3), nu0]), u0))
    n = robot.nu
    return ct.ss(
        A,
        B,
        C,
        np.zeros((n, n)),
        inputs=[f"tau{i + 1}" for i in range(n)],
        outputs=[f"omega{i + 1}" for i in range(n)],
        states=["vx", "vy", "omega"],
        name="omni_lin",
    )


def _check_robot(robot: object) -> None:
    if not isinstance(robot, OmniRobot):
        raise ConfigError.field("robot", type(robot).__name__, "an OmniRobot")


def _check_gains(gains: object) -> None:
    if not isinstance(gains, PIGains):
        raise ConfigError.field("gains", V.shown(gains), "a PIGains")


def pi_tf(gains: PIGains) -> ct.TransferFunction:
    """``kp + ki / s`` as a transfer function."""
    return ct.tf([gains.kp, gains.ki], [1, 0])


def design_pi(robot: OmniRobot, bandwidth: float, phase_margin: float, *, nu_op: object | None = None) -> PIGains:
    """PI gains that put the crossover of a diagonal loop at ``bandwidth`` with ``phase_margin``.

    With ``P_ii`` the plant's diagonal entry at the crossover (the linearisation about the body
    twist ``nu_op``, rest by default), the PI must supply the phase
    ``-180 + PM - angle(P_ii)`` (between -90 and 0 deg) and the gain ``1 / |P_ii|``.

    Parameters
    ----------
    bandwidth : float
        Crossover frequency (rad/s).
    phase_margin : float
        Phase margin (deg).
    """
    bandwidth = V.positive("bandwidth", bandwidth, unit="crossover frequency, rad/s")
    phase_margin = V.in_range("phase_margin", phase_margin, 0.0, 90.0, lo_open=True, hi_open=True, unit="deg, for a PI on this plant")
    P = linearize(robot, nu_op)
    wc = float(bandwidth)
    resp = P(1j * wc)  # (n, n) complex
    p = complex(resp[0, 0])
    need = math.radians(-180.0 + phase_margin) - np.angle(p)
    if not (-math.pi / 2 < need < 0):
        raise ConfigError(
            f"phase_margin = {phase_margin}: at {wc} rad/s the plant's phase is {math.degrees(np.angle(p)):.1f} deg, so a PI "
            f"(phase between -90 and 0 deg) cannot give it; choose a phase margin between "
            f"{180 + math.degrees(np.angle(p)) - 90 + 1e-9:.1f} and {180 + math.degrees(np.angle(p)):.1f} deg"
        )
    # PI at wc: kp (1 - j / (wc Ti)), phase -atan(1 / (wc Ti)).
    Ti = 1.0 / (wc * math.tan(-need))
    kp = 1.0 / (abs(p) * math.sqrt(1.0 + 1.0 / (wc * Ti) ** 2))
    return PIGains(kp=kp, ki=kp / Ti)


@dataclass(frozen=True)
class LoopReport:
    """Stability margins and step-response figures of the coupled wheel-speed loop.

    Attributes
    ----------
    gains : PIGains
    mode_gains : numpy.ndarray
        Eigenvalues of ``G`` (the plant's high-frequency gain per mode).
    modes : numpy.ndarray
        Eigenvectors (columns): wheel-speed directions of the modes.
    gain_margins, phase_margins, crossovers : numpy.ndarray
        Per mode, from ``control.margin`` (gain margin as a factor, inf when the phase never
        reaches -180 deg; phase margin in deg; crossover in rad/s).
    Ms : float
        Peak sensitivity, max over frequency of the largest singular value of (I + L)^-1.
    coupling : float
        Largest off-diagonal magnitude of the loop in modal coordinates, relative to the
        diagonal (0 when the modes decouple exactly).
    step : dict
        ``control.step_info`` of the body-velocity step response (vx set-point to vx), linear.
    loop : control.StateSpace
        The MIMO loop transfer ``L = P K``.
    """

    gains: PIGains
    mode_gains: np.ndarray
    modes: np.ndarray
    gain_margins: np.ndarray
    phase_margins: np.ndarray
    crossovers: np.ndarray
    Ms: float
    coupling: float
    step: dict
    loop: ct.StateSpace = field(repr=False)

    def summary(self) -> dict:
        """The margins and step figures as plain data (strict-JSON-ready: an infinite gain
        margin is null, and ``"gain margins note"`` says why)."""
        notes = {}
        if not np.all(np.isfinite(self.gain_margins)):
            notes["gain margins note"] = "null = infinite: the loop's phase never crosses -180 deg at a positive frequency"
        return {
            "kp [N m s/rad]": self.gains.kp,
            "ki [N m/rad]": self.gains.ki,
            "mode gains": self.mode_gains.tolist(),
            "gain margins": [None if not np.isfinite(g) else float(g) for g in self.gain_margins],
            **notes,
            "phase margins [deg]": self.phase_margins.tolist(),
            "crossovers [rad/s]": self.crossovers.tolist(),
            "Ms": self.Ms,
            "modal coupling": self.coupling,
            "step (vx)": {k: float(v) for k, v in self.step.items()},
        }


def _modal_loops(P: ct.StateSpace, gains: PIGains, V: np.ndarray) -> list[ct.StateSpace]:
    """SISO loops of the modes: v_i^T P v_i times the PI (exact when V decouples P)."""
    K = _pi_ss(gains)
    out = []
    for i in range(V.shape[1]):
        v = V[:, i : i + 1]
        Pi = ct.ss(P.A, P.B @ v, v.T @ P.C, v.T @ P.D @ v)
        out.append(ct.series(K, Pi))
    return out


def _pi_ss(gains: PIGains) -> ct.StateSpace:
    """``kp + ki / s`` as a one-state system (integrator state, output ki x + kp u)."""
    return ct.ss([[0.0]], [[1.0]], [[gains.ki]], [[gains.kp]])


def analyse_loop(robot: OmniRobot, gains: PIGains, *, nu_op: object | None = None, omega_grid: np.ndarray | None = None) -> LoopReport:
    """Margins per mode, Ms of the MIMO loop and the linear body-velocity step response."""
    _check_robot(robot)
    _check_gains(gains)
    if omega_grid is not None:
        omega_grid = V.vector("omega_grid", omega_grid, unit="rad/s")
        if np.any(omega_grid <= 0):
            raise ConfigError.field("omega_grid", V.shown(omega_grid), "positive frequencies (rad/s)")
    Pm = linearize(robot, nu_op)
    n = robot.nu
    G = Pm.C @ Pm.B  # high-frequency gain of P (D = 0): the torque-to-wheel-acceleration map
    lam, V = np.linalg.eigh(0.5 * (G + G.T))
    loops = _modal_loops(Pm, gains, V)
    gm, pm, wc = [], [], []
    for L in loops:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            g, p, _, w = ct.margin(L)
        # A PI around an integrating plant reaches -180 deg only as omega -> 0, which
        # python-control may report as a phase crossover with a vanishing gain margin; the
        # loop's gain can grow without bound there, so only crossovers at omega > 0 count.
        with warnings.catch_warnings():  # python-control compares NaNs on some grids
            warnings.simplefilter("ignore", RuntimeWarning)
            gms, _, _, wpc, _, _ = ct.stability_margins(L, returnall=True)
        real = [gg for gg, ww in zip(np.atleast_1d(gms), np.atleast_1d(wpc)) if ww > 1e-6 * max(w, 1e-12) and gg > 0]
        gm.append(min(real) if real else math.inf)
        pm.append(p)
        wc.append(w)
    Kd = ct.append(*([_pi_ss(gains)] * n))
    L = ct.series(Kd, Pm)  # u -> K -> P: the loop broken at the plant output
    w = np.logspace(-2, 4, 2000) if omega_grid is None else omega_grid
    Lj = L(1j * w)  # (n, n, len(w))
    smax = 0.0
    off = 0.0
    for k in range(w.size):
        Lk = Lj[:, :, k]
        S = np.linalg.inv(np.eye(n) + Lk)
        smax = max(smax, np.linalg.svd(S, compute_uv=False)[0])
        Mk = V.T @ Lk @ V
        d = np.abs(np.diag(Mk))
        off = max(off, float(np.abs(Mk - np.diag(np.diag(Mk))).max() / max(d.max(), 1e-300)))
    step = body_step_response(robot, gains, nu_op=nu_op)
    return LoopReport(
        gains=gains,
        mode_gains=lam,
        modes=V,
        gain_margins=np.array(gm, float),
        phase_margins=np.array(pm, float),
        crossovers=np.array(wc, float),
        Ms=float(smax),
        coupling=off,
        step=step["info"],
        loop=L,
    )


def body_step_response(robot: OmniRobot, gains: PIGains, *, direction: int = 0, T: float | None = None, nu_op: object | None = None) -> dict:
    """Linear response of the body twist to a unit step in the desired body twist.

    The set-point ``nu*`` maps to wheel speeds ``A^T nu* / r``; the measured wheel speeds map
    back to the body twist by the least-squares inverse. Returns ``{"t", "y", "info"}`` with
    ``info`` from ``control.step_info`` (rise time, overshoot in %, settling time, ...).
    """
    _check_robot(robot)
    _check_gains(gains)
    direction = V.integer("direction", direction, minimum=0, maximum=2)
    if T is not None:
        T = V.vector("T", T, unit="increasing times, s")
        if T.size < 2 or np.any(np.diff(T) <= 0):
            raise ConfigError.field("T", V.shown(T), "at least 2 increasing times (s), or None")
    P = linearize(robot, nu_op)
    n = robot.nu
    K = ct.append(*([_pi_ss(gains)] * n))
    Tcl = ct.feedback(ct.series(K, P), np.eye(n))  # omega* -> omega
    Mw = robot.A.T / robot.params.r  # nu* -> omega*
    Mv = np.linalg.pinv(Mw)  # omega -> nu
    sys_nu = ct.series(ct.ss([], [], [], Mw), Tcl, ct.ss([], [], [], Mv))
    siso = sys_nu[direction, direction]
    if T is None:
        # python-control's automatic grid is coarse (a rise time off by ~10 %): resample finely
        # over three settling times.
        T = np.linspace(0.0, 3.0 * ct.step_info(siso)["SettlingTime"], 6001)
    resp = ct.step_response(siso, T=T)
    y = np.asarray(resp.outputs).reshape(-1)
    info = ct.step_info(y, T=np.asarray(resp.time), SettlingTimeThreshold=0.02)
    return {"t": np.asarray(resp.time), "y": y, "info": info}


def robot_nlsys(robot: OmniRobot, *, name: str = "omnirobot") -> ct.NonlinearIOSystem:
    """The nonlinear robot as a python-control ``nlsys``: states x (6), inputs the wheel
    torques, outputs the wheel speeds; for ``control.input_output_response`` and friends."""
    f, ws = robot.forward_dynamics, robot.wheel_speeds
    n = robot.nu

    def update(t, x, u, params):
        return np.asarray(f(x, u)).ravel()

    def output(t, x, u, params):
        return np.asarray(ws(x)).ravel()

    return ct.nlsys(
        update,
        output,
        inputs=[f"tau{i + 1}" for i in range(n)],
        outputs=[f"omega{i + 1}" for i in range(n)],
        states=["X", "Y", "phi", "Xdot", "Ydot", "phidot"],
        name=name,
    )


def nonlinear_step_response(robot: OmniRobot, gains: PIGains, *, v: float = 0.05, dt: float = 1e-3, T: float | None = None, plant: OmniRobot | None = None) -> dict:
    """The nonlinear closed loop's answer to a step of ``v`` (m/s) in the desired body vx.

    The velocity loop runs alone (no pose feedback, no feed-forward) at period ``dt`` on
    ``plant`` (the model by default), from rest. Keep ``v`` small enough that the torque does
    not saturate if the result is to be compared with the linear design.

    Returns
    -------
    dict
        ``t``, ``y`` (vx / v at the plant's step), ``info`` (``control.step_info``), ``result``
        (the :class:`~omnictrl.closedloop.ClosedLoopResult`, whose ``limits_report`` says
        whether the torque saturated or a wheel exceeded its speed limit) and ``notes`` (why
        an ``info`` entry is not finite, if one is not).
    """
    from .closedloop import closed_loop
    from .references import ConstantAcceleration
    from .velocity_loop import VelocityLoop

    _check_robot(robot)
    _check_gains(gains)
    v = V.finite("v", v)
    if v == 0.0:
        raise ConfigError.field("v", v, "a non-zero body-velocity step (m/s)")
    dt = V.positive("dt", dt, unit="control period, s")
    if T is not None:
        T = V.positive("T", T, unit="s")
        V.sample_count("nonlinear_step_response(T, dt)", T, dt / 5)
    if plant is not None and not isinstance(plant, OmniRobot):
        raise ConfigError.field("plant", type(plant).__name__, "an OmniRobot or None (the model)")
    if T is None:
        ts = body_step_response(robot, gains)["info"]["SettlingTime"]
        T = 3.0 * ts
        if not (math.isfinite(T) and T > 0):
            raise ConfigError.field("gains", gains, "gains whose linear loop settles (its settling time is not finite)")
        V.sample_count("nonlinear_step_response (three settling times of the linear loop, at dt / 5)", T, dt / 5)
        if T < dt:
            raise ConfigError.field(
                "dt", dt, f"shorter than three settling times of the loop ({T:.3g} s): lower the bandwidth or the control period"
            )
    T = round(T / dt) * dt
    if T <= 0.0:
        raise ConfigError.field("T", T, f"at least one control period dt = {dt:g} s")
    ref = ConstantAcceleration([0, 0, 0], [v, 0, 0], [0, 0, 0], duration=T)
    loop = VelocityLoop(robot, gains, dt=dt, pose_gain=None, feedforward=False)
    res = closed_loop(plant or robot, loop, ref, T, x0=np.zeros(6), dt_plant=dt / 5)
    nu = np.asarray(robot.mapped("body_twist", res.fine.K + 1)(res.fine.x.T)).T
    y = nu[:, 0] / v
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        info = ct.step_info(y, T=res.fine.t, SettlingTimeThreshold=0.02)
    notes = {k: f"{val} (not finite: the response does not settle to a non-zero final value within {T:g} s)" for k, val in info.items() if not np.isfinite(val)}
    return {"t": res.fine.t, "y": y, "info": info, "result": res, "notes": notes}
