"""Domain randomization: physical parameters drawn per episode, and periodic velocity impulses.

The paper randomizes torso COM position, added torso mass, PD gains, restitution, joint friction, armature,
ground friction, and pushes the robot; the ranges are in ``config.RandomizationConfig``. Draws are numpy so the
backend can apply them to its models; the nominal draw (all scales 1, offsets 0) reproduces the model.
"""

from __future__ import annotations

import numpy as np

from rl_consumer.backend import PhysicsParams
from rl_consumer.config import RandomizationConfig


def nominal_params(k: int, nu: int, solref: tuple[float, float] = (0.02, 1.0), friction: float = 0.7) -> PhysicsParams:
    return PhysicsParams(
        kp_scale=np.ones((k, nu)),
        kd_scale=np.ones((k, nu)),
        torso_com_offset=np.zeros((k, 3)),
        torso_added_mass=np.zeros(k),
        contact_solref=np.tile(solref, (k, 1)),
        joint_friction=np.zeros((k, nu)),
        armature_scale=np.ones((k, nu)),
        ground_friction=np.full(k, friction),
    )


def sample_params(cfg: RandomizationConfig, k: int, nu: int, rng: np.random.Generator) -> PhysicsParams:
    return PhysicsParams(
        kp_scale=rng.uniform(*cfg.kp_scale, (k, nu)),
        kd_scale=rng.uniform(*cfg.kd_scale, (k, nu)),
        torso_com_offset=rng.uniform(-cfg.torso_com_offset, cfg.torso_com_offset, (k, 3)),
        torso_added_mass=rng.uniform(*cfg.torso_added_mass, k),
        contact_solref=np.stack(
            [rng.uniform(*cfg.contact_timeconst, k), rng.uniform(*cfg.contact_dampratio, k)], axis=1
        ),
        joint_friction=rng.uniform(*cfg.joint_friction, (k, nu)),
        armature_scale=rng.uniform(*cfg.armature_scale, (k, nu)),
        ground_friction=rng.uniform(*cfg.ground_friction, k),
    )


def push_velocity(cfg: RandomizationConfig, k: int, rng: np.random.Generator) -> np.ndarray:
    """[k, 3] world-frame velocity impulses: uniform in the horizontal plane, none vertically."""
    dv = np.zeros((k, 3))
    dv[:, :2] = rng.uniform(-cfg.push_velocity, cfg.push_velocity, (k, 2))
    return dv


def next_push_time(cfg: RandomizationConfig, k: int, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(*cfg.push_interval_s, k)
