"""The house style of the figures: font sizes, wrapped titles, legends outside the data, and the
small helpers every figure module of :mod:`omnictrl.plotting` shares."""

from __future__ import annotations

import re
import textwrap
from collections.abc import Sequence

import numpy as np
from matplotlib import transforms as mtransforms
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import LogLocator, NullFormatter

from ..params import RobotParams

__all__ = [
    "SMALL",
    "POSE_FONT",
    "EM",
    "TITLE_CHARS",
    "suptitle",
    "set_wrapped_title",
    "legend_right",
    "legend_below",
    "identical_groups",
    "wheels_label",
    "draw_held",
    "median_step",
    "dt_text",
    "robot_text",
    "floor_log",
    "log_y",
    "hide_xticklabels",
    "ensure_span",
]

#: Font size (pt) of legends, annotations and second title lines.
SMALL = 8
#: Font size (pt) of the time stamps next to the drawn footprints.
POSE_FONT = 7
#: Average character width in em of the default font, to wrap titles to the space they have.
EM = 0.6
#: Columns of a wheel's signal that agree to this fraction of the largest value are one curve.
_SAME = 1e-9

#: Spaces a line may not break at: between a number and the word after it ("0.6 N m",
#: "20 s", "3 wheels") and inside a unit ("N m s/rad", "kg m²").
_GLUE = re.compile(r"(?<=\d) (?=[^\W\d_]|%)|(?<=\bN) (?=m\b)|(?<=\bN m) (?=s\b)|(?<=\bkg) (?=m)")
_NBSP = "\u00a0"


def _wrap(text: str, width_in: float, fontsize: float) -> str:
    """``text`` wrapped to ``width_in`` inches at ``fontsize`` (each given line on its own),
    never between a number and its unit nor inside a unit."""
    chars = max(24, int(width_in * 72.0 / (EM * fontsize)))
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


def suptitle(fig: Figure, text: str, *, fontsize: float = 10, color: str = "k") -> None:
    """The figure title, wrapped to the figure's width and at most ``TITLE_CHARS`` a line
    (constrained layout makes room for every line)."""
    if text:
        width = min(0.95 * fig.get_figwidth(), TITLE_CHARS * EM * fontsize / 72.0)
        fig.suptitle(_wrap(text, width, fontsize), fontsize=fontsize, color=color)


def _width_in(ax: Axes, share: float = 0.7) -> float:
    """A conservative width (in) of ``ax`` before the layout: ``share`` of its grid cell."""
    spec = ax.get_subplotspec()
    pos = spec.get_position(ax.figure) if spec is not None else ax.get_position()
    return share * pos.width * ax.figure.get_figwidth()


def set_wrapped_title(ax: Axes, text: str, *, fontsize: float = 9, **kw) -> None:
    """The title of ``ax``, wrapped to the width (in) the axes will have, never between a
    number and its unit."""
    ax.set_title(_wrap(text, _width_in(ax), fontsize), fontsize=fontsize, **kw)


def legend_right(ax: Axes, handles=None, labels=None, **kw):
    """A legend beside ``ax``, outside its data (the layout makes room for it)."""
    opts = dict(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=SMALL)
    opts.update(kw)
    if handles is None:
        return ax.legend(**opts)
    return ax.legend(handles, labels, **opts)


def legend_below(ax: Axes, handles=None, labels=None, *, gap: float = 40.0, ncols: int = 2, **kw):
    """A legend under ``ax``, ``gap`` points below its bottom edge (clear of its tick labels
    and x label), outside its data."""
    trans = mtransforms.offset_copy(ax.transAxes, fig=ax.figure, y=-gap, units="points")
    opts = dict(loc="upper center", bbox_to_anchor=(0.5, 0.0), bbox_transform=trans, borderaxespad=0.0, fontsize=SMALL, ncols=ncols)
    opts.update(kw)
    if handles is None:
        return ax.legend(**opts)
    return ax.legend(handles, labels, **opts)


def identical_groups(Y: np.ndarray) -> list[list[int]]:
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


def wheels_label(group: Sequence[int], n: int) -> str:
    """The legend entry of a group of ``n`` wheels' identical curves ("wheel 2", "all 3
    wheels (identical)")."""
    if len(group) == 1:
        return f"wheel {group[0] + 1}"
    if len(group) == n:
        return f"all {n} wheels (identical)"
    return "wheels " + ", ".join(str(i + 1) for i in group) + " (identical)"


def draw_held(ax: Axes, t: np.ndarray, u: np.ndarray, **kw):
    """``u[k]`` held over ``[t[k], t[k+1])``: a staircase up to the last time ``t[len(u)]``."""
    u = np.asarray(u, dtype=float)
    if u.size == 0:
        return ax.plot([], [], **kw)
    return ax.step(np.asarray(t)[: u.size + 1], np.append(u, u[-1]), where="post", **kw)


def median_step(t: np.ndarray) -> float:
    """The median sample step of the times ``t`` (s); 0 for fewer than two samples."""
    return float(np.median(np.diff(t))) if len(t) > 1 else 0.0


def dt_text(t: np.ndarray) -> str:
    """The median sample step of ``t`` as text, in ms below a second ("5 ms", "1.5 s")."""
    dt = median_step(np.asarray(t))
    return f"{dt * 1e3:.3g} ms" if dt < 1.0 else f"{dt:.3g} s"


def robot_text(params: RobotParams) -> str:
    """The robot's parameters in one phrase."""
    text = (
        f"{params.n_wheels} wheels, m = {params.m:g} kg, Iz = {params.Iz:g} kg m², r = {params.r:g} m, "
        f"J = {params.J:g} kg m², limits {params.limits.tau_max:g} N m and {params.limits.omega_max:g} rad/s"
    )
    text += f", wheel friction {params.friction:g} N m s/rad" if params.friction else ""
    text += f", Coulomb {params.coulomb:g} N m" if params.coulomb else ""
    return text + (f", yaw damping {params.yaw_damping:g} N m s/rad" if params.yaw_damping else "")


def floor_log(y: np.ndarray) -> np.ndarray:
    """``|y|`` for a log axis (:func:`log_y` leaves zeros out), with round-off below 1e-12
    of the peak set to zero."""
    y = np.abs(np.asarray(y, dtype=float))
    peak = float(np.nanmax(y)) if y.size else 0.0
    return np.where(y > 1e-12 * peak, y, 0.0)


def log_y(ax: Axes) -> None:
    """A log y axis labelled at the decades only (minor labels collide on a short range)."""
    ax.set_yscale("log", nonpositive="mask")
    ax.yaxis.set_major_locator(LogLocator(numticks=6))
    ax.yaxis.set_minor_formatter(NullFormatter())


def hide_xticklabels(*axes: Axes) -> None:
    """No x tick labels and no x label on ``axes`` (panels stacked on a shared time axis)."""
    for ax in axes:
        ax.tick_params(labelbottom=False)
        ax.set_xlabel("")


def ensure_span(ax: Axes, y: np.ndarray, span: float) -> None:
    """A y view of ``ax`` at least ``span`` high (units of ``y``) about the data ``y``."""
    # A quantity that stays constant up to round-off (1e-17) must not autoscale into a wiggle.
    lo, hi = float(np.min(y)), float(np.max(y))
    if hi - lo < span:
        mid = 0.5 * (lo + hi)
        cur = ax.get_ylim()
        ax.set_ylim(min(cur[0], mid - span / 2), max(cur[1], mid + span / 2))
