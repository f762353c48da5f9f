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
import fcntl
import hashlib
import json
import logging
import os
import shlex
import shutil
import stat
import subprocess
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from . import validation as V
from .errors import ConfigError
from .fileio import pid_alive, write_json

__all__ = [
    "compile_function",
    "compile_c",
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
#: What a failed or impossible build falls back to, as its warning says (compile_c says its own).
_VM = "compiled code runs in the CasADi VM instead"
_failed: set[tuple] = set()  # (compiler command, flags) that failed in this process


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
    for parent in p.parents:
        # Whoever may rename a parent may swap the whole cache: only root, you, or a sticky
        # world-writable folder such as /tmp (where nobody can rename what others own).
        pst = parent.stat()
        if pst.st_uid not in (0, os.getuid()) or (pst.st_mode & 0o022 and not pst.st_mode & stat.S_ISVTX):
            raise CacheError(
                f"cache folder {p}: its parent {parent} may be changed by others (owner uid {pst.st_uid}, mode "
                f"{stat.S_IMODE(pst.st_mode):04o}); set OMNICTRL_CACHE to a folder under one only you can write to"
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


def sha256_file(path: Path) -> str:
    """The SHA-256 of a file's bytes.

    Parameters
    ----------
    path : pathlib.Path
        The file, read in 1 MiB chunks.

    Returns
    -------
    str
        The digest as 64 lowercase hex digits.
    """
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def safe_file(path: Path, uid: int) -> str:
    """Why ``path`` may not be trusted, or '' if it is a regular file (not a link) of ``uid``
    that neither its group nor others can write to.

    Parameters
    ----------
    path : pathlib.Path
        The file (not followed if a link).
    uid : int
        The user that must own it (usually ``os.getuid()``).

    Returns
    -------
    str
        '' when the file is safe, else one line naming the file and what is wrong (missing,
        not a regular file, owned by another uid, writable by others).
    """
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
    why = safe_file(entry / _MANIFEST, uid)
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
    if set(files) != {_LIB}:
        return f"manifest must list exactly {_LIB}, lists {sorted(files)}", {}
    for fname, digest in files.items():
        f = entry / fname
        if Path(fname).name != fname:
            return f"manifest names a path outside the entry ({fname})", {}
        why = safe_file(f, uid)
        if why:
            return why, {}
        if sha256_file(f) != digest:
            return f"{fname} does not match its SHA-256 (modified or corrupt)", {}
    return "", man


def cache_entries(path: str | Path | None = None) -> list[CacheEntry]:
    """Every entry of the cache with its size, age, what built it and whether it is valid."""
    root = cache_dir(path, create=False)
    if not root.exists():
        return []
    out = []
    for entry in sorted(p for p in root.iterdir() if _is_real_dir(p) and not p.name.startswith(".")):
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


def _is_real_dir(p: Path) -> bool:
    try:
        return stat.S_ISDIR(p.lstat().st_mode)
    except OSError:
        return False


def _tree_size(p: Path) -> int:
    if not _is_real_dir(p):
        return p.lstat().st_size
    return sum(f.lstat().st_size for f in p.rglob("*") if not f.is_symlink() and f.is_file())


def stray_items(path: str | Path | None = None) -> list[Path]:
    """What the cache holds besides entries: files of older omnictrl versions, symbolic links,
    build folders of processes that were killed. None is ever loaded; ``clear`` removes them."""
    root = cache_dir(path, create=False)
    if not root.exists():
        return []
    out = []
    for p in root.iterdir():
        if p.name.startswith(".build-"):
            if not _build_owner_alive(p):
                out.append(p)
        elif p.name.startswith(".lock-"):
            continue
        elif not _is_real_dir(p):
            out.append(p)
    return sorted(out)


def clear_cache(path: str | Path | None = None) -> int:
    """Delete every entry, stray file, link and stale build folder; returns the bytes freed."""
    root = cache_dir(path, create=False)
    if not root.exists():
        return 0
    freed = 0
    for p in root.iterdir():
        if p.name.startswith(".build-") and _build_owner_alive(p):
            continue  # another process is building right now
        freed += _tree_size(p)
        _remove(p)
    return freed


def _remove(p: Path) -> None:
    """Delete a file, a link (never what it points to) or a folder."""
    with contextlib.suppress(FileNotFoundError):
        if _is_real_dir(p):
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink()


def prune_cache(max_bytes: int = DEFAULT_MAX_BYTES, path: str | Path | None = None) -> list[CacheEntry]:
    """Delete least recently used entries (invalid ones first) until the cache holds at most
    ``max_bytes``; returns the entries deleted."""
    max_bytes = V.integer("max_bytes", max_bytes, minimum=0)
    for p in stray_items(path):
        _remove(p)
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
def find_compiler() -> tuple[list[str] | None, str]:
    """The system C compiler: ``CC`` if set, else the first of gcc, cc and clang on PATH.

    Returns
    -------
    command : list of str or None
        The command of the compiler, e.g. ``['/usr/bin/gcc']`` or ``['/usr/bin/ccache',
        'gcc']`` (its arguments kept); None when there is none.
    why : str
        Why there is none ('' when there is one).
    """
    cc = os.environ.get("CC")
    if cc:
        try:
            words = shlex.split(cc)
        except ValueError:
            words = []
        found = shutil.which(words[0]) if words else None
        return ([found, *words[1:]], "") if found else (None, f"CC={cc!r} is not an executable")
    for name in ("gcc", "cc", "clang"):
        found = shutil.which(name)
        if found:
            return [found], ""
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


def _build_owner_alive(p: Path) -> bool:
    """Whether the process that made build folder ``p`` (``.build-<pid>-*``) still runs."""
    try:
        pid = int(p.name.split("-")[1])
    except (IndexError, ValueError):
        return False
    return pid_alive(pid)


@contextlib.contextmanager
def _build_dir(root: Path) -> Iterator[Path]:
    for stale in root.glob(".build-*"):  # left by a process that was killed mid-build
        if not _build_owner_alive(stale):
            shutil.rmtree(stale, ignore_errors=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".build-{os.getpid()}-", dir=root))  # mode 0700
    try:
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def _lock(root: Path, key: str) -> Iterator[None]:
    """One builder per entry: a second process waits, then finds the entry built."""
    fd = os.open(root / f".lock-{key}", os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def _build(root, entry, key, name, kind, what, generate, probe, cc, flags, instead: str = _VM) -> bool:
    """Generate C with ``generate(dir) -> source path``, compile it, check that ``probe(lib)``
    loads it, and move it into ``entry`` with a manifest; False (after one warning) if the
    compiler fails or its library does not load."""
    failed = (tuple(cc), tuple(flags))
    if failed in _failed:
        return False  # this compiler already failed in this process: said once, not retried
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
                [*cc, *flags, "-shared", "-fPIC", "-o", str(stage / _LIB), str(src), "-lm"],
                capture_output=True,
                text=True,
                cwd=tmp,
            )
        except OSError as exc:
            _failed.add(failed)
            _warn_once(f"compiling {what} failed ({exc}); {instead}")
            return False
        took = time.perf_counter() - t0
        why = ""
        if proc.returncode != 0 or not (stage / _LIB).exists():
            why = f"{' '.join(cc)} exited {proc.returncode}: {proc.stderr.strip()[-300:]}"
        else:
            try:
                probe(stage / _LIB)
            except Exception as exc:
                why = f"its library does not load ({str(exc).strip().splitlines()[-1][:200]})"
        if why:
            _failed.add(failed)
            _warn_once(f"compiling {what} failed ({why}); {instead}")
            return False
        os.chmod(stage / _LIB, 0o600)
        write_json(
            stage / _MANIFEST,
            {
                "key": key,
                "name": name,
                "kind": kind,
                "sha256": {_LIB: sha256_file(stage / _LIB)},
                "casadi": ca.__version__,
                "compiler": " ".join(cc),
                "flags": list(flags),
                "built": time.time(),
                "build_seconds": round(took, 3),
                "source_bytes": nbytes,
            },
        )
        os.chmod(stage / _MANIFEST, 0o600)
        os.rename(stage, entry)  # under the lock, and the old entry is gone: atomic for readers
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
    if not os.path.lexists(entry):
        return False
    why, _ = _check_entry(entry, key)
    if not why:
        _touch(entry)
        return True
    _warn_once(f"cached {what} at {entry} is not loaded: {why}; deleting it and rebuilding")
    _remove(entry)
    return False


def _cached(root: Path, name: str, key: str, what: str, kind: str, generate, load, cc, why_no_cc: str, flags, instead: str = _VM):
    """``load(lib)`` of the verified entry, building it first if needed; None means: use the
    VM (no compiler, a failed build, or a library that does not load)."""
    entry = _entry_for(root, name, key)
    if not _usable(entry, key, what):
        if cc is None:
            _warn_once(f"{why_no_cc}: {instead}")
            return None
        with _lock(root, key):
            if not _usable(entry, key, what) and not _build(root, entry, key, name, kind, what, generate, load, cc, flags, instead):
                return None
    try:
        return load(entry / _LIB)
    except Exception as exc:
        _warn_once(f"cached {what} at {entry} does not load ({str(exc).strip().splitlines()[-1][:200]}); deleting it; {instead}")
        _remove(entry)
        return None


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
    if not isinstance(fn, ca.Function):
        raise ConfigError.field("fn", type(fn).__name__, "a casadi.Function")
    root = globals()["cache_dir"](cache_dir)
    cc, why = find_compiler()
    flags = tuple(flags)
    key = _key(fn.serialize(), ca.__version__, " ".join(cc or []), " ".join(flags), "function")

    def generate(tmp: Path) -> Path:
        cg = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
        cg.add(fn)
        cg.generate(str(tmp) + os.sep)
        return tmp / f"{fn.name()}.c"

    out = _cached(root, fn.name(), key, fn.name(), "function", generate, lambda lib: ca.external(fn.name(), str(lib)), cc, why, flags)
    return fn if out is None else out


def compile_c(name: str, files: dict[str, str], main: str, *, what: str | None = None, cache_dir: str | Path | None = None,
              flags: Sequence[str] = ("-O3", "-std=c99"), instead: str = "it is not used"):
    """A shared library built from C sources of omnictrl's own (not CasADi-generated), once,
    in the verified cache, and loaded with ctypes.

    Parameters
    ----------
    name : str
        The entry's name in the cache.
    files : dict of str to str
        File name -> C text, written side by side in the build folder.
    main : str
        The file of ``files`` that is compiled (it includes the others).
    what : str, optional
        How progress and warnings name it (default ``name``).
    flags : sequence of str
        C compiler flags (``-shared -fPIC`` are added).
    instead : str
        What the caller does without it, for the one warning (e.g. "OSQP is used instead").

    Returns
    -------
    ctypes.CDLL or None
        The library, or None (after one warning) when no C compiler works.
    """
    import ctypes

    if not isinstance(name, str) or not name.strip():
        raise ConfigError.field("name", V.shown(name), "a non-empty name for the cache entry")
    if not isinstance(files, dict) or not files or not all(isinstance(k, str) and isinstance(v, str) for k, v in files.items()):
        raise ConfigError.field("files", V.shown(files), "a non-empty dict of file name -> C text")
    bad = [k for k in files if not k or "/" in k or "\\" in k or k in (".", "..")]
    if bad:
        raise ConfigError.field("files", bad[0], "plain file names (no folder, no '..')")
    if main not in files:
        raise ConfigError.field("main", V.shown(main), f"one of the files given ({', '.join(sorted(files))})")
    root = globals()["cache_dir"](cache_dir)
    cc, why = find_compiler()
    flags = tuple(flags)
    key = _key(*(f"{n}\0{files[n]}" for n in sorted(files)), " ".join(cc or []), " ".join(flags), "c-library")

    def generate(tmp: Path) -> Path:
        for n, text in files.items():
            (tmp / n).write_text(text)
        return tmp / main

    return _cached(root, name, key, what or name, "c-library", generate, lambda lib: ctypes.CDLL(str(lib)), cc, why, flags, instead)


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
    cc, why = find_compiler()
    fn_nlp = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]])
    key = _key(
        fn_nlp.serialize(),
        repr(sorted((k, repr(v)) for k, v in opts.items())),
        solver,
        ca.__version__,
        " ".join(cc or []),
        " ".join(flags),
        "nlpsol",
    )
    vm: list[ca.Function] = []

    def generate(tmp: Path) -> Path:
        vm.append(ca.nlpsol(name, solver, nlp, opts))
        # generate_dependencies takes a bare file name and writes it into the working
        # folder: run it with the private build folder as the working folder.
        here = os.getcwd()
        os.chdir(tmp)
        try:
            vm[0].generate_dependencies(f"{name}_deps.c", {"with_header": False})
        finally:
            os.chdir(here)
        return tmp / f"{name}_deps.c"

    out = _cached(root, f"{name}_{solver}", key, what, "nlpsol", generate, lambda lib: ca.nlpsol(name, solver, str(lib), opts), cc, why, flags)
    if out is not None:
        return out
    return vm[0] if vm else ca.nlpsol(name, solver, nlp, opts)
