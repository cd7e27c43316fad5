"""The outputs measured on MuJoCo have the optimizer's definitions: put the simulator exactly on a library gait's
states and the error η is zero (< 1e-6); at random states they equal Pinocchio's ``measure_outputs``.

Uses library/g1_run.h5 when it exists (the optimizer's gaits), the synthetic G1 library otherwise.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import torch

from hybridopt.measured_outputs import measure_outputs
from hybridopt.model.mujoco_model import pin_to_mujoco
from rl_consumer import g1
from rl_consumer.backend import MujocoCpuBackend
from rl_consumer.clf import eta
from rl_consumer.config import DEFAULT_LIBRARY
from rl_consumer.outputs import OutputLayout, measure
from rl_consumer.synthetic import cached_synthetic_library
from rl_consumer.task import load_task

F64 = torch.float64


@pytest.fixture(scope="module")
def task(tmp_path_factory):
    path = DEFAULT_LIBRARY if DEFAULT_LIBRARY.is_file() else cached_synthetic_library(tmp_path_factory.getbasetemp())
    return load_task(path)


@pytest.fixture(scope="module")
def layout(task):
    return OutputLayout.build(task)


def _backend(task, n: int) -> MujocoCpuBackend:
    torso = task.model.body(g1.TORSO_BODY).id
    return MujocoCpuBackend(task.model, n, 4, torso, randomized=False, num_threads=1)


def _measure_nodes(task, layout, gait_index: int, side: int):
    states = task.reference_states[gait_index]
    n = len(states.t)
    backend = _backend(task, n)
    backend.reset(np.arange(n), states.qpos[side], states.qvel[side])
    right = torch.full((n,), bool(side))
    y, yd = measure(layout, backend.state(), right, torch.from_numpy(states.p_ref[side]), torch.zeros(n, dtype=F64))
    return y.numpy(), yd.numpy()


def _gait_indices(task) -> list[int]:
    n = len(task.library.names)
    return sorted({0, n // 2, n - 1})


def test_eta_is_zero_on_the_library_gaits(task, layout):
    """Left stance as stored: MuJoCo sites / subtree COM / qpos give the stored outputs and rates."""
    worst_y = worst_yd = 0.0
    for g in _gait_indices(task):
        gait = task.library.gait(task.library.names[g])
        y, yd = _measure_nodes(task, layout, g, side=0)
        e = eta(torch.from_numpy(gait.outputs), torch.from_numpy(gait.outputs_dot), torch.from_numpy(y),
                torch.from_numpy(yd), layout.is_angle)  # fmt: skip
        worst_y = max(worst_y, float(e[:, 0::2].abs().max()))
        worst_yd = max(worst_yd, float(e[:, 1::2].abs().max()))
    assert worst_y < 1e-6, f"position outputs differ by {worst_y:.2e}"
    assert worst_yd < 1e-6, f"output rates differ by {worst_yd:.2e}"


def test_mirrored_gait_measures_the_mirrored_outputs(task, layout):
    """Right stance: on the mirrored state the mirrored definitions give sign · stored values, except the COM,
    which the URDF's slightly asymmetric inertias move off the mirror image (it must equal Pinocchio's)."""
    robot = task.robot
    com = [i for i, k in enumerate(layout.kinds) if k == "com"]
    axes = ["xyz".index(task.problem.outputs[i].axis) for i in com]
    rest = [i for i in range(layout.n) if i not in com]
    sign = layout.mirror_sign.numpy()
    g = _gait_indices(task)[-1]
    gait = task.library.gait(task.library.names[g])
    y, yd = _measure_nodes(task, layout, g, side=1)
    assert np.abs(y[:, rest] - sign[rest] * gait.outputs[:, rest]).max() < 1e-6
    assert np.abs(yd[:, rest] - sign[rest] * gait.outputs_dot[:, rest]).max() < 1e-6
    p_ref = task.reference_states[g].p_ref[1]
    for k in range(0, len(gait.t), 5):
        q = robot.mirror_q(gait.q[k])
        c = pin.centerOfMass(robot.model, robot.data, q) - p_ref[k]
        assert np.abs(y[k, com] - c[axes]).max() < 1e-9
    assert np.abs(y[:, com] - sign[com] * gait.outputs[:, com]).max() < 2e-3  # the asymmetry is small


def test_measured_outputs_equal_pinocchio_at_random_states(task, layout):
    """Away from any gait: Pinocchio's measure_outputs, and central differences of it for the rates."""
    robot, outputs = task.robot, task.problem.outputs
    rng = np.random.default_rng(3)
    n = 12
    qs, vs = [], []
    for _ in range(n):
        q = robot.random_configuration(rng)
        q[:3] = rng.uniform(-1, 1, 3)
        qs.append(q)
        vs.append(rng.normal(size=robot.nv))
    p_ref = rng.uniform(-0.5, 0.5, (n, 3))
    mj = [pin_to_mujoco(robot, q, v) for q, v in zip(qs, vs, strict=True)]
    backend = _backend(task, n)
    backend.reset(np.arange(n), np.stack([m[0] for m in mj]), np.stack([m[1] for m in mj]))
    y, yd = measure(layout, backend.state(), torch.zeros(n, dtype=torch.bool), torch.from_numpy(p_ref),
                    torch.zeros(n, dtype=F64))  # fmt: skip
    h = 1e-6
    for k in range(n):
        want = measure_outputs(robot, outputs, qs[k], p_ref[k])
        plus = measure_outputs(robot, outputs, pin.integrate(robot.model, qs[k], h * vs[k]), p_ref[k])
        minus = measure_outputs(robot, outputs, pin.integrate(robot.model, qs[k], -h * vs[k]), p_ref[k])
        diff = (plus - minus) / (2 * h)
        ang = layout.is_angle.numpy()
        diff[ang] = (np.angle(np.exp(1j * (plus - minus)))[ang]) / (2 * h)
        assert np.abs(np.angle(np.exp(1j * (y[k].numpy() - want)))).max() < 1e-9
        assert np.abs(yd[k].numpy() - diff).max() < 1e-5 * max(1.0, np.abs(diff).max())


def test_heading_frame_undoes_a_turn_of_the_whole_robot(task, layout):
    """Turning the robot and its stance point by ψ about the vertical and measuring in the heading ψ gives the
    same outputs: the stance frame makes the reference independent of where the robot faces."""
    states = task.reference_states[0]
    k = len(states.t) // 2
    psi = 0.7
    c, s = np.cos(psi), np.sin(psi)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    qpos, qvel = states.qpos[0, k].copy(), states.qvel[0, k].copy()
    turned_q, turned_v = qpos.copy(), qvel.copy()
    turned_q[:3] = Rz @ qpos[:3]
    turned_q[3:7] = (pin.Quaternion(Rz) * pin.Quaternion(qpos[3], *qpos[4:7])).coeffs()[[3, 0, 1, 2]]
    turned_v[:3] = Rz @ qvel[:3]  # world linear velocity turns; the base-frame angular velocity does not
    backend = _backend(task, 2)
    backend.reset(np.arange(2), np.stack([qpos, turned_q]), np.stack([qvel, turned_v]))
    p_ref = torch.from_numpy(np.stack([states.p_ref[0, k], Rz @ states.p_ref[0, k]]))
    heading = torch.tensor([0.0, psi], dtype=F64)
    y, yd = measure(layout, backend.state(), torch.zeros(2, dtype=torch.bool), p_ref, heading)
    assert torch.allclose(y[0], y[1], atol=1e-9) and torch.allclose(yd[0], yd[1], atol=1e-9)
    # without the heading the turned robot is far off
    y_raw, _ = measure(layout, backend.state(), torch.zeros(2, dtype=torch.bool), p_ref, torch.zeros(2, dtype=F64))
    assert (y_raw[0] - y_raw[1]).abs().max() > 0.1


def test_state_after_stepping_is_the_state_mujoco_computes_from_scratch(task):
    """A step ends with the position and velocity stages of the new state: sites, COM and their velocities equal
    what a reset (mj_forward) onto the same qpos/qvel computes."""
    stepped, fresh = _backend(task, 1), _backend(task, 1)
    states = task.reference_states[0]
    stepped.reset(np.arange(1), states.qpos[0, :1], states.qvel[0, :1])
    for _ in range(3):
        stepped.step(states.qpos[0, :1, 7:] + 0.05)
    after = stepped.state()
    fresh.reset(np.arange(1), after.qpos.numpy(), after.qvel.numpy())
    again = fresh.state()
    for name in ("base_rot", "site_pos", "site_rot", "site_vel", "com_pos", "com_vel"):
        assert torch.allclose(getattr(after, name), getattr(again, name), atol=1e-10), name
    assert np.abs(after.qpos[0].numpy() - states.qpos[0, 0]).max() > 1e-3  # it did move


def test_rotation_helpers_equal_mujoco_and_torch_matmul():
    """The compiled step's fusible forms: quaternion → matrix as MuJoCo's mju_quat2Mat (unnormalized input), the
    broadcast product as torch.matmul for the shapes the env uses (batched, broadcast over a frame axis)."""
    import mujoco

    from hybridopt.batched_spatial import quat_wxyz_to_matrix, small_matmul

    gen = torch.Generator().manual_seed(0)
    q = torch.randn(50, 4, dtype=F64, generator=gen) * 3
    expected = np.empty((50, 9))
    for i, qi in enumerate(q.numpy()):
        mujoco.mju_quat2Mat(expected[i], qi / np.linalg.norm(qi))
    np.testing.assert_allclose(quat_wxyz_to_matrix(q).reshape(50, 9).numpy(), expected, atol=1e-12)
    for a_shape, b_shape in [((7, 3, 3), (7, 3, 3)), ((7, 5, 3), (7, 3, 3)), ((7, 2, 2, 3), (7, 1, 3, 3))]:
        a = torch.randn(a_shape, dtype=F64, generator=gen)
        b = torch.randn(b_shape, dtype=F64, generator=gen)
        torch.testing.assert_close(small_matmul(a, b), a @ b, rtol=0, atol=1e-12)
