"""Job records and verification summaries in SQLite under the served directory, so they outlive the server.

One connection, used from the API's threads and the job runner's under a lock (SQLite serializes writers anyway;
the lock keeps one connection's cursors from interleaving). A job that a previous server left queued or running
cannot be going on any more (its solve died with that server): :meth:`JobStore.mark_interrupted` says so at start.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

DB_NAME = ".hybridopt-service.sqlite3"

QUEUED, RUNNING, VERIFYING, SUCCEEDED, FAILED, CANCELLED, INTERRUPTED = (
    "queued",
    "running",
    "verifying",
    "succeeded",
    "failed",
    "cancelled",
    "interrupted",
)
ACTIVE = (QUEUED, RUNNING, VERIFYING)
FINAL = (SUCCEEDED, FAILED, CANCELLED, INTERRUPTED)

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    state TEXT NOT NULL,
    problem TEXT NOT NULL,
    name TEXT NOT NULL,
    speeds TEXT,
    start_from TEXT,
    created REAL NOT NULL,
    started REAL,
    finished REAL,
    error TEXT,
    failures TEXT NOT NULL DEFAULT '[]',
    published TEXT
);
CREATE TABLE IF NOT EXISTS job_rows (
    job_id TEXT NOT NULL REFERENCES jobs(id),
    seq INTEGER NOT NULL,
    row TEXT NOT NULL,
    PRIMARY KEY (job_id, seq)
);
CREATE TABLE IF NOT EXISTS verifications (
    sha256 TEXT PRIMARY KEY,
    summary TEXT NOT NULL
);
"""


@dataclass
class Job:
    """A job as the API shows it: its request, its state and what came of it."""

    id: str
    state: str
    problem: str
    name: str
    speeds: list[float] | None = None
    start_from: str | None = None
    created: float = field(default_factory=time.time)
    started: float | None = None
    finished: float | None = None
    error: str | None = None
    failures: list[dict[str, Any]] = field(default_factory=list)
    published: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


class JobStore:
    """The jobs table and each job's progress rows, plus the verification summary of each library by sha256."""

    def __init__(self, directory: Path) -> None:
        self.path = Path(directory) / DB_NAME
        self._lock = threading.Lock()
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._db.row_factory = sqlite3.Row
        with self._lock:
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.executescript(_SCHEMA)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    # ------------------------------------------------------------------------------------------------ jobs
    def add(self, job: Job) -> None:
        with self._lock:
            self._db.execute(
                "INSERT INTO jobs (id, state, problem, name, speeds, start_from, created) VALUES (?, ?, ?, ?, ?, ?, ?)",
                (
                    job.id,
                    job.state,
                    job.problem,
                    job.name,
                    None if job.speeds is None else json.dumps(job.speeds),
                    job.start_from,
                    job.created,
                ),
            )

    def update(self, job_id: str, **values: Any) -> None:
        """Set columns of one job (``failures`` is a list, stored as JSON)."""
        if "failures" in values:
            values["failures"] = json.dumps(values["failures"])
        columns = ", ".join(f"{key} = ?" for key in values)
        with self._lock:
            self._db.execute(f"UPDATE jobs SET {columns} WHERE id = ?", (*values.values(), job_id))

    def get(self, job_id: str) -> Job | None:
        with self._lock:
            row = self._db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return None if row is None else _job(row)

    def list(self, limit: int = 100) -> list[Job]:
        with self._lock:
            rows = self._db.execute("SELECT * FROM jobs ORDER BY created DESC LIMIT ?", (limit,)).fetchall()
        return [_job(r) for r in rows]

    def count(self, states: tuple[str, ...]) -> int:
        marks = ", ".join("?" for _ in states)
        with self._lock:
            return self._db.execute(f"SELECT COUNT(*) FROM jobs WHERE state IN ({marks})", states).fetchone()[0]

    def add_row(self, job_id: str, seq: int, row: dict[str, Any]) -> None:
        with self._lock:
            self._db.execute("INSERT INTO job_rows (job_id, seq, row) VALUES (?, ?, ?)", (job_id, seq, json.dumps(row)))

    def rows(self, job_id: str, after: int = -1) -> list[dict[str, Any]]:
        """The job's progress rows with a sequence number above ``after``, in order."""
        with self._lock:
            rows = self._db.execute(
                "SELECT seq, row FROM job_rows WHERE job_id = ? AND seq > ? ORDER BY seq", (job_id, after)
            ).fetchall()
        return [{"seq": r["seq"], **json.loads(r["row"])} for r in rows]

    def mark_interrupted(self) -> list[str]:
        """Jobs left queued or running by a server that is gone: interrupted; their ids."""
        marks = ", ".join("?" for _ in ACTIVE)
        with self._lock:
            ids = [r[0] for r in self._db.execute(f"SELECT id FROM jobs WHERE state IN ({marks})", ACTIVE)]
            self._db.execute(
                f"UPDATE jobs SET state = ?, finished = ?, error = ? WHERE state IN ({marks})",
                (INTERRUPTED, time.time(), "the server stopped while the job was queued or running", *ACTIVE),
            )
        return ids

    # ------------------------------------------------------------------------------------------------ verification
    def verification(self, sha256: str) -> dict[str, Any] | None:
        with self._lock:
            row = self._db.execute("SELECT summary FROM verifications WHERE sha256 = ?", (sha256,)).fetchone()
        return None if row is None else json.loads(row[0])

    def set_verification(self, sha256: str, summary: dict[str, Any]) -> None:
        with self._lock:
            self._db.execute(
                "INSERT OR REPLACE INTO verifications (sha256, summary) VALUES (?, ?)", (sha256, json.dumps(summary))
            )


def _job(row: sqlite3.Row) -> Job:
    return Job(
        id=row["id"],
        state=row["state"],
        problem=row["problem"],
        name=row["name"],
        speeds=None if row["speeds"] is None else json.loads(row["speeds"]),
        start_from=row["start_from"],
        created=row["created"],
        started=row["started"],
        finished=row["finished"],
        error=row["error"],
        failures=json.loads(row["failures"]),
        published=row["published"],
    )
