"""Deprecation of renamed public names: one message format, one warning class.

A renamed keyword or attribute keeps working for one release with a :class:`DeprecationWarning`
naming its replacement (CHANGELOG.md lists them).
"""

from __future__ import annotations

import warnings

__all__ = ["renamed"]


def renamed(old: str, new: str, *, stacklevel: int = 3) -> None:
    """Warn that ``old`` is deprecated in favour of ``new`` (both as the user writes them)."""
    warnings.warn(
        f"omnictrl: {old} is deprecated and will be removed in the next release: use {new}", DeprecationWarning, stacklevel=stacklevel
    )
