"""The Robot: one Pinocchio model with its contacts, limits, actuation and symmetry, loaded from ``robot.yaml``.

Everything above this layer (transcription, verification, the MuJoCo twin, the RL consumer) asks the Robot, so a
new robot needs a URDF and a robot file, not code.
"""

from __future__ import annotations

import fnmatch
import hashlib
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pinocchio as pin

from hybridopt.errors import ConfigError
from hybridopt.model.robot_config import ContactSpec, RobotSpec, load_robot_spec
from hybridopt.model.symbolic import SymbolicDynamics
from hybridopt.model.symmetry import MirrorMap, build_mirror_map, mirrored_name
from hybridopt.model.urdf_check import check_urdf


@dataclass(frozen=True)
class Contact:
    """A contact of the robot, resolved against the model: its frame exists and its parent joint is known."""

    spec: ContactSpec
    frame_id: int
    parent_joint: int

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def frame(self) -> str:
        return self.spec.frame

    @property
    def body(self) -> str:
        return self.spec.parent

    @property
    def wrench_dim(self) -> int:
        return 6 if self.spec.kind == "patch" else 3

    @property
    def corners(self) -> np.ndarray:
        """The patch corners in the contact frame (4×3); a point contact has its single point."""
        (x0, x1), (y0, y1) = self.spec.x_range, self.spec.y_range
        return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])


def _match_joints(patterns: dict[str, object], joints: list[str], file: Path, key: str) -> dict[str, object]:
    """Expand fnmatch patterns to joint names; a pattern that matches nothing is a typo worth reporting."""
    out: dict[str, object] = {}
    for pattern, value in patterns.items():
        hits = fnmatch.filter(joints, pattern)
        if not hits:
            raise ConfigError(file, f"{key}.{pattern}", "matches no joint of the model")
        out.update(dict.fromkeys(hits, value))
    return out


class Robot:
    """A legged robot as the optimizer sees it. Build with :func:`load_robot`."""

    def __init__(self, spec: RobotSpec):
        self.spec = spec
        self.name = spec.name
        check_urdf(spec.urdf, spec.package_dirs, spec.root_joints)
        if spec.root == "free_flyer":
            model = pin.buildModelFromUrdf(str(spec.urdf), pin.JointModelFreeFlyer())
        else:
            model = pin.buildModelFromUrdf(str(spec.urdf))
        self.model: pin.Model = model
        self.free_flyer = spec.root == "free_flyer"
        names = list(model.names)[1:]
        for joint in spec.root_joints:
            if joint not in names:
                raise ConfigError(spec.file, "root_joints", f"joint {joint!r} is not in the URDF")
        if not model.existFrame(spec.base_link):
            raise ConfigError(spec.file, "base_link", f"link {spec.base_link!r} is not in the URDF")
        first = 1 if self.free_flyer else 0
        self.joint_names: list[str] = [n for n in names[first:] if n not in spec.root_joints]
        """Actuated joints, in URDF (= Pinocchio) order: the order of τ."""
        self.nq, self.nv, self.nu = model.nq, model.nv, len(self.joint_names)
        self.actuated_v_index = np.array([model.idx_vs[model.getJointId(n)] for n in self.joint_names])
        self.B = np.zeros((self.nv, self.nu))
        self.B[self.actuated_v_index, np.arange(self.nu)] = 1.0
        self._apply_limits()
        self.armature = np.zeros(self.nv)
        for joint, value in _match_joints(spec.armature, self.joint_names, spec.file, "actuators.armature").items():
            self.armature[model.idx_vs[model.getJointId(joint)]] = float(value)  # type: ignore[arg-type]
        model.armature = self.armature.copy()
        self.contacts: list[Contact] = [self._add_contact(c) for c in spec.contacts]
        self.data: pin.Data = model.createData()
        self.mass = float(pin.computeTotalMass(model))
        one_dof = [n for n in names[first:]]
        self.mirror: MirrorMap = build_mirror_map(
            spec.symmetry,
            spec.file,
            one_dof,
            [model.idx_qs[model.getJointId(n)] for n in one_dof],
            [model.idx_vs[model.getJointId(n)] for n in one_dof],
            self.free_flyer,
            self.nq,
            self.nv,
            self.actuated_v_index,
        )
        for contact in self.contacts:
            partner = mirrored_name(contact.name, spec.symmetry.swap)
            if partner not in {c.name for c in self.contacts}:
                raise ConfigError(spec.file, f"contacts.{contact.name}", f"has no mirror contact {partner!r}")

    # ---------------------------------------------------------------------------------------- construction
    def _apply_limits(self) -> None:
        model, spec = self.model, self.spec
        over = spec.limit_overrides
        for kind, table in over.items():
            for joint, value in _match_joints(table, self.joint_names, spec.file, f"limits.{kind}").items():
                j = model.getJointId(joint)
                iq, iv = model.idx_qs[j], model.idx_vs[j]
                if kind == "position":
                    model.lowerPositionLimit[iq], model.upperPositionLimit[iq] = value  # type: ignore[misc]
                elif kind == "velocity":
                    model.velocityLimit[iv] = value
                else:
                    model.effortLimit[iv] = value
        for joint in self.joint_names:
            j = model.getJointId(joint)
            iq, iv = model.idx_qs[j], model.idx_vs[j]
            lo, hi = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
            if not lo < hi:
                raise ConfigError(spec.file, f"limits.position.{joint}", f"lower {lo} is not below upper {hi}")
            if not model.effortLimit[iv] > 0:
                raise ConfigError(spec.file, f"limits.effort.{joint}", "the URDF gives no positive effort limit")
            if not model.velocityLimit[iv] > 0:
                raise ConfigError(spec.file, f"limits.velocity.{joint}", "the URDF gives no positive velocity limit")

    def _add_contact(self, c: ContactSpec) -> Contact:
        model = self.model
        key = f"contacts.{c.name}"
        if not model.existFrame(c.parent):
            raise ConfigError(self.spec.file, f"{key}.parent", f"link {c.parent!r} is not in the URDF")
        if model.existFrame(c.frame):
            raise ConfigError(self.spec.file, f"{key}.frame", f"frame {c.frame!r} already exists in the URDF")
        parent_frame_id = model.getFrameId(c.parent)
        parent = model.frames[parent_frame_id]
        offset = pin.SE3(pin.rpy.rpyToMatrix(np.array(c.rpy)), np.array(c.translation))
        frame = pin.Frame(c.frame, parent.parentJoint, parent_frame_id, parent.placement * offset, pin.OP_FRAME)
        frame_id = model.addFrame(frame)
        return Contact(c, frame_id, parent.parentJoint)

    # ------------------------------------------------------------------------------------------- queries
    @property
    def q_lower(self) -> np.ndarray:
        return np.array(self.model.lowerPositionLimit)

    @property
    def q_upper(self) -> np.ndarray:
        return np.array(self.model.upperPositionLimit)

    @property
    def velocity_limit(self) -> np.ndarray:
        """Per actuated joint, in the order of τ."""
        return np.array(self.model.velocityLimit)[self.actuated_v_index]

    @property
    def effort_limit(self) -> np.ndarray:
        """Per actuated joint, in the order of τ."""
        return np.array(self.model.effortLimit)[self.actuated_v_index]

    def contact(self, name: str) -> Contact:
        for c in self.contacts:
            if c.name == name:
                return c
        raise KeyError(f"robot {self.name!r} has no contact {name!r} (has {[c.name for c in self.contacts]})")

    def neutral(self) -> np.ndarray:
        return pin.neutral(self.model)

    def mirror_q(self, q: np.ndarray) -> np.ndarray:
        return self.mirror.q(q)

    def mirror_v(self, v: np.ndarray) -> np.ndarray:
        return self.mirror.v(v)

    def mirror_tau(self, tau: np.ndarray) -> np.ndarray:
        return self.mirror.tau(tau)

    def frame_placement(self, q: np.ndarray, frame: str) -> pin.SE3:
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.model.getFrameId(frame)].copy()

    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        """A configuration with joints inside their limits and a random base pose (for tests and benchmarks)."""
        q = np.zeros(self.nq)
        lo, hi = self.q_lower.copy(), self.q_upper.copy()
        finite = (np.abs(lo) < 1e10) & (np.abs(hi) < 1e10)  # the URDF parser leaves ±DBL_MAX on the base
        q[finite] = rng.uniform(lo[finite], hi[finite])
        q[~finite] = rng.uniform(-1.0, 1.0, size=int((~finite).sum()))
        if self.free_flyer:
            quat = rng.normal(size=4)
            q[3:7] = quat / np.linalg.norm(quat)
        return q

    @cached_property
    def symbolic(self) -> SymbolicDynamics:
        return SymbolicDynamics(self.model, armature=self.armature)

    @cached_property
    def model_sha256(self) -> str:
        """Hash of everything that defines the dynamics: keys caches of compiled code and gait libraries (the
        robot file's ``collision`` section is not part of it)."""
        digest = hashlib.sha256()
        digest.update(self.spec.urdf.read_bytes())
        digest.update(self.spec.dynamics_text.encode())
        return digest.hexdigest()

    def summary(self) -> str:
        lines = [
            f"robot {self.name}: {self.spec.urdf.name}, root {self.spec.root}",
            f"  nq {self.nq}, nv {self.nv}, nu {self.nu}, mass {self.mass:.3f} kg",
            "  contacts: " + ", ".join(f"{c.name} ({c.spec.kind} on {c.body})" for c in self.contacts),
            f"  friction {self.spec.friction}",
        ]
        width = max(len(n) for n in self.joint_names)
        lines.append(f"  {'joint':<{width}}  {'lower':>8} {'upper':>8} {'vel':>7} {'effort':>7} {'armature':>9}")
        for k, name in enumerate(self.joint_names):
            iq = self.model.idx_qs[self.model.getJointId(name)]
            iv = self.actuated_v_index[k]
            lines.append(
                f"  {name:<{width}}  {self.q_lower[iq]:8.3f} {self.q_upper[iq]:8.3f} "
                f"{self.velocity_limit[k]:7.2f} {self.effort_limit[k]:7.1f} {self.armature[iv]:9.6f}"
            )
        return "\n".join(lines)


def load_robot(path: str | Path) -> Robot:
    """Load ``robot.yaml`` (validated) and build the Robot it describes."""
    return Robot(load_robot_spec(path))
