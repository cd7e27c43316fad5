"""Warm-started continuation over speed: one NLP build, each gait starts from its neighbour's solution.

The first speed is solved from the initial-guess builder; every next speed starts from the previous solution:
its primal point (the default: on the RABBIT library a plain primal warm start beat IPOPT's multiplier warm start),
or with ``warm_start: multipliers`` its multipliers too, IPOPT started warm (what the G1 library needs). The cost and
step length of the family are watched, because continuation can jump to another local optimum. With ``period:
constant`` every gait after the first keeps the first one's half-gait duration (speed then changes through the step
length alone, as the paper builds its library); with a number, every gait has that duration. A warm start that
fails is retried through speeds halfway to its neighbour (:data:`BRIDGE_DEPTH`) before a cold start. On more than
one core, a relaxed cold start runs its first stage in a worker process during the NLP build
(:data:`PARALLEL_COLD_START`), and with ``continuation: interleaved`` or ``split`` the gaits after it are walked as
two chains, the second in a worker where that pays (:data:`PARALLEL_CHAINS_MIN_SOLVE_S`): the same gaits either way.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TextIO

import numpy as np

from hybridopt.gaitlib import GaitData
from hybridopt.solve.forked import ForkedTask, Post, can_fork, usable_cores
from hybridopt.solve.initial_guess import fitted_to, initial_guess, relaxed_solution
from hybridopt.solve.nlp import NLPSolver, SolveError, SolveResult
from hybridopt.solve.solution import extract_gait
from hybridopt.transcription.multiple_shooting import GaitTranscription


@dataclass
class ContinuationReport:
    gaits: dict[str, GaitData] = field(default_factory=dict)
    build_time_s: float = 0.0
    solve_times_s: list[float] = field(default_factory=list)
    function_times_s: list[float] = field(default_factory=list)  # of each solve time, the function evaluations
    iterations: list[int] = field(default_factory=list)
    wall_time_s: float = 0.0
    # the first gait's initial guess: the wall time it added (a relaxed stage that ran in a worker during the NLP
    # build adds only what was left of it then) and, for a relaxed start, that stage's own build + solve
    cold_start_s: float = 0.0
    relaxed_stage_s: float = 0.0
    relaxed_build_s: float = 0.0  # of it, the relaxed NLP's build, and its IPOPT iterations
    relaxed_iterations: int = 0
    # the gaits after the first, from its end to the last one's: with two chains less than their solve times' sum
    continuation_wall_s: float = 0.0
    n_variables: int = 0
    n_constraints: int = 0


def gait_name(speed: float) -> str:
    return f"v{speed:.3f}".replace(".", "_")


HEADER = (
    f"{'speed':>7} {'status':<26} {'iter':>5} {'time [s]':>9} {'objective':>12} {'max viol':>9} "
    f"{'step [m]':>9} {'period [s]':>10}"
)


def _row(speed: float, result: SolveResult, gait: GaitData | None) -> str:
    step = f"{gait.step_length:9.4f}" if gait else f"{'-':>9}"
    period = f"{gait.step_duration:10.4f}" if gait else f"{'-':>10}"
    return (
        f"{speed:7.3f} {result.status:<26} {result.iterations:5d} {result.solve_time_s:9.3f} "
        f"{result.objective:12.5g} {result.max_violation:9.1e} {step} {period}"
    )


HOMOTOPY_STEPS = (0.0, 0.5, 1.0)
# A failed warm start is retried through the speed halfway to its neighbour, each half again halved if needed, up to
# this many halvings (0: none), before the neighbour's point alone and then a cold start: shorter continuation
# steps are far cheaper than a cold start
BRIDGE_DEPTH = 2
# A warm start that has not converged in this many iterations (the G1 library's take up to about 100) has lost its
# neighbour: the bridge through a nearer speed is cheaper than letting it run to the cold start's limit. The retry
# from the neighbour's point has the same cap (without it, one G1 retry ran for more than 30 minutes)
WARM_MAX_ITER = 250
# The full problem from a relaxed stage on a coarse mesh (``relaxed_intervals``) gets this many iterations, then the
# stage is solved again on the problem's own mesh. From the G1's coarse stages it took 59 to 213 (one mesh that the
# G1 problem does not use, 9 + 9 intervals, did not converge in 300); from its stage on its own mesh 93
COARSE_START_MAX_ITER = 250
# A relaxed cold start's first stage needs only the robot and the problem, not the full NLP: it runs in a forked
# worker while the parent builds the full NLP's derivatives. Both are single-threaded (G1: a 47 s build beside a 50 s
# relaxed stage), so on two cores the build drops out of the library's wall time; the worker computes what the
# parent would have, bit for bit. False: the relaxed stage runs in the parent, after the build.
PARALLEL_COLD_START = True
# After the first gait, an interleaved or split continuation walks two chains (:func:`_chains`); where solves take
# seconds and there are two cores, the second runs in a forked worker, else after the first in this process (the
# same gaits, bit for bit: cheaper solves are not worth a process)
PARALLEL_CHAINS_MIN_SOLVE_S = 1.0


def _parallel() -> bool:
    """A worker process pays: it can be forked and gets a core of its own."""
    return can_fork() and usable_cores() > 1


def _accumulate(first: SolveResult, second: SolveResult) -> SolveResult:
    second.solve_time_s += first.solve_time_s
    second.function_time_s += first.function_time_s
    second.iterations += first.iterations
    return second


def homotopy_solve(
    solver: NLPSolver,
    tr: GaitTranscription,
    x0: np.ndarray,
    speed: float,
    log: TextIO | None = None,
    bounds: dict[str, np.ndarray] | None = None,
) -> SolveResult:
    """Walk a start that misses the virtual constraints onto them: rows residual − (1 − θ)·r₀ with r₀ the start's
    residuals, θ = 0 → 1 (:data:`HOMOTOPY_STEPS`), each step warm-started with the last one's multipliers. One jump
    from a relaxed motion onto the curves can be a long way; the steps keep each solve near a solution. The start
    should satisfy everything else (a converged relaxed solve): from an infeasible one, θ = 0 is a cold solve of
    its own."""
    offsets = tr.homotopy_offsets(x0, speed)
    total: SolveResult | None = None
    x, lam_x, lam_g = x0, None, None
    for theta in HOMOTOPY_STEPS:
        result = solver.solve(
            x, tr.parameters(speed, theta, offsets), lam_x, lam_g, raise_on_failure=False, bounds=bounds
        )
        if log:
            print(
                f"  homotopy θ = {theta:.2f}: {result.status}, {result.iterations} iterations, "
                f"{result.solve_time_s:.1f} s",
                file=log,
                flush=True,
            )
        total = result if total is None else _accumulate(total, result)
        if not result.converged:
            return total
        x, lam_x, lam_g = result.x, result.lam_x, result.lam_g
    assert total is not None
    return total


def solve_library(
    tr: GaitTranscription,
    speeds: list[float],
    ipopt: dict | None = None,
    log: TextIO | str | None = "stdout",
    guess: Callable[[GaitTranscription, float], np.ndarray] = initial_guess,
    start: tuple[np.ndarray, str] | None = None,
) -> ContinuationReport:
    """Solve every speed in order; raise :class:`SolveError` (naming gait, groups and nodes) on the first failure.

    ``log`` receives the progress table: "stdout" (the default, looked up at call time), a stream, or None.
    ``start`` (a decision vector and where it came from, see :mod:`hybridopt.solve.seed`) replaces the cold start
    of the first speed; if IPOPT does not converge from it, the cold start follows. After the first speed an
    ``interleaved`` or ``split`` continuation walks two chains, on two cores where that pays
    (:data:`PARALLEL_CHAINS_MIN_SOLVE_S`)."""
    log = sys.stdout if log == "stdout" else log
    began = time.perf_counter()
    # the half-gait duration every solve is held to (None: free); a "constant" period is the first gait's
    period: float | None = tr.config.period if isinstance(tr.config.period, float) else None
    relaxed = tr.config.cold_start in ("relaxed", "homotopy") and guess is initial_guess
    # the first gait's relaxed stage does not need the full NLP: it runs in a worker while the NLP is built
    background = (
        ForkedTask(lambda _: relaxed_solution(tr, speeds[0], ipopt, period), "relaxed start")
        if relaxed and start is None and speeds and PARALLEL_COLD_START and _parallel()
        else None
    )
    try:  # until the first gait is solved: a worker whose start was not taken is stopped
        solver = NLPSolver(tr.nlp, ipopt)
        report = ContinuationReport(
            build_time_s=solver.build_time_s, n_variables=tr.nlp.n_variables, n_constraints=tr.nlp.n_constraints
        )
        if log:
            print(
                f"{tr.config.name}: {tr.nlp.n_variables} variables, {tr.nlp.n_constraints} constraints, "
                f"NLP build {solver.build_time_s:.2f} s",
                file=log,
            )
            print(HEADER, file=log)
        if relaxed:

            def guess(
                tr: GaitTranscription, speed: float, period: float | None, out: TextIO, coarse_mesh: bool = True
            ) -> np.ndarray:
                nonlocal background
                where = ""
                if background is not None and speed == speeds[0] and coarse_mesh:
                    stage, background, where = background.result(), None, ", in a worker beside the NLP build"
                else:
                    stage = relaxed_solution(tr, speed, ipopt, period, coarse_mesh)
                if not report.relaxed_stage_s:  # the first gait's
                    report.relaxed_stage_s, report.relaxed_build_s = stage.seconds, stage.build_s
                    report.relaxed_iterations = stage.iterations
                print(stage.summary + where, file=out)
                return fitted_to(tr, stage.x)

        else:
            plain_guess = guess

            def guess(
                tr: GaitTranscription, speed: float, period: float | None, out: TextIO, coarse_mesh: bool = True
            ) -> np.ndarray:
                return plain_guess(tr, speed)

        stepper = _Stepper(tr, solver, guess, period, tr.config.warm_start == "multipliers", relaxed)
        table = _Table(log)
        first = stepper.first(speeds[0], start, log) if speeds else None
    finally:
        if background is not None:
            background.cancel()
    if first is not None:
        report.cold_start_s = first.cold_start_s
        table.add(first)
        table.raise_first_failure()
        if tr.config.period == "constant" and stepper.period is None:
            stepper.period = first.gait.step_duration  # every later gait keeps it: speed changes through step length
        rest = list(enumerate(speeds))[1:]
        chains_began = time.perf_counter()
        if tr.config.continuation == "sequential" or len(rest) < 2:
            stepper.chain(first, rest, table.add)
        else:  # the problem's two chains, whatever the machine: where they run changes the wall time, not the gaits
            fork = first.result.solve_time_s >= PARALLEL_CHAINS_MIN_SOLVE_S and _parallel()
            _two_chains(stepper, first, *_chains(tr.config.continuation, rest), table, fork)
        table.raise_first_failure()
        report.continuation_wall_s = time.perf_counter() - chains_began
    for step in table.steps():
        report.gaits[gait_name(step.speed)] = step.gait
        report.solve_times_s.append(step.result.solve_time_s)
        report.function_times_s.append(step.result.function_time_s)
        report.iterations.append(step.result.iterations)
    report.wall_time_s = time.perf_counter() - began
    if log and speeds:
        times = np.array(report.solve_times_s)
        print(
            f"{len(speeds)} gaits: solve mean {times.mean():.3f} s, max {times.max():.3f} s, total "
            f"{times.sum():.2f} s; wall time with build {report.wall_time_s:.2f} s",
            file=log,
        )
    return report


@dataclass
class GaitStep:
    """One speed of the continuation: its solve, its gait (None if it failed) and the progress lines it wrote."""

    index: int
    speed: float
    result: SolveResult
    gait: GaitData | None
    lines: list[str]
    cold_start_s: float = 0.0


@dataclass
class _Stepper:
    """How one speed is reached: the first from the stored start or the cold start, every other from a
    neighbour's solution, with the bridges and retries of :func:`solve_library`."""

    tr: GaitTranscription
    solver: NLPSolver
    # (tr, speed, period, log, coarse_mesh=True) -> x0; coarse_mesh=False asks for the relaxed stage on the
    # problem's own mesh
    guess: Callable[..., np.ndarray]
    period: float | None
    multipliers: bool
    fitted_start: bool = False  # the guess is the relaxed stage's solution with curves fitted to it

    def first(self, speed: float, start: tuple[np.ndarray, str] | None, log: TextIO | None) -> GaitStep:
        """The first speed, its progress lines written to ``log`` as they come (it runs in this process)."""
        out = _LiveLines(log)
        bounds = self.tr.bounds(self.solver.bounds, self.period)
        seeded = None
        if start is not None:
            seeded = self.solver.solve(
                start[0], self.tr.parameters(speed), raise_on_failure=False, bounds=bounds, seed=True
            )
            print(f"  started from {start[1]}: {seeded.status}, {seeded.iterations} iterations", file=out)
        cold_start_s = 0.0
        if seeded is not None and seeded.converged:
            result = seeded
        else:
            began = time.perf_counter()
            result = self.cold(speed, bounds, out)
            cold_start_s = time.perf_counter() - began - result.solve_time_s
            if seeded is not None:
                result = _accumulate(seeded, result)
        return self._step(0, speed, result, out, cold_start_s)

    def chain(self, start: GaitStep, steps: list[tuple[int, float]], post: Callable[[GaitStep], None]) -> None:
        """Each of ``steps`` (index, speed) from the one before it, the first from ``start``; stops at a failure."""
        previous = start
        for index, speed in steps:
            out = io.StringIO()
            bounds = self.tr.bounds(self.solver.bounds, self.period)
            result = self.reach(previous.result, previous.speed, speed, bounds, BRIDGE_DEPTH, out)
            if not result.converged and self.multipliers:  # the neighbour's multipliers misled IPOPT: its point
                result = _accumulate(result, self.warm(previous.result, speed, bounds, multipliers=False))
            if not result.converged:  # retry from the independent initial guess before giving up
                result = _accumulate(result, self.cold(speed, bounds, out))
            step = self._step(index, speed, result, out)
            post(step)
            if step.gait is None:
                return
            previous = step

    def cold(self, speed: float, bounds: dict[str, np.ndarray], out: TextIO) -> SolveResult:
        coarse = self.fitted_start and bool(self.tr.config.relaxed_intervals)
        x0 = self.guess(self.tr, speed, self.period, out)
        if self.tr.config.cold_start == "homotopy":
            return homotopy_solve(self.solver, self.tr, x0, speed, out, bounds)
        result = self.solver.solve(
            x0,
            self.tr.parameters(speed),
            raise_on_failure=False,
            bounds=bounds,
            fitted=self.fitted_start,
            max_iter=COARSE_START_MAX_ITER if coarse else None,
        )
        if result.converged or not coarse:
            return result
        print(f"  from the coarse relaxed stage: {result.status}; the stage again on the problem's mesh", file=out)
        x0 = self.guess(self.tr, speed, self.period, out, coarse_mesh=False)
        retry = self.solver.solve(x0, self.tr.parameters(speed), raise_on_failure=False, bounds=bounds, fitted=True)
        return _accumulate(result, retry)

    def warm(
        self, start: SolveResult, speed: float, bounds: dict[str, np.ndarray], multipliers: bool = True
    ) -> SolveResult:
        """From a neighbour's solution (its multipliers too if the problem asks and ``multipliers``), capped at
        :data:`WARM_MAX_ITER`."""
        lam_x, lam_g = (start.lam_x, start.lam_g) if self.multipliers and multipliers else (None, None)
        return self.solver.solve(
            start.x,
            self.tr.parameters(speed),
            lam_x,
            lam_g,
            raise_on_failure=False,
            bounds=bounds,
            max_iter=WARM_MAX_ITER,
        )

    def reach(
        self, start: SolveResult, start_speed: float, speed: float, bounds: dict, depth: int, out: TextIO
    ) -> SolveResult:
        """Warm-start ``speed`` from the solution at ``start_speed``; if that fails, the step was too long: reach
        the speed halfway first (not stored) and go on from it, each half again halved, ``depth`` times at most."""
        result = self.warm(start, speed, bounds)
        if result.converged or depth == 0:
            return result
        middle = 0.5 * (start_speed + speed)
        halfway = self.reach(start, start_speed, middle, bounds, depth - 1, out)
        print(f"  bridge through {middle:.4f} m/s: {'converged' if halfway.converged else halfway.status}", file=out)
        halfway = _accumulate(result, halfway)
        if not halfway.converged:
            return halfway
        return _accumulate(halfway, self.reach(halfway, middle, speed, bounds, depth - 1, out))

    def _step(self, index: int, speed: float, result: SolveResult, out: io.StringIO, cold_start_s: float = 0.0):
        gait = extract_gait(self.tr, result, speed) if result.converged else None
        lines = [*out.getvalue().splitlines(), _row(speed, result, gait)]
        return GaitStep(index, speed, result, gait, lines, cold_start_s)


class _LiveLines(io.StringIO):
    """Progress lines of a step run in this process: written to the log at once, not kept for the table."""

    def __init__(self, log: TextIO | None):
        super().__init__()
        self.log = log

    def write(self, text: str) -> int:
        if self.log:
            self.log.write(text)
            self.log.flush()
        return len(text)


class _Table:
    """The progress table in speed order, whichever chain finishes a speed first, and the steps behind it."""

    def __init__(self, log: TextIO | None):
        self.log = log
        self._lines: dict[int, list[str]] = {}
        self._failed: set[int] = set()
        self._steps: dict[int, GaitStep] = {}
        self._printed = 0

    def add(self, step: GaitStep) -> None:
        """A finished step of this process's chain (or the worker's, once it has returned them)."""
        self._steps[step.index] = step
        self.progress(step.index, step.lines, step.gait is None)

    def progress(self, index: int, lines: list[str], failed: bool) -> None:
        """What a step printed and whether it failed: all the worker sends while it runs (small messages, so
        that it never waits for this process to read them)."""
        self._lines.setdefault(index, lines)
        if failed:
            self._failed.add(index)
        while self._printed in self._lines:
            if self.log:
                print("\n".join(self._lines[self._printed]), file=self.log, flush=True)
            self._printed += 1

    def first_failure(self) -> int | None:
        return min(self._failed) if self._failed else None

    def reported_below(self, index: int) -> bool:
        """Every speed before ``index`` has reported: no earlier failure can come."""
        return self._printed >= index

    def raise_first_failure(self) -> None:
        failed = self.first_failure()
        if failed is None:
            return
        result = self._steps[failed].result
        raise SolveError(
            f"gait at speed {self._steps[failed].speed} m/s did not converge: IPOPT {result.status} after "
            f"{result.iterations} iterations; most violated:\n{result.diagnostic()}",
            result,
        )

    def steps(self) -> list[GaitStep]:
        return [self._steps[i] for i in sorted(self._steps)]


class _StopChainError(Exception):
    """A speed failed in one of the two chains: this process's chain stops."""


def _chains(kind: str, rest: list[tuple[int, float]]) -> tuple[list[tuple[int, float]], list[tuple[int, float]]]:
    """The speeds after the first as two chains, each walked from the first gait: (the one this process walks,
    the one a worker walks where that pays, see :func:`solve_library`).

    interleaved: every other speed in the second chain; each chain steps twice as far as the library. split: two
    contiguous halves, the slower (the shorter, when the count is odd: its first step is a long one) second,
    reaching its first speed in one warm step from the first gait and walking on at the library's steps. On the
    G1 running family that long step costs a few ordinary ones: 3.0 -> 2.0 m/s took 63 iterations, 3.0 -> 1.5 m/s
    75, each to the optimum the 0.1 m/s chain reached (objectives 455.0306 against 455.0305 and 314.6757 against
    314.6757)."""
    if kind == "interleaved":
        return rest[1::2], rest[0::2]
    half = (len(rest) + 1) // 2
    return rest[:half], rest[half:]


def _two_chains(
    stepper: _Stepper,
    first: GaitStep,
    here: list[tuple[int, float]],
    there: list[tuple[int, float]],
    table: _Table,
    fork: bool = True,
) -> None:
    """The steps ``here`` in this process, ``there`` in a forked worker (with ``fork``; else in this process once
    ``here`` is done), each chain from the first gait; forked, the two run on two cores. The worker posts only
    each step's progress lines as it goes and returns its steps (solutions, gaits) at the end. On the G1 running
    library two interleaved chains land on the family of one chain: the same branch change near 1.7 m/s,
    objectives equal to the printed digits except at 1.6 m/s (279.66 against 279.62). A failure is reported for
    the first failed speed in speed order, whichever chain it was in and whenever it was seen; a chain that can
    no longer come before it is not walked."""

    def worker_chain(post: Post) -> list[GaitStep]:
        steps: list[GaitStep] = []

        def keep(step: GaitStep) -> None:
            steps.append(step)
            post((step.index, step.lines, step.gait is None))

        stepper.chain(first, there, keep)
        return steps

    worker = ForkedTask(worker_chain, "continuation chain", fork=fork)
    worker_indices = {i for i, _ in there}
    following = {index: later for (index, _), (later, _) in itertools.pairwise(here)}  # this chain's next speed

    def add(step: GaitStep) -> None:
        table.add(step)
        for message in worker.poll():
            table.progress(*message)
        failed = table.first_failure()
        if failed is not None and failed < following.get(step.index, -1):  # none of this chain's later speeds
            raise _StopChainError  # comes before it

    try:
        with contextlib.suppress(_StopChainError):
            stepper.chain(first, here, add)
        # wait for the worker: to its end, or until no speed before the first failure can still fail
        while not worker.finished:
            failed = table.first_failure()
            if failed is not None and table.reported_below(failed):
                break
            for message in worker.poll(wait=True):
                table.progress(*message)
        failed = table.first_failure()
        if failed is None or failed in worker_indices:  # the worker has finished, or stopped at its failure
            for step in worker.result():
                table.add(step)
        table.raise_first_failure()
    finally:
        worker.cancel()
