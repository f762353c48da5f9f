"""Deprecated alias of :mod:`omnictrl.controller` (renamed so that it no longer shares its name
with python-control, which omnictrl imports as ``control``); it warns when imported and will be
removed in the next release."""

from __future__ import annotations

from ._deprecation import renamed
from .controller import Controller, ControlStep, DisturbanceAware, ReferenceWindow, TrackingController, check_measurement

__all__ = ["ControlStep", "Controller", "DisturbanceAware", "ReferenceWindow", "TrackingController", "check_measurement"]

renamed("the module omnictrl.control", "omnictrl.controller")
