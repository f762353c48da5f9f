"""Figures of the wheel-speed PI loop: its Bode plot per mode and its body-velocity steps."""

from __future__ import annotations

import math

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from .style import SMALL, hide_xticklabels, legend_below, median_step, suptitle

__all__ = ["plot_loop_bode", "plot_step_comparison"]


def _fmt(v: float, scale: float = 1.0, digits: str = ".3g") -> str:
    return "n/a" if v is None or not np.isfinite(v) else format(v * scale, digits)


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
    hide_xticklabels(ax_m)
    ax_m.set_title("loop gain |L| per mode (dots: crossovers) and sensitivity |S|", fontsize=10)
    same = all(np.allclose(ph, phases[0], atol=1e-6) for ph in phases)
    ax_p.set_title("phase of L (the same for every mode: the modes differ in gain only)" if same and len(phases) > 1 else "phase of L per mode", fontsize=10)
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    fig.legend(handles=handles, labels=[h.get_label() for h in handles], loc="outside lower center", ncols=2, fontsize=SMALL)
    where = f", loop sampled every {dt * 1e3:g} ms" if dt else ""
    suptitle(fig, f"wheel-speed PI loop{where}: kp = {report.gains.kp:.4g} N m s/rad, ki = {report.gains.ki:.4g} N m/rad", fontsize=10)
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
                ax.axvspan(a, b + median_step(np.asarray(t_nl)), color=colour, alpha=0.15, lw=0, label=None)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    legend_below(ax, ncols=1)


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
    suptitle(fig, "\n".join([title or "step in the desired body velocity, linear design against the nonlinear loop", *lines]), fontsize=10, color="darkred" if bad else "k")
    return fig, (axes if rotation is not None else axes[0])
