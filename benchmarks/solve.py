"""Gait-library solve times, beside the published numbers for the same RABBIT benchmark.

The RABBIT 10-gait walking library (0.15–1.05 m/s, 25 intervals, 4 Bézier outputs, ∫τ² cost) is the classic
comparison: FROST 6.9 s, a CasADi formulation of FROST 2.2 s, TROPIC 1.5 s average per gait (IROS 2020, i7-3770,
IPOPT + ma57). Here: IPOPT + MUMPS, one NLP build for the whole library (speed is an NLP parameter), each gait
warm-started from the previous one. The whole library is solved ``--repeat`` times and the median run is shown.

    python benchmarks/solve.py [--problem robots/rabbit/walk.yaml] [--repeat 3] [--ipopt mu_init=1e-3 ...]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from hybridopt.solve.continuation import solve_library
from hybridopt.solve.library import build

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


def run_once(problem: Path, ipopt: dict) -> dict:
    start = time.perf_counter()
    _, config, tr = build(problem)
    transcribe_s = time.perf_counter() - start
    report = solve_library(tr, list(config.speeds), {**config.ipopt, **ipopt}, log=None)
    times = np.array(report.solve_times_s)
    return {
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
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", default=str(ROOT / "robots/rabbit/walk.yaml"))
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--ipopt", nargs="*", default=[], help="extra IPOPT options key=value")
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
    print(f"ratio to TROPIC's published average: {run['mean_s'] / 1.5:.3f} (different machine and linear solver)")


if __name__ == "__main__":
    main()
