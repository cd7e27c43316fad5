"""Why an episode ends: a fall (base too low, a body other than the feet on the floor, or a lost gait), unstable
physics, or the time limit. Pure batched functions of the new state, so they run inside the compiled step."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from rl_consumer.backend import SimState
from rl_consumer.config import TerminationConfig


@dataclass
class Terminations:
    """Per-env [N] bool flags of one step; an env may carry several."""

    fall: torch.Tensor  # a fall, a lost gait included: the episode failed
    lost_gait: torch.Tensor  # V above the configured bound
    unstable: torch.Tensor  # NaN/inf, absurd speed or a MuJoCo warning: not the policy's doing
    time_out: torch.Tensor  # the episode reached its length

    @property
    def done(self) -> torch.Tensor:
        """[N] long: the episode ends (rsl-rl's `dones`)."""
        return (self.fall | self.unstable | self.time_out).long()

    @property
    def truncated(self) -> torch.Tensor:
        """[N] bool: ended by the time limit alone, so the value function bootstraps (rsl-rl's `time_outs`)."""
        return self.time_out & ~(self.fall | self.unstable)


def check(
    cfg: TerminationConfig, sim: SimState, V: torch.Tensor, episode_length: torch.Tensor, max_episode_length: int
) -> Terminations:
    """The termination flags of every env after a step (`episode_length` in policy steps, the new step counted)."""
    fall = sim.qpos[:, 2] < cfg.min_base_height
    if cfg.illegal_contact:
        fall = fall | sim.illegal_contact
    lost = cfg.max_clf_value < V  # the gait is lost: as good as a fall
    return Terminations(
        fall=fall | lost, lost_gait=lost, unstable=sim.unstable, time_out=episode_length >= max_episode_length
    )


def log(t: Terminations, unstable_total: torch.Tensor) -> dict[str, torch.Tensor]:
    """The shares of envs ended by each cause this step (unstable: counts), for the training log."""
    return {
        "Termination/fall": t.fall.float().mean(),
        "Termination/lost_gait": t.lost_gait.float().mean(),
        "Termination/time_out": t.time_out.float().mean(),
        "Termination/unstable": t.unstable.float().sum(),
        "Termination/unstable_total": unstable_total.float(),
    }
