"""Solve jobs: a bounded queue, each job a ``hybridopt solve`` process, its library verified and then published.

A job runs the command line in its own process (:mod:`hybridopt.service.solve_job`) in ``DIR/.jobs/<id>/``: the
solve writes its library there (atomically, through :func:`hybridopt.solve.library.solve_problem`), ``hybridopt
verify`` checks it, and only a library that passes is moved onto ``DIR/<name>.h5`` with ``os.replace`` under the
library's write lock. Whatever happens, the job directory is removed at the end, so a failed, cancelled or killed
job publishes nothing. The progress table the solve prints becomes the job's per-gait rows as it goes.

Cancelling sends SIGTERM, which the command turns into an orderly stop (its Dask cluster closed); a process that
has not stopped after :data:`STOP_GRACE_S` is killed with its whole process group.
"""

from __future__ import annotations

import contextlib
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hybridopt.errors import MERGE_HINT
from hybridopt.gaitlib import library_lock
from hybridopt.service.catalog import file_sha256
from hybridopt.service.problems import Problem
from hybridopt.service.store import (
    CANCELLED,
    FAILED,
    INTERRUPTED,
    QUEUED,
    RUNNING,
    SUCCEEDED,
    VERIFYING,
    Job,
    JobStore,
)
from hybridopt.service.verification import parse_verify_output, verify_command

JOBS_DIR = ".jobs"
STOP_GRACE_S = 15.0
# a row of the solve's progress table (hybridopt.solve.continuation_progress.HEADER, progress_row)
_ROW = re.compile(
    r"^\s*(?P<speed>\d+\.\d{3})\s+(?P<status>[A-Za-z_]\S*)\s+(?P<iterations>\d+)\s+(?P<time_s>\d+\.\d+)\s+"
    r"(?P<objective>\S+)\s+(?P<max_violation>\S+)\s+(?P<step_length>\S+)\s+(?P<step_duration>\S+)\s*$"
)
# a constraint the solver left violated (hybridopt.solve.nlp.SolveResult.diagnostic)
_VIOLATED = re.compile(r"^\s+(?P<constraint>\S.*?) at (?P<at>.+): violated by (?P<violation>\S+)\s*$")


class JobLimitError(RuntimeError):
    """The queue is full (the message says how many jobs run and wait)."""


class UnknownJobError(LookupError):
    pass


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def parse_row(line: str) -> dict[str, Any] | None:
    """A progress-table row of the solve as a per-gait record, or None for any other line."""
    m = _ROW.match(line)
    if m is None:
        return None
    return {
        "speed": float(m["speed"]),
        "status": m["status"],
        "iterations": int(m["iterations"]),
        "time_s": float(m["time_s"]),
        "objective": _number(m["objective"]),
        "max_violation": _number(m["max_violation"]),
        "step_length": _number(m["step_length"]),
        "step_duration": _number(m["step_duration"]),
    }


def solve_failures(stderr: str) -> tuple[str, list[dict[str, Any]]]:
    """The error line of a failed solve and the constraints it names as violated."""
    lines = stderr.splitlines()
    error = next((ln for ln in lines if ln.startswith("hybridopt")), lines[-1] if lines else "the solve failed")
    failures = [
        {"constraint": m["constraint"], "at": m["at"], "violation": _number(m["violation"])}
        for m in map(_VIOLATED.match, lines)
        if m
    ]
    return error, failures


@dataclass
class JobRequest:
    problem: Problem
    label: str  # what the request named: the problem name, or "<yaml>"
    name: str  # the library it publishes, DIR/<name>.h5
    speeds: list[float] | None = None
    start_from: Path | None = None


class _Running:
    """A job this server is running: its process and whether it was asked to stop (and why)."""

    def __init__(self) -> None:
        self.proc: subprocess.Popen[str] | None = None
        self.stop_state: str | None = None
        self.started = False  # taken from the queue by a runner
        self.done = threading.Event()
        self.lock = threading.Lock()


class JobManager:
    """At most ``max_running`` jobs run at once and ``max_queued`` wait; one more is :class:`JobLimitError`."""

    def __init__(
        self,
        root: Path,
        store: JobStore,
        scheduler: str | None = None,
        workers: int | None = None,
        max_running: int = 1,
        max_queued: int = 4,
    ) -> None:
        self.root = Path(root).resolve()
        self.store = store
        self.scheduler = scheduler
        self.workers = workers
        self.max_running = max_running
        self.max_queued = max_queued
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._requests: dict[str, JobRequest] = {}
        self._running: dict[str, _Running] = {}
        self._lock = threading.Lock()
        self._closing = False
        self.store.mark_interrupted()
        shutil.rmtree(self.root / JOBS_DIR, ignore_errors=True)  # what jobs of a killed server left
        # runner threads live as long as the server: a job's process dies with the thread that started it
        self._threads = [
            threading.Thread(target=self._loop, name=f"job runner {i}", daemon=True) for i in range(max_running)
        ]
        for t in self._threads:
            t.start()

    # ------------------------------------------------------------------------------------------------ API
    def submit(self, request: JobRequest) -> Job:
        with self._lock:
            if self._closing:
                raise JobLimitError("the server is stopping; no new jobs")
            waiting = sum(1 for r in self._running.values() if not r.started)
            if waiting >= self.max_queued:
                running = len(self._running) - waiting
                raise JobLimitError(
                    f"{running} job(s) running and {waiting} queued, the most this server takes; try again later"
                )
            job = Job(
                id=uuid.uuid4().hex[:12],
                state=QUEUED,
                problem=request.label,
                name=request.name,
                speeds=request.speeds,
                start_from=None if request.start_from is None else request.start_from.stem,
            )
            self.store.add(job)
            self._requests[job.id] = request
            self._running[job.id] = _Running()
        self._queue.put(job.id)
        return job

    def cancel(self, job_id: str, wait_s: float = 10.0) -> Job:
        """Stop a queued or running job (no effect on a finished one); waits up to ``wait_s`` for it to stop."""
        job = self.store.get(job_id)
        if job is None:
            raise UnknownJobError(f"no job {job_id!r}")
        with self._lock:
            run = self._running.get(job_id)
        if run is not None:
            self._stop(run, CANCELLED)
            if not run.started:
                self._finish(job_id, CANCELLED, error="cancelled while queued")
            else:
                run.done.wait(wait_s)
        return self.store.get(job_id)  # type: ignore[return-value]

    def close(self, wait_s: float = STOP_GRACE_S + 5) -> None:
        """Stop every job (recorded as interrupted: the server stopped them) and the runner threads."""
        with self._lock:
            self._closing = True
            runs = list(self._running.values())
        for run in runs:
            self._stop(run, INTERRUPTED)
        for _ in self._threads:
            self._queue.put(None)
        deadline = time.monotonic() + wait_s
        for t in self._threads:
            t.join(max(0.0, deadline - time.monotonic()))

    # ------------------------------------------------------------------------------------------------ running
    def _stop(self, run: _Running, state: str) -> None:
        with run.lock:
            if run.stop_state is None:
                run.stop_state = state
            proc = run.proc
        if proc is not None and proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGTERM)
            timer = threading.Timer(STOP_GRACE_S, _kill_if_running, (proc,))
            timer.daemon = True  # never what keeps a stopping server alive
            timer.start()

    def _loop(self) -> None:
        while (job_id := self._queue.get()) is not None:
            with self._lock:
                run, request = self._running[job_id], self._requests.pop(job_id)
                run.started = True
            try:
                self._run(job_id, run, request)
            except Exception as exc:  # a bug or an OS error: the job fails, the runner goes on
                self.store.update(job_id, state=FAILED, finished=time.time(), error=f"{type(exc).__name__}: {exc}")
            finally:
                shutil.rmtree(self.root / JOBS_DIR / job_id, ignore_errors=True)
                with self._lock:
                    del self._running[job_id]
                run.done.set()

    def _finish(self, job_id: str, state: str, **values: Any) -> None:
        if isinstance(values.get("error"), str):
            values["error"] = self._public_error(values["error"], job_id)
        self.store.update(job_id, state=state, finished=time.time(), **values)

    def _public_error(self, error: str, job_id: str) -> str:
        """A job's error as its client reads it: files of the served directory by their names there, not the
        server's paths, and the API's advice where the command line's would name flags the API does not have."""
        work = self.root / JOBS_DIR / job_id
        error = error.replace(f"{work}{os.sep}", "").replace(f"{self.root}{os.sep}", "")
        return error.replace(MERGE_HINT, "give the job another library name ('name'), or all of the problem's speeds")

    def _run(self, job_id: str, run: _Running, request: JobRequest) -> None:
        if run.stop_state is not None:
            self._finish(job_id, run.stop_state, error="stopped before it started")
            return
        work = self.root / JOBS_DIR / job_id
        work.mkdir(parents=True)
        output = work / f"{request.name}.h5"
        problem_file = request.problem.file or _write_problem(work, request.problem, output.name)
        target = self.root / f"{request.name}.h5"
        if request.speeds is not None and target.exists():
            shutil.copyfile(target, output)  # as `hybridopt solve --speeds`: the new gaits join the library
        args = ["solve", str(problem_file), "-o", str(output)]
        if request.speeds is not None:
            args += ["--speeds", *map(str, request.speeds)]
        if request.start_from is not None:
            args += ["--start-from", str(request.start_from)]
        if self.scheduler:
            args += ["--scheduler", self.scheduler]
        if self.workers:
            args += ["--workers", str(self.workers)]
        self.store.update(job_id, state=RUNNING, started=time.time())
        rc, _, stderr = self._process(run, work, args, on_line=_RowSink(self.store, job_id))
        if run.stop_state is not None:
            self._finish(job_id, run.stop_state, error="stopped on request while solving")
            return
        if rc != 0:
            error, failures = solve_failures(stderr)
            self._finish(job_id, FAILED, error=error, failures=failures)
            return
        self.store.update(job_id, state=VERIFYING)
        robot_file = request.problem.config.robot_file
        rc, stdout, stderr = self._process(run, work, verify_command(output, robot_file)[3:])
        if run.stop_state is not None:
            self._finish(job_id, run.stop_state, error="stopped on request while verifying")
            return
        summary = parse_verify_output(stdout, rc, stderr)
        if summary["state"] != "passed":
            failures = [{"gait": f["gait"], "checks": f["checks"]} for f in summary["failures"]]
            self._finish(job_id, FAILED, error=f"verification {summary['state']}", failures=failures)
            return
        with library_lock(target):
            if run.stop_state is not None:
                self._finish(job_id, run.stop_state, error="stopped on request before publishing")
                return
            sha = file_sha256(output)
            os.replace(output, target)
        self.store.set_verification(sha, summary)
        self._finish(job_id, SUCCEEDED, published=request.name)

    def _process(self, run: _Running, work: Path, args: list[str], on_line=None) -> tuple[int, str, str]:
        """Run ``hybridopt ARGS`` in the job's process; its exit code, stdout (unless streamed) and stderr."""
        err_path = work / f"{args[0]}.stderr"
        command = [sys.executable, "-m", "hybridopt.service.solve_job", str(os.getpid()), *args]
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        with open(err_path, "w+") as err:
            with run.lock:
                if run.stop_state is not None:
                    return 1, "", ""
                proc = subprocess.Popen(
                    command, cwd=work, stdout=subprocess.PIPE, stderr=err, text=True, env=env, start_new_session=True
                )
                run.proc = proc
            out: list[str] = []
            try:
                assert proc.stdout is not None
                for line in proc.stdout:
                    if on_line is not None:
                        on_line(line)
                    else:
                        out.append(line)
                rc = proc.wait()
            finally:
                _kill_group(proc)  # whatever it left (a worker that outlived it)
            err.seek(0)
            return rc, "".join(out), err.read()


class _RowSink:
    """Progress rows of one job into the store, numbered in arrival order."""

    def __init__(self, store: JobStore, job_id: str) -> None:
        self.store, self.job_id, self.seq = store, job_id, 0

    def __call__(self, line: str) -> None:
        row = parse_row(line)
        if row is not None:
            self.store.add_row(self.job_id, self.seq, row)
            self.seq += 1


def _write_problem(work: Path, problem: Problem, output: str) -> Path:
    """Problem text as a file whose relative paths resolve as they did when it was checked: the entries of its
    base directory are linked beside it (none under the output's name, which the solve writes)."""
    for entry in problem.base.iterdir():
        if not entry.name.startswith(".") and entry.name != output:
            (work / entry.name).symlink_to(entry)
    path = work / ".problem.yaml"
    path.write_text(problem.text)
    return path


def _kill_if_running(proc: subprocess.Popen[str]) -> None:
    """The escalation of a stop request that the process has not obeyed in time."""
    if proc.poll() is None:
        _kill_group(proc)


def _kill_group(proc: subprocess.Popen[str]) -> None:
    """SIGKILL the job process's group (it is the group's leader: ``start_new_session``)."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)
