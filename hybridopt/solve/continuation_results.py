"""What a continuation over speed yields: each speed's step (its solve, its gait, its progress lines), the report of
a whole library's solve, and the name each gait gets in the library.

A step is what travels between processes, so it holds only plain data: the decision vector and multipliers inside
its solve result, and the gait.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hybridopt.gaitlib import GaitData
from hybridopt.solve.nlp import SolveResult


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
