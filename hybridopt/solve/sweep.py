"""A sweep over a grid of problem parameters, solved on the Dask engine and written as a folder of libraries.

``hybridopt sweep robots/rabbit/walk.yaml --grid speed=0.15:1.05:0.1 --grid period=0.35:0.55:0.05 -o DIR``
solves every grid point (the graph of :mod:`hybridopt.solve.grid`) and writes one gait library per value of the
axes other than speed (each an ordinary library of its own problem: the base file with those keys set, so that
``hybridopt verify`` and every reader take it as it is), and ``sweep.json``: the grid, and per point its file, gait,
status and the numbers a plot of the sweep wants (objective, step length, period, iterations, solve time).

Faults stay with their gait. A worker that dies mid-solve costs its task one retry on another worker (the
scheduler's ``allowed-failures``, which a local cluster sets to 1); a second death, an IPOPT failure or a failed
verification marks the gait failed with the reason, and the points that warm-start from it are not solved. The
folder is then written only with ``allow_partial`` (the failures listed in each library and in sweep.json);
otherwise nothing is written and :class:`SweepError` names every failed gait. The folder appears whole or not at
all: it is filled beside its destination and renamed into place, so a stopped sweep leaves nothing behind.

The variants' problems are :mod:`hybridopt.solve.sweep_problems`', the solve on the engine
:mod:`hybridopt.solve.sweep_run`'s, its records :mod:`hybridopt.solve.sweep_results`' and the folder
:mod:`hybridopt.solve.sweep_folder`'s; this module is the whole job, and every public name is importable from here.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TextIO

from hybridopt.solve.grid import SPEED, Axis, Point, check_axes
from hybridopt.solve.sweep_folder import SUMMARY, SweepError, check_output, library_file, load_sweep, write_sweep
from hybridopt.solve.sweep_problems import Variant, variant_problem
from hybridopt.solve.sweep_results import PointResult, SweepResult
from hybridopt.solve.sweep_run import _seed_task, run_sweep, variant_configs  # noqa: F401  (_seed_task: one seed's task, on its own)

__all__ = [
    "SUMMARY",
    "PointResult",
    "SweepError",
    "SweepResult",
    "Variant",
    "check_output",
    "library_file",
    "load_sweep",
    "run_sweep",
    "solve_sweep",
    "variant_problem",
    "write_sweep",
]


def solve_sweep(
    problem: str | Path,
    axes: list[Axis],
    out: str | Path,
    seeds: list[Point] | None = None,
    chains: int = 1,
    allow_partial: bool = False,
    scheduler: str | None = None,
    n_workers: int | None = None,
    log: TextIO | str | None = "stdout",
) -> SweepResult:
    """The `hybridopt sweep` job: check the output, solve the grid on the engine (a local cluster, or the one at
    ``scheduler``), write the folder. ``seeds`` (grid points) or else ``chains`` seeds spread along the speed axis
    (at the middle of the others)."""
    from hybridopt.solve.cluster import engine
    from hybridopt.solve.grid import spread_seeds

    out = Path(out)
    check_output(out)
    check_axes(axes)
    shape = tuple(len(a.values) for a in axes)
    seeds = list(seeds) if seeds else spread_seeds(shape, chains, along=[a.key for a in axes].index(SPEED))
    configs = variant_configs(problem, axes)  # a missing file or a bad key: said before a cluster is started or reached
    with engine(scheduler, n_workers) as client:
        result = run_sweep(client, problem, axes, seeds, log, configs)
    write_sweep(result, out, allow_partial)
    log = sys.stdout if log == "stdout" else log
    if log:
        solved = len(result.points) - len(result.failed())
        print(
            f"wrote {out} ({solved} gaits in {len({p['file'] for p in load_sweep(out)['points'] if p['file']})} "
            f"libraries, {SUMMARY})",
            file=log,
        )
    return result
