"""The problem side of the gait-library format (:mod:`hybridopt.gaitlib`): the header a library records of the
problem it was solved from, and that problem read back out of a library."""

from __future__ import annotations

from pathlib import Path

from hybridopt.errors import ConfigError
from hybridopt.gaitlib import GaitLibrary, LibraryHeader
from hybridopt.problem import ProblemConfig, load_problem


def library_header(robot, config: ProblemConfig) -> LibraryHeader:
    """The gait-library header of ``config`` solved for ``robot`` (a :class:`hybridopt.model.robot.Robot`): shared by
    the solver and by anything else that writes a library, so every writer records the same provenance."""
    import hybridopt

    return LibraryHeader(
        robot=robot.name,
        robot_model_sha256=robot.model_sha256,
        hybridopt_version=hybridopt.__version__,
        problem_yaml=config.text,
        joint_names=list(robot.joint_names),
        actuated_v_index=robot.actuated_v_index.copy(),
        output_names=[o.name for o in config.outputs],
        output_kinds=[o.kind for o in config.outputs],
    )


def problem_of(library: GaitLibrary, robot_file: Path) -> ProblemConfig:
    """The problem stored in the library, resolved as if it lived beside the robot file; a ConfigError in it names
    the library's ``problem_yaml`` attribute, not the file name it was resolved under."""
    resolved_as = robot_file.parent / "__stored_problem__.yaml"
    try:
        return load_problem(resolved_as, text=library.header.problem_yaml)
    except ConfigError as exc:
        if exc.file != str(resolved_as):  # another file it names (its standing problem): that file's error
            raise
        raise ConfigError(f"{library.path or 'library'} (its stored problem_yaml)", exc.key, exc.problem) from None
