"""The paper's three open-loop cases: simulate, compare with the closed form, plot.

Run: .venv/bin/python examples/paper_cases.py [OUT_DIR]

Writes case1.png, case2.png and case3.png into OUT_DIR (default out/examples/paper_cases).
Set ``OMNICTRL_EXAMPLE_SHORT=1`` for a quick run (2 s instead of the paper's 10 s).
"""

import os
import sys
from pathlib import Path

import numpy as np

import omnictrl as oc
from omnictrl.fileio import savefig
from omnictrl.plotting import plot_case

SHORT = os.environ.get("OMNICTRL_EXAMPLE_SHORT", "") not in ("", "0")


def main(argv: list[str]) -> int:
    out = Path(argv[0] if argv else "out/examples/paper_cases")
    out.mkdir(parents=True, exist_ok=True)
    robot = oc.OmniRobot(oc.RobotParams())
    for k in (1, 2, 3):
        case = oc.paper_case(k, robot, T=2.0 if SHORT else 10.0)
        traj = oc.simulate(robot, case.x0, case.tau, T=case.T, dt=1e-3)
        err = np.abs(traj.x - case.closed_form(robot, traj.t)).max()
        print(
            f"{case.title}: tau = {np.round(case.tau, 6)} N m, final pose {np.round(traj.x[-1, :3], 4)}, "
            f"max deviation from the closed form {err:.1e}"
        )
        fig, _ = plot_case(traj, robot.params, title=case.title)
        savefig(fig, out / f"case{k}.png", dpi=100)
    print(f"figures case1.png, case2.png, case3.png in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
