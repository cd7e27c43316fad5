"""The decision variables and parameters of a gait NLP, created in one place and handed out as typed handles.

Every other module (the constraint sets, costs, initial guesses, seeds, mesh changes, gait extraction) reaches a
block of the decision vector through its handle, ``tr.vars.domains[i].q`` or ``tr.vars.impacts[i].impulse[c]``,
never through a name it spells itself: the names below are the only spelling, so a renamed or added block cannot
leave a reader looking up a block that no longer exists.

The blocks are created in a fixed order, which is the layout of the decision vector: per domain the wrench of each
held contact, then q, v, a, τ, the duration and the curve coefficients α; then the step length; then, per impact,
the post-impact velocity and the impulse of each landing contact.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from hybridopt.hybrid import Domain, ResetKind
from hybridopt.model.robot import Robot
from hybridopt.problem import ProblemConfig
from hybridopt.transcription.contacts import ContactModel
from hybridopt.transcription.nlp_builder import NLPBuilder
from hybridopt.transcription.scaling import VariableScales


@dataclass(frozen=True)
class Variable:
    """One block of decision variables: its name in the NLP and its expression in physical units.

    Indexing reads the expression (``dv.q[:, k]`` is node k's configuration); ``NLPBuilder.value`` and
    ``NLPBuilder.set_initial`` take the handle itself."""

    name: str
    expr: ca.SX
    per_node: bool = False  # one column per node of its domain (what a change of mesh interpolates)
    configuration: bool = False  # columns on the configuration manifold (interpolated there)

    def __getitem__(self, index) -> ca.SX:
        return self.expr[index]

    @property
    def shape(self) -> tuple[int, int]:
        return self.expr.shape


@dataclass(frozen=True)
class DomainVariables:
    """The variables of one domain: per node q, v, a, τ and the wrench λ of every held contact; the duration T
    and the Bézier coefficients α (one row per output)."""

    index: int
    domain: Domain
    label: str
    q: Variable
    v: Variable
    a: Variable
    tau: Variable
    lam: dict[str, Variable]
    duration: Variable
    alpha: Variable

    def node_label(self, k: int | str) -> str:
        """The label of this domain's constraint rows at node ``k`` (or at a named place such as ``end``)."""
        return f"{self.label}[{k}]"


@dataclass(frozen=True)
class ImpactVariables:
    """The plastic impact that ends domain ``after_domain``: the velocity just after it and the impulse of each
    landing contact."""

    after_domain: int
    contacts: tuple[str, ...]
    v_plus: Variable
    impulse: dict[str, Variable]


@dataclass(frozen=True)
class GaitParameters:
    """The NLP's parameters: the speed (so one build serves a library), the homotopy θ of the virtual constraints
    and one offset per virtual-constraint row range (see ``constraints.outputs.VirtualConstraints``)."""

    speed: ca.SX
    homotopy: ca.SX

    @staticmethod
    def create(nlp: NLPBuilder) -> GaitParameters:
        # homotopy of the virtual constraints: row = residual − (1 − θ)·offset, θ = 1 the problem itself; with the
        # offsets set to a start's residuals, θ = 0 makes that start satisfy the curves, and raising θ pulls it onto
        # them in steps (see hybridopt.solve.continuation)
        return GaitParameters(nlp.parameter("speed"), nlp.parameter("homotopy", 1, default=1.0))

    @staticmethod
    def offset(nlp: NLPBuilder, group: str, label: str, size: int) -> tuple[str, ca.SX]:
        """The homotopy offset of the rows ``group`` at ``label``: its parameter name and symbol."""
        name = f"offset:{group}:{label}"
        return name, nlp.parameter(name, size, default=0.0)


@dataclass(frozen=True)
class GaitVariables:
    """Every decision variable of one half-gait NLP."""

    domains: list[DomainVariables]
    step_length: Variable
    impacts: dict[int, ImpactVariables]

    @staticmethod
    def create(
        nlp: NLPBuilder,
        robot: Robot,
        config: ProblemConfig,
        contact_models: dict[str, ContactModel],
        scales: VariableScales,
        virtual_constraints: bool,
    ) -> GaitVariables:
        """The variables in the layout of the decision vector; without ``virtual_constraints`` the curve
        coefficients are fixed at 0 (the same layout, so solutions transfer)."""
        system = config.system
        domains = [
            _domain_variables(nlp, robot, config, contact_models, scales, virtual_constraints, i, d)
            for i, d in enumerate(system.domains)
        ]
        step_length = Variable("step_length", nlp.variable("step_length", 1, 1, lb=0.0))
        impacts = {
            i: _impact_variables(nlp, robot, contact_models, scales, domains[i].label, i, t.reset.contacts)
            for i, t in enumerate(system.transitions)
            if t.reset.kind is ResetKind.IMPACT
        }
        return GaitVariables(domains, step_length, impacts)

    def every(self) -> list[Variable]:
        """Every block, in the layout of the decision vector."""
        out: list[Variable] = []
        for dv in self.domains:
            out += [*dv.lam.values(), dv.q, dv.v, dv.a, dv.tau, dv.duration, dv.alpha]
        out.append(self.step_length)
        for imp in self.impacts.values():
            out += [imp.v_plus, *imp.impulse.values()]
        return out


def _configuration_bounds(robot: Robot, config: ProblemConfig) -> tuple[np.ndarray, np.ndarray]:
    q_lo, q_hi = robot.q_lower.copy(), robot.q_upper.copy()
    for joint, (lo, hi) in config.joint_bounds.items():
        iq = robot.model.idx_qs[robot.model.getJointId(joint)]
        q_lo[iq], q_hi[iq] = lo, hi
    unbounded = (np.abs(q_lo) > 1e10) | (np.abs(q_hi) > 1e10)
    if robot.free_flyer:
        unbounded[:7] = True  # never bound quaternion components (w = 1 would sit on the bound)
    for j in robot.spec.root_joints:
        iq = robot.model.idx_qs[robot.model.getJointId(j)]
        unbounded[iq] = True
    q_lo[unbounded], q_hi[unbounded] = -np.inf, np.inf
    return q_lo, q_hi


def _unilateral(model: ContactModel) -> np.ndarray:
    """Lower bounds of a contact's wrench or impulse: the normal component pushes, the others are free."""
    lo = np.full(model.dim, -np.inf)
    lo[model.normal_index] = 0.0
    return lo


def _domain_variables(
    nlp: NLPBuilder,
    robot: Robot,
    config: ProblemConfig,
    contact_models: dict[str, ContactModel],
    scales: VariableScales,
    virtual_constraints: bool,
    i: int,
    domain: Domain,
) -> DomainVariables:
    n = domain.nodes
    label = f"{i}_{domain.name}"
    q_lo, q_hi = _configuration_bounds(robot, config)
    v_lim = np.full(robot.nv, np.inf)
    v_lim[robot.actuated_v_index] = robot.velocity_limit
    lam: dict[str, Variable] = {}
    for c in domain.contacts:
        model = contact_models[c]
        name = f"{label}.lambda[{c}]"
        expr = nlp.variable(name, model.dim, n, lb=_unilateral(model), scale=scales.force)
        lam[c] = Variable(name, expr, per_node=True)

    def node_block(key: str, rows: int, configuration: bool = False, **kw) -> Variable:
        name = f"{label}.{key}"
        return Variable(name, nlp.variable(name, rows, n, **kw), per_node=True, configuration=configuration)

    def block(key: str, rows: int, cols: int, **kw) -> Variable:
        name = f"{label}.{key}"
        return Variable(name, nlp.variable(name, rows, cols, **kw))

    q = node_block("q", robot.nq, configuration=True, lb=q_lo, ub=q_hi)
    v = node_block("v", robot.nv, lb=-v_lim, ub=v_lim)
    a = node_block("a", robot.nv, scale=scales.acceleration)
    tau = node_block("tau", robot.nu, lb=-robot.effort_limit, ub=robot.effort_limit, scale=scales.torque)
    duration = block("duration", 1, 1, lb=domain.duration[0], ub=domain.duration[1], scale=scales.duration)
    alpha = block(
        "alpha",
        len(config.outputs),
        config.bezier_degree + 1,
        lb=-np.inf if virtual_constraints else 0.0,
        ub=np.inf if virtual_constraints else 0.0,
    )
    return DomainVariables(i, domain, label, q, v, a, tau, lam, duration, alpha)


def _impact_variables(
    nlp: NLPBuilder,
    robot: Robot,
    contact_models: dict[str, ContactModel],
    scales: VariableScales,
    label: str,
    i: int,
    landing: tuple[str, ...],
) -> ImpactVariables:
    name = f"{label}.v_plus"
    v_plus = Variable(name, nlp.variable(name, robot.nv, 1))
    impulse: dict[str, Variable] = {}
    for c in landing:
        model = contact_models[c]
        name = f"{label}.impulse[{c}]"
        impulse[c] = Variable(name, nlp.variable(name, model.dim, 1, lb=_unilateral(model), scale=scales.impulse))
    return ImpactVariables(i, landing, v_plus, impulse)
