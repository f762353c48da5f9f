"""Offline planning: fastest motion around obstacles, then the cheapest in a fixed time.

Run: .venv/bin/python examples/planning.py [OUT_DIR]

Writes minimum_time.png (with the 1 ms replay) and minimum_energy.png into OUT_DIR (default
out/examples/planning). Set ``OMNICTRL_EXAMPLE_SHORT=1`` for a quick run (20 intervals
instead of 50).
"""

import os
import sys
from pathlib import Path

import omnictrl as oc
from omnictrl.fileio import savefig
from omnictrl.plotting import plot_plan

SHORT = os.environ.get("OMNICTRL_EXAMPLE_SHORT", "") not in ("", "0")


def main(argv: list[str]) -> int:
    out = Path(argv[0] if argv else "out/examples/planning")
    out.mkdir(parents=True, exist_ok=True)
    robot = oc.OmniRobot(oc.RobotParams())
    obstacles = (oc.Obstacle(1.0, 0.5, 0.2), oc.Obstacle(1.7, 1.4, 0.2))
    N = 20 if SHORT else 50

    fast = oc.plan(robot, oc.PlanProblem(start=[0, 0, 0], goal=[2.5, 2.0, 1.57], objective="time", N=N, obstacles=obstacles), solver="fatrop")
    print(f"minimum time: {fast.status.value}, T = {fast.T:.3f} s ({fast.message})")
    replay, dev = fast.replay(robot, dt=1e-3)
    print(f"  replay at 1 ms deviates {dev:.1e} from the planned nodes")
    fig, _ = plot_plan(fast, robot.params, limits=robot.params.limits, replay=replay)
    savefig(fig, out / "minimum_time.png", dpi=100)

    # Twice as long, least electrical energy, warm-started from the fast plan's path.
    slow = oc.plan(
        robot,
        oc.PlanProblem(start=[0, 0, 0], goal=[2.5, 2.0, 1.57], objective="energy", T=2 * fast.T, N=N, obstacles=obstacles),
        guess=fast.trajectory,
    )
    print(f"minimum energy in {2 * fast.T:.2f} s: {slow.status.value}, energy {slow.cost:.3f} J")
    fig, _ = plot_plan(slow, robot.params, limits=robot.params.limits)
    savefig(fig, out / "minimum_energy.png", dpi=100)
    print(f"figures minimum_time.png, minimum_energy.png in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
