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
import tempfile
from collections.abc import Iterable
from enum import Enum
from pathlib import Path
from typing import Any, TypeVar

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
    "output_file",
    "input_file",
    "flag",
    "text",
    "callable_or_none",
    "shown",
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


def _as_float(value: Any) -> float:
    # A float32 (or float16) is read as the shortest decimal that identifies it, so that
    # ``np.float32(0.01)`` means 0.01 and not 0.009999999776..., which would not be a whole
    # fraction of anything.
    if isinstance(value, np.ndarray):
        value = value[()]
    if isinstance(value, np.floating) and value.dtype.itemsize < 8:
        return float(str(value))
    return float(value)


def real(name: str, value: Any, allowed: str = "a real number") -> float:
    """A real number (int, float or NumPy scalar; not bool, not str), possibly inf or nan."""
    if not _is_number(value):
        raise _field(name, value, allowed)
    return _as_float(value)


def finite(name: str, value: Any) -> float:
    """A finite real number."""
    v = real(name, value, "a finite real number")
    if not math.isfinite(v):
        raise _field(name, value, "finite")
    return v


def positive(name: str, value: Any, *, allow_inf: bool = False, unit: str = "") -> float:
    """A number > 0 (``inf`` allowed with ``allow_inf``, meaning "no limit")."""
    u = f" ({unit})" if unit else ""
    allowed = f"positive (> 0){u}, inf for no limit" if allow_inf else f"finite and positive (> 0){u}"
    v = real(name, value, allowed)
    if math.isnan(v) or v <= 0.0 or (math.isinf(v) and not allow_inf):
        raise _field(name, value, allowed)
    return v


def nonnegative(name: str, value: Any, *, allow_inf: bool = False, unit: str = "") -> float:
    """A number >= 0 (``inf`` allowed with ``allow_inf``)."""
    u = f" ({unit})" if unit else ""
    allowed = f"non-negative (>= 0){u}, inf for no limit" if allow_inf else f"finite and non-negative (>= 0){u}"
    v = real(name, value, allowed)
    if math.isnan(v) or v < 0.0 or (math.isinf(v) and not allow_inf):
        raise _field(name, value, allowed)
    return v


def in_range(
    name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False, unit: str = ""
) -> float:
    """A finite number in the interval from ``lo`` to ``hi`` (closed unless ``*_open``)."""
    lb, rb = ("(" if lo_open else "["), (")" if hi_open else "]")
    allowed = f"in {lb}{lo:g}, {hi:g}{rb}" + (f" ({unit})" if unit else "")
    v = real(name, value, allowed)
    if not math.isfinite(v) or (v <= lo if lo_open else v < lo) or (v >= hi if hi_open else v > hi):
        raise _field(name, value, allowed)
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
        raise _field(name, value, allowed)
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iu":
        value = value.item()
    if not isinstance(value, (numbers.Integral, np.integer)):
        raise _field(name, value, allowed)
    v = int(value)
    if (minimum is not None and v < minimum) or (maximum is not None and v > maximum):
        raise _field(name, value, allowed)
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
            raise _field(name, value, f"one of {[o.value for o in options]}") from None
    opts = list(options)
    if value not in opts:
        raise _field(name, value, f"one of {opts}")
    return value


def vector(name: str, value: Any, n: int | None = None, *, unit: str = "") -> np.ndarray:
    """``n`` finite numbers as a 1-D float array (any length >= 1 when ``n`` is None)."""
    what = (f"{n} finite numbers" if n is not None else "finite numbers") + (f" ({unit})" if unit else "")
    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise _field(name, value, what)
    try:
        a = np.asarray(value)
    except (TypeError, ValueError):
        raise _field(name, value, what) from None
    if a.dtype.kind not in "iuf" or a.dtype == np.bool_:
        raise _field(name, value, what)
    a = a.astype(float).reshape(-1)
    if (n is not None and a.size != n) or a.size == 0 or not np.all(np.isfinite(a)):
        raise _field(name, value, what)
    return a


class _Said:
    """A value's stand-in in a message: its repr is the given text (no quotes)."""

    def __init__(self, said: str) -> None:
        self.said = said

    def __repr__(self) -> str:
        return self.said


def _short(value: Any) -> Any:
    """The value as a one-line message shows it: big arrays by their shape, long reprs cut."""
    if isinstance(value, (list, tuple, np.ndarray)):
        try:
            a = np.asarray(value)
            if a.size > 12:
                return _Said(f"<array of shape {a.shape}>")
        except Exception:
            pass
    try:
        r = repr(value)
    except Exception:
        return _Said(f"<{type(value).__name__}>")
    if isinstance(value, np.ndarray):
        r = repr(value.tolist())
    r = " ".join(r.split())
    if len(r) > 120:
        r = r[:100] + " ..." + r[-10:]
    return _Said(r)


def shown(value: Any) -> Any:
    """How a value appears in a one-line message (for errors built outside this module)."""
    return _short(value)


def _field(name: str, value: Any, allowed: str) -> ConfigError:
    return ConfigError.field(name, _short(value), allowed)


#: Relative tolerance within which two sample periods are the same period (:func:`same_period`).
PERIOD_RTOL = 1e-9


def same_period(name: str, value: Any, period: float, allowed: str) -> float:
    """``value`` checked positive (s) and equal to ``period`` within :data:`PERIOD_RTOL`.

    The one comparison of sample periods: where two objects both state a period (an estimator
    and its sensor suite, a loop and its plant server), they must agree.

    Parameters
    ----------
    name : str
        The field named in the message (e.g. ``"estimator.dt"``).
    value : float
        The period given (s).
    period : float
        The period it must equal (s).
    allowed : str
        What the message says is allowed (e.g. ``"the control period 0.02 s"``).
    """
    value = positive(name, value, unit="s")
    if abs(value - period) > PERIOD_RTOL * period:
        raise ConfigError.field(name, value, allowed)
    return value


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
        raise _field(name, path, "a folder path")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise _field(name, str(p), "a folder (it is a file)")
    for parent in p.parents:
        if parent.exists() and not parent.is_dir():
            raise _field(name, str(p), f"a folder path ({parent} is a file)")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _field(name, str(p), f"a folder that can be created ({exc.strerror})") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise _field(name, str(p), "a writable folder (permission denied)")
    # access() does not see read-only mounts or what root may not do: try it.
    try:
        fd, probe = tempfile.mkstemp(prefix=".omnictrl-probe.", dir=p)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise _field(name, str(p), f"a writable folder ({exc.strerror})") from None
    return p


def output_file(name: str, path: Any) -> Path:
    """A file to write: its folder is created if missing (:func:`output_dir`); refused if the
    path is a folder."""
    if not isinstance(path, (str, os.PathLike)) or str(path) == "":
        raise _field(name, path, "a file path")
    p = Path(path)
    if p.is_dir():
        raise _field(name, str(p), "a file path (it is a folder)")
    try:
        output_dir(name, p.parent if str(p.parent) else ".")
    except ConfigError as exc:  # name the path the user gave, and why its folder will not do
        why = str(exc).partition(": must be ")[2] or str(exc)
        raise _field(name, str(p), f"a file in a usable folder: its folder {str(p.parent)!r} must be {why}") from None
    return p


def input_file(name: str, path: Any, *, what: str = "file") -> str:
    """The text of an existing, readable UTF-8 ``what`` file (not a folder, not binary)."""
    if not isinstance(path, (str, os.PathLike)) or str(path) == "":
        raise _field(name, path, f"the path of a {what}")
    p = Path(path)
    if p.is_dir():
        raise _field(name, str(p), f"a {what} (it is a folder)")
    if not p.exists():
        raise _field(name, str(p), f"an existing {what}")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise _field(name, str(p), f"a readable {what} ({exc.strerror})") from None
    try:
        txt = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _field(name, str(p), f"a {what} in UTF-8 text (byte {exc.start} is not: a binary file?)") from None
    if "\x00" in txt:
        raise _field(name, str(p), f"a {what} in text (it holds NUL bytes: a binary file?)")
    return txt


def flag(name: str, value: Any) -> bool:
    """A boolean (``True``/``False`` or a NumPy bool; not 0/1, not a string)."""
    if not isinstance(value, (bool, np.bool_)):
        raise _field(name, value, "True or False")
    return bool(value)


def text(name: str, value: Any, allowed: str = "a str") -> str:
    """A string."""
    if not isinstance(value, str):
        raise _field(name, value, allowed)
    return value


def callable_or_none(name: str, value: Any, allowed: str = "a callable or None") -> Any:
    """None or something callable."""
    if value is not None and not callable(value):
        raise _field(name, value, allowed)
    return value
