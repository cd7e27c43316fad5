"""The three kinds of constraint set: one applied to every domain, one to every transition, one to the whole gait.

A constraint set is a small object with a ``name`` and an ``add`` method that records its rows on the transcription's
NLP; the transcription runs them in the order they are registered, each inside ``NLPBuilder.constraint_set`` so
every row knows which set added it. The order of the sets is the order of the rows in g: changing it changes the
NLP IPOPT sees (not its solutions, but its path to them).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, Protocol

if TYPE_CHECKING:
    from hybridopt.transcription.multiple_shooting import GaitTranscription
    from hybridopt.transcription.nodes import DomainNodes
    from hybridopt.transcription.variables import DomainVariables


class DomainConstraintSet(Protocol):
    """Rows of one domain, from its variables and its nodes' kinematics."""

    name: ClassVar[str]

    def add(self, tr: GaitTranscription, dv: DomainVariables, nodes: DomainNodes) -> None: ...


class TransitionConstraintSet(Protocol):
    """Rows of the transition that ends domain ``i`` (the last one closes the half-gait)."""

    name: ClassVar[str]

    def add(self, tr: GaitTranscription, i: int) -> None: ...


class GaitConstraintSet(Protocol):
    """Rows of the half-gait as a whole."""

    name: ClassVar[str]

    def add(self, tr: GaitTranscription) -> None: ...


@dataclass(frozen=True)
class ConstraintSets:
    """The constraint sets of a transcription, in the order their rows enter g."""

    domain: tuple[DomainConstraintSet, ...]
    transition: tuple[TransitionConstraintSet, ...]
    gait: tuple[GaitConstraintSet, ...]

    @property
    def names(self) -> list[str]:
        return [s.name for s in (*self.domain, *self.transition, *self.gait)]
