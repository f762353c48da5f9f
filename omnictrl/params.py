"""Robot parameters: frozen, validated dataclasses with a TOML round trip.

Units are SI throughout: kg, m, s, rad, N, N m. Angles are in radians.

The seed paper gives no legible numbers for m, Iz, L, r or J. The defaults below are our
assumption for a robot of this class, a Festo Robotino-like three-wheel base, and say where
each number comes from. Replace them with your robot's values (``RobotParams.from_toml``).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import validation as V
from .errors import ConfigError
from .fileio import write_text
from .geometry import matrix_rank, wheel_matrix
from .validation import finite as _finite
from .validation import positive as _positive

__all__ = ["Wheel", "Limits", "RobotParams", "symmetric_layout", "PAPER_LAYOUT", "COULOMB_EPS", "MAX_SLOPE"]

#: Speed scale of the smoothed Coulomb wheel friction ``c tanh(thetadot / COULOMB_EPS)``
#: (rad/s): the friction torque reaches 76 % of ``c`` at 0.05 rad/s, 96 % at 0.1 rad/s.
COULOMB_EPS = 0.05
#: Largest in-plane gravity acceleration of ``RobotParams.slope_x`` / ``slope_y`` (m/s^2): a
#: floor tilted 30 deg (g sin 30 deg = 4.9); no wheeled base drives on a steeper one.
MAX_SLOPE = 4.9


@dataclass(frozen=True)
class Wheel:
    """One omni-wheel, in the body frame {m}.

    Parameters
    ----------
    position : float
        Angle of the wheel's contact point about the centre, from x_m (rad).
    distance : float
        Distance of the contact point from the centre of mass (m), > 0.
    drive : float
        Direction in which the wheel drives (its rolling direction), from x_m (rad).
        A tangential wheel has ``drive = position + pi/2``.
    """

    position: float
    distance: float
    drive: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _finite("Wheel.position", self.position))
        object.__setattr__(self, "distance", _positive("Wheel.distance", self.distance))
        object.__setattr__(self, "drive", _finite("Wheel.drive", self.drive))


def symmetric_layout(n: int, distance: float, offset: float = 0.0) -> tuple[Wheel, ...]:
    """``n`` tangential wheels evenly spaced on a circle.

    Parameters
    ----------
    n : int
        Number of wheels, >= 3.
    distance : float
        Radius of the wheel circle (m).
    offset : float, optional
        Position angle of the first wheel (rad).
    """
    n = V.integer("n", n, minimum=3, maximum=1000)
    distance = _positive("distance", distance, unit="m")
    offset = _finite("offset", offset)
    out = []
    for k in range(int(n)):
        b = offset + 2.0 * math.pi * k / n
        out.append(Wheel(position=b, distance=distance, drive=b + math.pi / 2.0))
    return tuple(out)


#: Wheel distance of the defaults (m): Robotino-class base, L about 0.13 m (assumed).
_DEFAULT_L = 0.13
#: The paper's layout: wheel 2 on +x_m driving along +y_m, wheels 1 and 3 at -120 and +120 deg.
PAPER_LAYOUT: tuple[Wheel, ...] = symmetric_layout(3, _DEFAULT_L, offset=-2.0 * math.pi / 3.0)


@dataclass(frozen=True)
class Limits:
    """Actuator limits, the same for every wheel.

    Parameters
    ----------
    tau_max : float
        Wheel torque bound, ``|tau_i| <= tau_max`` (N m). Default 0.6 N m: a 42 mm DC
        gear-motor (about 3.8 N cm nominal) through a 16:1 gear.
    omega_max : float
        Wheel angular-speed bound, ``|thetadot_i| <= omega_max`` (rad/s). Default 25 rad/s:
        about 3800 rpm at the motor through the 16:1 gear, 1 m/s at the rim for r = 0.04 m.
        ``inf`` means no bound.
    traction : float
        Floor friction coefficient ``mu`` the controllers respect: no wheel is asked to push
        the floor harder than ``mu`` times its load, as a torque bound (see
        :mod:`omnictrl.traction`). Default ``inf``: no traction limit (the floor holds
        whatever the drives give). A TOML file without it reads as ``inf``.
    """

    tau_max: float = 0.6
    omega_max: float = 25.0
    traction: float = math.inf

    def __post_init__(self) -> None:
        object.__setattr__(self, "tau_max", _positive("Limits.tau_max", self.tau_max, allow_inf=True))
        object.__setattr__(
            self, "omega_max", _positive("Limits.omega_max", self.omega_max, allow_inf=True)
        )
        object.__setattr__(self, "traction", V.positive("Limits.traction", self.traction, allow_inf=True, unit="floor friction coefficient mu"))


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of an omnidirectional robot (see docs/model.rst).

    The defaults are the paper's three-wheel layout with numbers we assumed for a Festo
    Robotino-like base (the paper prints none legibly).

    Parameters
    ----------
    m : float
        Body mass, wheels included (kg). Default 11 kg (Robotino-class base).
    Iz : float
        Body yaw inertia about the centre of mass (kg m^2). Default 0.2 kg m^2: a uniform disc
        of 11 kg and radius 0.19 m gives 0.2.
    r : float
        Wheel radius (m). Default 0.04 m (80 mm omni-wheels).
    J : float
        Inertia of one wheel and its drive train about the wheel axle, reflected to the wheel
        (kg m^2). Default 3.2e-3 kg m^2: rotor inertia about 1.2e-5 kg m^2 times the 16^2 gear
        ratio squared, plus about 1.6e-4 kg m^2 for the wheel itself.
    wheels : tuple of Wheel
        The layout, in the robot's wheel order. Default: the paper's (``PAPER_LAYOUT``).
    limits : Limits
        Torque and wheel-speed bounds.
    friction : float
        Viscous wheel friction ``b`` (N m s/rad): friction torque ``-b thetadot_i`` at each
        wheel. Default 0, as in the paper.
    coulomb : float
        Coulomb wheel friction ``c`` (N m): friction torque ``-c tanh(thetadot_i / eps)`` at
        each wheel, a smoothed ``-c sign(thetadot_i)`` with ``eps = COULOMB_EPS`` (0.05 rad/s).
        Default 0 (none). A TOML file without it reads as 0.
    yaw_damping : float
        Viscous yaw damping ``d`` of the body (N m s/rad): a torque ``-d omega`` on the body's
        yaw, not through the wheels (the scrub of omni-wheel rollers when the robot turns: two
        staggered roller rows put the contact alternately at ``L +- s/2``, so turning makes the
        wheels slip at each roller change). Default 0 (none). A TOML file without it reads as 0.
    name : str
        A label for reports.
    """

    m: float = 11.0
    Iz: float = 0.2
    r: float = 0.04
    J: float = 3.2e-3
    wheels: tuple[Wheel, ...] = PAPER_LAYOUT
    limits: Limits = field(default_factory=Limits)
    friction: float = 0.0
    coulomb: float = 0.0
    yaw_damping: float = 0.0
    name: str = "paper-3w (Robotino-like numbers, assumed)"
    slope_x: float = 0.0
    slope_y: float = 0.0

    def __post_init__(self) -> None:
        for f in ("m", "Iz", "r"):
            object.__setattr__(self, f, _positive(f"RobotParams.{f}", getattr(self, f)))
        object.__setattr__(self, "J", V.nonnegative("RobotParams.J", self.J, unit="kg m^2; 0 neglects wheel inertia"))
        object.__setattr__(self, "friction", V.nonnegative("RobotParams.friction", self.friction, unit="N m s/rad"))
        object.__setattr__(self, "coulomb", V.nonnegative("RobotParams.coulomb", self.coulomb, unit="N m"))
        object.__setattr__(self, "yaw_damping", V.nonnegative("RobotParams.yaw_damping", self.yaw_damping, unit="N m s/rad"))
        for f in ("slope_x", "slope_y"):
            v = V.real(f"RobotParams.{f}", getattr(self, f), f"a finite number (m/s^2) within +-{MAX_SLOPE:g} (g sin(tilt): 9.81 is a wall)")
            if not (math.isfinite(v) and abs(v) <= MAX_SLOPE):
                raise ConfigError.field(f"RobotParams.{f}", V.shown(getattr(self, f)), f"a finite number (m/s^2) within +-{MAX_SLOPE:g} (g sin(tilt))")
            object.__setattr__(self, f, v)
        try:
            if isinstance(self.wheels, (str, bytes, Mapping)):
                raise TypeError
            wheels = tuple(self.wheels)
        except TypeError:
            raise ConfigError.field("RobotParams.wheels", self.wheels, "a sequence of Wheel") from None
        if len(wheels) < 3:
            raise ConfigError.field(
                "RobotParams.wheels", f"{len(wheels)} wheels", "at least 3 wheels (holonomic base)"
            )
        for i, w in enumerate(wheels):
            if not isinstance(w, Wheel):
                raise ConfigError.field(f"RobotParams.wheels[{i}]", w, "a Wheel")
        object.__setattr__(self, "wheels", wheels)
        rank = matrix_rank(wheel_matrix(wheels))
        if rank < 3:
            raise ConfigError.field(
                "RobotParams.wheels",
                f"a layout whose matrix A has rank {rank}",
                "a layout with rank(A) = 3 (drive directions must span the plane and give torque)",
            )
        if not isinstance(self.limits, Limits):
            raise ConfigError.field("RobotParams.limits", V.shown(self.limits), "a Limits")
        V.text("RobotParams.name", self.name)

    # ------------------------------------------------------------------ presets
    @classmethod
    def four_wheel(cls, **changes: Any) -> RobotParams:
        """A four-wheel preset: tangential wheels at 45, 135, 225, 315 deg, L = 0.2 m.

        Mass 14 kg and Iz 0.35 kg m^2 for the larger square base (assumed, like the defaults);
        same wheels and drives as the default robot. Keyword arguments override fields.
        """
        base = dict(
            m=14.0,
            Iz=0.35,
            wheels=symmetric_layout(4, 0.2, offset=math.pi / 4.0),
            name="4w (assumed numbers)",
        )
        base.update(changes)
        _known_fields(cls, base, "RobotParams.four_wheel")
        return cls(**base)

    # ------------------------------------------------------------------ helpers
    @property
    def n_wheels(self) -> int:
        """Number of wheels."""
        return len(self.wheels)

    @property
    def has_slope(self) -> bool:
        """Whether the floor is sloped (``slope_x`` or ``slope_y`` nonzero)."""
        return self.slope_x != 0.0 or self.slope_y != 0.0

    @property
    def A(self) -> np.ndarray:
        """The 3 x n layout matrix (see :mod:`omnictrl.geometry`)."""
        return wheel_matrix(self.wheels)

    def replace(self, **changes: Any) -> RobotParams:
        """A copy with some fields changed (validated again)."""
        _known_fields(type(self), changes, "RobotParams.replace")
        return dataclasses.replace(self, **changes)

    def scaled(
        self,
        *,
        mass: float = 1.0,
        Iz: float = 1.0,
        J: float = 1.0,
        friction: float | None = None,
        coulomb: float | None = None,
        yaw_damping: float | None = None,
    ) -> RobotParams:
        """A mismatched copy for robustness studies: m, Iz and J scaled, friction replaced.

        Parameters
        ----------
        mass, Iz, J : float
            Factors (> 0) on the body mass, yaw inertia and wheel inertia.
        friction : float, optional
            Viscous wheel friction of the copy (N m s/rad); unchanged when omitted.
        coulomb : float, optional
            Coulomb wheel friction of the copy (N m); unchanged when omitted.
        yaw_damping : float, optional
            Yaw damping of the copy (N m s/rad); unchanged when omitted.
        """
        mass, Iz, J = (_positive(nm, v, unit="a scale factor") for nm, v in (("mass", mass), ("Iz", Iz), ("J", J)))
        if friction is not None:
            friction = V.nonnegative("friction", friction, unit="N m s/rad")
        if coulomb is not None:
            coulomb = V.nonnegative("coulomb", coulomb, unit="N m")
        if yaw_damping is not None:
            yaw_damping = V.nonnegative("yaw_damping", yaw_damping, unit="N m s/rad")
        b = self.friction if friction is None else friction
        c = self.coulomb if coulomb is None else coulomb
        d = self.yaw_damping if yaw_damping is None else yaw_damping
        return self.replace(
            m=self.m * mass,
            Iz=self.Iz * Iz,
            J=self.J * J,
            friction=b,
            coulomb=c,
            yaw_damping=d,
            name=f"{self.name} (m x{mass:g}, Iz x{Iz:g}, J x{J:g}, b {b:g}" + (f", c {c:g}" if c else "") + (f", d {d:g})" if d else ")"),
        )

    # ------------------------------------------------------------------ TOML
    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (the TOML layout)."""
        return {
            "name": self.name,
            "m": self.m,
            "Iz": self.Iz,
            "r": self.r,
            "J": self.J,
            "friction": self.friction,
            "coulomb": self.coulomb,
            "yaw_damping": self.yaw_damping,
            **({"slope_x": self.slope_x, "slope_y": self.slope_y} if self.has_slope else {}),
            "limits": {"tau_max": self.limits.tau_max, "omega_max": self.limits.omega_max,
                       **({"traction": self.limits.traction} if math.isfinite(self.limits.traction) else {})},
            "wheels": [
                {"position": w.position, "distance": w.distance, "drive": w.drive}
                for w in self.wheels
            ],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, complete: bool = False, source: str = "") -> RobotParams:
        """Inverse of :meth:`to_dict`; unknown keys are a ConfigError.

        Parameters
        ----------
        data : mapping
            The :meth:`to_dict` layout; keys left out take the defaults unless ``complete``.
        complete : bool
            Require every key (as :meth:`from_toml` does: a file says everything), except the
            ones added later with a neutral default (``coulomb``, ``yaw_damping``, ``slope_x``,
            ``slope_y``: 0), so older files still read.
        source : str
            Prefix of the field names in messages (e.g. the file name).
        """
        pre = f"{source}: " if source else ""
        _table(f"{pre}robot parameters", data)
        known = ("name", "m", "Iz", "r", "J", "friction", "coulomb", "yaw_damping", "slope_x", "slope_y", "limits", "wheels")
        missing = [k for k in _keys(f"{pre}robot parameters", data, known) if k not in _OPTIONAL_KEYS]
        kw: dict[str, Any] = {k: data[k] for k in known if k in data and k not in ("limits", "wheels")}
        if "limits" in data:
            lim = data["limits"]
            _table(f"{pre}limits", lim)
            missing += [f"limits.{k}" for k in _keys(f"{pre}limits", lim, ("tau_max", "omega_max", "traction")) if k != "traction"]
            kw["limits"] = Limits(**lim)
        if "wheels" in data:
            ws = data["wheels"]
            if isinstance(ws, (str, bytes, Mapping)) or not isinstance(ws, (list, tuple)):
                raise ConfigError.field(f"{pre}wheels", V.shown(ws), "an array of tables [[wheels]] with position, distance, drive")
            wheels = []
            for i, w in enumerate(ws):
                _table(f"{pre}wheels[{i}]", w)
                absent = _keys(f"{pre}wheels[{i}]", w, ("position", "distance", "drive"))
                if absent:
                    raise ConfigError(f"{pre}wheels[{i}]: missing key(s) {absent}: must give position, distance and drive")
                wheels.append(Wheel(**w))
            kw["wheels"] = tuple(wheels)
        out = cls(**kw)
        if complete and missing:
            raise ConfigError(
                f"{pre}robot parameters: missing key(s) {missing}: must give all of {[k for k in known if k not in _OPTIONAL_KEYS]} "
                "with [limits] tau_max, omega_max (see `omnictrl params`)"
            )
        return out

    def to_toml(self, path: str | Path | None = None) -> str:
        """Write the parameters as TOML (exact float round trip) and return the text.

        Parameters
        ----------
        path : str or Path, optional
            Where to write; only returned when omitted.
        """
        d = self.to_dict()

        def num(v: float) -> str:
            if math.isinf(v):
                return "inf"
            return repr(float(v))

        lines = [
            "# omnictrl robot parameters (SI units, angles in rad)",
            f"name = {_toml_str(d['name'])}",
            f"m = {num(d['m'])}        # kg",
            f"Iz = {num(d['Iz'])}       # kg m^2",
            f"r = {num(d['r'])}        # m",
            f"J = {num(d['J'])}       # kg m^2, per wheel, reflected to the wheel",
            f"friction = {num(d['friction'])}  # N m s/rad, viscous, per wheel",
            f"coulomb = {num(d['coulomb'])}  # N m, Coulomb (c tanh(thetadot / {COULOMB_EPS:g} rad/s)), per wheel",
            f"yaw_damping = {num(d['yaw_damping'])}  # N m s/rad, viscous, on the body's yaw (roller scrub)",
            *([f"slope_x = {num(d['slope_x'])}  # m/s^2, the floor's slope: in-plane gravity along world X",
               f"slope_y = {num(d['slope_y'])}  # m/s^2, along world Y"] if "slope_x" in d else []),
            "",
            "[limits]",
            f"tau_max = {num(d['limits']['tau_max'])}    # N m",
            f"omega_max = {num(d['limits']['omega_max'])}  # rad/s",
        ]
        if "traction" in d["limits"]:
            lines.append(f"traction = {num(d['limits']['traction'])}  # floor friction coefficient mu the controllers respect")
        for w in d["wheels"]:
            lines += [
                "",
                "[[wheels]]",
                f"position = {num(w['position'])}  # rad",
                f"distance = {num(w['distance'])}  # m",
                f"drive = {num(w['drive'])}  # rad",
            ]
        text = "\n".join(lines) + "\n"
        if path is not None:
            # One line naming the path when it is a folder or cannot be made (a FileNotFoundError
            # or IsADirectoryError from deep inside the atomic write, before); a missing folder is made.
            write_text(V.output_file("path", path), text)
        return text

    @classmethod
    def from_toml(cls, path: str | Path) -> RobotParams:
        """Read parameters written by :meth:`to_toml` (or by hand in the same layout)."""
        text = V.input_file("params file", path, what="TOML file")
        p = Path(path)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"params file = {str(p)!r}: not valid TOML ({' '.join(str(exc).split())})") from None
        if not data:
            raise ConfigError.field(
                "params file", str(p), "a TOML file with the robot's parameters (it is empty or only comments; see `omnictrl params`)"
            )
        try:
            return cls.from_dict(data, complete=True, source=p.name)
        except ConfigError as exc:  # a value the parameters refuse: say which file holds it
            text = str(exc)
            raise ConfigError(text if str(p) in text or p.name in text else f"{p}: {text}") from None


#: Keys a complete parameter file may leave out (added after files were written without them).
_OPTIONAL_KEYS = ("coulomb", "yaw_damping", "slope_x", "slope_y")


def _table(name: str, value: Any) -> None:
    if not isinstance(value, Mapping):
        raise ConfigError.field(name, V.shown(value), "a table (mapping of keys to values)")


def _keys(name: str, data: Mapping[str, Any], known: tuple[str, ...]) -> list[str]:
    """Unknown keys are an error; returns the missing ones."""
    extra = sorted(map(str, set(data) - set(known)))
    if extra:
        raise ConfigError.field(f"{name}: unknown keys", extra, f"among {sorted(known)}")
    return [k for k in known if k not in data]


def _known_fields(cls: type, changes: Mapping[str, Any], where: str) -> None:
    names = [f.name for f in dataclasses.fields(cls)]
    extra = sorted(set(changes) - set(names))
    if extra:
        raise ConfigError(f"{where}: unknown field(s) {extra}: must be among {names}")


def _toml_str(s: str) -> str:
    """A TOML basic string: backslash, quote and every control character escaped."""
    out = []
    for ch in s:
        if ch == "\\":
            out.append("\\\\")
        elif ch == '"':
            out.append('\\"')
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append({"\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}.get(ch, f"\\u{ord(ch):04X}"))
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'
