"""The one set of input checks, used by every public entry point and the command line.

Each check returns the converted value or raises a :class:`~omnictrl.errors.ConfigError`
whose one-line message names the field, the value received and what is allowed
(``"<field> = <value>: must be <allowed>"``). The rules hold by construction:

- NumPy scalars (``np.float32(0.01)``, ``np.int64(10)``) and 0-d arrays are accepted wherever
  Python numbers are;
- booleans and strings are never numbers (``True`` is not a mass, ``"11"`` is not 11);
- sizes that cannot fit in memory are refused before anything is allocated
  (:func:`sample_count`).
"""

from __future__ import annotations

import math
import numbers
import os
from enum import Enum
from pathlib import Path
from typing import Any, Iterable, TypeVar

import numpy as np

from .errors import ConfigError

__all__ = [
    "real",
    "finite",
    "positive",
    "nonnegative",
    "in_range",
    "integer",
    "seed",
    "choice",
    "vector",
    "sample_count",
    "output_dir",
    "MAX_SAMPLES",
]

E = TypeVar("E", bound=Enum)

#: Largest number of time samples a single rollout, replay or evaluation may allocate. A 6-state
#: trajectory of this length is ~0.5 GB of float64; anything longer is almost certainly a typo
#: (``--T 1e9`` or ``--dt 1e-12``) and is refused before allocating.
MAX_SAMPLES = 10_000_000


def _is_number(value: Any) -> bool:
    if isinstance(value, (bool, np.bool_, str, bytes)):
        return False
    if isinstance(value, np.ndarray):
        return value.ndim == 0 and value.dtype.kind in "iuf"
    return isinstance(value, numbers.Real)


def real(name: str, value: Any, allowed: str = "a real number") -> float:
    """A real number (int, float or NumPy scalar; not bool, not str), possibly inf or nan."""
    if not _is_number(value):
        raise ConfigError.field(name, value, allowed)
    return float(value)


def finite(name: str, value: Any) -> float:
    """A finite real number."""
    v = real(name, value, "a finite real number")
    if not math.isfinite(v):
        raise ConfigError.field(name, value, "finite")
    return v


def positive(name: str, value: Any, *, allow_inf: bool = False, unit: str = "") -> float:
    """A number > 0 (``inf`` allowed with ``allow_inf``, meaning "no limit")."""
    u = f" ({unit})" if unit else ""
    allowed = f"positive (> 0){u}, inf for no limit" if allow_inf else f"finite and positive (> 0){u}"
    v = real(name, value, allowed)
    if math.isnan(v) or v <= 0.0 or (math.isinf(v) and not allow_inf):
        raise ConfigError.field(name, value, allowed)
    return v


def nonnegative(name: str, value: Any, *, allow_inf: bool = False, unit: str = "") -> float:
    """A number >= 0 (``inf`` allowed with ``allow_inf``)."""
    u = f" ({unit})" if unit else ""
    allowed = f"non-negative (>= 0){u}, inf for no limit" if allow_inf else f"finite and non-negative (>= 0){u}"
    v = real(name, value, allowed)
    if math.isnan(v) or v < 0.0 or (math.isinf(v) and not allow_inf):
        raise ConfigError.field(name, value, allowed)
    return v


def in_range(
    name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False, unit: str = ""
) -> float:
    """A finite number in the interval from ``lo`` to ``hi`` (closed unless ``*_open``)."""
    lb, rb = ("(" if lo_open else "["), (")" if hi_open else "]")
    allowed = f"in {lb}{lo:g}, {hi:g}{rb}" + (f" ({unit})" if unit else "")
    v = real(name, value, allowed)
    if not math.isfinite(v) or (v <= lo if lo_open else v < lo) or (v >= hi if hi_open else v > hi):
        raise ConfigError.field(name, value, allowed)
    return v


def integer(name: str, value: Any, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """An integer (int or NumPy integer; not bool, not a float such as 2.0)."""
    parts = []
    if minimum is not None:
        parts.append(f">= {minimum}")
    if maximum is not None:
        parts.append(f"<= {maximum}")
    allowed = "an integer" + (" " + " and ".join(parts) if parts else "")
    if isinstance(value, (bool, np.bool_)):
        raise ConfigError.field(name, value, allowed)
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iu":
        value = value.item()
    if not isinstance(value, (numbers.Integral, np.integer)):
        raise ConfigError.field(name, value, allowed)
    v = int(value)
    if (minimum is not None and v < minimum) or (maximum is not None and v > maximum):
        raise ConfigError.field(name, value, allowed)
    return v


def seed(name: str, value: Any) -> int | None:
    """A random seed: None or an integer in [0, 2**32 - 1] (what NumPy's generators accept)."""
    if value is None:
        return None
    return integer(name, value, minimum=0, maximum=2**32 - 1)


def choice(name: str, value: Any, options: type[E] | Iterable[str]) -> Any:
    """One of a set of names: an Enum member (converted) or one of the given strings."""
    if isinstance(options, type) and issubclass(options, Enum):
        if isinstance(value, options):
            return value
        try:
            return options(value)
        except (ValueError, TypeError):
            raise ConfigError.field(name, value, f"one of {[o.value for o in options]}") from None
    opts = list(options)
    if value not in opts:
        raise ConfigError.field(name, value, f"one of {opts}")
    return value


def vector(name: str, value: Any, n: int | None = None, *, unit: str = "") -> np.ndarray:
    """``n`` finite numbers as a 1-D float array (any length >= 1 when ``n`` is None)."""
    what = (f"{n} finite numbers" if n is not None else "finite numbers") + (f" ({unit})" if unit else "")
    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise ConfigError.field(name, value, what)
    try:
        a = np.asarray(value)
    except (TypeError, ValueError):
        raise ConfigError.field(name, value, what) from None
    if a.dtype.kind not in "iuf" or a.dtype == np.bool_:
        raise ConfigError.field(name, value, what)
    a = a.astype(float).reshape(-1)
    if (n is not None and a.size != n) or a.size == 0 or not np.all(np.isfinite(a)):
        raise ConfigError.field(name, _short(value), what)
    return a


def _short(value: Any) -> Any:
    try:
        a = np.asarray(value)
    except Exception:  # noqa: BLE001 - only for the message
        return value
    return value if a.size <= 12 else f"array of shape {a.shape}"


def sample_count(name: str, T: float, dt: float, *, width: int = 6, limit: int = MAX_SAMPLES) -> int:
    """The number of steps ``ceil(T / dt)``, refused before allocating if it exceeds ``limit``.

    Parameters
    ----------
    name : str
        What is being sampled (named in the message, e.g. ``"simulate(T, dt)"``).
    T, dt : float
        Duration and step (s), already checked positive and finite.
    width : int
        Values per sample, only to state the memory the request would need.
    limit : int
        Largest allowed number of steps.
    """
    K = math.ceil(T / dt - 1e-9)
    if K > limit:
        gib = K * width * 8 / 2**30
        raise ConfigError(
            f"{name}: T = {T:g} s at dt = {dt:g} s is {K:.3g} steps (~{gib:.3g} GiB): "
            f"must be at most {limit:.3g} steps (shorten T or enlarge dt)"
        )
    return max(K, 1)


def output_dir(name: str, path: Any) -> Path:
    """A folder to write results into: created if missing; refused if it is a file, lies under a
    file, or cannot be written."""
    if not isinstance(path, (str, os.PathLike)) or str(path) == "":
        raise ConfigError.field(name, path, "a folder path")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError.field(name, str(p), "a folder (it is a file)")
    for parent in p.parents:
        if parent.exists() and not parent.is_dir():
            raise ConfigError.field(name, str(p), f"a folder path ({parent} is a file)")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError.field(name, str(p), f"a folder that can be created ({exc.strerror})") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise ConfigError.field(name, str(p), "a writable folder (permission denied)")
    return p
