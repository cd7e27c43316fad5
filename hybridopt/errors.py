"""Errors that tell a user which file, which key and what is wrong, instead of a traceback into our internals."""

from __future__ import annotations

from pathlib import Path

# what a solve that cannot merge its gaits into an existing library tells the command line's user to do instead
# (the service says it in its own terms: :mod:`hybridopt.service.jobs`)
MERGE_HINT = "pass --replace to replace it by the new gaits alone, or write elsewhere (-o)"


class HybridoptError(Exception):
    """Base class of every error hybridopt raises on purpose."""


class ConfigError(HybridoptError, ValueError):
    """A robot or problem file is malformed: names the file, the key path (e.g. ``contacts.left_foot.parent``)
    and the problem."""

    def __init__(self, file: str | Path | None, key: str, problem: str):
        self.file = str(file) if file is not None else "<memory>"
        self.key = key
        self.problem = problem
        super().__init__(f"{self.file}: {key or '<top level>'}: {problem}")
