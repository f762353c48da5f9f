"""Short, readable text of result objects (their ``repr`` and ``print``).

A result prints as a headline (type, name, status) and a few indented lines of key figures
with units, as scipy's ``OptimizeResult`` does, instead of the dataclass's field dump with
whole arrays. The arrays stay attributes; :meth:`summary`/``to_dict`` give everything.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

#: Longest message shown in a result's text (characters); the attribute holds all of it.
MESSAGE_CHARS = 160


def num(value: Any, unit: str = "", digits: int = 4) -> str:
    """``value`` with ``digits`` significant digits and its unit; ``n/a`` for None."""
    if value is None:
        return "n/a"
    try:
        v = float(value)
    except (TypeError, ValueError):
        return str(value)
    text = f"{v:.{digits}g}"
    return f"{text} {unit}" if unit else text


def fixed(value: Any, unit: str = "", decimals: int = 4) -> str:
    """``value`` with ``decimals`` decimals (poses: round-off noise reads as 0, not 3e-15)."""
    v = round(float(value), decimals) + 0.0  # + 0.0: no "-0.0000"
    text = f"{v:.{decimals}f}"
    return f"{text} {unit}" if unit else text


def title(kind: str, name: str) -> str:
    """``Kind 'name'``, or ``Kind`` alone without a name."""
    return f"{kind} {name!r}" if name else kind


def nums(values: Any, unit: str = "", digits: int = 4, most: int = 6) -> str:
    """A short list ``[a, b, c] unit`` (at most ``most`` entries, then ``...``)."""
    a = np.asarray(values, dtype=float).reshape(-1)
    finite = a[np.isfinite(a)]
    if finite.size:
        # Entries 1e-12 below the largest are round-off (a torque of 3e-18 N m): shown as 0.
        a = np.where(np.abs(a) < 1e-12 * np.abs(finite).max(), 0.0, a)
    items = [f"{v:.{digits}g}" for v in a[:most]] + (["..."] if a.size > most else [])
    text = "[" + ", ".join(items) + "]"
    return f"{text} {unit}" if unit else text


def clip(text: Any, most: int = MESSAGE_CHARS) -> str:
    """One line of at most ``most`` characters."""
    s = " ".join(str(text).split())
    return s if len(s) <= most else s[: most - 3].rstrip() + "..."


def block(head: str, lines: Iterable[str]) -> str:
    """The headline and the non-empty lines, indented."""
    return "\n".join([head] + [f"  {ln}" for ln in lines if ln])


def limits_line(report: Any) -> str:
    """A :class:`~omnictrl.limits.LimitReport` in one line: peaks when within the limits,
    else each violation with its count, worst ratio and time."""
    checks = list(report.checks.values())
    bad = [c for c in checks if c.violated and c.kind == "limit"]
    sat = [c for c in checks if c.violated and c.kind == "saturation"]

    def within(c) -> str:
        if not math.isfinite(c.limit):
            return f"{c.quantity} peak {num(c.peak, c.unit)} (no limit)"
        if c.worst_ratio is None:
            return f"{c.quantity}: no samples"
        return f"{c.quantity} peak {100 * c.worst_ratio:.0f} % of {c.limit:g} {c.unit}"

    def over(c) -> str:
        verb = "saturated at" if c.kind == "saturation" else "over"
        return f"{c.quantity} {verb} {c.limit:g} {c.unit} in {c.violations} of {c.samples} samples, worst {c.ratio_text} at t = {num(c.t_worst, 's')}"

    if bad:
        text = "LIMITS VIOLATED: " + "; ".join(over(c) for c in bad)
    else:
        text = "limits ok: " + ", ".join(within(c) for c in checks if c.kind == "limit")
    if sat:
        text += "; " + "; ".join(over(c) for c in sat)
    return text
