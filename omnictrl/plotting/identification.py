"""Figures of identification: residuals of a fit, and an excitation's predicted motion.

The figures keep the rules of :mod:`omnictrl.plotting` (one unit per axis, legends outside
the data, scales set by the data). They are importable from :mod:`omnictrl.identification.plots`
too, as before.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from ..fileio import savefig
from .style import legend_below, legend_right, suptitle
from .wheels import draw_limit

__all__ = ["plot_residuals", "plot_excitation", "save"]


def _figure(figsize) -> Any:
    """A figure of its own (not pyplot's: no global state, no backend needed), laid out by
    constrained layout, which makes room for the legends beside the panels."""
    return Figure(figsize=figsize, layout="constrained")


def save(fig: Any, path: str | Path) -> Path:
    """Save ``fig`` atomically as PNG (and close it, if pyplot manages it)."""
    out = savefig(fig, path, dpi=110)
    plt = sys.modules.get("matplotlib.pyplot")
    if plt is not None:
        plt.close(fig)
    return out


#: The rows of a channel: (name, unit, its columns): the pose's X and Y (m) and its heading
#: (rad) on rows of their own, one unit per axis.
_ROWS = {
    "wheel_angles": lambda n: [("wheel angles", "rad", list(range(n)))],
    "wheel_speeds": lambda n: [("wheel speeds", "rad/s", list(range(n)))],
    "gyro": lambda n: [("yaw rate (gyro)", "rad/s", [0])],
    "pose": lambda n: [("pose X, Y", "m", [0, 1]), ("pose heading phi", "rad", [2])],
}
_SIZES = {"wheel_angles": None, "wheel_speeds": None, "gyro": 1, "pose": 3}


def _column_label(channel: str, j: int) -> str:
    """The legend entry of column ``j`` of a channel."""
    if channel == "pose":
        return ("X", "Y", "phi")[j]
    return {"wheel_angles": f"wheel {j + 1}", "wheel_speeds": f"wheel {j + 1}"}.get(channel, "gyro")


def plot_residuals(pred: dict, *, title: str = ""):
    """Measured vs predicted (left) and residuals (right) of one log, one row per channel
    (the pose on two: X and Y in m, the heading in rad), each row's legend beside its
    residual panel, outside the data.

    Parameters
    ----------
    pred : dict
        One entry of :attr:`Identification.predictions` (``t``, ``y``, ``yhat``, ``channels``,
        ``log``, ``starts`` the segment start rows: under multiple shooting each segment is
        predicted from its own fitted initial state, so prediction and residual jump there).

    Returns
    -------
    matplotlib.figure.Figure
    """
    log = pred["log"]
    n = log.n
    chans = pred["channels"]
    rows, first = [], 0
    for ch in chans:
        for name, unit, cols in _ROWS[ch](n):
            rows.append((ch, name, unit, [first + j for j in cols], cols))
        first += _SIZES[ch] or n
    fig = _figure((12.5, 2.6 * len(rows) + 0.8))
    axes = fig.subplots(len(rows), 2, squeeze=False, sharex=True)
    t, y, yh = pred["t"], pred["y"], pred["yhat"]
    for i, (ch, name, unit, where, cols) in enumerate(rows):
        ax, axr = axes[i]
        handles = []
        for r, j in zip(where, cols):
            c = f"C{j}"
            ok = np.isfinite(y[r])
            ax.plot(t[ok], y[r, ok], ".", ms=2, color=c, alpha=0.5)
            ax.plot(t, yh[r], "-", lw=1, color=c)
            axr.plot(t[ok], (y[r] - yh[r])[ok], ".", ms=2, color=c)
            handles.append(Line2D([], [], color=c, marker=".", lw=1, label=_column_label(ch, j)))
        for a in pred.get("starts", [])[1:]:
            axr.axvline(t[a], color="0.85", lw=0.5, zorder=0)
        ax.set_ylabel(f"{name} [{unit}]", fontsize=8)
        axr.set_ylabel(f"residual [{unit}]", fontsize=8)
        axr.axhline(0.0, color="k", lw=0.6)
        if len(handles) > 1:  # which colour is which, for both panels of the row
            axr.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=7)
    axes[0, 0].set_title("measured (dots) and predicted (lines)", fontsize=9)
    # Identification.write's title says why (each segment starts from its own fitted state).
    axes[0, 1].set_title("residual = measured - predicted" + (" (grey: segment starts)" if len(pred.get("starts", [])) > 1 else ""), fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def plot_excitation(ex: Any, *, title: str = ""):
    """An excitation: predicted path in the area (left), torques and wheel speeds against
    their limits (right). The path sets its panel's scale: the area is drawn whole when the
    path reaches half of it, else the view is the path's and the legend says how much of
    the area it uses.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = _figure((13, 5.5))
    gs = fig.add_gridspec(2, 2, width_ratios=[1, 1.6])
    ax = fig.add_subplot(gs[:, 0])
    w, d = ex.area
    c = ex.check
    reach = max(c["|X| / half width"], c["|Y| / half depth"])
    whole = reach >= 0.5
    ax.add_patch(Rectangle((-w / 2, -d / 2), w, d, fill=False, ec="r", lw=1.2,
                           label=f"area {w:g} x {d:g} m" + ("" if whole else f" (beyond the view: the path reaches {100 * reach:.0f} % of its half-sides)")))
    ax.plot(ex.x[:, 0], ex.x[:, 1], lw=1, label="predicted centre path (nominal model)")
    ax.plot([0], [0], "ko", ms=4, label="start")
    ax.set_aspect("equal", adjustable="box")
    if whole:
        ax.set_xlim(-0.55 * w, 0.55 * w)
        ax.set_ylim(-0.55 * d, 0.55 * d)
    else:
        x0, x1 = float(ex.x[:, 0].min()), float(ex.x[:, 0].max())
        y0, y1 = float(ex.x[:, 1].min()), float(ex.x[:, 1].max())
        half = 0.55 * max(x1 - x0, y1 - y0, 1e-6)
        cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        ax.set_xlim(cx - half, cx + half)
        ax.set_ylim(cy - half, cy + half)
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.grid(True, alpha=0.3)
    legend_below(ax, ncols=1)
    at = fig.add_subplot(gs[0, 1])
    aw = fig.add_subplot(gs[1, 1], sharex=at)
    lim = ex.params.limits if ex.params is not None else None
    tt = np.arange(ex.x.shape[0]) * ex.dt
    for i in range(ex.tau.shape[1]):
        # Each row held over its sample, up to the end of the schedule.
        at.step(np.append(ex.t, ex.t[-1] + ex.dt), np.append(ex.tau[:, i], ex.tau[-1, i]), where="post", lw=0.8, color=f"C{i}", label=f"wheel {i + 1}")
        aw.plot(tt, ex.omega[:, i], lw=0.8, color=f"C{i}", label=f"wheel {i + 1}")
    if lim is not None:
        draw_limit(at, lim.tau_max, unit="N m")
        draw_limit(aw, lim.omega_max, unit="rad/s")
    at.set_ylabel("torque [N m]")
    aw.set_ylabel("wheel speed [rad/s]")
    aw.set_xlabel("t [s]")
    at.tick_params(labelbottom=False)
    for a in (at, aw):
        a.grid(True, alpha=0.3)
        legend_right(a)
    suptitle(fig, title or (f"{ex.kind} excitation, {ex.T:g} s ({ex.status}): torque {100 * c['torque / tau_max']:.0f} % of limit, "
                             f"wheel speed {100 * c['wheel speed / omega_max']:.0f} %, area {100 * reach:.0f} %; log det FIM {ex.logdet:.3g}"), fontsize=9)
    return fig
