"""How a plan is transcribed: one interval of the horizon as CasADi Functions.

A transcription turns the continuous problem on one interval ``[t_k, t_k + h]`` into a
*stage*: the stage state ``s_k`` (the robot state in body coordinates
``z = [X, Y, phi, vx, vy, omega]``, see ``OmniRobot.body_dynamics``, plus the final time ``T``
when it is free; ``h = T / N``), the stage control ``v_k`` (the torques, plus collocation states), the
gap-closing map ``s_{k+1} = gap(s_k, v_k)``, extra equalities on the interval, the interior
states where path constraints are checked, and the interval's integrals. The NLP assembly
(:mod:`omnictrl.planning.solve`) stacks stages in the stage-wise order that FATROP needs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import casadi as ca
import numpy as np

from ..errors import ConfigError
from ..integrators import rk4_states
from ..model import OmniRobot

__all__ = ["Stage", "MultipleShooting", "DirectCollocation", "Transcription", "collocation_coefficients"]


@dataclass(frozen=True)
class Stage:
    """One interval of a transcription, as Functions of ``(s[ns], v[nv])``.

    Attributes
    ----------
    ns, nv : int
        Stage state and stage control sizes.
    gap : casadi.Function
        ``(s, v) -> s_next``.
    eq : casadi.Function
        ``(s, v) -> e``, equalities ``e = 0`` on the interval (collocation equations).
    points : casadi.Function
        ``(s, v) -> P[6 x m]``, interior states (body coordinates) at which path constraints
        are enforced, in time order (the planner joins them with the two nodes into a polyline
        and keeps every segment of it clear of the obstacles).
    integrals : casadi.Function
        ``(s, v) -> [effort, mech]``: integral of ``sum tau^2`` (N^2 m^2 s) and of the
        mechanical power ``tau . thetadot`` (J) over the interval.
    n_tau : int
        The first ``n_tau`` entries of ``v`` are the torques.
    """

    ns: int
    nv: int
    gap: ca.Function
    eq: ca.Function
    points: ca.Function
    integrals: ca.Function
    n_tau: int

    def v_guess(self, x0: np.ndarray, x1: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """An initial guess of ``v`` for an interval from ``x0`` to ``x1`` with torques ``tau``."""
        extra = self.nv - self.n_tau
        if extra == 0:
            return np.asarray(tau, dtype=float)
        d = extra // 6
        frac = np.arange(1, d + 1) / (d + 1)
        xs = [x0 + f * (x1 - x0) for f in frac]
        return np.concatenate([tau, *xs])


def _symbols(robot: OmniRobot, free_time: bool, h_fixed: float | None, n_extra: int, N: int):
    # A free final time rides along as the stage state T (not h = T / N: T is of order one
    # like the other states, which the interior-point solvers converge on faster).
    ns = 6 + (1 if free_time else 0)
    s = ca.SX.sym("s", ns)
    v = ca.SX.sym("v", robot.nu + n_extra)
    x = s[:6]
    h = s[6] / N if free_time else ca.SX(float(h_fixed))
    tau = v[: robot.nu]
    return ns, s, v, x, h, tau


def _next_state(s, x_next, free_time: bool):
    return ca.vertcat(x_next, s[6]) if free_time else x_next


@dataclass(frozen=True)
class MultipleShooting:
    """Multiple shooting over RK4 with ``substeps`` steps per interval.

    Path constraints hold at the nodes, at the interior RK4 states, and at the second-order
    Taylor midpoint of each RK4 step, ``x + (h/2) xdot + (h^2/8) xddot`` from the step's start
    (one extra dynamics evaluation, far cheaper in the Hessian than a finer RK4 grid);
    ``check_midpoints=False`` drops the midpoints.

    Parameters
    ----------
    substeps : int or None
        RK4 steps per interval. ``None`` (default): the planner picks the number from the
        expected interval length ``T / N`` so that no step is longer than ``step_max``: one
        RK4 step over a long interval is not the dynamics (a plan 56 s long with 50 intervals
        took steps of 1.1 s against a yaw time scale of 0.13 s, and its replay ended 1.1 m away).
    check_midpoints : bool
    step_max : float or None
        Longest RK4 step (s) for ``substeps=None``; ``None``: the time the robot needs for
        one radian at its top yaw rate (1 / w_max, 0.13 s for the default robot), and at most
        0.15 s. Measured on the default robot: plans yawing at up to 3.4 rad/s replay within
        3e-5 m with 70 ms steps, and RK4's error grows as the fourth power of the step; the
        plan's check (a 1 ms replay) catches a step still too long, and refinement then adds
        substeps.
    """

    substeps: int | None = None
    check_midpoints: bool = True
    step_max: float | None = None

    def __post_init__(self) -> None:
        if self.substeps is not None and (not isinstance(self.substeps, (int, np.integer)) or isinstance(self.substeps, bool) or self.substeps < 1):
            raise ConfigError.field("MultipleShooting.substeps", self.substeps, "an integer >= 1, or None to choose it from T / N")
        if self.step_max is not None and not (isinstance(self.step_max, (int, float, np.floating)) and math.isfinite(self.step_max) and self.step_max > 0):
            raise ConfigError.field("MultipleShooting.step_max", self.step_max, "a positive step (s) or None")

    def substeps_for(self, h: float, w_max: float) -> int:
        """The number of RK4 steps for intervals of ``h`` seconds (``w_max``: top yaw rate, rad/s)."""
        if self.substeps is not None:
            return int(self.substeps)
        step = self.step_max if self.step_max is not None else min(0.15, 1.0 / w_max if 0 < w_max < math.inf else 0.15)
        return max(1, math.ceil(h / step - 1e-9))

    name = "multiple-shooting"

    def build_stage(self, robot: OmniRobot, *, free_time: bool, h_fixed: float | None, N: int) -> Stage:
        ns, s, v, x, h, tau = _symbols(robot, free_time, h_fixed, 0, N)
        f = robot.body_dynamics
        m = 1 if self.substeps is None else int(self.substeps)
        xs = rk4_states(f, x, tau, h, m)
        gap = ca.Function("gap", [s, v], [_next_state(s, xs[-1], free_time)])
        hs = h / m
        pts = []
        for i, z in enumerate([x, *xs[:-1]]):
            if not self.check_midpoints:
                break
            zd = f(z, tau)
            # In body coordinates (twist = [vx, vy, w] = z[3:]): q' = R(phi) twist,
            # q'' = R (twist' + S(w) twist), S twist = [-w vy, w vx, 0] (Snu below).
            qd = zd[:3]
            Snu = ca.vertcat(-z[5] * z[4], z[5] * z[3], 0)
            c, sn = ca.cos(z[2]), ca.sin(z[2])
            a = zd[3:] + Snu
            qdd = ca.vertcat(c * a[0] - sn * a[1], sn * a[0] + c * a[1], a[2])
            mid_q = z[:3] + hs / 2 * qd + hs**2 / 8 * qdd
            pts.append(ca.vertcat(mid_q, z[3:] + hs / 2 * zd[3:]))
            if i < m - 1:
                pts.append(xs[i])
        if not self.check_midpoints:
            pts = list(xs[:-1])
        points = ca.Function("points", [s, v], [ca.horzcat(*pts) if pts else ca.SX(6, 0)])
        # Mechanical work: Simpson on the substep grid (trapezoid when there is one step).
        pw = [ca.dot(tau, robot.wheel_speeds_body(z[3:])) for z in [x, *xs]]
        m = len(pw) - 1
        if m % 2 == 0:
            wts = [1] + [4 if i % 2 else 2 for i in range(1, m)] + [1]
            mech = h / m / 3 * sum(w * p for w, p in zip(wts, pw))
        else:
            mech = h / m * (0.5 * pw[0] + sum(pw[1:-1]) + 0.5 * pw[-1])
        integrals = ca.Function("integrals", [s, v], [ca.vertcat(h * ca.sumsqr(tau), mech)])
        eq = ca.Function("eq", [s, v], [ca.SX(0, 1)])
        return Stage(ns, robot.nu, gap, eq, points, integrals, robot.nu)


def collocation_coefficients(degree: int, scheme: str = "legendre") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Points ``tau`` (with 0 first), and ``C`` (derivatives), ``D`` (end values), ``B``
    (quadrature) of the Lagrange basis on [0, 1] through those points."""
    tau = np.array([0.0] + list(ca.collocation_points(degree, scheme)))
    d = degree
    C = np.zeros((d + 1, d + 1))
    D = np.zeros(d + 1)
    B = np.zeros(d + 1)
    for j in range(d + 1):
        p = np.poly1d([1.0])
        for r in range(d + 1):
            if r != j:
                p *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        D[j] = p(1.0)
        dp = np.polyder(p)
        C[j] = [dp(t) for t in tau]
        B[j] = np.polyint(p)(1.0)
    return tau, C, D, B


@dataclass(frozen=True)
class DirectCollocation:
    """Direct collocation with Legendre polynomials of ``degree`` on each interval.

    The collocation states are part of the stage control, so the NLP keeps FATROP's
    stage-wise structure. Path constraints hold at the nodes and at the collocation points.
    """

    degree: int = 3

    def __post_init__(self) -> None:
        if not isinstance(self.degree, int) or not 1 <= self.degree <= 9:
            raise ConfigError.field("DirectCollocation.degree", self.degree, "an integer in 1..9")

    name = "collocation"

    def build_stage(self, robot: OmniRobot, *, free_time: bool, h_fixed: float | None, N: int) -> Stage:
        d = self.degree
        ns, s, v, x, h, tau = _symbols(robot, free_time, h_fixed, 6 * d, N)
        _, C, D, B = collocation_coefficients(d)
        Xc = [v[robot.nu + 6 * j : robot.nu + 6 * (j + 1)] for j in range(d)]
        Xall = [x, *Xc]
        f = robot.body_dynamics
        eqs = []
        for j in range(1, d + 1):
            xp = sum(C[r, j] * Xall[r] for r in range(d + 1))
            eqs.append(h * f(Xall[j], tau) - xp)
        x_end = sum(D[r] * Xall[r] for r in range(d + 1))
        gap = ca.Function("gap", [s, v], [_next_state(s, x_end, free_time)])
        eq = ca.Function("eq", [s, v], [ca.vertcat(*eqs)])
        points = ca.Function("points", [s, v], [ca.horzcat(*Xc)])
        mech = h * sum(B[j] * ca.dot(tau, robot.wheel_speeds_body(Xall[j][3:])) for j in range(1, d + 1))
        integrals = ca.Function("integrals", [s, v], [ca.vertcat(h * ca.sumsqr(tau), mech)])
        return Stage(ns, robot.nu + 6 * d, gap, eq, points, integrals, robot.nu)


class Transcription(str, Enum):
    """Names of the transcriptions, for the command line and ``plan(method=...)``."""

    MULTIPLE_SHOOTING = "multiple-shooting"
    COLLOCATION = "collocation"

    def make(self):
        return MultipleShooting() if self is Transcription.MULTIPLE_SHOOTING else DirectCollocation()
