"""``omnictrl animate``: a saved result as a GIF or MP4."""

from __future__ import annotations

import argparse
import time

from .. import validation as V
from ._common import POSITIVE, add_robot_args, checked, robot_from_args


def cmd_animate(args: argparse.Namespace) -> int:
    from ..animation import animate, frame_count, load_result, output_format

    output_format(args.out, name="--out")
    res = load_result(args.result, name="RESULT")
    params = robot_from_args(args).params
    c0 = time.perf_counter()
    out = animate(res, args.out, params=params, fps=args.fps, speed=args.speed)
    traj = getattr(res, "trajectory", res)
    n = frame_count(traj.T, fps=args.fps, speed=args.speed)
    print(f"wrote {out}: {n} frames at {args.fps:g} fps of a {traj.T:.4g} s {type(res).__name__} in {time.perf_counter() - c0:.1f} s")
    return 0


def add_animate_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl animate``: a saved result as a GIF or MP4."""
    p = sub.add_parser("animate", help="animate a saved result (plan, closed loop, trajectory) as a GIF or MP4")
    p.add_argument("result", metavar="RESULT", help="a result .npz (to_npz of a PlanResult, ClosedLoopResult or Trajectory) or a trajectory .csv")
    p.add_argument("--out", required=True, help="output file, .gif (Pillow) or .mp4 (needs ffmpeg on PATH)")
    p.add_argument("--fps", type=checked(V.in_range, lo=1.0, hi=60.0), default=12.5, help="frames per second")
    p.add_argument("--speed", type=POSITIVE, default=1.0, help="seconds of the result per second of animation (1: real time)")
    add_robot_args(p)
    p.set_defaults(func=cmd_animate)
