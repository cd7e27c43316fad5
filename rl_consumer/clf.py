"""The control Lyapunov function of the output errors: V(η) = ηᵀPη.

Each output is modelled as a double integrator ë = u; P solves the continuous algebraic Riccati equation of the
block-diagonal system with per-output weights Q = diag(q_pos, q_vel) and R = r, as in the authors' code. η is
interleaved per output, η = (e_1, ė_1, e_2, ė_2, ...) with e = y_d - y (angles wrapped), matching the blocks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.linalg import solve_continuous_are

from hybridopt.batched_spatial import wrap_angle
from rl_consumer.config import ClfConfig


@dataclass
class Clf:
    P: torch.Tensor  # [2n, 2n]
    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    lambda_max: float
    norm_P: float
    sigma_v: float  # tracking kernel: r_v = w exp(-V / sigma_v)
    sigma_vdot: float  # decay kernel: clip((V̇ + λV) / sigma_vdot, 0, 1)
    decay_rate: float  # λ
    blocks: torch.Tensor  # [n, 3] (P_ee, P_eė, P_ėė) of each output's 2×2 block (P is block-diagonal)


def output_weights(names: list[str], kinds: list[str], cfg: ClfConfig) -> np.ndarray:
    """[n, 2] (position, rate) weights: by kind, then by name overrides."""
    return np.array([cfg.q_overrides.get(n, cfg.q_weights[k]) for n, k in zip(names, kinds, strict=True)], float)


def build_clf(names: list[str], kinds: list[str], cfg: ClfConfig) -> Clf:
    n = len(names)
    A = np.kron(np.eye(n), np.array([[0.0, 1.0], [0.0, 0.0]]))
    B = np.kron(np.eye(n), np.array([[0.0], [1.0]]))
    Q = np.diag(output_weights(names, kinds, cfg).ravel())
    R = cfg.r_weight * np.eye(n)
    P = solve_continuous_are(A, B, Q, R)
    P = 0.5 * (P + P.T)
    i = np.arange(n)
    blocks = np.stack([P[2 * i, 2 * i], P[2 * i, 2 * i + 1], P[2 * i + 1, 2 * i + 1]], axis=1)
    lam = float(np.linalg.eigvalsh(P)[-1])
    norm = float(np.linalg.norm(P, 2))
    return Clf(
        P=torch.from_numpy(P),
        A=A,
        B=B,
        Q=Q,
        R=R,
        lambda_max=lam,
        norm_P=norm,
        sigma_v=lam * cfg.eta_max**2,
        sigma_vdot=2 * norm * cfg.eta_max * cfg.eta_dot_max + cfg.decay_rate * lam * cfg.eta_max**2,
        decay_rate=cfg.decay_rate,
        blocks=torch.from_numpy(blocks),
    )


def errors(
    y_d: torch.Tensor, ydot_d: torch.Tensor, y: torch.Tensor, ydot: torch.Tensor, is_angle: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """(e, ė) [N, n]: e = y_d - y with angles wrapped, ė = ẏ_d - ẏ."""
    e = y_d - y
    return torch.where(is_angle, wrap_angle(e), e), ydot_d - ydot


def eta(
    y_d: torch.Tensor, ydot_d: torch.Tensor, y: torch.Tensor, ydot: torch.Tensor, is_angle: torch.Tensor
) -> torch.Tensor:
    """Interleaved output error η [N, 2n] = (e_1, ė_1, e_2, ė_2, ...)."""
    return torch.stack(errors(y_d, ydot_d, y, ydot, is_angle), dim=-1).flatten(1)


def clf_value(eta_: torch.Tensor, P: torch.Tensor) -> torch.Tensor:
    """V = ηᵀPη [N]."""
    return ((eta_ @ P.to(eta_.dtype)) * eta_).sum(dim=1)


def clf_value_blocks(e: torch.Tensor, e_dot: torch.Tensor, blocks: torch.Tensor) -> torch.Tensor:
    """The same V from the 2×2 blocks, Σ_i P_ee e_i² + 2 P_eė e_i ė_i + P_ėė ė_i²: a handful of elementwise
    operations instead of a dense [2n, 2n] product per step."""
    b = blocks.to(e.dtype)
    return (b[:, 0] * e * e + 2 * b[:, 1] * e * e_dot + b[:, 2] * e_dot * e_dot).sum(dim=1)
