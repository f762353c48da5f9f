"""How long identify takes on one 20 s log at 100 Hz (issue 23's goal: <= 10 s including the build).

The logs of ``bench_identify_family.py`` (members of ``PlantFamily(seed=0)``, one 20 s multisine
each, the robustness runs' sensors). For each member: ``identify`` with its default method
(prediction error) on m, Iz, J, friction, yaw_damping and the slope with ``noise="estimate"``,
its window predictions compiled (a warm cache: the build is timed once, first) and in the
CasADi VM (``CC`` pointing nowhere); and multiple shooting with the issue's settings
(``segment=2``, the method before) on the first ``--ms-members``. Wall times of the whole call;
median, p90 and max over the members, and the ratios in the same run.

Run: ``python benchmarks/bench_identify_speed.py [--members 8] [--ms-members 2]`` on a quiet machine.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

_ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(_ROOT))
from common import machine, table  # noqa: E402

import omnictrl as oc  # noqa: E402
from omnictrl.identification.log import record  # noqa: E402
from omnictrl.plants import PlantFamily  # noqa: E402
from omnictrl.robustness import default_sensors  # noqa: E402

DT, T = 0.01, 20.0
EST = ("m", "Iz", "J", "friction", "yaw_damping", "slope")


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--members", type=int, default=8)
    ap.add_argument("--ms-members", type=int, default=2)
    a = ap.parse_args()
    fam = PlantFamily(seed=0)
    nom = fam.nominal
    U = oc.excitation(oc.OmniRobot(nom), T, kind="multisine", dt=DT, seed=0).tau
    logs = [record(fam.plant(i), U, DT, default_sensors(DT, seed=i), seed=i, name=f"member {i}") for i in range(a.members)]
    first = timed(lambda: oc.identify(nom, logs[0], EST, noise="estimate"))  # may build the C step functions
    rows, walls = [], {"compiled": [], "VM": [], "multiple shooting": []}
    for i, lg in enumerate(logs):
        c = timed(lambda lg=lg: oc.identify(nom, lg, EST, noise="estimate"))
        old = os.environ.get("CC")
        os.environ["CC"] = "/nonexistent-cc"  # no compiler: the CasADi VM
        try:
            v = timed(lambda lg=lg: oc.identify(nom, lg, EST, noise="estimate"))
        finally:
            os.environ.pop("CC") if old is None else os.environ.__setitem__("CC", old)
        m = timed(lambda lg=lg: oc.identify(nom, lg, EST[:5], method="multiple-shooting", segment=2.0, noise="estimate")) if i < a.ms_members else None
        walls["compiled"].append(c)
        walls["VM"].append(v)
        if m is not None:
            walls["multiple shooting"].append(m)
        rows.append([str(i), f"{c:.2f} s", f"{v:.2f} s", f"{v / c:.2f}x", "" if m is None else f"{m:.1f} s ({m / c:.1f}x)"])
        print(" | ".join(rows[-1]), flush=True)

    def stats(x):
        x = np.asarray(x)
        return f"{np.median(x):.2f} / {np.percentile(x, 90):.2f} / {x.max():.2f} s" if x.size else ""

    rows.append(["median / p90 / max", stats(walls["compiled"]), stats(walls["VM"]),
                 f"{np.median(np.array(walls['VM']) / np.array(walls['compiled'])):.2f}x", stats(walls["multiple shooting"])])
    print()
    print(f"identify on one 20 s log at 100 Hz ({machine()}), {', '.join(EST)}, noise='estimate'; "
          f"the first call (with any build of the compiled step functions) {first:.2f} s:")
    print()
    print(table(["member", "prediction error, compiled", "prediction error, VM", "VM / compiled", "multiple shooting (segment 2, before)"], rows))


if __name__ == "__main__":
    main()
