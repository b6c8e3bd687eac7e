"""Helpers the built-in task kinds share: cached plant models, SISO simulation, settling."""

from __future__ import annotations

__all__ = ["check_plant", "plant_model", "settle", "simulate_siso"]

import functools
from typing import Any

import numpy as np


@functools.lru_cache(maxsize=64)
def plant_model(plant: str, variant: int, dt: float | None) -> Any:
    """The discrete model of a plant variant, built once per process."""
    from ..plants import resolve_plant

    return resolve_plant(plant).discrete(variant, dt)


def check_plant(plant: str, variant: int) -> None:
    """Raise ``ValueError`` (for pydantic) unless ``variant`` exists for ``plant``."""
    from ..plants import resolve_plant

    p = resolve_plant(plant)  # ParameterError lists the plants; plant files accepted
    if not 0 <= variant < p.n_variants:
        msg = f"variant must be in 0..{p.n_variants - 1} for plant {plant!r}; got {variant}"
        raise ValueError(msg)


def simulate_siso(model: Any, u: np.ndarray, n: int) -> np.ndarray:
    """Output of a SISO discrete model from rest for ``n`` samples of ``u`` (zero-padded)."""
    A, b, c, d = model.A, model.B[:, 0], model.C[0], float(model.D[0, 0])
    x = np.zeros(A.shape[0])
    y = np.empty(n)
    m = u.size
    for k in range(n):
        uk = float(u[k]) if k < m else 0.0
        y[k] = c @ x + d * uk
        x = A @ x + b * uk
    return y


def settle(err: np.ndarray, band: float) -> int:
    """Samples until ``err`` stays within ``band`` (``err.size`` if it never does).

    The one settle rule (:func:`servoshape.metrics.settle_indices`, edge
    tolerance ``SETTLE_RTOL``) applied to the error signal.  A row stores
    ``err.size`` for "never" beside its ``settled`` flag (the store's integer
    column; :data:`~servoshape.metrics.NEVER` would not fit the int16 table
    export of a profile store).
    """
    from ..metrics import NEVER, settle_indices

    n = int(settle_indices(err, 0.0, band))
    return err.size if n == NEVER else n
