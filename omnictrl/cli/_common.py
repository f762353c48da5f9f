"""The helpers every verb of the command line shares: the robot and reference options, checked
argparse types, the PI design and log reading with the flags' names, the output folder swapped in
whole, a progress bar."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .. import validation as V
from ..errors import ConfigError
from ..model import OmniRobot
from ..params import RobotParams

#: The ``--reference`` choices: the library's references and the paper's three cases.
REFERENCE_KINDS = ("lemniscate", "circle", "line", "point", "spline", "hold", "case1", "case2", "case3")


#: The ``--preset`` choices: name -> the RobotParams constructor.
PRESETS = {
    "paper-3w": RobotParams,
    "four-wheel": RobotParams.four_wheel,
    "robotino": RobotParams.robotino,
    "mecanum": RobotParams.mecanum,
}


def robot_from_args(args: argparse.Namespace) -> OmniRobot:
    """The robot of ``--params``, ``--preset`` or ``--four-wheel`` (default: the three-wheel preset)."""
    if getattr(args, "params", None):
        return OmniRobot(RobotParams.from_toml(args.params))
    if getattr(args, "preset", None):
        return OmniRobot(PRESETS[args.preset]())
    if getattr(args, "four_wheel", False):
        return OmniRobot(RobotParams.four_wheel())
    return OmniRobot(RobotParams())


def add_robot_args(p: argparse.ArgumentParser) -> None:
    """Add the robot options, ``--params TOML``, ``--preset NAME`` or ``--four-wheel``, to ``p``."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--params", metavar="TOML", help="robot parameters (see `omnictrl params`)")
    g.add_argument("--preset", choices=sorted(PRESETS), help="a preset robot: paper-3w (the default), four-wheel, "
                   "robotino (24 V 16:1 DC motors, voltage envelope), mecanum (four mecanum wheels, the same motors)")
    g.add_argument("--four-wheel", action="store_true", help="use the four-wheel preset (= --preset four-wheel)")


def comma_floats(n: int | None):
    """An argparse type: ``n`` comma-separated finite numbers (any number of them if ``n`` is None)."""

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


#: The files each verb writes into --out (its own: a new run replaces them all at once).
VERB_FILES = {
    "cases": tuple(f"case{k}{ext}" for k in (1, 2, 3) for ext in (".csv", ".png", "_wheels.png")) + ("case3_xy_time.png", "summary.json", "summary.md"),
    "inverse": ("inverse.csv", "inverse.png", "replay.png", "summary.json"),
    "plan": ("plan.csv", "plan.npz", "plan.png", "summary.json"),
    "mpc": ("closed_loop.csv", "closed_loop.png", "estimation.png", "obstacles.png", "result.npz", "summary.json"),
    "tune": ("gains.json", "summary.json", "bode.png", "step.png"),
    "compare": ("compare.csv", "compare.md", "compare.json", "compare.png"),
    "excite": ("schedule.csv", "excitation.png", "summary.json", "log.csv"),
}


@contextlib.contextmanager
def published(out: str | os.PathLike, verb: str, last: str = "summary.json"):
    """A folder to write ``verb``'s files into that takes the place of ``out`` when they are all
    written (:func:`omnictrl.fileio.replaced_dir`): a crash, ``kill -9`` or Ctrl-C leaves ``out``
    with the earlier run or the new one, never a mix; files in ``out`` that are not the verb's
    are kept."""
    from ..fileio import replaced_dir

    own = set(VERB_FILES[verb])
    with replaced_dir(out, owned=lambda name: name in own, last=last) as tmp:
        yield Path(tmp)


def swappable_out(out: object) -> Path:
    """``--out`` checked as :func:`omnictrl.validation.output_dir` does, and refused when it is the
    working folder or holds it: a verb's results are swapped in whole (:func:`published`), and
    such a folder cannot be replaced, so a kill while writing in place would lose the earlier run."""
    from ..fileio import holds_working_folder

    path = V.output_dir("--out", out)
    if holds_working_folder(path):
        raise ConfigError.field(
            "--out", str(out), "a folder that is not the working folder and does not hold it, e.g. --out out/results "
            "(the results are swapped in whole when complete, which such a folder does not allow)"
        )
    return path


#: Parameters of the library named as the flags the command line reads them from.
FLAG_OF = {"phase_margin": "--phase-margin", "bandwidth": "--bandwidth", "dt": "--dt", "delay": "--delay"}


def with_flags(call: Callable, flags: dict[str, str]):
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


def pi_gains(robot, bandwidth: float, phase_margin: float, **kw):
    """:func:`omnictrl.tuning.design_pi`, its refusals naming the command line's flags."""
    from ..tuning import design_pi

    return with_flags(lambda: design_pi(robot, bandwidth, phase_margin, **kw), FLAG_OF)


def checked(check: Callable, convert: Callable = float, **kw):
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


#: argparse types of the common checked values: > 0, > 0 or inf, >= 0, finite, a mismatch factor
#: (> -1), a seed (an integer in [0, 2**32 - 1]), a phase margin (deg, in (0, 90)).
POSITIVE = checked(V.positive)
POSITIVE_OR_INF = checked(V.positive, allow_inf=True)
NONNEGATIVE = checked(V.nonnegative)
FINITE = checked(V.finite)
FACTOR = checked(_above_minus_one)
SEED = checked(V.seed, int)
PHASE_MARGIN = checked(V.in_range, lo=0.0, hi=90.0, lo_open=True, hi_open=True, unit="deg")


def _waypoints(text: str) -> list[list[float]]:
    rows = [comma_floats(3)(row) for row in text.split(";") if row.strip()]
    if len(rows) < 2:
        raise argparse.ArgumentTypeError("expected at least two waypoints 'X,Y,phi;X,Y,phi;...'")
    return rows


def add_reference_args(p: argparse.ArgumentParser, default: str = "lemniscate") -> None:
    """Add the ``reference`` option group (``--reference`` and each kind's settings) to ``p``."""
    g = p.add_argument_group("reference")
    g.add_argument("--reference", choices=REFERENCE_KINDS, default=default, help="desired motion")
    g.add_argument("--period", type=POSITIVE, default=20.0, help="circle/lemniscate period (s)")
    g.add_argument("--amplitude", type=POSITIVE, default=1.0, help="lemniscate half-width (m)")
    g.add_argument("--radius", type=POSITIVE, default=1.0, help="circle radius (m)")
    g.add_argument("--center", type=comma_floats(2), default=[0.0, 0.0], help="circle/lemniscate centre X,Y (m)")
    g.add_argument("--phase", type=FINITE, default=0.0, help="circle start angle (rad)")
    g.add_argument("--clockwise", action="store_true", help="circle: travel clockwise")
    g.add_argument("--phi0", type=FINITE, default=None, help="heading at t = 0 (rad); default: 0, for case 3 (its initial heading) pi/4")
    g.add_argument("--spin", type=FINITE, default=0.0, help="circle/lemniscate heading rate (rad/s)")
    g.add_argument("--start", type=comma_floats(3), default=[0.0, 0.0, 0.0], help="line/point start pose X,Y,phi")
    g.add_argument("--goal", type=comma_floats(3), default=[2.0, 1.0, 1.57], help="line/point goal pose X,Y,phi")
    g.add_argument("--duration", type=POSITIVE, default=5.0, help="line/point duration (s)")
    g.add_argument("--profile", choices=("quintic", "trapezoid"), default="quintic", help="line timing law")
    g.add_argument("--accel-fraction", type=checked(V.in_range, lo=0.0, hi=0.5, lo_open=True), default=0.25, help="trapezoid: share of the time accelerating")
    g.add_argument("--waypoints", type=_waypoints, default=None, help="spline: 'X,Y,phi;X,Y,phi;...'")
    g.add_argument("--times", type=comma_floats(None), default=None, help="spline: waypoint times t0,t1,... (s)")


def reference_from_args(args: argparse.Namespace, robot: OmniRobot):
    """The reference the command-line arguments describe."""
    from .. import references as R
    from ..cases import paper_case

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


class Progress:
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
