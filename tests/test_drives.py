"""Mecanum wheels and DC gear-motor drives, checked against derivations of their own.

The kinematics are checked by decomposing the contact point's velocity into the wheel's rolling
and the rollers' free sliding (a 2 x 2 solve, not the column formula), and against the matrix
printed by Lynch and Park; the dynamics by Lagrange-d'Alembert in world coordinates with the
wheel angles as coordinates and the constraint matrix differentiated numerically (not ``Mbar``
and ``H``); the motor by the first-order spin-up
it has in closed form.
"""

from __future__ import annotations

import functools
import json
import math
import os

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.drives import ROBOTINO_MOTOR, Motor
from omnictrl.errors import ConfigError
from omnictrl.geometry import matrix_rank, wheel_matrix
from omnictrl.params import PAPER_LAYOUT, Limits, RobotParams, Wheel, rectangular_layout
from omnictrl.plants import replay_through_motor


def _rot(phi: float) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _wheel_rates_by_decomposition(p: RobotParams, twist: np.ndarray) -> np.ndarray:
    """Each wheel's speed from its hub's velocity ``v = r thetadot d + rho s``: rolling along the
    drive ``d`` plus free sliding along ``s``, the rollers' rolling direction, at ``gamma``
    from the axle direction ``n`` (``s = cos gamma n - sin gamma d``)."""
    vx, vy, om = twist
    out = []
    for w in p.wheels:
        x, y = w.distance * math.cos(w.position), w.distance * math.sin(w.position)
        v = np.array([vx - om * y, vy + om * x])
        d = np.array([math.cos(w.drive), math.sin(w.drive)])
        n = np.array([-d[1], d[0]])
        s = math.cos(w.roller) * n - math.sin(w.roller) * d
        sol = np.linalg.solve(np.column_stack([p.r * d, s]), v)
        out.append(sol[0])
    return np.array(out)


@pytest.mark.parametrize("seed", range(5))
def test_mecanum_kinematics_equal_an_independent_decomposition(seed):
    rng = np.random.default_rng(seed)
    p = None
    while p is None:  # a random layout of rank < 3 (refused) is drawn again
        wheels = tuple(Wheel(position=rng.uniform(-3, 3), distance=rng.uniform(0.1, 0.3), drive=rng.uniform(-3, 3),
                             roller=rng.uniform(-1.2, 1.2)) for _ in range(4))
        try:
            p = RobotParams(wheels=wheels)
        except ConfigError:
            p = None
    robot = oc.OmniRobot(p)
    for _ in range(5):
        twist = rng.normal(size=3)
        phi = rng.uniform(-3, 3)
        x = np.r_[0.0, 0.0, phi, _rot(phi) @ twist]
        got = np.asarray(robot.wheel_speeds(x)).ravel()
        np.testing.assert_allclose(got, _wheel_rates_by_decomposition(p, twist), rtol=1e-12, atol=1e-12)


def test_mecanum_matrix_is_lynch_and_park_13_2():
    """``u = H(0) V_b`` of *Modern Robotics* eq. (13.10): rows ``[-l-w, 1, -1], [l+w, 1, 1],
    [l+w, 1, -1], [-l-w, 1, 1]`` over ``r``, for ``V_b = (omega, vx, vy)``."""
    lx, ly, r = 0.2, 0.15, 0.05
    p = RobotParams.mecanum()
    H = np.array([[-lx - ly, 1, -1], [lx + ly, 1, 1], [lx + ly, 1, -1], [-lx - ly, 1, 1]]) / r
    ours = (p.A.T / p.r)[:, [2, 0, 1]]
    np.testing.assert_allclose(ours, H, atol=1e-14)
    assert matrix_rank(p.A) == 3


def test_omni_wheel_column_is_the_papers_bit_for_bit():
    for w in PAPER_LAYOUT + RobotParams.four_wheel().wheels:
        old = np.array([math.cos(w.drive), math.sin(w.drive), w.distance * math.sin(w.drive - w.position)])
        assert np.array_equal(wheel_matrix([w])[:, 0], old)


def _world_accel_by_lagrange(p: RobotParams, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """``qddot`` by Lagrange-d'Alembert in the coordinates ``(X, Y, phi, theta_1..n)``: the
    wheel constraints ``thetadot = C(phi)^T qdot`` (``C = R G^T``, ``G`` the wheel rates per body
    twist from the decomposition above) are not integrable, so they are not substituted into
    the Lagrangian; with ``L = 1/2 qdot^T diag(m, m, Iz) qdot + 1/2 J |thetadot|^2``, the
    admissible variations ``dtheta = C^T dq`` give ``(M + J C C^T) qddot = C tau - J C
    Cdot^T qdot``, with ``Cdot = dC/dphi phidot`` by central differences."""
    G = np.column_stack([_wheel_rates_by_decomposition(p, e) for e in np.eye(3)])

    def C(phi: float) -> np.ndarray:
        return _rot(phi) @ G.T

    phi, qd = x[2], x[3:]
    h = 1e-6
    Cdot = (C(phi + h) - C(phi - h)) / (2 * h) * qd[2]
    Cp = C(phi)
    M = np.diag([p.m, p.m, p.Iz]) + p.J * Cp @ Cp.T
    return np.linalg.solve(M, Cp @ tau - p.J * Cp @ Cdot.T @ qd)


@pytest.mark.parametrize("params", [RobotParams.mecanum(), RobotParams(wheels=rectangular_layout(0.3, 0.1, roller=0.5), J=2e-3)],
                         ids=["mecanum-preset", "rect-gamma-0.5"])
def test_mecanum_dynamics_equal_lagrange_dalembert_in_world_coordinates(params):
    p = params.replace(limits=Limits())  # the torque box: the model's own input
    robot = oc.OmniRobot(p)
    rng = np.random.default_rng(3)
    for _ in range(6):
        x = np.r_[rng.normal(size=2), rng.uniform(-3, 3), rng.normal(size=2), rng.normal()]
        tau = rng.normal(size=4) * 0.3
        got = np.asarray(robot.forward_dynamics(x, tau)).ravel()
        np.testing.assert_allclose(got[3:], _world_accel_by_lagrange(p, x, tau), rtol=1e-7, atol=1e-8)
        np.testing.assert_allclose(got[:3], x[3:], rtol=0, atol=0)


def test_rigid_plant_spin_up_under_a_voltage_is_the_first_order_solution():
    """Equal voltages on the symmetric three-wheel base turn it in place: ``(Iz + 3 J L^2 / r^2)
    omega_dot = 3 (L / r) n eta k_t (V - k_e n L omega / r) / R``, a first-order lag to
    ``omega_ss = V r / (k_e n L)``."""
    mot = Motor(gear=16.0, k_t=0.05, k_e=0.05, resistance=6.0, efficiency=0.8, command="voltage")
    p = RobotParams(J=4e-4, limits=Limits(tau_max=math.inf, omega_max=math.inf, motor=mot))
    L, r = p.wheels[0].distance, p.r
    V = 6.0
    c = mot.torque_per_amp / mot.resistance
    a = 3 * (L / r) * c * mot.volts_per_speed * L / r
    Ieff = p.Iz + 3 * p.J * L**2 / r**2
    om_ss = V * r / (mot.volts_per_speed * L)
    plant = oc.plants.RigidPlant(p, max_step=1e-3)
    plant.reset(np.zeros(6))
    for k in range(1, 21):
        plant.step(np.full(3, V), 0.05)
        t = 0.05 * k
        want = om_ss * (1.0 - math.exp(-a / Ieff * t))
        assert plant.state[5] == pytest.approx(want, rel=1e-9, abs=1e-10)
    np.testing.assert_allclose(plant.state[:2], 0.0, atol=1e-12)


def test_motor_envelope_and_its_inverse():
    m = ROBOTINO_MOTOR
    rng = np.random.default_rng(0)
    w, tau = rng.uniform(-35, 35, 2000), rng.uniform(-2, 2, 2000)
    inside = (np.abs(m.voltage(tau, w)) <= m.v_bus) & (np.abs(m.current(tau)) <= m.i_max)
    assert 200 < inside.sum() < 1900
    # inside the envelope the drive makes exactly the torque whose voltage it is given
    np.testing.assert_allclose(m.torque_from_voltage(m.voltage(tau, w), w)[inside], tau[inside], atol=1e-12)
    lo, hi = m.torque_bounds(w)
    assert np.array_equal((tau >= lo - 1e-12) & (tau <= hi + 1e-12), inside)
    assert m.torque_bounds(0.0)[1] == pytest.approx(m.peak_torque)  # at standstill the current limit binds
    assert m.no_load_speed == pytest.approx(24.0 / (0.0514 * 16))
    assert m.torque_bounds(m.no_load_speed)[1] == pytest.approx(0.0, abs=1e-12)
    # a torque command is clipped to the envelope, a voltage acts through the back-EMF
    tq = Motor(**{**m.to_dict(), "command": "torque"})
    np.testing.assert_allclose(tq.torque_from_command(tau, w), np.clip(tau, lo, hi), atol=1e-12)


def test_limits_with_a_motor_cap_the_torque_at_the_current_limit():
    lim = Limits(tau_max=5.0, motor=ROBOTINO_MOTOR)
    assert lim.tau_max == pytest.approx(16 * 0.85 * 0.0514 * 2.0)
    assert Limits(tau_max=0.3, motor=ROBOTINO_MOTOR).tau_max == 0.3
    lo, hi = lim.torque_bounds(np.array([0.0, 20.0]))
    assert hi[1] < hi[0] == pytest.approx(lim.tau_max)


def test_toml_round_trip_with_a_motor_and_rollers(tmp_path):
    for p in (RobotParams.robotino(), RobotParams.mecanum(), RobotParams()):
        f = tmp_path / "r.toml"
        p.to_toml(f)
        assert RobotParams.from_toml(f) == p
    assert "[motor]" not in RobotParams().to_toml() and "roller = " not in RobotParams().to_toml()


@functools.lru_cache(maxsize=1)
def _tiny_plan():
    res = oc.plan(oc.OmniRobot(RobotParams.robotino()), oc.PlanProblem(start=[0, 0, 0], goal=[0.3, 0, 0], objective="time", N=10))
    return res.trajectory, res.verification.replay


def _cut(tr, k):
    """``tr`` without its last ``k`` samples (no longer a whole number of steps per interval)."""
    return oc.Trajectory(t=tr.t[:-k], x=tr.x[:-k], u=tr.u[:-k], omega=tr.omega[:-k])


@pytest.mark.parametrize(
    "build, field",
    [
        (lambda: Motor(gear=16, k_t=0.05, k_e=0.05, resistance=-1.0), "Motor.resistance"),
        (lambda: Motor(gear=16, k_t=0.05, k_e=0.05, resistance=1.0, efficiency=1.5), "Motor.efficiency"),
        (lambda: Motor(gear=16, k_t=0.05, k_e=0.05, resistance=1.0, command="pwm"), "Motor.command"),
        (lambda: Motor(gear=0, k_t=0.05, k_e=0.05, resistance=1.0), "Motor.gear"),
        (lambda: Motor(gear=16, k_t=0.05, k_e=0.05, resistance=1.0, v_bus=float("nan")), "Motor.v_bus"),
        (lambda: Wheel(position=0.0, distance=0.2, drive=0.0, roller=math.pi / 2), "Wheel.roller"),
        (lambda: Wheel(position=0.0, distance=0.2, drive=0.0, roller="45"), "Wheel.roller"),
        (lambda: RobotParams(wheels=rectangular_layout(0.2, 0.15, roller=0.0)), "RobotParams.wheels"),
        (lambda: RobotParams.robotino(J=1e-5), "RobotParams.J"),
        (lambda: Limits(motor="robotino"), "Limits.motor"),
        (lambda: RobotParams.from_dict({"motor": {"gear": 16, "k_t": 0.05}}), "motor: missing"),
        (lambda: RobotParams.from_dict({"motor": {"gear": 16, "k_t": 0.05, "k_e": 0.05, "resistance": 1, "volts": 3}}), "motor: unknown keys"),
        (lambda: replay_through_motor(RobotParams(), *_tiny_plan()), "params.limits.motor"),
        (lambda: replay_through_motor(RobotParams.robotino(), *_tiny_plan(), command="pwm"), "command"),
        (lambda: replay_through_motor(RobotParams.robotino(), _tiny_plan()[0], _cut(_tiny_plan()[1], 3)), "replay"),
    ],
)
def test_bad_drive_inputs_are_one_line_errors_naming_the_field(build, field):
    with pytest.raises(ConfigError) as exc:
        build()
    msg = str(exc.value)
    assert field in msg and "\n" not in msg


# --------------------------------------------------------------------------- through the capabilities
def _replay_volts(motor: Motor, res) -> float:
    """Largest ``|V| / V_bus`` of a plan's held torques at its fine replay's wheel speeds."""
    fine = res.verification.replay
    m = (len(fine.t) - 1) // res.trajectory.K
    U = np.repeat(res.trajectory.u, m, axis=0)
    return float(max(np.abs(motor.voltage(U, fine.omega[:-1])).max(), np.abs(motor.voltage(U, fine.omega[1:])).max()) / motor.v_bus)


def test_minimum_time_plan_keeps_the_envelope_and_a_motor_driven_replay_reaches_the_goal():
    p = RobotParams.robotino()
    pb = oc.PlanProblem(start=[0, 0, 0], goal=[2.0, 1.0, 0.5], objective="time", N=40)
    res = oc.plan(oc.OmniRobot(p), pb)
    assert res.status.value == "solved", res.message
    assert _replay_volts(p.motor, res) <= 1 + 1e-3
    # The envelope binds somewhere (else this test would not test it) ...
    assert _replay_volts(p.motor, res) > 0.99
    # ... and a drive that clips torque commands to the envelope replays the plan to its goal.
    tq = p.replace(limits=Limits(tau_max=math.inf, omega_max=25.0, motor=Motor(**{**p.motor.to_dict(), "command": "torque"})))
    plant = oc.plants.RigidPlant(tq, max_step=1e-3)
    plant.reset(res.trajectory.x[0])
    h = res.trajectory.t[1] - res.trajectory.t[0]
    for u in res.trajectory.u:
        plant.step(u, h)
    assert np.hypot(*(plant.state[:2] - res.trajectory.x[-1, :2])) < 1e-3
    # The box of today (0.6 N m) through the same drive misses: the envelope is slower at speed.
    box = oc.plan(oc.OmniRobot(p.replace(limits=Limits(tau_max=0.6, omega_max=25.0))), pb)
    plant.reset(box.trajectory.x[0])
    hb = box.trajectory.t[1] - box.trajectory.t[0]
    for u in box.trajectory.u:
        plant.step(u, hb)
    assert _replay_volts(p.motor, box) > 1.05
    assert np.hypot(*(plant.state[:2] - box.trajectory.x[-1, :2])) > 5e-3


def test_energy_plan_takes_its_copper_loss_from_the_motor():
    p = RobotParams.robotino()
    pl = oc.planning.Planner(oc.OmniRobot(p), oc.PlanProblem(start=[0, 0, 0], goal=[1, 0, 0], objective="energy", T=3.0, N=20))
    assert pl.copper_loss == pytest.approx(p.motor.resistance / (16 * 0.85 * 0.0514) ** 2)
    pl2 = oc.planning.Planner(oc.OmniRobot(p), oc.PlanProblem(start=[0, 0, 0], goal=[1, 0, 0], objective="energy", T=3.0, N=20, copper_loss=2.0))
    assert pl2.copper_loss == 2.0


@pytest.mark.parametrize("backend", ["rti", "ipopt"])
def test_nmpc_keeps_the_voltage_envelope_where_the_box_would_leave_it(backend):
    p = RobotParams.robotino()
    ref = oc.references.Lemniscate(period=8.0, amplitude=1.2)
    x0 = np.r_[ref.state(np.array([0.0]))[0][:3], 0, 0, 0]
    robot = oc.OmniRobot(p)
    out = {}
    for name, lim in (("envelope", p.limits), ("box", Limits(tau_max=p.limits.tau_max, omega_max=25.0))):
        ctrl = oc.NMPC(robot, horizon=15, dt=0.05, backend=backend, limits=lim)
        res = oc.closed_loop(oc.plants.RigidPlant(p), ctrl, ref, T=3.0, x0=x0)
        assert res.fallbacks == 0 and res.drive is not None and res.drive.unit == "V"
        # the voltage the controller's torques need at the true wheel speeds at each sample
        w = res.trajectory.omega[:-1]
        out[name] = float(np.abs(p.motor.voltage(res.trajectory.u, w)).max())
    assert out["envelope"] <= p.motor.v_bus * (1 + 1e-6)
    assert out["box"] > p.motor.v_bus * 1.02


def test_a_motor_without_back_emf_or_limits_changes_nothing():
    """The motor model with k_e = 0 and infinite limits, torque commands: every result equal to
    the robot without a motor (to 1e-12)."""
    p0 = RobotParams()
    mot = Motor(gear=16, k_t=0.05, k_e=0.0, resistance=2.0, command="torque")
    p1 = p0.replace(limits=Limits(tau_max=p0.limits.tau_max, omega_max=p0.limits.omega_max, motor=mot))
    pb = oc.PlanProblem(start=[0, 0, 0], goal=[1.0, 0.5, 0.3], objective="time", N=20)
    r0, r1 = oc.plan(oc.OmniRobot(p0), pb), oc.plan(oc.OmniRobot(p1), pb)
    np.testing.assert_allclose(r1.trajectory.u, r0.trajectory.u, atol=1e-12, rtol=0)
    ref = oc.references.Lemniscate(period=10.0)
    res = [oc.closed_loop(oc.plants.RigidPlant(p), oc.NMPC(oc.OmniRobot(p), horizon=10, dt=0.05), ref, T=1.0) for p in (p0, p1)]
    np.testing.assert_allclose(res[1].trajectory.u, res[0].trajectory.u, atol=1e-12, rtol=0)
    np.testing.assert_allclose(res[1].trajectory.x, res[0].trajectory.x, atol=1e-12, rtol=0)
    assert res[1].drive is None


def test_feasibility_report_gives_the_voltage_and_current_a_reference_needs():
    p = RobotParams.robotino()
    robot = oc.OmniRobot(p)
    t = np.arange(0.0, 8.0, 0.01)
    rep = oc.check_feasibility(robot, oc.references.Lemniscate(period=8.0, amplitude=1.2), t)
    # its own computation: V = R i + k_e n thetadot with i = tau / (n eta k_t)
    i = rep.tau / (16 * 0.85 * 0.0514)
    np.testing.assert_allclose(rep.current, i, rtol=1e-14)
    np.testing.assert_allclose(rep.voltage, 5.95 * i + 0.0514 * 16 * rep.omega, rtol=1e-12, atol=1e-12)
    assert not rep.feasible and rep.voltage_violations
    assert "motor voltage" in rep.verdict and "motor voltage" in rep.limit_report.summary_line()
    assert rep.limit_report.checks["motor voltage"].violated
    slow = oc.check_feasibility(robot, oc.references.Lemniscate(period=20.0), t)
    assert slow.feasible and not slow.limit_report.checks["motor voltage"].violated


def test_velocity_loop_saturates_at_the_envelope_of_the_measured_speed():
    p = RobotParams.robotino()
    robot = oc.OmniRobot(p)
    loop = oc.VelocityLoop(robot, oc.PIGains(kp=50.0, ki=0.0), pose_gain=None, feedforward=False,
                           reference=oc.references.Hold([0.0, 0.0, 0.0]))
    # moving at 20 rad/s on every wheel: the supply leaves (24 - 0.8224 * 20) / 8.51 = 0.89 N m forward
    x = np.r_[0, 0, 0, 0, 0, 20.0 * p.r / p.wheels[0].distance]
    u = loop.step(x, 0.0).u
    lo, hi = p.motor.torque_bounds(np.full(3, 20.0))
    np.testing.assert_allclose(u, lo, rtol=1e-12)  # braking hard: the current limit binds
    assert lo[0] == pytest.approx(-p.motor.peak_torque)
    x[5] = -x[5]
    u = loop.step(x, 0.0).u
    np.testing.assert_allclose(u, p.motor.torque_bounds(np.full(3, -20.0))[1], rtol=1e-12)


def test_the_realtime_link_refuses_what_it_does_not_carry_yet(tmp_path):
    """The exported RTI step carries the supply's rows now (tests/test_export_qp.py); the
    exported velocity loop and the local real-time link do not."""
    p = RobotParams.robotino()
    with pytest.raises(ConfigError, match="controller.limits.motor"):
        oc.export_c(oc.VelocityLoop(oc.OmniRobot(p), oc.PIGains(0.05, 0.8)), tmp_path / "x", build=False)
    from omnictrl.realtime.io import LocalIO

    with pytest.raises(ConfigError, match="plant.limits.motor.command"):
        LocalIO(oc.OmniRobot(p))
    assert not (tmp_path / "x").exists()


# --------------------------------------------------------------------------- MuJoCo: rollers and motors
@pytest.mark.parametrize("pattern, axis", [((1, 1, 1, 1), 0), ((-1, 1, -1, 1), 1), ((-1, 1, 1, -1), 2)], ids=["forward", "sideways", "turn"])
def test_mujoco_mecanum_moves_as_the_rigid_model_says(pattern, axis):
    """Forward, sideways and turning torque patterns: the contact plant moves along the same
    axis as the rigid model, by 85-100 % of it (its soft contact and wandering contact point
    lose a little), and hardly at all along the others."""
    from omnictrl.plants import MujocoPlant

    p = RobotParams.mecanum().replace(limits=Limits(tau_max=1.0, omega_max=30.0))
    moved = {}
    for name, plant in (("rigid", oc.plants.RigidPlant(p)), ("mujoco", MujocoPlant(p))):
        plant.reset(np.zeros(6))
        for _ in range(10):
            plant.step(0.1 * np.array(pattern, dtype=float), 0.05)
        moved[name] = plant.state[:3]
    ratio = moved["mujoco"][axis] / moved["rigid"][axis]
    assert 0.85 < ratio <= 1.0
    others = np.delete(moved["mujoco"], axis)
    assert np.abs(others).max() < 0.1 * abs(moved["mujoco"][axis])


def test_mujoco_voltage_actuator_spins_up_like_the_rigid_motor():
    from omnictrl.plants import MujocoPlant

    p = RobotParams.robotino()
    out = []
    for plant in (oc.plants.RigidPlant(p), MujocoPlant(p)):
        plant.reset(np.zeros(6))
        for _ in range(20):
            plant.step(np.array([-6.0, 6.0, 0.0]), 0.05)
        out.append(plant.wheel_speeds)
    np.testing.assert_allclose(out[1], out[0], rtol=0.02, atol=1e-6)
    assert out[0][1] == pytest.approx(7.29, abs=0.01)  # near its steady state under the back-EMF


def test_nmpc_with_voltage_commands_tracks_the_lemniscate_on_the_mujoco_mecanum_base():
    from omnictrl.mpc import MPCOptions
    from omnictrl.plants import MujocoPlant

    p = RobotParams.mecanum()
    ctrl = oc.NMPC(oc.OmniRobot(p), horizon=20, dt=0.05, options=MPCOptions(offset_free=1.0))
    res = oc.closed_loop(MujocoPlant(p), ctrl, oc.references.Lemniscate(period=20.0), T=8.0)
    e, t = res.position_error, res.trajectory.t
    assert float(np.sqrt(np.mean(e[t >= 2.0] ** 2))) < 2e-3
    assert res.drive is not None and res.drive.clipped == 0 and np.abs(res.drive.sent).max() <= p.motor.v_bus
    assert res.fallbacks == 0 and res.limits_report.ok


def test_mujoco_mecanum_plant_is_built_to_the_lumped_parameters():
    from omnictrl.plants import MujocoPlant

    p = RobotParams.mecanum()
    q = MujocoPlant(p).lumped_params()
    np.testing.assert_allclose(q.rollers, p.rollers, atol=0)
    assert q.J == pytest.approx(p.J, rel=1e-9) and q.r == pytest.approx(p.r, rel=1e-9) and q.m == pytest.approx(p.m, rel=1e-12)
    assert q.Iz == pytest.approx(p.Iz, rel=1e-4)
    assert q.motor == p.motor and q.limits.tau_max == p.limits.tau_max
    np.testing.assert_allclose(q.A, p.A, atol=1e-9)


def test_closed_loop_with_a_voltage_plant_keeps_its_commands_in_every_file(tmp_path):
    p = RobotParams.robotino()
    res = oc.closed_loop(oc.plants.RigidPlant(p), oc.NMPC(oc.OmniRobot(p), horizon=10, dt=0.05), oc.references.Lemniscate(period=20.0), T=1.0)
    dr = res.drive
    # The volts sent make the controller's torques at the mean of the speeds it saw and those it
    # predicts for the sample's end (the true state and, on an exact plant, nearly the next one):
    # within 0.05 V of the voltage at the measured mean, and 10x closer to it than to the
    # voltage at the sample's first instant (what a first version sent).
    w = res.trajectory.omega
    a, b = 5.95 / (16 * 0.85 * 0.0514), 0.0514 * 16
    at_mean = a * res.trajectory.u + b * 0.5 * (w[:-1] + w[1:])
    at_start = a * res.trajectory.u + b * w[:-1]
    assert np.abs(dr.sent - at_mean).max() < 0.05
    assert np.abs(dr.sent - at_mean).max() < 0.1 * np.abs(dr.sent - at_start).max()
    back = oc.ClosedLoopResult.from_npz(res.to_npz(tmp_path / "r.npz"))
    np.testing.assert_array_equal(back.drive.sent, dr.sent)
    assert back.motor == p.motor and back.summary()["drive"] == res.summary()["drive"]
    res.to_csv(tmp_path / "c.csv")
    head = (tmp_path / "c.csv").read_text().splitlines()[0]
    assert "V1_sent[V]" in head and "V3_sent[V]" in head


# --------------------------------------------------------------------------- identification of the motor
def _volt_schedule(K: int = 1500, dt: float = 0.01) -> np.ndarray:
    t = np.arange(K) * dt
    return np.column_stack([8 * np.sin(2 * np.pi * f * t + ph) + 4 * np.sin(2 * np.pi * 3.1 * f * t) for f, ph in ((0.31, 0), (0.23, 1), (0.41, 2))])


def test_identify_motor_recovers_r_and_k_e_from_a_voltage_and_current_log(tmp_path):
    from omnictrl.identification import Log, identify_motor, record
    from omnictrl.sensors import Encoders

    p = RobotParams.robotino()
    log = record(oc.plants.RigidPlant(p), _volt_schedule(), 0.01, sensors=[Encoders(counts_per_rev=2048)])
    # the drive's channels are its physics at the time stamps: V = R i + k_e n thetadot exactly
    assert log.volts is not None and log.amps is not None
    # through the CSV, with a noisy current sensor written by hand
    rng = np.random.default_rng(1)
    noisy = Log(log.t, log.tau, counts=log.counts, counts_per_rev=log.counts_per_rev, volts=log.volts,
                amps=log.amps + rng.normal(0.0, 0.01, log.amps.shape), meta=log.meta)
    back = Log.from_csv(noisy.to_csv(tmp_path / "motor.csv"))
    np.testing.assert_array_equal(back.volts, noisy.volts)
    fit = identify_motor(back, p.motor)
    assert fit.resistance == pytest.approx(5.95, rel=0.02) and fit.k_e == pytest.approx(0.0514, rel=0.02)
    assert fit.k_t == fit.k_e and fit.motor.resistance == fit.resistance and fit.motor.gear == 16.0
    # tighter than the goal: the fit's own error bars are honest within a few sigma of the truth
    assert abs(fit.resistance - 5.95) < 5 * fit.std["resistance"] + 0.01
    assert fit.gain == pytest.approx(16 * 0.85 * 0.0514 / 5.95, rel=0.02)
    npz = Log.from_npz(noisy.to_npz(tmp_path / "motor.npz"))
    np.testing.assert_array_equal(npz.amps, noisy.amps)


def test_identify_motor_on_the_mujoco_plant_reports_the_lumped_gain():
    from omnictrl.identification import identify_motor, record
    from omnictrl.plants import MujocoPlant

    p = RobotParams.robotino()
    fit = identify_motor(record(MujocoPlant(p), _volt_schedule(800), 0.01, noise={"wheel_angles": 8.9e-4, "amps": 0.01}), p.motor)
    assert fit.gain == pytest.approx(p.motor.torque_per_amp / p.motor.resistance, rel=0.02)
    assert fit.emf_damping == pytest.approx(p.motor.torque_per_amp * p.motor.volts_per_speed / p.motor.resistance, rel=0.02)


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda L, p: (L(_t50(), _u50(), _a50()), p.motor), "log.volts"),
        (lambda L, p: (L(_t50(), _u50(), _a50(), volts=_u50()), p.motor), "log.amps"),
        (lambda L, p: (L(_t50()[:10], _u50()[:10], _a50()[:10], volts=_u50()[:10], amps=_u50()[:10]), p.motor), "log"),
        (lambda L, p: (L(_t50(), _u50(), _a50(), volts=_u50(), amps=_u50()), "16:1"), "prior"),
        (lambda L, p: (L(_t50(), _u50(), np.zeros((50, 3)), volts=_u50(), amps=np.ones((50, 3))), p.motor), "log"),
    ],
)
def test_identify_motor_bad_inputs_are_one_line_errors(make, field):
    from omnictrl.identification import Log, identify_motor

    log, prior = make(Log, RobotParams.robotino())
    with pytest.raises(ConfigError) as exc:
        identify_motor(log, prior)
    assert str(exc.value).startswith(field) and "\n" not in str(exc.value)


def _t50():
    return np.arange(50) * 0.01


def _u50():
    return np.tile(np.sin(np.arange(50) * 0.3)[:, None], (1, 3))


def _a50():
    return np.cumsum(_u50(), axis=0) * 0.01


def test_record_refuses_current_noise_on_a_torque_plant():
    from omnictrl.identification import record

    with pytest.raises(ConfigError, match="noise\\['amps'\\]"):
        record(oc.plants.RigidPlant(RobotParams()), np.zeros((5, 3)), 0.01, noise={"amps": 0.01})


def test_identify_fits_the_motor_too_when_the_logs_hold_voltages_and_currents(tmp_path):
    from omnictrl.identification import identify, record

    p = RobotParams.robotino()
    truth = p.replace(m=12.0, Iz=0.22, limits=Limits(tau_max=math.inf, omega_max=25.0, motor=Motor(**{**p.motor.to_dict(), "resistance": 6.5})))
    log = record(oc.plants.RigidPlant(truth), _volt_schedule(1200), 0.01, noise={"wheel_angles": 8.9e-4, "gyro": 1e-3, "amps": 0.01})
    ident = identify(oc.OmniRobot(p), [log], ("m", "Iz"))
    assert ident.motor is not None and ident.motor.resistance == pytest.approx(6.5, rel=0.02)
    assert ident.params.motor.resistance == ident.motor.resistance
    ident.write(tmp_path / "out", figures=False)
    back = RobotParams.from_toml(tmp_path / "out" / "robot.toml")
    assert back.motor.resistance == pytest.approx(6.5, rel=0.02)
    assert "## Motor" in (tmp_path / "out" / "report.md").read_text()


def test_export_of_a_robot_with_an_unbounded_motor_loads_and_equals_python(tmp_path):
    """A motor without a supply bound (v_bus = inf) is a torque box for the C step: it exports,
    its manifest's infinite values come back (they are null in its JSON), and C equals Python."""
    from omnictrl.codegen import find_compiler
    from omnictrl.export import export_c, load_c

    if find_compiler()[0] is None and not os.environ.get("CI"):  # in CI a missing compiler fails, as in test_export
        pytest.skip("no C compiler")
    mot = Motor(gear=16.0, k_t=0.0514, k_e=0.0514, resistance=5.95, i_max=1.0, command="torque")
    p = RobotParams(limits=Limits(tau_max=math.inf, omega_max=25.0, motor=mot))
    robot = oc.OmniRobot(p)
    export_c(oc.NMPC(robot, horizon=10, dt=0.05), tmp_path / "c")
    c = load_c(tmp_path / "c", reference=oc.Lemniscate())
    assert c.robot.params == p
    r1 = oc.closed_loop(robot, oc.NMPC(robot, horizon=10, dt=0.05), oc.Lemniscate(), 2.0)
    r2 = oc.closed_loop(robot, c, oc.Lemniscate(), 2.0)
    assert float(np.abs(r1.commanded - r2.commanded).max()) <= 1e-6


def test_voltage_commands_track_a_matched_plant_as_closely_as_torques():
    """Held volts meet a moving back-EMF: sent at the mean of the sample's speeds (the
    prediction's), they track the lemniscate on the exact rigid plant to 0.05 mm (3 mm when
    sent at the sample's first speeds)."""
    p = RobotParams.robotino()
    res = oc.closed_loop(oc.plants.RigidPlant(p), oc.NMPC(oc.OmniRobot(p), horizon=20, dt=0.05), oc.Lemniscate(period=20.0), 6.0)
    assert res.position_rmse < 2e-4 and res.drive.clipped == 0
    assert "requested motor voltage" in res.limits_report.checks and res.limits_report.ok


def test_the_motor_survives_every_way_limits_are_narrowed(tmp_path):
    """--tau-max / --omega-max on the plan verb and a binding traction limit used to rebuild
    Limits without the motor (its envelope silently gone)."""
    from omnictrl.traction import effective_limits

    p = RobotParams.mecanum().replace(limits=Limits(tau_max=math.inf, omega_max=25.0, traction=1.0, motor=ROBOTINO_MOTOR))
    lim = effective_limits(p)
    assert lim.tau_max < p.limits.tau_max and lim.motor == ROBOTINO_MOTOR
    assert oc.NMPC(oc.OmniRobot(p), horizon=5, dt=0.05).limits.motor == ROBOTINO_MOTOR
    # the exported step carries it too (its supply's rows, written into the manifest)
    oc.export_c(oc.NMPC(oc.OmniRobot(p), horizon=5, dt=0.05), tmp_path / "x", build=False)
    man = json.loads((tmp_path / "x" / "manifest.json").read_text())
    assert man["controller"]["motor"]["v_bus"] == ROBOTINO_MOTOR.v_bus
    import subprocess
    import sys

    f = tmp_path / "m.toml"
    RobotParams.robotino().to_toml(f)
    out = subprocess.run([sys.executable, "-m", "omnictrl", "plan", "--params", str(f), "--goal", "2,1,0.5", "--objective", "time",
                          "--N", "30", "--tau-max", "1.0", "--out", str(tmp_path / "p")], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "MPLBACKEND": "Agg"})
    assert out.returncode == 0, out.stderr
    assert "motor voltage" in out.stdout


def test_a_saved_plan_reads_back_with_its_motor_and_without_obstacles(tmp_path):
    """A plan without obstacles did not read back (its verification's absent obstacle index
    was a TypeError), and the problem's limits lost the motor."""
    p = RobotParams.robotino()
    pb = oc.PlanProblem(start=[0, 0, 0], goal=[1.0, 0.5, 0.3], objective="time", N=20, limits=p.limits)
    res = oc.plan(oc.OmniRobot(p), pb)
    back = oc.PlanResult.from_npz(res.to_npz(tmp_path / "p.npz"))
    assert back.verification.clearance_obstacle is None and back.verification.passed
    assert back.problem.limits == p.limits and back.problem.limits.motor == p.motor
    assert back.verification.peak_voltage == pytest.approx(res.verification.peak_voltage) and "motor voltage peak" in res.verification.line()


def test_figure_and_real_time_bad_inputs_are_one_line(tmp_path):
    import subprocess
    import sys

    from omnictrl.plotting import plot_torque_speed

    for args, field in (((RobotParams.robotino(), "x"), "trajectory"), (("robotino", None), "params"),
                        ((RobotParams.robotino(), _tiny_plan()[0].__class__(t=np.arange(3) * 0.1, x=np.zeros((3, 6)), u=np.zeros((2, 4)),
                                                                             omega=np.zeros((3, 4)))), "trajectory.u")):
        with pytest.raises(ConfigError) as exc:
            plot_torque_speed(*args)
        assert str(exc.value).startswith(field) and "\n" not in str(exc.value)
    out = subprocess.run([sys.executable, "-m", "omnictrl", "run", "--preset", "robotino", "--connect", "udp://127.0.0.1:9", "--T", "1",
                          "--out", str(tmp_path / "r")], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "motor command" in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert not (tmp_path / "r").exists()


def test_the_planner_keeps_the_floors_traction_like_the_nmpc():
    """A finite Limits.traction lowers the planner's torque bound where it binds (the planner
    ignored it before; the NMPC and the velocity loop kept it)."""
    from omnictrl.traction import traction_torque_limit

    base = RobotParams.robotino()
    p = base.replace(limits=Limits(tau_max=math.inf, omega_max=25.0, traction=0.6, motor=base.motor))
    res = oc.plan(oc.OmniRobot(p), oc.PlanProblem(start=[0, 0, 0], goal=[2.0, 1.0, 0.5], objective="time", N=30))
    assert res.status.value == "solved"
    t = traction_torque_limit(p)
    assert t < base.motor.peak_torque and np.abs(res.trajectory.u).max() <= t * (1 + 1e-6)


def test_rigid_plant_replay_equals_stepping_row_by_row():
    p = RobotParams.robotino()
    rng = np.random.default_rng(2)
    U = rng.uniform(-12, 12, (30, 3))
    a, b = oc.plants.RigidPlant(p), oc.plants.RigidPlant(p)
    a.reset(np.zeros(6))
    b.reset(np.zeros(6))
    X, W = a.replay(U, 0.01)
    for k, u in enumerate(U):
        b.step(u, 0.01)
        np.testing.assert_allclose(X[k], b.state, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(W[k], b.wheel_speeds, rtol=1e-12, atol=1e-14)
    assert a.t == pytest.approx(b.t)
    for bad in (np.zeros((3, 2)), np.full((2, 3), np.nan), "U"):
        with pytest.raises(ConfigError, match="^U"):
            a.replay(bad, 0.01)
