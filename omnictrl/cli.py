"""The ``omnictrl`` command line: a thin argparse layer over the public API."""

from __future__ import annotations

import argparse
import logging
import math
import sys
from pathlib import Path
from typing import Callable, Sequence

from . import __version__
from .errors import OmniCtrlError
from .model import OmniRobot
from .params import RobotParams

log = logging.getLogger("omnictrl.cli")


def _robot(args: argparse.Namespace) -> OmniRobot:
    if getattr(args, "params", None):
        return OmniRobot(RobotParams.from_toml(args.params))
    if getattr(args, "four_wheel", False):
        return OmniRobot(RobotParams.four_wheel())
    return OmniRobot(RobotParams())


def _add_robot_args(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--params", metavar="TOML", help="robot parameters (see `omnictrl params`)")
    g.add_argument("--four-wheel", action="store_true", help="use the four-wheel preset")


def cmd_cases(args: argparse.Namespace) -> int:
    from .cases import write_case_report

    robot = _robot(args)
    summary = write_case_report(robot, args.out, phi0=args.phi0, dt=args.dt)
    for c in summary["cases"]:
        inv = ", ".join(f"{k} {v:.1e}" for k, v in c["invariants"].items())
        print(f"case {c['case']}: {c['expected']}; {inv}")
    print(f"wrote CSV, figures and summary.md to {args.out}")
    return 0


def cmd_params(args: argparse.Namespace) -> int:
    text = _robot(args).params.to_toml(args.out)
    if args.out is None:
        sys.stdout.write(text)
    else:
        print(f"wrote {args.out}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    out = Path(args.out)
    sections: list[tuple[str, Callable[[], int]]] = [
        ("paper cases", lambda: cmd_cases(argparse.Namespace(out=out / "cases", phi0=math.pi / 4, dt=1e-3, params=None, four_wheel=False))),
    ]
    for title, run in sections:
        print(f"== {title}")
        rc = run()
        if rc:
            return rc
    print(f"demo done: results in {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``omnictrl`` command."""
    ap = argparse.ArgumentParser(prog="omnictrl", description=__doc__)
    ap.add_argument("--version", action="version", version=f"omnictrl {__version__}")
    ap.add_argument("-v", "--verbose", action="store_true", help="log progress (INFO)")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("cases", help="simulate the paper's three open-loop cases; CSV, figures, summary")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--phi0", type=float, default=math.pi / 4, help="case 3 initial heading (rad), default pi/4")
    p.add_argument("--dt", type=float, default=1e-3, help="sample period (s)")
    _add_robot_args(p)
    p.set_defaults(func=cmd_cases)

    p = sub.add_parser("params", help="print or write robot parameters as TOML")
    p.add_argument("--out", default=None, help="write to this file instead of printing")
    _add_robot_args(p)
    p.set_defaults(func=cmd_params)

    p = sub.add_parser("demo", help="run every section of the demo")
    p.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    p.set_defaults(func=cmd_demo)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args))
    except OmniCtrlError as exc:
        print(f"omnictrl {args.command}: error: {exc}", file=sys.stderr)
        return 2
