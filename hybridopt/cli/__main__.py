"""``python -m hybridopt.cli``: the command line as the ``hybridopt`` script runs it."""

import sys

from hybridopt.cli import main

sys.exit(main())
