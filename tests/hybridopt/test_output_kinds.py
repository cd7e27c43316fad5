"""Every output kind's three evaluations agree: the optimizer's CasADi graphs, Pinocchio's numeric kinematics
(``verify``) and the batched torch evaluation (the RL consumer), at random configurations of the G1 and RABBIT,
in the conventions the callers use: positions relative to the stance point, the right stance measuring the
mirrored outputs, the heading frame, and the mirror signs the reference applies."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin
import pytest
import torch

from hybridopt.config import OutputSpec, load_problem
from hybridopt.measured_outputs import measure_outputs
from hybridopt.model.robot import Robot
from hybridopt.model.symmetry import mirrored_name
from hybridopt.output_kinds import ANGLE, AXIS, OUTPUT_KINDS, BatchedPoint, Slots, kind_of
from hybridopt.transcription.outputs import output_functions
from tests import ROOT

F64 = torch.float64
PROBLEMS = {"g1": ["robots/g1/run.yaml"], "rabbit": ["robots/rabbit/walk.yaml", "robots/rabbit/run.yaml"]}
EXTRA_FRAMES = {"g1": ("pelvis", "left_sole", "torso_link"), "rabbit": ("torso", "left_foot")}


@dataclass
class PinocchioState:
    """A batched simulator state made from Pinocchio, one site per frame, joints in Pinocchio's q and v layout."""

    qpos: torch.Tensor
    qvel: torch.Tensor
    site_pos: torch.Tensor
    site_rot: torch.Tensor
    site_vel: torch.Tensor
    com_pos: torch.Tensor
    com_vel: torch.Tensor


def _every_kind(robot_name: str) -> tuple[OutputSpec, ...]:
    """The problem files' outputs, and every axis and angle of every kind on a few frames besides."""
    outputs: dict[str, OutputSpec] = {}
    for rel in PROBLEMS[robot_name]:
        outputs.update({o.name: o for o in load_problem(ROOT / rel).outputs})
    extra = [OutputSpec(f"com:{a}", "com", axis=a) for a in AXIS]
    for frame in EXTRA_FRAMES[robot_name]:
        extra += [OutputSpec(f"p:{frame}:{a}", "frame_position", frame=frame, axis=a) for a in AXIS]
        extra += [OutputSpec(f"r:{frame}:{a}", "frame_rpy", frame=frame, angle=a) for a in ANGLE]
    outputs.update({o.name: o for o in extra})
    return tuple(outputs.values())


def _mirrored(robot: Robot, outputs: tuple[OutputSpec, ...]) -> tuple[OutputSpec, ...]:
    swap = robot.spec.symmetry.swap
    return tuple(replace(o, frame=mirrored_name(o.frame, swap), joint=mirrored_name(o.joint, swap)) for o in outputs)


def _random_states(robot: Robot, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    qs = np.stack([robot.random_configuration(rng) for _ in range(n)])
    vs = rng.normal(size=(n, robot.nv))
    return qs, vs, rng.uniform(-0.5, 0.5, (n, 3))


def _pinocchio_state(robot: Robot, frames: list[str], qs: np.ndarray, vs: np.ndarray) -> PinocchioState:
    model, data = robot.model, robot.data
    pos, rot, vel, com, com_vel = [], [], [], [], []
    for q, v in zip(qs, vs, strict=True):
        pin.forwardKinematics(model, data, q, v)
        pin.updateFramePlacements(model, data)
        ids = [model.getFrameId(f) for f in frames]
        pos.append([data.oMf[i].translation.copy() for i in ids])  # copies: data is overwritten
        rot.append([data.oMf[i].rotation.copy() for i in ids])
        twists = [pin.getFrameVelocity(model, data, i, pin.LOCAL_WORLD_ALIGNED) for i in ids]
        vel.append([np.concatenate((t.angular, t.linear)) for t in twists])
        com.append(pin.centerOfMass(model, data, q, v).copy())
        com_vel.append(data.vcom[0].copy())
    return PinocchioState(*(torch.tensor(np.asarray(a), dtype=F64) for a in (qs, vs, pos, rot, vel, com, com_vel)))


def _batched(
    robot: Robot,
    outputs: tuple[OutputSpec, ...],
    qs: np.ndarray,
    vs: np.ndarray,
    p_ref: np.ndarray,
    right: np.ndarray,
    heading: torch.Tensor,
    turn: torch.Tensor | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """y, ẏ [N, n_out] of each output picked from its kind's batched evaluation; the right-stance rows read the
    mirrored frames and joints, as the RL consumer's layout does. ``turn`` rotates the whole state first."""
    swap = robot.spec.symmetry.swap
    slots = Slots.of(outputs)
    sites = list(dict.fromkeys([*slots.frames, *(mirrored_name(f, swap) for f in slots.frames)]))
    table = torch.tensor([[sites.index(f) for f in slots.frames],
                          [sites.index(mirrored_name(f, swap)) for f in slots.frames]]).reshape(2, -1)  # fmt: skip
    model = robot.model
    qcol = [[model.idx_qs[model.getJointId(j)] for j in slots.joints],
            [model.idx_qs[model.getJointId(mirrored_name(j, swap))] for j in slots.joints]]  # fmt: skip
    vcol = [[model.idx_vs[model.getJointId(j)] for j in slots.joints],
            [model.idx_vs[model.getJointId(mirrored_name(j, swap))] for j in slots.joints]]  # fmt: skip
    state = _pinocchio_state(robot, sites, qs, vs)
    p = torch.tensor(p_ref, dtype=F64)
    if turn is not None:  # world vectors and rotations turned by R: v ↦ R v
        Rt = turn.transpose(1, 2)
        state.site_pos = state.site_pos @ Rt
        state.site_vel = (state.site_vel.unflatten(-1, (2, 3)) @ Rt[:, None]).flatten(-2)
        state.site_rot = turn[:, None] @ state.site_rot
        state.com_pos, state.com_vel = (state.com_pos[:, None] @ Rt)[:, 0], (state.com_vel[:, None] @ Rt)[:, 0]
        p = (p[:, None] @ Rt)[:, 0]
    side = torch.as_tensor(right).long()
    sites, rows = table.index_select(0, side), torch.arange(len(qs))[:, None]
    c, s = torch.cos(heading), torch.sin(heading)
    z, o = torch.zeros_like(c), torch.ones_like(c)
    point = BatchedPoint(
        frame_pos=state.site_pos[rows, sites],
        frame_rot=state.site_rot[rows, sites],
        frame_vel=state.site_vel[rows, sites],
        com_pos=state.com_pos,
        com_vel=state.com_vel,
        joint_pos=state.qpos.gather(1, torch.tensor(qcol).reshape(2, -1).index_select(0, side)),
        joint_vel=state.qvel.gather(1, torch.tensor(vcol).reshape(2, -1).index_select(0, side)),
        p_ref=p,
        turn_t=torch.stack((c, -s, z, s, c, z, z, z, o), dim=-1).unflatten(-1, (3, 3)),
    )
    blocks = {name: kind.batched(point) for name, kind in OUTPUT_KINDS.items() if any(o.kind == name for o in outputs)}
    cols = [kind_of(o).feature(o, slots) for o in outputs]
    y = torch.stack([blocks[o.kind][0][:, c] for o, c in zip(outputs, cols, strict=True)], dim=1)
    yd = torch.stack([blocks[o.kind][1][:, c] for o, c in zip(outputs, cols, strict=True)], dim=1)
    return y.numpy(), yd.numpy()


def _angle_error(a: np.ndarray, b: np.ndarray, is_angle: np.ndarray) -> np.ndarray:
    err = a - b
    return np.where(is_angle, np.angle(np.exp(1j * err)), err)


@pytest.fixture(params=["g1", "rabbit"], scope="module")
def case(request):
    robot = request.getfixturevalue(request.param)
    outputs = _every_kind(request.param)
    return robot, outputs, output_functions(robot, outputs), np.array([kind_of(o).is_angle for o in outputs])


def test_the_cases_cover_every_registered_kind(case):
    _, outputs, _, _ = case
    assert {o.kind for o in outputs} == set(OUTPUT_KINDS)


def test_symbolic_equals_numeric(case):
    robot, outputs, (y_fn, _), is_angle = case
    qs, _, p_ref = _random_states(robot, 20, seed=1)
    for q, p in zip(qs, p_ref, strict=True):
        symbolic = np.asarray(y_fn(q, p)).ravel()
        assert np.abs(_angle_error(symbolic, measure_outputs(robot, outputs, q, p), is_angle)).max() < 1e-12


def test_batched_equals_numeric_and_its_rates_equal_the_symbolic_rates(case):
    robot, outputs, (_, ydot_fn), is_angle = case
    qs, vs, p_ref = _random_states(robot, 16, seed=2)
    y, yd = _batched(robot, outputs, qs, vs, p_ref, right=np.zeros(16, bool), heading=torch.zeros(16, dtype=F64))
    for k in range(16):
        assert np.abs(_angle_error(y[k], measure_outputs(robot, outputs, qs[k], p_ref[k]), is_angle)).max() < 1e-10
        want = np.asarray(ydot_fn(qs[k], vs[k], p_ref[k])).ravel()
        assert np.abs(yd[k] - want).max() < 1e-10 * max(1.0, np.abs(want).max())


def test_right_stance_rows_measure_the_mirrored_outputs(case):
    robot, outputs, _, is_angle = case
    qs, vs, p_ref = _random_states(robot, 16, seed=3)
    right = np.arange(16) % 2 == 1
    y, yd = _batched(robot, outputs, qs, vs, p_ref, right=right, heading=torch.zeros(16, dtype=F64))
    _, mirrored_ydot = output_functions(robot, _mirrored(robot, outputs))
    for k in range(16):
        measured = _mirrored(robot, outputs) if right[k] else outputs
        assert np.abs(_angle_error(y[k], measure_outputs(robot, measured, qs[k], p_ref[k]), is_angle)).max() < 1e-10
        if right[k]:
            want = np.asarray(mirrored_ydot(qs[k], vs[k], p_ref[k])).ravel()
            assert np.abs(yd[k] - want).max() < 1e-10 * max(1.0, np.abs(want).max())


def test_the_heading_frame_undoes_a_turn_of_the_whole_state(case):
    robot, outputs, _, _ = case
    qs, vs, p_ref = _random_states(robot, 8, seed=4)
    psi = torch.linspace(-3.0, 3.0, 8, dtype=F64)
    c, s, z, o = torch.cos(psi), torch.sin(psi), torch.zeros(8, dtype=F64), torch.ones(8, dtype=F64)
    turn = torch.stack((c, -s, z, s, c, z, z, z, o), dim=-1).unflatten(-1, (3, 3))
    y0, yd0 = _batched(robot, outputs, qs, vs, p_ref, right=np.zeros(8, bool), heading=torch.zeros(8, dtype=F64))
    y1, yd1 = _batched(robot, outputs, qs, vs, p_ref, right=np.zeros(8, bool), heading=psi, turn=turn)
    assert np.abs(np.angle(np.exp(1j * (y1 - y0)))).max() < 1e-10
    assert np.abs(yd1 - yd0).max() < 1e-10 * max(1.0, np.abs(yd0).max())


def test_mirror_signs_map_the_outputs_onto_the_mirrored_motion(case):
    """The mirrored outputs on the mirrored configuration are sign · the outputs (the COM aside: the G1's
    inertias are not exactly symmetric)."""
    robot, outputs, _, is_angle = case
    sign = np.array([kind_of(o).mirror_sign(o, robot) for o in outputs])
    mirrored = _mirrored(robot, outputs)
    exact = np.array([o.kind != "com" for o in outputs])
    qs, _, p_ref = _random_states(robot, 10, seed=5)
    for q, p in zip(qs, p_ref, strict=True):
        y = measure_outputs(robot, outputs, q, p)
        y_mirrored = measure_outputs(robot, mirrored, robot.mirror_q(q), p * np.array([1.0, -1.0, 1.0]))
        assert np.abs(_angle_error(y_mirrored, sign * y, is_angle)[exact]).max() < 1e-9
