"""A sweep's folder: one verified gait library per value of the non-speed axes, and ``sweep.json`` (the grid,
and per point its file, gait, status and the numbers a plot of the sweep wants).

Failed gaits write nothing unless ``allow_partial`` (the failures are then listed in each library and in
sweep.json); a gait that fails verification counts as failed. The folder appears whole or not at all: it is filled
beside its destination and renamed into place, so a stopped sweep leaves nothing behind.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from hybridopt.errors import HybridoptError
from hybridopt.folders import staged_folder
from hybridopt.gaitlib import write_library
from hybridopt.library_problem import library_header
from hybridopt.model.robot import load_robot
from hybridopt.problem import ProblemConfig
from hybridopt.solve.continuation import gait_name
from hybridopt.solve.grid import SPEED, Axis
from hybridopt.solve.sweep_problems import Variant
from hybridopt.solve.sweep_results import SweepResult

SUMMARY = "sweep.json"


class SweepError(HybridoptError, RuntimeError):
    """A sweep that cannot be written: gaits failed (each named with its reason), or the output is not a sweep."""


def library_file(config: ProblemConfig, axes: list[Axis], variant: Variant) -> str:
    others = [a for a in axes if a.key != SPEED]
    suffix = "".join(f"_{a.key.replace('.', '-')}{v:g}" for a, v in zip(others, variant, strict=True))
    return f"{config.name}{suffix}.h5"


def check_output(out: Path) -> None:
    """Before any solve: ``out`` must be absent, or a folder an earlier sweep wrote (which is then replaced), and
    not the working directory or one above it (the folder is replaced by a rename, which they cannot take)."""
    if Path.cwd().resolve().is_relative_to(out.resolve()):
        raise SweepError(f"{out}: the working directory or a folder above it; name a folder of its own with -o")
    if out.exists() and not (out.is_dir() and (out / SUMMARY).is_file()):
        raise SweepError(f"{out}: exists and is not a sweep folder (no {SUMMARY}); choose another -o")
    if not out.parent.is_dir():
        raise SweepError(f"{out.parent}: the output's folder does not exist")
    if not os.access(out.parent, os.W_OK):
        raise SweepError(f"{out.parent}: cannot write there")


def write_sweep(result: SweepResult, out: str | Path, allow_partial: bool = False, verify: bool = True) -> Path:
    """Write the folder of libraries and its sweep.json, every library verified (:func:`hybridopt.verify.
    verify_library`); a gait that fails verification counts as failed. Failed gaits: :class:`SweepError` naming
    them and nothing written, unless ``allow_partial``."""
    out = Path(out)
    check_output(out)
    if result.failed() and not allow_partial:
        raise SweepError(_failure_report(result))
    with staged_folder(out) as staging:
        files = _write_libraries(result, staging, verify)
        if result.failed() and not allow_partial:
            raise SweepError(_failure_report(result))
        (staging / SUMMARY).write_text(json.dumps(_summary(result, files), indent=1) + "\n")
    return out


def _write_libraries(result: SweepResult, staging: Path, verify: bool) -> dict[Variant, str]:
    from hybridopt.verify import verify_library

    files: dict[Variant, str] = {}
    robots: dict[Path, Any] = {}
    for variant, config in result.configs.items():
        points = [p for p in result.points.values() if result.variant(p.point) == variant]
        if config.robot_file not in robots:
            robots[config.robot_file] = load_robot(config.robot_file)
        name = library_file(config, result.axes, variant)
        for _ in range(2):  # the second pass drops gaits the first pass's verification failed
            solved = {gait_name(result.speed_of(p.point)): p for p in points if p.solved}
            if not solved:
                break
            header = library_header(robots[config.robot_file], config)
            header.failed_gaits = {gait_name(result.speed_of(p.point)): p.reason for p in points if not p.solved}
            path = staging / name
            write_library(path, header, {n: p.gait for n, p in solved.items()})
            if not verify:
                break
            checks, _ = verify_library(path, config.robot_file)
            bad = [c for c in checks if not c.ok and c.name in solved]
            for check in bad:
                entry = solved[check.name]
                entry.gait = None
                entry.reason = f"verify: {'; '.join(check.failures)}"
            if not bad:
                break
        if (staging / name).exists() and any(p.solved for p in points):
            files[variant] = name
        else:
            (staging / name).unlink(missing_ok=True)
    return files


def _failure_report(result: SweepResult) -> str:
    failed = result.failed()
    rows = "\n".join(f"  {p.label}: {p.reason}" for p in failed)
    return (
        f"{len(failed)} of {len(result.points)} gaits failed, so no sweep was written "
        f"(--allow-partial writes the rest):\n{rows}"
    )


def _summary(result: SweepResult, files: dict[Variant, str]) -> dict[str, Any]:
    points = []
    for entry in result.points.values():
        g = entry.gait
        variant = result.variant(entry.point)
        points.append(
            {
                "point": list(entry.point),
                "values": entry.values,
                "file": files.get(variant) if g is not None else None,
                "gait": gait_name(result.speed_of(entry.point)),
                "warm_start_from": None if entry.parent is None else list(entry.parent),
                "status": "solved" if g is not None else "failed",
                "reason": entry.reason,
                **(
                    {
                        "objective": float(g.objective),
                        "step_length": float(g.step_length),
                        "step_duration": float(g.step_duration),
                        "iterations": int(g.iterations),
                        "solve_time_s": float(g.solve_time_s),
                    }
                    if g is not None
                    else {}
                ),
            }
        )
    return {
        "problem": str(result.problem),
        "axes": [{"key": a.key, "values": list(a.values)} for a in result.axes],
        "seeds": [list(s) for s in result.seeds],
        "critical_path": result.critical_path,
        "wall_time_s": round(result.wall_time_s, 3),
        "points": points,
    }


def load_sweep(folder: str | Path) -> dict[str, Any]:
    """The sweep.json of a sweep folder (plain JSON: nothing in it is executed)."""
    path = Path(folder) / SUMMARY
    if not path.is_file():
        raise SweepError(f"{folder}: not a sweep folder (no {SUMMARY})")
    return json.loads(path.read_text())
