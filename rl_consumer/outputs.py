"""The virtual-constraint outputs measured on the simulator, batched, with the optimizer's definitions.

Definitions (the problem stored in the library, see ``hybridopt.measured_outputs``): joint outputs are joint
angles; com and frame_position outputs are world-frame positions relative to the stance foot (in flight: its
last location, ``p_ref``); frame_rpy outputs are Pinocchio roll/pitch/yaw of the frame. Rates are exact time
derivatives with ``p_ref`` held fixed. Two additions for the RL task, both identities on a library gait:

- the right-stance step measures the mirrored outputs (each frame and joint replaced by its mirror, the right
  sole as stance foot); the reference mirrors its values to match (``OutputLayout.mirror_sign``);
- everything is expressed in the stance frame's heading ``psi`` (positions and rotations pre-multiplied by
  Rz(-psi)), so a robot that has turned still compares with the library; psi = 0 reproduces the optimizer.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import torch

from hybridopt.model.symmetry import mirrored_name
from hybridopt.problem import OutputSpec
from rl_consumer.backend import SimState
from rl_consumer.spatial import rpy_from_matrix, rpy_rates, small_matmul, yaw_rotation
from rl_consumer.task import Task

AXIS = {"x": 0, "y": 1, "z": 2}
ANGLE = {"roll": 0, "pitch": 1, "yaw": 2}


@dataclass
class OutputLayout:
    """Index maps from simulator data to the outputs, for the stored (left) and the mirrored (right) stance."""

    names: list[str]
    kinds: list[str]
    frame_sites: torch.Tensor  # [2, F] site of each frame slot, [left stance, right stance]
    joint_qpos: torch.Tensor  # [2, J]
    joint_qvel: torch.Tensor  # [2, J]
    index: torch.Tensor  # [n_out] position of each output in the feature vector (see `measure`)
    mirror_sign: torch.Tensor  # [n_out] right-stance value = sign * left-stance value
    is_angle: torch.Tensor  # [n_out] bool: errors wrap to [-pi, pi)
    stance_yaw: int  # output index of the stance foot's yaw, -1 if there is none
    body_xy: torch.Tensor  # [P, 2] (x, y) output pairs of the COM and non-contact frames
    swing_xy: torch.Tensor  # [P, 2] (x, y) output pairs of the swing foot
    body_yaw: torch.Tensor  # yaw outputs of non-contact frames
    swing_yaw: torch.Tensor

    @property
    def n(self) -> int:
        return len(self.names)

    @cached_property
    def turned_pairs(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(x outputs, y outputs, group) of every planar pair the commands turn and shift, body pairs (group 0)
        and swing-foot pairs (group 1) together, so one batched rotation serves both."""
        pairs = torch.cat((self.body_xy, self.swing_xy))
        return pairs[:, 0], pairs[:, 1], _groups(len(self.body_xy), len(self.swing_xy))

    @cached_property
    def turned_yaws(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(yaw outputs, group) of the body frames (group 0) and the swing foot (group 1)."""
        return torch.cat((self.body_yaw, self.swing_yaw)), _groups(len(self.body_yaw), len(self.swing_yaw))

    @staticmethod
    def build(task: Task) -> OutputLayout:
        robot, outputs = task.robot, task.problem.outputs
        swap = robot.spec.symmetry.swap
        stance_frame = robot.contact(task.feet[0]).frame
        swing_frame = robot.contact(task.feet[1]).frame
        frames = list(dict.fromkeys(o.frame for o in outputs if o.frame))
        joints = list(dict.fromkeys(o.joint for o in outputs if o.kind == "joint"))
        model = robot.model

        def qidx(j: str) -> int:
            return int(model.idx_qs[model.getJointId(j)])

        def vidx(j: str) -> int:
            return int(model.idx_vs[model.getJointId(j)])

        sites = [[task.frame_sites[f] for f in frames], [task.frame_sites[mirrored_name(f, swap)] for f in frames]]
        jq = [[qidx(j) for j in joints], [qidx(mirrored_name(j, swap)) for j in joints]]
        jv = [[vidx(j) for j in joints], [vidx(mirrored_name(j, swap)) for j in joints]]
        F = len(frames)
        index, sign, angle = [], [], []
        for out in outputs:
            index.append(_feature_index(out, frames, joints, F))
            sign.append(_mirror_sign(out, robot, qidx))
            angle.append(out.kind == "frame_rpy")
        by_name = {(o.kind, o.frame, o.axis or o.angle): i for i, o in enumerate(outputs)}

        def pair(kind: str, frame: str) -> tuple[int, int] | None:
            x, y = by_name.get((kind, frame, "x")), by_name.get((kind, frame, "y"))
            return (x, y) if x is not None and y is not None else None

        body_frames = [f for f in frames if f not in (stance_frame, swing_frame)]
        body_xy = [p for p in [pair("com", ""), *(pair("frame_position", f) for f in body_frames)] if p]
        swing_xy = [p for p in [pair("frame_position", swing_frame)] if p]
        yaw = {f: by_name.get(("frame_rpy", f, "yaw")) for f in frames}
        return OutputLayout(
            names=[o.name for o in outputs],
            kinds=[o.kind for o in outputs],
            frame_sites=torch.tensor(sites, dtype=torch.long).reshape(2, F),
            joint_qpos=torch.tensor(jq, dtype=torch.long).reshape(2, len(joints)),
            joint_qvel=torch.tensor(jv, dtype=torch.long).reshape(2, len(joints)),
            index=torch.tensor(index, dtype=torch.long),
            mirror_sign=torch.tensor(sign, dtype=torch.float64),
            is_angle=torch.tensor(angle, dtype=torch.bool),
            stance_yaw=-1 if yaw.get(stance_frame) is None else int(yaw[stance_frame]),  # type: ignore[arg-type]
            body_xy=torch.tensor(body_xy, dtype=torch.long).reshape(-1, 2),
            swing_xy=torch.tensor(swing_xy, dtype=torch.long).reshape(-1, 2),
            body_yaw=torch.tensor([yaw[f] for f in body_frames if yaw[f] is not None], dtype=torch.long),
            swing_yaw=torch.tensor([yaw[swing_frame]] if yaw.get(swing_frame) is not None else [], dtype=torch.long),
        )


def _groups(body: int, swing: int) -> torch.Tensor:
    return torch.cat((torch.zeros(body, dtype=torch.long), torch.ones(swing, dtype=torch.long)))


def _feature_index(out: OutputSpec, frames: list[str], joints: list[str], F: int) -> int:
    """Feature vector = [com (3) | frame positions (3F) | frame rpy (3F) | joints (J)]."""
    if out.kind == "com":
        return AXIS[out.axis]
    if out.kind == "frame_position":
        return 3 + 3 * frames.index(out.frame) + AXIS[out.axis]
    if out.kind == "frame_rpy":
        return 3 + 3 * F + 3 * frames.index(out.frame) + ANGLE[out.angle]
    if out.kind == "joint":
        return 3 + 6 * F + joints.index(out.joint)
    raise ValueError(f"unknown output kind {out.kind!r}")


def _mirror_sign(out: OutputSpec, robot, qidx) -> float:
    """Reflection about the sagittal plane: y positions, roll and yaw change sign; a joint takes the sign of
    the robot's mirror map (roll/yaw joints flip)."""
    if out.kind in ("com", "frame_position"):
        return -1.0 if out.axis == "y" else 1.0
    if out.kind == "frame_rpy":
        return -1.0 if out.angle in ("roll", "yaw") else 1.0
    return float(robot.mirror.q_sign[qidx(mirrored_name(out.joint, robot.spec.symmetry.swap))])


def measure(
    layout: OutputLayout,
    state: SimState,
    right: torch.Tensor,
    p_ref: torch.Tensor,
    heading: torch.Tensor,
    frame: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Measured outputs y and rates ẏ [N, n_out] for stance side `right` [N] (bool), stance reference point
    `p_ref` [N, 3] and stance-frame heading [N]; `frame` = yaw_rotation(heading) where the caller has it."""
    side = right.long()  # row of the index maps: 0 left stance, 1 right stance
    sites = layout.frame_sites.index_select(0, side)  # [N, F]
    rows = torch.arange(len(sites))[:, None]
    turn_t = yaw_rotation(heading) if frame is None else frame  # row vectors: v' = v @ turnᵀ
    turn = turn_t.transpose(1, 2)  # [N, 3, 3]: world → stance frame
    points = torch.cat((state.com_pos[:, None], state.site_pos[rows, sites]), dim=1) - p_ref[:, None]  # [N, 1+F, 3]
    vel = state.site_vel[rows, sites]  # [N, F, 6] (angular, linear)
    rates = torch.cat((state.com_vel[:, None], vel[..., 3:], vel[..., :3]), dim=1)  # [N, 1+2F, 3]
    R = small_matmul(turn[:, None], state.site_rot[rows, sites])
    rpy = rpy_from_matrix(R)  # [N, F, 3]
    points, rates = small_matmul(points, turn_t).flatten(1), small_matmul(rates, turn_t)
    F = sites.shape[1]
    joints, joint_rates = layout.joint_qpos.index_select(0, side), layout.joint_qvel.index_select(0, side)
    y_feat = torch.cat((points, rpy.flatten(1), state.qpos.gather(1, joints)), dim=1)
    yd_feat = torch.cat(
        (rates[:, : 1 + F].flatten(1), rpy_rates(rpy, rates[:, 1 + F :]).flatten(1), state.qvel.gather(1, joint_rates)),
        dim=1,
    )
    return y_feat.index_select(1, layout.index), yd_feat.index_select(1, layout.index)
