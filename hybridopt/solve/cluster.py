"""The Dask distributed engine the solves run on: an embedded ``LocalCluster`` by default, an existing cluster by
its scheduler's address, and what each worker process keeps (the problem it built).

A worker builds a problem once, from its problem file (a :class:`ProblemSpec`: the parsed problem, picklable, and
the IPOPT options), and keeps it for every task it is given (:func:`worker_problem`): CasADi expressions do not
pickle, and a build costs far more than a solve, so only decision vectors, multipliers and gaits travel. The
derivatives live in the worker's memory (CasADi's virtual machine evaluates them; compiled to C they would be too
large to compile): every worker builds them anew, which docs/solving.md measures.

A local cluster is one single-threaded worker process per usable core, BLAS on one thread (the library's gaits are
then the same on any machine, see :mod:`hybridopt.solve.runtime`), its scheduler and HTTP endpoints on 127.0.0.1,
no dashboard, no work stealing (:data:`WORK_STEALING`). Its workers die with the process that started them however
it ends, SIGKILL included (:func:`hybridopt.interrupts.die_with_parent`), and ignore SIGINT: a Ctrl-C reaches the
whole process group, and it is the parent's to act on (it unwinds and closes the cluster).
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import pickle
import signal
import socket
import sys
import threading
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import dask
from distributed import Client, LocalCluster, WorkerPlugin

from hybridopt.errors import HybridoptError
from hybridopt.interrupts import die_with_parent, sigint_held
from hybridopt.problem import ProblemConfig, check_against_robot

if TYPE_CHECKING:
    from hybridopt.solve.continuation import ContinuationProblem

# the environment a local cluster's worker processes start with (set before they are spawned: glibc reads
# MALLOC_ARENA_MAX once, at the first allocation). Every BLAS a solve may load on one thread. One malloc arena: a
# Dask worker runs its tasks in a thread of its pool, and a thread other than the main one allocates from an arena
# of its own, whose heaps glibc maps in pieces of at most 64 MiB and gives back to the OS as they empty, so MUMPS's
# large workspaces were mapped and faulted in again at every factorization (the trim and mmap thresholds that
# :func:`hybridopt.solve.runtime.retain_freed_memory` sets hold for the main arena only). With one arena every
# thread allocates from the main heap, as the solve does in a process of its own (`benchmarks/solve.py --engine`)
WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MALLOC_ARENA_MAX": "1"}
# built problems a worker keeps: enough for the problems of a sweep that meet on one worker, while a long-lived
# cluster given other problems does not grow without bound
PROBLEMS_KEPT = 8
# how often a task may lose its worker before it is marked failed: once is a crash or a lost machine, retried on
# another worker; twice is the task's own doing (a solve that kills its process), and retrying it again costs a
# worker each time
ALLOWED_FAILURES = 1
# Dask's work stealing, off on a local cluster. A chain's gaits are hinted onto its lane's worker, where its
# parent's solution already is; a stealer moves a gait that waits there (its worker still building its NLP, or
# solving another chain's gait) to whichever worker is idle for a moment, so the chains swap workers, their
# solutions travel, and each steal waits for the victim's answer. With it off, a gait runs on its hinted worker,
# or on another one only if that worker is gone (the hint is loose)
WORK_STEALING = False
# how long an address given by --scheduler may take to answer, and its cluster to have a worker
CONNECT_TIMEOUT_S = 10.0
CLIENT_TIMEOUT_S = 30.0  # Dask's handshake after it, through whatever stands between (TLS, a proxy)
WORKER_WAIT_S = 60.0
# what Dask logs: its own warnings while a stopped solve closes its cluster say nothing the user needs
DASK_LOG_LEVEL = logging.ERROR
# what a local cluster's worker logs as an error but the solve reports itself, or is not one there. Its scheduler
# lives in the process that started it, so a heartbeat that cannot reach it means that process is closing the
# cluster (a stopped solve: the worker's close message may come after its next heartbeat) or has died (and the
# worker dies with it). A task that raised is reported by the solve, named by its gait, with the reason
WORKER_MESSAGES_DROPPED = ("Failed to communicate with scheduler during heartbeat", "Compute Failed")


def usable_cores() -> int:
    """The cores this process may run on (a container's or taskset's limit, not the machine's count)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


@dataclass(frozen=True)
class ProblemSpec:
    """What a worker needs to build a problem: sent with every task, built once per worker."""

    config: ProblemConfig
    ipopt: dict | None = None
    key: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        digest = hashlib.sha256(pickle.dumps((self.config, self.ipopt))).hexdigest()[:16]
        object.__setattr__(self, "key", digest)


_PROBLEMS: OrderedDict[str, ContinuationProblem] = OrderedDict()
_PROBLEMS_LOCK = threading.Lock()


def worker_problem(spec: ProblemSpec) -> ContinuationProblem:
    """This process's problem for ``spec``, built on first use (its NLP solver only when a solve needs it)."""
    from hybridopt.model.robot import load_robot
    from hybridopt.solve.continuation import ContinuationProblem
    from hybridopt.transcription.multiple_shooting import GaitTranscription

    with _PROBLEMS_LOCK:
        problem = _PROBLEMS.get(spec.key)
        if problem is None:
            robot = load_robot(spec.config.robot_file)
            check_against_robot(spec.config, robot)
            problem = ContinuationProblem(GaitTranscription(robot, spec.config), spec.ipopt)
            _PROBLEMS[spec.key] = problem
            while len(_PROBLEMS) > PROBLEMS_KEPT:
                _PROBLEMS.popitem(last=False)
        _PROBLEMS.move_to_end(spec.key)
        return problem


class TaskFailedError(HybridoptError, RuntimeError):
    """A solve task that raised or lost its worker more often than the engine retries, named by its gait."""


def task_failure(exc: BaseException) -> str:
    """Why a task failed, in a line: a worker that died under it every time it was tried, or what it raised."""
    from distributed import KilledWorker

    if isinstance(exc, KilledWorker):
        return f"its worker died each of the {ALLOWED_FAILURES + 1} times it was tried (KilledWorker)"
    return f"{type(exc).__name__}: {exc}"


def _quiet_dask() -> None:
    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(DASK_LOG_LEVEL)


class LocalWorkerLogFilter(logging.Filter):
    """Drops a local worker's reports of a scheduler it can no longer reach and of a task that raised
    (:data:`WORKER_MESSAGES_DROPPED`): printed with their tracebacks they read as a crash of a solve that was stopped
    as asked, or say twice, at length, what the solve's own error says in a line."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith(WORKER_MESSAGES_DROPPED)


def quiet_local_worker() -> None:
    """What a local cluster's worker logs: Dask's errors, less those the solve reports or that are not errors
    there (:class:`LocalWorkerLogFilter`)."""
    _quiet_dask()
    worker_log = logging.getLogger("distributed.worker")
    if not any(isinstance(f, LocalWorkerLogFilter) for f in worker_log.filters):
        worker_log.addFilter(LocalWorkerLogFilter())


class SolveWorkerPlugin(WorkerPlugin):
    """Set up each worker of a local cluster this process started: it dies with this process, ignores SIGINT,
    logs only errors (:func:`quiet_local_worker`)."""

    name = "hybridopt-solve-worker"

    def __init__(self, parent_pid: int):
        self.parent_pid = parent_pid

    def setup(self, worker: Any) -> None:
        quiet_local_worker()
        if os.getppid() == self.parent_pid:
            die_with_parent(self.parent_pid)
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def engine(scheduler: str | None = None, n_workers: int | None = None) -> Iterator[Client]:
    """A Dask client: of the cluster at ``scheduler`` (e.g. ``tcp://HOST:8786``), or of a ``LocalCluster`` started
    here (``n_workers`` processes, default one per usable core) and closed on every way out of the block."""
    _quiet_dask()
    if scheduler is not None:
        client = _connect(scheduler)  # its workers are the cluster's own: set up as it set them
        try:
            _wait_for_a_worker(client, scheduler)
            yield client
        finally:
            client.close()
        return
    cluster = None
    client = None
    try:
        spawn_env = {**dask.config.get("distributed.nanny.pre-spawn-environ", {}), **WORKER_ENV}
        settings = {
            "distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
            "distributed.scheduler.work-stealing": WORK_STEALING,
            "distributed.nanny.pre-spawn-environ": spawn_env,
        }
        with dask.config.set(settings), sigint_held():
            cluster = _local_cluster(n_workers)
        client = Client(cluster)
        client.register_plugin(SolveWorkerPlugin(os.getpid()))
        yield client
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


class SchedulerError(HybridoptError, ConnectionError):
    """The cluster of ``--scheduler`` cannot be reached or has no worker; the message names the address."""


def _connect(scheduler: str) -> Client:
    """A client of the scheduler at ``scheduler``: a bad port, or nothing listening there, is said at once rather
    than after Dask's connection timeout."""
    from distributed.comm import parse_address
    from distributed.comm.addressing import parse_host_port

    scheme, location = parse_address(scheduler)
    if scheme == "tcp":
        host, port = parse_host_port(location)
        if not 0 < int(port) < 65536:
            raise SchedulerError(f"--scheduler {scheduler}: port {port} is not a TCP port (1 to 65535)")
        try:
            socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S).close()
        except OSError as exc:
            raise SchedulerError(f"--scheduler {scheduler}: no scheduler reachable there ({exc})") from None
    try:
        return Client(scheduler, timeout=f"{CLIENT_TIMEOUT_S}s")
    except OSError as exc:
        raise SchedulerError(f"--scheduler {scheduler}: {exc}") from None


def _wait_for_a_worker(client: Client, scheduler: str) -> None:
    """Solves are submitted only to a cluster that can run them: one with no worker would wait without a word."""
    if client.scheduler_info()["workers"]:
        return
    print(f"waiting up to {WORKER_WAIT_S:g} s for a worker of {scheduler} ...", file=sys.stderr, flush=True)
    try:
        client.wait_for_workers(1, timeout=WORKER_WAIT_S)
    except TimeoutError:
        raise SchedulerError(
            f"--scheduler {scheduler}: the cluster has no worker after {WORKER_WAIT_S:g} s; start one with "
            f"`dask worker {scheduler} --nthreads 1`"
        ) from None


def _local_cluster(n_workers: int | None) -> LocalCluster:
    return LocalCluster(
        n_workers=n_workers or usable_cores(),
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",  # its HTTP server (health, metrics) on loopback, any free port
        scheduler_kwargs={"dashboard": False},
        silence_logs=DASK_LOG_LEVEL,
    )
