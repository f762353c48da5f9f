"""The figure of a closed-loop run: path coloured by the error, a zoom on the largest error, errors,
torques and wheel speeds, and the controller's time per sample.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter

from ..errors import ConfigError
from ..params import RobotParams
from .style import draw_held, dt_text, hide_xticklabels, identical_groups, legend_below, legend_right, median_step, suptitle, wheels_label
from .trajectory import plot_xy
from .wheels import annotate_limit_check, draw_limit

__all__ = ["run_conditions", "plot_closed_loop"]


def run_conditions(model: RobotParams, plant: RobotParams, disturbances=None) -> str:
    """The conditions of a closed-loop run in one phrase, for a figure's title: the plant's
    mismatch against the controller's ``model``, its wheel friction and, with
    ``disturbances`` (a :class:`~omnictrl.closedloop.Disturbances`), the measurement noise,
    the input delay and whether the plant clips the torques."""
    rm, ri, rj = plant.m / model.m, plant.Iz / model.Iz, plant.J / model.J
    parts = [f"plant mass and Iz x{rm:.3g}" if abs(rm - ri) <= 1e-12 * rm else f"plant mass x{rm:.3g}, Iz x{ri:.3g}"]
    if abs(rj - 1.0) > 1e-12:
        parts.append(f"J x{rj:.3g}")
    parts.append(f"wheel friction {plant.friction:g} N m s/rad" + (f" + Coulomb {plant.coulomb:g} N m" if plant.coulomb else "")
                 + (f", yaw damping {plant.yaw_damping:g} N m s/rad" if plant.yaw_damping else ""))
    if disturbances is not None:
        sd = disturbances.std()
        parts.append(f"noise std {sd[0] * 1e3:g} mm, {sd[2] * 1e3:g} mrad (seed {disturbances.seed})" if sd.any() else "no noise")
        parts.append("one-sample input delay" if disturbances.input_delay else "no input delay")
        parts.append(f"torques clipped at {plant.limits.tau_max:g} N m" if disturbances.saturate else "torques NOT clipped")
    return ", ".join(parts)


def _error_path(ax: Axes, xy: np.ndarray, err_mm: np.ndarray, *, cmap: str = "viridis") -> LineCollection:
    seg = np.stack([xy[:-1], xy[1:]], axis=1)
    lc = LineCollection(seg, cmap=cmap, lw=2.5)
    lc.set_array(0.5 * (err_mm[:-1] + err_mm[1:]))
    ax.add_collection(lc)
    ax.update_datalim(xy)
    ax.autoscale_view()
    return lc


def _closed_loop_path(fig: Figure, ax_p: Axes, result, params: RobotParams, pe_mm: np.ndarray, scaled: np.ndarray) -> None:
    """The robot's path coloured by its error (mm), the reference thin on top, footprints;
    the colour scale spans the ``scaled`` states (a larger error elsewhere takes the top
    colour: the bar's arrow)."""
    tr, ref = result.trajectory, result.reference
    lc = _error_path(ax_p, tr.x[:, :2], pe_mm)
    top = float(pe_mm[scaled].max())
    over = bool(np.any(np.asarray(lc.get_array()) > top * (1 + 1e-12)))
    if over:
        lc.set_clim(float(pe_mm[scaled].min()), top)
    ax_p.plot(ref[:, 0], ref[:, 1], "k--", lw=0.8, label="reference")
    plot_xy(tr.t, tr.x, params, ax=ax_p, n_poses=5, style=None)
    fig.colorbar(lc, ax=ax_p, label="position error [mm]", shrink=0.8, extend="max" if over else "neither")
    ax_p.add_line(Line2D([], [], color=lc.cmap(0.6), lw=2.5, label="robot (colour: position error)"))
    legend_below(ax_p, ncols=2)
    ax_p.set_title("path (footprints with their time)", fontsize=10)


def _closed_loop_zoom(ax_z: Axes, result, pe_mm: np.ndarray, scaled: np.ndarray) -> None:
    """Reference and robot about the reference point of the largest error of the ``scaled``
    states (mm, or m when the error is large)."""
    tr, ref = result.trajectory, result.reference
    k = int(np.flatnonzero(scaled)[np.argmax(pe_mm[scaled])])
    span = max(3.0 * float(pe_mm[k]), 1e-3) * 1e-3  # m
    zs, zu = (1e3, "mm") if span < 0.5 else (1.0, "m")
    c = ref[k, :2]
    near = np.flatnonzero(np.hypot(*(tr.x[:, :2] - c).T) < 2 * span)
    near = near if near.size > 1 else np.arange(max(k - 1, 0), min(k + 2, tr.t.size))
    lo, hi = max(int(near.min()) - 1, 0), min(int(near.max()) + 2, tr.t.size)
    ax_z.plot((ref[lo:hi, 0] - c[0]) * zs, (ref[lo:hi, 1] - c[1]) * zs, "k--", lw=1, label="reference")
    ax_z.plot((tr.x[lo:hi, 0] - c[0]) * zs, (tr.x[lo:hi, 1] - c[1]) * zs, "-", color="C0", lw=1.5, label="robot")
    ax_z.plot([0, (tr.x[k, 0] - c[0]) * zs], [0, (tr.x[k, 1] - c[1]) * zs], "r-", marker="o", ms=3, lw=1.2, label=f"largest error {pe_mm[k]:.3g} mm")
    ax_z.set_xlim(-span * zs, span * zs)
    ax_z.set_ylim(-span * zs, span * zs)
    ax_z.set_aspect("equal", adjustable="box")
    ax_z.set_xlabel(f"X {'-' if c[0] >= 0 else '+'} {abs(c[0]):.4g} m [{zu}]")
    ax_z.set_ylabel(f"Y {'-' if c[1] >= 0 else '+'} {abs(c[1]):.4g} m [{zu}]")
    ax_z.xaxis.set_major_locator(MaxNLocator(4))
    ax_z.yaxis.set_major_locator(MaxNLocator(4))
    ax_z.grid(True, alpha=0.3)
    ax_z.set_title(f"zoom at the largest error, t = {tr.t[k]:.4g} s", fontsize=10)
    legend_right(ax_z)


def _view_of(ax: Axes, series: Sequence[np.ndarray], scaled: np.ndarray, t: np.ndarray, unit: str, excluded: str) -> None:
    """The y view of ``ax`` set by the ``scaled`` samples of ``series`` (and zero), with the
    margins of matplotlib's autoscale; the other samples are marked: at their value in the
    view, on the edge (and counted in the legend) when the view clips them."""
    if scaled.all():
        return
    ys = [np.asarray(y, dtype=float) for y in series]
    inside = np.concatenate([y[scaled] for y in ys] + [[0.0]])
    lo, hi = float(np.nanmin(inside)), float(np.nanmax(inside))
    pad = 0.05 * (hi - lo) if hi > lo else max(abs(hi), 1e-12)
    lo, hi = lo - pad, hi + pad
    y0 = ys[0]  # the excluded samples are marked on the first series
    out = ~scaled & np.any([(y < lo) | (y > hi) for y in ys], axis=0)
    shown = ~scaled & ~out
    if shown.any():
        ax.plot(t[shown], y0[shown], "x", color="0.35", ms=5, ls="none", label=f"{excluded} (not in the scales)")
    if out.any():
        worst = np.flatnonzero(out)[np.argmax(np.abs(y0[out]))]
        n = int(out.sum())
        label = f"{excluded}, clipped: " + (f"{n}, the largest " if n > 1 else "") + f"{y0[worst]:.3g} {unit} at {t[worst]:.4g} s"
        for edge, marker, sel in ((0.985, "^", out & (np.max(ys, axis=0) > hi)), (0.015, "v", out & (np.min(ys, axis=0) < lo))):
            if sel.any():
                ax.plot(t[sel], np.full(int(sel.sum()), edge), marker, color="0.35", ms=6, ls="none", transform=ax.get_xaxis_transform(), clip_on=False, label=label)
                label = None
    ax.set_ylim(lo, hi)


def _closed_loop_errors(ax_e: Axes, ax_he: Axes, result, pe_mm: np.ndarray, scaled: np.ndarray, excluded: str, plant_error: np.ndarray | None) -> None:
    """Position error and its X, Y components (mm); heading error (deg): one unit per axis.
    The ``scaled`` samples set the views; ``plant_error`` (mm, the plant's own error at the
    sample times) is drawn too, when the trajectory holds what was measured."""
    tr, ref = result.trajectory, result.reference
    measured = plant_error is not None
    ax_e.plot(tr.t, pe_mm, color="k", lw=1.5, label="|error| as measured" if measured else "|error|")
    ex, ey = (tr.x[:, 0] - ref[:, 0]) * 1e3, (tr.x[:, 1] - ref[:, 1]) * 1e3
    ax_e.plot(tr.t, ex, color="C0", lw=1, label="X - X_ref" + (" as measured" if measured else ""))
    ax_e.plot(tr.t, ey, color="C1", lw=1, label="Y - Y_ref" + (" as measured" if measured else ""))
    series = [pe_mm, ex, ey]
    if measured:
        ax_e.plot(tr.t, plant_error, color="C4", lw=1.8, label="plant at the sample times (tracking error)")
        series.append(np.where(np.isfinite(plant_error), plant_error, 0.0))
    ax_e.set_ylabel("position error [mm]")
    ax_e.set_title("tracking errors", fontsize=10)
    he = np.degrees(result.heading_error)
    ax_he.plot(tr.t, he, color="C2", lw=1, label="phi - phi_ref" + (" as measured" if measured else ""))
    ax_he.set_ylabel("heading error [deg]")
    for ax in (ax_e, ax_he):
        ax.axhline(0.0, color="0.5", lw=0.6)
    _view_of(ax_e, series, scaled, tr.t, "mm", excluded)
    _view_of(ax_he, [he], scaled, tr.t, "deg", excluded)
    # Samples whose estimate could not be used (the wheels were braked on the encoders).
    fault = np.array([s == "fault" for s in result.status], dtype=bool)
    if fault.any():
        dt = float(tr.t[1] - tr.t[0])
        edges = np.flatnonzero(np.diff(np.concatenate([[0], fault.astype(int), [0]])))
        for j, (a, b) in enumerate(zip(edges[::2], edges[1::2])):
            ax_e.axvspan(tr.t[a], tr.t[a] + (b - a) * dt, color="red", alpha=0.15, lw=0,
                         label=f"fault ({int(fault.sum())} samples): braking" if j == 0 else None)


def _closed_loop_limits(ax_t: Axes, ax_w: Axes, result, rep) -> None:
    """Applied torques and wheel speeds (at the plant's step), limits drawn, violations shaded."""
    tr = result.trajectory
    n = tr.n_wheels
    for g in identical_groups(tr.u):
        draw_held(ax_t, tr.t, tr.u[:, g[0]], color=f"C{g[0]}", lw=1, label=wheels_label(g, n))
    draw_limit(ax_t, result.limits_tau, unit="N m")
    pad = median_step(tr.t)
    annotate_limit_check(ax_t, rep.checks.get("torque"), pad=pad)
    annotate_limit_check(ax_t, rep.checks.get("requested torque"), pad=pad)
    ax_t.set_ylabel("applied torque [N m]")
    fine = result.fine
    for g in identical_groups(fine.omega):
        ax_w.plot(fine.t, fine.omega[:, g[0]], color=f"C{g[0]}", lw=1, label=wheels_label(g, n))
    draw_limit(ax_w, result.limits_omega, unit="rad/s")
    annotate_limit_check(ax_w, rep.checks.get("wheel speed"), pad=median_step(fine.t))
    ax_w.set_ylabel("wheel speed [rad/s]")
    ax_w.set_xlabel("t [s]")


def _closed_loop_time_histogram(ax_h: Axes, result) -> None:
    """The controller's time per sample (ms), with its median, p95 and maximum."""
    st = result.solve_times * 1e3
    pos = st[st > 0]
    if pos.size and pos.max() > 20 * pos.min():
        bins = np.geomspace(pos.min(), pos.max(), 40)
        ax_h.set_xscale("log")
        # Plain numbers at 1, 2, 5 x 10^k over up to two decades, at the decades beyond; no
        # minor labels (matplotlib labels them on a short log range: they ran together).
        decades = math.log10(pos.max() / pos.min())
        ax_h.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0) if decades <= 2.0 else (1.0,), numticks=12))
        ax_h.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax_h.xaxis.set_minor_locator(LogLocator(subs="auto", numticks=12))
        ax_h.xaxis.set_minor_formatter(NullFormatter())
    else:
        bins = 40
        # Measured times vary from run to run; a few ticks keep their labels apart at any range.
        ax_h.xaxis.set_major_locator(MaxNLocator(nbins=4))
    ax_h.hist(pos if pos.size else st, bins=bins, color="C2")
    for q, ls in ((50, "-"), (95, "--")):
        ax_h.axvline(np.percentile(st, q), color="k", ls=ls, lw=1, label=f"p{q} {np.percentile(st, q):.3g} ms")
    ax_h.axvline(st.max(), color="r", ls=":", lw=1, label=f"max {st.max():.3g} ms")
    ax_h.set_xlabel("controller time per sample [ms]")
    ax_h.set_ylabel("number of samples [-]")
    ax_h.grid(True, alpha=0.3)
    legend_right(ax_h)


def plot_closed_loop(
    result,
    params: RobotParams,
    *,
    title: str = "",
    scaled: np.ndarray | None = None,
    excluded: str = "samples",
    metrics: str | None = None,
    plant_error: np.ndarray | None = None,
) -> tuple[Figure, list[Axes]]:
    """A :class:`~omnictrl.closedloop.ClosedLoopResult`: the path coloured by the position
    error against the reference, a zoom on the largest error, position error (and its X, Y
    components, mm) and heading error (deg) over time, applied torques and wheel speeds (at
    the plant's step) with their limits and violations shaded and annotated, and a histogram
    of the controller's time per sample. Samples whose estimate could not be used (status
    ``"fault"``: the loop braked) are shaded red on the error panel and counted in the title.

    Parameters
    ----------
    scaled : array of bool, shape (K+1,), optional
        The states that set the scales: the error axes, the colour of the path and the zoom
        (default all). The others (a held or stale measurement, whose error the plant never
        had) are drawn as marks, ``excluded`` naming them, on the edge when the view clips
        them, and counted in the legend.
    metrics : str, optional
        The title's phrase of the error figures (default "position RMSE ..., max ...").
    plant_error : array, shape (K+1,), optional
        The plant's own position error at the states (m, NaN where not known), when the
        trajectory holds what was measured rather than the plant's state (a real-time run):
        drawn as the tracking error, the trajectory's error labelled "as measured".

    Returns the axes path, position error, torque, time histogram, zoom, wheel speed, heading
    error."""
    fig = Figure(figsize=(14, 11), layout="constrained")
    gs = fig.add_gridspec(4, 2, width_ratios=[1, 1.25])
    # The path, the zoom and the histogram in grids of their own: their legends and the
    # colour bar then need no common margins.
    ax_p = fig.add_subplot(gs[:2, 0].subgridspec(1, 1)[0])
    gl = gs[2:, 0].subgridspec(2, 1)
    ax_z = fig.add_subplot(gl[0])
    ax_h = fig.add_subplot(gl[1])
    ax_e = fig.add_subplot(gs[0, 1])
    ax_he = fig.add_subplot(gs[1, 1], sharex=ax_e)
    ax_t = fig.add_subplot(gs[2, 1], sharex=ax_e)
    ax_w = fig.add_subplot(gs[3, 1], sharex=ax_e)
    tr, fine = result.trajectory, result.fine
    rep = result.limits_report
    pe_mm = result.position_error * 1e3
    keep = np.ones(pe_mm.size, dtype=bool) if scaled is None else np.asarray(scaled, dtype=bool).reshape(-1)
    if keep.shape != pe_mm.shape or not keep.any():
        raise ConfigError.field("scaled", None if scaled is None else np.shape(scaled), f"{pe_mm.size} booleans, one per state, at least one True")
    _closed_loop_path(fig, ax_p, result, params, pe_mm, keep)
    _closed_loop_zoom(ax_z, result, pe_mm, keep)
    _closed_loop_errors(ax_e, ax_he, result, pe_mm, keep, excluded, None if plant_error is None else np.asarray(plant_error, dtype=float) * 1e3)
    _closed_loop_limits(ax_t, ax_w, result, rep)
    hide_xticklabels(ax_e, ax_he, ax_t)
    for ax in (ax_e, ax_he, ax_t, ax_w):
        ax.grid(True, alpha=0.3)
        legend_right(ax)
    _closed_loop_time_histogram(ax_h, result)
    if metrics is None:
        metrics = f"position RMSE {result.position_rmse * 1e3:.3g} mm, max {result.position_max_error * 1e3:.3g} mm"
    figures = (
        f"{metrics}; "
        f"median controller time {result.solve_time_median * 1e3:.3g} ms; fallbacks {result.fallbacks}"
        + (f" (faults {result.fallback_counts['fault']})" if result.fallback_counts["fault"] else "") + "; "
        f"control period {dt_text(tr.t)}, plant step {dt_text(fine.t)}"
    )
    suptitle(fig, (title + "\n" if title else "") + figures + "\n" + rep.summary_line(), fontsize=10, color="k" if rep.ok else "darkred")
    return fig, [ax_p, ax_e, ax_t, ax_h, ax_z, ax_w, ax_he]
