"""``omnictrl params``: robot parameters as TOML."""

from __future__ import annotations

import argparse
import sys

from .. import validation as V
from ._common import add_robot_args, robot_from_args


def cmd_params(args: argparse.Namespace) -> int:
    if args.out is not None:
        V.output_file("--out", args.out)
    text = robot_from_args(args).params.to_toml(args.out)
    if args.out is None:
        sys.stdout.write(text)
    else:
        print(f"wrote {args.out}")
    return 0


def add_params_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl params``: robot parameters as TOML."""
    p = sub.add_parser("params", help="print or write robot parameters as TOML")
    p.add_argument("--out", default=None, help="write to this file instead of printing")
    add_robot_args(p)
    p.set_defaults(func=cmd_params)
