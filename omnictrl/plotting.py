"""Figures. Every function returns ``(fig, axes)`` and never calls ``plt.show()``.

Figures are built with :class:`matplotlib.figure.Figure` directly, not through pyplot, so they
work on headless machines and leave no global state behind; save them with ``fig.savefig``.
"""

from __future__ import annotations

import math
import textwrap
from typing import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon

from .geometry import footprint_radius
from .params import Limits, RobotParams
from .trajectory import Trajectory

__all__ = [
    "footprint_radius",
    "draw_robot",
    "plot_path",
    "plot_xy",
    "plot_states",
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
]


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
    style: str = "-",
) -> tuple[Figure, Axes]:
    """:func:`plot_path` for sampled times ``t`` (K,) and states or poses ``x`` (K, >= 3)."""
    if ax is None:
        fig = Figure(figsize=(6, 6), layout="constrained")
        ax = fig.add_subplot()
    else:
        fig = ax.figure
    ax.plot(x[:, 0], x[:, 1], style, color=color, lw=1.5, label=label)
    idx = np.unique(np.linspace(0, len(t) - 1, max(n_poses, 1)).round().astype(int)) if n_poses > 0 else []
    anchors: list[tuple[np.ndarray, list[str]]] = []  # poses that coincide share one label
    for j, i in enumerate(idx):
        draw_robot(ax, params, x[i, :3], color=color, alpha=0.35 + 0.6 * (j + 1) / len(idx))
        for pos, labels in anchors:
            if np.hypot(*(x[i, :2] - pos)) < footprint_radius(params):
                labels.append(f"{t[i]:.3g}")
                break
        else:
            anchors.append((x[i, :2], [f"{t[i]:.3g}"]))
    for pos, labels in anchors:
        ax.annotate(", ".join(labels) + " s", pos, textcoords="offset points", xytext=(6, -12), fontsize=7)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.grid(True, alpha=0.3)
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
        fig = Figure(figsize=(6, 6))
        axes = list(fig.subplots(3, 1, sharex=True))
    else:
        axes = list(axes)
        fig = axes[0].figure
    for ax, i, lab in zip(axes, range(3), ("X [m]", "Y [m]", "phi [rad]")):
        ax.plot(traj.t, traj.x[:, i], label=label, **style)
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
        _min_span(ax, traj.x[:, i], min_span)
    axes[-1].set_xlabel("t [s]")
    return fig, axes


def plot_case(traj: Trajectory, params: RobotParams, *, title: str = "") -> tuple[Figure, list[Axes]]:
    """The paper's case figure: (A) XY path with footprints, (B) X, Y, phi against time."""
    fig = Figure(figsize=(12, 5.5), layout="constrained")
    gs = fig.add_gridspec(3, 2, width_ratios=[1.15, 1])
    ax_path = fig.add_subplot(gs[:, 0])
    ax_states = [fig.add_subplot(gs[i, 1]) for i in range(3)]
    plot_path(traj, params, ax=ax_path)
    ax_path.set_title("A) X-Y position")
    plot_states(traj, axes=ax_states)
    for ax in ax_states[:-1]:
        ax.tick_params(labelbottom=False)
    ax_states[0].set_title("B) X, Y and orientation phi")
    if title:
        fig.suptitle(title)
    return fig, [ax_path, *ax_states]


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
    (zero-order hold); otherwise both are sampled at ``t``. ``report`` (a
    :class:`~omnictrl.limits.LimitReport`) shades and annotates the violations.
    """
    fig = Figure(figsize=(8, 5.5), layout="constrained")
    ax_t, ax_w = fig.subplots(2, 1, sharex=True)
    draw_wheel_signals(ax_t, ax_w, t, tau, omega, limits, hold=hold, report=report)
    if title:
        fig.suptitle(title)
    return fig, [ax_t, ax_w]


def draw_limit(ax: Axes, limit: float, *, label: str | None = "limit") -> None:
    """The symmetric limit ``+-limit`` as red dashes (nothing for an infinite limit)."""
    if math.isfinite(limit):
        for sgn in (1, -1):
            ax.axhline(sgn * limit, color="r", ls="--", lw=1, label=label if sgn > 0 else None)


def annotate_limit_check(ax: Axes, check, *, scale: float = 1.0, pad: float = 0.0) -> None:
    """Shade the violation intervals of ``check`` (a :class:`~omnictrl.limits.LimitCheck`), mark
    its worst sample with the ratio, and state the count, worst and first time in the title.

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
    ax.plot([check.t_worst], [y], marker="v" if y > 0 else "^", color="darkred", ms=7, zorder=5)
    lo, hi = ax.get_xlim()
    right = check.t_worst > 0.5 * (lo + hi)
    ax.annotate(
        f"worst {check.ratio_text}",
        (check.t_worst, y),
        textcoords="offset points",
        xytext=(-6 if right else 6, -12 if y > 0 else 4),
        ha="right" if right else "left",
        fontsize=8,
        color="darkred",
        annotation_clip=False,
    )
    verb = "SATURATED" if check.kind == "saturation" else "OVER THE LIMIT"
    text = (
        f"{check.quantity} {verb}: {check.violations} of {check.samples} samples, worst {check.ratio_text} "
        f"(wheel {check.wheel_worst}) at t = {check.t_worst:.4g} s, first at {check.t_first:.4g} s"
    )
    old = ax.get_title()
    ax.set_title((old + "\n" if old else "") + text, fontsize=8, color="darkred" if check.kind == "limit" else "darkorange")


def _pad(t: np.ndarray) -> float:
    return float(np.median(np.diff(t))) if len(t) > 1 else 0.0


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
) -> None:
    """Draw torques and wheel speeds into two given axes, with limits and shaded violations.

    With ``report`` (a :class:`~omnictrl.limits.LimitReport`) the violations are shaded and the
    worst sample annotated with its ratio, count and first time; ``torque_violations`` and
    ``speed_violations`` are then ignored."""
    n = tau.shape[1]
    for i in range(n):
        if hold:
            ax_t.step(t[:-1], tau[:, i], where="post", label=f"tau{i + 1}")
        else:
            ax_t.plot(t, tau[:, i], label=f"tau{i + 1}")
        ax_w.plot(t, omega[:, i], label=f"omega{i + 1}")
    if limits is not None:
        draw_limit(ax_t, limits.tau_max)
        draw_limit(ax_w, limits.omega_max)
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
    for ax in (ax_t, ax_w):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8, ncols=n + 1)


def plot_feasibility(report, params: RobotParams) -> tuple[Figure, list[Axes]]:
    """A :class:`~omnictrl.inverse.FeasibilityReport`: path, torques and wheel speeds with limits."""
    fig, ax_p, ax_t, ax_w = _path_and_wheels_figure()
    plot_xy(report.t, report.x, params, ax=ax_p, label=report.name)
    ax_p.set_title(f"path: {report.name}")
    draw_wheel_signals(
        ax_t,
        ax_w,
        report.t,
        report.tau,
        report.omega,
        report.limits,
        report=report.limit_report,
    )
    fig.suptitle(report.verdict if len(report.verdict) < 140 else report.verdict[:137] + "...", fontsize=9)
    return fig, [ax_p, ax_t, ax_w]


def plot_replay(replay, *, title: str = "") -> tuple[Figure, list[Axes]]:
    """A :class:`~omnictrl.inverse.ReplayResult`: X, Y, phi of the replay against the
    reference, the deviation from it, the applied (and requested) torques and the wheel speeds
    with their limits and violations; the title says whether the torques were saturated."""
    tr = replay.trajectory
    fig = Figure(figsize=(13, 7.5), layout="constrained")
    gs = fig.add_gridspec(3, 2)
    ax_s = [fig.add_subplot(gs[i, 0]) for i in range(3)]
    ax_d = fig.add_subplot(gs[0, 1], sharex=ax_s[0])
    ax_t = fig.add_subplot(gs[1, 1], sharex=ax_s[0])
    ax_w = fig.add_subplot(gs[2, 1], sharex=ax_s[0])
    plot_states(tr, axes=ax_s, label=f"replay ({'saturated' if replay.saturated else 'unsaturated'})")
    for ax, i in zip(ax_s, range(3)):
        ax.plot(tr.t, replay.reference[:, i], "k--", lw=1, label="reference")
    ax_s[0].legend(fontsize=8)
    for ax in ax_s[:-1]:
        ax.tick_params(labelbottom=False)
    pe, he = replay.position_deviation, replay.heading_deviation
    ax_d.plot(tr.t, pe, label=f"position [m], max {pe.max():.3g}")
    ax_d.plot(tr.t, np.abs(he), label=f"|heading| [rad], max {np.abs(he).max():.3g}")
    ax_d.set_ylabel("deviation from reference")
    ax_d.set_title("deviation of the replay from the reference")
    ax_d.grid(True, alpha=0.3)
    ax_d.legend(fontsize=8)
    if replay.saturated:
        for i in range(tr.n_wheels):
            ax_t.step(tr.t[:-1], replay.requested[:, i], where="post", color=f"C{i}", lw=0.8, ls=":", label=f"requested {i + 1}" if i == 0 else None)
    draw_wheel_signals(ax_t, ax_w, tr.t, tr.u, tr.omega, replay.limits, hold=True, report=replay.limits_report)
    ax_t.set_ylabel("applied torque [N m]")
    ax_t.tick_params(labelbottom=False)
    mode = "torques SATURATED at the limit" if replay.saturated else "torques UNSATURATED (applied beyond the limit as requested)"
    fig.suptitle((title + ": " if title else "") + f"open-loop replay, {mode}; max deviation from the reference {pe.max():.3g} m", fontsize=10)
    return fig, [*ax_s, ax_d, ax_t, ax_w]


def plot_plan(result, params: RobotParams, *, limits: Limits | None = None, replay: Trajectory | None = None) -> tuple[Figure, list[Axes]]:
    """A :class:`~omnictrl.planning.PlanResult`: path among the obstacles with footprints,
    torques against their limits, wheel speeds; the fine replay on top (``replay``, or the
    one of the plan's own check), with the point of least clearance marked (red when it is
    short of the margin) and the check's failures, if any, written on the figure."""
    from matplotlib.patches import Circle as _Circle

    fig, ax_p, ax_t, ax_w = _path_and_wheels_figure()
    tr = result.trajectory
    pr = result.problem
    ver = getattr(result, "verification", None)
    if replay is None and ver is not None:
        replay = ver.replay
    rr = footprint_radius(params) if pr.robot_radius is None else pr.robot_radius
    for j, o in enumerate(pr.obstacles):
        ax_p.add_patch(_Circle((o.x, o.y), o.radius, color="0.35", alpha=0.8))
        ax_p.add_patch(_Circle((o.x, o.y), o.radius + rr + pr.margin, fill=False, ls=":", ec="0.35"))
        ax_p.annotate(f"obstacle {j}", (o.x, o.y), ha="center", va="center", fontsize=7, color="w")
    plot_xy(tr.t, tr.x, params, ax=ax_p, label="plan (nodes)", n_poses=6, style=".-")
    if replay is not None:
        ax_p.plot(replay.x[:, 0], replay.x[:, 1], "C1--", lw=1, label="replay (fine RK4)")
    if ver is not None and ver.clearance_point is not None:
        short = ver.min_clearance < pr.margin
        ax_p.plot(*ver.clearance_point, "o", ms=8, mfc="none", mec="r" if short else "k", mew=1.5,
                  label=f"least clearance {ver.min_clearance:.3g} m (obstacle {ver.clearance_obstacle}, t = {ver.clearance_time:.3g} s)" + (" < margin" if short else ""))
    for wp in pr.waypoints:
        ax_p.plot(wp.x, wp.y, "k*", ms=10)
    ax_p.plot(*pr.start[:2], "go", label="start")
    ax_p.plot(*pr.goal[:2], "rx", ms=9, label="goal")
    ax_p.legend(fontsize=8, loc="best")
    ax_p.set_title(f"{pr.objective.value} plan: T = {result.T:.3f} s ({result.status.value})")
    draw_wheel_signals(ax_t, ax_w, tr.t, tr.u, tr.omega, limits, hold=True)
    if replay is not None and limits is not None and math.isfinite(limits.omega_max):
        over = np.abs(replay.omega) > limits.omega_max * (1 + (ver.limit_tol if ver is not None else 0.0))
        if over.any():
            k, i = np.nonzero(over)
            ax_w.plot(replay.t[k], replay.omega[k, i], "r.", ms=2, label="replay over the limit")
            ax_w.legend(fontsize=8)
    if ver is not None:
        head = ("check passed: " if ver.passed else "CHECK FAILED: ") + ver.line()[len("replay: "):]
        ax_w.set_title(textwrap.fill(head, 110), fontsize=7, color="k" if ver.passed else "r")
    fig.suptitle(f"{result.solver} / {result.method}, N = {pr.N}: {result.message}"[:150], fontsize=9)
    return fig, [ax_p, ax_t, ax_w]


def _path_and_wheels_figure():
    fig = Figure(figsize=(13, 5.5), layout="constrained")
    gs = fig.add_gridspec(2, 2, width_ratios=[1, 1.3])
    ax_p = fig.add_subplot(gs[:, 0])
    ax_t = fig.add_subplot(gs[0, 1])
    ax_w = fig.add_subplot(gs[1, 1], sharex=ax_t)
    return fig, ax_p, ax_t, ax_w


def plot_closed_loop(result, params: RobotParams, *, title: str = "") -> tuple[Figure, list[Axes]]:
    """A :class:`~omnictrl.closedloop.ClosedLoopResult`: path against the reference, tracking
    errors over time, applied torques and wheel speeds (at the plant's step) with their limits
    and violations shaded and annotated, and a histogram of solve times."""
    fig = Figure(figsize=(13, 10.5), layout="constrained")
    gs = fig.add_gridspec(4, 2, width_ratios=[1, 1.2])
    ax_p = fig.add_subplot(gs[:2, 0])
    ax_e = fig.add_subplot(gs[0, 1])
    ax_t = fig.add_subplot(gs[1, 1], sharex=ax_e)
    ax_w = fig.add_subplot(gs[2, 1], sharex=ax_e)
    ax_h = fig.add_subplot(gs[3, 1])
    ax_s = fig.add_subplot(gs[2, 0], sharex=ax_e)
    ax_h2 = fig.add_subplot(gs[3, 0])
    ax_h2.set_axis_off()
    tr = result.trajectory
    rep = result.limits_report
    ax_p.plot(result.reference[:, 0], result.reference[:, 1], "k--", lw=1, label="reference")
    plot_xy(tr.t, tr.x, params, ax=ax_p, label="robot", n_poses=5)
    ax_p.legend(fontsize=8)
    ax_p.set_title("path")
    ax_e.plot(tr.t, result.position_error * 1e3, label="position error [mm]")
    ax_e.plot(tr.t, np.degrees(result.heading_error), label="heading error [deg]")
    ax_e.set_ylabel("error")
    ax_e.grid(True, alpha=0.3)
    ax_e.legend(fontsize=8)
    for i in range(tr.n_wheels):
        ax_t.step(tr.t[:-1], tr.u[:, i], where="post", label=f"tau{i + 1}")
    draw_limit(ax_t, result.limits_tau)
    pad = _pad(tr.t)
    annotate_limit_check(ax_t, rep.checks.get("torque"), pad=pad)
    annotate_limit_check(ax_t, rep.checks.get("requested torque"), pad=pad)
    ax_t.set_ylabel("applied torque [N m]")
    ax_t.grid(True, alpha=0.3)
    ax_t.legend(fontsize=8, ncols=tr.n_wheels + 1, loc="best")
    fine = result.fine
    for i in range(fine.n_wheels):
        ax_w.plot(fine.t, fine.omega[:, i], lw=1, label=f"omega{i + 1}")
    draw_limit(ax_w, result.limits_omega)
    annotate_limit_check(ax_w, rep.checks.get("wheel speed"), pad=_pad(fine.t))
    ax_w.set_ylabel("wheel speed [rad/s]")
    ax_w.set_xlabel("t [s]")
    ax_w.grid(True, alpha=0.3)
    ax_w.legend(fontsize=8, ncols=fine.n_wheels + 1, loc="best")
    ax_h2.text(0.0, 1.0, textwrap.fill(rep.summary_line(), 90), va="top", fontsize=8, color="k" if rep.ok else "darkred", transform=ax_h2.transAxes)
    st = result.solve_times * 1e3
    ax_h.hist(st, bins=40, color="C2")
    for q, ls in ((50, "-"), (95, "--")):
        ax_h.axvline(np.percentile(st, q), color="k", ls=ls, lw=1, label=f"p{q} {np.percentile(st, q):.3g} ms")
    ax_h.set_xlabel("controller time per sample [ms]")
    ax_h.set_ylabel("samples")
    ax_h.legend(fontsize=8)
    for i in range(3):
        ax_s.plot(tr.t, tr.x[:, i] - result.reference[:, i], label=("X", "Y", "phi")[i] + " - ref")
    ax_s.set_xlabel("t [s]")
    ax_s.set_ylabel("deviation [m, rad]")
    ax_s.grid(True, alpha=0.3)
    ax_s.legend(fontsize=8)
    s = result.summary()
    fig.suptitle(
        (title + ": " if title else "")
        + f"RMSE {s['position RMSE [m]'] * 1e3:.2f} mm, max {s['position max error [m]'] * 1e3:.2f} mm; "
        f"median step {s['solve time median [ms]']:.3g} ms; fallbacks {s['fallbacks']}; "
        + ("limits ok" if rep.ok else f"LIMITS VIOLATED ({', '.join(f'{c.quantity} {c.violations} samples, worst {c.ratio_text}' for c in rep.violations if c.kind == 'limit')})"),
        fontsize=10,
        color="k" if rep.ok else "darkred",
    )
    return fig, [ax_p, ax_e, ax_t, ax_h, ax_s, ax_w]


def plot_loop_bode(report, *, omega: np.ndarray | None = None) -> tuple[Figure, list[Axes]]:
    """Bode plot of the coupled loop's modal loops, with crossovers and phase margins."""
    w = np.logspace(-1, 3.5, 800) if omega is None else omega
    fig = Figure(figsize=(8, 6), layout="constrained")
    ax_m, ax_p = fig.subplots(2, 1, sharex=True)
    L = report.loop
    Lj = L(1j * w)
    V = report.modes
    names = ["translation", "translation", "rotation"] if V.shape[1] == 3 else [f"mode {i + 1}" for i in range(V.shape[1])]
    for i in range(V.shape[1]):
        li = np.einsum("i,ijk,j->k", V[:, i], Lj, V[:, i])
        ax_m.loglog(w, np.abs(li), label=f"{names[i]} (gain {report.mode_gains[i]:.3g})")
        ax_p.semilogx(w, np.degrees(np.unwrap(np.angle(li))), label=f"PM {report.phase_margins[i]:.1f} deg at {report.crossovers[i]:.3g} rad/s")
        ax_m.axvline(report.crossovers[i], color=f"C{i}", ls=":", lw=1)
    ax_m.axhline(1.0, color="k", lw=0.8)
    ax_p.axhline(-180.0, color="k", lw=0.8)
    ax_m.set_ylabel("|L|")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [rad/s]")
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"wheel-speed loop, kp = {report.gains.kp:.4g}, ki = {report.gains.ki:.4g}; Ms = {report.Ms:.3f}", fontsize=10)
    return fig, [ax_m, ax_p]


def plot_step_comparison(t_lin, y_lin, t_nl, y_nl, info_lin: dict, info_nl: dict, *, title: str = "", limits_report=None) -> tuple[Figure, Axes]:
    """Body-velocity step: the linear design against the nonlinear closed loop (normalised).

    ``limits_report`` (the nonlinear loop's :class:`~omnictrl.limits.LimitReport`) shades the
    times where its torque saturated or a limit was exceeded and states them: there the
    nonlinear loop is no longer the linear design."""
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.add_subplot()
    ax.plot(t_lin, y_lin, label=f"linear design: rise {info_lin['RiseTime'] * 1e3:.1f} ms, overshoot {info_lin['Overshoot']:.1f} %, settling {info_lin['SettlingTime'] * 1e3:.0f} ms")
    ax.plot(t_nl, y_nl, "--", label=f"nonlinear loop: rise {info_nl['RiseTime'] * 1e3:.1f} ms, overshoot {info_nl['Overshoot']:.1f} %, settling {info_nl['SettlingTime'] * 1e3:.0f} ms")
    ax.axhline(1.0, color="k", lw=0.8)
    for lvl in (0.98, 1.02):
        ax.axhline(lvl, color="0.6", lw=0.6, ls=":")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("vx / vx*")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or "step in the desired body velocity")
    if limits_report is not None:
        for c in limits_report.violations:
            colour = "orange" if c.kind == "saturation" else "r"
            for a, b in c.intervals:
                ax.axvspan(a, b + (_pad(np.asarray(t_nl)) if len(t_nl) > 1 else 0.0), color=colour, alpha=0.15, lw=0)
        ax.text(
            0.98, 0.05, textwrap.fill(("nonlinear loop: " + limits_report.summary_line()), 80), transform=ax.transAxes, ha="right", va="bottom", fontsize=7,
            color="k" if not limits_report.violations else "darkred", bbox=dict(boxstyle="round", fc="w", ec="0.7", alpha=0.85),
        )
    return fig, ax


def plot_sweep(rows: Sequence[dict]) -> tuple[Figure, list[Axes]]:
    """Trade-offs of a bandwidth x phase-margin sweep: tracking error, peak torque and Ms
    against the bandwidth, one line per designed phase margin."""
    fig = Figure(figsize=(13, 4.2), layout="constrained")
    axes = list(fig.subplots(1, 3))
    pms = sorted({float(r["phase_margin"]) for r in rows})
    for pm in pms:
        sel = sorted((r for r in rows if float(r["phase_margin"]) == pm and r["status"] == "ok"), key=lambda r: float(r["bandwidth"]))
        bw = [float(r["bandwidth"]) for r in sel]
        axes[0].semilogx(bw, [float(r["rmse_position_m"]) * 1e3 for r in sel], "o-", label=f"PM {pm:g} deg")
        axes[1].semilogx(bw, [float(r["peak_torque_Nm"]) for r in sel], "o-", label=f"PM {pm:g} deg")
        axes[2].semilogx(bw, [float(r["Ms"]) for r in sel], "o-", label=f"PM {pm:g} deg")
    for ax, lab in zip(axes, ("position RMSE [mm]", "peak torque [N m]", "peak sensitivity Ms")):
        ax.set_xlabel("designed bandwidth [rad/s]")
        ax.set_ylabel(lab)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("velocity-loop tuning sweep (lemniscate, closed loop)")
    return fig, axes


def plot_monte_carlo(rows: Sequence[dict]) -> tuple[Figure, list[Axes]]:
    """Monte Carlo over plant uncertainty: error against mass and friction, error histogram."""
    ok = [r for r in rows if r["status"] == "ok"]
    e = np.array([float(r["rmse_position_m"]) for r in ok]) * 1e3
    fig = Figure(figsize=(13, 4.2), layout="constrained")
    axes = list(fig.subplots(1, 3))
    sc = axes[0].scatter([float(r["mass"]) for r in ok], e, c=[float(r["friction"]) for r in ok], cmap="viridis")
    fig.colorbar(sc, ax=axes[0], label="friction [N m s/rad]")
    axes[0].set_xlabel("plant mass / model mass")
    axes[0].set_ylabel("position RMSE [mm]")
    axes[1].scatter([float(r["Iz"]) for r in ok], [float(r["peak_torque_Nm"]) for r in ok])
    axes[1].set_xlabel("plant Iz / model Iz")
    axes[1].set_ylabel("peak torque [N m]")
    axes[2].hist(e, bins=20)
    axes[2].set_xlabel("position RMSE [mm]")
    axes[2].set_ylabel("plants")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"Monte Carlo over plant uncertainty: {len(ok)} plants, RMSE median {np.median(e):.3g} mm, max {e.max():.3g} mm")
    return fig, axes


def plot_comparison(results: dict, *, title: str = "") -> tuple[Figure, list[Axes]]:
    """Closed-loop results by name: paths against the reference, position errors over time, and
    each controller's use of the limits (peak ``|tau| / tau_max`` and ``|omega| / omega_max``
    over the wheels, 1 = at the limit), with violations shaded and counted in the legend."""
    fig = Figure(figsize=(13, 8), layout="constrained")
    gs = fig.add_gridspec(2, 2)
    ax_p = fig.add_subplot(gs[0, 0])
    ax_e = fig.add_subplot(gs[0, 1])
    ax_l = fig.add_subplot(gs[1, :], sharex=ax_e)
    first = next(iter(results.values()))
    ax_p.plot(first.reference[:, 0], first.reference[:, 1], "k--", lw=1, label="reference")
    for i, (name, res) in enumerate(results.items()):
        ax_p.plot(res.trajectory.x[:, 0], res.trajectory.x[:, 1], color=f"C{i}", label=name)
        ax_e.semilogy(res.trajectory.t, np.maximum(res.position_error, 1e-7) * 1e3, color=f"C{i}", label=name)
        rep = res.limits_report
        tr, fine = res.trajectory, res.fine
        if math.isfinite(res.limits_tau):
            ax_l.step(tr.t[:-1], np.abs(tr.u).max(axis=1) / res.limits_tau, where="post", color=f"C{i}", lw=1, ls="--",
                      label=f"{name}: torque, {rep.torque.violations} over, {rep.checks['requested torque'].violations} saturated")
        if math.isfinite(res.limits_omega):
            ax_l.plot(fine.t, np.abs(fine.omega).max(axis=1) / res.limits_omega, color=f"C{i}", lw=1,
                      label=f"{name}: wheel speed, {rep.speed.violations} over" + (f" (worst {rep.speed.ratio_text})" if rep.speed.violated else ""))
        for c in (rep.torque, rep.speed):
            for a, b in c.intervals:
                ax_l.axvspan(a, b + _pad(tr.t if c is rep.torque else fine.t), color=f"C{i}", alpha=0.15, lw=0)
    ax_l.axhline(1.0, color="r", ls="--", lw=1, label="limit")
    ax_l.set_xlabel("t [s]")
    ax_l.set_ylabel("peak |value| / limit over the wheels")
    ax_l.set_title("use of the limits (dashed: torque, solid: wheel speed; shaded: over the limit)", fontsize=9)
    ax_l.grid(True, alpha=0.3)
    ax_l.legend(fontsize=7, ncols=2, loc="best")
    ax_p.set_aspect("equal", adjustable="datalim")
    ax_p.set_xlabel("X [m]")
    ax_p.set_ylabel("Y [m]")
    ax_e.set_xlabel("t [s]")
    ax_e.set_ylabel("position error [mm]")
    for ax in (ax_p, ax_e):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title or "controller comparison")
    return fig, [ax_p, ax_e, ax_l]
