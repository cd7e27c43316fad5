"""Every virtual-constraint output kind, defined once, with its three evaluations.

An output kind (``joint``, ``com``, ``frame_position``, ``frame_rpy``) is one class below that says which
problem-file keys it takes and how its value is computed three ways: symbolically on CasADi graphs (the optimizer's
virtual constraints), numerically with Pinocchio (``hybridopt verify``, simulators) and batched in torch on a
simulator's state (the RL consumer). Keeping the three side by side is what keeps them the same definition; the
tests check that they agree. A new kind is one more class in :data:`OUTPUT_KINDS`.

The definitions: positions (``com``, ``frame_position``) are world-frame and relative to a reference point, the
stance foot (in flight: its last location), so a gait is independent of where in the world it happens;
orientations are Pinocchio roll/pitch/yaw of a frame in the world (R = Rz(yaw) Ry(pitch) Rx(roll)); ``joint`` is a
joint angle. The batched evaluation also takes a heading ψ and expresses everything in Rz(ψ)ᵀ (the stance frame of
a robot that has turned); ψ = 0 is the definition above.

Each evaluation imports its library when it runs, so reading a problem file imports neither CasADi nor torch, and
hybridopt never imports torch unless a batched evaluation is asked for (the RL consumer asks); they take their
rotation helpers from :mod:`hybridopt.batched_spatial`, which shares the conventions above.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import pinocchio as pin

from hybridopt.model.symmetry import mirrored_name

if TYPE_CHECKING:
    import casadi as ca
    import torch

    from hybridopt.config import OutputSpec
    from hybridopt.model.robot import Robot
    from hybridopt.model.symbolic import Kinematics

AXIS = {"x": 0, "y": 1, "z": 2}
ANGLE = {"roll": 0, "pitch": 1, "yaw": 2}


# ------------------------------------------------------------------------------------ the points evaluated at
@dataclass
class SymbolicPoint:
    """A configuration on CasADi graphs: its kinematics, and the reference point positions are relative to."""

    robot: Robot
    q: ca.SX
    kin: Kinematics
    p_ref: ca.SX
    _com: ca.SX | None = field(default=None, repr=False)

    @property
    def com(self) -> ca.SX:
        """Built on first use and shared, so several COM outputs add one COM graph."""
        if self._com is None:
            self._com = self.robot.symbolic.com(self.kin)
        return self._com


@dataclass
class NumericPoint:
    """A configuration on which Pinocchio's frame kinematics have run (``robot.data`` holds them)."""

    robot: Robot
    q: np.ndarray
    p_ref: np.ndarray
    _com: np.ndarray | None = field(default=None, repr=False)

    @staticmethod
    def at(robot: Robot, q: np.ndarray, p_ref: np.ndarray) -> NumericPoint:
        pin.framesForwardKinematics(robot.model, robot.data, q)
        return NumericPoint(robot, q, p_ref)

    @property
    def com(self) -> np.ndarray:
        if self._com is None:
            self._com = pin.centerOfMass(self.robot.model, self.robot.data, self.q)
        return self._com

    def placement(self, frame: str) -> pin.SE3:
        return self.robot.data.oMf[self.robot.model.getFrameId(frame)]


@dataclass
class BatchedPoint:
    """N simulator states read at the slots the outputs use, world frame: the frames' positions [N, F, 3],
    rotations [N, F, 3, 3] and velocities [N, F, 6] (angular, linear), the COM's position and velocity [N, 3], the
    joints' positions and velocities [N, J]; ``p_ref`` [N, 3] the reference point and ``turn_t`` [N, 3, 3] = Rz(ψ):
    row vectors v @ turn_t are in the heading frame. Whoever builds it picks the sites and joints of each row, so
    a row can measure the mirrored outputs."""

    frame_pos: torch.Tensor
    frame_rot: torch.Tensor
    frame_vel: torch.Tensor
    com_pos: torch.Tensor
    com_vel: torch.Tensor
    joint_pos: torch.Tensor
    joint_vel: torch.Tensor
    p_ref: torch.Tensor
    turn_t: torch.Tensor


@dataclass(frozen=True)
class Slots:
    """The distinct frames and joints the outputs name: a batched evaluation computes every axis of every slot,
    and each output picks its column (:meth:`OutputKind.feature`)."""

    frames: tuple[str, ...]
    joints: tuple[str, ...]

    @staticmethod
    def of(outputs: tuple[OutputSpec, ...]) -> Slots:
        frames = tuple(dict.fromkeys(o.frame for o in outputs if o.frame))
        return Slots(frames, tuple(dict.fromkeys(o.joint for o in outputs if o.joint)))


# ------------------------------------------------------------------------------------ the kinds
class OutputKind(ABC):
    """One kind of output: its problem-file keys and its symbolic, numeric and batched evaluations (abstract, so a
    kind that lacks one of them cannot be registered)."""

    name: ClassVar[str]
    keys: ClassVar[tuple[str, ...]]  # the keys it needs, in the order of a default output name
    is_angle: ClassVar[bool] = False  # errors of its values wrap to [-π, π)

    @abstractmethod
    def symbolic(self, out: OutputSpec, point: SymbolicPoint) -> ca.SX:
        """The value as a CasADi expression of the point's configuration and reference point."""

    @abstractmethod
    def numeric(self, out: OutputSpec, point: NumericPoint) -> float:
        """The value from Pinocchio's kinematics at the point."""

    @abstractmethod
    def batched(self, point: BatchedPoint) -> tuple[torch.Tensor, torch.Tensor]:
        """Values and time derivatives [N, width] of every slot (the reference point held fixed in time)."""

    @abstractmethod
    def width(self, slots: Slots) -> int:
        """The number of columns of :meth:`batched` for these slots."""

    @abstractmethod
    def feature(self, out: OutputSpec, slots: Slots) -> int:
        """The column of ``out`` in :meth:`batched`."""

    @abstractmethod
    def mirror_sign(self, out: OutputSpec, robot: Robot) -> float:
        """Reflection about the sagittal plane: the mirrored output's value is sign · this one's on the mirrored
        motion."""


class Joint(OutputKind):
    name, keys = "joint", ("joint",)

    def symbolic(self, out: OutputSpec, point: SymbolicPoint) -> ca.SX:
        return point.q[_q_index(point.robot, out.joint)]

    def numeric(self, out: OutputSpec, point: NumericPoint) -> float:
        return point.q[_q_index(point.robot, out.joint)]

    def batched(self, point: BatchedPoint) -> tuple[torch.Tensor, torch.Tensor]:
        return point.joint_pos, point.joint_vel

    def width(self, slots: Slots) -> int:
        return len(slots.joints)

    def feature(self, out: OutputSpec, slots: Slots) -> int:
        return slots.joints.index(out.joint)

    def mirror_sign(self, out: OutputSpec, robot: Robot) -> float:
        """The sign of the robot's mirror map (roll and yaw joints flip)."""
        return float(robot.mirror.q_sign[_q_index(robot, mirrored_name(out.joint, robot.spec.symmetry.swap))])


class _Position(OutputKind):
    """A world-frame point relative to the reference point, one axis of it; y flips under the mirror."""

    def mirror_sign(self, out: OutputSpec, robot: Robot) -> float:
        return -1.0 if out.axis == "y" else 1.0


class Com(_Position):
    name, keys = "com", ("axis",)

    def symbolic(self, out: OutputSpec, point: SymbolicPoint) -> ca.SX:
        return point.com[AXIS[out.axis]] - point.p_ref[AXIS[out.axis]]

    def numeric(self, out: OutputSpec, point: NumericPoint) -> float:
        return point.com[AXIS[out.axis]] - point.p_ref[AXIS[out.axis]]

    def batched(self, point: BatchedPoint) -> tuple[torch.Tensor, torch.Tensor]:
        from hybridopt.batched_spatial import small_matmul

        position, velocity = (point.com_pos - point.p_ref)[:, None], point.com_vel[:, None]  # [N, 1, 3]
        return small_matmul(position, point.turn_t)[:, 0], small_matmul(velocity, point.turn_t)[:, 0]

    def width(self, slots: Slots) -> int:
        return 3

    def feature(self, out: OutputSpec, slots: Slots) -> int:
        return AXIS[out.axis]


class FramePosition(_Position):
    name, keys = "frame_position", ("frame", "axis")

    def symbolic(self, out: OutputSpec, point: SymbolicPoint) -> ca.SX:
        p = point.robot.symbolic.frame_placement(point.kin, out.frame).p
        return p[AXIS[out.axis]] - point.p_ref[AXIS[out.axis]]

    def numeric(self, out: OutputSpec, point: NumericPoint) -> float:
        return point.placement(out.frame).translation[AXIS[out.axis]] - point.p_ref[AXIS[out.axis]]

    def batched(self, point: BatchedPoint) -> tuple[torch.Tensor, torch.Tensor]:
        from hybridopt.batched_spatial import small_matmul

        positions = point.frame_pos - point.p_ref[:, None]  # [N, F, 3]
        velocities = point.frame_vel[..., 3:]
        return small_matmul(positions, point.turn_t).flatten(1), small_matmul(velocities, point.turn_t).flatten(1)

    def width(self, slots: Slots) -> int:
        return 3 * len(slots.frames)

    def feature(self, out: OutputSpec, slots: Slots) -> int:
        return 3 * slots.frames.index(out.frame) + AXIS[out.axis]


class FrameRpy(OutputKind):
    name, keys, is_angle = "frame_rpy", ("frame", "angle"), True

    def symbolic(self, out: OutputSpec, point: SymbolicPoint) -> ca.SX:
        rpy = rpy_from_rotation(point.robot.symbolic.frame_placement(point.kin, out.frame).R)
        return rpy[ANGLE[out.angle]]

    def numeric(self, out: OutputSpec, point: NumericPoint) -> float:
        return pin.rpy.matrixToRpy(point.placement(out.frame).rotation)[ANGLE[out.angle]]

    def batched(self, point: BatchedPoint) -> tuple[torch.Tensor, torch.Tensor]:
        from hybridopt.batched_spatial import rpy_from_matrix, rpy_rates, small_matmul

        turn = point.turn_t.transpose(1, 2)  # world → heading frame
        rpy = rpy_from_matrix(small_matmul(turn[:, None], point.frame_rot))  # [N, F, 3]
        omega = small_matmul(point.frame_vel[..., :3], point.turn_t)
        return rpy.flatten(1), rpy_rates(rpy, omega).flatten(1)

    def width(self, slots: Slots) -> int:
        return 3 * len(slots.frames)

    def feature(self, out: OutputSpec, slots: Slots) -> int:
        return 3 * slots.frames.index(out.frame) + ANGLE[out.angle]

    def mirror_sign(self, out: OutputSpec, robot: Robot) -> float:
        return -1.0 if out.angle in ("roll", "yaw") else 1.0


OUTPUT_KINDS: dict[str, OutputKind] = {k.name: k for k in (Joint(), Com(), FramePosition(), FrameRpy())}


def kind_of(out: OutputSpec) -> OutputKind:
    try:
        return OUTPUT_KINDS[out.kind]
    except KeyError:
        raise ValueError(f"unknown output kind {out.kind!r}") from None


# ------------------------------------------------------------------------------------ shared pieces
def rpy_from_rotation(R: Any) -> tuple[Any, Any, Any]:
    """(roll, pitch, yaw) of a CasADi rotation, Pinocchio's convention away from pitch ±π/2."""
    import casadi as ca

    roll = ca.atan2(R[2, 1], R[2, 2])
    pitch = ca.atan2(-R[2, 0], ca.sqrt(R[0, 0] ** 2 + R[1, 0] ** 2))
    yaw = ca.atan2(R[1, 0], R[0, 0])
    return roll, pitch, yaw


def _q_index(robot: Robot, joint: str) -> int:
    return robot.model.idx_qs[robot.model.getJointId(joint)]
