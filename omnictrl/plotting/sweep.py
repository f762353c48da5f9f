"""Figures of tuning sweeps: the bandwidth x phase-margin trade-offs and a Monte Carlo over plant
uncertainty.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import FixedLocator, FuncFormatter, MaxNLocator, NullLocator

from .style import SMALL, legend_right, suptitle
from .wheels import draw_limit

__all__ = ["plot_sweep", "plot_monte_carlo"]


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
    suptitle(fig, head + ("\n" + _task_text(task) if task is not None else ""), fontsize=10)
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
        legend_right(axes[1])
    axes[1].set_xlabel("plant Iz / model Iz [-]")
    axes[1].set_ylabel("peak torque [N m]")
    axes[2].hist(e, bins=20)
    axes[2].axvline(np.median(e) if e.size else 0.0, color="k", lw=1, label=f"median {np.median(e) if e.size else math.nan:.3g} mm")
    axes[2].yaxis.set_major_locator(MaxNLocator(integer=True))
    axes[2].set_xlabel("position RMSE [mm]")
    axes[2].set_ylabel("number of plants [-]")
    legend_right(axes[2])
    for ax in axes:
        ax.grid(True, alpha=0.3)
    design = sorted({(float(r["bandwidth"]), float(r["phase_margin"])) for r in ok})
    dtxt = f" (PI designed for {design[0][0]:g} rad/s, PM {design[0][1]:g} deg)" if len(design) == 1 else ""
    head = (
        f"Monte Carlo over plant uncertainty{dtxt}: {len(ok)} plants, RMSE median {np.median(e) if e.size else math.nan:.3g} mm, "
        f"max {e.max() if e.size else math.nan:.3g} mm"
    )
    suptitle(fig, head + ("\n" + _task_text(task) if task is not None else ""), fontsize=10)
    return fig, axes
