"""Offline trajectory planning: what (problem), how (transcription), which solver (solve,
with its options, initial guesses and result)."""

from .options import PLAN_NLP, Solver, SolverOptions
from .problem import DEFAULT_COPPER_LOSS, Objective, Obstacle, PlanProblem, Waypoint
from .result import PlanResult, PlanStatus
from .solve import Planner, plan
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
    "PLAN_NLP",
    "Transcription",
    "Verification",
    "VerifyOptions",
    "Waypoint",
    "plan",
    "verify_plan",
]
