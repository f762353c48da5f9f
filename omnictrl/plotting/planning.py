"""The figure of a plan: path among the obstacles, torques, wheel speeds and heading, with its check."""

from __future__ import annotations

import math

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from ..geometry import footprint_radius
from ..params import Limits, RobotParams
from ..trajectory import Trajectory
from .style import SMALL, ensure_span, hide_xticklabels, legend_below, legend_right, suptitle
from .trajectory import plot_xy
from .wheels import draw_wheel_signals, path_and_wheels_figure

__all__ = ["plot_plan"]


def plot_plan(result, params: RobotParams, *, limits: Limits | None = None, replay: Trajectory | None = None) -> tuple[Figure, list[Axes]]:
    """A :class:`~omnictrl.planning.PlanResult`: path among the obstacles (with their keep-out
    circles) and footprints, torques against their limits, wheel speeds and the heading phi(t);
    the fine replay on top (``replay``, or the one of the plan's own check), with the point of
    least clearance marked (red when it is short of the margin) and the check's figures and
    failures, if any, written in the title.

    Returns the axes path, torque, wheel speed, heading."""
    fig, ax_p, ax_t, ax_w, ax_phi = path_and_wheels_figure(rows=3, figsize=(14, 8))
    tr = result.trajectory
    pr = result.problem
    ver = getattr(result, "verification", None)
    if replay is None and ver is not None:
        replay = ver.replay
    rr = footprint_radius(params) if pr.robot_radius is None else pr.robot_radius
    for j, o in enumerate(pr.obstacles):
        ax_p.add_patch(Circle((o.x, o.y), o.radius, color="0.35", alpha=0.8, label="obstacle" if j == 0 else None))
        ax_p.add_patch(
            Circle((o.x, o.y), o.radius + rr + pr.margin, fill=False, ls=":", ec="0.35",
                   label=f"keep-out (+ robot {rr:.3g} m + margin {pr.margin:g} m)" if j == 0 else None)
        )
        if len(pr.obstacles) > 1:
            ax_p.annotate(f"{j}", (o.x, o.y), ha="center", va="center", fontsize=SMALL, color="w")
    plot_xy(tr.t, tr.x, params, ax=ax_p, label="plan (nodes)", n_poses=6, style=".-")
    if replay is not None:
        ax_p.plot(replay.x[:, 0], replay.x[:, 1], "C1--", lw=1, label="replay (fine RK4)")
    if ver is not None and ver.clearance_point is not None:
        short = ver.min_clearance < pr.margin
        ax_p.plot(*ver.clearance_point, "o", ms=8, mfc="none", mec="r" if short else "k", mew=1.5,
                  label=f"least clearance {ver.min_clearance:.3g} m at {ver.clearance_time:.3g} s" + (" < margin" if short else ""))
    for k, wp in enumerate(pr.waypoints):
        ax_p.plot(wp.x, wp.y, "k*", ms=10, label="waypoint" if k == 0 else None)
    ax_p.plot(*pr.start[:2], "go", label="start")
    ax_p.plot(*pr.goal[:2], "rx", ms=9, label="goal")
    legend_below(ax_p, ncols=2)
    ax_p.set_title(f"{pr.objective.value} plan: T = {result.T:.4g} s ({result.status.value})", fontsize=10)
    draw_wheel_signals(ax_t, ax_w, tr.t, tr.u, tr.omega, limits, hold=True, legend=False)
    if replay is not None and limits is not None and math.isfinite(limits.omega_max):
        over = np.abs(replay.omega) > limits.omega_max * (1 + (ver.limit_tol if ver is not None else 0.0))
        if over.any():
            k, i = np.nonzero(over)
            ax_w.plot(replay.t[k], replay.omega[k, i], "r.", ms=2, label="replay over the limit")
    ax_phi.plot(tr.t, tr.x[:, 2], ".-", color="C0", label="plan (nodes)")
    if replay is not None:
        ax_phi.plot(replay.t, replay.x[:, 2], "C1--", lw=1, label="replay (fine RK4)")
    if len(pr.goal) >= 3:
        ax_phi.axhline(pr.goal[2], color="r", ls=":", lw=1, label=f"goal heading {pr.goal[2]:.4g} rad")
    if pr.fixed_heading is not None:
        ax_phi.axhline(pr.fixed_heading, color="k", ls="-.", lw=1, label=f"fixed heading {pr.fixed_heading:.4g} rad")
    ensure_span(ax_phi, tr.x[:, 2], 0.1)
    ax_phi.set_ylabel("phi [rad]")
    ax_phi.set_xlabel("t [s]")
    ax_phi.grid(True, alpha=0.3)
    hide_xticklabels(ax_t, ax_w)
    for ax in (ax_t, ax_w, ax_phi):
        legend_right(ax)
    ax_t.set_title(f"torques held over each of the N = {pr.N} intervals", fontsize=10)
    head = f"{result.solver} / {result.method}, N = {pr.N}: {result.message}"
    colour = "k"
    if ver is not None:
        figures = ver.line()[len("replay: "):]
        check = "check passed" if ver.passed else "CHECK FAILED: " + "; ".join(ver.failures)
        head += "\n" + check + ("" if figures in result.message else f" ({figures})")
        colour = "k" if ver.passed else "r"
    suptitle(fig, head, fontsize=9, color=colour)
    return fig, [ax_p, ax_t, ax_w, ax_phi]
