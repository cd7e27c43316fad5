"""Evaluate a trained policy in MuJoCo, record a video, export it to ONNX.

    python rl_consumer/play.py RUN_DIR_OR_CHECKPOINT [--speeds 1.5 2.0 2.5 3.0] [--duration 20]
        [--straight] [--push 0.75] [--video run.gif] [--export DIR]
    python rl_consumer/play.py policies/g1_run --eval [--speeds 1.5 2.0 2.5] [--episodes-per-speed 4]
        [--seconds 20] [--no-randomization] [--push 0.5] [--record OUT.npz]

Prints one row per commanded speed (tracking error, survival, flight fraction, output RMS, mean V; lateral drift
and yaw error with the straight-running layer), optionally again under velocity pushes; ``--export`` writes
policy.onnx + policy.json and checks ONNX against torch.
"""

from __future__ import annotations

import ctypes.util
import os

# headless: offscreen rendering through OSMesa (read when mujoco is imported). Only where the library exists: with
# MUJOCO_GL=osmesa and no libOSMesa, `import mujoco` itself fails, and evaluation needs no rendering
if "DISPLAY" not in os.environ and ctypes.util.find_library("OSMesa"):
    os.environ.setdefault("MUJOCO_GL", "osmesa")

import argparse
import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from rsl_rl.runners import OnPolicyRunner

from hybridopt.gaitlib import GaitLibraryError
from rl_consumer.arguments import check_library, check_play_arguments, check_speeds, fail
from rl_consumer.checkpoint import CheckpointError, apply_checkpoint, load_checkpoint
from rl_consumer.config import TrainConfig, load_run_config
from rl_consumer.env import G1RunEnv
from rl_consumer.evaluate import SpeedResult, eval_config, evaluate, format_results
from rl_consumer.export import export_onnx, library_sha256, onnx_torch_difference
from rl_consumer.rollout import EpisodeMetrics, episode_metrics, format_episodes, record
from rl_consumer.train import latest_checkpoint


@dataclass
class PlayReport:
    checkpoint: Path
    results: list[SpeedResult]
    push_results: list[SpeedResult] | None = None
    onnx: Path | None = None
    onnx_max_error: float | None = None
    video: Path | None = None


def load_train_config(checkpoint: Path) -> TrainConfig:
    """The TrainConfig a checkpoint was trained with: the config.json beside it (:func:`load_run_config`)."""
    return load_run_config(checkpoint.parent)


def load_policy(env: G1RunEnv, cfg: TrainConfig, checkpoint: Path | dict) -> torch.nn.Module:
    """The policy of a checkpoint file (read with :func:`rl_consumer.checkpoint.load_checkpoint`: tensors and plain
    data only) or of the dict already read from one."""
    runner = OnPolicyRunner(env, cfg.rsl_rl(), log_dir=None, device="cpu")
    apply_checkpoint(runner, checkpoint if isinstance(checkpoint, dict) else load_checkpoint(checkpoint))
    return runner.get_inference_policy(device="cpu")


def play(
    path: str | Path,
    speeds: list[float] | None = None,
    duration_s: float = 20.0,
    envs_per_speed: int = 2,
    straight: bool = False,
    push: float = 0.0,
    from_standing: bool = False,
    video: str | Path | None = None,
    export_dir: str | Path | None = None,
    library: str | None = None,
) -> PlayReport:
    torch.set_num_threads(1)
    checkpoint = latest_checkpoint(path)
    cfg = load_train_config(checkpoint)
    if library:
        cfg.env.library = library
    speeds = speeds or [1.5, 2.0, 2.5, 3.0]
    # what can be wrong is said before an env is built: the checkpoint (refused unless it is plain data), the
    # library (a G1 one) and the speeds (within it)
    state = load_checkpoint(checkpoint)
    check_speeds(check_library(cfg.env.library), speeds)
    env_cfg = eval_config(cfg.env, speeds, envs_per_speed, duration_s, straight, 0.0, from_standing)
    env = G1RunEnv(env_cfg)
    report = PlayReport(checkpoint=checkpoint, results=[])
    try:
        policy = load_policy(env, cfg, state)
        recorder = None
        if video:
            from rl_consumer.video import VideoRecorder

            recorder = VideoRecorder(env)
        try:
            report.results = evaluate(env, policy, speeds, duration_s, on_step=recorder)
            if recorder is not None:
                report.video = recorder.save(video, fps=1.0 / (env.dt * recorder.every))  # type: ignore[arg-type]
        finally:
            if recorder is not None:
                recorder.close()
        if export_dir:
            report.onnx, _ = export_onnx(policy, env, export_dir)
            report.onnx_max_error = onnx_torch_difference(report.onnx, policy, env.get_observations()["policy"])
    finally:
        env.close()
    if push > 0:
        push_env = G1RunEnv(eval_config(cfg.env, speeds, envs_per_speed, duration_s, straight, push, from_standing))
        try:
            report.push_results = evaluate(push_env, load_policy(push_env, cfg, state), speeds, duration_s)
        finally:
            push_env.close()
    return report


def eval_env_config(cfg: TrainConfig, speeds: list[float], episodes: int, seconds: float, randomize: bool,
                    push: float):  # fmt: skip
    """The env of ``--eval``: one episode per env, straight commands, no observation noise; the physics nominal
    (``--no-randomization``) or drawn from the training's ranges, with pushes of ±``push`` m/s every 2-4 s."""
    env_cfg = eval_config(cfg.env, speeds, episodes, seconds, False, push, False)
    if randomize:
        env_cfg.randomization = copy.deepcopy(cfg.env.randomization)
        env_cfg.randomization.enabled = True
        env_cfg.randomization.push_velocity = push
        env_cfg.randomization.push_interval_s = (2.0, 4.0) if push > 0 else (1e9, 1e9)
    return env_cfg


def evaluate_episodes(
    path: str | Path,
    speeds: list[float],
    episodes: int,
    seconds: float,
    randomize: bool,
    push: float,
    record_to: str | Path | None = None,
    library: str | None = None,
) -> tuple[Path, list[EpisodeMetrics]]:
    """``--eval``: every episode in parallel, recorded at the physics rate; one row of metrics per episode. With
    ``library``, on that gait library instead of the one in the run's config.json."""
    torch.set_num_threads(1)
    checkpoint = latest_checkpoint(path)
    cfg = load_train_config(checkpoint)
    state = load_checkpoint(checkpoint)
    if library:
        cfg.env.library = library
    check_speeds(check_library(cfg.env.library), speeds)
    step_s = cfg.env.sim.policy_dt
    steps = seconds / step_s  # an episode is a whole number of policy steps, judged as lasting that long
    if steps < 1 or abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        raise ValueError(f"--seconds {seconds:g}: expected a whole number of policy steps of {step_s:g} s")
    env = G1RunEnv(eval_env_config(cfg, speeds, episodes, seconds, randomize, push))
    try:
        # each episode's masses as it starts (an env that ends is reset, and randomized anew, after its episode)
        get_model = getattr(env.backend, "get_model", None)
        models = [get_model(e) for e in range(env.num_envs)] if get_model else []
        rollout = record(env, load_policy(env, cfg, state), seconds)
        if models:
            rollout.body_mass = np.stack([m.body_mass for m in models])
            rollout.body_ipos = np.stack([m.body_ipos for m in models])
        rollout.provenance = {
            "checkpoint": str(checkpoint),
            "library": str(cfg.env.library),
            "library_sha256": library_sha256(cfg.env.library),
            "physics": "randomized" if randomize else "nominal",
            "push_mps": f"{push:g}",
            "seed": str(cfg.env.seed),
        }
        if record_to:
            rollout.save(record_to)
        return checkpoint, episode_metrics(rollout, env.task.model, env.task.foot_bodies)
    finally:
        env.close()


def record_path_problem(path: Path) -> str | None:
    """What keeps a rollout from being written to ``path``, or None."""
    if path.suffix != ".npz":
        return "a rollout is written as .npz"
    parent = next((p for p in path.parents if p.exists()), Path("."))
    if path.exists() and not path.is_file():
        return "exists and is not a file"
    if not parent.is_dir():
        return f"{parent} is not a directory"
    return None


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("path", help="run directory (latest model_*.pt) or checkpoint file")
    p.add_argument("--speeds", type=float, nargs="+", default=None)
    p.add_argument("--duration", type=float, default=20.0, help="seconds per evaluation episode")
    p.add_argument("--envs-per-speed", type=int, default=2)
    p.add_argument("--straight", action="store_true", help="straight-running PD layer in the loop")
    p.add_argument("--push", type=float, default=0.0, help="also evaluate under ±PUSH m/s velocity impulses")
    p.add_argument("--from-standing", action="store_true", help="start from the default pose, not the gait")
    p.add_argument("--video", default=None, help="write an animated GIF of environment 0")
    p.add_argument("--export", default=None, help="directory for policy.onnx and policy.json")
    p.add_argument("--library", default=None, help="override the library recorded in config.json")
    p.add_argument("--eval", action="store_true",
                   help="one row per episode, recorded at the physics rate (with --episodes-per-speed, --seconds, "
                        "--no-randomization, --push, --record)")  # fmt: skip
    p.add_argument("--episodes-per-speed", type=int, default=None, help="--eval: episodes per speed (default 4)")
    p.add_argument("--seconds", type=float, default=None, help="--eval: seconds per episode (default 20)")
    p.add_argument("--no-randomization", action="store_true", help="--eval: nominal physics")
    p.add_argument("--record", default=None, metavar="OUT.npz", help="--eval: write the rollout")
    a = p.parse_args(argv)
    check_play_arguments(a)
    if a.eval:
        speeds = a.speeds or [1.5, 2.0, 2.5]
        episodes = 4 if a.episodes_per_speed is None else a.episodes_per_speed
        seconds = 20.0 if a.seconds is None else a.seconds
        if a.record is not None:  # checked before minutes of rollout, not after
            wrong = record_path_problem(Path(a.record))
            if wrong is not None:
                fail("play.py", f"--record {a.record}: {wrong}")
        try:
            randomize = not a.no_randomization
            checkpoint, metrics = evaluate_episodes(
                a.path, speeds, episodes, seconds, randomize, a.push, a.record, a.library
            )
        except (CheckpointError, GaitLibraryError, OSError, ValueError) as e:
            fail("play.py", str(e))
        physics = "nominal physics" if a.no_randomization else "randomized physics"
        pushes = f", ±{a.push:g} m/s pushes" if a.push else ""
        on = f", library {a.library}" if a.library else ""
        print(f"{checkpoint}: {len(metrics)} episodes of {seconds:g} s, {physics}{pushes}{on}")
        print(format_episodes(metrics, seconds))
        if a.record:
            print(f"rollout: {a.record}")
        return
    try:
        report = play(
            a.path, a.speeds, a.duration, a.envs_per_speed, a.straight, a.push, a.from_standing, a.video, a.export,
            a.library,
        )  # fmt: skip
    except (CheckpointError, GaitLibraryError, FileNotFoundError, ValueError) as e:
        fail("play.py", str(e))
    print(format_results(report.results, f"{report.checkpoint} ({'straight running' if a.straight else 'open loop'})"))
    if report.push_results:
        print(format_results(report.push_results, f"under ±{a.push} m/s pushes every 2-4 s"))
    if report.video:
        print(f"video: {report.video}")
    if report.onnx:
        print(f"exported {report.onnx} (+ .json); max |ONNX - torch| = {report.onnx_max_error:.2e}")


if __name__ == "__main__":
    main()
