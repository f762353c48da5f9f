"""Checks of scalar and vector inputs shared by the parameter and reference types.

Each returns the converted value or raises a ConfigError naming the field, the value received
and what is allowed.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import ConfigError

__all__ = ["finite", "positive", "vector"]


def finite(name: str, value: Any) -> float:
    """A finite real number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError.field(name, value, "a real number") from None
    if not math.isfinite(v):
        raise ConfigError.field(name, value, "finite")
    return v


def positive(name: str, value: Any, *, allow_inf: bool = False) -> float:
    """A number > 0 (``inf`` allowed with ``allow_inf``, meaning "no limit")."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError.field(name, value, "a positive real number") from None
    if math.isnan(v) or v <= 0.0 or (math.isinf(v) and not allow_inf):
        allowed = "positive (> 0), inf for no limit" if allow_inf else "finite and positive (> 0)"
        raise ConfigError.field(name, value, allowed)
    return v


def vector(name: str, value: Any, n: int) -> np.ndarray:
    """``n`` finite numbers as a float array."""
    try:
        a = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigError.field(name, value, f"{n} numbers") from None
    if a.size != n or not np.all(np.isfinite(a)):
        raise ConfigError.field(name, value, f"{n} finite numbers")
    return a
