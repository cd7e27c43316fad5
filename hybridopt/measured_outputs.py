"""Virtual-constraint outputs evaluated numerically with Pinocchio, from a state alone.

The optimizer evaluates its outputs on CasADi graphs; this module evaluates the same definitions with Pinocchio's
numeric kinematics, so ``verify`` can measure how well the stored Bézier curves reproduce the stored motion without
trusting the graph that produced it, and a simulator can measure the outputs of the robot it runs.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hybridopt.model.robot import Robot
from hybridopt.output_kinds import NumericPoint, kind_of
from hybridopt.problem import OutputSpec


def measure_outputs(robot: Robot, outputs: tuple[OutputSpec, ...], q: np.ndarray, p_ref: np.ndarray) -> np.ndarray:
    """y(q) in the order of ``outputs``, each by its kind's numeric evaluation (:mod:`hybridopt.output_kinds`)."""
    point = NumericPoint.at(robot, q, p_ref)
    return np.array([kind_of(out).numeric(out, point) for out in outputs], dtype=float)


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
