"""What a plan must achieve: :class:`PlanProblem` and its parts (no solver details here)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from .. import validation as V
from ..errors import ConfigError
from ..params import Limits

__all__ = ["Objective", "Obstacle", "Waypoint", "PlanProblem", "DEFAULT_COPPER_LOSS", "MAX_INTERVALS"]

#: Copper-loss coefficient (W per (N m)^2 at the wheel) of the default drive, for the electrical
#: energy objective: R / (k_t G)^2 with armature resistance R = 1.6 ohm, torque constant
#: k_t = 0.028 N m/A and gear ratio G = 16 (a 42 mm DC gear-motor; assumed like the defaults).
#: Most intervals a plan may have: the NLP grows linearly with N and N = 500 already takes ~10 s
#: to solve on a 2-core machine; finer plans come from the verification's refinement.
MAX_INTERVALS = 2000
DEFAULT_COPPER_LOSS = 1.6 / (0.028 * 16) ** 2


class Objective(str, Enum):
    """What a plan minimises."""

    #: Final time T (free final time).
    TIME = "time"
    #: Electrical energy drawn by the motors, with a regenerative drive:
    #: integral of sum_i (tau_i thetadot_i + c tau_i^2) dt, mechanical power plus copper
    #: losses ``c tau^2`` (c = ``PlanProblem.copper_loss``).
    ENERGY = "energy"
    #: Integral of sum_i tau_i^2 dt (N^2 m^2 s).
    EFFORT = "effort"
    #: ``w_time T + w_energy E + w_effort effort`` with ``PlanProblem.weights``.
    MIX = "mix"


#: Step of the fine replay that verifies a plan (s): bounds the longest plan that fits in memory.
_REPLAY_DT = 1e-3


def _tuple(name: str, value: object) -> tuple:
    if isinstance(value, (str, bytes)):
        raise ConfigError.field(name, value, "a sequence")
    try:
        return tuple(value)  # type: ignore[arg-type]
    except TypeError:
        raise ConfigError.field(name, V.shown(value), "a sequence") from None


def _pose_or_state(name: str, value: object) -> tuple[float, ...]:
    allowed = "3 finite numbers [X, Y, phi] (at rest) or 6 (a full state)"
    a = V.vector(name, value, unit="[X, Y, phi] or [X, Y, phi, Xdot, Ydot, phidot]")
    if a.size not in (3, 6):
        raise ConfigError.field(name, a.tolist(), allowed)
    if a.size == 3:
        a = np.concatenate([a, np.zeros(3)])
    return tuple(float(v) for v in a)


@dataclass(frozen=True)
class Obstacle:
    """A circular obstacle: centre ``(x, y)`` (m) and ``radius`` (m)."""

    x: float
    y: float
    radius: float

    def __post_init__(self) -> None:
        for f in ("x", "y"):
            object.__setattr__(self, f, V.finite(f"Obstacle.{f}", getattr(self, f)))
        object.__setattr__(self, "radius", V.positive("Obstacle.radius", self.radius, unit="m"))


@dataclass(frozen=True)
class Waypoint:
    """Pass through ``(x, y)`` (and heading ``phi`` if given) at fraction ``at`` of the horizon.

    ``at`` in (0, 1) picks the node ``round(at * N)``: with a free final time the waypoint's
    time is free too, only its place in the sequence is fixed.
    """

    x: float
    y: float
    phi: float | None = None
    at: float = 0.5

    def __post_init__(self) -> None:
        for f in ("x", "y"):
            object.__setattr__(self, f, V.finite(f"Waypoint.{f}", getattr(self, f)))
        object.__setattr__(self, "at", V.in_range("Waypoint.at", self.at, 0.0, 1.0, lo_open=True, hi_open=True, unit="a fraction of the horizon"))
        if self.phi is not None:
            object.__setattr__(self, "phi", V.finite("Waypoint.phi", self.phi))


@dataclass(frozen=True)
class PlanProblem:
    """An offline planning problem: what to achieve, not how to solve it.

    Parameters
    ----------
    start, goal : sequence of 3 or 6 float
        Poses ``[X, Y, phi]`` (at rest) or full states. Rest to rest by default.
    objective : Objective or str
        ``"time"``, ``"energy"``, ``"effort"`` or ``"mix"``.
    T : float or None
        Fixed final time (s); ``None`` leaves it free (required for ``"time"``, and for
        ``"mix"`` with a time weight).
    N : int
        Number of intervals.
    T_bounds : (float, float)
        Bounds on a free final time (s).
    limits : Limits or None
        Torque and wheel-speed bounds; ``None`` takes the robot's.
    obstacles : sequence of Obstacle
        Circles to avoid by ``robot_radius + margin``.
    robot_radius : float or None
        Radius of the robot's footprint (m); ``None``: 1.2 times the largest wheel distance.
    margin : float
        Extra clearance (m) kept from every obstacle.
    waypoints : sequence of Waypoint
    fixed_heading : float or None
        Keep the heading at this value (rad) throughout; start and goal must agree.
    weights : dict
        ``{"time": w_T, "energy": w_E, "effort": w_U}`` for the ``"mix"`` objective.
    copper_loss : float
        ``c`` of the energy objective (W/(N m)^2), see :data:`DEFAULT_COPPER_LOSS`.
    """

    start: Sequence[float]
    goal: Sequence[float]
    objective: Objective | str = Objective.EFFORT
    T: float | None = None
    N: int = 50
    T_bounds: tuple[float, float] = (0.05, 120.0)
    limits: Limits | None = None
    obstacles: tuple[Obstacle, ...] = ()
    robot_radius: float | None = None
    margin: float = 0.05
    waypoints: tuple[Waypoint, ...] = ()
    fixed_heading: float | None = None
    weights: dict = field(default_factory=dict)
    copper_loss: float = DEFAULT_COPPER_LOSS

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _pose_or_state("PlanProblem.start", self.start))
        object.__setattr__(self, "goal", _pose_or_state("PlanProblem.goal", self.goal))
        obj = V.choice("PlanProblem.objective", self.objective, Objective)
        object.__setattr__(self, "objective", obj)
        object.__setattr__(self, "N", V.integer("PlanProblem.N", self.N, minimum=2, maximum=MAX_INTERVALS))
        if self.T is not None:
            T = V.positive("PlanProblem.T", self.T, unit="s, or None for a free final time")
            V.sample_count("PlanProblem.T (verified by a 1 ms replay)", T, _REPLAY_DT)
            object.__setattr__(self, "T", T)
        tb_allowed = "(T_min, T_max) with 0 < T_min < T_max < inf (s)"
        try:
            lo, hi = self.T_bounds
        except (TypeError, ValueError):
            raise ConfigError.field("PlanProblem.T_bounds", V.shown(self.T_bounds), tb_allowed) from None
        lo, hi = V.positive("PlanProblem.T_bounds[0]", lo, unit="s"), V.positive("PlanProblem.T_bounds[1]", hi, unit="s")
        if not lo < hi:
            raise ConfigError.field("PlanProblem.T_bounds", (lo, hi), tb_allowed)
        V.sample_count("PlanProblem.T_bounds[1] (verified by a 1 ms replay)", hi, _REPLAY_DT)
        object.__setattr__(self, "T_bounds", (lo, hi))
        if not isinstance(self.weights, Mapping):
            raise ConfigError.field("PlanProblem.weights", V.shown(self.weights), "a dict {name: weight}")
        w = dict(self.weights)
        bad = set(w) - {"time", "energy", "effort"}
        if bad:
            raise ConfigError.field("PlanProblem.weights", sorted(map(str, bad)), "keys among ['effort', 'energy', 'time']")
        w = {k: V.nonnegative(f"PlanProblem.weights[{k!r}]", v) for k, v in w.items()}
        if obj is Objective.MIX and not any(v > 0 for v in w.values()):
            raise ConfigError.field("PlanProblem.weights", w, "at least one positive weight for objective 'mix'")
        object.__setattr__(self, "weights", w)
        if self.uses_time and self.T is not None:
            raise ConfigError.field("PlanProblem.T", self.T, "None (free final time) when the objective weighs time")
        if self.limits is not None and not isinstance(self.limits, Limits):
            raise ConfigError.field("PlanProblem.limits", self.limits, "a Limits or None")
        obs = _tuple("PlanProblem.obstacles", self.obstacles)
        for i, o in enumerate(obs):
            if not isinstance(o, Obstacle):
                raise ConfigError.field(f"PlanProblem.obstacles[{i}]", o, "an Obstacle")
        object.__setattr__(self, "obstacles", obs)
        wps = _tuple("PlanProblem.waypoints", self.waypoints)
        for i, wp in enumerate(wps):
            if not isinstance(wp, Waypoint):
                raise ConfigError.field(f"PlanProblem.waypoints[{i}]", wp, "a Waypoint")
        object.__setattr__(self, "waypoints", wps)
        if self.robot_radius is not None:
            object.__setattr__(self, "robot_radius", V.nonnegative("PlanProblem.robot_radius", self.robot_radius, unit="m, or None"))
        object.__setattr__(self, "margin", V.nonnegative("PlanProblem.margin", self.margin, unit="m"))
        object.__setattr__(self, "copper_loss", V.nonnegative("PlanProblem.copper_loss", self.copper_loss, unit="W/(N m)^2"))
        if self.fixed_heading is not None:
            fh = V.finite("PlanProblem.fixed_heading", self.fixed_heading)
            object.__setattr__(self, "fixed_heading", fh)
            for nm, st in (("start", self.start), ("goal", self.goal)):
                if abs(st[2] - fh) > 1e-12 or abs(st[5]) > 0:
                    raise ConfigError.field(
                        f"PlanProblem.{nm}", st[:3], f"heading {fh} and no yaw rate, to agree with fixed_heading"
                    )

    @property
    def uses_time(self) -> bool:
        """The objective includes the final time (so T must be free)."""
        return self.objective is Objective.TIME or (self.objective is Objective.MIX and self.weights.get("time", 0.0) > 0)

    @property
    def free_time(self) -> bool:
        """The final time is a decision variable."""
        return self.T is None

    def waypoint_nodes(self) -> list[int]:
        """Node index of each waypoint."""
        return [min(max(int(round(wp.at * self.N)), 1), self.N - 1) for wp in self.waypoints]
