"""The constraint sets of a gait NLP, one small named class per family (see :mod:`.base`).

:data:`DEFAULT_CONSTRAINTS` is the registry a transcription runs, in the order of the rows in g: per domain the
dynamics, collocation, contacts, ground clearance, output bounds, virtual constraints and lateral spacing; per
transition the guard, the touchdown bounds, the impact and continuity (periodicity after the last domain); then the
quaternion norm, ground, gauge, speed, period, swing clearance and self-collision rows of the whole half-gait.
"""

from hybridopt.transcription.constraints.base import (
    ConstraintSets,
    DomainConstraintSet,
    GaitConstraintSet,
    TransitionConstraintSet,
)
from hybridopt.transcription.constraints.contact import (
    Contact,
    GroundClearance,
    LateralSpacing,
    OnGround,
    SwingClearance,
)
from hybridopt.transcription.constraints.dynamics import Dynamics, Integration, QuaternionNorm
from hybridopt.transcription.constraints.gait import Gauge, Period, Speed
from hybridopt.transcription.constraints.outputs import OutputBounds, VirtualConstraints, periodic_bound_images
from hybridopt.transcription.constraints.self_collision import SelfCollision
from hybridopt.transcription.constraints.transitions import Continuity, Guard, Impact, Periodicity, Touchdown

DEFAULT_CONSTRAINTS = ConstraintSets(
    domain=(
        Dynamics(),
        Integration(),
        Contact(),
        GroundClearance(),
        OutputBounds(),
        VirtualConstraints(),
        LateralSpacing(),
    ),
    transition=(Guard(), Touchdown(), Impact(), Continuity(), Periodicity()),
    gait=(QuaternionNorm(), OnGround(), Gauge(), Speed(), Period(), SwingClearance(), SelfCollision()),
)

__all__ = [
    "DEFAULT_CONSTRAINTS",
    "ConstraintSets",
    "Contact",
    "Continuity",
    "DomainConstraintSet",
    "Dynamics",
    "GaitConstraintSet",
    "Gauge",
    "GroundClearance",
    "Guard",
    "Impact",
    "Integration",
    "LateralSpacing",
    "OnGround",
    "OutputBounds",
    "Period",
    "Periodicity",
    "QuaternionNorm",
    "SelfCollision",
    "Speed",
    "SwingClearance",
    "Touchdown",
    "TransitionConstraintSet",
    "VirtualConstraints",
    "periodic_bound_images",
]
