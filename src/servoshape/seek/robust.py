"""Robust multi-model seeks: one reference, settle and limit rows imposed on every model."""

from __future__ import annotations

__all__ = ["robust_seek"]

from collections.abc import Sequence
from typing import Any

from ..errors import ParameterError
from ..loops.closed import ClosedLoop
from .problem import SeekResult, seek


def robust_seek(
    loops: Sequence[ClosedLoop], target: Any, settle_band: Any, **options: Any
) -> SeekResult:
    """Design one reference that meets every constraint on every loop.

    The prediction matrices of all loops are stacked (rows per model, shared
    variables ``r``); the bisection over ``k*`` then finds the smallest
    settle sample that all models meet, and the QP minimises the mean energy.

    Parameters
    ----------
    loops : sequence of ClosedLoop
        The models (the first is the nominal one reported in ``y``, ``u``).
    target, settle_band : float or array_like
        As in :func:`~servoshape.seek.seek`.
    **options
        Any other :func:`~servoshape.seek.seek` keyword.

    Returns
    -------
    SeekResult
        With ``model_y`` / ``model_settle`` per model and ``worst_settle_samples``.

    Examples
    --------
    >>> import numpy as np
    >>> from servoshape.lti import DiscreteModel
    >>> def loop(g):
    ...     A = [[1.0, 1.0], [0.0, 1.0]]
    ...     G = DiscreteModel(A, [[0.5 * g], [g]], [[1.0, 0.0]], [[0.0]], 1.0)
    ...     return ClosedLoop.from_plant(G)
    >>> res = robust_seek([loop(1.0)], 4.0, 0.05, u_max=1.0, control_horizon=10, horizon=30)
    >>> res.k_star, len(res.model_settle)
    (4, 1)
    """
    loops = list(loops)
    if not loops:
        msg = "robust_seek needs at least one loop; got an empty list"
        raise ParameterError(msg)
    if "models" in options:
        msg = "robust_seek: pass every model in loops, not models="
        raise ParameterError(msg)
    return seek(loops[0], target, settle_band, models=loops[1:], **options)
