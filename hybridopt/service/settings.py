"""The settings of a running server, in a module of their own so that the routes read them without importing the
application that includes them."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass
class Settings:
    """What ``hybridopt serve`` was told: the served directory, the robots directory, the token and the job
    engine's settings."""

    root: Path
    robots: Path
    token: str | None = None
    scheduler: str | None = None
    workers: int | None = None
    max_running: int = 1
    max_queued: int = 4
