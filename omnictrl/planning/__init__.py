"""Offline trajectory planning: what (problem), how (transcription), which solver (solve)."""

from .problem import DEFAULT_COPPER_LOSS, Objective, Obstacle, PlanProblem, Waypoint
from .solve import Planner, PlanResult, PlanStatus, Solver, SolverOptions, plan
from .transcription import DirectCollocation, MultipleShooting, Transcription
from .verify import Verification, VerifyOptions, verify_plan

__all__ = [
    "DEFAULT_COPPER_LOSS",
    "DirectCollocation",
    "MultipleShooting",
    "Objective",
    "Obstacle",
    "PlanProblem",
    "PlanResult",
    "PlanStatus",
    "Planner",
    "Solver",
    "SolverOptions",
    "Transcription",
    "Verification",
    "VerifyOptions",
    "Waypoint",
    "plan",
    "verify_plan",
]
