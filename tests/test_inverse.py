"""Inverse dynamics for references, the paper's force analysis, feasibility."""

from __future__ import annotations

import math

import numpy as np
import pytest

import omnictrl as oc


def test_feedforward_replay_reproduces_lemniscate(robot3):
    """Simulating the inverse-dynamics torques of a 20 s lemniscate at 1 ms reproduces it.

    The only error left is the discretisation of the replay: the torque is held over each
    1 ms sample (RK4 itself contributes ~1e-13). Sampled at the midpoints the hold is
    second-order accurate: ~1e-7 m at 1 ms, a quarter of that at 0.5 ms.
    """
    ref = oc.Lemniscate(amplitude=1.0, period=20.0)
    errs = {}
    for dt in (1e-3, 5e-4):
        U = oc.feedforward_torques(robot3, ref, 20.0, dt)
        tr = oc.simulate(robot3, ref.state(0.0), U, T=20.0, dt=dt)
        e = np.abs(tr.x - ref.state(tr.t))
        errs[dt] = e[:, :2].max()
        assert e[:, 2].max() < 1e-12  # heading fixed: no torque imbalance at all
    assert errs[1e-3] < 1.5e-7
    assert math.log2(errs[1e-3] / errs[5e-4]) == pytest.approx(2.0, abs=0.1)


def test_constant_speed_circle_needs_the_centripetal_force(robot3):
    """No rotation, heading phi0: the body needs (m + 3J / 2r^2) rho w^2 towards the centre.

    Derivation: omega = 0, so H = 0 and nudot = R^T qdd with |qdd| = rho w^2 towards the
    centre. The wrench is Mbar nudot; for the paper's layout A A^T = diag(3/2, 3/2, 3L^2), so
    the translational mass is m + 3J/(2 r^2): the wheels' speeds oscillate as the body velocity
    turns in the body frame, and their inertia adds 3J/(2 r^2) = 3 kg to the 11 kg body.
    Wheel torques then follow from eq. 23, written out here by hand.
    """
    p = robot3.params
    rho, period, phi0 = 0.8, 6.0, 0.7
    w = 2 * math.pi / period
    ref = oc.Circle(center=(0.3, -0.2), radius=rho, period=period, phase=0.1, phi0=phi0)
    t = np.linspace(0, period, 301)
    th = 0.1 + w * t
    mass = p.m + 1.5 * p.J / p.r**2
    Fw = -mass * rho * w**2 * np.column_stack([np.cos(th), np.sin(th)])
    c, s = math.cos(phi0), math.sin(phi0)
    Fmx, Fmy = c * Fw[:, 0] + s * Fw[:, 1], -s * Fw[:, 0] + c * Fw[:, 1]
    F1 = Fmx / math.sqrt(3) - Fmy / 3
    F2 = 2 * Fmy / 3
    F3 = -Fmx / math.sqrt(3) - Fmy / 3
    expected = p.r * np.column_stack([F1, F2, F3])
    np.testing.assert_allclose(oc.inverse_torques(robot3, ref, t), expected, rtol=1e-12, atol=1e-14)
    # The wheel-inertia term is not small: the same motion of a robot without wheel inertia
    # needs m / (m + 3J/2r^2) of these torques (21 % less for the defaults).
    no_J = oc.inverse_torques(oc.OmniRobot(p.replace(J=0.0)), ref, t)
    np.testing.assert_allclose(no_J, expected * p.m / mass, rtol=1e-12, atol=1e-14)
    assert np.abs(no_J).max() < 0.8 * np.abs(expected).max()


@pytest.mark.parametrize("robot_name", ["robot3", "robot4"])
def test_paper_cases_as_references_give_the_case_torques(request, robot_name):
    robot = request.getfixturevalue(robot_name)
    for k in (1, 2, 3):
        case = oc.paper_case(k, robot)
        t = np.linspace(0, case.T, 1001)
        tau = oc.inverse_torques(robot, case.reference(robot), t)
        np.testing.assert_allclose(tau, np.tile(case.tau, (t.size, 1)), rtol=1e-10, atol=1e-13)


def test_force_analysis_matches_the_papers_world_frame_formulas(robot3):
    """Eqs. 24-27: F = A^-1 R(phi)^T F_w written out, for a vector of headings."""
    rng = np.random.default_rng(0)
    phi = rng.uniform(-math.pi, math.pi, 40)
    Fw = rng.normal(size=(40, 3))
    L, r = robot3.params.wheels[0].distance, robot3.params.r
    c, s = np.cos(phi), np.sin(phi)
    F1 = Fw[:, 0] * (c / math.sqrt(3) + s / 3) + Fw[:, 1] * (s / math.sqrt(3) - c / 3) + Fw[:, 2] / (3 * L)
    F2 = Fw[:, 0] * (-2 * s / 3) + Fw[:, 1] * (2 * c / 3) + Fw[:, 2] / (3 * L)
    F3 = Fw[:, 0] * (-c / math.sqrt(3) + s / 3) + Fw[:, 1] * (-s / math.sqrt(3) - c / 3) + Fw[:, 2] / (3 * L)
    np.testing.assert_allclose(oc.force_analysis(robot3, phi, Fw), r * np.column_stack([F1, F2, F3]), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("robot_name", ["robot3", "robot4"])
def test_force_analysis_inverts_A(request, robot_name):
    robot = request.getfixturevalue(robot_name)
    rng = np.random.default_rng(1)
    for _ in range(20):
        phi, Fw = rng.uniform(-3, 3), rng.normal(size=3)
        tau = oc.force_analysis(robot, phi, Fw)
        c, s = math.cos(phi), math.sin(phi)
        np.testing.assert_allclose(robot.B @ tau, [c * Fw[0] + s * Fw[1], -s * Fw[0] + c * Fw[1], Fw[2]], atol=1e-13)
        if robot.nu == 4:  # least norm: no component along the null space of A
            null = np.linalg.svd(robot.A)[2][3]
            assert abs(null @ tau) < 1e-14


def test_feasibility_report(robot3):
    slow = oc.Lemniscate(amplitude=1.0, period=20.0)
    rep = oc.check_feasibility(robot3, slow, slow.grid(0.01))
    assert rep.feasible and rep.verdict.startswith("FEASIBLE")
    np.testing.assert_allclose(rep.peak_torque, np.abs(rep.tau).max(axis=0))
    fast = oc.Lemniscate(amplitude=1.0, period=6.0)
    t = fast.grid(0.01)
    rep = oc.check_feasibility(robot3, fast, t)
    assert not rep.feasible and "INFEASIBLE" in rep.verdict and "wheel-speed" in rep.verdict
    # The reported intervals are exactly the samples over the limit.
    over = (np.abs(rep.omega) > robot3.params.limits.omega_max).any(axis=1)
    covered = np.zeros_like(over)
    for a, b in rep.speed_violations:
        covered |= (t >= a) & (t <= b)
    np.testing.assert_array_equal(covered, over)
    tight = oc.check_feasibility(robot3, slow, slow.grid(0.01), limits=oc.Limits(tau_max=0.01))
    assert tight.torque_violations and not tight.speed_violations
    assert tight.to_dict()["feasible"] is False


def test_inverse_input_errors(robot3):
    with pytest.raises(oc.ConfigError, match="reference"):
        oc.inverse_torques(robot3, "circle", [0.0])
    with pytest.raises(oc.ConfigError, match="t = "):
        oc.inverse_torques(robot3, oc.Hold([0, 0, 0]), [])
    with pytest.raises(oc.ConfigError, match="F_w"):
        oc.force_analysis(robot3, 0.0, [1, 0])
