"""A gait as a motion to watch: K steps at uniform frame times, the mirrored steps appended.

A library stores one (left-stance) step; a full gait period is two steps, the second being the first mirrored and
moved forward by the step length. Periodicity says ``Mirror(q_N) = q_0 + L eₓ`` (see
``verify_checks._check_periodicity``), so step ``i`` is ``Mirror^i(q_k) + i L eₓ`` for the stored nodes ``q_k``, and
the steps join without a jump. Node times are not uniform (domains of different lengths, repeated nodes at impacts),
so frames are interpolated on the configuration manifold with ``pin.interpolate``. Kept free of meshcat so tests and
figures can use it directly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from hybridopt.gaitlib import Gait
from hybridopt.model.robot import Robot
from hybridopt.model.symmetry import mirrored_name

_REFLECT = np.array([1.0, -1.0, 1.0])  # the sagittal reflection of a point or a force: (x, -y, z)


@dataclass
class Playback:
    """Frames of ``steps`` consecutive steps: configuration, centre of mass and contact forces (world frame)."""

    t: np.ndarray  # [F] frame times from 0, uniform at ``fps``
    q: np.ndarray  # [F, nq]
    com: np.ndarray  # [F, 3]
    contact_names: list[str]
    forces: np.ndarray  # [F, nc, 3] contact force, world axes; zero where a contact is inactive
    points: np.ndarray  # [F, nc, 3] where each force acts
    fps: float
    steps: int
    step_duration: float

    @property
    def duration(self) -> float:
        return self.steps * self.step_duration


def base_x_index(robot: Robot) -> int:
    """Index in q of the base's forward position (the free-flyer's x, or a planar model's first root joint)."""
    if robot.free_flyer:
        return 0
    return int(robot.model.idx_qs[robot.model.getJointId(robot.spec.root_joints[0])])


def step_nodes(robot: Robot, gait: Gait, steps: int) -> tuple[np.ndarray, ...]:
    """Node times, q, contact forces and points of ``steps`` steps: step i is the stored one mirrored i times and
    moved forward by i step lengths; contact j of a mirrored step is drawn as its mirror partner."""
    g = gait.data
    if g.q is None:
        raise ValueError(f"gait {gait.name!r} has no node data (an interpolated gait cannot be played)")
    x = base_x_index(robot)
    names = list(g.contact_names)
    partner = [names.index(mirrored_name(n, robot.spec.symmetry.swap)) for n in names]
    sagittal = robot.spec.symmetry.base == "sagittal"
    ts, qs, fs, ps = [], [], [], []
    q, f, p = g.q.copy(), g.contact_wrench[:, :, :3].copy(), g.contact_point.copy()
    for i in range(steps):
        shifted = q.copy()
        shifted[:, x] += i * g.step_length
        point = p.copy()
        point[:, :, 0] += i * g.step_length
        ts.append(g.t + i * g.step_duration)
        qs.append(shifted)
        fs.append(f.copy())
        ps.append(point)
        # the next step: mirror q; mirror forces and points and give each contact its partner's slot
        q = robot.mirror_q(q)
        if sagittal:
            f, p = f * _REFLECT, p * _REFLECT
        f, p = f[:, partner], p[:, partner]
    return np.concatenate(ts), np.concatenate(qs), np.concatenate(fs), np.concatenate(ps)


def build_playback(robot: Robot, gait: Gait, steps: int = 2, fps: float = 60.0) -> Playback:
    """Interpolate ``steps`` steps of ``gait`` at ``fps`` frames per second (the last frame ends the motion)."""
    if steps < 1:
        raise ValueError(f"steps must be at least 1, got {steps}")
    t_nodes, q_nodes, f_nodes, p_nodes = step_nodes(robot, gait, steps)
    duration = steps * gait.data.step_duration
    n_frames = max(2, round(duration * fps) + 1)
    t = np.linspace(0.0, duration, n_frames)
    # the interval [t_k, t_k+1] holding each frame; repeated node times (impacts) have zero length, so search
    # among the last node of every run of equal times
    k = np.clip(np.searchsorted(t_nodes, t, side="right") - 1, 0, len(t_nodes) - 2)
    model = robot.model
    q = np.zeros((n_frames, model.nq))
    forces = np.zeros((n_frames, f_nodes.shape[1], 3))
    points = np.zeros_like(forces)
    com = np.zeros((n_frames, 3))
    data = model.createData()
    for i, (ti, ki) in enumerate(zip(t, k, strict=True)):
        span = t_nodes[ki + 1] - t_nodes[ki]
        alpha = 0.0 if span <= 0 else float(np.clip((ti - t_nodes[ki]) / span, 0.0, 1.0))
        q[i] = pin.interpolate(model, q_nodes[ki], q_nodes[ki + 1], alpha)
        forces[i] = (1 - alpha) * f_nodes[ki] + alpha * f_nodes[ki + 1]
        points[i] = (1 - alpha) * p_nodes[ki] + alpha * p_nodes[ki + 1]
        com[i] = pin.centerOfMass(model, data, q[i])
    names = list(gait.data.contact_names)
    return Playback(t, q, com, names, forces, points, fps, steps, float(gait.data.step_duration))
