"""The figure of a loop's spread over the members of a plant family."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ..errors import ConfigError
from .style import legend_below

__all__ = ["plot_family_spread"]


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
    from ..robustness import REFERENCES, SETTLE, FamilyRun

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
    legend_below(ax_t, ncols=min(6, len(pairs)))
    if ax_e.get_lines():
        legend_below(ax_e, ncols=min(4, len(ax_e.get_lines())))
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
    legend_below(ax_b, ncols=len(pipes))
    raised = [f"{r.member}/{r.pipeline}" for r, res in runs if res is None]
    first = pairs[0][0]
    ref = REFERENCES.get(first.reference, (first.reference,))[0]
    fig.suptitle((title or f"{first.controller} on {len(members)} family members, {ref}, from rest")
                 + (f"; raised: {', '.join(raised)}" if raised else ""), fontsize=11)
    return fig, [ax_t, ax_e, ax_b]
