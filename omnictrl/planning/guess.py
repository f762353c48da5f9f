"""Initial guesses of a plan's NLP (:meth:`omnictrl.planning.Planner.solve`'s warm start).

Without a guess the planner starts from :func:`initial_path`: a shortest way around the
obstacles (through the waypoints), traversed with a quintic time scaling in a deliberately
slow duration; the torques are those the robot's inverse dynamics needs along it
(:func:`path_guess`). A given trajectory (a previous plan's, or any) is resampled onto the
problem's nodes and duration (:func:`resampled_guess`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from ..model import OmniRobot
from ..params import Limits
from ..references import TrajectoryReference
from ..trajectory import Trajectory
from .freespace import FreeSpacePath
from .problem import Obstacle, PlanProblem

__all__ = ["initial_path", "path_guess", "resampled_guess"]

#: ``free_path(a, b, obs)``: the shortest way from point ``a`` to point ``b`` around ``obs``.
FreePath = Callable[[np.ndarray, np.ndarray, Sequence[Obstacle]], FreeSpacePath]

#: The default guess's duration assumes accelerations from only a 1 / GUESS_FORCE_DIVISOR
#: share of the weakest direction's force (and yaw torque): deliberately slow, so that the
#: guess stays within the torque limits and the solver shortens it.
GUESS_FORCE_DIVISOR = 3.0

#: Directions (over half a turn) searched for the weakest direction's force in the guess.
GUESS_DIRECTIONS = 37

#: The default guess's duration is at least this many times the way (m) over the top speed
#: the wheel-speed limit allows (m/s).
GUESS_SPEED_FACTOR = 1.9

#: The least way (m) the guess's bang-bang duration estimate assumes (avoids a zero duration).
GUESS_MIN_DISTANCE = 1e-3


def initial_path(
    robot: OmniRobot, problem: PlanProblem, limits: Limits, st, gl, obs: Sequence[Obstacle], free_path: FreePath
) -> tuple[float, np.ndarray]:
    """The default initial guess: a shortest way around the obstacles (through the
    waypoints), traversed with a quintic time scaling, and a duration from a bang-bang
    estimate with a third of the weakest direction's force.

    Parameters
    ----------
    robot : OmniRobot
    problem : PlanProblem
        Its waypoints, N and time (fixed ``T``, or ``T_bounds`` with a free time).
    limits : Limits
        The torque (N m) and wheel-speed (rad/s) limits the duration is sized on.
    st, gl : array_like, shape (6,)
        Start and goal states (m, m, rad, m/s, m/s, rad/s).
    obs : sequence of Obstacle
        The obstacles; none: straight legs through the waypoints.
    free_path : callable
        ``free_path(a, b, obs)``, the shortest way from point ``a`` to point ``b`` (m) around
        ``obs`` (:class:`~omnictrl.planning.freespace.FreeSpacePath`).

    Returns
    -------
    (float, numpy.ndarray)
        The duration T (s) and the world states at the N + 1 nodes, shape (N + 1, 6).
    """
    pr, N = problem, problem.N
    st, gl = np.asarray(st, float), np.asarray(gl, float)
    legs = [st[:2]] + [np.array([w.x, w.y]) for w in pr.waypoints] + [gl[:2]]
    poly = [legs[0]]
    for i in range(len(legs) - 1):
        fp = free_path(legs[i], legs[i + 1], obs) if obs else None
        pts = fp.points if fp is not None and fp.points is not None else np.array([legs[i], legs[i + 1]])
        poly.extend(pts[1:])
    poly = np.array(poly)
    seg = np.hypot(*np.diff(poly, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    D = float(cum[-1])
    dphi = abs(gl[2] - st[2])
    if pr.free_time:
        Bp = np.linalg.pinv(robot.B)
        dirs = np.linspace(0, np.pi, GUESS_DIRECTIONS)
        fmin = min(limits.tau_max / np.abs(Bp @ np.array([math.cos(a), math.sin(a), 0.0])).max() for a in dirs)
        a_lin = fmin / robot.Mbar[0, 0] / GUESS_FORCE_DIVISOR
        a_rot = limits.tau_max / np.abs(Bp @ np.array([0, 0, 1.0])).max() / robot.Mbar[2, 2] / GUESS_FORCE_DIVISOR
        T = max(2 * math.sqrt(max(D, GUESS_MIN_DISTANCE) / a_lin), 2 * math.sqrt(dphi / a_rot), pr.T_bounds[0])
        if math.isfinite(limits.omega_max):
            vmax = limits.omega_max * robot.params.r / np.abs(robot.A).max()
            T = max(T, GUESS_SPEED_FACTOR * D / vmax)
        T = min(T, pr.T_bounds[1])
    else:
        T = pr.T
    s = np.linspace(0, 1, N + 1)
    ss = s**3 * (10 - 15 * s + 6 * s**2)
    q = np.empty((N + 1, 3))
    if D > 1e-12:
        q[:, 0] = np.interp(ss * D, cum, poly[:, 0])
        q[:, 1] = np.interp(ss * D, cum, poly[:, 1])
    else:
        q[:, :2] = st[:2]
    q[:, 2] = st[2] + ss * (gl[2] - st[2])
    t = np.linspace(0, T, N + 1)
    qd = np.gradient(q, t, axis=0)
    qd[0], qd[-1] = st[3:], gl[3:]  # the boundary velocities are given
    return T, np.hstack([q, qd])


def path_guess(
    robot: OmniRobot, problem: PlanProblem, limits: Limits, st, gl, obs: Sequence[Obstacle], free_path: FreePath
) -> tuple[float, np.ndarray, np.ndarray]:
    """The default guess: :func:`initial_path` (same parameters) and the torques the robot's
    inverse dynamics needs along it.

    Returns
    -------
    (float, numpy.ndarray, numpy.ndarray)
        The duration T (s), the world states at the N + 1 nodes, shape (N + 1, 6), and the
        torques over the N intervals (N m), shape (N, n), not yet clipped to the limit.
    """
    N = problem.N
    T, X = initial_path(robot, problem, limits, st, gl, obs, free_path)
    qdd = np.gradient(X[:, 3:], T / N, axis=0)
    U = np.asarray(robot.mapped("inverse_dynamics", N + 1)(X.T, qdd.T)).T[:N]
    return T, X, U


def resampled_guess(guess: Trajectory, problem: PlanProblem) -> tuple[float, np.ndarray, np.ndarray]:
    """A trajectory as a guess: resampled onto the problem's N + 1 nodes, its time axis
    stretched to the problem's fixed ``T`` (kept with a free time) and its velocities scaled
    to match; each interval holds the torque the trajectory held at its start.

    Returns
    -------
    (float, numpy.ndarray, numpy.ndarray)
        The duration T (s), the world states at the nodes, shape (N + 1, 6), and the torques
        over the N intervals (N m), shape (N, n), not yet clipped to the limit.
    """
    pr, N = problem, problem.N
    T = guess.T if pr.free_time else pr.T
    t = np.linspace(0, T, N + 1)
    ref = TrajectoryReference(guess)
    X = ref.state(t * guess.T / T)
    X[:, 3:] *= guess.T / T
    idx = np.clip(np.searchsorted(guess.t, t[:-1] * guess.T / T, side="right") - 1, 0, guess.K - 1)
    U = guess.u[idx]
    return T, X, U
