"""Train the G1 running policy with rsl-rl's PPO: ``python rl_consumer/train.py [--num-envs N ...]``.

The defaults train a real policy on this machine's CPUs (64 environments, 5000 iterations of 24 steps each,
the paper's PPO settings); small values make a smoke run. The run directory gets tensorboard logs, rsl-rl
checkpoints ``model_<it>.pt`` and ``config.json`` (the full TrainConfig), which ``play.py`` reads back.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from rsl_rl.runners import OnPolicyRunner

from rl_consumer.arguments import check_train_arguments, fail
from rl_consumer.checkpoint import CheckpointError, apply_checkpoint, load_checkpoint
from rl_consumer.config import DEFAULT_LIBRARY, TrainConfig, to_dict
from rl_consumer.env import G1RunEnv


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    d = TrainConfig()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--library", default=str(DEFAULT_LIBRARY), help="gait library (HDF5)")
    p.add_argument("--num-envs", type=int, default=d.env.num_envs)
    p.add_argument("--iterations", type=int, default=d.iterations)
    p.add_argument("--steps-per-env", type=int, default=d.num_steps_per_env)
    p.add_argument("--seed", type=int, default=d.env.seed)
    p.add_argument("--log-dir", default=d.log_dir, help="runs are written to LOG_DIR/<time>_<run-name>")
    p.add_argument("--run-name", default="")
    p.add_argument("--resume", default=None, help="checkpoint (model_<it>.pt) to continue from")
    p.add_argument("--save-interval", type=int, default=d.save_interval)
    p.add_argument("--threads", type=int, default=0, help="physics threads (0: one per CPU core)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--no-clf-decay", action="store_true", help="tracking-only reward (the paper's ablation)")
    p.add_argument("--no-randomization", action="store_true")
    p.add_argument("--no-compile", action="store_true", help="run the env's tensor work eagerly (not compiled)")
    p.add_argument("--interpolate", action="store_true", help="interpolate gaits instead of the nearest one")
    p.add_argument("--hidden-dims", type=int, nargs="+", default=list(d.policy.hidden_dims))
    args = p.parse_args(argv)
    check_train_arguments(args)
    return args


def make_config(args: argparse.Namespace) -> TrainConfig:
    cfg = TrainConfig()
    cfg.env.library = str(args.library)
    cfg.env.num_envs = args.num_envs
    cfg.env.seed = args.seed
    cfg.env.device = args.device
    cfg.env.sim.num_threads = args.threads
    cfg.env.rewards.clf_decay = not args.no_clf_decay
    cfg.env.randomization.enabled = not args.no_randomization
    cfg.env.sim.compile = not args.no_compile
    cfg.env.commands.interpolate = args.interpolate
    cfg.policy.hidden_dims = tuple(args.hidden_dims)
    cfg.iterations = args.iterations
    cfg.num_steps_per_env = args.steps_per_env
    cfg.save_interval = args.save_interval
    cfg.log_dir = str(args.log_dir)
    cfg.run_name = args.run_name or ("tracking_only" if args.no_clf_decay else "clf")
    return cfg


def run_dir(cfg: TrainConfig) -> Path:
    return Path(cfg.log_dir) / f"{time.strftime('%Y-%m-%d_%H-%M-%S')}_{cfg.run_name}"


def train(cfg: TrainConfig, resume: str | None = None, log_dir: Path | None = None) -> Path:
    """Build the env and the runner, train, and return the run directory (last checkpoint inside).

    The checkpoint to resume from is read first (tensors and plain data only, :mod:`rl_consumer.checkpoint`), and
    the run directory is made only once the env is built: a run that cannot start leaves nothing behind."""
    if cfg.env.device == "cpu":
        torch.set_num_threads(1)  # the default thread count made an MLP update 35x slower on 2 cores
    torch.manual_seed(cfg.env.seed)
    state = load_checkpoint(resume, map_location=cfg.env.device) if resume else None
    env = G1RunEnv(cfg.env)
    try:
        log_dir = Path(log_dir or run_dir(cfg))
        log_dir.mkdir(parents=True, exist_ok=True)
        (log_dir / "config.json").write_text(json.dumps(to_dict(cfg), indent=2))
        runner = OnPolicyRunner(env, cfg.rsl_rl(), log_dir=str(log_dir), device=cfg.env.device)
        if state is not None:
            apply_checkpoint(runner, state)
            print(f"resumed from {resume} (iteration {runner.current_learning_iteration})")
        print(
            f"training {cfg.iterations} iterations x {cfg.num_steps_per_env} steps x {cfg.env.num_envs} envs "
            f"on {cfg.env.library} -> {log_dir}",
            flush=True,
        )
        runner.learn(num_learning_iterations=cfg.iterations, init_at_random_ep_len=True)
    finally:
        env.close()
    return log_dir


def latest_checkpoint(path: str | Path) -> Path:
    """The highest-iteration model_<it>.pt in a run directory (or the file itself)."""
    path = Path(path)
    if path.is_file():
        return path
    models = sorted(path.glob("model_*.pt"), key=lambda p: int(p.stem.split("_")[1]))
    if not models:
        raise FileNotFoundError(f"no model_*.pt in {path}")
    return models[-1]


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    try:
        train(make_config(args), resume=args.resume)
    except CheckpointError as e:
        fail("train.py", str(e))


if __name__ == "__main__":
    main()
