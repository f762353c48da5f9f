"""Nonlinear MPC on the wheel torques: the controller, its backends and shared types."""

from .base import (
    DEFAULT_HORIZON,
    MPC_NLP,
    Backend,
    Controller,
    ControlStep,
    MPCOptions,
    MPCWeights,
    ReferenceWindow,
    TrackingController,
    check_measurement,
)
from .nmpc import NMPC

__all__ = ["DEFAULT_HORIZON", "MPC_NLP", "Backend", "ControlStep", "Controller", "MPCOptions", "MPCWeights", "NMPC", "ReferenceWindow", "TrackingController", "check_measurement"]
