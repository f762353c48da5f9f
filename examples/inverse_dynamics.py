"""Wheel torques for a desired motion, a feasibility check, and an open-loop replay.

Run: .venv/bin/python examples/inverse_dynamics.py [OUT_DIR]

Writes lemniscate.png and spline.png (path, torques and wheel speeds against the limits) into
OUT_DIR (default out/examples/inverse). Set ``OMNICTRL_EXAMPLE_SHORT=1`` for a quick run
(coarser samples, a shorter replay).
"""

import os
import sys
from pathlib import Path

import numpy as np

import omnictrl as oc
from omnictrl.fileio import savefig
from omnictrl.plotting import plot_feasibility

SHORT = os.environ.get("OMNICTRL_EXAMPLE_SHORT", "") not in ("", "0")


def main(argv: list[str]) -> int:
    out = Path(argv[0] if argv else "out/examples/inverse")
    out.mkdir(parents=True, exist_ok=True)
    robot = oc.OmniRobot(oc.RobotParams())
    # A figure eight in 20 s while turning slowly, and a waypoint spline.
    for ref in (
        oc.Lemniscate(amplitude=1.0, period=20.0, spin=0.2),
        oc.Spline([[0, 0, 0], [1, 0.5, 0.5], [2, 0, 1.0], [2.5, -1, 1.57]], [0, 3, 6, 9]),
    ):
        t = ref.grid(0.05 if SHORT else 0.01)
        report = oc.check_feasibility(robot, ref, t)
        print(f"{ref.name}: {report.verdict}")
        fig, _ = plot_feasibility(report, robot.params)
        savefig(fig, out / f"{ref.name}.png", dpi=100)

        # Feed-forward only: replay the torques open loop at 1 ms.
        T = 2.0 if SHORT else ref.duration
        U = oc.feedforward_torques(robot, ref, T, 1e-3)
        replay = oc.simulate(robot, ref.state(0.0), U, T=T, dt=1e-3)
        dev = np.hypot(*(replay.x[:, :2] - ref.evaluate(replay.t).q[:, :2]).T).max()
        print(f"  open-loop replay over {T:g} s deviates {dev:.2e} m")
    print(f"figures lemniscate.png, spline.png in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
