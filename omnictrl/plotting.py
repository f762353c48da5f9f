"""Figures. Every function returns ``(fig, axes)`` and never calls ``plt.show()``.

Figures are built with :class:`matplotlib.figure.Figure` directly, not through pyplot, so they
work on headless machines and leave no global state behind; save them with ``fig.savefig``.

Every figure keeps the same rules (``tests/test_figures.py`` checks them on matplotlib's own
layout): each axis is labelled with its quantity and one unit in brackets (``[-]`` for a
ratio), limits are drawn and labelled with their value, legends sit outside the data and
next to their panels, no legend or text covers the data, no text overlaps another or leaves
the figure at the default size, no line breaks between a number and its unit, and the title
or its second line says under which conditions the run was made. The data the user came to
see sets the scales: a held or stale sample, a start-up 3-sigma bound, a reference line far
beyond the data is clipped or marked on the edge, and the legend says so. Signals that
coincide on every wheel are drawn once ("all 3 wheels"), and torques held over a sample are
drawn as stairs up to the end.
"""

from __future__ import annotations

import math
import re
import textwrap
from collections.abc import Sequence

import numpy as np
from matplotlib import transforms as mtransforms
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Polygon
from matplotlib.ticker import FixedLocator, FuncFormatter, LogLocator, MaxNLocator, NullFormatter, NullLocator

from .errors import ConfigError
from .geometry import footprint_radius
from .params import Limits, RobotParams
from .trajectory import Trajectory

__all__ = [
    "animate",
    "footprint_radius",
    "draw_robot",
    "draw_limit",
    "plot_estimation",
    "plot_family_spread",
    "annotate_limit_check",
    "plot_path",
    "plot_xy",
    "plot_states",
    "plot_xy_time",
    "plot_case",
    "plot_wheels",
    "plot_wheel_signals",
    "plot_feasibility",
    "plot_replay",
    "plot_plan",
    "plot_closed_loop",
    "plot_loop_bode",
    "plot_step_comparison",
    "plot_sweep",
    "plot_monte_carlo",
    "plot_comparison",
    "draw_wheel_signals",
    "run_conditions",
]

#: Font size (pt) of legends, annotations and second title lines.
SMALL = 8
#: Font size (pt) of the time stamps next to the drawn footprints.
POSE_FONT = 7
#: Average character width in em of the default font, to wrap titles to the space they have.
_EM = 0.6
#: Columns of a wheel's signal that agree to this fraction of the largest value are one curve.
_SAME = 1e-9


# ------------------------------------------------------------------------------ helpers


#: Spaces a line may not break at: between a number and the word after it ("0.6 N m",
#: "20 s", "3 wheels") and inside a unit ("N m s/rad", "kg m²").
_GLUE = re.compile(r"(?<=\d) (?=[^\W\d_]|%)|(?<=\bN) (?=m\b)|(?<=\bN m) (?=s\b)|(?<=\bkg) (?=m)")
_NBSP = "\u00a0"


def _wrap(text: str, width_in: float, fontsize: float) -> str:
    """``text`` wrapped to ``width_in`` inches at ``fontsize`` (each given line on its own),
    never between a number and its unit nor inside a unit."""
    chars = max(24, int(width_in * 72.0 / (_EM * fontsize)))
    glued = _GLUE.sub(_NBSP, text)
    return "\n".join(_balanced(line, chars) for line in glued.split("\n")).replace(_NBSP, " ")


def _balanced(line: str, chars: int) -> str:
    """``line`` in as few lines of at most ``chars`` as wrapping allows, of similar lengths
    (no short last line)."""
    if len(line) <= chars:
        return line
    n = len(textwrap.wrap(line, chars))
    for width in range(max(24, -(-len(line) // n)), chars + 1):
        parts = textwrap.wrap(line, width)
        if len(parts) <= n:
            return "\n".join(parts)
    return textwrap.fill(line, chars)


#: Longest line of a figure title (characters): longer ones are wrapped, to stay readable.
TITLE_CHARS = 110


def _suptitle(fig: Figure, text: str, *, fontsize: float = 10, color: str = "k") -> None:
    """The figure title, wrapped to the figure's width and at most ``TITLE_CHARS`` a line
    (constrained layout makes room for every line)."""
    if text:
        width = min(0.95 * fig.get_figwidth(), TITLE_CHARS * _EM * fontsize / 72.0)
        fig.suptitle(_wrap(text, width, fontsize), fontsize=fontsize, color=color)


def _width_in(ax: Axes, share: float = 0.7) -> float:
    """A conservative width (in) of ``ax`` before the layout: ``share`` of its grid cell."""
    spec = ax.get_subplotspec()
    pos = spec.get_position(ax.figure) if spec is not None else ax.get_position()
    return share * pos.width * ax.figure.get_figwidth()


def _set_title(ax: Axes, text: str, *, fontsize: float = 9, **kw) -> None:
    ax.set_title(_wrap(text, _width_in(ax), fontsize), fontsize=fontsize, **kw)


def _legend_right(ax: Axes, handles=None, labels=None, **kw):
    """A legend beside ``ax``, outside its data (the layout makes room for it)."""
    opts = dict(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=SMALL)
    opts.update(kw)
    if handles is None:
        return ax.legend(**opts)
    return ax.legend(handles, labels, **opts)


def _legend_below(ax: Axes, handles=None, labels=None, *, gap: float = 40.0, ncols: int = 2, **kw):
    """A legend under ``ax``, ``gap`` points below its bottom edge (clear of its tick labels
    and x label), outside its data."""
    trans = mtransforms.offset_copy(ax.transAxes, fig=ax.figure, y=-gap, units="points")
    opts = dict(loc="upper center", bbox_to_anchor=(0.5, 0.0), bbox_transform=trans, borderaxespad=0.0, fontsize=SMALL, ncols=ncols)
    opts.update(kw)
    if handles is None:
        return ax.legend(**opts)
    return ax.legend(handles, labels, **opts)


def _identical_groups(Y: np.ndarray) -> list[list[int]]:
    """Columns of ``Y`` (samples x wheels) that coincide, as lists of column indices."""
    Y = np.asarray(Y, dtype=float)
    if Y.ndim == 1:
        Y = Y[:, None]
    finite = Y[np.isfinite(Y)]
    atol = _SAME * max(float(np.abs(finite).max()) if finite.size else 0.0, 1e-300)
    groups: list[list[int]] = []
    for i in range(Y.shape[1]):
        for g in groups:
            if np.allclose(Y[:, i], Y[:, g[0]], rtol=0.0, atol=atol, equal_nan=True):
                g.append(i)
                break
        else:
            groups.append([i])
    return groups


def _wheels_label(group: Sequence[int], n: int) -> str:
    if len(group) == 1:
        return f"wheel {group[0] + 1}"
    if len(group) == n:
        return f"all {n} wheels (identical)"
    return "wheels " + ", ".join(str(i + 1) for i in group) + " (identical)"


def _held(ax: Axes, t: np.ndarray, u: np.ndarray, **kw):
    """``u[k]`` held over ``[t[k], t[k+1])``: a staircase up to the last time ``t[len(u)]``."""
    u = np.asarray(u, dtype=float)
    if u.size == 0:
        return ax.plot([], [], **kw)
    return ax.step(np.asarray(t)[: u.size + 1], np.append(u, u[-1]), where="post", **kw)


def _pad(t: np.ndarray) -> float:
    return float(np.median(np.diff(t))) if len(t) > 1 else 0.0


def _dt_text(t: np.ndarray) -> str:
    dt = _pad(np.asarray(t))
    return f"{dt * 1e3:.3g} ms" if dt < 1.0 else f"{dt:.3g} s"


def _robot_text(params: RobotParams) -> str:
    """The robot's parameters in one phrase."""
    text = (
        f"{params.n_wheels} wheels, m = {params.m:g} kg, Iz = {params.Iz:g} kg m², r = {params.r:g} m, "
        f"J = {params.J:g} kg m², limits {params.limits.tau_max:g} N m and {params.limits.omega_max:g} rad/s"
    )
    text += f", wheel friction {params.friction:g} N m s/rad" if params.friction else ""
    text += f", Coulomb {params.coulomb:g} N m" if params.coulomb else ""
    return text + (f", yaw damping {params.yaw_damping:g} N m s/rad" if params.yaw_damping else "")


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


def _fmt(v: float, scale: float = 1.0, digits: str = ".3g") -> str:
    return "n/a" if v is None or not np.isfinite(v) else format(v * scale, digits)


def _floor_log(y: np.ndarray) -> np.ndarray:
    """``|y|`` for a log axis (:func:`_log_y` leaves zeros out), with round-off below 1e-12
    of the peak set to zero."""
    y = np.abs(np.asarray(y, dtype=float))
    peak = float(np.nanmax(y)) if y.size else 0.0
    return np.where(y > 1e-12 * peak, y, 0.0)


def _log_y(ax: Axes) -> None:
    """A log y axis labelled at the decades only (minor labels collide on a short range)."""
    ax.set_yscale("log", nonpositive="mask")
    ax.yaxis.set_major_locator(LogLocator(numticks=6))
    ax.yaxis.set_minor_formatter(NullFormatter())


def _log_view(ax: Axes, decades: float = 6.0) -> None:
    """Keep ``decades`` decades below the largest value drawn on a log y axis (round-off far
    below it is left out of view rather than stretching the axis)."""
    tops = [np.nanmax(ln.get_ydata()) for ln in ax.get_lines() if len(ln.get_ydata())]
    top = max((float(v) for v in tops if np.isfinite(v) and v > 0), default=0.0)
    if top > 0:
        lo, hi = ax.get_ylim()
        ax.set_ylim(max(lo, top * 10.0 ** -decades), hi)


def _hide_xticklabels(*axes: Axes) -> None:
    for ax in axes:
        ax.tick_params(labelbottom=False)
        ax.set_xlabel("")


# --------------------------------------------------------------------------- the robot


def draw_robot(ax: Axes, params: RobotParams, pose: Sequence[float], *, color: str = "C0", alpha: float = 0.8) -> None:
    """Draw the robot's footprint, wheels and heading at ``pose = [X, Y, phi]``."""
    X, Y, phi = float(pose[0]), float(pose[1]), float(pose[2])
    rb = footprint_radius(params)
    ax.add_patch(Circle((X, Y), rb, fill=False, ec=color, lw=1.2, alpha=alpha))
    c, s = math.cos(phi), math.sin(phi)
    for w in params.wheels:
        px = X + w.distance * math.cos(phi + w.position)
        py = Y + w.distance * math.sin(phi + w.position)
        d = np.array([math.cos(phi + w.drive), math.sin(phi + w.drive)])
        nrm = np.array([-d[1], d[0]])
        hl, hw = params.r, 0.3 * params.r
        corners = [
            (px + hl * d[0] + hw * nrm[0], py + hl * d[1] + hw * nrm[1]),
            (px - hl * d[0] + hw * nrm[0], py - hl * d[1] + hw * nrm[1]),
            (px - hl * d[0] - hw * nrm[0], py - hl * d[1] - hw * nrm[1]),
            (px + hl * d[0] - hw * nrm[0], py + hl * d[1] - hw * nrm[1]),
        ]
        ax.add_patch(Polygon(corners, closed=True, fc=color, ec="k", lw=0.5, alpha=alpha))
    ax.annotate(
        "",
        xy=(X + rb * c, Y + rb * s),
        xytext=(X, Y),
        arrowprops=dict(arrowstyle="->", color=color, lw=1.5, alpha=alpha),
    )


#: Directions (deg) tried for a footprint's time stamp, in order of preference.
_LABEL_ANGLES = (-45, 0, -90, 45, 90, 180, -135, 135)


def _view_estimate(ax: Axes) -> tuple[float, float, float, float, float]:
    """The equal-aspect view the layout will give ``ax`` (x0, x1, y0, y1) and its scale in
    points per data unit, estimated before the layout (conservatively: texts come out no
    larger than estimated)."""
    spec = ax.get_subplotspec()
    pos = spec.get_position(ax.figure) if spec is not None else ax.get_position()
    w_in = 0.7 * pos.width * ax.figure.get_figwidth()
    h_in = 0.7 * pos.height * ax.figure.get_figheight()
    lim = ax.dataLim
    xs, ys = max(lim.width, 1e-9) * 1.1, max(lim.height, 1e-9) * 1.1
    scale = 72.0 * min(w_in / xs, h_in / ys)
    cx, cy = 0.5 * (lim.x0 + lim.x1), 0.5 * (lim.y0 + lim.y1)
    hw, hh = 0.5 * 72.0 * w_in / scale, 0.5 * 72.0 * h_in / scale
    return cx - hw, cx + hw, cy - hh, cy + hh, scale


def _rect_circle_gap(box, cx: float, cy: float) -> float:
    x0, x1, y0, y1 = box
    dx = max(x0 - cx, 0.0, cx - x1)
    dy = max(y0 - cy, 0.0, cy - y1)
    return math.hypot(dx, dy)


def _label_poses(ax: Axes, anchors: list[tuple[np.ndarray, str, float]], feet: list[np.ndarray], rb: float) -> None:
    """Time stamps beside footprints of radius ``rb``: one per anchor ``(position, text,
    spread)`` (``spread``: how far the poses it stands for lie from ``position``), each placed
    outside every footprint (``feet``: all drawn positions) and filled obstacle, off the drawn
    paths where it can, and clear of the others."""
    if not anchors:
        return
    vx0, vx1, vy0, vy1, scale = _view_estimate(ax)
    pts = [np.column_stack([ln.get_xdata(), ln.get_ydata()]).astype(float) for ln in ax.get_lines() if len(ln.get_xdata()) > 1]
    path = np.concatenate(pts) if pts else np.zeros((0, 2))
    if len(path) > 4000:
        path = path[:: len(path) // 4000 + 1]
    solid = [(c.center[0], c.center[1], c.radius) for c in ax.patches if isinstance(c, Circle) and c.get_fill()]
    circles = [(float(p[0]), float(p[1]), rb) for p in feet]
    gap = 2.0 / scale
    placed: list[tuple[float, float, float, float]] = []
    for pos, text, spread in anchors:
        w = _EM * POSE_FONT * len(text) / scale * 1.1
        h = 1.35 * POSE_FONT / scale
        best = None
        for k, deg in enumerate(_LABEL_ANGLES):
            d = (math.cos(math.radians(deg)), math.sin(math.radians(deg)))
            ax_, ay_ = pos[0] + (rb + spread + gap) * d[0], pos[1] + (rb + spread + gap) * d[1]
            ha = "left" if d[0] > 0.38 else "right" if d[0] < -0.38 else "center"
            va = "bottom" if d[1] > 0.38 else "top" if d[1] < -0.38 else "center"
            x0 = ax_ if ha == "left" else ax_ - w if ha == "right" else ax_ - w / 2
            y0 = ay_ if va == "bottom" else ay_ - h if va == "top" else ay_ - h / 2
            box = (x0, x0 + w, y0, y0 + h)
            score = 0.05 * k
            if any(not (box[1] < p[0] or p[1] < box[0] or box[3] < p[2] or p[3] < box[2]) for p in placed):
                score += 1000.0
            score += 100.0 * sum(_rect_circle_gap(box, cx, cy) < r for cx, cy, r in circles)
            score += 60.0 * sum(_rect_circle_gap(box, cx, cy) < r for cx, cy, r in solid)
            if box[0] < vx0 or box[1] > vx1 or box[2] < vy0 or box[3] > vy1:
                score += 200.0
            if len(path):
                inside = int(np.count_nonzero((path[:, 0] > box[0]) & (path[:, 0] < box[1]) & (path[:, 1] > box[2]) & (path[:, 1] < box[3])))
                score += (20.0 + min(inside, 50) * 0.1) if inside else 0.0
            if best is None or score < best[0]:
                best = (score, ax_, ay_, ha, va, box)
        _, ax_, ay_, ha, va, box = best
        placed.append(box)
        ax.text(ax_, ay_, text, ha=ha, va=va, fontsize=POSE_FONT, color="0.15")


def plot_path(
    traj: Trajectory,
    params: RobotParams,
    *,
    ax: Axes | None = None,
    n_poses: int = 5,
    label: str | None = None,
    color: str = "C0",
) -> tuple[Figure, Axes]:
    """XY path with the robot's footprint and heading at ``n_poses`` evenly spaced instants."""
    return plot_xy(traj.t, traj.x, params, ax=ax, n_poses=n_poses, label=label or traj.name or "path", color=color)


def plot_xy(
    t: np.ndarray,
    x: np.ndarray,
    params: RobotParams,
    *,
    ax: Axes | None = None,
    n_poses: int = 5,
    label: str = "path",
    color: str = "C0",
    style: str | None = "-",
) -> tuple[Figure, Axes]:
    """:func:`plot_path` for sampled times ``t`` (K,) and states or poses ``x`` (K, >= 3).

    The footprints carry their time stamps outside the footprint, clear of each other (poses
    that coincide share one stamp). ``style=None`` draws the footprints without the line."""
    if ax is None:
        fig = Figure(figsize=(6, 6), layout="constrained")
        ax = fig.add_subplot()
        _suptitle(fig, f"{label}: X-Y path, footprints with their time; {len(t)} samples over {t[-1] - t[0]:.4g} s", fontsize=10)
    else:
        fig = ax.figure
    if style is not None:
        ax.plot(x[:, 0], x[:, 1], style, color=color, lw=1.5, label=label)
    idx = np.unique(np.linspace(0, len(t) - 1, max(n_poses, 1)).round().astype(int)) if n_poses > 0 else []
    rb = footprint_radius(params)
    anchors: list[tuple[np.ndarray, list[str], list[float]]] = []  # poses that coincide share one label
    for j, i in enumerate(idx):
        draw_robot(ax, params, x[i, :3], color=color, alpha=0.35 + 0.6 * (j + 1) / len(idx))
        for pos, labels, dist in anchors:
            if np.hypot(*(x[i, :2] - pos)) < rb:
                labels.append(f"{t[i]:.3g}")
                dist.append(float(np.hypot(*(x[i, :2] - pos))))
                break
        else:
            anchors.append((x[i, :2], [f"{t[i]:.3g}"], [0.0]))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.grid(True, alpha=0.3)
    _label_poses(ax, [(pos, ", ".join(labels) + " s", max(dist)) for pos, labels, dist in anchors], [x[i, :2] for i in idx], rb)
    return fig, ax


def _min_span(ax: Axes, y: np.ndarray, span: float) -> None:
    # A quantity that stays constant up to round-off (1e-17) must not autoscale into a wiggle.
    lo, hi = float(np.min(y)), float(np.max(y))
    if hi - lo < span:
        mid = 0.5 * (lo + hi)
        cur = ax.get_ylim()
        ax.set_ylim(min(cur[0], mid - span / 2), max(cur[1], mid + span / 2))


def plot_states(
    traj: Trajectory,
    *,
    axes: Sequence[Axes] | None = None,
    label: str | None = None,
    min_span: float = 0.1,
    **style,
) -> tuple[Figure, list[Axes]]:
    """X, Y and phi against time, one panel each.

    ``min_span`` (m or rad) is the smallest vertical range of a panel, so that a coordinate
    which stays constant is drawn flat rather than as magnified round-off.
    """
    if axes is None:
        fig = Figure(figsize=(6, 6), layout="constrained")
        axes = list(fig.subplots(3, 1, sharex=True))
        _suptitle(fig, f"{label or traj.name or 'trajectory'}: pose against time, sampled every {_dt_text(traj.t)}", fontsize=10)
    else:
        axes = list(axes)
        fig = axes[0].figure
    for ax, i, lab in zip(axes, range(3), ("X [m]", "Y [m]", "phi [rad]")):
        ax.plot(traj.t, traj.x[:, i], label=label, **style)
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
        _min_span(ax, traj.x[:, i], min_span)
    _hide_xticklabels(*axes[:-1])
    axes[-1].set_xlabel("t [s]")
    return fig, axes


def plot_xy_time(traj: Trajectory, *, title: str = "") -> tuple[Figure, list[Axes]]:
    """X and Y (one panel, metres) and phi (its own panel, radians) against time."""
    fig = Figure(figsize=(7, 5), layout="constrained")
    ax_xy, ax_phi = fig.subplots(2, 1, sharex=True, height_ratios=[2, 1])
    ax_xy.plot(traj.t, traj.x[:, 0], lw=2.5, label="X")
    ax_xy.plot(traj.t, traj.x[:, 1], "--", label="Y")
    ax_phi.plot(traj.t, traj.x[:, 2], color="C2", label="phi")
    _min_span(ax_phi, traj.x[:, 2], 0.1)
    ax_xy.set_ylabel("position [m]")
    ax_phi.set_ylabel("phi [rad]")
    ax_phi.set_xlabel("t [s]")
    _hide_xticklabels(ax_xy)
    for ax in (ax_xy, ax_phi):
        ax.grid(True, alpha=0.3)
        _legend_right(ax)
    _suptitle(fig, (title + "\n" if title else "") + f"sampled every {_dt_text(traj.t)}", fontsize=10)
    return fig, [ax_xy, ax_phi]


def plot_case(traj: Trajectory, params: RobotParams, *, title: str = "") -> tuple[Figure, list[Axes]]:
    """The paper's case figure: (A) XY path with footprints, (B) X, Y, phi against time."""
    fig = Figure(figsize=(12, 6), layout="constrained")
    gs = fig.add_gridspec(3, 2, width_ratios=[1.15, 1])
    ax_path = fig.add_subplot(gs[:, 0])
    ax_states = [fig.add_subplot(gs[i, 1]) for i in range(3)]
    for ax in ax_states[1:]:
        ax.sharex(ax_states[0])
    plot_path(traj, params, ax=ax_path)
    ax_path.set_title("A) X-Y position (footprints with their time)", fontsize=10)
    plot_states(traj, axes=ax_states)
    ax_states[0].set_title("B) X, Y and orientation phi", fontsize=10)
    caption = f"sampled every {_dt_text(traj.t)}; robot: {_robot_text(params)}"
    _suptitle(fig, (title + "\n" if title else "") + caption, fontsize=10)
    return fig, [ax_path, *ax_states]


# ------------------------------------------------------------------- limits and wheels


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
    _set_title(ax, (old + "\n" if old else "") + text, fontsize=SMALL, color="darkred" if check.kind == "limit" else "darkorange")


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
    _suptitle(fig, (title + "\n" if title else "") + f"sampled every {_dt_text(t)}", fontsize=10)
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
    for g in _identical_groups(tau):
        kw = dict(color=f"C{g[0]}", label=_wheels_label(g, n), lw=1.5)
        if hold:
            _held(ax_t, t, tau[:, g[0]], **kw)
        else:
            ax_t.plot(t, tau[:, g[0]], **kw)
    for g in _identical_groups(omega):
        ax_w.plot(t, omega[:, g[0]], color=f"C{g[0]}", label=_wheels_label(g, n), lw=1.5)
    if limits is not None:
        draw_limit(ax_t, limits.tau_max, unit="N m")
        draw_limit(ax_w, limits.omega_max, unit="rad/s")
    if report is not None:
        pad = _pad(t) if hold else 0.0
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
        _hide_xticklabels(ax_t)
    for ax in (ax_t, ax_w):
        ax.grid(True, alpha=0.3)
        if legend:
            _legend_right(ax)


def _path_and_wheels_figure(rows: int = 2, figsize=(14, 6)):
    fig = Figure(figsize=figsize, layout="constrained")
    gs = fig.add_gridspec(rows, 2, width_ratios=[1, 1.3])
    ax_p = fig.add_subplot(gs[:, 0])
    ax_t = fig.add_subplot(gs[0, 1])
    rest = [fig.add_subplot(gs[i, 1], sharex=ax_t) for i in range(1, rows)]
    return fig, ax_p, ax_t, *rest


def plot_feasibility(report, params: RobotParams) -> tuple[Figure, list[Axes]]:
    """A :class:`~omnictrl.inverse.FeasibilityReport`: path, torques and wheel speeds with limits."""
    fig, ax_p, ax_t, ax_w = _path_and_wheels_figure()
    plot_xy(report.t, report.x, params, ax=ax_p, label=report.name)
    ax_p.set_title(f"reference path: {report.name} (footprints with their time)", fontsize=10)
    draw_wheel_signals(ax_t, ax_w, report.t, report.tau, report.omega, report.limits, report=report.limit_report)
    if not ax_t.get_title():
        ax_t.set_title("inverse-dynamics torques", fontsize=10)
    caption = f"inverse dynamics of the reference, sampled every {_dt_text(report.t)} over {report.t[-1] - report.t[0]:.4g} s; robot: {_robot_text(params)}"
    _suptitle(fig, report.verdict + "\n" + caption, fontsize=10, color="k" if report.feasible else "darkred")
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
    _legend_below(ax_s[2], *ax_s[0].get_legend_handles_labels())
    ax_s[0].set_title("replayed motion and the reference", fontsize=10)
    pe, he = replay.position_deviation, replay.heading_deviation
    ax_d.plot(tr.t, _floor_log(pe), color="C0", label=f"max {pe.max():.3g} m")
    ax_d.set_ylabel("position deviation [m]")
    ax_d.set_title("deviation of the replay from the reference", fontsize=10)
    ax_hd.plot(tr.t, _floor_log(he), color="C1", label=f"max {np.abs(he).max():.3g} rad")
    ax_hd.set_ylabel("|heading deviation| [rad]")
    for ax in (ax_d, ax_hd):
        _log_y(ax)
        ax.grid(True, alpha=0.3)
        _legend_right(ax)
    clipped = replay.limits_report.checks.get("requested torque")
    if replay.saturated and clipped is not None and clipped.violated:
        n = tr.n_wheels
        for g in _identical_groups(replay.requested):
            _held(ax_t, tr.t, replay.requested[:, g[0]], color=f"C{g[0]}", lw=0.9, ls=":", label=f"requested, {_wheels_label(g, n)}")
    draw_wheel_signals(ax_t, ax_w, tr.t, tr.u, tr.omega, replay.limits, hold=True, report=replay.limits_report)
    ax_t.set_ylabel("applied torque [N m]")
    _hide_xticklabels(ax_d, ax_hd, ax_t)
    mode = "torques SATURATED at the limit" if replay.saturated else "torques UNSATURATED (applied beyond the limit as requested)"
    head = (title + ": " if title else "") + f"open-loop replay of the feed-forward torques, {mode}; max deviation from the reference {pe.max():.3g} m"
    _suptitle(fig, head + f"\nRK4 at {_dt_text(tr.t)}, midpoint-held torques, over {tr.t[-1]:.4g} s", fontsize=10)
    return fig, [*ax_s, ax_d, ax_t, ax_w, ax_hd]


# ---------------------------------------------------------------------------- planning


def plot_plan(result, params: RobotParams, *, limits: Limits | None = None, replay: Trajectory | None = None) -> tuple[Figure, list[Axes]]:
    """A :class:`~omnictrl.planning.PlanResult`: path among the obstacles (with their keep-out
    circles) and footprints, torques against their limits, wheel speeds and the heading phi(t);
    the fine replay on top (``replay``, or the one of the plan's own check), with the point of
    least clearance marked (red when it is short of the margin) and the check's figures and
    failures, if any, written in the title.

    Returns the axes path, torque, wheel speed, heading."""
    fig, ax_p, ax_t, ax_w, ax_phi = _path_and_wheels_figure(rows=3, figsize=(14, 8))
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
    _legend_below(ax_p, ncols=2)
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
    _min_span(ax_phi, tr.x[:, 2], 0.1)
    ax_phi.set_ylabel("phi [rad]")
    ax_phi.set_xlabel("t [s]")
    ax_phi.grid(True, alpha=0.3)
    _hide_xticklabels(ax_t, ax_w)
    for ax in (ax_t, ax_w, ax_phi):
        _legend_right(ax)
    ax_t.set_title(f"torques held over each of the N = {pr.N} intervals", fontsize=10)
    head = f"{result.solver} / {result.method}, N = {pr.N}: {result.message}"
    colour = "k"
    if ver is not None:
        figures = ver.line()[len("replay: "):]
        check = "check passed" if ver.passed else "CHECK FAILED: " + "; ".join(ver.failures)
        head += "\n" + check + ("" if figures in result.message else f" ({figures})")
        colour = "k" if ver.passed else "r"
    _suptitle(fig, head, fontsize=9, color=colour)
    return fig, [ax_p, ax_t, ax_w, ax_phi]


# ------------------------------------------------------------------------- closed loop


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
    _legend_below(ax_p, ncols=2)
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
    _legend_right(ax_z)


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
    for g in _identical_groups(tr.u):
        _held(ax_t, tr.t, tr.u[:, g[0]], color=f"C{g[0]}", lw=1, label=_wheels_label(g, n))
    draw_limit(ax_t, result.limits_tau, unit="N m")
    pad = _pad(tr.t)
    annotate_limit_check(ax_t, rep.checks.get("torque"), pad=pad)
    annotate_limit_check(ax_t, rep.checks.get("requested torque"), pad=pad)
    ax_t.set_ylabel("applied torque [N m]")
    fine = result.fine
    for g in _identical_groups(fine.omega):
        ax_w.plot(fine.t, fine.omega[:, g[0]], color=f"C{g[0]}", lw=1, label=_wheels_label(g, n))
    draw_limit(ax_w, result.limits_omega, unit="rad/s")
    annotate_limit_check(ax_w, rep.checks.get("wheel speed"), pad=_pad(fine.t))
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
    _legend_right(ax_h)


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
    _hide_xticklabels(ax_e, ax_he, ax_t)
    for ax in (ax_e, ax_he, ax_t, ax_w):
        ax.grid(True, alpha=0.3)
        _legend_right(ax)
    _closed_loop_time_histogram(ax_h, result)
    if metrics is None:
        metrics = f"position RMSE {result.position_rmse * 1e3:.3g} mm, max {result.position_max_error * 1e3:.3g} mm"
    figures = (
        f"{metrics}; "
        f"median controller time {result.solve_time_median * 1e3:.3g} ms; fallbacks {result.fallbacks}"
        + (f" (faults {result.fallback_counts['fault']})" if result.fallback_counts["fault"] else "") + "; "
        f"control period {_dt_text(tr.t)}, plant step {_dt_text(fine.t)}"
    )
    _suptitle(fig, (title + "\n" if title else "") + figures + "\n" + rep.summary_line(), fontsize=10, color="k" if rep.ok else "darkred")
    return fig, [ax_p, ax_e, ax_t, ax_h, ax_z, ax_w, ax_he]


# ----------------------------------------------------------------------------- tuning


def _mode_groups(report) -> list[tuple[list[int], str]]:
    """Modes with the same gain have the same loop: one group each, with a name."""
    lam = np.asarray(report.mode_gains, dtype=float)
    V = np.asarray(report.modes, dtype=float)
    names = tuple(getattr(report, "mode_names", ()) or ())
    groups: list[list[int]] = []
    for i in range(lam.size):
        for g in groups:
            if abs(lam[i] - lam[g[0]]) <= 1e-9 * max(abs(lam[g[0]]), 1e-300):
                g.append(i)
                break
        else:
            groups.append([i])
    out = []
    for g in groups:
        if len(names) == lam.size:
            name = names[g[0]]
        else:  # a rotation moves every wheel alike
            v = V[:, g[0]]
            name = "rotation" if np.allclose(v, v[0], rtol=1e-6) else f"mode {g[0] + 1}"
        out.append((g, name + (f" ({len(g)} identical modes)" if len(g) > 1 else "")))
    return out


def _modal(Lj: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("i,ijk,j->k", v, Lj, v)


def _smax(Lj: np.ndarray) -> np.ndarray:
    """Largest singular value of (I + L)^-1 at each frequency; ``Lj`` is (n, n, K)."""
    n = Lj.shape[0]
    return np.linalg.svd(np.linalg.inv(np.eye(n)[None] + np.moveaxis(Lj, -1, 0)), compute_uv=False)[:, 0]


def _db(x: np.ndarray) -> np.ndarray:
    return 20.0 * np.log10(np.abs(x))


def _bode_modes(ax_m: Axes, ax_p: Axes, report, w: np.ndarray, Lj: np.ndarray, Ld: np.ndarray | None, wd: np.ndarray | None) -> tuple[list, list[np.ndarray]]:
    """Each group of identical modal loops once: ``|L|`` (dB) and phase (deg) of the
    continuous design, its crossover and phase-margin bar, and the sampled loop ``Ld`` at
    ``wd`` (rad/s) dashed. Returns the legend handles and each group's phase (deg)."""
    disc = getattr(report, "discrete", None)
    V = report.modes
    handles, phases = [], []
    for j, (g, name) in enumerate(_mode_groups(report)):
        i = g[0]
        colour, lw = f"C{j}", (2.2 if len(g) > 1 else 1.5)
        li = _modal(Lj, V[:, i])
        (h,) = ax_m.semilogx(w, _db(li), color=colour, lw=lw,
                             label=f"{name}, continuous design: crossover {report.crossovers[i]:.3g} rad/s, PM {report.phase_margins[i]:.1f} deg")
        handles.append(h)
        phases.append(np.degrees(np.unwrap(np.angle(li))))
        ax_p.semilogx(w, phases[-1], color=colour, lw=lw)
        wc, pm = report.crossovers[i], report.phase_margins[i]
        if np.isfinite(wc) and np.isfinite(pm):
            ax_m.plot([wc], [0.0], "o", color=colour, ms=5)
            ax_p.plot([wc, wc], [-180.0, -180.0 + pm], color=colour, lw=4, alpha=0.5, solid_capstyle="butt")
        if Ld is not None:
            ld = _modal(Ld, V[:, i])
            (h,) = ax_m.semilogx(wd, _db(ld), color=colour, lw=1.2, ls="--",
                                 label=f"{name}, sampled (ZOH, delay {disc.delay}): crossover {disc.crossovers[i]:.3g} rad/s, PM {disc.phase_margins[i]:.1f} deg"
                                 + (f", GM {_db(disc.gain_margins[i]):.1f} dB" if np.isfinite(disc.gain_margins[i]) else ""))
            handles.append(h)
            ax_p.semilogx(wd, np.degrees(np.unwrap(np.angle(ld))), color=colour, lw=1.2, ls="--")
    return handles, phases


def _bode_sensitivity(ax_m: Axes, ax_p: Axes, report, w: np.ndarray, Lj: np.ndarray, Ld: np.ndarray | None, wd: np.ndarray | None) -> list:
    """The largest singular value of ``S`` (dB, its peak marked), continuous and sampled,
    and the 0 dB and -180 deg lines. Returns the legend handles."""
    disc = getattr(report, "discrete", None)
    handles = []
    sm = _smax(Lj)
    (h,) = ax_m.semilogx(w, _db(sm), color="k", lw=1.2, label=f"sensitivity |S| (largest singular value), continuous: Ms = {report.Ms:.3f} ({_db(report.Ms):.2f} dB)")
    handles.append(h)
    ax_m.plot([w[int(np.argmax(sm))]], [_db(sm.max())], "kv", ms=6)
    if Ld is not None:
        (h,) = ax_m.semilogx(wd, _db(_smax(Ld)), color="0.45", lw=1.2, ls="--", label=f"sensitivity |S|, sampled: Ms = {disc.Ms:.3f} ({_db(disc.Ms):.2f} dB)")
        handles.append(h)
    ax_m.axhline(0.0, color="0.3", lw=0.8)
    handles.append(ax_p.axhline(-180.0, color="0.3", lw=0.8, label="-180 deg (bars: the continuous design's phase margins)"))
    return handles


def _bode_targets(ax_m: Axes, ax_p: Axes, bandwidth: float | None, phase_margin: float | None, w_nyq: float | None) -> list:
    """The design targets (crossover in rad/s, phase margin in deg) and the Nyquist frequency
    (rad/s), when given. Returns the legend handles."""
    handles = []
    if bandwidth is not None:
        for ax in (ax_m, ax_p):
            ln = ax.axvline(bandwidth, color="m", ls="-.", lw=1, label=f"design target: crossover {bandwidth:g} rad/s")
        handles.append(ln)
    if phase_margin is not None:
        handles.append(ax_p.axhline(-180.0 + phase_margin, color="m", ls=":", lw=1.2, label=f"design target: phase margin {phase_margin:g} deg (phase {phase_margin - 180:g} deg)"))
    if w_nyq is not None:
        for ax in (ax_m, ax_p):
            ln = ax.axvline(w_nyq, color="r", ls="--", lw=2, zorder=3, clip_on=False, label=f"Nyquist frequency pi / dt = {w_nyq:.4g} rad/s (right edge)")
        handles.append(ln)
    return handles


def plot_loop_bode(
    report,
    *,
    omega: np.ndarray | None = None,
    dt: float | None = None,
    bandwidth: float | None = None,
    phase_margin: float | None = None,
) -> tuple[Figure, list[Axes]]:
    """Bode plot of the coupled loop's modal loops: ``|L|`` in dB with the largest singular
    value of the sensitivity ``S = (I + L)^-1`` (its peak is Ms), the phase, the achieved
    crossovers and phase margins (bars from -180 deg), and the design targets (``bandwidth``
    in rad/s, ``phase_margin`` in deg) when given. Modes with the same loop are drawn once.

    The loop runs sampled: with its period ``dt`` (s; by default that of the report's sampled
    loop, ``report.discrete``, if it has one) the frequency axis stops at the Nyquist frequency
    ``pi / dt``, and the sampled loop (zero-order hold, the PI as it runs) is drawn dashed next
    to the continuous design."""
    disc = getattr(report, "discrete", None)
    if dt is None and disc is not None:
        dt = disc.dt
    w_nyq = math.pi / dt if dt else None
    if omega is not None:
        w = np.asarray(omega, dtype=float)
    else:
        w = np.logspace(-1, math.log10(w_nyq) if w_nyq else 3.5, 800)
    fig = Figure(figsize=(11, 8.5), layout="constrained")
    ax_m, ax_p = fig.subplots(2, 1, sharex=True)
    Lj = report.loop(1j * w)  # (n, n, len(w))
    Ld = wd = None
    if disc is not None and w_nyq is not None and abs(disc.dt - dt) <= 1e-12 * dt:
        wd = w[w <= w_nyq * (1 + 1e-12)]
        Ld = disc.loop(np.exp(1j * wd * dt))
    handles, phases = _bode_modes(ax_m, ax_p, report, w, Lj, Ld, wd)
    handles += _bode_sensitivity(ax_m, ax_p, report, w, Lj, Ld, wd)
    handles += _bode_targets(ax_m, ax_p, bandwidth, phase_margin, w_nyq)
    ax_m.set_xlim(w[0], w[-1])
    ax_m.set_ylabel("magnitude [dB]")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [rad/s]")
    _hide_xticklabels(ax_m)
    ax_m.set_title("loop gain |L| per mode (dots: crossovers) and sensitivity |S|", fontsize=10)
    same = all(np.allclose(ph, phases[0], atol=1e-6) for ph in phases)
    ax_p.set_title("phase of L (the same for every mode: the modes differ in gain only)" if same and len(phases) > 1 else "phase of L per mode", fontsize=10)
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    fig.legend(handles=handles, labels=[h.get_label() for h in handles], loc="outside lower center", ncols=2, fontsize=SMALL)
    where = f", loop sampled every {dt * 1e3:g} ms" if dt else ""
    _suptitle(fig, f"wheel-speed PI loop{where}: kp = {report.gains.kp:.4g} N m s/rad, ki = {report.gains.ki:.4g} N m/rad", fontsize=10)
    return fig, [ax_m, ax_p]


def _step_text(info: dict) -> str:
    return (
        f"rise {_fmt(info.get('RiseTime'), 1e3, '.1f')} ms, overshoot {_fmt(info.get('Overshoot'), 1, '.1f')} %, "
        f"settling {_fmt(info.get('SettlingTime'), 1e3, '.0f')} ms"
    )


def _draw_step(ax: Axes, t_lin, y_lin, t_nl, y_nl, info_lin: dict, info_nl: dict, limits_report, ylabel: str) -> None:
    ax.plot(t_lin, y_lin, lw=2.5, alpha=0.7, label=f"linear design: {_step_text(info_lin)}")
    ax.plot(t_nl, y_nl, "--", color="C1", label=f"nonlinear loop: {_step_text(info_nl)}")
    ax.axhline(1.0, color="k", lw=0.8, label="set-point")
    for j, lvl in enumerate((0.98, 1.02)):
        ax.axhline(lvl, color="0.5", lw=0.7, ls=":", label="±2 % settling band" if j == 0 else None)
    if limits_report is not None:
        for c in limits_report.violations:
            colour = "orange" if c.kind == "saturation" else "r"
            for a, b in c.intervals:
                ax.axvspan(a, b + _pad(np.asarray(t_nl)), color=colour, alpha=0.15, lw=0, label=None)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    _legend_below(ax, ncols=1)


def plot_step_comparison(
    t_lin,
    y_lin,
    t_nl,
    y_nl,
    info_lin: dict,
    info_nl: dict,
    *,
    title: str = "",
    limits_report=None,
    rotation: tuple[dict, dict] | None = None,
) -> tuple[Figure, Axes | list[Axes]]:
    """Body-velocity step: the linear design against the nonlinear closed loop (normalised).

    ``limits_report`` (the nonlinear loop's :class:`~omnictrl.limits.LimitReport`) shades the
    times where its torque saturated or a limit was exceeded and states them: there the
    nonlinear loop is no longer the linear design. ``rotation`` adds the rotation mode as a
    second panel: ``(linear, nonlinear)``, the dicts of
    :func:`~omnictrl.tuning.body_step_response` (``direction=2``) and
    :func:`~omnictrl.tuning.nonlinear_step_response` (``direction=2``). Returns one axes, or
    two with ``rotation``."""
    fig = Figure(figsize=(13 if rotation is not None else 8, 5.5), layout="constrained")
    axes = list(np.atleast_1d(fig.subplots(1, 2 if rotation is not None else 1)))
    _draw_step(axes[0], t_lin, y_lin, t_nl, y_nl, info_lin, info_nl, limits_report, "vx / vx* [-]")
    axes[0].set_title("translation: step in the desired body vx", fontsize=10)
    lines = []
    if limits_report is not None:
        lines.append("nonlinear vx step: " + limits_report.summary_line())
    if rotation is not None:
        lin, nl = rotation
        rep_r = nl["result"].limits_report if "result" in nl else None
        _draw_step(axes[1], lin["t"], lin["y"], nl["t"], nl["y"], lin["info"], nl["info"], rep_r, "omega / omega* [-]")
        axes[1].set_title("rotation: step in the desired body yaw rate omega", fontsize=10)
        if rep_r is not None:
            lines.append("nonlinear rotation step: " + rep_r.summary_line())
    bad = limits_report is not None and limits_report.violations
    _suptitle(fig, "\n".join([title or "step in the desired body velocity, linear design against the nonlinear loop", *lines]), fontsize=10, color="darkred" if bad else "k")
    return fig, (axes if rotation is not None else axes[0])


# ------------------------------------------------------------------------------ sweeps


def _task_text(task) -> str:
    if task is None:
        return ""
    noise = f"position noise {task.noise * 1e3:g} mm" if task.noise else "no noise"
    return (
        f"lemniscate {task.amplitude:g} m / {task.period:g} s, T = {task.T:g} s, control period {task.dt * 1e3:g} ms, "
        f"pose gain {task.pose_gain:g} 1/s, feed-forward {'on' if task.feedforward else 'off'}, {noise}"
    )


def _values_axis(ax: Axes, values: Sequence[float]) -> None:
    """A log x axis ticked at exactly ``values``, labelled as plain numbers."""
    ax.set_xscale("log")
    ax.xaxis.set_major_locator(FixedLocator(sorted(values)))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_locator(NullLocator())


def plot_sweep(rows: Sequence[dict], *, task=None) -> tuple[Figure, list[Axes]]:
    """Trade-offs of a bandwidth x phase-margin sweep: tracking error, peak torque (against the
    limit, with ``task``) and Ms against the bandwidth, one line per designed phase margin;
    the x axis is ticked at the swept bandwidths. ``task`` (the
    :class:`~omnictrl.sweep.SweepTask`) puts the run's conditions in the title."""
    fig = Figure(figsize=(14, 4.8), layout="constrained")
    axes = list(fig.subplots(1, 3))
    pms = sorted({float(r["phase_margin"]) for r in rows})
    bws = sorted({float(r["bandwidth"]) for r in rows})
    for j, pm in enumerate(pms):
        sel = sorted((r for r in rows if float(r["phase_margin"]) == pm and r["status"] == "ok"), key=lambda r: float(r["bandwidth"]))
        bw = [float(r["bandwidth"]) for r in sel]
        kw = dict(marker="os^dv<>"[j % 7], color=f"C{j}", label=f"PM {pm:g} deg")
        axes[0].plot(bw, [float(r["rmse_position_m"]) * 1e3 for r in sel], "-", **kw)
        axes[1].plot(bw, [float(r["peak_torque_Nm"]) for r in sel], "-", **kw)
        axes[2].plot(bw, [float(r["Ms"]) for r in sel], "-", **kw)
    if task is not None:
        draw_limit(axes[1], task.params.limits.tau_max, unit="N m")
        axes[1].set_ylim(bottom=0.0)
    for ax, lab in zip(axes, ("position RMSE [mm]", "peak torque [N m]", "peak sensitivity Ms [-]")):
        _values_axis(ax, bws)
        ax.set_xlabel("designed bandwidth [rad/s]")
        ax.set_ylabel(lab)
        ax.grid(True, which="both", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    for ln in axes[1].get_lines():
        if ln.get_label().startswith("limit"):
            handles.append(ln)
            labels.append(f"torque {ln.get_label()}")
            break
    # Under the panels it explains, close to their x axes (the upper right corner of the
    # figure lay beside the title, far from them).
    fig.legend(handles, labels, loc="outside lower center", ncols=len(handles), fontsize=SMALL)
    plant = sorted({(float(r["mass"]), float(r["Iz"]), float(r["friction"])) for r in rows if "mass" in r})
    ptxt = f"; plant mass x{plant[0][0]:g}, Iz x{plant[0][1]:g}, friction {plant[0][2]:g} N m s/rad" if len(plant) == 1 else ""
    head = "velocity-loop tuning sweep: closed loop on the lemniscate" + ptxt
    _suptitle(fig, head + ("\n" + _task_text(task) if task is not None else ""), fontsize=10)
    return fig, axes


def plot_monte_carlo(rows: Sequence[dict], *, task=None) -> tuple[Figure, list[Axes]]:
    """Monte Carlo over plant uncertainty: error against mass (coloured by friction), peak
    torque against Iz (against the limit, with ``task``), and the error histogram. ``task``
    (the :class:`~omnictrl.sweep.SweepTask`) puts the run's conditions in the title."""
    ok = [r for r in rows if r["status"] == "ok"]
    e = np.array([float(r["rmse_position_m"]) for r in ok]) * 1e3
    fig = Figure(figsize=(14, 4.8), layout="constrained")
    fig.get_layout_engine().set(wspace=0.06)
    axes = list(fig.subplots(1, 3))
    sc = axes[0].scatter([float(r["mass"]) for r in ok], e, c=[float(r["friction"]) * 1e3 for r in ok], cmap="viridis")
    fig.colorbar(sc, ax=axes[0], label="wheel friction [mN m s/rad]", pad=0.03)
    axes[0].set_xlabel("plant mass / model mass [-]")
    axes[0].set_ylabel("position RMSE [mm]")
    axes[1].scatter([float(r["Iz"]) for r in ok], [float(r["peak_torque_Nm"]) for r in ok], color="C0", label="plants")
    if task is not None:
        draw_limit(axes[1], task.params.limits.tau_max, unit="N m")
        axes[1].set_ylim(bottom=0.0)
        _legend_right(axes[1])
    axes[1].set_xlabel("plant Iz / model Iz [-]")
    axes[1].set_ylabel("peak torque [N m]")
    axes[2].hist(e, bins=20)
    axes[2].axvline(np.median(e) if e.size else 0.0, color="k", lw=1, label=f"median {np.median(e) if e.size else math.nan:.3g} mm")
    axes[2].yaxis.set_major_locator(MaxNLocator(integer=True))
    axes[2].set_xlabel("position RMSE [mm]")
    axes[2].set_ylabel("number of plants [-]")
    _legend_right(axes[2])
    for ax in axes:
        ax.grid(True, alpha=0.3)
    design = sorted({(float(r["bandwidth"]), float(r["phase_margin"])) for r in ok})
    dtxt = f" (PI designed for {design[0][0]:g} rad/s, PM {design[0][1]:g} deg)" if len(design) == 1 else ""
    head = (
        f"Monte Carlo over plant uncertainty{dtxt}: {len(ok)} plants, RMSE median {np.median(e) if e.size else math.nan:.3g} mm, "
        f"max {e.max() if e.size else math.nan:.3g} mm"
    )
    _suptitle(fig, head + ("\n" + _task_text(task) if task is not None else ""), fontsize=10)
    return fig, axes


# -------------------------------------------------------------------------- comparison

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
        _log_y(ax)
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
        (le,) = ax_e.plot(tr.t, _floor_log(res.position_error * 1e3), **st)
        (lh,) = ax_h.plot(tr.t, _floor_log(np.degrees(res.heading_error)), **st)
        logs.append((le, lh))
        _held(ax_t, tr.t, np.abs(tr.u).max(axis=1), **st)
        ax_w.plot(fine.t, np.abs(fine.omega).max(axis=1), **st)
        for c, ax, tt in ((rep.torque, ax_t, tr.t), (rep.speed, ax_w, fine.t)):
            for a, b in c.intervals:
                ax.axvspan(a, b + _pad(tt), color=f"C{i}", alpha=0.15, lw=0)
                shaded[ax] = True
        handles.append(h)
        labels.append(
            f"{name}, every {_dt_text(tr.t)}: RMSE {res.position_rmse * 1e3:.3g} mm, heading RMSE {np.degrees(res.heading_rmse):.2g} deg; {_limits_short(rep)}"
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
    _suptitle(fig, "controller comparison" + (": " + title if title else ""), fontsize=11)
    return fig, [ax_p, ax_e, ax_t, ax_h, ax_w]


def _sigma_band(ax: Axes, t: np.ndarray, err: np.ndarray, var: np.ndarray | None, scale: float, color: str, label: str, ls: str = "--") -> np.ndarray | None:
    """An error trace with its ±3-sigma bounds (when the variance is finite) as thin lines of
    its colour and dashes ``ls`` (not fills: two bands that coincide would mix into a third
    colour). Returns the bound (scaled), or None."""
    ax.plot(t, err * scale, color=color, lw=1.0, label=label)
    if var is None or not np.all(np.isfinite(var)):
        return None
    s3 = 3.0 * np.sqrt(np.maximum(var, 0.0)) * scale
    ax.plot(t, s3, color=color, lw=0.9, ls=ls, label=f"{label}: ±3σ")
    ax.plot(t, -s3, color=color, lw=0.9, ls=ls)
    return s3


#: A 3-sigma bound this many times the largest error does not set the scale (it would
#: flatten the error); it is clipped, or drawn along the edges when wholly beyond the view.
_BOUND_OVER_ERROR = 3.0


def _error_view(ax: Axes, t: np.ndarray, errors: Sequence[np.ndarray], bounds: Sequence[np.ndarray | None], unit: str) -> None:
    """A symmetric view set by the errors, and by their 3-sigma bounds after the start-up
    (the first quarter of the run, while the estimate converges) unless those are more than
    ``_BOUND_OVER_ERROR`` times the error: a wider bound is clipped, or drawn along the
    edges when it lies wholly beyond the view, and its legend entry gives its width."""
    errs = np.concatenate([np.abs(np.asarray(e, dtype=float)).ravel() for e in errors])
    top = float(np.nanmax(errs)) if errs.size else 0.0
    shown = [b for b in bounds if b is not None]
    if not shown:
        return
    after = t >= t[0] + 0.25 * (t[-1] - t[0])
    btop = max(float(np.nanmax(b[after] if after.any() else b)) for b in shown)
    lim = 1.15 * (top if top > 0 and btop > _BOUND_OVER_ERROR * top else max(top, btop))
    if not lim > 0:
        return
    ax.set_ylim(-lim, lim)
    for ln in [ln for ln in ax.get_lines() if ln.get_label().endswith(": ±3σ")]:
        y = np.asarray(ln.get_ydata(), dtype=float)
        if np.nanmin(y) > lim:
            style = dict(color=ln.get_color(), ls=ln.get_linestyle(), lw=ln.get_linewidth())
            for edge in (0.985, 0.015):
                ax.plot(t[[0, -1]], [edge, edge], transform=ax.get_xaxis_transform(), **style,
                        label=f"{ln.get_label()}: {np.nanmin(y):.3g} to {np.nanmax(y):.3g} {unit}, beyond the view (on its edges)" if edge > 0.5 else None)
            for other in [o for o in ax.get_lines() if o is not ln and o.get_label().startswith("_") and np.array_equal(o.get_ydata(), -y)]:
                other.remove()
            ln.remove()
        elif np.nanmax(y) > lim:
            k = int(np.nanargmax(y))
            ln.set_label(f"{ln.get_label()} (clipped: {y[k]:.3g} {unit} at t = {t[k]:.3g} s)")


def plot_estimation(result, *, title: str = "") -> tuple[Figure, list[Axes]]:
    """Estimate against truth for a closed-loop run with an estimator
    (:attr:`ClosedLoopResult.estimation`): the paths, the position (mm), heading (mrad, as the
    console prints it) and velocity (mm/s) estimation errors with the estimator's own 3-sigma
    bounds, the NEES against its chi-square band, and the disturbance estimate when there is
    one. The errors set each panel's scale, with the bounds after the start-up unless these
    are over three times the error: a wider bound (while the estimate converges, or a
    pessimistic covariance) is clipped or drawn along the edges, and its legend entry gives
    its width.

    Returns the axes path, X/Y error, heading error, velocity error, NEES (and disturbance)."""
    from scipy.stats import chi2

    es = getattr(result, "estimation", None)
    if es is None:
        raise ConfigError.field("result.estimation", None, "an EstimationRecord: run closed_loop with an estimator")
    has_d = es.d is not None
    fig = Figure(figsize=(14, 11 if has_d else 8.5), layout="constrained")
    gs = fig.add_gridspec(3 if has_d else 2, 3)
    ax_p = fig.add_subplot(gs[0, 0])
    ax_xy = fig.add_subplot(gs[0, 1])
    ax_h = fig.add_subplot(gs[0, 2], sharex=ax_xy)
    ax_v = fig.add_subplot(gs[1, 0], sharex=ax_xy)
    ax_n = fig.add_subplot(gs[1, 1:], sharex=ax_xy)
    t, e, P = es.t, es.error, es.P
    var = np.diagonal(P, axis1=1, axis2=2)
    bounded = es.bounded
    ax_p.plot(es.truth[:, 0], es.truth[:, 1], "k-", lw=1.6, label="true path")
    ax_p.plot(es.x[:, 0], es.x[:, 1], "C1--", lw=1.0, label=f"{es.estimator} estimate")
    ax_p.set_aspect("equal", adjustable="datalim")
    ax_p.set_xlabel("X [m]")
    ax_p.set_ylabel("Y [m]")
    ax_p.set_title("paths", fontsize=10)
    _legend_below(ax_p, ncols=1)
    # One unit per panel, as the console prints them: mm, mrad, mm/s.
    bx = _sigma_band(ax_xy, t, e[:, 0], var[:, 0] if bounded else None, 1e3, "C0", "X error", "--")
    by = _sigma_band(ax_xy, t, e[:, 1], var[:, 1] if bounded else None, 1e3, "C3", "Y error", ":")
    _error_view(ax_xy, t, [e[:, 0] * 1e3, e[:, 1] * 1e3], [bx, by], "mm")
    ax_xy.set_ylabel("position estimation error [mm]")
    ax_xy.set_title("position error" + (" and 3σ bounds" if bounded else " (covariance unbounded)"), fontsize=10)
    bh = _sigma_band(ax_h, t, e[:, 2], var[:, 2] if bounded else None, 1e3, "C2", "heading error", "--")
    _error_view(ax_h, t, [e[:, 2] * 1e3], [bh], "mrad")
    ax_h.set_ylabel("heading estimation error [mrad]")
    ax_h.set_title("heading error", fontsize=10)
    bvx = _sigma_band(ax_v, t, e[:, 3], var[:, 3] if bounded else None, 1e3, "C0", "Xdot error", "--")
    bvy = _sigma_band(ax_v, t, e[:, 4], var[:, 4] if bounded else None, 1e3, "C3", "Ydot error", ":")
    _error_view(ax_v, t, [e[:, 3] * 1e3, e[:, 4] * 1e3], [bvx, bvy], "mm/s")
    ax_v.set_ylabel("velocity estimation error [mm/s]")
    ax_v.set_title("velocity error", fontsize=10)
    nees = es.nees
    if nees is not None:
        lo, hi = chi2.ppf(0.025, 6), chi2.ppf(0.975, 6)
        ax_n.semilogy(t, np.maximum(nees, 1e-3), color="C4", lw=0.8, label="NEES per sample")
        ax_n.axhspan(lo, hi, color="C2", alpha=0.15, lw=0, label=f"χ²(6) 95 % interval [{lo:.2f}, {hi:.1f}]")
        ax_n.axhline(6.0, color="C2", lw=1.0, ls="--", label="expected value 6")
        ax_n.axhline(float(np.mean(nees)), color="C4", lw=1.4, label=f"time average {np.mean(nees):.3g}")
        ax_n.set_title(f"NEES: {100 * es.nees_inside():.0f} % of the samples inside the χ²(6) 95 % interval", fontsize=10)
    else:
        ax_n.text(0.5, 0.5, f"{es.estimator}: no finite covariance, NEES undefined", ha="center", va="center", transform=ax_n.transAxes)
        ax_n.set_title("NEES", fontsize=10)
    ax_n.set_ylabel("NEES [-]")
    axes = [ax_p, ax_xy, ax_h, ax_v, ax_n]
    for ax in (ax_xy, ax_h, ax_v, ax_n):
        clipped = any("clipped" in h or "beyond" in h for h in ax.get_legend_handles_labels()[1])
        _legend_below(ax, ncols=1 if clipped else 2)
        ax.set_xlabel("t [s]")
    if has_d:
        ax_d = fig.add_subplot(gs[2, :], sharex=ax_xy)
        for i in range(es.d.shape[1]):
            ax_d.plot(t, es.d[:, i], color=f"C{i}", lw=1.0, label=f"wheel {i + 1}")
        ax_d.set_ylabel("estimated torque disturbance d [N m]")
        ax_d.set_xlabel("t [s]")
        ax_d.set_title("disturbance estimate (the plant acts as if it received u + d)", fontsize=10)
        _legend_right(ax_d)
        axes.append(ax_d)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    rej = sum(es.rejected.values())
    head = (
        f"{es.estimator} estimate in the run {result.name!r}: position RMSE {es.position_rmse * 1e3:.3g} mm, heading RMSE "
        f"{es.heading_rmse * 1e3:.3g} mrad, velocity RMSE {es.velocity_rmse * 1e3:.3g} mm/s"
        + (f", NEES mean {np.mean(nees):.3g} (6 if consistent)" if nees is not None else "")
        + f"; outliers rejected {rej}"
        + (f"; sensors: {es.sensors}" if es.sensors else "")
    )
    _suptitle(fig, head + (": " + title if title else ""), fontsize=10)
    return fig, axes


# Animations live in their own module; they are part of the plotting API.
from .animation import animate  # noqa: E402


def plot_family_spread(runs: Sequence, *, title: str = "") -> tuple[Figure, list[Axes]]:
    """The spread of a loop over members of a plant family: each member's tracking error over
    time (the true-state loop dashed, the estimator-fed loop solid, one colour per member), its
    position estimation error, and the tracking RMSE after the start-up per member and pipeline.

    Parameters
    ----------
    runs : sequence of (FamilyRun, ClosedLoopResult)
        What :func:`omnictrl.robustness.family_run` returns with ``keep=True``; runs that raised
        are listed in the title, not drawn.

    Returns the axes tracking error, estimation error, RMSE per member."""
    from .robustness import REFERENCES, SETTLE, FamilyRun

    ok = isinstance(runs, (list, tuple)) and all(isinstance(p, (list, tuple)) and len(p) == 2 and isinstance(p[0], FamilyRun) for p in runs)
    if not ok:
        raise ConfigError.field("runs", type(runs).__name__, "a sequence of (FamilyRun, ClosedLoopResult or None) pairs (family_run(..., keep=True))")
    pairs = [(r, res) for r, res in runs if res is not None]
    if not pairs:
        raise ConfigError.field("runs", len(runs), "at least one (FamilyRun, ClosedLoopResult) pair whose run completed")
    fig = Figure(figsize=(14, 8), layout="constrained")
    gs = fig.add_gridspec(2, 2)
    ax_t = fig.add_subplot(gs[0, :])
    ax_e = fig.add_subplot(gs[1, 0], sharex=ax_t)
    ax_b = fig.add_subplot(gs[1, 1])
    members = sorted({r.member for r, _ in pairs})
    pipes = sorted({r.pipeline for r, _ in pairs}, key=lambda p: (p != "truth", p))
    for r, res in pairs:
        c = f"C{members.index(r.member) % 10}"
        t = res.trajectory.t
        ls = "--" if r.pipeline == "truth" else "-"
        ax_t.semilogy(t, np.maximum(res.position_error, 1e-5) * 1e3, ls, color=c, lw=1.0,
                      label=f"member {r.member}, {r.pipeline}")
        es = res.estimation
        if es is not None:
            ax_e.semilogy(es.t, np.maximum(np.hypot(es.error[:, 0], es.error[:, 1]), 1e-6) * 1e3, "-", color=c, lw=0.9,
                          label=f"member {r.member}")
    ax_t.axvline(SETTLE, color="0.5", lw=0.8, ls=":")
    ax_t.set_xlabel("t [s]")
    ax_t.set_ylabel("tracking position error [mm]")
    ax_t.set_title(f"tracking from rest (dashed: true state; solid: estimate-fed); scored after {SETTLE:g} s", fontsize=10)
    _legend_below(ax_t, ncols=min(6, len(pairs)))
    if ax_e.get_lines():
        _legend_below(ax_e, ncols=min(4, len(ax_e.get_lines())))
    ax_e.set_xlabel("t [s]")
    ax_e.set_ylabel("position estimation error [mm]")
    ax_e.set_title("estimation error", fontsize=10)
    width = 0.8 / max(len(pipes), 1)
    for j, p in enumerate(pipes):
        vals = [next((r.rmse * 1e3 for r, _ in pairs if r.member == m and r.pipeline == p), np.nan) for m in members]
        ax_b.bar(np.arange(len(members)) + (j - (len(pipes) - 1) / 2) * width, vals, width, label=p,
                 color=("0.55" if p == "truth" else "0.2"), edgecolor="k", lw=0.5)
    ax_b.set_xticks(np.arange(len(members)), [str(m) for m in members])
    ax_b.set_xlabel("family member [-]")
    ax_b.set_ylabel(f"tracking RMSE after {SETTLE:g} s [mm]")
    ax_b.set_title("tracking per member", fontsize=10)
    _legend_below(ax_b, ncols=len(pipes))
    raised = [f"{r.member}/{r.pipeline}" for r, res in runs if res is None]
    first = pairs[0][0]
    ref = REFERENCES.get(first.reference, (first.reference,))[0]
    fig.suptitle((title or f"{first.controller} on {len(members)} family members, {ref}, from rest")
                 + (f"; raised: {', '.join(raised)}" if raised else ""), fontsize=11)
    return fig, [ax_t, ax_e, ax_b]
