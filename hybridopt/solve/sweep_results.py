"""What a sweep found: per grid point its gait or the reason it failed, and the grid they belong to.

Solving fills these records (:mod:`hybridopt.solve.sweep_run`) and writing the folder reads them
(:mod:`hybridopt.solve.sweep_folder`), so the two meet here and nowhere else.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hybridopt.gaitlib import GaitData
from hybridopt.problem import ProblemConfig
from hybridopt.solve.grid import SPEED, Axis, Point
from hybridopt.solve.sweep_problems import Variant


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
    """The whole grid: its axes (speed last, as solved), its seeds, each variant's problem and every point's result."""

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
