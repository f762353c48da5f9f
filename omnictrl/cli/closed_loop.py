"""``omnictrl mpc`` and ``omnictrl compare``: closed-loop runs, and the plant, disturbance, sensor and
estimator options they share."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from .. import validation as V
from ..closedloop import DEFAULT_PLANT_SUBSTEPS
from ..errors import ConfigError
from ..model import OmniRobot
from ._common import (
    FACTOR,
    NONNEGATIVE,
    PHASE_MARGIN,
    POSITIVE,
    SEED,
    Progress,
    add_reference_args,
    add_robot_args,
    checked,
    comma_floats,
    pi_gains,
    published,
    reference_from_args,
    robot_from_args,
    swappable_out,
)


def whole_periods(T: float, dt: float, *, name: str = "--T", dt_name: str = "--dt", fine: int = DEFAULT_PLANT_SUBSTEPS) -> float:
    """A closed-loop duration: at least one control period, refused when the plant's samples
    (``fine`` per period) would not fit in memory, rounded to whole periods (said on stderr)."""
    T = V.positive(name, T, unit="s")
    dt = V.positive(dt_name, dt, unit="s")
    V.sample_count(f"{name}/{dt_name}", T, dt, limit=V.MAX_SAMPLES // fine)
    if T < dt * (1 - 1e-9):
        raise ConfigError.field(name, T, f"at least one control period ({dt_name} = {dt:g} s)")
    K = round(T / dt)
    if abs(K * dt - T) > 1e-9 * T:
        print(f"omnictrl: note: {name} {T:g} s rounded to {K * dt:g} s, a whole number of control periods ({dt_name} {dt:g} s)", file=sys.stderr)
    return K * dt


def plant_from_args(args: argparse.Namespace, robot: OmniRobot) -> OmniRobot:
    """The simulated plant: ``robot`` with ``--mismatch``, ``--J-mismatch`` and ``--friction`` applied."""
    f = args.mismatch
    return OmniRobot(robot.params.scaled(mass=1 + f, Iz=1 + f, J=1 + args.J_mismatch, friction=args.friction))


def disturbances_from_args(args: argparse.Namespace):
    """The :class:`omnictrl.closedloop.Disturbances` of ``--noise``, ``--seed``, ``--delay`` and ``--no-saturation``."""
    from ..closedloop import Disturbances

    sd = args.noise
    return Disturbances(
        noise_std=(sd, sd, 2 * sd, 5 * sd, 5 * sd, 10 * sd), seed=args.seed, input_delay=args.delay, saturate=not args.no_saturation
    )


#: The sensors of ``--estimator`` when ``--sensors`` is not given: what a typical indoor
#: omnidirectional robot has (2048-count encoders, a MEMS gyro, a 10 Hz pose fix 50 ms late).
DEFAULT_SENSORS = "encoders,gyro,pose@10Hz+50ms"
#: ``--estimator``: the true state, or an estimate from the sensors.
ESTIMATORS = ("truth", "ekf", "mhe", "odometry")
#: ``--encoder-model``: the estimators' defaults, or :data:`omnictrl.estimation.CONTACT_ENCODERS`.
ENCODER_MODELS = ("rigid", "contact")


def _add_estimation_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("sensors and state estimation")
    g.add_argument(
        "--sensors",
        default=None,
        metavar="SPEC",
        help=(
            f"what the robot measures ('{DEFAULT_SENSORS}' when --estimator is given without it): comma-separated parts "
            "encoders[:COUNTS_PER_REV][@RATEHz], gyro[@RATEHz], pose[@RATEHz][+LATENCYms][~STD_m]; rates and latencies "
            "whole multiples of the control period, e.g. 'encoders:4096,gyro,pose@5Hz+100ms~0.02'"
        ),
    )
    g.add_argument("--estimator", choices=ESTIMATORS, default="truth", help="what the controller sees: the true state, or an estimate from the sensors")
    g.add_argument("--mhe-horizon", type=checked(V.integer, int, minimum=2, maximum=10_000), default=20, help="samples in the MHE's window (--estimator mhe)")
    g.add_argument("--encoder-model", choices=ENCODER_MODELS, default="rigid",
                   help="how the EKF or MHE reads the encoders: 'rigid' (the estimators' defaults: wheels of the nominal radius, no creep, "
                        "even rolling), or 'contact' (wheels on a real floor: each wheel's scale, the creep of a loaded contact, uneven "
                        "rolling, the slip bound; omnictrl.estimation.CONTACT_ENCODERS; needs encoders, and a gyro on three wheels)")


def _estimation(args: argparse.Namespace, robot: OmniRobot, dts: Sequence[float]) -> Callable[[float], object] | None:
    """A factory ``dt -> estimator`` for ``--estimator`` (None for ``truth``), checked at
    the control periods ``dts`` (s) before any solver is built; bad ``--sensors`` or a noise
    option with an estimator are one-line ConfigErrors."""
    from ..estimation import CONTACT_ENCODERS, EKF, MHE, Odometry
    from ..sensors import SensorSuite, parse_sensors

    kind = V.choice("--estimator", args.estimator, ESTIMATORS)
    model = V.choice("--encoder-model", getattr(args, "encoder_model", "rigid"), ENCODER_MODELS)
    if kind == "truth":
        if args.sensors:
            raise ConfigError.field("--sensors", args.sensors, "given only with --estimator ekf, mhe or odometry")
        if model != "rigid":
            raise ConfigError.field("--encoder-model", model, "given only with --estimator ekf or mhe")
        return None
    if args.noise:
        raise ConfigError.field("--noise", args.noise, "0 with --estimator (the sensors model the measurement noise)")
    try:
        sensors = parse_sensors(DEFAULT_SENSORS if args.sensors is None else args.sensors)
    except ConfigError as e:
        raise ConfigError(f"--{e}" if str(e).startswith("sensors") else f"--sensors: {e}") from None
    if not sensors:
        raise ConfigError.field("--sensors", args.sensors, f"at least one sensor with --estimator {kind}, e.g. '{DEFAULT_SENSORS}'")
    cls = {"ekf": EKF, "mhe": MHE, "odometry": Odometry}[kind]
    extra = {"horizon": args.mhe_horizon} if kind == "mhe" else {}
    if model == "contact":
        if kind == "odometry":
            raise ConfigError.field("--encoder-model", model, "rigid with --estimator odometry (dead reckoning has no encoder model to choose)")
        kinds = {type(s).__name__ for s in sensors}
        if "Encoders" not in kinds:
            raise ConfigError.field("--encoder-model", model, "rigid when --sensors has no encoders (the contact model is a model of the encoders)")
        if "Gyro" not in kinds and robot.nu <= 3:
            raise ConfigError.field("--encoder-model", model, f"rigid, or --sensors with a gyro: on {robot.nu} wheels without one nothing tells a slipping wheel apart")
        extra.update(CONTACT_ENCODERS[cls.__name__])

    def make(dt: float):
        return cls(robot, SensorSuite(sensors, dt, seed=args.seed), dt, **extra)

    which = f"--sensors {args.sensors!r}" if args.sensors is not None else f"--sensors (default {DEFAULT_SENSORS!r})"
    for dt in dts:
        try:
            make(dt)  # the sensors against the estimator and the period, before any run
        except ConfigError as e:
            msg = str(e)
            if msg.startswith("horizon"):
                raise ConfigError(f"--mhe-horizon: {msg}") from None
            raise ConfigError(f"{which} at a control period of {dt:g} s: {msg}") from None
    return make


def _add_closed_loop_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("closed loop")
    g.add_argument("--T", type=POSITIVE, default=None, help="duration (s); default the reference's duration or period")
    g.add_argument("--mismatch", type=FACTOR, default=0.0, help="plant mass and Iz are (1 + this) times the model's")
    g.add_argument("--J-mismatch", type=FACTOR, default=0.0, help="plant wheel inertia is (1 + this) times the model's")
    g.add_argument("--friction", type=NONNEGATIVE, default=None, help="plant viscous wheel friction (N m s/rad); default: the model's")
    g.add_argument("--noise", type=NONNEGATIVE, default=0.0, help="position noise std (m); heading 2x (rad), speeds 5x and 10x")
    g.add_argument("--delay", action="store_true", help="one-sample input delay")
    g.add_argument("--no-saturation", action="store_true", help="the plant does not clip torques")
    g.add_argument("--seed", type=SEED, default=0, help="noise seed, in [0, 2**32 - 1]")


def _write_closed_loop(res, robot: OmniRobot, out: Path, title: str, run: dict | None = None) -> dict:
    """closed_loop.csv/png, estimation.png (with an estimator; a stale one from an earlier
    run in ``out`` is removed otherwise) and summary.json (with the run's settings)."""
    from ..fileio import savefig, write_json
    from ..plotting import plot_closed_loop, plot_estimation

    out.mkdir(parents=True, exist_ok=True)
    summary = res.summary() | ({"run": run} if run else {})
    res.to_csv(out / "closed_loop.csv")
    write_json(out / "summary.json", summary)
    fig, _ = plot_closed_loop(res, robot.params, title=title)
    savefig(fig, out / "closed_loop.png", dpi=100)
    if res.estimation is not None:
        fig, _ = plot_estimation(res)
        savefig(fig, out / "estimation.png", dpi=100)
    else:
        (out / "estimation.png").unlink(missing_ok=True)
    return summary


def _estimation_line(res) -> str:
    """The estimation part of a closed-loop result line ("" without an estimator)."""
    es = res.estimation
    if es is None:
        return ""
    nees = es.nees
    rej = sum(es.rejected.values())
    return (
        f"; {es.estimator}: estimation RMSE {es.position_rmse * 1e3:.3f} mm, {es.heading_rmse * 1e3:.3f} mrad"
        + (f", NEES mean {float(np.mean(nees)):.2f} (6 if consistent)" if nees is not None else ", no finite covariance")
        + (f", {rej} outliers rejected" if rej else "")
    )


def _moving_obstacle(text: str):
    """``X,Y,R`` or ``X,Y,R,VX,VY``: a circle, static or at a constant velocity (m, m/s)."""
    from ..obstacles import MovingObstacle

    parts = text.split(",")
    if len(parts) not in (3, 5):
        raise argparse.ArgumentTypeError(f"{text!r}: must be X,Y,R or X,Y,R,VX,VY (m, m/s)")
    vals = comma_floats(len(parts))(text)
    try:
        return MovingObstacle(*vals)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None


def _wall(text: str):
    """``X1,Y1,X2,Y2``: the wall along the line from point 1 to point 2, free on its left (m)."""
    from ..obstacles import Wall

    x1, y1, x2, y2 = comma_floats(4)(text)
    try:
        return Wall.through((x1, y1), (x2, y2))
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None


#: ``MPCOptions.obstacles``' largest value: the slots a problem is built with.
MAX_OBSTACLES = 64


def _clearance_text(res, margin: float) -> str:
    """The result line's clearance: the least, the margin, and the collision if there was one."""
    gap = np.asarray(res.clearance, dtype=float)
    known = gap[np.isfinite(gap)]
    if not known.size:
        return "obstacle clearance not known (no obstacle's position could be had); "
    hit = int(np.sum(known < 0))
    return (f"obstacle clearance min {float(known.min()) * 1e3:.1f} mm (margin {margin * 1e3:g} mm)"
            + (f", A COLLISION in {hit} plant steps" if hit else "") + "; ")


def obstacle_options(args: argparse.Namespace) -> tuple[list, dict]:
    """The obstacles of ``--obstacle``/``--wall`` and the MPCOptions keywords they need."""
    obs = list(args.obstacle or ()) + list(args.wall or ())
    if not obs:
        return [], {}
    if args.backend not in ("rti", "ipopt", "c"):
        raise ConfigError.field("--backend", args.backend, "rti, ipopt or c with --obstacle/--wall (the other backends take no obstacles)")
    if len(obs) > MAX_OBSTACLES:
        raise ConfigError.field("--obstacle/--wall", f"{len(obs)} given", f"at most {MAX_OBSTACLES} obstacles and walls together")
    return obs, {"obstacles": len(obs), "obstacle_margin": args.margin}


def _check_start_clear(obstacles: list, robot, ref) -> None:
    """An obstacle or wall on the robot at the start (t = 0, the reference's first state) is a
    mistake in the command, said before the run: the footprint overlaps it."""
    from ..geometry import footprint_radius
    from ..obstacles import Wall, snapshot

    x0 = np.asarray(ref.state(np.array([0.0]))[0], dtype=float)
    for o in obstacles:
        gap = float(snapshot([o], np.array([0.0]), footprint_radius(robot.params)).gaps(x0[None, :2])[0, 0])
        if gap < 0:
            flag = "--wall" if isinstance(o, Wall) else "--obstacle"
            raise ConfigError.field(flag, repr(o), f"clear of the robot at the start ({x0[0]:g}, {x0[1]:g}) m: its footprint "
                                    f"(radius {footprint_radius(robot.params):.3g} m) overlaps it by {-gap:.3g} m")


def cmd_mpc(args: argparse.Namespace) -> int:
    from ..closedloop import closed_loop
    from ..mpc import NMPC, MPCOptions
    from ..ocp import NLPOptions
    from ..plotting import run_conditions

    swappable_out(args.out)
    robot = robot_from_args(args)
    ref = reference_from_args(args, robot)
    T = whole_periods(args.T if args.T is not None else ref.duration, args.dt)
    make = _estimation(args, robot, (args.dt,))
    obstacles, okw = obstacle_options(args)
    _check_start_clear(obstacles, robot, ref)
    ctrl = NMPC(
        robot, horizon=args.horizon, dt=args.dt, backend="rti" if args.backend == "c" else args.backend,
        options=MPCOptions(nlp=NLPOptions(compiled=args.compiled_nlp), offset_free=args.offset_free, **okw),
    )
    if args.backend == "c":  # the RTI exported to C and loaded back: the bounded QP (omnictrl.export.to_c)
        from ..export import to_c

        if args.offset_free:
            raise ConfigError.field("--offset-free", args.offset_free, "0 with --backend c (the exported step takes no offset estimate of its own)")
        ctrl = to_c(ctrl)
    from ..sensors import describe

    plant, dist = plant_from_args(args, robot), disturbances_from_args(args)
    est = None if make is None else make(args.dt)
    seen = "true state" if est is None else f"{args.estimator.upper() if args.estimator != 'odometry' else 'odometry'} estimate ({describe(est.sensors)})"
    if args.offset_free:
        seen += f", offset-free {args.offset_free:g}" + (" (the estimator's disturbance)" if args.estimator in ("ekf", "mhe") else "")
    res = closed_loop(plant, ctrl, ref, T, disturbances=dist, estimator=est, progress=Progress(f"mpc {args.backend}"), name=f"NMPC {args.backend}",
                      obstacles=obstacles or None)
    run = {
        "controller": f"NMPC {args.backend}", "horizon": args.horizon, "dt [s]": args.dt, "offset-free gain": args.offset_free,
        "reference": ref.name or args.reference, "T [s]": T, "mass and Iz mismatch": args.mismatch, "J mismatch": args.J_mismatch,
        "plant friction [N m s/rad]": plant.params.friction, "noise std [m]": args.noise, "input delay": args.delay,
        "saturation": not args.no_saturation, "seed": args.seed, "estimator": args.estimator,
        "encoder model": args.encoder_model if args.estimator in ("ekf", "mhe") else None,
        "sensors": None if est is None else describe(est.sensors),
        "model": {"name": robot.params.name, "source": args.params, **{k: getattr(robot.params, k) for k in ("m", "Iz", "J", "friction", "coulomb", "yaw_damping")}},
        "obstacles": [repr(o) for o in obstacles], "obstacle margin [m]": args.margin if obstacles else None,
    }
    with published(args.out, "mpc") as staged:
        _write_closed_loop(
            res, robot, staged,
            f"NMPC ({args.backend}, N = {args.horizon}, every {args.dt:g} s) on the {ref.name or args.reference}, on the {seen}; "
            f"{run_conditions(robot.params, plant.params, dist if est is None else None)}",
            run=run,
        )
        res.to_npz(staged / "result.npz")  # omnictrl animate DIR/result.npz
        if obstacles:
            from ..fileio import savefig
            from ..plotting import plot_obstacle_run

            fig, _ = plot_obstacle_run(res, obstacles, robot.params, margin=args.margin, title=f"NMPC ({args.backend}) among obstacles")
            savefig(fig, staged / "obstacles.png", dpi=100)
    fallbacks = f"fallbacks {res.fallbacks}"
    if res.fallbacks:
        # Which fallback carried the robot, and the most frequent reason.
        fallbacks += (
            f" (shifted plan {res.fallback_counts['fallback']}, feed-forward {res.fallback_counts['safe']}, "
            f"stop {res.fallback_counts['stop']}, fault (estimate or controller) {res.fallback_counts['fault']}; most often: {next(iter(res.fallback_reasons))})"
        )
    print(
        f"position RMSE {res.position_rmse * 1e3:.3f} mm (max {res.position_max_error * 1e3:.3f} mm), "
        f"heading RMSE {res.heading_rmse:.2e} rad; step median {res.solve_time_median * 1e3:.3f} ms, "
        f"p95 {res.solve_time_p95 * 1e3:.3f} ms; {fallbacks}; {res.limits_report.summary_line()}{_estimation_line(res)}; "
        + (_clearance_text(res, args.margin) if res.clearance is not None else "")
        + f"wrote closed_loop.csv/png{', estimation.png' if res.estimation is not None else ''}{', obstacles.png' if obstacles else ''}, result.npz, summary.json to {args.out}"
    )
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from ..compare import compare_controllers, write_comparison
    from ..plotting import run_conditions
    from ..references import Lemniscate

    swappable_out(args.out)
    model = robot_from_args(args)
    plant = plant_from_args(args, model)
    ref = Lemniscate(center=args.center, amplitude=args.amplitude, period=args.period)
    gains = pi_gains(model, args.bandwidth, args.phase_margin)
    make = _estimation(args, model, (0.005, 0.05))
    T = whole_periods(ref.duration if args.T is None else args.T, 0.05, dt_name="the NMPC period", fine=100)
    results = compare_controllers(model, plant, ref, T, gains=gains, disturbances=disturbances_from_args(args), estimation=make)
    seen = "" if make is None else (f"; each controller sees its own {args.estimator} estimate at its own period ({args.sensors or DEFAULT_SENSORS}"
                                    + (f", {args.encoder_model} encoder model" if args.estimator in ("ekf", "mhe") else "") + ")")
    with published(args.out, "compare", last="compare.json") as staged:
        rows = write_comparison(
            results, model.params, staged,
                title=f"lemniscate {args.amplitude:g} m / {args.period:g} s; {run_conditions(model.params, plant.params, disturbances_from_args(args) if make is None else None)}{seen}",
        )
    for r, res in zip(rows, results.values()):
        print(
            f"{r['controller']:52s} RMSE {r['position RMSE [mm]']:9.4f} mm, max {r['position max [mm]']:9.4f} mm, peak torque {r['peak torque [N m]']:.3f} N m; {r['limits']}"
            + _estimation_line(res)
        )
    print(f"wrote compare.csv, compare.md, compare.json, compare.png to {args.out}")
    return 0


def add_mpc_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl mpc``: the NMPC in closed loop on a reference."""
    p = sub.add_parser("mpc", help="closed-loop simulation of the NMPC tracking a reference")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--backend", choices=("rti", "ipopt", "fatrop", "sqpmethod", "c"), default="rti",
                   help="rti: one SQP step per sample; c: the same exported to C (its QP's iterations capped; needs a C compiler); "
                        "the others converge the NLP")
    p.add_argument("--horizon", type=checked(V.integer, int, minimum=2, maximum=10_000), default=20, help="prediction steps N")
    p.add_argument("--dt", type=POSITIVE, default=0.05, help="control period (s)")
    p.add_argument("--compiled-nlp", action="store_true", help="compile the converged backends (first time slow, then cached)")
    p.add_argument("--offset-free", type=checked(V.in_range, lo=0.0, hi=1.0), default=0.0, metavar="GAIN", help="torque-offset estimator gain in [0, 1] (0: off; 0.2 is a good start)")
    p.add_argument("--obstacle", type=_moving_obstacle, action="append", metavar="X,Y,R[,VX,VY]",
                   help="circular obstacle, static or moving at VX,VY m/s from t = 0 (repeatable; backends rti, ipopt, c)")
    p.add_argument("--wall", type=_wall, action="append", metavar="X1,Y1,X2,Y2", help="wall along the line from X1,Y1 to X2,Y2, free on its left (repeatable)")
    p.add_argument("--margin", type=NONNEGATIVE, default=0.05, help="clearance kept from obstacles and walls (m)")
    add_reference_args(p)
    _add_closed_loop_args(p)
    _add_estimation_args(p)
    add_robot_args(p)
    p.set_defaults(func=cmd_mpc)


def add_compare_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl compare``: velocity loop vs NMPC vs feed-forward."""
    p = sub.add_parser("compare", help="velocity loop vs NMPC vs feed-forward only on the lemniscate with mismatch")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--amplitude", type=POSITIVE, default=1.0, help="lemniscate half-width (m)")
    p.add_argument("--period", type=POSITIVE, default=20.0, help="lemniscate period (s)")
    p.add_argument("--center", type=comma_floats(2), default=[0.0, 0.0], help="lemniscate centre X,Y (m)")
    p.add_argument("--bandwidth", type=POSITIVE, default=20.0, help="velocity-loop design bandwidth (rad/s)")
    p.add_argument("--phase-margin", type=PHASE_MARGIN, default=60.0, help="velocity-loop design phase margin (deg)")
    _add_closed_loop_args(p)
    _add_estimation_args(p)
    add_robot_args(p)
    p.set_defaults(func=cmd_compare)
