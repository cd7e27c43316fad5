"""Gait-library solve times: RABBIT beside the published numbers for the same benchmark, and the G1 running library.

The RABBIT 10-gait walking library (0.15–1.05 m/s, 25 intervals, 4 Bézier outputs, ∫τ² cost) is the classic
comparison: FROST 6.9 s, a CasADi formulation of FROST 2.2 s, TROPIC 1.5 s average per gait (IROS 2020, i7-3770,
IPOPT + ma57). Here: IPOPT + MUMPS, one NLP build for the whole library (speed is an NLP parameter), each gait
warm-started from the previous one. The whole library is solved ``--repeat`` times and the median run is shown.

The G1 running library (20 gaits, 3.0 → 1.1 m/s, 27 outputs) is solved once (minutes): its cold start at the fastest
speed (the relaxed problem's build and solve, on the coarser mesh the problem file asks for, then the full problem; the
target is read both as the two solves' seconds and as the wall time the cold start adds to the build), the warm-started
gaits, and the whole library with its build, against the issue's targets on a 2-core machine; with ``--g1-start-from``
also the re-solve that starts from a stored library instead of the cold start. The relaxed stage runs beside the NLP
build (and with ``continuation: interleaved`` or ``split`` the warm starts as two chains on two cores), so per-gait
seconds, each measured while the other core may be busy too, can add up to more than the wall times printed beside them:
the warm target is read as 5 s per gait of wall time.

    python benchmarks/solve.py [--problem robots/rabbit/walk.yaml] [--repeat 3] [--g1 | --no-g1] [--ipopt k=v ...]
                               [--g1-start-from library/g1_run.h5]

``--engine`` measures the Dask engine instead (:mod:`benchmarks.engine`): the G1 library on 1 and 2 local workers
against the forked two-chain solve it replaced (an older commit, run from a git worktree, paired in the same run), a
fresh worker's first solve against its later ones, and a RABBIT 2-D sweep, from which it estimates larger sweeps.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from hybridopt.gaitlib import GaitLibrary
from hybridopt.solve.cluster import engine
from hybridopt.solve.graph import solve_library, solve_on_cluster
from hybridopt.solve.library import build
from hybridopt.solve.seed import seed_from_library

ROOT = Path(__file__).resolve().parents[1]
PUBLISHED = [("FROST (published, i7-3770, ma57)", 6.9), ("CasADi-FROST (published)", 2.2), ("TROPIC (published)", 1.5)]


def parse_option(text: str):
    key, value = text.split("=", 1)
    for cast in (int, float):
        try:
            return key, cast(value)
        except ValueError:
            pass
    return key, value


def run_once(problem: Path, ipopt: dict, start_from: Path | None = None, cluster: bool = False) -> dict:
    """One solve of the library: in this process, or with ``cluster`` on a local Dask cluster as `hybridopt solve`
    runs it (its start-up counted in the wall time; the workers' builds in the NLP build)."""
    began = time.perf_counter()
    _, config, tr = build(problem)
    start = None
    if start_from is not None:
        start = (seed_from_library(tr, GaitLibrary.open(start_from), config.speeds[0])[0], str(start_from))
    transcribe_s = time.perf_counter() - began
    options = {**config.solve.ipopt, **ipopt}
    if cluster:
        with engine() as client:
            report, _ = solve_on_cluster(client, config, list(config.speeds), options, log=None, start=start)
    else:
        report = solve_library(tr, list(config.speeds), options, log=None, start=start)
    times = np.array(report.solve_times_s)
    return {
        "cold_start_s": report.cold_start_s,
        "relaxed_stage_s": report.relaxed_stage_s,
        "relaxed_build_s": report.relaxed_build_s,
        "relaxed_iterations": report.relaxed_iterations,
        "continuation_wall_s": report.continuation_wall_s,
        "wall_s": report.wall_time_s + transcribe_s,
        "transcribe_s": transcribe_s,
        "build_s": report.build_time_s,
        "mean_s": float(times.mean()),
        "max_s": float(times.max()),
        "total_s": float(times.sum()),
        "with_build_s": float(times.sum() + report.build_time_s + transcribe_s),
        "iterations": report.iterations,
        "n_variables": report.n_variables,
        "n_constraints": report.n_constraints,
        "gaits": len(times),
        "first_s": float(times[0]),
        "warm_s": times[1:].tolist(),
        # share of the solve time outside the function evaluations: IPOPT itself, mostly KKT factorizations
        "linear_algebra_share": 1.0 - float(np.sum(report.function_times_s)) / float(times.sum()),
    }


G1_TARGETS = {"cold": 30.0, "warm_mean": 5.0, "library": 150.0}


def print_g1_restart(run: dict, start_from: Path) -> None:
    its = run["iterations"]
    print(f"\nG1 running library re-solved from {start_from} (--start-from: no cold start); one run")
    print(f"{'':<44} {'seconds':>9} {'iterations':>11}")
    print(f"{'3.0 m/s from the stored gait':<44} {run['first_s']:9.1f} {its[0]:11d}")
    warm = np.array(run["warm_s"])
    print(f"{'warm-started gaits: mean':<44} {warm.mean():9.2f} {statistics.mean(its[1:]):11.1f}")
    print(f"{'warm-started gaits: wall time':<44} {run['continuation_wall_s']:9.1f}")
    print(f"{'NLP build (once for the library)':<44} {run['build_s']:9.1f}")
    print(f"{'whole library incl. transcription and build':<44} {run['wall_s']:9.1f}")


def print_g1(run: dict) -> None:
    its = run["iterations"]
    print(
        f"\nG1 running library: {run['gaits']} gaits, {run['n_variables']} variables, {run['n_constraints']} "
        f"constraints; one run"
    )
    print(f"{'':<44} {'seconds':>9} {'iterations':>11} {'target [s]':>11}")
    relaxed_solve = run["relaxed_stage_s"] - run["relaxed_build_s"]
    cold = relaxed_solve + run["first_s"]
    print(f"{'cold 3.0 m/s: relaxed stage, its NLP build':<44} {run['relaxed_build_s']:9.1f} {'':>11} {'':>11}")
    print(
        f"{'cold 3.0 m/s: relaxed stage, its solve':<44} {relaxed_solve:9.1f} {run['relaxed_iterations']:11d} {'':>11}"
    )
    print(f"{'cold 3.0 m/s: full problem':<44} {run['first_s']:9.1f} {its[0]:11d} {'':>11}")
    print(
        f"{'cold 3.0 m/s: both solves (builds apart)':<44} {cold:9.1f} {run['relaxed_iterations'] + its[0]:11d} "
        f"{G1_TARGETS['cold']:11.0f}"
    )
    print(
        f"{'cold 3.0 m/s: wall time after the NLP build':<44} {run['cold_start_s'] + run['first_s']:9.1f} "
        f"{'':>11} {G1_TARGETS['cold']:11.0f}"
    )
    warm = np.array(run["warm_s"])
    print(
        f"{'warm-started gaits: mean':<44} {warm.mean():9.2f} {statistics.mean(its[1:]):11.1f} "
        f"{G1_TARGETS['warm_mean']:11.0f}"
    )
    print(f"{'warm-started gaits: max':<44} {warm.max():9.2f} {max(its[1:]):11d} {'':>11}")
    print(
        f"{'warm-started gaits: wall time':<44} {run['continuation_wall_s']:9.1f} {'':>11} "
        f"{G1_TARGETS['warm_mean'] * (run['gaits'] - 1):11.0f}"
    )
    print(f"{'share of solve time in IPOPT (linear algebra)':<44} {100 * run['linear_algebra_share']:8.0f}%")
    print(f"{'transcription':<44} {run['transcribe_s']:9.1f}")
    print(f"{'NLP build (once for the library)':<44} {run['build_s']:9.1f}")
    print(
        f"{'whole library incl. transcription and build':<44} {run['wall_s']:9.1f} {'':>11} "
        f"{G1_TARGETS['library']:11.0f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", default=str(ROOT / "robots/rabbit/walk.yaml"))
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--ipopt", nargs="*", default=[], help="extra IPOPT options key=value")
    parser.add_argument("--g1", action=argparse.BooleanOptionalAction, default=True, help="also the G1 library")
    parser.add_argument(
        "--g1-start-from",
        metavar="LIB.h5",
        help="also re-solve the G1 library from this one (e.g. library/g1_run.h5), as solve --start-from does",
    )
    parser.add_argument("--engine", action="store_true", help="the Dask engine's tables instead (benchmarks/engine.py)")
    if "--engine" in sys.argv[1:]:
        from engine import main as engine_main

        engine_main([a for a in sys.argv[1:] if a != "--engine"])
        return
    args = parser.parse_args()
    ipopt = dict(parse_option(o) for o in args.ipopt)
    runs = [run_once(Path(args.problem), ipopt) for _ in range(args.repeat)]
    run = sorted(runs, key=lambda r: r["total_s"])[len(runs) // 2]
    n = run["gaits"]
    print(
        f"{Path(args.problem).name}: {n} gaits, {run['n_variables']} variables, {run['n_constraints']} constraints; "
        f"median of {args.repeat} library solves"
    )
    print(f"{'':<36} {'per gait [s]':>12} {'library [s]':>12}")
    print(f"{'hybridopt, solve only (mean)':<36} {run['mean_s']:12.3f} {run['total_s']:12.2f}")
    print(f"{'hybridopt, solve only (max gait)':<36} {run['max_s']:12.3f} {'':>12}")
    print(f"{'hybridopt, incl. transcription+build':<36} {run['with_build_s'] / n:12.3f} {run['with_build_s']:12.2f}")
    for label, seconds in PUBLISHED:
        print(f"{label:<36} {seconds:12.2f} {seconds * n:12.1f}")
    its = run["iterations"]
    print(f"IPOPT iterations per gait: mean {statistics.mean(its):.1f}, min {min(its)}, max {max(its)} ({its})")
    print(f"transcription {run['transcribe_s']:.2f} s, NLP build {run['build_s']:.2f} s (once for the library)")
    print(f"share of the solve time in IPOPT itself (linear algebra), not in function evaluations: "
          f"{100 * run['linear_algebra_share']:.0f}%")  # fmt: skip
    print(f"ratio to TROPIC's published average: {run['mean_s'] / 1.5:.3f} (different machine and linear solver)")
    if args.g1:
        print_g1(run_once(ROOT / "robots/g1/run.yaml", ipopt, cluster=True))
        if args.g1_start_from:
            start_from = Path(args.g1_start_from)
            print_g1_restart(run_once(ROOT / "robots/g1/run.yaml", ipopt, start_from, cluster=True), start_from)


if __name__ == "__main__":
    main()
