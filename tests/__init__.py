"""The tests, laid out as the packages they test: tests/hybridopt/<subpackage>/, tests/rl_consumer/, tests/notebooks/.
Every folder is a package, so that two folders may hold files of the same name."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
"""The repository root, which robots/, library/, notebooks/ and .ci/ are found from."""
