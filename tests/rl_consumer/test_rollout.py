"""Recorded rollouts: the file holds the documented arrays, recording at the physics rate changes nothing in the
simulation, an ended episode is marked from its last sample on, and the metrics read the recording correctly."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rl_consumer.config import EnvConfig
from rl_consumer.env import G1RunEnv
from rl_consumer.rollout import Rollout, episode_metrics, load, record

N = 2


def _env(library: str, **terminations) -> G1RunEnv:
    cfg = EnvConfig(num_envs=N, library=library, seed=5)
    cfg.sim.num_threads, cfg.sim.compile = 1, False
    cfg.randomization.enabled = False
    cfg.observations.noise = False
    cfg.commands.fixed_vx = (1.5, 2.0)
    cfg.commands.resample_interval_s = (1e9, 1e9)
    for key, value in terminations.items():
        setattr(cfg.terminations, key, value)
    return G1RunEnv(cfg)


def _policy(obs):
    return 0.1 * torch.ones(N, 29)


def test_the_recording_holds_the_documented_arrays_and_changes_nothing(library, tmp_path):
    recorded, plain = _env(library), _env(library)
    try:
        rollout = record(recorded, _policy, 0.2)
        for _ in range(10):
            plain.step(_policy(None))
        # the physics, split into single steps to be recorded, is the same as the env's own 4-step calls
        np.testing.assert_array_equal(rollout.qpos[:, -1], plain.backend.raw().qpos.numpy())
        np.testing.assert_array_equal(rollout.qvel[:, -1], plain.backend.raw().qvel.numpy())
        assert recorded.backend.decimation == 4  # and the backend is given back as it was
    finally:
        recorded.close()
        plain.close()
    path = rollout.save(tmp_path / "out.npz")
    with np.load(path, allow_pickle=False) as f:
        assert set(f.files) == {"dt", "joint_names", "qpos", "qvel", "command", "alive"}
        assert f["dt"].shape == () and float(f["dt"]) == 0.005 and f["dt"].dtype == np.float64
        assert f["joint_names"].shape == (29,) and f["joint_names"].dtype.kind == "U"
        assert f["qpos"].shape == (N, 41, 36) and f["qvel"].shape == (N, 41, 35) and f["qpos"].dtype == np.float64
        assert f["command"].shape == (N, 41, 3) and f["command"].dtype == np.float64
        assert f["alive"].shape == (N, 41) and f["alive"].dtype == bool and f["alive"].all()
        np.testing.assert_allclose(f["command"][:, 0, 0], [1.5, 2.0])
        q = f["qpos"][:, :, 3:7]
        np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-9)  # w x y z quaternions
    assert load(path).qpos.shape == rollout.qpos.shape


def test_an_ended_episode_is_not_alive_from_its_last_sample_on(library):
    env = _env(library, min_base_height=5.0)  # every state is a fall: the episodes end at their first step
    try:
        rollout = record(env, _policy, 0.1)
    finally:
        env.close()
    assert rollout.alive[:, :4].all() and not rollout.alive[:, 4:].any()


def test_metrics_read_survival_speed_and_flight_from_the_recording(library):
    env = _env(library)
    try:
        model, feet = env.task.model, env.task.foot_bodies
        qpos0 = env.backend.raw().qpos.numpy()[0].copy()
    finally:
        env.close()
    samples, dt = 201, 0.005
    t = np.arange(samples) * dt
    qpos = np.tile(qpos0, (1, samples, 1))
    qpos[0, :, 0] = 2.0 * t
    qpos[0, :, 2] += 0.5 - 0.5 * 9.81 * (t - 0.5) ** 2 + 0.5 * 9.81 * 0.25  # a ballistic arc, feet high in the air
    qvel = np.zeros((1, samples, 35))
    qvel[0, :, 0] = 2.0
    alive = np.ones((1, samples), bool)
    alive[0, 150:] = False
    rollout = Rollout(dt, [f"j{i}" for i in range(29)], qpos, qvel, np.tile([2.2, 0.0, 0.0], (1, samples, 1)), alive,
                      np.array([1.0]))  # fmt: skip
    (m,) = episode_metrics(rollout, model, feet)
    assert m.survival_s == pytest.approx(150 * dt)
    assert m.vx == pytest.approx(2.0) and m.command_vx == pytest.approx(2.2)
    assert m.flight_share == pytest.approx(1.0)
    assert m.ballistic_error < 1e-6  # the COM of a rigid pose on a parabola falls with g
    assert m.yaw_drift == pytest.approx(0.0, abs=1e-12)
