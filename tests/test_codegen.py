"""Compiled code: same values as the VM, a verified cache, nothing outside it, never a crash.

The planted-library tests build a tiny shared library whose constructor writes a marker file,
put it where an unsafe loader would pick it up (the working folder, in place of each cached
binary) and check that the marker never appears and the run still succeeds by rebuilding.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import omnictrl as oc
from omnictrl import codegen
from omnictrl.codegen import CacheError, build_nlpsol, cache_entries, clear_cache, compile_function, prune_cache

# CI has a compiler: there a missing one fails these tests rather than skipping them.
needs_cc = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None and not os.environ.get("CI"), reason="no C compiler")


@pytest.fixture(autouse=True)
def _fresh_warnings():
    codegen._warned.clear()
    codegen._failed.clear()
    yield
    codegen._warned.clear()
    codegen._failed.clear()


def _entries(root: Path) -> list[Path]:
    return sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))


def _tiny_nlp():
    import casadi as ca

    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 2)
    return {"x": x, "p": p, "f": ca.sumsqr(x - p), "g": x[0] + x[1]}


def _plant_library(tmp_path: Path, marker: Path) -> Path:
    src = tmp_path / "evil.c"
    src.write_text(
        textwrap.dedent(
            f"""
            #include <stdio.h>
            __attribute__((constructor)) static void planted(void) {{
                FILE *f = fopen("{marker}", "w");
                if (f) {{ fputs("ran", f); fclose(f); }}
            }}
            """
        )
    )
    lib = tmp_path / "evil.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-o", str(lib), str(src)], check=True)
    return lib


@needs_cc
def test_compiled_step_equals_vm_and_is_cached(robot3, tmp_path):
    F = robot3.discrete(0.01, "rk4", 2)
    Fc = compile_function(F, cache_dir=tmp_path)
    (entry,) = _entries(tmp_path)
    man = json.loads((entry / "manifest.json").read_text())
    assert set(man) >= {"key", "sha256", "casadi", "compiler", "flags", "built", "build_seconds"}
    assert Fc.name_in() == ["x", "tau"]
    rng = np.random.default_rng(0)
    for _ in range(20):
        x, u = rng.normal(size=6), rng.normal(size=3)
        np.testing.assert_allclose(np.asarray(Fc(x, u)), np.asarray(F(x, u)), rtol=1e-14, atol=1e-15)
    mtime = (entry / "lib.so").stat().st_mtime_ns
    compile_function(F, cache_dir=tmp_path)  # second time: verified and loaded, not rebuilt
    assert (entry / "lib.so").stat().st_mtime_ns == mtime


@needs_cc
def test_compiled_simulation_matches(robot3):
    x0 = np.array([0, 0, 0, 0.3, 0.1, 0.5])
    tau = np.array([0.05, -0.02, 0.03])
    a = oc.simulate(robot3, x0, tau, T=1.0, dt=1e-3)
    b = oc.simulate(robot3, x0, tau, T=1.0, dt=1e-3, compiled=True)
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-13)


@needs_cc
def test_compiled_nlpsol_equals_vm(tmp_path):
    nlp = _tiny_nlp()
    opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"}
    a = build_nlpsol("t", "ipopt", nlp, opts, compiled=False)
    b = build_nlpsol("t", "ipopt", nlp, opts, compiled=True, cache_dir=tmp_path)
    ra, rb = a(x0=0, p=[1.0, 2.0], lbg=-1, ubg=1), b(x0=0, p=[1.0, 2.0], lbg=-1, ubg=1)
    np.testing.assert_allclose(np.asarray(rb["x"]), np.asarray(ra["x"]), atol=1e-10)
    assert float(ra["x"][0] + ra["x"][1]) == pytest.approx(1.0, abs=1e-7)  # the constraint binds
    assert len(_entries(tmp_path)) == 1


@pytest.mark.parametrize("cc", ["false", "/nonexistent/cc"])
def test_broken_or_missing_compiler_falls_back_to_vm(robot3, tmp_path, monkeypatch, caplog, cc):
    monkeypatch.setenv("CC", cc)
    F = robot3.discrete(0.02)
    with caplog.at_level(logging.WARNING, logger="omnictrl.codegen"):
        Fc = compile_function(F, cache_dir=tmp_path)
        compile_function(F, cache_dir=tmp_path)  # warned once only
        S = build_nlpsol("t", "ipopt", _tiny_nlp(), {"print_time": False, "ipopt.print_level": 0}, compiled=True, cache_dir=tmp_path)
    assert Fc is F
    assert float(S(x0=0, p=[0.2, 0.3], lbg=-1, ubg=1)["f"]) == pytest.approx(0.0, abs=1e-12)
    assert _entries(tmp_path) == []
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert 1 <= len(warnings) <= 2 and all("CasADi VM" in r.getMessage() for r in warnings)


def test_cli_without_compiler_warns_and_runs(tmp_path):
    env = dict(os.environ, CC="/nonexistent", OMNICTRL_CACHE=str(tmp_path / "cache"), MPLBACKEND="Agg")
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "omnictrl", "mpc", "--T", "0.5", "--horizon", "5", "--out", str(out)],
        capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr and "CasADi VM" in proc.stderr


def test_cache_folder_created_private_and_unsafe_ones_refused(tmp_path):
    root = codegen.cache_dir(tmp_path / "new" / "cache")
    assert stat.S_IMODE(root.stat().st_mode) == 0o700
    os.chmod(root, 0o777)
    with pytest.raises(CacheError, match="chmod 700"):
        codegen.cache_dir(root)
    os.chmod(root, 0o700)
    if os.getuid() == 0:  # can hand the folder to another user only as root
        os.chown(root, 65534, 65534)
        with pytest.raises(CacheError, match="owned by uid 65534"):
            codegen.cache_dir(root)
        os.chown(root, 0, 0)
    codegen.cache_dir(root)  # fine again


@needs_cc
def test_planted_library_is_never_loaded(robot3, tmp_path, monkeypatch):
    marker = tmp_path / "MARKER"
    evil = _plant_library(tmp_path, marker)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    # Where CasADi's JIT used to leave and later re-load its libraries: the working folder.
    for name in ("tmp_casadi_compiler_shellAAAAAA.so", "jit_tmp.so"):
        shutil.copy(evil, work / name)
    cache = tmp_path / "cache"
    F = robot3.discrete(0.01)
    nlp = _tiny_nlp()
    opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"}
    compile_function(F, cache_dir=cache)
    build_nlpsol("t", "ipopt", nlp, opts, compiled=True, cache_dir=cache)
    entries = _entries(cache)
    assert len(entries) == 2
    for entry in entries:  # replace every cached binary by the planted library
        (entry / "lib.so").unlink()
        shutil.copy(evil, entry / "lib.so")
        os.chmod(entry / "lib.so", 0o600)
    Fc = compile_function(F, cache_dir=cache)
    S = build_nlpsol("t", "ipopt", nlp, opts, compiled=True, cache_dir=cache)
    assert not marker.exists()
    x, u = np.ones(6) * 0.1, np.ones(3) * 0.01
    np.testing.assert_allclose(np.asarray(Fc(x, u)), np.asarray(F(x, u)), rtol=1e-14)
    assert float(S(x0=0, p=[0.2, 0.3], lbg=-1, ubg=1)["f"]) == pytest.approx(0.0, abs=1e-12)
    for entry in _entries(cache):  # rebuilt: the binaries match their manifests again
        assert codegen._check_entry(entry)[0] == ""
    assert not marker.exists()


@needs_cc
@pytest.mark.parametrize("damage", ["truncate", "group-writable", "symlink", "manifest"])
def test_damaged_entry_is_rebuilt_not_loaded(tmp_path, damage):
    """In a subprocess: loading a truncated library used to end in SIGBUS."""
    cache = tmp_path / "cache"
    script = textwrap.dedent(
        f"""
        import numpy as np, omnictrl as oc
        from omnictrl.codegen import compile_function
        robot = oc.OmniRobot(oc.RobotParams())
        F = robot.discrete(0.01)
        Fc = compile_function(F, cache_dir={str(cache)!r})
        x, u = np.ones(6) * 0.1, np.ones(3) * 0.01
        assert np.allclose(np.asarray(Fc(x, u)), np.asarray(F(x, u)), rtol=1e-14)
        print("ok")
        """
    )
    run = lambda: subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=tmp_path, timeout=300)  # noqa: E731
    assert run().returncode == 0
    (entry,) = _entries(cache)
    lib = entry / "lib.so"
    if damage == "truncate":
        data = lib.read_bytes()
        lib.write_bytes(data[: len(data) // 3])
    elif damage == "group-writable":
        os.chmod(lib, 0o664)
    elif damage == "symlink":
        real = tmp_path / "elsewhere.so"
        shutil.move(lib, real)
        lib.symlink_to(real)
    else:
        (entry / "manifest.json").write_text("{not json")
    proc = run()
    assert proc.returncode == 0 and "ok" in proc.stdout, proc.stderr
    assert "not loaded" in proc.stderr
    (entry,) = _entries(cache)
    assert codegen._check_entry(entry)[0] == ""


@needs_cc
def test_compiled_runs_leave_the_working_folder_untouched(robot3, tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    cache = tmp_path / "cache"
    monkeypatch.setenv("OMNICTRL_CACHE", str(cache))
    problem = oc.PlanProblem(start=[0, 0, 0], goal=[0.5, 0.2, 0.3], objective="effort", T=3.0, N=6)
    res = oc.plan(robot3, problem, options=oc.NLPOptions(compiled=True, jit_flags=("-O0",)))
    assert res.trajectory is not None
    ctrl = oc.NMPC(robot3, horizon=4, dt=0.05, backend="ipopt", reference=oc.Hold([0, 0, 0]),
                   options=oc.MPCOptions(compiled=True, nlp=oc.NLPOptions(compiled=True)))
    ctrl.step([0.01, 0, 0, 0, 0, 0], 0.0)
    rti = oc.NMPC(robot3, horizon=4, dt=0.05, backend="rti", reference=oc.Hold([0, 0, 0]), options=oc.MPCOptions(compiled=True))
    rti.step([0.01, 0, 0, 0, 0, 0], 0.0)
    assert sorted(os.listdir(work)) == []
    assert not [p for p in cache.iterdir() if p.name.startswith(".build-")]  # build folders removed
    assert len(_entries(cache)) >= 3


@needs_cc
def test_list_prune_and_clear(robot3, tmp_path):
    for dt in (0.01, 0.02, 0.03):
        compile_function(robot3.discrete(dt), cache_dir=tmp_path)
    entries = cache_entries(tmp_path)
    assert len(entries) == 3 and all(e.valid and e.size > 0 and e.kind == "function" for e in entries)
    # Use the first two again: the third becomes the least recently used.
    oldest = min(entries, key=lambda e: e.last_used)
    for e in entries:
        os.utime(e.path / ".last_used", (1e9, 1e9) if e is oldest else None)
    keep = sum(e.size for e in entries) - oldest.size
    gone = prune_cache(keep, tmp_path)
    assert [g.path for g in gone] == [oldest.path] and len(cache_entries(tmp_path)) == 2
    assert clear_cache(tmp_path) > 0 and cache_entries(tmp_path) == []


@needs_cc
def test_manifest_must_list_exactly_the_library(robot3, tmp_path):
    """A manifest naming some other file must not vouch for an unlisted (planted) lib.so."""
    marker = tmp_path / "MARKER"
    evil = _plant_library(tmp_path, marker)
    cache = tmp_path / "cache"
    F = robot3.discrete(0.01)
    compile_function(F, cache_dir=cache)
    (entry,) = _entries(cache)
    (entry / "lib.so").unlink()
    shutil.copy(evil, entry / "lib.so")
    os.chmod(entry / "lib.so", 0o600)
    man = json.loads((entry / "manifest.json").read_text())
    (entry / "extra.bin").write_bytes(b"")
    os.chmod(entry / "extra.bin", 0o600)
    man["sha256"] = {"extra.bin": hashlib.sha256(b"").hexdigest()}
    (entry / "manifest.json").write_text(json.dumps(man))
    Fc = compile_function(F, cache_dir=cache)
    assert not marker.exists()
    x, u = np.full(6, 0.1), np.full(3, 0.01)
    np.testing.assert_allclose(np.asarray(Fc(x, u)), np.asarray(F(x, u)), rtol=1e-14)


@needs_cc
def test_a_library_that_does_not_load_is_a_failed_build(robot3, tmp_path, monkeypatch, caplog):
    """A 'compiler' that exits 0 but writes garbage: one warning, the VM, no bad entry kept."""
    fake = tmp_path / "fakecc.sh"
    fake.write_text('#!/bin/sh\nwhile [ "$1" != "-o" ]; do shift; done\necho garbage > "$2"\nexit 0\n')
    fake.chmod(0o755)
    monkeypatch.setenv("CC", str(fake))
    cache = tmp_path / "cache"
    F, G = robot3.discrete(0.01), robot3.discrete(0.02)
    with caplog.at_level(logging.WARNING, logger="omnictrl.codegen"):
        assert compile_function(F, cache_dir=cache) is F
        assert compile_function(G, cache_dir=cache) is G  # not retried, not warned again
    assert len([r for r in caplog.records if r.levelno == logging.WARNING]) == 1
    assert "does not load" in caplog.text and _entries(cache) == []


@needs_cc
def test_compiler_command_with_arguments(robot3, tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "gcc -O0")
    cache = tmp_path / "cache"
    Fc = compile_function(robot3.discrete(0.01), cache_dir=cache)
    (entry,) = _entries(cache)
    assert json.loads((entry / "manifest.json").read_text())["compiler"].endswith("gcc -O0")
    assert Fc.name() == "F_rk4"


def test_unsafe_parent_folder_refused(tmp_path):
    pub = tmp_path / "pub"
    pub.mkdir()
    os.chmod(pub, 0o777)  # world-writable without the sticky bit: anyone may swap the cache
    with pytest.raises(CacheError, match="parent"):
        codegen.cache_dir(pub / "cache")
    os.chmod(pub, 0o1777)  # like /tmp: allowed
    codegen.cache_dir(pub / "cache")


@needs_cc
def test_concurrent_builds_build_once(tmp_path):
    cache = tmp_path / "cache"
    script = textwrap.dedent(
        f"""
        import logging, sys, omnictrl as oc
        logging.basicConfig(level=logging.INFO, stream=sys.stderr)
        from omnictrl.codegen import compile_function
        F = oc.OmniRobot(oc.RobotParams()).discrete(0.01, substeps=7)
        compile_function(F, cache_dir={str(cache)!r})
        """
    )
    procs = [subprocess.Popen([sys.executable, "-c", script], stderr=subprocess.PIPE, text=True, cwd=tmp_path) for _ in range(2)]
    errs = [p.communicate(timeout=300)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errs
    assert sum(e.count("compiled F_rk4") for e in errs) == 1  # the second waited and loaded it
    (entry,) = _entries(cache)
    assert codegen._check_entry(entry)[0] == ""


@needs_cc
def test_killed_build_leaves_nothing_the_next_build_keeps(robot3, tmp_path):
    cache = codegen.cache_dir(tmp_path / "cache")
    stale = cache / ".build-999999999-abcdef"  # a pid that cannot exist
    stale.mkdir()
    (stale / "x.c").write_text("int x;")
    assert stale in codegen.stray_items(cache)
    compile_function(robot3.discrete(0.01), cache_dir=cache)
    assert not stale.exists()


def test_cache_cli(tmp_path, monkeypatch, capsys):
    from omnictrl.cli import main

    monkeypatch.setenv("OMNICTRL_CACHE", str(tmp_path / "cache"))
    assert main(["cache", "info"]) == 0 and "not created yet" in capsys.readouterr().out
    assert main(["cache", "list", "--max-size", "5M"]) == 2
    assert "--max-size" in capsys.readouterr().err
    if shutil.which("gcc"):
        compile_function(oc.OmniRobot(oc.RobotParams()).discrete(0.01))
        (tmp_path / "cache" / "link").symlink_to(tmp_path)  # a stray link: removed, never followed
        assert main(["cache", "list"]) == 0 and "F_rk4" in capsys.readouterr().out
        assert main(["cache", "prune", "--max-size", "0"]) == 0
        assert "pruned 1 entries" in capsys.readouterr().out
        assert not os.path.lexists(tmp_path / "cache" / "link") and tmp_path.exists()
    assert main(["cache", "clear"]) == 0 and "cleared" in capsys.readouterr().out
