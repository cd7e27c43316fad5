"""Batched rotation helpers in torch, in the conventions the optimizer uses.

Orientations are Pinocchio roll/pitch/yaw, R = Rz(yaw) Ry(pitch) Rx(roll); angular velocities are world-frame
vectors. These few functions are all the measured outputs and observations need, kept here so every module
agrees on one convention.
"""

from __future__ import annotations

import torch


def small_matmul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``a @ b`` for matrices of a few rows and columns (3×3 rotations, 4×4 outer products), as a broadcast product
    and a sum. The compiler (inductor) fuses it into the kernel around it, where a matmul is an external BLAS call that
    splits the kernels (its buffers, its call, ~12 µs each for a batch of 64); eager it costs the same."""
    return (a[..., :, :, None] * b[..., None, :, :]).sum(-2)


def rpy_from_matrix(R: torch.Tensor) -> torch.Tensor:
    """[..., 3, 3] rotation → [..., 3] (roll, pitch, yaw), the same formulas as the optimizer's outputs."""
    roll = torch.atan2(R[..., 2, 1], R[..., 2, 2])
    pitch = torch.atan2(-R[..., 2, 0], torch.sqrt(R[..., 0, 0] ** 2 + R[..., 1, 0] ** 2))
    yaw = torch.atan2(R[..., 1, 0], R[..., 0, 0])
    return torch.stack((roll, pitch, yaw), dim=-1)


def rpy_rates(rpy: torch.Tensor, omega_world: torch.Tensor) -> torch.Tensor:
    """Time derivatives of (roll, pitch, yaw) from the world angular velocity: the inverse of
    ω = Rz Ry e_x φ̇ + Rz e_y θ̇ + e_z ψ̇ (singular only at pitch ±π/2, far from any gait)."""
    pitch, yaw = rpy[..., 1], rpy[..., 2]
    cy, sy = torch.cos(yaw), torch.sin(yaw)
    wx, wy, wz = omega_world[..., 0], omega_world[..., 1], omega_world[..., 2]
    roll_dot = (cy * wx + sy * wy) / torch.cos(pitch)
    pitch_dot = -sy * wx + cy * wy
    yaw_dot = wz + torch.sin(pitch) * roll_dot
    return torch.stack((roll_dot, pitch_dot, yaw_dot), dim=-1)


def _quadratic_form() -> torch.Tensor:
    """C with R.flatten() = (q qᵀ).flatten() @ C / |q|² for q = (w, x, y, z): every entry of a rotation matrix
    is a quadratic form of its quaternion, so the conversion is one outer product and one small product."""
    C = torch.zeros(4, 4, 9, dtype=torch.float64)
    w, x, y, z = range(4)
    entries = {
        0: [(w, w, 1), (x, x, 1), (y, y, -1), (z, z, -1)],
        1: [(x, y, 2), (w, z, -2)],
        2: [(x, z, 2), (w, y, 2)],
        3: [(x, y, 2), (w, z, 2)],
        4: [(w, w, 1), (x, x, -1), (y, y, 1), (z, z, -1)],
        5: [(y, z, 2), (w, x, -2)],
        6: [(x, z, 2), (w, y, -2)],
        7: [(y, z, 2), (w, x, 2)],
        8: [(w, w, 1), (x, x, -1), (y, y, -1), (z, z, 1)],
    }
    for k, terms in entries.items():
        for a, b, c in terms:
            C[a, b, k] += c
    return C.reshape(16, 9)


_QUAT_TO_MATRIX = _quadratic_form()


def quat_wxyz_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """MuJoCo's w-first quaternion [..., 4] (any norm > 0) → rotation [..., 3, 3]."""
    outer = (q[..., :, None] * q[..., None, :]).flatten(-2)
    R = small_matmul(outer[..., None, :], _QUAT_TO_MATRIX.to(q.dtype)).squeeze(-2) / (q * q).sum(-1, keepdim=True)
    return R.unflatten(-1, (3, 3))


def yaw_rotation(angle: torch.Tensor) -> torch.Tensor:
    """Rz(angle) [..., 3, 3], to apply to many vectors with one product."""
    c, s = torch.cos(angle), torch.sin(angle)
    one, zero = torch.ones_like(c), torch.zeros_like(c)
    return torch.stack((c, -s, zero, s, c, zero, zero, zero, one), dim=-1).unflatten(-1, (3, 3))


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Angles to [-π, π): a yaw error of 2π - ε is an error of -ε."""
    return torch.remainder(a + torch.pi, 2 * torch.pi) - torch.pi
