"""The paper's three open-loop cases: simulate, compare with the closed form, plot.

Run: .venv/bin/python examples/paper_cases.py [OUT_DIR]
"""

import sys
from pathlib import Path

import numpy as np

import omnictrl as oc
from omnictrl.plotting import plot_case

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples/paper_cases")
out.mkdir(parents=True, exist_ok=True)
robot = oc.OmniRobot(oc.RobotParams())
for k in (1, 2, 3):
    case = oc.paper_case(k, robot)
    traj = oc.simulate(robot, case.x0, case.tau, T=case.T, dt=1e-3)
    err = np.abs(traj.x - case.closed_form(robot, traj.t)).max()
    print(f"{case.title}: tau = {np.round(case.tau, 6)} N m, final pose {np.round(traj.x[-1, :3], 4)}, "
          f"max deviation from the closed form {err:.1e}")
    fig, _ = plot_case(traj, robot.params, title=case.title)
    fig.savefig(out / f"case{k}.png", dpi=100)
print(f"figures in {out}")
