"""``omnictrl tune``, ``omnictrl sweep`` and ``omnictrl montecarlo``: the wheel-speed PI design, and
closed-loop runs over a grid of design targets or drawn plants."""

from __future__ import annotations

import argparse
import logging
import math
import sys
from pathlib import Path

import numpy as np

from .. import validation as V
from ..errors import ConfigError
from ..model import OmniRobot
from ._common import (
    PHASE_MARGIN,
    POSITIVE,
    Progress,
    add_robot_args,
    checked,
    comma_floats,
    pi_gains,
    published,
    robot_from_args,
    swappable_out,
)


def _nonzero(name: str, value: float, unit: str = "") -> float:
    v = V.finite(name, value)
    if v == 0.0:
        raise ConfigError.field(name, value, f"finite and non-zero{f' ({unit})' if unit else ''}")
    return v


def _floats_list(text: str) -> list[float]:
    return comma_floats(None)(text)


def _tune_summary(args: argparse.Namespace, rep, nl: dict) -> dict:
    """``tune``'s summary.json: what was asked, the loop report, the nonlinear vx step."""
    return {
        "requested": {
            "bandwidth [rad/s]": args.bandwidth,
            "phase margin [deg]": args.phase_margin,
            "designed for": f"the sampled loop (dt = {args.dt:g} s, zero-order hold, delay {args.delay} samples)" if args.discrete else "the continuous loop",
            "control period [s]": args.dt,
            "delay [samples]": args.delay,
        },
        "design (coupled plant, per mode)": rep.summary(),
        "nonlinear closed loop step (vx)": {k: float(v) for k, v in nl["info"].items()}
        | {"step [m/s]": args.step, "control period [s]": args.dt}
        | ({"notes (null values)": nl["notes"]} if nl.get("notes") else {})
        | {"limits": nl["result"].limits_report.to_dict()},
    }


def _tune_step_figure(args: argparse.Namespace, robot: OmniRobot, gains, lin: dict, nl: dict):
    """``tune``'s step.png: the linear design's steps against the nonlinear loop's, vx and
    the yaw rate (a step with the wheel speeds of the vx step)."""
    from ..plotting import plot_step_comparison
    from ..tuning import body_step_response, nonlinear_step_response

    arm = float(np.sqrt(np.mean(robot.A[2] ** 2)))  # m: a yaw-rate step with the wheel speeds of the vx step
    rot = (body_step_response(robot, gains, direction=2), nonlinear_step_response(robot, gains, v=args.step / arm, dt=args.dt, direction=2))
    title = f"steps of the PI loop (kp = {gains.kp:.4g} N m s/rad, ki = {gains.ki:.4g} N m/rad): linear design against the nonlinear loop at dt = {args.dt * 1e3:g} ms; steps {args.step:g} m/s and {args.step / arm:.3g} rad/s"
    fig, _ = plot_step_comparison(lin["t"], lin["y"], nl["t"], nl["y"], lin["info"], nl["info"], limits_report=nl["result"].limits_report, rotation=rot, title=title)
    return fig


def cmd_tune(args: argparse.Namespace) -> int:
    from ..fileio import savefig, write_json
    from ..plotting import plot_loop_bode
    from ..tuning import analyse_loop, body_step_response, nonlinear_step_response

    if not (math.isfinite(args.step) and args.step != 0.0):
        raise ConfigError.field("--step", args.step, "a finite, non-zero body-velocity step (m/s): the response is normalised by it")
    swappable_out(args.out)
    robot = robot_from_args(args)
    gains = pi_gains(robot, args.bandwidth, args.phase_margin, discrete=args.discrete, dt=args.dt, delay=args.delay if args.discrete else 0)
    rep = analyse_loop(robot, gains, dt=args.dt, delay=args.delay)
    lin = body_step_response(robot, gains)
    nl = nonlinear_step_response(robot, gains, v=args.step, dt=args.dt)
    out = Path(args.out)
    with published(out, "tune") as staged:
        write_json(staged / "gains.json", {"kp": gains.kp, "ki": gains.ki})
        fig, _ = plot_loop_bode(rep, dt=args.dt, bandwidth=args.bandwidth, phase_margin=args.phase_margin)
        savefig(fig, staged / "bode.png", dpi=100)
        savefig(_tune_step_figure(args, robot, gains, lin, nl), staged / "step.png", dpi=100)
        write_json(staged / "summary.json", _tune_summary(args, rep, nl))
    pm = ", ".join(f"{p:.1f}" for p in rep.phase_margins)
    wc = ", ".join(f"{w:.3g}" for w in rep.crossovers)
    print(f"kp = {gains.kp:.5g} N m s/rad, ki = {gains.ki:.5g} N m/rad")
    print(f"coupled loop: phase margins {pm} deg at {wc} rad/s (modes), gain margins {', '.join(f'{g:.3g}' for g in rep.gain_margins)}, Ms = {rep.Ms:.3f}")
    d = rep.discrete
    if not d.stable:
        print(
            f"sampled at {d.dt * 1e3:g} ms (zero-order hold, delay {d.delay}): UNSTABLE (closed-loop poles outside the unit "
            f"circle): margins and Ms do not apply; wrote gains.json, summary.json, bode.png, step.png to {out}"
        )
        print(
            f"omnictrl tune: the sampled loop at dt = {d.dt:g} s is unstable for these gains: use a shorter --dt, a lower "
            "--bandwidth, or --discrete to design for the sampled loop",
            file=sys.stderr,
        )
        return 3
    print(
        f"sampled at {d.dt * 1e3:g} ms (zero-order hold, delay {d.delay}): phase margins {', '.join(f'{p:.1f}' for p in d.phase_margins)} deg at "
        f"{', '.join(f'{w:.3g}' for w in d.crossovers)} rad/s, gain margins {', '.join(f'{20 * math.log10(g):.1f}' if math.isfinite(g) else 'inf' for g in d.gain_margins)} dB, "
        f"Ms = {d.Ms:.3f}" + ("" if d.stable else ", UNSTABLE")
    )
    print(
        f"step: rise {lin['info']['RiseTime'] * 1e3:.1f} ms (nonlinear {nl['info']['RiseTime'] * 1e3:.1f}), overshoot "
        f"{lin['info']['Overshoot']:.1f} % ({nl['info']['Overshoot']:.1f}), settling {lin['info']['SettlingTime'] * 1e3:.0f} ms "
        f"({nl['info']['SettlingTime'] * 1e3:.0f}); nonlinear step {nl['result'].limits_report.summary_line()}; wrote gains.json, summary.json, bode.png, step.png to {out}"
    )
    return 0


def _sweep_executor(args: argparse.Namespace):
    if not args.dask:
        return None, None
    from dask.distributed import Client, LocalCluster

    # distributed logs ~30 INFO lines per cluster (start, connections, shutdown) that would
    # swamp the progress bar: shown with -v only.
    logging.getLogger("distributed").setLevel(logging.INFO if args.verbose else logging.WARNING)
    cluster = LocalCluster(n_workers=args.workers or 2, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)
    return client.get_executor(), (client, cluster)


def _run_sweep_cli(args: argparse.Namespace, points, plot) -> int:
    from ..fileio import savefig
    from ..sweep import SweepInterrupted, SweepMismatch, SweepTask, count_saved, run_sweep
    from ..validation import integer, nonnegative, output_dir, positive, sample_count

    T, dt = positive("--T", args.T, unit="s"), positive("--dt", args.dt, unit="s")
    sample_count("--T/--dt", T, dt)
    noise = nonnegative("--noise", args.noise, unit="m")
    if args.workers is not None:
        integer("--workers", args.workers, minimum=1)
    out = output_dir("--out", args.out)
    table = out / "sweep.csv"
    robot = robot_from_args(args)
    task = SweepTask(params=robot.params, T=T, dt=dt, noise=noise, feedforward=not args.no_feedforward)
    bar = Progress(args.command)
    computed = []

    def progress(k: int, n: int, row: dict) -> None:
        computed.append(row["id"])
        bar(k, n)

    def interrupted(saved: int) -> int:
        if bar.tty:
            sys.stderr.write("\n")
        print(f"interrupted: {saved} of {len(points)} points saved; rerun the same command to resume", file=sys.stderr)
        return 130

    executor, owned = None, None
    try:
        executor, owned = _sweep_executor(args)
        rows = run_sweep(points, task, table, executor=executor, max_workers=args.workers, progress=progress, fresh=args.fresh)
        if len(rows) == len(points):
            fig, _ = plot(rows, task=task)
            savefig(fig, out / "sweep.png", dpi=100)
    except SweepMismatch as exc:
        raise ConfigError(f"--out {out} holds another sweep ({exc.reason}): pass --fresh to replace it, or choose another --out") from None
    except SweepInterrupted as exc:
        return interrupted(exc.saved)
    except KeyboardInterrupt:
        return interrupted(count_saved(points, task, table))
    finally:
        if owned:
            owned[0].close()
            owned[1].close()
    bad = [r for r in rows if r["status"] != "ok"]
    print(
        f"{len(rows)} of {len(points)} points in {table} ({len(computed)} computed, {len(rows) - len(computed)} reused, "
        f"{len(bad)} failed); figure sweep.png"
    )
    return 0 if not bad else 1


def cmd_sweep(args: argparse.Namespace) -> int:
    from ..plotting import plot_sweep
    from ..sweep import grid_points
    from ..validation import finite, in_range, nonnegative, positive

    bws = [positive("--bandwidth", b, unit="rad/s") for b in args.bandwidth]
    pms = [in_range("--phase-margin", p, 0.0, 90.0, lo_open=True, hi_open=True, unit="deg") for p in args.phase_margin]
    f = finite("--mismatch", args.mismatch)
    if f <= -1.0:
        raise ConfigError.field("--mismatch", args.mismatch, "> -1 (the plant's mass and Iz are 1 + this times the model's)")
    friction = nonnegative("--friction", args.friction, unit="N m s/rad")
    pts = grid_points(bws, pms, mass=1 + f, Iz=1 + f, friction=friction)
    return _run_sweep_cli(args, pts, plot_sweep)


def cmd_montecarlo(args: argparse.Namespace) -> int:
    from ..plotting import plot_monte_carlo
    from ..sweep import monte_carlo_points
    from ..validation import MAX_SAMPLES, in_range, integer, nonnegative, positive, seed

    pts = monte_carlo_points(
        integer("--samples", args.samples, minimum=1, maximum=MAX_SAMPLES),
        bandwidth=positive("--bandwidth", args.bandwidth, unit="rad/s"),
        phase_margin=in_range("--phase-margin", args.phase_margin, 0.0, 90.0, lo_open=True, hi_open=True, unit="deg"),
        mass_std=nonnegative("--mass-std", args.mass_std),
        Iz_std=nonnegative("--Iz-std", args.Iz_std),
        friction_max=nonnegative("--friction-max", args.friction_max, unit="N m s/rad"),
        seed=seed("--seed", args.seed),
    )
    return _run_sweep_cli(args, pts, plot_monte_carlo)


def add_tune_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl tune``: the wheel-speed PI design."""
    p = sub.add_parser("tune", help="design the wheel-speed PI loop for a bandwidth and phase margin; margins, Bode, steps")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--bandwidth", type=POSITIVE, default=20.0, help="crossover frequency (rad/s)")
    p.add_argument("--phase-margin", type=PHASE_MARGIN, default=60.0, help="phase margin (deg)")
    p.add_argument("--step", type=checked(_nonzero, unit="m/s"), default=0.05, help="body-velocity step for the nonlinear check (m/s)")
    p.add_argument("--dt", type=POSITIVE, default=1e-3, help="control period of the loop (s): the sampled-loop margins and the nonlinear check run at it")
    p.add_argument("--delay", type=checked(V.integer, int, minimum=0, maximum=100), default=0, help="samples of computation delay in the sampled loop")
    p.add_argument("--discrete", action="store_true", help="design the gains for the sampled loop at --dt with --delay (default: the continuous design)")
    add_robot_args(p)
    p.set_defaults(func=cmd_tune)


def _add_sweep_run_args(p: argparse.ArgumentParser) -> None:
    """The options ``sweep`` and ``montecarlo`` share: where, how long, how parallel, noise."""
    p.add_argument("--out", required=True, help="output folder (sweep.csv is appended as points finish; rerun the same command to resume)")
    p.add_argument("--fresh", action="store_true", help="replace the table of another sweep in --out (default: refuse it)")
    p.add_argument("--T", type=float, default=20.0, help="closed-loop duration per point (s)")
    p.add_argument("--dt", type=float, default=0.005, help="control period (s)")
    p.add_argument("--workers", type=int, default=None, help="parallel workers, >= 1 (default: the CPU count, at most one per point)")
    p.add_argument("--dask", action="store_true", help="run on a dask.distributed LocalCluster")
    p.add_argument("--noise", type=float, default=5e-4, help="position noise std (m); heading 2x, speeds 5x and 10x")
    p.add_argument("--no-feedforward", action="store_true", help="PI and pose loop only")


def add_sweep_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl sweep``: a grid over the PI design targets."""
    p = sub.add_parser("sweep", help="grid over bandwidth and phase margin, each a closed-loop run")
    _add_sweep_run_args(p)
    p.add_argument("--bandwidth", type=_floats_list, default=[5.0, 10.0, 20.0, 40.0], help="comma-separated (rad/s)")
    p.add_argument("--phase-margin", type=_floats_list, default=[45.0, 60.0, 75.0], help="comma-separated (deg)")
    p.add_argument("--mismatch", type=float, default=0.2, help="plant mass and Iz are (1 + this) times the model's")
    p.add_argument("--friction", type=float, default=2e-3, help="plant viscous wheel friction (N m s/rad)")
    p.set_defaults(func=cmd_sweep)
    add_robot_args(p)


def add_montecarlo_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl montecarlo``: one design against drawn plants."""
    p = sub.add_parser("montecarlo", help="Monte Carlo over plant mass, Iz and friction")
    _add_sweep_run_args(p)
    p.add_argument("--samples", type=int, default=40, help="number of drawn plants")
    p.add_argument("--bandwidth", type=float, default=20.0, help="velocity-loop design bandwidth (rad/s)")
    p.add_argument("--phase-margin", type=PHASE_MARGIN, default=60.0, help="velocity-loop design phase margin (deg)")
    p.add_argument("--mass-std", type=float, default=0.1, help="relative spread of the plant mass (log-normal)")
    p.add_argument("--Iz-std", type=float, default=0.1, help="relative spread of the plant Iz (log-normal)")
    p.add_argument("--friction-max", type=float, default=5e-3, help="friction uniform in [0, this] (N m s/rad)")
    p.add_argument("--seed", type=int, default=0, help="seed of the drawn plants, in [0, 2**32 - 1]")
    p.set_defaults(func=cmd_montecarlo)
    add_robot_args(p)
