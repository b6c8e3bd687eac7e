"""The minimum-variance bound: the ``m``-step prediction-error variance behind the delay."""

from __future__ import annotations

__all__ = ["MVBound", "mv_bound_from_psd", "mv_bound_from_signal"]

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg as sla
from scipy import signal

from .._io import dataclass_to_dict
from ..errors import ParameterError, check_finite
from .kernel import check_delay

Array = np.ndarray


@dataclass(frozen=True)
class MVBound:
    """Minimum-variance limit behind an ``m``-sample delay.

    Parameters
    ----------
    variance : float
        ``m``-step-ahead prediction-error variance (signal units squared).
    innovation_variance : float
        One-step prediction-error variance ``sigma_e^2``.
    impulse : numpy.ndarray
        First ``m`` coefficients ``h_0 = 1, h_1, ...`` of the monic minimum-phase
        spectral factor, shape (m,).
    delay : int
        ``m``.
    method : str
        ``"ar"`` or ``"spectral"``.
    """

    variance: float
    innovation_variance: float
    impulse: Array
    delay: int
    method: str

    @property
    def three_sigma(self) -> float:
        """``3 sqrt(variance)``."""
        return 3.0 * math.sqrt(self.variance)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`)."""
        return dataclass_to_dict(self)


def mv_bound_from_signal(x: Any, delay: int, *, order: int = 64) -> MVBound:
    """``m``-step prediction-error variance of ``x`` from a long AR (Yule-Walker) model.

    With ``PES = (1 - z^-m Q) PES_o`` (perfect model), the best causal ``Q``
    leaves the ``m``-step-ahead prediction error of the baseline PES: its
    variance ``sigma_e^2 (h_0^2 + ... + h_{m-1}^2)`` is what no causal
    controller behind an ``m``-sample delay can beat.

    Parameters
    ----------
    x : array_like
        The signal (e.g. baseline PES), shape (N,), N >> order.
    delay : int
        ``m >= 1``.
    order : int
        AR order.

    Returns
    -------
    MVBound

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> e = rng.standard_normal(200_000)
    >>> x = signal.lfilter([1.0], [1.0, -0.8], e)
    >>> round(mv_bound_from_signal(x, 2, order=4).variance, 1)  # 1 + 0.8^2
    1.6
    """
    m = check_delay(delay)
    x = np.asarray(check_finite("x", x), float).ravel()
    p = int(order)
    if p < 1 or x.size < 10 * p:
        msg = (
            f"order must be >= 1 and the signal >= 10*order samples; got order={order}, N={x.size}"
        )
        raise ParameterError(msg)
    x = x - x.mean()
    n = x.size
    nfft = 1 << math.ceil(math.log2(2 * n))
    X = np.fft.rfft(x, nfft)
    r = np.fft.irfft(X * np.conj(X), nfft)[: p + 1] / n
    if r[0] <= 0:
        msg = "x is constant; its prediction error is zero"
        raise ParameterError(msg)
    a = sla.solve_toeplitz(r[:p], r[1 : p + 1])
    s2 = float(r[0] - a @ r[1 : p + 1])
    den = np.concatenate([[1.0], -a])
    imp = np.zeros(m)
    imp[0] = 1.0
    h = signal.lfilter([1.0], den, imp)
    return MVBound(float(s2 * np.sum(h * h)), s2, h, m, "ar")


def mv_bound_from_psd(psd: Any, delay: int) -> MVBound:
    """``m``-step prediction-error variance from a two-sided spectrum (cepstral factorisation).

    Kolmogorov-Szego: ``sigma_e^2 = exp(mean log psd)``; the monic
    minimum-phase factor ``H = exp(sum_{k>=1} c_k z^-k)`` from the cepstrum
    ``c`` gives ``h_0..h_{m-1}``.

    Parameters
    ----------
    psd : array_like
        Spectrum on the uniform grid ``w_k = 2 pi k / N``, ``k = 0..N-1``
        (full circle), normalised so that ``var x = mean(psd)``; shape (N,), N even, > 0.
    delay : int
        ``m >= 1``.

    Returns
    -------
    MVBound

    Examples
    --------
    >>> w = 2 * np.pi * np.arange(4096) / 4096
    >>> psd = 1.0 / np.abs(1 - 0.8 * np.exp(-1j * w)) ** 2
    >>> round(mv_bound_from_psd(psd, 2).variance, 9)
    1.64
    """
    m = check_delay(delay)
    S = np.asarray(check_finite("psd", psd), float).ravel()
    N = S.size
    if N < 8 or N % 2 or np.any(S <= 0):
        msg = f"psd must be positive on an even grid of >= 8 points; got N={N}, min={S.min():g}"
        raise ParameterError(msg)
    c = np.fft.ifft(np.log(S)).real
    s2 = float(math.exp(c[0]))
    cc = np.zeros(N)
    # log S = log s2 + log H(z) + log H(1/z): the causal half of the cepstrum is log H
    cc[1 : N // 2] = c[1 : N // 2]
    H = np.exp(np.fft.fft(cc))
    h = np.fft.ifft(H).real[:m]
    return MVBound(float(s2 * np.sum(h * h)), s2, h, m, "spectral")
