"""MujocoPlant (issue 12): the lumped parameters as built, the paper's cases against the rigid
model, the plant protocol, the closed loop, and the error without MuJoCo."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.errors import ConfigError
from omnictrl.plants import Plant, RigidPlant, SteppedPlant
from omnictrl.plants.mujoco import RollerShape, rim_envelope

T_CASE = 3.0


@pytest.fixture(scope="module")
def mj():
    # mujoco is in the test extra: CI must run these tests, never skip them.
    if os.environ.get("CI"):
        import mujoco

        return mujoco
    return pytest.importorskip("mujoco")


@pytest.fixture(scope="module")
def robot():
    return oc.OmniRobot(oc.RobotParams())


@pytest.fixture(scope="module")
def plant(mj, robot):
    from omnictrl.plants import MujocoPlant

    return MujocoPlant(robot.params)


def _asymmetric() -> oc.RobotParams:
    """Three wheels at unequal distances and angles, one not tangential: the chassis's own
    centre of mass must be offset so the robot's stays at the body origin."""
    wheels = (oc.Wheel(-2.0, 0.12, -2.0 + math.pi / 2), oc.Wheel(0.1, 0.15, 0.1 + math.pi / 2 + 0.2), oc.Wheel(2.2, 0.14, 2.2 + math.pi / 2))
    return oc.RobotParams(m=9.0, Iz=0.17, J=2.5e-3, r=0.035, wheels=wheels, friction=0.01, coulomb=0.02, limits=oc.Limits(tau_max=0.8))


@pytest.mark.parametrize("params", [oc.RobotParams(), oc.RobotParams.four_wheel(), _asymmetric()], ids=["paper", "four", "asymmetric"])
def test_lumped_params_equal_the_params_built_from(mj, params):
    """MuJoCo's compiled masses, inertias and poses give back m, Iz, J, b, the layout and the
    limits: the design's inertia bookkeeping (numpy) against MuJoCo's own kinematics."""
    from omnictrl.plants import MujocoPlant

    lp = MujocoPlant(params, settle=0.0).lumped_params()
    for f in ("m", "Iz", "J", "friction", "coulomb", "yaw_damping"):
        assert getattr(lp, f) == pytest.approx(getattr(params, f), rel=1e-9, abs=1e-15), f
    assert lp.r == pytest.approx(params.r, rel=1e-8)  # the middle of the rim envelope
    np.testing.assert_allclose(lp.A, params.A, atol=1e-9)
    assert lp.limits.tau_max == params.limits.tau_max


def test_coulomb_friction_holds_the_wheels_below_it(mj):
    """RobotParams.coulomb is the hub joints' dry friction: torques below it hold the robot
    (MuJoCo's dry friction is a soft constraint: it creeps, here 2 % of the free motion);
    above it, it moves, less far than without the friction."""
    from omnictrl.plants import MujocoPlant

    tau = np.array([0.03, -0.03, 0.0])
    moved = {}
    for c in (0.0, 0.05):
        for scale in (1.0, 4.0):
            p = MujocoPlant(oc.RobotParams(coulomb=c))
            p.reset(np.zeros(6))
            for _ in range(50):
                p.step(scale * tau, 0.01)
            moved[c, scale] = float(np.hypot(*p.state[:2]))
    assert moved[0.05, 1.0] < 0.05 * moved[0.0, 1.0]
    assert 1e-3 < moved[0.05, 4.0] < moved[0.0, 4.0]


def test_rim_envelope(mj, plant):
    """Sphere rollers: the rim dips to d cos(pi / n) + b between rollers (a polygon); the
    default spheroids follow the circle 50 times closer, and the chassis height while rolling
    ripples accordingly."""
    n, d, b = 12, 0.03, 0.01
    R = rim_envelope("sphere", n, d, b, 0.0)
    assert R.max() == pytest.approx(d + b, rel=1e-12)
    assert R.min() == pytest.approx(d * math.cos(math.pi / n) + b, rel=1e-12)
    from omnictrl.plants import MujocoPlant

    sphere = MujocoPlant(oc.RobotParams(), roller_shape=RollerShape.SPHERE)
    assert sphere.rim_error == pytest.approx(0.5 * sphere.geometry.roller_centre * (1 - math.cos(math.pi / 12)), rel=1e-6)
    assert plant.rim_error < sphere.rim_error / 50
    case = oc.paper_case(1, T=1.0)
    for p, lo, hi in ((plant, 0.0, 4 * plant.rim_error + 5e-6), (sphere, 0.5 * sphere.rim_error, 4 * sphere.rim_error)):
        p.reset(case.x0)
        h = [p.height]
        for _ in range(100):
            p.step(case.tau, 0.01)
            h.append(p.height)
        assert lo <= np.ptp(h[20:]) <= hi


def _run(p, case):
    p.reset(case.x0)
    X, _ = p.advance(case.tau, 0.01, int(round(case.T / 0.01)))
    return np.vstack([case.x0, X])


@pytest.mark.parametrize("k", [1, 2, 3])
def test_paper_cases_against_the_rigid_model(plant, robot, k):
    """Displacement after 3 s within 80-100 % of the rigid model's (measured 93.7 %, 86.9 %,
    93.7 %: soft contact and roller changes cost work), and what symmetry keeps at zero stays
    there: the layout, the rollers and the torques are mirror-symmetric, so to rounding."""
    case = oc.paper_case(k, robot, T=T_CASE)
    X = _run(plant, case)
    XR = _run(RigidPlant(robot), case)
    if k == 2:
        ratio = (X[-1, 2] - X[0, 2]) / (XR[-1, 2] - XR[0, 2])
        assert X[-1, 2] > 2 * math.pi  # the yaw is unwrapped: no jump at +-pi
        assert np.abs(np.diff(X[:, 2])).max() < 0.2
        assert np.abs(X[:, :2]).max() < 1e-6
    else:
        ratio = np.hypot(*(X[-1, :2] - X[0, :2])) / np.hypot(*(XR[-1, :2] - XR[0, :2]))
        phi0 = case.x0[2]
        assert np.abs(X[:, 2] - phi0).max() < 1e-6
        off = -(X[:, 0] - case.x0[0]) * math.sin(phi0) + (X[:, 1] - case.x0[1]) * math.cos(phi0)
        assert np.abs(off).max() < 1e-6  # case 1: |Y|; case 3: on the line of the heading
    assert (0.9 if k != 2 else 0.8) < ratio < 1.0


def test_protocol_and_determinism(plant, robot):
    """The plant protocol; advance equals repeated steps; a reset repeats a run exactly; a
    moving start keeps the no-slip wheel speeds (no torque, no friction: it coasts)."""
    assert isinstance(plant, Plant) and isinstance(plant, SteppedPlant)
    assert plant.nu == 3 and plant.limits == robot.params.limits
    u = np.array([0.1, -0.05, 0.2])
    x0 = np.array([0.5, -0.2, 3.0, 0.1, 0.05, 0.5])
    plant.reset(x0, t0=2.0)
    X, W = plant.advance(u, 0.005, 40)
    plant.reset(x0, t0=2.0)
    for _ in range(40):
        plant.step(u, 0.005)
    np.testing.assert_array_equal(plant.state, X[-1])
    np.testing.assert_array_equal(plant.wheel_speeds, W[-1])
    assert plant.t == pytest.approx(2.2, abs=1e-12)
    states = []
    for u in ([0.6, -0.6, 0.6], [10.0, -3.0, 0.7]):  # the drives saturate at tau_max
        plant.reset(x0)
        plant.advance(u, 0.01, 10)
        states.append(plant.state)
    np.testing.assert_array_equal(states[0], states[1])
    v0 = np.array([0.0, 0.0, 0.0, 0.2, 0.0, 0.0])
    plant.reset(v0)
    np.testing.assert_allclose(plant.wheel_speeds, np.asarray(robot.wheel_speeds(v0)).ravel(), atol=1e-12)
    plant.advance(np.zeros(3), 0.01, 50)
    x = plant.state
    assert x[3] == pytest.approx(0.2, rel=0.03) and abs(x[4]) < 2e-3 and abs(x[5]) < 1e-2
    np.testing.assert_allclose(plant.wheel_speeds, np.asarray(robot.wheel_speeds(x)).ravel(), atol=0.02 * 0.2 / 0.04)
    np.testing.assert_allclose(plant.wheel_angles, np.asarray(robot.wheel_speeds(x)).ravel() * 0.5, rtol=0.05, atol=1e-3)


def test_nmpc_tracks_on_the_mujoco_plant(plant, robot):
    """The controller built on the rigid model runs on the contact plant unchanged and tracks
    the lemniscate (measured 0.7 mm position RMSE over 10 s; the rigid plant gives 1e-6 m)."""
    res = oc.closed_loop(plant, oc.NMPC(robot, horizon=20, dt=0.05), oc.Lemniscate(), 5.0)
    assert res.fallbacks == 0
    assert res.position_rmse < 5e-3 and res.heading_rmse < 5e-3
    assert res.position_rmse > 1e-5  # it is not the rigid model


@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(roller_shape="cube"), "roller_shape"),
        (dict(rollers=2), "rollers"),
        (dict(rows=3), "rows"),
        (dict(solref=(0.001, 1.0)), "solref"),
        (dict(solimp=(0.9, 1.0, 0.001, 0.5, 2.0)), "solimp"),
        (dict(wheel_mass=4.0), "wheel_mass"),
        (dict(roller_mass=0.05), "roller_mass"),
        (dict(roller_radius=0.03), "roller_radius"),
        (dict(contact_friction=-1.0), "contact_friction"),
        (dict(friction=-0.1), "friction"),
        (dict(cone="round"), "cone"),
    ],
)
def test_bad_inputs(mj, kw, field):
    from omnictrl.plants import MujocoPlant

    with pytest.raises(ConfigError, match=f"^{field}") as e:
        MujocoPlant(oc.RobotParams(), **kw)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("params, field", [(oc.RobotParams(J=0.0), "params.J"), (oc.RobotParams(Iz=0.01), "params.Iz"), (oc.RobotParams(J=1e-4), "wheel_mass"),
                                           (oc.RobotParams(yaw_damping=0.08), r"RobotParams\.yaw_damping = 0\.08: must be 0 for MujocoPlant")])
def test_params_the_bodies_cannot_have(mj, params, field):
    """No wheel inertia; less yaw inertia than the wheels alone carry (3 x 0.2 kg at 0.13 m);
    a J below the inertia of the hub and rollers themselves; a yaw damping (no element is built
    for it: the rollers' contacts scrub by themselves)."""
    from omnictrl.plants import MujocoPlant

    with pytest.raises(ConfigError, match=f"^{field}"):
        MujocoPlant(params)


def test_without_mujoco_omnictrl_imports_and_the_plant_names_the_extra():
    code = (
        "import sys; sys.modules['mujoco'] = None\n"
        "import omnictrl as oc\n"
        "from omnictrl.plants import MujocoPlant\n"
        "try:\n    MujocoPlant(oc.RobotParams())\n"
        "except oc.ConfigError as e:\n    print(e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().count("\n") == 0
    assert "pip install 'omnictrl[mujoco]'" in out.stdout


def test_excite_on_mujoco_from_an_identified_robot_file(mj, tmp_path, capsys):
    """An identified robot.toml carries yaw_damping, which MuJoCo's contacts make by
    themselves: the command line builds the plant without it and says so; the Python class
    refuses it."""
    from omnictrl.cli import main
    from omnictrl.plants import MujocoPlant
    from omnictrl.plants.mujoco import plant_params

    p = oc.RobotParams(yaw_damping=0.05)
    p.to_toml(tmp_path / "robot.toml")
    assert main(["excite", "--T", "1", "--plant", "mujoco", "--params", str(tmp_path / "robot.toml"), "--out", str(tmp_path / "x")]) == 0
    assert "yaw_damping 0.05 N m s/rad not built" in capsys.readouterr().out
    assert (tmp_path / "x" / "log.csv").is_file()
    assert plant_params(p)[0].yaw_damping == 0.0 and plant_params(oc.RobotParams())[1] == ""
    with pytest.raises(oc.ConfigError, match="yaw_damping"):
        MujocoPlant(p)
