"""Wheel torques for a desired motion, a feasibility check, and an open-loop replay.

Run: .venv/bin/python examples/inverse_dynamics.py [OUT_DIR]
"""

import sys
from pathlib import Path

import numpy as np

import omnictrl as oc
from omnictrl.plotting import plot_feasibility

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples/inverse")
out.mkdir(parents=True, exist_ok=True)
robot = oc.OmniRobot(oc.RobotParams())

# A figure eight in 20 s while turning slowly, and a waypoint spline.
for ref in (
    oc.Lemniscate(amplitude=1.0, period=20.0, spin=0.2),
    oc.Spline([[0, 0, 0], [1, 0.5, 0.5], [2, 0, 1.0], [2.5, -1, 1.57]], [0, 3, 6, 9]),
):
    t = ref.grid(0.01)
    report = oc.check_feasibility(robot, ref, t)
    print(f"{ref.name}: {report.verdict}")
    fig, _ = plot_feasibility(report, robot.params)
    fig.savefig(out / f"{ref.name}.png", dpi=100)

    # Feed-forward only: replay the torques open loop at 1 ms.
    U = oc.feedforward_torques(robot, ref, ref.duration, 1e-3)
    replay = oc.simulate(robot, ref.state(0.0), U, T=ref.duration, dt=1e-3)
    dev = np.hypot(*(replay.x[:, :2] - ref.evaluate(replay.t).q[:, :2]).T).max()
    print(f"  open-loop replay deviation {dev:.2e} m")
print(f"figures in {out}")
