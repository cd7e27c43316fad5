"""Initial states of new episodes: the default pose on the ground, or a state of the commanded library gait.

Resetting onto the reference (a random node of the nearest gait, left step as stored or its mirror, with the
gait clock set to that node's time and the stance frame to the node's reference point) starts episodes on the
orbit the rewards describe, which is much easier to learn from than always starting from standing still.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from rl_consumer.commands import Commands
from rl_consumer.config import InitConfig
from rl_consumer.reference import TorchGaitLibrary
from rl_consumer.task import Task


@dataclass
class InitStates:
    qpos: np.ndarray  # [k, nq]
    qvel: np.ndarray  # [k, nv]
    phase: np.ndarray  # [k] gait phase
    p_ref: np.ndarray  # [k, 3] stance reference point (valid where has_p_ref)
    has_p_ref: np.ndarray  # [k] bool: False → latch the stance frame from the state
    yaw: np.ndarray  # [k] base heading


def _yaw(qpos: np.ndarray) -> np.ndarray:
    w, x, y, z = qpos[:, 3], qpos[:, 4], qpos[:, 5], qpos[:, 6]
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def initial_states(
    task: Task,
    reference: TorchGaitLibrary,
    commands: Commands,
    ids: torch.Tensor,
    cfg: InitConfig,
    rng: np.random.Generator,
) -> InitStates:
    k = len(ids)
    qpos = np.tile(task.default_qpos, (k, 1))
    qpos[:, 7:] += rng.uniform(-cfg.joint_noise, cfg.joint_noise, (k, task.num_actions))
    qvel = np.zeros((k, task.model.nv))
    phase, p_ref, has = np.zeros(k), np.zeros((k, 3)), np.zeros(k, dtype=bool)
    standing = commands.standing[ids].numpy()
    on_reference = (rng.random(k) < cfg.reference_state_probability) & ~standing
    if on_reference.any():
        gait = reference.select(commands.vx[ids]).lo.numpy()
        durations = reference.durations.sum(dim=1).numpy()
        for r in np.flatnonzero(on_reference):
            states = task.reference_states[gait[r]]
            T = durations[gait[r]]
            node = int(rng.integers(int(np.sum(states.t < T - 1e-9))))  # not the final node (= next step's start)
            side = int(rng.integers(2))
            qpos[r], qvel[r] = states.qpos[side, node], states.qvel[side, node]
            phase[r] = (side + states.t[node] / T) / 2
            p_ref[r], has[r] = states.p_ref[side, node], True
    return InitStates(qpos, qvel, phase, p_ref, has, _yaw(qpos))
