"""A closed loop among obstacles: the path with the obstacles (moving ones where they were), and
the clearance over time against the margin asked for."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from ..params import RobotParams
from .style import legend_right, robot_text, suptitle

__all__ = ["plot_obstacle_run"]

#: Times at which a moving obstacle is drawn (as fractions of the run), faint to solid.
_SNAPSHOTS = (0.0, 0.25, 0.5, 0.75, 1.0)


def plot_obstacle_run(result, obstacles: Sequence, params: RobotParams, *, margin: float = 0.0, title: str = "") -> tuple[Figure, list[Axes]]:
    """A :class:`~omnictrl.closedloop.ClosedLoopResult` among ``obstacles``: the robot's path
    and the reference, each circle (a moving one at five times, faint to solid, with the robot
    where it was then) and each wall; below, the footprint's clearance to the nearest obstacle
    over time (mm) with the margin asked for and the collision line.

    Parameters
    ----------
    result : ClosedLoopResult
        A run with obstacles (its ``clearance`` is drawn; computed here if absent).
    obstacles : sequence of MovingObstacle, PathObstacle, Wall or Obstacle
    params : RobotParams
        For the footprint radius.
    margin : float
        The clearance the controller was asked to keep (m), drawn as a line.
    title : str, optional

    Returns
    -------
    (Figure, [Axes])
    """
    from ..errors import ConfigError
    from ..geometry import footprint_radius
    from ..obstacles import MovingObstacle, Wall, as_obstacle, clearance

    if not (hasattr(result, "fine") and hasattr(result, "trajectory")):
        raise ConfigError.field("result", type(result).__name__, "a ClosedLoopResult")
    if not isinstance(params, RobotParams):
        raise ConfigError.field("params", type(params).__name__, "a RobotParams")
    obs = [as_obstacle(o, f"obstacles[{i}]") for i, o in enumerate(obstacles)]
    fine = result.fine
    gap = result.clearance if getattr(result, "clearance", None) is not None else clearance(result, obs, params)
    fig = Figure(figsize=(10, 8.5), layout="constrained")
    ax, axc = fig.subplots(2, 1, height_ratios=(2.2, 1))
    x = np.asarray(fine.x)
    ax.plot(result.reference[:, 0], result.reference[:, 1], color="0.5", ls="--", lw=1, label="reference")
    h = float(np.median(np.diff(fine.t))) if len(fine.t) > 1 else 0.0
    ax.plot(x[:, 0], x[:, 1], color="C0", lw=1.5, label=f"robot (plant, {h * 1e3:.3g} ms steps)")
    rb = footprint_radius(params)
    t_end = float(fine.t[-1])
    pts = np.vstack([x[:, :2], result.reference[:, :2]])
    for i, o in enumerate(obs):
        if isinstance(o, Wall):
            continue
        moving = not (isinstance(o, MovingObstacle) and o.vx == 0.0 and o.vy == 0.0)
        for j, f in enumerate(_SNAPSHOTS if moving else (1.0,)):
            t = f * t_end
            c = o.centre(np.array([t]))[0]
            alpha = 0.25 + 0.6 * j / max(len(_SNAPSHOTS) - 1, 1) if moving else 0.8
            ax.add_patch(Circle(c, o.radius, color="C3", alpha=alpha, lw=0, label=(f"circles (moving: at {', '.join(f'{s * t_end:.3g}' for s in _SNAPSHOTS)} s)"
                                                                                    if i == 0 and j == 0 else None)))
            if moving:
                k = int(np.argmin(np.abs(fine.t - t)))
                ax.add_patch(Circle(x[k, :2], rb, fill=False, color="C0", alpha=alpha, lw=0.8, label="footprint then" if i == 0 and j == 0 else None))
            pts = np.vstack([pts, c + o.radius, c - o.radius])
    mid = pts.mean(axis=0)
    for o in obs:  # the view holds each wall's point nearest the motion
        if isinstance(o, Wall):
            nrm = np.array([o.nx, o.ny])
            pts = np.vstack([pts, mid - (nrm @ mid - o.offset) * nrm])
    lo, hi = pts.min(axis=0) - 0.3, pts.max(axis=0) + 0.3
    for i, o in enumerate([o for o in obs if isinstance(o, Wall)]):
        d = np.array([-o.ny, o.nx])
        p0 = np.array([o.nx, o.ny]) * o.offset
        span = float(np.hypot(*(hi - lo)))
        foot = p0 + (d @ (0.5 * (lo + hi) - p0)) * d  # the line's point nearest the view's centre
        s = np.linspace(-span, span, 201)
        line = foot + s[:, None] * d
        inside = np.all((line >= lo) & (line <= hi), axis=1)
        line = line[inside] if inside.any() else line
        ax.plot(line[:, 0], line[:, 1], color="k", lw=2.5, label="walls" if i == 0 else None)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.grid(alpha=0.3)
    legend_right(ax)
    axc.plot(fine.t, np.asarray(gap) * 1e3, color="C0", lw=1.2, label="footprint's clearance to the nearest obstacle")
    axc.axhline(margin * 1e3, color="C2", ls="--", lw=1, label=f"margin asked for, {margin * 1e3:g} mm")
    axc.axhline(0.0, color="darkred", lw=1, label="collision below")
    finite = np.asarray(gap)[np.isfinite(gap)]
    top = max(float(np.percentile(finite, 90)) * 1e3 if finite.size else 1.0, 3 * margin * 1e3, 10.0)
    bottom = min(float(finite.min()) * 1e3 if finite.size else 0.0, 0.0) - 0.1 * top
    axc.set_ylim(bottom, top)
    axc.set_xlabel("time [s]")
    axc.set_ylabel("clearance [mm]")
    axc.grid(alpha=0.3)
    legend_right(axc)
    cmin = float(finite.min()) if finite.size else float("inf")
    suptitle(fig, (title + "\n" if title else "") + f"least clearance {cmin * 1e3:.1f} mm (margin {margin * 1e3:g} mm); robot: {robot_text(params)}", fontsize=10)
    return fig, [ax, axc]
