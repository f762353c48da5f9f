"""Figures. Every function returns ``(fig, axes)`` and never calls ``plt.show()``.

Figures are built with :class:`matplotlib.figure.Figure` directly, not through pyplot, so they
work on headless machines and leave no global state behind; save them with ``fig.savefig``.

Every figure keeps the same rules (``tests/test_figures.py`` checks them on matplotlib's own
layout): each axis is labelled with its quantity and one unit in brackets (``[-]`` for a
ratio), limits are drawn and labelled with their value, legends sit outside the data and
next to their panels, no legend or text covers the data, no text overlaps another or leaves
the figure at the default size, no line breaks between a number and its unit, and the title
or its second line says under which conditions the run was made. The data the user came to
see sets the scales: a held or stale sample, a start-up 3-sigma bound, a reference line far
beyond the data is clipped or marked on the edge, and the legend says so. Signals that
coincide on every wheel are drawn once ("all 3 wheels"), and torques held over a sample are
drawn as stairs up to the end.

The figures live in one module per subject: :mod:`.trajectory` (paths, poses, the paper's
cases), :mod:`.wheels` (torques and wheel speeds against their limits), :mod:`.inverse`,
:mod:`.planning`, :mod:`.closedloop`, :mod:`.comparison`, :mod:`.tuning`, :mod:`.sweep`,
:mod:`.estimation`, :mod:`.family` and :mod:`.drives` (the torque-speed plane of a motor), each importable from here; the house style they share
(fonts, wrapped titles, legends outside the data) is :mod:`.style`. The figures of identification
(:mod:`.identification`) and of real-time runs (:mod:`.realtime`) are importable from
:mod:`omnictrl.identification.plots` and :mod:`omnictrl.realtime`.
"""

from __future__ import annotations

from ..animation import animate
from ..geometry import footprint_radius
from .closedloop import plot_closed_loop, run_conditions
from .comparison import plot_comparison
from .drives import plot_torque_speed
from .estimation import plot_estimation
from .family import plot_family_spread
from .inverse import plot_feasibility, plot_replay
from .obstacles import plot_obstacle_run
from .planning import plot_plan
from .style import POSE_FONT, SMALL, TITLE_CHARS  # noqa: F401  (the style's constants, importable from here as before)
from .sweep import plot_monte_carlo, plot_sweep
from .trajectory import draw_robot, plot_case, plot_path, plot_states, plot_xy, plot_xy_time
from .tuning import plot_loop_bode, plot_step_comparison
from .wheels import annotate_limit_check, draw_limit, draw_wheel_signals, plot_wheel_signals, plot_wheels

__all__ = [
    "animate",
    "footprint_radius",
    "draw_robot",
    "draw_limit",
    "plot_estimation",
    "plot_torque_speed",
    "plot_obstacle_run",
    "plot_family_spread",
    "annotate_limit_check",
    "plot_path",
    "plot_xy",
    "plot_states",
    "plot_xy_time",
    "plot_case",
    "plot_wheels",
    "plot_wheel_signals",
    "plot_feasibility",
    "plot_replay",
    "plot_plan",
    "plot_closed_loop",
    "plot_loop_bode",
    "plot_step_comparison",
    "plot_sweep",
    "plot_monte_carlo",
    "plot_comparison",
    "draw_wheel_signals",
    "run_conditions",
]
