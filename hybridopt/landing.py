"""How a gait lands, measured with Pinocchio's numerics from the stored nodes alone: the speed of every point of
the landing body just before its impact, the COM velocity the plastic impact takes away, and the peak normal
force. These are what decides whether a simulator with soft contact (or a robot) can follow the gait: a foot that
arrives at several m/s is stopped by an impulse no soft contact delivers, so it slides or bounces instead."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from hybridopt.hybrid import GuardKind, ResetKind, plastic_impact_velocity
from hybridopt.model.robot import Robot
from hybridopt.problem import ProblemConfig


@dataclass(frozen=True)
class Landing:
    """One touchdown of a gait: the landing contact and its arrival, all in the world frame."""

    contact: str
    point_velocities: np.ndarray  # [points, 3]: corners and ankle of a patch, or the contact point (m/s)
    angular_velocity: np.ndarray  # [3] (rad/s)
    com_velocity_change: np.ndarray  # [3]: v_com after the impact minus before (m/s)

    @property
    def speed(self) -> float:
        """The fastest point of the landing body (m/s)."""
        return float(np.linalg.norm(self.point_velocities, axis=1).max())

    @property
    def horizontal_speed(self) -> float:
        return float(np.linalg.norm(self.point_velocities[:, :2], axis=1).max())

    @property
    def vertical_range(self) -> tuple[float, float]:
        return float(self.point_velocities[:, 2].min()), float(self.point_velocities[:, 2].max())

    @property
    def spin(self) -> float:
        return float(np.linalg.norm(self.angular_velocity))

    @property
    def com_speed_lost(self) -> float:
        return float(np.linalg.norm(self.com_velocity_change))


def landing_point_velocities(robot: Robot, contact_name: str, q: np.ndarray, v: np.ndarray):
    """World velocities [n, 3] of a contact's landing points (a patch's corners and the origin of the joint carrying
    it; a point contact's point), as the transcription's touchdown bounds count them, and its angular velocity."""
    model, data = robot.model, robot.data
    contact = robot.contact(contact_name)
    pin.forwardKinematics(model, data, q, v)
    pin.updateFramePlacements(model, data)
    twist = pin.getFrameVelocity(model, data, contact.frame_id, pin.LOCAL_WORLD_ALIGNED)
    R = data.oMf[contact.frame_id].rotation
    points = [np.zeros(3)]
    if contact.spec.kind == "patch":
        points = [*contact.corners, model.frames[contact.frame_id].placement.inverse().translation]
    return np.array([twist.linear + np.cross(twist.angular, R @ p) for p in points]), twist.angular.copy()


def contact_jacobian(robot: Robot, q: np.ndarray, name: str) -> np.ndarray:
    """The rows a held contact pins: a patch's local twist, a point's world-aligned velocity (xz if planar)."""
    model, data = robot.model, robot.data
    contact = robot.contact(name)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    if contact.spec.kind == "patch":
        return pin.getFrameJacobian(model, data, contact.frame_id, pin.LOCAL)
    rows = [0, 2] if robot.spec.plane == "xz" else [0, 1, 2]
    return pin.getFrameJacobian(model, data, contact.frame_id, pin.LOCAL_WORLD_ALIGNED)[rows]


def landings(robot: Robot, problem: ProblemConfig, g) -> list[Landing]:
    """Every touchdown with a plastic impact in the gait ``g`` (:class:`hybridopt.gaitlib.GaitData`), at the last
    node before it; the velocity after the impact is the closed form's, not the stored one."""
    out = []
    transitions = problem.system.transitions
    for d, tr in enumerate(transitions):
        if tr.guard is None or tr.guard.kind is not GuardKind.TOUCHDOWN or tr.reset.kind is not ResetKind.IMPACT:
            continue
        nodes = np.flatnonzero(g.domain_index == d)
        if not nodes.size:
            continue
        q, v_minus = g.q[nodes[-1]], g.v[nodes[-1]]
        if d == len(transitions) - 1 and "impact_v_minus" in g.extra:
            v_minus = np.asarray(g.extra["impact_v_minus"], float)
        points, angular = landing_point_velocities(robot, tr.guard.contact, q, v_minus)
        J = np.vstack([contact_jacobian(robot, q, c) for c in tr.reset.contacts])
        v_plus = plastic_impact_velocity(robot.model, q, v_minus, J)
        com = []
        for v in (v_minus, v_plus):
            pin.centerOfMass(robot.model, robot.data, q, v)
            com.append(robot.data.vcom[0].copy())
        out.append(Landing(tr.guard.contact, points, angular, com[1] - com[0]))
    return out


def peak_normal_force_bw(robot: Robot, g) -> float:
    """The largest normal contact force over the gait's nodes, in body weights."""
    if not len(g.contact_names or []):
        return 0.0
    weight = robot.mass * float(np.linalg.norm(robot.model.gravity.linear))
    return float(np.max(g.contact_wrench[:, :, 2], initial=0.0)) / weight
