"""Controllers as standalone C: :func:`export_c` writes and builds a C99 library of the RTI
NMPC or of the VelocityLoop, :func:`load_c` loads one back as a controller.

The exported library needs neither Python nor libcasadi: the model, its linearisation and the
Riccati step are generated C from CasADi's ``CodeGenerator``; the step around them and its
bounded QP (``omnictrl_qp.c``, an interior point on the Riccati recursion) are fixed C
(``templates/``). All memory is one struct
the caller owns (``omnictrl_rti_mem``), so nothing is allocated after init; the test harness,
linked with ``-Wl,--wrap=malloc``, counts allocations to show it.

Layout of an export folder (``out_dir``)::

    omnictrl_rti.h, omnictrl_rti.c          the API and the step (omnictrl_vel.* for a VelocityLoop)
    omnictrl_rti_data.h                     sizes, weights, limits, the QP's assembly tables
    omnictrl_rti_gen.c, omnictrl_rti_gen.h  CasADi-generated code
    omnictrl_rti_manifest.c                 the SHA-256 of manifest.json, compiled in
    harness.c, reference.txt                closed-loop test program and its reference
    Makefile, CMakeLists.txt                to build it yourself (make; make run)
    libomnictrl_rti.so, harness             built here (build=True), in a temporary folder
    manifest.json                           what was exported, and the SHA-256 of every file

What :func:`load_c` verifies, in this order, before anything of the export runs (each failure
a one-line :class:`~omnictrl.errors.ConfigError` naming the file and what is wrong):

1. the folder is yours and others cannot write to it (nor rename it: its parents are yours,
   root's, or sticky like /tmp), as the compiled-code cache requires of its folders;
2. ``manifest.json`` is a regular file of yours, of this version, lists exactly the files
   export_c writes (plain names inside the folder) and names ``lib<prefix>.so`` as the library,
   and hashes to the ``manifest_sha256`` it records: its *own* SHA-256, of its canonical JSON
   (sorted keys, no spaces) without ``manifest_sha256`` and without the SHA-256 of the two
   files that embed it (``<prefix>_manifest.c`` and the library): so the SHA-256 of every
   other file, the harness included, is covered by it;
3. every file is a regular file of yours that others cannot write to and matches its SHA-256;
   ``<prefix>_manifest.c`` is exactly the source for that hash;
4. only then the library is loaded (a private copy of the bytes just hashed), and its
   ``<prefix>_manifest_sha256()`` must return the manifest's hash. An edit of the manifest
   that also rewrites ``manifest_sha256`` passes step 2 but not this one: the hash it must
   match is compiled into the library, which the manifest's own SHA-256 entry pins.

Why an interior point of our own for the QP, and what is bounded: in most samples no bound is
active and the Riccati step *is* the solution; otherwise the QP is solved by Mehrotra's
predictor-corrector on the same stagewise structure (``omnictrl_qp.h``). Each iteration is one
factorisation and two solves, whose cost does not depend on which rows are active, so the
step's worst case is its iteration cap (:data:`omnictrl.export._rti.QP_MAX_ITER`, or
``load_c(qp_max_iter=)``) times one iteration; an active-set method (CasADi's ``qrqp``, used
before) has no such bound, and was seen to take 147 ms once and to claim solutions outside its
rows. The wheel-speed rows and the motor supply's rows are soft with an exact L1 penalty, so
the QP is always feasible: where the hard rows can be kept its solution is theirs, where they
cannot (a start already beyond the speed bound) it says by how much (``info()["qp_max_slack"]``)
instead of falling back. A result is used only when its own KKT residuals certify it; the
tests check it against an independent solve (qpOASES) to 1e-6 N m. HPIPM, which ships in
CasADi's wheels, was the other candidate: it would tie the export to a library build of
CasADi's. See benchmarks/README.md for the times.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import stat
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from .. import validation as V
from ..codegen import find_compiler, safe_file, sha256_file
from ..errors import ConfigError
from ..fileio import NONFINITE_KEY, dumps, nonfinite_paths, write_json, write_text
from ..params import Limits
from . import _rti, _velocity
from ._controller import MAX_QP_ITER, CController, check_c_obstacles
from ._folder import earlier_export
from .qpcheck import reference_qp_solution

__all__ = ["export_c", "load_c", "to_c", "CController", "ExportResult", "EXPORT_FLAGS", "MAX_QP_ITER", "reference_qp_solution"]

_TEMPLATES = Path(__file__).resolve().parent / "templates"
#: The bounded QP's fixed C, shared with the Python RTI (omnictrl.mpc.ipqp).
_CSRC = Path(__file__).resolve().parents[1] / "mpc" / "csrc"
#: Flags of the library and the harness (the C step's speed is measured with these).
EXPORT_FLAGS: tuple[str, ...] = ("-O3", "-std=c99", "-fPIC")
_WRAP = "-Wl,--wrap=malloc,--wrap=calloc,--wrap=realloc"
_PRECISIONS = ("double", "float")
#: Version 2: the manifest's own SHA-256 is compiled into the library (``<prefix>_manifest.c``).
MANIFEST_VERSION = 2
_PREFIX = {"rti": "omnictrl_rti", "velocity": "omnictrl_vel"}
_HEX = frozenset("0123456789abcdef")


#: The fixed sources of the RTI export's bounded QP and obstacles (templates/).
_QP_SOURCES = ("omnictrl_qp.h", "omnictrl_qp.c", "omnictrl_obs.h", "omnictrl_obs.c")


def _sources(prefix: str) -> list[str]:
    """The C files compiled into the library and the harness."""
    return [f"{prefix}.c", f"{prefix}_gen.c", *(["omnictrl_qp.c", "omnictrl_obs.c"] if prefix == "omnictrl_rti" else [])]


def _file_names(prefix: str, built: bool) -> list[str]:
    """Every file of an export besides ``manifest.json``, as export_c writes them."""
    names = [f"{prefix}.h", f"{prefix}.c", f"{prefix}_data.h", f"{prefix}_gen.c", f"{prefix}_gen.h", f"{prefix}_manifest.c",
             "harness.c", "reference.txt", "Makefile", "CMakeLists.txt", *(_QP_SOURCES if prefix == "omnictrl_rti" else ())]
    return names + ([f"lib{prefix}.so", "harness"] if built else [])


def _embedding(prefix: str) -> frozenset[str]:
    """The files whose content holds the manifest's own SHA-256, so their SHA-256 cannot be
    part of what it covers; each is bound to it otherwise (``<prefix>_manifest.c`` must be the
    source for it, the library must return it: see :func:`load_c`)."""
    return frozenset({f"{prefix}_manifest.c", f"lib{prefix}.so"})


def _manifest_digest(man: dict) -> str:
    """The manifest's own SHA-256 (hex): of its canonical JSON (sorted keys, no spaces, ASCII)
    without ``manifest_sha256`` and without the SHA-256 of the files that embed it."""
    embedding = _embedding(str(man.get("prefix")))
    core = {k: v for k, v in man.items() if k != "manifest_sha256"}
    core["sha256"] = {n: d for n, d in dict(man["sha256"]).items() if n not in embedding}
    text = json.dumps(core, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def _manifest_source(prefix: str, digest: str) -> str:
    """``<prefix>_manifest.c``: the manifest's own SHA-256 as a string the library returns."""
    return (
        f"/* {prefix}_manifest.c: generated by omnictrl.export_c. The SHA-256 of this export's manifest.json\n"
        " * (of its canonical JSON without manifest_sha256 and without the SHA-256 of this file and of\n"
        " * the library, which embed it); omnictrl.load_c refuses a manifest that does not hash to what\n"
        " * the library returns. */\n"
        f'#include "{prefix}.h"\n\n'
        f'const char* {prefix}_manifest_sha256(void) {{ return "{digest}"; }}\n'
    )


def _as_written(obj: dict) -> dict:
    """``obj`` as a reader gets it back from the file :func:`~omnictrl.fileio.write_json` writes
    (non-finite numbers null, and listed under its key)."""
    bad = nonfinite_paths(obj)
    return json.loads(dumps({**obj, NONFINITE_KEY: bad} if bad else obj))


def _is_digest(v: object) -> bool:
    return isinstance(v, str) and len(v) == 64 and set(v) <= _HEX


def _drop_others_write(path: Path) -> None:
    """Clear the group and other write bits of what export_c wrote (whatever the umask), so
    that load_c, which refuses files others may write, loads it."""
    mode = stat.S_IMODE(os.lstat(path).st_mode)
    if mode & 0o022:
        os.chmod(path, mode & ~0o022)


class ExportResult:
    """What :func:`export_c` wrote: the folder, the files and, when built, the library."""

    def __init__(self, out_dir: Path, kind: str, files: list[str], library: Path | None, harness: Path | None, build_time: float) -> None:
        self.out_dir, self.kind, self.files = out_dir, kind, files
        self.library, self.harness, self.build_time = library, harness, build_time
        self.prefix = "omnictrl_rti" if kind == "rti" else "omnictrl_vel"

    def __repr__(self) -> str:
        lib = f", library {self.library.name}" if self.library else ", not built"
        return f"ExportResult({self.kind} in {self.out_dir}: {len(self.files)} files{lib}, built in {self.build_time:.1f} s)"


def _c_num(v: float) -> str:
    if v == float("inf"):
        return "INFINITY"
    if v == float("-inf"):
        return "-INFINITY"
    return repr(float(v))


def _data_header(prefix: str, ex, precision: str, sizes: dict) -> str:
    guard = f"{prefix.upper()}_DATA_H"
    lines = [
        f"/* {prefix}_data.h: generated by omnictrl.export_c; the sizes, settings and tables of this export. */",
        f"#ifndef {guard}",
        f"#define {guard}",
        f'#include "{prefix}_gen.h"',
        "#include <math.h>",
        "typedef casadi_real oc_real;",
        f"#define OC_PRECISION_{precision.upper()} 1",
    ]
    for k, v in {**ex.defines, **sizes}.items():
        lines.append(f"#define {k} {v if isinstance(v, int) else '(' + _c_num(v) + ')'}")
    lines.append("#ifdef OC_DATA_TABLES")
    for name, (ctype, arr) in ex.tables.items():
        arr = np.asarray(arr).ravel()
        body = ", ".join(str(int(v)) for v in arr) if ctype == "int" else ", ".join(_c_num(v) for v in arr)
        lines.append(f"static const {ctype} {name}[{max(arr.size, 1)}] = {{{body if arr.size else '0'}}};")
    lines += ["#endif", "#endif", ""]
    return "\n".join(lines)


def _reference_text(ctrl, kind: str, T: float) -> str:
    """The controller's reference on its control grid, as the harness reads it."""
    from ..references import Lemniscate

    ref = ctrl.reference if ctrl.reference is not None else Lemniscate()
    N = ctrl.horizon if kind == "rti" else 0
    K = int(round(T / ctrl.dt))
    from ..controller import ReferenceWindow

    w = ReferenceWindow(ctrl.robot, ref, ctrl.dt, max(N, 1), T)
    X, U = w.tables(K + N)  # the tables the controller's own window slices
    out = [f"{K} {N} {ctrl.nu}"]
    out += [" ".join(repr(float(v)) for v in row) for row in X]
    out += [" ".join(repr(float(v)) for v in row) for row in U]
    return "\n".join(out) + "\n"


def _makefile(prefix: str, kind: str, flags: tuple[str, ...]) -> str:
    harness_def = "-DHARNESS_RTI" if kind == "rti" else ""
    qp_h = " omnictrl_qp.h omnictrl_obs.h" if kind == "rti" else ""
    return f"""# Builds the exported controller: the shared library and the closed-loop test harness.
CC ?= cc
CFLAGS ?= {' '.join(flags)}
SRC = {' '.join(_sources(prefix))}

all: lib{prefix}.so harness

# The library holds the SHA-256 of manifest.json ({prefix}_manifest.c); the harness does not need it.
lib{prefix}.so: $(SRC) {prefix}_manifest.c {prefix}.h {prefix}_data.h {prefix}_gen.h{qp_h}
\t$(CC) $(CFLAGS) -shared -o $@ $(SRC) {prefix}_manifest.c -lm

harness: harness.c $(SRC) {prefix}.h {prefix}_data.h {prefix}_gen.h{qp_h}
\t$(CC) $(CFLAGS) {harness_def} '-DCONTROLLER_HEADER="{prefix}.h"' -o $@ harness.c $(SRC) -lm {_WRAP}

run: harness
\t./harness reference.txt torques.csv

clean:
\trm -f lib{prefix}.so harness torques.csv

.PHONY: all run clean
"""


def _cmake(prefix: str, kind: str) -> str:
    harness_def = "HARNESS_RTI" if kind == "rti" else ""
    return f"""cmake_minimum_required(VERSION 3.10)
project({prefix} C)
set(CMAKE_C_STANDARD 99)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(SRC {' '.join(_sources(prefix))})
# The library holds the SHA-256 of manifest.json ({prefix}_manifest.c); the harness does not need it.
add_library({prefix} SHARED ${{SRC}} {prefix}_manifest.c)
target_link_libraries({prefix} m)
add_library({prefix}_static STATIC ${{SRC}} {prefix}_manifest.c)
set_target_properties({prefix}_static PROPERTIES POSITION_INDEPENDENT_CODE ON)
add_executable(harness harness.c ${{SRC}})
target_compile_definitions(harness PRIVATE {harness_def} CONTROLLER_HEADER="{prefix}.h")
target_link_libraries(harness m "{_WRAP}")
"""


def export_c(controller, out_dir: str | os.PathLike, *, precision: str = "double", build: bool = True, T: float = 20.0) -> ExportResult:
    """Write ``controller`` as a C99 library into ``out_dir`` and (by default) build it.

    Parameters
    ----------
    controller : NMPC or VelocityLoop
        An NMPC with the ``"rti"`` backend (no ``offset_free``, no ``time_budget``: an external
        torque offset goes through ``omnictrl_rti_set_disturbance``; the deadline is the
        real-time loop's) or a VelocityLoop. Model, horizon, weights and period are fixed in
        the generated code; limits and fallback settings are defaults of ``omnictrl_rti_config``.
    out_dir : path
        Folder for the sources, created if missing; files of an earlier export there are
        replaced (each atomically), nothing else in it is touched.
    precision : {"double", "float"}
        ``casadi_real`` of the generated code; ``"float"`` for boards without double hardware.
    build : bool
        Compile the library and the harness with the system C compiler (``CC``, else gcc, cc
        or clang), in a temporary folder, then move them into ``out_dir``.
    T : float
        Seconds of reference written to ``reference.txt`` for the harness (s).

    Returns
    -------
    ExportResult

    Raises
    ------
    ConfigError
        A controller that cannot be exported (naming the setting), a bad ``precision``, or
        ``build=True`` without a working C compiler (the compiler's first error line).
    """
    from ..velocity_loop import VelocityLoop

    precision = V.choice("precision", precision, _PRECISIONS)
    build = V.flag("build", build)
    T = V.positive("T", T, unit="s of reference for the harness")
    lim = getattr(controller, "limits", None)
    if isinstance(controller, VelocityLoop) and isinstance(lim, Limits) and lim.voltage_limited:
        raise ConfigError.field(
            "controller.limits.motor", f"a {lim.motor.v_bus:g} V supply",
            "a motor without a voltage bound (v_bus = inf) or none: the exported C velocity loop clips at tau_max only, "
            "not yet at the motor's voltage envelope (the Python VelocityLoop does)",
        )
    if precision == "float" and getattr(getattr(controller, "options", None), "obstacles", 0):
        # Measured: with a circle the float build's interior point lost definiteness at 70 of
        # 100 samples, fell back and collided (-15 mm); the double build kept 50 mm.
        raise ConfigError.field("precision", precision, "'double' for an NMPC with obstacle slots (in single precision its QP with "
                                "obstacle rows loses definiteness: it fell back at 70 % of the samples and collided)")
    if isinstance(controller, VelocityLoop):
        kind, prefix, ex = "velocity", "omnictrl_vel", _velocity.build(controller)
    else:
        kind, prefix, ex = "rti", "omnictrl_rti", _rti.build(controller)
    old = earlier_export(out_dir)
    new_folder = not os.path.lexists(os.fspath(out_dir)) if isinstance(out_dir, (str, os.PathLike)) and str(out_dir) else False
    out = V.output_dir("out_dir", out_dir)
    if new_folder:
        _drop_others_write(out)  # a folder made here is one load_c accepts, whatever the umask
    t0 = time.perf_counter()
    funcs, sizes = _functions_and_sizes(controller, ex)
    with tempfile.TemporaryDirectory(prefix="omnictrl-export-") as tmp:
        job = _Build(Path(tmp), kind, prefix)
        job.write_sources(controller, ex, funcs, sizes, precision, T)
        if build:
            job.find_compiler()
        manifest = job.build_and_hash(controller, ex, sizes, precision, build)
        job.install(out, manifest)
    hashes = manifest["sha256"]
    # An earlier export's files that this one did not write (another kind, or no build now).
    for name in old - set(hashes) - {"manifest.json"}:
        with contextlib.suppress(FileNotFoundError):
            (out / name).unlink()
    lib = harness = None
    if job.built:
        lib, harness = out / f"lib{prefix}.so", out / "harness"
    return ExportResult(out, kind, sorted([*job.files, *job.built, "manifest.json"]), lib, harness, time.perf_counter() - t0)


def _functions_and_sizes(controller, ex) -> tuple[list, dict]:
    """The Functions to generate (the export's, and the harness's plant ``oc_sim``) and their work sizes (``OC_SZ_*``)."""
    F = controller.robot.discrete(controller.dt, "rk4", getattr(getattr(controller, "options", None), "substeps", 1))
    xin, uin = F.mx_in(0), F.mx_in(1)
    sim = ca.Function("oc_sim", [xin, uin], [F(xin, uin)], ["x", "u"], ["x_next"])
    funcs = [*ex.functions, sim]
    sizes = {
        "OC_SZ_ARG": max(int(f.sz_arg()) for f in funcs), "OC_SZ_RES": max(int(f.sz_res()) for f in funcs),
        "OC_SZ_IW": max(1, max(int(f.sz_iw()) for f in funcs)), "OC_SZ_W": max(1, max(int(f.sz_w()) for f in funcs)),
    }
    return funcs, sizes


class _Build:
    """One export in a temporary folder: its sources written, compiled and hashed there, then
    moved into ``out_dir``."""

    def __init__(self, tmpd: Path, kind: str, prefix: str) -> None:
        self.tmpd, self.kind, self.prefix = tmpd, kind, prefix
        self.files: dict[str, str] = {}  # name -> text, in the order written
        self.built: dict[str, Path] = {}  # name -> the compiled file in tmpd
        self.cc: list[str] = []

    def write_sources(self, controller, ex, funcs: list, sizes: dict, precision: str, T: float) -> None:
        """Generate the CasADi code and write every source of the export into the folder."""
        tmpd, prefix, files = self.tmpd, self.prefix, self.files
        cg = ca.CodeGenerator(f"{prefix}_gen.c", {"with_header": True, "casadi_real": precision})
        for f in funcs:
            cg.add(f)
        cg.generate(str(tmpd) + os.sep)
        for name in (f"{prefix}_gen.c", f"{prefix}_gen.h"):
            files[name] = (tmpd / name).read_text()
        for name in (f"{prefix}.h", f"{prefix}.c", "harness.c", *(_QP_SOURCES if self.kind == "rti" else ())):
            text = (_CSRC / name if name.startswith("omnictrl_qp.") else _TEMPLATES / name).read_text()
            files[name] = ("#define OC_DATA_TABLES\n" + text) if name == f"{prefix}.c" else text
        files[f"{prefix}_data.h"] = _data_header(prefix, ex, precision, sizes)
        files["reference.txt"] = _reference_text(controller, self.kind, T)
        files["Makefile"] = _makefile(prefix, self.kind, EXPORT_FLAGS)
        files["CMakeLists.txt"] = _cmake(prefix, self.kind)
        for name, text in files.items():
            (tmpd / name).write_text(text)

    def find_compiler(self) -> None:
        """The system C compiler to build with; a ConfigError when there is none."""
        found, why = find_compiler()
        if found is None:
            raise ConfigError.field("build", True, f"a working C compiler ({why}); or build=False and build the sources yourself")
        self.cc = found

    def compile(self, target: str, cmd: list[str]) -> None:
        """Run one compile in the folder; a failure is a ConfigError with the compiler's first error line."""
        r = subprocess.run(cmd, cwd=self.tmpd, capture_output=True, text=True, timeout=600)
        if r.returncode != 0:
            first = next((ln for ln in r.stderr.splitlines() if "error" in ln), r.stderr.strip().splitlines()[-1] if r.stderr.strip() else "")
            raise ConfigError.field("build", target, f"a successful compile; {self.cc[0]} said: {first}")
        self.built[target] = self.tmpd / target

    def build_and_hash(self, controller, ex, sizes: dict, precision: str, build: bool) -> dict:
        """Build the harness, the manifest's own hash and the library holding it; the manifest."""
        tmpd, prefix, files, built, cc = self.tmpd, self.prefix, self.files, self.built, self.cc
        src = _sources(prefix)
        hdef = ["-DHARNESS_RTI"] if self.kind == "rti" else []
        # The harness does not hold the manifest's own hash, so its SHA-256 is part of what the
        # hash covers: it is built first.
        if build:
            self.compile("harness", [*cc, *EXPORT_FLAGS, *hdef, f'-DCONTROLLER_HEADER="{prefix}.h"', "-o", "harness", "harness.c", *src, "-lm", _WRAP])
        # The manifest without what depends on its own hash (as a reader will parse it), its
        # hash, and the source that compiles that hash into the library.
        core = _as_written({
            "omnictrl_export": MANIFEST_VERSION, "kind": self.kind, "prefix": prefix, "precision": precision,
            "casadi": ca.__version__, "flags": list(EXPORT_FLAGS), "built": build,
            "library": f"lib{prefix}.so" if build else None, "params": controller.robot.params.to_dict(),
            "controller": ex.summary, "sizes": sizes, "sha256": {name: sha256_file(tmpd / name) for name in [*files, *built]},
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        })
        digest = _manifest_digest(core)
        id_name = f"{prefix}_manifest.c"
        files[id_name] = _manifest_source(prefix, digest)
        (tmpd / id_name).write_text(files[id_name])
        if build:
            self.compile(f"lib{prefix}.so", [*cc, *EXPORT_FLAGS, "-shared", "-o", f"lib{prefix}.so", *src, id_name, "-lm"])
        hashes = {**core["sha256"], **{name: sha256_file(tmpd / name) for name in [id_name, *built] if name not in core["sha256"]}}
        manifest = {**core, "sha256": hashes, "manifest_sha256": digest}
        if sorted(hashes) != sorted(_file_names(prefix, build)) or _manifest_digest(manifest) != digest:
            raise RuntimeError("export_c: the manifest does not verify as load_c checks it (a bug)")
        return manifest

    def install(self, out: Path, manifest: dict) -> None:
        """Into ``out``, each file atomically; the manifest last, so a folder with a manifest is complete."""
        for name, text in self.files.items():
            write_text(out / name, text)
            _drop_others_write(out / name)
        for name, p in self.built.items():
            dst = out / name
            tmpdst = out / f".{name}.tmp-{os.getpid()}"
            shutil.copyfile(p, tmpdst)
            os.chmod(tmpdst, 0o755)
            os.replace(tmpdst, dst)
        write_json(out / "manifest.json", manifest)
        _drop_others_write(out / "manifest.json")


def _untouched(folder: Path, what: str) -> ConfigError:
    """The one-line error of an export that is not as export_c wrote it."""
    return ConfigError.field("path", str(folder), f"an untouched export of omnictrl.export_c ({what}: export again)")


def _folder_problem(folder: Path, uid: int) -> str:
    """'' when ``folder`` is a folder of ``uid`` that nobody else may write to or rename (its
    parents belong to ``uid`` or root, or are sticky like /tmp), else what is wrong, as the
    compiled-code cache (:func:`omnictrl.codegen.cache_dir`) requires of its folders."""
    try:
        st = folder.stat()  # a link the caller named is followed, as the cache does
    except OSError as exc:
        return f"it cannot be read: {exc.strerror}"
    if not stat.S_ISDIR(st.st_mode):
        return "it is not a folder"
    if st.st_uid != uid:
        return f"it is owned by uid {st.st_uid}, not by you, uid {uid}; code is loaded from it"
    if st.st_mode & 0o022:
        return f"its mode {stat.S_IMODE(st.st_mode):04o} lets others write to it: run `chmod go-w {folder}`"
    for parent in folder.resolve().parents:
        try:
            pst = parent.stat()
        except OSError as exc:
            return f"its parent {parent} cannot be read: {exc.strerror}"
        if pst.st_uid not in (0, uid) or (pst.st_mode & 0o022 and not pst.st_mode & stat.S_ISVTX):
            return (f"its parent {parent} may be changed by others, owner uid {pst.st_uid}, mode {stat.S_IMODE(pst.st_mode):04o}: "
                    "use a folder under one only you can write to")
    return ""


def _read_manifest(folder: Path) -> dict:
    """The export's manifest, verified on its own (step 2 of :func:`load_c`): a regular file of
    yours, of this version and a known kind, listing exactly the files export_c writes under
    plain names, naming the folder's own library, and hashing to the ``manifest_sha256`` it
    records. What it returns is the dict parsed from the bytes that were hashed."""
    why = safe_file(folder / "manifest.json", os.getuid())
    if why:
        raise ConfigError.field("path", str(folder), f"an export folder with a manifest.json of yours ({why})")
    try:
        man = json.loads((folder / "manifest.json").read_bytes(), parse_constant=_no_constant)
        if not isinstance(man, dict) or not isinstance(man["sha256"], dict) or not all(isinstance(man[k], str) for k in ("kind", "prefix")):
            raise TypeError("not an object with a sha256 object, a kind and a prefix")
    except (OSError, ValueError, KeyError, TypeError):
        raise ConfigError.field("path", str(folder), "an export folder written by omnictrl.export_c (manifest.json unreadable)") from None
    version = man.get("omnictrl_export")
    if version != MANIFEST_VERSION:
        old = " (version 1 does not record its own SHA-256)" if version == 1 else ""
        raise ConfigError.field("manifest.json", version, f"an omnictrl export of version {MANIFEST_VERSION}{old}: export again")
    kind, prefix, built = man["kind"], man["prefix"], man.get("built")
    if kind not in _PREFIX:
        raise _untouched(folder, f"manifest.json names kind {kind!r}, not one of {', '.join(map(repr, _PREFIX))}")
    if prefix != _PREFIX[kind]:
        raise _untouched(folder, f"manifest.json names prefix {prefix!r}, not {_PREFIX[kind]!r} of a {kind} export")
    if not isinstance(built, bool):
        raise _untouched(folder, f"manifest.json has built = {built!r}, not true or false")
    listed = man["sha256"]
    for name, digest in listed.items():
        if not isinstance(name, str) or not name or Path(name).name != name or "/" in name or "\\" in name or name in (".", ".."):
            raise _untouched(folder, f"manifest.json lists {name!r}, which is not a file name inside the export folder")
        if not _is_digest(digest):
            raise _untouched(folder, f"manifest.json gives {name} the SHA-256 {digest!r}, not 64 hex digits")
    expected = _file_names(prefix, built)
    if set(listed) != set(expected):
        extra, missing = sorted(set(listed) - set(expected)), sorted(set(expected) - set(listed))
        what = "; ".join(([f"lists {', '.join(extra)}, which export_c does not write"] if extra else [])
                         + ([f"does not list {', '.join(missing)}"] if missing else []))
        raise _untouched(folder, f"manifest.json {what}")
    lib = man.get("library")
    want = f"lib{prefix}.so" if built else None
    if lib != want:
        raise _untouched(folder, f"manifest.json names the library {lib!r}, not {want!r} of this folder")
    recorded = man.get("manifest_sha256")
    if not _is_digest(recorded):
        raise _untouched(folder, f"manifest.json records manifest_sha256 = {recorded!r}, not 64 hex digits")
    if _manifest_digest(man) != recorded:
        raise _untouched(folder, f"manifest.json was edited after export: its content hashes to {_manifest_digest(man)[:16]}..., "
                                 f"it records {recorded[:16]}...")
    return man


def _no_constant(name: str):
    raise ValueError(f"{name} is not strict JSON")


def _verified_files(folder: Path, man: dict, *, own_build: bool) -> bytes | None:
    """Step 3 of :func:`load_c`: every file the manifest lists is a regular file of yours that
    others cannot write to and matches its SHA-256, and the manifest source is the one for the
    manifest's hash. Returns the library's bytes (those that were hashed), or None for
    ``own_build`` (the built files are then not checked: a build of your own replaces them)."""
    uid = os.getuid()
    prefix, digest = man["prefix"], man["manifest_sha256"]
    lib_name = f"lib{prefix}.so"
    data = None
    for name in _file_names(prefix, man["built"]):
        if own_build and name in (lib_name, "harness"):
            continue
        f = folder / name
        why = safe_file(f, uid)
        if why:
            if name == lib_name:
                raise ConfigError.field("library", str(f), f"a regular file of yours, not writable by others ({why})")
            raise ConfigError.field("path", str(folder), f"an export whose files are regular files of yours that only you can write to ({why})")
        try:
            content = f.read_bytes()
        except OSError as exc:
            raise _untouched(folder, f"{name} cannot be read ({exc.strerror})") from None
        if hashlib.sha256(content).hexdigest() != man["sha256"][name]:
            if name == lib_name:
                raise ConfigError.field("library", str(f), "the SHA-256 recorded in manifest.json (modified or rebuilt: export again)")
            raise _untouched(folder, f"{name} differs from its SHA-256 in manifest.json, so it was modified after export")
        if name == f"{prefix}_manifest.c" and content != _manifest_source(prefix, digest).encode():
            raise _untouched(folder, f"{name} is not the source of the manifest's SHA-256 {digest[:16]}...")
        if name == lib_name:
            data = content
    return data


def load_c(path: str | os.PathLike, *, reference=None, library: str | os.PathLike | None = None, qp_max_iter: int | None = None) -> CController:
    """Load an exported, built controller as a :class:`CController` (the Controller protocol:
    ``closed_loop`` and ``omnictrl.realtime.run`` drive it like the Python one).

    Nothing of the export runs before it is verified: the folder is yours and private, the
    manifest hashes to its own recorded SHA-256, every file matches the manifest, and only then
    is the library loaded, whose compiled-in ``<prefix>_manifest_sha256()`` must equal the
    manifest's hash (see the module docstring for the steps).

    Parameters
    ----------
    path : path
        The export folder (or its ``manifest.json`` or library).
    reference : Reference or Trajectory, optional
        What to track (settable later with ``set_reference``).
    library : path, optional
        A library you built yourself from the folder's sources (its ``Makefile`` or
        ``CMakeLists.txt``, e.g. after ``export_c(..., build=False)``). Its bytes cannot be
        checked against the manifest, so instead every other file of the export must match the
        manifest's SHA-256, the library and its folder must be yours and not writable by
        others, and the library must return the manifest's SHA-256 (it does when built from
        these sources) and match its sizes, precision and wheel count. It is loaded before
        those last checks: a library you name is trusted to be yours. Omitted: the library
        export_c built, verified by its SHA-256 before it is loaded.
    qp_max_iter : int, optional
        The iteration cap of each of the RTI step's bounded QPs (``omnictrl_rti_config.qp_max_iter``,
        1 to :data:`MAX_QP_ITER`); default the export's (``omnictrl.export._rti.QP_MAX_ITER``).
        The step's worst case is this many interior-point iterations per RTI iteration
        (``MPCOptions.rti_iterations``); below about 15 a cold start is seldom certified.

    Raises
    ------
    ConfigError
        One line naming the file and what is wrong, if the folder or a file is not yours or
        others may write to it, the folder is not an export of this version, the manifest was
        edited or names a file outside the folder, a file does not match its SHA-256, or the
        library does not load or was built for another manifest. A library of the export is
        never loaded then.
    """
    if not isinstance(path, (str, os.PathLike)) or not str(path):
        raise ConfigError.field("path", path, "an export folder written by omnictrl.export_c")
    if qp_max_iter is not None:
        qp_max_iter = V.integer("qp_max_iter", qp_max_iter, minimum=1, maximum=MAX_QP_ITER)
    p = Path(os.fspath(path))
    folder = p if p.is_dir() else p.parent
    if not p.exists() or not folder.is_dir():
        raise ConfigError.field("path", str(path), "an existing export folder written by omnictrl.export_c")
    why = _folder_problem(folder, os.getuid())
    if why:
        raise ConfigError.field("path", str(folder), f"an export folder only you can write to ({why})")
    man = _read_manifest(folder)
    if library is None:
        if not man["built"]:
            raise ConfigError.field(
                "path", str(folder), "an export folder written by omnictrl.export_c with build=True (its manifest lists no library; "
                "for your own build give load_c(..., library=PATH))"
            )
        data = _verified_files(folder, man, own_build=False)
    else:
        data = _own_build(folder, man, library)
    if qp_max_iter is not None and man.get("kind") != "rti":
        raise ConfigError.field("qp_max_iter", qp_max_iter, "None for a VelocityLoop export (it has no QP)")
    return CController(man, data, reference=reference, qp_max_iter=qp_max_iter)


def to_c(controller, *, qp_max_iter: int | None = None, precision: str = "double") -> CController:
    """``controller`` compiled to C and loaded back: the exported step behind the Python API.

    The same as :func:`export_c` into a private temporary folder, then :func:`load_c` and the
    folder removed (the loaded library is a private copy of its verified bytes): nothing is
    written where you work. For Python users of the bounded step (an RTI NMPC's QP with its
    iteration cap, docs/deployment.rst): the returned :class:`CController` is a controller as
    the NMPC is (``closed_loop``, ``omnictrl.realtime.run``), with the C step's own fallback
    chain. Building takes a few seconds (a C compiler is needed).

    Parameters
    ----------
    controller : NMPC or VelocityLoop
        What :func:`export_c` accepts (the RTI backend, no ``offset_free``); its reference and
        obstacles, if it has them, are kept (the C step takes circles moving in straight lines
        and walls: :meth:`CController.set_obstacles`).
    qp_max_iter : int, optional
        The bounded QP's iteration cap (as :func:`load_c`).
    precision : {"double", "float"}
        As :func:`export_c`.

    Returns
    -------
    CController

    Raises
    ------
    ConfigError
        A controller that cannot be exported (naming the setting), or no working C compiler.
    """
    from ..velocity_loop import VelocityLoop

    if qp_max_iter is not None:  # refused before the build, not after it
        qp_max_iter = V.integer("qp_max_iter", qp_max_iter, minimum=1, maximum=MAX_QP_ITER)
        if isinstance(controller, VelocityLoop):
            raise ConfigError.field("qp_max_iter", qp_max_iter, "None for a VelocityLoop (it has no QP)")
    held = list(getattr(controller, "obstacles", None) or ()) if not isinstance(controller, VelocityLoop) else []
    check_c_obstacles(held)  # refused before the build, not after it
    with tempfile.TemporaryDirectory(prefix="omnictrl-to-c-") as tmp:
        folder = Path(tmp) / "export"
        export_c(controller, folder, precision=precision)
        c = load_c(folder, reference=getattr(controller, "reference", None), qp_max_iter=qp_max_iter)
    if held:
        c.set_obstacles(held)
    return c


def _own_build(folder: Path, man: dict, library) -> bytes:
    """The bytes of a library the user built from the export's sources, after every other
    file of the export and the library's own file and folder are checked."""
    if not isinstance(library, (str, os.PathLike)) or not str(library):
        raise ConfigError.field("library", library, "the path of a library built from the export's sources")
    _verified_files(folder, man, own_build=True)
    lib = Path(os.fspath(library))
    why = safe_file(lib, os.getuid())
    if why:
        raise ConfigError.field("library", str(lib), f"a regular file of yours, not writable by others ({why})")
    why = _folder_problem(lib.parent if str(lib.parent) else Path("."), os.getuid())
    if why:
        raise ConfigError.field("library", str(lib), f"a library in a folder only you can write to (its folder: {why})")
    return lib.read_bytes()
