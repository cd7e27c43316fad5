"""From a problem file to a written gait library: the `hybridopt solve` job, usable from Python too."""

from __future__ import annotations

import io
import sys
from pathlib import Path
from typing import TextIO

from hybridopt.config import ProblemConfig, check_against_robot, library_header, load_problem
from hybridopt.gaitlib import GaitData, GaitLibrary, write_library
from hybridopt.model.robot import Robot, load_robot
from hybridopt.solve.continuation import ContinuationReport, solve_library
from hybridopt.solve.forked import ForkedTask
from hybridopt.solve.seed import seed_from_library
from hybridopt.transcription.multiple_shooting import GaitTranscription

# the standing pose's worker takes only CPU time the library's solve leaves idle (19: the lowest priority)
STANDING_NICE = 19


def build(config_path: str | Path) -> tuple[Robot, ProblemConfig, GaitTranscription]:
    config = load_problem(config_path)
    robot = load_robot(config.robot_file)
    check_against_robot(config, robot)
    return robot, config, GaitTranscription(robot, config)


def solve_problem(
    config_path: str | Path,
    output: str | Path | None = None,
    speeds: list[float] | None = None,
    log: TextIO | str | None = "stdout",
    start_from: str | Path | None = None,
) -> tuple[Path, ContinuationReport]:
    """Solve every gait, then write the library atomically; a failure raises and writes nothing.

    ``start_from``: a gait library of the same problem layout whose gait nearest the first speed replaces the cold
    start (see :mod:`hybridopt.solve.seed`); it is read completely before anything is solved or written, so it may
    be the output file itself.
    """
    log = sys.stdout if log == "stdout" else log
    robot, config, tr = build(config_path)
    path = Path(output) if output else config.output_path
    if path is None:
        raise ValueError(f"{config.file}: no output path (give -o or set 'output' in the problem file)")
    speeds = list(speeds or config.speeds)
    start = None
    if start_from is not None:
        x0, name = seed_from_library(tr, GaitLibrary.open(start_from), speeds[0])
        start = (x0, f"{start_from}:{name}")
    standing = _standing_in_background(config)
    try:
        report = solve_library(tr, speeds, config.ipopt, log=log, start=start)
    except BaseException:
        if standing is not None:
            standing.cancel()
        raise
    standing_gait = None
    if standing is not None:
        standing_gait, text = standing.result()
        if log:
            print(text, end="", file=log)
    write_library(path, library_header(robot, config), report.gaits, standing=standing_gait)
    if log:
        extra = " + standing pose" if standing_gait is not None else ""
        print(f"wrote {path} ({len(report.gaits)} gaits{extra})", file=log)
    return path, report


def _standing_in_background(config: ProblemConfig) -> ForkedTask[tuple[GaitData, str]] | None:
    """The standing pose (a small problem of its own) solved in a low-priority worker: it runs while the library's
    solve leaves a core idle (while its cold start waits for the relaxed stage).
    Its problem file is checked here first, so that a mismatch is reported before minutes of solving."""
    if config.standing_file is None:
        return None
    stand_config = load_problem(config.standing_file)
    if [o.name for o in stand_config.outputs] != [o.name for o in config.outputs]:
        raise ValueError(f"{config.standing_file}: the standing pose must have the library's outputs")

    def solve_standing(_post) -> tuple[GaitData, str]:
        log = io.StringIO()
        _, _, stand_tr = build(config.standing_file)
        stand = solve_library(stand_tr, list(stand_config.speeds), stand_config.ipopt, log=log)
        return next(iter(stand.gaits.values())), log.getvalue()

    return ForkedTask(solve_standing, "standing pose", nice=STANDING_NICE)
