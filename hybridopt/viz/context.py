"""A gait library together with the robot and problem it was solved for: what every viewer, figure and exporter
needs to give the stored numbers a meaning (which frame an output is, which contacts a domain holds, the limits)."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path

from hybridopt.gaitlib import Gait, GaitLibrary
from hybridopt.library_problem import problem_of
from hybridopt.model.robot import Robot, load_robot
from hybridopt.problem import ProblemConfig
from hybridopt.verify import find_robot_file


@dataclass
class LibraryContext:
    library: GaitLibrary
    robot: Robot
    problem: ProblemConfig
    path: Path

    def held(self, domain: int) -> tuple[str, ...]:
        """Contacts held in domain ``domain`` (names of the robot's contacts)."""
        return self.problem.system.domains[domain].contacts

    def select(self, speed: float | None = None, name: str | None = None) -> Gait:
        """The gait named ``name``, else the one nearest ``speed``, else the middle gait of the library.

        An unknown name is a ``ValueError`` (the CLI reports those cleanly) listing the gaits there are, and so is a
        speed outside the library's speeds: its nearest gait would be one end of the library, shown without a word."""
        lib = self.library
        if name is not None:
            if name not in lib.names:
                raise ValueError(f"{self.path}: no gait {name!r}; gaits: {', '.join(lib.names)}")
            return lib.gait(name)
        if speed is not None:
            low, high = float(lib.speeds[0]), float(lib.speeds[-1])
            if not (math.isfinite(speed) and low <= speed <= high):
                raise ValueError(
                    f"{self.path}: speed {speed:g} m/s is outside the library's speeds ({low:g} to {high:g} m/s)"
                )
            return lib.nearest(speed)
        return lib.gait(lib.names[len(lib.names) // 2])


def open_context(path: str | Path, robot_file: str | Path | None = None) -> LibraryContext:
    """Open a library and resolve its robot (``robots/<robot>/robot.yaml`` unless given) and stored problem.

    A robot model whose hash differs from the library's is only a warning here: looking at a gait with a slightly
    changed model is still useful, while ``hybridopt verify`` is where the mismatch is an error."""
    library = GaitLibrary.open(path)
    robot_path = Path(robot_file) if robot_file else find_robot_file(library.header.robot)
    robot = load_robot(robot_path)
    if list(robot.joint_names) != list(library.header.joint_names):  # a variant of the robot may be renamed
        raise ValueError(
            f"{path}: a library of robot {library.header.robot!r}, whose joints {robot.name!r} ({robot_path}) "
            "does not have"
        )
    if robot.model_sha256 != library.header.robot_model_sha256:
        warnings.warn(f"{path}: solved for another version of robot {robot.name!r} ({robot_path})", stacklevel=2)
    return LibraryContext(library, robot, problem_of(library, robot_path), Path(path))
