"""omnictrl: modelling, trajectory optimisation and control of omnidirectional mobile robots.

Quick start::

    import omnictrl as oc
    robot = oc.OmniRobot(oc.RobotParams())
    case = oc.paper_case(1, robot)
    traj = oc.simulate(robot, case.x0, case.tau, T=case.T, dt=1e-3)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .cases import PaperCase, paper_case
from .closedloop import ClosedLoopResult, Disturbances, closed_loop
from .drives import Motor
from .errors import ConfigError, OmniCtrlError, SolverFailed
from .estimation import EKF, MHE, Odometry
from .identification import Excitation, Identification, Log, MotorFit, excitation, identify, identify_motor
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
from .ocp import NLPOptions
from .params import Limits, RobotParams, Wheel, rectangular_layout, symmetric_layout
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
from .plants import Plant, RigidPlant, replay_through_motor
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

if TYPE_CHECKING:  # loaded on first use (see __getattr__): ctypes, sockets and compiled code
    from . import realtime as realtime
    from .export import CController, export_c, load_c

__version__ = "0.1.0"

#: Names whose modules load when first used, so that ``import omnictrl`` stays light:
#: name -> (module, attribute or None for the module itself).
_LAZY = {
    "realtime": ("omnictrl.realtime", None),  # omnictrl.realtime.run: the fixed-rate loop over an IO link
    "export": ("omnictrl.export", None),  # omnictrl.export.to_c and the rest of the C export
    "CController": ("omnictrl.export", "CController"),
    "export_c": ("omnictrl.export", "export_c"),
    "load_c": ("omnictrl.export", "load_c"),
}


def __getattr__(name: str):
    """Load a :data:`_LAZY` name on first use (PEP 562)."""
    if name not in _LAZY:
        raise AttributeError(f"module 'omnictrl' has no attribute {name!r}")
    import importlib

    module, attribute = _LAZY[name]
    value = importlib.import_module(module)
    if attribute is not None:
        value = getattr(value, attribute)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "__version__",
    "Circle",
    "ClosedLoopResult",
    "ConfigError",
    "ControlStep",
    "Disturbances",
    "MPCOptions",
    "NLPOptions",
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
    "Motor",
    "replay_through_motor",
    "rectangular_layout",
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
    "identify_motor",
    "MotorFit",
]
