"""The ``omnictrl`` command line: a thin argparse layer over the public API."""

# Imports inside the command functions are deliberate: matplotlib (plotting, animation),
# python-control (tuning), the sweep machinery and dask load only for the verb that needs
# them, so ``omnictrl --help``, ``params`` and ``cache`` start without them.

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from . import __version__
from . import validation as V
from .closedloop import DEFAULT_PLANT_SUBSTEPS
from .errors import ConfigError, OmniCtrlError
from .geometry import FOOTPRINT_FACTOR
from .model import OmniRobot
from .params import Limits, RobotParams
from .realtime.cli_verbs import add_run_command, add_serve_plant_command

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
        what = f"{n} comma-separated finite numbers" if n is not None else "comma-separated finite numbers"
        try:
            vals = [float(v) for v in text.split(",")]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: must be {what}") from None
        if (n is not None and len(vals) != n) or not all(math.isfinite(v) for v in vals):
            raise argparse.ArgumentTypeError(f"{text!r}: must be {what}")
        return vals

    return parse


class _UsageError(Exception):
    """A command-line usage error; main() reports it as one line, exit status 2."""


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """``--help`` shows each option's default as typed on the command line ("5,10,20"), except
    for flags and options without one (their help says what happens instead)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if "%(default)" in text or default is None or default is False or default is argparse.SUPPRESS or not (action.option_strings or action.nargs in ("?", "*")):
            return text
        if isinstance(default, (list, tuple)):
            default = ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in default)
        elif isinstance(default, float):
            default = f"{default:g}"
        return f"{text} (default: {str(default).replace('%', '%%')})"


_NEGATIVE_VALUE = re.compile(r"^-\.?\d[\d.,;:@eE+\-]*[MGKmgk]?$")


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (no usage block) and do not exit, and whose
    help shows the defaults (subcommands inherit both)."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)
        # A value such as "-0.5,0,0" (a pose, an obstacle, a waypoint list) is a value, not an
        # option: argparse's own test only knows plain negative numbers. No option of ours
        # starts with a digit, so nothing is lost.
        self._negative_number_matcher = _NEGATIVE_VALUE

    def error(self, message: str):  # type: ignore[override]
        raise _UsageError(f"{self.prog}: error: {' '.join(message.split())}")


#: The files each verb writes into --out (its own: a new run replaces them all at once).
_VERB_FILES = {
    "cases": tuple(f"case{k}{ext}" for k in (1, 2, 3) for ext in (".csv", ".png", "_wheels.png")) + ("case3_xy_time.png", "summary.json", "summary.md"),
    "inverse": ("inverse.csv", "inverse.png", "replay.png", "summary.json"),
    "plan": ("plan.csv", "plan.npz", "plan.png", "summary.json"),
    "mpc": ("closed_loop.csv", "closed_loop.png", "estimation.png", "result.npz", "summary.json"),
    "tune": ("gains.json", "summary.json", "bode.png", "step.png"),
    "compare": ("compare.csv", "compare.md", "compare.json", "compare.png"),
    "excite": ("schedule.csv", "excitation.png", "summary.json", "log.csv"),
}


@contextlib.contextmanager
def _published(out: str | os.PathLike, verb: str, last: str = "summary.json"):
    """A folder to write ``verb``'s files into that takes the place of ``out`` when they are all
    written (:func:`omnictrl.fileio.replaced_dir`): a crash, ``kill -9`` or Ctrl-C leaves ``out``
    with the earlier run or the new one, never a mix; files in ``out`` that are not the verb's
    are kept."""
    from .fileio import replaced_dir

    own = set(_VERB_FILES[verb])
    with replaced_dir(out, owned=lambda name: name in own, last=last) as tmp:
        yield Path(tmp)


def _swappable_out(out: object) -> Path:
    """``--out`` checked as :func:`omnictrl.validation.output_dir` does, and refused when it is the
    working folder or holds it: a verb's results are swapped in whole (:func:`_published`), and
    such a folder cannot be replaced, so a kill while writing in place would lose the earlier run."""
    from .fileio import holds_working_folder

    path = V.output_dir("--out", out)
    if holds_working_folder(path):
        raise ConfigError.field(
            "--out", str(out), "a folder that is not the working folder and does not hold it, e.g. --out out/results "
            "(the results are swapped in whole when complete, which such a folder does not allow)"
        )
    return path


#: Parameters of the library named as the flags the command line reads them from.
_FLAG_OF = {"phase_margin": "--phase-margin", "bandwidth": "--bandwidth", "dt": "--dt", "delay": "--delay"}


def _with_flags(call: Callable, flags: dict[str, str]):
    """``call()``, a ConfigError it raises reworded to name the command line's flags: the
    library's ``name = value: must be ...`` becomes ``--flag value: must be ...`` (and
    ``name = None: must be`` becomes ``--flag must be given:``)."""
    try:
        return call()
    except ConfigError as exc:
        text = str(exc)
        for name, flag in flags.items():
            text = re.sub(rf"(?<![\w.\[]){name} = None: must be ", f"{flag} must be given: ", text)
            text = re.sub(rf"(?<![\w.\[]){name} = ", f"{flag} ", text)
        raise ConfigError(text) from None


def _design_pi(robot, bandwidth: float, phase_margin: float, **kw):
    """:func:`omnictrl.tuning.design_pi`, its refusals naming the command line's flags."""
    from .tuning import design_pi

    return _with_flags(lambda: design_pi(robot, bandwidth, phase_margin, **kw), _FLAG_OF)


def _checked(check: Callable, convert: Callable = float, **kw):
    """An argparse type: the text converted, then checked by a :mod:`omnictrl.validation`
    function; a refusal names the value and what is allowed, argparse adds the option."""

    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: must be {'an integer' if convert is int else 'a number'}") from None
        try:
            return check("value", value, **kw)
        except ConfigError as exc:
            allowed = str(exc).partition(": must be ")[2] or str(exc)
            raise argparse.ArgumentTypeError(f"{text!r}: must be {allowed}") from None

    parse.__name__ = getattr(check, "__name__", "value")
    return parse


def _above_minus_one(name: str, value: float) -> float:
    v = V.finite(name, value)
    if v <= -1.0:
        raise ConfigError.field(name, value, "finite and > -1 (the plant's value is 1 + this times the model's)")
    return v


def _nonzero(name: str, value: float, unit: str = "") -> float:
    v = V.finite(name, value)
    if v == 0.0:
        raise ConfigError.field(name, value, f"finite and non-zero{f' ({unit})' if unit else ''}")
    return v


_POS = _checked(V.positive)
_POS_OR_INF = _checked(V.positive, allow_inf=True)
_NONNEG = _checked(V.nonnegative)
_FINITE = _checked(V.finite)
_FACTOR = _checked(_above_minus_one)
_SEED = _checked(V.seed, int)
_PM = _checked(V.in_range, lo=0.0, hi=90.0, lo_open=True, hi_open=True, unit="deg")


def _weight(text: str) -> str:
    """``NAME=W`` of ``plan --weight``: checked, returned as given."""
    name, eq, w = text.partition("=")
    allowed = "NAME=W with NAME in time, energy, effort and W a finite number >= 0"
    if not eq or name not in ("time", "energy", "effort"):
        raise argparse.ArgumentTypeError(f"{text!r}: must be {allowed}")
    try:
        v = float(w)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: must be {allowed}") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"{text!r}: must be {allowed}")
    return text


def _whole_periods(T: float, dt: float, *, name: str = "--T", dt_name: str = "--dt", fine: int = DEFAULT_PLANT_SUBSTEPS) -> float:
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


def _waypoints(text: str) -> list[list[float]]:
    rows = [_floats(3)(row) for row in text.split(";") if row.strip()]
    if len(rows) < 2:
        raise argparse.ArgumentTypeError("expected at least two waypoints 'X,Y,phi;X,Y,phi;...'")
    return rows


def _add_reference_args(p: argparse.ArgumentParser, default: str = "lemniscate") -> None:
    g = p.add_argument_group("reference")
    g.add_argument("--reference", choices=REFERENCE_KINDS, default=default, help="desired motion")
    g.add_argument("--period", type=_POS, default=20.0, help="circle/lemniscate period (s)")
    g.add_argument("--amplitude", type=_POS, default=1.0, help="lemniscate half-width (m)")
    g.add_argument("--radius", type=_POS, default=1.0, help="circle radius (m)")
    g.add_argument("--center", type=_floats(2), default=[0.0, 0.0], help="circle/lemniscate centre X,Y (m)")
    g.add_argument("--phase", type=_FINITE, default=0.0, help="circle start angle (rad)")
    g.add_argument("--clockwise", action="store_true", help="circle: travel clockwise")
    g.add_argument("--phi0", type=_FINITE, default=None, help="heading at t = 0 (rad); default: 0, for case 3 (its initial heading) pi/4")
    g.add_argument("--spin", type=_FINITE, default=0.0, help="circle/lemniscate heading rate (rad/s)")
    g.add_argument("--start", type=_floats(3), default=[0.0, 0.0, 0.0], help="line/point start pose X,Y,phi")
    g.add_argument("--goal", type=_floats(3), default=[2.0, 1.0, 1.57], help="line/point goal pose X,Y,phi")
    g.add_argument("--duration", type=_POS, default=5.0, help="line/point duration (s)")
    g.add_argument("--profile", choices=("quintic", "trapezoid"), default="quintic", help="line timing law")
    g.add_argument("--accel-fraction", type=_checked(V.in_range, lo=0.0, hi=0.5, lo_open=True), default=0.25, help="trapezoid: share of the time accelerating")
    g.add_argument("--waypoints", type=_waypoints, default=None, help="spline: 'X,Y,phi;X,Y,phi;...'")
    g.add_argument("--times", type=_floats(None), default=None, help="spline: waypoint times t0,t1,... (s)")


def _reference(args: argparse.Namespace, robot: OmniRobot):
    """The reference the command-line arguments describe."""
    from . import references as R
    from .cases import paper_case

    kind = args.reference
    phi0 = 0.0 if args.phi0 is None else args.phi0
    if kind == "lemniscate":
        return R.Lemniscate(center=args.center, amplitude=args.amplitude, period=args.period, phi0=phi0, spin=args.spin)
    if kind == "circle":
        return R.Circle(center=args.center, radius=args.radius, period=args.period, clockwise=args.clockwise, phase=args.phase, phi0=phi0, spin=args.spin)
    if kind == "line":
        return R.Line(args.start, args.goal, args.duration, profile=args.profile, accel_fraction=args.accel_fraction)
    if kind == "point":
        return R.PointToPoint(args.start, args.goal, args.duration)
    if kind == "hold":
        return R.Hold(args.start, duration=args.duration)
    if kind == "spline":
        if args.waypoints is None:
            raise ConfigError("--reference spline needs --waypoints 'X,Y,phi;X,Y,phi;...' (the waypoints to pass through)")
        times = args.times if args.times is not None else list(np.linspace(0.0, args.duration, len(args.waypoints)))
        return R.Spline(args.waypoints, times)
    k = int(kind[-1])
    return paper_case(k, robot, phi0=math.pi / 4 if args.phi0 is None else args.phi0).reference(robot)


def _inverse_span(args: argparse.Namespace, ref) -> None:
    """The report's samples and the 1 ms replay must fit in memory."""
    T = V.positive("--T", ref.duration if args.T is None else args.T, unit="s")
    V.sample_count("--T/--dt", T, V.positive("--dt", args.dt, unit="s"))
    V.sample_count("--T (the 1 ms feed-forward replay)", T, 1e-3)


def cmd_inverse(args: argparse.Namespace) -> int:
    from .fileio import savefig, write_json
    from .inverse import check_feasibility, replay_feedforward
    from .plotting import plot_feasibility, plot_replay

    _swappable_out(args.out)
    robot = _robot(args)
    ref = _reference(args, robot)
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
    with _published(args.out, "inverse") as out:
        rep.to_csv(out / "inverse.csv")
        fig, _ = plot_feasibility(rep, robot.params)
        savefig(fig, out / "inverse.png", dpi=110)
        fig, _ = plot_replay(replay, title=ref.name or args.reference)
        savefig(fig, out / "replay.png", dpi=110)
        write_json(out / "summary.json", summary)
    print(rep.verdict)
    print(f"{replay.summary_line()}; wrote inverse.csv, inverse.png, replay.png, summary.json to {args.out}")
    return 0


def _obstacle(text: str):
    from .planning import Obstacle

    x, y, rad = _floats(3)(text)
    try:
        return Obstacle(x, y, rad)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None


def _waypoint(text: str):
    from .planning import Waypoint

    at = 0.5
    given = text
    if "@" in text:
        text, at_s = text.split("@", 1)
        try:
            at = float(at_s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{at_s!r}: must be a fraction of the horizon in (0, 1) after @") from None
    vals = _floats(None)(text)
    if len(vals) not in (2, 3):
        raise argparse.ArgumentTypeError(f"{text!r}: must be X,Y or X,Y,phi (optionally @fraction)")
    try:
        return Waypoint(vals[0], vals[1], vals[2] if len(vals) == 3 else None, at=at)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(f"{given!r}: {exc}") from None


def cmd_plan(args: argparse.Namespace) -> int:
    from .fileio import savefig, write_json
    from .planning import Planner, PlanProblem, SolverOptions, VerifyOptions
    from .plotting import plot_plan

    _swappable_out(args.out)
    robot = _robot(args)
    limits = robot.params.limits
    if args.tau_max is not None or args.omega_max is not None:
        limits = Limits(
            tau_max=limits.tau_max if args.tau_max is None else args.tau_max,
            omega_max=limits.omega_max if args.omega_max is None else args.omega_max,
        )
    if args.weight and args.objective != "mix":
        raise ConfigError.field("--weight", args.weight, "given only with --objective mix (the other objectives have no weights)")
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
    out = V.output_dir("--out", args.out)
    verify = VerifyOptions(max_refinements=V.integer("--max-refinements", args.max_refinements, minimum=0))
    planner = Planner(robot, problem, method=args.method, solver=args.solver, options=SolverOptions(compiled=args.compiled), verify=verify)
    res = planner.solve()
    summary = res.summary()
    if res.raw is None:  # refused before solving (no gap, too short): there is no plan to write
        with _published(out, "plan") as staged:  # an earlier plan's files do not stay beside it
            write_json(staged / "summary.json", summary)
        print(f"omnictrl plan: {res.status.value}: {res.message}", file=sys.stderr)
        print(f"no plan computed; wrote summary.json to {out}")
        return 3
    if res.verification is not None:
        # The key earlier versions wrote (full-state max-norm at the nodes), kept for readers of it.
        summary["replay max deviation (RK4, <= 1 ms steps)"] = summary["verification"]["max replay state deviation (max-norm, mixed units)"]
    replay = res.verification.replay if res.verification is not None else None
    with _published(out, "plan") as staged:
        res.trajectory.to_csv(staged / "plan.csv")
        res.trajectory.to_npz(staged / "plan.npz")
        fig, _ = plot_plan(res, robot.params, limits=limits, replay=replay)
        savefig(fig, staged / "plan.png", dpi=110)
        write_json(staged / "summary.json", summary)
    print(f"{res.status.value}: {res.message}")
    cost = f"cost {res.cost:.6g}" if math.isfinite(res.cost) else "no cost (no plan)"
    print(f"{res.line()}; {cost}; wrote plan.csv, plan.npz, plan.png, summary.json to {out}")
    if not res.success:
        print(f"omnictrl plan: {res.status.value}: the plan is not usable (see summary.json and plan.png)", file=sys.stderr)
        return 3
    return 0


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


#: The sensors of ``--estimator`` when ``--sensors`` is not given: what a typical indoor
#: omnidirectional robot has (2048-count encoders, a MEMS gyro, a 10 Hz pose fix 50 ms late).
DEFAULT_SENSORS = "encoders,gyro,pose@10Hz+50ms"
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
    g.add_argument("--mhe-horizon", type=_checked(V.integer, int, minimum=2, maximum=10_000), default=20, help="samples in the MHE's window (--estimator mhe)")
    g.add_argument("--encoder-model", choices=ENCODER_MODELS, default="rigid",
                   help="how the EKF or MHE reads the encoders: 'rigid' (the estimators' defaults: wheels of the nominal radius, no creep, "
                        "even rolling), or 'contact' (wheels on a real floor: each wheel's scale, the creep of a loaded contact, uneven "
                        "rolling, the slip bound; omnictrl.estimation.CONTACT_ENCODERS; needs encoders, and a gyro on three wheels)")


def _estimation(args: argparse.Namespace, robot: OmniRobot, dts: Sequence[float]) -> Callable[[float], object] | None:
    """A factory ``dt -> estimator`` for ``--estimator`` (None for ``truth``), checked at
    the control periods ``dts`` (s) before any solver is built; bad ``--sensors`` or a noise
    option with an estimator are one-line ConfigErrors."""
    from .estimation import CONTACT_ENCODERS, EKF, MHE, Odometry
    from .sensors import SensorSuite, parse_sensors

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
    g.add_argument("--T", type=_POS, default=None, help="duration (s); default the reference's duration or period")
    g.add_argument("--mismatch", type=_FACTOR, default=0.0, help="plant mass and Iz are (1 + this) times the model's")
    g.add_argument("--J-mismatch", type=_FACTOR, default=0.0, help="plant wheel inertia is (1 + this) times the model's")
    g.add_argument("--friction", type=_NONNEG, default=None, help="plant viscous wheel friction (N m s/rad); default: the model's")
    g.add_argument("--noise", type=_NONNEG, default=0.0, help="position noise std (m); heading 2x (rad), speeds 5x and 10x")
    g.add_argument("--delay", action="store_true", help="one-sample input delay")
    g.add_argument("--no-saturation", action="store_true", help="the plant does not clip torques")
    g.add_argument("--seed", type=_SEED, default=0, help="noise seed, in [0, 2**32 - 1]")


def _write_closed_loop(res, robot: OmniRobot, out: Path, title: str, run: dict | None = None) -> dict:
    """closed_loop.csv/png, estimation.png (with an estimator; a stale one from an earlier
    run in ``out`` is removed otherwise) and summary.json (with the run's settings)."""
    from .fileio import savefig, write_json
    from .plotting import plot_closed_loop, plot_estimation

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


def cmd_mpc(args: argparse.Namespace) -> int:
    from .closedloop import closed_loop
    from .mpc import NMPC, MPCOptions
    from .plotting import run_conditions

    _swappable_out(args.out)
    robot = _robot(args)
    ref = _reference(args, robot)
    T = _whole_periods(args.T if args.T is not None else ref.duration, args.dt)
    make = _estimation(args, robot, (args.dt,))
    ctrl = NMPC(
        robot, horizon=args.horizon, dt=args.dt, backend=args.backend, options=MPCOptions(compiled_nlp=args.compiled_nlp, offset_free=args.offset_free)
    )
    from .sensors import describe

    plant, dist = _plant(args, robot), _disturbances(args)
    est = None if make is None else make(args.dt)
    seen = "true state" if est is None else f"{args.estimator.upper() if args.estimator != 'odometry' else 'odometry'} estimate ({describe(est.sensors)})"
    if args.offset_free:
        seen += f", offset-free {args.offset_free:g}" + (" (the estimator's disturbance)" if args.estimator in ("ekf", "mhe") else "")
    res = closed_loop(plant, ctrl, ref, T, disturbances=dist, estimator=est, progress=_Progress(f"mpc {args.backend}"), name=f"NMPC {args.backend}")
    run = {
        "controller": f"NMPC {args.backend}", "horizon": args.horizon, "dt [s]": args.dt, "offset-free gain": args.offset_free,
        "reference": ref.name or args.reference, "T [s]": T, "mass and Iz mismatch": args.mismatch, "J mismatch": args.J_mismatch,
        "plant friction [N m s/rad]": plant.params.friction, "noise std [m]": args.noise, "input delay": args.delay,
        "saturation": not args.no_saturation, "seed": args.seed, "estimator": args.estimator,
        "encoder model": args.encoder_model if args.estimator in ("ekf", "mhe") else None,
        "sensors": None if est is None else describe(est.sensors),
        "model": {"name": robot.params.name, "source": args.params, **{k: getattr(robot.params, k) for k in ("m", "Iz", "J", "friction", "coulomb", "yaw_damping")}},
    }
    with _published(args.out, "mpc") as staged:
        _write_closed_loop(
            res, robot, staged,
            f"NMPC ({args.backend}, N = {args.horizon}, every {args.dt:g} s) on the {ref.name or args.reference}, on the {seen}; "
            f"{run_conditions(robot.params, plant.params, dist if est is None else None)}",
            run=run,
        )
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
        f"wrote closed_loop.csv/png{', estimation.png' if res.estimation is not None else ''}, summary.json to {args.out}"
    )
    return 0


def _floats_list(text: str) -> list[float]:
    return _floats(None)(text)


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
    from .plotting import plot_step_comparison
    from .tuning import body_step_response, nonlinear_step_response

    arm = float(np.sqrt(np.mean(robot.A[2] ** 2)))  # m: a yaw-rate step with the wheel speeds of the vx step
    rot = (body_step_response(robot, gains, direction=2), nonlinear_step_response(robot, gains, v=args.step / arm, dt=args.dt, direction=2))
    title = f"steps of the PI loop (kp = {gains.kp:.4g} N m s/rad, ki = {gains.ki:.4g} N m/rad): linear design against the nonlinear loop at dt = {args.dt * 1e3:g} ms; steps {args.step:g} m/s and {args.step / arm:.3g} rad/s"
    fig, _ = plot_step_comparison(lin["t"], lin["y"], nl["t"], nl["y"], lin["info"], nl["info"], limits_report=nl["result"].limits_report, rotation=rot, title=title)
    return fig


def cmd_tune(args: argparse.Namespace) -> int:
    from .fileio import savefig, write_json
    from .plotting import plot_loop_bode
    from .tuning import analyse_loop, body_step_response, nonlinear_step_response

    if not (math.isfinite(args.step) and args.step != 0.0):
        raise ConfigError.field("--step", args.step, "a finite, non-zero body-velocity step (m/s): the response is normalised by it")
    _swappable_out(args.out)
    robot = _robot(args)
    gains = _design_pi(robot, args.bandwidth, args.phase_margin, discrete=args.discrete, dt=args.dt, delay=args.delay if args.discrete else 0)
    rep = analyse_loop(robot, gains, dt=args.dt, delay=args.delay)
    lin = body_step_response(robot, gains)
    nl = nonlinear_step_response(robot, gains, v=args.step, dt=args.dt)
    out = Path(args.out)
    with _published(out, "tune") as staged:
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
    from .fileio import savefig
    from .sweep import SweepInterrupted, SweepMismatch, SweepTask, count_saved, run_sweep
    from .validation import integer, nonnegative, output_dir, positive, sample_count

    T, dt = positive("--T", args.T, unit="s"), positive("--dt", args.dt, unit="s")
    sample_count("--T/--dt", T, dt)
    noise = nonnegative("--noise", args.noise, unit="m")
    if args.workers is not None:
        integer("--workers", args.workers, minimum=1)
    out = output_dir("--out", args.out)
    table = out / "sweep.csv"
    robot = _robot(args)
    task = SweepTask(params=robot.params, T=T, dt=dt, noise=noise, feedforward=not args.no_feedforward)
    bar = _Progress(args.command)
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
    from .plotting import plot_sweep
    from .sweep import grid_points
    from .validation import finite, in_range, nonnegative, positive

    bws = [positive("--bandwidth", b, unit="rad/s") for b in args.bandwidth]
    pms = [in_range("--phase-margin", p, 0.0, 90.0, lo_open=True, hi_open=True, unit="deg") for p in args.phase_margin]
    f = finite("--mismatch", args.mismatch)
    if f <= -1.0:
        raise ConfigError.field("--mismatch", args.mismatch, "> -1 (the plant's mass and Iz are 1 + this times the model's)")
    friction = nonnegative("--friction", args.friction, unit="N m s/rad")
    pts = grid_points(bws, pms, mass=1 + f, Iz=1 + f, friction=friction)
    return _run_sweep_cli(args, pts, plot_sweep)


def cmd_montecarlo(args: argparse.Namespace) -> int:
    from .plotting import plot_monte_carlo
    from .sweep import monte_carlo_points
    from .validation import MAX_SAMPLES, in_range, integer, nonnegative, positive, seed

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


def cmd_compare(args: argparse.Namespace) -> int:
    from .compare import compare_controllers, write_comparison
    from .plotting import run_conditions
    from .references import Lemniscate

    _swappable_out(args.out)
    model = _robot(args)
    plant = _plant(args, model)
    ref = Lemniscate(center=args.center, amplitude=args.amplitude, period=args.period)
    gains = _design_pi(model, args.bandwidth, args.phase_margin)
    make = _estimation(args, model, (0.005, 0.05))
    T = _whole_periods(ref.duration if args.T is None else args.T, 0.05, dt_name="the NMPC period", fine=100)
    results = compare_controllers(model, plant, ref, T, gains=gains, disturbances=_disturbances(args), estimation=make)
    seen = "" if make is None else (f"; each controller sees its own {args.estimator} estimate at its own period ({args.sensors or DEFAULT_SENSORS}"
                                    + (f", {args.encoder_model} encoder model" if args.estimator in ("ekf", "mhe") else "") + ")")
    with _published(args.out, "compare", last="compare.json") as staged:
        rows = write_comparison(
            results, model.params, staged,
                title=f"lemniscate {args.amplitude:g} m / {args.period:g} s; {run_conditions(model.params, plant.params, _disturbances(args) if make is None else None)}{seen}",
        )
    for r, res in zip(rows, results.values()):
        print(
            f"{r['controller']:52s} RMSE {r['position RMSE [mm]']:9.4f} mm, max {r['position max [mm]']:9.4f} mm, peak torque {r['peak torque [N m]']:.3f} N m; {r['limits']}"
            + _estimation_line(res)
        )
    print(f"wrote compare.csv, compare.md, compare.json, compare.png to {args.out}")
    return 0


def cmd_cases(args: argparse.Namespace) -> int:
    from .cases import paper_case, write_case_report

    _swappable_out(args.out)
    V.sample_count("--dt (the paper's cases)", max(paper_case(k).T for k in (1, 2, 3)), V.positive("--dt", args.dt))
    robot = _robot(args)
    with _published(args.out, "cases") as staged:
        summary = write_case_report(robot, staged, phi0=args.phi0, dt=args.dt)
    for c in summary["cases"]:
        inv = ", ".join(f"{k} {v:.1e}" for k, v in c["invariants"].items())
        print(f"case {c['case']}: {c['expected']}; {inv}; {c['limits']['text']}" + (f"; {c['limits note']}" if "limits note" in c else ""))
    print(f"wrote CSV, figures and summary.md to {args.out}")
    return 0


def cmd_params(args: argparse.Namespace) -> int:
    if args.out is not None:
        V.output_file("--out", args.out)
    text = _robot(args).params.to_toml(args.out)
    if args.out is None:
        sys.stdout.write(text)
    else:
        print(f"wrote {args.out}")
    return 0


def _area(text: str) -> tuple[float, float]:
    """``WxD`` of ``excite --area`` (m), e.g. ``2x2`` or ``3x1.5``."""
    parts = text.lower().split("x")
    try:
        vals = [float(v) for v in parts]
    except ValueError:
        vals = []
    if len(vals) != 2 or not all(math.isfinite(v) and v > 0 for v in vals):
        raise argparse.ArgumentTypeError(f"{text!r}: must be WIDTHxDEPTH in m, two positive numbers such as 2x2")
    return vals[0], vals[1]


def cmd_excite(args: argparse.Namespace) -> int:
    from .fileio import write_json
    from .identification import excitation
    from .identification.plots import plot_excitation, save

    V.sample_count("--T/--dt", V.positive("--T", args.T), V.positive("--dt", args.dt), limit=1_000_000)
    robot = _robot(args)
    ex = excitation(robot, args.T, args.kind, area=args.area, dt=args.dt, seed=args.seed, estimate=args.estimate)
    plant = None
    if args.plant == "mujoco":  # built before anything is written: a plant that cannot be built writes nothing
        from .plants.mujoco import MujocoPlant, plant_params

        pp, note = plant_params(robot.params)
        plant = MujocoPlant(pp)
        if note:
            print(note)
    elif args.plant is not None:
        from .plants import RigidPlant

        plant = RigidPlant(robot)
    _swappable_out(args.out)
    log = None
    if plant is not None:
        from .identification.log import record

        c0 = time.perf_counter()
        log = record(plant, ex.tau, args.dt, noise=EXCITE_LOG_NOISE, seed=args.seed, name=f"{ex.kind}-seed{args.seed}-{args.plant}")
        played = time.perf_counter() - c0
    with _published(args.out, "excite") as staged:
        ex.to_csv(staged / "schedule.csv")
        save(plot_excitation(ex), staged / "excitation.png")
        if log is not None:
            log.to_csv(staged / "log.csv")
        write_json(staged / "summary.json", ex.summary())
    c = ex.check
    print(f"{ex.kind} excitation {ex.T:g} s ({ex.status}): {ex.message}; torque {100 * c['torque / tau_max']:.0f} % of the limit, "
          f"wheel speed {100 * c['wheel speed / omega_max']:.0f} %, area {100 * max(c['|X| / half width'], c['|Y| / half depth']):.0f} %")
    print(f"wrote schedule.csv, excitation.png, summary.json to {args.out}")
    if log is not None:
        print(f"played it on {type(plant).__name__} in {played:.1f} s: wrote log.csv ({log.rows} rows) to {args.out}")
    return 0


#: White-noise standard deviations of the log ``excite --plant`` writes: wheel angles (rad),
#: wheel speeds (rad/s), gyro (rad/s), pose (m and rad); those of
#: benchmarks/bench_identify_mujoco.py: a 16384-count encoder quantises at 1.1e-4 rad (2048
#: counts at 9e-4 rad), a MEMS gyro at 100 Hz about 1e-3 rad/s, a motion-capture fix 1 mm.
EXCITE_LOG_NOISE = {"wheel_angles": 1e-4, "wheel_speeds": 1e-2, "gyro": 1e-3, "pose": 1e-3}


def _write_identification(ident, out) -> bool:
    """``ident.write(out)``; False (said on stderr) when Ctrl-C stops it: ``out`` is then left
    as it was (the results go into a folder beside it that is swapped in only when complete)."""
    try:
        ident.write(out)
    except KeyboardInterrupt:
        print(f"omnictrl identify: interrupted while writing the results: nothing saved, {out} left as it was", file=sys.stderr)
        return False
    return True


#: Keyword arguments of ``Log.from_csv`` and the flags of ``identify`` that give them.
_LOG_FLAGS = {"counts_per_rev": "--counts-per-rev", "columns": "--columns", "dt": "--dt"}


def _read_log(Log, path: str, read: dict):
    """``Log.from_csv(path, **read)``, its refusals naming the command line's flags."""
    return _with_flags(lambda: Log.from_csv(path, **read), _LOG_FLAGS)


def cmd_identify(args: argparse.Namespace) -> int:
    from .identification import Log, identify
    from .identification.identify import IdentificationInterrupted

    _swappable_out(args.out)
    robot = _robot(args)
    read = {"columns": args.columns, "counts_per_rev": args.counts_per_rev, "dt": args.dt}
    logs = [_read_log(Log, path, read) for path in args.logs]
    val = [_read_log(Log, path, read) for path in (args.validate or [])]
    try:
        ident = identify(robot, logs, args.estimate, method=args.method, segment=args.segment, loss=args.loss, coulomb=args.coulomb,
                         noise=args.noise, validate=val or None, max_iter=args.max_iter, time_limit=args.time_limit)
    except IdentificationInterrupted as exc:
        # Ctrl-C after a solve had converged: that solve's result is saved, marked as partial.
        if not _write_identification(exc.partial, args.out):
            return 130
        print(f"omnictrl identify: {exc.partial.interrupted}; saved in {args.out} (robot.toml, report.md and summary.json say so)",
              file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("omnictrl identify: interrupted before a result was complete: nothing saved", file=sys.stderr)
        return 130
    if not _write_identification(ident, args.out):
        return 130
    vals = ", ".join(f"{k} {'not identified' if v is None else f'{v:.5g}'}" for k, v in ident.values.items())
    print(f"identified ({ident.status}): {vals}; {ident.message}")
    print(f"wrote robot.toml, report.md, summary.json and figures to {args.out}")
    if not ident.converged:
        print(f"omnictrl identify: the identification did not converge: {ident.message}", file=sys.stderr)
        return 3
    if ident.values and all(v is None for v in ident.values.values()):
        print(
            f"omnictrl identify: none of {', '.join(ident.values)} could be identified from these logs: robot.toml keeps the prior "
            "(report.md says why; a longer or richer log, see omnictrl excite)",
            file=sys.stderr,
        )
        return 3
    return 0


def cmd_animate(args: argparse.Namespace) -> int:
    from .animation import animate, frame_count, load_result, output_format

    output_format(args.out, name="--out")
    res = load_result(args.result, name="RESULT")
    params = _robot(args).params
    c0 = time.perf_counter()
    out = animate(res, args.out, params=params, fps=args.fps, speed=args.speed)
    traj = getattr(res, "trajectory", res)
    n = frame_count(traj.T, fps=args.fps, speed=args.speed)
    print(f"wrote {out}: {n} frames at {args.fps:g} fps of a {traj.T:.4g} s {type(res).__name__} in {time.perf_counter() - c0:.1f} s")
    return 0


def _demo_result(argv: list[str], path: Path) -> int:
    """Save the result of the plan or mpc command ``argv`` as a result .npz (the verbs write
    CSV, JSON and figures; an animation needs the whole result), with exactly its settings."""
    args = build_parser().parse_args(argv)
    robot = _robot(args)
    if args.command == "plan":
        from .planning import Planner, PlanProblem

        problem = PlanProblem(
            start=args.start, goal=args.goal, objective=args.objective, T=args.T, N=args.N, obstacles=tuple(args.obstacle or ()),
            margin=args.margin, robot_radius=args.robot_radius, waypoints=tuple(args.waypoint or ()), fixed_heading=args.fixed_heading,
        )
        Planner(robot, problem, method=args.method, solver=args.solver).solve().to_npz(path)
    else:
        from .closedloop import closed_loop
        from .mpc import NMPC, MPCOptions

        ref = _reference(args, robot)
        ctrl = NMPC(robot, horizon=args.horizon, dt=args.dt, backend=args.backend, options=MPCOptions(offset_free=args.offset_free))
        T = _whole_periods(args.T if args.T is not None else ref.duration, args.dt)
        closed_loop(_plant(args, robot), ctrl, ref, T, disturbances=_disturbances(args), name=f"NMPC {args.backend}, plant mass and Iz x{1 + args.mismatch:g}").to_npz(path)
    return 0


def _demo_export(out: Path) -> int:
    """The demo's deployment section: ``export`` the RTI NMPC, then run the built harness (the
    C step in closed loop: compute time, tracking, heap allocations after init)."""
    import subprocess

    from .codegen import _compiler

    cc, why = _compiler()
    if cc is None:
        print(f"skipped: {why} (export_c needs one to build the library)")
        return 0
    rc = main(["export", "--controller", "rti", "--out", str(out)])
    if rc:
        return rc
    r = subprocess.run([str(out / "harness"), str(out / "reference.txt"), str(out / "torques.csv")], capture_output=True, text=True, timeout=300)
    vals = dict(line.split(maxsplit=1) for line in r.stdout.splitlines() if " " in line)
    print(f"harness: {vals.get('samples', '?')} samples, C step median {vals.get('step_us_median', '?')} us (p99 {vals.get('step_us_p99', '?')}, "
          f"max {vals.get('step_us_max', '?')}), position RMSE {vals.get('position_rmse_m', '?')} m, "
          f"heap allocations after init {vals.get('heap_allocations_after_init', '?')}")
    if r.returncode != 0:
        print(f"the harness failed (exit {r.returncode}): {r.stderr.strip() or r.stdout.strip()}")
        return 1
    return 0


def _demo_identification(out: Path) -> int:
    """The demo's identification section: excite, log on MujocoPlant, identify (with a
    validation run), as a user would with the verbs; skipped with one line without mujoco."""
    try:
        import mujoco  # noqa: F401
    except ImportError as exc:
        print(f"skipped: mujoco is not importable ({exc}); it is the optional extra omnictrl[mujoco]")
        return 0
    from .plants import MujocoPlant

    est, val = out / "excite", out / "validate"
    rc = (main(["excite", "--T", "20", "--seed", "0", "--plant", "mujoco", "--out", str(est)])
          or main(["excite", "--T", "10", "--seed", "7", "--plant", "mujoco", "--out", str(val)])
          # As the README advises for a contact plant (benchmarks/README.md: the best of the settings tried).
          or main(["identify", str(est / "log.csv"), "--validate", str(val / "log.csv"), "--segment", "2", "--noise", "estimate",
                   "--estimate", "m,Iz,J,friction,yaw_damping", "--out", str(out)]))
    if rc:
        return rc
    lumped, got = MujocoPlant(RobotParams()).lumped_params(), RobotParams.from_toml(out / "robot.toml")
    print("identified / lumped (the rigid parameters of the bodies as built): "
          + ", ".join(f"{k} {getattr(got, k) / getattr(lumped, k):.3f}" for k in ("m", "Iz", "J"))
          + f", friction {got.friction:.3g} N m s/rad (lumped {lumped.friction:g})")
    return 0


def _demo_robustness(out: Path) -> int:
    """The demo's robustness section: the EKF-fed offset-free NMPC and the true-state loop from
    rest on four members of the plant family (family.png, runs.json); skipped without mujoco."""
    try:
        import mujoco  # noqa: F401
    except ImportError as exc:
        print(f"skipped: mujoco is not importable ({exc}); it is the optional extra omnictrl[mujoco]")
        return 0
    from . import fileio
    from .plants import PlantFamily
    from .plotting import plot_family_spread
    from .robustness import family_run

    fam = PlantFamily(seed=0)
    runs = []
    for i in range(4):
        print(fam.member(i).describe())
        for pipe in ("truth", "ekf"):
            run, res = family_run(fam, i, pipe, "rti-of", "lem20", keep=True)
            runs.append((run, res))
            est = f", estimate RMSE {run.est_rmse * 1e3:.2f} mm (max {run.est_max * 1e3:.1f})" if run.est_rmse is not None else ""
            print(f"  {pipe:5s}: " + (f"raised {run.raised}" if run.raised else f"tracking RMSE after 4 s {run.rmse * 1e3:.2f} mm{est}, fallbacks {run.fallbacks}"))
    out = V.output_dir("--out", out)
    fileio.write_json(out / "runs.json", [r.to_dict() for r, _ in runs])
    fig, _ = plot_family_spread(runs)
    fileio.savefig(fig, out / "family.png")
    print(f"wrote {out / 'family.png'} and {out / 'runs.json'}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    out = V.output_dir("--out", args.out)
    anim = out / "animations"
    plan_argv = ["plan", "--start", "0,0,0", "--goal", "2,1,1.57", "--objective", "time", "--obstacle", "1,0.5,0.2", "--out", str(out / "plan")]
    mpc_argv = ["mpc", "--reference", "lemniscate", "--backend", "rti", "--horizon", "20", "--mismatch", "0.2", "--friction", "0.002", "--noise", "0.001", "--out", str(out / "mpc")]
    sections: list[tuple[str, Callable[[], int]]] = [
        ("paper cases", lambda: main(["cases", "--out", str(out / "cases")])),
        ("animation: paper case 3, reloaded from its CSV", lambda: main(["animate", str(out / "cases" / "case3.csv"), "--out", str(anim / "case3.gif")])),
        ("inverse dynamics: lemniscate", lambda: main(["inverse", "--reference", "lemniscate", "--period", "20", "--amplitude", "1", "--out", str(out / "inverse")])),
        ("planning: minimum time around an obstacle", lambda: main(plan_argv)),
        ("animation: the plan", lambda: _demo_result(plan_argv, V.output_dir("--out", anim) / "plan.npz") or main(["animate", str(anim / "plan.npz"), "--out", str(anim / "plan.gif")])),
        ("NMPC (RTI) on the lemniscate, plant +20 % mass and Iz, friction, noise", lambda: main(mpc_argv)),
        (
            "NMPC, offset-free 0.2 on the EKF's estimate and disturbance: encoders, gyro, a 10 Hz pose fix 50 ms late (estimation.png)",
            lambda: main(["mpc", "--reference", "lemniscate", "--backend", "rti", "--mismatch", "0.2", "--friction", "0.002", "--offset-free", "0.2",
                          "--estimator", "ekf", "--sensors", DEFAULT_SENSORS, "--out", str(out / "estimation")]),
        ),
        ("animation: the NMPC closed loop", lambda: _demo_result(mpc_argv, V.output_dir("--out", anim) / "mpc.npz") or main(["animate", str(anim / "mpc.npz"), "--out", str(anim / "mpc.gif")])),
        ("wheel-velocity loop: tuning with python-control", lambda: main(["tune", "--bandwidth", "20", "--phase-margin", "60", "--dt", "0.005", "--out", str(out / "tune")])),
        ("wheel-velocity loop: a small bandwidth x phase-margin sweep", lambda: main(["sweep", "--bandwidth", "5,10,20,40", "--phase-margin", "45,60,75", "--T", "10", "--out", str(out / "sweep")])),
        ("velocity loop vs NMPC vs feed-forward, +20 % mismatch", lambda: main(["compare", "--mismatch", "0.2", "--friction", "0.002", "--noise", "0.001", "--out", str(out / "compare")])),
        ("identification on the MuJoCo contact plant", lambda: _demo_identification(out / "identify")),
        ("robustness: the EKF-fed offset-free NMPC from rest on four members of the plant family (family.png)", lambda: _demo_robustness(out / "robustness")),
        ("deployment: the RTI NMPC as standalone C, and its test harness", lambda: _demo_export(out / "export")),
    ]
    for title, run in sections:
        print(f"== {title}")
        rc = run()
        if rc:
            return rc
    print(f"demo done: results in {out}")
    return 0


def _size(text: str) -> int:
    """'500M', '2G', '1048576' -> bytes."""
    t = text.strip().upper().removesuffix("B")
    mult = {"K": 1 << 10, "M": 1 << 20, "G": 1 << 30}.get(t[-1:], 1)
    try:
        v = float(t[:-1] if t[-1:] in "KMG" else t)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a size such as 500M, 2G or a number of bytes") from None
    if not v >= 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a non-negative size")
    return int(v * mult)


def cmd_cache(args: argparse.Namespace) -> int:
    from . import codegen

    root = codegen.cache_dir(create=False)
    if args.max_size is not None and args.action != "prune":
        raise ConfigError.field("--max-size", args.max_size, "given only with `omnictrl cache prune`")
    if args.action == "clear":
        freed = codegen.clear_cache()
        print(f"cleared {root}: {freed / 2**20:.1f} MiB freed")
        return 0
    if args.action == "prune":
        gone = codegen.prune_cache(codegen.DEFAULT_MAX_BYTES if args.max_size is None else args.max_size)
        left = sum(e.size for e in codegen.cache_entries())
        print(f"pruned {len(gone)} entries ({sum(e.size for e in gone) / 2**20:.1f} MiB); {left / 2**20:.1f} MiB left in {root}")
        return 0
    entries = codegen.cache_entries()
    if args.action == "info":
        total = sum(e.size for e in entries)
        print(f"cache folder   {root}{'' if root.exists() else ' (not created yet)'}")
        print("               ($OMNICTRL_CACHE, else ~/.cache/omnictrl; mode 0700, verified before loading)")
        print(f"entries        {len(entries)} ({sum(not e.valid for e in entries)} invalid, rebuilt on next use)")
        print(f"size           {total / 2**20:.1f} MiB (pruned to {codegen.DEFAULT_MAX_BYTES / 2**30:.0f} GiB after each build)")
        cc, why = codegen._compiler()
        stray = codegen.stray_items()
        print(f"compiler       {' '.join(cc) if cc else why}")
        if stray:
            print(f"other items    {len(stray)} (older versions' files, links, killed builds; never loaded; `cache clear` removes them)")
        return 0
    if not entries:
        print(f"no compiled entries in {root}")
        return 0
    now = time.time()
    print(f"{'name':28s} {'kind':8s} {'size':>9s} {'built':>8s} {'used':>8s} {'build':>7s}  flags   status")
    for e in sorted(entries, key=lambda e: -e.last_used):
        age = lambda t: "?" if t <= 0 else f"{(now - t) / 3600:.1f} h" if now - t < 172800 else f"{(now - t) / 86400:.0f} d"  # noqa: E731
        status = "ok" if e.valid else f"invalid: {e.problem}"
        print(f"{e.name[:28]:28s} {e.kind:8s} {e.size / 2**20:7.1f} M {age(e.built):>8s} {age(e.last_used):>8s} {e.build_seconds:6.1f}s  {' '.join(e.flags):7s} {status}")
    return 0


def _add_cases_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl cases``: the paper's three open-loop cases."""
    p = sub.add_parser("cases", help="simulate the paper's three open-loop cases; CSV, figures, summary")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--phi0", type=_FINITE, default=math.pi / 4, help="case 3 initial heading (rad) (default: pi/4 = %(default).4g)")
    p.add_argument("--dt", type=_POS, default=1e-3, help="sample period (s)")
    _add_robot_args(p)
    p.set_defaults(func=cmd_cases)


def _add_inverse_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl inverse``: wheel torques of a desired motion against the limits."""
    p = sub.add_parser("inverse", help="wheel torques for a desired trajectory, against the limits")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--dt", type=_POS, default=0.01, help="sample period of the report (s)")
    p.add_argument("--T", type=_POS, default=None, help="time span (s); default: the reference's duration or period")
    p.add_argument("--no-saturation", action="store_true", help="replay the torques as requested, beyond the limit (default: clipped to tau_max)")
    _add_reference_args(p)
    _add_robot_args(p)
    p.set_defaults(func=cmd_inverse)


def _add_plan_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl plan``: trajectory optimisation between two poses."""
    p = sub.add_parser("plan", help="trajectory optimisation: fastest or cheapest motion between two poses")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--start", type=_floats(None), default=[0.0, 0.0, 0.0], help="start pose X,Y,phi (or a full state of 6)")
    p.add_argument("--goal", type=_floats(None), required=True, help="goal pose X,Y,phi (or a full state of 6)")
    p.add_argument("--objective", choices=("time", "energy", "effort", "mix"), default="time", help="what to minimise (mix: --weight)")
    p.add_argument("--weight", type=_weight, action="append", metavar="NAME=W", help="mix objective weight, NAME in time, energy, effort (repeatable)")
    p.add_argument("--T", type=_POS, default=None, help="fixed final time (s); free when omitted")
    p.add_argument("--N", type=_checked(V.integer, int, minimum=2, maximum=2000), default=50, help="number of intervals (at most 2000: N = 500 solves in ~10 s)")
    p.add_argument("--obstacle", type=_obstacle, action="append", metavar="X,Y,R", help="circular obstacle (repeatable)")
    p.add_argument("--margin", type=_NONNEG, default=0.05, help="clearance kept from obstacles (m)")
    p.add_argument("--robot-radius", type=_NONNEG, default=None, help=f"footprint radius (m); default {FOOTPRINT_FACTOR:g} x wheel distance")
    p.add_argument("--waypoint", type=_waypoint, action="append", metavar="X,Y[,PHI][@AT]", help="waypoint at fraction AT of the horizon (repeatable)")
    p.add_argument("--fixed-heading", type=_FINITE, default=None, help="keep this heading throughout (rad)")
    p.add_argument("--tau-max", type=_POS_OR_INF, default=None, help="torque limit (N m), overrides the robot's")
    p.add_argument("--omega-max", type=_POS_OR_INF, default=None, help="wheel-speed limit (rad/s), overrides the robot's; inf for none")
    p.add_argument("--method", choices=("multiple-shooting", "collocation"), default="multiple-shooting", help="transcription of the optimal-control problem")
    p.add_argument("--solver", choices=("ipopt", "fatrop"), default="fatrop", help="NLP solver")
    p.add_argument("--compiled", action="store_true", help="compile the NLP to C (first time slow, then cached)")
    p.add_argument("--max-refinements", type=int, default=2, help="times a plan failing its 1 ms replay check is refined and solved again")
    _add_robot_args(p)
    p.set_defaults(func=cmd_plan)


def _add_mpc_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl mpc``: the NMPC in closed loop on a reference."""
    p = sub.add_parser("mpc", help="closed-loop simulation of the NMPC tracking a reference")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--backend", choices=("rti", "ipopt", "fatrop", "sqpmethod"), default="rti", help="rti: one SQP step per sample; the others converge the NLP")
    p.add_argument("--horizon", type=_checked(V.integer, int, minimum=2, maximum=10_000), default=20, help="prediction steps N")
    p.add_argument("--dt", type=_POS, default=0.05, help="control period (s)")
    p.add_argument("--compiled-nlp", action="store_true", help="compile the converged backends (first time slow, then cached)")
    p.add_argument("--offset-free", type=_checked(V.in_range, lo=0.0, hi=1.0), default=0.0, metavar="GAIN", help="torque-offset estimator gain in [0, 1] (0: off; 0.2 is a good start)")
    _add_reference_args(p)
    _add_closed_loop_args(p)
    _add_estimation_args(p)
    _add_robot_args(p)
    p.set_defaults(func=cmd_mpc)


def _add_tune_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl tune``: the wheel-speed PI design."""
    p = sub.add_parser("tune", help="design the wheel-speed PI loop for a bandwidth and phase margin; margins, Bode, steps")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--bandwidth", type=_POS, default=20.0, help="crossover frequency (rad/s)")
    p.add_argument("--phase-margin", type=_PM, default=60.0, help="phase margin (deg)")
    p.add_argument("--step", type=_checked(_nonzero, unit="m/s"), default=0.05, help="body-velocity step for the nonlinear check (m/s)")
    p.add_argument("--dt", type=_POS, default=1e-3, help="control period of the loop (s): the sampled-loop margins and the nonlinear check run at it")
    p.add_argument("--delay", type=_checked(V.integer, int, minimum=0, maximum=100), default=0, help="samples of computation delay in the sampled loop")
    p.add_argument("--discrete", action="store_true", help="design the gains for the sampled loop at --dt with --delay (default: the continuous design)")
    _add_robot_args(p)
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


def _add_sweep_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl sweep``: a grid over the PI design targets."""
    p = sub.add_parser("sweep", help="grid over bandwidth and phase margin, each a closed-loop run")
    _add_sweep_run_args(p)
    p.add_argument("--bandwidth", type=_floats_list, default=[5.0, 10.0, 20.0, 40.0], help="comma-separated (rad/s)")
    p.add_argument("--phase-margin", type=_floats_list, default=[45.0, 60.0, 75.0], help="comma-separated (deg)")
    p.add_argument("--mismatch", type=float, default=0.2, help="plant mass and Iz are (1 + this) times the model's")
    p.add_argument("--friction", type=float, default=2e-3, help="plant viscous wheel friction (N m s/rad)")
    p.set_defaults(func=cmd_sweep)
    _add_robot_args(p)


def _add_montecarlo_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl montecarlo``: one design against drawn plants."""
    p = sub.add_parser("montecarlo", help="Monte Carlo over plant mass, Iz and friction")
    _add_sweep_run_args(p)
    p.add_argument("--samples", type=int, default=40, help="number of drawn plants")
    p.add_argument("--bandwidth", type=float, default=20.0, help="velocity-loop design bandwidth (rad/s)")
    p.add_argument("--phase-margin", type=_PM, default=60.0, help="velocity-loop design phase margin (deg)")
    p.add_argument("--mass-std", type=float, default=0.1, help="relative spread of the plant mass (log-normal)")
    p.add_argument("--Iz-std", type=float, default=0.1, help="relative spread of the plant Iz (log-normal)")
    p.add_argument("--friction-max", type=float, default=5e-3, help="friction uniform in [0, this] (N m s/rad)")
    p.add_argument("--seed", type=int, default=0, help="seed of the drawn plants, in [0, 2**32 - 1]")
    p.set_defaults(func=cmd_montecarlo)
    _add_robot_args(p)


def _add_compare_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl compare``: velocity loop vs NMPC vs feed-forward."""
    p = sub.add_parser("compare", help="velocity loop vs NMPC vs feed-forward only on the lemniscate with mismatch")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--amplitude", type=_POS, default=1.0, help="lemniscate half-width (m)")
    p.add_argument("--period", type=_POS, default=20.0, help="lemniscate period (s)")
    p.add_argument("--center", type=_floats(2), default=[0.0, 0.0], help="lemniscate centre X,Y (m)")
    p.add_argument("--bandwidth", type=_POS, default=20.0, help="velocity-loop design bandwidth (rad/s)")
    p.add_argument("--phase-margin", type=_PM, default=60.0, help="velocity-loop design phase margin (deg)")
    _add_closed_loop_args(p)
    _add_estimation_args(p)
    _add_robot_args(p)
    p.set_defaults(func=cmd_compare)


def _estimate_list(text: str) -> tuple[str, ...]:
    names = tuple(v.strip() for v in text.split(",") if v.strip())
    allowed = ("m", "Iz", "J", "friction", "yaw_damping")
    among = f"comma-separated names among {', '.join(allowed)}"
    if not names:
        raise argparse.ArgumentTypeError(f"{text!r}: must be {among}, at least one")
    for v in names:
        if v not in allowed:
            hint = " (Coulomb friction is identify's --coulomb flag)" if v.lower() == "coulomb" else ""
            raise argparse.ArgumentTypeError(f"{text!r}: {v!r} is not one of {', '.join(allowed)}{hint}")
    twice = next((v for v in names if names.count(v) > 1), None)
    if twice is not None:
        raise argparse.ArgumentTypeError(f"{text!r}: {twice!r} given twice: must be distinct {among}")
    return names


def _add_excite_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl excite``: a torque schedule for identification experiments."""
    p = sub.add_parser("excite", help="design an identification experiment: torque schedule CSV and its predicted motion")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--T", type=_POS, default=20.0, help="duration (s)")
    p.add_argument("--dt", type=_POS, default=0.01, help="sample period of the schedule (s)")
    p.add_argument("--area", type=_area, default="2x2", help="free floor WIDTHxDEPTH (m), centred on the start pose")
    p.add_argument("--kind", choices=("multisine", "prbs", "optimal"), default="multisine", help="excitation kind")
    p.add_argument("--estimate", type=_estimate_list, default="m,Iz,J,friction", help="parameters the design should inform (optimal)")
    p.add_argument("--seed", type=_SEED, default=0, help="seed of the random phases / bits (and of --plant's sensor noise)")
    p.add_argument("--plant", choices=("rigid", "mujoco"), default=None,
                   help="also play the schedule on this simulated plant (built from the robot's parameters; mujoco needs the "
                        "omnictrl[mujoco] extra) and write its log, log.csv, for identify: true wheel angles, wheel speeds, "
                        "gyro and pose plus white noise of typical sensor levels (1e-4 rad, 1e-2 rad/s, 1e-3 rad/s, 1 mm and 1 mrad)")
    _add_robot_args(p)
    p.set_defaults(func=cmd_excite)


def _export_command(sub: argparse._SubParsersAction) -> None:
    from .export.cli_verb import add_export_command

    add_export_command(sub)


def _columns_json(text: str) -> dict:
    """``--columns``: a JSON object from column keys to a name or ``[name, unit]`` (the values
    are checked by ``Log.from_csv``, against the file's header)."""
    import json

    try:
        spec = json.loads(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text[:80]!r}: must be a JSON object such as '{{\"t\": \"time\"}}' ({exc})") from None
    if not isinstance(spec, dict) or not spec:
        raise argparse.ArgumentTypeError(f"{text[:80]!r}: must be a non-empty JSON object from keys t, tau1, theta1 or counts1, ... to a column name or [name, unit]")
    for k, v in spec.items():
        ok = isinstance(v, str) or (isinstance(v, list) and len(v) == 2 and all(isinstance(x, str) for x in v))
        if not ok:
            raise argparse.ArgumentTypeError(f"key {k!r} = {json.dumps(v)[:60]}: must be a column name or [name, unit]")
    return spec


def _add_identify_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl identify``: robot parameters from logged experiments."""
    p = sub.add_parser("identify", help="identify m, Iz, J, friction, yaw damping (and Coulomb friction) from logs; robot.toml, report.md, figures")
    p.add_argument("logs", metavar="LOG.csv", nargs="+",
                   help="estimation logs (Log.to_csv layout: t[s], tau1[N m], ..., theta1[rad] or counts1, ...; other names and units: --columns)")
    p.add_argument("--columns", metavar="JSON", type=_columns_json, default=None,
                   help="the logs' own column names and units, as Log.from_csv's columns: a JSON object such as "
                        "'{\"t\": [\"time\", \"ms\"], \"tau1\": \"cmd_a\", \"counts1\": \"enc_a\"}' (every log and --validate log)")
    p.add_argument("--counts-per-rev", type=_checked(V.integer, int, minimum=1), default=None,
                   help="encoder counts per wheel revolution, for logs holding counts1 ... without an '# omnictrl log' line stating it")
    p.add_argument("--dt", type=_POS, default=None,
                   help="the sample period the logs were recorded at (s): a log whose time stamps disagree with it by more than "
                        "10 %% is refused (a time column in another unit); default: the dt of an '# omnictrl log' line, else unchecked")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--estimate", type=_estimate_list, default="m,Iz,J,friction", help="parameters to estimate, among m, Iz, J, friction, yaw_damping (a viscous yaw torque -d omega on the body, N m s/rad)")
    p.add_argument("--validate", metavar="LOG.csv", action="append", default=None, help="a validation log (repeatable)")
    p.add_argument("--method", choices=("multiple-shooting", "simulation-error"), default="multiple-shooting", help="prediction method")
    p.add_argument("--segment", type=_POS, default=0.5,
                   help="multiple-shooting segment length (s); on a contact plant about the prediction horizon you need, e.g. 2")
    p.add_argument("--loss", choices=("l2", "huber"), default="l2", help="least squares or a robust Huber loss")
    p.add_argument("--coulomb", action="store_true", help="also estimate a (smoothed) Coulomb wheel friction")
    p.add_argument("--noise", choices=("declared", "estimate"), default="declared",
                   help="weight each channel by the noise std its log declares, or by its own residual RMS, never below the "
                        "declared std (up to 4 re-weighted solves; for a real robot or contact plant, whose misfit is model "
                        "error, not sensor noise; --validate logs keep their declared noise)")
    p.add_argument("--max-iter", type=_checked(V.integer, int, minimum=1), default=100, help="IPOPT iteration limit")
    p.add_argument("--time-limit", type=_POS, default=60.0, help="IPOPT wall-time limit (s)")
    _add_robot_args(p)
    p.set_defaults(func=cmd_identify)


def _add_params_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl params``: robot parameters as TOML."""
    p = sub.add_parser("params", help="print or write robot parameters as TOML")
    p.add_argument("--out", default=None, help="write to this file instead of printing")
    _add_robot_args(p)
    p.set_defaults(func=cmd_params)


def _add_cache_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl cache``: the compiled-code cache."""
    p = sub.add_parser("cache", help="the compiled-code cache: list, info, clear, prune --max-size")
    p.add_argument("action", choices=("list", "info", "clear", "prune"), help="what to do", nargs="?", default="list")
    p.add_argument("--max-size", type=_size, default=None, help="prune: keep at most this much (e.g. 500M, 2G; default 1G)")
    p.set_defaults(func=cmd_cache)


def _add_animate_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl animate``: a saved result as a GIF or MP4."""
    p = sub.add_parser("animate", help="animate a saved result (plan, closed loop, trajectory) as a GIF or MP4")
    p.add_argument("result", metavar="RESULT", help="a result .npz (to_npz of a PlanResult, ClosedLoopResult or Trajectory) or a trajectory .csv")
    p.add_argument("--out", required=True, help="output file, .gif (Pillow) or .mp4 (needs ffmpeg on PATH)")
    p.add_argument("--fps", type=_checked(V.in_range, lo=1.0, hi=60.0), default=12.5, help="frames per second")
    p.add_argument("--speed", type=_POS, default=1.0, help="seconds of the result per second of animation (1: real time)")
    _add_robot_args(p)
    p.set_defaults(func=cmd_animate)


def _add_demo_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl demo``: every section of the demo."""
    p = sub.add_parser("demo", help="run every section of the demo")
    p.add_argument("--out", default="out/demo", help="output folder")
    p.set_defaults(func=cmd_demo)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``omnictrl`` command."""
    ap = _Parser(
        prog="omnictrl",
        description="Modelling, trajectory optimisation and control of omnidirectional robots. "
        "Start with `omnictrl demo`; every command writes CSV, JSON and figures into --out.",
    )
    ap.add_argument("--version", action="version", version=f"omnictrl {__version__}")
    ap.add_argument("-v", "--verbose", action="store_true", help="log progress (INFO)")
    sub = ap.add_subparsers(dest="command", required=True)
    for add_command in (
        _add_cases_command,
        _add_inverse_command,
        _add_plan_command,
        _add_mpc_command,
        _add_tune_command,
        _add_sweep_command,
        _add_montecarlo_command,
        _add_compare_command,
        _add_params_command,
        _add_excite_command,
        _add_identify_command,
        _export_command,
        _add_cache_command,
        _add_animate_command,
        _add_demo_command,
        add_serve_plant_command,
        add_run_command,
    ):
        add_command(sub)
    return ap


def _show_progress() -> None:
    """Builds and other long steps report on stderr without -v (logger omnictrl.progress)."""
    lg = logging.getLogger("omnictrl.progress")
    if not any(getattr(h, "_omnictrl", False) for h in lg.handlers):
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(logging.Formatter("omnictrl: %(message)s"))
        h._omnictrl = True  # type: ignore[attr-defined]
        lg.addHandler(h)
    lg.setLevel(logging.INFO)
    lg.propagate = False


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _os_error(exc: OSError) -> str:
    """A failed read or write (disk full, permission, ...) as field + value + what is needed."""
    what = exc.strerror or type(exc).__name__
    if exc.filename is not None:
        return f"file {str(exc.filename)!r}: {what}: must be a readable input or a writable output with free space"
    return f"{what}: {_one_line(exc)}"


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    0 on success; 2 for a user error (bad option, bad input file, an output that cannot be
    written), reported as one line on stderr; 1 for an unexpected failure, one line too, with
    the traceback only under ``-v``.
    """
    try:
        args = build_parser().parse_args(argv)
    except _UsageError as exc:
        print(_one_line(exc), file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    _show_progress()
    where = f"omnictrl {args.command}"
    old_term = _terminate_as_interrupt()
    new_out = _new_out(args)
    try:
        rc = int(args.func(args))
        if rc == 130:
            _remove_if_empty(new_out)
        return _user_error(new_out) if rc == 2 else rc
    except BrokenPipeError:
        # The reader went away (``omnictrl cache list | head``): not an error of ours.
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OmniCtrlError as exc:
        print(f"{where}: error: {_one_line(exc)}", file=sys.stderr)
        return _user_error(new_out)
    except _UsageError as exc:
        print(_one_line(exc), file=sys.stderr)
        return _user_error(new_out)
    except OSError as exc:
        print(f"{where}: error: {_os_error(exc)}", file=sys.stderr)
        return _user_error(new_out)
    except KeyboardInterrupt:
        print(f"{where}: interrupted", file=sys.stderr)
        _remove_if_empty(new_out)
        return 130
    except Exception as exc:
        if args.verbose:
            import traceback

            traceback.print_exc()
            print(f"{where}: internal error: {type(exc).__name__}: {_one_line(exc)}", file=sys.stderr)
        else:
            print(f"{where}: internal error: {type(exc).__name__}: {_one_line(exc)} (rerun with -v for the traceback)", file=sys.stderr)
        _remove_if_empty(new_out)
        return 1
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


def _new_out(args: argparse.Namespace) -> Path | None:
    """The verb's ``--out`` when it does not exist yet (it may be created, then left empty by a
    user error), else None."""
    out = getattr(args, "out", None)
    if not isinstance(out, (str, os.PathLike)) or str(out) == "":
        return None
    try:
        return None if os.path.lexists(out) else Path(out)
    except (OSError, ValueError):
        return None


def _user_error(new_out: Path | None) -> int:
    """Exit status 2 of a user error; a ``--out`` folder the failed run created and left empty
    is removed (only that folder: not its parents, never a folder holding a file)."""
    _remove_if_empty(new_out)
    return 2


def _remove_if_empty(new_out: Path | None) -> None:
    """Remove the ``--out`` folder this run created if it is empty (a run refused, interrupted
    before it saved anything, or failed)."""
    if new_out is not None:
        with contextlib.suppress(OSError):
            if new_out.is_dir() and not new_out.is_symlink() and not any(new_out.iterdir()):
                new_out.rmdir()


def _terminate_as_interrupt():
    """SIGTERM ends a run like Ctrl-C: child processes (a compiler, pool workers) are
    stopped, temporary folders removed, exit 130. Returns the previous handler (None off the
    main thread)."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, handler)
