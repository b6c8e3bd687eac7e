"""A command verified on fresh drives: in-process, or in chunks on dask.distributed."""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..lti import ContinuousModel
from ..metrics import settle_indices
from .batch import discretize_many, simulate_batch

Array = np.ndarray


def _settle_chunk(
    models: list[ContinuousModel], dt: float, u: Array, target: float, band: float
) -> list[int]:
    A, B, C = discretize_many(models, dt)
    return [int(v) for v in settle_indices(simulate_batch(A, B, C, u), target, band)]


def _verify_dask(
    models: list[ContinuousModel],
    dt: float,
    u: Array,
    target: float,
    eps: float,
    workers: int,
    scheduler: str | None,
) -> list[int]:
    parts = _dask_map(
        _settle_chunk, models, workers, scheduler, dt=dt, u=u, target=target, band=eps
    )
    return [int(s) for part in parts for s in part]


def _dask_map(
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
