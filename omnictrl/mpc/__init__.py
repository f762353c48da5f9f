"""Nonlinear MPC on the wheel torques: the controller, its backends and shared types."""

from .base import Backend, Controller, ControlStep, MPCOptions, MPCWeights, ReferenceWindow, TrackingController, check_measurement
from .nmpc import NMPC

__all__ = ["Backend", "ControlStep", "Controller", "MPCOptions", "MPCWeights", "NMPC", "ReferenceWindow", "TrackingController", "check_measurement"]
