"""Where the contacts are: held contacts stay put and push within their friction cone, free ones stay above the
ground, the swing foot stays beside the stance foot and clears the ground once per step."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from hybridopt.hybrid import GuardKind, ResetKind

if TYPE_CHECKING:
    from hybridopt.transcription.multiple_shooting import GaitTranscription
    from hybridopt.transcription.nodes import DomainNodes
    from hybridopt.transcription.variables import DomainVariables


class Contact:
    """Per held contact ``c``: ``hold[c]``, the contact frame keeps its node-0 placement at every later node; then
    its wrench's ``friction[c]``, ``center_of_pressure[c]`` and ``torsional_friction[c]`` at every node (the
    normal force ≥ 0 is a bound of λ).

    Node 0's placement is implied by the transition into the domain, and so is J_c v = 0 there (impact, or
    continuity with a domain that held the contact). Velocity rows at the later nodes are NOT imposed: with
    collocated positions they over-determine the motion (for RABBIT: more equations than unknowns); J_c v_k then
    stays at the level of the integration error, which verify reports."""

    name = "contact"

    def add(self, tr: GaitTranscription, dv: DomainVariables, nodes: DomainNodes) -> None:
        pyramid = tr.config.friction_model == "pyramid"
        kin, layout, n = nodes.kinematics, tr.layout, dv.domain.nodes
        for c in dv.domain.contacts:
            m = tr.contact_models[c]
            p0, R0 = layout.position(kin[0], c), layout.rotation(kin[0], c)
            for k in range(1, n - 1 if hold_closed_by_periodicity(tr, dv, c) else n):
                p, R = layout.position(kin[k], c), layout.rotation(kin[k], c)
                tr.nlp.constrain(f"hold[{c}]", dv.node_label(k), m.hold_residual(p - p0, R0, R))
            for k in range(n):
                for wc in m.wrench_constraints(dv.lam[c][:, k], pyramid=pyramid):
                    tr.nlp.constrain(f"{wc.kind}[{c}]", dv.node_label(k), wc.expr, lb=-np.inf, ub=0.0)


def hold_closed_by_periodicity(tr: GaitTranscription, dv: DomainVariables, contact: str) -> bool:
    """True where the periodicity rows already say what the last node's hold of ``contact`` says: the contact is
    held through the whole cycle (a standing pose), and the cycle returns without relabelling or impact. Both rows
    at once are linearly dependent, a singular KKT matrix on which IPOPT crawls to "acceptable" instead of
    converging."""
    last = dv.index == len(tr.domains) - 1
    reset = tr.system.transitions[dv.index].reset.kind
    held_throughout = all(contact in d.domain.contacts for d in tr.domains)
    return last and not tr.system.mirror and reset is not ResetKind.IMPACT and held_throughout


class GroundClearance:
    """``ground_clearance[c]``: every free contact stays above the ground from node 1 on, by ``ground_margin``
    where it neither leaves nor reaches the ground (the last node of a touchdown is the guard's)."""

    name = "ground_clearance"

    def add(self, tr: GaitTranscription, dv: DomainVariables, nodes: DomainNodes) -> None:
        n = dv.domain.nodes
        touchdown = tr.system.transitions[dv.index].guard
        for c in tr.contact_models:
            if c in dv.domain.contacts:
                continue
            sl = tr.layout.height_slice(c)
            lands = touchdown is not None and touchdown.kind is GuardKind.TOUCHDOWN and touchdown.contact == c
            for k in range(1, n - 1 if lands else n):
                tr.nlp.constrain(
                    f"ground_clearance[{c}]",
                    dv.node_label(k),
                    nodes.kinematics[k]["heights"][sl],
                    lb=tr.config.ground_margin if k < n - 1 else 0.0,
                    ub=np.inf,
                )


class LateralSpacing:
    """``lateral_spacing[c]``: the swing contact stays at least ``min`` to the side of the stance contact (no
    crossed feet)."""

    name = "lateral_spacing"

    def add(self, tr: GaitTranscription, dv: DomainVariables, nodes: DomainNodes) -> None:
        spec = tr.config.lateral_spacing
        if spec is None or spec.contact in dv.domain.contacts:
            return
        ci = tr.layout.index(spec.contact)
        p_ref = nodes.reference_point
        for k in range(1, len(nodes.kinematics)):
            gap = (p_ref[1] - nodes.kinematics[k]["positions"][3 * ci + 1]) * spec.side
            tr.nlp.constrain(f"lateral_spacing[{spec.contact}]", dv.node_label(k), gap, lb=spec.min, ub=np.inf)


class OnGround:
    """``on_ground[c]``: where nothing lands (e.g. standing), nothing else says where the ground is: the contacts
    held at the start are put on it, flat."""

    name = "on_ground"

    def add(self, tr: GaitTranscription) -> None:
        if any(t.guard is not None and t.guard.kind is GuardKind.TOUCHDOWN for t in tr.system.transitions):
            return
        sym, first = tr.robot.symbolic, tr.domains[0]
        kin0 = sym.kinematics(first.q[:, 0])
        for c in first.domain.contacts:
            tr.nlp.constrain(f"on_ground[{c}]", first.node_label(0), tr.contact_models[c].touchdown_residual(sym, kin0))


class SwingClearance:
    """``swing_clearance[c]`` (with a ``clearance`` section): the swing contact is at least ``min_height`` above
    the ground at the middle node of its swing."""

    name = "swing_clearance"

    def add(self, tr: GaitTranscription) -> None:
        spec = tr.config.clearance
        if spec is None:
            return
        swing_nodes = [
            (i, k)
            for i, dv in enumerate(tr.domains)
            if spec.contact not in dv.domain.contacts
            for k in range(dv.domain.nodes)
        ]
        if not swing_nodes:
            raise ValueError(f"clearance: contact {spec.contact!r} is never swinging")
        i, k = swing_nodes[len(swing_nodes) // 2]
        sl = tr.layout.height_slice(spec.contact)
        tr.nlp.constrain(
            f"swing_clearance[{spec.contact}]",
            tr.domains[i].node_label(k),
            tr.nodes[i].kinematics[k]["heights"][sl],
            lb=spec.min_height,
            ub=np.inf,
        )
