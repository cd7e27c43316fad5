"""One piece of work in a forked child process, so that single-threaded stages of a solve use both cores.

Forked, not spawned: the child inherits the loaded robot and the built transcription and solver (CasADi expressions
do not pickle) and computes exactly what the parent would have computed, bit for bit; only results travel back,
pickled through a pipe: messages the work posts on the way (progress), then its return value. Where ``fork`` is not
available, and in a worker itself (workers are daemons, which may not have children), the work runs in the calling
process when its result is asked for: callers need no second code path.

A worker never outlives the process that started it: it dies with it however that ends, SIGKILL included
(:func:`hybridopt.interrupts.die_with_parent`). Stop requests are the parent's to act on: a worker ignores SIGINT
(a Ctrl-C reaches the whole process group; the parent unwinds and stops its workers) and ends at once on SIGTERM,
which is how the parent stops it.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import traceback
from collections.abc import Callable
from typing import Any, Generic, TypeVar

from hybridopt.errors import HybridoptError
from hybridopt.interrupts import die_with_parent

T = TypeVar("T")
Post = Callable[[Any], None]  # what the work calls to send a message to the parent


class ForkedTaskError(HybridoptError, RuntimeError):
    """The work failed in the child (the message carries its traceback) or the child died without a result."""


def can_fork() -> bool:
    return "fork" in multiprocessing.get_all_start_methods() and not multiprocessing.current_process().daemon


def usable_cores() -> int:
    """The cores this process may run on (a container's or taskset's limit, not the machine's count)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


class ForkedTask(Generic[T]):
    """Start ``work(post)`` now in a child process; :meth:`poll` returns the messages it posted so far,
    :meth:`result` waits for its return value or raises.

    ``nice`` lowers the child's priority: work that is not on the critical path then runs on whatever core the
    others leave idle instead of slowing them down. ``fork=False`` runs the work in the calling process, as where
    forking is not available (a caller that decides a process does not pay keeps its one code path).
    """

    def __init__(self, work: Callable[[Post], T], name: str, nice: int = 0, fork: bool = True):
        self.name = name
        self._messages: list[Any] = []
        self._work: Callable[[Post], T] | None = None
        self._process = None
        self._outcome: tuple[bool, Any] | None = None
        self._spent = False  # the result was taken, or the task cancelled
        if not (fork and can_fork()):
            self._work = work
            return
        context = multiprocessing.get_context("fork")
        self._receiver, sender = context.Pipe(duplex=False)
        parent = os.getpid()

        def run() -> None:
            die_with_parent(parent)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            if nice:
                os.nice(nice)
            try:
                sender.send(("done", work(lambda message: sender.send(("message", message)))))
            except BaseException as error:  # everything goes back to the parent, which raises it
                sender.send(("error", "".join(traceback.format_exception(error))))
            sender.close()

        self._process = context.Process(target=run, name=f"hybridopt: {name}", daemon=True)
        self._process.start()
        sender.close()  # the parent's copy: reading then ends with EOFError if the child dies

    @property
    def finished(self) -> bool:
        """The work has returned or failed: :meth:`result` no longer waits."""
        return self._outcome is not None

    def poll(self, wait: bool = False) -> list[Any]:
        """The messages posted since the last call; with ``wait``, at least one unless the work has finished
        (run in place, the work runs to its end then)."""
        if self._process is None:
            if wait and self._work is not None:
                self._run_here()
        else:
            try:
                while self._outcome is None and (self._receiver.poll() or (wait and not self._messages)):
                    self._receive()
            except BaseException:
                self.cancel()
                raise
        messages, self._messages = self._messages, []
        return messages

    def result(self) -> T:
        if self._spent:
            raise ForkedTaskError(f"{self.name}: the result was already taken or the task was cancelled")
        if self._process is None and self._outcome is None:
            self._run_here()
        try:
            while self._outcome is None:
                self._receive()
        except BaseException:  # an interrupt while waiting, or the child died: nothing is left running
            self.cancel()
            raise
        if self._process is not None:
            self._process.join()
            self._close()
        self._spent = True
        ok, value = self._outcome
        if not ok:
            raise ForkedTaskError(f"{self.name} failed in its worker process:\n{value}")
        return value

    def cancel(self) -> None:
        """Stop the child if it still runs (a solve that failed before it needed the result)."""
        self._work = None
        self._spent = True
        if self._process is not None:
            if self._process.is_alive():
                self._process.terminate()
            self._process.join()
            self._close()

    def _run_here(self) -> None:
        work, self._work = self._work, None
        if work is None:
            raise ForkedTaskError(f"{self.name}: the task was cancelled")
        self._outcome = (True, work(self._messages.append))  # an exception here is the caller's, as it is

    def _receive(self) -> None:
        try:
            kind, value = self._receiver.recv()
        except EOFError:
            self._process.join()
            code = self._process.exitcode
            self._close()
            message = f"{self.name}: its worker process ended (exit code {code}) without a result"
            raise ForkedTaskError(message) from None
        if kind == "message":
            self._messages.append(value)
        else:
            self._outcome = (kind == "done", value)

    def _close(self) -> None:
        self._receiver.close()
        self._process.close()
        self._process = None
