"""The paper's reward: CLF tracking and decay, the domain reward and regularization, as pure batched functions.

Each kernel is a small function of tensors [N, ...] → [N] named after what it rewards (mjlab style); the weights
are one table (``config.RewardWeights`` = Table I of the paper) applied in :func:`reward_terms`, which returns
every weighted term separately so each can be logged. As in IsaacLab, where the paper's weights were tuned, the
per-step reward is Σ wᵢ rᵢ · Δt_policy.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from rl_consumer.config import RewardConfig


# ------------------------------------------------------------------------------------------------ kernels
def clf_tracking(V: torch.Tensor, sigma: float) -> torch.Tensor:
    """exp(-V / σ_v): 1 on the reference, decaying with the Lyapunov value."""
    return torch.exp(-V / sigma)


def clf_decay_violation(V: torch.Tensor, V_dot: torch.Tensor, decay_rate: float, sigma: float) -> torch.Tensor:
    """clip((V̇ + λV) / σ_v̇, 0, 1): 0 while V decays at least as fast as e^{-λt}, 1 when far from it."""
    return torch.clamp((V_dot + decay_rate * V) / sigma, 0.0, 1.0)


def finite_difference(V: torch.Tensor, V_prev: torch.Tensor, dt: float) -> torch.Tensor:
    """V̇ ≈ (V_t - V_{t-1}) / Δt over one policy step (Δt = decimation · physics dt = 20 ms)."""
    return (V - V_prev) / dt


def holonomic_position(p: torch.Tensor, p0: torch.Tensor, sigma: float) -> torch.Tensor:
    """exp(-‖p_st - p_st⁰‖ / σ_p): the stance foot stays where the single-support phase started."""
    return torch.exp(-torch.linalg.vector_norm(p - p0, dim=-1) / sigma)


def holonomic_velocity(twist: torch.Tensor, sigma: float) -> torch.Tensor:
    """exp(-‖v_st‖ / σ_v) on the stance foot's 6-D twist (a patch contact holds all six)."""
    return torch.exp(-torch.linalg.vector_norm(twist, dim=-1) / sigma)


def flight_contact(foot_force: torch.Tensor, sigma: float) -> torch.Tensor:
    """tanh(Σ_j F_j / σ_con): any ground force during flight."""
    return torch.tanh(foot_force.sum(dim=-1) / sigma)


def torque_squared(tau: torch.Tensor) -> torch.Tensor:
    """‖τ‖²."""
    return (tau * tau).sum(dim=-1)


def action_rate(action: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
    """‖a_t - a_{t-1}‖²."""
    return ((action - prev_action) ** 2).sum(dim=-1)


def joint_limit_excess(q: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor) -> torch.Tensor:
    """‖max(0, q_min - q) + max(0, q - q_max)‖₁."""
    return (torch.relu(lower - q) + torch.relu(q - upper)).sum(dim=-1)


def torque_limit_excess(tau: torch.Tensor, limit: torch.Tensor) -> torch.Tensor:
    """Σ max(|τ| - τ_lim, 0), on the torque the PD law asks for (the actuators clip what they apply)."""
    return torch.relu(tau.abs() - limit).sum(dim=-1)


# ------------------------------------------------------------------------------------------------ table
@dataclass
class RewardInputs:
    V: torch.Tensor  # [N]
    V_dot: torch.Tensor  # [N]
    in_flight: torch.Tensor  # [N] bool, from the reference time
    stance_pos: torch.Tensor  # [N, 3]
    stance_pos0: torch.Tensor  # [N, 3] stance foot at the start of single support
    stance_twist: torch.Tensor  # [N, 6]
    foot_force: torch.Tensor  # [N, 2]
    tau: torch.Tensor  # [N, nu] applied
    tau_demand: torch.Tensor  # [N, nu] asked by the PD law
    tau_limit: torch.Tensor  # [nu]
    action: torch.Tensor  # [N, nu]
    prev_action: torch.Tensor  # [N, nu]
    joint_pos: torch.Tensor  # [N, nu]
    joint_lower: torch.Tensor  # [nu]
    joint_upper: torch.Tensor  # [nu]
    vx: torch.Tensor  # [N] forward speed in the base frame
    vx_command: torch.Tensor  # [N]


def velocity_tracking(vx: torch.Tensor, vx_command: torch.Tensor, sigma: float) -> torch.Tensor:
    """exp(−(v_x − v_cmd)² / σ²): the forward speed asked for, which the CLF's COM-rate rows only weigh among 27."""
    return torch.exp(-((vx - vx_command) ** 2) / sigma**2)


def reward_terms(cfg: RewardConfig, sigma_v: float, sigma_vdot: float, decay_rate: float, x: RewardInputs):
    """Weighted terms {name: [N]} (penalties negative); their sum is the reward before the Δt scaling.
    With ``cfg.clf_decay`` off the decay term is still computed for the logs but weighs nothing (ablation)."""
    w = cfg.weights
    stance = (~x.in_flight).to(x.V.dtype)
    flight = x.in_flight.to(x.V.dtype)
    decay_weight = w.clf_decay if cfg.clf_decay else 0.0
    return {
        "clf_tracking": w.clf_tracking * clf_tracking(x.V, sigma_v),
        "clf_decay": -decay_weight * clf_decay_violation(x.V, x.V_dot, decay_rate, sigma_vdot),
        "holonomic_position": w.holonomic_position
        * stance
        * holonomic_position(x.stance_pos, x.stance_pos0, cfg.sigma_position),
        "holonomic_velocity": w.holonomic_velocity * stance * holonomic_velocity(x.stance_twist, cfg.sigma_velocity),
        "contact": -w.contact * flight * flight_contact(x.foot_force, cfg.sigma_contact),
        "torque": -w.torque * torque_squared(x.tau),
        "action_rate": -w.action_rate * action_rate(x.action, x.prev_action),
        "joint_limit": -w.joint_limit * joint_limit_excess(x.joint_pos, x.joint_lower, x.joint_upper),
        "torque_limit": -w.torque_limit * torque_limit_excess(x.tau_demand, x.tau_limit),
        "velocity_tracking": w.velocity_tracking * velocity_tracking(x.vx, x.vx_command, cfg.sigma_speed),
    }
