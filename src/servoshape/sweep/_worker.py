"""The dask worker plugin of local clusters: workers leave SIGINT / SIGTERM to the client.

A terminal's Ctrl-C reaches every process of its process group, the local
cluster's worker processes included; left alone, each prints a traceback.
The workers of a local cluster are stopped by the client that started them,
so they ignore both signals: the plugin sets that up when it is unpickled in
a new worker process (before the worker's event loop installs its own
handler) and again when the worker starts it.
"""

from __future__ import annotations

__all__ = ["QuietWorker"]

import os
import signal
import threading
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin


def _ignore_signals(parent_pid: int) -> None:
    if os.getpid() == parent_pid or threading.current_thread() is not threading.main_thread():
        return  # never in the client process, and only where handlers can be set
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def _restore(parent_pid: int) -> QuietWorker:
    _ignore_signals(parent_pid)
    return QuietWorker(parent_pid)


class QuietWorker(WorkerPlugin):
    """Worker plugin: ignore SIGINT and SIGTERM in worker processes (not in the client)."""

    name = "servoshape-quiet-worker"

    def __init__(self, parent_pid: int | None = None) -> None:
        self.parent_pid = os.getpid() if parent_pid is None else parent_pid

    def __reduce__(self) -> tuple[Any, tuple[int]]:
        return (_restore, (self.parent_pid,))

    def setup(self, worker: Any) -> None:
        """Called by the worker when it starts."""
        _ignore_signals(self.parent_pid)
