"""Tuning the wheel-velocity loop with python-control.

The plant seen by the inner loop is the linearisation of the robot, from wheel torques to
wheel speeds, about an operating point (CasADi Jacobians). At rest it is
``P(s) = G (s I + b G)^-1`` with ``G = B^T Mbar^-1 B`` (per radian of wheel speed per N m),
an n x n *coupled* plant: a torque on one wheel accelerates the body and so turns the others.
``G`` is symmetric positive definite, so its eigenvectors (the body's modes seen from the
wheels: two translations and the rotation for three wheels) decouple the plant and a PI loop
with the same gains on every wheel exactly. The design uses one diagonal entry of ``P``; the
analysis then reports the margins of every mode of the coupled loop, which is what the real
loop has (:class:`LoopReport` and :class:`SampledMargins`, defined in
:mod:`omnictrl.tuning_report` and re-exported here).
"""

from __future__ import annotations

import math
import warnings

import casadi as ca
import control as ct
import numpy as np

from . import validation as V
from .closedloop import closed_loop
from .errors import ConfigError
from .model import OmniRobot
from .references import ConstantAcceleration
from .tuning_report import LoopReport, SampledMargins
from .velocity_loop import DEFAULT_DT as _LOOP_DT
from .velocity_loop import PIGains, VelocityLoop

__all__ = ["linearize", "sampled_plant", "design_pi", "LoopReport", "SampledMargins", "analyse_loop", "robot_nlsys", "body_step_response"]

#: Default control period of the loop (s), the :class:`~omnictrl.velocity_loop.VelocityLoop` default.
DEFAULT_DT = _LOOP_DT
#: Modes of ``G`` below this fraction of its largest eigenvalue carry no loop (internal modes).
INTERNAL_MODE_TOL = 1e-9
#: A mode is "translation" when its rotation part (in m/s, through the mean wheel arm) is below
#: this fraction of its translation part, "rotation" the other way round, else "mixed": the
#: symmetric layouts' modes are pure to rounding (~1e-16), a real mix is far above it.
MODE_PURITY_TOL = 1e-6
#: Phase crossovers below this fraction of the gain crossover are the PI's integrator reaching
#: -180 deg as omega -> 0 (where the loop gain grows without bound), not a gain margin.
LOW_PHASE_CROSSOVER = 1e-3
#: The sampled loop's response at z = -1 is real; an imaginary part up to this fraction of its
#: magnitude is rounding.
NYQUIST_REAL_TOL = 1e-9
#: Frequency grid of the continuous loop's Ms and coupling (rad/s, log-spaced): 1e-2 to 1e4
#: rad/s, two decades and more either side of the 5-40 rad/s crossovers this loop is designed
#: for, with 2000 points (about 330 a decade, fine enough for the sensitivity peak).
OMEGA_GRID_DECADES = (-2.0, 4.0)
OMEGA_GRID_POINTS = 2000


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


def design_pi(
    robot: OmniRobot,
    bandwidth: float,
    phase_margin: float,
    *,
    nu_op: object | None = None,
    discrete: bool = False,
    dt: float = DEFAULT_DT,
    delay: int = 0,
) -> PIGains:
    """PI gains that put the crossover of a diagonal loop at ``bandwidth`` with ``phase_margin``.

    With ``P_ii`` the plant's diagonal entry at the crossover (the linearisation about the body
    twist ``nu_op``, rest by default), the PI must supply the phase
    ``-180 + PM - angle(P_ii)`` (between -90 and 0 deg) and the gain ``1 / |P_ii|``.

    With ``discrete=True`` the loop designed is the digital one: ``P_ii`` of the zero-order-hold
    plant sampled at ``dt`` with ``delay`` samples of delay (:func:`sampled_plant`), evaluated
    at ``z = exp(j bandwidth dt)``, and the PI as it runs, ``kp + ki dt / (z - 1)``, which
    supplies a phase between ``-90 - bandwidth dt / 2`` and 0 deg. The sampled diagonal loop
    then has exactly the requested crossover and phase margin.

    Parameters
    ----------
    bandwidth : float
        Crossover frequency (rad/s); below the Nyquist frequency ``pi / dt`` when discrete.
    phase_margin : float
        Phase margin (deg).
    nu_op : array_like, shape (3,), optional
        Operating body twist (m/s, m/s, rad/s); rest by default.
    discrete : bool
        Design for the sampled loop (default: the continuous design).
    dt : float
        Control period (s), used when ``discrete``.
    delay : int
        Samples of computation delay, used when ``discrete``.

    Returns
    -------
    PIGains
        ``kp`` (N m s/rad) and ``ki`` (N m/rad).
    """
    bandwidth = V.positive("bandwidth", bandwidth, unit="crossover frequency, rad/s")
    phase_margin = V.in_range("phase_margin", phase_margin, 0.0, 90.0, lo_open=True, hi_open=True, unit="deg, for a PI on this plant")
    if V.flag("discrete", discrete):
        return _with_integral_action(_design_pi_sampled(robot, bandwidth, phase_margin, nu_op, *_check_dt_delay(dt, delay)), bandwidth, phase_margin)
    return _with_integral_action(_design_pi_continuous(robot, bandwidth, phase_margin, nu_op, delay), bandwidth, phase_margin)


#: The PI's integral corner ``ki / kp`` must be at least this fraction of the crossover: below,
#: the "PI" is a P controller whose integrator takes over a hundred crossover periods to act
#: (``tune --phase-margin 89.9`` gave an integral time of 28 s at a 20 rad/s crossover).
MIN_INTEGRAL_RATIO = 0.01


def _with_integral_action(g: PIGains, wc: float, phase_margin: float) -> PIGains:
    """``g`` if its integrator acts within a hundred crossover periods, else a ConfigError
    naming the largest phase margin that keeps it."""
    ratio = g.ki / (g.kp * wc) if g.kp > 0 else math.inf
    if ratio < MIN_INTEGRAL_RATIO:
        pm_max = phase_margin - (math.degrees(math.atan(MIN_INTEGRAL_RATIO)) - math.degrees(math.atan(max(ratio, 0.0))))
        raise ConfigError(
            f"phase_margin = {phase_margin}: leaves the PI almost no integral action at {wc:g} rad/s (ki / kp = {g.ki / g.kp:.3g} rad/s, "
            f"an integral time of {g.kp / g.ki if g.ki > 0 else math.inf:.3g} s); choose a phase margin up to about {math.floor(pm_max * 10) / 10:.1f} deg "
            f"(ki / kp >= {MIN_INTEGRAL_RATIO:g} x the crossover)"
        )
    return g


def _design_pi_continuous(robot: OmniRobot, bandwidth: float, phase_margin: float, nu_op, delay) -> PIGains:
    if delay != 0:
        raise ConfigError.field("delay", V.shown(delay), "0 unless discrete=True (a delay needs the sampled design)")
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


def _design_pi_sampled(robot: OmniRobot, wc: float, phase_margin: float, nu_op, dt: float, delay: int) -> PIGains:
    theta = wc * dt  # rad per sample at the crossover
    if theta >= math.pi:
        raise ConfigError.field("bandwidth", wc, f"below the Nyquist frequency pi / dt = {math.pi / dt:.4g} rad/s of the sampled loop (dt = {dt:g} s)")
    z = complex(math.cos(theta), math.sin(theta))
    p = complex(sampled_plant(robot, dt, delay=delay, nu_op=nu_op)(z)[0, 0])
    target = -math.pi + math.radians(phase_margin) - np.angle(p)
    target = (target + math.pi) % (2 * math.pi) - math.pi  # the PI's phase, wrapped to (-180, 180]
    c = dt / (z - 1.0)  # the integrator as the loop runs it, at the crossover
    lo = np.angle(c)  # -90 deg - theta / 2
    if not (lo < target < 0):
        pm_hi = math.degrees(math.pi + np.angle(p))
        raise ConfigError(
            f"phase_margin = {phase_margin}: at {wc} rad/s the sampled plant's phase (dt = {dt:g} s, delay {delay}) is "
            f"{math.degrees(np.angle(p)):.1f} deg, so the sampled PI (phase between {math.degrees(lo):.1f} and 0 deg) cannot give it; "
            f"choose a phase margin between {max(pm_hi + math.degrees(lo), 0.0):.1f} and {pm_hi:.1f} deg, or a lower bandwidth"
        )
    K = complex(np.exp(1j * target)) / abs(p)  # the PI's value at z: kp + ki c = K
    ki = K.imag / c.imag
    return PIGains(kp=K.real - ki * c.real, ki=ki)


def _minimal_siso(A: np.ndarray, b: np.ndarray, c: np.ndarray, tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Controllable and observable part of ``(A, b, c)`` (orthogonal Kalman decomposition).

    The margins of python-control go through polynomials; the modal loops of the full plant
    carry pole-zero pairs that cancel only to round-off (at z = 1 for the sampled loop), and
    the polynomial root finding then reports crossovers that do not exist.
    """
    n = A.shape[0]
    As = A / max(np.abs(A).max(), 1.0)  # same invariant subspaces, bounded Krylov powers
    Kc = np.column_stack([np.linalg.matrix_power(As, k) @ b for k in range(n)])
    U, sv, _ = np.linalg.svd(Kc)
    T = U[:, : int(np.sum(sv > tol * max(sv[0], 1e-300)))]
    A1, b1, c1 = T.T @ A @ T, T.T @ b, c @ T
    A1s = A1 / max(np.abs(A1).max(), 1.0)
    Ko = np.vstack([c1 @ np.linalg.matrix_power(A1s, k) for k in range(A1.shape[0])])
    _, sv, Vt = np.linalg.svd(Ko)
    T2 = Vt[: int(np.sum(sv > tol * max(sv[0], 1e-300)))].T
    return T2.T @ A1 @ T2, T2.T @ b1, c1 @ T2


def _modal_loops(P: ct.StateSpace, gains: PIGains, V: np.ndarray, dt: float | None = None, delay: int = 0) -> list[ct.StateSpace]:
    """SISO loops of the modes: v_i^T P v_i times the PI (exact when V decouples P).

    ``P`` is the continuous plant; with ``dt`` the minimal modal plant is sampled with a
    zero-order hold (``control.c2d``, exact), delayed ``delay`` samples and closed by the PI
    as the loop runs it.
    """
    K = _pi_ss(gains) if dt is None else _pi_dss(gains, dt)
    out = []
    for i in range(V.shape[1]):
        v = V[:, i : i + 1]
        Pi = ct.ss(*_minimal_siso(P.A, P.B @ v, v.T @ P.C), v.T @ P.D @ v)
        if dt is not None:
            Pi = ct.c2d(Pi, dt, method="zoh")
            for _ in range(delay):
                Pi = ct.series(ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], dt), Pi)
        out.append(ct.series(K, Pi))
    return out


def _pi_mimo(gains: PIGains, modes: np.ndarray, dt: float | None = None) -> ct.StateSpace:
    """The same PI on every wheel, its integrators kept only along the loop's modes.

    The wheel-speed error always lies in the span of the modes (set-points and measured
    speeds are both wheel speeds of a body twist), so an integrator along an internal mode
    would never move and its torque would move nothing: dropping it changes no response, and
    removes the closed-loop pole at exactly 1 (z) or 0 (s) that made ``control.step_info``
    fail on robots with more than three wheels.
    """
    n, m = modes.shape
    if dt is None:
        return ct.ss(np.zeros((m, m)), modes.T, gains.ki * modes, gains.kp * np.eye(n))
    return ct.ss(np.eye(m), modes.T, gains.ki * dt * modes, gains.kp * np.eye(n), dt)


def _pi_ss(gains: PIGains) -> ct.StateSpace:
    """``kp + ki / s`` as a one-state system (integrator state, output ki x + kp u)."""
    return ct.ss([[0.0]], [[1.0]], [[gains.ki]], [[gains.kp]])


def _pi_dss(gains: PIGains, dt: float) -> ct.StateSpace:
    """The PI as :class:`~omnictrl.velocity_loop.VelocityLoop` runs it, ``kp + ki dt / (z - 1)``.

    The loop applies ``u_k = kp e_k + I_k`` and then updates ``I_{k+1} = I_k + ki dt e_k``
    (forward Euler): state ``I / (ki dt)``, output ``ki dt x + kp e``.
    """
    return ct.ss([[1.0]], [[1.0]], [[gains.ki * dt]], [[gains.kp]], dt)


def _check_dt_delay(dt: object, delay: object) -> tuple[float, int]:
    dt = V.positive("dt", dt, unit="control period of the loop, s")
    delay = V.integer("delay", delay, minimum=0, maximum=100)
    return dt, delay


def sampled_plant(robot: OmniRobot, dt: float = DEFAULT_DT, *, delay: int = 0, nu_op: object | None = None) -> ct.StateSpace:
    """The linearised plant as the digital loop sees it: zero-order hold, sampled at ``dt``.

    ``control.c2d`` (method ``"zoh"``) of :func:`linearize`, which is exact for a torque held
    over each control period, in series with ``delay`` samples of computation delay
    (``z^-delay`` on every torque: the torque computed from the sample at ``t_k`` acts from
    ``t_{k+delay}``; ``delay=1`` is ``Disturbances(input_delay=True)`` of ``closed_loop``).

    Parameters
    ----------
    dt : float
        Control period (s).
    delay : int
        Whole samples of computation delay (0 or more).
    nu_op : array_like, shape (3,), optional
        Operating body twist (m/s, m/s, rad/s); rest by default.

    Returns
    -------
    control.StateSpace
        Discrete-time (``dt``), inputs ``tau1..n`` (N m), outputs ``omega1..n`` (rad/s);
        3 + n * delay states.
    """
    dt, delay = _check_dt_delay(dt, delay)
    P = linearize(robot, nu_op)
    Pd = ct.c2d(P, dt, method="zoh")
    n = robot.nu
    for _ in range(delay):
        z1 = ct.ss(np.zeros((n, n)), np.eye(n), np.eye(n), np.zeros((n, n)), dt)  # y_k = u_{k-1}
        Pd = ct.series(z1, Pd)
    return ct.ss(Pd.A, Pd.B, Pd.C, Pd.D, dt, inputs=P.input_labels, outputs=P.output_labels, name="omni_zoh")


def _loop_modes(P: ct.StateSpace) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigen-decomposition of the plant's high-frequency gain ``G = C B`` (``D = 0``).

    Returns the eigenvalues and eigenvectors (columns) of the modes a torque can move, and the
    internal modes (``G v = 0``: with more than three wheels, wheel-speed directions that no
    torque changes and no body motion shows, the wheels working against each other).
    """
    G = P.C @ P.B
    lam, V = np.linalg.eigh(0.5 * (G + G.T))
    active = lam > INTERNAL_MODE_TOL * max(lam.max(), 1e-300)
    return lam[active], V[:, active], V[:, ~active]


def _mode_names(robot: OmniRobot, modes: np.ndarray) -> tuple[str, ...]:
    """"translation", "rotation" or "mixed" per mode, from the body twist it moves."""
    Mv = np.linalg.pinv(robot.A.T / robot.params.r)  # wheel speeds -> body twist
    arm = float(np.sqrt(np.mean(robot.A[2] ** 2))) or 1.0  # m: puts the rotation in m/s
    names = []
    for i in range(modes.shape[1]):
        b = Mv @ modes[:, i]
        trans, rot = float(np.hypot(b[0], b[1])), abs(float(b[2])) * arm
        names.append("rotation" if trans <= MODE_PURITY_TOL * rot else "translation" if rot <= MODE_PURITY_TOL * trans else "mixed")
    return tuple(names)


def _siso_margins(L: ct.StateSpace) -> tuple[float, float, float, float]:
    """Gain margin (factor), phase margin (deg), gain crossover and phase crossover (rad/s).

    A PI around an integrating plant reaches -180 deg only as omega -> 0, which python-control
    may report as a phase crossover with a vanishing gain margin; the loop's gain can grow
    without bound there, so only phase crossovers above 1e-3 of the gain crossover count (inf,
    nan when none). A sampled loop whose response at the Nyquist frequency (z = -1, where it
    is real) is negative crosses -180 deg there; python-control's root finding misses that
    end point, so it is added.
    """
    with warnings.catch_warnings():  # python-control compares NaNs on some grids
        warnings.simplefilter("ignore", RuntimeWarning)
        # For fast sampling python-control switches to its frequency-data method and says so;
        # that method agrees with root finding on the frequency response (tests), so the notice
        # (and scipy's on the tiny polynomial coefficients behind it) is not passed on.
        warnings.filterwarnings("ignore", message="stability_margins: Falling back", category=UserWarning)
        warnings.filterwarnings("ignore", message="Badly conditioned filter coefficients")
        _, p, _, _, w, _ = ct.stability_margins(L)  # what control.margin returns, without a second call
        gms, _, _, wpc, _, _ = ct.stability_margins(L, returnall=True)
    real = [(float(gg), float(ww)) for gg, ww in zip(np.atleast_1d(gms), np.atleast_1d(wpc)) if ww > LOW_PHASE_CROSSOVER * max(w, 1e-12) and gg > 0]
    if L.isdtime(strict=True):
        Ln = complex(np.squeeze(L(-1.0)))
        if Ln.real < 0 and abs(Ln.imag) <= NYQUIST_REAL_TOL * abs(Ln):
            real.append((1.0 / abs(Ln), math.pi / L.dt))
    gm, wg = min(real) if real else (math.inf, math.nan)
    return float(gm), float(p), float(w), float(wg)


def _spectral_radius(sys: ct.StateSpace) -> float:
    """Largest |z| of the poles of a discrete system (0 without states)."""
    return float(np.abs(np.linalg.eigvals(sys.A)).max()) if sys.nstates else 0.0


def _peak_sensitivity(Lj: np.ndarray) -> float:
    """max over the grid of the largest singular value of (I + L)^-1; ``Lj`` is (n, n, K)."""
    n = Lj.shape[0]
    S = np.linalg.inv(np.eye(n)[None] + np.moveaxis(Lj, -1, 0))
    return float(np.linalg.svd(S, compute_uv=False)[:, 0].max())


def analyse_loop(
    robot: OmniRobot,
    gains: PIGains,
    *,
    nu_op: object | None = None,
    omega_grid: np.ndarray | None = None,
    dt: float | None = DEFAULT_DT,
    delay: int = 0,
) -> LoopReport:
    """Margins per mode, Ms of the MIMO loop and the linear body-velocity step response, of the
    continuous design and of the digital loop as it runs.

    Parameters
    ----------
    robot : OmniRobot
    gains : PIGains
    nu_op : array_like, shape (3,), optional
        Operating body twist (m/s, m/s, rad/s); rest by default.
    omega_grid : array_like, optional
        Frequencies for Ms and the modal coupling (rad/s); the sampled loop uses those up to
        its Nyquist frequency.
    dt : float or None
        Control period of the loop (s), 5 ms by default; ``None`` analyses only the continuous
        design.
    delay : int
        Samples of computation delay in the digital loop (``delay=1``: the torque computed at
        ``t_k`` acts from ``t_{k+1}``).

    Returns
    -------
    LoopReport
        Continuous figures at the top level, the sampled loop's in ``discrete``.
    """
    _check_robot(robot)
    _check_gains(gains)
    if omega_grid is not None:
        omega_grid = V.vector("omega_grid", omega_grid, unit="rad/s")
        if np.any(omega_grid <= 0):
            raise ConfigError.field("omega_grid", V.shown(omega_grid), "positive frequencies (rad/s)")
    if dt is not None:
        dt, delay = _check_dt_delay(dt, delay)
    elif delay != 0:
        raise ConfigError.field("delay", V.shown(delay), "0 when dt is None (a delay needs the sampled loop)")
    Pm = linearize(robot, nu_op)
    n = robot.nu
    lam, Vm, internal = _loop_modes(Pm)
    margins = [_siso_margins(L) for L in _modal_loops(Pm, gains, Vm)]
    L = ct.series(ct.append(*([_pi_ss(gains)] * n)), Pm)  # u -> K -> P: the loop broken at the plant output
    w = np.logspace(*OMEGA_GRID_DECADES, OMEGA_GRID_POINTS) if omega_grid is None else omega_grid
    Lj = L(1j * w)  # (n, n, len(w))
    Mk = np.einsum("ia,ijk,jb->kab", Vm, Lj, Vm)  # the loop in modal coordinates
    diag = np.abs(np.diagonal(Mk, axis1=1, axis2=2))
    offd = np.abs(Mk - np.einsum("ka,ab->kab", np.diagonal(Mk, axis1=1, axis2=2), np.eye(Vm.shape[1])))
    off = float((offd.max(axis=(1, 2)) / np.maximum(diag.max(axis=1), 1e-300)).max())
    step = body_step_response(robot, gains, nu_op=nu_op)
    return LoopReport(
        gains=gains,
        mode_gains=lam,
        modes=Vm,
        gain_margins=np.array([m[0] for m in margins], float),
        phase_margins=np.array([m[1] for m in margins], float),
        crossovers=np.array([m[2] for m in margins], float),
        Ms=_peak_sensitivity(Lj),
        coupling=off,
        step=step["info"],
        loop=L,
        discrete=None if dt is None else _sampled_margins(robot, gains, Vm, dt, delay, nu_op, omega_grid),
        mode_names=_mode_names(robot, Vm),
        internal_modes=internal,
    )


def _sampled_margins(robot: OmniRobot, gains: PIGains, modes: np.ndarray, dt: float, delay: int, nu_op, omega_grid) -> SampledMargins:
    Pd = sampled_plant(robot, dt, delay=delay, nu_op=nu_op)
    margins = [_siso_margins(L) for L in _modal_loops(linearize(robot, nu_op), gains, modes, dt, delay)]
    Ld = ct.series(ct.append(*([_pi_dss(gains, dt)] * robot.nu)), Pd)
    wn = math.pi / dt
    w = np.logspace(OMEGA_GRID_DECADES[0], math.log10(wn), OMEGA_GRID_POINTS) if omega_grid is None else omega_grid[omega_grid <= wn]
    closed = ct.feedback(ct.series(_pi_mimo(gains, modes, dt), Pd), np.eye(robot.nu))
    stable = _spectral_radius(closed) < 1.0
    if stable:
        step = body_step_response(robot, gains, nu_op=nu_op, dt=dt, delay=delay)["info"]
    else:
        step = dict.fromkeys(("RiseTime", "SettlingTime", "SettlingMin", "SettlingMax", "Overshoot", "Undershoot", "Peak", "PeakTime", "SteadyStateValue"), math.nan)
    return SampledMargins(
        dt=dt,
        delay=delay,
        gain_margins=np.array([m[0] for m in margins], float),
        phase_margins=np.array([m[1] for m in margins], float),
        crossovers=np.array([m[2] for m in margins], float),
        phase_crossovers=np.array([m[3] for m in margins], float),
        Ms=_peak_sensitivity(Ld(np.exp(1j * w * dt))) if w.size else math.nan,
        stable=stable,
        step=step,
        loop=Ld,
    )


def body_step_response(
    robot: OmniRobot,
    gains: PIGains,
    *,
    direction: int = 0,
    T: float | None = None,
    nu_op: object | None = None,
    dt: float | None = None,
    delay: int = 0,
) -> dict:
    """Linear response of the body twist to a unit step in the desired body twist.

    The set-point ``twist*`` maps to wheel speeds ``A^T twist* / r``; the measured wheel speeds map
    back to the body twist by the least-squares inverse. Returns ``{"t", "y", "info"}`` with
    ``info`` from ``control.step_info`` (rise time, overshoot in %, settling time, ...).

    Parameters
    ----------
    direction : int
        0, 1, 2: the step in vx, vy or omega, and the response in the same component.
    T : array_like, optional
        Times (s), equally spaced; multiples of ``dt`` for the sampled loop. By default three
        settling times.
    dt : float, optional
        Control period (s): the response of the sampled loop (zero-order hold, the PI as
        :class:`~omnictrl.velocity_loop.VelocityLoop` runs it) at the samples; continuous if None.
    delay : int
        Samples of computation delay (sampled loop only).
    """
    _check_robot(robot)
    _check_gains(gains)
    direction = V.integer("direction", direction, minimum=0, maximum=2)
    if dt is not None:
        dt, delay = _check_dt_delay(dt, delay)
    elif delay != 0:
        raise ConfigError.field("delay", V.shown(delay), "0 when dt is None (a delay needs the sampled loop)")
    if T is not None:
        T = V.vector("T", T, unit="increasing times, s")
        if T.size < 2 or np.any(np.diff(T) <= 0):
            raise ConfigError.field("T", V.shown(T), "at least 2 increasing times (s), or None")
    P = linearize(robot, nu_op) if dt is None else sampled_plant(robot, dt, delay=delay, nu_op=nu_op)
    n = robot.nu
    _, modes, _ = _loop_modes(linearize(robot, nu_op))
    K = _pi_mimo(gains, modes, dt)
    Tcl = ct.feedback(ct.series(K, P), np.eye(n))  # omega* -> omega
    Mw = robot.A.T / robot.params.r  # twist* -> omega*
    Mv = np.linalg.pinv(Mw)  # omega -> twist
    sys_twist = ct.series(ct.ss([], [], [], Mw, P.dt), Tcl, ct.ss([], [], [], Mv, P.dt))
    siso = sys_twist[direction, direction]
    if T is None and dt is not None:
        # Ten time constants of the slowest closed-loop pole, at the samples (python-control's
        # automatic discrete grid fails on slow loops).
        rho = _spectral_radius(Tcl)
        if rho > 1.0 + 1e-12:
            raise ConfigError.field("gains", gains, f"gains whose sampled loop (dt = {dt:g} s, delay {delay}) is stable (largest closed-loop pole |z| = {rho:.6g})")
        tau = dt / -math.log(min(rho, 1.0 - 1e-16)) if rho > 0 else dt
        T = dt * np.arange(V.sample_count("body_step_response (ten time constants of the sampled loop)", max(10.0 * tau, 20 * dt), dt) + 1)
    if T is None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ts = ct.step_info(siso)["SettlingTime"]
        if not (math.isfinite(ts) and ts > 0):
            # python-control's automatic horizon fails on fast loops: ten time constants of
            # the slowest closed-loop pole instead.
            re = np.linalg.eigvals(Tcl.A).real if Tcl.nstates else np.array([-1.0])
            if re.max() >= 0:
                raise ConfigError.field("gains", gains, "gains whose linear loop settles (its settling time is not finite)")
            ts = 10.0 / 3.0 / float(-re.max())
        # python-control's automatic grid is coarse (a rise time off by ~10 %): resample finely
        # over three settling times.
        T = np.linspace(0.0, 3.0 * ts, 6001)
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


def nonlinear_step_response(
    robot: OmniRobot, gains: PIGains, *, v: float = 0.05, dt: float = 1e-3, T: float | None = None, plant: OmniRobot | None = None, direction: int = 0
) -> dict:
    """The nonlinear closed loop's answer to a step of ``v`` (m/s) in the desired body vx
    (``direction`` 0; 1: vy in m/s, 2: the yaw rate omega in rad/s).

    The velocity loop runs alone (no pose feedback, no feed-forward) at period ``dt`` on
    ``plant`` (the model by default), from rest. Keep ``v`` small enough that the torque does
    not saturate if the result is to be compared with the linear design.

    Returns
    -------
    dict
        ``t``, ``y`` (vx / v, or the ``direction``'s component / v, at the plant's step),
        ``info`` (``control.step_info``), ``result``
        (the :class:`~omnictrl.closedloop.ClosedLoopResult`, whose ``limits_report`` says
        whether the torque saturated or a wheel exceeded its speed limit) and ``notes`` (why
        an ``info`` entry is not finite, if one is not).
    """
    _check_robot(robot)
    _check_gains(gains)
    direction = V.integer("direction", direction, minimum=0, maximum=2)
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
        ts = body_step_response(robot, gains, direction=direction)["info"]["SettlingTime"]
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
    ref = ConstantAcceleration([0, 0, 0], np.eye(3)[direction] * v, [0, 0, 0], duration=T)
    loop = VelocityLoop(robot, gains, dt=dt, pose_gain=None, feedforward=False)
    res = closed_loop(plant or robot, loop, ref, T, x0=np.zeros(6), dt_plant=dt / 5)
    twist = np.asarray(robot.mapped("body_twist", res.fine.K + 1)(res.fine.x.T)).T
    y = twist[:, direction] / v
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        info = ct.step_info(y, T=res.fine.t, SettlingTimeThreshold=0.02)
    notes = {k: f"{val} (not finite: the response does not settle to a non-zero final value within {T:g} s)" for k, val in info.items() if not np.isfinite(val)}
    return {"t": res.fine.t, "y": y, "info": info, "result": res, "notes": notes}
