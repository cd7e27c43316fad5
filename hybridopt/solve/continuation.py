"""Warm-started continuation over speed, the numerics of one step: a cold (or relaxed, or stored) start of the first
gait, and each later gait from a neighbour's solution. Which neighbour, and where each step runs, is the
continuation graph's business (:mod:`hybridopt.solve.graph`); nothing here schedules.

The first speed is solved from the initial-guess builder; every next speed starts from a neighbour's solution:
its primal point (the default: on the RABBIT library a plain primal warm start beat IPOPT's multiplier warm start),
or with ``warm_start: multipliers`` its multipliers too, IPOPT started warm (what the G1 library needs). The cost and
step length of the family are watched, because continuation can jump to another local optimum. With ``period:
constant`` every gait after the first keeps the first one's half-gait duration (speed then changes through the step
length alone, as the paper builds its library); with a number, every gait has that duration. A warm start that
fails is retried through speeds halfway to its neighbour (:data:`BRIDGE_DEPTH`) before a cold start. A relaxed cold
start's first stage needs no full NLP (:meth:`ContinuationProblem.relaxed_stage`), so it can run elsewhere while
the NLP is built and be handed to :meth:`ContinuationProblem.first`.
"""

from __future__ import annotations

import io
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TextIO

import numpy as np

from hybridopt.gaitlib import GaitData
from hybridopt.problem import ColdStart, WarmStart
from hybridopt.solve.initial_guess import RelaxedStart, fitted_to, initial_guess, relaxed_solution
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
    # the gaits after the first, from its end to the last one's: with parallel chains less than their solve times' sum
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


class ContinuationProblem:
    """One process's built problem: the transcription, its NLP solver (built on first use: the expensive part) and
    the stepper that reaches a speed. A worker keeps one and solves every task it is given with it."""

    def __init__(
        self,
        tr: GaitTranscription,
        ipopt: dict | None = None,
        guess: Callable[[GaitTranscription, float], np.ndarray] = initial_guess,
    ):
        self.tr = tr
        self.ipopt = ipopt
        self.relaxed = tr.config.solve.cold_start.has_relaxed_stage and guess is initial_guess
        self._plain_guess = guess
        self._solver: NLPSolver | None = None
        self._stepper: _Stepper | None = None
        # the relaxed stage handed to :meth:`first`, taken for the first speed's guess on the coarse mesh
        self._given_stage: tuple[float, RelaxedStart] | None = None
        self._first_stage: RelaxedStart | None = None

    @property
    def initial_period(self) -> float | None:
        """The half-gait duration the first gait is held to (None: free)."""
        return self.tr.config.period if isinstance(self.tr.config.period, float) else None

    @property
    def solver(self) -> NLPSolver:
        if self._solver is None:
            self._solver = NLPSolver(self.tr.nlp, self.ipopt)
        return self._solver

    @property
    def built(self) -> bool:
        return self._solver is not None

    def relaxed_stage(self, speed: float) -> RelaxedStart:
        """The relaxed cold start's first stage at ``speed``: it needs the problem, not the full NLP."""
        return relaxed_solution(self.tr, speed, self.ipopt, self.initial_period)

    def _guess(
        self, tr: GaitTranscription, speed: float, period: float | None, out: TextIO, coarse_mesh: bool = True
    ) -> np.ndarray:
        if not self.relaxed:
            return self._plain_guess(tr, speed)
        where = ""
        given, self._given_stage = self._given_stage, None
        if given is not None and given[0] == speed and coarse_mesh:
            stage, where = given[1], ", in a worker beside the NLP build"
        else:
            stage = relaxed_solution(tr, speed, self.ipopt, period, coarse_mesh)
        if self._first_stage is None:
            self._first_stage = stage
        print(stage.summary + where, file=out)
        return fitted_to(tr, stage.x)

    @property
    def stepper(self) -> _Stepper:
        if self._stepper is None:
            multipliers = self.tr.config.solve.warm_start is WarmStart.MULTIPLIERS
            self._stepper = _Stepper(self.tr, self.solver, self._guess, None, multipliers, self.relaxed)
        return self._stepper

    def first(
        self,
        speed: float,
        start: tuple[np.ndarray, str] | None = None,
        stage: RelaxedStart | None = None,
        log: TextIO | None = None,
    ) -> GaitStep:
        """The first gait (index 0): from ``start`` (a stored gait) if it converges, else the cold start, whose
        relaxed stage is ``stage`` when one was solved elsewhere. Progress lines go to ``log`` as they come and
        are kept in the step too when ``log`` is None."""
        self._given_stage = (speed, stage) if stage is not None else None
        self._first_stage = None
        stepper = self.stepper
        stepper.period = self.initial_period
        step = stepper.first(speed, start, log)
        self._given_stage = None
        if self._first_stage is not None:
            step.relaxed_stage_s = self._first_stage.seconds
            step.relaxed_build_s = self._first_stage.build_s
            step.relaxed_iterations = self._first_stage.iterations
        # every later gait keeps a constant period: speed then changes through the step length
        if self.tr.config.period == "constant" and step.period is None and step.gait is not None:
            step.period = step.gait.step_duration
        return step

    def warm(self, index: int, speed: float, previous: GaitStep) -> GaitStep:
        """The gait at ``speed`` from the solution of ``previous``, its neighbour in the continuation graph."""
        stepper = self.stepper
        # a problem that fixes its period keeps its own (a sweep's neighbour may be of another period)
        stepper.period = self.initial_period if self.initial_period is not None else previous.period
        return stepper.step(index, speed, previous)


@dataclass
class GaitStep:
    """One speed of the continuation: its solve, its gait (None if it failed) and the progress lines it wrote;
    what travels between processes (decision vector and multipliers inside ``result``, and the gait)."""

    index: int
    speed: float
    result: SolveResult
    gait: GaitData | None
    lines: list[str]
    cold_start_s: float = 0.0
    period: float | None = None  # the half-gait duration its solve was held to, which warm steps from it keep
    # the first gait's relaxed stage: build + solve, of it the build, and its IPOPT iterations
    relaxed_stage_s: float = 0.0
    relaxed_build_s: float = 0.0
    relaxed_iterations: int = 0


@dataclass
class _Stepper:
    """How one speed is reached: the first from the stored start or the cold start, every other from a
    neighbour's solution, with the bridges and retries of :class:`ContinuationProblem`."""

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
        lines = [*out.getvalue().splitlines(), _row(speed, result, gait)]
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


class ProgressTable:
    """The progress table in speed order, whichever task finishes a speed first, and the steps behind it."""

    def __init__(self, log: TextIO | None):
        self.log = log
        self._lines: dict[int, list[str]] = {}
        self._failed: set[int] = set()
        self._steps: dict[int, GaitStep] = {}
        self._printed = 0

    def add(self, step: GaitStep) -> None:
        """A finished step, from wherever it ran."""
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
