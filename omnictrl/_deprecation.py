"""Deprecation of renamed public names: one message format, one warning class.

A renamed keyword or attribute keeps working for one release with a :class:`DeprecationWarning`
naming its replacement (CHANGELOG.md lists them).
"""

from __future__ import annotations

import os
import sys
import warnings

__all__ = ["renamed"]

_PACKAGE = os.path.dirname(os.path.abspath(__file__)) + os.sep


def _user_level() -> int:
    """The ``stacklevel`` of the first caller outside omnictrl and the import machinery (whose
    frames :func:`warnings.warn` skips without counting them)."""
    frame, level = sys._getframe(2), 2
    while frame is not None:
        name = frame.f_code.co_filename
        internal = "importlib" in name and "_bootstrap" in name
        generated = name == "<string>" and frame.f_code.co_name == "__init__"  # a dataclass's __init__
        if not (internal or generated or name.startswith(_PACKAGE)):
            return level
        frame, level = frame.f_back, level + (0 if internal else 1)
    return 2


def renamed(old: str, new: str, *, stacklevel: int | None = None) -> None:
    """Warn that ``old`` is deprecated in favour of ``new`` (both as the user writes them), at
    the user's line (the first caller outside omnictrl, unless ``stacklevel`` says otherwise)."""
    warnings.warn(
        f"omnictrl: {old} is deprecated and will be removed in the next release: use {new}",
        DeprecationWarning,
        stacklevel=_user_level() if stacklevel is None else stacklevel,
    )
