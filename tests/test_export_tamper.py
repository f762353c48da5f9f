"""Tampering with an exported controller (issue 21, findings 5, 6 and 12): every file of an
export, every field of its manifest that the Python side reads, the library's name and its
folder. Each is refused by ``load_c`` with one line (a ConfigError naming the file and what is
wrong) before the library runs, or, for an edit that also rewrites the manifest's recorded
hash, by the hash compiled into the library. An untouched export loads and gives the same
torques as the one it was copied from and as the Python controller."""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import omnictrl as oc
from omnictrl import export
from omnictrl.codegen import find_compiler, sha256_file
from omnictrl.export import export_c, load_c

from .conftest import one_line_error

CC, WHY = find_compiler()
pytestmark = pytest.mark.skipif(CC is None and not os.environ.get("CI"), reason=f"no C compiler: {WHY}")

REF = oc.Lemniscate()
ROBOT = oc.OmniRobot()
GAINS = oc.PIGains(0.05, 0.8)
ROOT = os.geteuid() == 0


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    """Built exports to copy and tamper with: an RTI NMPC, the same NMPC with half the torque
    (another library of the same kind and size), and a VelocityLoop."""
    base = tmp_path_factory.mktemp("originals")
    export_c(oc.NMPC(ROBOT, horizon=5, dt=0.05, reference=REF), base / "rti")
    half = oc.OmniRobot(oc.RobotParams().replace(limits=oc.Limits(tau_max=0.3, omega_max=25.0)))
    export_c(oc.NMPC(half, horizon=5, dt=0.05), base / "rti_other")
    export_c(oc.VelocityLoop(ROBOT, GAINS, dt=0.005), base / "vel")
    return base


def _copy(exports: Path, kind: str, dst: Path) -> Path:
    shutil.copytree(exports / kind, dst)
    os.chmod(dst, 0o755)
    return dst


_refused = one_line_error


def _manifest(d: Path) -> dict:
    return json.loads((d / "manifest.json").read_text())


def _write_manifest(d: Path, m: dict) -> None:
    (d / "manifest.json").write_text(json.dumps(m, indent=2))


def _edit_manifest(fn, *, rehash: bool = False, forge: bool = False):
    """A tampering: ``fn(manifest)``, then (``rehash``) the recorded hash made to match, and
    (``forge``) ``<prefix>_manifest.c`` rewritten for it with its SHA-256 relisted: then only
    the hash compiled into the library is left to tell."""

    def go(d: Path, exports: Path) -> None:
        m = _manifest(d)
        fn(m)
        if rehash or forge:
            m["manifest_sha256"] = export._manifest_digest(m)
        if forge:
            name = f"{m['prefix']}_manifest.c"
            (d / name).write_text(export._manifest_source(m["prefix"], m["manifest_sha256"]))
            m["sha256"][name] = sha256_file(d / name)
        _write_manifest(d, m)

    return go


def _append(name: str, text: bytes = b"\n/* edited */\n"):
    def go(d: Path, exports: Path) -> None:
        with open(d / name, "ab") as fh:
            fh.write(text)

    return go


def _append_and_relist(name: str):
    """Edit a file and write its new SHA-256 into the manifest (not its recorded own hash)."""

    def go(d: Path, exports: Path) -> None:
        _append(name, b"\n/* edited */\n" if name != "harness" else b"\0")(d, exports)
        m = _manifest(d)
        m["sha256"][name] = sha256_file(d / name)
        _write_manifest(d, m)

    return go


def _replace_library(source: str):
    """The library replaced by ``source`` (a file of another export, or of this one) and its
    SHA-256 in the manifest updated to match: only the hash in the library can tell."""

    def go(d: Path, exports: Path) -> None:
        kind, _, name = source.partition("/")
        shutil.copyfile(exports / kind / name, d / "libomnictrl_rti.so")
        m = _manifest(d)
        m["sha256"]["libomnictrl_rti.so"] = sha256_file(d / "libomnictrl_rti.so")
        _write_manifest(d, m)

    return go


def _symlink_out(name: str):
    """A file replaced by a link to an identical copy outside the folder."""

    def go(d: Path, exports: Path) -> None:
        outside = d.parent / f"outside-{name}"
        shutil.copyfile(d / name, outside)
        (d / name).unlink()
        (d / name).symlink_to(outside)

    return go


def _chmod(name: str | None, bits: int):
    def go(d: Path, exports: Path) -> None:
        p = d if name is None else d / name
        os.chmod(p, os.stat(p).st_mode & 0o777 | bits)

    return go


def _library_elsewhere(d: Path, exports: Path) -> None:
    """The manifest names a library in another folder, listed with its right SHA-256."""
    m = _manifest(d)
    m["library"] = "../orig/libomnictrl_rti.so"
    m["sha256"]["../orig/libomnictrl_rti.so"] = m["sha256"].pop("libomnictrl_rti.so")
    _write_manifest(d, m)
    shutil.copytree(exports / "rti", d.parent / "orig")


RTI_FILES = ["omnictrl_rti.c", "omnictrl_rti.h", "omnictrl_rti_data.h", "omnictrl_rti_gen.c", "omnictrl_rti_gen.h", "omnictrl_rti_manifest.c",
             "harness.c", "reference.txt", "Makefile", "CMakeLists.txt", "harness"]

# (id, export copied, tampering, what the one-line error must say)
TAMPER = [
    # Finding 12: every file of the export, not only the library, matches the manifest.
    *[(f"edit {n}", "rti", _append(n, b"\0" if n == "harness" else b"\n/* edited */\n"), f"{n} differs from its SHA-256 in manifest.json") for n in RTI_FILES],
    ("edit omnictrl_vel.c", "vel", _append("omnictrl_vel.c"), "omnictrl_vel.c differs from its SHA-256"),
    ("edit omnictrl_vel_data.h", "vel", _append("omnictrl_vel_data.h"), "omnictrl_vel_data.h differs from its SHA-256"),
    # ... also when its new SHA-256 is written into the manifest.
    ("edit omnictrl_rti.c and relist it", "rti", _append_and_relist("omnictrl_rti.c"), "manifest.json was edited after export"),
    ("edit omnictrl_rti_manifest.c and relist it", "rti", _append_and_relist("omnictrl_rti_manifest.c"), "omnictrl_rti_manifest.c is not the source of the manifest's SHA-256"),
    ("edit harness and relist it", "rti", _append_and_relist("harness"), "manifest.json was edited after export"),
    ("source is a link out of the folder", "rti", _symlink_out("omnictrl_rti_gen.c"), "omnictrl_rti_gen.c is not a regular file"),
    ("source g+w", "rti", _chmod("omnictrl_rti.c", 0o020), "omnictrl_rti.c is writable by others (mode 0664)"),
    ("header o+w", "rti", _chmod("omnictrl_rti_data.h", 0o002), "omnictrl_rti_data.h is writable by others"),
    ("source missing", "rti", lambda d, e: (d / "omnictrl_rti_gen.h").unlink(), "omnictrl_rti_gen.h is missing"),
    # Finding 5: the manifest itself.
    ("manifest tau_max 60", "rti", _edit_manifest(lambda m: m["controller"].update(tau_max=60.0)), "manifest.json was edited after export"),
    ("manifest dt 0.01", "rti", _edit_manifest(lambda m: m["controller"].update(dt=0.01)), "manifest.json was edited after export"),
    ("manifest params.m 110", "rti", _edit_manifest(lambda m: m["params"].update(m=110.0)), "manifest.json was edited after export"),
    ("velocity manifest kp", "vel", _edit_manifest(lambda m: m["controller"].update(kp=0.5)), "manifest.json was edited after export"),
    ("manifest tau_max 60, its hash rewritten", "rti", _edit_manifest(lambda m: m["controller"].update(tau_max=60.0), rehash=True),
     "omnictrl_rti_manifest.c is not the source of the manifest's SHA-256"),
    ("manifest tau_max 60, forged", "rti", _edit_manifest(lambda m: m["controller"].update(tau_max=60.0), forge=True),
     "the library built for this manifest.json"),
    ("manifest dt 0.01, forged", "rti", _edit_manifest(lambda m: m["controller"].update(dt=0.01), forge=True), "the library built for this manifest.json"),
    ("manifest params.m 110, forged", "rti", _edit_manifest(lambda m: m["params"].update(m=110.0), forge=True), "the library built for this manifest.json"),
    ("velocity manifest kp, forged", "vel", _edit_manifest(lambda m: m["controller"].update(kp=0.5), forge=True), "the library built for this manifest.json"),
    ("manifest drops a file's SHA-256, forged", "rti", _edit_manifest(lambda m: m["sha256"].pop("omnictrl_rti.c"), forge=True), "does not list omnictrl_rti.c"),
    ("edit a source, relist it, forged", "rti", lambda d, e: (_append_and_relist("omnictrl_rti_data.h")(d, e), _edit_manifest(lambda m: None, forge=True)(d, e)),
     "the library built for this manifest.json"),
    ("manifest without manifest_sha256", "rti", _edit_manifest(lambda m: m.pop("manifest_sha256")), "records manifest_sha256 = None"),
    ("manifest of version 1", "rti", _edit_manifest(lambda m: m.update(omnictrl_export=1)), "version 2"),
    ("manifest kind velocity", "rti", _edit_manifest(lambda m: m.update(kind="velocity")), "prefix 'omnictrl_rti', not 'omnictrl_vel'"),
    ("manifest sha256 as a list", "rti", _edit_manifest(lambda m: m.update(sha256=list(m["sha256"].items()))), "manifest.json unreadable"),
    ("manifest with NaN", "rti", lambda d, e: (d / "manifest.json").write_text(re.sub(r'"tau_max": [0-9.e+-]+', '"tau_max": NaN', (d / "manifest.json").read_text(), count=1)),
     "manifest.json unreadable"),
    # The library: named by the manifest only as the folder's own file, and the right one.
    ("library names another file", "rti", _edit_manifest(lambda m: m.update(library="harness")), "names the library 'harness', not 'libomnictrl_rti.so'"),
    ("library names an absolute path", "rti", _edit_manifest(lambda m: m.update(library="/usr/lib/libm.so.6")), "names the library '/usr/lib/libm.so.6'"),
    ("library path ../", "rti", _library_elsewhere, "lists '../orig/libomnictrl_rti.so', which is not a file name inside the export folder"),
    ("manifest lists an extra file", "rti", _edit_manifest(lambda m: m["sha256"].update({"other.so": m["sha256"]["harness"]})), "lists other.so, which export_c does not write"),
    ("library of another RTI export", "rti", _replace_library("rti_other/libomnictrl_rti.so"), "the library built for this manifest.json"),
    ("library of a velocity export", "rti", _replace_library("vel/libomnictrl_vel.so"), "it has no omnictrl_rti_manifest_sha256"),
    ("library not a shared library", "rti", _replace_library("rti/reference.txt"), "a shared library that loads"),
    # Finding 6: the folder.
    ("folder g+w", "rti", _chmod(None, 0o020), "its mode 0775 lets others write to it"),
    ("folder o+w", "rti", _chmod(None, 0o002), "its mode 0757 lets others write to it"),
]


@pytest.mark.parametrize("label, kind, tamper, match", TAMPER, ids=[r[0] for r in TAMPER])
def test_a_tampered_export_is_refused_in_one_line(label, kind, tamper, match, exports, tmp_path):
    d = _copy(exports, kind, tmp_path / "e")
    tamper(d, exports)
    _refused(lambda: load_c(d, reference=REF), match)


def test_a_parent_others_may_write_to_is_refused(exports, tmp_path):
    shared = tmp_path / "shared"
    shared.mkdir()
    d = _copy(exports, "rti", shared / "e")
    os.chmod(shared, 0o777)  # not sticky: anyone could rename the export and put another in its place
    try:
        _refused(lambda: load_c(d), f"its parent {shared} may be changed by others")
        os.chmod(shared, 0o1777)  # sticky, like /tmp: nobody can rename what is yours
        assert load_c(d).N == 5
    finally:
        os.chmod(shared, 0o755)


def test_a_folder_or_file_of_another_owner_is_refused(exports, tmp_path, monkeypatch):
    """As root the owner is changed for real; otherwise the owner check is given a different
    current user (os.getuid) than the one that owns the files, which is what it compares."""
    d = _copy(exports, "rti", tmp_path / "e")
    if ROOT:
        os.chown(d / "omnictrl_rti.c", 12345, -1)
        _refused(lambda: load_c(d), "omnictrl_rti.c is owned by uid 12345")
        os.chown(d / "omnictrl_rti.c", 0, -1)
        os.chown(d, 12345, -1)
        _refused(lambda: load_c(d), "it is owned by uid 12345, not by you")
    else:
        me = os.getuid()
        monkeypatch.setattr(os, "getuid", lambda: me + 1)
        _refused(lambda: load_c(d), f"it is owned by uid {me}, not by you, uid {me + 1}")


def test_the_command_line_refuses_a_tampered_export_in_one_line(exports, tmp_path, capsys):
    from omnictrl.cli import main

    d = _copy(exports, "vel", tmp_path / "e")
    _edit_manifest(lambda m: m["controller"].update(dt=0.05))(d, exports)
    rc = main(["run", "--connect", "udp://127.0.0.1:5600", "--controller", "c", "--library", str(d), "--rate", "20",
               "--startup-timeout", "0.3", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "manifest.json was edited after export" in err[0], err
    assert "Traceback" not in err[0] and not (tmp_path / "o").exists()


# ------------------------------------------------------------------------------ your own build
@pytest.fixture(scope="module")
def own_builds(tmp_path_factory):
    """Two source-only velocity exports (different gains), each built with its Makefile."""
    base = tmp_path_factory.mktemp("own")
    for name, gains in (("a", GAINS), ("b", oc.PIGains(0.1, 1.0))):
        export_c(oc.VelocityLoop(ROBOT, gains, dt=0.005), base / name, build=False)
        r = subprocess.run(["make", "-s", "libomnictrl_vel.so"], cwd=base / name, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
    return base


def test_your_own_build_is_checked_against_the_manifest_too(own_builds, tmp_path):
    a = tmp_path / "a"
    shutil.copytree(own_builds / "a", a)
    assert load_c(a, library=a / "libomnictrl_vel.so").kind == "velocity"
    # A library built from another export's sources.
    _refused(lambda: load_c(a, library=own_builds / "b" / "libomnictrl_vel.so"), "the library built for this manifest.json")
    # A library in a folder others may write to.
    shared = tmp_path / "shared"
    shared.mkdir(mode=0o777)
    os.chmod(shared, 0o777)
    shutil.copyfile(a / "libomnictrl_vel.so", shared / "lib.so")
    _refused(lambda: load_c(a, library=shared / "lib.so"), "its folder: its mode 0777 lets others write to it")
    # Every file but the built ones is checked, the Makefile too.
    with open(a / "Makefile", "a") as fh:
        fh.write("# edited\n")
    _refused(lambda: load_c(a, library=a / "libomnictrl_vel.so"), "Makefile differs from its SHA-256")


# ------------------------------------------------------------------------------ what still loads
def _torques(ctrl, T):
    return oc.closed_loop(ROBOT, ctrl, REF, T).commanded


def test_an_untouched_copy_loads_and_gives_the_same_torques(exports, tmp_path):
    d = _copy(exports, "rti", tmp_path / "e")
    u_copy = _torques(load_c(d, reference=REF), 5.0)
    assert np.array_equal(u_copy, _torques(load_c(exports / "rti", reference=REF), 5.0))
    assert np.abs(u_copy - _torques(oc.NMPC(ROBOT, horizon=5, dt=0.05), 5.0)).max() <= 1e-6
    v = _copy(exports, "vel", tmp_path / "v")
    assert np.abs(_torques(load_c(v, reference=REF), 2.0) - _torques(oc.VelocityLoop(ROBOT, GAINS, dt=0.005), 2.0)).max() <= 1e-12
    # Through a link to the folder, as the cache accepts one; by its manifest or library path.
    (tmp_path / "link").symlink_to(d)
    for p in (tmp_path / "link", d / "manifest.json", d / "libomnictrl_rti.so"):
        assert load_c(p).N == 5


def test_the_manifest_records_its_own_hash_which_covers_every_file_but_two(exports):
    d = exports / "rti"
    m = _manifest(d)
    assert m["omnictrl_export"] == 2 and m["manifest_sha256"] == export._manifest_digest(m)
    assert set(m["sha256"]) == set(export._file_names("omnictrl_rti", True))
    assert (d / "omnictrl_rti_manifest.c").read_text() == export._manifest_source("omnictrl_rti", m["manifest_sha256"])
    for name in m["sha256"]:  # each file's SHA-256 is covered, but those of the two that hold the hash
        changed = {**m, "sha256": {**m["sha256"], name: "0" * 64}}
        assert (export._manifest_digest(changed) == m["manifest_sha256"]) == (name in ("omnictrl_rti_manifest.c", "libomnictrl_rti.so")), name
    assert load_c(d).manifest["manifest_sha256"] == m["manifest_sha256"]


@contextlib.contextmanager
def _umask(mask: int):
    old = os.umask(mask)
    try:
        yield
    finally:
        os.umask(old)


def test_an_export_made_under_umask_002_loads(tmp_path):
    """export_c clears group and other write on what it writes, so load_c accepts it."""
    with _umask(0o002):
        export_c(oc.VelocityLoop(ROBOT, GAINS, dt=0.005), tmp_path / "new")
    modes = {p.name: p.stat().st_mode & 0o777 for p in [tmp_path / "new", *(tmp_path / "new").iterdir()]}
    assert not any(m & 0o022 for m in modes.values()), modes
    assert load_c(tmp_path / "new").kind == "velocity"


def test_export_replaces_a_version_1_export(exports, tmp_path):
    d = _copy(exports, "vel", tmp_path / "e")
    m = _manifest(d)
    m["omnictrl_export"] = 1
    _write_manifest(d, m)
    export_c(oc.NMPC(ROBOT, horizon=5, dt=0.05), d, build=False)
    assert _manifest(d)["kind"] == "rti" and not (d / "omnictrl_vel.c").exists()
