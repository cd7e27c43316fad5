"""What every node of a domain contributes to the constraint sets, from one kinematics pass per node.

The node function of a contact set evaluates, at (q, v, a, τ, λ), the inverse-dynamics residual, the velocity rows
of the held contacts and the placement and height of every contact. The constraint sets read those outputs here
instead of each running the kinematics again; so do the reference point of the position outputs (where the
stance contact stands, or last stood) and the outputs y(q_k) themselves.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from hybridopt.model.robot import Robot
from hybridopt.transcription.contacts import ContactModel
from hybridopt.transcription.variables import DomainVariables


@dataclass(frozen=True)
class DomainNodes:
    """The node function's outputs at every node of one domain (``dyn``, ``velocity``, ``positions``,
    ``rotations``, ``heights``), the reference point of its position outputs and the outputs at every node."""

    kinematics: list[dict[str, ca.SX]]
    reference_point: ca.SX
    outputs: list[ca.SX]


class NodeLayout:
    """Where each contact sits in the node function's stacked ``positions``, ``rotations`` and ``heights``."""

    def __init__(self, contact_models: dict[str, ContactModel]):
        self.contact_models = contact_models

    def index(self, name: str) -> int:
        return list(self.contact_models).index(name)

    def position(self, node: dict[str, ca.SX], name: str) -> ca.SX:
        ci = self.index(name)
        return node["positions"][3 * ci : 3 * ci + 3]

    def rotation(self, node: dict[str, ca.SX], name: str) -> ca.SX:
        ci = self.index(name)
        return ca.reshape(node["rotations"][9 * ci : 9 * ci + 9], 3, 3)

    def height_slice(self, name: str) -> slice:
        start = 0
        for c, m in self.contact_models.items():
            n = 4 if m.patch else 1
            if c == name:
                return slice(start, start + n)
            start += n
        raise KeyError(name)


def node_function(robot: Robot, contact_models: dict[str, ContactModel], contacts: tuple[str, ...]) -> ca.Function:
    """Everything one node of a domain with these held contacts needs, from a single kinematics pass."""
    sym = robot.symbolic
    q, v, a = ca.SX.sym("q", robot.nq), ca.SX.sym("v", robot.nv), ca.SX.sym("a", robot.nv)
    tau = ca.SX.sym("tau", robot.nu)
    models = [contact_models[c] for c in contacts]
    lam = ca.SX.sym("lam", sum(m.dim for m in models))
    kin = sym.kinematics(q, v, a)
    fext: dict[int, ca.SX] = {}
    offset = 0
    for m in models:
        joint, force = m.external_force(sym, kin, lam[offset : offset + m.dim])
        fext[joint] = fext.get(joint, ca.SX.zeros(6)) + force
        offset += m.dim
    dyn = sym.rnea(q, v, a, fext=fext, kin=kin) - ca.DM(robot.B) @ tau
    velocity = ca.vertcat(*[m.velocity(sym, kin) for m in models]) if models else ca.SX.zeros(0)
    positions = ca.vertcat(*[m.position(sym, kin) for m in contact_models.values()])
    rotations = ca.vertcat(*[ca.vec(sym.frame_placement(kin, m.frame).R) for m in contact_models.values()])
    heights = ca.vertcat(*[m.height(sym, kin) for m in contact_models.values()])
    return ca.Function(
        "node_" + "_".join(contacts or ("flight",)),
        [q, v, a, tau, lam],
        [dyn, velocity, positions, rotations, heights],
        ["q", "v", "a", "tau", "lam"],
        ["dyn", "velocity", "positions", "rotations", "heights"],
    )


def domain_kinematics(fn: ca.Function, dv: DomainVariables) -> list[dict[str, ca.SX]]:
    """The node function ``fn`` of the domain's contact set at each of its nodes."""
    d = dv.domain
    out = []
    for k in range(d.nodes):
        lam_k = ca.vertcat(*[dv.lam[c][:, k] for c in d.contacts]) if d.contacts else ca.SX.zeros(0)
        out.append(fn(q=dv.q[:, k], v=dv.v[:, k], a=dv.a[:, k], tau=dv.tau[:, k], lam=lam_k))
    return out


def reference_points(
    domains: list[DomainVariables], kinematics: list[list[dict[str, ca.SX]]], layout: NodeLayout, stance: str
) -> list[ca.SX]:
    """Per domain, the reference point of its position outputs: the stance contact at the domain's start, or in
    flight where it last stood. A domain that inherits it holds the very same expression as the one before."""
    points: list[ca.SX] = []
    p_ref: ca.SX | None = None
    for dv, nodes in zip(domains, kinematics, strict=True):
        if stance in dv.domain.contacts:
            p_ref = layout.position(nodes[0], stance)
        if p_ref is None:
            raise ValueError(f"domain {dv.domain.name!r}: the stance contact {stance!r} has not been in stance yet")
        points.append(p_ref)
    return points
