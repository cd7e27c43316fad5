"""Recorded rollouts: the file holds the documented arrays, recording at the physics rate changes nothing in the
simulation, an ended episode is marked from its last sample on, and the metrics read the recording correctly."""

from __future__ import annotations

import copy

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
        assert set(f.files) == {"dt", "joint_names", "qpos", "qvel", "command", "alive", "mean_V", "body_mass",
                                "body_ipos", "provenance"}
        assert f["dt"].shape == () and float(f["dt"]) == 0.005 and f["dt"].dtype == np.float64
        assert f["joint_names"].shape == (29,) and f["joint_names"].dtype.kind == "U"
        assert f["qpos"].shape == (N, 41, 36) and f["qvel"].shape == (N, 41, 35) and f["qpos"].dtype == np.float64
        assert f["command"].shape == (N, 41, 3) and f["command"].dtype == np.float64
        assert f["alive"].shape == (N, 41) and f["alive"].dtype == bool and f["alive"].all()
        np.testing.assert_allclose(f["command"][:, 0, 0], [1.5, 2.0])
        q = f["qpos"][:, :, 3:7]
        np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-9)  # w x y z quaternions
    loaded = load(path)
    assert loaded.qpos.shape == rollout.qpos.shape
    np.testing.assert_array_equal(loaded.mean_V, rollout.mean_V)  # the printed mean V, recomputable from the file


def test_an_ended_episode_is_not_alive_from_its_last_sample_on(library):
    env = _env(library, min_base_height=5.0)  # every state is a fall: the episodes end at their first step
    try:
        rollout = record(env, _policy, 0.1)
    finally:
        env.close()
    assert rollout.alive[:, :4].all() and not rollout.alive[:, 4:].any()


def _standing_still(library: str, samples: int):
    """The env's model, its feet, and its first pose held for ``samples`` samples, with their times."""
    env = _env(library)
    try:
        model, feet = env.task.model, env.task.foot_bodies
        qpos0 = env.backend.raw().qpos.numpy()[0].copy()
    finally:
        env.close()
    return model, feet, np.tile(qpos0, (1, samples, 1)), np.arange(samples) * 0.005


def test_metrics_read_survival_speed_and_flight_from_the_recording(library):
    samples, dt = 201, 0.005
    model, feet, qpos, t = _standing_still(library, samples)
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


def test_the_ballistic_check_uses_each_episodes_own_masses(library):
    """Randomized physics changes link masses, and with them the COM: a rollout that holds each episode's masses
    is judged on them. A pose falling freely is ballistic for its own masses; read with others its COM moves with
    the joints, and no longer falls with g."""
    samples, dt = 101, 0.005
    model, feet, qpos, t = _standing_still(library, samples)
    qpos[0, :, 2] += 1.0 - 0.5 * 9.81 * t**2
    qpos[0, :, 7:] += 0.5 * np.sin(8 * t)[:, None]  # the joints swing: the COM moves unless the masses balance it
    heavier = model.body_mass.copy()
    heavier[1] *= 1.2  # the pelvis of a randomized robot
    import mujoco

    sub = copy.copy(model)
    sub.body_mass[:] = heavier
    sub_data = mujoco.MjData(sub)
    mujoco.mj_setConst(sub, sub_data)
    com = np.zeros((samples, 3))
    for s in range(samples):  # move the base so that the COM of the *heavier* robot falls freely
        sub_data.qpos[:] = qpos[0, s]
        mujoco.mj_kinematics(sub, sub_data)
        mujoco.mj_comPos(sub, sub_data)
        com[s] = sub_data.subtree_com[0]
    target = com[0] + np.outer(t, [0.0, 0.0, 0.0]) + np.outer(-0.5 * 9.81 * t**2, [0.0, 0.0, 1.0])
    qpos[0, :, :3] += target - com
    args = (dt, [f"j{i}" for i in range(29)], qpos, np.zeros((1, samples, 35)), np.zeros((1, samples, 3)),
            np.ones((1, samples), bool), np.array([1.0]))  # fmt: skip
    (own,) = episode_metrics(Rollout(*args, body_mass=heavier[None], body_ipos=model.body_ipos[None]), model, feet)
    (nominal,) = episode_metrics(Rollout(*args), model, feet)
    assert own.ballistic_error < 1e-6 < nominal.ballistic_error
