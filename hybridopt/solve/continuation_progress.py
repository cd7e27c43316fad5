"""The continuation's progress table: one row per speed (status, iterations, time, objective, violation, step length
and period), printed in speed order whichever task finishes a speed first.
"""

from __future__ import annotations

from typing import TextIO

from hybridopt.gaitlib import GaitData
from hybridopt.solve.continuation_results import GaitStep
from hybridopt.solve.nlp import SolveError, SolveResult

HEADER = (
    f"{'speed':>7} {'status':<26} {'iter':>5} {'time [s]':>9} {'objective':>12} {'max viol':>9} "
    f"{'step [m]':>9} {'period [s]':>10}"
)


def progress_row(speed: float, result: SolveResult, gait: GaitData | None) -> str:
    """The table's row of one speed's solve (``-`` for the step length and period of a failed one)."""
    step = f"{gait.step_length:9.4f}" if gait else f"{'-':>9}"
    period = f"{gait.step_duration:10.4f}" if gait else f"{'-':>10}"
    return (
        f"{speed:7.3f} {result.status:<26} {result.iterations:5d} {result.solve_time_s:9.3f} "
        f"{result.objective:12.5g} {result.max_violation:9.1e} {step} {period}"
    )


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
