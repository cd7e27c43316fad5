"""A sweep's grid and its continuation graph: which grid point warm-starts from which.

A sweep varies the speed and any other key of the problem file (``period``, ``domains.0.duration.1``, ...) over a
grid, one axis per key. Each point is a gait; a point with no parent is a seed, solved from the cold start, and
every other point warm-starts from a neighbour one grid step closer to its nearest seed. Among those neighbours
the parent is the one across the *last* axis that still differs from the seed's: the seeds' points along the first
axis form a spine, and every other axis branches off it. With speed as the first axis, each step period (say) is
reached from the same speed's neighbouring period, so every warm step changes one parameter by one step.

Seeds spread along the first axis (``chains``) cut the graph's depth, its critical path, by as much: k seeds on a
1-D sweep are k chains walked outward from each seed, at once. The graph is plain data; where its tasks run is
:mod:`hybridopt.solve.sweep`'s business.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from hybridopt.errors import HybridoptError
from hybridopt.speeds import speeds_problem

Point = tuple[int, ...]  # a grid point's index along every axis

SPEED = "speed"
# an axis never has more values than this: a typo such as 0.1:100:0.1 fails before anything is built
MAX_AXIS_VALUES = 1000


class GridError(HybridoptError, ValueError):
    """A grid axis or a seed that cannot be used, named by the text it was given."""


@dataclass(frozen=True)
class Axis:
    """One swept key and its values: ``speed``, or a dotted path into the problem file (list items by index)."""

    key: str
    values: tuple[float, ...]

    def label(self, value: float) -> str:
        return f"{self.key}={value:g}"


def parse_axis(text: str) -> Axis:
    """``KEY=START:STOP:STEP`` (both ends included) or ``KEY=V1,V2,...``."""
    key, sep, spec = text.partition("=")
    key = key.strip()
    if not sep or not key or not spec.strip():
        raise GridError(f"--grid {text!r}: expected KEY=START:STOP:STEP or KEY=V1,V2,...")
    try:
        numbers = [float(p) for p in spec.split(":" if ":" in spec else ",")]
    except ValueError:
        raise GridError(f"--grid {text!r}: the values are not numbers (KEY=START:STOP:STEP or KEY=V1,V2,...)") from None
    if ":" in spec:
        if len(numbers) != 3:
            raise GridError(f"--grid {text!r}: expected KEY=START:STOP:STEP or KEY=V1,V2,...")
        start, stop, step = numbers
        if not all(math.isfinite(v) for v in numbers):
            raise GridError(f"--grid {text!r}: START, STOP and STEP must be finite")
        if step <= 0 or stop < start:
            raise GridError(f"--grid {text!r}: STEP must be positive and STOP at least START")
        count = math.floor((stop - start) / step + 1e-9) + 1
        if count > MAX_AXIS_VALUES:
            raise GridError(f"--grid {text!r}: {count} values, more than {MAX_AXIS_VALUES}")
        values = tuple(round(start + k * step, 12) for k in range(count))
    else:
        values = tuple(numbers)
    if len(set(values)) != len(values):
        raise GridError(f"--grid {text!r}: a value is repeated")
    if not all(math.isfinite(v) for v in values):
        raise GridError(f"--grid {text!r}: the values must be finite")
    return Axis(key, values)


def check_axes(axes: list[Axis]) -> None:
    keys = [a.key for a in axes]
    repeated = sorted({k for k in keys if keys.count(k) > 1})
    if repeated:
        raise GridError(f"--grid: {', '.join(repeated)} given twice")
    listed = [k for k in keys if k == "speeds" or k.startswith("speeds.")]
    if listed:  # the problem file's speeds list is what the speed axis replaces: sweeping it would change nothing
        raise GridError(f"--grid {listed[0]}: the sweep's speeds are its speed axis (--grid speed=...), not the list")
    if SPEED not in keys:
        raise GridError("--grid: a sweep needs a speed axis (e.g. --grid speed=0.15:1.05:0.1)")
    speeds = next(a for a in axes if a.key == SPEED).values
    wrong = speeds_problem(list(speeds))  # as --speeds: no negative or zero speed, none that name one gait twice
    if wrong is not None:
        raise GridError(f"--grid speed: {wrong}")


def parse_seed(text: str, axes: list[Axis]) -> Point:
    """``KEY=VALUE,KEY=VALUE``: the grid point nearest those values (an axis not named: its first value)."""
    wanted: dict[str, float] = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        if key.strip() in wanted:
            raise GridError(f"--seed {text!r}: {key.strip()} is given twice")
        try:
            wanted[key.strip()] = float(value)
        except ValueError:
            raise GridError(f"--seed {text!r}: expected KEY=VALUE[,KEY=VALUE...]") from None
        if not sep:
            raise GridError(f"--seed {text!r}: expected KEY=VALUE[,KEY=VALUE...]")
    unknown = sorted(set(wanted) - {a.key for a in axes})
    if unknown:
        raise GridError(f"--seed {text!r}: {', '.join(unknown)} is not an axis of the grid")
    return tuple(int(np.argmin(np.abs(np.array(a.values) - wanted[a.key]))) if a.key in wanted else 0 for a in axes)


def spread_seeds(shape: Point, chains: int, along: int = 0) -> list[Point]:
    """``chains`` seeds at the middles of equal segments of axis ``along``, at the middle of every other axis."""
    if chains < 1:
        raise GridError(f"--chains {chains}: at least one")
    chains = min(chains, shape[along])
    bounds = np.linspace(0, shape[along], chains + 1)
    middle = [(n - 1) // 2 for n in shape]
    return [(*middle[:along], int((lo + hi - 1) // 2), *middle[along + 1 :]) for lo, hi in itertools.pairwise(bounds)]


def speed_last(axes: list[Axis]) -> list[int]:
    """The order a sweep walks its axes in: the others, then speed. The spine then crosses the other axes at the
    seed's speed, and each of their values is a speed chain of its own: one problem per chain, which the worker
    that runs it builds once."""
    return [k for k, a in enumerate(axes) if a.key != SPEED] + [k for k, a in enumerate(axes) if a.key == SPEED]


@dataclass(frozen=True)
class GridTask:
    """One point of the graph: the point it warm-starts from (None: a seed) and its depth (warm steps from its
    seed)."""

    point: Point
    parent: Point | None
    depth: int


def _distance(a: Point, b: Point) -> int:
    return sum(abs(i - j) for i, j in zip(a, b, strict=True))


def _parent(point: Point, seed: Point) -> Point:
    """One grid step from ``point`` toward ``seed``, across the last axis on which they differ."""
    axis = max(k for k in range(len(point)) if point[k] != seed[k])
    step = 1 if seed[axis] > point[axis] else -1
    return (*point[:axis], point[axis] + step, *point[axis + 1 :])


def grid_graph(shape: Point, seeds: list[Point]) -> list[GridTask]:
    """Every point of a grid of ``shape`` as a task, parents before children (by depth, then point)."""
    if not seeds:
        raise GridError("a sweep needs at least one seed")
    for seed in seeds:
        if len(seed) != len(shape) or not all(0 <= i < n for i, n in zip(seed, shape, strict=True)):
            raise GridError(f"seed {seed} is outside the grid {shape}")
    seeds = list(dict.fromkeys(seeds))
    parents: dict[Point, Point | None] = {}
    depth: dict[Point, int] = {}
    for point in np.ndindex(*shape):
        seed = min(seeds, key=lambda s: _distance(point, s))  # the first of equally near seeds
        depth[point] = _distance(point, seed)
        parents[point] = None if depth[point] == 0 else _parent(point, seed)
    return [GridTask(point, parents[point], depth[point]) for point in sorted(parents, key=lambda p: (depth[p], p))]


def critical_path(tasks: list[GridTask]) -> int:
    """The most solves one after the other: the deepest task's depth, plus its seed."""
    return max((t.depth for t in tasks), default=-1) + 1
