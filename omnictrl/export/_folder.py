"""The export folder's rule: :func:`~omnictrl.export.export_c` writes only into an empty or
missing folder or over an earlier export of its own (named by that export's manifest)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from ..errors import ConfigError

__all__ = ["REPLACEABLE", "earlier_export"]

#: Versions of an earlier export that export_c replaces (version 1 folders load no more).
REPLACEABLE = (1, 2)


def earlier_export(out_dir, name: str = "out_dir") -> set[str]:
    """The files of an earlier export in ``out_dir`` (its manifest's list), or an empty set
    for a missing or empty folder; a folder holding anything else is refused, so an export
    never overwrites files it did not write.

    Parameters
    ----------
    out_dir : str or os.PathLike
        The folder an export is about to write.
    name : str
        The field named in a refusal (``"--out"`` on the command line).

    Returns
    -------
    set of str
        File names the export may replace.

    Raises
    ------
    ConfigError
        ``out_dir`` holds files that no export of omnictrl wrote.
    """
    p = Path(os.fspath(out_dir)) if isinstance(out_dir, (str, os.PathLike)) and str(out_dir) else None
    if p is None or not p.is_dir():
        return set()
    present = {q.name for q in p.iterdir()}
    if not present:
        return set()
    try:
        man = json.loads((p / "manifest.json").read_text())
        files = set(man["sha256"]) if man.get("omnictrl_export") in REPLACEABLE else None
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        files = None
    if files is None:
        raise ConfigError.field(name, str(p), "an empty or missing folder, or an earlier export (it holds other files: " + ", ".join(sorted(present)[:5]) + ")")
    return {f for f in files if Path(f).name == f}
