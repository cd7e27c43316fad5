"""The equations of motion: inverse dynamics at every node, collocation between nodes, the base quaternion's norm."""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca

if TYPE_CHECKING:
    from hybridopt.transcription.multiple_shooting import GaitTranscription
    from hybridopt.transcription.nodes import DomainNodes
    from hybridopt.transcription.variables import DomainVariables


class Dynamics:
    """``dynamics``: RNEA(q, v, a) − Bτ − Σ J_cᵀλ_c = 0 at every node. The inverse-dynamics form needs no
    mass-matrix inverse, so the rows stay sparse and cheap to differentiate."""

    name = "dynamics"

    def add(self, tr: GaitTranscription, dv: DomainVariables, nodes: DomainNodes) -> None:
        for k, node in enumerate(nodes.kinematics):
            tr.nlp.constrain("dynamics", dv.node_label(k), node["dyn"])


class Integration:
    """``integration``: collocation between consecutive nodes, with h = T_d / intervals and the duration T_d a
    decision variable.

    trapezoidal: q_{k+1} = q_k ⊕ h(v_k + v_{k+1})/2, v_{k+1} = v_k + h(a_k + a_{k+1})/2 — second order, but with
    positions pinned at every node (holds, outputs) v and a may alternate from node to node.
    semi_implicit_euler: v_{k+1} = v_k + h a_k, q_{k+1} = q_k ⊕ h v_{k+1} — first order, no alternating mode,
    smooth contact forces; but in flight its error lets the optimizer create angular momentum, so flight
    domains should stay trapezoidal. A domain's ``integrator`` overrides the problem's.
    """

    name = "integration"

    def add(self, tr: GaitTranscription, dv: DomainVariables, nodes: DomainNodes) -> None:
        Q, V, A = dv.q, dv.v, dv.a
        h = dv.duration.expr / dv.domain.intervals
        euler = (dv.domain.integrator or tr.config.integrator) == "semi_implicit_euler"
        if euler:  # a_N enters no integration step: tie it to a_{N-1} so the last node's forces are not arbitrary
            tr.nlp.constrain("integration", dv.node_label("end"), A[:, -1] - A[:, -2])
        for k in range(dv.domain.intervals):
            if euler:
                q_step, v_step = h * V[:, k + 1], h * A[:, k]
            else:
                q_step, v_step = h / 2 * (V[:, k] + V[:, k + 1]), h / 2 * (A[:, k] + A[:, k + 1])
            label = dv.node_label(k)
            tr.nlp.constrain("integration", label, Q[:, k + 1] - tr.robot.symbolic.integrate(Q[:, k], q_step))
            tr.nlp.constrain("integration", label, V[:, k + 1] - V[:, k] - v_step)


class QuaternionNorm:
    """``quaternion_norm``: the free-flyer's base quaternion has unit norm at the first node. Integration (q ⊗ exp ω)
    and the mirror preserve the norm, so nothing else fixes it: without this row the optimizer may shrink the
    quaternion until the base rotation means nothing."""

    name = "quaternion_norm"

    def add(self, tr: GaitTranscription) -> None:
        if not tr.robot.free_flyer:
            return
        first = tr.domains[0]
        quat = first.q[3:7, 0]
        tr.nlp.constrain("quaternion_norm", first.node_label(0), ca.dot(quat, quat) - 1.0)
