"""Tuning sweeps: grids over bandwidth and phase margin, Monte Carlo over plant uncertainty.

Each point designs the PI gains, analyses the coupled loop (margins, Ms) and runs the
velocity loop in closed loop on the lemniscate against a plant with that point's mass, yaw
inertia and friction, scored on tracking error and peak torque. Points run through any
``concurrent.futures.Executor`` (a process pool by default; ``dask.distributed``'s
``Client.get_executor()`` for a cluster). Every finished point is appended to the CSV at once
(one write, flushed and fsynced), so an interrupted sweep loses at most the points running.

Resume rules (the trust rule of resumable work):

- every row carries the fingerprint of the task (robot parameters except the name, T, dt,
  reference, gains, noise, and the code: omnictrl's version, a digest of the sources the
  scoring runs, the versions of casadi, numpy, scipy and python-control) and of its point
  (id, design, plant; the Monte Carlo seed enters through the drawn plants, the noise seed is
  the point id);
- a rerun reuses a row only if both fingerprints match and the row parses completely; rows
  that failed (``status`` "error: ...") are computed again; a torn or malformed line (a crash
  mid-write) is dropped, never joined to the next row;
- a table holding another sweep (another task, other points under the same ids, other
  columns) is refused with a :class:`SweepMismatch` naming what differs, unless
  ``fresh=True`` (CLI ``--fresh``) replaces it;
- when all points are done the table is rewritten atomically, sorted by point id, so a
  resumed sweep leaves exactly the file an uninterrupted one would.

Rows come back typed: ``id`` an int, the numbers floats, fingerprints and ``status`` strings.
The default process pool's workers ignore Ctrl-C (the parent handles it and kills them) and
exit when their parent dies, also after ``kill -9``.
"""

from __future__ import annotations

import ast
import concurrent.futures as cf
import csv
import functools
import hashlib
import io
import json
import logging
import math
import numbers
import os
import re
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import casadi
import control
import numpy as np
import scipy

from . import __version__, fileio
from .closedloop import Disturbances, closed_loop
from .errors import ConfigError
from .model import OmniRobot
from .params import RobotParams
from .references import Lemniscate
from .tuning import analyse_loop, design_pi
from .validation import MAX_SAMPLES, finite, in_range, integer, nonnegative, output_dir, positive, sample_count
from .validation import seed as _seed
from .velocity_loop import VelocityLoop

__all__ = [
    "SweepPoint",
    "SweepTask",
    "SweepMismatch",
    "SweepInterrupted",
    "kill_pool",
    "worker_init",
    "grid_points",
    "monte_carlo_points",
    "evaluate_point",
    "run_sweep",
    "read_table",
    "task_fingerprint",
    "point_fingerprint",
    "count_saved",
    "COLUMNS",
]

log = logging.getLogger(__name__)

#: Bump when the columns or the meaning of a row change: rows of another format are not reused.
FORMAT = 2


@dataclass(frozen=True)
class SweepPoint:
    """One design and one plant: PI design targets and the plant's scale factors."""

    id: int
    bandwidth: float
    phase_margin: float
    mass: float = 1.0
    Iz: float = 1.0
    friction: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "id", integer("SweepPoint.id", self.id, minimum=0))
        object.__setattr__(self, "bandwidth", positive("SweepPoint.bandwidth", self.bandwidth, unit="rad/s"))
        object.__setattr__(self, "phase_margin", finite("SweepPoint.phase_margin", self.phase_margin))
        object.__setattr__(self, "mass", positive("SweepPoint.mass", self.mass))
        object.__setattr__(self, "Iz", positive("SweepPoint.Iz", self.Iz))
        object.__setattr__(self, "friction", nonnegative("SweepPoint.friction", self.friction, unit="N m s/rad"))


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

    def __post_init__(self) -> None:
        if not isinstance(self.params, RobotParams):
            raise ConfigError.field("SweepTask.params", type(self.params).__name__, "a RobotParams")
        for name, unit in (("T", "s"), ("dt", "s"), ("amplitude", "m"), ("period", "s")):
            object.__setattr__(self, name, positive(f"SweepTask.{name}", getattr(self, name), unit=unit))
        if self.pose_gain is not None:
            object.__setattr__(self, "pose_gain", nonnegative("SweepTask.pose_gain", self.pose_gain, unit="1/s"))
        if not isinstance(self.feedforward, (bool, np.bool_)):
            raise ConfigError.field("SweepTask.feedforward", self.feedforward, "True or False")
        object.__setattr__(self, "feedforward", bool(self.feedforward))
        object.__setattr__(self, "noise", nonnegative("SweepTask.noise", self.noise, unit="m"))
        sample_count("SweepTask(T, dt)", self.T, self.dt)


_POINT_FIELDS = [f.name for f in fields(SweepPoint)]
_RESULT_FIELDS = [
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
]
#: The table's columns: the point, the results, the two fingerprints, then ``status`` ("ok" or
#: "error: <type>: <message>", one line).
COLUMNS = _POINT_FIELDS + _RESULT_FIELDS + ["task_fingerprint", "point_fingerprint", "status"]
_HEADER = ",".join(COLUMNS)
_FP_LEN = 16


def grid_points(
    bandwidths: Sequence[float], phase_margins: Sequence[float], *, mass: float = 1.0, Iz: float = 1.0, friction: float = 0.0
) -> list[SweepPoint]:
    """The full grid, every point on the same plant (scaled by ``mass``, ``Iz``, ``friction``).

    Give the plant some model error: on a perfect plant the feed-forward alone tracks and
    every design scores the same.
    """
    bws = [positive(f"bandwidths[{i}]", b, unit="rad/s") for i, b in enumerate(_sequence("bandwidths", bandwidths))]
    pms = [_phase_margin(f"phase_margins[{i}]", p) for i, p in enumerate(_sequence("phase_margins", phase_margins))]
    mass, Iz = positive("mass", mass), positive("Iz", Iz)
    friction = nonnegative("friction", friction, unit="N m s/rad")
    pts = []
    for b in bws:
        for p in pms:
            pts.append(SweepPoint(id=len(pts), bandwidth=b, phase_margin=p, mass=mass, Iz=Iz, friction=friction))
    if not pts:
        raise ConfigError.field("bandwidths/phase_margins", "empty", "at least one value each")
    return pts


def _sequence(name: str, values: Any) -> list:
    if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__"):
        raise ConfigError.field(name, values, "a sequence of numbers")
    return list(values)


def _phase_margin(name: str, value: Any) -> float:
    return in_range(name, value, 0.0, 90.0, lo_open=True, hi_open=True, unit="deg, for a PI on this plant")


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
    the given relative spreads, friction uniform in [0, friction_max] (N m s/rad).

    The same arguments draw the same plants, so a rerun resumes; another seed draws other
    plants, whose rows are not reused."""
    n = integer("n", n, minimum=1, maximum=MAX_SAMPLES)
    bandwidth = positive("bandwidth", bandwidth, unit="rad/s")
    phase_margin = _phase_margin("phase_margin", phase_margin)
    mass_std = nonnegative("mass_std", mass_std)
    Iz_std = nonnegative("Iz_std", Iz_std)
    friction_max = nonnegative("friction_max", friction_max, unit="N m s/rad")
    seed = _seed("seed", seed)
    rng = np.random.default_rng(seed)
    m = np.exp(rng.normal(0.0, mass_std, n))
    j = np.exp(rng.normal(0.0, Iz_std, n))
    b = rng.uniform(0.0, friction_max, n)
    return [SweepPoint(i, bandwidth, phase_margin, float(m[i]), float(j[i]), float(b[i])) for i in range(n)]


def evaluate_point(point: SweepPoint, task: SweepTask) -> dict:
    """Design, analyse and simulate one point; never raises (errors go in ``status``)."""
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
        tmax = plant.params.limits.tau_max
        row.update(
            kp=gains.kp,
            ki=gains.ki,
            min_phase_margin_deg=float(rep.phase_margins.min()),
            min_gain_margin=float(rep.gain_margins.min()),
            Ms=rep.Ms,
            rmse_position_m=res.position_rmse,
            max_position_error_m=res.position_max_error,
            rmse_heading_rad=res.heading_rmse,
            peak_torque_Nm=res.peak_torque,
            saturated_fraction=float(np.mean(np.any(np.abs(res.commanded) >= tmax * (1 - 1e-9), axis=1))),
            status="ok",
        )
    except Exception as exc:
        row.update({c: math.nan for c in _RESULT_FIELDS})
        # One physical line per row: a torn line is then always the last one, and detectable.
        row["status"] = re.sub(r"\s+", " ", f"error: {type(exc).__name__}: {exc}")[:300]
    return row



# ---------------------------------------------------------------------------- fingerprints


def _canon(v: Any) -> Any:
    """Plain, exactly reproducible data: floats as their repr (exact, and inf/nan stay text)."""
    if isinstance(v, dict):
        return {str(k): _canon(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_canon(x) for x in v]
    if v is None or isinstance(v, (bool, str)):
        return v
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, (numbers.Integral, np.integer)):
        return int(v)
    if isinstance(v, (numbers.Real, np.floating)):
        return repr(float(v))
    return repr(v)


def _digest(obj: Any) -> str:
    text = json.dumps(_canon(obj), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:_FP_LEN]


@functools.lru_cache(maxsize=1)
def _source_digest() -> str:
    """Digest of the sources a row's numbers come from: this module and, transitively, every
    omnictrl module it imports (parsed, not imported). Package ``__init__`` files only
    re-export and are left out (``__version__`` is recorded on its own): a change to the MPC
    does not invalidate velocity-loop rows."""
    root = Path(__file__).resolve().parent
    seen: set[Path] = set()
    todo = [Path(__file__).resolve()]
    while todo:
        f = todo.pop()
        if f in seen or f.name == "__init__.py" or not f.is_file():
            continue
        seen.add(f)
        for node in ast.walk(ast.parse(f.read_bytes())):
            if not (isinstance(node, ast.ImportFrom) and node.level):
                continue
            base = f.parent
            for _ in range(node.level - 1):
                base = base.parent
            target = base.joinpath(*node.module.split(".")) if node.module else base
            cands = [target.with_suffix(".py"), target / "__init__.py"]
            cands += [target / f"{a.name}.py" for a in node.names] + [target / a.name / "__init__.py" for a in node.names]
            todo += cands
    h = hashlib.sha256()
    for f in sorted(seen):
        h.update(str(f.relative_to(root)).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:_FP_LEN]


def _code_version() -> dict:
    return {
        "format": FORMAT,
        "omnictrl": __version__,
        "sources": _source_digest(),
        "casadi": casadi.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "python-control": control.__version__,
    }


def task_description(task: SweepTask) -> dict:
    """The plain data a task's fingerprint is taken of (robot parameters without the name, the
    task's fields, the code version)."""
    params = task.params.to_dict()
    params.pop("name", None)  # a label: it changes no result
    d = {f.name: getattr(task, f.name) for f in fields(task) if f.name != "params"}
    return _canon({"params": params, **d, "code": _code_version()})


def task_fingerprint(task: SweepTask) -> str:
    """16 hex digits identifying what every point of ``task`` is scored on, code included."""
    return _digest(task_description(task))


def point_fingerprint(point: SweepPoint, task_fp: str) -> str:
    """16 hex digits identifying one point under one task (so it alone decides a row's reuse)."""
    return _digest({"task": task_fp, "point": asdict(point)})


# ---------------------------------------------------------------------------- the table


class SweepMismatch(ConfigError):
    """The results table holds another sweep (another task, other points, other columns).

    Attributes ``path`` (the table) and ``reason`` (what differs, one line)."""

    def __init__(self, path: Path, reason: str) -> None:
        self.path, self.reason = Path(path), reason
        super().__init__(
            f"out_csv = {str(path)!r}: must be a table of this sweep or a new file (it holds another sweep: {reason}); "
            "pass fresh=True to replace it, or choose another file"
        )


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run_sweep`: ``saved`` of ``total`` points are in the table (``path``)."""

    def __init__(self, saved: int, total: int, path: Path) -> None:
        self.saved, self.total, self.path = saved, total, Path(path)
        super().__init__(f"interrupted: {saved} of {total} points saved in {path}; rerun to resume")


def _format_row(row: dict) -> bytes:
    buf = io.StringIO()
    vals = []
    for c in COLUMNS:
        v = row[c]
        if isinstance(v, (bool, np.bool_)):
            vals.append(str(bool(v)))
        elif isinstance(v, (numbers.Integral, np.integer)):
            vals.append(str(int(v)))
        elif isinstance(v, (numbers.Real, np.floating)):
            vals.append(repr(float(v)))
        else:
            vals.append(re.sub(r"\s+", " ", str(v)))
    csv.writer(buf, lineterminator="\n").writerow(vals)
    return buf.getvalue().encode()


_HEX = re.compile(rf"[0-9a-f]{{{_FP_LEN}}}")


def _parse_row(values: list[str]) -> dict | None:
    """A typed row, or None if the line is not a complete, self-consistent row."""
    if len(values) != len(COLUMNS):
        return None
    raw = dict(zip(COLUMNS, values))
    try:
        if not raw["id"].isdigit():
            return None
        row: dict = {"id": int(raw["id"])}
        for c in _POINT_FIELDS[1:] + _RESULT_FIELDS:
            row[c] = float(raw[c])
        point = SweepPoint(**{c: row[c] for c in _POINT_FIELDS})
    except (ValueError, ConfigError):
        return None
    tfp, pfp, status = raw["task_fingerprint"], raw["point_fingerprint"], raw["status"]
    if not (_HEX.fullmatch(tfp) and _HEX.fullmatch(pfp)) or not (status == "ok" or status.startswith("error: ")):
        return None
    if point_fingerprint(point, tfp) != pfp:  # an edited or corrupted row
        return None
    row.update(task_fingerprint=tfp, point_fingerprint=pfp, status=status)
    return row


@dataclass
class _Scan:
    rows: dict[int, dict]  # complete, valid rows by id (a later row of an id wins)
    dropped: int  # torn or malformed lines
    foreign: str | None = None  # why the file is not a sweep table at all


def _scan(path: Path) -> _Scan:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return _Scan({}, 0)
    complete, _, tail = data.rpartition(b"\n")
    lines = complete.split(b"\n") if complete else []
    dropped = 1 if tail.strip() else 0  # no newline after it: a torn last line
    if not lines:
        if not tail.strip() or _HEADER.encode().startswith(tail):
            return _Scan({}, 0)
        return _Scan({}, 0, "it is not a sweep table")
    header = lines[0].rstrip(b"\r").decode("utf-8", "replace")
    if header != _HEADER:
        old = "task_fingerprint" not in header.split(",")
        return _Scan({}, 0, "a table without fingerprints (an older omnictrl)" if old and header.startswith("id,") else "other columns")
    rows: dict[int, dict] = {}
    for line in lines[1:]:
        try:
            values = next(csv.reader([line.rstrip(b"\r").decode("utf-8")]))
        except (UnicodeDecodeError, csv.Error, StopIteration):
            values = []
        row = _parse_row(values)
        if row is None:
            dropped += 1 if line.strip() else 0
            continue
        rows[row["id"]] = row
    return _Scan(rows, dropped)


def read_table(path: str | Path) -> list[dict]:
    """The valid rows of a sweep table, typed, sorted by id (torn or malformed lines skipped)."""
    sc = _scan(Path(path))
    if sc.foreign:
        raise ConfigError.field("path", str(path), f"a sweep table ({sc.foreign})")
    return [sc.rows[i] for i in sorted(sc.rows)]


def _manifest_path(path: Path) -> Path:
    return path.with_name(path.stem + ".task.json")


def _flat(d: Any, prefix: str = "") -> dict:
    if isinstance(d, dict):
        out: dict = {}
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    if isinstance(d, list):
        return {f"{prefix}{i}": v for i, v in enumerate(d)} if d and not isinstance(d[0], (dict, list)) else _flat(dict(enumerate(d)), prefix)
    return {prefix[:-1]: d}


def _task_difference(path: Path, old_fp: str, desc: dict) -> str:
    """What changed since the table's task, from its ``.task.json`` when it describes it."""
    try:
        man = json.loads(_manifest_path(path).read_text())
        old = man["task"] if man.get("task_fingerprint") == old_fp else None
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        old = None
    if isinstance(old, dict):
        a, b = _flat(old), _flat(desc)
        diffs = [f"{k} {a.get(k, '-')} -> {b.get(k, '-')}" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
        if diffs:
            more = f" and {len(diffs) - 3} more" if len(diffs) > 3 else ""
            return "task changed: " + ", ".join(diffs[:3]) + more
    return f"task fingerprint {old_fp}, this run's {_digest(desc)}"


def _point_difference(row: dict, points: dict[int, SweepPoint]) -> str:
    i = row["id"]
    if i not in points:
        return f"point {i} is not in this sweep"
    new = asdict(points[i])
    diffs = [f"{c} {row[c]!r} -> {new[c]!r}" for c in _POINT_FIELDS[1:] if row[c] != new[c]]
    return f"point {i} changed: " + (", ".join(diffs[:3]) if diffs else "fingerprint")


def _check_table(path: Path, sc: _Scan, points: dict[int, SweepPoint], fps: dict[int, str], tfp: str, desc: dict) -> None:
    if sc.foreign:
        raise SweepMismatch(path, sc.foreign)
    for row in sc.rows.values():
        if row["task_fingerprint"] != tfp:
            raise SweepMismatch(path, _task_difference(path, row["task_fingerprint"], desc))
    for row in sc.rows.values():
        if fps.get(row["id"]) != row["point_fingerprint"]:
            raise SweepMismatch(path, _point_difference(row, points))


def count_saved(points: Sequence[SweepPoint], task: SweepTask, out_csv: str | Path) -> int:
    """How many of ``points`` have a finished ("ok"), matching row in ``out_csv``."""
    tfp = task_fingerprint(task)
    fps = {p.id: point_fingerprint(p, tfp) for p in points}
    rows = _scan(Path(out_csv)).rows
    return sum(1 for i, r in rows.items() if r["status"] == "ok" and fps.get(i) == r["point_fingerprint"])


def _append(fd: int, data: bytes) -> None:
    """One row: one write (looped only if the OS writes part of it), then fsync."""
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]
    os.fsync(fd)


# ---------------------------------------------------------------------------- workers

_PR_SET_PDEATHSIG = 1


def worker_init(parent_pid: int) -> None:
    """Process-pool initializer (``initializer=worker_init, initargs=(os.getpid(),)``): leave
    Ctrl-C and SIGTERM to the parent (a handler the parent installed is not inherited), and
    die with the parent, also after ``kill -9``. Used by the sweeps and the benchmarks' pools."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # no prctl: the watchdog below still covers it
            pass
    ppid = os.getppid()
    if ppid != parent_pid and not _alive(parent_pid):
        # the parent died before prctl took effect (with a fork server or spawn helper as the
        # direct parent, that one is watched: it exits when the parent does)
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(ppid,), name="omnictrl-sweep-parent-watch", daemon=True).start()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _watch_parent(ppid: int) -> None:
    # Portable backstop to PR_SET_PDEATHSIG: an orphan is re-parented, so its ppid changes.
    stop = threading.Event()
    while not stop.wait(0.5):
        if os.getppid() != ppid:
            os._exit(1)


def kill_pool(executor: cf.ProcessPoolExecutor) -> None:
    """Stop the workers now (interrupted: their points are lost anyway, do not wait for them).

    ``ProcessPoolExecutor`` has no public way before Python 3.14 (``kill_workers``)."""
    kill = getattr(executor, "kill_workers", None)
    if callable(kill):
        kill()
        return
    for proc in list((getattr(executor, "_processes", None) or {}).values()):
        try:
            proc.kill()
        except (OSError, ValueError, AttributeError):
            pass


# ---------------------------------------------------------------------------- the sweep


def run_sweep(
    points: Sequence[SweepPoint],
    task: SweepTask,
    out_csv: str | Path,
    *,
    executor: cf.Executor | None = None,
    max_workers: int | None = None,
    progress: Callable[[int, int, dict], None] | None = None,
    fresh: bool = False,
) -> list[dict]:
    """Evaluate ``points``, appending each result to ``out_csv`` as it finishes.

    Parameters
    ----------
    points : sequence of SweepPoint
        Unique ids.
    task : SweepTask
    out_csv : path
        The results table. Rows already in it whose task and point fingerprints match are not
        computed again; failed rows are; a torn or malformed line is dropped. A table of
        another sweep raises :class:`SweepMismatch` (a ConfigError) naming what differs.
        Beside it, ``<stem>.task.json`` records the task (for that message).
    executor : concurrent.futures.Executor, optional
        Where to run; default a process pool of ``max_workers`` (>= 1; default the CPU
        count, at most one per point to compute), whose workers ignore SIGINT and exit when
        this process dies. Pass ``dask.distributed.Client(...).get_executor()`` for a cluster.
    progress : callable(done, total, row), optional
        Called as each point finishes (``row`` typed, as saved).
    fresh : bool
        Discard what ``out_csv`` holds and start over.

    Returns
    -------
    list of dict
        All rows saved for ``points`` (typed: ``id`` int, numbers float), sorted by id.

    Raises
    ------
    SweepInterrupted
        On Ctrl-C (a KeyboardInterrupt), after the workers are stopped; it tells how many
        points are saved.
    """
    points, path, max_workers = _check_sweep_args(points, task, out_csv, max_workers, fresh)
    tfp, fps, keep = _prepare_table(path, points, task, fresh)
    todo = [p for p in points if p.id not in keep]
    rows = dict(keep)
    if todo:
        _compute_points(todo, points, task, path, tfp, fps, rows, executor, max_workers, progress)
    if all(p.id in rows for p in points):
        _write_table(path, rows)
    return [rows[i] for i in sorted(rows)]


def _check_sweep_args(points: Any, task: Any, out_csv: Any, max_workers: Any, fresh: Any) -> tuple[list[SweepPoint], Path, int | None]:
    """:func:`run_sweep`'s arguments checked: the points as a list, the table's path, the
    worker count (None: the default)."""
    points = list(_sequence("points", points))
    for k, p in enumerate(points):
        if not isinstance(p, SweepPoint):
            raise ConfigError.field(f"points[{k}]", p, "a SweepPoint")
    if not points:
        raise ConfigError.field("points", "empty", "at least one SweepPoint")
    ids = [p.id for p in points]
    if len(set(ids)) != len(ids):
        raise ConfigError.field("points", "duplicate ids", "unique SweepPoint.id values")
    if not isinstance(task, SweepTask):
        raise ConfigError.field("task", type(task).__name__, "a SweepTask")
    if max_workers is not None:
        max_workers = integer("max_workers", max_workers, minimum=1)
    if not isinstance(fresh, (bool, np.bool_)):
        raise ConfigError.field("fresh", fresh, "True or False")
    if not isinstance(out_csv, (str, os.PathLike)) or str(out_csv) == "":
        raise ConfigError.field("out_csv", out_csv, "a file path")
    path = Path(out_csv)
    output_dir("out_csv (its folder)", path.parent)
    if path.is_dir():
        raise ConfigError.field("out_csv", str(path), "a file path (it is a folder)")
    return points, path, max_workers


def _write_table(path: Path, rows: dict[int, dict]) -> None:
    """The header and ``rows`` sorted by id, atomically (a crash leaves the old or the new)."""
    fileio.write_bytes(path, (_HEADER + "\n").encode() + b"".join(_format_row(rows[i]) for i in sorted(rows)))


def _prepare_table(path: Path, points: list[SweepPoint], task: SweepTask, fresh: bool) -> tuple[str, dict[int, str], dict[int, dict]]:
    """Read what ``path`` holds, refuse another sweep's table, keep the reusable rows.

    Rewrites the table when it must (fresh, a torn tail, failed rows, none yet) and the task
    manifest beside it. Returns the task fingerprint, each point's fingerprint and the rows
    kept (by id).
    """
    desc = task_description(task)
    tfp = _digest(desc)
    by_id = {p.id: p for p in points}
    fps = {p.id: point_fingerprint(p, tfp) for p in points}
    sc = _Scan({}, 0) if fresh else _scan(path)
    _check_table(path, sc, by_id, fps, tfp, desc)
    keep = {i: r for i, r in sc.rows.items() if r["status"] == "ok"}
    retried = len(sc.rows) - len(keep)
    if fresh or sc.dropped or retried or not sc.rows:
        # Start from a clean table: header and the reusable rows (a torn tail is cut off here,
        # failed rows are computed again).
        _write_table(path, keep)
    if sc.dropped or retried:
        log.info("%s: dropped %d torn or malformed line(s), retrying %d failed point(s)", path, sc.dropped, retried)
    fileio.write_json(_manifest_path(path), {"format": FORMAT, "task_fingerprint": tfp, "task": desc})
    return tfp, fps, keep


def _compute_points(
    todo: list[SweepPoint],
    points: list[SweepPoint],
    task: SweepTask,
    path: Path,
    tfp: str,
    fps: dict[int, str],
    rows: dict[int, dict],
    executor: cf.Executor | None,
    max_workers: int | None,
    progress: Callable[[int, int, dict], None] | None,
) -> None:
    """Evaluate ``todo`` (of the sweep's ``points``) on ``executor`` (default: a pool of our
    own), appending each row to the table as it finishes and adding it to ``rows``; on Ctrl-C
    stop the workers and raise :class:`SweepInterrupted`."""
    own = executor is None
    futures: list[cf.Future] = []
    ok = False
    try:
        if own:
            n = min(max_workers or os.cpu_count() or 1, len(todo))
            executor = cf.ProcessPoolExecutor(max_workers=n, initializer=worker_init, initargs=(os.getpid(),))
        fd = os.open(path, os.O_WRONLY | os.O_APPEND)
        try:
            futures = [executor.submit(evaluate_point, p, task) for p in todo]
            for fut in cf.as_completed(futures):
                result = fut.result()
                result.update(task_fingerprint=tfp, point_fingerprint=fps[result["id"]])
                line = _format_row(result)
                _append(fd, line)
                row = _parse_row(next(csv.reader([line.decode().rstrip("\n")])))
                rows[row["id"]] = row
                if progress is not None:
                    progress(len(rows), len(points), row)
        finally:
            os.close(fd)
        ok = True
    except KeyboardInterrupt:
        raise SweepInterrupted(count_saved(points, task, path), len(points), path) from None
    finally:
        for f in futures:
            f.cancel()
        if own and executor is not None:
            if not ok:
                kill_pool(executor)
            executor.shutdown(wait=True, cancel_futures=True)
