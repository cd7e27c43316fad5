"""Gait problems: what a gait is (:class:`ProblemConfig`) and how it is found (:class:`SolveConfig`), loaded and
validated from a problem file (:func:`load_problem`)."""

from hybridopt.problem.choices import (
    ColdStart,
    Continuation,
    FrictionModel,
    Integrator,
    Period,
    StanceSide,
    VariableScaling,
    WarmStart,
)
from hybridopt.problem.config import ProblemConfig, SolveConfig
from hybridopt.problem.load import load_problem
from hybridopt.problem.outputs import ANGLES, AXES, OUTPUT_KINDS, OutputSpec
from hybridopt.problem.robot_checks import check_against_robot
from hybridopt.problem.specs import COST_TERMS, ClearanceSpec, LateralSpacingSpec, SelfCollisionSpec, TouchdownSpec

__all__ = [
    "ANGLES",
    "AXES",
    "COST_TERMS",
    "OUTPUT_KINDS",
    "ClearanceSpec",
    "ColdStart",
    "Continuation",
    "FrictionModel",
    "Integrator",
    "LateralSpacingSpec",
    "OutputSpec",
    "Period",
    "ProblemConfig",
    "SelfCollisionSpec",
    "SolveConfig",
    "StanceSide",
    "TouchdownSpec",
    "VariableScaling",
    "WarmStart",
    "check_against_robot",
    "load_problem",
]
