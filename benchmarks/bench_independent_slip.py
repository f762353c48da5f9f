"""Independent check: the sensor-fed loop on a slip plant the project did not build.

The plant is ``SlipPlant`` of ``tests/test_independent_slip_plant.py`` (its equations are in
that module's docstring): a planar chassis on the nominal layout whose wheels are their own
degrees of freedom, with a regularised-Coulomb contact ``F = mu N tanh(s / s0)`` along each
drive direction and free rollers across. The seeded family draws the floor friction
``mu`` in [0.3, 1.2], the mass (and yaw inertia) x[0.8, 1.2], the slip scale ``s0`` in
[0.01, 0.05] m/s (log-uniform) and the wheel inertia x[0.7, 1.3].

Each member runs, from rest, ``Lemniscate(amplitude=1, period=P)`` for P = 20 s and 8 s,
with the offset-free RTI NMPC (N = 20, 50 ms, ``offset_free=0.2``) on the *nominal* model,
fed either by an EKF (encoders 2048, gyro, 10 Hz pose fix 2 mm / 5 mrad 50 ms late; per-wheel
scale as in the project's robustness runs) or by the true state. Reported: tracking RMSE after
4 s (true state vs reference), the EKF-fed / true-state ratio, position estimation RMSE and
max (estimate vs truth), NEES median, fallbacks (faults), rejected pose fixes, EKF events,
the share of samples with a wheel sliding at full traction, and whether a run raised.

A baseline row runs the same loop on the project's own ``RigidPlant`` with the nominal
parameters (what the EKF-fed loop gives when the plant *is* the model); ``--corner`` adds the
family's worst corner (mu 0.3, mass x0.8, s0 50 mm/s, J x1.3). The summary table is over the
family members only.

Run: ``python benchmarks/bench_independent_slip.py [--members 8] [--seed 0] [--T 20]
[--wheel-scale per-wheel|off] [--rigid-encoders] [--corner] [--no-baseline] [--json out.json]``.
One process; about 10 s per member at T = 20 s on a shared 2-core machine. The JSON is strict
and rewritten atomically after every member; Ctrl-C (or SIGTERM) prints the tables of the
runs that finished, keeps them in the JSON and exits with 130.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import signal
import sys
import time
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402

_ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(_ROOT))
from common import table  # noqa: E402

import omnictrl as oc  # noqa: E402
from omnictrl.estimation import CONTACT_ENCODERS  # noqa: E402
from omnictrl.fileio import write_json  # noqa: E402
from tests.test_independent_slip_plant import LOOP_MEMBERS, SETTLE, family_member, member_plant, run_loop  # noqa: E402

#: The project's own "diverged" threshold (omnictrl.robustness.DIVERGED): 5 cm at any sample.
DIVERGED = 0.05
PERIODS = (20.0, 8.0)


def machine_line() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    load = ""
    try:
        load = f", load average {os.getloadavg()[0]:.2f}"
    except OSError:
        pass
    return f"{cpu}; {platform.machine()}, {os.cpu_count()} cores{load}; Python {platform.python_version()}, NumPy {np.__version__}"


def mm(v) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v * 1e3:.3g}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--members", type=int, default=8, help="family members 0..N-1 (default 8)")
    ap.add_argument("--seed", type=int, default=0, help="family seed (default 0)")
    ap.add_argument("--T", type=float, default=20.0, help="run length in s (default 20)")
    ap.add_argument("--wheel-scale", choices=("per-wheel", "off"), default="per-wheel", help="EKF estimate_wheel_scale")
    ap.add_argument("--rigid-encoders", action="store_true",
                    help="the EKF without the creep and wheel-rate noise of the project's robustness runs (its configuration before issue 20's encoder model)")
    ap.add_argument("--corner", action="store_true", help="also run the family's worst corner (mu 0.3, mass x0.8, s0 50 mm/s, J x1.3)")
    ap.add_argument("--no-baseline", action="store_true", help="skip the baseline row: the project's own RigidPlant (nominal) in the same loop")
    ap.add_argument("--json", type=Path, default=None, help="write every run as JSON here")
    a = ap.parse_args(argv)
    if a.members < 1:
        ap.error(f"--members {a.members}: must be >= 1")
    if not 0 <= a.seed < 2**32:
        ap.error(f"--seed {a.seed}: must be in [0, 2**32 - 1]")
    if not (math.isfinite(a.T) and a.T >= 1.0):
        ap.error(f"--T {a.T:g}: must be a finite run length of at least 1 s")
    if a.json is not None and (a.json.is_dir() or not a.json.resolve().parent.is_dir()):
        ap.error(f"--json {a.json}: must be a file in an existing folder")
    ws = False if a.wheel_scale == "off" else a.wheel_scale
    # The project's robustness configuration (omnictrl.estimation.CONTACT_ENCODERS, as
    # omnictrl.robustness.make_estimator uses it), not tuned on this plant; the scale is --wheel-scale.
    ekf_options = {} if a.rigid_encoders else {k: v for k, v in CONTACT_ENCODERS["EKF"].items() if k != "estimate_wheel_scale"}
    settle = min(SETTLE, a.T / 2)
    print(f"machine: {machine_line()}")
    print(f"family seed {a.seed}, {a.members} members, T = {a.T:g} s, tracking RMSE after {settle:g} s, EKF wheel scale {a.wheel_scale}"
          + (", rigid encoder model" if a.rigid_encoders else ", creep and adaptive wheel-rate noise"), flush=True)
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))

    def save(wall: float, interrupted: bool = False) -> None:
        if a.json:
            write_json(a.json, {"machine": machine_line(), "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(a).items()},
                                "wall": wall, "interrupted": interrupted, "runs": runs})
    t_start = time.perf_counter()
    rows, runs = [], []
    cases = [(str(k), family_member(k, a.seed)) for k in range(a.members)]
    if a.corner:
        cases.append(("corner", LOOP_MEMBERS["corner"]))
    if not a.no_baseline:
        cases.insert(0, ("RigidPlant", None))
    interrupted = False
    try:
        _run_cases(cases, a, ws, ekf_options, rows, runs, save, t_start)
    except KeyboardInterrupt:
        interrupted = True
        print("interrupted: the tables of the runs that finished", file=sys.stderr, flush=True)
    wall = time.perf_counter() - t_start
    save(wall, interrupted)
    _report(a, rows, runs, len(cases), wall, settle)
    return 130 if interrupted else 0


def _run_cases(cases, a, ws, ekf_options, rows, runs, save, t_start) -> None:
    """Every (plant, reference) pair, truth and EKF; ``rows`` and ``runs`` grow as they finish
    (the JSON rewritten after each plant)."""
    for k, mem in cases:
        for P in PERIODS:
            pair = {}
            for pipe in ("truth", "ekf"):
                plant = oc.RigidPlant(oc.RobotParams()) if mem is None else member_plant(mem)
                seed = 1000 + (int(k) if k.isdigit() else 999)
                r = run_loop(plant, pipe, P, a.T, seed=seed, wheel_scale=ws, ekf_options=ekf_options)
                r.pop("result", None)
                r.update(member=k, **{f"m_{key}": v for key, v in (mem or {}).items()})
                pair[pipe] = r
                runs.append(r)
            tr, ek = pair["truth"], pair["ekf"]
            ratio = ek["rmse"] / tr["rmse"] if tr["rmse"] and math.isfinite(tr["rmse"]) and math.isfinite(ek["rmse"]) else math.nan
            ev = ", ".join(f"{n} {c}" for n, c in sorted(ek["events"].items())) or "-"
            raised = "; ".join(f"{p}: {pair[p]['raised'][:60]}" for p in pair if pair[p]["raised"]) or "no"
            desc = ["-"] * 4 if mem is None else [f"{mem['mu']:.2f}", f"{mem['mass']:.2f}", f"{mem['s0'] * 1e3:.0f}", f"{mem['J']:.2f}"]
            slide = lambda r: "-" if not math.isfinite(r["slide_share"]) else f"{r['slide_share'] * 100:.0f}"  # noqa: E731
            rows.append([
                k, *desc, f"{P:g}",
                mm(tr["rmse"]), f"{tr['fallbacks']} ({tr['faults']})", slide(tr),
                mm(ek["rmse"]), "-" if not math.isfinite(ratio) else f"{ratio:.2f}",
                mm(ek["est_rmse"]), mm(ek["est_max"]), "-" if ek["nees"] is None else f"{ek['nees']:.3g}",
                f"{ek['fallbacks']} ({ek['faults']})", str(ek["rejected"].get("pose", 0)), ev, slide(ek), raised,
            ])
            print(f"  member {k} P {P:g}: truth {mm(tr['rmse'])} mm, EKF {mm(ek['rmse'])} mm, est {mm(ek['est_rmse'])} mm "
                  f"(max {mm(ek['est_max'])}), {tr['wall'] + ek['wall']:.1f} s", flush=True)
        save(time.perf_counter() - t_start)


def _report(a, rows, runs, n_cases, wall, settle) -> None:
    """The per-run table and the family summary of what finished."""
    print()
    print(table(["member", "mu", "mass x", "s0 [mm/s]", "J x", "P [s]",
                 "truth: track [mm]", "truth: fb (faults)", "truth: sliding [%]",
                 "EKF: track [mm]", "EKF/truth", "EKF: est RMSE [mm]", "EKF: est max [mm]", "NEES p50",
                 "EKF: fb (faults)", "fixes rejected", "EKF events", "EKF: sliding [%]", "raised"], rows))
    print()
    summ = []
    for P in PERIODS:
        fam = [r for r in runs if r["member"].isdigit() and r["period"] == P]
        tr = [r for r in fam if r["pipeline"] == "truth"]
        ek = [r for r in fam if r["pipeline"] == "ekf"]
        ratios = np.array([e["rmse"] / t["rmse"] for e, t in zip(ek, tr) if math.isfinite(e["rmse"]) and math.isfinite(t["rmse"]) and t["rmse"] > 0])
        est = np.array([e["est_rmse"] for e in ek if e["est_rmse"] is not None])
        emax = np.array([e["est_max"] for e in ek if e["est_max"] is not None])
        summ.append([
            f"lemniscate {P:g} s", f"{sum(bool(r['raised']) for r in tr)} / {sum(bool(r['raised']) for r in ek)}",
            mm(float(np.median([r["rmse"] for r in tr]))), mm(float(np.median([r["rmse"] for r in ek]))),
            "-" if not ratios.size else f"{np.median(ratios):.2f}", "-" if not ratios.size else f"{np.mean(ratios <= 1.5) * 100:.0f} %",
            "-" if not est.size else mm(float(np.median(est))), "-" if not emax.size else f"{int(np.sum(emax > DIVERGED))}",
            "-" if not est.size else f"{int(sum(e['est_rmse'] >= e['est_bound'] for e in ek if e['est_rmse'] is not None))}",
            str(sum(r["faults"] for r in ek)),
        ])
    print(f"Over the {a.members} family members only (not the baseline or the corner):")
    print(table(["reference", "raised truth / EKF", "truth track p50 [mm]", "EKF track p50 [mm]", "ratio p50", "ratio <= 1.5x",
                 "est RMSE p50 [mm]", "est max > 5 cm", "est RMSE >= bound", "EKF faults"], summ))
    print(f"\n{len(runs)} runs ({n_cases} plants x 2 references x 2 pipelines planned) in {wall:.0f} s; tracking RMSE after {settle:g} s")


if __name__ == "__main__":
    raise SystemExit(main())
