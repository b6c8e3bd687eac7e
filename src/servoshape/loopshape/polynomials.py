"""Band polynomials ``A(gamma z^-1)`` and their evaluation from second-order factors.

Polynomials are stored in ascending powers of ``z^-1``.  The helpers with an
underscore are the package's own (evaluated from factors, never expanded
where it matters); :func:`band_polynomial` is the public one.
"""

from __future__ import annotations

__all__ = ["band_polynomial"]

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import check_finite, check_positive

Array = np.ndarray


def _polyval_zinv(coef: Array, zinv: Array) -> Array:
    """Evaluate ``sum_k coef[k] zinv**k`` (ascending powers of z^-1) by Horner."""
    out = np.zeros_like(zinv, dtype=complex)
    for c in coef[::-1]:
        out = out * zinv + c
    return out


def _zinv(freq: Any, fs: float) -> Array:
    f = np.atleast_1d(check_finite("freq", freq)).astype(float)
    return np.asarray(np.exp(-2j * np.pi * f / fs))


def _band_factors(freqs_hz: Sequence[float], gammas: Sequence[float], fs: float) -> list[Array]:
    return [
        np.array([1.0, -2.0 * g * math.cos(2.0 * math.pi * f / fs), g * g])
        for f, g in zip(freqs_hz, gammas, strict=True)
    ]


def _prod(factors: Sequence[Array]) -> Array:
    out = np.array([1.0])
    for fac in factors:
        out = np.convolve(out, fac)
    return out


def band_polynomial(bands_hz: Sequence[float], gamma: float | Sequence[float], fs: float) -> Array:
    """Coefficients of ``A(gamma z^-1) = prod_i (1 - 2 gamma_i cos(w_i) z^-1 + gamma_i^2 z^-2)``.

    Parameters
    ----------
    bands_hz : sequence of float
        Band centre frequencies in Hz, shape (n,).
    gamma : float or sequence of float
        Radius (1 for ``A(z^-1)``, ``alpha`` for ``A(alpha z^-1)``), scalar
        or one per band.
    fs : float
        Sample rate in Hz.

    Returns
    -------
    numpy.ndarray
        Shape (2n + 1,), ascending powers of ``z^-1``.

    Examples
    --------
    >>> band_polynomial([6600.0], 0.5, 26400.0).round(12) + 0.0
    array([1.  , 0.  , 0.25])
    """
    fs = check_positive("fs", fs, unit="Hz")
    bands = [float(b) for b in np.atleast_1d(check_finite("bands_hz", bands_hz))]
    g = np.broadcast_to(np.asarray(check_finite("gamma", gamma), float), (len(bands),))
    return _prod(_band_factors(bands, list(g), fs))
