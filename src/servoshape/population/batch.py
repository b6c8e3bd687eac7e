"""The batched engine: many drawn SISO drives sampled and simulated at once.

The one settle rule stays :func:`servoshape.metrics.settle_indices`;
:func:`settle_samples` is its deprecated ``-1`` form.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np

from ..budget import check_bytes
from ..errors import ParameterError
from ..lti import ContinuousModel, c2d
from ..metrics import NEVER, settle_indices

Array = np.ndarray


def discretize_many(models: Sequence[ContinuousModel], dt: float) -> tuple[Array, Array, Array]:
    """Stacked exact ZOH models ``(A, B, C)`` of shapes (n, s, s), (n, s), (n, s).

    Single-input single-output models with one state count (a family's
    draws); ``D`` must be zero (a sampled plant with a strictly proper model).

    Examples
    --------
    >>> from servoshape.plants import resolve_plant
    >>> from servoshape.population import PlantFamily
    >>> fam = PlantFamily(resolve_plant("zhou2005"))
    >>> A, B, C = discretize_many(fam.draw(2, seed=0), 2e-5)
    >>> A.shape, B.shape
    ((2, 12, 12), (2, 12))
    """
    ds = [c2d(m, dt) for m in models]
    if not ds:
        msg = "discretize_many: models is empty; pass at least one model"
        raise ParameterError(msg)
    n = ds[0].n_states
    for d in ds:
        if d.n_states != n or d.n_inputs != 1 or d.n_outputs != 1 or np.any(d.D != 0.0):
            msg = (
                "discretize_many: every model must be SISO, strictly proper and of one "
                f"state count; got {d.n_outputs}x{d.n_inputs}, {d.n_states} states"
            )
            raise ParameterError(msg)
    return (
        np.stack([d.A for d in ds]),
        np.stack([d.B[:, 0] for d in ds]),
        np.stack([d.C[0] for d in ds]),
    )


def simulate_batch(A: Array, B: Array, C: Array, u: Array) -> Array:
    """Outputs of ``n`` SISO models driven by one input, shape (n, len(u)).

    ``y_i(k) = C_i x_i(k)``, ``x_i(k+1) = A_i x_i(k) + B_i u(k)``, ``x_i(0) = 0``;
    one batched matrix-vector product per sample for all models.

    Examples
    --------
    >>> A = np.array([[[1.0]], [[0.5]]]); B = np.ones((2, 1)); C = np.ones((2, 1))
    >>> simulate_batch(A, B, C, np.ones(3))
    array([[0. , 1. , 2. ],
           [0. , 1. , 1.5]])
    """
    u = np.asarray(u, dtype=float)
    n, s = B.shape
    check_bytes("u", 8.0 * n * u.size, what="batched outputs")
    Y = np.empty((n, u.size))
    x = np.zeros((n, s))
    At = np.ascontiguousarray(np.transpose(A, (0, 2, 1)))
    for k in range(u.size):
        Y[:, k] = np.einsum("ms,ms->m", C, x)
        x = np.matmul(x[:, None, :], At)[:, 0, :] + B * u[k]
    return Y


def settle_samples(Y: Array, target: float, band: float) -> Array:
    """Per row of ``Y``: first sample from which it stays within ``target +- band``.

    The one settle rule (:func:`servoshape.metrics.settle_indices`, edge
    tolerance ``SETTLE_RTOL``).  Deprecated: ``-1`` where the last sample is
    outside (with a ``DeprecationWarning``; ``max`` hides it); call
    :func:`~servoshape.metrics.settle_indices`, which returns
    :data:`~servoshape.metrics.NEVER` there.

    Examples
    --------
    >>> settle_samples(np.array([[0.0, 0.9, 1.0], [0.0, 1.0, 1.0]]), 1.0, 0.2)
    array([1, 1])
    """
    k = settle_indices(Y, target, band, axis=1)
    if np.any(k == NEVER):
        warnings.warn(
            "population.settle_samples: -1 marks a row that never settles, which max() hides; "
            "use servoshape.metrics.settle_indices (NEVER, the worst value) instead; "
            "settle_samples is removed in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
    return np.where(k == NEVER, -1, k)
