"""Robustness benchmark (issue 20): the sensor-fed loop on a seeded family of contact plants.

Each run (:func:`omnictrl.robustness.family_run`): one member of ``PlantFamily(seed=0)`` (a
MujocoPlant with its own rollers, floor, contact, payload, wheel radius, tilt, torque delay and
dead band), a controller given the *nominal* model, a pipeline that turns sensors into the state
it sees, and a reference started from rest (``x0 = 0``); the pipelines, controllers and
references are those of :mod:`omnictrl.robustness`.

Reported per (pipeline, controller, reference): runs that raised, runs whose estimate
diverged (position error above 5 cm at any sample), tracking RMSE after the first 4 s p50 /
p95 / max, its ratio to the true-state loop on the same member (p50, p95, max, and the share
within 1.5x), estimation RMSE p50 / max, NEES median, fallbacks and estimator events.

Run: ``python benchmarks/bench_robustness.py [--members 50] [--pipelines truth,ekf]
[--controllers rti-of] [--references lem8,lem20] [--workers 2] [--traction MU]
[--json out.json] [--dask local|tcp://scheduler:8786]``. Every run is independent and seeded; two worker processes by default
(the machine has two cores: run nothing else beside it).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, table  # noqa: E402

from omnictrl.errors import ConfigError  # noqa: E402
from omnictrl.fileio import write_json  # noqa: E402
from omnictrl.plants import PlantFamily  # noqa: E402
from omnictrl.robustness import CONTROLLERS, PIPELINES, REFERENCES, family_run  # noqa: E402
from omnictrl.sweep import kill_pool, worker_init  # noqa: E402

#: How the table's heading says the run was interrupted (and the exit code is then 130).
INTERRUPTED = "interrupted: the runs that finished"


def run_one(job: tuple) -> dict:
    """One closed-loop run (:func:`omnictrl.robustness.family_run`); never raises."""
    member, pipeline, ctrl, ref_name, traction, family_seed = job
    return family_run(PlantFamily(seed=family_seed), member, pipeline, ctrl, ref_name, traction=traction).to_dict()


def _pct(a, q):
    return float(np.percentile(a, q)) if len(a) else math.nan


def summarise(results: list[dict]) -> tuple[list[list], list[str]]:
    truth = {(r["member"], r["controller"], r["reference"]): r.get("rmse") for r in results if r["pipeline"] == "truth" and r["raised"] is None}
    groups: dict[tuple, list[dict]] = {}
    for r in results:
        groups.setdefault((r["pipeline"], r["controller"], r["reference"]), []).append(r)
    rows, notes = [], []
    for key in sorted(groups, key=lambda k: (PIPELINES.index(k[0]), CONTROLLERS.index(k[1]), list(REFERENCES).index(k[2]))):
        rs = groups[key]
        ok = [r for r in rs if r["raised"] is None]
        raised = len(rs) - len(ok)
        for r in rs:
            if r["raised"] is not None and len(notes) < 12:
                notes.append(f"{key} member {r['member']}: {r['raised']}")
        div = sum(bool(r.get("diverged")) for r in ok)
        rm = np.array([r["rmse"] if r.get("rmse") is not None else np.nan for r in ok], dtype=float) * 1e3
        ratios = np.array([r["rmse"] / truth[(r["member"], key[1], key[2])] for r in ok
                           if truth.get((r["member"], key[1], key[2])) and key[0] != "truth"])
        est = np.array([r["est_rmse"] for r in ok if r.get("est_rmse") is not None], dtype=float) * 1e3
        estmax = np.array([r["est_max"] for r in ok if r.get("est_max") is not None], dtype=float) * 1e3
        nees = [r["nees"] for r in ok if r.get("nees") is not None]
        fb = sum(r["fallbacks"] for r in ok)
        ev: dict[str, int] = {}
        for r in ok:
            for k, v in (r.get("events") or {}).items():
                ev[k] = ev.get(k, 0) + v
        rows.append([
            key[0], key[1], key[2], len(rs), raised, div if key[0] != "truth" else "-",
            f"{_pct(rm, 50):.3g} / {_pct(rm, 95):.3g} / {rm.max() if len(rm) else math.nan:.3g}",
            (f"{_pct(ratios, 50):.2f} / {_pct(ratios, 95):.2f} / {ratios.max():.2f} ({100 * np.mean(ratios <= 1.5):.0f} %)" if len(ratios) else "-"),
            (f"{_pct(est, 50):.3g} / {estmax.max():.3g}" if len(est) else "-"),
            (f"{np.median(nees):.3g}" if nees else "-"),
            fb, ", ".join(f"{k} {v}" for k, v in sorted(ev.items())) or "-",
        ])
    return rows, notes


HEADERS = ["pipeline", "controller", "reference", "runs", "raised", "diverged", "tracking RMSE after 4 s p50 / p95 / max (mm)",
           "ratio to true state p50 / p95 / max (<= 1.5x)", "estimation RMSE p50 / max error (mm)", "NEES median", "fallbacks", "estimator events"]


class UsageError(Exception):
    """A bad argument: one line, exit status 2."""


def _names(flag: str, text: str, allowed) -> list[str]:
    names = [t.strip() for t in text.split(",")]
    bad = [t for t in names if t not in allowed]
    if not names or bad:
        raise UsageError(f"{flag} {text!r}: must be a comma-separated list of {', '.join(allowed)}")
    return names


def _report(results: list[dict], head: str) -> str:
    rows, notes = summarise(results)
    out = [head, "", table(HEADERS, rows)]
    if notes:
        out += ["", "Runs that raised (first 12):", *[f"- {n}" for n in notes]]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--members", type=int, default=50)
    ap.add_argument("--family-seed", type=int, default=0)
    ap.add_argument("--pipelines", default="truth,ekf,mhe,odometry")
    ap.add_argument("--controllers", default="rti,rti-of,vloop")
    ap.add_argument("--references", default="lem20,lem8,p2p")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--traction", type=float, default=None, metavar="MU",
                    help="give the controllers the traction limit of floor friction MU (e.g. 0.3, the family's lowest floor)")
    ap.add_argument("--json", default=None, help="write every run's figures here (rewritten as runs finish: an interrupted run keeps them)")
    ap.add_argument("--table", default=None, metavar="JSON", help="print the table of the runs saved in JSON (by --json) and exit")
    ap.add_argument("--dask", default=None, metavar="ADDRESS",
                    help="run on a dask.distributed cluster: a scheduler address (tcp://host:8786), or 'local' for a LocalCluster of --workers processes")
    a = ap.parse_args([] if argv is None else argv)  # run_all.py calls main() with none
    if a.table:
        try:
            results = json.loads(Path(a.table).read_text())
            members = sorted({int(r["member"]) for r in results})
            if not members:
                raise UsageError(f"--table {a.table}: holds no runs")
            return _report(results, f"Robustness, {len(results)} runs from {a.table} (members {members[0]}-{members[-1]})")
        except (OSError, ValueError, TypeError, KeyError, AttributeError) as exc:
            raise UsageError(f"--table {a.table}: not a JSON list of runs written by --json ({type(exc).__name__}: {exc})") from None
    if a.members < 1 or a.workers < 1 or a.family_seed < 0:
        raise UsageError(f"--members {a.members}, --workers {a.workers}, --family-seed {a.family_seed}: must be >= 1, >= 1 and >= 0")
    if a.traction is not None and not (a.traction > 0.0):
        raise UsageError(f"--traction {a.traction}: must be a floor friction coefficient > 0 (inf: no limit)")
    pipes = _names("--pipelines", a.pipelines, PIPELINES)
    ctrls = _names("--controllers", a.controllers, CONTROLLERS)
    refs = _names("--references", a.references, list(REFERENCES))
    if a.json is not None and (not a.json or Path(a.json).is_dir() or not Path(a.json).resolve().parent.is_dir()):
        raise UsageError(f"--json {a.json!r}: must be a file in an existing folder")
    try:
        PlantFamily(seed=a.family_seed)
    except ConfigError as exc:
        raise UsageError(f"--family-seed {a.family_seed}: {exc}") from None
    if "truth" not in pipes:
        pipes = ["truth", *pipes]
    jobs = [(m, p, c, r, a.traction, a.family_seed) for m in range(a.members) for p in pipes for c in ctrls for r in refs]
    t0 = time.perf_counter()
    results: list[dict] = []
    # SIGTERM ends the run like Ctrl-C: the workers are stopped and what finished is kept.
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    cluster = None
    if a.dask:
        from dask.distributed import Client, LocalCluster

        cluster = LocalCluster(n_workers=a.workers, threads_per_worker=1, processes=True, dashboard_address=None) if a.dask == "local" else None
        client = Client(cluster if cluster is not None else a.dask)
        ex = client.get_executor()
    else:
        ex = ProcessPoolExecutor(max_workers=a.workers, initializer=worker_init, initargs=(os.getpid(),))
    interrupted = False
    try:
        for i, r in enumerate(ex.map(run_one, jobs, chunksize=1)):
            results.append(r)
            if a.json:
                write_json(a.json, results)
            if (i + 1) % 20 == 0 or i + 1 == len(jobs):
                print(f"  {i + 1}/{len(jobs)} runs, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        interrupted = True
        if not a.dask:
            kill_pool(ex)
    finally:
        if a.dask:
            client.close()
            if cluster is not None:
                cluster.close()
        else:
            ex.shutdown(wait=not interrupted, cancel_futures=True)
    if a.json:
        write_json(a.json, results)
    head = (f"Robustness on PlantFamily(seed={a.family_seed}), members 0-{a.members - 1} ({machine()}); controllers on the nominal model"
            + (f", traction limit mu = {a.traction:g}" if a.traction else "") + f"; {len(results)} of {len(jobs)} runs in {time.perf_counter() - t0:.0f} s"
            + (f" ({INTERRUPTED})" if interrupted else "") + ".")
    return _report(results, head) if results else head


if __name__ == "__main__":
    try:
        text = main(sys.argv[1:])
        print(text)
        sys.exit(130 if f"({INTERRUPTED})" in text else 0)
    except UsageError as exc:
        print(f"bench_robustness: {exc}", file=sys.stderr)
        sys.exit(2)
