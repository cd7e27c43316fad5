"""The ``hybridopt`` command line."""

from __future__ import annotations

import argparse
import math
import sys

from hybridopt.errors import HybridoptError
from hybridopt.interrupts import EXIT_INTERRUPTED, EXIT_TERMINATED, Terminated, signals_as_exceptions


def _cmd_model(args: argparse.Namespace) -> int:
    from hybridopt.model.robot import load_robot
    from hybridopt.model.selfcheck import format_rows, mujoco_vs_pinocchio, symbolic_vs_pinocchio

    robot = load_robot(args.robot)
    print(robot.summary())
    rows = symbolic_vs_pinocchio(robot, samples=args.samples)
    if robot.free_flyer:
        rows += mujoco_vs_pinocchio(robot, samples=args.samples)
    print(f"\nself-check at {args.samples} random states (symbolic CasADi model and MuJoCo twin vs Pinocchio):")
    print(format_rows(rows))
    return 0 if all(r.ok for r in rows) else 1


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


def _cmd_inspect(args: argparse.Namespace) -> int:
    from hybridopt.gaitlib import GaitLibrary

    lib = GaitLibrary.open(args.library)
    h = lib.header
    print(
        f"{args.library}: robot {h.robot}, {len(lib.names)} gaits, created {h.created}, hybridopt {h.hybridopt_version}"
    )
    print(f"outputs ({len(h.output_names)}): {', '.join(h.output_names)}")
    print(
        f"{'gait':<10} {'speed':>6} {'step [m]':>9} {'period [s]':>10} {'domains':<28} {'iter':>5} {'time [s]':>8} "
        f"{'objective':>11} {'max viol':>9} status"
    )
    for name in lib.names:
        g = lib.gait(name).data
        doms = " ".join(f"{d}:{T:.3f}" for d, T in zip(g.domains, g.domain_durations, strict=True))
        print(
            f"{name:<10} {g.speed:6.3f} {g.step_length:9.4f} {g.step_duration:10.4f} {doms:<28} {g.iterations:5d} "
            f"{g.solve_time_s:8.3f} {g.objective:11.5g} {g.max_constraint_violation:9.1e} {g.solver_status}"
        )
    if lib.standing is not None:
        print("standing pose: present")
    return 0


def _cmd_verify(args: argparse.Namespace) -> int:
    from hybridopt.verify import format_checks, verify_library

    checks, _ = verify_library(args.library, robot_file=args.robot)
    print(format_checks(checks))
    failed = [c.name for c in checks if not c.ok]
    print(
        f"{len(checks) - len(failed)}/{len(checks)} gaits pass" + (f"; failed: {', '.join(failed)}" if failed else "")
    )
    return 1 if failed else 0


def _cmd_view(args: argparse.Namespace) -> int:
    import signal
    from pathlib import Path

    from hybridopt.viz.context import open_context
    from hybridopt.viz.meshcat_view import GaitViewer
    from hybridopt.viz.playback import build_playback

    ctx = open_context(args.library, args.robot)
    gait = ctx.select(args.speed, args.gait)
    playback = build_playback(ctx.robot, gait, steps=args.steps, fps=args.fps)
    print(f"{gait.name}: {gait.speed:.3f} m/s, {args.steps} steps of {gait.step_duration:.3f} s")
    with GaitViewer(ctx.robot, host=args.host, serve=not args.html) as viewer:  # a page needs no server
        if args.html:
            Path(args.html).write_text(viewer.html(playback), encoding="utf-8")
            print(f"wrote {args.html}")
            return 0
        # a terminated or hung-up process unwinds too, so the viewer still stops its server
        for sig in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, lambda *_: sys.exit(0))
        print(f"playing in real time at {viewer.url} (Ctrl-C to stop)")
        viewer.play(playback)
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from hybridopt.viz.context import open_context
    from hybridopt.viz.figures import gait_figure, library_figure, save_figures

    ctx = open_context(args.library, args.robot)
    if args.library_figure:
        figures = {"library": library_figure(ctx)}
    elif args.speed is not None or args.gait is not None:
        gait = ctx.select(args.speed, args.gait)
        figures = {gait.name: gait_figure(ctx, gait)}
    else:
        figures = {name: gait_figure(ctx, ctx.library.gait(name)) for name in ctx.library.names}
    for path in save_figures(figures, args.output, dpi=args.dpi):
        print(f"wrote {path}")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from hybridopt.export.robot_rl import export_library

    result = export_library(args.library, args.output, robot_file=args.robot)
    for path in result.paths:
        print(f"wrote {path}")
    print(result.summary())
    return 0


def _cmd_serve(args: argparse.Namespace) -> int:
    from hybridopt.service import serve

    serve(
        args.directory,
        host=args.host,
        port=args.port,
        token=args.token,
        robots=args.robots,
        scheduler=args.scheduler,
        workers=args.workers,
        max_running=args.max_running,
        max_queued=args.max_queued,
    )
    return 0


def _positive_int(text: str) -> int:
    """A count (argparse type): a check over zero samples would pass without checking anything."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected at least 1, got {value}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text}")
    return value


def _fraction(text: str) -> float:
    value = _positive_float(text)
    if value >= 1:
        raise argparse.ArgumentTypeError(f"expected a number between 0 and 1 (exclusive), got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hybridopt", description="Hybrid-system trajectory optimization of gaits.")
    sub = parser.add_subparsers(dest="command", required=True)
    model = sub.add_parser(
        "model",
        help="load a robot.yaml, print its model and check the symbolic dynamics against Pinocchio",
        description="Load ROBOT.yaml, print joints, limits and contacts, and check the symbolic CasADi dynamics "
        "(and the MuJoCo twin) against Pinocchio at random states. Exit code 1 if a check fails.",
    )
    model.add_argument("robot", help="path to a robot.yaml, e.g. robots/g1/robot.yaml")
    model.add_argument("--samples", type=_positive_int, default=20, help="number of random states (default 20)")
    model.set_defaults(func=_cmd_model)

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
        type=_positive_int,
        help="worker processes of the local cluster (default: one per usable core); ignored with --scheduler",
    )
    solve.set_defaults(func=_cmd_solve)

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
        type=_positive_int,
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
    sweep.add_argument("--workers", type=_positive_int, help="worker processes of the local cluster (see solve)")
    sweep.set_defaults(func=_cmd_sweep)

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
        "--tol", type=_fraction, default=1e-6, help="relative singular-value threshold, in (0, 1) (default 1e-6)"
    )
    diagnose.set_defaults(func=_cmd_diagnose)

    inspect = sub.add_parser(
        "inspect",
        help="print a table of the gaits in a library",
        description="Print the header and one row per gait of a gait-library file.",
    )
    inspect.add_argument("library", help="gait-library .h5 file")
    inspect.set_defaults(func=_cmd_inspect)

    verify = sub.add_parser(
        "verify",
        help="check every gait of a library with independent physics (Pinocchio, MuJoCo)",
        description="Recompute each gait's dynamics with Pinocchio's numeric RNEA (and MuJoCo's inverse dynamics "
        "where the robot has a MuJoCo model), the impact with its closed form, periodicity, the Bézier fit, "
        "contact margins, limits and flight. One row per gait; exit code 1 if any gait fails.",
    )
    verify.add_argument("library", help="gait-library .h5 file")
    verify.add_argument("--robot", help="robot.yaml (default: robots/<robot>/robot.yaml)")
    verify.set_defaults(func=_cmd_verify)

    view = sub.add_parser(
        "view",
        help="play a gait in meshcat (the robot's meshes, contact forces, COM path), or write it as one HTML page",
        description="Play K steps of a gait (the stored left-stance step, then its mirror image moved forward, so "
        "two steps are a full period) in real time in a meshcat browser viewer until Ctrl-C, with contact-force "
        "arrows and the centre-of-mass path. With --html, write a self-contained page that plays the same motion "
        "and exit. The meshcat server is stopped on exit.",
    )
    view.add_argument("library", help="gait-library .h5 file")
    pick = view.add_mutually_exclusive_group()
    pick.add_argument("--speed", type=float, help="the gait nearest this speed (m/s; default: the middle gait)")
    pick.add_argument("--gait", help="the gait of this name (see hybridopt inspect)")
    view.add_argument("--steps", type=_positive_int, default=2, help="steps to play (default 2: one gait period)")
    view.add_argument("--fps", type=_positive_float, default=30.0, help="frames per second (default 30)")
    view.add_argument("--html", metavar="OUT.html", help="write a self-contained page and exit (no server)")
    view.add_argument(
        "--host",
        default="127.0.0.1",
        help="address the live viewer's web page listens on (default 127.0.0.1, this machine only; 0.0.0.0: every "
        "interface, so that other machines can watch)",
    )
    view.add_argument("--robot", help="robot.yaml (default: robots/<robot>/robot.yaml)")
    view.set_defaults(func=_cmd_view)

    plot = sub.add_parser(
        "plot",
        help="figures of gaits (outputs vs Bézier, torques, contact forces) or of the whole library",
        description="One figure per gait: every virtual-constraint output at the nodes against its Bézier curve "
        "over the phase (domains shaded), joint torques against their limits, normal contact forces and the "
        "friction margin. With --library: step length, domain durations, flight time, peak torque, cost and "
        "solve time against speed. PDF: one page per figure; PNG: OUT_<gait>.png per gait when there are several.",
    )
    plot.add_argument("library", help="gait-library .h5 file")
    pick = plot.add_mutually_exclusive_group()
    pick.add_argument("--speed", type=float, help="only the gait nearest this speed (m/s)")
    pick.add_argument("--gait", help="only the gait of this name")
    pick.add_argument("--library", dest="library_figure", action="store_true", help="the library figure")
    plot.add_argument("-o", "--output", required=True, help="OUT.png or OUT.pdf")
    plot.add_argument("--dpi", type=_positive_int, default=100, help="PNG resolution (default 100)")
    plot.add_argument("--robot", help="robot.yaml (default: robots/<robot>/robot.yaml)")
    plot.set_defaults(func=_cmd_plot)

    export = sub.add_parser(
        "export",
        help="export a library to another trainer's trajectory format (robot_rl: one YAML per gait)",
        description="Write one YAML file per gait in the half-periodic Bézier trajectory format read by the "
        "CLF-RL authors' trainer (github.com/Zolkin1/robot_rl, trajectory_manager.py / library_manager.py). Joint "
        "and position curves and their velocities are exact; orientations (quaternions) and angular velocities "
        "are least-squares fits, and their fit error is printed.",
    )
    export.add_argument("library", help="gait-library .h5 file")
    export.add_argument("--format", choices=["robot_rl"], default="robot_rl", help="target format (robot_rl)")
    export.add_argument("-o", "--output", required=True, metavar="DIR", help="output directory")
    export.add_argument("--robot", help="robot.yaml (default: robots/<robot>/robot.yaml)")
    export.set_defaults(func=_cmd_export)

    serve = sub.add_parser(
        "serve",
        help="serve the gait libraries of a directory over HTTP, with a web page and solve jobs",
        description="Serve every library of DIR (an HTTP API with OpenAPI docs at /docs, and a web page at /), "
        "and run solve jobs that publish verified libraries into DIR. Listens on 127.0.0.1 unless told otherwise; "
        "any other host needs --token. Ctrl-C stops it and the jobs it runs.",
    )
    serve.add_argument("directory", nargs="?", default="library", help="directory of .h5 libraries (default library/)")
    serve.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    serve.add_argument("--port", type=_positive_int, default=8765, help="port (default 8765)")
    serve.add_argument("--token", help="bearer token required for POST and DELETE (required off loopback)")
    serve.add_argument("--robots", help="robots directory problems and robot files come from (default robots/)")
    serve.add_argument("--scheduler", metavar="ADDRESS", help="run the jobs' solves on this Dask scheduler")
    serve.add_argument("--workers", type=_positive_int, help="worker processes of each job's local Dask cluster")
    serve.add_argument("--max-running", type=_positive_int, default=1, help="jobs solved at once (default 1)")
    serve.add_argument("--max-queued", type=_positive_int, default=4, help="jobs waiting; more get 429 (default 4)")
    serve.set_defaults(func=_cmd_serve)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command; its exit code: 0, 1 (a check failed), 2 (an error, one named line), 130 (SIGINT) or 143
    (SIGTERM): a stop request unwinds the command, so nothing half-done is left (workers, temporary files)."""
    args = build_parser().parse_args(argv)
    try:
        with signals_as_exceptions():
            return args.func(args)
    except KeyboardInterrupt:
        print(f"hybridopt {args.command}: interrupted (SIGINT); stopped", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Terminated:
        print(f"hybridopt {args.command}: terminated (SIGTERM); stopped", file=sys.stderr)
        return EXIT_TERMINATED
    except (HybridoptError, FileNotFoundError, ValueError) as exc:
        print(f"hybridopt: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
