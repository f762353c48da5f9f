"""Figures of identification: residuals of a fit, and an excitation's predicted motion.

matplotlib is imported inside the functions only, so ``import omnictrl`` does not load it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_residuals", "plot_excitation", "save"]


def _figure(rows: int, cols: int, figsize):
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
        try:
            matplotlib.use("Agg", force=False)
        except Exception:
            pass
    import matplotlib.pyplot as plt

    return plt.subplots(rows, cols, figsize=figsize, squeeze=False)


def save(fig: Any, path: str | Path) -> Path:
    """Save ``fig`` atomically as PNG and close it."""
    import matplotlib.pyplot as plt

    from ..fileio import savefig

    out = savefig(fig, path, dpi=110)
    plt.close(fig)
    return out


_GROUPS = {"wheel_angles": ("wheel angles", "rad"), "wheel_speeds": ("wheel speeds", "rad/s"), "gyro": ("yaw rate (gyro)", "rad/s"), "pose": ("pose X, Y, phi", "m, rad")}


def _column_label(channel: str, j: int) -> str:
    """The legend entry of column ``j`` of a channel, with its unit where the panel mixes units."""
    if channel == "pose":
        return ("X [m]", "Y [m]", "phi [rad]")[j]
    return {"wheel_angles": f"wheel {j + 1}", "wheel_speeds": f"wheel {j + 1}"}.get(channel, "gyro")


def plot_residuals(pred: dict, *, title: str = ""):
    """Measured vs predicted (left) and residuals (right) of one log, one row per channel.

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
    sizes = {"wheel_angles": n, "wheel_speeds": n, "gyro": 1, "pose": 3}
    chans = pred["channels"]
    fig, axes = _figure(len(chans), 2, (12, 2.6 * len(chans) + 0.8))
    t, y, yh = pred["t"], pred["y"], pred["yhat"]
    row = 0
    for i, ch in enumerate(chans):
        m = sizes[ch]
        name, unit = _GROUPS[ch]
        ax, axr = axes[i]
        for j in range(m):
            ok = np.isfinite(y[row + j])
            ax.plot(t[ok], y[row + j, ok], ".", ms=2, color=f"C{j}", alpha=0.5)
            ax.plot(t, yh[row + j], "-", lw=1, color=f"C{j}", label=_column_label(ch, j))
            axr.plot(t[ok], (y[row + j] - yh[row + j])[ok], ".", ms=2, color=f"C{j}")
        for a in pred.get("starts", [])[1:]:
            axr.axvline(t[a], color="0.85", lw=0.5, zorder=0)
        ax.set_ylabel(f"{name} [{unit}]", fontsize=8)
        if m > 1:
            ax.legend(fontsize=7, ncols=m, loc="upper right")
        axr.set_ylabel(f"residual [{unit}]", fontsize=8)
        axr.axhline(0.0, color="k", lw=0.6)
        row += m
    axes[0, 0].set_title("measured (dots) and predicted (lines)", fontsize=9)
    # Identification.write's title says why (each segment starts from its own fitted state).
    axes[0, 1].set_title("residual = measured - predicted" + (" (grey: segment starts)" if len(pred.get("starts", [])) > 1 else ""), fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def plot_excitation(ex: Any, *, title: str = ""):
    """An excitation: predicted path in the area (left), torques and wheel speeds (right).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig = plt.figure(figsize=(13, 5.5))
    gs = fig.add_gridspec(2, 2, width_ratios=[1, 1.6])
    ax = fig.add_subplot(gs[:, 0])
    w, d = ex.area
    ax.add_patch(Rectangle((-w / 2, -d / 2), w, d, fill=False, ec="r", lw=1.2, label=f"area {w:g} x {d:g} m"))
    ax.plot(ex.x[:, 0], ex.x[:, 1], lw=1, label="predicted centre path (nominal model)")
    ax.plot([0], [0], "ko", ms=4, label="start")
    ax.set_aspect("equal")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.legend(fontsize=7, loc="upper right")
    at = fig.add_subplot(gs[0, 1])
    aw = fig.add_subplot(gs[1, 1], sharex=at)
    lim = ex.params.limits if ex.params is not None else None
    tt = np.arange(ex.x.shape[0]) * ex.dt
    for i in range(ex.tau.shape[1]):
        at.step(ex.t, ex.tau[:, i], where="post", lw=0.8, label=f"tau{i + 1}")
        aw.plot(tt, ex.omega[:, i], lw=0.8, label=f"wheel {i + 1}")
    if lim is not None:
        for a, v in ((at, lim.tau_max), (aw, lim.omega_max)):
            if np.isfinite(v):
                a.axhline(v, color="r", ls="--", lw=0.8)
                a.axhline(-v, color="r", ls="--", lw=0.8)
    at.set_ylabel("torque [N m]")
    aw.set_ylabel("wheel speed [rad/s]")
    aw.set_xlabel("t [s]")
    at.legend(fontsize=7, ncols=4, loc="upper right")
    c = ex.check
    fig.suptitle(title or (f"{ex.kind} excitation, {ex.T:g} s ({ex.status}): torque {100 * c['torque / tau_max']:.0f} % of limit, "
                           f"wheel speed {100 * c['wheel speed / omega_max']:.0f} %, area {100 * max(c['|X| / half width'], c['|Y| / half depth']):.0f} %; log det FIM {ex.logdet:.3g}"), fontsize=9)
    fig.tight_layout()
    return fig
