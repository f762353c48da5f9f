"""Compiled CasADi Functions and solvers, kept in a verified on-disk cache.

Compiling to C is what makes the planner's and the MPC's inner functions fast, and a shared
library is code that runs in this process, so the cache is treated as such:

- **Where.** Everything compiled lives in one folder, ``$OMNICTRL_CACHE`` or
  ``~/.cache/omnictrl``, created with mode 0700. It is refused (:class:`CacheError`, with the
  fix) when another user owns it or others may write to it. Building happens in a private
  temporary folder inside it (``.build-*``, mode 0700), removed afterwards; nothing is ever
  written to the working directory, and nothing loaded depends on it.
- **What.** One entry is one folder ``<name>-<key>/`` holding ``manifest.json`` and the shared
  library. The key hashes the Function (or the NLP), the options, the CasADi version, the
  compiler and its flags. The manifest records the key, the SHA-256 of every binary, the
  CasADi version, the compiler and flags and the build time.
- **Loading.** An entry is loaded only when its manifest is readable and matches the key, every
  binary's hash matches, and every file and the entry folder are regular (no symlinks), owned
  by the current user and not writable by group or others. Otherwise it is reported once,
  deleted and rebuilt; a bad entry is never loaded, so it can never crash the process.
- **Without a compiler** (none found, ``CC`` pointing nowhere, or a failing build): one
  warning, then the CasADi virtual machine. Compiled code is faster, never required.
- **Size.** After each build the cache is pruned to :data:`DEFAULT_MAX_BYTES` (least recently
  used entries first); ``omnictrl cache prune --max-size`` prunes on request.

Solvers (``nlpsol``) are compiled the way CasADi documents for deployment: the solver's
dependencies are generated as C (``generate_dependencies``), built into a library, and the
solver is created from that library (``nlpsol(name, plugin, "lib.so", opts)``). No CasADi JIT
and no serialised ``.casadi`` file is involved, so no library path is ever recorded anywhere.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import shutil
import stat
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import casadi as ca

from .errors import ConfigError
from .fileio import write_json

__all__ = [
    "compile_function",
    "build_nlpsol",
    "default_cache_dir",
    "cache_dir",
    "CacheEntry",
    "cache_entries",
    "clear_cache",
    "prune_cache",
    "CacheError",
    "JIT_OPTIONS",
    "DEFAULT_FLAGS",
    "DEFAULT_MAX_BYTES",
]

log = logging.getLogger(__name__)
#: Progress of builds longer than a second; the command line always shows this logger.
progress = logging.getLogger("omnictrl.progress")

#: C compiler flags used unless a caller gives its own. -O1 compiles the planning NLP about
#: twice as fast as -O2 at nearly the same run time (benchmarks/README.md, "Compiled vs VM").
DEFAULT_FLAGS: tuple[str, ...] = ("-O1",)
#: Size bound of the cache after each build (bytes): least recently used entries go first.
DEFAULT_MAX_BYTES = 1 << 30
_MANIFEST = "manifest.json"
_LIB = "lib.so"
_JIT_KEYS = ("jit", "compiler", "jit_options", "jit_serialize", "jit_name", "jit_temp_suffix", "jit_cleanup")
#: Compile rate assumed before this machine has built anything (s per MB of C source; measured
#: 7-13 s/MB at -O1 and ~3 s/MB at -O0 for the planning and NMPC NLPs on the 2-core VM).
_DEFAULT_RATE = 10.0
_warned: set[str] = set()


class CacheError(ConfigError):
    """The cache folder cannot be used safely; the message says why and how to fix it."""


# --------------------------------------------------------------------------- the folder
def default_cache_dir() -> Path:
    """``$OMNICTRL_CACHE`` if set, else ``~/.cache/omnictrl`` (not created here)."""
    env = os.environ.get("OMNICTRL_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "omnictrl"


def cache_dir(path: str | Path | None = None, *, create: bool = True) -> Path:
    """The cache folder, created 0700 if missing, after checking it is safe to load code from.

    Raises
    ------
    CacheError
        If the folder (or the path) is owned by another user, is writable by group or others,
        or is not a folder.
    """
    p = Path(path).expanduser() if path is not None else default_cache_dir()
    p = p.absolute()
    if not p.exists():
        if not create:
            return p
        try:
            p.mkdir(mode=0o700, parents=True, exist_ok=True)
        except OSError as exc:
            raise CacheError(f"cache folder {p}: cannot be created ({exc.strerror}); set OMNICTRL_CACHE to a folder you own") from None
    st = p.lstat()
    if stat.S_ISLNK(st.st_mode):
        st = p.stat()
    if not stat.S_ISDIR(st.st_mode):
        raise CacheError(f"cache folder {p}: is not a folder; remove it or set OMNICTRL_CACHE to another path")
    if st.st_uid != os.getuid():
        raise CacheError(
            f"cache folder {p}: owned by uid {st.st_uid}, not by you (uid {os.getuid()}); compiled code is "
            "loaded from it, so it must be yours: set OMNICTRL_CACHE to a folder you own"
        )
    if st.st_mode & 0o022:
        raise CacheError(
            f"cache folder {p}: mode {stat.S_IMODE(st.st_mode):04o} lets others write to it; compiled code is "
            f"loaded from it: run `chmod 700 {p}` (or set OMNICTRL_CACHE to a private folder)"
        )
    return p


# --------------------------------------------------------------------------- entries
@dataclass(frozen=True)
class CacheEntry:
    """One compiled artefact in the cache, as ``omnictrl cache list`` shows it."""

    path: Path
    name: str
    kind: str
    size: int  # bytes
    built: float  # unix time of the build
    last_used: float  # unix time of the last load
    build_seconds: float
    casadi: str
    compiler: str
    flags: tuple[str, ...]
    valid: bool
    problem: str  # "" when valid, else why the entry would be rebuilt

    def to_dict(self) -> dict:
        return {
            "path": str(self.path),
            "name": self.name,
            "kind": self.kind,
            "size_bytes": self.size,
            "built": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(self.built)) if self.built else None,
            "last_used": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(self.last_used)) if self.last_used else None,
            "build_seconds": self.build_seconds,
            "casadi": self.casadi,
            "compiler": self.compiler,
            "flags": list(self.flags),
            "valid": self.valid,
            "problem": self.problem,
        }


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _safe_file(path: Path, uid: int) -> str:
    """'' if ``path`` is a regular file (not a link) of ``uid``, not group/world-writable."""
    try:
        st = path.lstat()
    except FileNotFoundError:
        return f"{path.name} is missing"
    if not stat.S_ISREG(st.st_mode):
        return f"{path.name} is not a regular file"
    if st.st_uid != uid:
        return f"{path.name} is owned by uid {st.st_uid}"
    if st.st_mode & 0o022:
        return f"{path.name} is writable by others (mode {stat.S_IMODE(st.st_mode):04o})"
    return ""


def _check_entry(entry: Path, key: str | None = None) -> tuple[str, dict]:
    """('' , manifest) when ``entry`` may be loaded, else (the reason, {})."""
    uid = os.getuid()
    try:
        st = entry.lstat()
    except FileNotFoundError:
        return "missing", {}
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != uid or st.st_mode & 0o022:
        return "entry folder is not a private folder of yours", {}
    why = _safe_file(entry / _MANIFEST, uid)
    if why:
        return why, {}
    try:
        man = json.loads((entry / _MANIFEST).read_text())
        files = dict(man["sha256"])
    except (OSError, ValueError, KeyError, TypeError):
        return "manifest is unreadable", {}
    if key is not None and man.get("key") != key:
        return "manifest key does not match", {}
    if man.get("casadi") != ca.__version__:
        return f"built with casadi {man.get('casadi')}, this is {ca.__version__}", {}
    if not files:
        return "manifest lists no binary", {}
    for fname, digest in files.items():
        f = entry / fname
        if Path(fname).name != fname:
            return f"manifest names a path outside the entry ({fname})", {}
        why = _safe_file(f, uid)
        if why:
            return why, {}
        if _sha256(f) != digest:
            return f"{fname} does not match its SHA-256 (modified or corrupt)", {}
    return "", man


def cache_entries(path: str | Path | None = None) -> list[CacheEntry]:
    """Every entry of the cache with its size, age, what built it and whether it is valid."""
    root = cache_dir(path, create=False)
    if not root.exists():
        return []
    out = []
    for entry in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        why, man = _check_entry(entry)
        if not man:
            with contextlib.suppress(OSError, ValueError):
                man = json.loads((entry / _MANIFEST).read_text())
        size = sum(f.stat().st_size for f in entry.iterdir() if f.is_file())
        used = entry / ".last_used"
        out.append(
            CacheEntry(
                path=entry,
                name=str(man.get("name", entry.name)),
                kind=str(man.get("kind", "?")),
                size=size,
                built=float(man.get("built", 0.0) or 0.0),
                last_used=used.stat().st_mtime if used.exists() else float(man.get("built", 0.0) or 0.0),
                build_seconds=float(man.get("build_seconds", 0.0) or 0.0),
                casadi=str(man.get("casadi", "?")),
                compiler=str(man.get("compiler", "?")),
                flags=tuple(man.get("flags", ())),
                valid=not why,
                problem=why,
            )
        )
    return out


def clear_cache(path: str | Path | None = None) -> int:
    """Delete every entry and stale build folder; returns the number of bytes freed."""
    root = cache_dir(path, create=False)
    if not root.exists():
        return 0
    freed = 0
    for p in root.iterdir():
        if p.is_dir() and not p.is_symlink():
            freed += sum(f.stat().st_size for f in p.rglob("*") if f.is_file())
            shutil.rmtree(p, ignore_errors=True)
        elif p.suffix in (".so", ".casadi") or p.name.endswith(".tmp"):  # files of older versions
            freed += p.stat().st_size
            p.unlink()
    return freed


def prune_cache(max_bytes: int = DEFAULT_MAX_BYTES, path: str | Path | None = None) -> list[CacheEntry]:
    """Delete least recently used entries (invalid ones first) until the cache holds at most
    ``max_bytes``; returns the entries deleted."""
    entries = cache_entries(path)
    total = sum(e.size for e in entries)
    gone = []
    for e in sorted(entries, key=lambda e: (e.valid, e.last_used)):
        if total <= max_bytes:
            break
        shutil.rmtree(e.path, ignore_errors=True)
        total -= e.size
        gone.append(e)
    return gone


# --------------------------------------------------------------------------- building
def _compiler() -> tuple[str | None, str]:
    """(absolute path of a working C compiler or None, why not)."""
    cc = os.environ.get("CC")
    if cc:
        found = shutil.which(cc)
        return (found, "") if found else (None, f"CC={cc!r} is not an executable")
    for name in ("gcc", "cc", "clang"):
        found = shutil.which(name)
        if found:
            return found, ""
    return None, "no C compiler (gcc, cc, clang) on PATH"


def _warn_once(msg: str) -> None:
    if msg not in _warned:
        _warned.add(msg)
        log.warning("%s", msg)


def _rate(root: Path, flags: Sequence[str]) -> float:
    """Seconds per MB of C source with these flags, from this cache's past builds (median),
    else a default."""
    rates = []
    for e in root.iterdir():
        with contextlib.suppress(OSError, ValueError, KeyError, TypeError, ZeroDivisionError):
            man = json.loads((e / _MANIFEST).read_text())
            if list(man["flags"]) == list(flags):
                rates.append(float(man["build_seconds"]) / (float(man["source_bytes"]) / 1e6))
    rates.sort()
    return rates[len(rates) // 2] if rates else _DEFAULT_RATE


def _key(*parts: bytes | str) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(p.encode() if isinstance(p, str) else p)
        h.update(b"\0")
    return h.hexdigest()[:24]


def _touch(entry: Path) -> None:
    with contextlib.suppress(OSError):
        (entry / ".last_used").touch()


@contextlib.contextmanager
def _build_dir(root: Path) -> Iterator[Path]:
    tmp = Path(tempfile.mkdtemp(prefix=".build-", dir=root))  # mode 0700
    try:
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _build(
    root: Path, entry: Path, key: str, name: str, kind: str, what: str, generate, cc: str, flags: Sequence[str]
) -> bool:
    """Generate C with ``generate(dir) -> source path``, compile it to ``entry/lib.so`` with a
    manifest, atomically; False (after one warning) if the compiler fails."""
    with _build_dir(root) as tmp:
        src = Path(generate(tmp))
        nbytes = src.stat().st_size
        est = _rate(root, flags) * nbytes / 1e6
        progress.info("compiling %s (first time, about %.0f s; cached afterwards)", what, max(est, 1.0))
        stage = tmp / "entry"
        stage.mkdir(mode=0o700)
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(
                [cc, *flags, "-shared", "-fPIC", "-o", str(stage / _LIB), str(src), "-lm"],
                capture_output=True,
                text=True,
                cwd=tmp,
            )
        except OSError as exc:
            _warn_once(f"compiling {what} failed ({exc}); it runs in the CasADi VM")
            return False
        took = time.perf_counter() - t0
        if proc.returncode != 0 or not (stage / _LIB).exists():
            _warn_once(f"compiling {what} failed with {cc} (exit {proc.returncode}): {proc.stderr.strip()[-300:]}; it runs in the CasADi VM")
            return False
        os.chmod(stage / _LIB, 0o600)
        write_json(
            stage / _MANIFEST,
            {
                "key": key,
                "name": name,
                "kind": kind,
                "sha256": {_LIB: _sha256(stage / _LIB)},
                "casadi": ca.__version__,
                "compiler": cc,
                "flags": list(flags),
                "built": time.time(),
                "build_seconds": round(took, 3),
                "source_bytes": nbytes,
            },
        )
        os.chmod(stage / _MANIFEST, 0o600)
        if entry.exists():
            shutil.rmtree(entry, ignore_errors=True)
        try:
            os.rename(stage, entry)  # atomic: another process sees no entry or a whole one
        except OSError:
            if not entry.exists():
                raise
        progress.info("compiled %s in %.1f s", what, took)
    _touch(entry)
    with contextlib.suppress(OSError):
        prune_cache(DEFAULT_MAX_BYTES, root)
    return True


def _entry_for(root: Path, name: str, key: str) -> Path:
    safe = "".join(c if c.isalnum() or c in "_-" else "_" for c in name)[:60]
    return root / f"{safe}-{key}"


def _usable(entry: Path, key: str, what: str) -> bool:
    """True when ``entry`` exists and verifies; an entry that fails is reported and deleted."""
    if not entry.exists():
        return False
    why, _ = _check_entry(entry, key)
    if not why:
        _touch(entry)
        return True
    _warn_once(f"cached {what} at {entry} is not loaded: {why}; deleting it and rebuilding")
    shutil.rmtree(entry, ignore_errors=True)
    return False


def compile_function(
    fn: ca.Function, *, cache_dir: str | Path | None = None, flags: Sequence[str] = DEFAULT_FLAGS
) -> ca.Function:
    """A compiled copy of ``fn`` (same name, inputs and outputs), built once and cached.

    Parameters
    ----------
    fn : casadi.Function
        A Function that supports code generation (SX/MX of built-in operations, maps of
        them; not integrator plugins such as CVODES).
    cache_dir : str or Path, optional
        The cache folder; :func:`default_cache_dir` when omitted.
    flags : sequence of str
        C compiler flags.

    Returns
    -------
    casadi.Function
        The compiled Function, or ``fn`` itself (after one warning) when no C compiler works.
    """
    root = globals()["cache_dir"](cache_dir)
    cc, why = _compiler()
    key = _key(fn.serialize(), ca.__version__, cc or "", " ".join(flags), "function")
    entry = _entry_for(root, fn.name(), key)
    what = f"{fn.name()}"
    if not _usable(entry, key, what):
        if cc is None:
            _warn_once(f"{why}: compiled code runs in the CasADi VM instead")
            return fn

        def generate(tmp: Path) -> Path:
            cg = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
            cg.add(fn)
            cg.generate(str(tmp) + os.sep)
            return tmp / f"{fn.name()}.c"

        if not _build(root, entry, key, fn.name(), "function", what, generate, cc, flags):
            return fn
    return ca.external(fn.name(), str(entry / _LIB))


def JIT_OPTIONS(flags: Sequence[str] = DEFAULT_FLAGS) -> dict:
    """Options that mark an ``nlpsol`` for compilation by :func:`build_nlpsol`.

    Only the compiler flags are used: :func:`build_nlpsol` compiles the solver's functions
    itself (in the cache, never through CasADi's JIT, which writes into the working folder).
    """
    return {"jit_options": {"flags": list(flags)}}


def build_nlpsol(
    name: str,
    solver: str,
    nlp: dict,
    opts: dict,
    *,
    compiled: bool,
    cache_dir: str | Path | None = None,
    what: str | None = None,
) -> ca.Function:
    """``casadi.nlpsol``; with ``compiled=True`` its functions are compiled C from the cache.

    The cache key hashes the NLP's expressions, the options, the solver, the CasADi version
    and the compiler flags, so a changed problem is never served a stale library.

    Parameters
    ----------
    nlp : dict
        ``{"x", "p", "f", "g"}`` expressions.
    opts : dict
        nlpsol options. JIT options in it (``jit``, ``compiler``, ``jit_options`` ...) are not
        passed to CasADi; the flags of ``jit_options`` are used for the build.
    what : str, optional
        How progress messages name the solver (default ``"<name> NLP"``).

    Returns
    -------
    casadi.Function
        The solver; in the CasADi VM (after one warning) when no C compiler works.
    """
    opts = dict(opts)
    jit_opts = opts.get("jit_options") or {}
    flags = tuple(jit_opts.get("flags", DEFAULT_FLAGS)) if isinstance(jit_opts, dict) else DEFAULT_FLAGS
    for k in _JIT_KEYS:
        opts.pop(k, None)
    if not compiled:
        return ca.nlpsol(name, solver, nlp, opts)
    what = what or f"{name} NLP"
    root = globals()["cache_dir"](cache_dir)
    cc, why = _compiler()
    fn_nlp = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]])
    key = _key(
        fn_nlp.serialize(), repr(sorted((k, repr(v)) for k, v in opts.items())), solver, ca.__version__, cc or "", " ".join(flags), "nlpsol"
    )
    entry = _entry_for(root, f"{name}_{solver}", key)
    if _usable(entry, key, what):
        return ca.nlpsol(name, solver, str(entry / _LIB), opts)
    vm = ca.nlpsol(name, solver, nlp, opts)
    if cc is None:
        _warn_once(f"{why}: compiled code runs in the CasADi VM instead")
        return vm

    def generate(tmp: Path) -> Path:
        # generate_dependencies takes a bare file name and writes it into the working
        # folder: run it with the private build folder as the working folder.
        here = os.getcwd()
        os.chdir(tmp)
        try:
            vm.generate_dependencies(f"{name}_deps.c", {"with_header": False})
        finally:
            os.chdir(here)
        return tmp / f"{name}_deps.c"

    if not _build(root, entry, key, f"{name}_{solver}", "nlpsol", what, generate, cc, flags):
        return vm
    return ca.nlpsol(name, solver, str(entry / _LIB), opts)
