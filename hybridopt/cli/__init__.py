"""The ``hybridopt`` command line.

:func:`build_parser` puts together the subcommands, each group of which is a module of its own that adds its parsers
and holds what they run (:mod:`hybridopt.cli.reports`, :mod:`hybridopt.cli.solving`, :mod:`hybridopt.cli.viewing`,
:mod:`hybridopt.cli.serving`); :func:`main` runs one and turns the way it ends into the exit code.
"""

from __future__ import annotations

import argparse
import sys

from hybridopt.cli.reports import add_inspect, add_model, add_verify
from hybridopt.cli.serving import add_serve
from hybridopt.cli.solving import add_diagnose, add_solve, add_sweep
from hybridopt.cli.viewing import add_export, add_plot, add_view
from hybridopt.errors import HybridoptError
from hybridopt.interrupts import EXIT_INTERRUPTED, EXIT_TERMINATED, Terminated, signals_as_exceptions

# in the order ``hybridopt --help`` lists them
SUBCOMMANDS = (
    add_model,
    add_solve,
    add_sweep,
    add_diagnose,
    add_inspect,
    add_verify,
    add_view,
    add_plot,
    add_export,
    add_serve,
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hybridopt", description="Hybrid-system trajectory optimization of gaits.")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in SUBCOMMANDS:
        add(sub)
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
    except (HybridoptError, OSError, ValueError) as exc:  # OSError: a missing, existing or unreadable file, named
        print(f"hybridopt: error: {exc}", file=sys.stderr)
        return 2
