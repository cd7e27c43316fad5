"""One rank of the two-process PPO test (tests/rl_consumer/test_distributed.py), started by torchrun: a few CPU envs,
one PPO update through the distributed runner, the actor's parameters before and after it saved for the test."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import torch

from rl_consumer.config import TrainConfig
from rl_consumer.distributed import DistributedRunner, global_rank
from rl_consumer.env import G1RunEnv


def main(library: str, out: str) -> None:
    torch.set_num_threads(1)
    rank = global_rank()
    torch.manual_seed(rank)  # different initial weights per rank: rank 0's broadcast must make them equal
    cfg = TrainConfig()
    cfg.env.library, cfg.env.num_envs = library, 2
    cfg.env.sim.num_threads, cfg.env.sim.compile = 1, False
    cfg.num_steps_per_env, cfg.policy.hidden_dims = 4, (16,)
    env = G1RunEnv(dataclasses.replace(cfg.env, seed=10 + rank))  # each rank its own rollouts
    try:
        runner = DistributedRunner(env, cfg.rsl_rl(), log_dir=None, device="cpu")
        before = {k: v.clone() for k, v in runner.alg.actor.state_dict().items()}
        runner.learn(num_learning_iterations=1)
        after = runner.alg.actor.state_dict()
        torch.save({"before": before, "after": after}, Path(out) / f"rank{rank}.pt")
    finally:
        env.close()
        torch.distributed.destroy_process_group()


if __name__ == "__main__":
    main(*sys.argv[1:3])
