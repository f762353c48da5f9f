"""The ``omnictrl`` command line: a thin argparse layer over the public API.

:func:`main` runs it (the ``omnictrl`` console script, ``python -m omnictrl``) and
:func:`build_parser` builds its parser (:mod:`omnictrl.cli.app`). Each verb lives in the
module of its group, with its ``add_..._command(sub)`` and ``cmd_...(args)``:
:mod:`~omnictrl.cli.simulation` (cases, inverse), :mod:`~omnictrl.cli.params`,
:mod:`~omnictrl.cli.planning` (plan), :mod:`~omnictrl.cli.closed_loop` (mpc, compare),
:mod:`~omnictrl.cli.tuning` (tune, sweep, montecarlo), :mod:`~omnictrl.cli.identification`
(excite, identify), :mod:`~omnictrl.cli.export`, :mod:`~omnictrl.cli.cache`,
:mod:`~omnictrl.cli.animate`, :mod:`~omnictrl.cli.demo` and :mod:`~omnictrl.cli.realtime`
(serve-plant, run); the helpers they share are in :mod:`omnictrl.cli._common`.
"""

# Imports inside the command functions are deliberate: matplotlib (plotting, animation),
# python-control (tuning), the sweep machinery and dask load only for the verb that needs
# them, so ``omnictrl --help``, ``params`` and ``cache`` start without them.

from __future__ import annotations

from ._common import REFERENCE_KINDS
from .animate import cmd_animate
from .app import build_parser, log, main
from .cache import cmd_cache
from .closed_loop import DEFAULT_SENSORS, ENCODER_MODELS, ESTIMATORS, cmd_compare, cmd_mpc
from .demo import cmd_demo
from .identification import EXCITE_LOG_NOISE, cmd_excite, cmd_identify
from .params import cmd_params
from .planning import cmd_plan
from .realtime import add_run_command, add_serve_plant_command
from .simulation import cmd_cases, cmd_inverse
from .tuning import cmd_montecarlo, cmd_sweep, cmd_tune

__all__ = [
    "DEFAULT_SENSORS",
    "ENCODER_MODELS",
    "ESTIMATORS",
    "EXCITE_LOG_NOISE",
    "REFERENCE_KINDS",
    "add_run_command",
    "add_serve_plant_command",
    "build_parser",
    "cmd_animate",
    "cmd_cache",
    "cmd_cases",
    "cmd_compare",
    "cmd_demo",
    "cmd_excite",
    "cmd_identify",
    "cmd_inverse",
    "cmd_montecarlo",
    "cmd_mpc",
    "cmd_params",
    "cmd_plan",
    "cmd_sweep",
    "cmd_tune",
    "log",
    "main",
]
