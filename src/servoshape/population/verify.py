"""A command verified on fresh drives: in-process, or in chunks on dask.distributed."""

from __future__ import annotations

import numpy as np

from .._dask import dask_map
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
    parts = dask_map(_settle_chunk, models, workers, scheduler, dt=dt, u=u, target=target, band=eps)
    return [int(s) for part in parts for s in part]
