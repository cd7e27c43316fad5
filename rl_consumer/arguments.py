"""What train.py and play.py check in their arguments before anything is built, said in our own words.

Without these checks a bad argument surfaces deep inside a library (a RABBIT library as MuJoCo's "mass and inertia"
error, zero environments as "nsim must be positive"), or passes vacuously: no iterations write no checkpoint, a
zero-length evaluation reports nothing, a speed outside the library tracks a gait that is not there.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NoReturn

from hybridopt.gaitlib import GaitLibrary, GaitLibraryError

# the robot this trainer's task, PD layer and observation layout are written for (rl_consumer/g1.py)
TRAINED_ROBOT = "g1"


Rule = tuple[Callable[[float], bool], str]  # (what a value must satisfy, how that reads)
_AT_LEAST_1: Rule = (lambda v: v >= 1, "at least 1")


def _check_numbers(args: argparse.Namespace, rules: dict[str, Rule]) -> str | None:
    """The first of ``args``'s numbers (lists: each of them) that breaks its rule, said; None if none does."""
    for name, (ok, what) in rules.items():
        values = getattr(args, name, None)
        for value in values if isinstance(values, list | tuple) else [values]:
            if value is not None and not (math.isfinite(value) and ok(value)):
                return f"argument --{name.replace('_', '-')}: expected {what}, got {value}"
    return None


# zero environments, iterations or steps would build nothing or train nothing, and say nothing about it
TRAIN_RULES: dict[str, Rule] = {
    "num_envs": _AT_LEAST_1,
    "iterations": _AT_LEAST_1,
    "steps_per_env": _AT_LEAST_1,
    "save_interval": _AT_LEAST_1,
    "threads": (lambda v: v >= 0, "0 (one per core) or more"),
    "hidden_dims": (lambda v: v >= 1, "layer widths of at least 1"),
}
# a zero-length evaluation reports a table of nothing
PLAY_RULES: dict[str, Rule] = {
    "duration": (lambda v: v > 0, "a duration > 0 s"),
    "envs_per_speed": _AT_LEAST_1,
    "push": (lambda v: v >= 0, "0 (no pushes) or more m/s"),
    "speeds": (lambda v: v > 0, "speeds > 0 m/s"),
    "seconds": (lambda v: v > 0, "a duration > 0 s"),
    "episodes_per_speed": _AT_LEAST_1,
}


def check_train_arguments(args: argparse.Namespace) -> None:
    """train.py's counts, then its library (a readable G1 library), before minutes of building; exit 2 with one
    line otherwise."""
    wrong = _check_numbers(args, TRAIN_RULES)
    if wrong is not None:
        fail("train.py", wrong)
    try:
        check_library(args.library)
    except (GaitLibraryError, ValueError) as e:
        fail("train.py", str(e))


def check_play_arguments(args: argparse.Namespace) -> None:
    """play.py's durations, counts and speeds (the library's range is checked once it is known); exit 2 with one
    line otherwise."""
    wrong = _check_numbers(args, PLAY_RULES)
    if wrong is not None:
        fail("play.py", wrong)


def check_library(path: str | Path) -> GaitLibrary:
    """The gait library at ``path`` if this trainer can use it: a readable library (GaitLibraryError names what is
    wrong) solved for the G1 (ValueError otherwise)."""
    library = GaitLibrary.open(path)
    robot = library.header.robot
    if robot != TRAINED_ROBOT:
        raise ValueError(f"{path} is a gait library for robot {robot!r}; this trainer needs {TRAINED_ROBOT!r}")
    return library


def check_speeds(library: GaitLibrary, speeds: Sequence[float]) -> None:
    """Every commanded speed within the library's range: outside it there is no gait to track."""
    lo, hi = float(library.speeds[0]), float(library.speeds[-1])
    outside = [s for s in speeds if not lo <= s <= hi]
    if outside:
        raise ValueError(f"speed {outside[0]} m/s is outside the library's range [{lo:g}, {hi:g}] m/s ({library.path})")


def fail(prog: str, message: str, code: int = 2) -> NoReturn:
    """Exit ``code`` (2: bad input, argparse's convention; 130: interrupted) with one line naming the program and
    the problem."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    raise SystemExit(code)
