"""Train the G1 running policy with rsl-rl's PPO: ``python rl_consumer/train.py [--num-envs N ...]``.

The defaults train a real policy on this machine's CPUs (64 environments, 5000 iterations of 24 steps each,
the paper's PPO settings); small values make a smoke run. The run directory gets tensorboard logs, rsl-rl
checkpoints ``model_<it>.pt`` and ``config.json`` (the full TrainConfig), which ``play.py`` reads back.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import shutil
import time
from pathlib import Path

import torch

from hybridopt.client import LibraryClient, LibraryClientError, is_url
from hybridopt.gaitlib import GaitLibraryError
from rl_consumer.arguments import check_library, check_train_arguments, fail
from rl_consumer.backend import BACKENDS
from rl_consumer.checkpoint import CheckpointError, apply_checkpoint, load_checkpoint
from rl_consumer.config import DEFAULT_LIBRARY, RECIPES, TrainConfig, apply_recipe, load_run_config, to_dict
from rl_consumer.distributed import DistributedRunner, global_rank, rank_device, world_size
from rl_consumer.env import G1RunEnv
from rl_consumer.policy_init import zero_output_layer


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = build_parser()
    args = p.parse_args(argv)
    args.given = given_flags(argv)
    if is_url(args.library):  # a served library: its file, cached by sha256, is what the env reads
        try:
            args.library = str(LibraryClient(args.library).fetch())
        except LibraryClientError as e:
            fail("train.py", str(e))
    check_train_arguments(args)
    return args


def given_flags(argv: list[str] | None) -> set[str]:
    """The options given on the command line (as their ``dest``), whatever their value: one given equal to its
    default is given all the same."""
    p = build_parser()
    for action in p._actions:
        action.default = argparse.SUPPRESS
    return set(vars(p.parse_args(argv)))


def build_parser() -> argparse.ArgumentParser:
    d = TrainConfig()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--library", default=str(DEFAULT_LIBRARY),
                   help="gait library (HDF5), or a served one: http://HOST:PORT/libraries/NAME")  # fmt: skip
    p.add_argument("--recipe", default="paper", choices=sorted(RECIPES),
                   help="the learning setup (rl_consumer/config.py: RECIPES); flags below override it")  # fmt: skip
    p.add_argument("--num-envs", type=int, default=None, help=f"default: the recipe's ({d.env.num_envs} for paper)")
    p.add_argument("--iterations", type=int, default=d.iterations)
    p.add_argument("--steps-per-env", type=int, default=d.num_steps_per_env)
    p.add_argument("--seed", type=int, default=d.env.seed)
    p.add_argument("--log-dir", default=d.log_dir, help="runs are written to LOG_DIR/<time>_<run-name>")
    p.add_argument("--run-name", default="")
    p.add_argument("--resume", default=None, metavar="RUN_DIR_OR_CHECKPOINT",
                   help="continue a run in its own directory with its config.json: the latest (or the given) "
                        "checkpoint's weights, optimizer, normalizer and iteration; --iterations more")  # fmt: skip
    p.add_argument("--save-interval", type=int, default=d.save_interval)
    p.add_argument("--threads", type=int, default=0, help="physics threads (0: one per CPU core)")
    p.add_argument("--device", default="cpu", help="cpu or cuda:K (under torchrun: each rank its cuda:LOCAL_RANK)")
    p.add_argument("--backend", default="cpu", choices=BACKENDS,
                   help='physics: C MuJoCo (CPU), or mujoco-warp on --device (pip install -e ".[warp]")')  # fmt: skip
    p.add_argument("--no-clf-decay", action="store_true", help="tracking-only reward (the paper's ablation)")
    p.add_argument("--no-randomization", action="store_true")
    p.add_argument("--no-compile", action="store_true", help="run the env's tensor work eagerly (not compiled)")
    p.add_argument("--interpolate", action="store_true", help="interpolate gaits instead of the nearest one")
    p.add_argument("--hidden-dims", type=int, nargs="+", default=None, help="default: the recipe's")
    # the recipe's learning settings, one flag each, for comparing recipes on one budget (default: the recipe's)
    p.add_argument("--init-std", type=float, default=None, help="the policy's initial action std")
    p.add_argument("--entropy-coef", type=float, default=None)
    p.add_argument("--desired-kl", type=float, default=None, help="the adaptive learning rate's KL target")
    p.add_argument("--mini-batches", type=int, default=None, help="PPO mini-batches per epoch")
    p.add_argument("--epochs", type=int, default=None, help="PPO epochs per update")
    p.add_argument("--action-scale", type=float, default=None, help="times the G1 action scale 0.25 τmax/kp")
    p.add_argument("--max-clf-value", type=float, default=None, help="end an episode whose V exceeds this")
    p.add_argument("--clf-width", type=float, default=None, metavar="ETA_MAX",
                   help="the CLF kernels' error scale η_max, η̇_max = 2 η_max (smaller: tracking weighs more)")
    p.add_argument("--velocity-reward", type=float, default=None, metavar="WEIGHT",
                   help="weight of the (ours, not the paper's) forward-speed tracking reward")  # fmt: skip
    return p


def make_config(args: argparse.Namespace) -> TrainConfig:
    cfg = apply_recipe(TrainConfig(), args.recipe)
    cfg.env.library = str(args.library)
    if args.num_envs is not None:
        cfg.env.num_envs = args.num_envs
    cfg.env.seed = args.seed
    cfg.env.device = rank_device(args.device)
    cfg.env.sim.backend = args.backend
    cfg.env.sim.num_threads = args.threads
    cfg.env.rewards.clf_decay = not args.no_clf_decay
    cfg.env.randomization.enabled = not args.no_randomization
    cfg.env.sim.compile = not args.no_compile
    cfg.env.commands.interpolate = args.interpolate
    if args.hidden_dims is not None:
        cfg.policy.hidden_dims = tuple(args.hidden_dims)
    _apply_overrides(cfg, args)
    cfg.iterations = args.iterations
    cfg.num_steps_per_env = args.steps_per_env
    cfg.save_interval = args.save_interval
    cfg.log_dir = str(args.log_dir)
    cfg.run_name = args.run_name or f"{args.recipe}_{'tracking_only' if args.no_clf_decay else 'clf'}"
    return cfg


def _apply_overrides(cfg: TrainConfig, args: argparse.Namespace) -> None:
    """The learning-setting flags given (not None) over the recipe's values."""
    overrides = [
        (cfg.policy, "init_std", args.init_std),
        (cfg.ppo, "entropy_coef", args.entropy_coef),
        (cfg.ppo, "desired_kl", args.desired_kl),
        (cfg.ppo, "num_mini_batches", args.mini_batches),
        (cfg.ppo, "num_learning_epochs", args.epochs),
        (cfg.env.terminations, "max_clf_value", args.max_clf_value),
    ]
    for section, name, value in overrides:
        if value is not None:
            setattr(section, name, value)
    if args.velocity_reward is not None:
        cfg.env.rewards.weights.velocity_tracking = args.velocity_reward
    if args.clf_width is not None:
        cfg.env.rewards.clf.eta_max, cfg.env.rewards.clf.eta_dot_max = args.clf_width, 2 * args.clf_width
    if args.action_scale is not None:
        cfg.env.actions = dataclasses.replace(cfg.env.actions, scale=args.action_scale)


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
    # under torchrun every rank simulates its own environments (their own draws: the seed plus the rank) and rank 0
    # alone writes the run directory
    rank = global_rank()
    env_cfg = dataclasses.replace(cfg.env, seed=cfg.env.seed + rank) if rank else cfg.env
    env = G1RunEnv(env_cfg)
    log_dir = Path(log_dir or run_dir(cfg))
    new_run = not log_dir.exists()
    try:
        if rank == 0:
            log_dir.mkdir(parents=True, exist_ok=True)
            (log_dir / "config.json").write_text(json.dumps(to_dict(cfg), indent=2))
        runner = DistributedRunner(env, cfg.rsl_rl(), log_dir=str(log_dir) if rank == 0 else None,
                                   device=cfg.env.device)  # fmt: skip
        if cfg.policy.zero_output:
            zero_output_layer(runner.alg.actor)
        if state is not None:
            apply_checkpoint(runner, state)
            print(f"resumed from {resume} (iteration {runner.current_learning_iteration})")
        ranks = f" x {world_size()} ranks" if world_size() > 1 else ""
        print(
            f"training {cfg.iterations} iterations x {cfg.num_steps_per_env} steps x {cfg.env.num_envs} envs{ranks} "
            f"({cfg.env.sim.backend} physics, {cfg.env.device}) on {cfg.env.library} -> {log_dir}",
            flush=True,
        )
        runner.learn(num_learning_iterations=cfg.iterations, init_at_random_ep_len=True)
    except KeyboardInterrupt:  # a new run stopped before its first checkpoint has nothing to keep
        if rank == 0 and new_run and log_dir.is_dir() and not _checkpoints(log_dir):
            shutil.rmtree(log_dir, ignore_errors=True)
        raise
    finally:
        env.close()
    return log_dir


CHECKPOINT_NAME = re.compile(r"model_(\d+)\.pt")


def latest_checkpoint(path: str | Path) -> Path:
    """The highest-iteration ``model_<it>.pt`` in a run directory (or the file itself); other files, such as a
    ``model_best.pt`` of the user's, are not checkpoints of the run."""
    path = Path(path)
    if path.is_file():
        return path
    if not path.is_dir():
        raise FileNotFoundError(f"{path}: no such run directory or checkpoint file")
    numbered = _checkpoints(path)
    if not numbered:
        raise FileNotFoundError(f"no model_<iteration>.pt in {path}")
    return max(numbered)[1]


def _checkpoints(run: Path) -> list[tuple[int, Path]]:
    return [(int(m[1]), p) for p in run.iterdir() if (m := CHECKPOINT_NAME.fullmatch(p.name)) and p.is_file()]


# settings a resumed run may change, as a curriculum does (its config.json then says what it trains with now)
RESUME_OVERRIDES = (
    "entropy_coef", "desired_kl", "mini_batches", "epochs", "max_clf_value", "clf_width", "velocity_reward",
)  # fmt: skip


def resume_config(path: str | Path, args: argparse.Namespace) -> tuple[TrainConfig, Path]:
    """The config of the run that ``path`` (a run directory or one of its checkpoints) belongs to, set to train
    ``args.iterations`` more, and the checkpoint to continue from. A run is resumed as it was configured (recipe,
    env and PPO settings from its config.json), except for the physics threads (a property of the machine it now
    runs on, and so are ``--device``, ``--backend`` and ``--no-compile`` when given) and the learning settings in
    RESUME_OVERRIDES or ``--no-randomization`` given on the command line, which are printed."""
    checkpoint = latest_checkpoint(path)
    cfg = load_run_config(checkpoint.parent)
    cfg.iterations = args.iterations
    cfg.env.sim.num_threads = args.threads
    given = getattr(args, "given", set())
    if "device" in given:  # the machine it now runs on, as the threads are
        cfg.env.device = rank_device(args.device)
    if "backend" in given:
        cfg.env.sim.backend = args.backend
    if "no_compile" in given:
        cfg.env.sim.compile = False
    changed = {name: getattr(args, name) for name in RESUME_OVERRIDES if getattr(args, name, None) is not None}
    if changed:  # the policy's initial std and the action scale are the trained policy's: not changed here
        given = {**dict.fromkeys(RESUME_OVERRIDES), **changed}
        _apply_overrides(cfg, argparse.Namespace(init_std=None, action_scale=None, **given))
        print("changed on resume: " + ", ".join(f"--{k.replace('_', '-')} {v}" for k, v in changed.items()))
    if args.no_randomization and cfg.env.randomization.enabled:  # a curriculum's last step: the nominal robot
        cfg.env.randomization.enabled = False
        print("changed on resume: --no-randomization")
    return cfg, checkpoint


# what a resumed run keeps from its config.json: given on the command line with --resume, they are refused rather
# than silently not applied (the library: unless it is the run's own)
KEPT_ON_RESUME = (
    "library", "recipe", "num_envs", "steps_per_env", "seed", "run_name", "save_interval", "no_clf_decay",
    "interpolate", "hidden_dims", "init_std", "action_scale",
)  # fmt: skip


def refused_on_resume(cfg: TrainConfig, args: argparse.Namespace) -> list[str]:
    """The flags of :data:`KEPT_ON_RESUME` given with ``--resume``, as they were typed."""
    refused = [k for k in KEPT_ON_RESUME if k in args.given]
    if "library" in refused and Path(args.library).resolve() == Path(cfg.env.library).resolve():
        refused.remove("library")
    return ["--" + k.replace("_", "-") for k in refused]


def resume_log_dir(checkpoint: Path, cfg: TrainConfig, args: argparse.Namespace) -> Path:
    """Where a resumed run writes: its own run directory, unless ``--log-dir`` is given or the checkpoint is a
    shipped policy folder's (ship.py's ``training.md`` beside it), whose files are not a run's to add to: then a
    new run directory under the log directory."""
    if "log_dir" in args.given or (checkpoint.parent / "training.md").exists():
        cfg.log_dir = args.log_dir
        return run_dir(cfg)
    return checkpoint.parent


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    logs = Path(args.log_dir)
    if logs.exists() and not logs.is_dir():
        fail("train.py", f"--log-dir {logs}: exists and is not a directory")
    log_dir, resume = None, None
    try:
        if args.resume:
            cfg, checkpoint = resume_config(args.resume, args)
            refused = refused_on_resume(cfg, args)
            if refused:
                flags = ", ".join(refused)
                fail("train.py", f"{flags}: a resumed run keeps its own (config.json); start a new run to change it")
            check_library(cfg.env.library)
            log_dir, resume = resume_log_dir(checkpoint, cfg, args), str(checkpoint)
        else:
            cfg = make_config(args)
    except (CheckpointError, FileNotFoundError, GaitLibraryError, ValueError) as e:
        fail("train.py", str(e))
    try:
        train(cfg, resume=resume, log_dir=log_dir)
    except (CheckpointError, GaitLibraryError) as e:  # what train reads before it trains: a training bug stays one
        fail("train.py", str(e))
    except KeyboardInterrupt:
        fail("train.py", "interrupted (SIGINT); stopped, the last checkpoint written is kept", code=130)


if __name__ == "__main__":
    main()
