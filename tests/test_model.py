"""The dynamics Functions against independent computations."""

from __future__ import annotations

import numpy as np
import pytest

import omnictrl as oc

from .conftest import constrained_dynamics, random_states, wheel_friction_torque


@pytest.fixture(params=["robot3", "robot4", "robot3_friction", "robot3_coulomb", "robot4_coulomb", "robot3_yaw", "robot4_yaw"])
def robot(request) -> oc.OmniRobot:
    return request.getfixturevalue(request.param)


def test_paper_layout_matrix(robot3):
    L = robot3.params.wheels[0].distance
    s3 = np.sqrt(3) / 2
    expected = np.array([[s3, 0, -s3], [-0.5, 1, -0.5], [L, L, L]])
    np.testing.assert_allclose(robot3.A, expected, atol=1e-15)
    # MODEL.md: A A^T = diag(3/2, 3/2, 3 L^2), hence a diagonal Mbar.
    np.testing.assert_allclose(robot3.A @ robot3.A.T, np.diag([1.5, 1.5, 3 * L**2]), atol=1e-15)


def test_forward_matches_lagrange_dalembert(robot):
    rng = np.random.default_rng(1)
    for x in random_states(rng, 50):
        tau = rng.uniform(-0.5, 0.5, robot.nu)
        xdot = np.asarray(robot.forward_dynamics(x, tau)).ravel()
        np.testing.assert_allclose(xdot[:3], x[3:], rtol=0, atol=0)
        ref = constrained_dynamics(robot.params, x, tau)
        np.testing.assert_allclose(xdot[3:], ref, rtol=1e-11, atol=1e-11)


def test_inverse_after_forward_round_trip(robot):
    rng = np.random.default_rng(2)
    Bp = np.linalg.pinv(robot.B)
    P = Bp @ robot.B  # projector onto the torques that reach the body (identity for 3 wheels)
    for x in random_states(rng, 50):
        tau = rng.uniform(-0.5, 0.5, robot.nu)
        qdd = np.asarray(robot.forward_dynamics(x, tau)).ravel()[3:]
        tau_back = np.asarray(robot.inverse_dynamics(x, qdd)).ravel()
        thd = np.asarray(robot.wheel_speeds(x)).ravel()
        fr = wheel_friction_torque(robot.params, thd)
        expected = P @ (tau - fr) + fr
        np.testing.assert_allclose(tau_back, expected, rtol=1e-11, atol=1e-12)
        if robot.nu == 3:
            np.testing.assert_allclose(tau_back, tau, rtol=1e-11, atol=1e-12)
        # And the other way round: any acceleration is produced exactly.
        qdd_any = rng.normal(size=3)
        tau_any = robot.inverse_dynamics(x, qdd_any)
        np.testing.assert_allclose(np.asarray(robot.forward_dynamics(x, tau_any)).ravel()[3:], qdd_any, rtol=1e-11, atol=1e-11)


def test_inverse_is_least_norm_for_four_wheels(robot4):
    rng = np.random.default_rng(3)
    x = random_states(rng, 1)[0]
    qdd = rng.normal(size=3)
    tau = np.asarray(robot4.inverse_dynamics(x, qdd)).ravel()
    null = np.linalg.svd(robot4.B)[2][3:]  # basis of the null space of B (1 x 4)
    assert null.shape == (1, 4)
    # Least norm: orthogonal to the null space, so adding any null direction makes it larger.
    assert abs(null @ tau).max() < 1e-12
    for a in (-0.1, 0.1):
        t2 = tau + a * null[0]
        np.testing.assert_allclose(np.asarray(robot4.forward_dynamics(x, t2)).ravel()[3:], qdd, atol=1e-11)
        assert np.linalg.norm(t2) > np.linalg.norm(tau)


def test_power_balance(robot):
    """d/dt kinetic energy = tau . thetadot - (b thetadot + c tanh(thetadot / eps)) . thetadot
    - d omega^2 on random states."""
    import casadi as ca

    xs = ca.SX.sym("x", 6)
    us = ca.SX.sym("u", robot.nu)
    dE = ca.jtimes(robot.kinetic_energy(xs), xs, robot.forward_dynamics(xs, us))
    power = ca.Function("p", [xs, us], [dE])
    rng = np.random.default_rng(4)
    for x in random_states(rng, 50):
        tau = rng.uniform(-0.5, 0.5, robot.nu)
        thd = np.asarray(robot.wheel_speeds(x)).ravel()
        expected = tau @ thd - wheel_friction_torque(robot.params, thd) @ thd - robot.params.yaw_damping * x[5] ** 2
        assert float(power(x, tau)) == pytest.approx(expected, rel=1e-11, abs=1e-11)


def test_kinetic_energy_equals_mbar_quadratic_form(robot):
    rng = np.random.default_rng(5)
    for x in random_states(rng, 10):
        nu = np.asarray(robot.body_twist(x)).ravel()
        assert float(robot.kinetic_energy(x)) == pytest.approx(0.5 * nu @ robot.Mbar @ nu, rel=1e-13)


def test_body_twist_and_wheel_speeds(robot3):
    # Pure rotation: every tangential wheel turns at omega L / r.
    x = np.array([1.0, 2.0, 0.3, 0.0, 0.0, 2.0])
    L, r = robot3.params.wheels[0].distance, robot3.params.r
    np.testing.assert_allclose(np.asarray(robot3.wheel_speeds(x)).ravel(), [2 * L / r] * 3, rtol=1e-14)
    # World velocity along the heading is a body velocity along x_m.
    x = np.array([0.0, 0.0, 0.7, np.cos(0.7), np.sin(0.7), 0.0])
    np.testing.assert_allclose(np.asarray(robot3.body_twist(x)).ravel(), [1, 0, 0], atol=1e-15)


def _fd_jacobian(f, x0, h=1e-6):
    f0 = f(x0)
    J = np.empty((f0.size, x0.size))
    for i in range(x0.size):
        e = np.zeros_like(x0)
        e[i] = h
        J[:, i] = (f(x0 + e) - f(x0 - e)) / (2 * h)
    return J


@pytest.mark.parametrize("which", ["forward", "inverse", "discrete"])
def test_jacobians_against_finite_differences(robot, which):
    import casadi as ca

    rng = np.random.default_rng(6)
    x = random_states(rng, 1)[0]
    if which == "forward":
        fn, u = robot.forward_dynamics, rng.uniform(-0.5, 0.5, robot.nu)
    elif which == "inverse":
        fn, u = robot.inverse_dynamics, rng.normal(size=3)
    else:
        fn, u = robot.discrete(0.05, "rk4", 2), rng.uniform(-0.5, 0.5, robot.nu)
    xs = ca.SX.sym("x", 6)
    us = ca.SX.sym("u", u.size)
    out = fn(xs, us)
    jac = ca.Function("j", [xs, us], [ca.jacobian(out, xs), ca.jacobian(out, us)])
    Jx, Ju = (np.asarray(m) for m in jac(x, u))
    Jx_fd = _fd_jacobian(lambda z: np.asarray(fn(z, u)).ravel(), x)
    Ju_fd = _fd_jacobian(lambda z: np.asarray(fn(x, z)).ravel(), u)
    np.testing.assert_allclose(Jx, Jx_fd, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(Ju, Ju_fd, rtol=1e-6, atol=1e-7)


def test_function_names_and_shapes(robot4):
    f = robot4.forward_dynamics
    assert f.name_in() == ["x", "tau"] and f.name_out() == ["xdot"]
    assert robot4.inverse_dynamics.name_in() == ["x", "qdd"]
    assert robot4.inverse_dynamics.name_out() == ["tau"]
    assert robot4.wheel_speeds.name_out() == ["omega"]
    assert robot4.nx == 6 and robot4.nu == 4 and robot4.A.shape == (3, 4)
    F = robot4.discrete(0.01)
    assert F.name_in() == ["x", "tau"] and F.name_out() == ["x_next"]
    assert robot4.discrete(0.01) is F  # built once


def test_rejects_non_params():
    with pytest.raises(oc.ConfigError, match="params"):
        oc.OmniRobot({"m": 1.0})


def test_body_coordinates_are_the_same_dynamics(robot):
    """zdot from body_dynamics equals d/dt to_body(x) along forward_dynamics (chain rule)."""
    import casadi as ca

    xs = ca.SX.sym("x", 6)
    us = ca.SX.sym("u", robot.nu)
    zdot_chain = ca.Function("zc", [xs, us], [ca.jtimes(robot.to_body(xs), xs, robot.forward_dynamics(xs, us))])
    rng = np.random.default_rng(7)
    for x in random_states(rng, 30):
        tau = rng.uniform(-0.5, 0.5, robot.nu)
        z = np.asarray(robot.to_body(x)).ravel()
        np.testing.assert_allclose(np.asarray(robot.to_world(z)).ravel(), x, rtol=0, atol=1e-14)
        np.testing.assert_allclose(
            np.asarray(robot.body_dynamics(z, tau)).ravel(), np.asarray(zdot_chain(x, tau)).ravel(), rtol=1e-12, atol=1e-12
        )
        np.testing.assert_allclose(np.asarray(robot.wheel_speeds_body(z[3:])).ravel(), np.asarray(robot.wheel_speeds(x)).ravel(), atol=1e-13)


def test_derived_functions_are_cached_but_bounded():
    from omnictrl.model import CACHE_SIZE

    robot = oc.OmniRobot(oc.RobotParams())
    F = robot.discrete(0.01)
    assert robot.discrete(0.01) is F  # built once
    for k in range(2 * CACHE_SIZE):
        robot.discrete(0.001 * (k + 1), substeps=2)
    assert len(robot._cache) == CACHE_SIZE
    assert robot.discrete(0.01) is not F  # the least recently used went first
    x, u = np.full(6, 0.1), np.full(3, 0.05)
    np.testing.assert_array_equal(np.asarray(robot.discrete(0.01)(x, u)), np.asarray(F(x, u)))


def _slow_states(rng: np.random.Generator, k: int) -> np.ndarray:
    """States slow enough that the wheel speeds are of the order of the Coulomb smoothing scale
    (0.05 rad/s), where tanh is far from saturated, plus some at a few rad/s."""
    x = random_states(rng, k)
    x[:, 3:] *= np.where(np.arange(k) % 2 == 0, 1e-3, 5e-2)[:, None]
    return x


def _assert_inverse_inverts(robot, x, xdot, tau, thd, rng) -> None:
    """Inverse dynamics gives back the torques that reach the body (all of them for three
    wheels; the friction torque at wheel speeds ``thd`` passes through), and the forward
    dynamics of the inverse of a random acceleration is that acceleration."""
    Pj = np.linalg.pinv(robot.B) @ robot.B
    tau_back = np.asarray(robot.inverse_dynamics(x, xdot[3:])).ravel()
    fr = wheel_friction_torque(robot.params, thd)
    np.testing.assert_allclose(tau_back, Pj @ (tau - fr) + fr, rtol=1e-10, atol=1e-12)
    if robot.nu == 3:
        np.testing.assert_allclose(tau_back, tau, rtol=1e-10, atol=1e-12)
    qdd = rng.normal(scale=0.3, size=3)
    np.testing.assert_allclose(np.asarray(robot.forward_dynamics(x, robot.inverse_dynamics(x, qdd))).ravel()[3:], qdd, rtol=1e-10, atol=1e-11)


@pytest.mark.parametrize("which", ["robot3_coulomb", "robot4_coulomb"])
def test_coulomb_friction_forward_and_inverse(which, request):
    """With Coulomb friction, forward dynamics (world and body) equal the independent
    Lagrange-d'Alembert computation with the friction torque b thetadot + c tanh(thetadot / 0.05),
    and inverse dynamics inverts them (exactly for three wheels, on the torques that reach the
    body for four)."""
    robot = request.getfixturevalue(which)
    assert robot.params.coulomb > 0
    rng = np.random.default_rng(11)
    for x in _slow_states(rng, 40):
        tau = rng.uniform(-0.1, 0.1, robot.nu)
        thd = np.asarray(robot.wheel_speeds(x)).ravel()
        xdot = np.asarray(robot.forward_dynamics(x, tau)).ravel()
        np.testing.assert_allclose(xdot[3:], constrained_dynamics(robot.params, x, tau), rtol=1e-11, atol=1e-12)
        # the Coulomb term matters here: without it the accelerations differ
        assert np.abs(xdot[3:] - constrained_dynamics(robot.params.replace(coulomb=0.0), x, tau)).max() > 1e-3
        z = np.asarray(robot.to_body(x)).ravel()
        _assert_inverse_inverts(robot, x, xdot, tau, thd, rng)
        # body coordinates: the same accelerations after the change of variables
        zdot = np.asarray(robot.body_dynamics(z, tau)).ravel()
        c, s = np.cos(x[2]), np.sin(x[2])
        nu, om = z[3:], z[5]
        Rt = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1.0]])
        np.testing.assert_allclose(zdot[3:], Rt @ xdot[3:] - np.array([-om * nu[1], om * nu[0], 0]), rtol=1e-10, atol=1e-12)


def test_coulomb_term_only_when_nonzero():
    """coulomb = 0 leaves the tanh term out of every Function (so the expressions, and the
    compiled-code cache keys made from them, are the ones without Coulomb friction)."""
    import casadi as ca

    def has_tanh(f: ca.Function) -> bool:
        return any(f.instruction_id(k) == ca.OP_TANH for k in range(f.n_instructions()))

    plain, coul = oc.OmniRobot(oc.RobotParams(friction=1e-3)), oc.OmniRobot(oc.RobotParams(friction=1e-3, coulomb=0.02))
    for name in ("forward_dynamics", "inverse_dynamics", "body_dynamics"):
        assert not has_tanh(getattr(plain, name)), name
        assert has_tanh(getattr(coul, name)), name
    assert plain.discrete(0.01).serialize() == oc.OmniRobot(oc.RobotParams(friction=1e-3, coulomb=0.0)).discrete(0.01).serialize()


def test_yaw_damping_spin_decays_exponentially():
    """A symmetric three-wheel robot spinning in place with zero torque and yaw damping d only:
    A A^T = diag(3/2, 3/2, 3 L^2), so Izbar = Iz + 3 J L^2 / r^2 and
    omega(t) = omega0 exp(-d t / Izbar), phi(t) = omega0 Izbar / d (1 - exp(-d t / Izbar)),
    while the centre stays put (the analytic solution against RK4 on forward_dynamics)."""
    L, d, om0 = 0.13, 0.09, 2.5
    p = oc.RobotParams(wheels=oc.symmetric_layout(3, L), yaw_damping=d)
    robot = oc.OmniRobot(p)
    Izbar = p.Iz + 3.0 * p.J * L**2 / p.r**2
    assert robot.Mbar[2, 2] == pytest.approx(Izbar, rel=1e-14)
    # instantaneous: omegadot = -d omega / Izbar at any heading, no translation
    for phi in (0.0, 0.7, -2.9):
        xdot = np.asarray(robot.forward_dynamics([0.0, 0.0, phi, 0.0, 0.0, om0], np.zeros(3))).ravel()
        np.testing.assert_allclose(xdot[3:], [0.0, 0.0, -d * om0 / Izbar], rtol=1e-13, atol=1e-15)
    dt, K = 2e-3, 1500
    X = np.asarray(robot.rollout(dt, K)(np.array([0.0, 0.0, 0.0, 0.0, 0.0, om0]), np.zeros((3, K))))
    t = dt * np.arange(1, K + 1)
    decay = np.exp(-d * t / Izbar)
    np.testing.assert_allclose(X[5], om0 * decay, rtol=1e-10)
    np.testing.assert_allclose(X[2], om0 * Izbar / d * (1.0 - decay), rtol=1e-10)
    np.testing.assert_allclose(X[[0, 1, 3, 4]], 0.0, atol=1e-14)
    assert X[5, -1] < 0.7 * om0  # the damping matters over these 3 s
    # without it the spin would not decay at all
    X0 = np.asarray(oc.OmniRobot(p.replace(yaw_damping=0.0)).rollout(dt, K)(np.array([0.0, 0.0, 0.0, 0.0, 0.0, om0]), np.zeros((3, K))))
    np.testing.assert_allclose(X0[5], om0, rtol=1e-14)


@pytest.mark.parametrize("which", ["robot3_yaw", "robot4_yaw"])
def test_yaw_damping_forward_body_and_inverse(which, request):
    """With yaw damping: world forward dynamics against the Lagrange-d'Alembert computation (the
    damping a generalised force -d phidot), body dynamics the same after the change of variables,
    and the inverse dynamics' wrench B (tau - friction) = Mbar twist_dot + H twist + [0, 0, d omega]
    inverts it (exactly for three wheels, on the torques reaching the body for four)."""
    robot = request.getfixturevalue(which)
    d = robot.params.yaw_damping
    assert d > 0
    rng = np.random.default_rng(12)
    for x in random_states(rng, 30):
        tau = rng.uniform(-0.3, 0.3, robot.nu)
        xdot = np.asarray(robot.forward_dynamics(x, tau)).ravel()
        np.testing.assert_allclose(xdot[3:], constrained_dynamics(robot.params, x, tau), rtol=1e-11, atol=1e-12)
        # the term matters: without it the yaw acceleration differs by d omega / Izbar (these
        # layouts' Mbar is diagonal), the translation not at all
        no = constrained_dynamics(robot.params.replace(yaw_damping=0.0), x, tau)
        np.testing.assert_allclose(xdot[3:] - no, [0.0, 0.0, -d * x[5] / robot.Mbar[2, 2]], rtol=1e-9, atol=1e-12)
        assert abs(d * x[5] / robot.Mbar[2, 2]) > 1e-4
        z = np.asarray(robot.to_body(x)).ravel()
        zdot = np.asarray(robot.body_dynamics(z, tau)).ravel()
        c, s = np.cos(x[2]), np.sin(x[2])
        nu, om = z[3:], z[5]
        Rt = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1.0]])
        np.testing.assert_allclose(zdot[3:], Rt @ xdot[3:] - np.array([-om * nu[1], om * nu[0], 0]), rtol=1e-10, atol=1e-12)
        # the body-frame balance with the damping written out, in numpy
        thd = robot.A.T @ nu / robot.params.r
        H = robot.params.m * np.array([-om * nu[1], om * nu[0], 0.0])
        lhs = robot.Mbar @ zdot[3:] + H + np.array([0.0, 0.0, d * om])
        np.testing.assert_allclose(lhs, robot.B @ (tau - wheel_friction_torque(robot.params, thd)), rtol=1e-10, atol=1e-12)
        _assert_inverse_inverts(robot, x, xdot, tau, thd, rng)


def test_yaw_damping_term_only_when_nonzero():
    """yaw_damping = 0 leaves the term out: the Functions (hence compiled-code cache keys) are
    those of a robot without the field, and a 5-entry P still works in body_twist_rates."""
    import casadi as ca

    from omnictrl.model import body_twist_rates

    for base in (oc.RobotParams(), oc.RobotParams(friction=1e-3), oc.RobotParams.four_wheel()):
        a, b = oc.OmniRobot(base), oc.OmniRobot(base.replace(yaw_damping=0.0))
        for name in ("forward_dynamics", "inverse_dynamics", "body_dynamics"):
            assert getattr(a, name).serialize() == getattr(b, name).serialize(), name
        c = oc.OmniRobot(base.replace(yaw_damping=0.05))
        for name in ("forward_dynamics", "inverse_dynamics", "body_dynamics"):
            assert getattr(c, name).n_instructions() > getattr(a, name).n_instructions(), name
    p = oc.RobotParams(friction=1e-3, coulomb=0.02)
    nu, tau = ca.DM([0.1, -0.2, 0.7]), ca.DM([0.05, -0.1, 0.02])
    P5 = [p.m, p.Iz, p.J, p.friction, p.coulomb]
    a5, _ = body_twist_rates(p, nu, tau, P5)
    a6, _ = body_twist_rates(p, nu, tau, [*P5, 0.0])
    a6d, _ = body_twist_rates(p, nu, tau, ca.DM([*P5, 0.08]))
    np.testing.assert_array_equal(np.asarray(a5), np.asarray(a6))
    ref = np.asarray(oc.OmniRobot(p.replace(yaw_damping=0.08)).body_dynamics(np.r_[0.0, 0.0, 0.0, np.asarray(nu).ravel()], tau)).ravel()[3:]
    np.testing.assert_allclose(np.asarray(a6d).ravel(), ref, rtol=1e-12, atol=1e-14)
    with pytest.raises(oc.ConfigError, match=r"^P = '4 entries'"):
        body_twist_rates(p, nu, tau, P5[:4])

