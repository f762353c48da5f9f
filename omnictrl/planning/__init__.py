"""Offline trajectory planning: what (problem), how (transcription), which solver (solve)."""

from .problem import DEFAULT_COPPER_LOSS, Objective, Obstacle, PlanProblem, Waypoint
from .solve import Planner, PlanResult, PlanStatus, Solver, SolverOptions, plan
from .transcription import DirectCollocation, MultipleShooting, Transcription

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
    "Waypoint",
    "plan",
]
