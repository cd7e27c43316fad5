"""A job's problem, given by name or as YAML text, checked before anything is queued.

A name ``ROBOT/PROBLEM`` is the file ``robots/ROBOT/PROBLEM.yaml`` of the served robots directory. Text is parsed
as if it were a file of ``robots/ROBOT/`` (the request's ``robot``), else of the robots directory itself, so its
relative ``robot:`` and ``standing:`` paths resolve there; they must be relative, without ``..``, and end inside the
robots directory. The text is then loaded with :func:`hybridopt.problem.load_problem`, so a bad problem is refused
with the same named error the command line gives, before a job exists.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from hybridopt.errors import ConfigError
from hybridopt.problem import ProblemConfig, load_problem
from hybridopt.speeds import speeds_problem
from hybridopt.yamlio import load_yaml_text

MAX_YAML_BYTES = 64 * 1024
PROBLEM_NAME = re.compile(r"([A-Za-z0-9][A-Za-z0-9_-]{0,63})/([A-Za-z0-9][A-Za-z0-9_-]{0,63})")
ROBOT_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")
PATH_KEYS = ("robot", "standing")


class ProblemError(ValueError):
    """A problem that cannot be a job (unknown name, a path leaving the robots directory, invalid YAML or
    content, bad speeds); the message names the key and the problem."""


class ProblemTooLargeError(ProblemError):
    """Problem text over :data:`MAX_YAML_BYTES`."""


@dataclass(frozen=True)
class Problem:
    """A checked problem: the file to solve (None for text: the job writes ``text`` into its own directory), the
    directory its relative paths resolve in, and the parsed config."""

    file: Path | None
    text: str
    base: Path
    config: ProblemConfig

    @property
    def library_name(self) -> str:
        """Where the problem file itself would write: the stem of its ``output``, else its ``name``."""
        out = self.config.output_path
        return out.stem if out is not None else self.config.name


def _inside(path: Path, root: Path) -> bool:
    return path.resolve().is_relative_to(root.resolve())


def _public(message: str, robots: Path) -> str:
    """An error message with the server's own directories shown relative to the robots directory."""
    return message.replace(str(robots.resolve()), "robots")


def resolve_problem(problem: str, robots: Path, robot: str | None = None) -> Problem:
    """The problem ``problem`` (a name or YAML text) of the robots directory ``robots``; ProblemError if it
    cannot be solved there."""
    robots = Path(robots).resolve()
    if len(problem.encode("utf-8")) > MAX_YAML_BYTES:
        raise ProblemTooLargeError(f"problem text is {len(problem.encode())} bytes; at most {MAX_YAML_BYTES}")
    if match := PROBLEM_NAME.fullmatch(problem.strip()):
        file = robots / match[1] / f"{match[2]}.yaml"
        if not file.is_file() or not _inside(file, robots):
            raise ProblemError(f"problem {problem.strip()!r}: no file robots/{match[1]}/{match[2]}.yaml")
        return Problem(file, file.read_text(), file.parent, _load(file, None, robots))
    if "\n" not in problem and ":" not in problem:
        raise ProblemError(
            f"problem {problem!r}: neither a problem name (ROBOT/PROBLEM, e.g. rabbit/walk) nor problem YAML text"
        )
    if robot is not None and not ROBOT_NAME.fullmatch(robot):
        raise ProblemError(f"robot {robot!r}: expected a directory name of the robots directory, not a path")
    base = robots / robot if robot is not None else robots
    if not base.is_dir():
        raise ProblemError(f"robot {robot!r}: no directory robots/{robot}")
    where = base / "<request>.yaml"
    try:
        mapping = load_yaml_text(problem, where)
    except ConfigError as exc:
        raise ProblemError(_public(str(exc), robots)) from None
    for key in PATH_KEYS:
        value = mapping.get(key)
        if value is None:
            continue
        if not isinstance(value, str):
            raise ProblemError(f"problem key {key!r}: expected a relative path, got {type(value).__name__}")
        parts = PurePosixPath(value.replace(os.sep, "/"))
        if parts.is_absolute() or Path(value).is_absolute() or ".." in parts.parts:
            raise ProblemError(
                f"problem key {key!r}: {value!r} leaves the robots directory; give a path relative to "
                f"robots/{robot + '/' if robot else ''} without '..'"
            )
        if not _inside(base / value, robots):
            raise ProblemError(f"problem key {key!r}: {value!r} resolves outside the robots directory")
    return Problem(None, problem, base, _load(where, problem, robots))


def _load(path: Path, text: str | None, robots: Path) -> ProblemConfig:
    try:
        config = load_problem(path, text=text)
    except (ConfigError, ValueError, OSError) as exc:
        raise ProblemError(_public(str(exc), robots)) from None
    if not _inside(config.robot_file, robots):
        raise ProblemError("problem key 'robot': the robot file resolves outside the robots directory")
    if config.standing_file is not None and not _inside(config.standing_file, robots):
        raise ProblemError("problem key 'standing': the standing problem resolves outside the robots directory")
    return config


def check_speeds(config: ProblemConfig, speeds: list[float] | None) -> None:
    if speeds is None:
        return
    wrong = speeds_problem(list(speeds), standing=not config.system.mirror)
    if wrong is not None:
        raise ProblemError(f"speeds {list(speeds)}: {wrong}")
