"""``hybridopt serve``: the gait libraries of a directory over HTTP (FastAPI on uvicorn), solve jobs that publish
into it, and a web page. :func:`serve` is what the command runs; :func:`hybridopt.service.app.create_app` builds
the application for any ASGI server."""

from __future__ import annotations

import contextlib
import fcntl
import ipaddress
import os
from collections.abc import Iterator
from pathlib import Path

from hybridopt.errors import HybridoptError

DEFAULT_PORT = 8765
LOCK_NAME = ".hybridopt-service.lock"


class ServeError(HybridoptError, ValueError):
    """The server cannot start as asked (an unsafe host without a token, a missing directory)."""


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def serve(
    root: str | Path = "library",
    host: str = "127.0.0.1",
    port: int = DEFAULT_PORT,
    token: str | None = None,
    robots: str | Path | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    max_running: int = 1,
    max_queued: int = 4,
) -> None:
    """Serve ``root`` until interrupted. Any host but loopback needs ``token``: the page can start solves and
    replace libraries, which nobody else on the network may do without it."""
    import uvicorn

    from hybridopt.service.app import Settings, create_app

    if not is_loopback(host) and not token:
        raise ServeError(f"--host {host} listens beyond this machine: give --token TOKEN (a bearer token for writes)")
    root = Path(root)
    if not root.is_dir():
        raise ServeError(f"{root}: no such directory of gait libraries")
    if not os.access(root, os.W_OK | os.X_OK):
        raise ServeError(f"{root}: not writable; the service keeps its job records and jobs' work there")
    robots = Path(robots) if robots is not None else _default_robots()
    if not robots.is_dir():
        raise ServeError(f"{robots}: no such robots directory (give --robots DIR)")
    settings = Settings(root.resolve(), robots.resolve(), token, scheduler, workers, max_running, max_queued)
    with directory_lock(root):
        # asyncio's own loop even where uvloop is installed: under concurrent requests for large answers uvloop
        # left some connections waiting longer (a longer tail of latencies); the HTTP parser is uvicorn's choice,
        # httptools where installed
        uvicorn.run(
            create_app(settings), host=host, port=port, log_level="info", timeout_graceful_shutdown=3, loop="asyncio"
        )


@contextlib.contextmanager
def directory_lock(root: Path) -> Iterator[None]:
    """Hold ``DIR/.hybridopt-service.lock`` while serving: a second server of the same directory would take the
    first one's running jobs for leftovers of a dead server, and remove them."""
    fd = os.open(root / LOCK_NAME, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode("utf-8", "replace").strip() or "another process"
            raise ServeError(
                f"{root} is served already ({holder}); stop that server or serve another directory"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)


def _default_robots() -> Path:
    """``robots/`` of the working directory, else the repository's."""
    here = Path.cwd() / "robots"
    return here if here.is_dir() else Path(__file__).resolve().parents[2] / "robots"
