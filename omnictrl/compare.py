"""Velocity loop, NMPC and feed-forward only, side by side on the same task."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from . import validation as V
from .closedloop import ClosedLoopResult, Disturbances, closed_loop
from .estimation import Estimator
from .fileio import savefig, write_csv, write_json, write_text
from .model import OmniRobot
from .mpc import DEFAULT_HORIZON, NMPC, MPCOptions
from .references import Reference
from .velocity_loop import FeedForward, PIGains, VelocityLoop

__all__ = ["compare_controllers", "write_comparison"]


def compare_controllers(
    model: OmniRobot,
    plant: OmniRobot,
    reference: Reference,
    T: float,
    *,
    gains: PIGains,
    x0=None,
    disturbances: Disturbances | None = None,
    velocity_dt: float = 0.005,
    mpc_dt: float = 0.05,
    horizon: int = DEFAULT_HORIZON,
    estimation: Callable[[float], Estimator] | None = None,
) -> dict[str, ClosedLoopResult]:
    """Run the three controllers on ``plant`` (designed on ``model``) with the same reference,
    start and disturbances. Returns the closed-loop results by name.

    ``estimation``, if given, builds an estimator (with its sensor suite) for a control period
    (s): each controller then sees only its own estimator's estimate, run at its own control
    period (feed-forward, which never reads the state, runs without one)."""
    V.callable_or_none("estimation", estimation, "a callable dt -> estimator, or None")
    ctrls = {
        "velocity loop (PI + pose feedback + feed-forward)": VelocityLoop(model, gains, dt=velocity_dt),
        "NMPC (RTI)": NMPC(model, horizon=horizon, dt=mpc_dt, backend="rti"),
        "NMPC (RTI, offset-free 0.2)": NMPC(model, horizon=horizon, dt=mpc_dt, backend="rti", options=MPCOptions(offset_free=0.2)),
        "feed-forward only": FeedForward(model, dt=velocity_dt),
    }
    # Feed-forward never reads the state: it runs without an estimator.
    return {
        name: closed_loop(
            plant, c, reference, T, x0=x0, disturbances=disturbances, name=name,
            estimator=None if estimation is None or isinstance(c, FeedForward) else estimation(c.dt),
        )
        for name, c in ctrls.items()
    }


def write_comparison(results: dict[str, ClosedLoopResult], params, out_dir: str | Path, *, title: str = "") -> list[dict]:
    """``compare.csv``, ``compare.md`` (one table), ``compare.json`` (the table and each
    controller's full summary, with its limit report) and ``compare.png`` (one figure), all
    written atomically. Each row counts the limit violations (see :mod:`omnictrl.limits`)."""
    from .plotting import plot_comparison  # here: importing omnictrl must not load matplotlib

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    summaries = {}
    for name, res in results.items():
        summaries[name] = res.summary()
        lim = res.limits_report
        rows.append(
            {
                "controller": name,
                "control period [ms]": res.trajectory.t[1] * 1e3,
                "position RMSE [mm]": res.position_rmse * 1e3,
                "position max [mm]": res.position_max_error * 1e3,
                "heading RMSE [mrad]": res.heading_rmse * 1e3,
                "peak torque [N m]": res.peak_torque,
                "step time median [ms]": res.solve_time_median * 1e3,
                "fallbacks": res.fallbacks,
                "torque violations [samples]": lim.torque.violations,
                "torque saturated [samples]": lim.checks["requested torque"].violations,
                "wheel-speed violations [fine samples]": lim.speed.violations,
                "worst wheel-speed ratio": lim.speed.worst_ratio,
                "limits": lim.summary_line(),
            }
        )
        if any(r.estimation is not None for r in results.values()):
            es = res.estimation
            rows[-1]["estimator"] = "none (does not read the state)" if es is None else f"{es.estimator} every {res.trajectory.t[1] * 1e3:g} ms"
            rows[-1]["estimation RMSE [mm]"] = None if es is None else es.position_rmse * 1e3
            nees = None if es is None else es.nees
            rows[-1]["NEES mean"] = None if nees is None else float(np.mean(nees))
    head = list(rows[0])
    # CRLF line ends: the bytes this table has always had (the csv module's default).
    write_csv(out / "compare.csv", head, [list(r.values()) for r in rows], lineterminator="\r\n")
    md = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        md.append("| " + " | ".join("n/a" if v is None else f"{v:.4g}" if isinstance(v, float) else str(v) for v in r.values()) + " |")
    write_text(out / "compare.md", (f"{title}\n\n" if title else "") + "\n".join(md) + "\n")
    write_json(out / "compare.json", {"title": title, "rows": rows, "summaries": summaries})

    fig, _ = plot_comparison(results, title=title)
    savefig(fig, out / "compare.png", dpi=100)
    return rows
