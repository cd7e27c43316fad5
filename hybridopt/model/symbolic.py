"""CasADi SX rigid-body algorithms built from a ``pin.Model``.

The PyPI ``pin`` wheel ships no ``pinocchio.casadi``, so the optimizer needs its own symbolic dynamics. This module
implements the few algorithms the transcription uses -- RNEA with external wrenches, frame kinematics, CoM, and the
Lie-group ``integrate``/``difference`` -- for trees of free-flyer, revolute and prismatic joints, in Pinocchio's
conventions, so that ``tests/hybridopt/model/test_symbolic.py`` can hold every function against Pinocchio's numeric
algorithms.

Kinematic quantities are computed once per (q, v, a) by :meth:`SymbolicDynamics.kinematics`; frame queries then
reuse them, which keeps the expanded graphs of a node small.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import casadi as ca
import numpy as np
import pinocchio as pin

from hybridopt.model import spatial as sp


class Reference(Enum):
    """Frame in which a frame velocity/acceleration is expressed (Pinocchio's ReferenceFrame)."""

    LOCAL = "local"
    LOCAL_WORLD_ALIGNED = "local_world_aligned"


class JointKind(Enum):
    FREE_FLYER = "free_flyer"
    REVOLUTE = "revolute"
    PRISMATIC = "prismatic"


@dataclass(frozen=True)
class JointInfo:
    kind: JointKind
    parent: int
    idx_q: int
    idx_v: int
    axis: np.ndarray  # unit axis in the joint frame (unused for the free-flyer)
    placement: sp.Transform  # jointPlacement: joint frame in the parent joint frame at q = neutral
    inertia: sp.Inertia


def _joint_kind_and_axis(model: pin.Model, data: pin.Data, j: int) -> tuple[JointKind, np.ndarray]:
    """Classify a joint by its motion subspace, so RX/RY/RZ and unaligned joints share one code path."""
    joint = model.joints[j]
    name = model.names[j]
    short = joint.shortname()
    if short == "JointModelFreeFlyer":
        return JointKind.FREE_FLYER, np.zeros(3)
    if joint.nq != 1 or joint.nv != 1 or not any(tag in short for tag in ("R", "P")):
        raise NotImplementedError(f"joint {name!r} of type {short} is not supported by the symbolic model")
    if "Mimic" in short or "Composite" in short or "Universal" in short or "Helical" in short:
        raise NotImplementedError(f"joint {name!r} of type {short} is not supported by the symbolic model")
    S = np.array(data.joints[j].S).reshape(6)
    if np.linalg.norm(S[3:]) > 1e-12:
        if np.linalg.norm(S[:3]) > 1e-12:
            raise NotImplementedError(f"joint {name!r}: helical motion subspace is not supported")
        return JointKind.REVOLUTE, S[3:] / np.linalg.norm(S[3:])
    return JointKind.PRISMATIC, S[:3] / np.linalg.norm(S[:3])


@dataclass
class Kinematics:
    """Per-joint placements (world), spatial velocities and accelerations (joint-local) of one state."""

    oMi: list[sp.Transform]
    liMi: list[sp.Transform]
    v: list[ca.SX]
    a: list[ca.SX] | None
    gravity: bool = True


class SymbolicDynamics:
    """Symbolic twin of a ``pin.Model``; every method returns SX expressions of its symbolic arguments."""

    def __init__(self, model: pin.Model, armature: np.ndarray | None = None):
        self.model = model
        self.nq, self.nv = model.nq, model.nv
        self.gravity = np.array(model.gravity.linear)
        self.armature = np.zeros(model.nv) if armature is None else np.asarray(armature, dtype=float)
        if self.armature.shape != (model.nv,):
            raise ValueError(f"armature must have shape ({model.nv},), got {self.armature.shape}")
        data = model.createData()
        pin.forwardKinematics(model, data, pin.neutral(model))
        self.joints: list[JointInfo] = []
        for j in range(1, model.njoints):
            kind, axis = _joint_kind_and_axis(model, data, j)
            self.joints.append(
                JointInfo(
                    kind=kind,
                    parent=model.parents[j],
                    idx_q=model.idx_qs[j],
                    idx_v=model.idx_vs[j],
                    axis=axis,
                    placement=sp.Transform.from_pin(model.jointPlacements[j]),
                    inertia=sp.Inertia.from_pin(model.inertias[j]),
                )
            )
        self.total_mass = sum(info.inertia.mass for info in self.joints)

    # ----------------------------------------------------------------------------------------------- kinematics
    def _joint_transform(self, info: JointInfo, q: ca.SX) -> sp.Transform:
        if info.kind is JointKind.FREE_FLYER:
            qj = q[info.idx_q : info.idx_q + 7]
            return sp.Transform(sp.quat_to_rotation(qj[3:7]), qj[0:3])
        qj = q[info.idx_q]
        if info.kind is JointKind.REVOLUTE:
            return sp.Transform(sp.axis_angle_rotation(info.axis, qj), ca.SX.zeros(3))
        return sp.Transform(ca.SX.eye(3), ca.DM(info.axis) * qj)

    def _joint_motion(self, info: JointInfo, x: ca.SX) -> ca.SX:
        """S·x: the joint's contribution to the child's spatial motion, in the child frame."""
        if info.kind is JointKind.FREE_FLYER:
            return x[info.idx_v : info.idx_v + 6]
        xj = x[info.idx_v]
        axis = ca.DM(info.axis)
        if info.kind is JointKind.REVOLUTE:
            return ca.vertcat(ca.SX.zeros(3), axis * xj)
        return ca.vertcat(axis * xj, ca.SX.zeros(3))

    def _joint_project(self, info: JointInfo, f: ca.SX) -> ca.SX:
        """Sᵀ·f: the generalized force a spatial force exerts on the joint."""
        if info.kind is JointKind.FREE_FLYER:
            return f
        axis = ca.DM(info.axis)
        return ca.dot(axis, f[3:6] if info.kind is JointKind.REVOLUTE else f[0:3])

    def kinematics(self, q: ca.SX, v: ca.SX | None = None, a: ca.SX | None = None, gravity: bool = True) -> Kinematics:
        """Forward kinematics (and velocities/accelerations) with the base acceleration set to −gravity
        when ``a`` is given, exactly as RNEA needs it. ``gravity=False`` gives M·a + h with no gravity term,
        which with v = 0 is the mass-matrix product M·a that the impact equations need."""
        oMi: list[sp.Transform] = [sp.Transform(ca.SX.eye(3), ca.SX.zeros(3))]
        liMi: list[sp.Transform] = [oMi[0]]
        vs: list[ca.SX] = [ca.SX.zeros(6)]
        acc: list[ca.SX] = [ca.vertcat(-ca.DM(self.gravity if gravity else np.zeros(3)), ca.SX.zeros(3))]
        for info in self.joints:
            lMi = info.placement * self._joint_transform(info, q)
            liMi.append(lMi)
            oMi.append(oMi[info.parent] * lMi)
            if v is None:
                continue
            vJ = self._joint_motion(info, v)
            vi = lMi.act_inv_motion(vs[info.parent]) + vJ
            vs.append(vi)
            if a is not None:
                ai = lMi.act_inv_motion(acc[info.parent]) + self._joint_motion(info, a)
                acc.append(ai + sp.motion_cross_motion(vi, vJ))
        return Kinematics(oMi, liMi, vs if v is not None else [], acc if a is not None else None, gravity)

    # ------------------------------------------------------------------------------------------------ dynamics
    def rnea(
        self,
        q: ca.SX,
        v: ca.SX,
        a: ca.SX,
        fext: dict[int, ca.SX] | None = None,
        kin: Kinematics | None = None,
    ) -> ca.SX:
        """Generalized forces τ = M(q) a + h(q, v) − Σ Jᵢᵀ fextᵢ (+ armature · a).

        ``fext`` maps a joint index to the external spatial force on that joint's body, in the joint frame
        (Pinocchio's ``rnea(model, data, q, v, a, fext)``); see :meth:`world_wrench_to_joint`.
        """
        kin = kin if kin is not None and kin.a is not None else self.kinematics(q, v, a)
        fext = fext or {}
        forces: list[ca.SX] = [ca.SX.zeros(6)]
        for j, info in enumerate(self.joints, start=1):
            Iv = info.inertia.momentum(kin.v[j])
            f = info.inertia.momentum(kin.a[j]) + sp.motion_cross_force(kin.v[j], Iv)
            if j in fext:
                f = f - fext[j]
            forces.append(f)
        tau = [None] * self.nv
        for j in range(len(self.joints), 0, -1):
            info = self.joints[j - 1]
            tj = self._joint_project(info, forces[j])
            if info.kind is JointKind.FREE_FLYER:
                for k in range(6):
                    tau[info.idx_v + k] = tj[k]
            else:
                tau[info.idx_v] = tj
            if info.parent > 0:
                forces[info.parent] = forces[info.parent] + kin.liMi[j].act_force(forces[j])
        tau_sx = ca.vertcat(*tau)
        if np.any(self.armature):
            tau_sx = tau_sx + ca.DM(self.armature) * a
        return tau_sx

    def world_wrench_to_joint(self, kin: Kinematics, joint: int, wrench: ca.SX, point: ca.SX) -> ca.SX:
        """A (force, torque) with world-aligned axes acting at a world point, as a force in the joint frame."""
        oMj = kin.oMi[joint]
        torque_about_joint = wrench[3:6] + sp.cross(point - oMj.p, wrench[0:3])
        return ca.vertcat(oMj.R.T @ wrench[0:3], oMj.R.T @ torque_about_joint)

    # --------------------------------------------------------------------------------------------- frames/CoM
    def frame_id(self, name: str) -> int:
        if not self.model.existFrame(name):
            raise KeyError(f"frame {name!r} does not exist in model {self.model.name!r}")
        return self.model.getFrameId(name)

    def _frame(self, name: str) -> tuple[int, sp.Transform]:
        frame = self.model.frames[self.frame_id(name)]
        return frame.parentJoint, sp.Transform.from_pin(frame.placement)

    def frame_placement(self, kin: Kinematics, name: str) -> sp.Transform:
        joint, iMf = self._frame(name)
        return kin.oMi[joint] * iMf

    def frame_velocity(self, kin: Kinematics, name: str, reference: Reference = Reference.LOCAL) -> ca.SX:
        joint, iMf = self._frame(name)
        v_local = iMf.act_inv_motion(kin.v[joint])
        return self._express(kin, joint, iMf, v_local, reference)

    def frame_acceleration(self, kin: Kinematics, name: str, reference: Reference = Reference.LOCAL) -> ca.SX:
        """Spatial acceleration of the frame, without gravity (Pinocchio's getFrameAcceleration)."""
        joint, iMf = self._frame(name)
        a_joint = self._remove_gravity(kin, joint)
        return self._express(kin, joint, iMf, iMf.act_inv_motion(a_joint), reference)

    def frame_classical_acceleration(self, kin: Kinematics, name: str, reference: Reference = Reference.LOCAL) -> ca.SX:
        """Classical acceleration (linear part = second derivative of the frame origin), what contacts need."""
        joint, iMf = self._frame(name)
        a_joint = self._remove_gravity(kin, joint)
        a_local = iMf.act_inv_motion(a_joint)
        v_local = iMf.act_inv_motion(kin.v[joint])
        a_local = ca.vertcat(a_local[0:3] + sp.cross(v_local[3:6], v_local[0:3]), a_local[3:6])
        return self._express(kin, joint, iMf, a_local, reference)

    def _remove_gravity(self, kin: Kinematics, joint: int) -> ca.SX:
        if not kin.gravity:
            return kin.a[joint]
        return kin.a[joint] - kin.oMi[joint].act_inv_motion(ca.vertcat(-ca.DM(self.gravity), ca.SX.zeros(3)))

    def _express(self, kin: Kinematics, joint: int, iMf: sp.Transform, m_local: ca.SX, reference: Reference):
        if reference is Reference.LOCAL:
            return m_local
        R = (kin.oMi[joint] * iMf).R
        return ca.vertcat(R @ m_local[0:3], R @ m_local[3:6])

    def frame_jacobian(self, q: ca.SX, name: str, reference: Reference = Reference.LOCAL) -> ca.SX:
        """6×nv Jacobian mapping v to the frame's spatial velocity (linear in v, so exact by differentiation)."""
        v = ca.SX.sym("v_jac", self.nv)
        twist = self.frame_velocity(self.kinematics(q, v), name, reference)
        return ca.jacobian(twist, v)

    def com(self, kin: Kinematics) -> ca.SX:
        total = ca.SX.zeros(3)
        for j, info in enumerate(self.joints, start=1):
            total += info.inertia.mass * kin.oMi[j].act_point(ca.DM(info.inertia.com))
        return total / self.total_mass

    def com_velocity(self, kin: Kinematics) -> ca.SX:
        total = ca.SX.zeros(3)
        for j, info in enumerate(self.joints, start=1):
            vj = kin.v[j]
            v_com_local = vj[0:3] + sp.cross(vj[3:6], ca.DM(info.inertia.com))
            total += info.inertia.mass * (kin.oMi[j].R @ v_com_local)
        return total / self.total_mass

    # --------------------------------------------------------------------------------------------- Lie group
    def integrate(self, q: ca.SX, dv: ca.SX) -> ca.SX:
        """q ⊕ dv (Pinocchio's integrate): the free-flyer moves along exp6 of the body twist."""
        parts: list[ca.SX] = []
        cursor = 0
        for info in self.joints:
            assert info.idx_q == cursor
            if info.kind is JointKind.FREE_FLYER:
                p, quat = q[info.idx_q : info.idx_q + 3], q[info.idx_q + 3 : info.idx_q + 7]
                lin, ang = dv[info.idx_v : info.idx_v + 3], dv[info.idx_v + 3 : info.idx_v + 6]
                R = sp.quat_to_rotation(quat)
                parts += [
                    p + R @ (sp.so3_left_jacobian(ang) @ lin),
                    sp.quat_multiply(quat, sp.exp3_quat(ang)),
                ]
                cursor += 7
            else:
                parts.append(q[info.idx_q] + dv[info.idx_v])
                cursor += 1
        return ca.vertcat(*parts)

    def difference(self, q0: ca.SX, q1: ca.SX) -> ca.SX:
        """The tangent vector dv with q0 ⊕ dv = q1 (Pinocchio's difference, log6 of the relative placement)."""
        parts: list[ca.SX] = []
        for info in self.joints:
            if info.kind is JointKind.FREE_FLYER:
                i = info.idx_q
                quat0, quat1 = q0[i + 3 : i + 7], q1[i + 3 : i + 7]
                rel = sp.quat_multiply(sp.quat_conjugate(quat0), quat1)
                w = sp.log3_quat(rel)
                p_rel = sp.quat_to_rotation(quat0).T @ (q1[i : i + 3] - q0[i : i + 3])
                parts += [sp.so3_left_jacobian_inverse(w) @ p_rel, w]
            else:
                parts.append(q1[info.idx_q] - q0[info.idx_q])
        return ca.vertcat(*parts)

    # ------------------------------------------------------------------------------------ compiled functions
    def rnea_function(self, name: str = "rnea") -> ca.Function:
        q, v, a = ca.SX.sym("q", self.nq), ca.SX.sym("v", self.nv), ca.SX.sym("a", self.nv)
        return ca.Function(name, [q, v, a], [self.rnea(q, v, a)], ["q", "v", "a"], ["tau"])

    def integrate_function(self, name: str = "integrate") -> ca.Function:
        q, dv = ca.SX.sym("q", self.nq), ca.SX.sym("dv", self.nv)
        return ca.Function(name, [q, dv], [self.integrate(q, dv)], ["q", "dv"], ["q_next"])
