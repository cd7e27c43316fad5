"""The warp backend against the CPU backend: the same env (model, seed, so the same initial states, commands and
randomized parameters) and the same actions, stepped through C MuJoCo (float64) and through mujoco-warp on warp's
CPU device (float32), must agree in state, rewards, terminations and resets over two seconds of training-like
steps. Skipped, saying why, only where mujoco-warp cannot be imported (the ".[warp]" extra).

Tolerances: mujoco-warp computes in float32, so the two start apart by float32 rounding (~1e-7 rad) and stay
within ~1e-5 rad while the feet's contacts stay as they are. Contact is where they part: a contact that one engine
makes a step before the other (the robot's links brushing the floor as it stumbles) sends that environment's
joints apart by millimetres, and the gap grows from there as any chaotic divergence does. So every environment
must agree to 1e-4 rad over the first second, and all but one of them over all of it; terminations and resets,
which depend on coarse quantities (heights, contacts, V against a bound), must agree exactly throughout.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import torch

pytest.importorskip("mujoco_warp", reason='mujoco-warp is not installed (pip install -e ".[warp]")')

from rl_consumer.config import REPO_ROOT, EnvConfig
from rl_consumer.env import G1RunEnv
from rl_consumer.play import play
from rl_consumer.synthetic import cached_synthetic_library

N, STEPS, FIRST_SECOND = 8, 100, 50
JOINT_TOL = 1e-4  # rad
REWARD_TOL = 1e-4  # per step, where the joints agree to JOINT_TOL (a step's reward is ~0.2)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Per step, for both backends: joint positions, rewards, dones, time-outs (100 policy steps, 8 envs)."""
    library = str(cached_synthetic_library(tmp_path_factory.getbasetemp()))
    envs = []
    for backend in ("cpu", "warp"):
        cfg = EnvConfig(num_envs=N, library=library, seed=3)  # device "cpu": warp's CPU device, GPU or not
        cfg.sim.num_threads, cfg.sim.compile, cfg.sim.backend = 1, False, backend
        envs.append(G1RunEnv(cfg))
    gen = torch.Generator().manual_seed(0)
    out: list[dict[str, list]] = [{"q": [], "reward": [], "dones": [], "time_outs": []} for _ in envs]
    try:
        with torch.inference_mode():
            for _ in range(STEPS):
                actions = 0.3 * torch.randn(N, envs[0].num_actions, generator=gen)
                for env, rec in zip(envs, out, strict=True):
                    _, reward, dones, extras = env.step(actions)
                    rec["q"].append(env.backend.state().qpos[:, 7:].clone())
                    rec["reward"].append(reward.clone())
                    rec["dones"].append(dones.clone())
                    rec["time_outs"].append(extras["time_outs"].clone())
    finally:
        for env in envs:
            env.close()
    return [{k: torch.stack(v) for k, v in rec.items()} for rec in out]


def test_joint_positions_agree(runs):
    cpu, warp = runs
    gap = (cpu["q"] - warp["q"]).abs().amax(dim=2)  # [step, env]
    assert gap[:FIRST_SECOND].max() <= JOINT_TOL, f"first second: {gap[:FIRST_SECOND].max():.2e} rad"
    apart = (gap > JOINT_TOL).any(dim=0)
    assert int(apart.sum()) <= 1, f"{int(apart.sum())} envs beyond {JOINT_TOL} rad: {gap.amax(0).tolist()}"
    assert gap.max() > 0  # two engines, not one twice


def test_terminations_and_resets_agree(runs):
    cpu, warp = runs
    assert torch.equal(cpu["dones"], warp["dones"])
    assert torch.equal(cpu["time_outs"], warp["time_outs"])
    assert cpu["dones"].sum() > 0, "no episode ended: the reset path went untested"


def test_rewards_agree(runs):
    cpu, warp = runs
    close = (cpu["q"] - warp["q"]).abs().amax(dim=2) <= JOINT_TOL
    gap = (cpu["reward"] - warp["reward"]).abs()
    assert np.isfinite(gap.numpy()).all()
    assert gap[close].max() <= REWARD_TOL, f"{gap[close].max():.2e}"


def test_train_with_warp_writes_a_checkpoint_play_evaluates(tmp_path_factory):
    """train.py --backend warp on warp's CPU device: two PPO iterations, a checkpoint, and play.py's evaluation of
    it (on the backend the run was trained with, read from its config.json)."""
    library = cached_synthetic_library(tmp_path_factory.getbasetemp())
    logs = tmp_path_factory.mktemp("warp_logs")
    args = ["rl_consumer/train.py", "--backend", "warp", "--device", "cpu", "--num-envs", "16", "--iterations", "2",
            "--library", str(library), "--log-dir", str(logs), "--no-compile", "--threads", "1"]  # fmt: skip
    done = subprocess.run([sys.executable, *args], cwd=REPO_ROOT, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "OMP_NUM_THREADS": "1", "CUDA_VISIBLE_DEVICES": ""})  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "warp physics, cpu" in done.stdout
    (run,) = logs.iterdir()
    assert (run / "model_1.pt").is_file()
    report = play(run, speeds=[2.0], duration_s=0.5, envs_per_speed=1)
    (result,) = report.results
    assert result.speed == pytest.approx(2.0)
