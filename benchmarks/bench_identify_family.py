"""Identification on the plant family (issue 23): one 20 s multisine per member, ordinary sensors.

Each member of ``PlantFamily(seed=0)`` (MuJoCo contact plants: rollers, floor friction and
tilt, payload, wheel radius, drive delay and dead band drawn at random) plays a 20 s multisine
(``oc.excitation``, seed 0, 100 Hz), logged by ``record`` with the robustness runs' sensors
(encoders 2048 counts/rev, gyro, a 10 Hz pose fix of 2 mm / 5 mrad). From the nominal prior:

- ``identify`` as the issue measured it (multiple shooting, ``segment=2``, ``noise="estimate"``,
  m, Iz, J, friction, yaw_damping): on the first ``--ms-members`` members (about a minute each);
- ``identify`` (its default method, prediction error) with the same set plus the floor's slope,
  ``noise="estimate"``, the horizon chosen by 3-fold cross-validation;
- the same without the slope (what the method alone buys);
- the yardstick: m, Iz, J and viscous friction fitted by least squares to 0.5 s-ahead state
  errors from the *true* state every 0.1 s of the same log (it may use the truth: it is not a
  method).

Scored on two other runs of the member (a multisine of seed 1 and a lemniscate of 0.5 m,
10 s period under the nominal model's feed-forward torques): from the true state every 0.5 s,
each model predicts 2 s ahead; RMS position error; the ratio to the member's lumped model
(``lumped_params()``, which knows the member's true geometry). And in closed loop: the NMPC
(N = 20, 50 ms, no offset-free correction, true state) built on the lumped and on the
identified model tracks the same lemniscate on the member for 20 s; RMS position error.

Run: ``python benchmarks/bench_identify_family.py [--members 24] [--ms-members 4] [--json out.json]``.
About a minute per member plus a minute per multiple-shooting member, on a 2-core machine. The JSON
is strict and rewritten atomically after every member.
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
from scipy.optimize import least_squares  # noqa: E402

_ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(_ROOT))
from common import machine, table  # noqa: E402

import omnictrl as oc  # noqa: E402
from omnictrl.fileio import write_json  # noqa: E402
from omnictrl.identification.log import record  # noqa: E402
from omnictrl.plants import PlantFamily  # noqa: E402
from omnictrl.robustness import default_sensors  # noqa: E402

DT, T, H, EVERY = 0.01, 20.0, 2.0, 0.5
BASE = ("m", "Iz", "J", "friction", "yaw_damping")


def run(plant, U, x0=None) -> np.ndarray:
    """The plant's true world states under ``U`` (K + 1 rows)."""
    plant.reset(np.zeros(6) if x0 is None else x0, 0.0)
    X = [plant.state.copy()]
    for u in U:
        plant.step(u, DT)
        X.append(plant.state.copy())
    return np.array(X)


def rollouts(params: oc.RobotParams, X: np.ndarray, U: np.ndarray, horizon: float, every: float) -> tuple[list[int], np.ndarray]:
    """``horizon``-ahead predictions (world states) from the true states every ``every`` s."""
    robot = oc.OmniRobot(params)
    h, ev = int(round(horizon / DT)), int(round(every / DT))
    F = robot.discrete(DT, "rk4", 2).mapaccum(h)
    ks = list(range(0, len(U) - h, ev))
    ends = np.array([np.asarray(F(X[k], U[k:k + h].T))[:, -1] for k in ks])
    return ks, ends


def tracking(plant, params: oc.RobotParams, ref) -> float:
    """RMS position error (m) of the NMPC built on ``params`` tracking ``ref`` on ``plant`` for T s."""
    ctrl = oc.NMPC(oc.OmniRobot(params), horizon=20, dt=0.05, options=oc.MPCOptions(offset_free=0.0))
    return float(oc.closed_loop(plant, ctrl, ref, T).position_rmse)


def pos_error(params, X, U) -> float:
    ks, ends = rollouts(params, X, U, H, EVERY)
    e = ends[:, :2] - X[[k + int(round(H / DT)) for k in ks], :2]
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def naive(prior: oc.RobotParams, X: np.ndarray, U: np.ndarray) -> oc.RobotParams:
    """The yardstick: m, Iz, J, friction by least squares on 0.5 s-ahead state errors from the true state."""
    L = float(np.mean([w.distance for w in prior.wheels]))
    hz, h = 0.5, int(round(0.5 / DT))
    sc = np.array([prior.m, prior.Iz, prior.J, 1e-3])

    def make(q):
        return prior.replace(m=q[0] * sc[0], Iz=q[1] * sc[1], J=q[2] * sc[2], friction=q[3] * sc[3])

    def fun(q):
        ks, ends = rollouts(make(q), X, U, hz, 0.1)
        tgt = X[[k + h for k in ks]]
        e = ends - tgt
        return np.column_stack([e[:, 0], e[:, 1], L * e[:, 2], hz * e[:, 3], hz * e[:, 4], hz * L * e[:, 5]]).ravel()

    return make(least_squares(fun, np.array([1.0, 1.0, 1.0, 0.0]), bounds=([0.05, 0.05, 0.0, 0.0], np.inf)).x)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--members", type=int, default=24)
    ap.add_argument("--ms-members", type=int, default=4)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    fam = PlantFamily(seed=0)
    nom = fam.nominal
    robot = oc.OmniRobot(nom)
    U_est = oc.excitation(robot, T, kind="multisine", dt=DT, seed=0).tau
    U_ms = oc.excitation(robot, T, kind="multisine", dt=DT, seed=1).tau
    lem = oc.Lemniscate(amplitude=0.5, period=10.0)
    tg = np.arange(int(T / DT)) * DT + 0.5 * DT
    U_lem = np.clip(oc.inverse_torques(robot, lem, tg), -nom.limits.tau_max, nom.limits.tau_max)
    rows, out = [], []
    for i in range(a.members):
        plant = fam.plant(i)
        lumped = plant.lumped_params()
        log = record(plant, U_est, DT, default_sensors(DT, seed=i), seed=i, name=f"member {i} multisine")
        X_est = run(plant, U_est)
        val = {"multisine": (U_ms, run(plant, U_ms)), "lemniscate": (U_lem, run(plant, U_lem, lem.state(0.0)))}
        models: dict[str, tuple[oc.RobotParams, float]] = {}
        t0 = time.perf_counter()
        pem = oc.identify(nom, log, BASE + ("slope",), noise="estimate")
        models["prediction-error + slope"] = (pem.params, time.perf_counter() - t0)
        t0 = time.perf_counter()
        pem0 = oc.identify(nom, log, BASE, method="prediction-error", noise="estimate")
        models["prediction-error, no slope"] = (pem0.params, time.perf_counter() - t0)
        if i < a.ms_members:
            t0 = time.perf_counter()
            ms = oc.identify(nom, log, BASE, method="multiple-shooting", segment=2.0, noise="estimate")
            models["multiple shooting (before)"] = (ms.params, time.perf_counter() - t0)
        t0 = time.perf_counter()
        models["yardstick (true state)"] = (naive(nom, X_est, U_est), time.perf_counter() - t0)
        el = {nm: pos_error(lumped, X, U) for nm, (U, X) in val.items()}
        rec = {"member": i, "describe": fam.member(i).describe(), "lumped error [m]": el, "horizon [s]": pem.horizon,
               "held-out": pem.cv["candidates"].get(pem.horizon, {}), "models": {}}
        for nm, (p, wall) in models.items():
            rec["models"][nm] = {"wall [s]": wall, **{f"{v} ratio": pos_error(p, X, U) / el[v] for v, (U, X) in val.items()},
                                 "slope": [p.slope_x, p.slope_y], "m": p.m}
        rec["NMPC lemniscate RMSE [m]"] = {nm: tracking(plant, p, lem) for nm, p in (("lumped", lumped), ("identified", pem.params))}
        out.append(rec)
        line = [f"{i}", f"{el['multisine'] * 1e3:.0f} / {el['lemniscate'] * 1e3:.0f} mm"]
        for nm in ("prediction-error + slope", "prediction-error, no slope", "multiple shooting (before)", "yardstick (true state)"):
            m = rec["models"].get(nm)
            line.append("" if m is None else f"{m['multisine ratio']:.2f} / {m['lemniscate ratio']:.2f}")
        nm_ = rec["NMPC lemniscate RMSE [m]"]
        line.append(f"{nm_['lumped'] * 1e3:.1f} / {nm_['identified'] * 1e3:.1f} mm")
        line.append(f"{rec['models']['prediction-error + slope']['wall [s]']:.1f} s")
        rows.append(line)
        print(" | ".join(line), flush=True)
        if a.json:
            write_json(a.json, {"machine": machine(), "members": out})
    med = ["median", f"{np.median([r['lumped error [m]']['multisine'] for r in out]) * 1e3:.0f} / "
           f"{np.median([r['lumped error [m]']['lemniscate'] for r in out]) * 1e3:.0f} mm"]
    for nm in ("prediction-error + slope", "prediction-error, no slope", "multiple shooting (before)", "yardstick (true state)"):
        ms_ = [r["models"][nm] for r in out if nm in r["models"]]
        med.append(f"{np.median([m['multisine ratio'] for m in ms_]):.2f} / {np.median([m['lemniscate ratio'] for m in ms_]):.2f}"
                   f" (n={len(ms_)})")
    trk = np.array([[r["NMPC lemniscate RMSE [m]"]["lumped"], r["NMPC lemniscate RMSE [m]"]["identified"]] for r in out])
    med.append(f"{np.median(trk[:, 0]) * 1e3:.1f} / {np.median(trk[:, 1]) * 1e3:.1f} mm")
    walls = np.array([r["models"]["prediction-error + slope"]["wall [s]"] for r in out])
    med.append(f"{np.median(walls):.1f} s (max {walls.max():.1f})")
    rows.append(med)
    print()
    print(f"Identification on PlantFamily(seed=0) ({machine()}): one 20 s multisine at 100 Hz per member; "
          "2 s-ahead RMS position error from the true state, ratio to the member's lumped model (other multisine / lemniscate).")
    print()
    print(table(["member", "lumped error", "prediction-error + slope", "prediction-error, no slope", "multiple shooting (before)",
                 "yardstick (true state)", "NMPC lumped / identified", "identify wall"], rows))
    worst = max(max(r["models"]["prediction-error + slope"]["multisine ratio"], r["models"]["prediction-error + slope"]["lemniscate ratio"])
                for r in out)
    print(f"\nWorst member, prediction-error + slope: ratio {worst:.2f}; members better than lumped on both runs: "
          f"{sum(max(r['models']['prediction-error + slope']['multisine ratio'], r['models']['prediction-error + slope']['lemniscate ratio']) < 1 for r in out)}"
          f" of {len(out)}.")
    worse = [r["member"] for r in out if r["NMPC lemniscate RMSE [m]"]["identified"] > r["NMPC lemniscate RMSE [m]"]["lumped"]]
    print(f"NMPC on the lemniscate: the identified model tracks worse than the lumped one on {len(worse)} of {len(out)} members {worse}; "
          f"median ratio {np.median(trk[:, 1] / trk[:, 0]):.2f}.")


if __name__ == "__main__":
    main()
