"""Saved results reload exactly, and animations of every result type are valid files."""

from __future__ import annotations

import dataclasses
import os
import stat

import numpy as np
import pytest
from PIL import Image

import omnictrl as oc
from omnictrl.animation import animate, frame_count, load_result
from omnictrl.cli import main
from omnictrl.closedloop import ClosedLoopResult
from omnictrl.errors import ConfigError
from omnictrl.planning import PlanResult
from omnictrl.plotting import animate as plotting_animate


@pytest.fixture(scope="module")
def robot():
    return oc.OmniRobot(oc.RobotParams())


@pytest.fixture(scope="module")
def traj(robot):
    case = oc.paper_case(3, robot)
    return oc.simulate(robot, case.x0, case.tau, T=1.0, dt=1e-2, name="case3")


@pytest.fixture(scope="module")
def plan_result(robot):
    problem = oc.PlanProblem(start=[0, 0, 0], goal=[1.2, 0.6, 1.0], objective="time", N=20, obstacles=(oc.Obstacle(0.6, 0.3, 0.1),), margin=0.05)
    return oc.plan(robot, problem)


@pytest.fixture(scope="module")
def loop_result(robot):
    ctrl = oc.NMPC(robot, horizon=10, dt=0.05, backend="rti")
    plant = oc.OmniRobot(robot.params.scaled(mass=1.2, Iz=1.2))
    return oc.closed_loop(plant, ctrl, oc.Lemniscate(), T=1.0, disturbances=oc.Disturbances(noise_std=1e-3, seed=1), name="rti test")


def _same(a, b, path="") -> None:
    """Field-by-field equality of results (arrays exactly; dataclasses recursively)."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), path
        for f in dataclasses.fields(a):
            _same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=path)
    elif isinstance(a, float) and isinstance(b, float) and np.isnan(a):
        assert np.isnan(b), path
    else:
        assert a == b, path


# ---------------------------------------------------------------- round trips
@pytest.mark.parametrize("four", [False, True])
def test_trajectory_csv_round_trip_is_exact(tmp_path, four):
    robot = oc.OmniRobot(oc.RobotParams.four_wheel() if four else oc.RobotParams())
    rng = np.random.default_rng(0)
    tr = oc.simulate(robot, [0.1, -0.2, 0.3, 0, 0, 0], rng.uniform(-0.3, 0.3, (25, robot.nu)), T=0.25, dt=0.01, name="rand")
    back = oc.Trajectory.from_csv(tr.to_csv(tmp_path / "rand.csv"))
    for k in ("t", "x", "u", "omega"):
        np.testing.assert_array_equal(getattr(back, k), getattr(tr, k))
    assert back.name == "rand"  # the file's stem: the CSV holds no name
    last = (tmp_path / "rand.csv").read_text().splitlines()[-1].split(",")
    n = robot.nu
    assert last[7 : 7 + n] == [""] * n  # the last row: final state and wheel speeds, no torque
    assert float(last[0]) == tr.t[-1] and float(last[-1]) == tr.omega[-1, -1]


def test_from_csv_refuses_other_files_in_one_line(tmp_path, traj):
    bad_head = tmp_path / "head.csv"
    bad_head.write_text("a,b\n1,2\n")
    p = traj.to_csv(tmp_path / "ok.csv")
    lines = p.read_text().splitlines()
    bad_cell = tmp_path / "cell.csv"
    cells = lines[1].split(",")
    cells[2] = "abc"
    bad_cell.write_text("\n".join([lines[0], ",".join(cells), *lines[2:]]) + "\n")
    torque_last = tmp_path / "last.csv"
    torque_last.write_text("\n".join([*lines[:-1], lines[-2]]) + "\n")
    for path, says in ((bad_head, "header"), (bad_cell, "line 2, Y[m]"), (torque_last, "empty in the last row"), (tmp_path / "none.csv", "existing")):
        with pytest.raises(ConfigError) as e:
            oc.Trajectory.from_csv(path)
        assert says in str(e.value) and "\n" not in str(e.value)


def test_plan_result_npz_round_trip(tmp_path, plan_result):
    p = plan_result.to_npz(tmp_path / "plan")  # .npz appended
    assert p.name == "plan.npz"
    back = PlanResult.from_npz(p)
    _same(plan_result, back)
    assert back.summary() == plan_result.summary()
    assert back.verification is not None and back.verification.replay is not None
    # Every result file is also a Trajectory file of its main trajectory.
    np.testing.assert_array_equal(oc.Trajectory.from_npz(p).x, plan_result.trajectory.x)


def test_plan_without_a_solution_round_trips_its_nones(tmp_path, robot):
    res = oc.plan(robot, oc.PlanProblem(start=[0, 0, 0], goal=[2, 1, 0], objective="effort", T=0.1, N=10))  # refused before solving
    assert res.raw is None and res.verification is None
    back = PlanResult.from_npz(res.to_npz(tmp_path / "none.npz"))
    _same(res, back)
    assert back.summary() == res.summary()


def test_closed_loop_result_npz_round_trip(tmp_path, loop_result):
    back = ClosedLoopResult.from_npz(loop_result.to_npz(tmp_path / "cl.npz"))
    _same(loop_result, back)
    assert back.summary() == loop_result.summary()


def test_from_npz_refuses_the_other_type(tmp_path, plan_result, loop_result, traj):
    with pytest.raises(ConfigError, match="'PlanResult'"):
        PlanResult.from_npz(loop_result.to_npz(tmp_path / "cl.npz"))
    with pytest.raises(ConfigError, match="'ClosedLoopResult'"):
        ClosedLoopResult.from_npz(traj.to_npz(tmp_path / "tr.npz"))


# ---------------------------------------------------------------- animations
def _frames(path) -> list[np.ndarray]:
    im = Image.open(path)
    assert im.format == "GIF"
    out = []
    for k in range(im.n_frames):
        im.seek(k)
        out.append(np.asarray(im.convert("RGB")))
    return out


@pytest.mark.parametrize("which", ["traj", "plan_result", "loop_result"])
def test_animation_of_each_result_type_is_a_gif_with_the_expected_frames(tmp_path, request, which):
    res = request.getfixturevalue(which)
    T = res.T if isinstance(res, oc.Trajectory) else res.trajectory.T
    path = animate(res, tmp_path / f"{which}.gif", fps=10.0)
    frames = _frames(path)
    assert len(frames) == frame_count(T, fps=10.0) == int(np.ceil(T * 10.0 - 1e-9)) + 1
    assert frames[0].shape == (480, 640, 3)
    assert np.any(frames[0] != frames[-1])  # the robot moved
    assert os.listdir(tmp_path) == [f"{which}.gif"]  # no temporary file left beside it
    assert Image.open(path).info["duration"] == 100


def test_a_failed_write_leaves_the_old_file(tmp_path, traj, monkeypatch):
    from omnictrl import animation

    path = animate(traj, tmp_path / "a.gif", fps=2.0)
    before = path.read_bytes()

    def broken(*_a, **_k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(animation, "_write_gif", broken)
    with pytest.raises(OSError):
        animate(traj, path, fps=10.0)
    assert path.read_bytes() == before and os.listdir(tmp_path) == ["a.gif"]


def test_load_result_reads_every_saved_kind(tmp_path, traj, plan_result):
    assert isinstance(load_result(traj.to_npz(tmp_path / "tr.npz")), oc.Trajectory)
    assert isinstance(load_result(traj.to_csv(tmp_path / "tr.csv")), oc.Trajectory)
    assert isinstance(load_result(plan_result.to_npz(tmp_path / "p.npz")), PlanResult)


def test_speed_and_fps_set_the_frame_count(tmp_path, traj):
    frames = _frames(animate(traj, tmp_path / "a.gif", fps=5.0, speed=0.5))
    assert len(frames) == frame_count(1.0, fps=5.0, speed=0.5) == 11


def test_mp4_goes_through_ffmpeg_on_path(tmp_path, traj, monkeypatch):
    bin_ = tmp_path / "bin"
    bin_.mkdir()
    fake = bin_ / "ffmpeg"  # stands in for ffmpeg: stores the raw frames it is sent
    fake.write_text('#!/bin/sh\nfor a; do last="$a"; done\ncat > "$last"\n')
    fake.chmod(fake.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("PATH", str(bin_) + os.pathsep + os.environ.get("PATH", ""))
    p = animate(traj, tmp_path / "a.mp4", fps=10.0)
    assert p.stat().st_size == frame_count(1.0, fps=10.0) * 640 * 480 * 3


def test_mp4_without_ffmpeg_names_the_gif_alternative(tmp_path, traj, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(ConfigError, match=r"a \.gif file: writing \.mp4 needs ffmpeg"):
        animate(traj, tmp_path / "a.mp4")
    assert os.listdir(tmp_path) == []


def test_animation_refuses_bad_inputs(tmp_path, traj):
    with pytest.raises(ConfigError, match=r"\.gif or \.mp4"):
        animate(traj, tmp_path / "a.png")
    with pytest.raises(ConfigError, match="4 wheels"):
        animate(traj, tmp_path / "a.gif", params=oc.RobotParams.four_wheel())
    with pytest.raises(ConfigError, match="Trajectory, PlanResult or ClosedLoopResult"):
        animate(traj.x, tmp_path / "a.gif")


# ---------------------------------------------------------------- command line
def test_cli_animate_writes_a_gif_of_a_saved_result(tmp_path, loop_result, capsys):
    src = loop_result.to_npz(tmp_path / "cl.npz")
    assert main(["animate", str(src), "--out", str(tmp_path / "cl.gif"), "--fps", "10"]) == 0
    assert len(_frames(tmp_path / "cl.gif")) == frame_count(1.0, fps=10.0)
    assert "ClosedLoopResult" in capsys.readouterr().out
    assert isinstance(load_result(src), ClosedLoopResult)


@pytest.mark.parametrize(
    "case, says",
    [
        ("missing", "RESULT = "),
        ("png", "--out = "),
        ("txt", "RESULT = "),
        ("foreign", "omnictrl result"),
        ("garbage", "not a zip"),
    ],
)
def test_cli_animate_bad_inputs_are_one_line_exit_2(tmp_path, traj, capsys, case, says):
    good = traj.to_npz(tmp_path / "tr.npz")
    np.savez(tmp_path / "foreign.npz", a=np.zeros(3))
    (tmp_path / "garbage.npz").write_text("not an archive")
    (tmp_path / "r.txt").write_text("1,2,3\n")
    argv = {
        "missing": [str(tmp_path / "nope.npz"), "--out", str(tmp_path / "a.gif")],
        "png": [str(good), "--out", str(tmp_path / "a.png")],
        "txt": [str(tmp_path / "r.txt"), "--out", str(tmp_path / "a.gif")],
        "foreign": [str(tmp_path / "foreign.npz"), "--out", str(tmp_path / "a.gif")],
        "garbage": [str(tmp_path / "garbage.npz"), "--out", str(tmp_path / "a.gif")],
    }[case]
    assert main(["animate", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err and "Traceback" not in err
    assert not (tmp_path / "a.gif").exists()


def test_animate_is_part_of_the_plotting_api():
    assert plotting_animate is animate
