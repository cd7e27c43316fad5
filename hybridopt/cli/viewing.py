"""The subcommands that show a library's gaits or hand them to other tools: ``view`` (meshcat playback or one HTML
page), ``plot`` (figures of a gait or of the whole library) and ``export`` (another trainer's trajectory format).
"""

from __future__ import annotations

import argparse
import sys

from hybridopt.cli.argument_types import Subcommands, positive_float, positive_int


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


def add_view(sub: Subcommands) -> None:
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
    view.add_argument("--steps", type=positive_int, default=2, help="steps to play (default 2: one gait period)")
    view.add_argument("--fps", type=positive_float, default=30.0, help="frames per second (default 30)")
    view.add_argument("--html", metavar="OUT.html", help="write a self-contained page and exit (no server)")
    view.add_argument(
        "--host",
        default="127.0.0.1",
        help="address the live viewer's web page listens on (default 127.0.0.1, this machine only; 0.0.0.0: every "
        "interface, so that other machines can watch)",
    )
    view.add_argument("--robot", help="robot.yaml (default: robots/<robot>/robot.yaml)")
    view.set_defaults(func=_cmd_view)


def add_plot(sub: Subcommands) -> None:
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
    plot.add_argument("--dpi", type=positive_int, default=100, help="PNG resolution (default 100)")
    plot.add_argument("--robot", help="robot.yaml (default: robots/<robot>/robot.yaml)")
    plot.set_defaults(func=_cmd_plot)


def add_export(sub: Subcommands) -> None:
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
