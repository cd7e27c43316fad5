"""The process a job runs: ``python -m hybridopt.service.solve_job PARENT_PID hybridopt-arguments...``.

It is the ``hybridopt`` command line (so a job solves and verifies exactly as a user's command would, and stops on
SIGINT/SIGTERM the way it does, its Dask cluster closed), set to die with the server that started it: a server
that is killed leaves no solve running on.
"""

from __future__ import annotations

import sys

from hybridopt.interrupts import die_with_parent


def main(argv: list[str]) -> int:
    die_with_parent(int(argv[0]))
    from hybridopt.cli import main as cli_main

    return cli_main(argv[1:])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
