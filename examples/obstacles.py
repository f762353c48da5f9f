"""Obstacles in the loop: the NMPC keeping clear of a static obstacle on its path and of a
person crossing it at 1 m/s, a corridor of two walls, and a plan that did not know of an
obstacle on it (the planner's path as the reference, the NMPC deviating and rejoining).

Run: .venv/bin/python examples/obstacles.py [OUT_DIR]

Writes crossing.png (the path among the obstacles and the clearance over time), corridor.png,
global_local.png and crossing.gif (the run animated, the person moving) into OUT_DIR (default
out/examples/obstacles). Set ``OMNICTRL_EXAMPLE_SHORT=1`` for a quick run (shorter runs, no
animation frames beyond a few).
"""

import os
import sys
from pathlib import Path

import numpy as np

import omnictrl as oc
from omnictrl.animation import animate
from omnictrl.fileio import savefig
from omnictrl.mpc import MPCOptions
from omnictrl.obstacles import MovingObstacle, Wall
from omnictrl.planning import Obstacle, PlanProblem
from omnictrl.plotting import plot_obstacle_run

SHORT = os.environ.get("OMNICTRL_EXAMPLE_SHORT", "") not in ("", "0")
MARGIN = 0.05  # m kept between the robot's footprint and every obstacle


def main(argv: list[str]) -> int:
    out = Path(argv[0] if argv else "out/examples/obstacles")
    out.mkdir(parents=True, exist_ok=True)
    robot = oc.OmniRobot()
    lem = oc.Lemniscate(period=20.0)

    # 1. A static obstacle on the lemniscate and a person-sized circle crossing it at 1 m/s
    on_path = lem.state(np.array([2.5]))[0][:2]
    cross = lem.state(np.array([3.0]))[0][:2]
    obstacles = [MovingObstacle(on_path[0], on_path[1], 0.1), MovingObstacle(cross[0], cross[1] - 3.0, 0.25, vy=1.0)]
    ctrl = oc.NMPC(robot, horizon=20, dt=0.05, backend="rti", options=MPCOptions(obstacles=len(obstacles), obstacle_margin=MARGIN))
    res = oc.closed_loop(robot, ctrl, lem, T=4.0 if SHORT else 8.0, dt_plant=0.001, obstacles=obstacles)
    print(f"crossing: least clearance {res.clearance.min() * 1e3:.1f} mm (margin {MARGIN * 1e3:g} mm), {res.fallbacks} fallbacks")
    fig, _ = plot_obstacle_run(res, obstacles, robot.params, margin=MARGIN, title="NMPC (RTI): an obstacle on the path, a person crossing at 1 m/s")
    savefig(fig, out / "crossing.png")
    animate(res, out / "crossing.gif", params=robot.params, fps=4 if SHORT else 12.5, speed=2.0 if SHORT else 1.0)

    # 2. A corridor of two walls 0.8 m apart with an obstacle inside
    walls = [Wall(0.0, 1.0, -0.4), Wall(0.0, -1.0, -0.4)]  # y >= -0.4 and y <= 0.4 (m)
    corridor = walls + [MovingObstacle(1.2, 0.12, 0.08)]
    ctrl = oc.NMPC(robot, horizon=20, dt=0.05, backend="rti", options=MPCOptions(obstacles=3, obstacle_margin=MARGIN))
    res = oc.closed_loop(robot, ctrl, oc.Line((0, 0, 0), (2.6, 0, 0), duration=6.0), T=7.0, dt_plant=0.001, obstacles=corridor)
    print(f"corridor: least clearance {res.clearance.min() * 1e3:.1f} mm, {res.fallbacks} fallbacks")
    fig, _ = plot_obstacle_run(res, corridor, robot.params, margin=MARGIN, title="NMPC (RTI) in a corridor 0.8 m wide with an obstacle inside")
    savefig(fig, out / "corridor.png")

    # 3. Global and local: a plan around a known obstacle; one it did not know on its path
    known = MovingObstacle(1.5, 0.05, 0.15)
    pl = oc.plan(robot, PlanProblem(start=(0, 0, 0), goal=(3, 0, 0), objective="effort", T=8.0, N=40 if SHORT else 80, margin=MARGIN,
                                    obstacles=(Obstacle(known.x, known.y, known.radius),)))
    p = pl.trajectory.x[int(0.6 * (len(pl.trajectory.t) - 1)), :2]
    new = MovingObstacle(p[0], p[1], 0.1)
    ctrl = oc.NMPC(robot, horizon=20, dt=0.05, backend="ipopt", options=MPCOptions(obstacles=2, obstacle_margin=MARGIN))
    res = oc.closed_loop(robot, ctrl, pl.trajectory, T=9.0, dt_plant=0.001, obstacles=[known, new])
    print(f"global + local: plan {pl.status.value}; least clearance {res.clearance.min() * 1e3:.1f} mm, "
          f"largest deviation {res.position_error.max() * 1e3:.0f} mm, final error {res.position_error[-1] * 1e3:.2f} mm")
    fig, _ = plot_obstacle_run(res, [known, new], robot.params, margin=MARGIN, title="the plan as the reference (IPOPT), an obstacle it did not know")
    savefig(fig, out / "global_local.png")
    print(f"wrote crossing.png, corridor.png, global_local.png and crossing.gif in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
