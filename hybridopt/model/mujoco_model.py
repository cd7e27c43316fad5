"""The MuJoCo twin of a Robot: the same URDF compiled by MuJoCo, plus floor, free joint and position actuators.

Trajectory optimization (Pinocchio) and simulation (MuJoCo) must describe one robot, so the MuJoCo model is built
from the very URDF the Robot loaded, with the same armature, and the state conversion lives here and nowhere
else. ``verify`` uses it as an engine that did not produce the gait; ``rl_consumer`` simulates with it.

Conventions: Pinocchio q = [p, quat (x, y, z, w), joints], v = [linear velocity in the base frame, angular velocity
in the base frame, joint rates]; MuJoCo qpos = [p, quat (w, x, y, z), joints], qvel = [linear velocity in the
world frame, angular velocity in the base frame, joint rates].
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from hybridopt.model.robot import Robot

PHYSICS_TIMESTEP = 0.005  # 200 Hz, as in the paper's training set-up

# Collision filtering: feet touch the floor and each other; every other geom touches only the floor, so a fall
# (torso on the ground) is detectable without paying for self-collisions of the arms and legs.
FLOOR_BITS = (1, 3)  # contype, conaffinity
FOOT_BITS = (1, 1)
BODY_BITS = (2, 0)


@dataclass(frozen=True)
class PDGains:
    kp: np.ndarray
    kd: np.ndarray


def pd_gains(robot: Robot) -> PDGains:
    """kp = armature·ω², kd = 2ζ·armature·ω with ω = 2π·f: critically (over-)damped joint servos whose
    bandwidth does not depend on the link they move."""
    omega = 2 * math.pi * robot.spec.pd_natural_frequency_hz
    armature = robot.armature[robot.actuated_v_index]
    return PDGains(kp=armature * omega**2, kd=2 * robot.spec.pd_damping_ratio * armature * omega)


def _resolve_package_uri(uri: str, package_dirs: tuple[Path, ...]) -> Path:
    rel = uri.removeprefix("package://")
    for root in package_dirs:
        candidate = root / rel
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"mesh {uri!r} not found under {[str(p) for p in package_dirs]}")


def _urdf_for_mujoco(robot: Robot) -> str:
    """The URDF text with mesh paths made absolute (MuJoCo knows no package://) and a <mujoco> compiler block."""
    text = robot.spec.urdf.read_text()

    def absolute(match: re.Match) -> str:
        uri = match.group(1)
        if uri.startswith("package://"):
            path = _resolve_package_uri(uri, robot.spec.package_dirs)
        else:
            path = (robot.spec.urdf.parent / uri).resolve()
        return f'filename="{path}"'

    text = re.sub(r'filename="([^"]+)"', absolute, text)
    block = '<mujoco><compiler strippath="false" discardvisual="true" balanceinertia="false"/></mujoco>'
    return re.sub(r"(<robot[^>]*>)", r"\1" + block, text, count=1)


def build_mujoco_spec(robot: Robot, floor: bool = True, actuators: bool = True) -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_string(_urdf_for_mujoco(robot))
    spec.option.timestep = PHYSICS_TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    root = spec.worldbody.first_body()
    if robot.free_flyer:
        root.add_freejoint(name="root")
    foot_bodies = {c.body for c in robot.contacts}
    for geom in spec.geoms:
        bits = FOOT_BITS if geom.parent.name in foot_bodies else BODY_BITS
        geom.contype, geom.conaffinity = bits
        geom.friction = [robot.spec.friction, 0.005, 0.0001]
    if floor:
        plane = spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05])
        plane.contype, plane.conaffinity = FLOOR_BITS
        plane.friction = [robot.spec.friction, 0.005, 0.0001]
        spec.worldbody.add_light(pos=[0, 0, 3], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    for contact in robot.contacts:  # a site on every contact frame: where rl_consumer measures the feet
        quat = np.zeros(4)
        mujoco.mju_euler2Quat(quat, np.array(contact.spec.rpy), "XYZ")  # = pin rpy: Rz Ry Rx
        spec.body(contact.body).add_site(name=contact.frame, pos=list(contact.spec.translation), quat=list(quat))
    for joint in robot.joint_names:
        spec.joint(joint).armature = float(robot.armature[robot.model.idx_vs[robot.model.getJointId(joint)]])
    if actuators:
        gains = pd_gains(robot)
        for k, joint in enumerate(robot.joint_names):
            act = spec.add_actuator(name=joint, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
            act.set_to_position(kp=float(gains.kp[k]), kv=float(gains.kd[k]))
            act.forcelimited = True
            act.forcerange = [-float(robot.effort_limit[k]), float(robot.effort_limit[k])]
    return spec


def build_mujoco_model(robot: Robot, floor: bool = True, actuators: bool = True) -> mujoco.MjModel:
    model = build_mujoco_spec(robot, floor=floor, actuators=actuators).compile()
    check_joint_order(robot, model)
    return model


def check_joint_order(robot: Robot, model: mujoco.MjModel) -> None:
    """The conversion below is an identity on joints: make sure MuJoCo kept URDF order."""
    first = 1 if robot.free_flyer else 0
    mj_names = [model.joint(j).name for j in range(first, model.njnt)]
    pin_names = list(robot.model.names)[2 if robot.free_flyer else 1 :]
    if mj_names != pin_names:
        raise RuntimeError(f"MuJoCo joint order {mj_names} differs from Pinocchio's {pin_names}")


def _base_rotation(q: np.ndarray) -> np.ndarray:
    return pin.Quaternion(np.asarray(q[3:7], dtype=float)).normalized().matrix()


def pin_to_mujoco(robot: Robot, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(q, v) in Pinocchio's convention → (qpos, qvel) in MuJoCo's."""
    qpos, qvel = np.array(q, dtype=float), np.array(v, dtype=float)
    if robot.free_flyer:
        qpos[3], qpos[4:7] = q[6], q[3:6]
        qvel[0:3] = _base_rotation(q) @ v[0:3]
    return qpos, qvel


def mujoco_to_pin(robot: Robot, qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    q, v = np.array(qpos, dtype=float), np.array(qvel, dtype=float)
    if robot.free_flyer:
        q[3:6], q[6] = qpos[4:7], qpos[3]
        v[0:3] = _base_rotation(q).T @ qvel[0:3]
    return q, v


def pin_to_mujoco_acceleration(robot: Robot, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """dv/dt in Pinocchio's coordinates → qacc: the world-frame base velocity R·v adds the term R (ω × v)."""
    qacc = np.array(a, dtype=float)
    if robot.free_flyer:
        qacc[0:3] = _base_rotation(q) @ (a[0:3] + np.cross(v[3:6], v[0:3]))
    return qacc


def mujoco_to_pin_force(robot: Robot, q: np.ndarray, qfrc: np.ndarray) -> np.ndarray:
    """A generalized force in MuJoCo's coordinates as the one doing the same work in Pinocchio's (Tᵀ f)."""
    tau = np.array(qfrc, dtype=float)
    if robot.free_flyer:
        tau[0:3] = _base_rotation(q).T @ qfrc[0:3]
    return tau


def velocity_map(robot: Robot, q: np.ndarray) -> np.ndarray:
    """T with qvel = T v: lets Pinocchio-coordinate matrices be compared with MuJoCo's (M_pin = Tᵀ M_mj T)."""
    T = np.eye(robot.nv)
    if robot.free_flyer:
        T[0:3, 0:3] = _base_rotation(q)
    return T
