"""A seeded family of contact plants, for robustness work on physics the project did not tune on.

A controller and an estimator tested on one plant are tested on that plant's kindness: the
rigid model is exact for them, and one MuJoCo build has one floor, one roller design and no
payload. :class:`PlantFamily` draws :class:`~omnictrl.plants.MujocoPlant` variants over the
ranges a real base spans (:class:`FamilyRanges`), each reproducible from its seed and each with
its own :meth:`~omnictrl.plants.MujocoPlant.lumped_params`. The controllers and estimators are
meant to be given the *nominal* model (``family.nominal``), not the instance's.

Why these ranges (defaults of :class:`FamilyRanges`):

- *Rollers*: 4-8 per row, one or two rows, spheroid or sphere profile: the omni-wheels on sale
  range from two staggered rows of 5-8 barrel rollers to single-row wheels. A design whose rim
  is further than ``max_rim_error`` (0.6 mm) from round is drawn again: a single row of 6 sphere
  rollers rolls on a hexagon with 2 mm of ripple, and lifting the axle over a roller takes more
  torque than the drive has (the robot does not move at all: seen on such draws), which is no
  robot anyone builds.
- *Floor friction* 0.3-1.2: polished concrete or a dusty floor under rubber rollers (~0.3-0.5)
  to clean rubber on a rough floor (~1).
- *Contact stiffness and damping*: MuJoCo's ``solref`` time constant over a decade
  (4-40 ms: hard polyurethane to soft rubber rollers on carpet), damping ratio 0.5-2, and the
  ``solimp`` width over a decade (0.5-5 mm).
- *Roller mass* 2-10 g and *spin damping* 0-2e-5 N m s/rad (worn or dirty roller bearings).
- *Payload* +-30 % of the mass, its centre up to 3 cm off the middle (a box carried off centre);
  Iz scales with the mass.
- *Wheel radius* +-2 % (tread wear, tyre compression), the same on every wheel.
- *Floor tilt* up to 2 deg (a ramp for wheelchairs is 4.8 deg at most; 2 deg is a floor that is
  visibly not level) towards a random direction.
- *Torque delay* 0-10 ms (a drive's current loop and bus latency, in whole milliseconds, MuJoCo's
  step) and a *dead band* of 0-5 % of ``tau_max`` (a drive's static friction and its current
  sensing offset): see :class:`ActuatorEffects`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass, field

import numpy as np

from .. import validation as V
from ..errors import ConfigError
from ..model import OmniRobot
from ..params import Limits, RobotParams

__all__ = ["ActuatorEffects", "FamilyMember", "FamilyRanges", "PlantFamily"]


def _interval(name: str, value: object, lo: float, hi: float, unit: str) -> tuple[float, float]:
    """A (low, high) pair within [lo, hi] with low <= high, or a one-line ConfigError."""
    try:
        if not isinstance(value, (tuple, list, np.ndarray)) or any(isinstance(v, (bool, str, bytes)) for v in value):
            raise TypeError
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError.field(name, V.shown(value), f"a (low, high) pair of numbers ({unit}) within [{lo:g}, {hi:g}]") from None
    if not (math.isfinite(a) and math.isfinite(b) and lo <= a <= b <= hi):
        raise ConfigError.field(name, V.shown(value), f"a (low, high) pair with {lo:g} <= low <= high <= {hi:g} ({unit})")
    return a, b


@dataclass(frozen=True)
class FamilyRanges:
    """The ranges a :class:`PlantFamily` draws its members from (uniformly; the contact time
    constant and the ``solimp`` width log-uniformly). Why each range: see :mod:`omnictrl.plants.family`.

    Parameters
    ----------
    rollers : (int, int)
        Rollers per row, inclusive.
    rows : tuple of int
        Row counts to choose from (1, 2).
    roller_shapes : tuple of str
        Profiles to choose from (``"ellipsoid"``, ``"sphere"``).
    max_rim_error : float
        Largest distance of the rim's envelope from round (m): a roller design beyond it is
        drawn again (at most 100 times).
    contact_friction : (float, float)
        Floor friction coefficient.
    solref_time : (float, float)
        Contact time constant (s), log-uniform; at least twice the MuJoCo step.
    solref_damping : (float, float)
        Contact damping ratio.
    solimp_width : (float, float)
        Width of the contact impedance transition (m), log-uniform.
    roller_mass : (float, float)
        Mass of one roller (kg).
    roller_damping : (float, float)
        Roller spin damping (N m s/rad).
    payload : (float, float)
        Mass change as a fraction of the nominal mass (Iz scales alike).
    payload_offset : float
        Largest distance of the centre of mass from the middle (m), uniform over the disc.
    radius_error : float
        Largest relative wheel-radius error (all wheels alike).
    floor_tilt : float
        Largest floor slope (rad), towards a uniform direction.
    torque_delay : (float, float)
        Torque delay (s), drawn in whole milliseconds.
    dead_band : (float, float)
        Drive dead band as a fraction of ``tau_max``.
    """

    rollers: tuple = (4, 8)
    rows: tuple = (1, 2)
    roller_shapes: tuple = ("ellipsoid", "sphere")
    max_rim_error: float = 0.6e-3
    contact_friction: tuple = (0.3, 1.2)
    solref_time: tuple = (0.004, 0.04)
    solref_damping: tuple = (0.5, 2.0)
    solimp_width: tuple = (0.0005, 0.005)
    roller_mass: tuple = (0.002, 0.01)
    roller_damping: tuple = (0.0, 2e-5)
    payload: tuple = (-0.3, 0.3)
    payload_offset: float = 0.03
    radius_error: float = 0.02
    floor_tilt: float = math.radians(2.0)
    torque_delay: tuple = (0.0, 0.010)
    dead_band: tuple = (0.0, 0.05)

    def __post_init__(self) -> None:
        lo, hi = _interval("FamilyRanges.rollers", self.rollers, 3, 64, "rollers per row")
        if lo != int(lo) or hi != int(hi):
            raise ConfigError.field("FamilyRanges.rollers", V.shown(self.rollers), "a (low, high) pair of whole numbers of rollers within [3, 64]")
        object.__setattr__(self, "rollers", (int(lo), int(hi)))
        rows = tuple(self.rows) if isinstance(self.rows, (tuple, list)) else None
        if not rows or any(isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r not in (1, 2) for r in rows):
            raise ConfigError.field("FamilyRanges.rows", V.shown(self.rows), "a non-empty tuple of row counts among 1 and 2")
        object.__setattr__(self, "rows", rows)
        shapes = tuple(self.roller_shapes) if isinstance(self.roller_shapes, (tuple, list)) else None
        if not shapes or any(s not in ("ellipsoid", "sphere") for s in shapes):
            raise ConfigError.field("FamilyRanges.roller_shapes", V.shown(self.roller_shapes), "a non-empty tuple among 'ellipsoid' and 'sphere'")
        object.__setattr__(self, "roller_shapes", shapes)
        for name, lo, hi, unit in (
            ("contact_friction", 0.05, 5.0, "friction coefficient"),
            ("solref_time", 0.002, 1.0, "s"),
            ("solref_damping", 0.1, 10.0, "damping ratio"),
            ("solimp_width", 1e-5, 0.05, "m"),
            ("roller_mass", 1e-4, 0.05, "kg"),
            ("roller_damping", 0.0, 1e-2, "N m s/rad"),
            ("payload", -0.6, 2.0, "fraction of the mass"),
            ("torque_delay", 0.0, 0.1, "s"),
            ("dead_band", 0.0, 0.5, "fraction of tau_max"),
        ):
            object.__setattr__(self, name, _interval(f"FamilyRanges.{name}", getattr(self, name), lo, hi, unit))
        object.__setattr__(self, "max_rim_error", V.in_range("FamilyRanges.max_rim_error", self.max_rim_error, 0.0, 0.02, lo_open=True, unit="m"))
        object.__setattr__(self, "payload_offset", V.in_range("FamilyRanges.payload_offset", self.payload_offset, 0.0, 0.1, unit="m"))
        object.__setattr__(self, "radius_error", V.in_range("FamilyRanges.radius_error", self.radius_error, 0.0, 0.2, unit="relative"))
        object.__setattr__(self, "floor_tilt", V.in_range("FamilyRanges.floor_tilt", self.floor_tilt, 0.0, 0.3, unit="rad"))
        lo_ms, hi_ms = math.ceil(self.torque_delay[0] * 1e3 - 1e-9), math.floor(self.torque_delay[1] * 1e3 + 1e-9)
        if hi_ms < lo_ms:
            raise ConfigError.field("FamilyRanges.torque_delay", V.shown(self.torque_delay),
                                    "a (low, high) range in s that contains a whole number of milliseconds (delays are drawn in whole ms)")

    @classmethod
    def nominal(cls) -> FamilyRanges:
        """Ranges of width zero at the default MujocoPlant (2 x 6 spheroids, friction 1, no
        payload, tilt, delay or dead band): every member is the nominal build."""
        return cls(rollers=(6, 6), rows=(2,), roller_shapes=("ellipsoid",), max_rim_error=0.02, contact_friction=(1.0, 1.0), solref_time=(0.005, 0.005),
                   solref_damping=(1.0, 1.0), solimp_width=(0.001, 0.001), roller_mass=(0.005, 0.005), roller_damping=(0.0, 0.0),
                   payload=(0.0, 0.0), payload_offset=0.0, radius_error=0.0, floor_tilt=0.0, torque_delay=(0.0, 0.0), dead_band=(0.0, 0.0))


def _rim_error(p: RobotParams, shape: str, rollers: int, rows: int) -> float:
    """The rim's largest distance from round (m) of a MujocoPlant roller design (no MuJoCo needed)."""
    from .wheel_design import RollerShape, design_geometry

    b = p.r / 4.0
    geo, _ = design_geometry(p, RollerShape(shape), rollers, rows, b, 2.0 * b, 0.2, 0.005)
    return geo.rim_error


@dataclass(frozen=True)
class FamilyMember:
    """What one member of a :class:`PlantFamily` was drawn as (plain data, JSON-ready).

    Attributes
    ----------
    seed : int
    rollers, rows : int
    roller_shape : str
    contact_friction : float
    solref : (float, float)
        Time constant (s), damping ratio.
    solimp_width : float
        m.
    roller_mass : float
        kg.
    roller_damping : float
        N m s/rad.
    payload : float
        Mass change, fraction of the nominal mass.
    com_offset : (float, float)
        Centre of mass from the middle (m, body frame).
    radius_error : float
        Relative wheel-radius error.
    floor_tilt, tilt_direction : float
        rad.
    torque_delay : float
        s.
    dead_band : float
        N m.
    """

    seed: int
    rollers: int
    rows: int
    roller_shape: str
    contact_friction: float
    solref: tuple
    solimp_width: float
    roller_mass: float
    roller_damping: float
    payload: float
    com_offset: tuple
    radius_error: float
    floor_tilt: float
    tilt_direction: float
    torque_delay: float
    dead_band: float

    def to_dict(self) -> dict:
        """The draw as plain data (lists for the pairs)."""
        d = asdict(self)
        d["solref"], d["com_offset"] = list(self.solref), list(self.com_offset)
        return d

    def describe(self) -> str:
        """One line: the draw's most telling values."""
        return (
            f"member {self.seed}: {self.rows} x {self.rollers} {self.roller_shape} rollers, floor mu {self.contact_friction:.2f}, "
            f"solref {self.solref[0] * 1e3:.1f} ms/{self.solref[1]:.2f}, payload {self.payload * 100:+.0f} % at "
            f"{math.hypot(*self.com_offset) * 1e3:.0f} mm, r {self.radius_error * 100:+.1f} %, tilt {math.degrees(self.floor_tilt):.1f} deg, "
            f"delay {self.torque_delay * 1e3:.0f} ms, dead band {self.dead_band:.3f} N m"
        )


class ActuatorEffects:
    """A plant behind real drives: a torque delay and a dead band (a :class:`~omnictrl.plants.Plant`).

    The torque the wrapped plant receives is the command of ``delay`` seconds ago, through a
    dead band: ``sign(u) max(|u| - dead_band, 0)`` (a drive's static friction and current
    offset eat the first ``dead_band`` N m of every command). Steps are split where a delayed
    command takes effect, so the delay is exact on any step length.

    Parameters
    ----------
    plant : Plant
        What the torques act on (all its other members are passed through).
    delay : float
        Seconds (>= 0; default 0).
    dead_band : float
        N m (>= 0; default 0).
    """

    def __init__(self, plant: object, *, delay: float = 0.0, dead_band: float = 0.0) -> None:
        from .base import as_plant

        self.plant = as_plant(plant)
        self.delay = V.in_range("delay", delay, 0.0, 1.0, unit="s")
        self.dead_band = V.nonnegative("dead_band", dead_band, unit="N m")
        self.nu: int = self.plant.nu
        self.limits: Limits = self.plant.limits
        self._queue: deque = deque()
        self._u = np.zeros(self.nu)

    def __repr__(self) -> str:
        return f"ActuatorEffects({self.plant!r}, delay={self.delay:g} s, dead_band={self.dead_band:g} N m)"

    def _band(self, u: np.ndarray) -> np.ndarray:
        return np.sign(u) * np.maximum(np.abs(u) - self.dead_band, 0.0) if self.dead_band > 0.0 else u

    def reset(self, x0: object, t0: float = 0.0) -> None:
        """Reset the plant; the drives start with no torque in flight."""
        self.plant.reset(x0, t0)
        self._queue.clear()
        self._u = np.zeros(self.nu)

    def step(self, u: object, dt: float) -> None:
        """Command ``u`` (N m) now; step the plant ``dt`` seconds under what the drives deliver."""
        dt = V.positive("dt", dt, unit="s")
        cmd = self._band(V.vector("u", u, self.nu, unit="N m"))
        t = float(self.plant.t)
        if self.delay == 0.0:
            self._u = cmd
            self.plant.step(cmd, dt)
            return
        self._queue.append((t + self.delay, cmd))
        end = t + dt
        while True:
            nxt = self._queue[0][0] if self._queue else math.inf
            # A command due within a microsecond of the step's end (a whole number of steps of
            # delay, summed in floating point) takes effect at the next step.
            if nxt < end - 1e-9:
                if nxt > t + 1e-9:
                    self.plant.step(self._u, nxt - t)
                    t = nxt
                self._u = self._queue.popleft()[1]
                continue
            self.plant.step(self._u, end - t)
            return

    @property
    def applied(self) -> np.ndarray:
        """The torque the drives deliver now (N m, a copy)."""
        return self._u.copy()

    @property
    def t(self) -> float:
        return float(self.plant.t)

    @property
    def state(self) -> np.ndarray:
        return self.plant.state

    @property
    def wheel_angles(self) -> np.ndarray:
        return self.plant.wheel_angles

    @property
    def wheel_speeds(self) -> np.ndarray:
        return self.plant.wheel_speeds

    def lumped_params(self) -> RobotParams:
        """The wrapped plant's lumped rigid parameters (delay and dead band are not part of
        them): its own ``lumped_params()``, or a rigid plant's ``params``."""
        own = getattr(self.plant, "lumped_params", None)
        if callable(own):
            return own()
        p = getattr(getattr(self.plant, "robot", None), "params", getattr(self.plant, "params", None))
        if isinstance(p, RobotParams):
            return p
        raise ConfigError.field("plant", type(self.plant).__name__, "a plant with lumped_params() or params (MujocoPlant, RigidPlant)")


@dataclass(frozen=True)
class PlantFamily:
    """A seeded family of :class:`~omnictrl.plants.MujocoPlant` variants around a nominal robot.

    Parameters
    ----------
    nominal : RobotParams or OmniRobot
        The robot the controllers and estimators are given (default ``RobotParams()``).
    ranges : FamilyRanges
        What varies, and how far.
    seed : int
        The family's seed: member ``i`` is drawn from ``(seed, i)``, so a member does not
        depend on how many others are drawn.

    Examples
    --------
    >>> fam = oc.plants.PlantFamily(seed=0)                 # doctest: +SKIP
    >>> plant = fam.plant(3)            # member 3: a MujocoPlant behind ActuatorEffects
    >>> fam.member(3).describe()        # what it was drawn as
    >>> plant.lumped_params()           # its own rigid parameters (not given to the controller)
    """

    nominal: RobotParams = field(default_factory=RobotParams)
    ranges: FamilyRanges = field(default_factory=FamilyRanges)
    seed: int = 0

    def __post_init__(self) -> None:
        nom = self.nominal.params if isinstance(self.nominal, OmniRobot) else self.nominal
        if not isinstance(nom, RobotParams):
            raise ConfigError.field("PlantFamily.nominal", type(self.nominal).__name__, "a RobotParams or OmniRobot")
        object.__setattr__(self, "nominal", nom)
        if not isinstance(self.ranges, FamilyRanges):
            raise ConfigError.field("PlantFamily.ranges", type(self.ranges).__name__, "a FamilyRanges")
        object.__setattr__(self, "seed", V.integer("PlantFamily.seed", self.seed, minimum=0, maximum=2**32 - 1))
        if self.ranges.dead_band[1] > 0.0 and not math.isfinite(nom.limits.tau_max):
            raise ConfigError.field("PlantFamily.nominal.limits.tau_max", nom.limits.tau_max,
                                    "finite: the dead band is drawn as a fraction of it (or FamilyRanges(dead_band=(0, 0)))")

    def member(self, i: int) -> FamilyMember:
        """The draw of member ``i`` (a whole number >= 0)."""
        i = V.integer("i", i, minimum=0)
        rg = self.ranges
        # One uniform number per drawn quantity, always all of them: fixing one range (to study
        # one effect) leaves every other quantity of the member as it was.
        u = iter(np.random.default_rng([self.seed, i, 0]).uniform(size=16))

        def uni(pair):
            return float(pair[0] + (pair[1] - pair[0]) * next(u))

        def loguni(pair):
            x = next(u)
            return float(math.exp(math.log(pair[0]) + (math.log(pair[1]) - math.log(pair[0])) * x)) if pair[1] > pair[0] else float(pair[0])

        design = np.random.default_rng([self.seed, i, 1])
        for _ in range(100):
            rollers = int(design.integers(rg.rollers[0], rg.rollers[1] + 1))
            rows = int(rg.rows[design.integers(len(rg.rows))])
            shape = str(rg.roller_shapes[design.integers(len(rg.roller_shapes))])
            if _rim_error(self.nominal, shape, rollers, rows) <= rg.max_rim_error:
                break
        else:
            raise ConfigError.field("FamilyRanges.max_rim_error", rg.max_rim_error,
                                    "a bound that some roller design in the ranges meets (none of 100 draws did)")
        mu = uni(rg.contact_friction)
        solref = (loguni(rg.solref_time), uni(rg.solref_damping))
        width = loguni(rg.solimp_width)
        roller_mass = uni(rg.roller_mass)
        roller_damping = uni(rg.roller_damping)
        payload = uni(rg.payload)
        rho, ang = rg.payload_offset * math.sqrt(next(u)), uni((-math.pi, math.pi))
        com = (rho * math.cos(ang), rho * math.sin(ang))
        rerr = uni((-rg.radius_error, rg.radius_error))
        tilt, tdir = uni((0.0, rg.floor_tilt)), uni((-math.pi, math.pi))
        lo_ms, hi_ms = math.ceil(rg.torque_delay[0] * 1e3 - 1e-9), math.floor(rg.torque_delay[1] * 1e3 + 1e-9)
        x = next(u)
        delay = min(lo_ms + int(x * (hi_ms - lo_ms + 1)), hi_ms) * 1e-3
        band = uni(rg.dead_band) * (self.nominal.limits.tau_max if math.isfinite(self.nominal.limits.tau_max) else 0.0)
        return FamilyMember(seed=i, rollers=rollers, rows=rows, roller_shape=shape, contact_friction=mu, solref=solref, solimp_width=width,
                            roller_mass=roller_mass, roller_damping=roller_damping, payload=payload, com_offset=com, radius_error=rerr,
                            floor_tilt=tilt, tilt_direction=tdir, torque_delay=delay, dead_band=band)

    def built_params(self, i: int) -> RobotParams:
        """The RobotParams member ``i``'s bodies are designed from (mass, Iz and r changed)."""
        d = self.member(i)
        p = self.nominal
        return p.replace(m=p.m * (1.0 + d.payload), Iz=p.Iz * (1.0 + d.payload), r=p.r * (1.0 + d.radius_error),
                         name=f"{p.name} (family {self.seed}, member {i})")

    def plant(self, i: int) -> ActuatorEffects:
        """Member ``i`` built: a :class:`~omnictrl.plants.MujocoPlant` behind its drives
        (:class:`ActuatorEffects`). Building takes a fraction of a second (the robot settles)."""
        from .mujoco import MujocoPlant

        d = self.member(i)
        # The contact impedance's width is what varies; MuJoCo's default dmin, dmax, midpoint, power.
        solimp = (0.9, 0.95, d.solimp_width, 0.5, 2.0)
        # Stiff contacts need a step of at most half the time constant (MuJoCo's rule).
        timestep = min(1e-3, 0.5 * d.solref[0])
        plant = MujocoPlant(self.built_params(i), rollers=d.rollers, rows=d.rows, roller_shape=d.roller_shape,
                            roller_radius=self.nominal.r / 4.0, roller_mass=d.roller_mass, contact_friction=d.contact_friction,
                            solref=d.solref, solimp=solimp, timestep=timestep, roller_damping=d.roller_damping,
                            com_offset=d.com_offset, floor_tilt=d.floor_tilt, tilt_direction=d.tilt_direction)
        return ActuatorEffects(plant, delay=d.torque_delay, dead_band=d.dead_band)

    def members(self, count: int) -> list[FamilyMember]:
        """The draws of members ``0 .. count - 1``."""
        count = V.integer("count", count, minimum=1)
        return [self.member(i) for i in range(count)]
