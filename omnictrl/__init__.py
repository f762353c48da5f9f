"""omnictrl: modelling, trajectory optimisation and control of omnidirectional mobile robots.

Quick start::

    import omnictrl as oc
    robot = oc.OmniRobot(oc.RobotParams())
    case = oc.paper_case(1, robot)
    traj = oc.simulate(robot, case.x0, case.tau, T=case.T, dt=1e-3)
"""

from __future__ import annotations

from . import realtime  # noqa: F401  (omnictrl.realtime.run: the fixed-rate loop over an IO link)
from .cases import PaperCase, paper_case
from .closedloop import ClosedLoopResult, Disturbances, closed_loop
from .errors import ConfigError, OmniCtrlError, SolverFailed
from .estimation import EKF, MHE, Odometry
from .export import CController, export_c, load_c
from .identification import Excitation, Identification, Log, excitation, identify
from .integrators import Method
from .inverse import (
    FeasibilityReport,
    ReplayResult,
    check_feasibility,
    feedforward_torques,
    force_analysis,
    inverse_torques,
    replay_feedforward,
)
from .limits import LimitCheck, LimitReport, limit_report
from .model import OmniRobot
from .mpc import NMPC, ControlStep, MPCOptions, MPCWeights
from .params import Limits, RobotParams, Wheel, symmetric_layout
from .planning import (
    Objective,
    Obstacle,
    Planner,
    PlanProblem,
    PlanResult,
    PlanStatus,
    SolverOptions,
    Verification,
    VerifyOptions,
    Waypoint,
    plan,
    verify_plan,
)
from .plants import Plant, RigidPlant
from .references import (
    Circle,
    ConstantAcceleration,
    Hold,
    Lemniscate,
    Line,
    PointToPoint,
    Reference,
    RefSample,
    Spline,
    TimingLaw,
    TrajectoryReference,
)
from .sensors import Encoders, Gyro, Measurement, PoseFix, SensorSuite
from .simulate import simulate
from .trajectory import Trajectory
from .velocity_loop import FeedForward, PIGains, VelocityLoop

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "Circle",
    "ClosedLoopResult",
    "ConfigError",
    "ControlStep",
    "Disturbances",
    "MPCOptions",
    "MPCWeights",
    "NMPC",
    "closed_loop",
    "ConstantAcceleration",
    "FeasibilityReport",
    "Hold",
    "Lemniscate",
    "Line",
    "PointToPoint",
    "RefSample",
    "Reference",
    "Spline",
    "TimingLaw",
    "TrajectoryReference",
    "Objective",
    "Obstacle",
    "PlanProblem",
    "PlanResult",
    "PlanStatus",
    "Planner",
    "SolverOptions",
    "Waypoint",
    "plan",
    "Verification",
    "VerifyOptions",
    "verify_plan",
    "LimitCheck",
    "LimitReport",
    "limit_report",
    "ReplayResult",
    "replay_feedforward",
    "check_feasibility",
    "feedforward_torques",
    "inverse_torques",
    "Limits",
    "Method",
    "OmniCtrlError",
    "OmniRobot",
    "PaperCase",
    "RobotParams",
    "SolverFailed",
    "Trajectory",
    "FeedForward",
    "PIGains",
    "VelocityLoop",
    "CController",
    "export_c",
    "load_c",
    "Wheel",
    "force_analysis",
    "paper_case",
    "simulate",
    "Plant",
    "RigidPlant",
    "EKF",
    "MHE",
    "Encoders",
    "Odometry",
    "Gyro",
    "Measurement",
    "PoseFix",
    "SensorSuite",
    "symmetric_layout",
    "Excitation",
    "Identification",
    "Log",
    "excitation",
    "identify",
]
