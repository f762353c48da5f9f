"""The figure comparing closed-loop runs of several controllers on one reference."""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .style import SMALL, draw_held, dt_text, floor_log, log_y, median_step, suptitle
from .wheels import draw_limit

__all__ = ["plot_comparison"]


def _log_view(ax: Axes, decades: float = 6.0) -> None:
    """Keep ``decades`` decades below the largest value drawn on a log y axis (round-off far
    below it is left out of view rather than stretching the axis)."""
    tops = [np.nanmax(ln.get_ydata()) for ln in ax.get_lines() if len(ln.get_ydata())]
    top = max((float(v) for v in tops if np.isfinite(v) and v > 0), default=0.0)
    if top > 0:
        lo, hi = ax.get_ylim()
        ax.set_ylim(max(lo, top * 10.0 ** -decades), hi)


#: Line styles of the compared controllers: told apart by their dashes, none wide enough to
#: hide another (the first, solid, a little wider and pale: curves that coincide show as
#: dashes over it).
_STYLES = (dict(ls="-", lw=1.8, alpha=0.6), dict(ls="--", lw=1.4), dict(ls="-.", lw=1.4), dict(ls=":", lw=1.8), dict(ls="-", lw=0.9))


def _limits_short(rep) -> str:
    if rep.ok and not rep.violations:
        return "limits ok"
    parts = [f"{c.quantity} {'saturated' if c.kind == 'saturation' else 'over'} in {c.violations} samples (worst {c.ratio_text})" for c in rep.violations]
    return "; ".join(parts)


def _label_comparison_axes(ax_p: Axes, ax_e: Axes, ax_h: Axes, ax_t: Axes, ax_w: Axes, shaded: dict) -> None:
    """Titles, labels with units, log scales and grids of :func:`plot_comparison`'s axes;
    ``shaded`` says whether any sample over the limit was shaded on ``ax_t`` / ``ax_w``."""
    ax_p.set_aspect("equal", adjustable="datalim")
    ax_p.set_xlabel("X [m]")
    ax_p.set_ylabel("Y [m]")
    ax_p.set_title("paths", fontsize=10)
    for ax in (ax_e, ax_h):
        log_y(ax)
        _log_view(ax)
    ax_e.set_ylabel("position error [mm]")
    ax_e.set_title("position error (log scale)", fontsize=10)
    ax_h.set_ylabel("|heading error| [deg]")
    ax_h.set_title("heading error (log scale)", fontsize=10)
    over = {ax: "shaded: over the limit, in the controller's colour" if shaded.get(ax) else "no sample over the limit" for ax in (ax_t, ax_w)}
    ax_t.set_ylabel("peak |torque| over the wheels [N m]")
    ax_t.set_title(f"torque ({over[ax_t]})", fontsize=10)
    ax_w.set_ylabel("peak |wheel speed| [rad/s]")
    ax_w.set_title(f"wheel speed at the plant's step ({over[ax_w]})", fontsize=10)
    ax_w.set_xlabel("t [s]")
    ax_e.set_xlabel("t [s]")
    ax_h.set_xlabel("t [s]")
    ax_t.set_xlabel("t [s]")
    for ax in (ax_p, ax_e, ax_h, ax_t, ax_w):
        ax.grid(True, alpha=0.3)


def _below_log_view(ax: Axes, line: Line2D, what: str, unit: str) -> str:
    """A series drawn on a log axis whose every value lies below the view (round-off of a
    quantity that stays zero, far below the others): drawn along the bottom edge instead,
    and named. Returns the phrase for its legend entry ("" when it is in view)."""
    y = np.asarray(line.get_ydata(), dtype=float)
    pos = y[np.isfinite(y) & (y > 0)]
    bottom = ax.get_ylim()[0]
    if pos.size and pos.max() >= bottom:
        return ""
    x = np.asarray(line.get_xdata(), dtype=float)
    ax.plot(x[[0, -1]], [0.012, 0.012], transform=ax.get_xaxis_transform(), clip_on=False, color=line.get_color(),
            ls=line.get_linestyle(), lw=line.get_linewidth(), alpha=line.get_alpha())
    line.remove()
    return f"{what} below the log axis throughout: " + (f"at most {pos.max():.2g} {unit} (drawn along its bottom edge)" if pos.size else "zero (drawn along its bottom edge)")


def plot_comparison(results: dict, *, title: str = "") -> tuple[Figure, list[Axes]]:
    """Closed-loop results by name: paths against the reference, position and heading errors
    over time (log scale), and each controller's peak torque and wheel speed over the wheels
    against the limits, with violations shaded; each controller keeps one colour and line
    style throughout. A series that lies wholly below a log axis (a quantity that stays at
    round-off) is drawn along its bottom edge and says so in the legend.

    Returns the axes path, position error, peak torque, heading error, peak wheel speed."""
    fig = Figure(figsize=(14, 11), layout="constrained")
    gs = fig.add_gridspec(3, 2)
    ax_p = fig.add_subplot(gs[0, 0])
    ax_e = fig.add_subplot(gs[0, 1])
    ax_h = fig.add_subplot(gs[1, 0], sharex=ax_e)
    ax_t = fig.add_subplot(gs[1, 1], sharex=ax_e)
    ax_w = fig.add_subplot(gs[2, :], sharex=ax_e)
    first = next(iter(results.values()))
    handles, labels = [], []
    (href,) = ax_p.plot(first.reference[:, 0], first.reference[:, 1], "k--", lw=0.9, zorder=5)
    handles.append(href)
    labels.append("reference")
    shaded = {ax_t: False, ax_w: False}
    logs = []
    for i, (name, res) in enumerate(results.items()):
        st = dict(color=f"C{i}", **_STYLES[i % len(_STYLES)])
        tr, fine, rep = res.trajectory, res.fine, res.limits_report
        (h,) = ax_p.plot(tr.x[:, 0], tr.x[:, 1], **st)
        (le,) = ax_e.plot(tr.t, floor_log(res.position_error * 1e3), **st)
        (lh,) = ax_h.plot(tr.t, floor_log(np.degrees(res.heading_error)), **st)
        logs.append((le, lh))
        draw_held(ax_t, tr.t, np.abs(tr.u).max(axis=1), **st)
        ax_w.plot(fine.t, np.abs(fine.omega).max(axis=1), **st)
        for c, ax, tt in ((rep.torque, ax_t, tr.t), (rep.speed, ax_w, fine.t)):
            for a, b in c.intervals:
                ax.axvspan(a, b + median_step(tt), color=f"C{i}", alpha=0.15, lw=0)
                shaded[ax] = True
        handles.append(h)
        labels.append(
            f"{name}, every {dt_text(tr.t)}: RMSE {res.position_rmse * 1e3:.3g} mm, heading RMSE {np.degrees(res.heading_rmse):.2g} deg; {_limits_short(rep)}"
        )
    draw_limit(ax_t, first.limits_tau, unit="N m")
    draw_limit(ax_w, first.limits_omega, unit="rad/s")
    limits = []
    for ax, what, value, unit in ((ax_t, "torque", first.limits_tau, "N m"), (ax_w, "wheel speed", first.limits_omega, "rad/s")):
        ax.set_ylim(bottom=0.0)
        lim = [ln for ln in ax.get_lines() if ln.get_label().startswith("limit")]
        if lim:
            limits.append((lim[0], f"±{value:g} {unit} on the {what}"))
    if limits:  # drawn alike: one entry
        handles.append(limits[0][0])
        labels.append(f"limit{'s' if len(limits) > 1 else ''} (red dashes): " + ", ".join(text for _, text in limits))
    _label_comparison_axes(ax_p, ax_e, ax_h, ax_t, ax_w, shaded)
    for i, (le, lh) in enumerate(logs):
        notes = [n for n in (_below_log_view(ax_e, le, "position error", "mm"), _below_log_view(ax_h, lh, "heading error", "deg")) if n]
        if notes:
            labels[i + 1] += "; " + "; ".join(notes)
    fig.legend(handles, labels, loc="outside lower center", ncols=1, fontsize=SMALL)
    suptitle(fig, "controller comparison" + (": " + title if title else ""), fontsize=11)
    return fig, [ax_p, ax_e, ax_t, ax_h, ax_w]
