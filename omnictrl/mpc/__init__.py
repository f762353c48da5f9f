"""Nonlinear MPC on the wheel torques: the controller, its backends and shared types."""

from .base import Backend, ControlStep, Controller, MPCOptions, MPCWeights
from .nmpc import NMPC, ReferenceWindow, check_measurement

__all__ = ["Backend", "ControlStep", "Controller", "MPCOptions", "MPCWeights", "NMPC", "ReferenceWindow", "check_measurement"]
