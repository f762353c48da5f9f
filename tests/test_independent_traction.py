"""Independent check of omnictrl.traction, derived from first principles.

Drive-angle convention (read from omnictrl/params.py): ``Wheel.drive`` is the absolute angle
of the wheel's rolling direction measured from the body x axis, so
d_i = (cos drive_i, sin drive_i); a tangential wheel has drive = position + pi/2, i.e.
d_i = (-sin a_i, cos a_i).  Position p_i = distance_i (cos position_i, sin position_i).

Nothing below uses the project's formulas: G comes from solving the coupled body + wheel
equations at rest as one linear system; loads from our own least-norm solve; the limit is
checked by enumerating all 2^n corners; and a small slip plant of our own is simulated.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

import omnictrl as oc
from omnictrl import traction as tr

G0 = 9.81
MU = 0.3


# ----------------------------------------------------------------------------- geometry
def _geom(p):
    pos = np.array([[w.distance * math.cos(w.position), w.distance * math.sin(w.position)] for w in p.wheels])
    d = np.array([[math.cos(w.drive), math.sin(w.drive)] for w in p.wheels])
    return pos, d


def _cross_z(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


# ----------------------------------------------------------------------------- robots
def _asym3():
    wheels = (
        oc.Wheel(position=0.3, distance=0.12, drive=0.3 + math.pi / 2 + 0.2),
        oc.Wheel(position=2.2, distance=0.16, drive=2.2 + math.pi / 2 - 0.15),
        oc.Wheel(position=4.0, distance=0.10, drive=4.0 + math.pi / 2 + 0.05),
    )
    return oc.RobotParams(m=9.0, Iz=0.17, r=0.035, J=2.1e-3, wheels=wheels, name="asym3")


def _asym4():
    wheels = (
        oc.Wheel(position=0.1, distance=0.18, drive=0.1 + math.pi / 2),
        oc.Wheel(position=1.9, distance=0.14, drive=1.9 + math.pi / 2 + 0.3),
        oc.Wheel(position=3.3, distance=0.22, drive=3.3 + math.pi / 2 - 0.1),
        oc.Wheel(position=4.9, distance=0.12, drive=4.9 + math.pi / 2),
    )
    return oc.RobotParams(m=13.0, Iz=0.3, r=0.05, J=4.0e-3, wheels=wheels, name="asym4")


ROBOTS = {
    "default": oc.RobotParams,
    "four_wheel": oc.RobotParams.four_wheel,
    "asym3": _asym3,
    "asym4": _asym4,
}


# ----------------------------------------------------------------------------- own derivation
def solve_at_rest(p, tau):
    """Unknowns z = (ax, ay, wdot, thetaddot_1..n, F_1..n); returns F.

    m a = sum F_i d_i;  Iz wdot = sum (p_i x d_i) F_i;  J thdd_i = tau_i - r F_i;
    r thdd_i = d_i . (a + wdot z x p_i)   (rolling without slip, at rest: no centripetal term).
    """
    pos, d = _geom(p)
    n = len(p.wheels)
    nz = 3 + 2 * n
    A = np.zeros((nz, nz))
    b = np.zeros(nz)
    iF = 3 + n
    # body translation
    for k in range(2):
        A[k, k] = p.m
        A[k, iF:iF + n] = -d[:, k]
    # body yaw
    A[2, 2] = p.Iz
    A[2, iF:iF + n] = -_cross_z(pos, d)
    for i in range(n):
        # wheel spin
        row = 3 + i
        A[row, 3 + i] = p.J
        A[row, iF + i] = p.r
        b[row] = tau[i]
        # rolling constraint: w x p = wdot * (-py, px)
        row = 3 + n + i
        A[row, 3 + i] = p.r
        A[row, 0] = -d[i, 0]
        A[row, 1] = -d[i, 1]
        A[row, 2] = -(d[i, 0] * -pos[i, 1] + d[i, 1] * pos[i, 0])
    z = np.linalg.solve(A, b)
    return z[iF:iF + n], z


def own_G(p):
    n = len(p.wheels)
    return np.column_stack([solve_at_rest(p, e)[0] for e in np.eye(n)])


def own_loads(p, g=G0):
    pos, _ = _geom(p)
    M = np.vstack([np.ones(len(pos)), pos.T])
    rhs = np.array([p.m * g, 0.0, 0.0])
    # least-norm: N = M^T (M M^T)^-1 rhs
    return M.T @ np.linalg.solve(M @ M.T, rhs)


def worst_ratio(p, t, mu=MU):
    G = own_G(p)
    N = own_loads(p)
    n = len(p.wheels)
    best = -1.0
    best_c = None
    for c in itertools.product((-1.0, 1.0), repeat=n):
        F = G @ (t * np.array(c))
        r = float(np.max(np.abs(F) / (mu * N)))
        if r > best:
            best, best_c = r, np.array(c)
    return best, best_c


# ----------------------------------------------------------------------------- 0. sanity of own solve
@pytest.mark.parametrize("name", list(ROBOTS))
def test_own_solve_is_consistent(name):
    """Residual-free solve: wheel spin equations and Newton's laws hold for a random torque."""
    p = ROBOTS[name]()
    pos, d = _geom(p)
    n = len(p.wheels)
    tau = np.random.default_rng(1).uniform(-0.5, 0.5, n)
    F, z = solve_at_rest(p, tau)
    a, wdot, thdd = z[:2], z[2], z[3:3 + n]
    np.testing.assert_allclose(p.J * thdd, tau - p.r * F, atol=1e-12)
    np.testing.assert_allclose(p.m * a, d.T @ F, atol=1e-12)
    assert abs(p.Iz * wdot - _cross_z(pos, d) @ F) < 1e-12
    # with J = 0 the whole torque reaches the floor: F = tau / r
    F0, _ = solve_at_rest(p.replace(J=0.0), tau)
    np.testing.assert_allclose(F0, tau / p.r, rtol=1e-12)


# ----------------------------------------------------------------------------- 1. G
@pytest.mark.parametrize("name", list(ROBOTS))
def test_traction_matrix_matches_own_solve(name):
    p = ROBOTS[name]()
    G = np.asarray(tr.traction_matrix(p))
    Gm = own_G(p)
    assert G.shape == (p.n_wheels, p.n_wheels)
    np.testing.assert_allclose(G, Gm, rtol=1e-10, atol=1e-10 * np.max(np.abs(Gm)))
    # and it is not trivially tau / r: wheel inertia takes part of the torque
    assert np.max(np.abs(Gm - np.eye(p.n_wheels) / p.r)) > 1e-3 / p.r


# ----------------------------------------------------------------------------- 2. loads
@pytest.mark.parametrize("name", list(ROBOTS))
def test_wheel_loads_balance(name):
    p = ROBOTS[name]()
    N = np.asarray(tr.wheel_loads(p, g=G0))
    pos, _ = _geom(p)
    assert N.shape == (p.n_wheels,)
    assert abs(N.sum() - p.m * G0) < 1e-9 * p.m * G0
    np.testing.assert_allclose(pos.T @ N, 0.0, atol=1e-9 * p.m * G0)
    np.testing.assert_allclose(N, own_loads(p), rtol=1e-10)
    assert np.all(N > 0)


@pytest.mark.parametrize("name", ["default", "four_wheel"])
def test_wheel_loads_symmetric_equal(name):
    p = ROBOTS[name]()
    N = np.asarray(tr.wheel_loads(p, g=G0))
    np.testing.assert_allclose(N, p.m * G0 / p.n_wheels, rtol=1e-12)


def test_wheel_loads_asym4_least_norm():
    """4 wheels: loads are not unique; the project's must be orthogonal to the null space."""
    p = _asym4()
    N = np.asarray(tr.wheel_loads(p, g=G0))
    pos, _ = _geom(p)
    M = np.vstack([np.ones(4), pos.T])
    ns = np.linalg.svd(M)[2][-1]  # null-space direction of M
    assert np.linalg.norm(M @ ns) < 1e-12
    assert abs(ns @ N) < 1e-9 * np.linalg.norm(N)
    # unequal loads here (so the test can tell least-norm from m g / n)
    assert np.ptp(N) > 1.0


# ----------------------------------------------------------------------------- 3. the limit
@pytest.mark.parametrize("name", list(ROBOTS))
def test_traction_limit_is_tight_on_box_corners(name):
    p = ROBOTS[name]()
    t = float(tr.traction_torque_limit(p, mu=MU))
    assert math.isfinite(t) and t > 0
    worst, _ = worst_ratio(p, t)
    assert abs(worst - 1.0) < 1e-9, worst
    worst_over, _ = worst_ratio(p, 1.001 * t)
    assert worst_over > 1.0 + 5e-4
    # default mu comes from params.limits.traction; inf means no limit
    assert tr.traction_torque_limit(p) == math.inf
    t2 = tr.traction_torque_limit(p.replace(limits=oc.Limits(traction=MU)))
    assert abs(t2 - t) < 1e-12 * t


# ----------------------------------------------------------------------------- 4. slip plant
def simulate_slip(p, tau, mu=MU, T=0.25, dt=2e-5, v_eps=0.01):
    """Rigid body on n wheels, body-frame twist (vx, vy, w), wheel speeds thd.

    Slip s_i = r thd_i - d_i . (v + w z x p_i); floor force on wheel along d_i
    F_i = mu N_i clip(s_i / v_eps, -1, 1) (pushes the body forward, brakes the wheel).
    Explicit Euler. Returns the max |s| over the last 20 % of the run and the final |s|.
    """
    pos, d = _geom(p)
    N = own_loads(p)
    lever = _cross_z(pos, d)
    n = len(p.wheels)
    v = np.zeros(2)
    w = 0.0
    thd = np.zeros(n)
    steps = int(round(T / dt))
    tail = []
    for k in range(steps):
        ground = d @ v + w * (d[:, 0] * -pos[:, 1] + d[:, 1] * pos[:, 0])
        s = p.r * thd - ground
        F = mu * N * np.clip(s / v_eps, -1.0, 1.0)
        fb = d.T @ F
        # body frame: m (vdot + w x v) = fb
        vdot = fb / p.m - w * np.array([-v[1], v[0]])
        wdot = lever @ F / p.Iz
        thdd = (tau - p.r * F) / p.J
        v = v + dt * vdot
        w = w + dt * wdot
        thd = thd + dt * thdd
        if k >= 0.8 * steps:
            tail.append(np.max(np.abs(s)))
    return max(tail), np.abs(s), v, w


@pytest.mark.parametrize("name", ["default", "asym3"])
def test_slip_plant_rolls_below_and_slips_beyond(name):
    p = ROBOTS[name]()
    v_eps = 0.01
    t = float(tr.traction_torque_limit(p, mu=MU))
    _, corner = worst_ratio(p, t)
    # below: 0.9 t on the worst corner; the floor holds, slip stays inside the
    # sticking band (|s| < v_eps means |F| < mu N, i.e. no sliding)
    s_below, _, v, w = simulate_slip(p, 0.9 * t * corner, v_eps=v_eps)
    assert s_below < 0.97 * v_eps, s_below
    assert np.linalg.norm(v) > 0.05 or abs(w) > 0.3  # the robot did move
    # beyond: 3 t on the same corner; a wheel slides, slip grows far past v_eps
    s_beyond, s_end, _, _ = simulate_slip(p, 3.0 * t * corner, v_eps=v_eps)
    assert s_beyond > 20 * v_eps, s_beyond
    assert np.max(s_end) > 20 * v_eps
    # tightness: 5 % beyond the limit already slides (at rest the worst wheel would need
    # 1.05 mu N); 2 % below it still holds
    s_just_over, _, _, _ = simulate_slip(p, 1.05 * t * corner, v_eps=v_eps)
    assert s_just_over > 3 * v_eps, s_just_over
    s_just_under, _, _, _ = simulate_slip(p, 0.98 * t * corner, v_eps=v_eps)
    assert s_just_under < v_eps, s_just_under
