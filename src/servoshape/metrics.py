"""Servo performance metrics: settle time, residual vibration, overshoot, NRPE/RPE, 3 sigma, PSD.

The track-following figures follow the NSS/IEEJ HDD benchmark exactly
(``example1/evperf.m`` and ``PES_PlotTD.m``, macs-lab/NSS-HDD-Benchmark
11e873a; ``shared/reference/hdd-models.md`` section 1.5): PES in % of the
track pitch, samples before 10 ms discarded, the first ``floor(n/S)`` full
revolutions of ``S`` sectors (counted from the first kept sample) give
``RPE`` = per-sector mean over revolutions, ``NRPE = PES - RPE``,
``NRPE 3 sigma = 3 sqrt(mean_sector var_sector)`` (variance with ``ddof=1``,
as MATLAB ``std(.,0,2)``) and ``RPE p-p = max(RPE) - min(RPE)``.
"""

from __future__ import annotations

__all__ = [
    "SETTLE_RTOL",
    "PESMetrics",
    "in_band",
    "overshoot",
    "pes_metrics",
    "residual_pp",
    "settle_index",
    "settle_time",
    "sigma3",
    "spectrum",
]

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import signal

from .errors import DimensionError, ParameterError, check_finite, check_positive

Array = np.ndarray


def _vector(name: str, y: Any) -> Array:
    arr = check_finite(name, y)
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.ndim != 1 or arr.size == 0:
        msg = f"{name} must be a non-empty 1-D signal; got shape {np.shape(y)}"
        raise DimensionError(msg)
    return arr


SETTLE_RTOL = 1e-6
"""Edge tolerance of the settle band, relative to its half-width ``eps``.

A sample is *inside* the band when ``|y - target| <= eps * (1 + SETTLE_RTOL)``.
Optimised seeks put samples exactly on the edge (the LP's band constraint is
active there), where solver round-off (feasibility tolerance 1e-9 on rows
scaled to unit norm) decides the side; one part per million of the band
absorbs it and is far below any physical resolution.  This is the only
definition of "settled" in servoshape: the seek LP's verification, the
sweep, the studies, compare and the CLI all call :func:`settle_index`.
"""


def in_band(y: Any, target: Any, eps: Any) -> Array:
    """Boolean mask of the samples inside the settle band (the one rule, see ``SETTLE_RTOL``).

    Parameters
    ----------
    y : array_like, shape (N,) or (N, n_y)
        Response samples.
    target, eps : float or array_like, shape (n_y,)
        Final value and half-width of the band (``eps > 0``), units of ``y``.

    Examples
    --------
    >>> in_band([0.0, 0.9, 1.1, 1.1 + 1e-12], 1.0, 0.1).tolist()
    [False, True, True, True]
    """
    v = np.asarray(y, dtype=float)
    e = np.asarray(eps, dtype=float)
    return np.asarray(np.abs(v - np.asarray(target, dtype=float)) <= e * (1.0 + SETTLE_RTOL))


def settle_index(y: Any, target: Any, eps: Any, *, start: int = 0) -> int | None:
    """First sample from which ``y`` stays inside the band to its end (``None`` if never).

    Counted from ``start`` (the command's first sample).  ``y`` of shape
    ``(N, n_y)`` settles when every output is inside.  The last sample
    outside decides, so a response must be simulated well past its settle.

    Examples
    --------
    >>> settle_index([0.0, 0.5, 0.95, 1.02, 0.99, 1.0], 1.0, 0.1)
    2
    >>> settle_index([0.0, 0.5, 2.0], 1.0, 0.1) is None
    True
    """
    v = np.asarray(y, dtype=float)
    inside = in_band(v, target, eps)
    if inside.ndim > 1:
        inside = np.all(inside.reshape(inside.shape[0], -1), axis=1)
    if inside.size == 0 or not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    last = int(outside[-1]) + 1 if outside.size else 0
    return max(last - int(start), 0)


def settle_time(
    y: Any, target: float, eps: float, *, dt: float = 1.0, start: int = 0
) -> tuple[int, float]:
    """Settle time into the band ``|y - target| <= eps``: after the last sample outside it.

    The band rule is :func:`in_band` (edge tolerance ``SETTLE_RTOL``).

    Parameters
    ----------
    y : array_like, shape (N,)
        Response samples.
    target : float
        Final value.
    eps : float
        Half-width of the band (> 0), same units as ``y``.
    dt : float
        Sample period in s (for the time in s).
    start : int
        Sample index the command started at (the count starts there).

    Returns
    -------
    samples : int
        First sample (counted from ``start``) from which ``y`` stays inside;
        ``N - start`` if the last sample is outside (never settles).
    seconds : float
        ``samples * dt``.

    Examples
    --------
    >>> settle_time([0.0, 0.5, 0.95, 1.02, 0.99, 1.0], 1.0, 0.1, dt=0.5)
    (2, 1.0)
    """
    v = _vector("y", y)
    e = check_positive("eps", eps)
    dt = check_positive("dt", dt, unit="s")
    k = settle_index(v, float(target), e, start=start)
    n = max(v.size - int(start), 0) if k is None else k
    return n, n * dt


def residual_pp(y: Any, end: int, *, length: int | None = None) -> float:
    """Residual vibration peak-to-peak of ``y`` after the command ends (sample ``end``).

    Parameters
    ----------
    y : array_like, shape (N,)
        Response samples.
    end : int
        First sample after the command.
    length : int, optional
        Number of samples evaluated (default: to the end of ``y``).

    Examples
    --------
    >>> round(residual_pp([0.0, 1.0, 1.2, 0.9, 1.05, 1.0], 2), 12)
    0.3
    """
    v = _vector("y", y)
    k = int(end)
    if not 0 <= k < v.size:
        msg = f"end must be an index in 0..{v.size - 1}; got {end}"
        raise ParameterError(msg)
    seg = v[k:] if length is None else v[k : k + int(length)]
    return float(seg.max() - seg.min())


def overshoot(y: Any, target: float) -> float:
    """Overshoot beyond ``target`` in the direction of the move (>= 0, units of ``y``).

    Examples
    --------
    >>> overshoot([0.0, 5.0, 10.3, 9.9], 10.0)
    0.3000000000000007
    >>> overshoot([0.0, -5.0, -10.2], -10.0)
    0.1999999999999993
    """
    v = _vector("y", y)
    t = float(target)
    sgn = 1.0 if t >= v[0] else -1.0
    return max(float(np.max(sgn * (v - t))), 0.0)


def sigma3(x: Any) -> float:
    """Three standard deviations (``ddof=1``, as MATLAB ``std``).

    Examples
    --------
    >>> sigma3([1.0, -1.0, 1.0, -1.0])
    3.4641016151377544
    """
    v = _vector("x", x)
    if v.size < 2:
        msg = "sigma3 needs at least 2 samples"
        raise ParameterError(msg)
    return 3.0 * float(np.std(v, ddof=1))


@dataclass(frozen=True)
class PESMetrics:
    """NSS track-following figures of one PES record (all in %TP).

    Attributes
    ----------
    nrpe_3sigma, rpe_pp, pes_3sigma, tpe_pp : float
        NRPE 3 sigma, RPE peak-to-peak, PES 3 sigma, total PE peak-to-peak.
    rpe : ndarray, shape (sectors,)
        Repeatable position error per sector.
    nrpe_sigma : ndarray, shape (sectors,)
        Per-sector NRPE standard deviation.
    revolutions : int
        Full revolutions used.
    status : str
    diagnostics : dict
    """

    nrpe_3sigma: float
    rpe_pp: float
    pes_3sigma: float
    tpe_pp: float
    rpe: Array
    nrpe_sigma: Array
    revolutions: int
    status: str = "ok"
    diagnostics: dict[str, Any] = field(default_factory=dict)


def pes_metrics(
    pes: Any,
    *,
    dt: float = 60.0 / 7200.0 / 220.0,
    sectors: int = 220,
    discard: float = 0.01,
    scale: float = 100.0,
) -> PESMetrics:
    """NSS benchmark PES evaluation (``evperf.m``/``PES_PlotTD.m``).

    Parameters
    ----------
    pes : array_like, shape (N,)
        PES in track (sampled at ``dt``, first sample at t = 0).
    dt : float
        Sample period in s.
    sectors : int
        Servo sectors per revolution.
    discard : float
        Samples with ``t < discard`` (s) are dropped (10 ms in the benchmark).
    scale : float
        Multiplier to the reported unit (100: track -> %TP).

    Returns
    -------
    PESMetrics

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> rev = np.sin(2 * np.pi * np.arange(220) / 220) * 0.05
    >>> m = pes_metrics(np.tile(rev, 20) + 0.01 * rng.standard_normal(4400), discard=0.0)
    >>> round(m.rpe_pp, 1), round(m.nrpe_3sigma, 1)
    (10.7, 3.0)
    """
    v = _vector("pes", pes)
    dt = check_positive("dt", dt, unit="s")
    S = int(sectors)
    k0 = math.ceil(float(discard) / dt - 1e-9) if discard > 0 else 0
    x = v[k0:] * float(scale)
    rd = x.size // S
    if rd < 2:
        msg = (
            f"pes needs at least 2 full revolutions of {S} sectors after discarding "
            f"{k0} samples; got {v.size} samples ({rd} revolutions); simulate longer"
        )
        raise ParameterError(msg)
    rev = x[: S * rd].reshape(rd, S)
    rpe = rev.mean(axis=0)
    nrpe_sig = rev.std(axis=0, ddof=1)
    nrpe_3s = 3.0 * math.sqrt(float(np.mean(nrpe_sig**2)))
    return PESMetrics(
        nrpe_3sigma=nrpe_3s,
        rpe_pp=float(rpe.max() - rpe.min()),
        pes_3sigma=3.0 * float(np.std(x, ddof=1)),
        tpe_pp=float(x.max() - x.min()),
        rpe=rpe,
        nrpe_sigma=nrpe_sig,
        revolutions=rd,
        diagnostics={"discarded": k0, "samples": int(x.size)},
    )


def spectrum(
    x: Any, dt: float, *, nperseg: int | None = None, scaling: str = "density"
) -> tuple[Array, Array]:
    """Welch power spectrum (``scipy.signal.welch``, Hann window, 50 % overlap).

    Parameters
    ----------
    x : array_like, shape (N,)
        Signal.
    dt : float
        Sample period in s.
    nperseg : int, optional
        Segment length (default ``min(N, 4096)``).
    scaling : {"density", "spectrum"}
        PSD (units^2/Hz) or power spectrum (units^2).

    Returns
    -------
    freq : ndarray, shape (nf,)
        Hz.
    pxx : ndarray, shape (nf,)

    Examples
    --------
    >>> f, p = spectrum(np.random.default_rng(0).standard_normal(8192), 1e-3)
    >>> round(float(np.sum(p) * (f[1] - f[0])), 1)  # integrates to the variance
    1.0
    """
    v = _vector("x", x)
    dt = check_positive("dt", dt, unit="s")
    if scaling not in ("density", "spectrum"):
        msg = f"scaling must be 'density' or 'spectrum'; got {scaling!r}"
        raise ParameterError(msg)
    n = min(v.size, 4096) if nperseg is None else int(nperseg)
    f, p = signal.welch(v, fs=1.0 / dt, nperseg=n, scaling=scaling)
    return np.asarray(f), np.asarray(p)
