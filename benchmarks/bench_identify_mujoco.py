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
- Validation runs (not used for estimation): another multisine (seed 7) and a lemniscate
  (amplitude 0.5 m, period 10 s) under feed-forward torques. Metric: from the plant's true
  state every 0.5 s, roll each rigid model out 2 s under the logged torques (``oc.simulate``)
  and compare positions; RMS over the starts; ratio identified / lumped.
- The NMPC (N = 20, 50 ms, no offset-free correction) with each model on MujocoPlant, on the
  default lemniscate for 20 s: position RMSE.

Run: ``python benchmarks/bench_identify_mujoco.py`` (needs the ``mujoco`` extra; about 3 min).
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
}
NMPC_MODELS = ("lumped", "identify, multisine, segment 0.5 s (default)", "identify, multisine, segment 4 s",
               "identify, multisine + lemniscate 0.4 m 8 s, segment 4 s", "identify + yaw_damping, multisine, segment 4 s",
               "identify + yaw_damping, multisine + lemniscate, segment 4 s", "bound: fitted to the metric (estimation run)")


def run(plant, U, x0=None) -> np.ndarray:
    plant.reset(np.zeros(6) if x0 is None else x0, 0.0)
    X = [plant.state]
    for u in U:
        plant.step(u, DT)
        X.append(plant.state)
    return np.array(X)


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
    Xest = run(plant, U)
    lem = oc.Lemniscate(amplitude=0.5, period=10.0)
    val = {"multisine seed 7": (oc.excitation(robot, T, kind="multisine", dt=DT, seed=7).tau, None),
           "lemniscate, feed-forward": (np.clip(oc.inverse_torques(robot, lem, tg), -base.limits.tau_max, base.limits.tau_max), lem.state(0.0))}
    runs = {"estimation run": (U, Xest)}
    runs.update({nm: (Uv, run(plant, Uv, x0)) for nm, (Uv, x0) in val.items()})

    models = {"lumped": (lumped, None)}
    for nm, (which, kw) in SETTINGS.items():
        kw = dict(kw)
        est = kw.pop("estimate", EST)
        t0 = time.perf_counter()
        idn = oc.identify(lumped, [logs[w] for w in which], estimate=est, **kw)
        models[nm] = (idn.params, idn)
        print(f"{nm}: {idn.status}, {time.perf_counter() - t0:.1f} s", flush=True)
    # The bound: the same four parameters fitted to the metric itself on the estimation run.
    sc = np.array([lumped.m, lumped.Iz, lumped.J, 1e-3])

    def fitted(X, Ur):
        def fun(q):
            return pred_errors(lumped.replace(m=q[0] * sc[0], Iz=q[1] * sc[1], J=q[2] * sc[2], friction=q[3] * sc[3]), X, Ur).ravel()

        q = least_squares(fun, np.array([1.0, 1.0, 1.0, 0.0]), bounds=([0.1, 0.1, 0.0, 0.0], np.inf)).x
        return lumped.replace(m=q[0] * sc[0], Iz=q[1] * sc[1], J=q[2] * sc[2], friction=q[3] * sc[3])

    models["bound: fitted to the metric (estimation run)"] = (fitted(Xest, U), None)
    # Each run's own fit: what no rigid (m, Iz, J, friction) model can beat on that run.
    own = {rn: fitted(X, Ur) for rn, (Ur, X) in runs.items()}

    prow = []
    for nm, (p, idn) in models.items():
        cells = [nm]
        for k in (*EST, "yaw_damping"):
            v = getattr(p, k)
            if idn is not None and idn.intervals.get(k) is not None:
                lo, hi = idn.intervals[k]
                cells.append(f"{v:.4g} [{lo:.4g}, {hi:.4g}]")
            else:
                cells.append(f"{v:.4g}")
        prow.append(cells)
    erow = []
    el = {rn: rms(pred_errors(lumped, X, Ur)) for rn, (Ur, X) in runs.items()}
    for nm, (p, _) in models.items():
        cells = [nm]
        for rn, (Ur, X) in runs.items():
            e = rms(pred_errors(p, X, Ur))
            cells.append(f"{e * 1e3:.2f} mm ({e / el[rn]:.2f})")
        erow.append(cells)
    erow.append(["in-sample bound: each run fitted to its own metric",
                 *[f"{rms(pred_errors(own[rn], X, Ur)) * 1e3:.2f} mm ({rms(pred_errors(own[rn], X, Ur)) / el[rn]:.2f})" for rn, (Ur, X) in runs.items()]])
    nrow = []
    for nm in NMPC_MODELS:
        m = oc.OmniRobot(models[nm][0])
        res = oc.closed_loop(plant, oc.NMPC(m, horizon=20, dt=0.05, options=oc.MPCOptions(offset_free=0.0)), oc.Lemniscate(), 20.0)
        nrow.append([nm, f"{res.position_rmse * 1e3:.3f} mm"])
        print(nm, "NMPC done", flush=True)
    print()
    print(f"Identification on MujocoPlant ({machine()}); estimation: {T:g} s runs at {1 / DT:g} Hz, noise {NOISE}.")
    print()
    print(table(["model", *[f"{k} [95 %]" for k in (*EST, "yaw_damping")]], prow))
    print()
    print(f"{H:g} s-ahead RMS position error from the true state every {EVERY:g} s (ratio to lumped):")
    print()
    print(table(["model", *runs], erow))
    print()
    print("NMPC (N = 20, 50 ms) on MujocoPlant, default lemniscate, 20 s:")
    print()
    print(table(["model", "position RMSE"], nrow))


if __name__ == "__main__":
    main()
