"""The environment honours rsl-rl 5.x's VecEnv contract (groups, shapes, dtypes, time_outs, log, auto-reset),
survives broken physics, terminates falls, and its commands, PD layer and randomization do what they say."""

from __future__ import annotations

import copy
import math
import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest
import torch
from mujoco.batch import SimulationError
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from rl_consumer import step as mdp
from rl_consumer.commands import straight_running
from rl_consumer.config import CommandConfig, EnvConfig, StraightRunningConfig
from rl_consumer.env import G1RunEnv
from rl_consumer.timers import Countdown

N = 4


def _config(library: str, **changes) -> EnvConfig:
    cfg = EnvConfig(num_envs=N, library=library, seed=3)
    cfg.sim.num_threads = 2
    cfg.sim.compile = False  # one test below compares the compiled step with this eager one
    for key, value in changes.items():
        section, name = key.split("__")
        setattr(getattr(cfg, section), name, value)
    return cfg


@pytest.fixture(scope="module")
def env(library):
    env = G1RunEnv(_config(library))
    yield env
    env.close()


def test_vec_env_contract(env):
    assert isinstance(env, VecEnv)
    assert env.num_envs == N and env.num_actions == 29
    assert env.max_episode_length == 1000  # 20 s at 50 Hz
    assert env.episode_length_buf.shape == (N,)
    obs = env.get_observations()
    assert isinstance(obs, TensorDict) and set(obs.keys()) == {"policy", "critic"}
    n_actor = sum(w for _, w in env.obs_layout["policy"])
    n_critic = sum(w for _, w in env.obs_layout["critic"])
    assert obs["policy"].shape == (N, n_actor) == (N, 98)
    assert obs["critic"].shape == (N, n_critic) and n_critic > n_actor
    assert obs["policy"].dtype == torch.float32
    gen = torch.Generator().manual_seed(0)
    for _ in range(3):
        obs, reward, dones, extras = env.step(0.3 * torch.randn(N, env.num_actions, generator=gen))
        assert isinstance(obs, TensorDict) and obs["policy"].shape == (N, n_actor)
        assert reward.shape == (N,) and reward.dtype == torch.float32 and torch.isfinite(reward).all()
        assert dones.shape == (N,)
        assert extras["time_outs"].shape == (N,)
        log = extras["log"]
        for term in ("clf_tracking", "clf_decay", "holonomic_position", "holonomic_velocity", "contact", "torque",
                     "action_rate", "joint_limit", "torque_limit"):  # fmt: skip
            assert f"Reward/{term}" in log
        assert all("/" in key for key in log)
        assert all(torch.as_tensor(v).numel() == 1 for v in log.values())
        # the logged terms are the reward's parts
        total = sum(float(v) for k, v in log.items() if k.startswith("Reward/"))
        assert total == pytest.approx(float(reward.double().mean()), rel=1e-4, abs=1e-6)


def test_time_out_resets_and_is_flagged(library):
    cfg = _config(library, sim__episode_length_s=0.2, terminations__min_base_height=-1e9)
    cfg.terminations.illegal_contact = False
    env = G1RunEnv(cfg)
    try:
        steps = env.max_episode_length
        assert steps == 10
        for _ in range(steps - 1):
            _, _, dones, extras = env.step(torch.zeros(N, env.num_actions))
            assert not dones.any() and not extras["time_outs"].any()
        actions = torch.ones(N, env.num_actions, dtype=torch.float64)  # the env's own dtype: no conversion
        obs, _, dones, extras = env.step(actions)
        assert dones.all() and extras["time_outs"].all()
        assert (env.episode_length_buf == 0).all()
        assert (actions == 1).all()  # the reset zeroed the env's copy of the action, not the caller's tensor
        prev_action = obs["policy"][:, -31:-2]  # the observation is the reset one: no previous action
        assert prev_action.abs().max() == 0
    finally:
        env.close()


def test_compiled_step_equals_the_eager_step(library):
    """The step's tensor work compiled ahead of time into one graph (and the tracking after resets into another):
    the same observations, rewards, dones, time-outs and logs as eager execution, through falls and resets."""
    envs = [G1RunEnv(_config(library, sim__compile=compiled)) for compiled in (False, True)]
    gen = torch.Generator().manual_seed(2)
    actions = [2.0 * torch.randn(N, envs[0].num_actions, generator=gen) for _ in range(60)]
    try:
        with torch.inference_mode():
            runs = [[env.step(a) for a in actions] for env in envs]
        resets = 0
        for (obs, reward, dones, extras), (obs_c, reward_c, dones_c, extras_c) in zip(*runs, strict=True):
            assert torch.equal(dones, dones_c) and torch.equal(extras["time_outs"], extras_c["time_outs"])
            assert torch.allclose(obs["critic"], obs_c["critic"], atol=1e-5)  # float32
            assert torch.allclose(obs["policy"], obs_c["policy"], atol=1e-5)  # the same noise draws
            assert torch.allclose(reward, reward_c, atol=1e-6)
            assert extras["log"].keys() == extras_c["log"].keys()
            for key, value in extras["log"].items():
                assert float(value) == pytest.approx(float(extras_c["log"][key]), abs=1e-9), key
            resets += int(dones.sum())
        assert resets >= N  # the comparison went through resets
        assert set(envs[1]._compiled) == {"policy_step", "retrack"}  # the compiled graphs were used, not a fallback
    finally:
        for env in envs:
            env.close()


def test_a_failing_compiler_falls_back_to_eager_with_a_warning(library, tmp_path):
    """No working C++ compiler (inductor's code cannot be built): the env says so once and runs eagerly."""
    script = f"""
import warnings, torch, torch._inductor.config
torch._inductor.config.cpp.cxx = ("/nonexistent/g++",)
from rl_consumer.config import EnvConfig
from rl_consumer.env import G1RunEnv
cfg = EnvConfig(num_envs=2, library={library!r})
env = G1RunEnv(cfg)
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    for _ in range(3):
        obs, reward, _, _ = env.step(torch.zeros(2, env.num_actions))
messages = [str(w.message) for w in caught if "env's step" in str(w.message)]
assert len(messages) == 1 and "running it eagerly" in messages[0], messages
assert not env._compiled and torch.isfinite(reward).all()
print("fell back")
"""
    done = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "TORCHINDUCTOR_CACHE_DIR": str(tmp_path / "inductor")},  # nothing compiled to reuse
    )
    assert done.returncode == 0 and "fell back" in done.stdout, done.stderr[-3000:]


def test_unstable_physics_resets_that_env_and_is_counted(library):
    env = G1RunEnv(_config(library))
    try:
        env.step(torch.zeros(N, env.num_actions))
        env.backend.batch.qvel[1] = np.nan  # the state of environment 1's next call
        obs, reward, dones, extras = env.step(torch.zeros(N, env.num_actions))
        assert bool(dones[1]) and not bool(extras["time_outs"][1])
        assert float(extras["log"]["Termination/unstable"]) >= 1
        assert env.unstable_total >= 1
        assert torch.isfinite(obs["policy"]).all() and torch.isfinite(obs["critic"]).all()
        assert torch.isfinite(reward).all()
        assert np.isfinite(env.backend.batch.qvel[1]).all()  # reset to a valid state
        # the reset rows were tracked on their own: the result equals tracking every env from scratch
        full, _, _ = mdp.track(env.ctx, env.backend.state(), env.state, torch.zeros(N, dtype=torch.bool))
        assert torch.allclose(full.V, env.tracking.V) and torch.allclose(full.y, env.tracking.y)
        assert torch.equal(full.ref.right, env.tracking.ref.right)
    finally:
        env.close()


def test_mujoco_error_in_one_env_resets_it_and_training_goes_on(library):
    """MuJoCo raising inside one simulation of the batch (an arena overflow, say) leaves that environment's
    state as it was; the env counts it as unstable and resets it instead of ending training."""
    env = G1RunEnv(_config(library))
    try:
        batch, step = env.backend.batch, env.backend.batch.step

        def failing(ids=None, nstep=1, stage=0):
            step(ids, nstep=nstep, stage=stage)
            raise SimulationError(np.array([2]), "mj_stackAlloc: insufficient memory")

        batch.step = failing
        _, _, dones, extras = env.step(torch.zeros(N, env.num_actions))
        assert dones.tolist() == [False, False, True, False] and not bool(extras["time_outs"][2])
        assert float(extras["log"]["Termination/unstable"]) == 1
        batch.step = step
        _, _, dones, _ = env.step(torch.zeros(N, env.num_actions))
        assert not dones.any() and env.unstable_total == 1
        # one raised while a reset computed the new state: that env ends at the next step
        forward = batch.forward

        def failing_forward(ids=None, stage=0):
            forward(ids, stage=stage)
            raise SimulationError(np.array([1]), "mj_stackAlloc: insufficient memory")

        batch.forward = failing_forward
        env.backend.reset(np.array([1]), env.task.default_qpos[None], np.zeros((1, env.task.model.nv)))
        batch.forward = forward
        _, _, dones, _ = env.step(torch.zeros(N, env.num_actions))
        assert dones.tolist() == [False, True, False, False] and env.unstable_total == 2
    finally:
        env.close()


def test_fall_terminates_without_time_out(env):
    qpos = env.task.default_qpos.copy()  # robot 2 lies on its back: the torso touches the ground
    qpos[2], qpos[3:7] = 0.05, [np.sqrt(0.5), 0.0, -np.sqrt(0.5), 0.0]
    env.backend.reset(np.array([2]), qpos[None], np.zeros((1, env.task.model.nv)))
    assert env.backend.state().illegal_contact.tolist() == [False, False, True, False]
    _, _, dones, extras = env.step(torch.zeros(N, env.num_actions))
    assert bool(dones[2]) and not bool(extras["time_outs"][2])
    assert float(extras["log"]["Termination/fall"]) >= 1 / N
    assert env.backend.state().qpos[2, 2] > 0.5  # reset, standing again


def test_state_equals_every_mjdata_after_partial_resets_and_pushes(env):
    """A reset or a push copies only its own rows out of MuJoCo, and the state is assembled once per change:
    after both, the batch must still hold exactly what every environment's MjData holds."""
    backend = env.backend
    env.step(torch.zeros(N, env.num_actions))
    before = backend.state()
    qpos = env.task.default_qpos.copy()
    qpos[0] += 0.3
    backend.reset(np.array([1]), qpos[None], np.zeros((1, env.task.model.nv)))
    backend.add_base_velocity(np.array([3]), np.array([[0.5, 0.0, 0.0]]))
    state = backend.state()
    assert state is not before and state is backend.state()  # reassembled after the change, then reused
    for i in range(N):
        d = backend.get_data(i)
        assert np.array_equal(state.qpos[i].numpy(), d.qpos) and np.array_equal(state.qvel[i].numpy(), d.qvel)
        assert np.array_equal(state.actuator_force[i].numpy(), d.actuator_force)
        assert np.allclose(state.site_pos[i].numpy(), d.site_xpos, atol=1e-12)
        assert np.allclose(state.site_rot[i].numpy(), d.site_xmat.reshape(-1, 3, 3), atol=1e-9)
    assert state.qpos[1, 0] == pytest.approx(qpos[0]) and state.qvel[3, 0] > 0.4


def test_backend_step_is_plain_mj_step_bit_for_bit(library):
    """A policy step of MuJoCo's batch (randomized parameters, position and velocity stages at the new state) is
    the same physics as `decimation` plain mj_step calls on one MjData and that environment's model, from the
    same state and controls, to the last bit; so are the sensors a forward pass gives at the new state."""
    env = G1RunEnv(_config(library))
    backend = env.backend
    env.step(torch.zeros(N, env.num_actions))
    env.step(0.2 * torch.ones(N, env.num_actions))  # warm-started solver, contacts
    twins = [(backend.get_model(i), backend.get_data(i)) for i in range(N)]
    assert not np.allclose(twins[0][0].geom_friction, twins[1][0].geom_friction)  # each its own parameters
    ctrl = env.task.default_joint_pos + 0.1 * np.random.default_rng(5).standard_normal((N, env.num_actions))
    backend.step(ctrl)
    state = backend.state()
    kinematic = env.task.model.sensor("foot0").adr[0]  # contact sensors: the last solve's, not compared
    for i, (m, twin) in enumerate(twins):
        twin.ctrl[:] = ctrl[i]
        for _ in range(backend.decimation):
            mujoco.mj_step(m, twin)
        mujoco.mj_forward(m, twin)  # position and velocity sensors of the new state
        assert np.array_equal(state.qpos[i].numpy(), twin.qpos) and np.array_equal(state.qvel[i].numpy(), twin.qvel)
        assert np.array_equal(backend.get_data(i).sensordata[:kinematic], twin.sensordata[:kinematic])
    env.close()


def test_low_base_is_a_fall(library):
    env = G1RunEnv(_config(library, terminations__min_base_height=5.0))
    try:
        _, _, dones, extras = env.step(torch.zeros(N, env.num_actions))
        assert dones.all() and not extras["time_outs"].any()
    finally:
        env.close()


def test_straight_running_layer_saturates_and_steers_back():
    cfg, cmd = StraightRunningConfig(), CommandConfig()
    err = torch.tensor([0.1, -0.1, 5.0, 0.0], dtype=torch.float64)
    yaw = torch.tensor([0.0, 0.0, 0.0, 2 * math.pi + 0.2], dtype=torch.float64)
    vy, wz = straight_running(cfg, cmd, err, torch.zeros_like(err), yaw, torch.zeros_like(err))
    assert vy[0].item() == pytest.approx(-0.15) and vy[1].item() == pytest.approx(0.15)
    assert vy[2].item() == cmd.vy_range[0]  # saturated
    assert wz[3].item() == pytest.approx(-cfg.kp_yaw * 0.2)  # the heading error is wrapped
    vy, _ = straight_running(cfg, cmd, torch.zeros(1), torch.tensor([1.0]), torch.zeros(1), torch.zeros(1))
    assert vy.item() == pytest.approx(-cfg.kd_lateral)


def test_pd_layer_in_the_loop_commands_from_the_state(library):
    cfg = _config(library, commands__straight_running_fraction=1.0, commands__standing_fraction=0.0)
    env = G1RunEnv(cfg)
    try:
        env.backend.batch.qpos[:, 1] += 0.2  # offset every robot sideways from its line
        env.step(torch.zeros(N, env.num_actions))
        assert env.commands.straight.all()
        assert (env.commands.vy < 0).all()  # steering back towards the line
        assert (env.commands.vy >= cfg.commands.vy_range[0]).all()
    finally:
        env.close()


def test_randomization_changes_the_physics_per_env(library):
    env = G1RunEnv(_config(library))
    try:
        models = [env.backend.get_model(i) for i in range(N)]
        kp = np.stack([m.actuator_gainprm[:, 0] for m in models])
        nominal = env.task.model.actuator_gainprm[:, 0]
        assert np.abs(kp - nominal).max() > 0 and not np.allclose(kp[0], kp[1])
        lo, hi = env.cfg.randomization.kp_scale
        assert (kp / nominal >= lo - 1e-12).all() and (kp / nominal <= hi + 1e-12).all()
        assert torch.allclose(env.state.kp, torch.from_numpy(kp))  # the torque-limit term sees the same gains
        floor = mujoco.mj_name2id(env.task.model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        frictions = [m.geom_friction[floor, 0] for m in models]
        assert len(set(frictions)) == N
        torso = env.task.model.body("torso_link").id
        masses = [m.body_mass[torso] for m in models]
        assert len(set(masses)) == N
        # the derived constants followed the new parameters: they are what mj_setConst gives each model
        for m in models[:2]:
            again = copy.copy(m)
            mujoco.mj_setConst(again, mujoco.MjData(again))
            assert np.allclose(m.body_invweight0, again.body_invweight0, rtol=1e-12)
            assert np.allclose(m.dof_invweight0, again.dof_invweight0, rtol=1e-12)
        assert not np.allclose(models[0].body_invweight0, env.task.model.body_invweight0)
    finally:
        env.close()


def test_no_randomization_shares_the_nominal_model(library):
    env = G1RunEnv(_config(library, randomization__enabled=False))
    try:
        assert all(env.backend.batch.expanded(f) is None for f in env.backend.RANDOMIZED_FIELDS)
        assert np.array_equal(env.backend.get_model(2).geom_friction, env.task.model.geom_friction)
    finally:
        env.close()


def test_observation_layout_names_the_columns(env):
    obs, _, _, _ = env.step(torch.zeros(N, env.num_actions))
    start, columns = 0, {}
    for name, width in env.obs_layout["critic"]:
        columns[name] = slice(start, start + width)
        start += width
    critic = obs["critic"]
    assert torch.allclose(critic[:, columns["y"]], env.tracking.y.float())
    assert torch.allclose(critic[:, columns["y_ref"]], env.tracking.ref.y.float())
    assert torch.allclose(critic[:, columns["command"]], env.commands.as_tensor().float())
    phase = critic[:, columns["phase"]]
    assert torch.allclose(phase[:, 0] ** 2 + phase[:, 1] ** 2, torch.ones(N))
    assert torch.allclose(phase[:, 0], torch.sin(2 * torch.pi * env.state.phase).float(), atol=1e-6)
    # the actor sees the critic's leading terms, with noise on the sensor terms only
    n_actor = obs["policy"].shape[1]
    noisy = (obs["policy"] - critic[:, :n_actor]).abs().amax(0)
    assert noisy[columns["command"]].max() == 0 and noisy[columns["joint_vel"]].max() > 0


def test_countdown_expires_like_a_count_down_every_step():
    """The env's lazy countdown (one float per step) finds the same environments due at the same steps as
    subtracting Δt from every environment each step, through rearming and rewrites in between (resets)."""
    rng = np.random.default_rng(0)
    left = rng.uniform(0.05, 0.5, 16)
    per_step = left.copy()
    countdown = Countdown(left)
    expiries = idle = 0
    for step in range(400):
        per_step -= 0.02
        expected = np.flatnonzero(per_step <= 0)
        if countdown.tick(0.02):
            due = np.flatnonzero(countdown.due())
            per_step[due] = left[due] = rng.uniform(0.05, 0.5, len(due))
            countdown.rearm()
        else:  # nothing due: nothing touched
            due = np.array([], dtype=np.int64)
            idle += 1
        assert due.tolist() == expected.tolist(), step
        expiries += len(due)
        if step % 37 == 0:  # a reset rewrites some environments' times, after taking off the elapsed time
            countdown.sync()
            np.testing.assert_allclose(left, per_step, atol=1e-12)
            ids = rng.choice(16, 3, replace=False)
            per_step[ids] = left[ids] = rng.uniform(0.05, 0.5, 3)
            countdown.rearm()
    assert expiries > 100 and idle > 100  # both paths taken
