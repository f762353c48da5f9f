"""Animation benchmark: a 20 s closed loop (lemniscate, RTI NMPC) written as a GIF.

omnictrl's ``animate`` (figure drawn once, moving artists blitted, frames handed to Pillow)
against what one writes with matplotlib alone: ``FuncAnimation`` with ``PillowWriter``,
redrawing the footprint (``plotting.draw_robot``) and the travelled path each frame. Same
frame count (12.5 fps), same figure size. Wall-clock medians of 3 runs; noisy machine.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import fmt_time, machine, table

import omnictrl as oc
from omnictrl.animation import DEFAULT_FPS, animate, frame_count


def _peer(res, params, path, fps):
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.figure import Figure

    from omnictrl.plotting import draw_robot

    tr = res.trajectory
    nf = frame_count(tr.T, fps=fps)
    tq = np.linspace(0.0, tr.T, nf)
    X = np.column_stack([np.interp(tq, tr.t, tr.x[:, i]) for i in range(3)])
    fig = Figure(figsize=(6.4, 4.8), dpi=100)
    ax = fig.add_subplot()
    ax.plot(res.reference[:, 0], res.reference[:, 1], "k--", lw=1)
    (path_line,) = ax.plot([], [], "C0")
    ax.set_aspect("equal")
    ax.set_xlim(-1.4, 1.4)
    ax.set_ylim(-1.0, 1.0)
    stamp = ax.set_title("")

    def update(k):
        for p in list(ax.patches):
            p.remove()
        draw_robot(ax, params, X[k])
        path_line.set_data(X[: k + 1, 0], X[: k + 1, 1])
        stamp.set_text(f"t = {tq[k]:.2f} s")
        return []

    FuncAnimation(fig, update, frames=nf).save(str(path), writer=PillowWriter(fps=fps))
    return nf


def main() -> str:
    robot = oc.OmniRobot(oc.RobotParams())
    ref = oc.Lemniscate(amplitude=1.0, period=20.0)
    res = oc.closed_loop(robot, oc.NMPC(robot, horizon=20, dt=0.05), ref, 20.0)
    nf = frame_count(res.trajectory.T, fps=DEFAULT_FPS)
    medians = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, run in (
            ("omnictrl animate (blitting)", lambda p: animate(res, p)),
            ("matplotlib FuncAnimation + PillowWriter", lambda p: _peer(res, robot.params, p, DEFAULT_FPS)),
        ):
            times = []
            for i in range(3):
                t0 = time.perf_counter()
                run(Path(tmp) / f"a{i}.gif")
                times.append(time.perf_counter() - t0)
            medians[name] = statistics.median(times)
    ours = medians["omnictrl animate (blitting)"]
    rows = [[name, nf, fmt_time(m), fmt_time(m / nf), f"{m / ours:.1f}x"] for name, m in medians.items()]
    head = ["writer", "frames", "median time", "per frame", "time vs omnictrl"]
    return f"## Animation of a 20 s closed loop ({machine()})\n\n" + table(head, rows) + "\n"


if __name__ == "__main__":
    print(main())
