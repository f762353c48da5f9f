"""Wheel torques and speeds against their limits, with the violations shaded and annotated."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ..params import Limits
from ..trajectory import Trajectory
from .style import (
    SMALL,
    draw_held,
    dt_text,
    hide_xticklabels,
    identical_groups,
    legend_right,
    median_step,
    set_wrapped_title,
    suptitle,
    wheels_label,
)

__all__ = ["draw_limit", "annotate_limit_check", "plot_wheels", "plot_wheel_signals", "draw_wheel_signals", "path_and_wheels_figure"]


def draw_limit(ax: Axes, limit: float, *, label: str | None = None, unit: str = "", color: str = "r") -> None:
    """The symmetric limit ``+-limit`` as red dashes (nothing for an infinite limit), labelled
    ``label`` or, by default, ``"limit +-<value> <unit>"`` in the legend."""
    if math.isfinite(limit):
        text = label if label is not None else f"limit ±{limit:g} {unit}".rstrip()
        for sgn in (1, -1):
            ax.axhline(sgn * limit, color=color, ls="--", lw=1, label=text if sgn > 0 else None)


def annotate_limit_check(ax: Axes, check, *, scale: float = 1.0, pad: float = 0.0) -> None:
    """Shade the violation intervals of ``check`` (a :class:`~omnictrl.limits.LimitCheck`), mark
    its worst sample (its value and ratio in the legend entry of the mark, outside the data),
    and state the count, worst and first time in the title.

    ``scale`` multiplies the values as drawn (e.g. 1 for N m); ``pad`` (s) widens each shaded
    interval to the right (a held sample covers ``[t_k, t_k + dt)``). The text is appended to
    the axes' title, so several checks can share one axes.
    """
    if check is None or not check.violated:
        return
    colour = "orange" if check.kind == "saturation" else "r"
    for a, b in check.intervals:
        ax.axvspan(a, b + pad, color=colour, alpha=0.15, lw=0)
    y = (check.worst_value if check.worst_value is not None and math.isfinite(check.worst_value) else check.limit) * scale
    what = "requested" if check.kind == "saturation" else "worst"
    # The value goes with the marker into the legend, beside the axes: a note boxed in the
    # axes hid the curves under it.
    ax.plot([check.t_worst], [y], marker="v" if y > 0 else "^", color="darkorange" if check.kind == "saturation" else "darkred", ms=7, ls="none", zorder=5,
            label=f"{what} {abs(y):.4g} {check.unit} = {check.ratio_text} the limit\n(wheel {check.wheel_worst}, t = {check.t_worst:.4g} s)")
    verb = "SATURATED" if check.kind == "saturation" else "OVER THE LIMIT"
    text = (
        f"{check.quantity} {verb}: {check.violations} of {check.samples} samples, worst {check.ratio_text} "
        f"(wheel {check.wheel_worst}) at t = {check.t_worst:.4g} s, first at {check.t_first:.4g} s"
    )
    old = ax.get_title()
    set_wrapped_title(ax, (old + "\n" if old else "") + text, fontsize=SMALL, color="darkred" if check.kind == "limit" else "darkorange")


def plot_wheels(traj: Trajectory, limits: Limits | None = None, *, title: str = "", report=None) -> tuple[Figure, list[Axes]]:
    """Wheel torques (held over each sample) and wheel speeds against time, with the limits.

    ``report`` (a :class:`~omnictrl.limits.LimitReport`, computed from ``traj`` and ``limits``
    when omitted) shades and annotates the violations."""
    if report is None and limits is not None:
        report = traj.limit_report(limits)
    return plot_wheel_signals(traj.t, traj.u, traj.omega, limits, title=title, hold=True, report=report)


def plot_wheel_signals(
    t: np.ndarray,
    tau: np.ndarray,
    omega: np.ndarray,
    limits: Limits | None = None,
    *,
    title: str = "",
    hold: bool = False,
    report=None,
) -> tuple[Figure, list[Axes]]:
    """Torques ``tau`` and wheel speeds ``omega`` against ``t``, limits as red dashes.

    With ``hold=True`` ``tau`` has one sample fewer than ``t`` and is drawn as a staircase
    (zero-order hold) up to ``t[-1]``; otherwise both are sampled at ``t``. ``report`` (a
    :class:`~omnictrl.limits.LimitReport`) shades and annotates the violations.
    """
    fig = Figure(figsize=(9, 5.5), layout="constrained")
    ax_t, ax_w = fig.subplots(2, 1, sharex=True)
    draw_wheel_signals(ax_t, ax_w, t, tau, omega, limits, hold=hold, report=report)
    suptitle(fig, (title + "\n" if title else "") + f"sampled every {dt_text(t)}", fontsize=10)
    return fig, [ax_t, ax_w]


def draw_wheel_signals(
    ax_t: Axes,
    ax_w: Axes,
    t: np.ndarray,
    tau: np.ndarray,
    omega: np.ndarray,
    limits: Limits | None,
    *,
    hold: bool = False,
    torque_violations: Sequence[tuple[float, float]] = (),
    speed_violations: Sequence[tuple[float, float]] = (),
    report=None,
    legend: bool = True,
) -> None:
    """Draw torques and wheel speeds into two given axes, with limits and shaded violations.

    Wheels whose signal is the same are drawn once. With ``report`` (a
    :class:`~omnictrl.limits.LimitReport`) the violations are shaded and the worst sample
    annotated with its value and ratio, count and first time; ``torque_violations`` and
    ``speed_violations`` are then ignored. The legends go beside the axes."""
    n = tau.shape[1]
    for g in identical_groups(tau):
        kw = dict(color=f"C{g[0]}", label=wheels_label(g, n), lw=1.5)
        if hold:
            draw_held(ax_t, t, tau[:, g[0]], **kw)
        else:
            ax_t.plot(t, tau[:, g[0]], **kw)
    for g in identical_groups(omega):
        ax_w.plot(t, omega[:, g[0]], color=f"C{g[0]}", label=wheels_label(g, n), lw=1.5)
    if limits is not None:
        draw_limit(ax_t, limits.tau_max, unit="N m")
        draw_limit(ax_w, limits.omega_max, unit="rad/s")
    if report is not None:
        pad = median_step(t) if hold else 0.0
        annotate_limit_check(ax_t, report.checks.get("torque"), pad=pad)
        annotate_limit_check(ax_t, report.checks.get("requested torque"), pad=pad)
        annotate_limit_check(ax_w, report.checks.get("wheel speed"))
    else:
        for a, b in torque_violations:
            ax_t.axvspan(a, b, color="r", alpha=0.12)
        for a, b in speed_violations:
            ax_w.axvspan(a, b, color="r", alpha=0.12)
    ax_t.set_ylabel("torque [N m]")
    ax_w.set_ylabel("wheel speed [rad/s]")
    ax_w.set_xlabel("t [s]")
    if ax_t.get_shared_x_axes().joined(ax_t, ax_w):
        hide_xticklabels(ax_t)
    for ax in (ax_t, ax_w):
        ax.grid(True, alpha=0.3)
        if legend:
            legend_right(ax)


def path_and_wheels_figure(rows: int = 2, figsize=(14, 6)):
    """A figure (size ``figsize`` in inches) of a path panel on the left beside ``rows`` panels on
    a shared time axis (torques first). Returns ``(fig, ax_path, ax_torque, *others)``."""
    fig = Figure(figsize=figsize, layout="constrained")
    gs = fig.add_gridspec(rows, 2, width_ratios=[1, 1.3])
    ax_p = fig.add_subplot(gs[:, 0])
    ax_t = fig.add_subplot(gs[0, 1])
    rest = [fig.add_subplot(gs[i, 1], sharex=ax_t) for i in range(1, rows)]
    return fig, ax_p, ax_t, *rest
