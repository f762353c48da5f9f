"""The controllers exported to C (omnictrl.export): built, loaded through ctypes, equal to the
Python controllers in closed loop, no heap after init, and refused when tampered with."""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.codegen import find_compiler
from omnictrl.errors import ConfigError
from omnictrl.export import export_c, load_c

CC, WHY = find_compiler()
# CI has a compiler: there a missing one fails these tests (they error on the build) rather
# than skipping them; elsewhere they skip, saying why.
pytestmark = pytest.mark.skipif(CC is None and not os.environ.get("CI"), reason=f"no C compiler: {WHY}")

REF = oc.Lemniscate()
SATURATING = oc.RobotParams().replace(limits=oc.Limits(tau_max=0.3, omega_max=25.0))
X0_OFF = np.array([0.3, -0.2, 0.5, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def rti_default(tmp_path_factory):
    robot = oc.OmniRobot()
    out = tmp_path_factory.mktemp("rti") / "export"
    res = export_c(oc.NMPC(robot, horizon=20, dt=0.05, reference=REF), out)
    return robot, out, res


@pytest.fixture(scope="module")
def rti_saturating(tmp_path_factory):
    robot = oc.OmniRobot(SATURATING)
    out = tmp_path_factory.mktemp("rti_sat")
    export_c(oc.NMPC(robot, horizon=20, dt=0.05), out)
    return robot, out


def _max_diff(robot, ctrl_py, ctrl_c, ref, T, x0=None):
    r1 = oc.closed_loop(robot, ctrl_py, ref, T, x0=x0)
    r2 = oc.closed_loop(robot, ctrl_c, ref, T, x0=x0)
    return float(np.abs(r1.commanded - r2.commanded).max()), r1, r2


def test_export_writes_the_sources_and_builds_outside_the_working_directory(rti_default, tmp_path, monkeypatch):
    _, out, res = rti_default
    for name in ("omnictrl_rti.h", "omnictrl_rti.c", "omnictrl_rti_data.h", "omnictrl_rti_gen.c", "harness.c", "Makefile", "CMakeLists.txt",
                 "reference.txt", "manifest.json", "libomnictrl_rti.so", "harness"):
        assert (out / name).is_file(), name
    assert res.library == out / "libomnictrl_rti.so"
    # Nothing lands in the working directory.
    monkeypatch.chdir(tmp_path)
    export_c(oc.NMPC(oc.OmniRobot(), horizon=5, dt=0.05), tmp_path / "e", build=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e"]
    assert not (tmp_path / "e" / "libomnictrl_rti.so").exists()


def test_c_rti_equals_python_rti_on_the_lemniscate(rti_default):
    robot, out, _ = rti_default
    c = load_c(out, reference=REF)
    d, r1, r2 = _max_diff(robot, oc.NMPC(robot, horizon=20, dt=0.05), c, REF, 20.0)
    assert d <= 1e-6
    assert r2.position_rmse < 1e-5  # tracks (0.7 um on its own model)
    assert c.info()["n_steps"] == len(r2.commanded)


def test_c_rti_equals_python_rti_when_the_bounds_are_active(rti_saturating):
    """A start 0.36 m off the reference with half the torque: the bounded QP (the interior point in C, the
    polished OSQP in Python) decides several samples, and both give the same torques."""
    robot, out = rti_saturating
    c = load_c(out, reference=REF)
    d, r1, _ = _max_diff(robot, oc.NMPC(robot, horizon=20, dt=0.05), c, REF, 20.0, x0=X0_OFF)
    assert c.info()["n_qp"] >= 5
    assert np.abs(r1.commanded).max() == pytest.approx(0.3)  # saturated
    assert d <= 1e-6


@pytest.mark.parametrize("k", [1, 2, 3])
def test_c_rti_equals_python_rti_on_the_paper_cases(rti_default, k):
    """The NMPC tracking each paper case's open-loop motion. Case 2 spins the robot up past the
    wheel-speed limit (32 rad/s against 25), so the speed bounds decide a dozen samples; there
    OSQP's polish twice guesses the active set wrong, and the Python RTI at its default
    tolerance (1e-3, then finished to 1e-9) ends 6.5e-6 N m from the exact solution that qrqp
    returns in C; at osqp_eps = 1e-8 the two agree to 1e-12. The comparison for case 2 is at
    that tolerance."""
    robot, out, _ = rti_default
    pc = oc.paper_case(k, robot)
    traj = oc.simulate(robot, pc.x0, pc.tau, T=3.0)
    c = load_c(out)
    opts = oc.MPCOptions(osqp_eps=1e-8) if k == 2 else oc.MPCOptions()
    d, _, r2 = _max_diff(robot, oc.NMPC(robot, horizon=20, dt=0.05, options=opts), c, traj, 2.0, x0=pc.x0)
    if k == 2:
        assert c.info()["n_qp"] >= 5
    assert d <= 1e-6
    assert r2.position_rmse < 1e-3


def test_harness_tracks_and_allocates_nothing_after_init(rti_default, tmp_path):
    robot, out, _ = rti_default
    r = subprocess.run([str(out / "harness"), str(out / "reference.txt"), str(tmp_path / "u.csv")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    vals = dict(line.split() for line in r.stdout.splitlines())
    assert int(vals["heap_allocations_after_init"]) == 0
    assert int(vals["samples"]) == 400
    assert float(vals["position_rmse_m"]) < 1e-5
    # The harness's torques are the Python controller's on the same model.
    u_c = np.loadtxt(tmp_path / "u.csv", delimiter=",")
    res = oc.closed_loop(robot, oc.NMPC(robot, horizon=20, dt=0.05), REF, 20.0)
    assert np.abs(u_c - res.commanded).max() <= 1e-6


def test_the_makefile_builds_the_export(rti_default, tmp_path):
    _, out, _ = rti_default
    work = tmp_path / "copy"
    shutil.copytree(out, work, ignore=shutil.ignore_patterns("harness", "*.so"))
    r = subprocess.run(["make", "-s", "all"], cwd=work, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    r = subprocess.run(["./harness"], cwd=work, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "heap_allocations_after_init 0" in r.stdout


@pytest.mark.skipif(shutil.which("cmake") is None and not os.environ.get("CI"), reason="cmake not installed")
def test_cmake_builds_the_export(rti_default, tmp_path):
    _, out, _ = rti_default
    src = tmp_path / "src"
    shutil.copytree(out, src, ignore=shutil.ignore_patterns("harness", "*.so"))
    b = tmp_path / "build"
    for cmd in (["cmake", "-S", str(src), "-B", str(b)], ["cmake", "--build", str(b)]):
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    r = subprocess.run([str(b / "harness"), str(src / "reference.txt")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "heap_allocations_after_init 0" in r.stdout


def test_c_velocity_loop_equals_python_to_1e_12(tmp_path):
    robot = oc.OmniRobot()
    plant = oc.OmniRobot(oc.RobotParams().scaled(mass=1.2, Iz=1.2, friction=0.002))  # mismatch: the PI works
    gains = oc.PIGains(kp=0.05, ki=0.8)
    export_c(oc.VelocityLoop(robot, gains, dt=0.005), tmp_path / "vel")
    c = load_c(tmp_path / "vel")
    d, r1, r2 = _max_diff(plant, oc.VelocityLoop(robot, gains, dt=0.005), c, REF, 10.0, x0=np.array([0.05, -0.05, 0.1, 0, 0, 0]))
    assert np.abs(r1.commanded).max() > 0.05
    assert d <= 1e-12
    r = subprocess.run([str(tmp_path / "vel" / "harness"), str(tmp_path / "vel" / "reference.txt")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "heap_allocations_after_init 0" in r.stdout


def test_single_precision_export_tracks(tmp_path):
    robot = oc.OmniRobot()
    export_c(oc.NMPC(robot, horizon=20, dt=0.05), tmp_path / "f32", precision="float")
    c = load_c(tmp_path / "f32")
    d, _, r2 = _max_diff(robot, oc.NMPC(robot, horizon=20, dt=0.05), c, REF, 10.0)
    assert "float" in repr(c)
    assert d < 1e-3  # single precision: ~1e-7 relative per operation
    assert r2.position_rmse < 1e-3


def test_tampered_or_unsafe_library_is_refused(rti_default, tmp_path):
    _, out, _ = rti_default
    work = tmp_path / "copy"
    shutil.copytree(out, work)
    lib = work / "libomnictrl_rti.so"
    with open(lib, "ab") as fh:
        fh.write(b"\0")
    with pytest.raises(ConfigError, match="SHA-256"):
        load_c(work)
    shutil.copyfile(out / "libomnictrl_rti.so", lib)
    os.chmod(lib, 0o777)
    with pytest.raises(ConfigError, match="writable by others"):
        load_c(work)
    os.chmod(lib, 0o755)
    assert load_c(work).N == 20


@pytest.mark.parametrize(
    "make, kwargs, match",
    [
        (lambda r: oc.NMPC(r, horizon=5, backend="ipopt"), {}, "controller.backend"),
        (lambda r: oc.NMPC(r, horizon=5, options=oc.MPCOptions(offset_free=0.2)), {}, "offset_free"),
        (lambda r: oc.NMPC(r, horizon=5, options=oc.MPCOptions(time_budget=0.01)), {}, "time_budget"),
        (lambda r: oc.FeedForward(r), {}, "controller"),
        (lambda r: oc.NMPC(r, horizon=5), {"precision": "half"}, "precision"),
        (lambda r: oc.NMPC(r, horizon=5), {"T": -1.0}, "T"),
    ],
)
def test_export_bad_input(make, kwargs, match, tmp_path):
    with pytest.raises(ConfigError, match=match):
        export_c(make(oc.OmniRobot()), tmp_path / "x", build=False, **kwargs)


def test_load_c_bad_input(tmp_path, rti_default):
    with pytest.raises(ConfigError, match="missing"):
        load_c(tmp_path / "missing")
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(ConfigError, match="manifest"):
        load_c(tmp_path)
    _, out, _ = rti_default
    c = load_c(out, reference=REF)
    with pytest.raises(ConfigError, match="x"):
        c.step([0.0, np.nan, 0, 0, 0, 0], 0.0)
    with pytest.raises(ConfigError, match="reference"):
        load_c(out).step(np.zeros(6), 0.0)


def test_cli_export_writes_a_runnable_export(tmp_path):
    from omnictrl.cli import main

    assert main(["export", "--controller", "velocity", "--out", str(tmp_path / "v")]) == 0
    r = subprocess.run([str(tmp_path / "v" / "harness"), str(tmp_path / "v" / "reference.txt")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "heap_allocations_after_init 0" in r.stdout
    c = load_c(tmp_path / "v")
    assert c.kind == "velocity" and c.dt == 0.005


@pytest.mark.parametrize(
    "argv, field",
    [
        (["--horizon", "1"], "--horizon"),
        (["--dt", "-1"], "--dt"),
        (["--dt", "nan"], "--dt"),
        (["--controller", "ipopt"], "--controller"),
        (["--precision", "half"], "--precision"),
        (["--T", "0"], "--T"),
    ],
)
def test_cli_export_bad_input_is_one_line_and_exit_2(argv, field, tmp_path, capsys):
    from omnictrl.cli import main

    assert main(["export", "--out", str(tmp_path / "o"), "--no-build", *argv]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and field in err
    assert "Traceback" not in err and not (tmp_path / "o").exists()


def test_demo_export_section(tmp_path, capsys):
    from omnictrl.cli import main
    from omnictrl.cli.demo import _demo_export

    assert _demo_export(tmp_path / "export", main) == 0
    out = capsys.readouterr().out
    assert "heap allocations after init 0" in out and "400 samples" in out
    assert (tmp_path / "export" / "torques.csv").is_file()


def test_export_refuses_a_folder_of_other_files_and_replaces_an_earlier_export(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "Makefile").write_text("my own\n")
    with pytest.raises(ConfigError, match="out_dir.*other files: Makefile"):
        export_c(oc.NMPC(oc.OmniRobot(), horizon=5), mine, build=False)
    assert (mine / "Makefile").read_text() == "my own\n"
    out = tmp_path / "e"
    export_c(oc.NMPC(oc.OmniRobot(), horizon=5), out, build=False)
    assert (out / "omnictrl_rti.c").is_file()
    export_c(oc.VelocityLoop(oc.OmniRobot(), oc.PIGains(0.05, 0.8)), out, build=False)
    names = {p.name for p in out.iterdir()}
    assert "omnictrl_vel.c" in names and not any(n.startswith("omnictrl_rti") for n in names)


def test_load_c_of_your_own_build(tmp_path):
    out = tmp_path / "e"
    export_c(oc.VelocityLoop(oc.OmniRobot(), oc.PIGains(0.05, 0.8)), out, build=False)
    with pytest.raises(ConfigError, match="build=True"):
        load_c(out)
    r = subprocess.run(["make", "-s", "libomnictrl_vel.so"], cwd=out, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    c = load_c(out, library=out / "libomnictrl_vel.so", reference=REF)
    assert c.step(np.zeros(6), 0.0).status == "ok"
    (out / "omnictrl_vel.c").write_text((out / "omnictrl_vel.c").read_text() + "\n/* edited */\n")
    with pytest.raises(ConfigError, match="omnictrl_vel.c differs"):
        load_c(out, library=out / "libomnictrl_vel.so")


def test_cli_export_refuses_a_folder_of_other_files_before_building(tmp_path, capsys):
    from omnictrl.cli import main

    (tmp_path / "notes.txt").write_text("x")
    assert main(["export", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "notes.txt" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
    bad = tmp_path / "new"
    assert main(["export", "--out", str(bad), "--horizon", "0"]) == 2 and not bad.exists()
