"""Actor and critic observations (the paper's lists), as pure functions of batched tensors.

Actor: base angular velocity, projected gravity, command (v_x, v_y, ω_z), joint positions (relative to the
default pose), joint velocities, previous action, sin/cos of the gait phase (period: one full gait) — what a
robot can measure, with uniform noise in training. Critic: the same without noise plus privileged data: base
linear velocity, stance and swing foot linear and angular velocity, reference and measured outputs with their
rates, binary foot contacts. The layout is recorded by name and width so an exported policy carries it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from rl_consumer.config import ObservationConfig


@dataclass
class ObsInputs:
    ang_vel_b: torch.Tensor  # [N, 3]
    gravity_b: torch.Tensor  # [N, 3]
    lin_vel_b: torch.Tensor  # [N, 3]
    command: torch.Tensor  # [N, 3]
    joint_pos: torch.Tensor  # [N, nu] relative to the default pose
    joint_vel: torch.Tensor  # [N, nu]
    prev_action: torch.Tensor  # [N, nu]
    phase: torch.Tensor  # [N] ∈ [0, 1)
    stance_vel: torch.Tensor  # [N, 6] (linear, angular), stance frame
    swing_vel: torch.Tensor  # [N, 6]
    y_ref: torch.Tensor  # [N, n_out]
    ydot_ref: torch.Tensor
    y: torch.Tensor
    ydot: torch.Tensor
    contacts: torch.Tensor  # [N, 2] 0/1


def actor_terms(x: ObsInputs) -> dict[str, torch.Tensor]:
    angle = 2 * torch.pi * x.phase
    return {
        "base_ang_vel": x.ang_vel_b,
        "projected_gravity": x.gravity_b,
        "command": x.command,
        "joint_pos": x.joint_pos,
        "joint_vel": x.joint_vel,
        "prev_action": x.prev_action,
        "phase": torch.stack((torch.sin(angle), torch.cos(angle)), dim=1),
    }


def critic_terms(x: ObsInputs, actor: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The actor's terms (first, in order, without noise) followed by the privileged ones."""
    return {
        **actor,
        "base_lin_vel": x.lin_vel_b,
        "stance_foot_vel": x.stance_vel,
        "swing_foot_vel": x.swing_vel,
        "y_ref": x.y_ref,
        "ydot_ref": x.ydot_ref,
        "y": x.y,
        "ydot": x.ydot,
        "contacts": x.contacts,
    }


def noise_scale(layout: list[tuple[str, int]], cfg: ObservationConfig) -> torch.Tensor:
    """Per-column uniform noise level of a concatenated observation (zero for terms without sensor noise)."""
    levels = {
        "base_ang_vel": cfg.ang_vel_noise,
        "projected_gravity": cfg.gravity_noise,
        "joint_pos": cfg.joint_pos_noise,
        "joint_vel": cfg.joint_vel_noise,
    }
    scale = [torch.full((width,), levels.get(name, 0.0) if cfg.noise else 0.0) for name, width in layout]
    return torch.cat(scale).to(torch.float32)


def add_noise(obs: torch.Tensor, scale: torch.Tensor, uniform: torch.Tensor) -> torch.Tensor:
    """obs + U(-scale, scale), from draws `uniform` ~ U(0, 1) of obs's shape (drawn outside, so that this runs
    inside the env's compiled step)."""
    return obs + scale * (2 * uniform - 1)


def concat(terms: dict[str, torch.Tensor]) -> torch.Tensor:
    return torch.cat(list(terms.values()), dim=1).to(torch.float32)


def layout(terms: dict[str, torch.Tensor]) -> list[tuple[str, int]]:
    """[(name, width)] in concatenation order."""
    return [(k, int(v.shape[1])) for k, v in terms.items()]
