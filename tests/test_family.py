"""The plant family (issue 20): seeded, reproducible members within their ranges, drawn
independently; the drives' delay (exact on any step) and dead band; the traction limit against
the model's own dynamics and in the NMPC."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.errors import ConfigError
from omnictrl.plants import ActuatorEffects, FamilyRanges, PlantFamily, RigidPlant
from omnictrl.traction import GRAVITY, effective_limits, traction_matrix, traction_torque_limit, wheel_loads


@pytest.fixture(scope="module")
def robot():
    return oc.OmniRobot()


# --- the family ----------------------------------------------------------------------------------


def test_family_members_are_reproducible_within_their_ranges_and_independent():
    fam = PlantFamily(seed=3)
    rg = fam.ranges
    ms = fam.members(40)
    assert fam.member(7) == ms[7] == PlantFamily(seed=3).member(7)
    assert PlantFamily(seed=4).member(7) != ms[7]
    for d in ms:
        assert rg.contact_friction[0] <= d.contact_friction <= rg.contact_friction[1]
        assert rg.solref_time[0] <= d.solref[0] <= rg.solref_time[1]
        assert rg.payload[0] <= d.payload <= rg.payload[1]
        assert math.hypot(*d.com_offset) <= rg.payload_offset + 1e-12
        assert abs(d.radius_error) <= rg.radius_error and 0.0 <= d.floor_tilt <= rg.floor_tilt
        assert d.torque_delay * 1e3 == pytest.approx(round(d.torque_delay * 1e3)) and 0.0 <= d.torque_delay <= 0.010
        assert 0.0 <= d.dead_band <= 0.05 * fam.nominal.limits.tau_max
        assert d.rows in rg.rows and rg.rollers[0] <= d.rollers <= rg.rollers[1]
        json.loads(json.dumps(d.to_dict(), allow_nan=False))
    # The spread covers the ranges (40 uniform draws: each end within a fifth of the range).
    mu = [d.contact_friction for d in ms]
    assert min(mu) < 0.3 + 0.18 and max(mu) > 1.2 - 0.18
    # Fixing one range leaves every other quantity of a member as it was.
    fixed = PlantFamily(seed=3, ranges=FamilyRanges(contact_friction=(0.5, 0.5)))
    a, b = fam.member(5), fixed.member(5)
    assert b.contact_friction == 0.5
    assert (a.payload, a.com_offset, a.radius_error, a.floor_tilt, a.torque_delay, a.solref, a.rollers) == (
        b.payload, b.com_offset, b.radius_error, b.floor_tilt, b.torque_delay, b.solref, b.rollers)
    # The nominal ranges draw the nominal build; built_params carries the payload and radius.
    nom = PlantFamily(ranges=FamilyRanges.nominal()).member(0)
    assert (nom.payload, nom.radius_error, nom.torque_delay, nom.dead_band, nom.contact_friction) == (0.0, 0.0, 0.0, 0.0, 1.0)
    p = fam.built_params(5)
    assert p.m == pytest.approx(fam.nominal.m * (1 + a.payload)) and p.r == pytest.approx(fam.nominal.r * (1 + a.radius_error))


def test_a_family_member_is_a_plant_with_its_own_lumped_params(mujoco_available):
    fam = PlantFamily(seed=0)
    plant = fam.plant(2)
    d = fam.member(2)
    assert isinstance(plant, ActuatorEffects) and plant.delay == d.torque_delay
    lp = plant.lumped_params()
    assert lp.m == pytest.approx(fam.built_params(2).m, rel=1e-6)  # the body masses sum to the built mass
    plant.reset(np.zeros(6))
    for _ in range(20):
        plant.step(np.full(3, 0.2), 0.01)
    assert np.all(np.isfinite(plant.state)) and abs(plant.t - 0.2) < 1e-9


# --- the drives ----------------------------------------------------------------------------------


def test_torque_delay_is_exact_on_any_step(robot):
    """7 ms of delay on 5 ms steps: the same trajectory as a plant fed the command of 7 ms
    before on 1 ms steps (the same integration grid), to rounding."""
    rng = np.random.default_rng(0)
    cmds = rng.uniform(-0.5, 0.5, (40, 3))
    a = ActuatorEffects(RigidPlant(robot, max_step=1e-3), delay=0.007)
    ref = RigidPlant(robot, max_step=1e-3)
    a.reset(np.zeros(6))
    ref.reset(np.zeros(6))
    for c in cmds:
        a.step(c, 0.005)
    for j in range(200):  # 1 ms steps: the command of step floor((t - 7 ms) / 5 ms), zero before
        k = (j - 7) // 5
        ref.step(cmds[k] if k >= 0 else np.zeros(3), 0.001)
    np.testing.assert_allclose(a.state, ref.state, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(a.wheel_angles, ref.wheel_angles, rtol=1e-10, atol=1e-12)
    assert np.linalg.norm(a.state) > 0.01


def test_dead_band_eats_the_first_newton_metres(robot):
    a = ActuatorEffects(RigidPlant(robot), dead_band=0.02)
    b = RigidPlant(robot)
    a.reset(np.zeros(6))
    b.reset(np.zeros(6))
    a.step([0.015, -0.01, 0.0], 0.1)
    assert np.allclose(a.state, 0.0)
    a.step([0.1, -0.3, 0.05], 0.1)
    b.step([0.0, 0.0, 0.0], 0.1)
    b.step([0.08, -0.28, 0.03], 0.1)
    np.testing.assert_allclose(a.state, b.state, atol=1e-12)
    np.testing.assert_allclose(a.applied, [0.08, -0.28, 0.03])


# --- traction ------------------------------------------------------------------------------------


def test_traction_limit_against_the_model_own_dynamics(robot):
    """The ground force of each wheel, F_i = (tau_i - J thetaddot_i) / r with thetaddot from the
    model's forward dynamics at rest, is G tau; on every corner of the torque box of
    traction_torque_limit no wheel asks more than mu N_i, and one asks exactly that."""
    p = robot.params
    mu = 0.3
    N = wheel_loads(p)
    np.testing.assert_allclose(N, p.m * GRAVITY / 3)  # a symmetric layout shares the load
    G = traction_matrix(p)
    t = traction_torque_limit(p, mu)
    x = np.zeros(6)
    worst = 0.0
    for signs in np.array(np.meshgrid(*[[-1.0, 1.0]] * 3)).T.reshape(-1, 3):
        tau = t * signs
        acc = np.asarray(robot.forward_dynamics(x, tau), dtype=float).ravel()[3:]  # [Xddot, Yddot, phiddot]
        thdd = np.asarray(robot.wheel_speeds(np.concatenate([x[:3], acc])), dtype=float).ravel()
        F = (tau - p.J * thdd) / p.r
        np.testing.assert_allclose(F, G @ tau, rtol=1e-9, atol=1e-12)
        worst = max(worst, float(np.max(np.abs(F) / (mu * N))))
    assert worst == pytest.approx(1.0, rel=1e-9)
    assert traction_torque_limit(p, math.inf) == math.inf


def test_the_nmpc_keeps_the_traction_limit(robot):
    lim = oc.Limits(tau_max=robot.params.limits.tau_max, omega_max=robot.params.limits.omega_max, traction=0.3)
    slippery = oc.OmniRobot(robot.params.replace(limits=lim))
    t = traction_torque_limit(slippery.params)
    assert t < lim.tau_max
    assert effective_limits(slippery.params).tau_max == pytest.approx(t)
    nmpc = oc.NMPC(slippery, horizon=10, dt=0.05, reference=oc.Lemniscate(amplitude=1.0, period=8.0))
    assert nmpc.limits.tau_max == pytest.approx(t)
    step = nmpc.step(np.array([-1.0, 0.5, 0.3, 0.0, 0.0, 0.0]), 0.0)  # far away: the bound is active
    assert np.max(np.abs(step.u)) == pytest.approx(t, rel=1e-3)
    # Limits.traction round-trips through the TOML layout and is only written when finite.
    assert oc.RobotParams.from_dict(slippery.params.to_dict()).limits == lim
    assert "traction" not in robot.params.to_dict()["limits"]


@pytest.mark.parametrize("value", [-0.1, 0.0, float("nan"), "x"])
def test_bad_traction_is_one_line(value):
    with pytest.raises(ConfigError, match="traction") as e:
        oc.Limits(traction=value)
    assert "\n" not in str(e.value)
