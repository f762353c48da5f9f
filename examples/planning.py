"""Offline planning: fastest motion around obstacles, then the cheapest in a fixed time.

Run: .venv/bin/python examples/planning.py [OUT_DIR]
"""

import sys
from pathlib import Path

import omnictrl as oc
from omnictrl.plotting import plot_plan

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples/planning")
out.mkdir(parents=True, exist_ok=True)
robot = oc.OmniRobot(oc.RobotParams())
obstacles = (oc.Obstacle(1.0, 0.5, 0.2), oc.Obstacle(1.7, 1.4, 0.2))

fast = oc.plan(robot, oc.PlanProblem(start=[0, 0, 0], goal=[2.5, 2.0, 1.57], objective="time", N=50, obstacles=obstacles), solver="fatrop")
print(f"minimum time: {fast.status.value}, T = {fast.T:.3f} s ({fast.message})")
replay, dev = fast.replay(robot, dt=1e-3)
print(f"  replay at 1 ms deviates {dev:.1e} from the planned nodes")
fig, _ = plot_plan(fast, robot.params, limits=robot.params.limits, replay=replay)
fig.savefig(out / "minimum_time.png", dpi=100)

# Twice as long, least electrical energy, warm-started from the fast plan's path.
slow = oc.plan(
    robot,
    oc.PlanProblem(start=[0, 0, 0], goal=[2.5, 2.0, 1.57], objective="energy", T=2 * fast.T, N=50, obstacles=obstacles),
    guess=fast.trajectory,
)
print(f"minimum energy in {2 * fast.T:.2f} s: {slow.status.value}, energy {slow.cost:.3f} J")
fig, _ = plot_plan(slow, robot.params, limits=robot.params.limits)
fig.savefig(out / "minimum_energy.png", dpi=100)
print(f"figures in {out}")
