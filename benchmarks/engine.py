"""The Dask engine measured, to decide whether it may replace the forked two-chain solve, and to size sweeps.

One run prints three tables:

1. The G1 running library (20 gaits, with its NLP build and cold start), solved by `hybridopt solve` as a user runs
   it: on a local cluster of 1 and of 2 workers, and by the forked two-chain solve the engine replaced (the last
   commit that had it, checked out in a git worktree and run from there), in alternating order in the same run, as
   this machine's speed drifts with its load; all on that commit's problem file, then the shipped one on 2 workers.
2. A fresh worker's first solve (its NLP build included) against its later ones, for RABBIT and G1.
3. A RABBIT 2-D sweep (speed x step period, 10 x 5 by default) in this process and on 1 and 2 workers; then, from
   the measured seconds per gait and the graph's critical path, the wall time of a 500-gait sweep on 50 workers.

    python benchmarks/solve.py --engine [--no-g1] [--baseline COMMIT] [--sweep-speeds 0.15:1.05:0.1]
                                        [--sweep-periods 0.35:0.55:0.05] [--rounds N] [--g1-only]
"""

from __future__ import annotations

import argparse
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hybridopt.problem import load_problem
from hybridopt.solve.cluster import ProblemSpec, engine
from hybridopt.solve.grid import critical_path, grid_graph, parse_axis, spread_seeds
from hybridopt.solve.sweep import _seed_task, run_sweep

ROOT = Path(__file__).resolve().parents[1]
G1 = "robots/g1/run.yaml"
WALK = "robots/rabbit/walk.yaml"
# the last commit whose `hybridopt solve` ran the forked two-chain solve
BASELINE = "6178617"
ROW = re.compile(r"^\s*(\d+\.\d+) Solve_Succeeded\s+(\d+)\s+([\d.]+)", re.MULTILINE)


def solve_g1(tree: Path, workers: int | None, problem: Path) -> dict:
    """`hybridopt solve PROBLEM` of a G1 library with the code in ``tree``: its wall time, build and per-gait
    seconds."""
    with tempfile.TemporaryDirectory() as tmp:
        argv = [sys.executable, "-m", "hybridopt.cli", "solve", str(problem), "-o", f"{tmp}/g1.h5"]
        if workers is not None:
            argv += ["--workers", str(workers)]
        env = {**os.environ, "PYTHONPATH": str(tree)}
        began = time.perf_counter()
        done = subprocess.run(argv, cwd=tree, env=env, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - began
    if done.returncode != 0:
        raise RuntimeError(f"solve in {tree} failed:\n{done.stderr[-3000:]}")
    rows = [(float(s), int(i), float(t)) for s, i, t in ROW.findall(done.stdout) if float(s) > 0]  # not standing
    build = re.search(r"NLP build ([\d.]+) s", done.stdout)
    return {
        "wall_s": wall,
        "build_s": float(build.group(1)) if build else math.nan,
        "gaits": len(rows),
        "first_s": rows[0][2] if rows else math.nan,
        "warm_s": [t for _, _, t in rows[1:]],
    }


def baseline_tree(commit: str, where: Path) -> Path:
    subprocess.run(
        ["git", "worktree", "add", "--detach", str(where), commit], cwd=ROOT, check=True, capture_output=True
    )
    return where


def g1_table(baseline: str, rounds: int = 1) -> dict:
    """Table 1; returns the fastest 2-worker run (for the estimate). Each round runs the forked solve and the
    2-worker engine back to back, in alternating order, so a load that drifts over the run weighs on both alike;
    the 1-worker engine runs once, after them. All of them solve the baseline's own problem file (the code must
    be compared on one problem: the shipped one has changed since, and the old code cannot read it); the shipped
    problem follows once, on 2 workers."""
    runs: list[tuple[str, dict]] = []
    forked, two = f"forked two-chain solve ({baseline})", "engine, 2 local workers"
    with tempfile.TemporaryDirectory() as tmp:
        old = baseline_tree(baseline, Path(tmp) / "baseline")
        problem = old / G1
        try:
            for k in range(rounds):
                pair = [(forked, old, None), (two, ROOT, 2)]
                for label, tree, workers in pair if k % 2 == 0 else pair[::-1]:
                    runs.append((label, solve_g1(tree, workers, problem)))
            runs.append(("engine, 1 local worker", solve_g1(ROOT, 1, problem)))
            runs.append(("engine, 2 workers, shipped problem", solve_g1(ROOT, 2, ROOT / G1)))
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(old)], cwd=ROOT, check=False)
    print(
        f"\nG1 running library, `hybridopt solve robots/g1/run.yaml` of commit {baseline} ({rounds} round(s) of forked "
        "and 2 workers, alternating, then 1 worker; then the shipped run.yaml; same machine)"
    )
    print(f"{'':<40} {'wall [s]':>9} {'NLP build [s]':>14} {'first gait [s]':>15} {'warm mean [s]':>14} {'gaits':>6}")
    for label, run in runs:
        warm = statistics.mean(run["warm_s"]) if run["warm_s"] else math.nan
        print(
            f"{label:<40} {run['wall_s']:9.1f} {run['build_s']:14.1f} {run['first_s']:15.1f} {warm:14.2f} "
            f"{run['gaits']:6d}"
        )
    if rounds > 1:
        walls = {label: [r["wall_s"] for lb, r in runs if lb == label] for label in (forked, two)}
        ratios = [e / f for f, e in zip(walls[forked], walls[two], strict=True)]
        print(f"engine 2 workers / forked, per round: {', '.join(f'{r:.3f}' for r in ratios)}")
    return min((r for label, r in runs if label == two), key=lambda r: r["wall_s"])


def first_solve_table(g1: bool) -> None:
    print("\nA fresh worker's first solve against its later ones (local cluster of 1 worker, the same task twice)")
    print(f"{'problem':<26} {'first [s]':>10} {'second [s]':>11} {'third [s]':>10}")
    problems = [(WALK, 0.55)] + ([(G1, 3.0)] if g1 else [])
    with engine(n_workers=1) as client:
        for path, speed in problems:
            config = load_problem(ROOT / path)
            spec = ProblemSpec(config, config.solve.ipopt)
            seconds = []
            for _ in range(3):
                began = time.perf_counter()
                client.submit(_seed_task, spec, 0, speed, pure=False).result()
                seconds.append(time.perf_counter() - began)
            print(f"{path:<26} {seconds[0]:10.2f} {seconds[1]:11.2f} {seconds[2]:10.2f}")


def sweep_table(speeds: str, periods: str) -> tuple[float, float]:
    """Table 3; returns the seconds per gait of the sweep on one worker, and of its seed."""
    axes = [parse_axis(f"speed={speeds}"), parse_axis(f"period={periods}")]
    shape = tuple(len(a.values) for a in axes)
    seeds = spread_seeds(shape, 1)
    cp = critical_path(grid_graph(shape, seeds))
    n = math.prod(shape)
    print(f"\nRABBIT walking sweep, speed x period = {shape[0]} x {shape[1]} = {n} gaits, one seed, critical path {cp}")
    print(f"{'':<26} {'wall [s]':>9} {'solve, sum [s]':>15} {'per gait [s]':>13} {'failed':>7}")
    per_gait = seed_s = math.nan
    for label, workers in (("in this process", None), ("engine, 1 worker", 1), ("engine, 2 workers", 2)):
        if workers is None:
            result = run_sweep(None, ROOT / WALK, axes, seeds, log=None)
        else:
            with engine(n_workers=workers) as client:
                began = time.perf_counter()
                result = run_sweep(client, ROOT / WALK, axes, seeds, log=None)
                result.wall_time_s = time.perf_counter() - began
        solve = [p.gait.solve_time_s for p in result.points.values() if p.gait is not None]
        if workers == 1:
            per_gait = result.wall_time_s / n
            seed = next(p for p in result.points.values() if p.parent is None)
            seed_s = seed.gait.solve_time_s if seed.gait is not None else math.nan
        print(
            f"{label:<26} {result.wall_time_s:9.2f} {sum(solve):15.2f} {result.wall_time_s / n:13.3f} "
            f"{len(result.failed()):7d}"
        )
    return per_gait, seed_s


def estimate(
    label: str, per_gait_s: float, cold_s: float, shape: tuple[int, ...], seeds: int, workers: int, build_s: float
) -> None:
    """A sweep's wall time from its graph: every worker builds the NLP once (at once), the seeds start cold (at once,
    on as many workers), and then no schedule beats max(the rest of the critical path, the other gaits / workers)
    warm solves one after the other, and a greedy one (as Dask's) is within their sum."""
    tasks = grid_graph(shape, spread_seeds(shape, seeds))
    cp = critical_path(tasks)
    n = len(tasks)
    start = build_s + cold_s * math.ceil(seeds / workers)
    low = start + max(cp - 1, (n - seeds) / workers) * per_gait_s
    high = start + (cp - 1 + (n - seeds) / workers) * per_gait_s
    print(
        f"{label:<26} {n:6d} {seeds:6d} {workers:8d} {cp:4d} {build_s:8.1f} {cold_s:7.1f} {per_gait_s:7.2f} "
        f"{low / 60:7.1f}-{high / 60:.1f}"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="benchmarks/solve.py --engine", description=__doc__.splitlines()[0])
    parser.add_argument("--g1", action=argparse.BooleanOptionalAction, default=True, help="the G1 tables (minutes)")
    parser.add_argument("--baseline", default=BASELINE, help="the commit of the forked two-chain solve")
    parser.add_argument("--sweep-speeds", default="0.15:1.05:0.1")
    parser.add_argument("--sweep-periods", default="0.35:0.55:0.05")
    parser.add_argument("--rounds", type=int, default=1, help="rounds of the forked and the 2-worker G1 solve")
    parser.add_argument("--g1-only", action="store_true", help="the G1 library table alone")
    args = parser.parse_args(argv)
    if args.rounds < 1:
        parser.error(f"--rounds: expected at least 1, got {args.rounds}")
    g1 = g1_table(args.baseline, args.rounds) if args.g1 else None
    if args.g1_only:
        return
    first_solve_table(args.g1)
    rabbit, rabbit_cold = sweep_table(args.sweep_speeds, args.sweep_periods)
    print("\nEstimated wall time of larger sweeps, from the seconds measured above")
    print(
        f"{'sweep':<26} {'gaits':>6} {'seeds':>6} {'workers':>8} {'cp':>4} {'build':>8} {'cold':>7} {'warm':>7} "
        f"{'minutes':>11}"
    )
    estimate("RABBIT 50 x 10", rabbit, rabbit_cold, (50, 10), 1, 50, 0.5)
    estimate("RABBIT 50 x 10", rabbit, rabbit_cold, (50, 10), 5, 50, 0.5)
    if g1 is not None:
        warm = statistics.mean(g1["warm_s"])
        estimate("G1 20 speeds x 25", warm, g1["first_s"], (20, 25), 1, 50, g1["build_s"])
        estimate("G1 20 speeds x 25", warm, g1["first_s"], (20, 25), 4, 50, g1["build_s"])


if __name__ == "__main__":
    main()
