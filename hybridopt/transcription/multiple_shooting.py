"""Multiple-shooting transcription of a periodic hybrid gait.

Per domain and node: q, v, a, τ and the wrench λ of every held contact. Constraints, each a named group:

- ``dynamics``: RNEA(q, v, a) − Bτ − Σ J_cᵀλ_c = 0 at every node (inverse-dynamics form: no mass-matrix inverse);
- ``integration``: trapezoidal collocation or semi-implicit Euler between nodes (see :meth:`_integration`),
  h = T_d / intervals with the duration T_d a decision variable;
- ``hold[c]``: held contacts keep the placement they had at the domain's start;
- ``ground_clearance[c]``: free contacts above the ground (by ``ground_margin`` where they neither leave nor reach
  it);
- ``friction[c]``, ``center_of_pressure[c]``, ``torsional_friction[c]``; the normal force ≥ 0 is a bound;
- ``outputs`` / ``output_rates``: y(q_k) = B(α_d, s_k) at every node, ẏ = B'(α_d, 0)/T_d at the domain start
  only (rates elsewhere would over-constrain the collocated joints);
- ``touchdown_speed[c]``, ``touchdown_vertical_speed[c]``, ``touchdown_spin[c]`` (with a ``touchdown`` section):
  how the landing contact arrives at its guard node, every point of it (see :meth:`_touchdown_velocity`);
- ``self_collision[a/b]`` (with a ``self_collision`` section): the spheres covering links a and b keep a margin
  apart at every node (see :meth:`_self_collision`);
- ``guard[...]``, ``continuity``, ``impact``, ``impact_velocity``, ``periodicity``: the transitions, with the
  plastic impact M(v⁺ − v⁻) = J_cᵀΛ, J_c v⁺ = 0 through an impulse variable Λ, and x₀ = Mirror(Δ(x_N)) − L·eₓ;
- ``speed``: step length L = speed · Σ T_d, with the speed an NLP parameter so one build serves a library;
- ``period`` (only with a ``period`` other than free): Σ T_d, its bounds set per solve (:meth:`bounds`);
- parameters ``homotopy`` θ and one ``offset:…`` per virtual-constraint row range: the rows are
  residual − (1 − θ)·offset, so a cold start can walk from a motion off the curves onto them.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from hybridopt.bezier import bernstein_basis, bernstein_derivative_basis
from hybridopt.config import ProblemConfig
from hybridopt.errors import ConfigError
from hybridopt.hybrid import Domain, GuardKind, ResetKind
from hybridopt.model.robot import Robot
from hybridopt.model.symbolic import Reference
from hybridopt.model.symmetry import mirrored_name
from hybridopt.transcription.contacts import ContactModel
from hybridopt.transcription.costs import CostContext, add_domain_costs
from hybridopt.transcription.nlp_builder import NLPBuilder
from hybridopt.transcription.outputs import output_functions
from hybridopt.transcription.scaling import VariableScales


@dataclass
class DomainVariables:
    index: int
    domain: Domain
    Q: ca.SX
    V: ca.SX
    A: ca.SX
    TAU: ca.SX
    LAM: dict[str, ca.SX]
    T: ca.SX
    ALPHA: ca.SX

    def prefix(self) -> str:
        return f"{self.index}_{self.domain.name}"


@dataclass
class ImpactVariables:
    after_domain: int
    contacts: tuple[str, ...]
    V_PLUS: ca.SX
    IMPULSE: dict[str, ca.SX]


class GaitTranscription:
    """Builds the NLP of one half-gait problem. The robot and config are only read."""

    def __init__(self, robot: Robot, config: ProblemConfig, virtual_constraints: bool = True):
        """``virtual_constraints=False`` builds the same NLP (same variables, so solutions transfer) without the
        Bézier equalities (output bounds and lateral spacing stay): a much easier problem — a dynamically feasible
        periodic motion of the right shape — whose solution, with curves fitted to it, starts the full one (see
        ``initial_guess.relaxed_guess``); the curve coefficients are fixed at 0 there."""
        self.robot = robot
        self.config = config
        self.virtual_constraints = virtual_constraints
        self.system = config.system
        self.nlp = NLPBuilder()
        self.speed = self.nlp.parameter("speed")
        # homotopy of the virtual constraints: row = residual − (1 − θ)·offset, θ = 1 the problem itself; with the
        # offsets set to a start's residuals, θ = 0 makes that start satisfy the curves, and raising θ pulls it onto
        # them in steps (see hybridopt.solve.continuation)
        self.homotopy = self.nlp.parameter("homotopy", 1, default=1.0)
        self.scales = VariableScales.for_problem(config.variable_scaling, robot.mass, robot.effort_limit)
        self.homotopy_rows: list[tuple[str, int, int]] = []  # (offset parameter, first row, size)
        self.contact_models = {c.name: ContactModel(robot, c) for c in robot.contacts}
        self.n_out = len(config.outputs)
        self.degree = config.bezier_degree
        self.y_fn, self.ydot_fn = output_functions(robot, config.outputs)
        self.domains = [self._domain_variables(i, d) for i, d in enumerate(self.system.domains)]
        self.step_length = self.nlp.variable("step_length", 1, 1, lb=0.0)
        self.impacts: dict[int, ImpactVariables] = {}
        self._joint_q = [robot.model.idx_qs[robot.model.getJointId(j)] for j in robot.joint_names]
        self._posture = np.array([config.guess_pose.get(j, 0.0) for j in robot.joint_names])
        self._reference_points: list[ca.SX] = []
        self._build()

    # ------------------------------------------------------------------------------------------ variables
    def _domain_variables(self, i: int, domain: Domain) -> DomainVariables:
        robot, nlp = self.robot, self.nlp
        n = domain.nodes
        name = f"{i}_{domain.name}"
        q_lo, q_hi = robot.q_lower.copy(), robot.q_upper.copy()
        for joint, (lo, hi) in self.config.joint_bounds.items():
            iq = robot.model.idx_qs[robot.model.getJointId(joint)]
            q_lo[iq], q_hi[iq] = lo, hi
        unbounded = (np.abs(q_lo) > 1e10) | (np.abs(q_hi) > 1e10)
        if robot.free_flyer:
            unbounded[:7] = True  # never bound quaternion components (w = 1 would sit on the bound)
        for j in robot.spec.root_joints:
            iq = robot.model.idx_qs[robot.model.getJointId(j)]
            unbounded[iq] = True
        q_lo[unbounded], q_hi[unbounded] = -np.inf, np.inf
        v_lim = np.full(robot.nv, np.inf)
        v_lim[robot.actuated_v_index] = robot.velocity_limit
        lam: dict[str, ca.SX] = {}
        for c in domain.contacts:
            model = self.contact_models[c]
            lo = np.full(model.dim, -np.inf)
            lo[model.normal_index] = 0.0  # unilateral contact
            lam[c] = nlp.variable(f"{name}.lambda[{c}]", model.dim, n, lb=lo, scale=self.scales.force)
        return DomainVariables(
            index=i,
            domain=domain,
            Q=nlp.variable(f"{name}.q", robot.nq, n, lb=q_lo, ub=q_hi),
            V=nlp.variable(f"{name}.v", robot.nv, n, lb=-v_lim, ub=v_lim),
            A=nlp.variable(f"{name}.a", robot.nv, n, scale=self.scales.acceleration),
            TAU=nlp.variable(
                f"{name}.tau", robot.nu, n, lb=-robot.effort_limit, ub=robot.effort_limit, scale=self.scales.torque
            ),
            LAM=lam,
            T=nlp.variable(
                f"{name}.duration", 1, 1, lb=domain.duration[0], ub=domain.duration[1], scale=self.scales.duration
            ),
            ALPHA=nlp.variable(
                f"{name}.alpha",
                self.n_out,
                self.degree + 1,
                lb=-np.inf if self.virtual_constraints else 0.0,
                ub=np.inf if self.virtual_constraints else 0.0,
            ),
        )

    # -------------------------------------------------------------------------------------- node function
    def _node_function(self, contacts: tuple[str, ...]) -> ca.Function:
        """Everything one node of a domain with these held contacts needs, from a single kinematics pass."""
        robot, sym = self.robot, self.robot.symbolic
        q, v, a = ca.SX.sym("q", robot.nq), ca.SX.sym("v", robot.nv), ca.SX.sym("a", robot.nv)
        tau = ca.SX.sym("tau", robot.nu)
        models = [self.contact_models[c] for c in contacts]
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
        positions = ca.vertcat(*[m.position(sym, kin) for m in self.contact_models.values()])
        rotations = ca.vertcat(*[ca.vec(sym.frame_placement(kin, m.frame).R) for m in self.contact_models.values()])
        heights = ca.vertcat(*[m.height(sym, kin) for m in self.contact_models.values()])
        return ca.Function(
            "node_" + "_".join(contacts or ("flight",)),
            [q, v, a, tau, lam],
            [dyn, velocity, positions, rotations, heights],
            ["q", "v", "a", "tau", "lam"],
            ["dyn", "velocity", "positions", "rotations", "heights"],
        )

    def _contact_index(self, name: str) -> int:
        return list(self.contact_models).index(name)

    def _height_slice(self, name: str) -> slice:
        start = 0
        for c, m in self.contact_models.items():
            n = 4 if m.patch else 1
            if c == name:
                return slice(start, start + n)
            start += n
        raise KeyError(name)

    # -------------------------------------------------------------------------------------------- build
    def _build(self) -> None:
        nlp, robot, cfg = self.nlp, self.robot, self.config
        pyramid = cfg.friction_model == "pyramid"
        node_fns = {d.contacts: self._node_function(d.contacts) for d in self.system.domains}
        self.node_outputs: list[list[dict[str, ca.SX]]] = []
        stance = cfg.stance_contact
        p_ref_last: ca.SX | None = None
        basis_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        # outputs whose bound at the half-gait's last node repeats a bound at node 0 (through periodicity)
        implied_at_end = np.isin(np.arange(len(cfg.outputs)), list(self.periodic_bound_images()))
        for dv in self.domains:
            d, n = dv.domain, dv.domain.nodes
            fn = node_fns[d.contacts]
            label = dv.prefix()
            h = dv.T / d.intervals
            outs = []
            for k in range(n):
                lam_k = ca.vertcat(*[dv.LAM[c][:, k] for c in d.contacts]) if d.contacts else ca.SX.zeros(0)
                res = fn(q=dv.Q[:, k], v=dv.V[:, k], a=dv.A[:, k], tau=dv.TAU[:, k], lam=lam_k)
                outs.append(res)
                nlp.constrain("dynamics", f"{label}[{k}]", res["dyn"])
            self.node_outputs.append(outs)

            self._integration(dv, h, label)

            # held contacts: the contact frame keeps its node-0 placement at every later node. Node 0 itself is
            # implied by the transition into the domain, and so is J_c v = 0 there (impact, or continuity with a
            # domain that held the contact). Velocity rows at the later nodes are NOT imposed: with collocated
            # positions they over-determine the motion (for RABBIT: more equations than unknowns); J_c v_k then
            # stays at the level of the integration error, which verify reports.
            offset = 0
            for c in d.contacts:
                m = self.contact_models[c]
                ci = self._contact_index(c)
                p0 = outs[0]["positions"][3 * ci : 3 * ci + 3]
                R0 = ca.reshape(outs[0]["rotations"][9 * ci : 9 * ci + 9], 3, 3)
                for k in range(1, n - 1 if self._hold_closed_by_periodicity(dv, c) else n):
                    p = outs[k]["positions"][3 * ci : 3 * ci + 3]
                    R = ca.reshape(outs[k]["rotations"][9 * ci : 9 * ci + 9], 3, 3)
                    nlp.constrain(f"hold[{c}]", f"{label}[{k}]", m.hold_residual(p - p0, R0, R))
                for k in range(n):
                    for wc in m.wrench_constraints(dv.LAM[c][:, k], pyramid=pyramid):
                        nlp.constrain(f"{wc.kind}[{c}]", f"{label}[{k}]", wc.expr, lb=-np.inf, ub=0.0)
                offset += m.dim

            # free contacts stay above the ground (from node 1; the last node of a touchdown is the guard)
            touchdown = self.system.transitions[dv.index].guard
            for c in self.contact_models:
                if c in d.contacts:
                    continue
                sl = self._height_slice(c)
                last = (
                    n - 1
                    if touchdown is not None and touchdown.kind is GuardKind.TOUCHDOWN and touchdown.contact == c
                    else n
                )
                for k in range(1, last):
                    nlp.constrain(
                        f"ground_clearance[{c}]",
                        f"{label}[{k}]",
                        outs[k]["heights"][sl],
                        lb=cfg.ground_margin if k < n - 1 else 0.0,
                        ub=np.inf,
                    )

            # the reference point of position outputs: the stance contact, or its last location in flight
            if stance in d.contacts:
                ci = self._contact_index(stance)
                p_ref_last = outs[0]["positions"][3 * ci : 3 * ci + 3]
            if p_ref_last is None:
                raise ValueError(f"domain {d.name!r}: the stance contact {stance!r} has not been in stance yet")
            self._reference_points.append(p_ref_last)

            # virtual constraints
            if n not in basis_cache:
                s = np.linspace(0.0, 1.0, n)
                basis_cache[n] = (bernstein_basis(s, self.degree), bernstein_derivative_basis(s, self.degree))
            basis, dbasis = basis_cache[n]
            if self.n_out:
                # outputs of a held contact's frame are constant in this domain; collocating them would repeat
                # the hold constraint (a rank-deficient Jacobian), so their curve is pinned to the node-0 value
                held = np.array([self._output_is_held(o, d) for o in cfg.outputs])
                ys = [self.y_fn(dv.Q[:, k], p_ref_last) for k in range(n)]
                entered_continuously = dv.index > 0 and self._continuous_entry(dv.index, p_ref_last)
                last_domain = dv.index == len(self.domains) - 1
                for k in range(n):
                    # a held output is constant: bounding it at every node would repeat one active row n times
                    skip = held.copy() if k > 0 else np.zeros(len(held), bool)
                    if k == 0 and entered_continuously:
                        skip[:] = True
                    if k == n - 1 and last_domain:
                        skip |= implied_at_end
                    self._output_bounds(label, k, ys[k], skip=skip)
            if self.n_out:
                self._virtual_constraints(dv, label, ys, held, basis, dbasis, p_ref_last)
            self._lateral_spacing(label, outs, p_ref_last, d)

            self._costs(dv)

        self._transitions()
        if robot.free_flyer:
            # integrate (q ⊗ exp ω) and the mirror preserve the quaternion's norm, so nothing else fixes it: without
            # this row the optimizer may shrink the quaternion until the base rotation means nothing
            quat = self.domains[0].Q[3:7, 0]
            nlp.constrain("quaternion_norm", f"{self.domains[0].prefix()}[0]", ca.dot(quat, quat) - 1.0)
        if not any(t.guard is not None and t.guard.kind is GuardKind.TOUCHDOWN for t in self.system.transitions):
            # nothing lands, so nothing else says where the ground is (e.g. standing): put the contacts held at the
            # start on it, flat
            kin0 = robot.symbolic.kinematics(self.domains[0].Q[:, 0])
            for c in self.domains[0].domain.contacts:
                residual = self.contact_models[c].touchdown_residual(robot.symbolic, kin0)
                nlp.constrain(f"on_ground[{c}]", f"{self.domains[0].prefix()}[0]", residual)
        # translation gauge: the stance contact starts at x = 0
        ci = self._contact_index(stance)
        nlp.constrain("gauge", "x0", self.node_outputs[0][0]["positions"][3 * ci])
        if robot.free_flyer and not self.system.mirror:
            # the mirror's y ↦ −y pins a half-gait to the line y = 0; without it nothing depends on where a
            # free-floating robot's motion happens sideways: a direction of zero curvature that IPOPT regularizes
            # at every iteration (the G1 standing pose drifted 36 m along it)
            nlp.constrain("gauge", "y0", self.node_outputs[0][0]["positions"][3 * ci + 1])
        total = sum(dv.T for dv in self.domains)
        nlp.constrain("speed", "step", self.step_length - self.speed * total)
        self.period_row: int | None = None
        if cfg.period != "free":
            # the half-gait duration, pinned per solve through this row's bounds (:meth:`bounds`); between the
            # domains' bounds it is inactive, which is how the cold gait of a "constant" library solves
            self.period_row = nlp.n_constraints
            lo, hi = self.system.duration_range
            nlp.constrain("period", "half_gait", total, lb=lo, ub=hi)
        self._clearance()
        self._self_collision()

    def _self_collision(self) -> None:
        """``|c_i − c_j|² ≥ (r_i + r_j + margin)²`` for every sphere i of link a and j of link b of each pair in
        the problem's ``self_collision`` section, at every node: squared distances are smooth everywhere (no
        square root where two centres meet), and the spheres cover the links' meshes, so the meshes keep at least
        the margin apart. A node whose configuration another node's rows already bound is skipped: a domain's
        first node after the one before it (q is continuous through every reset), and the half-gait's last node
        when the pairs are their own mirror image (periodicity maps it onto node 0)."""
        spec = self.config.self_collision
        if not spec.active:
            return
        from hybridopt.model.collision import build_geometry_model
        from hybridopt.model.sphere_fit import LinkGeometryError, fit_spheres

        robot, sym = self.robot, self.robot.symbolic
        geometry = build_geometry_model(robot)
        spheres = {}
        for i, pair in enumerate(spec.pairs):
            for link in pair:
                if link not in spheres:
                    try:
                        spheres[link] = fit_spheres(robot, link, spec.spheres, geometry)
                    except LinkGeometryError as exc:
                        raise ConfigError(self.config.file, f"self_collision.pairs[{i}]", exc.args[0]) from None
        q = ca.SX.sym("q", robot.nq)
        # the distance between two links of one robot does not depend on where its base is: with a free-flyer
        # placed at the origin the rows depend on the joints alone, which keeps the base's seven coordinates out
        # of every row's Jacobian
        kin = sym.kinematics(ca.vertcat(ca.DM([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]), q[7:]) if robot.free_flyer else q)
        world = {
            link: [sym.frame_placement(kin, link).act_point(ca.DM(c)) for c in s.centers] for link, s in spheres.items()
        }
        rows = []
        for a, b in spec.pairs:
            gaps = [
                ca.sumsqr(ca_ - cb) - (ra + rb + spec.margin) ** 2
                for ca_, ra in zip(world[a], spheres[a].radii, strict=True)
                for cb, rb in zip(world[b], spheres[b].radii, strict=True)
            ]
            rows.append(ca.vertcat(*gaps))
        fn = ca.Function("self_collision", [q], rows)
        swap = robot.spec.symmetry.swap
        pairs = {tuple(sorted(p)) for p in spec.pairs}
        mirrored = {tuple(sorted(mirrored_name(n, swap) for n in p)) for p in spec.pairs}
        closed = pairs == mirrored if self.system.mirror else True
        last = len(self.domains) - 1
        for dv in self.domains:
            n = dv.domain.nodes
            first = 1 if dv.index > 0 else 0
            end = n - 1 if dv.index == last and closed else n
            for k in range(first, end):
                for (a, b), gap in zip(spec.pairs, fn.call([dv.Q[:, k]]), strict=True):
                    self.nlp.constrain(f"self_collision[{a}/{b}]", f"{dv.prefix()}[{k}]", gap, lb=0.0, ub=np.inf)

    def _virtual_constraints(self, dv, label, ys, held, basis, dbasis, p_ref) -> None:
        """y(q_k) = B(α, s_k) at every node and ẏ = B'(α, 0)/T at the domain start (not for the relaxed problem)."""
        if not self.virtual_constraints:
            return
        cfg, d, n = self.config, dv.domain, dv.domain.nodes
        # outputs the actuators cannot steer in this domain (in flight the COM: its decoupling-matrix rows are
        # zero; and, nearly, the base orientation) follow from the dynamics: imposing a curve on them at every node
        # repeats the dynamics (a near-singular Jacobian), so their curve is the least-squares fit to the motion
        # (normal equations), which the library stores like any other
        fitted = np.array([o.name in d.fitted_outputs for o in cfg.outputs]) & ~held
        imposed = np.flatnonzero(~held & ~fitted)
        rows: list[tuple[str, str, ca.SX]] = []
        for k in range(n):
            rows.append(("outputs", f"{label}[{k}]", ys[k][imposed] - dv.ALPHA[imposed, :] @ ca.DM(basis[k])))
        for i in np.flatnonzero(held):
            rows.append(("held_outputs", f"{label}[{cfg.outputs[i].name}]", dv.ALPHA[i, :].T - ys[0][i]))
        for i in np.flatnonzero(fitted):
            y_i = ca.vertcat(*[ys[k][i] for k in range(n)])
            normal = ca.DM(basis.T) @ (y_i - ca.DM(basis) @ dv.ALPHA[i, :].T)
            rows.append(("fitted_outputs", f"{label}[{cfg.outputs[i].name}]", normal))
        ydot = self.ydot_fn(dv.Q[:, 0], dv.V[:, 0], p_ref)
        rows.append(("output_rates", f"{label}[0]", ydot[imposed] * dv.T - dv.ALPHA[imposed, :] @ ca.DM(dbasis[0])))
        for group, row_label, expr in rows:
            name = f"offset:{group}:{row_label}"
            offset = self.nlp.parameter(name, expr.numel(), default=0.0)
            first = self.nlp.n_constraints
            self.nlp.constrain(group, row_label, expr - (1 - self.homotopy) * offset)
            self.homotopy_rows.append((name, first, expr.numel()))

    def _integration(self, dv: DomainVariables, h: ca.SX, label: str) -> None:
        """Collocation between consecutive nodes.

        trapezoidal: q_{k+1} = q_k ⊕ h(v_k + v_{k+1})/2, v_{k+1} = v_k + h(a_k + a_{k+1})/2 — second order, but with
        positions pinned at every node (holds, outputs) v and a may alternate from node to node.
        semi_implicit_euler: v_{k+1} = v_k + h a_k, q_{k+1} = q_k ⊕ h v_{k+1} — first order, no alternating mode,
        smooth contact forces; but in flight its error lets the optimizer create angular momentum, so flight
        domains should stay trapezoidal. A domain's ``integrator`` overrides the problem's.
        """
        Q, V, A = dv.Q, dv.V, dv.A
        euler = (dv.domain.integrator or self.config.integrator) == "semi_implicit_euler"
        if euler:  # a_N enters no integration step: tie it to a_{N-1} so the last node's forces are not arbitrary
            self.nlp.constrain("integration", f"{label}[end]", A[:, -1] - A[:, -2])
        for k in range(dv.domain.intervals):
            if euler:
                q_step, v_step = h * V[:, k + 1], h * A[:, k]
            else:
                q_step, v_step = h / 2 * (V[:, k] + V[:, k + 1]), h / 2 * (A[:, k] + A[:, k + 1])
            self.nlp.constrain(
                "integration", f"{label}[{k}]", Q[:, k + 1] - self.robot.symbolic.integrate(Q[:, k], q_step)
            )
            self.nlp.constrain("integration", f"{label}[{k}]", V[:, k + 1] - V[:, k] - v_step)

    def _hold_closed_by_periodicity(self, dv: DomainVariables, contact: str) -> bool:
        """True where the periodicity rows already say what the last node's hold of ``contact`` says: the
        contact is held through the whole cycle (a standing pose), and the cycle returns without relabelling or
        impact. Both rows at once are linearly dependent (for the G1 standing pose 12 of them), a singular KKT
        matrix on which IPOPT crawled: 728 iterations to "acceptable" instead of converging."""
        last = dv.index == len(self.domains) - 1
        reset = self.system.transitions[dv.index].reset.kind
        held_throughout = all(contact in d.domain.contacts for d in self.domains)
        return last and not self.system.mirror and reset is not ResetKind.IMPACT and held_throughout

    def _continuous_entry(self, index: int, p_ref: ca.SX) -> bool:
        """True where domain ``index`` starts where the one before it ended, with the same reference point (an
        identity reset such as a take-off): its first node's outputs are the previous domain's last ones, whose
        bounds already hold (at that node, or at a held output's node 0 and constant since). Bounding them again
        makes two identical rows: at the G1's lift-off node the pelvis roll bound was active on both sides, a pair
        of exactly dependent rows (``hybridopt diagnose``, 1.1 m/s)."""
        reset = self.system.transitions[index - 1].reset.kind
        return reset is ResetKind.IDENTITY and self._reference_points[index - 1] is p_ref

    def periodic_bound_images(self) -> dict[int, tuple[int, float]]:
        """Outputs j whose bound at the half-gait's last node is implied by a bound at node 0: j ↦ (i, sign) with
        y_i(q₀) = sign · y_j(q_end) and bound_i = sign · bound_j, so only node 0 carries it.

        Periodicity makes q₀ = Mirror(q_end) (shifted along x); an output that does not depend on the reference
        point (a joint, a frame's roll/pitch/yaw) then takes at node 0 the value ±(its mirror partner at the end),
        and where the two bounds are each other's image the row at the end repeats the row at node 0. At the G1's
        slow end the pelvis and foot yaw bounds were active at both ends: exactly dependent rows on which warm
        starts wandered. Partners and signs are found numerically, from the output map itself."""
        cfg, robot = self.config, self.robot
        bounded = [o.name in cfg.output_bounds for o in cfg.outputs]
        reset = self.system.transitions[-1].reset.kind
        if not any(bounded) or reset not in (ResetKind.IDENTITY, ResetKind.IMPACT):
            return {}
        rng = np.random.default_rng(0)
        samples = []
        for _ in range(3):
            q = robot.neutral()
            joints = slice(7, robot.nq) if robot.free_flyer else slice(0, robot.nq)
            q[joints] += rng.uniform(-0.2, 0.2, q[joints].shape)
            if robot.free_flyer:
                quat = np.array([*rng.uniform(-0.1, 0.1, 3), 1.0])
                q[3:7] = quat / np.linalg.norm(quat)
            q0 = robot.mirror_q(q) if self.system.mirror else q.copy()
            p_a, p_b = rng.normal(size=3), rng.normal(size=3)
            y_end = np.array(self.y_fn(q, p_a)).ravel()
            y_start, y_start_b = np.array(self.y_fn(q0, p_a)).ravel(), np.array(self.y_fn(q0, p_b)).ravel()
            samples.append((y_end, y_start, y_start_b))
        images: dict[int, tuple[int, float]] = {}
        for j, out in enumerate(cfg.outputs):  # the output bounded at the end
            if not bounded[j]:
                continue
            lo_j, hi_j = cfg.output_bounds[out.name]
            for i, partner in enumerate(cfg.outputs):  # its image at node 0
                if j in images or not bounded[i]:
                    continue
                for sign in (1.0, -1.0):
                    # y_i(q0) = sign * y_j(q_end) on every sample, and y_i free of the reference point
                    if not all(
                        abs(ys[i] - sign * ye[j]) < 1e-9 and abs(ys[i] - yb[i]) < 1e-12 for ye, ys, yb in samples
                    ):
                        continue
                    lo_i, hi_i = cfg.output_bounds[partner.name]
                    image = (lo_i, hi_i) if sign > 0 else (-hi_i, -lo_i)
                    if abs(image[0] - lo_j) < 1e-12 and abs(image[1] - hi_j) < 1e-12:
                        images[j] = (i, sign)
                        break
        return images

    def _output_is_held(self, out, domain: Domain) -> bool:
        held_frames = {self.contact_models[c].frame for c in domain.contacts}
        return out.kind in ("frame_position", "frame_rpy") and out.frame in held_frames

    def _output_bounds(self, label: str, k: int, y: ca.SX, skip: np.ndarray | None = None) -> None:
        for i, out in enumerate(self.config.outputs):
            if out.name in self.config.output_bounds and (skip is None or not skip[i]):
                lo, hi = self.config.output_bounds[out.name]
                self.nlp.constrain(f"output_bounds[{out.name}]", f"{label}[{k}]", y[i], lb=lo, ub=hi)

    def _lateral_spacing(self, label: str, outs, p_ref: ca.SX, domain: Domain) -> None:
        """The swing contact stays at least ``min`` to the side of the stance contact (no crossed feet)."""
        spec = self.config.lateral_spacing
        if spec is None or spec.contact in domain.contacts:
            return
        ci = self._contact_index(spec.contact)
        for k in range(1, len(outs)):
            gap = (p_ref[1] - outs[k]["positions"][3 * ci + 1]) * spec.side
            self.nlp.constrain(f"lateral_spacing[{spec.contact}]", f"{label}[{k}]", gap, lb=spec.min, ub=np.inf)

    def _costs(self, dv: DomainVariables) -> None:
        ctx = CostContext(self.robot.actuated_v_index, self._joint_q, self._posture)
        add_domain_costs(self.nlp, dv, self.config.costs, ctx)

    def _transitions(self) -> None:
        nlp, robot, sym = self.nlp, self.robot, self.robot.symbolic
        count = len(self.domains)
        for i, (dv, tr) in enumerate(zip(self.domains, self.system.transitions, strict=True)):
            label = dv.prefix()
            last_node = self.node_outputs[i][-1]
            q_end, v_end = dv.Q[:, -1], dv.V[:, -1]
            guard = tr.guard
            if guard is not None and guard.kind is GuardKind.TOUCHDOWN:
                m = self.contact_models[guard.contact]
                kin = sym.kinematics(q_end)
                nlp.constrain(f"guard[touchdown {guard.contact}]", label, m.touchdown_residual(sym, kin))
                self._touchdown_velocity(label, m, q_end, v_end)
            if guard is not None and guard.kind is GuardKind.LIFTOFF:
                m = self.contact_models[guard.contact]
                nlp.constrain(f"guard[liftoff {guard.contact}]", label, dv.LAM[guard.contact][m.normal_index, -1])
            v_next = v_end
            if tr.reset.kind is ResetKind.IMPACT:
                v_next = self._impact(i, dv, tr.reset.contacts, last_node)
            nxt = self.domains[(i + 1) % count]
            if i == count - 1:
                q_target = q_end
                if self.system.mirror:
                    q_target = _mirror(robot.mirror.q_perm, robot.mirror.q_sign, q_end)
                    v_next = _mirror(robot.mirror.v_perm, robot.mirror.v_sign, v_next)
                shift = np.zeros(robot.nq)
                shift[self.base_x_index] = 1.0
                q_target = q_target - self.step_length * ca.DM(shift)
                if robot.free_flyer:
                    # on the Lie group (nv rows): four quaternion rows would repeat the norm that integration
                    # preserves and the quaternion_norm row fixes — a rank-deficient Jacobian IPOPT crawls on
                    nlp.constrain("periodicity", "q", robot.symbolic.difference(q_target, nxt.Q[:, 0]))
                else:
                    nlp.constrain("periodicity", "q", nxt.Q[:, 0] - q_target)
                nlp.constrain("periodicity", "v", nxt.V[:, 0] - v_next)
            else:
                nlp.constrain("continuity", f"{label}.q", nxt.Q[:, 0] - q_end)
                nlp.constrain("continuity", f"{label}.v", nxt.V[:, 0] - v_next)

    def _touchdown_velocity(self, label: str, m: ContactModel, q: ca.SX, v_minus: ca.SX) -> None:
        """The problem's ``touchdown`` bounds on how the landing body arrives, just before its impact: every
        landing point's horizontal speed and vertical velocity (world frame), and the body's angular speed.
        Squared norms, so the rows stay smooth where a velocity passes through zero."""
        spec = self.config.touchdown
        if not spec.active:
            return
        points, angular = m.landing_velocities(self.robot.symbolic, self.robot.symbolic.kinematics(q, v_minus))
        if spec.max_horizontal_speed is not None:
            horizontal = ca.vertcat(*[p[0] ** 2 + p[1] ** 2 for p in points])
            self.nlp.constrain(
                f"touchdown_speed[{m.name}]", label, horizontal, lb=-np.inf, ub=spec.max_horizontal_speed**2
            )
        if spec.vertical_speed is not None:
            lo, hi = spec.vertical_speed
            vertical = ca.vertcat(*[p[2] for p in points])
            self.nlp.constrain(f"touchdown_vertical_speed[{m.name}]", label, vertical, lb=lo, ub=hi)
        if spec.max_angular_speed is not None:
            self.nlp.constrain(
                f"touchdown_spin[{m.name}]", label, ca.dot(angular, angular), lb=-np.inf, ub=spec.max_angular_speed**2
            )

    def _impact(self, i: int, dv: DomainVariables, landing: tuple[str, ...], last_node) -> ca.SX:
        """M(q)(v⁺ − v⁻) = Σ J_cᵀΛ_c and J_c v⁺ = 0 for the landing contacts; returns v⁺."""
        nlp, robot, sym = self.nlp, self.robot, self.robot.symbolic
        label = dv.prefix()
        q, v_minus = dv.Q[:, -1], dv.V[:, -1]
        v_plus = nlp.variable(f"{label}.v_plus", robot.nv, 1)
        impulses: dict[str, ca.SX] = {}
        kin_dv = sym.kinematics(q, ca.SX.zeros(robot.nv), v_plus - v_minus, gravity=False)
        kin_plus = sym.kinematics(q, v_plus)
        fext: dict[int, ca.SX] = {}
        for c in landing:
            m = self.contact_models[c]
            lo = np.full(m.dim, -np.inf)
            lo[m.normal_index] = 0.0
            impulses[c] = nlp.variable(f"{label}.impulse[{c}]", m.dim, 1, lb=lo, scale=self.scales.impulse)
            joint, force = m.external_force(sym, kin_dv, impulses[c])
            fext[joint] = fext.get(joint, ca.SX.zeros(6)) + force
            nlp.constrain("impact_velocity", f"{label}[{c}]", m.velocity(sym, kin_plus))
            for wc in m.wrench_constraints(impulses[c], pyramid=self.config.friction_model == "pyramid"):
                nlp.constrain(f"impulse_{wc.kind}[{c}]", label, wc.expr, lb=-np.inf, ub=0.0)
        weight = self.config.costs.get("impact_impulse", 0.0)
        if weight > 0:
            nlp.minimize("impact_impulse", weight * sum(ca.sumsqr(p) for p in impulses.values()))
        # rnea with v = 0 and no gravity is M·Δv − Σ JᵀΛ (armature included, as in pin.crba)
        nlp.constrain("impact", label, sym.rnea(q, ca.SX.zeros(robot.nv), v_plus - v_minus, fext=fext, kin=kin_dv))
        # contacts held before the impact but released by it must move away from the ground afterwards
        for c in dv.domain.contacts:
            if c not in landing:
                m = self.contact_models[c]
                vel = sym.frame_velocity(kin_plus, m.frame, Reference.LOCAL_WORLD_ALIGNED)
                nlp.constrain(f"release_velocity[{c}]", label, vel[2], lb=0.0, ub=np.inf)
        self.impacts[i] = ImpactVariables(i, landing, v_plus, impulses)
        return v_plus

    def _clearance(self) -> None:
        spec = self.config.clearance
        if spec is None:
            return
        swing_nodes = [
            (i, k)
            for i, dv in enumerate(self.domains)
            if spec.contact not in dv.domain.contacts
            for k in range(dv.domain.nodes)
        ]
        if not swing_nodes:
            raise ValueError(f"clearance: contact {spec.contact!r} is never swinging")
        i, k = swing_nodes[len(swing_nodes) // 2]
        sl = self._height_slice(spec.contact)
        self.nlp.constrain(
            f"swing_clearance[{spec.contact}]",
            f"{self.domains[i].prefix()}[{k}]",
            self.node_outputs[i][k]["heights"][sl],
            lb=spec.min_height,
            ub=np.inf,
        )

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
        return self._reference_points[i]

    def mirrored_contact(self, name: str) -> str:
        return mirrored_name(name, self.robot.spec.symmetry.swap)


def _mirror(perm: np.ndarray, sign: np.ndarray, x: ca.SX) -> ca.SX:
    return ca.vertcat(*[float(sign[i]) * x[int(perm[i])] for i in range(len(perm))])
