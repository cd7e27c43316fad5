"""Play gait libraries through the PD loop with no policy: how long does the bare reference stay up?

    python rl_consumer/playback.py library/g1_run.h5 [OTHER.h5 ...] [--speeds 1.5 2.0 2.5] [--envs-per-speed 8]
        [--seconds 10] [--no-feedforward]

Every env runs residual actions with a = 0: the PD targets are the library's joint trajectory with its
feed-forward torque (``rl_consumer/joint_reference.py``), episodes start on random nodes of the commanded gait,
with no randomization and no noise, the same seed (so the same start states) for every library. A reference that
soft contact cannot follow falls within a few steps; one that lands gently stays up longer. This is also the
baseline of the residual-action recipe: what the policy starts from.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from hybridopt.gaitlib import GaitLibraryError
from rl_consumer.arguments import check_library, check_speeds, fail
from rl_consumer.config import ActionConfig, EnvConfig
from rl_consumer.env import G1RunEnv
from rl_consumer.evaluate import SpeedResult, eval_config, evaluate, format_results


def playback(
    library: str | Path,
    speeds: list[float],
    envs_per_speed: int = 8,
    seconds: float = 10.0,
    feedforward: bool = True,
    seed: int = 0,
    action_noise: float = 0.0,
    action_scale: float = 1.0,
) -> list[SpeedResult]:
    """The zero-action rollout of ``library`` at each speed (see the module text); with ``action_noise`` the
    actions are N(0, action_noise²) instead, the exploration a policy of that std adds to the reference."""
    if not Path(library).is_file():
        raise FileNotFoundError(f"{library}: no such gait library")
    cfg = EnvConfig(library=str(library), seed=seed)
    cfg.sim.num_threads = 1
    cfg.actions = ActionConfig(mode="residual", scale=action_scale, feedforward=feedforward)
    cfg = eval_config(cfg, speeds, envs_per_speed, seconds, straight=False, push=0.0, from_standing=False)
    env = G1RunEnv(cfg)
    try:
        shape = (env.num_envs, env.num_actions)
        generator = torch.Generator().manual_seed(seed)
        if action_noise > 0:
            return evaluate(env, lambda obs: action_noise * torch.randn(shape, generator=generator), speeds, seconds)
        zeros = torch.zeros(shape)
        return evaluate(env, lambda obs: zeros, speeds, seconds)
    finally:
        env.close()


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("libraries", nargs="+", help="gait libraries (.h5) to compare")
    p.add_argument("--speeds", type=float, nargs="+", default=[1.5, 2.0, 2.5])
    p.add_argument("--envs-per-speed", type=int, default=8)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--no-feedforward", action="store_true", help="PD about q_ref alone, without τ_ff")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--action-noise", type=float, default=0.0, help="actions ~ N(0, STD²) instead of 0")
    p.add_argument("--action-scale", type=float, default=1.0, help="times the G1 action scale 0.25 τmax/kp")
    a = p.parse_args(argv)
    if a.envs_per_speed < 1 or a.seconds <= 0 or a.action_noise < 0 or a.action_scale <= 0:
        p.error("--envs-per-speed must be >= 1, --seconds and --action-scale > 0, --action-noise >= 0")
    for library in a.libraries:  # every library and speed checked before the first minute of simulation
        try:
            check_speeds(check_library(library), a.speeds)
        except (GaitLibraryError, ValueError) as e:
            fail("playback.py", str(e))
    torch.set_num_threads(1)
    for library in a.libraries:
        start = time.perf_counter()
        results = playback(library, a.speeds, a.envs_per_speed, a.seconds, not a.no_feedforward, a.seed,
                           a.action_noise, a.action_scale)  # fmt: skip
        actions = f"a ~ N(0, {a.action_noise:g}²) x {a.action_scale:g} scale" if a.action_noise else "a = 0"
        title = f"{library}: reference through the PD loop, {actions} ({time.perf_counter() - start:.0f} s)"
        print(format_results(results, title), flush=True)


if __name__ == "__main__":
    main()
