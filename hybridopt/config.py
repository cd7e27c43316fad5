"""The former home of the problem config, kept so existing imports work: see :mod:`hybridopt.problem` and
:mod:`hybridopt.library_problem`."""

from hybridopt.library_problem import library_header, problem_of
from hybridopt.problem import (
    ANGLES,
    AXES,
    COST_TERMS,
    OUTPUT_KINDS,
    ClearanceSpec,
    LateralSpacingSpec,
    OutputSpec,
    ProblemConfig,
    SelfCollisionSpec,
    SolveConfig,
    TouchdownSpec,
    check_against_robot,
    load_problem,
)

__all__ = [
    "ANGLES",
    "AXES",
    "COST_TERMS",
    "OUTPUT_KINDS",
    "ClearanceSpec",
    "LateralSpacingSpec",
    "OutputSpec",
    "ProblemConfig",
    "SelfCollisionSpec",
    "SolveConfig",
    "TouchdownSpec",
    "check_against_robot",
    "library_header",
    "load_problem",
    "problem_of",
]
