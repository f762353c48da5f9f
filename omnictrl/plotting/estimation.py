"""The figure of a state estimate against the truth: errors with their 3-sigma bounds, and the NEES."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ..errors import ConfigError
from .style import legend_below, legend_right, suptitle

__all__ = ["plot_estimation"]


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
    legend_below(ax_p, ncols=1)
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
        legend_below(ax, ncols=1 if clipped else 2)
        ax.set_xlabel("t [s]")
    if has_d:
        ax_d = fig.add_subplot(gs[2, :], sharex=ax_xy)
        for i in range(es.d.shape[1]):
            ax_d.plot(t, es.d[:, i], color=f"C{i}", lw=1.0, label=f"wheel {i + 1}")
        ax_d.set_ylabel("estimated torque disturbance d [N m]")
        ax_d.set_xlabel("t [s]")
        ax_d.set_title("disturbance estimate (the plant acts as if it received u + d)", fontsize=10)
        legend_right(ax_d)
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
    suptitle(fig, head + (": " + title if title else ""), fontsize=10)
    return fig, axes
