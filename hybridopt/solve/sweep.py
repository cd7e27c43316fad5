"""A sweep over a grid of problem parameters, solved on the Dask engine and written as a folder of libraries.

``hybridopt sweep robots/rabbit/walk.yaml --grid speed=0.15:1.05:0.1 --grid period=0.35:0.55:0.05 -o DIR``
solves every grid point (the graph of :mod:`hybridopt.solve.grid`) and writes one gait library per value of the
axes other than speed (each an ordinary library of its own problem: the base file with those keys set, so that
``hybridopt verify`` and every reader take it as it is), and ``sweep.json``: the grid, and per point its file, gait,
status and the numbers a plot of the sweep wants (objective, step length, period, iterations, solve time).

Faults stay with their gait. A worker that dies mid-solve costs its task one retry on another worker (the
scheduler's ``allowed-failures``, which a local cluster sets to 1); a second death, an IPOPT failure or a failed
verification marks the gait failed with the reason, and the points that warm-start from it are not solved. The
folder is then written only with ``allow_partial`` (the failures listed in each library and in sweep.json);
otherwise nothing is written and :class:`SweepError` names every failed gait. The folder appears whole or not at
all: it is filled beside its destination and renamed into place, so a stopped sweep leaves nothing behind.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import yaml

from hybridopt.errors import HybridoptError
from hybridopt.gaitlib import GaitData, write_library
from hybridopt.library_problem import library_header
from hybridopt.model.robot import load_robot
from hybridopt.problem import ProblemConfig, check_against_robot, load_problem
from hybridopt.solve.cluster import ProblemSpec, task_failure, worker_problem
from hybridopt.solve.continuation import HEADER, GaitStep, gait_name
from hybridopt.solve.grid import (
    SPEED,
    Axis,
    GridError,
    GridTask,
    Point,
    check_axes,
    critical_path,
    grid_graph,
    speed_last,
)
from hybridopt.yamlio import load_yaml_mapping

if TYPE_CHECKING:
    from distributed import Client, Future

SUMMARY = "sweep.json"
Variant = tuple[float, ...]  # the values of the axes other than speed: one problem, one library


class SweepError(HybridoptError, RuntimeError):
    """A sweep that cannot be written: gaits failed (each named with its reason), or the output is not a sweep."""


# ---------------------------------------------------------------------------------------------- problems
def _set_key(mapping: dict[str, Any], key: str, value: float, file: Path) -> None:
    """Set the dotted ``key`` (list items by index) of a parsed problem file; every part but the last must exist."""
    parts = key.split(".")
    node: Any = mapping
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        where = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise GridError(f"--grid {key}: {file.name} has no item {where} ({len(node)} items there)")
            index: Any = int(part)
        elif isinstance(node, dict):
            if part not in node and not last:
                raise GridError(f"--grid {key}: {file.name} has no key {where}")
            index = part
        else:
            raise GridError(f"--grid {key}: {'.'.join(parts[:depth])} in {file.name} is a value, not a mapping or list")
        if last:
            node[index] = int(value) if float(value).is_integer() else value  # as YAML reads a whole number
        else:
            node = node[index]


def variant_problem(path: Path, axes: list[Axis], values: Variant) -> ProblemConfig:
    """The problem file at ``path`` with the non-speed axes' keys set to ``values``, parsed and checked as the file
    itself would be; its text (stored in its library) says where it came from."""
    others = [a for a in axes if a.key != SPEED]
    if not others:
        return load_problem(path)
    mapping = load_yaml_mapping(path)
    for axis, value in zip(others, values, strict=True):
        _set_key(mapping, axis.key, value, path)
    setting = ", ".join(a.label(v) for a, v in zip(others, values, strict=True))
    text = f"# {path.name} with {setting} (hybridopt sweep)\n" + yaml.safe_dump(mapping, sort_keys=False)
    return load_problem(path, text=text)


# ---------------------------------------------------------------------------------------------- results
@dataclass
class PointResult:
    """One grid point: its gait (None: failed, with the reason) and its progress lines."""

    point: Point
    values: dict[str, float]
    label: str
    gait: GaitData | None = None
    reason: str = ""
    lines: list[str] = field(default_factory=list)
    parent: Point | None = None

    @property
    def solved(self) -> bool:
        return self.gait is not None


@dataclass
class SweepResult:
    problem: Path
    axes: list[Axis]
    seeds: list[Point]
    configs: dict[Variant, ProblemConfig]
    points: dict[Point, PointResult]
    critical_path: int
    wall_time_s: float = 0.0

    def failed(self) -> list[PointResult]:
        return [p for p in self.points.values() if not p.solved]

    def variant(self, point: Point) -> Variant:
        return tuple(a.values[i] for a, i in zip(self.axes, point, strict=True) if a.key != SPEED)

    def speed_of(self, point: Point) -> float:
        k = [a.key for a in self.axes].index(SPEED)
        return self.axes[k].values[point[k]]


def _values(axes: list[Axis], point: Point) -> dict[str, float]:
    return {a.key: a.values[i] for a, i in zip(axes, point, strict=True)}


def _label(axes: list[Axis], point: Point) -> str:
    return " ".join(a.label(a.values[i]) for a, i in zip(axes, point, strict=True))


# ---------------------------------------------------------------------------------------------- on the workers
def _seed_task(spec: ProblemSpec, index: int, speed: float) -> GaitStep:
    return worker_problem(spec).first(speed)


def _warm_task(spec: ProblemSpec, index: int, speed: float, parent: GaitStep | None) -> GaitStep | None:
    """The gait from its neighbour's solution; None when that neighbour failed (nothing to start from)."""
    if parent is None or parent.gait is None:
        return None
    return worker_problem(spec).warm(index, speed, parent)


# ---------------------------------------------------------------------------------------------- the sweep
def run_sweep(
    client: Client | None,
    problem: str | Path,
    axes: list[Axis],
    seeds: list[Point],
    log: TextIO | str | None = "stdout",
) -> SweepResult:
    """Solve every point of the grid on the cluster of ``client`` (None: in this process, one task after the
    other, the reference a cluster's result must equal bit for bit); a failure marks its gait (and the gaits that
    warm-start from it) failed and the rest go on. Every variant's problem is parsed and checked against its robot
    before anything is submitted. Leaving the call any other way (an interrupt) cancels every task."""
    from distributed import as_completed

    log = sys.stdout if log == "stdout" else log
    began = time.perf_counter()
    check_axes(axes)
    order = speed_last(axes)
    axes = [axes[k] for k in order]
    seeds = [tuple(seed[k] for k in order) for seed in seeds]
    path = Path(problem).resolve()
    shape = tuple(len(a.values) for a in axes)
    tasks = grid_graph(shape, seeds)
    others = [a for a in axes if a.key != SPEED]
    configs: dict[Variant, ProblemConfig] = {}
    robots: dict[Path, Any] = {}
    for variant in _variants(others):
        config = variant_problem(path, axes, variant)
        if config.robot_file not in robots:
            robots[config.robot_file] = load_robot(config.robot_file)
        check_against_robot(config, robots[config.robot_file])
        configs[variant] = config
    result = SweepResult(path, axes, list(seeds), configs, {}, critical_path(tasks))
    for task in tasks:
        result.points[task.point] = PointResult(
            task.point, _values(axes, task.point), _label(axes, task.point), parent=task.parent
        )
    specs = {v: ProblemSpec(c, c.solve.ipopt) for v, c in configs.items()}
    n_workers = len(client.scheduler_info()["workers"]) if client is not None else 0
    if log:
        print(
            f"{path.name}: {len(tasks)} gaits on a grid {' x '.join(map(str, shape))} "
            f"({', '.join(a.key for a in axes)}), {len(set(seeds))} seed(s), critical path {result.critical_path} "
            f"solves, " + (f"{n_workers} worker(s)" if client is not None else "in this process"),
            file=log,
        )
        print(f"{'':<{_label_width(axes)}} {HEADER}", file=log)
    if client is None:
        _run_here(result, specs, tasks, log)
        return _finish(result, began, log)
    futures: dict[Point, Future] = {}
    try:
        for index, task in enumerate(tasks):
            futures[task.point] = _submit(client, result, specs, task, index, futures)
        point_of = {f.key: p for p, f in futures.items()}
        for future in as_completed(list(futures.values())):
            entry = result.points[point_of[future.key]]
            try:
                step = future.result()
            except Exception as exc:  # a task's failure is its gait's, reported with the rest
                entry.reason = task_failure(exc)
                step = None
            _record(entry, step)
            _print_point(log, axes, entry)
        _blame_parents(result, tasks)
    finally:
        client.cancel(list(futures.values()))
    return _finish(result, began, log)


def _run_here(result: SweepResult, specs: dict[Variant, ProblemSpec], tasks: list[GridTask], log) -> None:
    """The graph walked in this process, parents first: the reference a cluster's sweep must equal."""
    steps: dict[Point, GaitStep | None] = {}
    for index, task in enumerate(tasks):
        spec = specs[result.variant(task.point)]
        speed = result.speed_of(task.point)
        if task.parent is None:
            step = _seed_task(spec, index, speed)
        else:
            step = _warm_task(spec, index, speed, steps[task.parent])
        steps[task.point] = step
        entry = result.points[task.point]
        _record(entry, step)
        _print_point(log, result.axes, entry)
    _blame_parents(result, tasks)


def _finish(result: SweepResult, began: float, log: TextIO | None) -> SweepResult:
    result.wall_time_s = time.perf_counter() - began
    if log:
        failed = result.failed()
        print(
            f"{len(result.points) - len(failed)} of {len(result.points)} gaits solved in {result.wall_time_s:.1f} s"
            + (f"; failed: {', '.join(p.label for p in failed)}" if failed else ""),
            file=log,
        )
    return result


def _variants(others: list[Axis]) -> Iterator[Variant]:
    import itertools

    yield from itertools.product(*(a.values for a in others))


def _submit(
    client: Client, result: SweepResult, specs: dict[Variant, ProblemSpec], task: GridTask, index: int, futures
) -> Future:
    """The task of one point, left for the scheduler to place: a chain follows its parent's data, and a branch goes
    to an idle worker. Pinning tasks to workers would not survive them: a task restricted to a worker that died,
    even loosely, waits for ever once every worker has been restarted (a gait whose solve kills its process does
    that to a small cluster)."""
    spec = specs[result.variant(task.point)]
    speed = result.speed_of(task.point)
    key = f"gait {result.points[task.point].label} {uuid.uuid4().hex[:8]}"
    if task.parent is None:
        return client.submit(_seed_task, spec, index, speed, key=key, priority=-task.depth)
    return client.submit(_warm_task, spec, index, speed, futures[task.parent], key=key, priority=-task.depth)


def _record(entry: PointResult, step: GaitStep | None) -> None:
    if step is None:
        entry.reason = entry.reason or "not solved: the gait it warm-starts from failed"
        return
    entry.lines = list(step.lines)
    entry.gait = step.gait
    if step.gait is None:
        entry.reason = f"IPOPT: {step.result.status} after {step.result.iterations} iterations"


def _blame_parents(result: SweepResult, tasks: list[GridTask]) -> None:
    """A point whose warm start failed was never tried: say so, whatever its own task reported."""
    for task in tasks:
        entry = result.points[task.point]
        parent = None if task.parent is None else result.points[task.parent]
        if parent is not None and not parent.solved and not entry.solved:
            entry.reason = f"not solved: the gait it warm-starts from ({parent.label}) failed"


def _label_width(axes: list[Axis]) -> int:
    return sum(len(a.key) + 1 + max(len(f"{v:g}") for v in a.values) + 1 for a in axes if a.key != SPEED)


def _print_point(log: TextIO | None, axes: list[Axis], entry: PointResult) -> None:
    if not log:
        return
    prefix = " ".join(a.label(entry.values[a.key]) for a in axes if a.key != SPEED)
    prefix = f"{prefix:<{_label_width(axes)}}"
    for line in entry.lines or [f"{entry.values[SPEED]:7.3f} failed: {entry.reason}"]:
        print(f"{prefix} {line}", file=log, flush=True)


# ---------------------------------------------------------------------------------------------- the folder
def library_file(config: ProblemConfig, axes: list[Axis], variant: Variant) -> str:
    others = [a for a in axes if a.key != SPEED]
    suffix = "".join(f"_{a.key.replace('.', '-')}{v:g}" for a, v in zip(others, variant, strict=True))
    return f"{config.name}{suffix}.h5"


def check_output(out: Path) -> None:
    """Before any solve: ``out`` must be absent, or a folder an earlier sweep wrote (which is then replaced)."""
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
    staging = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    umask = os.umask(0)
    os.umask(umask)
    staging.chmod(0o777 & ~umask)  # a folder as any other, not mkdtemp's private one
    try:
        files = _write_libraries(result, staging, verify)
        if result.failed() and not allow_partial:
            raise SweepError(_failure_report(result))
        (staging / SUMMARY).write_text(json.dumps(_summary(result, files), indent=1) + "\n")
        _publish(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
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


def _publish(staging: Path, out: Path) -> None:
    """Rename the filled folder into place; an earlier sweep there is moved aside first and removed after."""
    old = None
    if out.exists():
        old = out.parent / f".{out.name}.{uuid.uuid4().hex[:8]}.old"
        os.rename(out, old)
    try:
        os.rename(staging, out)
    except BaseException:
        if old is not None:
            os.rename(old, out)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def load_sweep(folder: str | Path) -> dict[str, Any]:
    """The sweep.json of a sweep folder (plain JSON: nothing in it is executed)."""
    path = Path(folder) / SUMMARY
    if not path.is_file():
        raise SweepError(f"{folder}: not a sweep folder (no {SUMMARY})")
    return json.loads(path.read_text())


def solve_sweep(
    problem: str | Path,
    axes: list[Axis],
    out: str | Path,
    seeds: list[Point] | None = None,
    chains: int = 1,
    allow_partial: bool = False,
    scheduler: str | None = None,
    n_workers: int | None = None,
    log: TextIO | str | None = "stdout",
) -> SweepResult:
    """The `hybridopt sweep` job: check the output, solve the grid on the engine (a local cluster, or the one at
    ``scheduler``), write the folder. ``seeds`` (grid points) or else ``chains`` seeds spread along the speed axis
    (at the middle of the others)."""
    from hybridopt.solve.cluster import engine
    from hybridopt.solve.grid import spread_seeds

    out = Path(out)
    check_output(out)
    check_axes(axes)
    shape = tuple(len(a.values) for a in axes)
    seeds = list(seeds) if seeds else spread_seeds(shape, chains, along=[a.key for a in axes].index(SPEED))
    with engine(scheduler, n_workers) as client:
        result = run_sweep(client, problem, axes, seeds, log)
    write_sweep(result, out, allow_partial)
    log = sys.stdout if log == "stdout" else log
    if log:
        solved = len(result.points) - len(result.failed())
        print(
            f"wrote {out} ({solved} gaits in {len({p['file'] for p in load_sweep(out)['points'] if p['file']})} "
            f"libraries, {SUMMARY})",
            file=log,
        )
    return result
