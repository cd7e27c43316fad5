"""Virtual-constraint outputs y(q) on CasADi expressions, and their rates ẏ = (∂y/∂q ⊕) v.

Positions (COM, frame positions) are measured relative to a reference point, the stance foot (in flight: its
last location), so a gait is independent of where in the world it happens. Orientations are roll/pitch/yaw of a
frame in the world (R = Rz(yaw) Ry(pitch) Rx(roll), Pinocchio's rpy convention).
"""

from __future__ import annotations

import casadi as ca

from hybridopt.model.robot import Robot
from hybridopt.model.symbolic import Kinematics
from hybridopt.problem import OutputSpec

AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


def rpy_from_rotation(R: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    roll = ca.atan2(R[2, 1], R[2, 2])
    pitch = ca.atan2(-R[2, 0], ca.sqrt(R[0, 0] ** 2 + R[1, 0] ** 2))
    yaw = ca.atan2(R[1, 0], R[0, 0])
    return roll, pitch, yaw


def output_expressions(robot: Robot, outputs: tuple[OutputSpec, ...], q: ca.SX, kin: Kinematics, p_ref: ca.SX) -> ca.SX:
    sym = robot.symbolic
    values = []
    com = None
    for out in outputs:
        if out.kind == "joint":
            values.append(q[robot.model.idx_qs[robot.model.getJointId(out.joint)]])
        elif out.kind == "com":
            com = sym.com(kin) if com is None else com
            values.append(com[AXIS_INDEX[out.axis]] - p_ref[AXIS_INDEX[out.axis]])
        elif out.kind == "frame_position":
            p = sym.frame_placement(kin, out.frame).p
            values.append(p[AXIS_INDEX[out.axis]] - p_ref[AXIS_INDEX[out.axis]])
        elif out.kind == "frame_rpy":
            rpy = rpy_from_rotation(sym.frame_placement(kin, out.frame).R)
            values.append(rpy[("roll", "pitch", "yaw").index(out.angle)])
        else:  # pragma: no cover - config validation rejects other kinds
            raise ValueError(f"unknown output kind {out.kind!r}")
    return ca.vertcat(*values)


def output_functions(robot: Robot, outputs: tuple[OutputSpec, ...]) -> tuple[ca.Function, ca.Function]:
    """y(q, p_ref) and ẏ(q, v, p_ref) as SX functions (the reference point is fixed in time)."""
    sym = robot.symbolic
    q, v, dq, p_ref = ca.SX.sym("q", robot.nq), ca.SX.sym("v", robot.nv), ca.SX.sym("dq", robot.nv), ca.SX.sym("p", 3)
    y = output_expressions(robot, outputs, q, sym.kinematics(q), p_ref)
    q_moved = sym.integrate(q, dq)
    y_moved = output_expressions(robot, outputs, q_moved, sym.kinematics(q_moved), p_ref)
    ydot = ca.substitute(ca.jtimes(y_moved, dq, v), dq, ca.SX.zeros(robot.nv))
    y_fn = ca.Function("outputs", [q, p_ref], [y], ["q", "p_ref"], ["y"])
    ydot_fn = ca.Function("outputs_dot", [q, v, p_ref], [ydot], ["q", "v", "p_ref"], ["ydot"])
    return y_fn, ydot_fn
