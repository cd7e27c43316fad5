"""Everything static about the task, loaded once: robot, stored problem, gait library, MuJoCo model, index maps.

The library carries the problem text that produced it, so the output definitions the rewards use are exactly the
optimizer's (``hybridopt.library_problem.problem_of``); the MuJoCo model is the twin built from the same URDF
(``hybridopt.model.mujoco_model``), with a site on every frame an output names.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from hybridopt.gaitlib import GaitLibrary
from hybridopt.library_problem import problem_of
from hybridopt.measured_outputs import measure_outputs, reference_points
from hybridopt.model.mujoco_model import (
    PDGains,
    build_mujoco_spec,
    check_joint_order,
    mujoco_to_pin,
    pd_gains,
    pin_to_mujoco,
)
from hybridopt.model.robot import Robot, load_robot
from hybridopt.model.symmetry import mirrored_name
from hybridopt.problem import ProblemConfig
from hybridopt.verify import find_robot_file
from rl_consumer import g1
from rl_consumer.backend import add_state_sensors
from rl_consumer.collision import replace_meshes_by_capsules

_MODEL_CACHE: dict[tuple, mujoco.MjModel] = {}
BODY_COLLISION = ("capsules", "meshes")


@dataclass
class ReferenceStates:
    """The nodes of one stored gait in MuJoCo coordinates, for resets onto the reference (left stance as
    stored, right stance mirrored), with the stance-foot reference point of each node."""

    t: np.ndarray  # [K] s from the step start
    qpos: np.ndarray  # [2, K, nq]: [left stance, right stance]
    qvel: np.ndarray  # [2, K, nv]
    p_ref: np.ndarray  # [2, K, 3]


@dataclass
class Task:
    robot: Robot
    problem: ProblemConfig
    library: GaitLibrary
    model: mujoco.MjModel  # what is simulated
    body_collision: str  # one of BODY_COLLISION: how bodies other than the feet collide in `model`
    model_frames: tuple[str, ...]  # the frames `model` has sites for
    feet: tuple[str, str]  # contact names: (stored stance contact, its mirror) = (left_foot, right_foot)
    foot_sites: tuple[int, int]
    foot_bodies: tuple[int, int]
    frame_sites: dict[str, int]  # every frame an output names (and its mirror) → MuJoCo site id
    default_joint_pos: np.ndarray  # [nu]
    default_qpos: np.ndarray  # [nq] MuJoCo qpos standing on the default pose, soles on the floor
    gains: PDGains
    action_scale: np.ndarray  # [nu]
    standing_outputs: np.ndarray  # [n_out] outputs at the default pose (reference for standing without a stored pose)
    reference_states: list[ReferenceStates]  # aligned with library.names

    @property
    def joint_names(self) -> list[str]:
        return list(self.robot.joint_names)

    @property
    def num_actions(self) -> int:
        return self.robot.nu

    def render_model(self) -> mujoco.MjModel:
        """`model` with the link meshes, for pictures: the same bodies, joints, sites and sensors, so a state of
        `model` shows as it is (built on first use: the meshes cost 0.6 s and 34 MB)."""
        return build_model(self.robot, list(self.model_frames), self.feet, body_collision="meshes")


def _output_frames(problem: ProblemConfig, swap: tuple[str, str]) -> list[str]:
    frames: list[str] = []
    for out in problem.outputs:
        if out.frame:
            for name in (out.frame, mirrored_name(out.frame, swap)):
                if name not in frames:
                    frames.append(name)
    return frames


def build_model(
    robot: Robot, frames: list[str], feet: tuple[str, str], body_collision: str = "capsules"
) -> mujoco.MjModel:
    """The MuJoCo twin plus a site at the origin of every body-frame output (e.g. ``pelvis``; contact frames
    already have their sites) and the sensors the backend reads; with `body_collision` "capsules" the link meshes
    are replaced by fitted capsules (:mod:`rl_consumer.collision`). Cached per robot file, since compiling the G1
    meshes takes ~0.6 s."""
    if body_collision not in BODY_COLLISION:
        raise ValueError(f"body_collision must be one of {BODY_COLLISION}, not {body_collision!r}")
    key = (str(robot.spec.file), tuple(frames), feet, body_collision)
    if key in _MODEL_CACHE:
        return _MODEL_CACHE[key]
    spec = build_mujoco_spec(robot)
    if body_collision == "capsules":
        replace_meshes_by_capsules(spec)
    have = {s.name for s in spec.sites}
    bodies = {b.name for b in spec.bodies}
    for frame in frames:
        if frame in have:
            continue
        if frame not in bodies:
            raise ValueError(f"output frame {frame!r} is neither a contact site nor a body of the MuJoCo model")
        spec.body(frame).add_site(name=frame, pos=[0.0, 0.0, 0.0])
    add_state_sensors(spec, robot.spec.base_link, tuple(robot.contact(c).body for c in feet))
    model = spec.compile()
    check_joint_order(robot, model)
    _MODEL_CACHE[key] = model
    return model


def _standing_qpos(model: mujoco.MjModel, robot: Robot, joints: np.ndarray, sole_site: int) -> np.ndarray:
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    data.qpos[7:] = joints
    data.qpos[2] = 1.0
    mujoco.mj_kinematics(model, data)
    data.qpos[2] -= data.site_xpos[sole_site, 2]
    return data.qpos.copy()


def _reference_states(robot: Robot, problem: ProblemConfig, library: GaitLibrary) -> list[ReferenceStates]:
    held = [tuple(d.contacts) for d in problem.system.domains]
    out = []
    for name in library.names:
        g = library.gait(name)
        p_ref = reference_points(robot, problem.stance_contact, g.q, g.domain_index, held)
        qpos = np.zeros((2, len(g.t), robot.nq))
        qvel = np.zeros((2, len(g.t), robot.nv))
        for k in range(len(g.t)):
            qpos[0, k], qvel[0, k] = pin_to_mujoco(robot, g.q[k], g.v[k])
            qpos[1, k], qvel[1, k] = pin_to_mujoco(robot, robot.mirror_q(g.q[k]), robot.mirror_v(g.v[k]))
        mirrored = p_ref * np.array([1.0, -1.0, 1.0])
        out.append(ReferenceStates(np.asarray(g.t), qpos, qvel, np.stack([p_ref, mirrored])))
    return out


def load_task(library_path: str | Path, robot_file: str | Path | None = None, body_collision: str = "capsules") -> Task:
    """Open the library, the robot it was solved for (model hashes must agree) and the problem it stores;
    `body_collision` picks the simulated model's link geometry (see :func:`build_model`)."""
    library = GaitLibrary.open(library_path)
    robot_path = Path(robot_file) if robot_file else find_robot_file(library.header.robot)
    robot = load_robot(robot_path)
    if robot.model_sha256 != library.header.robot_model_sha256:
        raise ValueError(f"{library_path}: solved for another version of robot {robot.name!r} than {robot_path}")
    if list(library.header.joint_names) != list(robot.joint_names):
        raise ValueError(f"{library_path}: joint order differs from the robot's")
    problem = problem_of(library, robot_path)
    swap = robot.spec.symmetry.swap
    stance = robot.contact(problem.stance_contact)
    other = robot.contact(mirrored_name(stance.name, swap))
    frames = [stance.frame, other.frame, *_output_frames(problem, swap)]
    model = build_model(robot, frames, (stance.name, other.name), body_collision)
    frame_sites = {model.site(i).name: i for i in range(model.nsite)}
    joints = g1.default_joint_positions(robot.joint_names)
    default_qpos = _standing_qpos(model, robot, joints, frame_sites[stance.frame])
    gains = pd_gains(robot)
    q_pin, _ = mujoco_to_pin(robot, default_qpos, np.zeros(model.nv))
    sole = robot.frame_placement(q_pin, stance.frame).translation
    standing = measure_outputs(robot, problem.outputs, q_pin, sole)
    return Task(
        robot=robot,
        problem=problem,
        library=library,
        model=model,
        body_collision=body_collision,
        model_frames=tuple(frames),
        feet=(stance.name, other.name),
        foot_sites=(frame_sites[stance.frame], frame_sites[other.frame]),
        foot_bodies=(model.body(stance.body).id, model.body(other.body).id),
        frame_sites=frame_sites,
        default_joint_pos=joints,
        default_qpos=default_qpos,
        gains=gains,
        action_scale=g1.action_scale(robot.effort_limit, gains.kp),
        standing_outputs=standing,
        reference_states=_reference_states(robot, problem, library),
    )
