"""Residual actions: the joint reference is the library's nodes, the PD target realizes its feed-forward torque in
MuJoCo's actuators, and a zero action holds exactly that target."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from rl_consumer.config import REPO_ROOT, ActionConfig, EnvConfig
from rl_consumer.env import G1RunEnv
from rl_consumer.joint_reference import JointReferenceTable
from rl_consumer.task import load_task

LIBRARY = REPO_ROOT / "library" / "g1_run.h5"


@pytest.fixture(scope="module")
def task():
    return load_task(LIBRARY)


@pytest.fixture(scope="module")
def table(task):
    return JointReferenceTable(task)


def _selection(task, gait: int, n: int):
    from rl_consumer.reference import GaitSelection

    durations = torch.tensor(task.library.gait(task.library.names[gait]).domain_durations)[None].repeat(n, 1)
    index = torch.full((n,), gait)
    return GaitSelection(index, index, torch.zeros(n), durations, durations.sum(1), torch.cumsum(durations, 1))


@pytest.mark.parametrize("side", [0, 1])
def test_table_reproduces_the_stored_nodes_on_both_sides(task, table, side):
    gait = 5
    g = task.library.gait(task.library.names[gait])
    states = task.reference_states[gait]
    T = float(np.sum(g.domain_durations))
    nodes = np.arange(1, len(g.t) - 1, 3)
    shared = np.isin(g.t[nodes], g.t[np.flatnonzero(np.diff(g.t) == 0)])
    nodes = nodes[~shared]  # a domain boundary, stored twice: the table keeps the later domain's torque
    phase = (side + states.t[nodes] / T) / 2
    ref = table.evaluate(_selection(task, gait, len(nodes)), phase, np.zeros(len(nodes), bool))
    # between grid points the table interpolates linearly: compare against the stored nodes at that resolution
    np.testing.assert_allclose(ref.q, states.qpos[side, nodes, 7:], atol=2e-3)
    qdot = states.qvel[side, :, 6:]
    assert np.all(np.abs(ref.qdot - qdot[nodes]) <= 0.02 * np.abs(qdot).max(axis=0) + 0.1)
    tau = g.tau
    if side == 1:  # the mirrored step's torques: left and right joints swapped, roll and yaw joints negated
        robot = task.robot
        iv = robot.actuated_v_index
        full = np.zeros((len(tau), robot.nv))
        full[:, iv] = tau
        tau = np.array([robot.mirror_v(v)[iv] for v in full])
    # the grid's linear interpolation rounds the torque's kinks at the nodes: within 2% of each joint's peak (the
    # peak of the joint as it is on this side: mirroring moves a torque to the other leg's joint)
    assert np.all(np.abs(ref.tau - tau[nodes]) <= 0.02 * np.abs(tau).max(axis=0) + 0.5)


def test_pd_target_makes_the_actuators_apply_the_feedforward_torque(task, table):
    """At the reference state itself the PD terms vanish, so MuJoCo's position actuators, driven to the target,
    must apply exactly the stored torques."""
    gait, node, side = 8, 7, 1
    g = task.library.gait(task.library.names[gait])
    states = task.reference_states[gait]
    T = float(np.sum(g.domain_durations))
    phase = np.array([(side + states.t[node] / T) / 2])
    ref = table.evaluate(_selection(task, gait, 1), phase, np.zeros(1, bool))
    model, data = task.model, mujoco.MjData(task.model)
    data.qpos[:7] = states.qpos[side, node, :7]
    data.qpos[7:], data.qvel[6:] = ref.q[0], ref.qdot[0]
    kp, kd = task.gains.kp, task.gains.kd
    data.ctrl[:] = ref.pd_target(kp, kd)[0]
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.actuator_force, np.clip(ref.tau[0], -model.actuator_forcerange[:, 1], None),
                               atol=1e-8)  # fmt: skip
    assert np.abs(ref.tau[0]).max() > 5.0  # the check is not vacuous: real torques


def test_zero_residual_action_holds_the_reference_target(task):
    cfg = EnvConfig(num_envs=3, library=str(LIBRARY), seed=1)
    cfg.sim.num_threads, cfg.sim.compile = 1, False
    cfg.randomization.enabled = False
    cfg.commands.fixed_vx = (2.0,)
    cfg.actions = ActionConfig(mode="residual", scale=0.5)
    cfg.init.reference_state_probability = 1.0
    env = G1RunEnv(cfg, task=task)
    held = []
    step = env.backend.step
    env.backend.step = lambda targets: (held.append(np.array(targets)), step(targets))[1]
    try:
        for _ in range(3):
            s = env.state
            expected = JointReferenceTable(task).evaluate(
                s.selection, s.phase.numpy() + env.dt / (4 * s.selection.step_duration.numpy()),
                s.commands.standing.numpy(),
            ).pd_target(s.kp.numpy(), s.kd.numpy())  # fmt: skip
            env.step(torch.zeros(3, env.num_actions))
            np.testing.assert_allclose(held[-1], expected, atol=1e-12)
        # and an action moves the target by scale · a, with the G1 action scale halved
        before = env._base_targets.copy()
        env.step(torch.ones(3, env.num_actions))
        np.testing.assert_allclose(held[-1] - before, 0.5 * task.action_scale[None].repeat(3, 0), atol=1e-12)
    finally:
        env.close()


def test_action_config_rejects_unknown_modes():
    with pytest.raises(ValueError, match="action mode"):
        ActionConfig(mode="torque")
    with pytest.raises(ValueError, match="scale"):
        ActionConfig(scale=0.0)
