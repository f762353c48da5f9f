"""Obstacles in the NMPC (issue 25): static, moving and tabled circles and walls, kept clear
along the whole motion by the RTI and IPOPT backends, checked on the plant's 1 ms trajectory."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.errors import ConfigError
from omnictrl.geometry import footprint_radius
from omnictrl.mpc import MPCOptions
from omnictrl.obstacles import MovingObstacle, PathObstacle, Wall, clearance, halfplanes, snapshot
from omnictrl.tuning import design_pi

REF = oc.Lemniscate(period=20.0)
MARGIN = 0.05


def _clearance(res, obstacle: MovingObstacle, robot) -> np.ndarray:
    """Its own computation (not the library's ``clearance``), checked against it."""
    fine = res.fine
    c = obstacle.centre(fine.t)
    own = np.hypot(fine.x[:, 0] - c[:, 0], fine.x[:, 1] - c[:, 1]) - obstacle.radius - footprint_radius(robot.params)
    np.testing.assert_allclose(clearance(res, [obstacle], robot), own, atol=1e-12)
    return own


def _run(robot, obstacles, T=6.0, x0=None, backend="ipopt", slots=2):
    ctrl = oc.NMPC(robot, horizon=20, dt=0.05, backend=backend, options=MPCOptions(obstacles=slots, obstacle_margin=MARGIN))
    return oc.closed_loop(robot, ctrl, REF, T=T, dt_plant=0.001, x0=x0, obstacles=obstacles)


@pytest.mark.parametrize("backend", ["rti", "ipopt"])
def test_a_static_obstacle_on_the_path_is_kept_clear_of(backend):
    robot = oc.OmniRobot()
    c = REF.state(np.array([2.5]))[0][:2]
    ob = MovingObstacle(c[0], c[1], 0.1)
    # the reference itself runs through it
    t = np.linspace(0, 6, 601)
    rx = REF.state(t)
    assert (np.hypot(rx[:, 0] - c[0], rx[:, 1] - c[1]) - 0.1 - footprint_radius(robot.params)).min() < -0.2
    res = _run(robot, [ob], backend=backend)
    assert res.fallbacks == 0
    own = _clearance(res, ob, robot)
    np.testing.assert_allclose(res.clearance, own, atol=1e-12)
    assert own.min() >= 0.9 * MARGIN
    assert res.position_error[-1] < 5e-3  # it rejoins the reference past the obstacle
    assert res.summary()["collision [fine samples]"] == 0


@pytest.mark.parametrize("backend", ["rti", "ipopt"])
def test_a_person_crossing_at_1_m_per_s_is_kept_clear_of(backend):
    robot = oc.OmniRobot()
    c = REF.state(np.array([3.0]))[0][:2]
    ob = MovingObstacle(c[0], c[1] - 3.0, 0.25, vx=0.0, vy=1.0)  # reaches the path at t = 3 s
    res = _run(robot, [ob], backend=backend)
    assert res.fallbacks == 0
    assert _clearance(res, ob, robot).min() >= 0.9 * MARGIN


def test_a_path_given_as_a_table_or_perceived_each_sample_is_the_same_obstacle():
    """The crossing person as a table of positions, and as a function of time returning
    where it is now (perception): the same motion to solver precision."""
    robot = oc.OmniRobot()
    c = REF.state(np.array([3.0]))[0][:2]
    ob = MovingObstacle(c[0], c[1] - 3.0, 0.25, vx=0.0, vy=1.0)
    tt = np.linspace(-1.0, 10.0, 111)
    table = PathObstacle(0.25, (tt, ob.centre(tt)))
    a = _run(robot, [ob], T=4.0, backend="rti")
    b = _run(robot, [table], T=4.0, backend="rti")
    c_ = _run(robot, lambda t: [MovingObstacle(*ob.centre(t)[0], 0.25, vy=1.0, t0=t)], T=4.0, backend="rti")
    np.testing.assert_allclose(b.commanded, a.commanded, atol=1e-7)
    np.testing.assert_allclose(c_.commanded, a.commanded, atol=1e-7)
    np.testing.assert_allclose(c_.clearance, a.clearance, atol=1e-9)


def test_a_corridor_of_two_walls_with_an_obstacle_inside():
    """Walls 0.8 m apart along the reference's straight start; the footprint keeps its margin
    from both walls and goes round the obstacle between them."""
    robot = oc.OmniRobot()
    ref = oc.Line((0.0, 0.0, 0.0), (2.6, 0.0, 0.0), duration=6.0)
    walls = [Wall(0.0, 1.0, -0.4), Wall(0.0, -1.0, -0.4)]  # y >= -0.4 and y <= 0.4
    ob = MovingObstacle(1.2, 0.12, 0.08)
    ctrl = oc.NMPC(robot, horizon=20, dt=0.05, backend="rti", options=MPCOptions(obstacles=3, obstacle_margin=MARGIN))
    res = oc.closed_loop(robot, ctrl, ref, T=6.0, dt_plant=0.001, obstacles=walls + [ob])
    assert res.fallbacks == 0
    assert res.clearance.min() >= 0.9 * MARGIN
    assert res.trajectory.x[-1, 0] > 2.4  # it got past


def test_halfplanes_keep_their_segment_outside_the_circle():
    """Its own check of the RTI's rows: points on any segment whose ends keep the half-plane
    lie outside the circle, and a linearisation that is clear keeps its own half-plane."""
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(200):
        c = rng.normal(size=(2, 1, 2))
        snap = snapshot([PathObstacle(0.3, (np.array([0.0, 1.0]), c[:, 0]))], np.array([0.0, 1.0]), 0.0)
        nodes = rng.normal(size=(2, 2)) * 1.5
        n, b0, b1, which = halfplanes(snap, nodes, 2)
        assert which[0, 0] == 0 and which[0, 1] == -1
        nn = n[0, 0]
        assert abs(np.hypot(*nn) - 1.0) < 1e-12
        gap = np.array([nodes[0] @ nn - b0[0, 0], nodes[1] @ nn - b1[0, 0]])
        s = np.linspace(0.0, 1.0, 51)[:, None]
        rel = (nodes[0] + s * (nodes[1] - nodes[0])) - (c[0, 0] + s * (c[1, 0] - c[0, 0]))
        dist = np.hypot(rel[:, 0], rel[:, 1])
        if dist.min() >= 0.3:
            assert gap.min() >= -1e-12  # a clear linearisation keeps its half-plane
        # any other segment keeping the half-plane at both ends is clear of the moving circle,
        # also when the half-planes are turned round the circle (the RTI's escape from a stall)
        for turned in (snap, dataclasses.replace(snap, turn=np.array([rng.uniform(-0.5, 0.5)]))):
            nodes3 = np.vstack([nodes, nodes[1:] + rng.normal(size=(1, 2))])
            snap3 = dataclasses.replace(turned, centres=np.vstack([turned.centres, turned.centres[1:] + rng.normal(size=(1, 1, 2)) * 0.2]))
            n3, c0s, c1s, _ = halfplanes(snap3, nodes3, 1)
            for k in range(2):
                nk = n3[k, 0]
                assert abs(np.hypot(*nk) - 1.0) < 1e-12
                other = nodes3[k : k + 2] + rng.normal(size=(2, 2)) * 0.3
                if other[0] @ nk >= c0s[k, 0] and other[1] @ nk >= c1s[k, 0]:
                    cc = snap3.centres[k : k + 2, 0]
                    rel = (other[0] + s * (other[1] - other[0])) - (cc[0] + s * (cc[1] - cc[0]))
                    assert np.hypot(rel[:, 0], rel[:, 1]).min() >= 0.3 - 1e-12
                    checked += 1
    assert checked > 100  # the property was put to the test, not skipped by the draws


def test_obstacle_slots_without_obstacles_change_nothing():
    robot = oc.OmniRobot()
    for backend, tol in (("ipopt", 1e-6), ("rti", 1e-12)):
        a = oc.closed_loop(robot, oc.NMPC(robot, horizon=15, dt=0.05, backend=backend), REF, T=1.0)
        b = oc.closed_loop(robot, oc.NMPC(robot, horizon=15, dt=0.05, backend=backend, options=MPCOptions(obstacles=3)), REF, T=1.0)
        np.testing.assert_allclose(b.commanded, a.commanded, atol=tol)


@pytest.mark.parametrize("backend", ["rti", "ipopt"])
def test_no_motion_clear_of_it_is_said_and_the_robot_brakes(backend):
    """The robot starts inside an obstacle's margin, moving into it: no motion keeps clear, so
    the step brakes and says why (status "stop", never "ok"); at rest it moves out."""
    robot = oc.OmniRobot()
    ob = MovingObstacle(0.05, 0.0, 0.1)
    res = _run(robot, [ob], T=2.0, backend=backend)
    assert res.status[0] == "stop" and "no motion found that keeps clear of obstacles[0]" in res.messages[0]
    assert any("moving out" in m for m in res.messages)
    assert res.clearance[-1] >= 0.9 * MARGIN  # out of the margin by the end


def test_a_dead_end_stops_clear_and_says_blocked():
    """The reference runs through a wall across the robot's way: it stops short of the wall
    (clearance >= 0), reporting it is blocked, never "ok" while held."""
    robot = oc.OmniRobot()
    ref = oc.Line((0.0, 0.0, 0.0), (2.0, 0.0, 0.0), duration=5.0)
    end = Wall(-1.0, 0.0, -1.0)  # x <= 1
    ctrl = oc.NMPC(robot, horizon=20, dt=0.05, backend="rti", options=MPCOptions(obstacles=1, obstacle_margin=MARGIN))
    res = oc.closed_loop(robot, ctrl, ref, T=8.0, dt_plant=0.001, obstacles=[end])
    assert res.clearance.min() >= 0.0
    assert res.status[-1] == "stop" and "blocked by obstacles[0] (a wall)" in res.messages[-1]
    assert np.hypot(*res.trajectory.x[-1, 3:5]) < 0.01
    sm = res.summary()  # held for an obstacle: not a solver failure
    assert sm["obstacle stops [samples]"] == res.fallbacks > 0 and sm["solver failures"] == 0


def test_a_perception_function_that_raises_is_a_fault_not_an_exception():
    robot = oc.OmniRobot()

    def perceive(t):
        if t > 0.2:
            raise RuntimeError("camera lost")
        return [MovingObstacle(2.0, 2.0, 0.1)]

    res = _run(robot, perceive, T=0.5, backend="rti")
    assert res.fallback_counts["fault"] == 5 and "camera lost" in res.messages[-1]


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: MovingObstacle(0.0, 0.0, -0.1), "MovingObstacle.radius"),
        (lambda: MovingObstacle(0.0, 0.0, 0.1, vx=math.nan), "MovingObstacle.vx"),
        (lambda: MovingObstacle("1", 0.0, 0.1), "MovingObstacle.x"),
        (lambda: oc.NMPC(oc.OmniRobot(oc.RobotParams.robotino()), horizon=5, options=MPCOptions(obstacles=1)), "MPCOptions.obstacles"),
        (lambda: Wall(0.0, 0.0, 1.0), "Wall.(nx, ny)"),
        (lambda: Wall(1e-310, 0.0, 1.0), "Wall.(nx, ny)"),  # the offset over the normal's length overflows
        (lambda: oc.NMPC(oc.OmniRobot(), horizon=5, backend="ipopt", options=MPCOptions(obstacles=1)).set_obstacles(5), "obstacles"),
        (lambda: Wall.through((0, 0), (0, 0)), "Wall.through"),
        (lambda: PathObstacle(0.1, (np.array([0.0, 1.0, 0.5]), np.zeros((3, 2)))), "PathObstacle.path times"),
        (lambda: PathObstacle(0.1, (np.array([0.0, 1.0]), np.zeros((3, 2)))), "PathObstacle.path xy"),
        (lambda: PathObstacle(0.1, "abc"), "PathObstacle.path"),
        (lambda: PathObstacle(0.1, lambda t: np.zeros(3)).centre(np.zeros(4)), "PathObstacle.path"),
        (lambda: MPCOptions(obstacle_nearest=0), "MPCOptions.obstacle_nearest"),
        (lambda: oc.closed_loop(oc.OmniRobot(), oc.NMPC(oc.OmniRobot(), horizon=5, options=MPCOptions(obstacles=1)), REF, T=0.1,
                                obstacles="abc"), "obstacles"),
        (lambda: oc.closed_loop(oc.OmniRobot(), oc.VelocityLoop(oc.OmniRobot(), design_pi(oc.OmniRobot(), 20.0, 60.0)), REF, T=0.1, obstacles=[(1, 1, 0.1)]), "obstacles"),
        (lambda: oc.NMPC(oc.OmniRobot(), horizon=5, backend="fatrop", options=MPCOptions(obstacles=1)), "MPCOptions.obstacles"),
        (lambda: MPCOptions(obstacles=-1), "MPCOptions.obstacles"),
        (lambda: MPCOptions(obstacle_margin=-0.1), "MPCOptions.obstacle_margin"),
        (lambda: oc.NMPC(oc.OmniRobot(), horizon=5, backend="ipopt", options=MPCOptions(obstacles=1)).set_obstacles([(0, 0, 0.1), (1, 1, 0.1)]),
         "obstacles"),
        (lambda: oc.NMPC(oc.OmniRobot(), horizon=5, backend="ipopt", options=MPCOptions(obstacles=1)).set_obstacles(["abc"]), "obstacles[0]"),
        (lambda: clearance("x", [(0, 0, 0.1)], oc.RobotParams()), "trajectory"),
        (lambda: clearance(oc.Trajectory(t=np.arange(3.0), x=np.zeros((3, 6)), u=np.zeros((2, 3)), omega=np.zeros((3, 3))), [(0, 0)],
                           oc.RobotParams()), "obstacles[0]"),
        (lambda: clearance(oc.Trajectory(t=np.arange(3.0), x=np.zeros((3, 6)), u=np.zeros((2, 3)), omega=np.zeros((3, 3))), [(0, 0, 0.1)], 3),
         "params"),
    ],
)
def test_bad_obstacle_inputs_are_one_line_errors(make, field):
    with pytest.raises(ConfigError) as exc:
        make()
    assert str(exc.value).startswith(field) and "\n" not in str(exc.value)


def test_global_and_local_a_plan_round_a_known_obstacle_and_one_it_did_not_know():
    """The planner's path as the reference, a second obstacle on it that the plan did not know,
    head-on: both backends deviate and rejoin; the RTI first stalls in front of it (one
    linearisation), says it is blocked (never "ok" while held), and slides round (its escape)."""
    from omnictrl.planning import Obstacle, PlanProblem

    robot = oc.OmniRobot()
    known = MovingObstacle(1.5, 0.05, 0.15)
    pl = oc.plan(robot, PlanProblem(start=(0.0, 0.0, 0.0), goal=(3.0, 0.0, 0.0), objective="effort", T=8.0, N=80, margin=MARGIN,
                                    obstacles=(Obstacle(known.x, known.y, known.radius),)))
    assert pl.success
    ref = pl.trajectory
    p = ref.x[int(0.6 * (len(ref.t) - 1)), :2]
    new = MovingObstacle(p[0], p[1], 0.1)
    assert clearance(ref, [new], robot).min() < -0.1  # the plan runs through it
    runs = {}
    for backend in ("ipopt", "rti"):
        ctrl = oc.NMPC(robot, horizon=20, dt=0.05, backend=backend, options=MPCOptions(obstacles=2, obstacle_margin=MARGIN))
        runs[backend] = oc.closed_loop(robot, ctrl, ref, T=9.0, dt_plant=0.001, obstacles=[known, new])
    ip = runs["ipopt"]
    assert ip.fallbacks == 0 and ip.clearance.min() >= 0.9 * MARGIN
    assert ip.position_error.max() > 0.1 and ip.position_error[-1] < 5e-3  # deviated, rejoined
    rt = runs["rti"]
    assert rt.clearance.min() >= 0.9 * MARGIN
    assert rt.position_error[-1] < 5e-3 and rt.fallback_counts["fallback"] + rt.fallback_counts["safe"] == 0
    speed = np.hypot(rt.trajectory.x[:-1, 3], rt.trajectory.x[:-1, 4])
    held = (speed < 0.01) & (rt.position_error[:-1] > 0.2)
    assert all(s == "stop" for s, h in zip(rt.status, held) if h)


def test_a_run_keeps_its_obstacles_through_npz_and_the_animation_moves_them(tmp_path):
    from omnictrl.animation import _Renderer, _scene, animate
    from omnictrl.obstacles import obstacle_records, obstacles_from_records

    robot = oc.OmniRobot()
    obs = [MovingObstacle(0.8, -1.0, 0.25, vy=0.5), Wall(0.0, 1.0, -0.6), MovingObstacle(0.9, 0.1, 0.05)]
    res = oc.closed_loop(robot, oc.NMPC(robot, options=MPCOptions(obstacles=3)), REF, T=1.0, obstacles=obs)
    back = oc.ClosedLoopResult.from_npz(res.to_npz(tmp_path / "run.npz"))
    assert back.obstacles == tuple(obs)
    np.testing.assert_array_equal(back.clearance, res.clearance)
    # a path given by a function is kept as its table at the run's times
    f = PathObstacle(0.2, lambda t: np.column_stack([t, 0.5 * t]))
    rec = obstacles_from_records(obstacle_records([f], np.array([0.0, 1.0, 2.0])))[0]
    np.testing.assert_allclose(rec.centre(np.array([0.5, 1.5])), f.centre(np.array([0.5, 1.5])), atol=1e-15)
    scene = _scene(back, robot.params)
    assert len(scene.moving) == 1 and scene.walls == ((0.0, 1.0, -0.6),) and scene.obstacles == ((0.9, 0.1, 0.05),)
    r = _Renderer(scene, robot.params)
    frames = list(r.frames(np.array([0.0, 1.0])))
    o, disc, _ = r.movers[0]
    np.testing.assert_allclose(disc.center, o.centre(np.array([1.0]))[0])  # drawn where it is at the last frame
    assert np.asarray(frames[0]).shape == np.asarray(frames[1]).shape and not np.array_equal(np.asarray(frames[0]), np.asarray(frames[1]))
    assert animate(back, tmp_path / "run.gif", params=robot.params, fps=5).stat().st_size > 0
    with pytest.raises(ConfigError, match=r"^obstacles\[0\]\.kind"):
        obstacles_from_records([{"kind": "square"}])


def test_an_obstacle_appearing_ahead_or_coming_head_on_is_steered_round_not_braked_into():
    """Two cases a new user met (found by trying the change as a user would). A circle
    perceived only 0.5 m ahead at 1 m/s, 0.12 m off the line: the first plan comes into the
    margin but stays clear of the circle, and following it steers round (braking straight on
    collided). A circle coming exactly head-on at 2 m/s: the RTI's half-planes face it squarely
    until they are turned, and then it dodges (it was hit 356 mm deep before)."""
    robot = oc.OmniRobot()
    line = oc.Line((0, 0, 0), (3, 0, 0), duration=5.0)
    ahead = MovingObstacle(line.state(np.array([2.0]))[0][0] + 0.5, 0.12, 0.1)
    ctrl = oc.NMPC(robot, backend="rti", options=MPCOptions(obstacles=1, obstacle_margin=MARGIN))
    res = oc.closed_loop(robot, ctrl, line, T=3.0, dt_plant=0.001, obstacles=lambda t: [ahead] if t >= 2.0 - 1e-9 else [])
    assert res.clearance.min() >= 0.9 * MARGIN and res.fallbacks == 0
    assert np.abs(res.trajectory.x[:, 1]).max() > 0.15  # it steered
    line6 = oc.Line((0, 0, 0), (3, 0, 0), duration=6.0)
    ctrl = oc.NMPC(robot, backend="rti", options=MPCOptions(obstacles=1, obstacle_margin=MARGIN))
    res = oc.closed_loop(robot, ctrl, line6, T=5.0, dt_plant=0.001, obstacles=[MovingObstacle(4.0, 0.0, 0.2, vx=-2.0)])
    assert res.clearance.min() >= 0.9 * MARGIN and res.fallbacks == 0


def test_a_failing_path_function_and_obstacles_held_by_the_controller(tmp_path):
    """Found by trying it as a user: a PathObstacle whose function fails must not raise out of
    the finished run (its clearance is unknown, NaN, there); obstacles the controller already
    holds are what the result measures against; a VelocityLoop takes an empty list."""
    robot = oc.OmniRobot()

    def for_the_horizon(t):  # written for the horizon's 21 node times only
        if len(t) != 21:
            raise ValueError("expected 21 times")
        return np.column_stack([np.full(len(t), 2.0), np.zeros(len(t))])

    def down_later(t):
        if np.max(t) > 1.5:
            raise RuntimeError("sensor down")
        return np.column_stack([np.full(len(t), 2.0), np.zeros(len(t))])

    res = oc.closed_loop(robot, oc.NMPC(robot, options=MPCOptions(obstacles=1)), REF, T=1.0, obstacles=[PathObstacle(0.1, for_the_horizon)])
    assert res.fallbacks == 0 and np.isnan(res.clearance).all()  # fine in the loop; unknown after it, not raised
    res.to_npz(tmp_path / "run.npz")  # the failing function is left out, not raised
    res = oc.closed_loop(robot, oc.NMPC(robot, options=MPCOptions(obstacles=1)), REF, T=1.0, obstacles=[PathObstacle(0.1, down_later)])
    assert res.status[0] == "ok" and res.status[-1] == "stop" and res.messages[-1].startswith("obstacle prediction failed")
    assert res.obstacle_stops == res.fallbacks > 0 and np.isfinite(res.clearance[0])
    held = oc.NMPC(robot, options=MPCOptions(obstacles=1))
    held.set_obstacles([MovingObstacle(3.0, 3.0, 0.1)])
    res = oc.closed_loop(robot, held, REF, T=0.2)
    assert res.obstacles == (MovingObstacle(3.0, 3.0, 0.1),) and res.clearance is not None
    loop = oc.VelocityLoop(robot, design_pi(robot, 20.0, 60.0))
    assert oc.closed_loop(robot, loop, REF, T=0.1, obstacles=[]).clearance is None


@pytest.mark.parametrize("backend", ["rti", "ipopt"])
def test_a_circle_faster_than_the_robot_can_escape_is_evaded_not_waited_for(backend):
    """A 0.3 m circle at 2 m/s straight at the robot (the independent check's case): no motion
    keeps clear, and standing would be run into too, so the plan of least intrusion is followed
    and said so (status "stop", never "ok" then). Braking there was measured at 456 mm deep."""
    robot = oc.OmniRobot()
    ob = MovingObstacle(1.2 / math.sqrt(2), 1.2 / math.sqrt(2), 0.3, -2 / math.sqrt(2), -2 / math.sqrt(2))
    ctrl = oc.NMPC(robot, horizon=20, dt=0.05, backend=backend, options=MPCOptions(obstacles=1, obstacle_margin=MARGIN))
    res = oc.closed_loop(robot, ctrl, REF, T=2.0, dt_plant=0.001, obstacles=[ob])
    evading = [k for k, m in enumerate(res.messages) if "following the plan of least intrusion" in m]
    assert evading and all(res.status[k] == "stop" for k in evading)
    assert res.clearance.min() > -0.35  # braking: -0.456 m


def test_the_clearance_is_the_plants_own_body():
    """A plant whose wheels sit wider than the controller's model (found by the independent
    check): the result measures the plant's footprint, not the model's."""
    from omnictrl.params import symmetric_layout

    robot = oc.OmniRobot()
    wide = oc.OmniRobot(robot.params.replace(wheels=symmetric_layout(3, 0.15, offset=-2 * math.pi / 3), name="wide"))
    ob = MovingObstacle(2.0, 2.0, 0.1)
    ctrl = oc.NMPC(robot, options=MPCOptions(obstacles=1))
    res = oc.closed_loop(wide, ctrl, REF, T=0.5, obstacles=[ob])
    own = np.hypot(res.fine.x[:, 0] - 2.0, res.fine.x[:, 1] - 2.0) - 0.1 - footprint_radius(wide.params)
    np.testing.assert_allclose(res.clearance, own, atol=1e-12)
    assert footprint_radius(wide.params) > footprint_radius(robot.params)
