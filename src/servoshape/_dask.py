"""Chunks of work on dask.distributed: a local cluster, or a scheduler's address.

The one way the verifications on drawn drives scale out (the population
designs, :mod:`servoshape.drive_yield`); the sweeps have their own engine
(:mod:`servoshape.sweep`), which also stores every task.
"""

from __future__ import annotations

__all__ = ["dask_map"]

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any

from .errors import ParameterError


def dask_map(
    fn: Callable[..., Any], items: Sequence[Any], workers: int, scheduler: str | None, **kw: Any
) -> list[Any]:
    """``fn(chunk, **kw)`` over about ``4 workers`` chunks of ``items`` on dask.distributed.

    A local cluster of ``workers`` processes, or the ``scheduler`` address.
    """
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - optional extra
        msg = "dask.distributed is needed for workers > 1: pip install servoshape[sweep]"
        raise ParameterError(msg) from exc
    size = max(1, math.ceil(len(items) / max(1, 4 * int(workers))))
    chunks = [list(items[i : i + size]) for i in range(0, len(items), size)]
    # the fixed arguments ride in the function (dask would make array keywords tasks)
    task = functools.partial(fn, **kw)
    if scheduler is not None:
        with Client(scheduler) as client:
            return list(client.gather(client.map(task, chunks, pure=False)))
    with (
        LocalCluster(
            n_workers=int(workers), threads_per_worker=1, processes=True, dashboard_address=":0"
        ) as cluster,
        Client(cluster) as client,
    ):
        return list(client.gather(client.map(task, chunks, pure=False)))
