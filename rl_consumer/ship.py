"""Ship a trained run as a policy folder: ``python rl_consumer/ship.py RUN_DIR policies/g1_run``.

Writes the policy folder whole or not at all: everything is made in a temporary folder beside it, which then takes
its place (an existing folder only with ``--replace``; never the run directory itself). It holds:

- the run's latest checkpoint ``model_<it>.pt`` and its ``config.json`` (``play.py policies/g1_run`` and
  ``train.py --resume policies/g1_run`` read them as they read a run directory);
- ``policy.onnx`` with its metadata inside and beside it (``policy.json``), checked against torch;
- ``learning_curves.png`` from the run's tensorboard log;
- ``training.md``: policy steps, wall hours of training, the machine and the recipe.

The tensorboard log itself stays in the run directory: it is for the person training, not for the user.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import shutil
from pathlib import Path

import torch

from hybridopt.folders import staged_folder
from hybridopt.gaitlib import GaitLibraryError
from rl_consumer.arguments import fail
from rl_consumer.checkpoint import CheckpointError, load_checkpoint
from rl_consumer.config import load_run_config, to_dict
from rl_consumer.curves import curves, plot, training_seconds
from rl_consumer.env import G1RunEnv
from rl_consumer.export import export_onnx, library_sha256, onnx_torch_difference
from rl_consumer.play import load_policy
from rl_consumer.train import latest_checkpoint


class ShipError(ValueError):
    """A run that cannot be shipped, or a destination it may not be shipped to; the message names which."""


def ship(run_dir: str | Path, out_dir: str | Path, note: str = "", replace: bool = False) -> Path:
    """Copy, export and describe the run's latest checkpoint (or the checkpoint ``run_dir`` names) into
    ``out_dir``; returns the checkpoint written. ``out_dir`` must not exist yet unless ``replace``."""
    checkpoint = latest_checkpoint(run_dir)  # or the checkpoint file given
    run_dir, out = checkpoint.parent.resolve(), Path(out_dir).resolve()
    if out == run_dir or out.is_relative_to(run_dir) or run_dir.is_relative_to(out):
        raise ShipError(f"{out_dir}: the policy folder and the run directory {run_dir} must not hold one another")
    if out.exists() and not out.is_dir():
        raise ShipError(f"{out_dir}: exists and is not a folder")
    if out.exists() and any(out.iterdir()) and not replace:
        raise ShipError(f"{out_dir}: exists; pass --replace to replace it by this run's policy")
    cfg = load_run_config(run_dir)
    state = load_checkpoint(checkpoint)
    data = curves(run_dir)
    if not data:
        raise ShipError(f"{run_dir}: no tensorboard log to draw the learning curves and time the training from")
    out.parent.mkdir(parents=True, exist_ok=True)
    with staged_folder(out) as staging:
        _write_policy(staging, checkpoint, cfg, state, data, note)
    return out / checkpoint.name


def _write_policy(out: Path, checkpoint: Path, cfg, state: dict, data: dict, note: str) -> None:
    run_dir = checkpoint.parent
    shutil.copy2(checkpoint, out / checkpoint.name)
    (out / "config.json").write_text(json.dumps(to_dict(cfg), indent=2))
    env_cfg = copy.deepcopy(cfg.env)
    env_cfg.num_envs, env_cfg.randomization.enabled, env_cfg.sim.compile = 2, False, False
    env = G1RunEnv(env_cfg)
    try:
        policy = load_policy(env, cfg, state)
        onnx_path, _ = export_onnx(policy, env, out)
        error = onnx_torch_difference(onnx_path, policy, env.get_observations()["policy"])
    finally:
        env.close()
    iteration = int(state["iter"])
    steps = (iteration + 1) * cfg.num_steps_per_env * cfg.env.num_envs
    hours = training_seconds(run_dir) / 3600
    plot(data, out / "learning_curves.png", f"{run_dir.name}: {iteration + 1} iterations, {steps / 1e6:.1f}M steps")
    (out / "training.md").write_text(_training_md(cfg, checkpoint, iteration, steps, hours, error, note))


def _training_md(cfg, checkpoint: Path, iteration: int, steps: int, hours: float, onnx_error: float, note: str) -> str:
    env, ppo, policy = cfg.env, cfg.ppo, cfg.policy
    threads = env.sim.num_threads or "one per core"
    rows = [
        ("checkpoint", f"`{checkpoint.name}` (iteration {iteration})"),
        ("policy steps", f"{steps:,} ({iteration + 1} iterations × {cfg.num_steps_per_env} steps × "
                         f"{env.num_envs} envs)"),
        ("wall time training", f"{hours:.2f} h (pauses between sittings left out)"),
        ("machine", f"{platform.machine()}, {os.cpu_count()} CPU cores, {platform.system()}, "
                    f"torch {torch.__version__}, physics threads {threads}"),
        ("library", f"`{Path(env.library).name}`, sha256 `{library_sha256(env.library)}`"),
        ("recipe", f"`{cfg.recipe}`: actions {env.actions.mode} (scale {env.actions.scale} × 0.25 τmax/kp, "
                   f"feed-forward {env.actions.feedforward}), reference state init "
                   f"{env.init.reference_state_probability}, vx {list(env.commands.vx_range)} m/s, randomization "
                   f"{'on' if env.randomization.enabled else 'off'}"),
        ("PPO", f"init std {policy.init_std}, zero output layer {policy.zero_output}, "
                f"hidden {list(policy.hidden_dims)}, entropy {ppo.entropy_coef}, desired KL {ppo.desired_kl}, "
                f"{ppo.num_learning_epochs} epochs × {ppo.num_mini_batches} mini-batches, "
                f"lr {ppo.learning_rate} ({ppo.schedule})"),
        ("rewards", f"CLF decay {'on' if env.rewards.clf_decay else 'off'}, η_max {env.rewards.clf.eta_max}, "
                    f"η̇_max {env.rewards.clf.eta_dot_max}, forward-speed reward weight "
                    f"{env.rewards.weights.velocity_tracking} (0 in the paper)"),
        ("ONNX", f"`policy.onnx`, max abs(ONNX − torch) = {onnx_error:.1e} on the first observations"),
    ]  # fmt: skip
    table = "\n".join(f"| {key} | {value} |" for key, value in rows)
    return f"""# G1 running policy: how it was trained

| | |
|---|---|
{table}

Reproduce: `python rl_consumer/train.py` with the settings above (all of them are in `config.json`). Continue
the run it came from with `python rl_consumer/train.py --resume RUN_DIR --iterations N`.

{note}
"""


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir", help="a train.py run directory (its latest checkpoint is shipped) or a checkpoint in one")
    p.add_argument("out_dir", help="the policy folder, e.g. policies/g1_run")
    p.add_argument("--note", default="", help="a paragraph appended to training.md")
    p.add_argument("--replace", action="store_true", help="replace an existing policy folder")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    try:
        shipped = ship(a.run_dir, a.out_dir, a.note, a.replace)
    except (ShipError, CheckpointError, FileNotFoundError, GaitLibraryError) as e:
        fail("ship.py", str(e))
    print(f"shipped {shipped}")


if __name__ == "__main__":
    main()
