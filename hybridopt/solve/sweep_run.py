"""A sweep's grid solved on the Dask engine: every point's task submitted for the scheduler to place, or the same
graph walked in this process (the reference a cluster's result must equal bit for bit), and the progress lines.

A worker that dies mid-solve costs its task one retry on another worker (the scheduler's ``allowed-failures``,
which a local cluster sets to 1); a second death or an IPOPT failure marks the gait failed with the reason, and the
points that warm-start from it are not solved.
"""

from __future__ import annotations

import itertools
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from hybridopt.model.robot import load_robot
from hybridopt.problem import ProblemConfig, check_against_robot
from hybridopt.solve.cluster import ProblemSpec, task_failure, worker_problem
from hybridopt.solve.continuation import HEADER, GaitStep
from hybridopt.solve.grid import SPEED, Axis, GridTask, Point, check_axes, critical_path, grid_graph, speed_last
from hybridopt.solve.sweep_problems import Variant, variant_problem
from hybridopt.solve.sweep_results import PointResult, SweepResult

if TYPE_CHECKING:
    from distributed import Client, Future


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
def variant_configs(problem: str | Path, axes: list[Axis]) -> dict[Variant, ProblemConfig]:
    """Every variant's problem (one per value of the axes other than speed), parsed and checked against its robot:
    what a sweep must know to be sound before it submits anything, or starts a cluster."""
    path = Path(problem).resolve()
    others = [a for a in axes if a.key != SPEED]
    configs: dict[Variant, ProblemConfig] = {}
    robots: dict[Path, Any] = {}
    for variant in _variants(others):
        config = variant_problem(path, axes, variant)
        if config.robot_file not in robots:
            robots[config.robot_file] = load_robot(config.robot_file)
        check_against_robot(config, robots[config.robot_file])
        configs[variant] = config
    return configs


def run_sweep(
    client: Client | None,
    problem: str | Path,
    axes: list[Axis],
    seeds: list[Point],
    log: TextIO | str | None = "stdout",
    configs: dict[Variant, ProblemConfig] | None = None,
) -> SweepResult:
    """Solve every point of the grid on the cluster of ``client`` (None: in this process, one task after the
    other, the reference a cluster's result must equal bit for bit); a failure marks its gait (and the gaits that
    warm-start from it) failed and the rest go on. Every variant's problem is parsed and checked against its robot
    before anything is submitted (``configs``: as :func:`variant_configs` gave them already). Leaving the call any
    other way (an interrupt) cancels every task."""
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
    configs = configs if configs is not None else variant_configs(path, axes)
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
