"""The exported RTI step's bounded QP (omnictrl/mpc/csrc/omnictrl_qp.c, an interior point on the
Riccati recursion): its solution equals an independent solve of the same QP (qpOASES, an
active-set method, on the problem written out densely by omnictrl.export.reference_qp_solution,
slacks and all), its iteration cap holds, the soft rows keep the QP feasible where the hard one is not, and the motor's supply is
kept."""

from __future__ import annotations

import os

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.codegen import find_compiler
from omnictrl.errors import ConfigError
from omnictrl.export import export_c, load_c, reference_qp_solution

CC, WHY = find_compiler()
pytestmark = pytest.mark.skipif(CC is None and not os.environ.get("CI"), reason=f"no C compiler: {WHY}")

REF = oc.Lemniscate()


@pytest.fixture(scope="module")
def saturating(tmp_path_factory):
    """N = 20, dt = 0.05, tau_max 0.3 N m and the wheel speeds at 12 rad/s: the issue's case."""
    robot = oc.OmniRobot(oc.RobotParams().replace(limits=oc.Limits(tau_max=0.3, omega_max=12.0)))
    out = tmp_path_factory.mktemp("qp_sat") / "export"
    export_c(oc.NMPC(robot, horizon=20, dt=0.05), out)
    return robot, out


def _cold_starts(n: int, seed: int) -> list[tuple[float, np.ndarray]]:
    """Seeded starts off the lemniscate: up to 0.5 m, 0.6 rad and 0.3 m/s."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        t = float(rng.integers(0, 200)) * 0.05
        dx = np.r_[rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.6, 0.6), rng.uniform(-0.3, 0.3, 2), 0.0]
        out.append((t, REF.state(np.array([t]))[0] + dx))
    return out


def test_the_c_qp_equals_an_independent_solve_on_saturated_cold_starts(saturating):
    robot, out = saturating
    c = load_c(out, reference=REF)
    checked = 0
    for t, x in _cold_starts(12, seed=3):
        c.reset()
        st = c.step(x, t)
        info = c.info()
        if not info["used_qp"]:
            continue
        assert st.status == "ok" and info["qp_flag"] == 0 and info["qp_residual"] <= 1e-9
        qp = c.last_qp()
        u_ref, slack = reference_qp_solution(qp)
        # the torques of the whole plan, and the one applied
        assert np.abs(qp["u"] - u_ref).max() <= 1e-6
        assert np.abs(st.u - np.clip(st.u_pred[0], -0.3, 0.3)).max() == 0.0
        assert slack.max() <= max(1e-6, 1.001 * info["qp_max_slack"])
        checked += 1
    assert checked >= 8  # most starts saturate


def test_the_iteration_cap_holds_and_an_uncertified_solve_is_not_used(saturating):
    robot, out = saturating
    c_full = load_c(out, reference=REF)
    c_cap = load_c(out, reference=REF, qp_max_iter=4)
    assert c_cap.qp_max_iter == 4 and c_full.qp_max_iter == 30
    seen_cut = 0
    for t, x in _cold_starts(8, seed=5):
        c_full.reset()
        c_cap.reset()
        a, b = c_full.step(x, t), c_cap.step(x, t)
        ia, ib = c_full.info(), c_cap.info()
        assert ia["qp_iterations"] <= 30 and ib["qp_iterations"] <= 4
        if ib["used_qp"] and ia["qp_iterations"] > 4:
            # cut short: an uncertified iterate is never used, the step falls back
            seen_cut += 1
            assert ib["qp_flag"] == 1 and b.status != "ok"
            assert ib["n_qp_capped"] >= 1 and ib["n_fallbacks"] >= 1
        elif ib["used_qp"]:  # certified within the cap: the same solution
            assert b.status == "ok" and np.abs(a.u - b.u).max() <= 1e-9
    assert seen_cut >= 3


def test_a_start_beyond_the_speed_bound_is_solved_softly(saturating):
    """Spinning on the spot at 4 rad/s: every wheel at 13 rad/s, beyond the 12 of the bound, and
    half the torque cannot bring them within it by the next node, so the hard QP has no
    solution (the Python RTI on OSQP falls back there); the soft rows keep the QP solvable, the
    step is "ok" and equal to the independent solve, and the slack says by how much."""
    robot, out = saturating
    c = load_c(out, reference=REF)
    x = REF.state(np.array([0.0]))[0]
    x[3:] = [0.0, 0.0, 4.0]
    w = np.abs(np.asarray(robot.wheel_speeds(x)).ravel())
    assert w.min() > 12.0
    st = c.step(x, 0.0)
    info = c.info()
    assert st.status == "ok" and info["used_qp"] and info["qp_max_slack"] > 1e-3
    u_ref, slack = reference_qp_solution(c.last_qp())
    assert np.abs(c.last_qp()["u"] - u_ref).max() <= 1e-6
    assert slack.max() == pytest.approx(info["qp_max_slack"], rel=1e-4)
    py = oc.NMPC(robot, horizon=20, dt=0.05, reference=REF, options=oc.MPCOptions(rti_qp="osqp")).step(x, 0.0)
    assert py.status != "ok"  # what the Python RTI does with OSQP's hard rows
    # and on the interior point (the default with a compiler) it is the C step's solve
    py = oc.NMPC(robot, horizon=20, dt=0.05, reference=REF).step(x, 0.0)
    assert py.status == "ok" and np.abs(py.u - st.u).max() <= 1e-12


def test_the_c_step_keeps_the_motor_supply_and_equals_the_python_rti(tmp_path):
    """Robotino's motors (24 V, 1.4 N m at the current limit) and a lemniscate of 5 s, fast
    enough that the supply's envelope binds while accelerating at speed (the speed bound is
    lifted so that it is the supply that decides): the C step equals the exact Python RTI
    (OSQP at 1e-8) and its torques keep the envelope at the measured speeds, touching it."""
    p = oc.RobotParams.robotino()
    m = p.limits.motor
    lim = oc.Limits(tau_max=p.limits.tau_max, omega_max=float("inf"), motor=m)
    robot = oc.OmniRobot(p)
    ref = oc.Lemniscate(period=5.0)
    export_c(oc.NMPC(robot, horizon=20, dt=0.05, limits=lim), tmp_path / "e")
    c = load_c(tmp_path / "e", reference=ref)
    assert c.limits.motor == m
    r_py = oc.closed_loop(robot, oc.NMPC(robot, horizon=20, dt=0.05, limits=lim, options=oc.MPCOptions(osqp_eps=1e-8)), ref, 10.0)
    r_c = oc.closed_loop(robot, c, ref, 10.0)
    assert c.info()["n_qp"] >= 50
    assert set(r_c.status) == {"ok"} and set(r_py.status) == {"ok"}
    assert np.abs(r_py.commanded - r_c.commanded).max() <= 1e-6
    w = np.array([np.asarray(robot.wheel_speeds(x)).ravel() for x in r_c.measured[: len(r_c.commanded)]])
    v = np.abs(m.volts_per_torque * r_c.commanded + m.volts_per_speed * w)
    assert v.max() <= m.v_bus * (1 + 1e-9)
    assert int((v >= 0.995 * m.v_bus).any(axis=1).sum()) >= 20  # it binds


@pytest.mark.parametrize("value, match", [(0, "qp_max_iter"), (1001, "qp_max_iter"), (2.5, "qp_max_iter"), ("x", "qp_max_iter")])
def test_load_c_refuses_a_bad_iteration_cap(saturating, value, match):
    _, out = saturating
    with pytest.raises(ConfigError, match=match):
        load_c(out, qp_max_iter=value)


def test_a_velocity_loop_export_takes_no_iteration_cap(tmp_path):
    robot = oc.OmniRobot()
    export_c(oc.VelocityLoop(robot, oc.PIGains(0.05, 0.8)), tmp_path / "v")
    with pytest.raises(ConfigError, match="qp_max_iter"):
        load_c(tmp_path / "v", qp_max_iter=5)


def test_to_c_is_the_export_loaded_back_and_writes_nothing_where_you_work(saturating, tmp_path, monkeypatch):
    robot, out = saturating
    monkeypatch.chdir(tmp_path)
    c = oc.export.to_c(oc.NMPC(robot, horizon=20, dt=0.05, reference=REF))
    assert list(tmp_path.iterdir()) == []
    ref = load_c(out, reference=REF)
    x = REF.state(np.array([0.0]))[0] + np.r_[0.3, -0.2, 0.4, 0.1, 0.0, 0.0]
    for k in range(5):
        a, b = c.step(x, k * 0.05), ref.step(x, k * 0.05)
        assert a.status == b.status == "ok" and np.array_equal(a.u, b.u)
        x = np.asarray(robot.discrete(0.05, "rk4", 1)(x, a.u)).ravel()


def test_the_mpc_verb_runs_the_c_backend_and_refuses_what_it_does_not_carry(tmp_path):
    """(Obstacles it carries now: tests/test_export_obstacles.py.)"""
    import subprocess
    import sys

    env = {**os.environ, "MPLBACKEND": "Agg"}
    r = subprocess.run([sys.executable, "-m", "omnictrl", "mpc", "--backend", "c", "--T", "2", "--out", str(tmp_path / "c")],
                       capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "c" / "result.npz").is_file() and "fallbacks 0" in r.stdout
    for extra, field in ((["--offset-free", "0.2"], "--offset-free"),):
        r = subprocess.run([sys.executable, "-m", "omnictrl", "mpc", "--backend", "c", "--T", "2", *extra, "--out", str(tmp_path / "x")],
                           capture_output=True, text=True, timeout=600, env=env)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and field in r.stderr, r.stderr


def test_omnictrl_export_is_there_on_a_fresh_import():
    """``oc.export.to_c`` as the README writes it, in a fresh interpreter (it was an
    AttributeError until something else had imported omnictrl.export)."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", "import omnictrl as oc; print(oc.export.to_c.__name__)"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "to_c", r.stderr


@pytest.mark.parametrize("text, why", [
    ("1000000000000 1\n0 0 0 0 0 0 0\n", "header"), ("x y\n", "header"), ("2 10\n0 0 0 0 0 0 0 9\n5 0 0 0 0 0 0\n", "start 0"),
    ("1 10\n1.5 0 0 0 0 0 0\n", "start 0"), ("2 10\n0 0 0 0 0 0 0\n", "too few starts"), ("1 10\n391 0 0 0 0 0 0\n", "outside the reference"),
])
def test_the_harness_cold_start_mode_refuses_a_bad_starts_file(saturating, tmp_path, text, why):
    import subprocess

    _, out = saturating
    f = tmp_path / "starts.txt"
    f.write_text(text)
    r = subprocess.run([str(out / "harness"), str(out / "reference.txt"), "", str(f)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and why in r.stderr, r.stderr
    r = subprocess.run([str(out / "harness"), str(out / "reference.txt"), "", str(tmp_path / "missing.txt")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "cannot open" in r.stderr


def test_to_c_refuses_a_bad_cap_before_it_builds(monkeypatch):
    import omnictrl.export as E

    def no_build(*a, **k):
        raise AssertionError("export_c was called: the cap was checked only after the build")

    monkeypatch.setattr(E, "export_c", no_build)
    for bad in (0, 1001, "3"):
        with pytest.raises(ConfigError, match="qp_max_iter"):
            E.to_c(oc.NMPC(oc.OmniRobot(), horizon=5, dt=0.05), qp_max_iter=bad)
    with pytest.raises(ConfigError, match="qp_max_iter"):
        E.to_c(oc.VelocityLoop(oc.OmniRobot(), oc.PIGains(0.05, 0.8)), qp_max_iter=5)


@pytest.mark.parametrize("bad", [None, {}, {"A": 1}, "qp", 3.0])
def test_reference_qp_solution_refuses_what_is_not_a_qp(bad):
    with pytest.raises(ConfigError, match="qp"):
        reference_qp_solution(bad)


def test_reference_qp_solution_refuses_mismatched_shapes(saturating):
    _, out = saturating
    c = load_c(out, reference=REF)
    c.step(REF.state(np.array([0.0]))[0] + np.r_[0.4, 0, 0, 0, 0, 0], 0.0)
    qp = c.last_qp()
    qp["A"] = qp["A"][:, :5]
    with pytest.raises(ConfigError, match="shapes"):
        reference_qp_solution(qp)
