"""Tuning sweeps: grids over bandwidth and phase margin, Monte Carlo over plant uncertainty.

Each point designs the PI gains, analyses the coupled loop (margins, Ms) and runs the
velocity loop in closed loop on the lemniscate against a plant with that point's mass, yaw
inertia and friction, scored on tracking error and peak torque. Points run through any
``concurrent.futures.Executor`` (a process pool by default; ``dask.distributed``'s
``Client.get_executor()`` for a cluster). Every finished point is appended to the CSV at once,
so an interrupted sweep loses nothing; run it again with the same points and it computes only
the missing ones. When all are done the table is rewritten sorted by point id, so a resumed
sweep leaves exactly the file an uninterrupted one would.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import math
import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from .errors import ConfigError
from .params import RobotParams

__all__ = ["SweepPoint", "SweepTask", "grid_points", "monte_carlo_points", "evaluate_point", "run_sweep", "COLUMNS"]


@dataclass(frozen=True)
class SweepPoint:
    """One design and one plant: PI design targets and the plant's scale factors."""

    id: int
    bandwidth: float
    phase_margin: float
    mass: float = 1.0
    Iz: float = 1.0
    friction: float = 0.0


@dataclass(frozen=True)
class SweepTask:
    """What every point is scored on (plain data, so it pickles to worker processes).

    Parameters
    ----------
    params : RobotParams
        The controller's model (the plant is scaled from it per point).
    T : float
        Closed-loop duration (s).
    dt : float
        Control period of the velocity loop (s).
    amplitude, period : float
        The lemniscate reference.
    pose_gain : float
        Outer-loop gain (1/s).
    feedforward : bool
    noise : float
        Position measurement noise std (m); heading 2x (rad), velocities 5x (m/s), yaw rate
        10x (rad/s). Seeded with the point id, so every run of a point is the same.
    """

    params: RobotParams = field(default_factory=RobotParams)
    T: float = 20.0
    dt: float = 0.005
    amplitude: float = 1.0
    period: float = 20.0
    pose_gain: float = 2.0
    feedforward: bool = True
    noise: float = 0.0


COLUMNS = [f.name for f in fields(SweepPoint)] + [
    "kp",
    "ki",
    "min_phase_margin_deg",
    "min_gain_margin",
    "Ms",
    "rmse_position_m",
    "max_position_error_m",
    "rmse_heading_rad",
    "peak_torque_Nm",
    "saturated_fraction",
    "status",
]


def grid_points(
    bandwidths: Sequence[float], phase_margins: Sequence[float], *, mass: float = 1.0, Iz: float = 1.0, friction: float = 0.0
) -> list[SweepPoint]:
    """The full grid, every point on the same plant (scaled by ``mass``, ``Iz``, ``friction``).

    Give the plant some model error: on a perfect plant the feed-forward alone tracks and
    every design scores the same.
    """
    pts = []
    for b in bandwidths:
        for p in phase_margins:
            pts.append(SweepPoint(id=len(pts), bandwidth=float(b), phase_margin=float(p), mass=mass, Iz=Iz, friction=friction))
    if not pts:
        raise ConfigError.field("bandwidths/phase_margins", "empty", "at least one value each")
    return pts


def monte_carlo_points(
    n: int,
    *,
    bandwidth: float,
    phase_margin: float,
    mass_std: float = 0.1,
    Iz_std: float = 0.1,
    friction_max: float = 5e-3,
    seed: int = 0,
) -> list[SweepPoint]:
    """``n`` plants drawn once from a seeded generator: mass and Iz factors log-normal with
    the given relative spreads, friction uniform in [0, friction_max] (N m s/rad)."""
    if not isinstance(n, int) or n < 1:
        raise ConfigError.field("n", n, "an integer >= 1")
    rng = np.random.default_rng(seed)
    m = np.exp(rng.normal(0.0, mass_std, n))
    j = np.exp(rng.normal(0.0, Iz_std, n))
    b = rng.uniform(0.0, friction_max, n)
    return [SweepPoint(i, bandwidth, phase_margin, float(m[i]), float(j[i]), float(b[i])) for i in range(n)]


def evaluate_point(point: SweepPoint, task: SweepTask) -> dict:
    """Design, analyse and simulate one point; never raises (errors go in ``status``)."""
    from .closedloop import Disturbances, closed_loop
    from .model import OmniRobot
    from .references import Lemniscate
    from .tuning import analyse_loop, design_pi
    from .velocity_loop import VelocityLoop

    row: dict = asdict(point)
    try:
        model = OmniRobot(task.params)
        gains = design_pi(model, point.bandwidth, point.phase_margin)
        rep = analyse_loop(model, gains)
        plant = OmniRobot(task.params.scaled(mass=point.mass, Iz=point.Iz, friction=point.friction))
        loop = VelocityLoop(model, gains, dt=task.dt, pose_gain=task.pose_gain, feedforward=task.feedforward)
        ref = Lemniscate(amplitude=task.amplitude, period=task.period)
        sd = task.noise
        dist = Disturbances(noise_std=(sd, sd, 2 * sd, 5 * sd, 5 * sd, 10 * sd), seed=point.id)
        res = closed_loop(plant, loop, ref, task.T, disturbances=dist)
        s = res.summary()
        tmax = plant.params.limits.tau_max
        row.update(
            kp=gains.kp,
            ki=gains.ki,
            min_phase_margin_deg=float(rep.phase_margins.min()),
            min_gain_margin=float(rep.gain_margins.min()),
            Ms=rep.Ms,
            rmse_position_m=s["position RMSE [m]"],
            max_position_error_m=s["position max error [m]"],
            rmse_heading_rad=s["heading RMSE [rad]"],
            peak_torque_Nm=s["peak torque [N m]"],
            saturated_fraction=float(np.mean(np.any(np.abs(res.commanded) >= tmax * (1 - 1e-9), axis=1))),
            status="ok",
        )
    except Exception as exc:  # noqa: BLE001 - one bad point must not end the sweep; it is reported
        row.update({c: math.nan for c in COLUMNS if c not in row and c != "status"})
        row["status"] = f"error: {type(exc).__name__}: {exc}"[:300]
    return row


def _read(path: Path) -> dict[int, dict]:
    if not path.exists():
        return {}
    with path.open(newline="") as fh:
        return {int(r["id"]): r for r in csv.DictReader(fh)}


def _fmt(v) -> str:
    if isinstance(v, float):
        return repr(v)
    return str(v)


def run_sweep(
    points: Sequence[SweepPoint],
    task: SweepTask,
    out_csv: str | Path,
    *,
    executor: cf.Executor | None = None,
    max_workers: int | None = None,
    progress: Callable[[int, int, dict], None] | None = None,
) -> list[dict]:
    """Evaluate ``points``, appending each result to ``out_csv`` as it finishes.

    Parameters
    ----------
    points : sequence of SweepPoint
    task : SweepTask
    out_csv : path
        The results table; rows already in it (same ids) are not computed again.
    executor : concurrent.futures.Executor, optional
        Where to run; default a process pool of ``max_workers`` (default: the CPU count).
        Pass ``dask.distributed.Client(...).get_executor()`` for a cluster.
    progress : callable(done, total, row), optional
        Called as each point finishes.

    Returns
    -------
    list of dict
        All rows (read back from the table, as strings), sorted by id.
    """
    path = Path(out_csv)
    path.parent.mkdir(parents=True, exist_ok=True)
    ids = [p.id for p in points]
    if len(set(ids)) != len(ids):
        raise ConfigError.field("points", "duplicate ids", "unique SweepPoint.id values")
    done = _read(path)
    todo = [p for p in points if p.id not in done]
    own = executor is None
    if own:
        executor = cf.ProcessPoolExecutor(max_workers=max_workers or os.cpu_count() or 1)
    new_file = not path.exists() or path.stat().st_size == 0
    futures: list[cf.Future] = []
    try:
        with path.open("a", newline="") as fh:
            w = csv.writer(fh)
            if new_file:
                w.writerow(COLUMNS)
                fh.flush()
            futures = [executor.submit(evaluate_point, p, task) for p in todo]
            n_done = len(done)
            for fut in cf.as_completed(futures):
                row = fut.result()
                w.writerow([_fmt(row[c]) for c in COLUMNS])
                fh.flush()
                n_done += 1
                if progress is not None:
                    progress(n_done, len(points), row)
    finally:
        for f in futures:
            f.cancel()
        if own:
            executor.shutdown(wait=True, cancel_futures=True)
    rows = _read(path)
    missing = set(ids) - set(rows)
    if not missing:
        tmp = path.with_name(path.name + ".tmp")
        with tmp.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(COLUMNS)
            for i in sorted(rows):
                w.writerow([rows[i][c] for c in COLUMNS])
        os.replace(tmp, path)
    return [rows[i] for i in sorted(rows)]
