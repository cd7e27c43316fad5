"""Virtual-constraint outputs evaluated numerically with Pinocchio, from a state alone.

The optimizer evaluates its outputs on CasADi graphs; this module evaluates the same definitions with Pinocchio's
numeric kinematics, so ``verify`` can measure how well the stored Bézier curves reproduce the stored motion without
trusting the graph that produced it, and a simulator can measure the outputs of the robot it runs.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hybridopt.model.robot import Robot
from hybridopt.problem import OutputSpec

AXIS = {"x": 0, "y": 1, "z": 2}
ANGLE = {"roll": 0, "pitch": 1, "yaw": 2}


def measure_outputs(robot: Robot, outputs: tuple[OutputSpec, ...], q: np.ndarray, p_ref: np.ndarray) -> np.ndarray:
    model, data = robot.model, robot.data
    pin.framesForwardKinematics(model, data, q)
    com = None
    values = np.zeros(len(outputs))
    for i, out in enumerate(outputs):
        if out.kind == "joint":
            values[i] = q[model.idx_qs[model.getJointId(out.joint)]]
        elif out.kind == "com":
            com = pin.centerOfMass(model, data, q) if com is None else com
            values[i] = com[AXIS[out.axis]] - p_ref[AXIS[out.axis]]
        elif out.kind == "frame_position":
            values[i] = data.oMf[model.getFrameId(out.frame)].translation[AXIS[out.axis]] - p_ref[AXIS[out.axis]]
        elif out.kind == "frame_rpy":
            values[i] = pin.rpy.matrixToRpy(data.oMf[model.getFrameId(out.frame)].rotation)[ANGLE[out.angle]]
        else:
            raise ValueError(f"unknown output kind {out.kind!r}")
    return values


def reference_points(
    robot: Robot, stance: str, q: np.ndarray, domain_index: np.ndarray, held: list[tuple[str, ...]]
) -> np.ndarray:
    """[N, 3] the stance contact's position at the start of each domain that holds it; in a domain that does not,
    its last location. ``held[d]`` are the contacts held in domain d."""
    frame = robot.contact(stance).frame_id
    out = np.zeros((len(q), 3))
    current = None
    for k in range(len(q)):
        d = int(domain_index[k])
        first = k == 0 or int(domain_index[k - 1]) != d
        if first and stance in held[d]:
            pin.framesForwardKinematics(robot.model, robot.data, q[k])
            current = robot.data.oMf[frame].translation.copy()
        if current is None:
            raise ValueError(f"the stance contact {stance!r} is not held in the first domain")
        out[k] = current
    return out
