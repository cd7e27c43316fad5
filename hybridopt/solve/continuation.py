"""Warm-started continuation over speed: one NLP build, each gait starts from its neighbour's solution.

The first speed is solved from the initial-guess builder; every next speed starts from the previous solution:
its primal point (the default: on the RABBIT library a plain primal warm start beat IPOPT's multiplier warm start),
or with ``warm_start: multipliers`` its multipliers too, IPOPT started warm (what the G1 library needs). The cost and
step length of the family are watched, because continuation can jump to another local optimum. With ``period:
constant`` every gait after the first keeps the first one's half-gait duration (speed then changes through the step
length alone, as the paper builds its library); with a number, every gait has that duration. A warm start that
fails is retried through speeds halfway to its neighbour (:data:`BRIDGE_DEPTH`) before a cold start. A relaxed
cold start runs its first stage in a worker process during the NLP build (:data:`PARALLEL_COLD_START`).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TextIO

import numpy as np

from hybridopt.gaitlib import GaitData
from hybridopt.solve.forked import ForkedTask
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
# A warm start that has not converged in this many iterations (the G1 library's take up to 124) has lost its
# neighbour: the bridge through a nearer speed is cheaper than letting it run to the cold start's limit
WARM_MAX_ITER = 250
# A relaxed cold start's first stage needs only the robot and the problem, not the full NLP: it runs in a forked
# worker while the parent builds the full NLP's derivatives. Both are single-threaded (G1: a 45 s build beside a 90 s
# relaxed stage), so on two cores the build drops out of the library's wall time; the worker computes what the
# parent would have, bit for bit. False: the relaxed stage runs in the parent, after the build.
PARALLEL_COLD_START = True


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
    of the first speed; if IPOPT does not converge from it, the cold start follows.
    """
    log = sys.stdout if log == "stdout" else log
    began = time.perf_counter()
    # the half-gait duration every solve is held to (None: free); a "constant" period is the first gait's
    period: float | None = tr.config.period if isinstance(tr.config.period, float) else None
    relaxed = tr.config.cold_start in ("relaxed", "homotopy") and guess is initial_guess
    # the first gait's relaxed stage does not need the full NLP: it runs in a worker while the NLP is built
    background = (
        ForkedTask(lambda: relaxed_solution(tr, speeds[0], ipopt, period), "relaxed start")
        if relaxed and start is None and speeds and PARALLEL_COLD_START
        else None
    )
    try:
        solver = NLPSolver(tr.nlp, ipopt)
    except BaseException:
        if background is not None:
            background.cancel()
        raise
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

        def guess(tr: GaitTranscription, speed: float) -> np.ndarray:
            nonlocal background
            where = ""
            if background is not None and speed == speeds[0]:
                stage, background, where = background.result(), None, ", in a worker beside the NLP build"
            else:
                stage = relaxed_solution(tr, speed, ipopt, period)
            report.relaxed_stage_s = stage.seconds
            if log:
                print(stage.summary + where, file=log, flush=True)
            return fitted_to(tr, stage.x)

    def cold(speed: float, bounds: dict[str, np.ndarray]) -> SolveResult:
        x0 = guess(tr, speed)
        if tr.config.cold_start == "homotopy":
            return homotopy_solve(solver, tr, x0, speed, log, bounds)
        return solver.solve(x0, tr.parameters(speed), raise_on_failure=False, bounds=bounds)

    multipliers = tr.config.warm_start == "multipliers"

    def warm(start: SolveResult, speed: float, bounds: dict[str, np.ndarray]) -> SolveResult:
        lam_x, lam_g = (start.lam_x, start.lam_g) if multipliers else (None, None)
        return solver.solve(
            start.x, tr.parameters(speed), lam_x, lam_g, raise_on_failure=False, bounds=bounds, max_iter=WARM_MAX_ITER
        )

    def reach(start: SolveResult, start_speed: float, speed: float, bounds: dict, depth: int) -> SolveResult:
        """Warm-start ``speed`` from the solution at ``start_speed``; if that fails, the step was too long: reach
        the speed halfway first (not stored) and go on from it, each half again halved, ``depth`` times at most."""
        result = warm(start, speed, bounds)
        if result.converged or depth == 0:
            return result
        middle = 0.5 * (start_speed + speed)
        halfway = reach(start, start_speed, middle, bounds, depth - 1)
        if log:
            state = "converged" if halfway.converged else halfway.status
            print(f"  bridge through {middle:.4f} m/s: {state}", file=log, flush=True)
        halfway = _accumulate(result, halfway)
        if not halfway.converged:
            return halfway
        return _accumulate(halfway, reach(halfway, middle, speed, bounds, depth - 1))

    previous: SolveResult | None = None
    previous_speed = 0.0
    for speed in speeds:
        p = tr.parameters(speed)
        bounds = tr.bounds(solver.bounds, period)
        if previous is None:
            seeded = None
            if start is not None:
                seeded = solver.solve(start[0], p, raise_on_failure=False, bounds=bounds, seed=True)
                if log:
                    state = f"{seeded.status}, {seeded.iterations} iterations"
                    print(f"  started from {start[1]}: {state}", file=log, flush=True)
            if seeded is not None and seeded.converged:
                result = seeded
            else:
                guess_start = time.perf_counter()
                result = cold(speed, bounds)
                report.cold_start_s = time.perf_counter() - guess_start - result.solve_time_s
                if seeded is not None:
                    result = _accumulate(seeded, result)
        else:
            result = reach(previous, previous_speed, speed, bounds, BRIDGE_DEPTH)
            if not result.converged and multipliers:  # the neighbour's multipliers misled IPOPT: its point alone
                result = _accumulate(result, solver.solve(previous.x, p, raise_on_failure=False, bounds=bounds))
            if not result.converged:  # retry from the independent initial guess before giving up
                result = _accumulate(result, cold(speed, bounds))
        gait = extract_gait(tr, result, speed) if result.converged else None
        if log:
            print(_row(speed, result, gait), file=log, flush=True)
        if gait is None:
            raise SolveError(
                f"gait at speed {speed} m/s did not converge: IPOPT {result.status} after "
                f"{result.iterations} iterations; most violated:\n{result.diagnostic()}",
                result,
            )
        report.gaits[gait_name(speed)] = gait
        if tr.config.period == "constant" and period is None:
            period = gait.step_duration  # every later gait keeps it: speed changes through the step length
        report.solve_times_s.append(result.solve_time_s)
        report.function_times_s.append(result.function_time_s)
        report.iterations.append(result.iterations)
        previous, previous_speed = result, speed
    report.wall_time_s = time.perf_counter() - began
    if log:
        times = np.array(report.solve_times_s)
        print(
            f"{len(speeds)} gaits: solve mean {times.mean():.3f} s, max {times.max():.3f} s, total "
            f"{times.sum():.2f} s; wall time with build {report.wall_time_s:.2f} s",
            file=log,
        )
    return report
