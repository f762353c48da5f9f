"""Identification on MujocoPlant (issue 12, section 4): identified against lumped parameters.

- Estimation run: a 20 s multisine (``oc.excitation``, seed 0, 100 Hz) on the default
  MujocoPlant, logged by ``record`` with white noise (wheel angles 1e-4 rad, wheel speeds
  1e-2 rad/s, gyro 1e-3 rad/s, pose 1 mm).
- ``oc.identify`` of ``m, Iz, J, friction`` in several settings (multiple-shooting segment
  length, the estimated set (also with ``yaw_damping``), and the multisine together with a lemniscate of its own,
  amplitude 0.4 m, period 8 s, under feed-forward), against ``lumped_params()`` (the rigid
  parameters of the bodies as built), with 95 % intervals.
- A bound: the rigid model (m, Iz, J, friction) fitted directly to the metric below on the
  estimation run (scipy least squares), i.e. the best any identification of these parameters
  could do on that run's kind of motion; and each run fitted to its own metric (in-sample):
  what no rigid model with these parameters can beat on that run.
- More estimation data: two and three 20 s multisines (seeds 0, 9, 10).
- ``noise="estimate"``: each channel weighted by its own residual level (re-weighted solves)
  instead of the declared sensor noise, under which the encoders (1e-4 rad, but they also
  see the wheels' slip) decide the fit alone.
- Validation runs (not used for estimation): eight other multisines (seeds 1-8; the median,
  minimum and maximum of their ratios) and a lemniscate (amplitude 0.5 m, period 10 s) under
  feed-forward torques. Metric: from the plant's true state every 0.5 s, roll each rigid
  model out 2 s under the logged torques (``oc.simulate``) and compare positions; RMS over the
  starts; ratio identified / lumped.
- Two floors. The best constant rigid model for multisine motion: m, Iz, J, friction and
  yaw_damping fitted to the metric of the eight validation multisines together (in-sample,
  so no identification from other runs can expect to beat it). And the plant itself: MuJoCo
  restarted from its own full state at each start with only the hub angles (the roller phase
  under each wheel) drawn at random, the mean of 4 draws as the prediction: what a model
  exact in everything but the roller phase would predict, so what a model without it cannot
  beat by much.
- The NMPC (N = 20, 50 ms, no offset-free correction) with each model on MujocoPlant, on the
  default lemniscate for 20 s: position RMSE.

Run: ``python benchmarks/bench_identify_mujoco.py`` (needs the ``mujoco`` extra; about 12 min).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, table  # noqa: E402

import omnictrl as oc  # noqa: E402
from omnictrl.identification.log import record  # noqa: E402
from omnictrl.plants import MujocoPlant  # noqa: E402

DT, T, H, EVERY = 0.01, 20.0, 2.0, 0.5
NOISE = {"wheel_angles": 1e-4, "wheel_speeds": 1e-2, "gyro": 1e-3, "pose": 1e-3}
EST = ("m", "Iz", "J", "friction")
#: name -> (estimation logs, identify keywords); "ms" the multisine, "lem" a lemniscate of its own.
SETTINGS = {
    "identify, multisine, segment 0.5 s (default)": (("ms",), dict()),
    "identify, multisine, segment 2 s": (("ms",), dict(segment=2.0)),
    "identify, multisine, segment 4 s": (("ms",), dict(segment=4.0)),
    "identify, multisine, m Iz J (friction 0), segment 2 s": (("ms",), dict(segment=2.0, estimate=("m", "Iz", "J"))),
    "identify, multisine + lemniscate 0.4 m 8 s, segment 0.5 s": (("ms", "lem"), dict()),
    "identify, multisine + lemniscate 0.4 m 8 s, segment 4 s": (("ms", "lem"), dict(segment=4.0)),
    "identify + yaw_damping, multisine, segment 4 s": (("ms",), dict(segment=4.0, estimate=EST + ("yaw_damping",))),
    "identify + yaw_damping, multisine + lemniscate, segment 4 s": (("ms", "lem"), dict(segment=4.0, estimate=EST + ("yaw_damping",))),
    "identify + yaw_damping, multisine, segment 2 s, noise estimated": (("ms",), dict(segment=2.0, estimate=EST + ("yaw_damping",), noise="estimate")),
    "identify + yaw_damping, multisine, segment 4 s, noise estimated": (("ms",), dict(segment=4.0, estimate=EST + ("yaw_damping",), noise="estimate")),
    "identify + yaw_damping, multisine + lemniscate, segment 4 s, noise estimated": (("ms", "lem"), dict(segment=4.0, estimate=EST + ("yaw_damping",), noise="estimate")),
    "identify + yaw_damping, 2 multisines (40 s), segment 2 s, noise estimated": (("ms", "ms9"), dict(segment=2.0, estimate=EST + ("yaw_damping",), noise="estimate")),
    "identify + yaw_damping, 3 multisines (60 s), segment 2 s, noise estimated": (("ms", "ms9", "ms10"), dict(segment=2.0, estimate=EST + ("yaw_damping",), noise="estimate")),
}
VAL_SEEDS = range(1, 9)
PHASES = 4
NMPC_MODELS = ("lumped", "identify, multisine, segment 0.5 s (default)", "identify, multisine, segment 4 s",
               "identify, multisine + lemniscate 0.4 m 8 s, segment 4 s", "identify + yaw_damping, multisine, segment 4 s",
               "identify + yaw_damping, multisine + lemniscate, segment 4 s", "identify + yaw_damping, multisine, segment 2 s, noise estimated",
               "identify + yaw_damping, multisine, segment 4 s, noise estimated", "identify + yaw_damping, multisine + lemniscate, segment 4 s, noise estimated",
               "identify + yaw_damping, 3 multisines (60 s), segment 2 s, noise estimated",
               "bound: fitted to the metric (estimation run)", "floor: best rigid model for the 8 multisines (in-sample)")


def run(plant, U, x0=None, snapshots: dict | None = None) -> np.ndarray:
    """The plant's true states under ``U``; ``snapshots`` (if given) gets MuJoCo's full state
    at every prediction start."""
    plant.reset(np.zeros(6) if x0 is None else x0, 0.0)
    X = [plant.state]
    every = int(round(EVERY / DT))
    for k, u in enumerate(U):
        if snapshots is not None and k % every == 0:
            snapshots[k] = (plant.data.qpos.copy(), plant.data.qvel.copy(), plant._phi)
        plant.step(u, DT)
        X.append(plant.state)
    return np.array(X)


def phase_floor(plant, X, U, snapshots: dict, rng) -> np.ndarray:
    """Position errors of the plant itself restarted from its full state at each start with
    the hub angles (roller phase) drawn at random, the mean of PHASES draws as the prediction."""
    mj, h, e = plant._mj, int(round(H / DT)), []
    for k in range(0, len(U) - h, int(round(EVERY / DT))):
        ends = []
        for _ in range(PHASES):
            qpos, qvel, phi = snapshots[k]
            mj.mj_resetData(plant.model, plant.data)
            plant.data.qpos[:], plant.data.qvel[:], plant._phi = qpos, qvel, phi
            plant.data.qpos[plant._hub_q] += rng.uniform(0.0, 2.0 * np.pi, plant.nu)
            mj.mj_forward(plant.model, plant.data)
            for j in range(h):
                plant.step(U[k + j], DT)
            ends.append(plant.state[:2].copy())
        e.append(np.mean(ends, axis=0) - X[k + h, :2])
    return np.array(e)


def pred_errors(params, X, U) -> np.ndarray:
    """Position errors (m, x and y stacked) of 2 s-ahead rollouts from the true states every 0.5 s."""
    r = oc.OmniRobot(params)
    h = int(round(H / DT))
    e = []
    for k in range(0, len(U) - h, int(round(EVERY / DT))):
        tr = oc.simulate(r, X[k], U[k:k + h], T=H, dt=DT)
        e.append(tr.x[-1, :2] - X[k + h, :2])
    return np.array(e)


def rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def main() -> None:
    base = oc.RobotParams()
    robot = oc.OmniRobot(base)
    plant = MujocoPlant(base)
    lumped = plant.lumped_params()
    U = oc.excitation(robot, T, kind="multisine", dt=DT, seed=0).tau
    log = record(plant, U, DT, noise=NOISE, seed=0, name="excite")
    lem2 = oc.Lemniscate(amplitude=0.4, period=8.0)
    tg = np.arange(int(T / DT)) * DT + 0.5 * DT
    U2 = np.clip(oc.inverse_torques(robot, lem2, tg), -base.limits.tau_max, base.limits.tau_max)
    logs = {"ms": log, "lem": record(plant, U2, DT, x0=lem2.state(0.0), noise=NOISE, seed=1, name="lemniscate 0.4 m 8 s")}
    # More estimation data: multisines of seeds outside the validation ones.
    for s in (9, 10):
        logs[f"ms{s}"] = record(plant, oc.excitation(robot, T, kind="multisine", dt=DT, seed=s).tau, DT, noise=NOISE, seed=s, name=f"excite {s}")
    lem = oc.Lemniscate(amplitude=0.5, period=10.0)
    val = {f"multisine seed {s}": (oc.excitation(robot, T, kind="multisine", dt=DT, seed=s).tau, None) for s in VAL_SEEDS}
    val["lemniscate, feed-forward"] = (np.clip(oc.inverse_torques(robot, lem, tg), -base.limits.tau_max, base.limits.tau_max), lem.state(0.0))
    snaps: dict[str, dict] = {"estimation run": {}}
    runs = {"estimation run": (U, run(plant, U, snapshots=snaps["estimation run"]))}
    for nm, (Uv, x0) in val.items():
        snaps[nm] = {}
        runs[nm] = (Uv, run(plant, Uv, x0, snapshots=snaps[nm]))
    ms_runs = [f"multisine seed {s}" for s in VAL_SEEDS]

    models = {"lumped": (lumped, None)}
    for nm, (which, kw) in SETTINGS.items():
        kw = dict(kw)
        est = kw.pop("estimate", EST)
        t0 = time.perf_counter()
        idn = oc.identify(lumped, [logs[w] for w in which], estimate=est, **kw)
        models[nm] = (idn.params, idn)
        print(f"{nm}: {idn.status}, {time.perf_counter() - t0:.1f} s", flush=True)
    names = (*EST, "yaw_damping")
    sc = np.array([lumped.m, lumped.Iz, lumped.J, 1e-3, 0.05])

    def fitted(which, yaw: bool):
        """m, Iz, J, friction (and yaw_damping) fitted to the metric of the runs ``which``."""
        def make(q):
            kw = {k: q[i] * sc[i] for i, k in enumerate(names[:len(q)])}
            return lumped.replace(**kw)

        el = {rn: rms(pred_errors(lumped, runs[rn][1], runs[rn][0])) for rn in which}

        def fun(q):
            p = make(q)
            return np.concatenate([pred_errors(p, runs[rn][1], runs[rn][0]).ravel() / el[rn] for rn in which])

        q0 = np.array([1.0, 1.0, 1.0, 0.0] + ([0.0] if yaw else []))
        return make(least_squares(fun, q0, bounds=([0.1, 0.1, 0.0, 0.0] + ([0.0] if yaw else []), np.inf)).x)

    # The bound: the same four parameters fitted to the metric itself on the estimation run.
    models["bound: fitted to the metric (estimation run)"] = (fitted(["estimation run"], False), None)
    models["floor: best rigid model for the 8 multisines (in-sample)"] = (fitted(ms_runs, True), None)
    print("bounds fitted", flush=True)
    rng = np.random.default_rng(0)
    floor = {rn: rms(phase_floor(plant, X, Ur, snaps[rn], rng)) for rn, (Ur, X) in runs.items()}
    print("phase floor done", flush=True)

    prow = []
    for nm, (p, idn) in models.items():
        cells = [nm]
        for k in names:
            v = getattr(p, k)
            if idn is not None and idn.intervals.get(k) is not None:
                lo, hi = idn.intervals[k]
                cells.append(f"{v:.4g} [{lo:.4g}, {hi:.4g}]")
            else:
                cells.append(f"{v:.4g}")
        prow.append(cells)
    el = {rn: rms(pred_errors(lumped, X, Ur)) for rn, (Ur, X) in runs.items()}

    def cells(err: dict) -> list[str]:
        r = np.array([err[rn] / el[rn] for rn in ms_runs])
        mm = np.array([err[rn] for rn in ms_runs])
        return [f"{err['estimation run'] * 1e3:.2f} mm ({err['estimation run'] / el['estimation run']:.2f})",
                f"{np.median(mm) * 1e3:.2f} mm ({np.median(r):.2f} [{r.min():.2f}, {r.max():.2f}])",
                f"{err['lemniscate, feed-forward'] * 1e3:.2f} mm ({err['lemniscate, feed-forward'] / el['lemniscate, feed-forward']:.2f})"]

    errs = {nm: {rn: rms(pred_errors(p, X, Ur)) for rn, (Ur, X) in runs.items()} for nm, (p, _) in models.items()}
    erow = [[nm, *cells(e)] for nm, e in errs.items()]
    erow.append(["floor: the plant itself, roller phase unknown", *cells(floor)])
    per_seed = ("identify + yaw_damping, multisine, segment 4 s", "identify + yaw_damping, multisine, segment 2 s, noise estimated",
                "identify + yaw_damping, 3 multisines (60 s), segment 2 s, noise estimated", "floor: best rigid model for the 8 multisines (in-sample)")
    srow = [[rn.replace("multisine ", ""), f"{el[rn] * 1e3:.2f} mm", *(f"{errs[m][rn] / el[rn]:.3f}" for m in per_seed),
             f"{floor[rn] / el[rn]:.3f}"] for rn in ms_runs]
    srow.append(["median", f"{np.median([el[rn] for rn in ms_runs]) * 1e3:.2f} mm",
                 *(f"{np.median([errs[m][rn] / el[rn] for rn in ms_runs]):.3f}" for m in per_seed),
                 f"{np.median([floor[rn] / el[rn] for rn in ms_runs]):.3f}"])
    nrow = []
    for nm in NMPC_MODELS:
        m = oc.OmniRobot(models[nm][0])
        res = oc.closed_loop(plant, oc.NMPC(m, horizon=20, dt=0.05, options=oc.MPCOptions(offset_free=0.0)), oc.Lemniscate(), 20.0)
        nrow.append([nm, f"{res.position_rmse * 1e3:.3f} mm"])
        print(nm, "NMPC done", flush=True)
    print()
    print(f"Identification on MujocoPlant ({machine()}); estimation: {T:g} s runs at {1 / DT:g} Hz, noise {NOISE}.")
    print()
    print(table(["model", *[f"{k} [95 %]" for k in names]], prow))
    print()
    print(f"{H:g} s-ahead RMS position error from the true state every {EVERY:g} s (ratio to lumped; multisines: median [min, max] of the ratios):")
    print()
    print(table(["model", "estimation run", f"multisines, seeds {VAL_SEEDS[0]}-{VAL_SEEDS[-1]}", "lemniscate, feed-forward"], erow))
    print()
    print("Per validation multisine (ratios to lumped):")
    print()
    print(table(["seed", "lumped", "identify + yaw, seg 4 s", "+ yaw, seg 2 s, noise estimated", "+ yaw, 3 multisines, seg 2 s, noise estimated",
                 "best rigid (in-sample)", "plant, roller phase unknown"], srow))
    print()
    print("NMPC (N = 20, 50 ms) on MujocoPlant, default lemniscate, 20 s:")
    print()
    print(table(["model", "position RMSE"], nrow))


if __name__ == "__main__":
    main()
