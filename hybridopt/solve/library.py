"""From a problem file to a written gait library: the `hybridopt solve` job, usable from Python too."""

from __future__ import annotations

import functools
import io
import sys
from pathlib import Path
from typing import TextIO

from hybridopt.errors import MERGE_HINT, HybridoptError
from hybridopt.gaitlib import GaitData, GaitLibrary, GaitLibraryError, LibraryHeader, library_lock, write_library
from hybridopt.library_problem import library_header
from hybridopt.model.robot import Robot, load_robot
from hybridopt.problem import ProblemConfig, check_against_robot, load_problem
from hybridopt.solve.cluster import engine
from hybridopt.solve.continuation import ContinuationReport
from hybridopt.solve.graph import solve_library, solve_on_cluster
from hybridopt.solve.seed import seed_from_library
from hybridopt.speeds import speeds_problem
from hybridopt.transcription.multiple_shooting import GaitTranscription


def build(config_path: str | Path) -> tuple[Robot, ProblemConfig, GaitTranscription]:
    config = load_problem(config_path)
    robot = _robot_for(config)
    return robot, config, GaitTranscription(robot, config)


def _robot_for(config: ProblemConfig) -> Robot:
    robot = load_robot(config.robot_file)
    check_against_robot(config, robot)
    return robot


class MergeError(HybridoptError, ValueError):
    """The gaits of a partial solve cannot join the existing output: it holds another problem's gaits."""


def solve_problem(
    config_path: str | Path,
    output: str | Path | None = None,
    speeds: list[float] | None = None,
    log: TextIO | str | None = "stdout",
    start_from: str | Path | None = None,
    replace: bool = False,
    scheduler: str | None = None,
    n_workers: int | None = None,
) -> tuple[Path, ContinuationReport]:
    """Solve every gait, then write the library atomically; a failure or an interrupt raises and writes nothing.

    The output is checked and locked (:func:`hybridopt.gaitlib.library_lock`) before anything is built, so a path
    that cannot be written, or that another process is writing, is an error at once instead of after the solve.
    ``speeds`` (instead of the problem's own) with an existing output: the new gaits are merged into it, replacing
    those of the same speeds and keeping the rest, unless ``replace``: then the file holds the new gaits only.
    ``start_from``: a gait library of the same problem layout whose gait nearest the first speed replaces the cold
    start (see :mod:`hybridopt.solve.seed`); it is read completely before anything is solved or written, so it may
    be the output file itself.
    The gaits are solved on Dask distributed (:mod:`hybridopt.solve.graph`): the cluster at ``scheduler``
    (``tcp://HOST:8786``), else a local cluster of ``n_workers`` processes (default one per core), started here
    and closed before this returns or raises.
    """
    log = sys.stdout if log == "stdout" else log
    config = load_problem(config_path)
    path = Path(output) if output else config.output_path
    if path is None:
        raise ValueError(f"{config.file}: no output path (give -o or set 'output' in the problem file)")
    if speeds is not None:
        wrong = speeds_problem(list(speeds), standing=not config.system.mirror)
        if wrong is not None:
            raise ValueError(f"speeds {list(speeds)}: {wrong}")
    merge = speeds is not None and not replace
    speeds = list(config.speeds if speeds is None else speeds)
    with library_lock(path):
        robot = _robot_for(config)
        header = library_header(robot, config)
        kept, old_standing = _gaits_kept(path, header) if merge and path.exists() else ({}, None)
        start = None
        if start_from is not None:
            tr = GaitTranscription(robot, config)
            x0, name = seed_from_library(tr, GaitLibrary.open(start_from), speeds[0])
            start = (x0, f"{start_from}:{name}")
        standing = _standing_task(config)
        with engine(scheduler, n_workers) as client:
            report, standing_result = solve_on_cluster(
                client, config, speeds, config.solve.ipopt, log=log, start=start, side=standing
            )
        standing_gait = None
        if standing_result is not None:
            standing_gait, text = standing_result
            if log:
                print(text, end="", file=log)
        if standing_gait is None:
            standing_gait = old_standing
        gaits = {**{n: g for n, g in kept.items() if n not in report.gaits}, **report.gaits}
        write_library(path, header, gaits, standing=standing_gait)
    if log:
        extra = " + standing pose" if standing_gait is not None else ""
        kept_here = len(gaits) - len(report.gaits)
        how = f": {len(report.gaits)} solved, {kept_here} kept from the file; --replace keeps the solved ones only"
        print(f"wrote {path} ({len(gaits)} gaits{extra}{how if kept_here else ''})", file=log)
    return path, report


def _gaits_kept(path: Path, header: LibraryHeader) -> tuple[dict[str, GaitData], GaitData | None]:
    """The gaits and the standing pose of the existing library at ``path``, which a partial solve keeps, if it is
    a library of the same problem (the same problem text, robot model, joints and outputs); else MergeError."""
    hint = MERGE_HINT
    try:
        old = GaitLibrary.open(path)
    except GaitLibraryError as e:
        raise MergeError(f"cannot merge the new gaits into {path}: {e}; {hint}") from None
    h = old.header
    differs = [
        what
        for what, same in (
            ("robot", h.robot == header.robot),
            ("robot model", h.robot_model_sha256 == header.robot_model_sha256),
            ("joints", list(h.joint_names) == list(header.joint_names)),
            ("outputs", list(h.output_names) == list(header.output_names)),
            ("problem text", h.problem_yaml == header.problem_yaml),
        )
        if not same
    ]
    if differs:
        raise MergeError(
            f"cannot merge the new gaits into {path}: it holds gaits of another problem ({', '.join(differs)} "
            f"differ); {hint}"
        )
    return {name: old.gait(name).data for name in old.names}, None if old.standing is None else old.standing.data


def _standing_task(config: ProblemConfig) -> functools.partial[tuple[GaitData, str]] | None:
    """The standing pose (a small problem of its own) as a task of the library's solve, run at the lowest
    priority once the first gait is solved. Its problem file is checked here first, so that a mismatch is reported
    before minutes of solving."""
    if config.standing_file is None:
        return None
    stand_config = load_problem(config.standing_file)
    if [o.name for o in stand_config.outputs] != [o.name for o in config.outputs]:
        raise ValueError(f"{config.standing_file}: the standing pose must have the library's outputs")
    return functools.partial(solve_standing, config.standing_file)


def solve_standing(standing_file: str | Path) -> tuple[GaitData, str]:
    """The standing pose of a library, solved in this process: its gait and its progress lines."""
    log = io.StringIO()
    _, stand_config, stand_tr = build(standing_file)
    stand = solve_library(stand_tr, list(stand_config.speeds), stand_config.solve.ipopt, log=log)
    return next(iter(stand.gaits.values())), log.getvalue()
