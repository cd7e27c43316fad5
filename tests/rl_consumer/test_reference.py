"""The torch reference equals the numpy reader (GaitLibrary / Gait.desired): nearest and interpolated gaits, the
mirrored right-stance step, the standing pose; and the lateral/yaw bending keeps rates consistent."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rl_consumer.outputs import OutputLayout
from rl_consumer.reference import TorchGaitLibrary, bend_for_commands
from rl_consumer.synthetic import cached_synthetic_library
from rl_consumer.task import load_task

F64 = torch.float64


@pytest.fixture(scope="module")
def task(tmp_path_factory):
    return load_task(cached_synthetic_library(tmp_path_factory.getbasetemp()))


@pytest.fixture(scope="module")
def layout(task):
    return OutputLayout.build(task)


def _reference(task, layout, interpolate: bool, dtype=F64) -> TorchGaitLibrary:
    flight = [not d.contacts for d in task.problem.system.domains]
    return TorchGaitLibrary(task.library, flight, layout, task.standing_outputs, interpolate, dtype)


def _samples(task, n: int = 200):
    rng = np.random.default_rng(1)
    speeds = rng.uniform(task.library.speeds[0], task.library.speeds[-1], n)
    speeds[:3] = task.library.speeds  # exactly on stored gaits
    speeds[3] = 0.5 * (task.library.speeds[0] + task.library.speeds[1])  # halfway between two gaits
    phases = rng.uniform(-0.3, 1.3, n)
    g = task.library.gait(task.library.names[0])
    phases[:5] = [0.0, 1.0, g.domain_durations[0] / g.step_duration, 0.5, 1e-12]  # ends and a domain boundary
    return speeds, phases


@pytest.mark.parametrize("interpolate", [False, True])
def test_step_reference_equals_the_numpy_reader(task, layout, interpolate):
    ref = _reference(task, layout, interpolate)
    speeds, phases = _samples(task)
    y, yd, dom = ref.step_desired(torch.tensor(speeds), torch.tensor(phases))
    for i, (v, p) in enumerate(zip(speeds, phases, strict=True)):
        gait = task.library.interpolate(v) if interpolate else task.library.nearest(v)
        y_np, yd_np = gait.desired(p)
        assert np.abs(y[i].numpy() - y_np[0]).max() < 1e-12
        assert np.abs(yd[i].numpy() - yd_np[0]).max() < 1e-10
        assert int(dom[i]) == int(gait.domain_at(p)[0])
    if interpolate:  # the interpolated reference differs from the nearest one between gaits
        y_near, _, _ = _reference(task, layout, False).step_desired(torch.tensor(speeds), torch.tensor(phases))
        assert (y - y_near).abs().max() > 1e-3


def test_float32_reference_is_close(task, layout):
    speeds, phases = _samples(task)
    y64, _, _ = _reference(task, layout, False).step_desired(torch.tensor(speeds), torch.tensor(phases))
    y32, _, _ = _reference(task, layout, False, torch.float32).step_desired(torch.tensor(speeds), torch.tensor(phases))
    assert (y64 - y32.double()).abs().max() < 1e-5


def test_gait_period_is_two_steps_and_the_second_is_mirrored(task, layout):
    ref = _reference(task, layout, False)
    n = 50
    speeds = torch.full((n,), 2.0, dtype=F64)
    phase = torch.linspace(0.0, 0.999, n, dtype=F64)
    out = ref.evaluate(speeds, phase, torch.zeros(n, dtype=torch.bool))
    gait = task.library.nearest(2.0)
    sign = layout.mirror_sign.numpy()
    for i, p in enumerate(phase.numpy()):
        right = p >= 0.5
        y_np, yd_np = gait.desired(2 * p - 1 if right else 2 * p)
        s = sign if right else 1.0
        assert bool(out.right[i]) == right
        assert np.abs(out.y[i].numpy() - s * y_np[0]).max() < 1e-12
        assert np.abs(out.ydot[i].numpy() - s * yd_np[0]).max() < 1e-10
        assert bool(out.in_flight[i]) == (not task.problem.system.domains[gait.domain_at(2 * p % 1)[0]].contacts)
    names = layout.names
    assert sign[names.index("com_y")] == -1 and sign[names.index("com_x")] == 1
    assert sign[names.index("pelvis_yaw")] == -1 and sign[names.index("pelvis_pitch")] == 1
    assert sign[names.index("left_shoulder_roll")] == -1 and sign[names.index("left_elbow")] == 1


def test_standing_pose(task, layout, tmp_path_factory):
    n = 4
    standing = torch.ones(n, dtype=torch.bool)
    out = _reference(task, layout, False).evaluate(torch.zeros(n, dtype=F64), torch.rand(n, dtype=F64), standing)
    stored = task.library.standing.desired(0.0)[0][0]
    assert np.abs(out.y.numpy() - stored).max() < 1e-12
    assert out.ydot.abs().max() == 0 and not out.right.any() and not out.in_flight.any()
    # a library without a standing pose falls back to the outputs of the default pose
    bare = load_task(cached_synthetic_library(tmp_path_factory.getbasetemp(), standing=False))
    assert bare.library.standing is None
    zeros = torch.zeros(n, dtype=F64)
    out = _reference(bare, OutputLayout.build(bare), False).evaluate(zeros, zeros, standing)
    assert np.abs(out.y.numpy() - bare.standing_outputs).max() < 1e-12
    assert np.abs(bare.standing_outputs - stored).max() < 1e-9  # same pose, same definitions


def test_commands_bend_the_reference_consistently(task, layout):
    ref = _reference(task, layout, False)
    n = 64
    speeds = torch.full((n,), 2.0, dtype=F64)
    phase = torch.linspace(0.01, 0.45, n, dtype=F64)
    base = ref.evaluate(speeds, phase, torch.zeros(n, dtype=torch.bool))
    zero = torch.zeros(n, dtype=F64)
    y0, yd0 = bend_for_commands(layout, base.y, base.ydot, base.step_time, base.step_duration, zero, zero)
    assert torch.equal(y0, base.y) and torch.equal(yd0, base.ydot)
    vy, wz = torch.full((n,), 0.4, dtype=F64), torch.full((n,), -0.3, dtype=F64)
    y, _ = bend_for_commands(layout, base.y, base.ydot, base.step_time, base.step_duration, vy, zero)
    i = layout.names.index
    tau, T = base.step_time, base.step_duration
    assert torch.allclose(y[:, i("com_y")] - base.y[:, i("com_y")], 0.4 * tau)
    assert torch.allclose(y[:, i("swing_foot_y")] - base.y[:, i("swing_foot_y")], 0.4 * (2 * tau - T))
    assert torch.equal(y[:, i("stance_foot_y")], base.y[:, i("stance_foot_y")])
    # with both commands, the bent rates are the time derivatives of the bent positions
    h = 1e-6
    ref_h = ref.evaluate(speeds, phase + h / (2 * T), torch.zeros(n, dtype=torch.bool))
    y_a, yd_a = bend_for_commands(layout, base.y, base.ydot, tau, T, vy, wz)
    y_b, _ = bend_for_commands(layout, ref_h.y, ref_h.ydot, ref_h.step_time, T, vy, wz)
    assert torch.allclose((y_b - y_a) / h, yd_a, atol=1e-4)
    assert torch.allclose(y_a[:, i("pelvis_yaw")] - base.y[:, i("pelvis_yaw")], -0.3 * tau)
    assert torch.allclose(y_a[:, i("swing_foot_yaw")] - base.y[:, i("swing_foot_yaw")], -0.3 * (2 * tau - T))
