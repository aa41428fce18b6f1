"""Optimisers sharing one ask/tell contract: ACO_R (the paper's) and PSO (baseline)."""

from planner.optim.acor import ACOR
from planner.optim.acor_plus import ACORPlus
from planner.optim.base import Algorithm, OptimizeResult, Problem, minimize
from planner.optim.factory import NAMES, OptimizerName, acor_budget, build_algorithm
from planner.optim.pso import PSO
from planner.optim.termination import MaxEvaluations, MaxIterations, TerminateIfAny, Termination

__all__ = [
    "ACOR",
    "ACORPlus",
    "NAMES",
    "PSO",
    "Algorithm",
    "MaxEvaluations",
    "MaxIterations",
    "OptimizeResult",
    "OptimizerName",
    "Problem",
    "Termination",
    "TerminateIfAny",
    "acor_budget",
    "build_algorithm",
    "minimize",
]
