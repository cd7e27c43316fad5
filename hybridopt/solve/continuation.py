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

How each speed is reached is :mod:`hybridopt.solve.continuation_stepper`'s, the steps and the report
:mod:`hybridopt.solve.continuation_results`' and the progress table :mod:`hybridopt.solve.continuation_progress`';
this module holds the built problem that drives them, and every name is importable from here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TextIO

import numpy as np

from hybridopt.problem import WarmStart
from hybridopt.solve.continuation_progress import HEADER, ProgressTable
from hybridopt.solve.continuation_results import ContinuationReport, GaitStep, gait_name
from hybridopt.solve.continuation_stepper import (
    BRIDGE_DEPTH,
    COARSE_START_MAX_ITER,
    HOMOTOPY_STEPS,
    WARM_MAX_ITER,
    Stepper,
    homotopy_solve,
)
from hybridopt.solve.initial_guess import RelaxedStart, fitted_to, initial_guess, relaxed_solution
from hybridopt.solve.nlp import NLPSolver
from hybridopt.transcription.multiple_shooting import GaitTranscription

__all__ = [
    "BRIDGE_DEPTH",
    "COARSE_START_MAX_ITER",
    "HEADER",
    "HOMOTOPY_STEPS",
    "WARM_MAX_ITER",
    "ContinuationProblem",
    "ContinuationReport",
    "GaitStep",
    "ProgressTable",
    "gait_name",
    "homotopy_solve",
]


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
        self._stepper: Stepper | None = None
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
    def stepper(self) -> Stepper:
        if self._stepper is None:
            multipliers = self.tr.config.solve.warm_start is WarmStart.MULTIPLIERS
            self._stepper = Stepper(self.tr, self.solver, self._guess, None, multipliers, self.relaxed)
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
