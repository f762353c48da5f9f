"""Atomic file output and strict JSON.

Every file omnictrl writes goes through these helpers: the content is written to a temporary
file in the target's own folder, flushed to disk, then renamed over the target, so a crash or a
``kill -9`` leaves either the old file or the new one, never half of one. JSON is strict
(RFC 8259): NaN and infinities become ``null``.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "atomic_path",
    "write_text",
    "write_bytes",
    "write_json",
    "write_csv",
    "column",
    "dumps",
    "savefig",
    "savez",
    "strict",
    "write_with",
    "nonfinite_paths",
    "NONFINITE_KEY",
]


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on normal exit rename it onto ``path``.

    On an exception the temporary file is removed and ``path`` is left as it was.
    ``suffix`` (default: the target's own suffix) lets writers that choose a format from the
    file name (matplotlib, numpy) see the right one.
    """
    target = Path(path)
    _remove_orphans(target)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.{os.getpid()}.", suffix=target.suffix if suffix is None else suffix, dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp_path, 0o666 & ~_umask())
        os.replace(tmp_path, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def _remove_orphans(target: Path) -> None:
    """Delete temporary files of ``target`` left by writers that were killed (``kill -9``
    cannot be caught): those whose process id (in the name) no longer runs."""
    prefix = f".{target.name}."
    try:
        candidates = [p for p in target.parent.iterdir() if p.name.startswith(prefix)]
    except OSError:
        return
    for p in candidates:
        pid_text = p.name[len(prefix) :].split(".", 1)[0]
        if not pid_text.isdigit():
            continue
        pid = int(pid_text)
        if pid == os.getpid():
            continue
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            with contextlib.suppress(OSError):
                p.unlink()
        except (PermissionError, OSError):
            pass  # alive (another user's) or unknown: leave it


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return write_bytes(path, text.encode("utf-8"))


def column(name: str, unit: str | None = None) -> str:
    """A CSV column name with its unit, as every omnictrl table writes it: ``"tau1[N m]"``.

    Parameters
    ----------
    name : str
        The quantity (``"t"``, ``"X"``, ``"tau1"`` ...).
    unit : str, optional
        Its unit (``"s"``, ``"m/s"``, ``"N m"`` ...); None for a unitless column (just ``name``).
    """
    return name if unit is None else f"{name}[{unit}]"


def _cell(value: Any, float_format: str | None) -> str:
    """One CSV cell: None is empty, a string is itself, a bool ``True``/``False``, an integer
    its digits, any other real number ``repr(float(v))`` (the shortest text that reads back
    as the same float) or ``float_format % v``."""
    if value is None:
        return ""
    if isinstance(value, str):
        return value
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if float_format is None:
        return repr(float(value))
    return float_format % float(value)


def write_csv(
    path: str | os.PathLike,
    header: Sequence[str],
    rows: Iterable[Sequence[Any]],
    *,
    float_format: str | None = None,
    lineterminator: str = "\n",
) -> Path:
    """Write a table as CSV to ``path`` atomically (through :func:`write_text`).

    Parameters
    ----------
    path : str or PathLike
    header : sequence of str
        The column names (see :func:`column`).
    rows : iterable of sequences
        One sequence of cells per row: None is written as an empty cell, strings as they
        are, bools as ``True``/``False``, integers as digits, other numbers as
        ``repr(float(v))`` (exact: it reads back as the same float; NaN ``nan``, infinities
        ``inf``/``-inf``) or ``float_format % v`` when given (e.g. ``"%.17g"``).
    float_format : str, optional
        A printf-style format for the non-integer numbers.
    lineterminator : str
        Line end (``"\\n"``; ``"\\r\\n"`` is the csv module's default).

    Returns
    -------
    Path
        ``path``.

    Notes
    -----
    Cells holding the delimiter, a quote or a line break are quoted as the :mod:`csv` module
    does (``csv.QUOTE_MINIMAL``).
    """
    buf = io.StringIO(newline="")
    w = csv.writer(buf, lineterminator=lineterminator)
    w.writerow(list(header))
    w.writerows([_cell(v, float_format) for v in row] for row in rows)
    return write_text(path, buf.getvalue())


def strict(obj: Any) -> Any:
    """A copy of ``obj`` that strict JSON accepts: non-finite floats become None, NumPy values
    become Python values, tuples become lists, Paths become strings."""
    if isinstance(obj, dict):
        return {str(k): strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return obj


def dumps(obj: Any, indent: int | None = 2) -> str:
    """Strict JSON text of ``obj`` (see :func:`strict`); raises on anything else non-serialisable."""
    return json.dumps(strict(obj), indent=indent, allow_nan=False)


#: Key under which :func:`write_json` lists the values it wrote as null because they were not finite.
NONFINITE_KEY = "non-finite values written as null"


def nonfinite_paths(obj: Any, prefix: str = "") -> dict[str, str]:
    """Where ``obj`` holds NaN or an infinity: ``{"/a/b/0": "NaN" | "Infinity" | "-Infinity"}``
    (JSON-pointer-like paths, keys as written)."""
    out: dict[str, str] = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out |= nonfinite_paths(v, f"{prefix}/{k}")
    elif isinstance(obj, (list, tuple, np.ndarray)):
        for i, v in enumerate(obj.tolist() if isinstance(obj, np.ndarray) else obj):
            out |= nonfinite_paths(v, f"{prefix}/{i}")
    elif isinstance(obj, (float, np.floating)) and not isinstance(obj, bool) and not math.isfinite(float(obj)):
        v = float(obj)
        out[prefix or "/"] = "NaN" if math.isnan(v) else ("Infinity" if v > 0 else "-Infinity")
    return out


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as strict JSON to ``path`` atomically.

    Non-finite numbers become ``null``; when ``obj`` is a dict, the reason is kept: the key
    :data:`NONFINITE_KEY` maps the path of each such value to what it was (``"NaN"``,
    ``"Infinity"``, ``"-Infinity"``), so a reader can tell "not finite" from "absent"."""
    if isinstance(obj, dict):
        bad = nonfinite_paths(obj)
        if bad:
            obj = {**obj, NONFINITE_KEY: bad}
    return write_text(path, dumps(obj) + "\n")


def savefig(fig: Any, path: str | os.PathLike, **kwargs: Any) -> Path:
    """``fig.savefig`` to ``path`` atomically (the format follows the target's suffix)."""
    target = Path(path)
    fmt = kwargs.pop("format", None) or (target.suffix.lstrip(".") or "png")
    with atomic_path(target) as tmp:
        fig.savefig(tmp, format=fmt, **kwargs)
    return target


def savez(path: str | os.PathLike, **arrays: Any) -> Path:
    """``numpy.savez`` to ``path`` atomically (``.npz`` is not appended to a given name)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
    return Path(path)


def write_with(path: str | os.PathLike, writer: Callable[[Path], Any]) -> Path:
    """Call ``writer(tmp_path)`` then rename the result onto ``path`` atomically."""
    with atomic_path(path) as tmp:
        writer(tmp)
    return Path(path)
