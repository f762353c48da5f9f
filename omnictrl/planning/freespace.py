"""Geometry a plan needs before any NLP: how fast the robot can be, and which way is free.

- :class:`MotionBounds`: exact upper bounds on the robot's speed, yaw rate and the rates at
  which the torque limits can change them, from the wheel layout and the limits (vertex
  enumeration, no solver). :meth:`MotionBounds.min_duration` turns a distance into a proven
  lower bound on the time it takes.
- :func:`free_space_path`: a shortest way from start to goal around the inflated obstacles on
  a grid (the initial guess of the planner, in the right homotopy class), and a proof of
  blockage: if the grid, taken on the generous side, has no way through, none exists.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..model import OmniRobot
from ..params import Limits

__all__ = ["MotionBounds", "FreeSpacePath", "free_space_path"]


@dataclass(frozen=True)
class MotionBounds:
    """Upper bounds on the motion the limits allow.

    Attributes
    ----------
    v_max : float
        Largest translational speed (m/s) any wheel-speed-feasible twist has (inf without a
        wheel-speed limit).
    w_max : float
        Largest yaw rate (rad/s) likewise.
    a_max : float
        Largest rate of change of the speed (m/s^2) the torque limit allows, or inf when it
        cannot be bounded this simply (wheel friction, yaw damping, a mass matrix coupling x, y and yaw).
    alpha_max : float
        Largest yaw acceleration (rad/s^2), or inf likewise.
    """

    v_max: float
    w_max: float
    a_max: float
    alpha_max: float

    @classmethod
    def of(cls, robot: OmniRobot, limits: Limits) -> MotionBounds:
        """The bounds of ``robot`` under ``limits``."""
        A, p = np.asarray(robot.A, float), robot.params
        n = A.shape[1]
        v_max = w_max = math.inf
        if math.isfinite(limits.omega_max):
            # The twists with |A^T nu| <= r omega_max form a polytope; |v| and |w| are convex,
            # so their maxima sit at its vertices: intersections of 3 active wheel planes.
            c = p.r * limits.omega_max
            v_max = w_max = 0.0
            for idx in itertools.combinations(range(n), 3):
                M = A[:, idx].T
                if abs(np.linalg.det(M)) < 1e-12:
                    continue
                for sg in itertools.product((-1.0, 1.0), repeat=3):
                    nu = np.linalg.solve(M, c * np.array(sg))
                    if np.all(np.abs(A.T @ nu) <= c * (1 + 1e-9)):
                        v_max = max(v_max, float(np.hypot(nu[0], nu[1])))
                        w_max = max(w_max, abs(float(nu[2])))
        Mb = np.asarray(robot.Mbar, float)
        B = np.asarray(robot.B, float)
        a_max = alpha_max = math.inf
        iso = abs(Mb[0, 0] - Mb[1, 1]) < 1e-9 * Mb[0, 0] and np.abs(Mb[:2, 2]).max() < 1e-9 * Mb[0, 0] and abs(Mb[0, 1]) < 1e-9 * Mb[0, 0]
        if p.friction == 0.0 and p.coulomb == 0.0 and p.yaw_damping == 0.0 and not p.has_slope and iso and n <= 12:
            # Mbar nudot + H nu = B tau with H nu = m S nu and qdd = R (nudot + S nu): the
            # velocity terms are perpendicular to the velocity, so d|v|/dt <= |(B tau)_xy| / Mbar_xx.
            # |(B tau)_xy| is convex in tau: its maximum over the torque box is at a corner.
            Fmax = max(float(np.hypot(*(B[:2] @ np.array(s)))) for s in itertools.product((-1.0, 1.0), repeat=n))
            a_max = limits.tau_max * Fmax / Mb[0, 0]
            alpha_max = limits.tau_max * float(np.abs(B[2]).sum()) / Mb[2, 2]
        return cls(v_max=v_max, w_max=w_max, a_max=a_max, alpha_max=alpha_max)

    @staticmethod
    def _time(d: float, v: float, a: float, rest: bool) -> float:
        if d <= 0:
            return 0.0
        if not rest or not math.isfinite(a):
            return d / v if math.isfinite(v) else 0.0
        if not math.isfinite(v) or d <= v * v / a:
            return 2.0 * math.sqrt(d / a)
        return d / v + v / a

    def min_duration(self, distance: float, turn: float = 0.0, *, rest_to_rest: bool = True) -> float:
        """A proven lower bound (s) on the time to travel ``distance`` (m) and turn by ``turn``
        (rad): top speed and, rest to rest, the acceleration bound (accelerate, cruise, brake)."""
        return max(self._time(distance, self.v_max, self.a_max, rest_to_rest), self._time(abs(turn), self.w_max, self.alpha_max, rest_to_rest))


@dataclass(frozen=True)
class FreeSpacePath:
    """Result of :func:`free_space_path`.

    Attributes
    ----------
    points : numpy.ndarray, shape (P, 2) or None
        A polyline from start to goal (m) clear of the inflated obstacles, None when blocked.
    length : float
        Its length (m), inf when blocked.
    blocked : bool
        Proven: no continuous path keeps the clearance from every obstacle.
    barrier : tuple of int
        When blocked, the obstacles whose inflated circles enclose the start's region.
    narrow : bool
        A way exists only through a passage not much wider than the robot's clearance.
    """

    points: np.ndarray | None
    length: float
    blocked: bool
    barrier: tuple[int, ...] = ()
    narrow: bool = False


def _segment_clear(a: np.ndarray, b: np.ndarray, C: np.ndarray, R: np.ndarray) -> bool:
    d = b - a
    L2 = float(d @ d)
    if L2 == 0.0:
        return bool(np.all(np.hypot(*(a - C).T) >= R))
    s = np.clip(((C - a) @ d) / L2, 0.0, 1.0)
    P = a + s[:, None] * d
    return bool(np.all(np.hypot(*(P - C).T) >= R))


def _dijkstra(free: np.ndarray, s: tuple[int, int], g: tuple[int, int]) -> list[tuple[int, int]] | None:
    nx, ny = free.shape
    dist = np.full(free.shape, np.inf)
    prev = -np.ones(free.shape + (2,), dtype=int)
    dist[s] = 0.0
    heap = [(0.0, s)]
    steps = [(dx, dy, math.hypot(dx, dy)) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy]
    while heap:
        d, (i, j) = heapq.heappop(heap)
        if (i, j) == g:
            break
        if d > dist[i, j]:
            continue
        for dx, dy, w in steps:
            a, b = i + dx, j + dy
            if 0 <= a < nx and 0 <= b < ny and free[a, b] and d + w < dist[a, b]:
                dist[a, b] = d + w
                prev[a, b] = (i, j)
                heapq.heappush(heap, (d + w, (a, b)))
    if not np.isfinite(dist[g]):
        return None
    path = [g]
    while path[-1] != s:
        path.append(tuple(prev[path[-1]]))
    return path[::-1]


def _flood(free: np.ndarray, s: tuple[int, int]) -> np.ndarray:
    """Cells 8-connected to ``s`` through free cells (vectorised dilation)."""
    reach = np.zeros_like(free)
    reach[s] = True
    while True:
        grown = reach.copy()
        grown[1:] |= reach[:-1]
        grown[:-1] |= reach[1:]
        g2 = grown.copy()
        g2[:, 1:] |= grown[:, :-1]
        g2[:, :-1] |= grown[:, 1:]
        g2 &= free
        if (g2 == reach).all():
            return reach
        reach = g2


def free_space_path(
    start: Sequence[float],
    goal: Sequence[float],
    centres: np.ndarray,
    radii: np.ndarray,
    *,
    guess_factor: float = 1.02,
    max_cells: int = 320,
) -> FreeSpacePath:
    """Shortest way from ``start`` to ``goal`` (x, y in m) outside circles ``centres`` (M x 2)
    of ``radii`` (M,; already inflated by the robot's radius and margin).

    Two grids over a box that contains every circle with room around it: a *generous* one
    (a cell is blocked only if it lies entirely inside one circle), which over-approximates
    the free space, so when start and goal are not connected in it they are not connected at
    all (``blocked``); and a *strict* one (cells within ``guess_factor`` times a radius, plus
    half a cell diagonal, are blocked) whose shortest path, shortened by line-of-sight
    shortcuts, is the returned polyline.
    """
    a, b = np.asarray(start, float)[:2], np.asarray(goal, float)[:2]
    C = np.asarray(centres, float).reshape(-1, 2)
    R = np.asarray(radii, float).reshape(-1)
    if C.shape[0] == 0 or _segment_clear(a, b, C, R * guess_factor):
        return FreeSpacePath(np.array([a, b]), float(np.hypot(*(b - a))), False)
    pts = np.vstack([a, b, C - R[:, None], C + R[:, None]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = float((hi - lo).max())
    cell = max(span / (max_cells - 8), 1e-6)
    lo, hi = lo - 4 * cell, hi + 4 * cell
    nx, ny = (int(math.ceil(v)) + 1 for v in (hi - lo) / cell)
    xs, ys = lo[0] + cell * np.arange(nx), lo[1] + cell * np.arange(ny)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    half = cell * math.sqrt(0.5)
    generous = np.ones((nx, ny), bool)
    strict = np.ones((nx, ny), bool)
    for (cx, cy), r in zip(C, R):
        d = np.hypot(X - cx, Y - cy)
        generous &= d + half > r
        strict &= d - half >= r * guess_factor
    cell_of = lambda p: (int(round((p[0] - lo[0]) / cell)), int(round((p[1] - lo[1]) / cell)))  # noqa: E731
    s, g = cell_of(a), cell_of(b)
    for grid in (generous, strict):
        grid[s] = grid[g] = True
    reach = _flood(generous, s)
    if not reach[g]:
        # The circles touching the start's region form the barrier.
        rim = reach.copy()
        rim[1:] |= reach[:-1]
        rim[:-1] |= reach[1:]
        rim[:, 1:] |= rim[:, :-1].copy()
        rim[:, :-1] |= rim[:, 1:].copy()
        rim &= ~reach
        barrier = tuple(j for j, ((cx, cy), r) in enumerate(zip(C, R)) if np.any(rim & (np.hypot(X - cx, Y - cy) <= r + 2 * cell)))
        return FreeSpacePath(None, math.inf, True, barrier)
    narrow = False
    cells = _dijkstra(strict, s, g)
    if cells is None:
        narrow = True
        cells = _dijkstra(generous, s, g)
    poly = np.array([a] + [(xs[i], ys[j]) for i, j in cells[1:-1]] + [b])
    # String pulling: from each kept point jump to the farthest point still in sight.
    Rs = R * (1.0 if narrow else guess_factor) - (half if narrow else 0.0)
    out, i = [poly[0]], 0
    while i < len(poly) - 1:
        j = len(poly) - 1
        while j > i + 1 and not _segment_clear(poly[i], poly[j], C, Rs):
            j -= 1
        out.append(poly[j])
        i = j
    out = np.array(out)
    return FreeSpacePath(out, float(np.hypot(*np.diff(out, axis=0).T).sum()), False, (), narrow)
