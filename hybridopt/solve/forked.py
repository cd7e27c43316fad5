"""One piece of work in a forked child process, so that two single-threaded stages of a solve use two cores.

Forked, not spawned: the child inherits the loaded robot and the built transcription (CasADi expressions do not
pickle) and computes exactly what the parent would have computed, bit for bit; only the result travels back,
pickled through a pipe. Where ``fork`` is not available, and in a worker itself (workers are daemons, which may
not have children), the work runs in the calling process when its result is asked for: callers need no second
code path.
"""

from __future__ import annotations

import multiprocessing
import os
import traceback
from collections.abc import Callable
from typing import Generic, TypeVar

from hybridopt.errors import HybridoptError

T = TypeVar("T")


class ForkedTaskError(HybridoptError, RuntimeError):
    """The work failed in the child (the message carries its traceback) or the child died without a result."""


def can_fork() -> bool:
    return "fork" in multiprocessing.get_all_start_methods()


class ForkedTask(Generic[T]):
    """Start ``work`` now in a child process; :meth:`result` waits for it and returns its value or raises.

    ``nice`` lowers the child's priority: work that is not on the critical path then runs on whatever core the
    others leave idle instead of slowing them down.
    """

    def __init__(self, work: Callable[[], T], name: str, nice: int = 0):
        self.name = name
        self._work: Callable[[], T] | None = None
        self._process = None
        if not can_fork() or multiprocessing.current_process().daemon:  # a worker's workers run in the worker
            self._work = work
            return
        context = multiprocessing.get_context("fork")
        self._receiver, sender = context.Pipe(duplex=False)

        def run() -> None:
            if nice:
                os.nice(nice)
            try:
                outcome = (True, work())
            except BaseException as error:  # everything goes back to the parent, which raises it
                outcome = (False, "".join(traceback.format_exception(error)))
            sender.send(outcome)
            sender.close()

        self._process = context.Process(target=run, name=f"hybridopt: {name}", daemon=True)
        self._process.start()
        sender.close()  # the parent's copy: reading then ends with EOFError if the child dies

    def result(self) -> T:
        if self._process is None:
            if self._work is None:
                raise ForkedTaskError(f"{self.name}: the result was already taken or the task was cancelled")
            work, self._work = self._work, None
            return work()
        try:
            ok, value = self._receiver.recv()
        except EOFError:
            self._process.join()
            code = self._process.exitcode
            self._close()
            message = f"{self.name}: its worker process ended (exit code {code}) without a result"
            raise ForkedTaskError(message) from None
        self._process.join()
        self._close()
        if not ok:
            raise ForkedTaskError(f"{self.name} failed in its worker process:\n{value}")
        return value

    def cancel(self) -> None:
        """Stop the child if it still runs (a solve that failed before it needed the result)."""
        self._work = None
        if self._process is not None:
            if self._process.is_alive():
                self._process.terminate()
            self._process.join()
            self._close()

    def _close(self) -> None:
        self._receiver.close()
        self._process.close()
        self._process = None
