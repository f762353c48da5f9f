"""Figures of a real-time run (:func:`omnictrl.realtime.run`): its timing, and the run with
where it stopped. :func:`omnictrl.realtime.plot_run` and :func:`omnictrl.realtime.plot_timing`
draw them (importing this module, and matplotlib, only when called)."""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

from ..errors import ConfigError
from ..trajectory import Trajectory
from .closedloop import plot_closed_loop
from .style import legend_right

if TYPE_CHECKING:
    from ..realtime.loop import RealtimeResult, RealtimeStats

__all__ = ["plot_run", "plot_timing"]


def _pct(a: np.ndarray, q: float) -> float:
    """The ``q``-th percentile of ``a``; 0 when ``a`` is empty."""
    return float(np.percentile(a, q)) if a.size else 0.0


def plot_timing(result: RealtimeResult, *, title: str = ""):
    """Histograms of a real-time run's timing: wake-up jitter and controller compute time
    (ms), with their p50, p99 and maximum marked, and the cycle time (deadline to command)
    over the run, on a scale set by the cycle times: the period is drawn when they come
    within half of it, else marked on the top edge with how far below it they stay. Returns
    ``(fig, axes)``."""
    rt = result.realtime
    if rt is None:
        raise ConfigError.field("result.realtime", None, "the statistics of a real-time run (omnictrl.realtime.run)")
    fig = Figure(figsize=(13, 4.2), layout="constrained")
    axes = fig.subplots(1, 3)
    per = rt.period * 1e3
    for ax, data, what in ((axes[0], rt.jitter, "wake-up jitter"), (axes[1], rt.compute, "controller compute time")):
        d = np.asarray(data) * 1e3
        ax.hist(d, bins=min(60, max(5, d.size // 5)), color="C0", alpha=0.8)
        for q, c in ((50, "C1"), (99, "C3")):
            v = _pct(d, q)
            ax.axvline(v, color=c, ls="--", lw=1.2, label=f"p{q} {v:.3f} ms")
        ax.axvline(d.max() if d.size else 0.0, color="k", ls=":", lw=1.0, label=f"max {d.max() if d.size else 0.0:.3f} ms")
        ax.set_xlabel(f"{what} [ms]")
        ax.set_ylabel("samples [-]")
        ax.legend(loc="upper left", bbox_to_anchor=(0.0, -0.18), ncols=3, fontsize=8, frameon=False)
    t = np.arange(rt.cycle.size) * rt.period
    cyc = np.asarray(rt.cycle, dtype=float) * 1e3
    top = float(cyc.max()) if cyc.size else 0.0
    axes[2].plot(t, cyc, ".", ms=2, color="C0", label="cycle time (deadline to command written)")
    # The cycle times set the scale; the period is drawn when they come near it, else marked
    # on the top edge (a 50 ms line over 1-10 ms cycles squashed them into a fifth).
    if top >= 0.5 * per or not top > 0:
        axes[2].axhline(per, color="r", lw=1.0, label=f"period {per:g} ms")
        axes[2].set_ylim(0.0, 1.1 * max(per, top))
    else:
        axes[2].set_ylim(0.0, 1.15 * top)
        axes[2].plot([0.98], [0.985], "^", color="r", ms=6, transform=axes[2].transAxes, clip_on=False, ls="none",
                     label=f"period {per:g} ms, above the view (cycles up to {100 * top / per:.0f} % of it)")
    axes[2].set_xlabel("time [s]")
    axes[2].set_ylabel("cycle time [ms]")
    axes[2].legend(loc="upper left", bbox_to_anchor=(0.0, -0.18), ncols=1, fontsize=8, frameon=False)
    head = title or result.name
    fig.suptitle(f"{head}: {rt.outcome}, {rt.late} late of {rt.jitter.size} samples, {rt.held_samples} without a new measurement", fontsize=10)
    return fig, list(axes)


def _stale(rt: RealtimeStats, n_states: int) -> np.ndarray:
    """The states whose measurement, though new, was made long before its sample: older than
    the run's median age by more than half a period (the last datagram of a plant that was
    killed, a burst delayed on the link). Their error is one the plant never had at the
    sample time."""
    out = np.zeros(n_states, dtype=bool)
    age = np.asarray(rt.age, dtype=float)
    fresh = np.asarray(rt.fresh, dtype=bool)
    if age.size and fresh.any():
        k = min(age.size, n_states)
        out[:k] = fresh[:k] & (age[:k] > float(np.median(age[fresh])) + 0.5 * rt.period)
    return out


def _plant_error(result: RealtimeResult, t: np.ndarray, ref: np.ndarray) -> np.ndarray | None:
    """The plant's own position error at the sample times ``t`` (m): its record (``fine``)
    interpolated, NaN outside it; None when the IO kept no record of its own."""
    fine = result.fine
    if fine is None or fine.name != "plant (as received)" or fine.t.size < 2:
        return None
    err = np.full(t.size, np.nan)
    ok = (t >= fine.t[0]) & (t <= fine.t[-1])
    x = np.interp(t[ok], fine.t, fine.x[:, 0])
    y = np.interp(t[ok], fine.t, fine.x[:, 1])
    err[ok] = np.hypot(x - ref[ok, 0], y - ref[ok, 1])
    return err


def _metrics(result: RealtimeResult) -> str:
    """Which error is which, with the figures the console prints: the plant at the sample
    times (the tracking error) and as measured."""
    rt = result.realtime
    upto = f", up to the last measurement at t = {rt.last_measurement_time:.3f} s" if rt.outcome != "completed" and rt.last_measurement_time is not None else ""
    plant = (f"RMSE {rt.plant_rmse * 1e3:.3g} mm, max {rt.plant_max_error * 1e3:.3g} mm" if math.isfinite(rt.plant_rmse)
             else "n/a (no plant record)")
    rmse, mx = (rt.measured_rmse, rt.measured_max_error) if math.isfinite(rt.measured_rmse) else (result.position_rmse, result.position_max_error)
    mask = result._tracked()
    n = rt.measured_states or (int(np.sum(mask)) if isinstance(mask, np.ndarray) else result.trajectory.x.shape[0])
    window = ""
    if rt.windowed:
        t = result.trajectory.t
        window = f"; drawn: the newest {t[-1] - t[0]:.4g} s of the {rt.samples * rt.period:.4g} s run (the errors are over the whole run)"
    return (
        f"tracking error (the plant at the sample times{upto}) {plant}; as measured (the state each sample used, against the "
        f"reference at the sample time, over the {n} states with a new measurement) RMSE {rmse * 1e3:.3g} mm, max {mx * 1e3:.3g} mm{window}"
    )


def plot_run(result: RealtimeResult, params, *, title: str = ""):
    """:func:`omnictrl.plotting.plot_closed_loop` of a real-time run, with where it stopped.

    The run is drawn up to its last state with a new measurement (a held measurement at the
    end, after the plant stopped answering or at an interrupt, would show an error the plant
    never had). The error panel draws the plant's own error at the sample times (its record
    interpolated: the tracking error) next to the error as measured; the title names both,
    with the figures the console prints. The scales (error axes, path colour, zoom) are set
    by the states with a current measurement: held states and stale ones (a new measurement
    made over half a period before the median age, as the last datagram of a killed plant)
    are marked on the error panel, on its edge when the view clips them. A run stopped by the
    watchdog or an interrupt has a vertical line at the stop on every time axis, named in its
    legend, and the torques sent after the last new measurement are drawn dashed on a shaded
    span, labelled "commanded (no plant)" after a watchdog stop (nothing showed a plant
    applying them) or "commanded (not measured)" after an interrupt. Returns ``(fig, axes)``
    as ``plot_closed_loop``.
    """
    rt = result.realtime
    if rt is None:
        raise ConfigError.field("result.realtime", None, "the statistics of a real-time run (omnictrl.realtime.run)")
    tr = result.trajectory
    t = tr.t
    tracked = None if rt.tracked is None or len(rt.tracked) != len(t) else np.asarray(rt.tracked, dtype=bool)
    e = len(t) - 1 if tracked is None or not tracked.any() else int(np.flatnonzero(tracked)[-1])
    shown = result
    if 1 <= e < len(t) - 1:
        shown = dataclasses.replace(
            result,
            trajectory=Trajectory(t=t[: e + 1], x=tr.x[: e + 1], u=tr.u[:e], omega=tr.omega[: e + 1], name=tr.name),
            reference=result.reference[: e + 1], measured=result.measured[:e], commanded=result.commanded[:e], status=list(result.status[:e]),
            solve_times=result.solve_times[:e], messages=list(result.messages[:e]), realtime=dataclasses.replace(rt, tracked=tracked[: e + 1]),
        )
    else:
        e = len(t) - 1
    current = (np.ones(e + 1, dtype=bool) if tracked is None else tracked[: e + 1].copy()) & ~_stale(rt, e + 1)
    if not current.any():
        current[:] = True
    fig, axes = plot_closed_loop(shown, params, title=title, scaled=current, excluded="held or stale", metrics=_metrics(result),
                                 plant_error=_plant_error(result, t[: e + 1], result.reference[: e + 1]))
    _, ax_e, ax_t, _, _, ax_w, ax_he = axes
    if e < len(t) - 1:
        no_plant = rt.outcome == "watchdog"
        what = "commanded (no plant)" if no_plant else "commanded (not measured)"
        ax_t.axvspan(t[e], t[-1], color="0.88", zorder=0)
        u = np.vstack([tr.u[e:], tr.u[-1:]])
        for i in range(u.shape[1]):
            ax_t.step(t[e:], u[:, i], where="post", ls="--", lw=1, color=f"C{i}", alpha=0.7, label=what + " (shaded)" if i == 0 else None)
    if rt.outcome != "completed" and rt.stop_time is not None:
        # Named in the legends, beside the axes (a text along the line lay over the torques).
        what = {"watchdog": f"watchdog: safe stop at {rt.stop_time:.3f} s", "interrupted": f"interrupted at {rt.stop_time:.3f} s"}[rt.outcome]
        for ax in (ax_e, ax_he, ax_t, ax_w):
            ax.axvline(rt.stop_time, color="darkred", ls="-.", lw=1.2, label=what)
        ax_w.set_xlim(min(ax_w.get_xlim()[0], t[0]), max(ax_w.get_xlim()[1], t[-1] + 0.02 * (t[-1] - t[0])))
    if e < len(t) - 1 or (rt.outcome != "completed" and rt.stop_time is not None):
        for ax in (ax_e, ax_he, ax_t, ax_w):
            legend_right(ax)
    return fig, axes
