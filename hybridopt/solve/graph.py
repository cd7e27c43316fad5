"""The continuation graph and its execution: which gait warm-starts from which, and where each solve runs.

A library's speeds become a graph of solve tasks (:func:`continuation_graph`): the first gait depends on nothing
(a cold, relaxed or stored start), every other on the neighbour it starts from. ``continuation: sequential`` is one
chain; ``interleaved`` and ``split`` are two chains from the first gait (:func:`chains`), which can run at once.
The numerics of a step are :mod:`hybridopt.solve.continuation`'s; this module only orders and places them.

Two executions of the same graph, giving the same gaits bit for bit (each task sees only its parent's solution):
:func:`solve_library` walks it in this process, with one NLP build; :func:`solve_on_cluster` submits it to Dask
distributed (:mod:`hybridopt.solve.cluster`), where each worker builds the problem once. There the relaxed cold
start's first stage is a task of its own, solved on one worker while another builds the NLP (on a worker without
a lane where there is one, so that every lane's build starts at once), and each chain is
hinted onto a worker of its own (a loose restriction: a chain whose worker is gone runs elsewhere), since Dask's
locality alone would keep every chain on the worker that solved the first gait. The other lanes' NLP builds are
pinned to their workers (a build elsewhere builds nothing the lane can use, and an idle worker would steal it
while the lane's worker runs the relaxed stage), so each is done by the time its lane's first gait arrives.
"""

from __future__ import annotations

import re
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

from hybridopt.solve.continuation import (
    HEADER,
    ContinuationProblem,
    ContinuationReport,
    GaitStep,
    ProgressTable,
    gait_name,
)
from hybridopt.solve.initial_guess import RelaxedStart, initial_guess
from hybridopt.transcription.multiple_shooting import GaitTranscription

if TYPE_CHECKING:
    from distributed import Client, Future

    from hybridopt.problem import ProblemConfig
    from hybridopt.solve.cluster import ProblemSpec

Chain = list[tuple[int, float]]  # (index into the library's speeds, speed), each from the one before it

# Dask priorities (higher first on a worker): the relaxed stage and the first gait are on the critical path; a
# worker's NLP build waits for the stage when both are on one worker; a side task (the standing pose) takes what
# is left. Priorities order only the tasks a worker holds at once: a side task submitted early runs whenever its
# worker waits for a chain's next gait, so it is submitted once a worker is left without a lane
PRIORITY_STAGE = 100
PRIORITY_FIRST = 90
PRIORITY_WARM = 50
PRIORITY_BUILD = 40
PRIORITY_SIDE = -100


@dataclass(frozen=True)
class SolveTask:
    """One gait of the graph: its index in the library's speeds, its speed, the task it warm-starts from (None:
    the first gait) and the lane (chain) it belongs to, which the cluster execution places on a worker."""

    index: int
    speed: float
    parent: int | None
    lane: int


def chains(kind: str, rest: Chain) -> list[Chain]:
    """The speeds after the first as chains, each walked from the first gait.

    sequential: one. interleaved: every other speed in the second chain; each chain steps twice as far as the
    library. split: two contiguous halves, the slower (the shorter, when the count is odd: its first step is a long
    one) second, reaching its first speed in one warm step from the first gait and walking on at the library's
    steps. On the G1 running family that long step costs a few ordinary ones: 3.0 -> 2.0 m/s took 63 iterations,
    3.0 -> 1.5 m/s 75, each to the optimum the 0.1 m/s chain reached."""
    if kind == "sequential" or len(rest) < 2:
        return [rest] if rest else []
    if kind == "interleaved":
        return [rest[1::2], rest[0::2]]
    half = (len(rest) + 1) // 2
    return [rest[:half], rest[half:]]


def continuation_graph(speeds: list[float], kind: str = "sequential") -> list[SolveTask]:
    """The solve tasks of a library in an order that lists every parent before its children: the first gait,
    then each chain in turn (lane 0 is the first gait's own)."""
    if not speeds:
        return []
    tasks = [SolveTask(0, speeds[0], None, 0)]
    for lane, chain in enumerate(chains(kind, list(enumerate(speeds))[1:])):
        parent = 0
        for index, speed in chain:
            tasks.append(SolveTask(index, speed, parent, lane))
            parent = index
    return tasks


def _report(
    report: ContinuationReport, table: ProgressTable, began: float, log: TextIO | None, n: int
) -> ContinuationReport:
    first = table.steps()[0] if table.steps() else None
    if first is not None:
        report.cold_start_s = first.cold_start_s
        report.relaxed_stage_s, report.relaxed_build_s = first.relaxed_stage_s, first.relaxed_build_s
        report.relaxed_iterations = first.relaxed_iterations
    for step in table.steps():
        report.gaits[gait_name(step.speed)] = step.gait
        report.solve_times_s.append(step.result.solve_time_s)
        report.function_times_s.append(step.result.function_time_s)
        report.iterations.append(step.result.iterations)
    report.wall_time_s = time.perf_counter() - began
    if log and n:
        times = np.array(report.solve_times_s)
        print(
            f"{n} gaits: solve mean {times.mean():.3f} s, max {times.max():.3f} s, total "
            f"{times.sum():.2f} s; wall time with build {report.wall_time_s:.2f} s",
            file=log,
        )
    return report


def _print_header(log: TextIO | None, name: str, n_variables: int, n_constraints: int, build_s: float) -> None:
    if log:
        print(f"{name}: {n_variables} variables, {n_constraints} constraints, NLP build {build_s:.2f} s", file=log)
        print(HEADER, file=log)


def solve_library(
    tr: GaitTranscription,
    speeds: list[float],
    ipopt: dict | None = None,
    log: TextIO | str | None = "stdout",
    guess: Callable[[GaitTranscription, float], np.ndarray] = initial_guess,
    start: tuple[np.ndarray, str] | None = None,
) -> ContinuationReport:
    """Solve every speed of the graph in this process; raise :class:`~hybridopt.solve.nlp.SolveError` (naming
    gait, groups and nodes) for the first failure in speed order. A task that can no longer come before a known
    failure, or whose parent failed, is not solved.

    ``log`` receives the progress table: "stdout" (the default, looked up at call time), a stream, or None.
    ``start`` (a decision vector and where it came from, see :mod:`hybridopt.solve.seed`) replaces the cold start
    of the first speed; if IPOPT does not converge from it, the cold start follows."""
    log = sys.stdout if log == "stdout" else log
    began = time.perf_counter()
    problem = ContinuationProblem(tr, ipopt, guess)
    solver = problem.solver
    report = ContinuationReport(
        build_time_s=solver.build_time_s, n_variables=tr.nlp.n_variables, n_constraints=tr.nlp.n_constraints
    )
    _print_header(log, tr.config.name, tr.nlp.n_variables, tr.nlp.n_constraints, solver.build_time_s)
    table = ProgressTable(log)
    steps: dict[int, GaitStep] = {}
    chains_began = time.perf_counter()
    for task in continuation_graph(speeds, tr.config.solve.continuation):
        failed = table.first_failure()
        if failed is not None and task.index > failed:
            continue
        if task.parent is None:
            step = problem.first(task.speed, start, log=log)
        else:
            parent = steps.get(task.parent)
            if parent is None or parent.gait is None:
                continue
            step = problem.warm(task.index, task.speed, parent)
        steps[task.index] = step
        table.add(step)
        if task.parent is None:
            table.raise_first_failure()
            chains_began = time.perf_counter()
    table.raise_first_failure()
    report.continuation_wall_s = time.perf_counter() - chains_began if speeds else 0.0
    return _report(report, table, began, log, len(speeds))


# ---------------------------------------------------------------------------------------------- on Dask workers
def _build(spec: ProblemSpec) -> tuple[float, int, int]:
    """Build this worker's NLP now (ahead of its first solve): its build seconds, variables, constraints."""
    from hybridopt.solve.cluster import worker_problem

    problem = worker_problem(spec)
    solver = problem.solver
    return solver.build_time_s, problem.tr.nlp.n_variables, problem.tr.nlp.n_constraints


def _relaxed_stage(spec: ProblemSpec, speed: float) -> RelaxedStart:
    from hybridopt.solve.cluster import worker_problem

    return worker_problem(spec).relaxed_stage(speed)


def _first(
    spec: ProblemSpec, speed: float, start: tuple[np.ndarray, str] | None, stage: RelaxedStart | None
) -> GaitStep:
    from hybridopt.solve.cluster import worker_problem

    return worker_problem(spec).first(speed, start, stage)


def _warm(spec: ProblemSpec, index: int, speed: float, parent: GaitStep | None) -> GaitStep | None:
    """The gait from its parent's solution; None when the parent failed (nothing to start from)."""
    from hybridopt.solve.cluster import worker_problem

    if parent is None or parent.gait is None:
        return None
    return worker_problem(spec).warm(index, speed, parent)


def _side(work: Callable[[], Any], *_after: GaitStep) -> Any:
    """``work()``, once the given gaits are solved (they only order the task)."""
    return work()


def solve_on_cluster(
    client: Client,
    config: ProblemConfig,
    speeds: list[float],
    ipopt: dict | None = None,
    log: TextIO | str | None = "stdout",
    start: tuple[np.ndarray, str] | None = None,
    side: Callable[[], Any] | None = None,
) -> tuple[ContinuationReport, Any]:
    """Solve the graph of ``config``'s continuation on the Dask cluster of ``client``: the same gaits as
    :func:`solve_library`, the progress table printed in speed order as tasks finish. ``side`` (a picklable
    callable) runs as a low-priority task once a worker is free of the chains (at once after the first gait where
    the chains leave a worker idle, else when the first chain ends); its result is returned beside the report
    (None without it). A failure cancels what cannot come before it and raises as :func:`solve_library` does;
    leaving the call any other way (an interrupt) cancels every task."""
    from distributed import as_completed

    from hybridopt.solve.cluster import ProblemSpec, TaskFailedError, task_failure

    log = sys.stdout if log == "stdout" else log
    began = time.perf_counter()
    tasks = continuation_graph(speeds, config.solve.continuation)
    spec = ProblemSpec(config, ipopt)
    workers = sorted(client.scheduler_info()["workers"]) or [None]
    n_lanes = max((t.lane for t in tasks), default=0) + 1

    def worker_of(lane: int, strict: bool = False) -> dict[str, Any]:
        address = workers[lane % len(workers)]
        return {} if address is None else {"workers": [address], "allow_other_workers": not strict}

    relaxed = config.solve.cold_start.has_relaxed_stage
    futures: list[Future] = []
    try:
        stage = None
        if relaxed and start is None and speeds:  # beside lane 0's build: on a worker without a lane, if any
            stage_worker = n_lanes if len(workers) > n_lanes else min(1, n_lanes)
            stage = client.submit(
                _relaxed_stage, spec, speeds[0], pure=False, priority=PRIORITY_STAGE, **worker_of(stage_worker)
            )
            futures.append(stage)
        builds = [  # lane 0's is awaited (its sizes head the table); nothing waits on the others
            client.submit(_build, spec, pure=False, priority=PRIORITY_BUILD, **worker_of(lane, strict=lane > 0))
            for lane in range(min(n_lanes, len(workers)))
        ]
        futures += builds
        by_index: dict[int, Future] = {}
        for task in tasks:
            if task.parent is None:
                future = client.submit(
                    _first, spec, task.speed, start, stage, pure=False, priority=PRIORITY_FIRST, **worker_of(0)
                )
            else:
                future = client.submit(
                    _warm,
                    spec,
                    task.index,
                    task.speed,
                    by_index[task.parent],
                    pure=False,
                    priority=PRIORITY_WARM,
                    **worker_of(task.lane),
                )
            by_index[task.index] = future
        futures += by_index.values()
        side_future = None
        lane_left = {lane: sum(t.lane == lane for t in tasks) for lane in range(n_lanes)}

        def submit_side(*after: Future) -> None:
            nonlocal side_future
            if side is not None and side_future is None and by_index:
                side_future = client.submit(_side, side, *after, pure=False, priority=PRIORITY_SIDE)
                futures.append(side_future)

        if n_lanes < len(workers) and by_index:  # a worker has no lane: the side task runs there beside the chains
            submit_side(by_index[0])

        try:
            build_s, n_variables, n_constraints = builds[0].result() if builds else (0.0, 0, 0)
        except Exception as exc:  # the problem itself: IPOPT refusing an option, a model that does not build
            # CasADi's last line names the cause, after the source location that raised it
            reason = re.sub(r"^.*?\.[ch]pp:\d+: ", "", task_failure(exc).splitlines()[-1])
            raise TaskFailedError(f"{config.name}: building its NLP on a worker failed: {reason}") from exc
        report = ContinuationReport(build_time_s=build_s, n_variables=n_variables, n_constraints=n_constraints)
        _print_header(log, config.name, n_variables, n_constraints, build_s)
        table = ProgressTable(log)
        index_of = {future.key: index for index, future in by_index.items()}
        lane_of = {task.index: task.lane for task in tasks}
        chains_began = time.perf_counter()
        for future in as_completed(list(by_index.values())):
            try:
                step = None if future.cancelled() else future.result()
            except Exception as exc:
                speed = speeds[index_of[future.key]]
                raise TaskFailedError(f"gait at speed {speed} m/s: {task_failure(exc)}") from exc
            if step is None:  # cancelled, or its parent failed: the table holds that failure
                continue
            table.add(step)
            if index_of[future.key] == 0:
                chains_began = time.perf_counter()
            lane = lane_of[index_of[future.key]]
            lane_left[lane] -= 1
            if lane_left[lane] == 0:  # its worker is free
                submit_side()
            failed = table.first_failure()
            if failed is not None:
                client.cancel([f for i, f in by_index.items() if i > failed])
                if table.reported_below(failed):
                    break
        table.raise_first_failure()
        report.continuation_wall_s = time.perf_counter() - chains_began if speeds else 0.0
        side_result = side_future.result() if side_future is not None else None
        return _report(report, table, began, log, len(speeds)), side_result
    finally:
        client.cancel(futures)
