"""Guards and reset maps between domains.

A guard is the event that ends a domain (a swing contact reaching the ground, a stance contact's normal force
reaching zero); a reset maps the state across it: the identity at take-off, a plastic impact at touchdown. The
impact is transcribed with an impulse variable (see ``transcription``); :func:`plastic_impact_velocity` is its
closed form, used by tests and ``verify`` as an independent check.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
import pinocchio as pin


class GuardKind(Enum):
    TOUCHDOWN = "touchdown"  # the contact reaches the ground (height 0; a patch also lands flat)
    LIFTOFF = "liftoff"  # the contact's normal force reaches 0


class ResetKind(Enum):
    IDENTITY = "identity"
    IMPACT = "impact"  # plastic: the landing contacts stop instantly, velocities jump


@dataclass(frozen=True)
class Guard:
    kind: GuardKind
    contact: str


@dataclass(frozen=True)
class Reset:
    kind: ResetKind
    contacts: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.kind is ResetKind.IMPACT and not self.contacts:
            raise ValueError("an impact reset needs the contacts that land")
        if self.kind is ResetKind.IDENTITY and self.contacts:
            raise ValueError("an identity reset takes no contacts")


@dataclass(frozen=True)
class Transition:
    guard: Guard | None
    reset: Reset


def plastic_impact_velocity(model: pin.Model, q: np.ndarray, v_minus: np.ndarray, J: np.ndarray) -> np.ndarray:
    """v⁺ = (I − M⁻¹Jᵀ(J M⁻¹ Jᵀ)⁻¹J) v⁻: the velocity after a perfectly plastic impact of the constraint rows J."""
    data = model.createData()
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    Minv_Jt = np.linalg.solve(M, J.T)
    return v_minus - Minv_Jt @ np.linalg.solve(J @ Minv_Jt, J @ v_minus)
