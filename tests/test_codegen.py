"""Compiled Functions: same values as the VM, cached on disk, graceful without a compiler."""

from __future__ import annotations

import logging

import numpy as np

import omnictrl as oc
from omnictrl.codegen import compile_function


def test_compiled_step_equals_vm_and_is_cached(robot3, tmp_path):
    F = robot3.discrete(0.01, "rk4", 2)
    Fc = compile_function(F, cache_dir=tmp_path)
    libs = list(tmp_path.glob("*.so"))
    assert len(libs) == 1 and Fc.name_in() == ["x", "tau"]
    rng = np.random.default_rng(0)
    for _ in range(20):
        x, u = rng.normal(size=6), rng.normal(size=3)
        np.testing.assert_allclose(np.asarray(Fc(x, u)), np.asarray(F(x, u)), rtol=1e-14, atol=1e-15)
    mtime = libs[0].stat().st_mtime_ns
    compile_function(F, cache_dir=tmp_path)  # second time: loaded, not rebuilt
    assert [p.stat().st_mtime_ns for p in tmp_path.glob("*.so")] == [mtime]


def test_compiled_simulation_matches(robot3):
    x0 = np.array([0, 0, 0, 0.3, 0.1, 0.5])
    tau = np.array([0.05, -0.02, 0.03])
    a = oc.simulate(robot3, x0, tau, T=1.0, dt=1e-3)
    b = oc.simulate(robot3, x0, tau, T=1.0, dt=1e-3, compiled=True)
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-13)


def test_broken_compiler_falls_back_to_vm(robot3, tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("CC", "false")
    F = robot3.discrete(0.02)
    with caplog.at_level(logging.WARNING, logger="omnictrl.codegen"):
        Fc = compile_function(F, cache_dir=tmp_path)
    assert Fc is F
    assert "compiling" in caplog.text and not list(tmp_path.glob("*.so"))
