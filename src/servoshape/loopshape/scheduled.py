"""A single-band Q re-designed at every sample on a time-varying frequency (bumpless)."""

from __future__ import annotations

__all__ = ["ScheduledQ"]

from typing import Any

import numpy as np

from ..errors import DimensionError, ParameterError, check_finite, check_positive
from .fixed_zeros import parse_b0
from .kernel import check_delay
from .qdesign import _BAND_TOL, _check_bands, _failure_reason, _solve_q, design_q

Array = np.ndarray


class ScheduledQ:
    """Single-band ``Q`` re-designed at every sample on a time-varying frequency.

    ``Q_k = B_Q(z^-1; f_k) / A(alpha z^-1; f_k)`` from :func:`design_q` with
    one band at ``f_k``; the filter runs in direct form II transposed and its
    state is carried across coefficient changes, so switching is bumpless:
    the output right after a change is ``b_0(f_k) u_k + s_1`` with ``s_1``
    built from the past, with no reset transient.  A constant schedule
    reproduces the fixed design exactly.

    Parameters
    ----------
    alpha : float
        Pole radius in (0, 1).
    delay : int
        ``m >= 1``.
    fs : float
        Sample rate (Hz).
    gain : float
        ``k`` in (0, 1].
    b0 : str
        Fixed zeros (:func:`parse_b0`).

    Examples
    --------
    >>> from scipy import signal
    >>> sq = ScheduledQ(0.98, 4, 1000.0)
    >>> u = np.sin(2 * np.pi * 15 * np.arange(50) / 1000)
    >>> y = sq.filter(u, np.full(50, 15.0))
    >>> qd = design_q([15.0], 0.98, 4, 1000.0)
    >>> bool(np.allclose(y, signal.lfilter(qd.q_num, qd.q_den, u), rtol=0, atol=1e-12))
    True
    """

    def __init__(
        self, alpha: float, delay: int, fs: float, *, gain: float = 1.0, b0: str = "1"
    ) -> None:
        self.alpha = float(alpha)
        self.delay = check_delay(delay)
        self.fs = check_positive("fs", fs, unit="Hz")
        self.gain = float(gain)
        self.b0 = parse_b0(b0, fs)
        probe = design_q([fs / 4], self.alpha, self.delay, fs, b0=self.b0, gain=self.gain)
        self._order = max(probe.q_num.size, probe.q_den.size) - 1
        self._state = np.zeros(self._order)
        self._freq = float("nan")
        self._b = np.zeros(self._order + 1)
        self._a = np.zeros(self._order + 1)
        self.coefficient_changes = 0

    def reset(self) -> None:
        """Zero the filter state."""
        self._state[:] = 0.0

    def coefficients(self, freq: float) -> tuple[Array, Array]:
        """``(b, a)`` of ``Q`` at ``freq`` (Hz), padded to the common order.

        One band is always well conditioned, so the per-sample design skips
        the full verification of :func:`design_q` (the probe design at
        construction is verified) and checks only ``|1 - z^-m Q - (1 - k)|``
        at the band.
        """
        bands = _check_bands([freq], self.fs)
        qd = _solve_q(bands, np.array([self.alpha]), self.delay, self.fs, self.b0, self.gain, None)
        err = abs(complex(qd.one_minus_zmq(bands)[0]) - (1.0 - self.gain))
        if not err <= _BAND_TOL:
            raise ParameterError(_failure_reason(qd, float("nan"), err, float(self.alpha)))
        b = np.zeros(self._order + 1)
        a = np.zeros(self._order + 1)
        b[: qd.q_num.size] = qd.q_num
        a[: qd.q_den.size] = qd.q_den
        return b, a

    def step(self, u: float, freq: float) -> float:
        """Filter one sample with ``Q`` designed at ``freq`` (Hz); return the output."""
        if freq != self._freq:
            self._b, self._a = self.coefficients(freq)
            self._freq = float(freq)
            self.coefficient_changes += 1
        b, a, s = self._b, self._a, self._state
        y = b[0] * u + (s[0] if s.size else 0.0)
        n = s.size
        for i in range(n - 1):
            s[i] = s[i + 1] + b[i + 1] * u - a[i + 1] * y
        if n:
            s[n - 1] = b[n] * u - a[n] * y
        return float(y)

    def filter(self, u: Any, freqs: Any) -> Array:
        """Filter a sequence ``u`` with the schedule ``freqs`` (Hz), both shape (N,)."""
        u = np.asarray(check_finite("u", u), float).ravel()
        fr = np.asarray(check_finite("freqs", freqs), float).ravel()
        if fr.size != u.size:
            msg = f"freqs must have one value per sample ({u.size}); got {fr.size}"
            raise DimensionError(msg)
        return np.array([self.step(float(x), float(f)) for x, f in zip(u, fr)])
