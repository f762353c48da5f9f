"""``omnictrl export``: the RTI NMPC or the wheel-velocity loop as a C99 library."""

from __future__ import annotations

import argparse

from ._common import add_robot_args, pi_gains, robot_from_args


def cmd_export(args: argparse.Namespace) -> int:
    import math

    from .. import validation as V
    from ..errors import ConfigError
    from ..export import export_c
    from ..export._folder import earlier_export
    from ..mpc import NMPC
    from ..references import Lemniscate
    from ..velocity_loop import VelocityLoop

    T = V.positive("--T", args.T, unit="s of reference for the harness")
    for opt, attr, owner in (("--horizon", "horizon", "rti"), ("--bandwidth", "bandwidth", "velocity"), ("--phase-margin", "phase_margin", "velocity")):
        if getattr(args, attr) is not None and owner != args.controller:
            raise ConfigError.field(opt, getattr(args, attr), f"given only with --controller {owner} (--controller {args.controller} does not read it)")
    earlier_export(args.out, "--out")  # before anything is built: a folder of other files is refused
    robot = robot_from_args(args)
    ref = Lemniscate()
    if args.controller == "rti":
        dt = V.positive("--dt", args.dt, unit="s") if args.dt is not None else 0.05
        ctrl = NMPC(robot, horizon=V.integer("--horizon", 20 if args.horizon is None else args.horizon, minimum=2), dt=dt, reference=ref)
    else:
        dt = V.positive("--dt", args.dt, unit="s") if args.dt is not None else 0.005
        bw = V.positive("--bandwidth", 20.0 if args.bandwidth is None else args.bandwidth, unit="rad/s")
        if bw >= math.pi / dt:
            raise ConfigError.field("--bandwidth", bw, f"below the Nyquist frequency pi / --dt = {math.pi / dt:.4g} rad/s of the exported loop")
        ctrl = VelocityLoop(robot, pi_gains(robot, bw, 60.0 if args.phase_margin is None else args.phase_margin), dt=dt, reference=ref)
    res = export_c(ctrl, args.out, precision=args.precision, build=not args.no_build, T=T)
    out = res.out_dir
    what = "library and harness built" if res.library else f"sources only: make -C {out}, then omnictrl.load_c({str(out)!r}, library={str(out / ('lib' + res.prefix + '.so'))!r})"
    print(f"export: {res.kind} controller to {out} ({len(res.files)} files, {what}, {res.build_time:.1f} s)")
    if res.harness:
        print(f"  run the harness: {res.harness} {out / 'reference.txt'}")
        print(f"  load it in Python: omnictrl.load_c({str(out)!r})")
    return 0


def add_export_command(sub: argparse._SubParsersAction) -> None:
    """Register ``omnictrl export``."""
    p = sub.add_parser("export", help="the RTI NMPC or the velocity loop as standalone C: sources, library, test harness")
    p.add_argument("--controller", choices=("rti", "velocity"), default="rti", help="what to export")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--horizon", type=int, default=None, help="NMPC horizon N (rti; 20 if not given)")
    p.add_argument("--dt", type=float, default=None, help="control period (s); rti 0.05, velocity 0.005 when omitted")
    p.add_argument("--bandwidth", type=float, default=None, help="velocity-loop design bandwidth (rad/s; 20 if not given)")
    p.add_argument("--phase-margin", type=float, default=None, help="velocity-loop design phase margin (deg; 60 if not given)")
    p.add_argument("--precision", choices=("double", "float"), default="double", help="floating-point type of the generated code")
    p.add_argument("--T", type=float, default=20.0, help="seconds of the lemniscate written to reference.txt for the harness")
    p.add_argument("--no-build", action="store_true", help="write the sources only")
    add_robot_args(p)
    p.set_defaults(func=cmd_export)
