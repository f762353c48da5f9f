"""Compile CasADi Functions to C, with an on-disk cache so a second run starts at once.

``compile_function(fn)`` generates C for ``fn``, builds a shared library with the system C
compiler and loads it with ``casadi.external``. The library is named after a hash of the
Function's serialisation, the CasADi version and the flags, so an unchanged Function is never
compiled twice, across processes and runs. Without a working compiler it logs a warning and
returns ``fn`` unchanged (the CasADi virtual machine): compiled code is faster, never required.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Sequence

import casadi as ca

__all__ = ["compile_function", "default_cache_dir", "build_nlpsol", "JIT_OPTIONS"]

log = logging.getLogger(__name__)


def default_cache_dir() -> Path:
    """``$OMNICTRL_CACHE`` if set, else ``~/.cache/omnictrl``."""
    env = os.environ.get("OMNICTRL_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "omnictrl"


def _compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc") or shutil.which("clang")


def compile_function(
    fn: ca.Function, *, cache_dir: str | Path | None = None, flags: Sequence[str] = ("-O2",)
) -> ca.Function:
    """A compiled copy of ``fn`` (same name, inputs and outputs), built once and cached.

    Parameters
    ----------
    fn : casadi.Function
        A Function that supports code generation (SX/MX of built-in operations; not
        integrator plugins such as CVODES).
    cache_dir : str or Path, optional
        Where shared libraries are kept; :func:`default_cache_dir` when omitted.
    flags : sequence of str
        C compiler flags.

    Returns
    -------
    casadi.Function
        The compiled Function, or ``fn`` itself when no C compiler works here.
    """
    cc = _compiler()
    if cc is None:
        log.warning("no C compiler found: %s runs in the CasADi VM", fn.name())
        return fn
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    h = hashlib.sha256()
    h.update(fn.serialize().encode())
    h.update(ca.__version__.encode())
    h.update(" ".join(flags).encode())
    lib = cache / f"{fn.name()}_{h.hexdigest()[:20]}.so"
    if not lib.exists():
        cache.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=cache) as tmp:
            src = Path(tmp) / f"{fn.name()}.c"
            cg = ca.CodeGenerator(src.name, {"with_header": False})
            cg.add(fn)
            cg.generate(str(src.parent) + os.sep)
            out = Path(tmp) / lib.name
            proc = subprocess.run(
                [cc, *flags, "-shared", "-fPIC", "-o", str(out), str(src), "-lm"],
                capture_output=True,
                text=True,
            )
            if proc.returncode != 0:
                log.warning("compiling %s failed, using the CasADi VM: %s", fn.name(), proc.stderr[-500:])
                return fn
            os.replace(out, lib)  # atomic: concurrent processes never see half a library
        log.info("compiled %s into %s", fn.name(), lib)
    return ca.external(fn.name(), str(lib))


def JIT_OPTIONS(flags: Sequence[str] = ("-O2",)) -> dict:
    """nlpsol options that JIT-compile the NLP's functions and embed the binary on save."""
    return {"jit": True, "compiler": "shell", "jit_serialize": "embed", "jit_options": {"flags": list(flags), "verbose": False}}


def build_nlpsol(name: str, solver: str, nlp: dict, opts: dict, *, compiled: bool, cache_dir: str | Path | None = None) -> ca.Function:
    """``casadi.nlpsol``; with ``compiled=True`` cached on disk with its compiled binary.

    The cache key hashes the NLP's expressions, the options, the solver and the CasADi
    version, so a changed problem is never served a stale solver. A cached solver loads in
    ~0.1 s; the first build of a structure compiles (tens of seconds for a planning NLP).

    Parameters
    ----------
    nlp : dict
        ``{"x", "p", "f", "g"}`` expressions.
    opts : dict
        nlpsol options; with ``compiled`` they must include the JIT options
        (:func:`JIT_OPTIONS`).
    """
    if not compiled:
        return ca.nlpsol(name, solver, nlp, opts)
    key = hashlib.sha256()
    key.update(ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]]).serialize().encode())
    key.update(repr(sorted((k, repr(v)) for k, v in opts.items())).encode())
    key.update(solver.encode())
    key.update(ca.__version__.encode())
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = cache / f"{name}_{solver}_{key.hexdigest()[:20]}.casadi"
    if path.exists():
        try:
            return ca.Function.load(str(path))
        except Exception as exc:  # noqa: BLE001 - a stale or truncated cache entry: rebuild it
            log.warning("could not load cached solver %s (%s); rebuilding", path, exc)
    log.info("compiling %s (first time for this structure; cached afterwards)", name)
    fn = ca.nlpsol(name, solver, nlp, opts)
    cache.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    fn.save(str(tmp))
    os.replace(tmp, path)
    return fn
