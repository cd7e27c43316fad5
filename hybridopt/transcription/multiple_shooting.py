"""Multiple-shooting transcription of a periodic hybrid gait.

Per domain and node: q, v, a, τ and the wrench λ of every held contact (see :mod:`.variables`, the one place that
names them). The constraints are the named sets of :mod:`.constraints`, registered on the transcription and run in
order: per domain ``dynamics``, ``integration``, ``contact`` (hold, friction cone, centre of pressure),
``ground_clearance``, ``output_bounds``, ``virtual_constraints``, ``lateral_spacing``; per transition ``guard``,
``touchdown``, ``impact``, ``continuity`` / ``periodicity``; for the half-gait ``quaternion_norm``, ``on_ground``,
``gauge``, ``speed``, ``period``, ``swing_clearance``, ``self_collision``. Each row is recorded with its group
(e.g. ``friction[left_foot]``), its label (e.g. ``0_single_support[12]``) and the set that added it, which is what
failure reports and ``hybridopt diagnose`` print.

Parameters: ``speed`` (step length L = speed · Σ T_d, so one build serves a library), the homotopy θ and one
``offset:…`` per virtual-constraint row range: the rows are residual − (1 − θ)·offset, so a cold start can walk
from a motion off the curves onto them.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from hybridopt.model.robot import Robot
from hybridopt.model.symmetry import mirrored_name
from hybridopt.problem import ProblemConfig
from hybridopt.transcription.constraints import DEFAULT_CONSTRAINTS, ConstraintSets, periodic_bound_images
from hybridopt.transcription.contacts import ContactModel
from hybridopt.transcription.costs import CostContext, add_domain_costs
from hybridopt.transcription.nlp_builder import NLPBuilder
from hybridopt.transcription.nodes import DomainNodes, NodeLayout, domain_kinematics, node_function, reference_points
from hybridopt.transcription.outputs import output_functions
from hybridopt.transcription.scaling import VariableScales
from hybridopt.transcription.variables import DomainVariables, GaitParameters, GaitVariables, ImpactVariables


class GaitTranscription:
    """Builds the NLP of one half-gait problem. The robot and config are only read."""

    def __init__(
        self,
        robot: Robot,
        config: ProblemConfig,
        virtual_constraints: bool = True,
        constraints: ConstraintSets = DEFAULT_CONSTRAINTS,
    ):
        """``virtual_constraints=False`` builds the same NLP (same variables, so solutions transfer) without the
        Bézier equalities (output bounds and lateral spacing stay): a much easier problem — a dynamically feasible
        periodic motion of the right shape — whose solution, with curves fitted to it, starts the full one (see
        ``initial_guess.relaxed_guess``); the curve coefficients are fixed at 0 there. ``constraints`` are the
        constraint sets, in the order of their rows."""
        self.robot = robot
        self.config = config
        self.virtual_constraints = virtual_constraints
        self.constraints = constraints
        self.system = config.system
        self.nlp = NLPBuilder()
        self.params = GaitParameters.create(self.nlp)
        self.scales = VariableScales.for_problem(config.solve.variable_scaling, robot.mass, robot.effort_limit)
        self.homotopy_rows: list[tuple[str, int, int]] = []  # (offset parameter, first row, size)
        self.contact_models = {c.name: ContactModel(robot, c) for c in robot.contacts}
        self.layout = NodeLayout(self.contact_models)
        self.n_out = len(config.outputs)
        self.degree = config.bezier_degree
        self.y_fn, self.ydot_fn = output_functions(robot, config.outputs)
        self.vars = GaitVariables.create(self.nlp, robot, config, self.contact_models, self.scales, virtual_constraints)
        joint_q = [robot.model.idx_qs[robot.model.getJointId(j)] for j in robot.joint_names]
        posture = np.array([config.solve.guess_pose.get(j, 0.0) for j in robot.joint_names])
        self._cost_context = CostContext(robot.actuated_v_index, joint_q, posture)
        self.period_row: int | None = None
        self._build()

    @property
    def domains(self) -> list[DomainVariables]:
        return self.vars.domains

    @property
    def impacts(self) -> dict[int, ImpactVariables]:
        return self.vars.impacts

    def _build(self) -> None:
        """Every constraint set's rows, in the order of g: each domain's (and its costs), each transition's, the
        half-gait's. Each set records its rows under its own name."""
        self.nodes = self._domain_nodes()
        nlp, sets = self.nlp, self.constraints
        for dv, nodes in zip(self.domains, self.nodes, strict=True):
            for domain_set in sets.domain:
                with nlp.constraint_set(domain_set.name):
                    domain_set.add(self, dv, nodes)
            add_domain_costs(nlp, dv, self.config.costs, self._cost_context)
        for i in range(len(self.system.transitions)):
            for transition_set in sets.transition:
                with nlp.constraint_set(transition_set.name):
                    transition_set.add(self, i)
        for gait_set in sets.gait:
            with nlp.constraint_set(gait_set.name):
                gait_set.add(self)

    def _domain_nodes(self) -> list[DomainNodes]:
        """Every node's kinematics, each domain's reference point and the outputs at every node."""
        fns = {d.contacts: node_function(self.robot, self.contact_models, d.contacts) for d in self.system.domains}
        kinematics = [domain_kinematics(fns[dv.domain.contacts], dv) for dv in self.domains]
        points = reference_points(self.domains, kinematics, self.layout, self.config.stance_contact)
        out = []
        for dv, kin, p_ref in zip(self.domains, kinematics, points, strict=True):
            ys = [self.y_fn(dv.q[:, k], p_ref) for k in range(dv.domain.nodes)] if self.n_out else []
            out.append(DomainNodes(kin, p_ref, ys))
        return out

    def periodic_bound_images(self) -> dict[int, tuple[int, float]]:
        """Outputs whose bound at the half-gait's last node is implied by one at node 0 (see
        :func:`constraints.outputs.periodic_bound_images`)."""
        return periodic_bound_images(self)

    # ------------------------------------------------------------------------------------------ helpers
    @property
    def base_x_index(self) -> int:
        """Index in q of the forward base translation (what periodicity shifts by the step length)."""
        if self.robot.free_flyer:
            return 0
        model = self.robot.model
        for j in self.robot.spec.root_joints:
            jid = model.getJointId(j)
            if "PX" in model.joints[jid].shortname():
                return model.idx_qs[jid]
        raise ValueError(f"robot {self.robot.name!r}: no prismatic-x root joint to carry the step length")

    def bounds(self, base: dict[str, np.ndarray], period: float | None = None) -> dict[str, np.ndarray]:
        """``base`` (the NLP's bounds) with the half-gait duration fixed to ``period`` seconds (None: free)."""
        if period is None:
            return base
        if self.period_row is None:
            raise ValueError(f"{self.config.name}: a fixed period needs 'period' in the problem (it is 'free')")
        out = {k: v.copy() for k, v in base.items()}
        out["lbg"][self.period_row] = out["ubg"][self.period_row] = period
        return out

    def parameters(self, speed: float, homotopy: float = 1.0, offsets: dict[str, np.ndarray] | None = None):
        """The NLP's parameter vector p for a solve at ``speed`` (the full problem unless a homotopy is given)."""
        return self.nlp.parameter_vector(speed=speed, homotopy=homotopy, **(offsets or {}))

    def homotopy_offsets(self, x: np.ndarray, speed: float) -> dict[str, np.ndarray]:
        """The virtual-constraint residuals of ``x``: as offsets, they make x satisfy the curves at θ = 0."""
        problem = self.nlp.problem()
        g = np.array(ca.Function("g", [problem["x"], problem["p"]], [problem["g"]])(x, self.parameters(speed))).ravel()
        return {name: g[first : first + size] for name, first, size in self.homotopy_rows}

    def reference_point(self, i: int) -> ca.SX:
        return self.nodes[i].reference_point

    def mirrored_contact(self, name: str) -> str:
        return mirrored_name(name, self.robot.spec.symmetry.swap)
