"""Task kind ``sleep``: engine diagnostics (scheduling, kill, interrupt and resume)."""

from __future__ import annotations

__all__ = ["SleepParams"]

import os
import time
from pathlib import Path
from typing import Any

import pydantic

from .registry import Params, TaskContext, register_task_kind


class SleepParams(Params):
    """Parameters of the ``sleep`` kind (engine diagnostics: scheduling, kill and resume).

    Sleeps ``seconds`` and returns ``value``; with ``trace_dir`` it first
    writes an empty marker file ``<trace_dir>/<task_id>.<pid>.<ns>.start``
    so that one can count how often each task was started.
    """

    value: float = 0.0
    seconds: float = pydantic.Field(default=0.1, ge=0, le=3600)
    trace_dir: str | None = None


@register_task_kind(
    "sleep",
    SleepParams,
    ["result", "pid"],
    description="diagnostic: sleep and echo a value (optionally trace task starts)",
)
def _sleep_task(p: SleepParams, ctx: TaskContext) -> dict[str, Any]:
    """Sleep, then echo ``value``."""
    if p.trace_dir is not None:
        d = Path(p.trace_dir)
        d.mkdir(parents=True, exist_ok=True)
        (d / f"{ctx.task_id}.{os.getpid()}.{time.time_ns()}.start").touch()
    time.sleep(p.seconds)
    return {"result": p.value, "pid": os.getpid()}
