"""The plant interface: what a closed loop drives and what sensors read.

A *plant* is whatever the torques act on: the project's own rigid model
(:class:`~omnictrl.plants.RigidPlant`), another simulator, or a bridge to a physical robot. It is a small
protocol, so any object with these members plugs into :func:`omnictrl.closed_loop` and the
sensor models (:mod:`omnictrl.sensors`) without touching the library:

``nu`` : int
    Number of wheels (torque inputs).
``limits`` : Limits
    The plant's own torque and wheel-speed limits (its drives saturate at ``tau_max``).
``reset(x0, t0=0.0)``
    Start at the world state ``x0 = [X, Y, phi, Xdot, Ydot, phidot]`` (m, rad, m/s, rad/s) at
    time ``t0`` (s), wheel angles zero.
``step(u, dt)``
    Apply the wheel torques ``u`` (N m, held) for ``dt`` seconds.
``t`` : float
    The plant's time (s).
``state`` : numpy.ndarray, shape (6,)
    The true world state (for scoring and for the sensors; a controller never reads it when
    an estimator is in the loop).
``wheel_angles`` : numpy.ndarray, shape (nu,)
    The true wheel angles (rad) since ``reset``; encoders count these.
``wheel_speeds`` : numpy.ndarray, shape (nu,)
    The true wheel speeds (rad/s); on a plant with slip they differ from the rigid model's
    ``A^T R^T qdot / r``.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import ConfigError
from ..model import OmniRobot
from ..params import Limits

__all__ = ["Plant", "SteppedPlant", "as_plant", "uses_advance"]


@runtime_checkable
class Plant(Protocol):
    """What :func:`omnictrl.closed_loop` drives and :mod:`omnictrl.sensors` read (see the module)."""

    nu: int
    limits: Limits

    def reset(self, x0: np.ndarray, t0: float = 0.0) -> None: ...

    def step(self, u: np.ndarray, dt: float) -> None: ...

    @property
    def t(self) -> float: ...

    @property
    def state(self) -> np.ndarray: ...

    @property
    def wheel_angles(self) -> np.ndarray: ...

    @property
    def wheel_speeds(self) -> np.ndarray: ...


@runtime_checkable
class SteppedPlant(Plant, Protocol):
    """A plant that can also take ``m`` steps of ``h`` seconds in one call and return the
    state and wheel speeds after each (``advance(u, h, m) -> (states[m, 6],
    wheel_speeds[m, nu])``): a simulator does this far faster than ``m`` calls of ``step``.
    ``closed_loop`` uses it when the plant's own class defines it with ``step`` (see
    :func:`uses_advance`); the results are the same."""

    def advance(self, u: np.ndarray, h: float, m: int) -> tuple[np.ndarray, np.ndarray]: ...


def _owner(cls: type, name: str) -> type | None:
    """The class of ``cls``'s MRO whose own namespace defines ``name`` (None: none does)."""
    return next((c for c in cls.__mro__ if name in vars(c)), None)


def uses_advance(plant: object) -> bool:
    """Whether ``closed_loop`` may take ``plant.advance(u, h, m)`` for ``m`` calls of
    ``plant.step(u, h)``: only when the class that defines ``advance`` also defines ``step``
    or derives from the one that does. A subclass that overrides ``step`` alone (to add an
    offset, slip, a fault), or a wrapper that forwards ``advance`` through ``__getattr__``,
    is stepped one ``step`` at a time, so that its own ``step`` is what runs."""
    cls = type(plant)
    adv, stp = _owner(cls, "advance"), _owner(cls, "step")
    return adv is not None and stp is not None and issubclass(adv, stp)


def as_plant(plant: object, name: str = "plant") -> Plant:
    """``plant`` itself if it implements :class:`Plant`; an ``OmniRobot`` wrapped in a
    :class:`~omnictrl.plants.RigidPlant`; otherwise a ConfigError naming what is missing."""
    if isinstance(plant, OmniRobot):
        from .rigid import RigidPlant

        return RigidPlant(plant)
    missing = [a for a in ("nu", "limits", "reset", "step", "t", "state", "wheel_angles", "wheel_speeds") if not hasattr(plant, a)]
    if missing:
        raise ConfigError.field(name, type(plant).__name__, f"an OmniRobot or a plant with {', '.join(missing)} (see omnictrl.plants.Plant)")
    return plant  # type: ignore[return-value]
