"""Named cost terms: each is ∫ (a squared per-node quantity) dt over a domain, by the trapezoid rule.

A term is a small function of (domain variables, node, context) so adding one means adding one entry to
:data:`INTEGRANDS` (and its name to ``hybridopt.problem.COST_TERMS``). Terms of a transition rather than a domain
(:data:`TRANSITION_TERMS`) are added where the transition is built.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from hybridopt.transcription.nlp_builder import NLPBuilder

if TYPE_CHECKING:
    from hybridopt.transcription.variables import DomainVariables


@dataclass(frozen=True)
class CostContext:
    actuated_v_index: np.ndarray
    joint_q_index: list[int]
    posture: np.ndarray  # joint angles of guess.pose, in the order of joint_q_index


def _torque(dv: DomainVariables, k: int, ctx: CostContext) -> ca.SX:
    return ca.sumsqr(dv.tau[:, k])


def _joint_velocity(dv: DomainVariables, k: int, ctx: CostContext) -> ca.SX:
    return ca.sumsqr(dv.v[ctx.actuated_v_index, k])


def _joint_acceleration(dv: DomainVariables, k: int, ctx: CostContext) -> ca.SX:
    return ca.sumsqr(dv.a[ctx.actuated_v_index, k])


def _contact_force(dv: DomainVariables, k: int, ctx: CostContext) -> ca.SX:
    return sum((ca.sumsqr(dv.lam[c][:, k]) for c in dv.domain.contacts), ca.SX(0))


def _posture(dv: DomainVariables, k: int, ctx: CostContext) -> ca.SX:
    """Distance of the joints from guess.pose: makes a static optimum unique, regularizes near-free joints."""
    return ca.sumsqr(dv.q[ctx.joint_q_index, k] - ca.DM(ctx.posture))


def _acceleration_smoothness(dv: DomainVariables, k: int, ctx: CostContext) -> ca.SX:
    """Trapezoidal collocation fixes a_k + a_{k+1} only, so an alternating a (and, in stance, an alternating
    contact force) would cost nothing: penalize consecutive differences."""
    return ca.sumsqr(dv.a[:, min(k + 1, dv.domain.nodes - 1)] - dv.a[:, k])


INTEGRANDS: dict[str, Callable[[DomainVariables, int, CostContext], ca.SX]] = {
    "torque": _torque,
    "joint_velocity": _joint_velocity,
    "joint_acceleration": _joint_acceleration,
    "contact_force": _contact_force,
    "posture": _posture,
    "acceleration_smoothness": _acceleration_smoothness,
}


# Σ‖Λ‖² over the impulses of every impact (N² s²): a plastic impact is free of torque, so without a price on it an
# optimizer may let the landing impulse do the work of the stance leg (reverse the COM's vertical velocity)
TRANSITION_TERMS = ("impact_impulse",)


def trapezoid_weights(intervals: int) -> np.ndarray:
    w = np.ones(intervals + 1)
    w[0] = w[-1] = 0.5
    return w


def add_domain_costs(nlp: NLPBuilder, dv: DomainVariables, weights: dict[str, float], ctx: CostContext) -> None:
    d = dv.domain
    w = trapezoid_weights(d.intervals)
    h = dv.duration.expr / d.intervals
    for name, weight in weights.items():
        if weight == 0 or name in TRANSITION_TERMS:
            continue
        integrand = INTEGRANDS[name]
        total = sum(float(w[k]) * integrand(dv, k, ctx) for k in range(d.nodes))
        nlp.minimize(name, weight * h * total)
