"""Contact models for the transcription: which velocity rows a contact pins, how its wrench enters the dynamics,
and the unilateral / friction / centre-of-pressure constraints on that wrench.

A point contact carries a force with world-aligned axes at the contact point; its constraint rows are the point's
world-aligned linear velocity. A patch (a foot sole) carries a full wrench in the sole frame, about the sole
origin; its constraint rows are the sole's LOCAL twist. In each case the wrench and the velocity rows are dual, so
Jᵀλ in the dynamics is exactly the map the impact and the holonomic constraint use. Planar robots (plane xz) keep
the in-plane rows only.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from hybridopt.model import spatial as sp
from hybridopt.model.robot import Contact, Robot
from hybridopt.model.symbolic import Kinematics, Reference, SymbolicDynamics


@dataclass(frozen=True)
class WrenchConstraint:
    """g(λ) ≤ 0 rows of one kind (e.g. the friction pyramid), named for diagnostics."""

    kind: str
    expr: ca.SX


class ContactModel:
    def __init__(self, robot: Robot, contact: Contact):
        self.robot = robot
        self.contact = contact
        self.planar = robot.spec.plane == "xz"
        self.patch = contact.spec.kind == "patch"
        if self.planar and self.patch:
            raise NotImplementedError(f"contact {contact.name!r}: patch contacts of planar robots are not supported")
        # rows of the full 6-D twist/wrench that the contact constrains / transmits
        if self.patch:
            self.rows = [0, 1, 2, 3, 4, 5]
        else:
            self.rows = [0, 2] if self.planar else [0, 1, 2]
        self.dim = len(self.rows)
        self.normal_index = self.rows.index(2)  # the z force component inside λ
        self.mu = robot.spec.friction

    @property
    def name(self) -> str:
        return self.contact.name

    @property
    def frame(self) -> str:
        return self.contact.frame

    # ---------------------------------------------------------------------------------- kinematics
    def velocity(self, sym: SymbolicDynamics, kin: Kinematics) -> ca.SX:
        """J_c v: the rows that a held contact keeps at zero."""
        ref = Reference.LOCAL if self.patch else Reference.LOCAL_WORLD_ALIGNED
        twist = sym.frame_velocity(kin, self.frame, ref)
        return ca.vertcat(*[twist[r] for r in self.rows])

    def position(self, sym: SymbolicDynamics, kin: Kinematics) -> ca.SX:
        return sym.frame_placement(kin, self.frame).p

    def hold_residual(self, dp: ca.SX, R0: ca.SX, R: ca.SX) -> ca.SX:
        """Position-level holonomic constraint: displacement dp of the frame since the domain's start (and, for a
        patch, its rotation from R0 to R) is zero."""
        if self.planar:
            return ca.vertcat(dp[0], dp[2])
        if not self.patch:
            return dp
        E = R0.T @ R - R.T @ R0  # 3 independent residuals, never the 9 entries of R (rank-deficient)
        return ca.vertcat(dp, E[2, 1] / 2, E[0, 2] / 2, E[1, 0] / 2)

    def touchdown_residual(self, sym: SymbolicDynamics, kin: Kinematics) -> ca.SX:
        """The guard: the contact reaches the ground, and a sole lands flat."""
        placement = sym.frame_placement(kin, self.frame)
        if not self.patch:
            return placement.p[2]
        return ca.vertcat(placement.p[2], placement.R[0, 2], placement.R[1, 2])

    def height(self, sym: SymbolicDynamics, kin: Kinematics) -> ca.SX:
        """The lowest point of the contact above the ground (patch: its four corners)."""
        placement = sym.frame_placement(kin, self.frame)
        if not self.patch:
            return placement.p[2]
        return ca.vertcat(*[placement.act_point(ca.DM(c))[2] for c in self.contact.corners])

    def landing_points(self) -> list[np.ndarray]:
        """The points of the landing body whose velocity a touchdown bound limits, in the contact frame: a point
        contact's point; a patch's four corners and the origin of the joint that carries it (a foot's ankle), so
        that a sole cannot arrive slowly at its centre while it pitches or yaws into the ground."""
        if not self.patch:
            return [np.zeros(3)]
        frame = self.robot.model.frames[self.contact.frame_id]
        return [*(np.asarray(c, float) for c in self.contact.corners), frame.placement.inverse().translation.copy()]

    def landing_velocities(self, sym: SymbolicDynamics, kin: Kinematics) -> tuple[list[ca.SX], ca.SX]:
        """World-frame linear velocities of :meth:`landing_points` and the body's world angular velocity."""
        twist = sym.frame_velocity(kin, self.frame, Reference.LOCAL_WORLD_ALIGNED)
        rotation = sym.frame_placement(kin, self.frame).R
        linear, angular = twist[0:3], twist[3:6]
        return [linear + sp.cross(angular, rotation @ ca.DM(p)) for p in self.landing_points()], angular

    # ------------------------------------------------------------------------------------- wrench
    def full_wrench(self, lam: ca.SX) -> ca.SX:
        parts = [ca.SX(0)] * 6
        for k, r in enumerate(self.rows):
            parts[r] = lam[k]
        return ca.vertcat(*parts)

    def external_force(self, sym: SymbolicDynamics, kin: Kinematics, lam: ca.SX) -> tuple[int, ca.SX]:
        """(joint, spatial force in that joint's frame) that λ exerts on the robot."""
        joint = self.contact.parent_joint
        wrench = self.full_wrench(lam)
        if self.patch:
            frame = self.robot.model.frames[self.contact.frame_id]
            return joint, sp.Transform.from_pin(frame.placement).act_force(wrench)
        point = sym.frame_placement(kin, self.frame).p
        return joint, sym.world_wrench_to_joint(kin, joint, wrench, point)

    def wrench_constraints(self, lam: ca.SX, pyramid: bool = True) -> list[WrenchConstraint]:
        """Rows g(λ) ≤ 0: friction (pyramid or cone), centre of pressure in the patch, torsional friction.
        The unilateral fz ≥ 0 is a variable bound (see :attr:`normal_index`)."""
        f = self.full_wrench(lam)
        fx, fy, fz, mx, my, mz = (f[i] for i in range(6))
        mu = self.mu
        out: list[WrenchConstraint] = []
        if self.planar:
            out.append(WrenchConstraint("friction", ca.vertcat(fx - mu * fz, -fx - mu * fz)))
        elif pyramid:
            out.append(
                WrenchConstraint("friction", ca.vertcat(fx - mu * fz, -fx - mu * fz, fy - mu * fz, -fy - mu * fz))
            )
        else:
            out.append(WrenchConstraint("friction", fx**2 + fy**2 - mu**2 * fz**2))
        if self.patch:
            (x0, x1), (y0, y1) = self.contact.spec.x_range, self.contact.spec.y_range
            # CoP (cx, cy) = (−my/fz, mx/fz) inside [x0, x1] × [y0, y1], written without division
            out.append(
                WrenchConstraint(
                    "center_of_pressure", ca.vertcat(x0 * fz + my, -my - x1 * fz, y0 * fz - mx, mx - y1 * fz)
                )
            )
            radius = min(x1 - x0, y1 - y0) / 2  # conservative torsional friction arm
            out.append(
                WrenchConstraint("torsional_friction", ca.vertcat(mz - mu * radius * fz, -mz - mu * radius * fz))
            )
        return out

    def world_wrench(self, R: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """λ as (force, torque) with world-aligned axes about the contact point: the gait-library convention."""
        w = np.zeros(6)
        w[self.rows] = lam
        if self.patch:
            return np.concatenate([R @ w[:3], R @ w[3:]])
        return w

    def local_wrench(self, R: np.ndarray, world: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`world_wrench`: λ (this model's rows) of a stored world-aligned wrench."""
        w = np.concatenate([R.T @ world[:3], R.T @ world[3:]]) if self.patch else np.asarray(world, float)
        return w[self.rows]
