"""References: exact derivatives, boundary conditions, interpolation accuracy."""

from __future__ import annotations

import math

import numpy as np
import pytest

import omnictrl as oc

REFS = {
    "hold": lambda: oc.Hold([1, 2, 0.3]),
    "line-quintic": lambda: oc.Line([0, 0, 0], [2, 1, 1.5], 4.0),
    "line-trapezoid": lambda: oc.Line([0, 0, 0], [2, 1, 1.5], 4.0, profile="trapezoid", accel_fraction=0.3),
    "circle": lambda: oc.Circle(center=(1, -1), radius=0.8, period=12.0, phase=0.4),
    "circle-rotating": lambda: oc.Circle(center=(0, 0), radius=1.0, period=10.0, phi0=math.pi / 2, spin=2 * math.pi / 10),
    "circle-cw": lambda: oc.Circle(center=(0, 0), radius=1.0, period=10.0, clockwise=True),
    "lemniscate": lambda: oc.Lemniscate(amplitude=1.2, period=15.0, spin=0.1),
    "point-to-point": lambda: oc.PointToPoint([0, 0, 0], [1, -2, 3], 5.0, v1=[0.2, 0, 0], a0=[0, 0.1, 0]),
    "spline": lambda: oc.Spline([[0, 0, 0], [1, 0.5, 0.2], [2, 0, 1.0], [3, 1, 0.5]], [0, 2, 3.5, 6]),
    "constant-acceleration": lambda: oc.ConstantAcceleration([1, 1, 0.2], [0.1, 0, 0], [0.05, 0.02, 0.1]),
}


def _fd(ref, t, h=1e-5):
    a, b = ref.evaluate(t + h), ref.evaluate(t - h)
    return (a.q - b.q) / (2 * h), (a.qd - b.qd) / (2 * h)


@pytest.mark.parametrize("name", list(REFS))
def test_derivatives_match_finite_differences(name):
    ref = REFS[name]()
    t = np.linspace(0.013, ref.duration - 0.017, 157)
    if name == "line-trapezoid":  # acceleration jumps at 0.3 T and 0.7 T: stay clear of them
        t = t[(np.abs(t - 1.2) > 1e-3) & (np.abs(t - 2.8) > 1e-3)]
    s = ref.evaluate(t)
    dq, dqd = _fd(ref, t)
    np.testing.assert_allclose(s.qd, dq, rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose(s.qdd, dqd, rtol=1e-7, atol=1e-8)


@pytest.mark.parametrize("name", list(REFS))
def test_shapes_scalar_and_vector(name):
    ref = REFS[name]()
    s = ref.evaluate(0.5)
    assert s.q.shape == s.qd.shape == s.qdd.shape == (3,)
    v = ref.evaluate(np.array([0.5, 0.7]))
    assert v.q.shape == (2, 3)
    np.testing.assert_array_equal(v.q[0], s.q)
    assert ref.state(np.array([0.1, 0.2, 0.3])).shape == (3, 6)


def test_line_boundaries_and_profiles():
    for prof in ("quintic", "trapezoid"):
        ref = oc.Line([0, 0, 0], [2, 1, 1.5], 4.0, profile=prof)
        s0, s1 = ref.evaluate(0.0), ref.evaluate(4.0)
        np.testing.assert_allclose(s0.q, [0, 0, 0], atol=1e-15)
        np.testing.assert_allclose(s1.q, [2, 1, 1.5], atol=1e-14)
        np.testing.assert_allclose([s0.qd, s1.qd], 0, atol=1e-14)
        after = ref.evaluate(np.array([5.0, 100.0]))
        np.testing.assert_allclose(after.q, [[2, 1, 1.5]] * 2, atol=1e-14)
        assert np.all(after.qd == 0) and np.all(after.qdd == 0)
    # Trapezoid: cruise speed 1 / (T - ta) along the line, exactly.
    ref = oc.Line([0, 0, 0], [3, 4, 0], 4.0, profile="trapezoid", accel_fraction=0.25)
    assert np.hypot(*ref.evaluate(2.0).qd[:2]) == pytest.approx(5.0 / 3.0, rel=1e-14)


def test_circle_and_lemniscate_geometry():
    c = oc.Circle(center=(1, -1), radius=0.8, period=12.0, phase=0.4)
    s = c.evaluate(np.linspace(0, 12, 50))
    np.testing.assert_allclose(np.hypot(s.q[:, 0] - 1, s.q[:, 1] + 1), 0.8, rtol=1e-14)
    np.testing.assert_allclose(np.hypot(s.qd[:, 0], s.qd[:, 1]), 0.8 * 2 * math.pi / 12, rtol=1e-14)
    assert np.all(s.q[:, 2] == 0)
    cw = oc.Circle(center=(0, 0), radius=1.0, period=10.0, clockwise=True).evaluate(0.0)
    assert cw.qd[1] < 0
    lem = oc.Lemniscate(amplitude=1.0, period=20.0)
    a, b = lem.evaluate(0.0), lem.evaluate(20.0)
    np.testing.assert_allclose(a.q, b.q, atol=1e-14)
    assert a.qd[0] == pytest.approx(a.qd[1]) and a.qd[0] > 0  # crosses the centre at 45 deg
    q = lem.evaluate(np.linspace(0, 20, 400)).q
    np.testing.assert_allclose(q[:, 1], q[:, 0] * np.sqrt(np.clip(1 - q[:, 0] ** 2, 0, None)) * np.sign(np.cos(2 * math.pi * np.linspace(0, 20, 400) / 20)), atol=1e-12)


def test_point_to_point_boundary_conditions():
    ref = oc.PointToPoint([0, 0, 0], [1, -2, 3], 5.0, v0=[0.1, 0, 0], v1=[0.2, 0, 0], a0=[0, 0.1, 0], a1=[0, 0, -0.3])
    s0, s1 = ref.evaluate(0.0), ref.evaluate(5.0)
    np.testing.assert_allclose([s0.q, s0.qd, s0.qdd], [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], atol=1e-12)
    np.testing.assert_allclose([s1.q, s1.qd, s1.qdd], [[1, -2, 3], [0.2, 0, 0], [0, 0, -0.3]], atol=1e-12)
    # Past the end: constant velocity.
    np.testing.assert_allclose(ref.evaluate(6.0).q, [1.2, -2, 3], atol=1e-12)


def test_spline_interpolates_and_is_c2():
    W = np.array([[0, 0, 0], [1, 0.5, 0.2], [2, 0, 1.0], [3, 1, 0.5]])
    tk = np.array([0, 2, 3.5, 6])
    ref = oc.Spline(W, tk)
    np.testing.assert_allclose(ref.evaluate(tk).q, W, atol=1e-14)
    np.testing.assert_allclose(ref.evaluate(tk[[0, -1]]).qd, 0, atol=1e-14)
    eps = 1e-9
    for knot in tk[1:-1]:
        lo, hi = ref.evaluate(knot - eps), ref.evaluate(knot + eps)
        np.testing.assert_allclose(lo.qd, hi.qd, atol=1e-7)
        np.testing.assert_allclose(lo.qdd, hi.qdd, atol=1e-6)


def test_trajectory_reference_is_fourth_order(robot3):
    lem = oc.Lemniscate(amplitude=1.0, period=20.0)
    errs = []
    for dt in (0.2, 0.1):
        t = np.arange(0, 20 + 1e-9, dt)
        x = lem.state(t)
        traj = oc.Trajectory(t=t, x=x, u=np.zeros((t.size - 1, 3)), omega=np.zeros((t.size, 3)))
        ref = oc.TrajectoryReference(traj)
        np.testing.assert_allclose(ref.state(t), x, atol=1e-14)  # exact at the samples
        tm = t[:-1] + 0.37 * dt
        errs.append(np.abs(ref.evaluate(tm).q - lem.evaluate(tm).q).max())
    assert math.log2(errs[0] / errs[1]) == pytest.approx(4.0, abs=0.2)
    # A simulated Trajectory works as a reference too, and holds its end pose when at rest.
    sim = oc.simulate(robot3, np.zeros(6), np.zeros(3), T=1.0, dt=0.1)
    np.testing.assert_allclose(oc.TrajectoryReference(sim).state(5.0), np.zeros(6))


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: oc.Line([0, 0], [1, 1, 1], 1.0), "start"),
        (lambda: oc.Line([0, 0, 0], [1, 1, 1], 1.0, profile="cubic"), r"profile = 'cubic'.*quintic.*trapezoid"),
        (lambda: oc.Line([0, 0, 0], [1, 1, 1], 1.0, profile="trapezoid", accel_fraction=0.7), r"accel_fraction = 0.7: must be in \(0, 0.5\]"),
        (lambda: oc.Circle(radius=-1.0), "radius = -1.0"),
        (lambda: oc.Lemniscate(period=0.0), "period = 0.0"),
        (lambda: oc.Spline([[0, 0, 0], [1, 1, 1]], [0, 0]), "times = .*strictly increasing"),
        (lambda: oc.Spline([[0, 0, 0]], [0]), "waypoints"),
        (lambda: oc.TrajectoryReference("path"), "traj"),
        (lambda: oc.Hold([0, 0, 0]).evaluate([[0.0]]), "t = "),
    ],
)
def test_bad_reference_arguments(make, match):
    with pytest.raises(oc.ConfigError, match=match):
        make()


def test_reference_options_are_keyword_only():
    """``Lemniscate(1.0, 20.0)`` once read 1.0 as the centre; now every option is keyword-only
    and a positional call says so, naming the options."""
    with pytest.raises(TypeError, match=r"Lemniscate\(\) takes 0 positional arguments but 2 were given.*amplitude, period.*keyword-only"):
        oc.Lemniscate(1.0, 20.0)
    with pytest.raises(TypeError, match=r"Circle\(\).*center, radius, period.*keyword-only"):
        oc.Circle((0, 0), 1.0, 10.0)
    # The defining data stay positional; one more argument is refused the same way.
    data = {
        oc.Hold: ([0, 0, 0],),
        oc.Line: ([0, 0, 0], [1, 1, 1], 2.0),
        oc.PointToPoint: ([0, 0, 0], [1, 1, 1], 2.0),
        oc.Spline: ([[0, 0, 0], [1, 1, 1]], [0, 1]),
        oc.ConstantAcceleration: ([0, 0, 0], [0, 0, 0], [0, 0, 0]),
        oc.TrajectoryReference: (oc.simulate(oc.OmniRobot(), np.zeros(6), np.zeros(3), T=0.1, dt=0.05),),
        oc.Circle: (),
        oc.Lemniscate: (),
    }
    for cls, args in data.items():
        assert isinstance(cls(*args), oc.Reference)
        with pytest.raises(TypeError, match=rf"{cls.__name__}\(\) takes {len(args)} positional.*keyword-only"):
            cls(*args, 1.0)
