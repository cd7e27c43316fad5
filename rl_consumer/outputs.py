"""The virtual-constraint outputs measured on the simulator, batched, with the optimizer's definitions.

Definitions (the problem stored in the library): each output kind and its batched evaluation are in
``hybridopt.output_kinds``; positions are relative to the stance foot (in flight: its last location, ``p_ref``),
and rates are exact time derivatives with ``p_ref`` held fixed. This module lays the outputs out on the
simulator's sites and joints. Two additions for the RL task, both identities on a library gait:

- the right-stance step measures the mirrored outputs (each frame and joint replaced by its mirror, the right
  sole as stance foot); the reference mirrors its values to match (``OutputLayout.mirror_sign``);
- everything is expressed in the stance frame's heading ``psi`` (positions and rotations pre-multiplied by
  Rz(-psi)), so a robot that has turned still compares with the library; psi = 0 reproduces the optimizer.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import torch

from hybridopt.batched_spatial import yaw_rotation
from hybridopt.model.symmetry import mirrored_name
from hybridopt.output_kinds import OUTPUT_KINDS, BatchedPoint, OutputKind, Slots, kind_of
from rl_consumer.backend import SimState
from rl_consumer.task import Task


@dataclass
class OutputLayout:
    """Index maps from simulator data to the outputs, for the stored (left) and the mirrored (right) stance."""

    names: list[str]
    kinds: list[str]
    frame_sites: torch.Tensor  # [2, F] site of each frame slot, [left stance, right stance]
    joint_qpos: torch.Tensor  # [2, J]
    joint_qvel: torch.Tensor  # [2, J]
    blocks: tuple[OutputKind, ...]  # the kinds evaluated, in the order of their columns in the feature vector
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
        slots = Slots.of(outputs)
        frames, joints = list(slots.frames), list(slots.joints)
        model = robot.model

        def qidx(j: str) -> int:
            return int(model.idx_qs[model.getJointId(j)])

        def vidx(j: str) -> int:
            return int(model.idx_vs[model.getJointId(j)])

        sites = [[task.frame_sites[f] for f in frames], [task.frame_sites[mirrored_name(f, swap)] for f in frames]]
        jq = [[qidx(j) for j in joints], [qidx(mirrored_name(j, swap)) for j in joints]]
        jv = [[vidx(j) for j in joints], [vidx(mirrored_name(j, swap)) for j in joints]]
        F = len(frames)
        used = {o.kind for o in outputs}
        blocks = tuple(k for name, k in OUTPUT_KINDS.items() if name in used)
        offsets = dict(zip([k.name for k in blocks], _offsets([k.width(slots) for k in blocks]), strict=True))
        index = [offsets[o.kind] + kind_of(o).feature(o, slots) for o in outputs]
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
            blocks=blocks,
            index=torch.tensor(index, dtype=torch.long),
            mirror_sign=torch.tensor([kind_of(o).mirror_sign(o, robot) for o in outputs], dtype=torch.float64),
            is_angle=torch.tensor([kind_of(o).is_angle for o in outputs], dtype=torch.bool),
            stance_yaw=-1 if yaw.get(stance_frame) is None else int(yaw[stance_frame]),  # type: ignore[arg-type]
            body_xy=torch.tensor(body_xy, dtype=torch.long).reshape(-1, 2),
            swing_xy=torch.tensor(swing_xy, dtype=torch.long).reshape(-1, 2),
            body_yaw=torch.tensor([yaw[f] for f in body_frames if yaw[f] is not None], dtype=torch.long),
            swing_yaw=torch.tensor([yaw[swing_frame]] if yaw.get(swing_frame) is not None else [], dtype=torch.long),
        )


def _groups(body: int, swing: int) -> torch.Tensor:
    return torch.cat((torch.zeros(body, dtype=torch.long), torch.ones(swing, dtype=torch.long)))


def _offsets(widths: list[int]) -> list[int]:
    """The first column of each block when the blocks are laid side by side."""
    return [sum(widths[:i]) for i in range(len(widths))]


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
    point = BatchedPoint(
        frame_pos=state.site_pos[rows, sites],
        frame_rot=state.site_rot[rows, sites],
        frame_vel=state.site_vel[rows, sites],
        com_pos=state.com_pos,
        com_vel=state.com_vel,
        joint_pos=state.qpos.gather(1, layout.joint_qpos.index_select(0, side)),
        joint_vel=state.qvel.gather(1, layout.joint_qvel.index_select(0, side)),
        p_ref=p_ref,
        turn_t=yaw_rotation(heading) if frame is None else frame,
    )
    blocks = [kind.batched(point) for kind in layout.blocks]
    y_feat, yd_feat = torch.cat([y for y, _ in blocks], dim=1), torch.cat([yd for _, yd in blocks], dim=1)
    return y_feat.index_select(1, layout.index), yd_feat.index_select(1, layout.index)
