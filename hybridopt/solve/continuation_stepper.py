"""How one speed of the continuation is reached: the first from a stored gait or the cold start (plain, relaxed or
along a homotopy), every later one from a neighbour's solution, through bridges at halfway speeds, the neighbour's
point alone and finally a cold start.

The caps on each kind of solve are here, so that a gait whose neighbours lead nowhere fails fast into its cold start.
"""

from __future__ import annotations

import io
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TextIO

import numpy as np

from hybridopt.problem import ColdStart
from hybridopt.solve.continuation_progress import progress_row
from hybridopt.solve.continuation_results import GaitStep
from hybridopt.solve.nlp import NLPSolver, SolveResult
from hybridopt.solve.solution import extract_gait
from hybridopt.transcription.multiple_shooting import GaitTranscription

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


@dataclass
class Stepper:
    """How one speed is reached: the first from the stored start or the cold start, every other from a
    neighbour's solution, with the bridges and retries above (one per built problem, kept by
    :class:`hybridopt.solve.continuation.ContinuationProblem`)."""

    tr: GaitTranscription
    solver: NLPSolver
    # (tr, speed, period, log, coarse_mesh=True) -> x0; coarse_mesh=False asks for the relaxed stage on the
    # problem's own mesh
    guess: Callable[..., np.ndarray]
    period: float | None
    multipliers: bool
    fitted_start: bool = False  # the guess is the relaxed stage's solution with curves fitted to it

    def first(self, speed: float, start: tuple[np.ndarray, str] | None, log: TextIO | None) -> GaitStep:
        """The first speed, its progress lines written to ``log`` as they come (kept in the step without one)."""
        out = _LiveLines(log) if log else io.StringIO()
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

    def step(self, index: int, speed: float, previous: GaitStep) -> GaitStep:
        """The speed ``speed`` from ``previous``'s solution: warm, through bridges, from the neighbour's point
        alone, then from a cold start."""
        out = io.StringIO()
        bounds = self.tr.bounds(self.solver.bounds, self.period)
        result = self.reach(previous.result, previous.speed, speed, bounds, BRIDGE_DEPTH, out)
        if not result.converged and self.multipliers:  # the neighbour's multipliers misled IPOPT: its point
            result = _accumulate(result, self.warm(previous.result, speed, bounds, multipliers=False))
        if not result.converged:  # retry from the independent initial guess before giving up
            result = _accumulate(result, self.cold(speed, bounds, out))
        return self._step(index, speed, result, out)

    def cold(self, speed: float, bounds: dict[str, np.ndarray], out: TextIO) -> SolveResult:
        coarse = self.fitted_start and bool(self.tr.config.solve.relaxed_intervals)
        x0 = self.guess(self.tr, speed, self.period, out)
        if self.tr.config.solve.cold_start is ColdStart.HOMOTOPY:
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
        lines = [*out.getvalue().splitlines(), progress_row(speed, result, gait)]
        return GaitStep(index, speed, result, gait, lines, cold_start_s, self.period)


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
