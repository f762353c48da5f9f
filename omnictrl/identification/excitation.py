"""Excitation design: torque schedules that inform an identification and keep the robot in a
small area, within its torque and wheel-speed limits.

Three kinds, all played open loop from rest at the origin of the area (the area is centred on the
starting pose):

- ``"multisine"``: the motion ``X(t), Y(t), phi(t)`` is a sum of sines over a band of
  frequencies (each axis its own, interleaved), tapered to start and end at rest; its torques are
  the nominal model's inverse dynamics, held over each sample period. The amplitude is the
  largest that keeps the predicted motion inside ``margin`` of the area and the limits.
- ``"prbs"``: each wheel's torque switches between two levels at random clock ticks (a pseudo
  random binary sequence), plus a slow centring term computed offline on the nominal model (still
  an open-loop schedule) so the predicted motion stays in the area.
- ``"optimal"``: the torques, piecewise constant on a coarse grid, maximise ``log det`` of the
  Fisher information of the chosen parameters (D-optimal) subject to the torque, wheel-speed and
  area constraints, ending at rest; solved by IPOPT from the multisine (bounded in iterations and
  wall time). If it fails, or its schedule fails the check, the multisine is returned with
  ``status="fallback"`` and the reason.

Every schedule is checked on the nominal model at the sample period: ``Excitation.check``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .. import validation as V
from ..errors import ConfigError
from ..fileio import column, write_csv
from ..integrators import rk4
from ..model import OmniRobot
from ..ocp import NLPOptions, nlp_options
from ..params import Limits, RobotParams
from ._model import PARAMS, n_params, param_vector, twist_rates

__all__ = ["EXCITATION_NLP", "Excitation", "excitation", "information", "KINDS"]

#: Defaults of the optimal design's IPOPT solve (:class:`~omnictrl.ocp.NLPOptions`).
EXCITATION_NLP = NLPOptions(tol=1e-6, max_iter=150, time_limit=60.0, verbose=False, extra={"ipopt.hessian_approximation": "limited-memory"})

KINDS = ("multisine", "prbs", "optimal")

#: Step (s) at which the optimal design integrates the sensitivities and samples the information.
DESIGN_STEP = 0.05
_FLOOR = {"m": 1e-2, "Iz": 1e-4, "J": 1e-4, "friction": 1e-2, "coulomb": 1e-2, "yaw_damping": 1e-2}

#: Parameters a design can inform (those ``identify`` estimates by name).
_DESIGNABLE = ("m", "Iz", "J", "friction", "yaw_damping")


@dataclass
class Excitation:
    """A torque schedule and its predicted motion.

    Attributes
    ----------
    t : numpy.ndarray, shape (K,)
        Start time of each row (s), ``k dt``.
    tau : numpy.ndarray, shape (K, n)
        Wheel torques (N m), row ``k`` held from ``t[k]`` for ``dt``.
    dt : float
        Sample period (s).
    kind : str
        The kind produced (``"multisine"`` when ``"optimal"`` fell back).
    status : str
        ``"ok"`` or ``"fallback"`` (optimal design failed; the multisine is returned).
    message : str
        What was done, or why the optimal design fell back.
    x : numpy.ndarray, shape (K + 1, 6)
        Motion predicted by the nominal model, from rest at the origin.
    omega : numpy.ndarray, shape (K + 1, n)
        Predicted wheel speeds (rad/s).
    check : dict
        Worst torque / tau_max, wheel speed / omega_max and position / half-area ratios of the
        prediction (each at most 1), and whether all hold (``"ok"``).
    logdet : float
        ``log det`` of the Fisher information of ``estimate`` (relative units, wheel angles
        with 1 mrad noise) that this schedule gives on the nominal model.
    estimate : tuple of str
    area : tuple of float
        The area's size (m x m).
    params : RobotParams or None
        The nominal model's parameters.
    limits : Limits or None
        The torque and wheel-speed limits the schedule was designed within.
    """

    t: np.ndarray
    tau: np.ndarray
    dt: float
    kind: str
    status: str
    message: str
    x: np.ndarray
    omega: np.ndarray
    check: dict
    logdet: float
    estimate: tuple[str, ...]
    area: tuple[float, float]
    params: RobotParams | None = field(default=None, repr=False)
    limits: Limits | None = field(default=None, repr=False)

    @property
    def T(self) -> float:
        """Duration (s)."""
        return self.tau.shape[0] * self.dt

    def __repr__(self) -> str:
        from .._display import block, clip, num

        c = self.check
        lim = self.limits if self.limits is not None else (self.params.limits if self.params is not None else None)
        K, n = self.tau.shape
        tau_lo, tau_hi = float(np.min(self.tau)), float(np.max(self.tau))
        tau_lim = f" (limit +-{num(lim.tau_max, 'N m')})" if lim is not None else ""
        om_peak = float(np.max(np.abs(self.omega))) if np.all(np.isfinite(self.omega)) else math.inf
        om_lim = f" (limit {num(lim.omega_max, 'rad/s')})" if lim is not None and math.isfinite(lim.omega_max) else " (no limit)"
        used = max(c["|X| / half width"], c["|Y| / half depth"])
        head = f"Excitation {self.kind!r} ({self.status}): T = {num(self.T, 's')}, dt = {num(self.dt, 's')}, {K} rows x {n} wheels"
        return block(head, [
            f"torque [{tau_lo:.4g}, {tau_hi:.4g}] N m{tau_lim}: peak {100 * c['torque / tau_max']:.0f} % of the limit",
            f"wheel speed peak {num(om_peak, 'rad/s')}{om_lim}: {100 * c['wheel speed / omega_max']:.0f} %",
            f"area {self.area[0]:g} x {self.area[1]:g} m, predicted motion uses {100 * used:.0f} % of its half-sizes "
            f"(|X| {100 * c['|X| / half width']:.0f} %, |Y| {100 * c['|Y| / half depth']:.0f} %)",
            f"checks {'ok' if c['ok'] else 'FAILED'}; informs {', '.join(self.estimate)}: log det FIM {num(self.logdet)}",
            clip(self.message),
        ])

    def to_csv(self, path: str | Path) -> Path:
        """The schedule a robot can play: ``t[s], tau1[N m], ...`` one row per sample."""
        V.output_file("path", path)
        n = self.tau.shape[1]
        header = [column("t", "s")] + [column(f"tau{i + 1}", "N m") for i in range(n)]
        return write_csv(path, header, ([float(self.t[k]), *map(float, self.tau[k])] for k in range(self.tau.shape[0])))

    def summary(self) -> dict:
        """Plain data for ``summary.json``."""
        return {"kind": self.kind, "status": self.status, "message": self.message, "T [s]": self.T, "dt [s]": self.dt,
                "area [m]": list(self.area), "estimate": list(self.estimate), "logdet": self.logdet, "check": self.check}


def _robot(robot: Any) -> OmniRobot:
    if isinstance(robot, RobotParams):
        return OmniRobot(robot)
    if not isinstance(robot, OmniRobot):
        raise ConfigError.field("robot", type(robot).__name__, "an OmniRobot or RobotParams (the nominal model)")
    return robot


def _predict(robot: OmniRobot, tau: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    K = tau.shape[0]
    F = robot.rollout(dt, K, "rk4", max(1, math.ceil(dt / 2.5e-3 - 1e-9)))
    X = np.asarray(F(np.zeros(6), tau.T)).T
    x = np.vstack([np.zeros((1, 6)), X])
    om = np.asarray(robot.mapped("wheel_speeds", K + 1)(x.T)).T
    return x, om


def _check(robot: OmniRobot, tau: np.ndarray, x: np.ndarray, om: np.ndarray, limits: Limits, area: tuple[float, float]) -> dict:
    r_tau = float(np.max(np.abs(tau))) / limits.tau_max
    r_om = float(np.max(np.abs(om))) / limits.omega_max if math.isfinite(limits.omega_max) else 0.0
    finite = bool(np.all(np.isfinite(x)))
    r_x = float(np.max(np.abs(x[:, 0]))) / (area[0] / 2) if finite else math.inf
    r_y = float(np.max(np.abs(x[:, 1]))) / (area[1] / 2) if finite else math.inf
    ok = finite and max(r_tau, r_om, r_x, r_y) <= 1.0 + 1e-9
    return {"torque / tau_max": r_tau, "wheel speed / omega_max": r_om, "|X| / half width": r_x, "|Y| / half depth": r_y, "ok": ok}


def _worst(c: dict) -> float:
    return max(c["torque / tau_max"], c["wheel speed / omega_max"], c["|X| / half width"], c["|Y| / half depth"])


def _window(t: np.ndarray, T: float, ramp: float):
    """``w, w', w''`` of a taper that rises as sin^2 over ``ramp`` seconds and falls likewise."""
    w, w1, w2 = np.ones_like(t), np.zeros_like(t), np.zeros_like(t)
    for sign, tt in ((1.0, t), (-1.0, T - t)):
        m = tt < ramp
        a = math.pi / (2 * ramp)
        w[m] = np.sin(a * tt[m]) ** 2
        w1[m] = sign * a * np.sin(2 * a * tt[m])
        w2[m] = 2 * a * a * np.cos(2 * a * tt[m])
    return w, w1, w2


def _multisine_motion(params: RobotParams, T: float, t: np.ndarray, band: tuple[float, float], rng: np.random.Generator):
    """Unit-amplitude motion (pos, vel, acc: each (len(t), 3)) of the multisine design."""
    f0 = max(1.0 / T, band[0] / 2)
    freqs = np.arange(max(1, math.ceil(band[0] / f0)), int(band[1] / f0) + 1) * f0
    if freqs.size < 3:
        freqs = np.linspace(band[0], band[1], 3)
    L = float(np.mean([w.distance for w in params.wheels]))
    ramp = min(1.0, T / 5)
    w, w1, w2 = _window(t, T, ramp)
    pos, vel, acc = np.zeros((t.size, 3)), np.zeros((t.size, 3)), np.zeros((t.size, 3))
    for axis in range(3):
        fs = freqs[axis::3]
        if fs.size == 0:
            fs = freqs[:1]
        ph = rng.uniform(0, 2 * math.pi, fs.size)
        # Amplitudes ~ 1/f^2: every frequency asks for the same acceleration (torque).
        amp = (band[0] / fs[None, :]) ** 2 / np.sqrt(fs.size) * (1.0 / L if axis == 2 else 1.0)
        wk = 2 * math.pi * fs[None, :]
        arg = wk * t[:, None] + ph[None, :]
        s = (amp * np.sin(arg)).sum(1)
        s1 = (amp * wk * np.cos(arg)).sum(1)
        s2 = -(amp * wk**2 * np.sin(arg)).sum(1)
        pos[:, axis] = w * s
        vel[:, axis] = w1 * s + w * s1
        acc[:, axis] = w2 * s + 2 * w1 * s1 + w * s2
    return pos, vel, acc


def _multisine(robot: OmniRobot, T: float, dt: float, K: int, limits: Limits, area, margin: float, band, rng) -> tuple[np.ndarray, str]:
    tm = (np.arange(K) + 0.5) * dt
    pos, vel, acc = _multisine_motion(robot.params, T, tm, band, rng)
    ID = robot.mapped("inverse_dynamics", K)

    def schedule(a: float) -> np.ndarray:
        x = np.hstack([a * pos, a * vel])
        return np.asarray(ID(x.T, (a * acc).T)).T

    def worst(a: float) -> float:
        tau = schedule(a)
        if np.max(np.abs(tau)) > margin * limits.tau_max:
            return math.inf
        x, om = _predict(robot, tau, dt)
        c = _check(robot, tau, x, om, Limits(margin * limits.tau_max, margin * limits.omega_max), (margin * area[0], margin * area[1]))
        return _worst(c)

    lo, hi = 0.0, 0.5 * min(area)
    while worst(hi) <= 1.0 and hi < 100:
        lo, hi = hi, 2 * hi
    lo = _largest_within(worst, lo, hi, 30)
    return schedule(lo), f"multisine over {band[0]:g}-{band[1]:g} Hz, motion amplitude scale {lo:.3g} m"


def _largest_within(worst, lo: float, hi: float, iterations: int) -> float:
    """Bisection for the largest scale in ``[lo, hi]`` whose ``worst(scale)`` (the largest
    limit ratio) stays <= 1, given ``worst(lo) <= 1``."""
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if worst(mid) <= 1.0:
            lo = mid
        else:
            hi = mid
    return lo


def _prbs(robot: OmniRobot, T: float, dt: float, K: int, limits: Limits, area, margin: float, clock: float, rng) -> tuple[np.ndarray, str]:
    n = robot.nu
    ticks = max(1, int(round(clock / dt)))
    bits = rng.integers(0, 2, size=(K // ticks + 1, n)) * 2.0 - 1.0
    ID = robot.inverse_dynamics
    F = robot.discrete(dt, "rk4", max(1, math.ceil(dt / 2.5e-3 - 1e-9)))
    wn = 2 * math.pi / max(4.0, T / 4)

    def run(a: float) -> np.ndarray:
        x = np.zeros(6)
        tau = np.zeros((K, n))
        for k in range(K):
            # Centring: the model's own torques for a critically damped pull back to the start.
            acc_w = -(wn**2) * x[:3] - 2 * wn * x[3:]
            u = a * bits[k // ticks] + np.asarray(ID(x, acc_w)).ravel()
            u = np.clip(u, -margin * limits.tau_max, margin * limits.tau_max)
            tau[k] = u
            x = np.asarray(F(x, u)).ravel()
        return tau

    def worst(a: float) -> float:
        tau = run(a)
        x, om = _predict(robot, tau, dt)
        return _worst(_check(robot, tau, x, om, Limits(limits.tau_max, margin * limits.omega_max), (margin * area[0], margin * area[1])))

    hi = margin * limits.tau_max
    lo = hi if worst(hi) <= 1.0 else _largest_within(worst, 0.0, hi, 12)
    return run(lo), f"PRBS, clock {ticks * dt:g} s, level {lo:.3g} N m plus an offline centring term"


def _info_functions(params: RobotParams, est: tuple[str, ...], dt: float, M: int, sigma: float, max_h: float = 0.02):
    """``(z[6 + ns*p], u[n], P[5 or 6]) -> (z_next, Finc[p x p])`` over M samples of ``dt`` (RK4),
    where ``z = [X, Y, phi, nu, vec(S)]`` and ``S = d[nu; theta] / d(P_est / pscale)``; Finc sums
    ``S_theta^T S_theta / sigma^2`` at the M samples; RK4 steps of at most ``max_h`` (s)."""
    n = params.n_wheels
    pe = len(est)
    idx = [PARAMS.index(nm) for nm in est]
    ns = 3 + n
    z = ca.SX.sym("z", 6 + ns * pe)
    u = ca.SX.sym("u", n)
    npar = n_params(params, est)
    P = ca.SX.sym("P", npar)
    psc = ca.SX.sym("pscale", npar)
    nu_s = ca.SX.sym("nu", 3)
    nud, thd = twist_rates(params, nu_s, u, P)
    f_nu = ca.jacobian(nud, nu_s)
    f_P = ca.jacobian(nud, P)[:, idx] @ ca.diag(psc[idx])
    Bt = params.A.T / params.r
    fn = ca.Function("excite_rates", [nu_s, u, P, psc], [nud, f_nu, f_P])

    def rhs(zz):
        phi = zz[2]
        nu = zz[3:6]
        S = ca.reshape(zz[6:], ns, pe)
        nud_, fnu_, fP_ = fn(nu, u, P, psc)
        Snu = S[0:3, :]
        dS = ca.vertcat(fnu_ @ Snu + fP_, Bt @ Snu)
        c, s = ca.cos(phi), ca.sin(phi)
        return ca.vertcat(c * nu[0] - s * nu[1], s * nu[0] + c * nu[1], nu[2], nud_, ca.vec(dS))

    sub = max(1, math.ceil(dt / max_h - 1e-9))
    h = dt / sub
    zz = z
    Finc = ca.SX.zeros(pe, pe)
    for _ in range(M):
        zz = rk4(rhs, zz, h, sub)
        St = ca.reshape(zz[6:], ns, pe)[3:, :]
        Finc = Finc + (St.T @ St) / sigma**2
    return ca.Function("excite_info", [z, u, P, psc], [zz, Finc], ["z", "u", "P", "pscale"], ["z_next", "F"])


def _pscale(params: RobotParams, est: tuple[str, ...]) -> np.ndarray:
    P = param_vector(params, n_params(params, est))
    return np.array([max(abs(P[i]), _FLOOR[nm]) for i, nm in enumerate(PARAMS[:P.size])])


def information(robot: OmniRobot | RobotParams, tau: Any, dt: float, estimate: Sequence[str] = ("m", "Iz", "J", "friction"), *, sigma: float = 1e-3) -> np.ndarray:
    """Fisher information of ``estimate`` (relative units: ``d theta / max(theta, floor)``)
    that the torque schedule ``tau`` (K, n) gives on the nominal model, from rest, when the
    wheel angles are measured every ``dt`` with white noise ``sigma`` (rad).

    Returns
    -------
    numpy.ndarray, shape (p, p)
    """
    robot = _robot(robot)
    est = _estimate(estimate)
    dt = V.positive("dt", dt, unit="s")
    tau = np.asarray(tau, dtype=float)
    f = _info_functions(robot.params, est, dt, 1, sigma)
    K = tau.shape[0]
    acc = f.mapaccum("excite_info_roll", K, [0], [0])
    P, psc = param_vector(robot.params, n_params(robot.params, est)), _pscale(robot.params, est)
    z0 = np.zeros(6 + (3 + robot.nu) * len(est))
    _, Fk = acc(z0, tau.T, P, psc)
    Fk = np.asarray(Fk)
    pe = len(est)
    return Fk.reshape(pe, pe, K, order="F").sum(axis=2)


def _logdet(F: np.ndarray) -> float:
    sign, ld = np.linalg.slogdet(0.5 * (F + F.T))
    return float(ld) if sign > 0 else -math.inf


def _estimate(estimate: Any) -> tuple[str, ...]:
    if isinstance(estimate, str) or not isinstance(estimate, Sequence):
        raise ConfigError.field("estimate", V.shown(estimate), f"a sequence of names among {list(_DESIGNABLE)}")
    est = tuple(estimate)
    if not est or len(set(est)) != len(est) or any(e not in _DESIGNABLE for e in est):
        raise ConfigError.field("estimate", V.shown(list(estimate)), f"distinct names among {list(_DESIGNABLE)}, at least one")
    return est


def _optimal(robot: OmniRobot, T: float, dt: float, K: int, limits: Limits, area, margin: float, est, guess: np.ndarray,
             interval: float, nlp: NLPOptions) -> tuple[np.ndarray | None, str]:
    p = robot.params
    n = robot.nu
    # The design samples the information every DESIGN_STEP seconds (RK4 at that step, the
    # noise scaled so the sum stands for every sample of the log): five times cheaper at 100 Hz.
    r = max(1, int(round(DESIGN_STEP / dt)))
    dd = r * dt
    M = max(1, int(round(interval / dd)))
    N = max(2, K // (M * r))
    Kc = N * M * r
    f = _info_functions(p, est, dd, M, 1e-3 / math.sqrt(r), max_h=DESIGN_STEP)
    pe = len(est)
    nz = 6 + (3 + n) * pe
    U = ca.MX.sym("U", n, N)
    P, psc = param_vector(p, n_params(p, est)), _pscale(p, est)
    z0 = np.zeros(nz)
    # Single shooting: the states follow from the torques, so every iterate is a real motion.
    Z, Fi = f.mapaccum("excite_roll", N, [0], [0])(ca.DM(z0), U, ca.DM(P), ca.DM(psc))
    Ftot = ca.MX.zeros(pe, pe)
    for j in range(N):
        Ftot = Ftot + Fi[:, j * pe:(j + 1) * pe]
    F_ms = information(robot, guess[:Kc], dt, est)
    norm = np.sqrt(np.outer(np.diag(F_ms), np.diag(F_ms)))
    Fs = Ftot / ca.DM(norm)
    obj = -ca.log(ca.det(Fs + 1e-9 * ca.DM.eye(pe)))
    g, lbg, ubg = [], [], []
    Bt = p.A.T / p.r
    om = Bt @ Z[3:6, :]
    wmax = margin * limits.omega_max if math.isfinite(limits.omega_max) else 1e6
    g += [ca.vec(om)]
    lbg.append(np.full(n * N, -wmax))
    ubg.append(np.full(n * N, wmax))
    g += [ca.vec(Z[0:2, :])]
    half = np.tile([margin * area[0] / 2, margin * area[1] / 2], N)
    lbg.append(-half)
    ubg.append(half)
    g += [Z[3:6, -1]]
    lbg.append(np.full(3, -0.02))
    ubg.append(np.full(3, 0.02))
    x = ca.vec(U)
    umax = margin * limits.tau_max
    lbx = np.full(n * N, -umax)
    ubx = np.full(n * N, umax)
    Ug = np.clip(guess[:Kc].reshape(N, M * r, n).mean(axis=1).T, -umax, umax)
    opts = nlp.solver_options("ipopt", expand=True)
    solver = ca.nlpsol("excite_optimal", "ipopt", {"x": x, "f": obj, "g": ca.vertcat(*g)}, opts)
    t0 = time.perf_counter()
    sol = solver(x0=Ug.ravel(order="F"), lbx=lbx, ubx=ubx, lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    st = solver.stats()
    wall = time.perf_counter() - t0
    rs = st.get("return_status", "unknown")
    viol = float(np.max(np.maximum(0.0, np.maximum(np.asarray(sol["g"]).ravel() - np.concatenate(ubg), np.concatenate(lbg) - np.asarray(sol["g"]).ravel()))))
    converged = bool(st.get("success")) or rs == "Solved_To_Acceptable_Level"
    if not converged and not (rs in ("Maximum_Iterations_Exceeded", "Maximum_WallTime_Exceeded", "Maximum_CpuTime_Exceeded") and viol <= 1e-3):
        return None, f"the D-optimal design failed ({rs}, {st.get('iter_count')} iterations, {wall:.2g} s, constraint violation {viol:.2g})"
    Uo = np.asarray(sol["x"][: n * N]).reshape(n, N, order="F")
    tau = np.zeros((K, n))
    tau[:Kc] = np.repeat(Uo.T, M * r, axis=0)
    how = "converged" if converged else f"stopped by its bound ({rs}) at a feasible point"
    return tau, f"D-optimal over {N} intervals of {M * dd:g} s ({how}, {st.get('iter_count')} iterations, {wall:.2g} s)"


def excitation(
    robot: OmniRobot | RobotParams,
    T: float,
    kind: str = "multisine",
    *,
    limits: Limits | None = None,
    area: tuple[float, float] | Sequence[float] = (2.0, 2.0),
    dt: float = 0.01,
    seed: int | None = 0,
    estimate: Sequence[str] = ("m", "Iz", "J", "friction"),
    margin: float = 0.8,
    band: tuple[float, float] = (0.2, 2.0),
    clock: float = 0.3,
    interval: float = 0.25,
    options: NLPOptions | None = None,
    max_iter: int | None = None,
    time_limit: float | None = None,
) -> Excitation:
    """A torque schedule for identification experiments.

    Parameters
    ----------
    robot : OmniRobot or RobotParams
        The nominal model (the design predicts the motion with it).
    T : float
        Duration (s).
    kind : {"multisine", "prbs", "optimal"}
        See the module.
    limits : Limits, optional
        Torque and wheel-speed limits (default: the robot's).
    area : (float, float)
        Size of the free floor (m), centred on the start pose: the predicted centre stays
        within ``margin`` times its half-sizes.
    dt : float
        Sample period of the schedule (s).
    seed : int or None
        Seed of the random phases (multisine) and bits (PRBS).
    estimate : sequence of str
        The parameters the design should inform (``"optimal"``; ``logdet`` for all kinds).
    margin : float
        Fraction of every limit and of the area the prediction may use, in (0, 1]: the real
        robot differs from the nominal model.
    band : (float, float)
        Frequency band of the multisine (Hz).
    clock : float
        PRBS clock period (s).
    interval : float
        Length of the optimal design's piecewise-constant torque intervals (s).
    options : NLPOptions or None
        The optimal design's IPOPT solve (:class:`~omnictrl.ocp.NLPOptions`, defaults
        :data:`EXCITATION_NLP`: at most 150 iterations and 60 s, tolerance 1e-6, a
        limited-memory Hessian); ``compiled`` and ``jit_flags`` are refused (not compiled).
    max_iter, time_limit
        Deprecated (for one release, with a DeprecationWarning): the fields of ``options``.

    Returns
    -------
    Excitation
    """
    robot = _robot(robot)
    T = V.positive("T", T, unit="s")
    kind = V.choice("kind", kind, KINDS)
    limits = robot.params.limits if limits is None else limits
    if not isinstance(limits, Limits):
        raise ConfigError.field("limits", V.shown(limits), "a Limits")
    if not math.isfinite(limits.tau_max):
        raise ConfigError.field("limits.tau_max", limits.tau_max, "finite (N m): an experiment needs a torque bound")
    if isinstance(area, (str, bytes)):
        raise ConfigError.field("area", area, "2 positive numbers (width, depth in m)")
    a = V.vector("area", area, 2, unit="m")
    if np.any(a <= 0):
        raise ConfigError.field("area", V.shown(area), "2 positive numbers (width, depth in m)")
    area = (float(a[0]), float(a[1]))
    dt = V.positive("dt", dt, unit="s")
    K = V.sample_count("excitation(T, dt)", T, dt, limit=1_000_000)
    if K < 10:
        raise ConfigError.field("T", T, f"at least 10 sample periods (dt = {dt:g} s)")
    seed = V.seed("seed", seed)
    est = _estimate(estimate)
    margin = V.in_range("margin", margin, 0.0, 1.0, lo_open=True)
    b = V.vector("band", band, 2, unit="Hz")
    if not (0 < b[0] < b[1] <= 0.5 / dt):
        raise ConfigError.field("band", V.shown(band), f"(low, high) with 0 < low < high <= {0.5 / dt:g} Hz (the Nyquist frequency)")
    clock = V.positive("clock", clock, unit="s")
    interval = V.positive("interval", interval, unit="s")
    nlp = nlp_options("excitation", options, EXCITATION_NLP, {"max_iter": ("max_iter", max_iter), "time_limit": ("time_limit", time_limit)},
                      uses=("tol", "max_iter", "time_limit", "verbose", "mu_init", "extra"))
    rng = np.random.default_rng(seed)
    status = "ok"
    produced = kind
    if kind == "prbs":
        tau, msg = _prbs(robot, T, dt, K, limits, area, margin, clock, rng)
    else:
        tau, msg = _multisine(robot, T, dt, K, limits, area, margin, (float(b[0]), float(b[1])), rng)
        if kind == "optimal":
            try:
                topt, why = _optimal(robot, T, dt, K, limits, area, margin, est, tau, interval, nlp)
            except (RuntimeError, np.linalg.LinAlgError) as exc:
                topt, why = None, f"the D-optimal design failed ({type(exc).__name__}: {' '.join(str(exc).split())[:120]})"
            if topt is not None:
                x, om = _predict(robot, topt, dt)
                c = _check(robot, topt, x, om, limits, area)
                ld_opt = _logdet(information(robot, topt, dt, est))
                ld_ms = _logdet(information(robot, tau, dt, est))
                if c["ok"] and ld_opt > ld_ms:
                    tau, msg = topt, f"{why}; log det FIM {ld_opt:.4g} against the multisine's {ld_ms:.4g}"
                elif c["ok"]:
                    status, produced, msg = "fallback", "multisine", f"{why}, but it informs less than the multisine (log det {ld_opt:.4g} <= {ld_ms:.4g}): fell back to the {msg}"
                else:
                    status, produced, msg = "fallback", "multisine", f"{why}, but its replay at dt breaks a limit or the area (worst ratio {_worst(c):.3g}): fell back to the {msg}"
            else:
                status, produced, msg = "fallback", "multisine", f"{why}: fell back to the {msg}"
    x, om = _predict(robot, tau, dt)
    chk = _check(robot, tau, x, om, limits, area)
    ld = _logdet(information(robot, tau, dt, est))
    return Excitation(t=np.arange(K) * dt, tau=tau, dt=dt, kind=produced, status=status, message=msg, x=x, omega=om, check=chk,
                      logdet=ld, estimate=est, area=area, params=robot.params, limits=limits)
