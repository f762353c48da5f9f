"""Bad inputs, table-driven: every public entry point and every command-line verb refuses them
with one line that names the field (a ConfigError, which is a ValueError), the command line
with exit status 2 and no traceback; sizes that cannot fit in memory are refused before
allocating; NumPy scalars are numbers, booleans and strings are not; the TOML round trip."""

from __future__ import annotations

import errno
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

import omnictrl as oc
from omnictrl import robustness, traction, tuning, validation
from omnictrl.cli import main
from omnictrl.errors import ConfigError
from omnictrl.plants import ActuatorEffects, PlantFamily

NAN, INF = math.nan, math.inf
X0 = np.zeros(6)
ROBOT = oc.OmniRobot()
GAINS = oc.PIGains(0.1, 1.0)
REF = oc.Lemniscate()


def refused(call, field: str) -> str:
    """``call()`` raises a one-line ConfigError (a ValueError) whose message names ``field``."""
    with pytest.raises(ConfigError) as info:
        call()
    msg = str(info.value)
    assert isinstance(info.value, ValueError)
    assert field in msg, msg
    assert "\n" not in msg and len(msg) < 400, msg
    return msg


def ids(rows):
    return [r[0] for r in rows]


# ---------------------------------------------------------------------------------- Python API
def _loop(**kw):
    return oc.VelocityLoop(ROBOT, GAINS, **kw)


CLOSED_LOOP = [
    ("T nan", dict(T=NAN), "T = nan"),
    ("T inf", dict(T=INF), "T = inf"),
    ("T str", dict(T="1"), "T = '1'"),
    ("T bool", dict(T=True), "T = True"),
    ("T too long", dict(T=1e9), "steps"),
    ("dt_plant 0", dict(dt_plant=0), "dt_plant = 0"),
    ("dt_plant nan", dict(dt_plant=NAN), "dt_plant = nan"),
    ("dt_plant tiny", dict(dt_plant=1e-12), "dt_plant"),
    ("disturbances dict", dict(disturbances={}), "disturbances"),
    ("progress not callable", dict(progress=3), "progress = 3"),
    ("x0 strings", dict(x0=["0"] * 6), "x0"),
]


@pytest.mark.parametrize("label, kw, field", CLOSED_LOOP, ids=ids(CLOSED_LOOP))
def test_closed_loop(label, kw, field):
    args = dict(T=0.05) | kw
    T = args.pop("T")
    refused(lambda: oc.closed_loop(ROBOT, _loop(), REF, T, **args), field)


DISTURBANCES = [
    ("seed -1", dict(seed=-1), "Disturbances.seed = -1"),
    ("seed float", dict(seed=1.5), "Disturbances.seed"),
    ("seed str", dict(seed="1"), "Disturbances.seed"),
    ("seed too big", dict(seed=2**40), "Disturbances.seed"),
    ("noise negative", dict(noise_std=-1.0), "Disturbances.noise_std"),
    ("noise 2 values", dict(noise_std=(1.0, 2.0)), "Disturbances.noise_std"),
    ("noise str", dict(noise_std="a"), "Disturbances.noise_std"),
    ("delay str", dict(input_delay="yes"), "Disturbances.input_delay"),
]


@pytest.mark.parametrize("label, kw, field", DISTURBANCES, ids=ids(DISTURBANCES))
def test_disturbances(label, kw, field):
    refused(lambda: oc.Disturbances(**kw), field)


OBSTACLE = [
    ("x str", ("a", 0, 1), "Obstacle.x = 'a'"),
    ("y None", (0, None, 1), "Obstacle.y = None"),
    ("radius bool", (0, 0, True), "Obstacle.radius = True"),
]


@pytest.mark.parametrize("label, args, field", OBSTACLE, ids=ids(OBSTACLE))
def test_obstacle(label, args, field):
    refused(lambda: oc.Obstacle(*args), field)


WAYPOINT = [
    ("x str", dict(x="a", y=0), "Waypoint.x = 'a'"),
    ("at str", dict(x=0, y=0, at="x"), "Waypoint.at = 'x'"),
    ("phi str", dict(x=0, y=0, phi="x"), "Waypoint.phi = 'x'"),
]


@pytest.mark.parametrize("label, kw, field", WAYPOINT, ids=ids(WAYPOINT))
def test_waypoint(label, kw, field):
    refused(lambda: oc.Waypoint(**kw), field)


PLAN_PROBLEM = [
    ("N huge", dict(N=10**9), "PlanProblem.N"),
    ("T str", dict(T="1"), "PlanProblem.T = '1'"),
    ("T too long for the replay", dict(T=1e9), "steps"),
    ("goal strings", dict(goal=["1", "0", "0"]), "PlanProblem.goal"),
    ("weight str", dict(objective="mix", weights={"time": "x"}), "PlanProblem.weights['time'] = 'x'"),
    ("weights list", dict(objective="mix", weights=[1]), "PlanProblem.weights"),
    ("T_bounds scalar", dict(T_bounds=3), "PlanProblem.T_bounds"),
    ("T_bounds str", dict(T_bounds=("a", "b")), "PlanProblem.T_bounds[0] = 'a'"),
    ("margin str", dict(margin="a"), "PlanProblem.margin = 'a'"),
    ("robot_radius str", dict(robot_radius="a"), "PlanProblem.robot_radius = 'a'"),
    ("copper_loss None", dict(copper_loss=None), "PlanProblem.copper_loss = None"),
    ("fixed_heading str", dict(fixed_heading="a"), "PlanProblem.fixed_heading = 'a'"),
    ("obstacles int", dict(obstacles=3), "PlanProblem.obstacles = 3"),
    ("waypoints int", dict(waypoints=3), "PlanProblem.waypoints = 3"),
]


@pytest.mark.parametrize("label, kw, field", PLAN_PROBLEM, ids=ids(PLAN_PROBLEM))
def test_plan_problem(label, kw, field):
    args = dict(start=[0, 0, 0], goal=[1, 0, 0]) | kw
    refused(lambda: oc.PlanProblem(**args), field)


VELOCITY_LOOP = [
    ("PIGains kp str", lambda: oc.PIGains("a", 1), "PIGains.kp = 'a'"),
    ("PIGains kp bool", lambda: oc.PIGains(True, 1), "PIGains.kp = True"),
    ("PIGains ki None", lambda: oc.PIGains(1, None), "PIGains.ki = None"),
    ("VelocityLoop dt str", lambda: _loop(dt="a"), "dt = 'a'"),
    ("VelocityLoop dt None", lambda: _loop(dt=None), "dt = None"),
    ("VelocityLoop pose_gain str", lambda: _loop(pose_gain="a"), "pose_gain"),
    ("VelocityLoop limits dict", lambda: _loop(limits={"tau_max": 1}), "limits"),
    ("FeedForward dt 0", lambda: oc.FeedForward(ROBOT, dt=0), "dt = 0"),
    ("FeedForward dt str", lambda: oc.FeedForward(ROBOT, dt="a"), "dt = 'a'"),
    ("FeedForward robot", lambda: oc.FeedForward(3), "robot"),
    ("FeedForward limits dict", lambda: oc.FeedForward(ROBOT, limits={}), "limits"),
]


@pytest.mark.parametrize("label, call, field", VELOCITY_LOOP, ids=ids(VELOCITY_LOOP))
def test_velocity_loop(label, call, field):
    refused(call, field)


ROBOT_FUNCTIONS = [
    ("mapped N 0", lambda: ROBOT.mapped("wheel_speeds", 0), "N = 0"),
    ("mapped N float", lambda: ROBOT.mapped("wheel_speeds", 1.5), "N = 1.5"),
    ("mapped N huge", lambda: ROBOT.mapped("wheel_speeds", 10**12), "N = "),
    ("rollout K huge", lambda: ROBOT.rollout(0.01, 10**12), "K = "),
    ("discrete dt str", lambda: ROBOT.discrete("a"), "dt = 'a'"),
]


@pytest.mark.parametrize("label, call, field", ROBOT_FUNCTIONS, ids=ids(ROBOT_FUNCTIONS))
def test_robot_functions(label, call, field):
    refused(call, field)


SIMULATE = [
    ("T too long", dict(T=1e9), "steps"),
    ("dt tiny", dict(dt=1e-12), "GiB"),
    ("T bool", dict(T=True, dt=1.0), "T = True"),
    ("x0 strings", dict(x0=["0"] * 6), "x0"),
    ("u strings", dict(u=["1", "1", "1"]), "u = "),
    ("compiled str", dict(compiled="yes"), "compiled = 'yes'"),
    ("substeps float", dict(substeps=1.0), "substeps = 1.0"),
]


@pytest.mark.parametrize("label, kw, field", SIMULATE, ids=ids(SIMULATE))
def test_simulate(label, kw, field):
    args = dict(x0=X0, u=np.zeros(3), T=1.0, dt=0.01) | kw
    x0, u = args.pop("x0"), args.pop("u")
    refused(lambda: oc.simulate(ROBOT, x0, u, **args), field)


ROBOT_PARAMS = [
    ("replace unknown field", lambda: oc.RobotParams().replace(mass=3), "mass"),
    ("four_wheel unknown field", lambda: oc.RobotParams.four_wheel(bogus=1), "bogus"),
    ("scaled str", lambda: oc.RobotParams().scaled(mass="a"), "mass = 'a'"),
    ("scaled friction bool", lambda: oc.RobotParams().scaled(friction=True), "friction = True"),
    ("friction bool", lambda: oc.RobotParams(friction=True), "RobotParams.friction = True"),
    ("coulomb negative", lambda: oc.RobotParams(coulomb=-0.01), "RobotParams.coulomb = -0.01"),
    ("coulomb nan", lambda: oc.RobotParams(coulomb=float("nan")), "RobotParams.coulomb = nan"),
    ("scaled coulomb negative", lambda: oc.RobotParams().scaled(coulomb=-1.0), "coulomb = -1.0"),
    ("yaw_damping negative", lambda: oc.RobotParams(yaw_damping=-0.01), "RobotParams.yaw_damping = -0.01"),
    ("yaw_damping nan", lambda: oc.RobotParams(yaw_damping=float("nan")), "RobotParams.yaw_damping = nan"),
    ("yaw_damping inf", lambda: oc.RobotParams(yaw_damping=float("inf")), "RobotParams.yaw_damping = inf"),
    ("yaw_damping str", lambda: oc.RobotParams(yaw_damping="0.1"), "RobotParams.yaw_damping = '0.1'"),
    ("scaled yaw_damping negative", lambda: oc.RobotParams().scaled(yaw_damping=-1.0), "yaw_damping = -1.0"),
    ("wheels str", lambda: oc.RobotParams(wheels="abc"), "RobotParams.wheels = 'abc'"),
    ("symmetric_layout huge", lambda: oc.symmetric_layout(10**9, 0.1), "n = 1000000000"),
]


@pytest.mark.parametrize("label, call, field", ROBOT_PARAMS, ids=ids(ROBOT_PARAMS))
def test_robot_params(label, call, field):
    refused(call, field)


FEEDFORWARD_AND_CACHE = [
    ("replay_feedforward T nan", lambda: oc.replay_feedforward(ROBOT, REF, float("nan"), 1e-3), "T = nan"),
    ("feedforward_torques dt 0", lambda: oc.feedforward_torques(ROBOT, REF, 1.0, 0.0), "dt = 0.0"),
    ("feedforward_torques too many steps", lambda: oc.feedforward_torques(ROBOT, REF, 1e9, 1e-3), "steps"),
    ("compile_function not a Function", lambda: __import__("omnictrl.codegen").codegen.compile_function("f"), "fn = 'str'"),
    ("prune_cache negative", lambda: __import__("omnictrl.codegen").codegen.prune_cache(-1, "/nonexistent/omnictrl-cache"), "max_bytes = -1"),
]


@pytest.mark.parametrize("label, call, field", FEEDFORWARD_AND_CACHE, ids=ids(FEEDFORWARD_AND_CACHE))
def test_feedforward_and_cache(label, call, field):
    refused(call, field)


REFERENCES = [
    ("Circle clockwise str", lambda: oc.Circle(clockwise="no"), "clockwise = 'no'"),
    ("Spline waypoints str", lambda: oc.Spline([["0", "0", "0"], ["1", "0", "0"]], [0, 1]), "waypoints"),
    ("Spline knots 1e-300 apart", lambda: oc.Spline([[0, 0, 0], [1, 0, 0]], [0, 1e-300]), "at least 1e-06 s apart"),
    ("Trajectory NaN x", lambda: oc.Trajectory(t=[0, 1], x=[[0] * 6, [np.nan] + [0] * 5], u=np.zeros((1, 3)), omega=np.zeros((2, 3))), "Trajectory.x"),
    ("Trajectory inf t", lambda: oc.Trajectory(t=[0, np.inf], x=np.zeros((2, 6)), u=np.zeros((1, 3)), omega=np.zeros((2, 3))), "Trajectory.t"),
    ("design_pi no integral action", lambda: __import__("omnictrl.tuning").tuning.design_pi(oc.OmniRobot(oc.RobotParams()), 20, 89.9), "integral action"),
    ("Spline times str", lambda: oc.Spline([[0, 0, 0], [1, 0, 0]], "ab"), "times = 'ab'"),
    ("evaluate str", lambda: REF.evaluate("a"), "t = 'a'"),
    ("grid too fine", lambda: REF.grid(1e-12), "steps"),
]


@pytest.mark.parametrize("label, call, field", REFERENCES, ids=ids(REFERENCES))
def test_references(label, call, field):
    refused(call, field)


TUNING = [
    ("design_pi bandwidth str", lambda: tuning.design_pi(ROBOT, "a", 60), "bandwidth = 'a'"),
    ("design_pi phase_margin str", lambda: tuning.design_pi(ROBOT, 20, "a"), "phase_margin = 'a'"),
    ("design_pi robot", lambda: tuning.design_pi(3, 20, 60), "robot"),
    ("linearize nu_op str", lambda: tuning.linearize(ROBOT, "abc"), "nu_op = 'abc'"),
    ("linearize nu_op short", lambda: tuning.linearize(ROBOT, (1, 2)), "nu_op"),
    ("analyse_loop gains", lambda: tuning.analyse_loop(ROBOT, 3), "gains = 3"),
    ("body_step_response direction", lambda: tuning.body_step_response(ROBOT, GAINS, direction=5), "direction = 5"),
    ("nonlinear step 0", lambda: tuning.nonlinear_step_response(ROBOT, GAINS, v=0), "v = 0"),
    ("nonlinear dt 0", lambda: tuning.nonlinear_step_response(ROBOT, GAINS, dt=0), "dt = 0"),
    ("nonlinear T too long", lambda: tuning.nonlinear_step_response(ROBOT, GAINS, T=1e9), "steps"),
]


@pytest.mark.parametrize("label, call, field", TUNING, ids=ids(TUNING))
def test_tuning(label, call, field):
    refused(call, field)


# ------------------------------------------------------------------------------- TOML files
TOML = [
    ("empty", "", "params file"),
    ("comments only", "# nothing here\n\n", "params file"),
    ("missing keys", "m = 11.0\n", "missing key"),
    ("missing limits key", oc.RobotParams().to_toml().replace("omega_max = 25.0", ""), "limits.omega_max"),
    ("missing wheel key", oc.RobotParams().to_toml().replace("drive =", "# drive =", 1), "wheels[0]"),
    ("unknown top key", oc.RobotParams().to_toml() + "mass = 3\n", "mass"),
    ("unknown limits key", oc.RobotParams().to_toml().replace("[limits]", "[limits]\nfoo = 1"), "foo"),
    ("m a string", oc.RobotParams().to_toml().replace("m = 11.0", 'm = "11"'), "RobotParams.m = '11'"),
    ("m a boolean", oc.RobotParams().to_toml().replace("m = 11.0", "m = true"), "RobotParams.m = True"),
    ("limits not a table", 'name = "x"\nlimits = 3\n', "limits"),
    ("wheels a string", 'name = "x"\nwheels = "abc"\n', "wheels"),
    ("wheel not a table", 'name = "x"\nwheels = [1, 2, 3]\n', "wheels[0]"),
    ("invalid TOML", "m = \n", "not valid TOML"),
]


@pytest.mark.parametrize("label, text, field", TOML, ids=ids(TOML))
def test_from_toml(label, text, field, tmp_path):
    path = tmp_path / "p.toml"
    path.write_text(text)
    line = refused(lambda: oc.RobotParams.from_toml(path), field)
    assert "p.toml" in line, line  # every refusal names the file (a value error did not)


def test_from_toml_refuses_binary_files_folders_and_missing_files(tmp_path):
    binary = tmp_path / "robot.toml"
    binary.write_bytes(bytes(range(256)) * 4)
    assert "binary" in refused(lambda: oc.RobotParams.from_toml(binary), "params file")
    assert "folder" in refused(lambda: oc.RobotParams.from_toml(tmp_path), "params file")
    refused(lambda: oc.RobotParams.from_toml(tmp_path / "missing.toml"), "params file")
    refused(lambda: oc.RobotParams.from_toml(None), "params file")


@pytest.mark.parametrize(
    "params",
    [
        oc.RobotParams(),
        oc.RobotParams.four_wheel(),
        oc.RobotParams.four_wheel(
            name='my "robot" \\ C:\\path\ttab\nnewline \x01 ünïcødé',
            friction=2.5e-3,
            J=0.0,
            limits=oc.Limits(tau_max=1.25, omega_max=math.inf),
        ),
        oc.RobotParams(wheels=oc.symmetric_layout(5, 0.17, offset=0.1), m=1e-3, Iz=1e5, name=""),
    ],
    ids=["default", "four-wheel", "custom name and limits", "five wheels, extreme numbers"],
)
def test_toml_round_trip(params, tmp_path):
    path = tmp_path / "sub" / "robot.toml"
    path.parent.mkdir()
    text = params.to_toml(path)
    back = oc.RobotParams.from_toml(path)
    assert back == params
    assert back.name == params.name and back.to_toml() == text


# ------------------------------------------------------------------------------ NumPy scalars
def _family(**ranges):
    from omnictrl.plants import FamilyRanges

    return FamilyRanges(**ranges)


def _suite():
    return oc.SensorSuite([oc.Encoders(2048), oc.Gyro(), oc.PoseFix()], dt=0.01)


ROBUSTNESS = [
    ("FamilyRanges friction reversed", lambda: _family(contact_friction=(1.2, 0.3)), "FamilyRanges.contact_friction"),
    ("FamilyRanges friction nan", lambda: _family(contact_friction=(NAN, 1.0)), "FamilyRanges.contact_friction"),
    ("FamilyRanges friction scalar", lambda: _family(contact_friction=0.5), "FamilyRanges.contact_friction"),
    ("FamilyRanges rollers fractional", lambda: _family(rollers=(4.5, 6)), "FamilyRanges.rollers"),
    ("FamilyRanges rows 3", lambda: _family(rows=(3,)), "FamilyRanges.rows"),
    ("FamilyRanges shape cube", lambda: _family(roller_shapes=("cube",)), "FamilyRanges.roller_shapes"),
    ("FamilyRanges tilt 1 rad", lambda: _family(floor_tilt=1.0), "FamilyRanges.floor_tilt"),
    ("FamilyRanges delay negative", lambda: _family(torque_delay=(-0.001, 0.01)), "FamilyRanges.torque_delay"),
    ("FamilyRanges rim error 0", lambda: _family(max_rim_error=0.0), "FamilyRanges.max_rim_error"),
    ("FamilyRanges rollers str", lambda: _family(rollers="48"), "FamilyRanges.rollers"),
    ("FamilyRanges friction set", lambda: _family(contact_friction={0.3, 0.5}), "FamilyRanges.contact_friction"),
    ("FamilyRanges rows float", lambda: _family(rows=(1.0,)), "FamilyRanges.rows"),
    ("FamilyRanges rows bool", lambda: _family(rows=(True,)), "FamilyRanges.rows"),
    ("FamilyRanges delay within a ms", lambda: _family(torque_delay=(0.0103, 0.0107)), "FamilyRanges.torque_delay"),
    ("PlantFamily seed None", lambda: PlantFamily(seed=None), "PlantFamily.seed"),
    ("PlantFamily dead band of inf", lambda: PlantFamily(nominal=oc.RobotParams(limits=oc.Limits(tau_max=INF))), "tau_max"),
    ("family_run keep str", lambda: robustness.family_run(PlantFamily(), 0, keep="no"), "keep"),
    ("plot_family_spread None", lambda: __import__("omnictrl.plotting", fromlist=["x"]).plot_family_spread(None), "runs"),
    ("PlantFamily nominal str", lambda: PlantFamily(nominal="robot"), "PlantFamily.nominal"),
    ("PlantFamily ranges dict", lambda: PlantFamily(ranges={}), "PlantFamily.ranges"),
    ("PlantFamily seed float", lambda: PlantFamily(seed=1.5), "PlantFamily.seed"),
    ("PlantFamily member -1", lambda: PlantFamily().member(-1), "i = -1"),
    ("ActuatorEffects delay negative", lambda: ActuatorEffects(oc.RigidPlant(ROBOT), delay=-0.01), "delay"),
    ("ActuatorEffects dead band nan", lambda: ActuatorEffects(oc.RigidPlant(ROBOT), dead_band=NAN), "dead_band"),
    ("ActuatorEffects plant str", lambda: ActuatorEffects("plant"), "plant"),
    ("ActuatorEffects step u short", lambda: ActuatorEffects(oc.RigidPlant(ROBOT)).step([0.1], 0.01), "u"),
    ("Limits traction 0", lambda: oc.Limits(traction=0.0), "Limits.traction"),
    ("Limits traction str", lambda: oc.Limits(traction="0.3"), "Limits.traction"),
    ("traction limit mu negative", lambda: traction.traction_torque_limit(ROBOT, -0.3), "mu"),
    ("traction limit params str", lambda: traction.traction_torque_limit("robot", 0.3), "params"),
    ("EKF slip_threshold 0.5", lambda: oc.EKF(ROBOT, _suite(), 0.01, slip_threshold=0.5), "slip_threshold"),
    ("EKF estimate_wheel_scale both", lambda: oc.EKF(ROBOT, _suite(), 0.01, estimate_wheel_scale="both"), "estimate_wheel_scale"),
    ("EKF wheel_scale_std 0", lambda: oc.EKF(ROBOT, _suite(), 0.01, wheel_scale_std=0.0), "wheel_scale_std"),
    ("EKF estimate_slip_compliance yes", lambda: oc.EKF(ROBOT, _suite(), 0.01, estimate_slip_compliance="yes"), "estimate_slip_compliance"),
    ("EKF slip_compliance_std 0", lambda: oc.EKF(ROBOT, _suite(), 0.01, slip_compliance_std=0.0), "slip_compliance_std"),
    ("EKF slip_compliance_noise nan", lambda: oc.EKF(ROBOT, _suite(), 0.01, slip_compliance_noise=NAN), "slip_compliance_noise"),
    ("MHE gate_kinds str", lambda: oc.MHE(ROBOT, _suite(), 0.01, gate_kinds="pose"), "gate_kinds"),
    ("MHE gate_kinds lidar", lambda: oc.MHE(ROBOT, _suite(), 0.01, gate_kinds=("lidar",)), "gate_kinds"),
    ("MHE max_rejections 0", lambda: oc.MHE(ROBOT, _suite(), 0.01, max_rejections=0), "max_rejections"),
    ("MHE wheel_rate_noise auto", lambda: oc.MHE(ROBOT, _suite(), 0.01, wheel_rate_noise="auto"), "wheel_rate_noise"),
    ("MHE slip_threshold 0.5", lambda: oc.MHE(ROBOT, _suite(), 0.01, slip_threshold=0.5), "slip_threshold"),
    ("MHE slip test without redundancy", lambda: oc.MHE(ROBOT, oc.SensorSuite([oc.Encoders(2048), oc.PoseFix()], dt=0.01), 0.01, slip_threshold=4.0),
     "slip_threshold"),
    ("MHE estimate_slip_compliance yes", lambda: oc.MHE(ROBOT, _suite(), 0.01, estimate_slip_compliance="yes"), "estimate_slip_compliance"),
    ("EKF wheel_rate_noise auto", lambda: oc.EKF(ROBOT, _suite(), 0.01, wheel_rate_noise="auto"), "wheel_rate_noise"),
    ("EKF wheel_rate_noise 2", lambda: oc.EKF(ROBOT, _suite(), 0.01, wheel_rate_noise=2.0), "wheel_rate_noise"),
    ("EKF adaptive rate noise without slip test", lambda: oc.EKF(ROBOT, _suite(), 0.01, wheel_rate_noise="adaptive", slip_threshold=None), "wheel_rate_noise"),
    ("EKF plausible_speed -1", lambda: oc.EKF(ROBOT, _suite(), 0.01, plausible_speed=-1.0), "plausible_speed"),
    ("EKF reset wheel_angles short", lambda: oc.EKF(ROBOT, _suite(), 0.01).reset(X0, wheel_angles=[0.0]), "wheel_angles"),
    ("family_run pipeline", lambda: robustness.family_run(PlantFamily(), 0, "kalman"), "pipeline"),
    ("family_run controller", lambda: robustness.family_run(PlantFamily(), 0, "ekf", "lqr"), "controller"),
    ("family_run reference", lambda: robustness.family_run(PlantFamily(), 0, "ekf", "rti", "circle"), "reference"),
    ("family_run member", lambda: robustness.family_run(PlantFamily(), -2), "member"),
    ("family_run family", lambda: robustness.family_run("family", 0), "family"),
    ("family_run traction", lambda: robustness.family_run(PlantFamily(), 0, traction=NAN), "traction"),
]


@pytest.mark.parametrize("label, call, field", ROBUSTNESS, ids=ids(ROBUSTNESS))
def test_robustness_api(label, call, field):
    refused(call, field)


LEFTOVERS = [  # issue 21's round-1 leftovers: each was a raw exception from deep inside
    ("PointToPoint duration 1e-200", lambda: oc.PointToPoint(start=[0, 0, 0], goal=[1, 0, 0], duration=1e-200), "duration"),
    ("inverse_torques robot None", lambda: oc.inverse_torques(None, REF, np.array([0.0, 0.1])), "robot"),
    ("force_analysis strings", lambda: oc.inverse.force_analysis(ROBOT, "x", "y"), "F_w/phi"),
    ("force_analysis K mismatch", lambda: oc.inverse.force_analysis(ROBOT, np.zeros(4), np.zeros((2, 3))), "F_w/phi"),
    ("force_analysis robot params", lambda: oc.inverse.force_analysis(ROBOT.params, 0.0, np.zeros(3)), "robot"),
    ("to_toml onto a folder", lambda: oc.RobotParams().to_toml(tempfile.gettempdir()), "path"),
]


@pytest.mark.parametrize("label, call, field", LEFTOVERS, ids=ids(LEFTOVERS))
def test_round_one_leftovers(label, call, field):
    refused(call, field)


def test_to_toml_makes_a_missing_folder(tmp_path):
    path = tmp_path / "new" / "folder" / "robot.toml"
    oc.RobotParams().to_toml(path)
    assert oc.RobotParams.from_toml(path) == oc.RobotParams()


MUJOCO_ARGS = [
    ("com_offset too far", dict(com_offset=(0.2, 0.0)), "com_offset"),
    ("com_offset nan", dict(com_offset=(NAN, 0.0)), "com_offset"),
    ("floor_tilt 1 rad", dict(floor_tilt=1.0), "floor_tilt"),
    ("roller_damping negative", dict(roller_damping=-1e-5), "roller_damping"),
]


@pytest.mark.parametrize("label, kw, field", MUJOCO_ARGS, ids=ids(MUJOCO_ARGS))
def test_mujoco_plant_new_arguments(label, kw, field, mujoco_available):
    from omnictrl.plants import MujocoPlant

    refused(lambda: MujocoPlant(oc.RobotParams(), **kw), field)


def test_numpy_scalars_are_numbers():
    traj = oc.simulate(ROBOT, X0, np.zeros(3), T=np.float64(0.1), dt=np.float32(0.01))
    assert traj.K == 10 and traj.t[-1] == pytest.approx(0.1)
    assert ROBOT.rollout(np.float32(0.01), np.int64(5)).n_out() == 1
    assert ROBOT.mapped("wheel_speeds", np.int64(4)).size_out(0) == (3, 4)
    assert ROBOT.discrete(np.float32(0.01), substeps=np.int32(2)) is ROBOT.discrete(0.01, substeps=2)
    loop = oc.VelocityLoop(ROBOT, oc.PIGains(np.float32(0.1), np.int32(1)), dt=np.float32(0.005), pose_gain=np.float64(2))
    assert loop.dt == 0.005
    dist = oc.Disturbances(noise_std=np.float32(1e-3), seed=np.int64(3))
    res = oc.closed_loop(ROBOT, loop, REF, np.float32(0.05), dt_plant=np.float32(0.001), disturbances=dist)
    assert len(res.status) == 10
    prob = oc.PlanProblem(start=np.zeros(3, np.float32), goal=[np.int64(1), 0, 0], N=np.int64(10), T=np.float32(2.0), margin=np.float32(0.1))
    assert prob.N == 10 and type(prob.N) is int and prob.T == 2.0
    assert oc.Obstacle(np.float32(1), np.int64(0), np.float64(0.2)).x == 1.0
    assert oc.RobotParams(m=np.float32(11), Iz=np.array(0.2)).m == 11.0
    assert oc.Lemniscate(period=np.int64(20)).period == 20.0
    assert tuning.design_pi(ROBOT, np.float32(20), np.int64(60)).kp > 0
    assert oc.FeedForward(ROBOT, dt=np.float32(0.01)).dt == 0.01
    assert validation.seed("seed", np.uint32(7)) == 7


# ----------------------------------------------------------------------------- command line
@pytest.fixture(scope="module")
def paths(tmp_path_factory):
    """A file, a path under it, an existing unwritable folder and one that cannot be made."""
    root = tmp_path_factory.mktemp("bad")
    afile = root / "afile"
    afile.write_text("x")
    binary = root / "robot.toml"
    binary.write_bytes(bytes(range(256)) * 4)
    locked = root / "locked"
    locked.mkdir()
    os.chmod(locked, 0o500)
    unwritable = next((p for p in (locked, Path("/sys/kernel"), Path("/proc/1")) if p.is_dir() and not _writable(p)), None)
    uncreatable = next((p for p in (locked / "sub", Path("/sys/omnictrl-test"), Path("/proc/omnictrl-test")) if not _creatable(p)), None)
    yield dict(root=root, file=afile, under=afile / "sub", unwritable=unwritable, uncreatable=uncreatable, binary=binary)
    os.chmod(locked, 0o700)


def _writable(p: Path) -> bool:
    try:
        fd, name = tempfile.mkstemp(dir=p)
    except OSError:
        return False
    os.close(fd)
    os.unlink(name)
    return True


def _creatable(p: Path) -> bool:
    try:
        p.mkdir(parents=True)
    except OSError:
        return False
    p.rmdir()
    return True


def cli_refuses(capsys, argv, field: str) -> str:
    """``omnictrl argv`` exits 2 with one line on stderr that names ``field``, no traceback."""
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert "Traceback" not in err
    assert len(lines) == 1, err
    assert field in lines[0], lines[0]
    return lines[0]


OUT_ROWS = [("--out is a file", "file"), ("--out under a file", "under"), ("--out unwritable", "unwritable"), ("--out cannot be created", "uncreatable")]
VERBS = {
    "cases": ["cases"],
    "inverse": ["inverse"],
    "plan": ["plan", "--goal", "1,0,0"],
    "mpc": ["mpc"],
    "tune": ["tune"],
    "sweep": ["sweep"],
    "montecarlo": ["montecarlo"],
    "compare": ["compare"],
    "demo": ["demo"],
    "excite": ["excite"],
    "identify": ["identify", "none.csv"],
    "run": ["run", "--connect", "udp://127.0.0.1:5600", "--controller", "velocity"],
}


def _out(paths, kind):
    p = paths[kind]
    if p is None:
        pytest.skip(f"no {kind} folder on this machine")
    return p


@pytest.mark.parametrize("label, kind", OUT_ROWS, ids=[r[0] for r in OUT_ROWS])
@pytest.mark.parametrize("verb", list(VERBS))
def test_cli_out_folder(verb, label, kind, paths, capsys):
    cli_refuses(capsys, VERBS[verb] + ["--out", _out(paths, kind)], "--out")


CLI_CASES = [
    ("dt 0", ["--dt", "0"], "--dt"),
    ("dt nan", ["--dt", "nan"], "--dt"),
    ("dt too fine", ["--dt", "1e-12"], "--dt"),
    ("phi0 inf", ["--phi0", "inf"], "--phi0"),
    ("params binary", ["--params", "{binary}"], "params file"),
    ("params folder", ["--params", "{root}"], "params file"),
]
CLI_INVERSE = [
    ("T too long", ["--T", "1e9"], "--T"),
    ("dt too fine", ["--dt", "1e-12"], "--dt"),
    ("T nan", ["--T", "nan"], "--T"),
    ("period huge", ["--period", "1e12"], "--T"),
    ("center nan", ["--center", "nan,0"], "--center"),
    ("spline times", ["--reference", "spline", "--waypoints", "0,0,0;1,0,0", "--times", "0,1,2"], "times"),
]
CLI_PLAN = [
    ("weight no value", ["--objective", "mix", "--weight", "bogus"], "--weight"),
    ("weight not a number", ["--objective", "mix", "--weight", "time=x"], "--weight"),
    ("weight unknown", ["--objective", "mix", "--weight", "speed=1"], "--weight"),
    ("obstacle radius", ["--obstacle", "1,0,-1"], "--obstacle"),
    ("waypoint at", ["--waypoint", "1,0@2"], "--waypoint"),
    ("waypoint at text", ["--waypoint", "1,0@x"], "--waypoint"),
    ("T too long", ["--objective", "effort", "--T", "1e9"], "PlanProblem.T"),
    ("N float", ["--N", "2.5"], "--N"),
]
CLI_MPC = [
    ("obstacle on the start", ["--obstacle", "0,0,0.1"], "--obstacle"),
    ("wall on the start", ["--wall", "-1,0.05,1,0.05"], "--wall"),
    ("obstacle on the start, c", ["--backend", "c", "--obstacle", "0.1,0,0.1"], "--obstacle"),
    ("dt 0", ["--dt", "0"], "--dt"),
    ("dt nan", ["--dt", "nan"], "--dt"),
    ("T nan", ["--T", "nan"], "--T"),
    ("T inf", ["--T", "inf"], "--T"),
    ("T below one period", ["--T", "0.01"], "--T"),
    ("T too long", ["--T", "1e9"], "--T"),
    ("dt too fine", ["--dt", "1e-12"], "--dt"),
    ("seed -1", ["--seed", "-1"], "--seed"),
    ("horizon x", ["--horizon", "x"], "--horizon"),
    ("mismatch -1", ["--mismatch", "-1"], "--mismatch"),
    ("estimator unknown", ["--estimator", "kalman"], "--estimator"),
    ("sensors without estimator", ["--sensors", "gyro"], "--sensors"),
    ("sensors unknown part", ["--estimator", "ekf", "--sensors", "lidar"], "--sensors"),
    ("sensors pose rate 0", ["--estimator", "ekf", "--sensors", "pose@0Hz"], "--sensors"),
    ("sensors latency off the grid", ["--estimator", "ekf", "--sensors", "encoders,pose@10Hz+33ms"], "--sensors"),
    ("sensors empty", ["--estimator", "ekf", "--sensors", ""], "--sensors"),
    ("odometry without encoders", ["--estimator", "odometry", "--sensors", "gyro"], "--sensors"),
    ("noise with an estimator", ["--estimator", "ekf", "--noise", "0.001"], "--noise"),
    ("encoder model unknown", ["--estimator", "ekf", "--encoder-model", "slippy"], "--encoder-model"),
    ("encoder model without estimator", ["--encoder-model", "contact"], "--encoder-model"),
    ("encoder model with odometry", ["--estimator", "odometry", "--encoder-model", "contact"], "--encoder-model"),
]
CLI_TUNE = [
    ("dt 0", ["--dt", "0"], "--dt"),
    ("dt nan", ["--dt", "nan"], "--dt"),
    ("step 0", ["--step", "0"], "--step"),
    ("phase margin 90", ["--phase-margin", "90"], "--phase-margin"),
    ("phase margin 89.9 (no integral action)", ["--phase-margin", "89.9"], "integral action"),
    ("loop settles within one period", ["--bandwidth", "1e9"], "dt = 0.001"),
    ("loop too slow to simulate", ["--bandwidth", "1e-9"], "steps"),
]
CLI_COMPARE = [
    ("T 0", ["--T", "0"], "--T"),
    ("T nan", ["--T", "nan"], "--T"),
    ("T below one period", ["--T", "0.01"], "--T"),
    ("seed -1", ["--seed", "-1"], "--seed"),
    ("bandwidth 0", ["--bandwidth", "0"], "--bandwidth"),
    ("estimator unknown", ["--estimator", "kalman"], "--estimator"),
    ("sensors unknown part", ["--estimator", "mhe", "--sensors", "lidar"], "--sensors"),
    ("encoder model without estimator", ["--encoder-model", "contact"], "--encoder-model"),
]
CLI_PARAMS = [
    ("out a folder", ["--out", "{root}"], "--out"),
    ("out under a file", ["--out", "{under}/p.toml"], "--out"),
    ("params binary", ["--params", "{binary}"], "params file"),
]
CLI_EXCITE = [
    ("T 0", ["--T", "0"], "--T"),
    ("T too long", ["--T", "1e9"], "--T"),
    ("area one number", ["--area", "2"], "--area"),
    ("area negative", ["--area", "2x-1"], "--area"),
    ("kind unknown", ["--kind", "chirp"], "--kind"),
    ("estimate unknown", ["--estimate", "mass"], "--estimate"),
]
CLI_IDENTIFY = [
    ("log binary", ["{binary}"], "log file"),
    ("log missing", ["{root}/missing.csv"], "log file"),
    ("log too short", ["{file}"], "afile"),
    ("estimate repeated", ["{file}", "--estimate", "m,m"], "'m' given twice"),
    ("estimate unknown named", ["{file}", "--estimate", "m,Iz,mass"], "'mass' is not one of m, Iz"),
    ("estimate coulomb hint", ["{file}", "--estimate", "m,coulomb"], "--coulomb flag"),
    ("estimate empty", ["{file}", "--estimate", ","], "at least one"),
    ("columns not JSON", ["{file}", "--columns", "{{'t': 'time'}}"], "--columns"),
    ("columns not an object", ["{file}", "--columns", "[1, 2]"], "--columns"),
    ("columns bad value", ["{file}", "--columns", '{{"t": ["time"]}}'], "key 't'"),
    ("counts-per-rev 0", ["{file}", "--counts-per-rev", "0"], "--counts-per-rev"),
    ("noise unknown", ["{file}", "--noise", "auto"], "--noise"),
    ("max-iter 0", ["{file}", "--max-iter", "0"], "--max-iter"),
    ("method unknown", ["{file}", "--method", "kalman"], "--method"),
    ("dt 0", ["{file}", "--dt", "0"], "--dt"),
]
# Logs that omnictrl identify refuses (issue 21): one line, before any solve.
CLI_IDENTIFY_LOGS = [
    ("row with a cell too many", ["{extra_cell}"], "line 9 (data row 6) = '15 cells': must be 14 cells"),
    ("row with a cell missing", ["{missing_cell}"], "line 9 (data row 6) = '13 cells': must be 14 cells"),
    ("time in tenths of s, dt declared", ["{tenths}"], "sample period (s) = 0.1: must be the declared 0.01 s"),
    ("time in tenths of s, --dt", ["{tenths_angles_only}", "--dt", "0.01"], "sample period (s) = 0.1: must be the declared 0.01 s"),
    ("time in tenths of s, wheel speeds", ["{tenths_undeclared}"], "sample period (s) = 0.1: must be about 0.01 s"),
    ("time 10x too fine, wheel speeds", ["{tenx_undeclared}"], "sample period (s) = 0.001: must be about 0.01 s"),
    ("torques x1e6", ["{huge_torques}"], "column tau2 row 0 (line 3) = 210368 N m"),
    ("wheel angle jump", ["{angle_jump}"], "column theta2 row 56 (line 59)"),
    ("counts without counts per revolution", ["{counts_no_cpr}"], "--counts-per-rev must be given"),
]
URL = "udp://127.0.0.1:5600"  # nothing is sent: every row is refused before the link opens
CLI_RUN = [
    ("connect not a url", ["--connect", "127.0.0.1:5600"], "--connect"),
    ("connect tcp", ["--connect", "tcp://127.0.0.1:5600"], "--connect"),
    ("connect no port", ["--connect", "udp://127.0.0.1"], "--connect"),
    ("connect port 0", ["--connect", "udp://127.0.0.1:0"], "--connect"),
    ("connect port too big", ["--connect", "udp://127.0.0.1:70000"], "--connect"),
    ("connect non-loopback", ["--connect", "udp://192.0.2.1:5600"], "loopback"),
    ("connect host name", ["--connect", "udp://example.com:5600"], "--connect"),
    ("rate 0", ["--connect", URL, "--rate", "0"], "--rate"),
    ("rate nan", ["--connect", URL, "--rate", "nan"], "--rate"),
    ("rate too high", ["--connect", URL, "--rate", "1e6"], "--rate"),
    ("rate text", ["--connect", URL, "--rate", "fast"], "--rate"),
    ("T 0", ["--connect", URL, "--T", "0"], "--T"),
    ("T shorter than a period", ["--connect", URL, "--rate", "20", "--T", "0.01"], "--T"),
    ("T of too many samples", ["--connect", URL, "--rate", "20", "--T", "1e12"], "--T 1e+12 s at --rate 20 Hz is 2e+13 samples"),
    ("watchdog 0", ["--connect", URL, "--watchdog", "0"], "--watchdog"),
    ("max-age 0", ["--connect", URL, "--max-age", "0"], "--max-age"),
    ("library without c", ["--connect", URL, "--controller", "velocity", "--library", "{file}"], "--library"),
    ("c without library", ["--connect", URL, "--controller", "c"], "--controller c needs --library DIR"),
    ("c library missing", ["--connect", URL, "--controller", "c", "--library", "{root}/missing.so"], "--library"),
    ("controller unknown", ["--connect", URL, "--controller", "lqr"], "--controller"),
    ("horizon with velocity", ["--connect", URL, "--controller", "velocity", "--horizon", "10"], "--horizon"),
    ("bandwidth with rti", ["--connect", URL, "--controller", "rti", "--bandwidth", "5"], "--bandwidth"),
    ("phase-margin with rti", ["--connect", URL, "--phase-margin", "45"], "--phase-margin"),
]
# ``--duration`` bounds a row that were not refused; each is refused before the socket opens.
CLI_SERVE = [
    ("port negative", ["--port", "-1"], "--port"),
    ("port too big", ["--port", "70000"], "--port"),
    ("port text", ["--port", "http"], "--port"),
    ("host non-loopback", ["--port", "0", "--host", "192.0.2.1"], "--host"),
    ("host name", ["--port", "0", "--host", "example.com"], "--host"),
    ("loss 1", ["--port", "0", "--loss", "1"], "--loss"),
    ("loss negative", ["--port", "0", "--loss", "-0.1"], "--loss"),
    ("loss nan", ["--port", "0", "--loss", "nan"], "--loss"),
    ("delay unit", ["--port", "0", "--delay", "2xs"], "--delay"),
    ("delay without unit", ["--port", "0", "--delay", "2"], "--delay"),
    ("delay too long", ["--port", "0", "--delay", "5s"], "--delay"),
    ("delay negative", ["--port", "0", "--delay", "-2ms"], "from 0 to 1 s"),
    ("delay negative with =", ["--port", "0", "--delay=-2ms"], "from 0 to 1 s"),
    ("rate 0", ["--port", "0", "--rate", "0"], "--rate"),
    ("sensors unknown", ["--port", "0", "--sensors", "sonar"], "--sensors"),
    ("sensors off the grid", ["--port", "0", "--rate", "500", "--sensors", "pose@7Hz"], "--sensors"),
    ("command-timeout 0", ["--port", "0", "--command-timeout", "0"], "--command-timeout"),
]
CLI_PARSER = [
    ("unknown option", ["mpc", "--bogus", "--out", "{root}/x"], "--bogus"),
    ("unknown verb", ["nosuchverb"], "nosuchverb"),
    ("no verb", [], "command"),
    ("missing --out", ["cases"], "--out"),
    ("bad choice", ["mpc", "--backend", "x", "--out", "{root}/x"], "--backend"),
]


def _argv(paths, verb, args):
    return ([verb] if verb else []) + [a.format(**{k: str(v) for k, v in paths.items()}) for a in args] + (
        ["--out", str(paths["root"] / "out" / verb)] if verb and verb != "params" else []
    )


@pytest.mark.parametrize("label, args, field", CLI_CASES, ids=ids(CLI_CASES))
def test_cli_cases(label, args, field, paths, capsys):
    cli_refuses(capsys, _argv(paths, "cases", args), field)


@pytest.mark.parametrize("label, args, field", CLI_INVERSE, ids=ids(CLI_INVERSE))
def test_cli_inverse(label, args, field, paths, capsys):
    cli_refuses(capsys, _argv(paths, "inverse", args), field)


@pytest.mark.parametrize("label, args, field", CLI_PLAN, ids=ids(CLI_PLAN))
def test_cli_plan(label, args, field, paths, capsys):
    cli_refuses(capsys, _argv(paths, "plan", ["--goal", "1,0,0", *args]), field)


@pytest.mark.parametrize("label, args, field", CLI_MPC, ids=ids(CLI_MPC))
def test_cli_mpc(label, args, field, paths, capsys):
    cli_refuses(capsys, _argv(paths, "mpc", args), field)


@pytest.mark.parametrize("label, args, field", CLI_TUNE, ids=ids(CLI_TUNE))
def test_cli_tune(label, args, field, paths, capsys):
    cli_refuses(capsys, _argv(paths, "tune", args), field)


CLI_EXPORT = [  # each refused before anything is built
    ("horizon with velocity", ["--controller", "velocity", "--horizon", "10"], "--horizon"),
    ("bandwidth with rti", ["--bandwidth", "30"], "--bandwidth"),
    ("phase margin with rti", ["--phase-margin", "45"], "--phase-margin"),
    ("bandwidth beyond Nyquist", ["--controller", "velocity", "--bandwidth", "1e9"], "--bandwidth"),
    ("phase margin without integral action", ["--controller", "velocity", "--phase-margin", "89.9"], "--phase-margin"),
    ("T 0", ["--T", "0"], "--T"),
]


@pytest.mark.parametrize("label, args, field", CLI_EXPORT, ids=ids(CLI_EXPORT))
def test_cli_export(label, args, field, paths, capsys):
    """Before: --horizon with the velocity loop was ignored and --bandwidth 1e9 exported gains of 1e15."""
    cli_refuses(capsys, _argv(paths, "export", args), field)


@pytest.mark.parametrize("label, args, field", CLI_COMPARE, ids=ids(CLI_COMPARE))
def test_cli_compare(label, args, field, paths, capsys):
    cli_refuses(capsys, _argv(paths, "compare", args), field)


@pytest.mark.parametrize("label, args, field", CLI_PARAMS, ids=ids(CLI_PARAMS))
def test_cli_params(label, args, field, paths, capsys):
    cli_refuses(capsys, _argv(paths, "params", args), field)


@pytest.mark.parametrize("label, args, field", CLI_EXCITE, ids=ids(CLI_EXCITE))
def test_cli_excite(label, args, field, paths, capsys):
    cli_refuses(capsys, _argv(paths, "excite", args), field)


@pytest.mark.parametrize("label, args, field", CLI_IDENTIFY, ids=ids(CLI_IDENTIFY))
def test_cli_identify(label, args, field, paths, capsys):
    cli_refuses(capsys, _argv(paths, "identify", args), field)


@pytest.fixture(scope="module")
def log_paths(tmp_path_factory):
    """CSV logs (2 s of three sines on the rigid plant, every channel) with one defect each."""
    from omnictrl.identification import Log, record
    from omnictrl.plants import RigidPlant

    root = tmp_path_factory.mktemp("logs")
    t = np.arange(200) * 0.01
    tau = 0.25 * np.sin(2 * np.pi * np.array([0.7, 1.1, 1.7]) * t[:, None] + np.array([0.0, 1.0, 2.0]))
    log = record(RigidPlant(oc.RobotParams()), tau, 0.01, noise={"wheel_angles": 1e-3, "wheel_speeds": 1e-2, "gyro": 1e-3, "pose": 1e-3})
    undeclared = {k: v for k, v in log.meta.items() if k != "dt"}
    chans = {c: getattr(log, c) for c in ("wheel_speeds", "gyro", "pose")}
    th = log.wheel_angles.copy()
    th[57:, 1] += 2 * np.pi * 32
    out = {}
    for name, lg in {
        "good": log,
        "tenths": Log(log.t * 10, log.tau, log.wheel_angles, meta=log.meta, **chans),
        "tenths_angles_only": Log(log.t * 10, log.tau, log.wheel_angles, meta=undeclared),
        "tenths_undeclared": Log(log.t * 10, log.tau, log.wheel_angles, meta=undeclared, **chans),
        "tenx_undeclared": Log(log.t * 0.1, log.tau, log.wheel_angles, meta=undeclared, **chans),
        "huge_torques": Log(log.t, log.tau * 1e6, log.wheel_angles, meta=log.meta, **chans),
        "angle_jump": Log(log.t, log.tau, th, meta=log.meta, **chans),
    }.items():
        out[name] = lg.to_csv(root / f"{name}.csv")
    lines = out["good"].read_text().splitlines()  # line 1 the '# omnictrl log' comment, 2 the header (14 columns)
    for name, row in (("extra_cell", lines[8] + ",0.5"), ("missing_cell", lines[8].rsplit(",", 1)[0])):
        out[name] = root / f"{name}.csv"
        out[name].write_text("\n".join(lines[:8] + [row] + lines[9:]) + "\n")
    counts = Log(log.t, log.tau, counts=np.round(log.wheel_angles / (2 * np.pi) * 2048).astype(int), counts_per_rev=2048, meta=undeclared)
    text = counts.to_csv(root / "counts.csv").read_text().splitlines()
    out["counts_no_cpr"] = root / "counts_no_cpr.csv"  # encoder counts, and no comment line saying how many per revolution
    out["counts_no_cpr"].write_text("\n".join(ln for ln in text if not ln.startswith("#")) + "\n")
    return out


@pytest.mark.parametrize("label, args, field", CLI_IDENTIFY_LOGS, ids=ids(CLI_IDENTIFY_LOGS))
def test_cli_identify_bad_logs(label, args, field, paths, log_paths, capsys):
    cli_refuses(capsys, _argv(paths | log_paths, "identify", args), field)


def test_cli_user_error_leaves_no_new_out_folder(paths, tmp_path, capsys):
    """A run refused with a user error (exit 2) removes the --out folder it created, empty;
    a folder that existed before stays, and so does one the run wrote into."""
    bad_log = tmp_path / "bad.csv"
    bad_log.write_text("t[s],tau1[N m],theta1[rad]\n0,0,0\n0.01,0,0\n0.02,0,0\n")
    bad_toml = tmp_path / "bad.toml"
    bad_toml.write_text('m = "heavy"\n')
    for argv in (["identify", str(bad_log)], ["mpc", "--params", str(bad_toml)], ["plan", "--goal", "1,0,0", "--params", str(bad_toml)],
                 ["identify", str(bad_log), "--params", str(bad_toml)]):
        out = tmp_path / "new" / argv[0]
        cli_refuses(capsys, argv + ["--out", out], "")
        assert not out.exists(), argv
        assert (tmp_path / "new").is_dir()  # only the --out folder itself is removed
    kept = tmp_path / "kept"
    kept.mkdir()
    cli_refuses(capsys, ["identify", str(bad_log), "--out", kept], "tau2")
    assert kept.is_dir()


@pytest.mark.parametrize("label, args, field", CLI_PARSER, ids=ids(CLI_PARSER))
def test_cli_parser(label, args, field, paths, capsys):
    cli_refuses(capsys, _argv(paths, "", args), field)


@pytest.mark.parametrize("label, args, field", CLI_RUN, ids=ids(CLI_RUN))
def test_cli_run(label, args, field, paths, capsys):
    cli_refuses(capsys, _argv(paths, "run", args), field)


@pytest.mark.parametrize("label, args, field", CLI_SERVE, ids=ids(CLI_SERVE))
def test_cli_serve_plant(label, args, field, paths, capsys):
    cli_refuses(capsys, _argv(paths, "", ["serve-plant", *args, "--duration", "0.5"]), field)


def test_cli_params_writes_into_a_missing_folder(tmp_path, capsys):
    path = tmp_path / "new" / "deeper" / "robot.toml"
    assert main(["params", "--four-wheel", "--out", str(path)]) == 0
    assert oc.RobotParams.from_toml(path) == oc.RobotParams.four_wheel()


def test_cli_output_error_is_one_line(tmp_path, capsys, monkeypatch):
    def disk_full(self, path=None):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(oc.RobotParams, "to_toml", disk_full)
    line = cli_refuses(capsys, ["params", "--out", tmp_path / "p.toml"], "p.toml")
    assert "No space left on device" in line


def test_cli_internal_error_traceback_only_with_verbose(tmp_path, capsys, monkeypatch):
    def broken(self, path=None):
        raise RuntimeError("something unexpected")

    monkeypatch.setattr(oc.RobotParams, "to_toml", broken)
    assert main(["params"]) == 1
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [
        "omnictrl params: internal error: RuntimeError: something unexpected (rerun with -v for the traceback)"
    ]
    assert main(["-v", "params"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "something unexpected" in err.splitlines()[-1]


@pytest.mark.parametrize(
    "args, field",
    [(["mpc", "--dt", "0"], "--dt"), (["cases", "--params", "{binary}"], "params file"), (["compare", "--T", "0"], "--T")],
    ids=["mpc dt 0", "cases binary params", "compare T 0"],
)
def test_cli_subprocess(args, field, paths):
    argv = [sys.executable, "-m", "omnictrl", *_argv(paths, "", args), "--out", str(paths["root"] / "sub")]
    out = subprocess.run(argv, capture_output=True, text=True, timeout=120, env=os.environ | {"MPLBACKEND": "Agg"})
    assert out.returncode == 2, out.stderr
    assert "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0], out.stderr


# ----------------------------------------------------------------------------- identification
_T5 = np.arange(5) * 0.01
LOG = oc.Log(_T5, np.full((5, 3), 0.1), np.outer(_T5, [1.0, 2.0, 3.0]))
IDENTIFICATION = [
    ("excitation T 0", lambda: oc.excitation(ROBOT, 0), "T = 0"),
    ("excitation kind", lambda: oc.excitation(ROBOT, 5.0, "chirp"), "kind = 'chirp'"),
    ("excitation area", lambda: oc.excitation(ROBOT, 5.0, area=(2.0, -1.0)), "area"),
    ("excitation margin", lambda: oc.excitation(ROBOT, 5.0, margin=1.5), "margin = 1.5"),
    ("identify estimate", lambda: oc.identify(ROBOT, LOG, ("mass",)), "estimate"),
    ("identify method", lambda: oc.identify(ROBOT, LOG, method="kalman"), "method = 'kalman'"),
    ("identify not a log", lambda: oc.identify(ROBOT, [1]), "logs[0]"),
    ("identify max_iter", lambda: oc.identify(ROBOT, LOG, options=oc.NLPOptions(max_iter=1.5)), "NLPOptions.max_iter = 1.5"),
    ("identify options", lambda: oc.identify(ROBOT, LOG, options={"max_iter": 5}), "options = "),
    ("identify options unused", lambda: oc.identify(ROBOT, LOG, options=oc.NLPOptions(compiled=True)), "NLPOptions.compiled = True: must be left unset for identify"),
    ("identify old and new", lambda: oc.identify(ROBOT, LOG, options=oc.NLPOptions(max_iter=3), max_iter=4), "max_iter = 4: must be left out when options sets max_iter"),
    ("plan extra unknown", lambda: oc.plan(ROBOT, oc.PlanProblem(start=[0, 0, 0], goal=[1, 0, 0], T=2.0, N=5),
                                          options=oc.NLPOptions(extra={"ipopt.bogus": 1})), "solver options = 'No such IPOPT option: bogus'"),
    ("plan extra type", lambda: oc.plan(ROBOT, oc.PlanProblem(start=[0, 0, 0], goal=[1, 0, 0], T=2.0, N=5),
                                       options=oc.NLPOptions(extra={"ipopt.max_iter": "x"})), "solver options = 'type mismatch'"),
    ("NLPOptions max_iter huge", lambda: oc.NLPOptions(max_iter=10**12), "NLPOptions.max_iter = 1000000000000: must be an integer >= 1 and <= 2147483647"),
    ("MPCOptions old and new", lambda: oc.MPCOptions(nlp_tol=1e-5, nlp=oc.NLPOptions(tol=1e-6)), "MPCOptions.nlp_tol = 1e-05: must be left out when nlp sets tol"),
    ("identify noise", lambda: oc.identify(ROBOT, LOG, noise="auto"), "noise = 'auto'"),
    ("identify milliseconds read as seconds", lambda: oc.identify(ROBOT, oc.Log(_T5 * 1000, LOG.tau, LOG.wheel_angles * 1000)),
     "sample period (s) = 10.0: must be at most 0.5 s"),
    ("log time nan", lambda: oc.Log([0.0, NAN, 0.02], np.zeros((3, 3)), np.zeros((3, 3))), "column t row 1"),
    ("log torque inf", lambda: oc.Log(_T5, np.where(np.eye(5, 3) > 0, INF, 0.0), np.zeros((5, 3))), "column tau[0] row 0"),
    ("log both angles and counts", lambda: oc.Log(_T5, np.zeros((5, 3)), np.zeros((5, 3)), counts=np.zeros((5, 3), int), counts_per_rev=100), "wheel_angles/counts"),
    ("log meta dt 0", lambda: oc.Log(_T5, LOG.tau, LOG.wheel_angles, meta={"dt": 0}), "meta['dt']"),
    ("log meta dt text", lambda: oc.Log(_T5, LOG.tau, LOG.wheel_angles, meta={"dt": "10ms"}), "meta['dt']"),
    ("identify torques x1e6", lambda: oc.identify(ROBOT, oc.Log(_T5, LOG.tau * 1e6, LOG.wheel_angles)), "column tau1 row 0 = 100000 N m"),
    ("identify wheel angle jump", lambda: oc.identify(ROBOT, oc.Log(_T5, LOG.tau, LOG.wheel_angles + np.where(_T5[:, None] > 0.015, 1e3, 0.0))),
     "column theta1 row 1"),
    ("identify time 10x, dt declared", lambda: oc.identify(ROBOT, oc.Log(_T5 * 10, LOG.tau, LOG.wheel_angles, meta={"dt": 0.01})),
     "sample period (s) = 0.1: must be the declared 0.01 s"),
]


@pytest.mark.parametrize("label, call, field", IDENTIFICATION, ids=ids(IDENTIFICATION))
def test_identification(label, call, field):
    refused(call, field)


# --------------------------------------------------------------------------- the shared checks
VALIDATION = [
    ("vector long message", lambda: validation.vector("v", np.full(1000, np.nan)), "v = <array of shape (1000,)>"),
    ("flag int", lambda: validation.flag("f", 1), "f = 1"),
    ("input_file folder", lambda: validation.input_file("file", tempfile.gettempdir()), "file"),
    ("output_file folder", lambda: validation.output_file("--out", tempfile.gettempdir()), "--out"),
]


@pytest.mark.parametrize("label, call, field", VALIDATION, ids=ids(VALIDATION))
def test_validation(label, call, field):
    refused(call, field)


def test_float32_reads_as_its_decimal():
    assert validation.positive("dt", np.float32(0.01)) == 0.01
    assert validation.real("x", np.array(np.float16(0.1))) == 0.1
    assert validation.real("x", np.float64(0.1)) == 0.1
