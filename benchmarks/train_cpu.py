"""Train on this machine's CPUs for a fixed wall-clock budget and plot the learning curves (not run in CI).

Runs rl_consumer's PPO training (train.py's recipe and flags) until the budget is spent, saves the last checkpoint,
then reads the run's tensorboard log and writes one PNG: total reward, episode length, every reward term, mean
V and the forward-velocity error per iteration. Prints throughput and first/last values of each curve.

    python benchmarks/train_cpu.py [--minutes 10] [--out DIR] [train.py's flags: --recipe residual --num-envs 64
                                    --library PATH --no-clf-decay --no-randomization --threads 1 ...]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch
from rsl_rl.runners import OnPolicyRunner

from rl_consumer.config import DEFAULT_LIBRARY, REPO_ROOT, TrainConfig, to_dict
from rl_consumer.curves import curves, plot
from rl_consumer.env import G1RunEnv
from rl_consumer.policy_init import zero_output_layer
from rl_consumer.synthetic import cached_synthetic_library
from rl_consumer.train import make_config, parse_args


class BudgetSpentError(Exception):
    """Raised after the iteration that used up the wall-clock budget, to leave rsl-rl's learn loop."""


def train_for(cfg: TrainConfig, seconds: float, log_dir: Path) -> tuple[int, float]:
    """Train until `seconds` have passed (checked after each iteration); returns (iterations, seconds)."""
    import json

    torch.set_num_threads(1)
    torch.manual_seed(cfg.env.seed)
    log_dir.mkdir(parents=True, exist_ok=True)
    (log_dir / "config.json").write_text(json.dumps(to_dict(cfg), indent=2))
    env = G1RunEnv(cfg.env)
    runner = OnPolicyRunner(env, cfg.rsl_rl(), log_dir=str(log_dir), device="cpu")
    if cfg.policy.zero_output:
        zero_output_layer(runner.alg.actor)
    start = time.perf_counter()
    log = runner.logger.log

    def log_and_check(*args, **kwargs) -> None:
        log(*args, **kwargs)
        if time.perf_counter() - start > seconds:
            raise BudgetSpentError

    runner.logger.log = log_and_check  # type: ignore[method-assign]
    try:
        runner.learn(num_learning_iterations=10**9, init_at_random_ep_len=True)
    except BudgetSpentError:
        pass
    finally:
        elapsed = time.perf_counter() - start
        runner.save(str(log_dir / f"model_{runner.current_learning_iteration}.pt"))
        if runner.logger.writer is not None:
            runner.logger.writer.flush()
            runner.logger.writer.close()
        env.close()
    return runner.current_learning_iteration + 1, elapsed


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], epilog="every other flag is train.py's (--recipe, --num-envs, ...)"
    )
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--out", default=str(REPO_ROOT / "benchmarks" / "out" / "train_cpu"))
    a, rest = p.parse_known_args()
    if not a.minutes > 0:
        p.error(f"--minutes: expected > 0, got {a.minutes}")
    library = Path(DEFAULT_LIBRARY)
    if "--library" not in rest and not library.is_file():
        rest += ["--library", str(cached_synthetic_library(Path(tempfile.gettempdir())))]
    cfg = make_config(parse_args(rest))
    cfg.save_interval = 50
    library = Path(cfg.env.library)
    out = Path(a.out)
    log_dir = out / f"{time.strftime('%Y-%m-%d_%H-%M-%S')}_{cfg.run_name}"
    iterations, seconds = train_for(cfg, 60 * a.minutes, log_dir)
    data = curves(log_dir)
    steps = iterations * cfg.num_steps_per_env * cfg.env.num_envs
    title = (
        f"{library.name}, {cfg.env.num_envs} envs, {iterations} iterations, {steps} steps in {seconds / 60:.1f} min "
        f"({steps / seconds:.0f} steps/s), {cfg.run_name}"
    )
    png = log_dir / "learning_curves.png"
    tags = plot(data, png, title)
    print(title)
    print(f"{'curve':<32} {'first':>10} {'last':>10}")
    for tag in tags:
        values = data[tag][1]
        print(f"{tag:<32} {values[0]:10.4f} {values[-1]:10.4f}")
    print(f"learning curves: {png}")
    print(f"checkpoint: {log_dir} (play it: python rl_consumer/play.py {log_dir})")


if __name__ == "__main__":
    main()
