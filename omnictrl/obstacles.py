"""Obstacles the NMPC keeps clear of: circles (static, moving at a constant velocity, or along a
predicted path) and walls (half-planes).

Each sample the NMPC predicts every obstacle at the nodes of its horizon
(:func:`snapshot`) and keeps the robot's footprint (its radius plus
``MPCOptions.obstacle_margin``, the *pad*) outside along each whole interval, softly: every row
has a slack ``s >= 0`` with an exact L1 penalty (``MPCOptions.obstacle_penalty``, per metre),
so a problem with a collision-free motion keeps its exact solution and one without stays
solvable, the slack saying by how much (about, in m) it gave way.

- The converged backend (IPOPT), for a circle of clearance radius ``R`` (radius + pad) and the
  segment between nodes ``p_k``, ``p_{k+1}`` of length ``L``, asks
  ``(|p - c|^2 - R^2 - L^2 / 4) / (2 R) + s >= 0`` at both ends: on a segment
  ``|p(s) - c|^2 >= min(ends) - L^2 / 4`` (the planner's corner rule), and the division by
  ``2 R`` makes the row about the clearance in metres near the circle. A wall's rows,
  ``n . p - b + s >= 0`` at both ends, are linear and exact on the segment.
- The real-time iteration (RTI) keeps the same clearance through half-planes
  (:func:`halfplanes`): for interval ``k`` and a circle, the relative motion
  ``r(s) = p(s) - c(s)`` is a segment when both move straight within the interval; with ``q``
  the point of the linearisation's segment nearest the circle's centre and ``n = q / |q|``,
  the rows ``n . (p_k - c_k) >= R`` and ``n . (p_{k+1} - c_{k+1}) >= R`` keep the whole new
  segment in a half-plane outside the circle (the circle is convex). Rows that are linear in
  the QP's step, and exact for walls. Each interval takes the rows of its
  ``MPCOptions.obstacle_nearest`` nearest obstacles (the sparsity stays fixed whatever the
  count); the step is then checked against all of them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import validation as V
from .errors import ConfigError

__all__ = [
    "FAR",
    "THROUGH",
    "OBSTACLE_STOPS",
    "MovingObstacle",
    "PathObstacle",
    "Wall",
    "ObstacleSnapshot",
    "as_obstacle",
    "as_obstacles",
    "obstacle_name",
    "verdict_message",
    "snapshot",
    "halfplanes",
    "clearance",
    "obstacle_records",
    "obstacles_from_records",
]

#: Where an unused obstacle slot sits (m): no motion of the robot comes near.
FAR = 1e4
#: How the NMPC's messages of a ``"stop"`` it decided for an obstacle begin (braking where no
#: motion was found that keeps clear, holding when blocked, a prediction that failed, following
#: a plan that runs into a moving obstacle by less than the margin).
OBSTACLE_STOPS = ("no motion found that keeps clear", "blocked by", "obstacle prediction failed", "the plan runs")
#: Below this distance (m) a segment is taken to pass through a circle's centre, and the
#: half-plane's normal is taken across the segment's direction instead.
THROUGH = 1e-9


def _finite(owner: str, f: str, value: Any, unit: str) -> float:
    v = V.real(f"{owner}.{f}", value, f"a finite number ({unit})")
    if not math.isfinite(v):
        raise ConfigError.field(f"{owner}.{f}", V.shown(value), f"a finite number ({unit})")
    return v


@dataclass(frozen=True)
class MovingObstacle:
    """A circle moving at a constant velocity (static with ``vx = vy = 0``).

    Parameters
    ----------
    x, y : float
        Centre at time ``t0`` (m, world frame).
    radius : float
        Radius (m), >= 0.
    vx, vy : float
        Velocity (m/s).
    t0 : float
        The time the centre is at ``(x, y)`` (s).
    """

    x: float
    y: float
    radius: float
    vx: float = 0.0
    vy: float = 0.0
    t0: float = 0.0

    def __post_init__(self) -> None:
        for f, unit in (("x", "m"), ("y", "m"), ("vx", "m/s"), ("vy", "m/s"), ("t0", "s")):
            object.__setattr__(self, f, _finite("MovingObstacle", f, getattr(self, f), unit))
        object.__setattr__(self, "radius", V.nonnegative("MovingObstacle.radius", self.radius, unit="m"))

    def centre(self, t: Any) -> np.ndarray:
        """Centres at the times ``t`` (s): shape (len(t), 2) (m)."""
        t = np.atleast_1d(np.asarray(t, dtype=float)) - self.t0
        return np.column_stack([self.x + self.vx * t, self.y + self.vy * t])


class PathObstacle:
    """A circle along a predicted path: a table of centres over time, or a function of time.

    Parameters
    ----------
    radius : float
        Radius (m), >= 0.
    path : callable or (times, xy)
        ``path(t)`` for an array of times (s) returns the centres, shape (len(t), 2) (m); or a
        table: increasing times (s), shape (T,), and centres (m), shape (T, 2), interpolated
        linearly and held before the first and after the last time.

    Notes
    -----
    A callable is asked each sample for the horizon's node times. If it raises or returns
    anything but finite centres of that shape, the NMPC does not raise: it brakes to rest and
    says why (status ``"stop"``), as for any fault inside a running loop.
    """

    def __init__(self, radius: float, path: Callable[[np.ndarray], Any] | tuple) -> None:
        self.radius = V.nonnegative("PathObstacle.radius", radius, unit="m")
        if callable(path):
            self._f, self.times, self.xy = path, None, None
            return
        if isinstance(path, (str, bytes)) or not isinstance(path, (tuple, list)) or len(path) != 2:
            raise ConfigError.field("PathObstacle.path", V.shown(path), "a callable t -> centres (len(t), 2), or a table (times, xy) (s, m)")
        times = V.vector("PathObstacle.path times", path[0], unit="s")
        if times.size > 1 and not np.all(np.diff(times) > 0):
            raise ConfigError.field("PathObstacle.path times", V.shown(path[0]), "strictly increasing times (s)")
        xy = V.vector("PathObstacle.path xy", path[1], 2 * times.size, unit="m").reshape(times.size, 2)
        self._f, self.times, self.xy = None, times, xy

    def centre(self, t: Any) -> np.ndarray:
        """Centres at the times ``t`` (s): shape (len(t), 2) (m).

        Raises
        ------
        ConfigError
            If the path's function raised or returned other than finite centres of that shape.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if self._f is None:
            return np.column_stack([np.interp(t, self.times, self.xy[:, 0]), np.interp(t, self.times, self.xy[:, 1])])
        try:
            c = np.asarray(self._f(t), dtype=float)
        except Exception as exc:  # a user's function: whatever it raised, one line naming it
            raise ConfigError.field("PathObstacle.path", f"raised {type(exc).__name__}: {exc}", "a callable t -> finite centres (len(t), 2) (m)") from None
        if c.shape != (t.size, 2) or not np.all(np.isfinite(c)):
            raise ConfigError.field("PathObstacle.path", f"returned shape {c.shape}" + ("" if c.shape != (t.size, 2) else ", not all finite"),
                                    f"finite centres of shape ({t.size}, 2) (m)")
        return c

    def __repr__(self) -> str:
        what = "a function of time" if self._f is not None else f"a table of {self.times.size} times, {self.times[0]:g} to {self.times[-1]:g} s"
        return f"PathObstacle(radius={self.radius:g} m, path={what})"


@dataclass(frozen=True)
class Wall:
    """A wall: the robot keeps to the half-plane ``nx X + ny Y >= offset`` (its footprint and
    the margin inside it). The normal is scaled to unit length.

    Parameters
    ----------
    nx, ny : float
        The wall's normal, pointing into the free side (not both zero).
    offset : float
        The wall's line is ``n . p = offset`` (m, with the unit normal).
    """

    nx: float
    ny: float
    offset: float

    def __post_init__(self) -> None:
        vals = [_finite("Wall", f, getattr(self, f), u) for f, u in (("nx", "normal"), ("ny", "normal"), ("offset", "m"))]
        norm = math.hypot(vals[0], vals[1])
        if not norm > 0:
            raise ConfigError.field("Wall.(nx, ny)", (vals[0], vals[1]), "a nonzero normal pointing into the free side")
        scaled = (vals[0] / norm, vals[1] / norm, vals[2] / norm)
        if not all(math.isfinite(v) for v in scaled):
            raise ConfigError.field("Wall.(nx, ny)", (vals[0], vals[1]), f"a normal long enough that the offset {vals[2]:g} over its length is finite")
        for f, v in zip(("nx", "ny", "offset"), scaled):
            object.__setattr__(self, f, v)

    @classmethod
    def through(cls, a: Sequence[float], b: Sequence[float]) -> Wall:
        """The wall along the line from point ``a`` to point ``b`` (m), free on its left."""
        a, b = V.vector("Wall.through a", a, 2, unit="m"), V.vector("Wall.through b", b, 2, unit="m")
        d = b - a
        if not np.hypot(*d) > 0:
            raise ConfigError.field("Wall.through", (a.tolist(), b.tolist()), "two distinct points (m)")
        n = np.array([-d[1], d[0]])
        return cls(float(n[0]), float(n[1]), float(n @ a))

    def gap(self, xy: np.ndarray) -> np.ndarray:
        """Signed distance (m) of the points ``xy`` (shape (T, 2)) from the wall's line, positive
        on the free side."""
        xy = np.asarray(xy, dtype=float)
        return xy[..., 0] * self.nx + xy[..., 1] * self.ny - self.offset


def as_obstacle(value: Any, name: str = "obstacle") -> MovingObstacle | PathObstacle | Wall:
    """A :class:`MovingObstacle`, :class:`PathObstacle` or :class:`Wall` as it is; a planner's
    ``Obstacle`` as a static circle; or a sequence ``(x, y, radius[, vx, vy])``."""
    if isinstance(value, (MovingObstacle, PathObstacle, Wall)):
        return value
    if all(hasattr(value, a) for a in ("x", "y", "radius")):
        return MovingObstacle(value.x, value.y, value.radius)
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)) or len(value) not in (3, 5):
        raise ConfigError.field(name, V.shown(value), "a MovingObstacle, PathObstacle, Wall, an Obstacle, or (x, y, radius[, vx, vy]) (m, m/s)")
    return MovingObstacle(*[float(v) if isinstance(v, (int, float, np.floating, np.integer)) else v for v in value])


@dataclass(frozen=True)
class ObstacleSnapshot:
    """Obstacles predicted at a row of times, the footprint's pad added (what the solvers use).

    Attributes
    ----------
    centres : numpy.ndarray, shape (n_times, Mc, 2)
        Each circle's centre at each time (m).
    radii : numpy.ndarray, shape (Mc,)
        Clearance radii: the circles' radii plus the pad (m).
    normals : numpy.ndarray, shape (Mw, 2)
        The walls' unit normals.
    offsets : numpy.ndarray, shape (Mw,)
        The walls' offsets plus the pad (m).
    index : tuple of int
        The position in the given sequence of each circle, then of each wall.
    turn : numpy.ndarray or None, shape (Mc,)
        RTI only: each circle's half-planes turned by this angle per interval (rad) around it
        (see :func:`halfplanes`); None: none.
    """

    centres: np.ndarray
    radii: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    index: tuple
    turn: np.ndarray | None = None

    @property
    def count(self) -> int:
        """Circles and walls."""
        return len(self.index)

    def is_static(self, j: int) -> bool:
        """Whether obstacle ``j`` (circles first) stays where it is over the snapshot's times."""
        if j >= self.radii.size:
            return True  # a wall
        c = self.centres[:, j]
        return bool(np.all(c == c[0]))

    def gaps(self, xy: np.ndarray) -> np.ndarray:
        """Gap (m) of the points ``xy`` (shape (n_times, 2), one per time) to each obstacle's
        pad: shape (n_times, count), circles first, negative inside."""
        xy = np.asarray(xy, dtype=float)
        circ = np.hypot(xy[:, None, 0] - self.centres[..., 0], xy[:, None, 1] - self.centres[..., 1]) - self.radii
        walls = xy @ self.normals.T - self.offsets
        return np.concatenate([circ, walls], axis=1)

    def slot_table(self, capacity: int) -> np.ndarray:
        """Per time and slot, the converged backend's row parameters ``[cx, cy, R, nx, ny, b,
        w]`` (shape (T, capacity, 7)): ``w = 1`` a circle, ``w = 0`` a wall; unused slots a wall
        at ``-FAR`` that no motion reaches."""
        T, mc = self.centres.shape[0], self.radii.size
        out = np.zeros((T, capacity, 7))
        out[:, :, 2] = 1.0
        out[:, :, 5] = -FAR
        out[:, :mc, :2] = self.centres
        out[:, :mc, 2] = self.radii
        out[:, :mc, 5] = 0.0
        out[:, :mc, 6] = 1.0
        out[:, mc : self.count, 3:5] = self.normals
        out[:, mc : self.count, 5] = self.offsets
        return out


def as_obstacles(obstacles: Any, name: str = "obstacles") -> list:
    """A list of obstacles (each through :func:`as_obstacle`) from a sequence of them; None: [].

    Raises
    ------
    ConfigError
        If ``obstacles`` is not a list or tuple (a string, a number, a dict), or an entry is
        not an obstacle.
    """
    if obstacles is None:
        return []
    if isinstance(obstacles, (str, bytes, dict)) or not isinstance(obstacles, Sequence):
        raise ConfigError.field(name, V.shown(obstacles), "a sequence of obstacles (MovingObstacle, PathObstacle, Wall, Obstacle or (x, y, radius[, vx, vy])), or None")
    return [as_obstacle(o, f"{name}[{i}]") for i, o in enumerate(obstacles)]


def obstacle_name(obstacle: Any, i: int) -> str:
    """How the NMPC's messages name obstacle ``i`` of the list set: ``obstacles[i] (a wall)`` or
    ``obstacles[i] (a circle of radius r m)``."""
    if isinstance(obstacle, Wall):
        return f"obstacles[{i}] (a wall)"
    return f"obstacles[{i}] (a circle of radius {getattr(obstacle, 'radius', float('nan')):g} m)"


def verdict_message(kind: str, name: str, a: float = 0.0, b: float = 0.0, when: float = 0.0, other: str = "", backend: str = "") -> str:
    """The words of the NMPC's judgement of a plan against the obstacles (one place, so that the
    Python NMPC and the exported C step say the same).

    Parameters
    ----------
    kind : str
        ``"margin"`` (the plan comes ``a`` m into ``name``'s margin in ``when`` s, clear of it by
        ``b`` m), ``"moving_out"`` (the robot ``a`` m inside the margin, ``b`` its gap to the
        obstacle itself), ``"brake"`` and ``"evade"`` (the plan runs ``a`` m into it in ``when``
        s; ``other`` would run into the robot standing), ``"hold"`` (at rest ``a`` m clear of its
        margin), ``"blocked_ref"`` (the reference inside its margin in ``when`` s),
        ``"blocked_held"`` (held ``a`` m short of the reference; ``backend``), ``"intrude"``
        (the plan runs ``a`` m into a moving obstacle, less than the margin, in ``when`` s).
    name : str
        :func:`obstacle_name` of the obstacle.
    """
    if kind == "margin":
        return f"the plan comes {a:.3g} m into the margin of {name} in {when:.3g} s, clear of it by {b:.3g} m"
    if kind == "moving_out":
        return f"{'in collision with' if b < 0 else 'inside the margin of'} {name} by {(-b if b < 0 else a):.3g} m: moving out"
    if kind in ("brake", "evade"):
        why = f"no motion found that keeps clear of {name}: the best plan runs {a:.3g} m into it in {when:.3g} s"
        return why + ("; braking to rest" if kind == "brake" else f"; standing would be run into by {other}: following the plan of least intrusion")
    if kind == "hold":
        return f"blocked by {name}: the plan found runs into it; holding still, clear of its margin by {a:.3g} m"
    if kind == "blocked_ref":
        w = "is inside its margin now" if when == 0 else f"runs into it in {when:.3g} s"
        return f"blocked by {name}: the reference {w} and no way around keeps the margin within the horizon; holding clear"
    if kind == "blocked_held":
        return f"blocked by {name}: held at its margin {a:.3g} m short of the reference, no way round found from here (backend {backend}); holding clear"
    if kind == "intrude":
        return f"the plan runs {a:.3g} m into {name} in {when:.3g} s (a moving obstacle; less than the margin): following it, the least intrusion found"
    raise ValueError(f"verdict_message: unknown kind {kind!r}")


def snapshot(obstacles: Sequence[Any], times: np.ndarray, pad: float) -> ObstacleSnapshot:
    """The obstacles (MovingObstacle, PathObstacle or Wall) at the ``times`` (s), each circle's
    radius and each wall's offset grown by ``pad`` (m).

    Raises
    ------
    ConfigError
        If a PathObstacle's function fails (see :meth:`PathObstacle.centre`).
    """
    times = np.atleast_1d(np.asarray(times, dtype=float))
    circles = [(i, o) for i, o in enumerate(obstacles) if not isinstance(o, Wall)]
    walls = [(i, o) for i, o in enumerate(obstacles) if isinstance(o, Wall)]
    centres = np.zeros((times.size, len(circles), 2))
    for j, (_, o) in enumerate(circles):
        centres[:, j] = o.centre(times)
    return ObstacleSnapshot(
        centres=centres,
        radii=np.array([o.radius + pad for _, o in circles]),
        normals=np.array([(w.nx, w.ny) for _, w in walls]).reshape(-1, 2),
        offsets=np.array([w.offset + pad for _, w in walls]),
        index=tuple(i for i, _ in circles + walls),
    )


def halfplanes(snap: ObstacleSnapshot, nodes: np.ndarray, rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The RTI's half-planes of each interval for its ``rows`` nearest obstacles (see the module
    notes), from the linearisation's node positions ``nodes`` (shape (N + 1, 2), m).

    Returns
    -------
    normals : numpy.ndarray, shape (N, rows, 2)
        Unit normals (zero in rows without an obstacle).
    b0, b1 : numpy.ndarray, shape (N, rows)
        The bounds ``n . p_k >= b0`` and ``n . p_{k+1} >= b1`` (m; ``-FAR`` in unused rows).
    which : numpy.ndarray of int, shape (N, rows)
        Each row's obstacle (the snapshot's order, circles first), -1 for unused rows.
    """
    P = np.asarray(nodes, dtype=float)
    N, mc, mw = P.shape[0] - 1, snap.radii.size, snap.offsets.size
    n_all = np.zeros((N, mc + mw, 2))
    b0_all, b1_all, gap = np.zeros((N, mc + mw)), np.zeros((N, mc + mw)), np.zeros((N, mc + mw))
    if mc:
        c0, c1 = snap.centres[:-1], snap.centres[1:]
        r0, r1 = P[:-1, None, :] - c0, P[1:, None, :] - c1
        d = r1 - r0
        dd = np.einsum("kjc,kjc->kj", d, d)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(dd > 0, np.clip(-np.einsum("kjc,kjc->kj", r0, d) / dd, 0.0, 1.0), 0.0)
        q = r0 + s[..., None] * d
        qn = np.hypot(q[..., 0], q[..., 1])
        # Through the centre: the normal across the segment (or any, for a point)
        dn = np.sqrt(dd)
        across = np.where((dn > 0)[..., None], np.stack([-d[..., 1], d[..., 0]], axis=-1) / np.maximum(dn, THROUGH)[..., None], [1.0, 0.0])
        n = np.where((qn > THROUGH)[..., None], q / np.maximum(qn, THROUGH)[..., None], across)
        if snap.turn is not None:
            # interval k's half-plane turned by k * turn round the circle: still tangent to it
            # (so still keeping clear), but sloping round it, so that a plan held head-on at
            # its margin can slide round (NMPC's escape from a stall)
            ang = np.arange(N)[:, None] * np.asarray(snap.turn, dtype=float)[None, :]
            cs, sn = np.cos(ang), np.sin(ang)
            n = np.stack([cs * n[..., 0] - sn * n[..., 1], sn * n[..., 0] + cs * n[..., 1]], axis=-1)
        n_all[:, :mc] = n
        b0_all[:, :mc] = np.einsum("kjc,kjc->kj", n, c0) + snap.radii
        b1_all[:, :mc] = np.einsum("kjc,kjc->kj", n, c1) + snap.radii
        gap[:, :mc] = qn - snap.radii
    if mw:
        n_all[:, mc:] = snap.normals
        b0_all[:, mc:] = b1_all[:, mc:] = snap.offsets
        g = P @ snap.normals.T - snap.offsets
        gap[:, mc:] = np.minimum(g[:-1], g[1:])
    M = mc + mw
    normals, b0, b1 = np.zeros((N, rows, 2)), np.full((N, rows), -FAR), np.full((N, rows), -FAR)
    which = np.full((N, rows), -1)
    if M == 0:
        return normals, b0, b1, which
    if M <= rows:
        pick = np.broadcast_to(np.arange(M), (N, M))
    else:
        pick = np.sort(np.argpartition(gap, rows - 1, axis=1)[:, :rows], axis=1)
    m = pick.shape[1]
    kk = np.arange(N)[:, None]
    normals[:, :m] = n_all[kk, pick]
    b0[:, :m], b1[:, :m], which[:, :m] = b0_all[kk, pick], b1_all[kk, pick], pick
    return normals, b0, b1, which


def clearance(trajectory: Any, obstacles: Sequence[Any], params: Any) -> np.ndarray:
    """The gap (m) between the robot's footprint and the nearest obstacle (a circle's edge or
    a wall's line) at each sample of ``trajectory`` (a Trajectory, or a ClosedLoopResult whose
    plant trajectory at its integration step is used): negative where they overlap; ``inf``
    without obstacles.

    Parameters
    ----------
    trajectory : Trajectory or ClosedLoopResult
    obstacles : sequence of MovingObstacle, PathObstacle, Wall, Obstacle or (x, y, radius[, vx, vy])
    params : RobotParams or OmniRobot
        For the footprint radius (:func:`omnictrl.geometry.footprint_radius`).
    """
    from .geometry import footprint_radius

    tr = getattr(trajectory, "fine", trajectory)
    if not (hasattr(tr, "t") and hasattr(tr, "x")):
        raise ConfigError.field("trajectory", type(trajectory).__name__, "a Trajectory or a ClosedLoopResult")
    p = getattr(params, "params", params)
    if not hasattr(p, "wheels"):
        raise ConfigError.field("params", type(params).__name__, "a RobotParams or OmniRobot")
    obs = [as_obstacle(o, f"obstacles[{i}]") for i, o in enumerate(obstacles)]
    t, x = np.asarray(tr.t, dtype=float), np.asarray(tr.x, dtype=float)
    if not obs:
        return np.full(t.shape, np.inf)
    return snapshot(obs, t, footprint_radius(p)).gaps(x[:, :2]).min(axis=1)


def obstacle_records(obstacles: Sequence[Any], times: np.ndarray | None = None) -> list[dict]:
    """The obstacles as JSON-ready dicts (for saved results): a circle's centre, radius and
    velocity, a wall's normal and offset, a path's table; a path given by a function is kept as
    its table at ``times`` (s), or left out without them or where it fails."""
    out = []
    for o in (as_obstacle(v, f"obstacles[{i}]") for i, v in enumerate(obstacles)):
        if isinstance(o, Wall):
            out.append({"kind": "wall", "nx": o.nx, "ny": o.ny, "offset": o.offset})
        elif isinstance(o, MovingObstacle):
            out.append({"kind": "circle", "x": o.x, "y": o.y, "radius": o.radius, "vx": o.vx, "vy": o.vy, "t0": o.t0})
        elif o.times is not None or times is not None:
            tt = o.times if o.times is not None else np.asarray(times, dtype=float)
            try:
                xy = o.centre(tt)
            except ConfigError:
                continue  # a function that fails at these times: left out (nothing to save)
            out.append({"kind": "path", "radius": o.radius, "times": tt.tolist(), "xy": xy.tolist()})
    return out


def obstacles_from_records(records: Sequence[dict]) -> list:
    """The obstacles of :func:`obstacle_records`.

    Raises
    ------
    ConfigError
        A record of another kind or with missing or bad fields.
    """
    out = []
    for i, r in enumerate(records):
        kind = r.get("kind") if isinstance(r, dict) else None
        try:
            if kind == "wall":
                out.append(Wall(r["nx"], r["ny"], r["offset"]))
            elif kind == "circle":
                out.append(MovingObstacle(r["x"], r["y"], r["radius"], r["vx"], r["vy"], r["t0"]))
            elif kind == "path":
                out.append(PathObstacle(r["radius"], (np.asarray(r["times"], dtype=float), np.asarray(r["xy"], dtype=float))))
            else:
                raise ConfigError.field(f"obstacles[{i}].kind", V.shown(kind), "'circle', 'wall' or 'path'")
        except KeyError as exc:
            raise ConfigError.field(f"obstacles[{i}]", f"no {exc.args[0]!r}", "the fields of its kind (see obstacle_records)") from None
    return out
