"""The hybrid system of a gait: domains with contact sets, guards and reset maps, in a fixed periodic sequence."""

from hybridopt.hybrid.domain import Domain
from hybridopt.hybrid.system import HybridSystem
from hybridopt.hybrid.transitions import Guard, GuardKind, Reset, ResetKind, Transition, plastic_impact_velocity

__all__ = [
    "Domain",
    "Guard",
    "GuardKind",
    "HybridSystem",
    "Reset",
    "ResetKind",
    "Transition",
    "plastic_impact_velocity",
]
