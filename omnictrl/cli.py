"""The ``omnictrl`` command line: a thin argparse layer over the public API."""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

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


REFERENCE_KINDS = ("lemniscate", "circle", "line", "point", "spline", "hold", "case1", "case2", "case3")


def _floats(n: int | None):
    def parse(text: str) -> list[float]:
        try:
            vals = [float(v) for v in text.split(",")]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated numbers") from None
        if n is not None and len(vals) != n:
            raise argparse.ArgumentTypeError(f"{text!r}: expected {n} comma-separated numbers")
        return vals

    return parse


def _waypoints(text: str) -> list[list[float]]:
    rows = [_floats(3)(row) for row in text.split(";") if row.strip()]
    if len(rows) < 2:
        raise argparse.ArgumentTypeError("expected at least two waypoints 'X,Y,phi;X,Y,phi;...'")
    return rows


def _add_reference_args(p: argparse.ArgumentParser, default: str = "lemniscate") -> None:
    g = p.add_argument_group("reference")
    g.add_argument("--reference", choices=REFERENCE_KINDS, default=default, help=f"desired motion (default {default})")
    g.add_argument("--period", type=float, default=20.0, help="circle/lemniscate period (s)")
    g.add_argument("--amplitude", type=float, default=1.0, help="lemniscate half-width (m)")
    g.add_argument("--radius", type=float, default=1.0, help="circle radius (m)")
    g.add_argument("--center", type=_floats(2), default=[0.0, 0.0], help="circle/lemniscate centre X,Y (m)")
    g.add_argument("--phase", type=float, default=0.0, help="circle start angle (rad)")
    g.add_argument("--clockwise", action="store_true", help="circle: travel clockwise")
    g.add_argument("--phi0", type=float, default=None, help="heading at t = 0 (rad); case 3: initial heading (default pi/4)")
    g.add_argument("--spin", type=float, default=0.0, help="circle/lemniscate heading rate (rad/s)")
    g.add_argument("--start", type=_floats(3), default=[0.0, 0.0, 0.0], help="line/point start pose X,Y,phi")
    g.add_argument("--goal", type=_floats(3), default=[2.0, 1.0, 1.57], help="line/point goal pose X,Y,phi")
    g.add_argument("--duration", type=float, default=5.0, help="line/point duration (s)")
    g.add_argument("--profile", choices=("quintic", "trapezoid"), default="quintic", help="line timing law")
    g.add_argument("--accel-fraction", type=float, default=0.25, help="trapezoid: share of the time accelerating")
    g.add_argument("--waypoints", type=_waypoints, default=None, help="spline: 'X,Y,phi;X,Y,phi;...'")
    g.add_argument("--times", type=_floats(None), default=None, help="spline: waypoint times t0,t1,... (s)")


def _reference(args: argparse.Namespace, robot: OmniRobot):
    """The reference the command-line arguments describe."""
    from . import references as R
    from .cases import paper_case
    from .errors import ConfigError

    kind = args.reference
    phi0 = 0.0 if args.phi0 is None else args.phi0
    if kind == "lemniscate":
        return R.Lemniscate(args.center, args.amplitude, args.period, phi0=phi0, spin=args.spin)
    if kind == "circle":
        return R.Circle(args.center, args.radius, args.period, clockwise=args.clockwise, phase=args.phase, phi0=phi0, spin=args.spin)
    if kind == "line":
        return R.Line(args.start, args.goal, args.duration, profile=args.profile, accel_fraction=args.accel_fraction)
    if kind == "point":
        return R.PointToPoint(args.start, args.goal, args.duration)
    if kind == "hold":
        return R.Hold(args.start, duration=args.duration)
    if kind == "spline":
        if args.waypoints is None:
            raise ConfigError.field("--waypoints", None, "given for --reference spline ('X,Y,phi;X,Y,phi;...')")
        times = args.times if args.times is not None else list(np.linspace(0.0, args.duration, len(args.waypoints)))
        return R.Spline(args.waypoints, times)
    k = int(kind[-1])
    return paper_case(k, robot, phi0=math.pi / 4 if args.phi0 is None else args.phi0).reference(robot)


def cmd_inverse(args: argparse.Namespace) -> int:
    from .inverse import check_feasibility, feedforward_torques
    from .plotting import plot_feasibility, plot_states
    from .simulate import simulate

    robot = _robot(args)
    ref = _reference(args, robot)
    T = ref.duration if args.T is None else args.T
    t = ref.grid(args.dt, T)
    rep = check_feasibility(robot, ref, t)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rep.to_csv(out / "inverse.csv")
    fig, _ = plot_feasibility(rep, robot.params)
    fig.savefig(out / "inverse.png", dpi=110)
    # Replay the torques open loop at 1 ms: how well feed-forward alone reproduces the motion.
    dt_sim = 1e-3
    T_sim = round(T / dt_sim) * dt_sim
    U = feedforward_torques(robot, ref, T_sim, dt_sim)
    replay = simulate(robot, ref.state(0.0), U, T=T_sim, dt=dt_sim, name="feed-forward replay")
    dev = np.abs(replay.x[:, :3] - ref.evaluate(replay.t).q)
    summary = rep.to_dict() | {
        "samples": int(t.size),
        "dt [s]": args.dt,
        "replay (open loop, RK4, 1 ms, midpoint-held torques)": {
            "max position deviation [m]": float(np.hypot(dev[:, 0], dev[:, 1]).max()),
            "max heading deviation [rad]": float(dev[:, 2].max()),
        },
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    fig, axes = plot_states(replay, label="feed-forward replay")
    for ax, i in zip(axes, range(3)):
        ax.plot(t, rep.x[:, i], "--", label="reference")
    axes[0].legend(fontsize=8)
    fig.savefig(out / "replay.png", dpi=110)
    print(rep.verdict)
    print(f"replay deviation {summary['replay (open loop, RK4, 1 ms, midpoint-held torques)']['max position deviation [m]']:.2e} m; wrote inverse.csv, inverse.png, replay.png, summary.json to {out}")
    return 0


def _obstacle(text: str):
    from .planning import Obstacle

    x, y, rad = _floats(3)(text)
    return Obstacle(x, y, rad)


def _waypoint(text: str):
    from .planning import Waypoint

    at = 0.5
    if "@" in text:
        text, at_s = text.split("@", 1)
        at = float(at_s)
    vals = _floats(None)(text)
    if len(vals) not in (2, 3):
        raise argparse.ArgumentTypeError(f"{text!r}: expected X,Y or X,Y,phi (optionally @fraction)")
    return Waypoint(vals[0], vals[1], vals[2] if len(vals) == 3 else None, at=at)


def cmd_plan(args: argparse.Namespace) -> int:
    from .planning import Planner, PlanProblem, SolverOptions
    from .plotting import plot_plan

    robot = _robot(args)
    limits = robot.params.limits
    if args.tau_max is not None or args.omega_max is not None:
        from .params import Limits

        limits = Limits(
            tau_max=limits.tau_max if args.tau_max is None else args.tau_max,
            omega_max=limits.omega_max if args.omega_max is None else args.omega_max,
        )
    weights = {}
    for item in args.weight or []:
        k, _, v = item.partition("=")
        weights[k] = float(v)
    problem = PlanProblem(
        start=args.start,
        goal=args.goal,
        objective=args.objective,
        T=args.T,
        N=args.N,
        limits=limits,
        obstacles=tuple(args.obstacle or ()),
        margin=args.margin,
        robot_radius=args.robot_radius,
        waypoints=tuple(args.waypoint or ()),
        fixed_heading=args.fixed_heading,
        weights=weights,
    )
    planner = Planner(robot, problem, method=args.method, solver=args.solver, options=SolverOptions(compiled=args.compiled))
    res = planner.solve()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    res.trajectory.to_csv(out / "plan.csv")
    res.trajectory.to_npz(out / "plan.npz")
    summary = res.summary()
    replay = None
    if res.trajectory.K and np.all(np.isfinite(res.trajectory.u)) and res.status.value != "infeasible":
        replay, dev = res.replay(robot, dt=1e-3)
        summary["replay max deviation (RK4, <= 1 ms steps)"] = dev
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    fig, _ = plot_plan(res, robot.params, limits=limits, replay=replay)
    fig.savefig(out / "plan.png", dpi=110)
    print(f"{res.status.value}: {res.message}")
    print(f"T = {res.T:.4f} s, cost {res.cost:.6g}; wrote plan.csv, plan.npz, plan.png, summary.json to {out}")
    return 0 if res.success else 1


class _Progress:
    """A one-line progress bar on stderr, redrawn at most every 2 %; in a log (not a
    terminal) a plain line every 25 %."""

    def __init__(self, label: str) -> None:
        self.label, self.last = label, -1
        self.tty = sys.stderr.isatty()

    def __call__(self, k: int, K: int) -> None:
        pct = int(100 * k / K)
        if not self.tty:
            if pct // 25 != self.last // 25 or k == K:
                self.last = pct
                sys.stderr.write(f"{self.label}: {pct:3d}% ({k}/{K})\n")
            return
        if pct // 2 != self.last // 2 or k == K:
            self.last = pct
            bar = "#" * (pct // 4) + "." * (25 - pct // 4)
            sys.stderr.write(f"\r{self.label} [{bar}] {pct:3d}% ({k}/{K})")
            if k == K:
                sys.stderr.write("\n")
            sys.stderr.flush()


def _plant(args: argparse.Namespace, robot: OmniRobot) -> OmniRobot:
    f = args.mismatch
    return OmniRobot(robot.params.scaled(mass=1 + f, Iz=1 + f, J=1 + args.J_mismatch, friction=args.friction))


def _disturbances(args: argparse.Namespace):
    from .closedloop import Disturbances

    sd = args.noise
    return Disturbances(
        noise_std=(sd, sd, 2 * sd, 5 * sd, 5 * sd, 10 * sd), seed=args.seed, input_delay=args.delay, saturate=not args.no_saturation
    )


def _add_closed_loop_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("closed loop")
    g.add_argument("--T", type=float, default=None, help="duration (s); default the reference's duration or period")
    g.add_argument("--mismatch", type=float, default=0.0, help="plant mass and Iz are (1 + this) times the model's")
    g.add_argument("--J-mismatch", type=float, default=0.0, help="plant wheel inertia is (1 + this) times the model's")
    g.add_argument("--friction", type=float, default=None, help="plant viscous wheel friction (N m s/rad)")
    g.add_argument("--noise", type=float, default=0.0, help="position noise std (m); heading 2x (rad), speeds 5x and 10x")
    g.add_argument("--delay", action="store_true", help="one-sample input delay")
    g.add_argument("--no-saturation", action="store_true", help="the plant does not clip torques")
    g.add_argument("--seed", type=int, default=0, help="noise seed")


def _write_closed_loop(res, robot: OmniRobot, out: Path, title: str) -> dict:
    from .plotting import plot_closed_loop

    out.mkdir(parents=True, exist_ok=True)
    res.to_csv(out / "closed_loop.csv")
    res.to_json(out / "summary.json")
    fig, _ = plot_closed_loop(res, robot.params, title=title)
    fig.savefig(out / "closed_loop.png", dpi=100)
    return res.summary()


def cmd_mpc(args: argparse.Namespace) -> int:
    from .closedloop import closed_loop
    from .mpc import NMPC, MPCOptions

    robot = _robot(args)
    ref = _reference(args, robot)
    T = args.T if args.T is not None else ref.duration
    T = round(T / args.dt) * args.dt
    ctrl = NMPC(
        robot, horizon=args.horizon, dt=args.dt, backend=args.backend, options=MPCOptions(compiled_nlp=args.compiled_nlp, offset_free=args.offset_free)
    )
    res = closed_loop(_plant(args, robot), ctrl, ref, T, disturbances=_disturbances(args), progress=_Progress(f"mpc {args.backend}"), name=f"NMPC {args.backend}")
    s = _write_closed_loop(res, robot, Path(args.out), f"NMPC ({args.backend}, N = {args.horizon}), mismatch {args.mismatch:+.0%}")
    print(
        f"position RMSE {s['position RMSE [m]'] * 1e3:.3f} mm (max {s['position max error [m]'] * 1e3:.3f} mm), "
        f"heading RMSE {s['heading RMSE [rad]']:.2e} rad; step median {s['solve time median [ms]']:.3f} ms, "
        f"p95 {s['solve time p95 [ms]']:.3f} ms; fallbacks {s['fallbacks']}; wrote closed_loop.csv/png, summary.json to {args.out}"
    )
    return 0


def _floats_list(text: str) -> list[float]:
    return _floats(None)(text)


def cmd_tune(args: argparse.Namespace) -> int:
    from .plotting import plot_loop_bode, plot_step_comparison
    from .tuning import analyse_loop, body_step_response, design_pi, nonlinear_step_response

    robot = _robot(args)
    gains = design_pi(robot, args.bandwidth, args.phase_margin)
    rep = analyse_loop(robot, gains)
    lin = body_step_response(robot, gains)
    nl = nonlinear_step_response(robot, gains, v=args.step, dt=args.dt)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = {
        "requested": {"bandwidth [rad/s]": args.bandwidth, "phase margin [deg]": args.phase_margin},
        "design (coupled plant, per mode)": rep.summary(),
        "nonlinear closed loop step (vx)": {k: float(v) for k, v in nl["info"].items()} | {"step [m/s]": args.step, "control period [s]": args.dt},
    }
    (out / "gains.json").write_text(json.dumps({"kp": gains.kp, "ki": gains.ki}, indent=2))
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    fig, _ = plot_loop_bode(rep)
    fig.savefig(out / "bode.png", dpi=100)
    fig, _ = plot_step_comparison(lin["t"], lin["y"], nl["t"], nl["y"], lin["info"], nl["info"])
    fig.savefig(out / "step.png", dpi=100)
    pm = ", ".join(f"{p:.1f}" for p in rep.phase_margins)
    wc = ", ".join(f"{w:.3g}" for w in rep.crossovers)
    print(f"kp = {gains.kp:.5g} N m s/rad, ki = {gains.ki:.5g} N m/rad")
    print(f"coupled loop: phase margins {pm} deg at {wc} rad/s (modes), gain margins {', '.join(f'{g:.3g}' for g in rep.gain_margins)}, Ms = {rep.Ms:.3f}")
    print(
        f"step: rise {lin['info']['RiseTime'] * 1e3:.1f} ms (nonlinear {nl['info']['RiseTime'] * 1e3:.1f}), overshoot "
        f"{lin['info']['Overshoot']:.1f} % ({nl['info']['Overshoot']:.1f}), settling {lin['info']['SettlingTime'] * 1e3:.0f} ms "
        f"({nl['info']['SettlingTime'] * 1e3:.0f}); wrote gains.json, summary.json, bode.png, step.png to {out}"
    )
    return 0


def _sweep_executor(args: argparse.Namespace):
    if not args.dask:
        return None, None
    from dask.distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=args.workers or 2, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)
    return client.get_executor(), (client, cluster)


def _run_sweep_cli(args: argparse.Namespace, points, plot) -> int:
    from .sweep import SweepTask, run_sweep

    robot = _robot(args)
    task = SweepTask(params=robot.params, T=args.T, dt=args.dt, noise=args.noise, feedforward=not args.no_feedforward)
    out = Path(args.out)
    executor, owned = _sweep_executor(args)
    bar = _Progress(args.command)
    try:
        rows = run_sweep(points, task, out / "sweep.csv", executor=executor, max_workers=args.workers, progress=lambda k, n, row: bar(k, n))
    finally:
        if owned:
            owned[0].close()
            owned[1].close()
    if len(rows) == len(points):
        fig, _ = plot(rows)
        fig.savefig(out / "sweep.png", dpi=100)
    bad = [r for r in rows if r["status"] != "ok"]
    print(f"{len(rows)} of {len(points)} points in {out / 'sweep.csv'} ({len(bad)} failed); figure sweep.png")
    return 0 if not bad else 1


def cmd_sweep(args: argparse.Namespace) -> int:
    from .plotting import plot_sweep
    from .sweep import grid_points

    pts = grid_points(args.bandwidth, args.phase_margin, mass=1 + args.mismatch, Iz=1 + args.mismatch, friction=args.friction)
    return _run_sweep_cli(args, pts, plot_sweep)


def cmd_montecarlo(args: argparse.Namespace) -> int:
    from .plotting import plot_monte_carlo
    from .sweep import monte_carlo_points

    pts = monte_carlo_points(
        args.samples,
        bandwidth=args.bandwidth,
        phase_margin=args.phase_margin,
        mass_std=args.mass_std,
        Iz_std=args.Iz_std,
        friction_max=args.friction_max,
        seed=args.seed,
    )
    return _run_sweep_cli(args, pts, plot_monte_carlo)


def cmd_compare(args: argparse.Namespace) -> int:
    from .compare import compare_controllers, write_comparison
    from .references import Lemniscate
    from .tuning import design_pi

    model = _robot(args)
    plant = _plant(args, model)
    ref = Lemniscate(args.center, args.amplitude, args.period)
    gains = design_pi(model, args.bandwidth, args.phase_margin)
    results = compare_controllers(model, plant, ref, args.T or ref.duration, gains=gains, disturbances=_disturbances(args))
    rows = write_comparison(results, model.params, args.out, title=f"lemniscate, plant mass and Iz x{1 + args.mismatch:g}, friction {args.friction or 0:g}, noise {args.noise:g}")
    for r in rows:
        print(f"{r['controller']:52s} RMSE {r['position RMSE [mm]']:9.4f} mm, max {r['position max [mm]']:9.4f} mm, peak torque {r['peak torque [N m]']:.3f} N m")
    print(f"wrote compare.csv, compare.md, compare.png to {args.out}")
    return 0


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
        ("paper cases", lambda: main(["cases", "--out", str(out / "cases")])),
        ("inverse dynamics: lemniscate", lambda: main(["inverse", "--reference", "lemniscate", "--period", "20", "--amplitude", "1", "--out", str(out / "inverse")])),
        ("planning: minimum time around an obstacle", lambda: main(["plan", "--start", "0,0,0", "--goal", "2,1,1.57", "--objective", "time", "--obstacle", "1,0.5,0.2", "--out", str(out / "plan")])),
        ("NMPC (RTI) on the lemniscate, plant +20 % mass and Iz, friction, noise", lambda: main(["mpc", "--reference", "lemniscate", "--backend", "rti", "--horizon", "20", "--mismatch", "0.2", "--friction", "0.002", "--noise", "0.001", "--out", str(out / "mpc")])),
        ("wheel-velocity loop: tuning with python-control", lambda: main(["tune", "--bandwidth", "20", "--phase-margin", "60", "--out", str(out / "tune")])),
        ("wheel-velocity loop: a small bandwidth x phase-margin sweep", lambda: main(["sweep", "--bandwidth", "5,10,20,40", "--phase-margin", "45,60,75", "--T", "10", "--out", str(out / "sweep")])),
        ("velocity loop vs NMPC vs feed-forward, +20 % mismatch", lambda: main(["compare", "--mismatch", "0.2", "--friction", "0.002", "--noise", "0.001", "--out", str(out / "compare")])),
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
    ap = argparse.ArgumentParser(
        prog="omnictrl",
        description="Modelling, trajectory optimisation and control of omnidirectional robots. "
        "Start with `omnictrl demo`; every command writes CSV, JSON and figures into --out.",
    )
    ap.add_argument("--version", action="version", version=f"omnictrl {__version__}")
    ap.add_argument("-v", "--verbose", action="store_true", help="log progress (INFO)")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("cases", help="simulate the paper's three open-loop cases; CSV, figures, summary")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--phi0", type=float, default=math.pi / 4, help="case 3 initial heading (rad), default pi/4")
    p.add_argument("--dt", type=float, default=1e-3, help="sample period (s)")
    _add_robot_args(p)
    p.set_defaults(func=cmd_cases)

    p = sub.add_parser("inverse", help="wheel torques for a desired trajectory, against the limits")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--dt", type=float, default=0.01, help="sample period of the report (s)")
    p.add_argument("--T", type=float, default=None, help="time span (s); default: the reference's duration or period")
    _add_reference_args(p)
    _add_robot_args(p)
    p.set_defaults(func=cmd_inverse)

    p = sub.add_parser("plan", help="trajectory optimisation: fastest or cheapest motion between two poses")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--start", type=_floats(None), default=[0.0, 0.0, 0.0], help="start pose X,Y,phi (or a full state of 6)")
    p.add_argument("--goal", type=_floats(None), required=True, help="goal pose X,Y,phi (or a full state of 6)")
    p.add_argument("--objective", choices=("time", "energy", "effort", "mix"), default="time")
    p.add_argument("--weight", action="append", metavar="NAME=W", help="mix objective weight, NAME in time, energy, effort (repeatable)")
    p.add_argument("--T", type=float, default=None, help="fixed final time (s); free when omitted")
    p.add_argument("--N", type=int, default=50, help="number of intervals")
    p.add_argument("--obstacle", type=_obstacle, action="append", metavar="X,Y,R", help="circular obstacle (repeatable)")
    p.add_argument("--margin", type=float, default=0.05, help="clearance kept from obstacles (m)")
    p.add_argument("--robot-radius", type=float, default=None, help="footprint radius (m); default 1.2 x wheel distance")
    p.add_argument("--waypoint", type=_waypoint, action="append", metavar="X,Y[,PHI][@AT]", help="waypoint at fraction AT of the horizon (repeatable)")
    p.add_argument("--fixed-heading", type=float, default=None, help="keep this heading throughout (rad)")
    p.add_argument("--tau-max", type=float, default=None, help="torque limit (N m), overrides the robot's")
    p.add_argument("--omega-max", type=float, default=None, help="wheel-speed limit (rad/s), overrides the robot's; inf for none")
    p.add_argument("--method", choices=("multiple-shooting", "collocation"), default="multiple-shooting")
    p.add_argument("--solver", choices=("ipopt", "fatrop"), default="fatrop")
    p.add_argument("--compiled", action="store_true", help="compile the NLP to C (first time slow, then cached)")
    _add_robot_args(p)
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("mpc", help="closed-loop simulation of the NMPC tracking a reference")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--backend", choices=("rti", "ipopt", "fatrop", "sqpmethod"), default="rti")
    p.add_argument("--horizon", type=int, default=20, help="prediction steps N")
    p.add_argument("--dt", type=float, default=0.05, help="control period (s)")
    p.add_argument("--compiled-nlp", action="store_true", help="compile the converged backends (first time slow, then cached)")
    p.add_argument("--offset-free", type=float, default=0.0, metavar="GAIN", help="torque-offset estimator gain in [0, 1] (0: off; 0.2 is a good start)")
    _add_reference_args(p)
    _add_closed_loop_args(p)
    _add_robot_args(p)
    p.set_defaults(func=cmd_mpc)

    p = sub.add_parser("tune", help="design the wheel-speed PI loop for a bandwidth and phase margin; margins, Bode, steps")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--bandwidth", type=float, default=20.0, help="crossover frequency (rad/s)")
    p.add_argument("--phase-margin", type=float, default=60.0, help="phase margin (deg)")
    p.add_argument("--step", type=float, default=0.05, help="body-velocity step for the nonlinear check (m/s)")
    p.add_argument("--dt", type=float, default=1e-3, help="control period of the loop (s)")
    _add_robot_args(p)
    p.set_defaults(func=cmd_tune)

    for name, helptext in (("sweep", "grid over bandwidth and phase margin, each a closed-loop run"), ("montecarlo", "Monte Carlo over plant mass, Iz and friction")):
        p = sub.add_parser(name, help=helptext)
        p.add_argument("--out", required=True, help="output folder (sweep.csv is appended as points finish; rerun to resume)")
        p.add_argument("--T", type=float, default=20.0, help="closed-loop duration per point (s)")
        p.add_argument("--dt", type=float, default=0.005, help="control period (s)")
        p.add_argument("--workers", type=int, default=None, help="parallel workers (default: CPU count)")
        p.add_argument("--dask", action="store_true", help="run on a dask.distributed LocalCluster")
        p.add_argument("--noise", type=float, default=5e-4, help="position noise std (m); heading 2x, speeds 5x and 10x")
        p.add_argument("--no-feedforward", action="store_true", help="PI and pose loop only")
        if name == "sweep":
            p.add_argument("--bandwidth", type=_floats_list, default=[5.0, 10.0, 20.0, 40.0], help="comma-separated (rad/s)")
            p.add_argument("--phase-margin", type=_floats_list, default=[45.0, 60.0, 75.0], help="comma-separated (deg)")
            p.add_argument("--mismatch", type=float, default=0.2, help="plant mass and Iz are (1 + this) times the model's")
            p.add_argument("--friction", type=float, default=2e-3, help="plant viscous wheel friction (N m s/rad)")
            p.set_defaults(func=cmd_sweep)
        else:
            p.add_argument("--samples", type=int, default=40)
            p.add_argument("--bandwidth", type=float, default=20.0)
            p.add_argument("--phase-margin", type=float, default=60.0)
            p.add_argument("--mass-std", type=float, default=0.1, help="relative spread of the plant mass (log-normal)")
            p.add_argument("--Iz-std", type=float, default=0.1, help="relative spread of the plant Iz (log-normal)")
            p.add_argument("--friction-max", type=float, default=5e-3, help="friction uniform in [0, this] (N m s/rad)")
            p.add_argument("--seed", type=int, default=0)
            p.set_defaults(func=cmd_montecarlo)
        _add_robot_args(p)

    p = sub.add_parser("compare", help="velocity loop vs NMPC vs feed-forward only on the lemniscate with mismatch")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--amplitude", type=float, default=1.0)
    p.add_argument("--period", type=float, default=20.0)
    p.add_argument("--center", type=_floats(2), default=[0.0, 0.0])
    p.add_argument("--bandwidth", type=float, default=20.0, help="velocity-loop design bandwidth (rad/s)")
    p.add_argument("--phase-margin", type=float, default=60.0)
    _add_closed_loop_args(p)
    _add_robot_args(p)
    p.set_defaults(func=cmd_compare)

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
