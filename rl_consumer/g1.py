"""Unitree G1 constants the RL task needs beyond robot.yaml: the default pose, action scale, named bodies.

The gains, armature, limits and contacts come from the Robot (robots/g1/robot.yaml); only what is specific to
the policy lives here, in one place (as mjlab keeps its g1_constants.py).
"""

from __future__ import annotations

import fnmatch

import numpy as np

# The bent-knee standing keyframe (mjlab's G1): actions are joint targets around it.
DEFAULT_POSE: dict[str, float] = {
    "*_hip_pitch_joint": -0.312,
    "*_knee_joint": 0.669,
    "*_ankle_pitch_joint": -0.363,
    "*_elbow_joint": 0.6,
    "*_shoulder_pitch_joint": 0.2,
    "left_shoulder_roll_joint": 0.2,
    "right_shoulder_roll_joint": -0.2,
}

# Action scale = factor · effort limit / kp (mjlab): a unit action asks a quarter of the joint's peak torque.
ACTION_SCALE_FACTOR = 0.25

ROOT_BODY = "pelvis"
TORSO_BODY = "torso_link"  # where the COM offset and the added mass are randomized


def default_joint_positions(joint_names: list[str]) -> np.ndarray:
    """DEFAULT_POSE expanded over the joints (patterns are fnmatch); joints it does not name stay at 0."""
    q = np.zeros(len(joint_names))
    for pattern, value in DEFAULT_POSE.items():
        hits = fnmatch.filter(joint_names, pattern)
        if not hits:
            raise KeyError(f"default pose entry {pattern!r} matches no joint")
        for name in hits:
            q[joint_names.index(name)] = value
    return q


def action_scale(effort_limit: np.ndarray, kp: np.ndarray) -> np.ndarray:
    return ACTION_SCALE_FACTOR * np.asarray(effort_limit) / np.asarray(kp)
