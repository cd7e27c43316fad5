"""End to end: `python rl_consumer/train.py` runs 2 PPO iterations on a few environments and writes a checkpoint
that play.py loads and evaluates; the exported ONNX policy equals the torch policy; play.py writes a video."""

from __future__ import annotations

import ctypes.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from rl_consumer.config import REPO_ROOT
from rl_consumer.export import onnx_torch_difference
from rl_consumer.play import load_policy, load_train_config, play
from rl_consumer.synthetic import cached_synthetic_library


def _run(args: list[str], **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, *args],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1", **env},
    )


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    library = cached_synthetic_library(tmp_path_factory.getbasetemp())
    logs = tmp_path_factory.mktemp("logs")
    args = ["rl_consumer/train.py", "--library", str(library), "--num-envs", "4", "--iterations", "2"]
    done = _run([*args, "--log-dir", str(logs), "--run-name", "smoke", "--threads", "2"])
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "Learning iteration 1/2" in done.stdout  # progress output
    (run,) = logs.iterdir()
    return run


def test_training_writes_checkpoints_logs_and_config(run_dir):
    assert (run_dir / "model_1.pt").is_file()
    assert list(run_dir.glob("events.out.tfevents.*")), "no tensorboard log"
    cfg = load_train_config(run_dir / "model_1.pt")
    assert cfg.env.num_envs == 4 and cfg.iterations == 2
    assert cfg.policy.hidden_dims == (512, 256, 128) and cfg.ppo.entropy_coef == 0.008
    saved = torch.load(run_dir / "model_1.pt", weights_only=False)
    assert saved["iter"] == 1 and "actor_state_dict" in saved


def test_play_evaluates_the_checkpoint_and_exports_onnx(run_dir, tmp_path):
    speeds = [1.5, 2.5]
    report = play(run_dir, speeds=speeds, duration_s=1.0, envs_per_speed=1, export_dir=tmp_path, straight=True)
    assert report.checkpoint.name == "model_1.pt"
    assert [r.speed for r in report.results] == speeds
    full = round(1.0 / load_train_config(run_dir / "model_1.pt").env.sim.policy_dt)  # the second's policy steps
    for r in report.results:
        # one env per speed: it lived a whole number of policy steps, survived iff it lived all of them, and was in
        # flight on a whole number of those steps
        steps = r.survival_time_s * full
        assert steps == pytest.approx(round(steps), abs=1e-9) and 1 <= round(steps) <= full
        assert r.survival == float(round(steps) == full)
        flight = r.flight_fraction * round(steps)
        assert flight == pytest.approx(round(flight), abs=1e-9)
        assert np.isfinite([r.vx_error, r.output_rms, r.mean_V, r.lateral_drift, r.yaw_error]).all()
        assert r.mean_V > 0
    assert report.onnx is not None and report.onnx_max_error is not None and report.onnx_max_error < 1e-5
    meta = json.loads((tmp_path / "policy.json").read_text())
    assert len(meta["joint_names"]) == 29 and meta["joint_names"][0] == "left_hip_pitch_joint"
    assert sum(o["width"] for o in meta["observation"]) == 98
    assert [o["name"] for o in meta["observation"]][-1] == "phase"
    assert len(meta["kp"]) == len(meta["action_scale"]) == len(meta["default_joint_pos"]) == 29


def test_onnx_matches_torch_on_random_observations(run_dir, tmp_path):
    from rl_consumer.env import G1RunEnv
    from rl_consumer.export import export_onnx

    cfg = load_train_config(run_dir / "model_1.pt")
    cfg.env.num_envs = 2
    cfg.env.randomization.enabled = False
    env = G1RunEnv(cfg.env)
    try:
        policy = load_policy(env, cfg, run_dir / "model_1.pt")
        onnx_path, _ = export_onnx(policy, env, tmp_path)
        obs = 3 * torch.randn(64, 98, generator=torch.Generator().manual_seed(0))
        assert onnx_torch_difference(onnx_path, policy, obs) < 1e-5
        out = policy(TensorDict({"policy": obs}, batch_size=[64]))
        assert out.shape == (64, 29) and out.std() > 0  # a real, input-dependent policy
        import hashlib

        import onnx

        meta = {p.key: json.loads(p.value) for p in onnx.load(str(onnx_path)).metadata_props}
        assert meta["library_sha256"] == hashlib.sha256(Path(cfg.env.library).read_bytes()).hexdigest()
        assert meta["joint_names"] == env.task.joint_names and len(meta["kp"]) == len(meta["action_scale"]) == 29
        assert meta["policy_rate_hz"] == pytest.approx(50.0) and meta["action_mode"] == cfg.env.actions.mode
        assert [o["width"] for o in meta["observation"]] and sum(o["width"] for o in meta["observation"]) == 98
    finally:
        env.close()


@pytest.mark.skipif(
    "DISPLAY" not in os.environ and ctypes.util.find_library("OSMesa") is None and not os.environ.get("HYBRIDOPT_CI"),
    reason="headless offscreen rendering needs OSMesa (Debian: libosmesa6; .ci/run installs it, and in CI this runs)",
)
def test_play_cli_writes_a_video(run_dir, tmp_path):
    video = tmp_path / "run.gif"
    done = _run(
        ["rl_consumer/play.py", str(run_dir), "--duration", "0.4", "--speeds", "2.0", "--envs-per-speed", "1",
         "--video", str(video)],
        MUJOCO_GL="osmesa",
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "v_cmd" in done.stdout and "2.00" in done.stdout
    from PIL import Image

    with Image.open(video) as gif:
        assert gif.n_frames == 10 and gif.size == (320, 240)


def test_resume_continues_from_the_checkpoint(run_dir, tmp_path):
    from rl_consumer.train import latest_checkpoint, train

    cfg = load_train_config(run_dir / "model_1.pt")
    cfg.iterations = 1
    out = train(cfg, resume=str(run_dir / "model_1.pt"), log_dir=tmp_path / "resumed")
    before = torch.load(run_dir / "model_1.pt", weights_only=False)["actor_state_dict"]
    # the resumed run's own checkpoint (its index: the loaded one in rsl-rl 5.x, the next one in 6.x)
    after = torch.load(latest_checkpoint(out), weights_only=False)["actor_state_dict"]
    samples = cfg.num_steps_per_env * cfg.env.num_envs
    assert int(after["obs_normalizer.count"]) == int(before["obs_normalizer.count"]) + samples  # continued
    assert not torch.equal(after["mlp.0.weight"], before["mlp.0.weight"])  # and trained on


def test_config_round_trips_through_json():
    from rl_consumer.config import TrainConfig, from_dict, to_dict

    cfg = TrainConfig()
    cfg.env.rewards.clf_decay = False
    cfg.env.rewards.clf.q_overrides = {"com_z": (2.0, 1.0)}
    cfg.policy.hidden_dims = (64, 32)
    back = from_dict(TrainConfig, json.loads(json.dumps(to_dict(cfg))))
    assert back == cfg
    rsl = back.rsl_rl()
    assert rsl["algorithm"]["desired_kl"] == 0.01 and rsl["algorithm"]["num_mini_batches"] == 4
    assert rsl["actor"]["hidden_dims"] == [64, 32] and rsl["obs_groups"] == {"actor": ["policy"], "critic": ["critic"]}


def test_a_checkpoint_config_from_before_capsules_is_evaluated_on_meshes(tmp_path):
    """config.json files written before links collided as capsules lack the key: play.py evaluates such a
    policy on the mesh geometry it trained on; a current config keeps its own value."""
    from rl_consumer.config import TrainConfig, to_dict

    data = to_dict(TrainConfig())
    del data["env"]["sim"]["body_collision"]
    (tmp_path / "config.json").write_text(json.dumps(data))
    assert load_train_config(tmp_path / "model_1.pt").env.sim.body_collision == "meshes"
    (tmp_path / "config.json").write_text(json.dumps(to_dict(TrainConfig())))
    assert load_train_config(tmp_path / "model_1.pt").env.sim.body_collision == "capsules"


def test_resume_a_run_directory_continues_its_iterations_optimizer_and_log(run_dir, tmp_path):
    """`train.py --resume RUN_DIR` trains on in RUN_DIR with its config.json: the iteration count goes on from the
    latest checkpoint, Adam's state (its step count) carries over, and tensorboard's new events are in the same
    directory at the next iterations."""
    import shutil

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    done = _run(["rl_consumer/train.py", "--resume", str(run), "--iterations", "2", "--threads", "2"])
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "resumed from" in done.stdout and "iteration 1" in done.stdout
    assert (run / "model_3.pt").is_file() and not list(tmp_path.glob("logs*"))  # the run's own directory
    before = torch.load(run / "model_1.pt", weights_only=True)["optimizer_state_dict"]["state"]
    after = torch.load(run / "model_3.pt", weights_only=True)["optimizer_state_dict"]["state"]
    assert int(after[0]["step"]) > int(before[0]["step"])  # one Adam, stepped on
    steps = set()
    for events in run.glob("events.out.tfevents.*"):
        acc = EventAccumulator(str(events))
        acc.Reload()
        steps |= {e.step for e in acc.Scalars("Reward/clf_tracking")}
    assert {0, 1, 2, 3} <= steps


def test_resume_of_a_folder_without_a_run_is_a_named_error(tmp_path):
    done = _run(["rl_consumer/train.py", "--resume", str(tmp_path), "--iterations", "1"])
    assert done.returncode == 2 and "no model_<iteration>.pt" in done.stderr and "Traceback" not in done.stderr


def test_resume_keeps_the_runs_config_but_for_the_learning_settings_given(run_dir):
    from rl_consumer.train import parse_args, resume_config

    args = parse_args(["--resume", str(run_dir), "--iterations", "7", "--clf-width", "3", "--num-envs", "64"])
    cfg, checkpoint = resume_config(args.resume, args)
    assert checkpoint == run_dir / "model_1.pt" and cfg.iterations == 7
    assert cfg.env.rewards.clf.eta_max == 3 and cfg.env.rewards.clf.eta_dot_max == 6  # a curriculum step
    assert cfg.env.num_envs == 4  # the run's own batch: the checkpoint's optimizer and rollout sizes go with it
    assert cfg.env.randomization.enabled  # the run's, not asked to change


def test_resume_can_turn_the_randomization_off(run_dir):
    from rl_consumer.train import parse_args, resume_config

    assert load_train_config(run_dir / "model_1.pt").env.randomization.enabled
    cfg, _ = resume_config(run_dir, parse_args(["--resume", str(run_dir), "--iterations", "1", "--no-randomization"]))
    assert not cfg.env.randomization.enabled


def test_ship_writes_a_policy_folder_whole_and_replaces_one_only_when_asked(run_dir, tmp_path):
    """ship.py makes the folder aside and swaps it in: the checkpoint, config, ONNX with its metadata, curves and
    training.md; a second shipping onto it needs --replace, and leaves nothing of the first one nor any staging."""
    out = tmp_path / "policy"
    done = _run(["rl_consumer/ship.py", str(run_dir), str(out)])
    assert done.returncode == 0, done.stderr[-3000:]
    files = {"model_1.pt", "config.json", "policy.onnx", "policy.json", "learning_curves.png", "training.md"}
    assert files <= {p.name for p in out.iterdir()}
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o777 & ~umask  # a folder as any other, not a private temporary one
    (out / "model_0.pt").write_bytes(b"left by an earlier shipping")
    again = _run(["rl_consumer/ship.py", str(run_dir), str(out)])
    assert again.returncode == 2 and "pass --replace" in again.stderr and "Traceback" not in again.stderr
    replaced = _run(["rl_consumer/ship.py", str(run_dir), str(out), "--replace"])
    assert replaced.returncode == 0, replaced.stderr[-3000:]
    assert files == {p.name for p in out.iterdir()}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["policy"]  # no staging or replaced folder left
