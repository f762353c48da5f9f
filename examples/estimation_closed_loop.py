"""The closed loop a real robot has: a plant, its sensors, an estimator, and the NMPC acting
only on the estimate. The plant is 20 % heavier than the model and has wheel friction; the
robot measures its wheel angles (2048-count encoders), its yaw rate (a MEMS gyro) and, ten
times a second, its pose from an external system whose fixes arrive 50 ms late.

Run: .venv/bin/python examples/estimation_closed_loop.py [OUT_DIR]

Writes ekf.png, mhe.png and odometry.png (estimate against truth, 3-sigma bounds, NEES) into
OUT_DIR (default out/examples/estimation). Set ``OMNICTRL_EXAMPLE_SHORT=1`` for a quick run
(3 s of the 20 s figure eight).
"""

import os
import sys
from pathlib import Path

import omnictrl as oc
from omnictrl.fileio import savefig
from omnictrl.plotting import plot_estimation

SHORT = os.environ.get("OMNICTRL_EXAMPLE_SHORT", "") not in ("", "0")


def main(argv: list[str]) -> int:
    out = Path(argv[0] if argv else "out/examples/estimation")
    out.mkdir(parents=True, exist_ok=True)
    model = oc.OmniRobot(oc.RobotParams())
    plant = oc.RigidPlant(model.params.scaled(mass=1.2, Iz=1.2, friction=2e-3))  # or any Plant
    dt, T = 0.05, 3.0 if SHORT else 20.0
    for name in ("ekf", "mhe", "odometry"):
        pose = [] if name == "odometry" else [oc.PoseFix(rate=10.0, latency=0.05, std=0.005)]
        sensors = oc.SensorSuite([oc.Encoders(2048), oc.Gyro(), *pose], seed=0)  # the estimator gives it its period
        estimator = {"ekf": oc.EKF, "mhe": oc.MHE, "odometry": oc.Odometry}[name](model, sensors, dt)
        # offset_free: the NMPC takes the EKF's (or MHE's) wheel-torque disturbance estimate.
        ctrl = oc.NMPC(model, horizon=20, dt=dt, backend="rti", options=oc.MPCOptions(offset_free=0.2))
        res = oc.closed_loop(plant, ctrl, oc.Lemniscate(), T, estimator=estimator, name=f"NMPC on the {name} estimate")
        es = res.estimation
        print(
            f"{name:9s} tracking RMSE {res.position_rmse * 1e3:6.3f} mm; estimation RMSE {es.position_rmse * 1e3:6.3f} mm, "
            f"{es.heading_rmse * 1e3:6.3f} mrad" + (f", NEES mean {es.nees.mean():.2f} (6 if consistent)" if es.nees is not None else "")
        )
        fig, _ = plot_estimation(res)
        savefig(fig, out / f"{name}.png", dpi=100)
    print(f"figures ekf.png, mhe.png, odometry.png in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
