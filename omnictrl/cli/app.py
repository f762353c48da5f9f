"""The ``omnictrl`` command: its argument parser, :func:`main`, and how errors are reported
(one line on stderr, exit status 2 for a user error)."""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import re
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

from .. import __version__
from ..errors import OmniCtrlError
from .animate import add_animate_command
from .cache import add_cache_command
from .closed_loop import add_compare_command, add_mpc_command
from .demo import add_demo_command
from .export import add_export_command
from .identification import add_excite_command, add_identify_command
from .params import add_params_command
from .planning import add_plan_command
from .realtime import add_run_command, add_serve_plant_command
from .simulation import add_cases_command, add_inverse_command
from .tuning import add_montecarlo_command, add_sweep_command, add_tune_command

log = logging.getLogger("omnictrl.cli")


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
        add_cases_command,
        add_inverse_command,
        add_plan_command,
        add_mpc_command,
        add_tune_command,
        add_sweep_command,
        add_montecarlo_command,
        add_compare_command,
        add_params_command,
        add_excite_command,
        add_identify_command,
        add_export_command,
        add_cache_command,
        add_animate_command,
        add_demo_command,
        add_serve_plant_command,
        add_run_command,
    ):
        add_command(sub)
    # The demo runs the other verbs as a user would, through this module's entry point.
    sub.choices["demo"].set_defaults(run_verb=main, parse_verb=lambda argv: build_parser().parse_args(argv))
    return ap


class _StderrHandler(logging.StreamHandler):
    """A handler writing to ``sys.stderr`` as it is when a record comes, not as it was when the
    handler was made: a program that runs :func:`main` in-process and swaps ``sys.stderr``
    later (a test's capture, then closed) must not get "I/O operation on closed file"."""

    @property
    def stream(self):  # type: ignore[override]
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:  # StreamHandler.__init__ sets it: the property wins
        pass


def _show_progress() -> None:
    """Builds and other long steps report on stderr without -v (logger omnictrl.progress)."""
    lg = logging.getLogger("omnictrl.progress")
    if not any(getattr(h, "_omnictrl", False) for h in lg.handlers):
        h = _StderrHandler()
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
