"""The libraries of the served directory: each ``DIR/<name>.h5`` read once through the reader API and kept with
its sha256 until the file changes, plus its verification summary (``hybridopt verify``, run in the background
once per content and remembered in the job store by sha256).

Names are checked before any path is made from them, so a request names a library, never a path.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import queue
import re
import stat
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hybridopt.gaitlib import GaitLibrary, GaitLibraryError
from hybridopt.service.store import JobStore
from hybridopt.service.verification import run_verify

NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")


class UnknownLibraryError(LookupError):
    """No library of that name in the served directory (the message lists those there are)."""


class BadNameError(ValueError):
    """A library, gait or job name that is not a plain name (a path, ``..``, odd characters)."""


def check_name(name: str, what: str = "library") -> str:
    if not NAME.fullmatch(name):
        raise BadNameError(f"{what} name {name!r}: expected letters, digits, '_' or '-' (at most 64), not a path")
    return name


def file_sha256(path: Path) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _lstat(path: Path) -> os.stat_result | None:
    try:
        return path.lstat()
    except FileNotFoundError:  # gone meanwhile
        return None


def _served(st: os.stat_result | None) -> bool:
    """Whether a file of the served directory is served: a regular file, not a folder or a link (which may lead
    out of the directory)."""
    return st is not None and stat.S_ISREG(st.st_mode)


@dataclass(frozen=True)
class Entry:
    """One served library: its name (the file's stem), path, content hash and the library read from it."""

    name: str
    path: Path
    sha256: str
    library: GaitLibrary
    stamp: tuple[int, int, int]


class Catalog:
    def __init__(self, root: Path, robots: Path, store: JobStore) -> None:
        self.root = Path(root).resolve()
        self.robots = Path(robots).resolve()
        self.store = store
        self._entries: dict[str, Entry] = {}
        self._lock = threading.Lock()
        self._limits: dict[str, list[float]] = {}
        self._pending: set[str] = set()
        self._verify_queue: queue.Queue[Entry | None] = queue.Queue()
        self._verifier = threading.Thread(target=self._verify_loop, name="library verification", daemon=True)
        self._verifier.start()

    def close(self) -> None:
        self._verify_queue.put(None)

    # ------------------------------------------------------------------------------------------------ files
    def names(self) -> list[str]:
        """The library names in the directory (hidden files and temporaries left out)."""
        return sorted(p.stem for p in self.root.glob("*.h5") if NAME.fullmatch(p.stem) and _served(_lstat(p)))

    def path_of(self, name: str) -> Path:
        return self.root / f"{check_name(name)}.h5"

    def loaded(self, name: str) -> Entry | None:
        """The library ``name`` if it is read already and its file has not changed since (a stat, no read)."""
        with self._lock:
            entry = self._entries.get(name)
        if entry is None:
            return None
        try:
            st = entry.path.stat()
        except FileNotFoundError:
            return None
        return entry if (st.st_ino, st.st_size, st.st_mtime_ns) == entry.stamp else None

    def get(self, name: str) -> Entry:
        """The library ``name``, read again only when its file changed; UnknownLibraryError if there is none (what
        :meth:`names` leaves out is not served either: a folder, a link), GaitLibraryError naming the library, not
        the server's path, if its file is damaged."""
        path = self.path_of(name)
        st = _lstat(path)
        if not _served(st):
            raise UnknownLibraryError(f"no library {name!r}; libraries: {', '.join(self.names()) or 'none'}")
        stamp = (st.st_ino, st.st_size, st.st_mtime_ns)
        with self._lock:
            entry = self._entries.get(name)
        if entry is not None and entry.stamp == stamp:
            return entry
        try:
            sha = file_sha256(path)
            library = GaitLibrary.open(path)
        except (GaitLibraryError, OSError) as exc:
            detail = str(exc).replace(str(path), f"{name}.h5").replace(str(self.root), "")
            raise GaitLibraryError(f"library {name!r} cannot be read: {detail}") from None
        entry = Entry(name, path, sha, library, stamp)
        with self._lock:
            self._entries[name] = entry
        return entry

    def robot_file(self, robot: str) -> Path | None:
        """The served robots directory's ``<robot>/robot.yaml``, if there is one."""
        if not NAME.fullmatch(robot):
            return None
        path = self.robots / robot / "robot.yaml"
        return path if path.is_file() else None

    # ------------------------------------------------------------------------------------------------ summaries
    def summary(self, entry: Entry) -> dict[str, Any]:
        lib = entry.library
        return {
            "name": entry.name,
            "robot": lib.header.robot,
            "gaits": len(lib),
            "speed_min": float(lib.speeds[0]),
            "speed_max": float(lib.speeds[-1]),
            "standing": lib.standing is not None,
            "sha256": entry.sha256,
            "size": entry.stamp[1],
            "verification": self.verification(entry),
        }

    def metadata(self, entry: Entry) -> dict[str, Any]:
        """What a consumer needs to read the numbers: the header's maps and conventions, the gaits, the domains."""
        lib = entry.library
        h = lib.header
        first = lib.gait(lib.names[0]).data
        return {
            **self.summary(entry),
            "robot_model_sha256": h.robot_model_sha256,
            "hybridopt_version": h.hybridopt_version,
            "created": h.created,
            "q_convention": h.q_convention,
            "joint_names": list(h.joint_names),
            "actuated_v_index": [int(i) for i in h.actuated_v_index],
            "outputs": [{"name": n, "kind": k} for n, k in zip(h.output_names, h.output_kinds, strict=True)],
            "domains": list(first.domains),
            "contact_names": list(first.contact_names or []),
            "effort_limit": self.effort_limits(lib.header.robot),
            "gait_list": [
                {
                    "name": name,
                    "speed": float(g.speed),
                    "step_length": float(g.step_length),
                    "step_duration": float(g.step_duration),
                    "domains": list(g.domains),
                    "domain_durations": [float(d) for d in g.domain_durations],
                    "converged": bool(g.converged),
                    "nodes": len(g.t),
                }
                for name in lib.names
                for g in [lib.gait(name).data]
            ],
            "problem_yaml": h.problem_yaml,
        }

    def effort_limits(self, robot: str) -> list[float] | None:
        """The actuated joints' torque limits from the served robot file (None if it has none to serve)."""
        with self._lock:
            if robot in self._limits:
                return self._limits[robot]
        path = self.robot_file(robot)
        if path is None:
            return None
        from hybridopt.model.robot import load_robot  # Pinocchio, only once a page asks for limits

        limits = [float(x) for x in load_robot(path).effort_limit]
        with self._lock:
            self._limits[robot] = limits
        return limits

    def verification(self, entry: Entry) -> dict[str, Any]:
        """The stored summary for this content, or ``pending`` while the background check runs."""
        known = self.store.verification(entry.sha256)
        if known is not None:
            return known
        with self._lock:
            if entry.sha256 not in self._pending:
                self._pending.add(entry.sha256)
                self._verify_queue.put(entry)
        return {"state": "pending"}

    def _verify_loop(self) -> None:
        while (entry := self._verify_queue.get()) is not None:
            try:
                summary = run_verify(entry.path, self.robot_file(entry.library.header.robot))
                # the file may have been replaced meanwhile: a summary is only kept for the content it checked
                with contextlib.suppress(OSError):
                    if os.path.exists(entry.path) and file_sha256(entry.path) == entry.sha256:
                        self.store.set_verification(entry.sha256, summary)
            finally:
                with self._lock:
                    self._pending.discard(entry.sha256)
