"""Figures of inverse dynamics: a reference's feasibility, and the open-loop replay of its torques."""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ..params import RobotParams
from .style import (
    draw_held,
    dt_text,
    floor_log,
    hide_xticklabels,
    identical_groups,
    legend_below,
    legend_right,
    log_y,
    robot_text,
    suptitle,
    wheels_label,
)
from .trajectory import plot_states, plot_xy
from .wheels import draw_wheel_signals, path_and_wheels_figure

__all__ = ["plot_feasibility", "plot_replay"]


def plot_feasibility(report, params: RobotParams) -> tuple[Figure, list[Axes]]:
    """A :class:`~omnictrl.inverse.FeasibilityReport`: path, torques and wheel speeds with limits."""
    fig, ax_p, ax_t, ax_w = path_and_wheels_figure()
    plot_xy(report.t, report.x, params, ax=ax_p, label=report.name)
    ax_p.set_title(f"reference path: {report.name} (footprints with their time)", fontsize=10)
    draw_wheel_signals(ax_t, ax_w, report.t, report.tau, report.omega, report.limits, report=report.limit_report)
    if not ax_t.get_title():
        ax_t.set_title("inverse-dynamics torques", fontsize=10)
    caption = f"inverse dynamics of the reference, sampled every {dt_text(report.t)} over {report.t[-1] - report.t[0]:.4g} s; robot: {robot_text(params)}"
    suptitle(fig, report.verdict + "\n" + caption, fontsize=10, color="k" if report.feasible else "darkred")
    return fig, [ax_p, ax_t, ax_w]


def plot_replay(replay, *, title: str = "") -> tuple[Figure, list[Axes]]:
    """A :class:`~omnictrl.inverse.ReplayResult`: X, Y, phi of the replay against the
    reference, its position and heading deviation from it (log scale), the applied (and
    requested) torques and the wheel speeds with their limits and violations; the title says
    whether the torques were saturated.

    Returns the axes X, Y, phi, position deviation, torque, wheel speed, heading deviation."""
    tr = replay.trajectory
    fig = Figure(figsize=(14, 9), layout="constrained")
    gs = fig.add_gridspec(1, 2)
    left, right = gs[0].subgridspec(3, 1), gs[1].subgridspec(4, 1)  # three panels beside four
    ax_s = [fig.add_subplot(left[i]) for i in range(3)]
    ax_d, ax_hd, ax_t, ax_w = (fig.add_subplot(right[i], sharex=ax_s[0]) for i in range(4))
    for ax in ax_s[1:]:
        ax.sharex(ax_s[0])
    plot_states(tr, axes=ax_s, label=f"replay ({'saturated' if replay.saturated else 'unsaturated'})", lw=2.5, alpha=0.6)
    for ax, i in zip(ax_s, range(3)):
        ax.plot(tr.t, replay.reference[:, i], "k--", lw=1, label="reference")
    legend_below(ax_s[2], *ax_s[0].get_legend_handles_labels())
    ax_s[0].set_title("replayed motion and the reference", fontsize=10)
    pe, he = replay.position_deviation, replay.heading_deviation
    ax_d.plot(tr.t, floor_log(pe), color="C0", label=f"max {pe.max():.3g} m")
    ax_d.set_ylabel("position deviation [m]")
    ax_d.set_title("deviation of the replay from the reference", fontsize=10)
    ax_hd.plot(tr.t, floor_log(he), color="C1", label=f"max {np.abs(he).max():.3g} rad")
    ax_hd.set_ylabel("|heading deviation| [rad]")
    for ax in (ax_d, ax_hd):
        log_y(ax)
        ax.grid(True, alpha=0.3)
        legend_right(ax)
    clipped = replay.limits_report.checks.get("requested torque")
    if replay.saturated and clipped is not None and clipped.violated:
        n = tr.n_wheels
        for g in identical_groups(replay.requested):
            draw_held(ax_t, tr.t, replay.requested[:, g[0]], color=f"C{g[0]}", lw=0.9, ls=":", label=f"requested, {wheels_label(g, n)}")
    draw_wheel_signals(ax_t, ax_w, tr.t, tr.u, tr.omega, replay.limits, hold=True, report=replay.limits_report)
    ax_t.set_ylabel("applied torque [N m]")
    hide_xticklabels(ax_d, ax_hd, ax_t)
    mode = "torques SATURATED at the limit" if replay.saturated else "torques UNSATURATED (applied beyond the limit as requested)"
    head = (title + ": " if title else "") + f"open-loop replay of the feed-forward torques, {mode}; max deviation from the reference {pe.max():.3g} m"
    suptitle(fig, head + f"\nRK4 at {dt_text(tr.t)}, midpoint-held torques, over {tr.t[-1]:.4g} s", fontsize=10)
    return fig, [*ax_s, ax_d, ax_t, ax_w, ax_hd]
