"""A synthetic G1 gait library: smooth, made-up motions stored with exactly the schema and output definitions
of a solved library, so the RL side can be built and tested before (or without) the optimizer's g1_run.h5.

Each gait is the default pose with the left sole on the floor, moving forward at its speed, with small
sinusoidal joint and base-orientation motions; outputs come from ``hybridopt.measured_outputs`` (Pinocchio) and
their rates from central differences along the motion, the Bézier curves from ``bezier_fit``. The motions are
not dynamically feasible (the torques and wrenches are zero): this library tests definitions, not physics.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from hybridopt.bezier import bezier_fit
from hybridopt.gaitlib import GaitData, write_library
from hybridopt.library_problem import library_header
from hybridopt.measured_outputs import measure_outputs, reference_points
from hybridopt.model.robot import Robot, load_robot
from hybridopt.problem import ProblemConfig, load_problem
from rl_consumer import g1
from rl_consumer.config import REPO_ROOT

G1_ROBOT = REPO_ROOT / "robots" / "g1" / "robot.yaml"
G1_PROBLEM = REPO_ROOT / "robots" / "g1" / "run.yaml"
_H = 1e-5  # s, central-difference step for rates


def _motion(robot: Robot, speed: float, period: float, z0: float):
    """q(t) in Pinocchio's convention: forward motion plus sinusoids with distinct phases per joint."""
    joints0 = g1.default_joint_positions(robot.joint_names)
    phases = np.linspace(0.0, 2 * np.pi, robot.nu, endpoint=False)
    omega = 2 * np.pi / period

    def q_of(t: float) -> np.ndarray:
        q = np.zeros(robot.nq)
        rpy = np.array([0.02, 0.03, 0.04]) * np.sin(omega * t + np.array([0.0, 1.0, 2.0]))
        q[0:3] = [speed * t, 0.01 * np.sin(omega * t), z0 + 0.01 * np.cos(omega * t)]
        q[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(rpy)).coeffs()
        q[7:] = joints0 + 0.1 * np.sin(omega * t + phases)
        return q

    return q_of


def _gait(robot: Robot, problem: ProblemConfig, speed: float, durations: np.ndarray, z0: float) -> GaitData:
    period = float(durations.sum())
    q_of = _motion(robot, speed, 2 * period, z0)
    held = [tuple(d.contacts) for d in problem.system.domains]
    t_parts, d_parts = [], []
    start = 0.0
    for i, (domain, T) in enumerate(zip(problem.system.domains, durations, strict=True)):
        t_parts.append(start + np.linspace(0.0, T, domain.nodes))
        d_parts.append(np.full(domain.nodes, i))
        start += T
    t, dom = np.concatenate(t_parts), np.concatenate(d_parts).astype(np.int64)
    q = np.array([q_of(tk) for tk in t])
    v = np.array([pin.difference(robot.model, q_of(tk - _H), q_of(tk + _H)) / (2 * _H) for tk in t])
    v_of = lambda tk: pin.difference(robot.model, q_of(tk - _H), q_of(tk + _H)) / (2 * _H)  # noqa: E731
    a = np.array([(v_of(tk + _H) - v_of(tk - _H)) / (2 * _H) for tk in t])
    p_ref = reference_points(robot, problem.stance_contact, q, dom, held)
    y = np.array([measure_outputs(robot, problem.outputs, q[k], p_ref[k]) for k in range(len(t))])
    ydot = np.array(
        [
            (
                measure_outputs(robot, problem.outputs, q_of(t[k] + _H), p_ref[k])
                - measure_outputs(robot, problem.outputs, q_of(t[k] - _H), p_ref[k])
            )
            / (2 * _H)
            for k in range(len(t))
        ]
    )
    starts = np.concatenate([[0.0], np.cumsum(durations)])
    bezier = np.stack(
        [
            bezier_fit((t[dom == i] - starts[i]) / durations[i], y[dom == i], problem.bezier_degree)
            for i in range(len(durations))
        ]
    )
    points = np.zeros((len(t), len(robot.contacts), 3))
    for k in range(len(t)):
        for j, c in enumerate(robot.contacts):
            points[k, j] = robot.frame_placement(q[k], c.frame).translation
    return GaitData(
        speed=float(speed),
        step_length=float(speed * period),
        step_duration=period,
        domains=[d.name for d in problem.system.domains],
        domain_durations=durations,
        bezier=bezier,
        converged=True,
        solver_status="synthetic",
        iterations=0,
        solve_time_s=0.0,
        objective=0.0,
        max_constraint_violation=0.0,
        t=t,
        domain_index=dom,
        q=q,
        v=v,
        a=a,
        tau=np.zeros((len(t), robot.nu)),
        contact_wrench=np.zeros((len(t), len(robot.contacts), 6)),
        contact_point=points,
        contact_names=[c.name for c in robot.contacts],
        contact_bodies=[c.body for c in robot.contacts],
        outputs=y,
        outputs_dot=ydot,
    )


def _standing(robot: Robot, problem: ProblemConfig, z0: float) -> GaitData:
    q = np.zeros(robot.nq)
    q[2], q[6], q[7:] = z0, 1.0, g1.default_joint_positions(robot.joint_names)
    sole = robot.frame_placement(q, robot.contact(problem.stance_contact).frame).translation
    y = measure_outputs(robot, problem.outputs, q, sole)
    n = 5
    return GaitData(
        speed=0.0,
        step_length=0.0,
        step_duration=1.0,
        domains=["double_support"],
        domain_durations=np.array([1.0]),
        bezier=np.repeat(y[None, :, None], problem.bezier_degree + 1, axis=2),
        converged=True,
        solver_status="synthetic",
        iterations=0,
        solve_time_s=0.0,
        objective=0.0,
        max_constraint_violation=0.0,
        t=np.linspace(0.0, 1.0, n),
        domain_index=np.zeros(n, dtype=np.int64),
        q=np.repeat(q[None], n, axis=0),
        v=np.zeros((n, robot.nv)),
        a=np.zeros((n, robot.nv)),
        tau=np.zeros((n, robot.nu)),
        contact_wrench=np.zeros((n, len(robot.contacts), 6)),
        contact_point=np.zeros((n, len(robot.contacts), 3)),
        contact_names=[c.name for c in robot.contacts],
        contact_bodies=[c.body for c in robot.contacts],
        outputs=np.repeat(y[None], n, axis=0),
        outputs_dot=np.zeros((n, len(y))),
    )


def write_synthetic_library(
    path: str | Path,
    speeds: tuple[float, ...] = (1.1, 2.0, 3.0),
    standing: bool = True,
    robot_file: str | Path = G1_ROBOT,
    problem_file: str | Path = G1_PROBLEM,
) -> Path:
    """Write a synthetic library for `speeds` (step durations shrink with speed, so interpolation matters)."""
    robot = load_robot(robot_file)
    problem = load_problem(problem_file)
    q = np.zeros(robot.nq)
    q[6], q[7:] = 1.0, g1.default_joint_positions(robot.joint_names)
    z0 = -robot.frame_placement(q, robot.contact(problem.stance_contact).frame).translation[2]
    gaits = {}
    n_domains = len(problem.system.domains)
    for v in speeds:
        base = np.array([0.24, 0.10, 0.05, 0.05][:n_domains])
        durations = base * (1.0 - 0.1 * (v - speeds[0]))
        gaits[f"v{v:.2f}".replace(".", "_")] = _gait(robot, problem, v, durations, z0)
    header = library_header(robot, problem)
    path = Path(path)
    write_library(path, header, gaits, _standing(robot, problem, z0) if standing else None)
    return path


def cached_synthetic_library(directory: str | Path, standing: bool = True) -> Path:
    """The synthetic library in `directory`, written on first use (tests share one per session)."""
    path = Path(directory) / ("g1_synthetic.h5" if standing else "g1_synthetic_no_standing.h5")
    if not path.is_file():
        write_synthetic_library(path, standing=standing)
    return path
