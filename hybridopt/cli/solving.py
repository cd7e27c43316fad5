"""The subcommands that solve: ``solve`` (a problem file's library on the Dask engine), ``sweep`` (a grid of
problems into a folder of libraries) and ``diagnose`` (the dependent binding constraints at a stored gait).
"""

from __future__ import annotations

import argparse

from hybridopt.cli.argument_types import Subcommands, fraction, positive_int


def _cmd_solve(args: argparse.Namespace) -> int:
    from hybridopt.solve.library import solve_problem

    solve_problem(
        args.config,
        output=args.output,
        speeds=args.speeds,
        start_from=args.start_from,
        replace=args.replace,
        scheduler=args.scheduler,
        n_workers=args.workers,
    )
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from hybridopt.solve.grid import check_axes, parse_axis, parse_seed
    from hybridopt.solve.sweep import solve_sweep

    axes = [parse_axis(text) for text in args.grid]
    check_axes(axes)
    seeds = [parse_seed(text, axes) for text in args.seed or []]
    result = solve_sweep(
        args.config,
        axes,
        args.output,
        seeds=seeds,
        chains=args.chains,
        allow_partial=args.allow_partial,
        scheduler=args.scheduler,
        n_workers=args.workers,
    )
    return 1 if result.failed() else 0


def _cmd_diagnose(args: argparse.Namespace) -> int:
    from hybridopt.gaitlib import GaitLibrary
    from hybridopt.solve.degeneracy import dependent_constraints
    from hybridopt.solve.library import build
    from hybridopt.solve.seed import seed_from_library

    _, config, tr = build(args.config)
    library = GaitLibrary.open(args.library)
    x, name = seed_from_library(tr, library, args.speed if args.speed is not None else config.speeds[0])
    speed = library.gait(name).speed
    print(f"{args.library}:{name} as a point of {config.name} ({tr.nlp.n_constraints} rows)", flush=True)
    report = dependent_constraints(tr.nlp, x, tr.parameters(speed), tol=args.tol)
    print(report.describe(args.tol))
    return 0


def add_solve(sub: Subcommands) -> None:
    solve = sub.add_parser(
        "solve",
        help="solve a gait library from a problem file and write it as HDF5",
        description="Solve every speed of CONFIG.yaml by warm-started continuation (one NLP build) and write the "
        "gait library atomically; nothing is written if any gait fails. The solves run on Dask distributed: a "
        "local cluster started for the solve (one worker process per core), or an existing one (--scheduler).",
    )
    solve.add_argument("config", help="problem file, e.g. robots/rabbit/walk.yaml")
    solve.add_argument("-o", "--output", help="output .h5 (default: the problem file's 'output')")
    solve.add_argument(
        "--speeds",
        type=float,
        nargs="+",
        help="solve these speeds (m/s, positive, distinct) instead of the file's list; an existing output keeps "
        "its other gaits (see --replace)",
    )
    solve.add_argument(
        "--replace",
        action="store_true",
        help="with --speeds: the output holds the new gaits only, instead of the existing file's gaits with the new "
        "ones merged in",
    )
    solve.add_argument(
        "--start-from",
        metavar="LIBRARY.h5",
        help="start the first speed from the nearest gait of this library (same robot, domains, nodes and outputs; "
        "e.g. the previous output after editing costs or bounds) instead of the cold start",
    )
    solve.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="solve on the Dask cluster of this scheduler (e.g. tcp://HOST:8786; its workers need hybridopt and the "
        "problem files at the same paths) instead of a local cluster",
    )
    solve.add_argument(
        "--workers",
        type=positive_int,
        help="worker processes of the local cluster (default: one per usable core); ignored with --scheduler",
    )
    solve.set_defaults(func=_cmd_solve)


def add_sweep(sub: Subcommands) -> None:
    sweep = sub.add_parser(
        "sweep",
        help="solve a grid of gaits over speed and other problem-file keys, on Dask, into a folder of libraries",
        description="Solve CONFIG.yaml at every point of a grid: the speed and any other key of the problem file "
        "(a dotted path, list items by index: period, domains.0.duration.1, ...). Each point warm-starts from a "
        "neighbour one grid step nearer its seed; seeds start cold. Writes OUTPUT/ with one library per value of "
        "the non-speed axes and sweep.json (every point's status, objective, step length, ...), whole or not at "
        "all: a failed gait (named with its reason) writes nothing (exit code 2) unless --allow-partial (exit code "
        "1 when a gait failed).",
    )
    sweep.add_argument("config", help="problem file, e.g. robots/rabbit/walk.yaml")
    sweep.add_argument(
        "--grid",
        action="append",
        required=True,
        metavar="KEY=START:STOP:STEP",
        help="an axis of the grid (both ends included), or KEY=V1,V2,...; one must be speed",
    )
    sweep.add_argument("-o", "--output", required=True, help="output folder (absent, or an earlier sweep's)")
    sweep.add_argument(
        "--seed",
        action="append",
        metavar="KEY=VALUE,...",
        help="a seed: the grid point nearest these values (an axis not named: its first value); repeatable",
    )
    sweep.add_argument(
        "--chains",
        type=positive_int,
        default=1,
        help="without --seed: this many seeds spread along the speed axis, at the middle of the others, each walked "
        "outward (default 1)",
    )
    sweep.add_argument(
        "--allow-partial",
        action="store_true",
        help="write the solved gaits even if some failed; the failures are listed in each library and sweep.json",
    )
    sweep.add_argument("--scheduler", metavar="ADDRESS", help="solve on this Dask scheduler's cluster (see solve)")
    sweep.add_argument("--workers", type=positive_int, help="worker processes of the local cluster (see solve)")
    sweep.set_defaults(func=_cmd_sweep)


def add_diagnose(sub: Subcommands) -> None:
    diagnose = sub.add_parser(
        "diagnose",
        help="name the binding constraints that are (nearly) linearly dependent at a stored gait",
        description="Map a stored gait onto CONFIG's NLP and report the combinations of binding constraint rows "
        "(equalities, inequalities at a bound; unit-scaled) whose singular values are below TOL times the largest, "
        "each with its largest rows by group and node: redundant constraints are the usual reason IPOPT crawls, "
        "stops at 'acceptable' or changes its path with every change of rounding. Dense SVD: minutes for the G1.",
    )
    diagnose.add_argument("config", help="problem file the library was solved with, e.g. robots/g1/run.yaml")
    diagnose.add_argument("library", help="gait-library .h5 file of that problem")
    diagnose.add_argument("--speed", type=float, help="the gait nearest this speed (default: the first speed)")
    diagnose.add_argument(
        "--tol", type=fraction, default=1e-6, help="relative singular-value threshold, in (0, 1) (default 1e-6)"
    )
    diagnose.set_defaults(func=_cmd_diagnose)
