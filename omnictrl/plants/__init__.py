"""Plants: what the torques act on (see :mod:`omnictrl.plants.base` for the protocol)."""

from .base import Plant, SteppedPlant, as_plant
from .rigid import RigidPlant

__all__ = ["Plant", "RigidPlant", "SteppedPlant", "as_plant"]
