"""Velocity commands: sampling, resampling during episodes, and the straight-running PD layer.

Running environments get v_x ∈ [1.1, 3.0] m/s (the library's range picks the reference gait), some of them an
isolated lateral velocity or yaw rate; 2% stand still. A share of the environments has the paper's layered
controller in the loop instead: PD loops on the lateral offset from a straight line and on the heading error
produce v_y and ω_z, saturated to the training ranges, so the policy sees the commands it will see when
deployed with that controller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from hybridopt.batched_spatial import wrap_angle
from rl_consumer.config import CommandConfig, StraightRunningConfig


def straight_running(
    cfg: StraightRunningConfig,
    commands: CommandConfig,
    lateral_error: torch.Tensor,
    lateral_rate: torch.Tensor,
    yaw_error: torch.Tensor,
    yaw_rate: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(v_y, ω_z) that drive the lateral offset and the heading error to zero, saturated to the command
    ranges. Errors are measured minus desired (lateral in the line's frame, yaw wrapped)."""
    vy = -cfg.kp_lateral * lateral_error - cfg.kd_lateral * lateral_rate
    wz = -cfg.kp_yaw * wrap_angle(yaw_error) - cfg.kd_yaw * yaw_rate
    return vy.clamp(*commands.vy_range), wz.clamp(*commands.wz_range)


@dataclass
class Commands:
    """Per-env command state."""

    vx: torch.Tensor
    vy: torch.Tensor
    wz: torch.Tensor
    standing: torch.Tensor  # bool
    straight: torch.Tensor  # bool: v_y, ω_z come from the PD layer
    time_left: torch.Tensor  # s until the next resampling, as of the last sync of the env's timers.Countdown
    line_y: torch.Tensor  # the straight line (world y) and heading the PD layer holds
    line_yaw: torch.Tensor

    @staticmethod
    def zeros(n: int, dtype: torch.dtype = torch.float64) -> Commands:
        z = torch.zeros(n, dtype=dtype)
        f = torch.zeros(n, dtype=torch.bool)
        return Commands(z.clone(), z.clone(), z.clone(), f.clone(), f.clone(), z.clone(), z.clone(), z.clone())

    def as_tensor(self) -> torch.Tensor:
        return torch.stack((self.vx, self.vy, self.wz), dim=1)


def resample(cmd: Commands, cfg: CommandConfig, ids: np.ndarray, rng: np.random.Generator, new_episode: bool) -> None:
    """Draw new commands for envs `ids`; a new episode also redraws whether the PD layer is in the loop.

    In numpy on views of the command tensors (the writes land in them): a resampling comes every few steps at
    64 envs, and its dozen small draws and writes cost ~10x less than as torch operations."""
    n = len(ids)
    if n == 0:
        return
    vx, vy, wz = cmd.vx.numpy(), cmd.vy.numpy(), cmd.wz.numpy()
    vx[ids] = rng.uniform(*cfg.vx_range, n)
    lateral = rng.random(n) < cfg.lateral_probability
    yaw = rng.random(n) < cfg.yaw_probability
    vy[ids] = np.where(lateral, rng.uniform(*cfg.vy_range, n), 0.0)
    wz[ids] = np.where(yaw, rng.uniform(*cfg.wz_range, n), 0.0)
    standing = rng.random(n) < cfg.standing_fraction
    cmd.standing.numpy()[ids] = standing
    if new_episode:
        cmd.straight.numpy()[ids] = rng.random(n) < cfg.straight_running_fraction
    for field in (vx, vy, wz):
        field[ids] = np.where(standing, 0.0, field[ids])
    if cfg.fixed_vx:
        vx[ids] = np.asarray(cfg.fixed_vx)[ids % len(cfg.fixed_vx)]
        cmd.standing.numpy()[ids] = False
        vy[ids], wz[ids] = 0.0, 0.0  # the PD layer, where it is on, still steers
    cmd.time_left.numpy()[ids] = rng.uniform(*cfg.resample_interval_s, n)
