"""``omnictrl cases`` and ``omnictrl inverse``: the paper's open-loop cases, and the wheel torques of
a desired motion against the limits."""

from __future__ import annotations

import argparse
import math

from .. import validation as V
from ._common import FINITE, POSITIVE, add_reference_args, add_robot_args, published, reference_from_args, robot_from_args, swappable_out


def _inverse_span(args: argparse.Namespace, ref) -> None:
    """The report's samples and the 1 ms replay must fit in memory."""
    T = V.positive("--T", ref.duration if args.T is None else args.T, unit="s")
    V.sample_count("--T/--dt", T, V.positive("--dt", args.dt, unit="s"))
    V.sample_count("--T (the 1 ms feed-forward replay)", T, 1e-3)


def cmd_inverse(args: argparse.Namespace) -> int:
    from ..fileio import savefig, write_json
    from ..inverse import check_feasibility, replay_feedforward
    from ..plotting import plot_feasibility, plot_replay

    swappable_out(args.out)
    robot = robot_from_args(args)
    ref = reference_from_args(args, robot)
    _inverse_span(args, ref)
    T = ref.duration if args.T is None else args.T
    t = ref.grid(args.dt, T)
    rep = check_feasibility(robot, ref, t)
    # Replay the torques open loop at 1 ms: how well feed-forward alone reproduces the motion.
    # Saturated by default, as a real drive is: an infeasible reference must not look tracked.
    dt_sim = 1e-3
    T_sim = round(T / dt_sim) * dt_sim
    replay = replay_feedforward(robot, ref, T_sim, dt_sim, saturate=not args.no_saturation)
    summary = rep.to_dict() | {
        "samples": int(t.size),
        "dt [s]": args.dt,
        "replay (open loop, RK4, 1 ms, midpoint-held torques)": replay.to_dict(),
    }
    with published(args.out, "inverse") as out:
        rep.to_csv(out / "inverse.csv")
        fig, _ = plot_feasibility(rep, robot.params)
        savefig(fig, out / "inverse.png", dpi=110)
        fig, _ = plot_replay(replay, title=ref.name or args.reference)
        savefig(fig, out / "replay.png", dpi=110)
        write_json(out / "summary.json", summary)
    print(rep.verdict)
    print(f"{replay.summary_line()}; wrote inverse.csv, inverse.png, replay.png, summary.json to {args.out}")
    return 0


def cmd_cases(args: argparse.Namespace) -> int:
    from ..cases import paper_case, write_case_report

    swappable_out(args.out)
    V.sample_count("--dt (the paper's cases)", max(paper_case(k).T for k in (1, 2, 3)), V.positive("--dt", args.dt))
    robot = robot_from_args(args)
    with published(args.out, "cases") as staged:
        summary = write_case_report(robot, staged, phi0=args.phi0, dt=args.dt)
    for c in summary["cases"]:
        inv = ", ".join(f"{k} {v:.1e}" for k, v in c["invariants"].items())
        print(f"case {c['case']}: {c['expected']}; {inv}; {c['limits']['text']}" + (f"; {c['limits note']}" if "limits note" in c else ""))
    print(f"wrote CSV, figures and summary.md to {args.out}")
    return 0


def add_cases_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl cases``: the paper's three open-loop cases."""
    p = sub.add_parser("cases", help="simulate the paper's three open-loop cases; CSV, figures, summary")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--phi0", type=FINITE, default=math.pi / 4, help="case 3 initial heading (rad) (default: pi/4 = %(default).4g)")
    p.add_argument("--dt", type=POSITIVE, default=1e-3, help="sample period (s)")
    add_robot_args(p)
    p.set_defaults(func=cmd_cases)


def add_inverse_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl inverse``: wheel torques of a desired motion against the limits."""
    p = sub.add_parser("inverse", help="wheel torques for a desired trajectory, against the limits")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--dt", type=POSITIVE, default=0.01, help="sample period of the report (s)")
    p.add_argument("--T", type=POSITIVE, default=None, help="time span (s); default: the reference's duration or period")
    p.add_argument("--no-saturation", action="store_true", help="replay the torques as requested, beyond the limit (default: clipped to tau_max)")
    add_reference_args(p)
    add_robot_args(p)
    p.set_defaults(func=cmd_inverse)
