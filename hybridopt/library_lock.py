"""Where a gait library may be written, and who is writing it: the output checks, the writer's lock, and what
killed writes left behind.

Writers take an advisory lock on ``OUTPUT.lock`` (:func:`library_lock`): a second writer of the same file fails at
once with a message naming the first instead of silently replacing its work. Pure standard library, so the
numpy + h5py-only boundary of :mod:`hybridopt.gaitlib` holds.
"""

from __future__ import annotations

import contextlib
import os
import re
import shlex
import socket
import sys
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path

from hybridopt.errors import HybridoptError

try:
    import fcntl
except ImportError:  # not POSIX: writes are still atomic, but not locked
    fcntl = None  # type: ignore[assignment]


class LibraryWriteError(HybridoptError, OSError):
    """A library cannot be written at this path: a directory, a missing or read-only directory, or a file that
    another process is writing now (the message names it)."""


def check_output_path(path: str | os.PathLike[str]) -> Path:
    """``path`` as a place a library can be written (:class:`LibraryWriteError` if it cannot): not a directory,
    in an existing directory. Whether that directory is writable shows when the lock file is made
    (:func:`library_lock`), before any work."""
    path = Path(path)
    if path.is_dir():
        raise LibraryWriteError(f"{path}: is a directory; give the library's file name, e.g. {path / 'gaits.h5'}")
    if not path.parent.is_dir():
        raise LibraryWriteError(f"{path}: directory {path.parent} does not exist")
    return path


def lock_path(path: str | os.PathLike[str]) -> Path:
    path = Path(path)
    return path.with_name(path.name + ".lock")


# locks this process holds: lock file -> [descriptor, depth] (a writer inside a solve that holds the lock)
_HELD: dict[str, list[int]] = {}


@contextlib.contextmanager
def library_lock(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Hold the advisory lock (``flock``) on ``OUTPUT.lock`` for the block; re-entrant within this process.

    Another process that holds it is named in the :class:`LibraryWriteError` raised at once (what it runs,
    since when): two writers of one output would otherwise each replace the other's file. The lock file says who
    holds it and is removed on release; the kernel drops the lock of a process that dies, however it dies."""
    path = check_output_path(path)
    lock = lock_path(path)
    key = str(lock.resolve())
    if key in _HELD:
        _HELD[key][1] += 1
        try:
            yield path
        finally:
            _HELD[key][1] -= 1
        return
    fd = _acquire(lock, path)
    _HELD[key] = [fd, 1]
    try:
        yield path
    finally:
        del _HELD[key]
        with contextlib.suppress(FileNotFoundError):
            os.unlink(lock)  # still holding it: a process waiting on the old file finds it gone and retries
        os.close(fd)


def _acquire(lock: Path, path: Path) -> int:
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
        except OSError as e:
            raise LibraryWriteError(f"{path}: cannot write in {path.parent} ({e.strerror})") from None
        if fcntl is None:
            return fd
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = ""
            with contextlib.suppress(OSError):
                holder = os.pread(fd, 4096, 0).decode("utf-8", "replace").strip()
            os.close(fd)
            raise LibraryWriteError(
                f"{path} is being written by another process ({holder or 'unknown'}); wait for it to finish, "
                "or write elsewhere (-o)"
            ) from None
        # the last holder removes the file on release: a lock taken on a file no longer at that name is no lock
        try:
            current = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            current = False
        if current:
            break
        os.close(fd)
    command = " ".join(shlex.quote(a) for a in [Path(sys.argv[0]).name, *sys.argv[1:]]) if sys.argv else "python"
    since = datetime.now().astimezone().isoformat(timespec="seconds")
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}, since {since}: {command}\n".encode(), 0)
    return fd


def _remove_stale_temporaries(path: Path) -> list[Path]:
    """The temporary files of ``path``'s earlier writes that were killed before they could remove them (a
    writer holds the lock, so none of them is being written now)."""
    pattern = re.compile(rf"\.{re.escape(path.name)}\.[a-z0-9_]{{8}}\.tmp")
    removed = []
    for entry in os.scandir(path.parent):
        if pattern.fullmatch(entry.name) and entry.is_file(follow_symlinks=False):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
    return removed
