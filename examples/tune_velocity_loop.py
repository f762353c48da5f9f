"""Tune the wheel-velocity loop with python-control, check it in the nonlinear loop, export the
robot as a python-control nlsys.

Run: .venv/bin/python examples/tune_velocity_loop.py [OUT_DIR]

Writes bode.png (the loop's Bode plot) and step.png (linear against nonlinear step response)
into OUT_DIR (default out/examples/tuning). Set ``OMNICTRL_EXAMPLE_SHORT=1`` for a quick run
(one design in the comparison instead of three).
"""

import os
import sys
from pathlib import Path

import control as ct
import numpy as np

import omnictrl as oc
from omnictrl.fileio import savefig
from omnictrl.plotting import plot_loop_bode, plot_step_comparison
from omnictrl.tuning import analyse_loop, body_step_response, design_pi, linearize, nonlinear_step_response, robot_nlsys

SHORT = os.environ.get("OMNICTRL_EXAMPLE_SHORT", "") not in ("", "0")


def main(argv: list[str]) -> int:
    out = Path(argv[0] if argv else "out/examples/tuning")
    out.mkdir(parents=True, exist_ok=True)
    robot = oc.OmniRobot(oc.RobotParams())

    P = linearize(robot)  # control.StateSpace, torques -> wheel speeds, 3 states
    print("plant at rest: wheel accelerations per N m, C B (coupled 3x3):", np.round(P.C @ P.B, 2).tolist())
    for bw, pm in ((40, 45),) if SHORT else ((10, 60), (20, 60), (40, 45)):
        gains = design_pi(robot, bw, pm)
        rep = analyse_loop(robot, gains)
        print(
            f"design {bw:>3} rad/s, {pm} deg: kp {gains.kp:.4f}, ki {gains.ki:.3f}; coupled modes PM "
            f"{np.round(rep.phase_margins, 1).tolist()} deg at {np.round(rep.crossovers, 1).tolist()} rad/s, Ms {rep.Ms:.3f}"
        )
    gains = design_pi(robot, 20, 60)
    rep = analyse_loop(robot, gains)
    print(rep)
    fig, _ = plot_loop_bode(rep)
    savefig(fig, out / "bode.png", dpi=100)
    lin, nl = body_step_response(robot, gains), nonlinear_step_response(robot, gains)
    fig, _ = plot_step_comparison(lin["t"], lin["y"], nl["t"], nl["y"], lin["info"], nl["info"])
    savefig(fig, out / "step.png", dpi=100)

    # The nonlinear model for python-control users.
    sys_nl = robot_nlsys(robot)
    t = np.linspace(0, 2, 201)
    resp = ct.input_output_response(sys_nl, t, np.tile([0.05, 0.0, -0.05], (t.size, 1)).T, np.zeros(6))
    print(f"nlsys: after 2 s at the case-1-like torques, X = {resp.states[0, -1]:.4f} m")
    print(f"figures bode.png, step.png in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
