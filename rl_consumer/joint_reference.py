"""The library's joint trajectories as PD targets: what residual actions are added to.

The optimizer stores, at every node of a gait, the joint positions q, rates q̇ and torques τ that realize it. A
position actuator with gains (kp, kd) applies kp (target − q) − kd q̇, so the target

    target = q_ref + (τ_ff + kd q̇_ref) / kp

makes it apply τ_ff + kp (q_ref − q) + kd (q̇_ref − q̇) exactly: the feed-forward torque and a PD loop about the
reference, through the same actuator, with nothing added to the physics. A policy then only supplies the feedback
the open loop lacks (``q_target = q_ref + scale · a``), which is how the library's gaits become a head start
rather than only a reward.

Tables are sampled on a uniform grid of the full gait phase (left step as stored, then its mirror), so one
evaluation is an index and a linear interpolation per env, batched in numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rl_consumer.reference import GaitSelection
from rl_consumer.task import Task

SAMPLES_PER_STEP = 200  # grid points per step: a 1.4 ms grid on the G1's 0.28 s steps, finer than a physics step


@dataclass
class JointTargets:
    """Joint references of every env at one instant [N, nu], MuJoCo's joint order."""

    q: np.ndarray
    qdot: np.ndarray
    tau: np.ndarray

    def pd_target(self, kp: np.ndarray, kd: np.ndarray, feedforward: bool = True) -> np.ndarray:
        """The position target that makes a PD actuator (kp, kd) apply τ_ff + PD about (q_ref, q̇_ref)."""
        if not feedforward:
            return self.q
        return self.q + (self.tau + kd * self.qdot) / kp


class JointReferenceTable:
    """q, q̇, τ of every gait of a task's library on a uniform grid of the full gait phase [0, 1)."""

    def __init__(self, task: Task, samples_per_step: int = SAMPLES_PER_STEP) -> None:
        robot = task.robot
        iv = robot.actuated_v_index
        library = task.library
        grid = np.arange(samples_per_step) / samples_per_step  # step phase of each sample, [0, 1)
        tables = []
        for name, states in zip(library.names, task.reference_states, strict=True):
            g = library.gait(name)
            T = float(np.sum(g.domain_durations))
            mirrored_tau = np.array([robot.mirror_v(_scatter(tau, iv, robot.nv))[iv] for tau in g.tau])
            sides = []
            for side, tau in ((0, g.tau), (1, mirrored_tau)):
                q, qdot = states.qpos[side, :, 7:], states.qvel[side, :, 6:]
                sides.append(np.stack([_resample(states.t, x, grid * T) for x in (q, qdot, tau)]))
            tables.append(np.concatenate(sides, axis=1))  # [3, 2 S, nu]
        self.table = np.stack(tables)  # [G, 3, 2 S, nu]
        self.samples = 2 * samples_per_step
        standing = library.standing
        if standing is not None:
            self.standing = np.stack([standing.q[0, 7:], np.zeros(robot.nu), standing.tau[0]])
        else:
            self.standing = np.stack([task.default_joint_pos, np.zeros(robot.nu), np.zeros(robot.nu)])

    def evaluate(self, selection: GaitSelection, phase: np.ndarray, standing: np.ndarray) -> JointTargets:
        """The joint reference of each env at its gait phase (wrapped into [0, 1)), interpolated between the two
        selected gaits as the output reference is; standing envs get the standing pose and its torques."""
        x = np.remainder(np.asarray(phase, float), 1.0) * self.samples
        i0 = np.floor(x).astype(np.int64) % self.samples
        i1 = (i0 + 1) % self.samples
        frac = (x - np.floor(x))[:, None, None]
        lo, hi = selection.lo.numpy(), selection.hi.numpy()
        w = selection.w.numpy()[:, None, None]
        values = _lerp(self.table[lo, :, i0], self.table[lo, :, i1], frac)
        if np.any(lo != hi):
            values = _lerp(values, _lerp(self.table[hi, :, i0], self.table[hi, :, i1], frac), w)
        values = np.where(np.asarray(standing, bool)[:, None, None], self.standing[None], values)
        return JointTargets(values[:, 0], values[:, 1], values[:, 2])


def _scatter(values: np.ndarray, index: np.ndarray, size: int) -> np.ndarray:
    out = np.zeros(size)
    out[index] = values
    return out


def _resample(t: np.ndarray, x: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Piecewise-linear values of node samples x [K, n] at times ``at``; a node time stored twice (a domain
    boundary) keeps the later domain's value, so the grid never averages across a transition."""
    t = np.asarray(t, float)
    keep = np.append(t[1:] > t[:-1], True)
    return np.stack([np.interp(at, t[keep], x[keep, j]) for j in range(x.shape[1])], axis=1)


def _lerp(a: np.ndarray, b: np.ndarray, w: np.ndarray | float) -> np.ndarray:
    return a + (b - a) * w
