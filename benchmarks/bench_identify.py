"""Identification benchmark (issue 12): identify m, Iz, J and viscous friction from 20 s at
100 Hz on the project's rigid plant (target: at most 5 s).

The plant is the default robot with friction 0.02 N m s/rad; the prior model is off by
+20 % in m, -20 % in Iz, +30 % in J and has half the friction. The experiment is a 20 s
multisine (``oc.excitation``, 2 m x 2 m area) recorded with white noise of 1 mrad on the wheel
angles and 1 mrad/s on the gyro. Rows: each method, the first call (building the solver)
and a repeat (the solver reused); the estimates' errors in units of their standard deviations.

Run: ``python benchmarks/bench_identify.py`` (``--T 5`` for a short run).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import fmt_time, machine, table  # noqa: E402

import omnictrl as oc  # noqa: E402
from omnictrl.identification import record  # noqa: E402
from omnictrl.plants import RigidPlant  # noqa: E402

EST = ("m", "Iz", "J", "friction")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--T", type=float, default=20.0, help="log duration (s)")
    ap.add_argument("--dt", type=float, default=0.01, help="sample period (s)")
    args = ap.parse_args(argv)
    truth = oc.RobotParams(friction=0.02)
    prior = truth.scaled(mass=1.2, Iz=0.8, J=1.3, friction=0.01)
    t0 = time.perf_counter()
    ex = oc.excitation(prior, args.T, "multisine", dt=args.dt, seed=0)
    t_ex = time.perf_counter() - t0
    log = record(RigidPlant(truth), ex.tau, args.dt, noise={"wheel_angles": 1e-3, "gyro": 1e-3}, seed=0)
    rows = []
    worst = 0.0
    for method in ("multiple-shooting", "simulation-error"):
        for call in ("first (build + solve)", "repeat (solver reused)"):
            t0 = time.perf_counter()
            ident = oc.identify(prior, log, EST, method=method)
            wall = time.perf_counter() - t0
            if method == "multiple-shooting":
                worst = max(worst, wall)
            z = ", ".join(f"{nm} {(ident.values[nm] - getattr(truth, nm)) / ident.std[nm]:+.2f}" for nm in EST)
            rows.append([method, call, fmt_time(wall), fmt_time(ident.solve_time), ident.iterations, ident.status, z])
    print(f"identify from {args.T:g} s at {1 / args.dt:g} Hz ({log.rows} samples, wheel angles + gyro), {machine()}")
    print(f"excitation design (multisine): {fmt_time(t_ex)}")
    print(table(["method", "call", "wall", "IPOPT", "iterations", "status", "(estimate - truth) / std"], rows))
    print(f"target: at most 5 s for multiple shooting: worst {worst:.2f} s -> {'met' if worst <= 5.0 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
