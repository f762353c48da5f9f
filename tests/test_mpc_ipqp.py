"""The Python RTI on the exported step's interior point (``MPCOptions.rti_qp``,
omnictrl.mpc.ipqp): the same torques as the C step itself, an independent solve of the same
QP (qpOASES) agrees, an uncertified solve is never used, and without a compiler it falls back
to OSQP with one warning."""

from __future__ import annotations

import logging
import os

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.codegen import find_compiler
from omnictrl.errors import ConfigError
from omnictrl.export import reference_qp_solution, to_c
from omnictrl.mpc import MPCOptions, ipqp

CC, WHY = find_compiler()
pytestmark = pytest.mark.skipif(CC is None and not os.environ.get("CI"), reason=f"no C compiler: {WHY}")

REF = oc.Lemniscate()
ROBOT = oc.OmniRobot(oc.RobotParams().replace(limits=oc.Limits(tau_max=0.3, omega_max=12.0)))


def _starts(n: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        t = float(rng.integers(0, 200)) * 0.05
        yield t, REF.state(np.array([t]))[0] + np.r_[rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.6, 0.6), rng.uniform(-0.3, 0.3, 2), 0.0]


@pytest.fixture(scope="module")
def pair():
    py = oc.NMPC(ROBOT, horizon=20, dt=0.05, options=MPCOptions(rti_qp="ip"))
    py.set_reference(REF)
    c = to_c(oc.NMPC(ROBOT, horizon=20, dt=0.05))
    c.set_reference(REF)
    return py, c


def test_the_python_rti_on_the_interior_point_is_the_c_step(pair):
    """Saturated cold starts (tau_max 0.3 N m, speeds at 12 rad/s): the same statuses and the
    same torques as the exported step, which runs the same solver on the same QP."""
    py, c = pair
    assert py._solver._ip is not None
    compared = used = 0
    for t, x in _starts(12, seed=3):
        py.reset()
        c.reset()
        for k in range(6):
            a, b = py.step(x, t + 0.05 * k), c.step(x, t + 0.05 * k)
            assert a.status == b.status
            if a.status == "ok":
                assert np.abs(a.u - b.u).max() <= 1e-12
                compared += 1
                used += c.info()["used_qp"]
            x = np.asarray(ROBOT.discrete(0.05, "rk4", 1)(x, b.u)).ravel()
    assert compared >= 60 and used >= 20


def test_the_interior_point_agrees_with_an_independent_solve(pair):
    """The binding alone: the C step's last QP copied into a StagewiseIP of our own, solved
    there, equals qpOASES on the dense problem."""
    _, c = pair
    checked = 0
    for t, x in _starts(10, seed=8):
        c.reset()
        c.step(x, t)
        if not c.info()["used_qp"]:
            continue
        qp = c.last_qp()
        ip = ipqp.StagewiseIP.create(20, 3, qp["C"].shape[1])
        for name in ("A", "B", "b", "Qd", "q", "Rd", "r", "ulo", "uhi", "nrow", "C", "D", "glo", "ghi", "rho", "x0"):
            getattr(ip, name)[:] = qp[name]
        ip.x[:] = 0.0
        ip.u[:] = 0.0
        assert ip.solve() == ipqp.QP_SOLVED and ip.stats["iterations"] <= ipqp.IP_MAX_ITER
        u_ref, _ = reference_qp_solution(qp)
        assert np.abs(ip.u - u_ref).max() <= 1e-6
        checked += 1
    assert checked >= 5


def test_an_uncertified_solve_is_never_used(monkeypatch):
    monkeypatch.setattr(ipqp, "IP_MAX_ITER", 3)
    py = oc.NMPC(ROBOT, horizon=20, dt=0.05, options=MPCOptions(rti_qp="ip"))
    py.set_reference(REF)
    seen = 0
    for t, x in _starts(6, seed=3):
        py.reset()
        st = py.step(x, t)
        if st.status != "ok":
            assert "interior-point QP: not certified within 3 iterations" in st.message
            seen += 1
    assert seen >= 3


def test_the_interior_point_is_the_default_and_osqp_keeps_hpipm():
    """"auto": the interior point where the linearisation is compiled (the default) and for
    obstacles; OSQP with compiled=False; "osqp": OSQP, and HPIPM for obstacle rows."""
    auto = oc.NMPC(oc.OmniRobot(), horizon=10, options=MPCOptions(obstacles=2))
    old = oc.NMPC(oc.OmniRobot(), horizon=10, options=MPCOptions(obstacles=2, rti_qp="osqp"))
    plain = oc.NMPC(oc.OmniRobot(), horizon=10)
    vm = oc.NMPC(oc.OmniRobot(), horizon=10, options=MPCOptions(compiled=False))
    assert auto._solver._ip is not None and old._solver._ip is None and plain._solver._ip is not None and vm._solver._ip is None
    assert hasattr(old._solver, "_obstacle_qp") and not hasattr(auto._solver, "_obstacle_qp")


def test_without_a_compiler_it_is_osqp_after_one_warning(monkeypatch, tmp_path, caplog):
    from omnictrl import codegen

    monkeypatch.setenv("OMNICTRL_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(codegen, "find_compiler", lambda: (None, "CC points nowhere (test)"))
    monkeypatch.setattr(codegen, "_warned", set(), raising=False)
    with caplog.at_level(logging.WARNING):
        py = oc.NMPC(ROBOT, horizon=20, dt=0.05, options=MPCOptions(rti_qp="ip", obstacles=1, compiled=False))
    assert py._solver._ip is None and hasattr(py._solver, "_obstacle_qp")
    assert any("CC points nowhere" in r.getMessage() for r in caplog.records)
    py.set_reference(REF)
    assert py.step(REF.state(np.array([0.0]))[0], 0.0).status == "ok"


def test_a_bad_rti_qp_is_a_one_line_error():
    with pytest.raises(ConfigError) as e:
        MPCOptions(rti_qp="fast")
    assert "MPCOptions.rti_qp" in str(e.value) and "'auto' or 'ip' or 'osqp'" in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: ipqp.StagewiseIP.create(0, 3, 3), "N"),
        (lambda: ipqp.StagewiseIP.create(20, 2.5, 3), "nu"),
        (lambda: ipqp.StagewiseIP.create(20, 3, -1), "rows"),
        (lambda: ipqp.StagewiseIP.create(float("nan"), 3, 3), "N"),
    ],
)
def test_bad_sizes_are_one_line_errors(make, field):
    with pytest.raises(ConfigError) as e:
        make()
    assert str(e.value).startswith(field) and "\n" not in str(e.value)


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"name": "", "files": {"a.c": ""}, "main": "a.c"}, "name"),
        ({"name": "x", "files": "int main;", "main": "a.c"}, "files"),
        ({"name": "x", "files": {}, "main": "a.c"}, "files"),
        ({"name": "x", "files": {"../a.c": ""}, "main": "../a.c"}, "files"),
        ({"name": "x", "files": {"a.c": 3}, "main": "a.c"}, "files"),
        ({"name": "x", "files": {"a.c": ""}, "main": "b.c"}, "main"),
    ],
)
def test_compile_c_bad_inputs_are_one_line_errors(kw, field, tmp_path):
    from omnictrl.codegen import compile_c

    with pytest.raises(ConfigError) as e:
        compile_c(kw["name"], kw["files"], kw["main"], cache_dir=tmp_path / "cache")
    assert str(e.value).startswith(field) and "\n" not in str(e.value)
