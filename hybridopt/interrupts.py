"""Stopping on request: SIGINT and SIGTERM end a run as exceptions (so every ``finally`` runs: workers are stopped,
temporary files removed, old outputs left as they were), IPOPT's swallowed interrupt is raised again, and worker
processes die with the process that started them.

IPOPT, called through CasADi, checks for signals between iterations: it runs Python's handler, and when that raises
it stops the solve and returns the status ``NonIpopt_Exception_Thrown`` with the exception discarded. Left alone, the
continuation reads that as a failed solve and retries it (bridges, cold starts), so a Ctrl-C would be ignored.
:func:`call_interruptibly` records the signal and raises it again once IPOPT has returned.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

T = TypeVar("T")

# exit codes of a run stopped by a signal: 128 + the signal's number, what a shell reports for a process it kills
EXIT_INTERRUPTED = 128 + signal.SIGINT
EXIT_TERMINATED = 128 + signal.SIGTERM
_PR_SET_PDEATHSIG = 1  # linux/prctl.h
_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Terminated(BaseException):
    """SIGTERM, raised where the program is, so that it unwinds like a Ctrl-C (a BaseException: ``except
    Exception`` must not swallow it)."""


def _raise_terminated(signum: int, frame: Any) -> None:
    raise Terminated(f"signal {signal.Signals(signum).name}")


@contextmanager
def signals_as_exceptions() -> Iterator[None]:
    """SIGINT raises KeyboardInterrupt (Python's default) and SIGTERM raises :class:`Terminated` inside the block;
    outside the main thread, where handlers cannot be set, nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.getsignal(sig) for sig in _STOP_SIGNALS}
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextmanager
def sigint_held() -> Iterator[None]:
    """A Ctrl-C inside the block is held until the block has ended (or failed, which is then taken for the
    Ctrl-C's doing), then raised: for work that must not be cut in the middle, such as starting a local cluster (cut
    there, it left a half-built cluster that nothing could close). Off the main thread (no signals arrive there), or
    with SIGINT ignored or not Python's, nothing changes."""
    if threading.current_thread() is not threading.main_thread() or not callable(signal.getsignal(signal.SIGINT)):
        yield  # off the main thread, or SIGINT ignored (a background job) or not ours to replace
        return
    held: list[int] = []
    handler = signal.signal(signal.SIGINT, lambda signum, frame: held.append(signum))
    try:
        yield
    except Exception:
        if held:  # a terminal's Ctrl-C reaches the starting workers too, and the start fails of it
            raise KeyboardInterrupt from None
        raise
    finally:
        signal.signal(signal.SIGINT, handler)
    if held:
        raise KeyboardInterrupt


def call_interruptibly(function: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``function(*args, **kwargs)`` (a CasADi call that swallows exceptions raised by signal handlers, such as an
    IPOPT solve), then, if SIGINT or SIGTERM arrived meanwhile, that signal's own Python handler: the interrupt
    the call swallowed is raised here. A signal whose handler is not Python's (ignored, or the default action,
    which ends the process at once) is left alone."""
    if threading.current_thread() is not threading.main_thread():
        return function(*args, **kwargs)
    received: list[int] = []
    previous = {sig: handler for sig in _STOP_SIGNALS if callable(handler := signal.getsignal(sig))}

    def record(signum: int, frame: Any) -> None:
        received.append(signum)
        raise KeyboardInterrupt  # what makes CasADi stop IPOPT at its next check

    for sig in previous:
        signal.signal(sig, record)
    try:
        result = function(*args, **kwargs)
    except KeyboardInterrupt:
        if not received:
            raise
        result = None  # type: ignore[assignment]
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if received:
        previous[received[0]](received[0], None)  # raises (KeyboardInterrupt, Terminated, ...)
        raise KeyboardInterrupt  # a handler that returned: the call was stopped all the same
    return result


def die_with_parent(parent_pid: int) -> None:
    """Make this (child) process end when ``parent_pid``, its parent, ends, however it ends (SIGKILL included):
    on Linux the kernel sends SIGKILL (``PR_SET_PDEATHSIG``); elsewhere a daemon thread watches the parent. A
    parent that is already gone ends this process now. (Linux's parent is the thread that forked: fork from the
    main thread.)"""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
            _watch_parent(parent_pid)
    else:
        _watch_parent(parent_pid)
    if os.getppid() != parent_pid:  # it ended before the request was in place
        os._exit(1)


def _watch_parent(parent_pid: int) -> None:
    def watch() -> None:
        while os.getppid() == parent_pid:
            threading.Event().wait(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="parent watch", daemon=True).start()
