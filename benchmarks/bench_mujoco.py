"""MujocoPlant benchmark (issue 12): the contact plant against the rigid model, and its speed.

- The paper's three cases for 3 s (``oc.paper_case(k, T=3)``, default robot) on MujocoPlant in
  several builds and on the rigid plant: displacement after 3 s as a percentage of the rigid
  model's (case 2: the heading), and the largest deviation of what symmetry keeps at zero
  (case 1: Y and phi; case 2: X and Y; case 3: phi - phi0 and the distance from the line of
  the initial heading). Builds: the default (2 x 6 spheroid rollers, MuJoCo's default solimp),
  both rows in one plane (``row_spacing=0``), a stiffer contact impedance
  (``solimp=(0.99, 0.99, ...)``) and sphere rollers (the polygon wheel).
- ``lumped_params()`` against the RobotParams the plant was built from.
- The NMPC of the rigid model (RTI, N = 20, 50 ms) on the lemniscate for 10 s, on the rigid
  plant and on MujocoPlant (true state; and an EKF on encoders, a gyro and a 10 Hz pose fix
  of 1 cm, 50 ms late): position and heading RMSE.
- Real-time factor: simulated seconds per wall second of ``advance`` (10 ms steps, torques of
  case 1), per build; and of the whole closed loop.

Run: ``python benchmarks/bench_mujoco.py`` (needs the ``mujoco`` extra).
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, table  # noqa: E402

import omnictrl as oc  # noqa: E402
from omnictrl.plants import MujocoPlant, RigidPlant  # noqa: E402

T_CASE, H = 3.0, 0.01
BUILDS = {
    "default (2 x 6 spheroids)": {},
    "rows in one plane": dict(row_spacing=0.0),
    "stiffer impedance (solimp 0.99)": dict(solimp=(0.99, 0.99, 0.001, 0.5, 2.0)),
    "2 x 8 spheroids": dict(rollers=8),
    "timestep 0.5 ms, solref 2.5 ms": dict(timestep=5e-4, solref=(0.0025, 1.0)),
    "sphere rollers (polygon)": dict(roller_shape="sphere"),
}


def run_case(plant, case) -> tuple[np.ndarray, float]:
    plant.reset(case.x0)
    t0 = time.perf_counter()
    X, _ = plant.advance(case.tau, H, int(round(case.T / H)))
    return np.vstack([case.x0, X]), time.perf_counter() - t0


def measures(case, X: np.ndarray, XR: np.ndarray) -> tuple[float, str]:
    if case.k == 2:
        pct = 100.0 * (X[-1, 2] - X[0, 2]) / (XR[-1, 2] - XR[0, 2])
        sym = f"X {np.abs(X[:, 0]).max():.1e} m, Y {np.abs(X[:, 1]).max():.1e} m"
    else:
        pct = 100.0 * np.hypot(*(X[-1, :2] - X[0, :2])) / np.hypot(*(XR[-1, :2] - XR[0, :2]))
        phi0 = case.x0[2]
        off = -(X[:, 0] - case.x0[0]) * math.sin(phi0) + (X[:, 1] - case.x0[1]) * math.cos(phi0)
        sym = f"{'Y' if case.k == 1 else 'off line'} {np.abs(off).max():.1e} m, phi-phi0 {np.abs(X[:, 2] - phi0).max():.1e} rad"
    return pct, sym


def main() -> str:
    robot = oc.OmniRobot()
    cases = [oc.paper_case(k, robot, T=T_CASE) for k in (1, 2, 3)]
    rigid = [run_case(RigidPlant(robot), c)[0] for c in cases]
    rows, speed = [], []
    for name, kw in BUILDS.items():
        plant = MujocoPlant(robot.params, **kw)
        walls = []
        for c, XR in zip(cases, rigid):
            X, wall = run_case(plant, c)
            walls.append(wall)
            pct, sym = measures(c, X, XR)
            rows.append([name, c.k, f"{pct:.1f} %", sym])
        n_rollers = plant.model.nbody - 2 - plant.nu
        speed.append([name, n_rollers, f"{plant.rim_error * 1e6:.1f} um", f"{T_CASE / np.median(walls):.1f}"])

    plant = MujocoPlant(robot.params)
    lp = plant.lumped_params()
    p = robot.params
    lumped = [[f, f"{getattr(p, f):.6g}", f"{getattr(lp, f):.10g}", f"{abs(getattr(lp, f) / getattr(p, f) - 1):.1e}"] for f in ("m", "Iz", "J", "r")]
    lumped.append(["A (layout)", "", "", f"{np.abs(lp.A - p.A).max():.1e} (max abs)"])

    ref, T = oc.Lemniscate(), 10.0
    loop = []
    def ekf():
        suite = oc.SensorSuite([oc.Encoders(2048), oc.Gyro(), oc.PoseFix(rate=10.0, latency=0.05, std=0.01)], dt=0.05, seed=1)
        return oc.EKF(robot, suite, 0.05)

    for name, pl, est in (("rigid plant", robot, None), ("MujocoPlant", plant, None), ("MujocoPlant, EKF (encoders, gyro, 10 Hz fix)", plant, ekf())):
        t0 = time.perf_counter()
        res = oc.closed_loop(pl, oc.NMPC(robot, horizon=20, dt=0.05), ref, T, estimator=est)
        wall = time.perf_counter() - t0
        loop.append([name, f"{res.position_rmse * 1e3:.3g} mm", f"{res.position_max_error * 1e3:.3g} mm", f"{res.heading_rmse:.2e} rad",
                     res.fallbacks, f"{T / wall:.1f}"])

    out = [
        f"MujocoPlant against the rigid model ({machine()}); paper cases for {T_CASE:g} s, default robot.",
        "",
        table(["build", "case", "displacement / rigid", "max deviation of what symmetry keeps at zero"], rows),
        "",
        table(["build", "rollers", "rim error", "real-time factor (advance, 10 ms steps)"], speed),
        "",
        "lumped_params() of the default build against the RobotParams it was built from:",
        "",
        table(["parameter", "RobotParams", "lumped_params()", "relative error"], lumped),
        "",
        f"NMPC (RTI, N = 20, dt = 50 ms, rigid model) on the lemniscate for {T:g} s:",
        "",
        table(["plant", "position RMSE", "max position error", "heading RMSE", "fallbacks", "real-time factor (loop)"], loop),
    ]
    return "\n".join(out)


if __name__ == "__main__":
    print(main())
