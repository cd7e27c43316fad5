"""The transitions between domains: the guard that ends a domain, how a landing contact arrives, the plastic
impact, and the continuity of the state into the next domain (periodicity after the last one)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from hybridopt.hybrid import GuardKind
from hybridopt.model.symbolic import Reference

if TYPE_CHECKING:
    from hybridopt.transcription.multiple_shooting import GaitTranscription


class Guard:
    """``guard[touchdown c]``: the landing contact reaches the ground at the domain's last node (a sole lands flat);
    ``guard[liftoff c]``: the lifting contact's normal force is zero there."""

    name = "guard"

    def add(self, tr: GaitTranscription, i: int) -> None:
        dv, guard = tr.domains[i], tr.system.transitions[i].guard
        if guard is None:
            return
        m, sym = tr.contact_models[guard.contact], tr.robot.symbolic
        if guard.kind is GuardKind.TOUCHDOWN:
            kin = sym.kinematics(dv.q[:, -1])
            tr.nlp.constrain(f"guard[touchdown {guard.contact}]", dv.label, m.touchdown_residual(sym, kin))
        if guard.kind is GuardKind.LIFTOFF:
            tr.nlp.constrain(f"guard[liftoff {guard.contact}]", dv.label, dv.lam[guard.contact][m.normal_index, -1])


class Touchdown:
    """``touchdown_speed[c]``, ``touchdown_vertical_speed[c]``, ``touchdown_spin[c]`` (with a ``touchdown``
    section): how the landing body arrives, just before its impact: every landing point's horizontal speed and
    vertical velocity (world frame), and the body's angular speed. Squared norms, so the rows stay smooth where a
    velocity passes through zero."""

    name = "touchdown"

    def add(self, tr: GaitTranscription, i: int) -> None:
        dv, guard, spec = tr.domains[i], tr.system.transitions[i].guard, tr.config.touchdown
        if guard is None or guard.kind is not GuardKind.TOUCHDOWN or not spec.active:
            return
        m, sym, label = tr.contact_models[guard.contact], tr.robot.symbolic, dv.label
        points, angular = m.landing_velocities(sym, sym.kinematics(dv.q[:, -1], dv.v[:, -1]))
        if spec.max_horizontal_speed is not None:
            horizontal = ca.vertcat(*[p[0] ** 2 + p[1] ** 2 for p in points])
            tr.nlp.constrain(
                f"touchdown_speed[{m.name}]", label, horizontal, lb=-np.inf, ub=spec.max_horizontal_speed**2
            )
        if spec.vertical_speed is not None:
            lo, hi = spec.vertical_speed
            vertical = ca.vertcat(*[p[2] for p in points])
            tr.nlp.constrain(f"touchdown_vertical_speed[{m.name}]", label, vertical, lb=lo, ub=hi)
        if spec.max_angular_speed is not None:
            tr.nlp.constrain(
                f"touchdown_spin[{m.name}]", label, ca.dot(angular, angular), lb=-np.inf, ub=spec.max_angular_speed**2
            )


class Impact:
    """The plastic impact of an ``impact`` reset: ``impact_velocity[c]``, J_c v⁺ = 0 for each landing contact, and
    its impulse within the cone (``impulse_friction[c]``, …); ``impact``, M(q)(v⁺ − v⁻) = Σ J_cᵀΛ_c; and
    ``release_velocity[c]``: contacts held before the impact but released by it move away from the ground after
    it. Adds the ``impact_impulse`` cost where the problem weighs it."""

    name = "impact"

    def add(self, tr: GaitTranscription, i: int) -> None:
        if i not in tr.vars.impacts:
            return
        nlp, robot, sym = tr.nlp, tr.robot, tr.robot.symbolic
        dv, imp = tr.domains[i], tr.vars.impacts[i]
        label = dv.label
        q, v_minus, v_plus = dv.q[:, -1], dv.v[:, -1], imp.v_plus.expr
        impulses = {c: imp.impulse[c].expr for c in imp.contacts}
        kin_dv = sym.kinematics(q, ca.SX.zeros(robot.nv), v_plus - v_minus, gravity=False)
        kin_plus = sym.kinematics(q, v_plus)
        fext: dict[int, ca.SX] = {}
        for c in imp.contacts:
            m = tr.contact_models[c]
            joint, force = m.external_force(sym, kin_dv, impulses[c])
            fext[joint] = fext.get(joint, ca.SX.zeros(6)) + force
            nlp.constrain("impact_velocity", f"{label}[{c}]", m.velocity(sym, kin_plus))
            for wc in m.wrench_constraints(impulses[c], pyramid=tr.config.friction_model == "pyramid"):
                nlp.constrain(f"impulse_{wc.kind}[{c}]", label, wc.expr, lb=-np.inf, ub=0.0)
        weight = tr.config.costs.get("impact_impulse", 0.0)
        if weight > 0:
            nlp.minimize("impact_impulse", weight * sum(ca.sumsqr(p) for p in impulses.values()))
        # rnea with v = 0 and no gravity is M·Δv − Σ JᵀΛ (armature included, as in pin.crba)
        nlp.constrain("impact", label, sym.rnea(q, ca.SX.zeros(robot.nv), v_plus - v_minus, fext=fext, kin=kin_dv))
        for c in dv.domain.contacts:
            if c not in imp.contacts:
                m = tr.contact_models[c]
                vel = sym.frame_velocity(kin_plus, m.frame, Reference.LOCAL_WORLD_ALIGNED)
                nlp.constrain(f"release_velocity[{c}]", label, vel[2], lb=0.0, ub=np.inf)


def velocity_after(tr: GaitTranscription, i: int) -> ca.SX:
    """The velocity the transition after domain ``i`` hands on: v⁺ of its impact, else the last node's."""
    imp = tr.vars.impacts.get(i)
    return imp.v_plus.expr if imp is not None else tr.domains[i].v[:, -1]


class Continuity:
    """``continuity``: the next domain starts in the state this one ended in (after its impact)."""

    name = "continuity"

    def add(self, tr: GaitTranscription, i: int) -> None:
        if i == len(tr.domains) - 1:
            return
        dv, nxt = tr.domains[i], tr.domains[i + 1]
        tr.nlp.constrain("continuity", dv.q.name, nxt.q[:, 0] - dv.q[:, -1])
        tr.nlp.constrain("continuity", dv.v.name, nxt.v[:, 0] - velocity_after(tr, i))


class Periodicity:
    """``periodicity``: the half-gait closes, x₀ = Mirror(Δ(x_N)) − L·eₓ with the step length L (without the
    mirror for a gait that repeats itself)."""

    name = "periodicity"

    def add(self, tr: GaitTranscription, i: int) -> None:
        if i != len(tr.domains) - 1:
            return
        nlp, robot = tr.nlp, tr.robot
        first, q_end, v_next = tr.domains[0], tr.domains[i].q[:, -1], velocity_after(tr, i)
        q_target = q_end
        if tr.system.mirror:
            q_target = _mirror(robot.mirror.q_perm, robot.mirror.q_sign, q_end)
            v_next = _mirror(robot.mirror.v_perm, robot.mirror.v_sign, v_next)
        shift = np.zeros(robot.nq)
        shift[tr.base_x_index] = 1.0
        q_target = q_target - tr.vars.step_length.expr * ca.DM(shift)
        if robot.free_flyer:
            # on the Lie group (nv rows): four quaternion rows would repeat the norm that integration preserves and
            # the quaternion_norm row fixes — a rank-deficient Jacobian IPOPT crawls on
            nlp.constrain("periodicity", "q", robot.symbolic.difference(q_target, first.q[:, 0]))
        else:
            nlp.constrain("periodicity", "q", first.q[:, 0] - q_target)
        nlp.constrain("periodicity", "v", first.v[:, 0] - v_next)


def _mirror(perm: np.ndarray, sign: np.ndarray, x: ca.SX) -> ca.SX:
    return ca.vertcat(*[float(sign[i]) * x[int(perm[i])] for i in range(len(perm))])
