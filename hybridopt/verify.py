"""Independent physics checks of every gait in a library.

Nothing here touches the CasADi graph that produced a gait: dynamics are recomputed with Pinocchio's numeric RNEA
(and MuJoCo's ``mj_inverse`` where the robot has a MuJoCo model), the impact with its closed form, the outputs with
Pinocchio's kinematics. ``hybridopt verify FILE.h5`` prints one row per gait and exits non-zero on any failure.

This module runs the checks over a library: it finds the library's robot, reads back its problem, checks every
gait and the standing pose, and the period the library shares. The checks of one gait are
:mod:`hybridopt.verify_checks`', the table :mod:`hybridopt.verify_report`'s; every name is importable from here.
"""

from __future__ import annotations

import re
from pathlib import Path

from hybridopt.gaitlib import GaitLibrary
from hybridopt.library_problem import problem_of
from hybridopt.model.collision import SelfCollision
from hybridopt.model.robot import load_robot
from hybridopt.problem import ProblemConfig, load_problem
from hybridopt.verify_checks import GaitCheck, Tolerances, check_gait
from hybridopt.verify_report import COLUMNS, TEXT_COLUMNS, format_checks

__all__ = [
    "COLUMNS",
    "REPO_ROOT",
    "TEXT_COLUMNS",
    "GaitCheck",
    "Tolerances",
    "check_gait",
    "check_library_period",
    "find_robot_file",
    "format_checks",
    "problem_of",
    "verify_library",
]

REPO_ROOT = Path(__file__).resolve().parents[1]
ROBOT_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")  # a directory name: no separator, not '.' or '..'


def find_robot_file(robot_name: str) -> Path:
    """``robots/<robot_name>/robot.yaml`` under the working directory or the repository; the name comes from a
    library's header, so it must be a plain directory name, not a path."""
    if not ROBOT_NAME.fullmatch(robot_name) or ".." in robot_name:
        raise ValueError(f"robot name {robot_name!r} (from the library's header): expected a plain name; pass --robot")
    for root in (Path.cwd(), REPO_ROOT):
        candidate = root / "robots" / robot_name / "robot.yaml"
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"no robots/{robot_name}/robot.yaml under {Path.cwd()} or {REPO_ROOT}; pass --robot")


def verify_library(path: str | Path, robot_file: str | Path | None = None) -> tuple[list[GaitCheck], GaitLibrary]:
    library = GaitLibrary.open(path)
    robot_path = Path(robot_file) if robot_file else find_robot_file(library.header.robot)
    robot = load_robot(robot_path)
    if robot.model_sha256 != library.header.robot_model_sha256:
        raise ValueError(
            f"{path}: made for another version of robot {robot.name!r} (model hash differs from {robot_path})"
        )
    problem = problem_of(library, robot_path)
    mj = None
    if robot.free_flyer:
        import mujoco

        from hybridopt.model.mujoco_model import build_mujoco_model

        mj = build_mujoco_model(robot)
        mj.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    collision = SelfCollision(robot)
    collision = collision if collision.link_pairs else None  # a URDF without collision geometry has no pairs
    gaits = [library.gait(name) for name in library.names]
    checks = [check_gait(robot, problem, gait, mujoco_model=mj, collision=collision) for gait in gaits]
    check_library_period(problem, [gait.data for gait in gaits], checks)
    if library.standing is not None:
        if problem.standing_file is None:
            raise ValueError(f"{path}: has a standing pose but its problem names no standing problem file")
        standing = load_problem(problem.standing_file)
        check = check_gait(robot, standing, library.standing, mujoco_model=mj, collision=collision)
        check.name = "standing"
        checks.append(check)
    return checks, library


def check_library_period(problem: ProblemConfig, gaits: list, checks: list[GaitCheck]) -> None:
    """A library built with a constant (or given) period must have it in every gait: the first solved gait's
    (the problem's first speed), or the given number."""
    if problem.period == "free" or not gaits:
        return
    if problem.period == "constant":
        first = min(gaits, key=lambda g: abs(g.speed - problem.speeds[0]))
        expected = first.step_duration
    else:
        expected = float(problem.period)
    for check, g in zip(checks, gaits, strict=True):
        if abs(g.step_duration - expected) > 1e-6:
            check.failures.append(
                f"half-gait duration {g.step_duration:.6f} s, not the library's {problem.period} period "
                f"{expected:.6f} s"
            )
