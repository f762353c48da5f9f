"""The plant interface: RigidPlant, closed_loop on any plant, and its bad inputs."""

from __future__ import annotations

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.errors import ConfigError
from omnictrl.plants import Plant, RigidPlant, SteppedPlant, as_plant


@pytest.fixture(scope="module")
def robot():
    return oc.OmniRobot(oc.RobotParams())


class OffsetPlant:
    """A plant outside the library, with the protocol only (no ``advance``): a rigid robot
    whose drives add a constant torque offset (a disturbance the controller does not know)."""

    def __init__(self, robot, offset):
        self._inner = RigidPlant(robot, max_step=5e-4)
        self.offset = np.asarray(offset, dtype=float)
        self.nu, self.limits = self._inner.nu, self._inner.limits
        self.steps = 0

    def reset(self, x0, t0=0.0):
        self._inner.reset(x0, t0)

    def step(self, u, dt):
        self.steps += 1
        self._inner.step(np.asarray(u) + self.offset, dt)

    t = property(lambda self: self._inner.t)
    state = property(lambda self: self._inner.state)
    wheel_angles = property(lambda self: self._inner.wheel_angles)
    wheel_speeds = property(lambda self: self._inner.wheel_speeds)


def test_protocols(robot):
    p = RigidPlant(robot)
    assert isinstance(p, Plant) and isinstance(p, SteppedPlant)
    q = OffsetPlant(robot, np.zeros(3))
    assert isinstance(q, Plant) and not isinstance(q, SteppedPlant)
    assert as_plant(q) is q
    assert isinstance(as_plant(robot), RigidPlant)


def test_rigid_plant_matches_simulate(robot):
    """Stepping the plant reproduces the open-loop simulator (an independent rollout)."""
    x0 = np.array([0.1, -0.2, 0.3, 0.2, -0.1, 0.5])
    U = np.array([[0.3 * np.sin(0.1 * k), 0.2, -0.25 * np.cos(0.05 * k)] for k in range(200)])
    tr = oc.simulate(robot, x0, U, T=0.2, dt=1e-3)
    p = RigidPlant(robot, max_step=1e-3)
    p.reset(x0)
    for u in U:
        p.step(u, 1e-3)
    np.testing.assert_allclose(p.state, tr.x[-1], rtol=0, atol=1e-12)
    assert p.t == pytest.approx(0.2)
    np.testing.assert_allclose(p.wheel_speeds, np.asarray(robot.wheel_speeds(p.state)).ravel(), atol=1e-12)


def test_wheel_angles_are_the_integral_of_the_wheel_speeds(robot):
    """Without torque or friction the body twist is constant (rotation and translation
    conserve momentum in the body frame only when omega = 0: use a pure translation), so each
    wheel turns at a constant speed and its angle is speed times time."""
    x0 = np.array([0.0, 0.0, 0.4, 0.3, -0.2, 0.0])
    p = RigidPlant(robot)
    p.reset(x0)
    w0 = p.wheel_speeds.copy()
    for _ in range(500):
        p.step(np.zeros(3), 2e-3)
    np.testing.assert_allclose(p.wheel_angles, w0 * 1.0, rtol=1e-12, atol=1e-12)
    # With torques: the angle equals the quadrature of the speeds of a fine rollout.
    p.reset(x0)
    ws = [p.wheel_speeds]
    for k in range(400):
        p.step([0.2, -0.1, 0.15 * np.sin(0.02 * k)], 5e-4)
        ws.append(p.wheel_speeds)
    ws = np.array(ws)
    trap = 5e-4 * (0.5 * ws[0] + ws[1:-1].sum(axis=0) + 0.5 * ws[-1])
    np.testing.assert_allclose(p.wheel_angles, trap, atol=1e-6)


def test_advance_equals_steps(robot):
    a, b = RigidPlant(robot, max_step=1e-3), RigidPlant(robot, max_step=1e-3)
    x0 = [0, 0, 0, 0.2, 0.1, 0.3]
    a.reset(x0)
    b.reset(x0)
    X, W = a.advance([0.2, 0.1, -0.3], 5e-4, 10)
    for i in range(10):
        b.step([0.2, 0.1, -0.3], 5e-4)
        np.testing.assert_allclose(X[i], b.state, atol=1e-14)
        np.testing.assert_allclose(W[i], b.wheel_speeds, atol=1e-14)
    np.testing.assert_allclose(a.wheel_angles, b.wheel_angles, atol=1e-14)
    assert a.t == pytest.approx(b.t)


def test_closed_loop_on_a_robot_equals_an_open_loop_replay(robot):
    """``closed_loop(robot, ...)`` drives a RigidPlant: replaying its applied torques open loop
    with the simulator at the plant step gives the same states."""
    ref = oc.Lemniscate(amplitude=0.5, period=8.0)
    res = oc.closed_loop(robot, oc.VelocityLoop(robot, oc.PIGains(kp=0.5, ki=5.0), dt=0.01), ref, 1.0)
    fine = oc.simulate(robot, res.fine.x[0], np.repeat(res.trajectory.u, 10, axis=0), T=1.0, dt=1e-3)
    np.testing.assert_allclose(res.fine.x, fine.x, atol=1e-12)
    np.testing.assert_allclose(res.fine.omega, np.asarray(robot.mapped("wheel_speeds", len(fine.t))(fine.x.T)).T, atol=1e-12)


def test_closed_loop_on_a_foreign_plant(robot):
    """A plant with only the protocol (stepped one plant step at a time) runs unchanged: its
    constant torque offset moves the robot off the reference under the same feed-forward
    commands, and an open-loop replay of u + offset reproduces its states."""
    ref = oc.Lemniscate(amplitude=0.5, period=8.0)
    off = np.array([0.05, -0.05, 0.02])
    plant = OffsetPlant(robot, off)
    res = oc.closed_loop(plant, oc.FeedForward(robot, dt=0.01), ref, 2.0, dt_plant=5e-4)
    assert plant.steps == 200 * 20
    clean = oc.closed_loop(robot, oc.FeedForward(robot, dt=0.01), ref, 2.0, dt_plant=5e-4)
    # Same commands (feed-forward ignores the state), so the offset alone moves the robot away.
    np.testing.assert_allclose(res.commanded, clean.commanded, atol=1e-12)
    assert res.position_max_error > 10 * max(clean.position_max_error, 1e-4)
    replay = oc.simulate(robot, res.fine.x[0], np.repeat(res.trajectory.u + off, 20, axis=0), T=2.0, dt=5e-4)
    np.testing.assert_allclose(res.fine.x, replay.x, atol=1e-10)


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda r: RigidPlant("robot"), "robot"),
        (lambda r: RigidPlant(r, friction=-1.0), "friction"),
        (lambda r: RigidPlant(r, max_step=0.0), "max_step"),
        (lambda r: RigidPlant(r).reset([0, 0, 0]), "x0"),
        (lambda r: RigidPlant(r).reset([0, 0, 0, 0, 0, np.nan]), "x0"),
        (lambda r: RigidPlant(r).step([0, 0], 1e-3), "u"),
        (lambda r: RigidPlant(r).step([0, 0, np.inf], 1e-3), "u"),
        (lambda r: RigidPlant(r).step([0, 0, 0], -1e-3), "dt"),
        (lambda r: RigidPlant(r).advance([0, 0, 0], 1e-3, 0), "m"),
        (lambda r: as_plant(object()), "plant"),
        (lambda r: oc.closed_loop(object(), oc.FeedForward(r), oc.Lemniscate(), 0.1), "plant"),
        (lambda r: oc.closed_loop(r, oc.FeedForward(r), oc.Lemniscate(), 0.1, sensors="encoders"), "sensors"),
    ],
)
def test_bad_inputs(robot, make, field):
    with pytest.raises(ConfigError) as e:
        make(robot)
    msg = str(e.value)
    assert msg.startswith(field) and "\n" not in msg


class OffsetRigid(RigidPlant):
    """A subclass that overrides ``step`` only: its ``advance`` (inherited) must not be used."""

    def step(self, u, dt):
        super().step(np.asarray(u) + np.array([0.05, -0.05, 0.0]), dt)


class Forwarding:
    """A wrapper forwarding everything it does not define (``advance`` included) to a plant."""

    def __init__(self, inner, offset):
        self._inner, self.offset = inner, np.asarray(offset, dtype=float)

    def step(self, u, dt):
        self._inner.step(np.asarray(u) + self.offset, dt)

    def __getattr__(self, name):
        return getattr(self._inner, name)


def test_a_plants_own_step_is_what_runs(robot):
    """closed_loop takes ``advance`` only where the class defines it with ``step``: an
    overriding subclass and a forwarding wrapper are stepped through their own ``step``."""
    from omnictrl.plants.base import uses_advance

    ref, ff = oc.Lemniscate(amplitude=0.5, period=8.0), oc.FeedForward(robot, dt=0.01)
    clean = oc.closed_loop(robot, ff, ref, 1.0)
    for plant in (OffsetRigid(robot, max_step=1e-3), Forwarding(RigidPlant(robot, max_step=1e-3), [0.05, -0.05, 0.0])):
        assert not uses_advance(plant)
        res = oc.closed_loop(plant, oc.FeedForward(robot, dt=0.01), ref, 1.0)
        replay = oc.simulate(robot, res.fine.x[0], np.repeat(res.trajectory.u + [0.05, -0.05, 0.0], 10, axis=0), T=1.0, dt=1e-3)
        np.testing.assert_allclose(res.fine.x, replay.x, atol=1e-12)
        assert np.max(np.abs(res.fine.x - clean.fine.x)) > 1e-4
    assert uses_advance(RigidPlant(robot))


class Broken(OffsetPlant):
    def __init__(self, robot, fault):
        super().__init__(robot, np.zeros(3))
        self.fault = fault

    def step(self, u, dt):
        if self.fault == "raises":
            raise RuntimeError("motor driver fault")
        if self.fault != "frozen":
            super().step(u, dt)

    @property
    def state(self):
        return self._inner.state[:3] if self.fault == "short" else self._inner.state


@pytest.mark.parametrize(
    "fault, error, says",
    [("short", ConfigError, "plant.state"), ("frozen", ConfigError, "plant.t"), ("raises", oc.SolverFailed, "motor driver fault")],
)
def test_a_faulty_plant_is_named_not_a_traceback(robot, fault, error, says):
    with pytest.raises(error) as e:
        oc.closed_loop(Broken(robot, fault), oc.FeedForward(robot, dt=0.01), oc.Lemniscate(), 0.1)
    assert says in str(e.value) and "\n" not in str(e.value)
