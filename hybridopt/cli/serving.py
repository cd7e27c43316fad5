"""The ``serve`` subcommand: the gait libraries of a directory over HTTP, with a web page and solve jobs
(:mod:`hybridopt.service`).
"""

from __future__ import annotations

import argparse

from hybridopt.cli.argument_types import Subcommands, port_number, positive_int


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


def add_serve(sub: Subcommands) -> None:
    serve = sub.add_parser(
        "serve",
        help="serve the gait libraries of a directory over HTTP, with a web page and solve jobs",
        description="Serve every library of DIR (an HTTP API with OpenAPI docs at /docs, and a web page at /), "
        "and run solve jobs that publish verified libraries into DIR. Listens on 127.0.0.1 unless told otherwise; "
        "any other host needs --token. Ctrl-C stops it and the jobs it runs.",
    )
    serve.add_argument("directory", nargs="?", default="library", help="directory of .h5 libraries (default library/)")
    serve.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    serve.add_argument("--port", type=port_number, default=8765, help="port (default 8765)")
    serve.add_argument("--token", help="bearer token required for POST and DELETE (required off loopback)")
    serve.add_argument("--robots", help="robots directory problems and robot files come from (default robots/)")
    serve.add_argument("--scheduler", metavar="ADDRESS", help="run the jobs' solves on this Dask scheduler")
    serve.add_argument("--workers", type=positive_int, help="worker processes of each job's local Dask cluster")
    serve.add_argument("--max-running", type=positive_int, default=1, help="jobs solved at once (default 1)")
    serve.add_argument("--max-queued", type=positive_int, default=4, help="jobs waiting; more get 429 (default 4)")
    serve.set_defaults(func=_cmd_serve)
