"""SIGINT / SIGTERM inside a solver: a process-wide flag that HiGHS's interrupt callback polls.

While HiGHS runs, Python signal handlers cannot run (the interpreter is in C++);
the callback HiGHS calls from its simplex and interior-point loops is Python
code, and a handler that *raises* there (Ctrl-C's ``KeyboardInterrupt``, the
CLI's SIGTERM path) would be raised inside HiGHS, which turns it into a solve
error.  So around every run :func:`guard` installs handlers that only record
the signal in :data:`PENDING` (the flag); the callback (:func:`poll`) sees it
and sets HiGHS's ``user_interrupt``, the run returns ``kInterrupt`` within
milliseconds, the previous handlers are restored and the signal is handed to
them (:func:`redeliver`): the default SIGINT handler raises
``KeyboardInterrupt``, the CLI's raise its own exceptions (exit 130 / 143),
a default SIGTERM ends the process as it would have.

Only the main thread can install handlers; elsewhere (dask workers, threads)
:func:`guard` does nothing and signals keep their normal route.
"""

from __future__ import annotations

__all__ = ["PENDING", "guard", "poll", "redeliver"]

import os
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

#: Signals received while a solver ran (the process-wide flag the callback polls).
PENDING: list[int] = []
_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _record(signum: int, frame: FrameType | None) -> None:
    PENDING.append(signum)


def poll(callback_type: Any, message: Any, data_out: Any, data_in: Any, user_data: Any) -> None:
    """HiGHS interrupt callback: ask the solver to stop when a signal is pending."""
    if PENDING and data_in is not None:
        data_in.user_interrupt = True


@contextmanager
def guard() -> Iterator[dict[int, Any]]:
    """Record SIGINT / SIGTERM in :data:`PENDING` while the block runs; restore after.

    Yields the previous handlers (signal number -> handler); signals that
    were ignored (``SIG_IGN``) or set from C (``None``) are left alone.
    """
    saved: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for s in _SIGNALS:
            prev = signal.getsignal(s)
            if prev is signal.SIG_IGN or prev is None:
                continue
            saved[s] = signal.signal(s, _record)
    try:
        yield saved
    finally:
        for sig, prev in saved.items():
            signal.signal(sig, prev)


def redeliver(saved: dict[int, Any]) -> bool:
    """Hand the pending signals to the handlers ``saved`` by :func:`guard`; clear the flag.

    A raising handler raises here (``KeyboardInterrupt``, the CLI's
    ``Terminated``).  Returns True when a signal was pending and nothing
    raised (a handler that only records it: the caller reports the solve as
    interrupted), or when called outside the main thread while a signal is
    pending (the flag stays set for the main thread's solve to deliver).
    """
    if not PENDING or not saved:  # not the main thread: the signal is the main thread's
        return bool(PENDING) and not saved
    sigs = list(dict.fromkeys(PENDING))
    PENDING.clear()
    for s in sigs:
        prev = saved.get(s)
        if callable(prev):
            prev(s, None)
        elif prev == signal.SIG_DFL:
            if s == signal.SIGINT:
                raise KeyboardInterrupt
            signal.signal(s, signal.SIG_DFL)
            os.kill(os.getpid(), s)  # the default action (SIGTERM: the process ends)
    return True
