"""Servo performance metrics: settle time, residual vibration, overshoot, NRPE/RPE, 3 sigma, PSD.

The track-following figures follow the NSS/IEEJ HDD benchmark exactly
(``example1/evperf.m`` and ``PES_PlotTD.m``, macs-lab/NSS-HDD-Benchmark
11e873a; ``shared/reference/hdd-models.md`` section 1.5): PES in % of the
track pitch, samples before 10 ms discarded, the first ``floor(n/S)`` full
revolutions of ``S`` sectors (counted from the first kept sample) give
``RPE`` = per-sector mean over revolutions, ``NRPE = PES - RPE``,
``NRPE 3 sigma = 3 sqrt(mean_sector var_sector)`` (variance with ``ddof=1``,
as MATLAB ``std(.,0,2)``) and ``RPE p-p = max(RPE) - min(RPE)``.

Settling (the one rule)
-----------------------
A sample is in the band when ``|y - target| <= eps (1 + SETTLE_RTOL)``
(:func:`in_band`); a response *settles at* ``k`` when it is in the band at
``k`` and at every later sample of the record.  :func:`settle_indices` is the
only implementation (vectorised over a batch); :func:`settle_index` and
:func:`settle_time` wrap it.  Nothing outside this module compares a
response against a band (``tests/test_structure.py`` checks it).

"Never settles" (the last sample of the record is outside the band) has one
encoding per kind of value, and one in JSON:

* integer arrays of settle samples hold :data:`NEVER`, an integer larger than
  any record, so ``max``, ``sort`` and ``k <= k_star`` treat a response that
  never settles as the worst one (never as a settled one);
* a scalar result field (``int | None``) holds ``None``
  (:func:`settle_index`, :func:`worst_settle`); Python refuses to compare
  ``None``, so it cannot be hidden by a ``max`` either;
* JSON holds ``null`` for both (:func:`settle_json`).

The same encoding marks a designed ``k*`` that does not exist (no reference
settles within the horizon).  Where it is used: ``SeekResult.settle_samples``
/ ``model_settle`` / ``worst_settle_samples`` and ``CompareRow``'s settle
samples are ``None``; ``PopulationSeek.settle_samples``, ``SeekTable.k_star``,
``SeekTableCheck.settle_float``/``settle_int16`` and the seek sweep's stored
integer columns hold ``NEVER``.  The profile and simulate sweep rows store
``err.size`` beside an explicit ``settled`` flag (their tables are exported
to int16 C headers, which ``NEVER`` does not fit); that count also sorts
after every settled row.

3 sigma
-------
:func:`sigma3` is the one 3 sigma: ``3 std(x)`` with ``ddof = 1`` (MATLAB
``std``), which is also the atsumi2022 benchmark's definition
(``Simulation_trackfollow.m``: ``3*std(yc)``) and the NSS one
(``PES_PlotTD.m``).
"""

from __future__ import annotations

__all__ = [
    "NEVER",
    "SETTLE_RTOL",
    "PESMetrics",
    "in_band",
    "overshoot",
    "pes_metrics",
    "residual_pp",
    "settle_index",
    "settle_indices",
    "settle_json",
    "settle_time",
    "sigma3",
    "spectrum",
    "worst_settle",
]

import math
import warnings
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
from scipy import signal

from ._io import dataclass_to_dict
from ._moved import renamed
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
sweep, the studies, compare, population, firmware and the CLI all call
:func:`settle_indices` (or its wrappers).
"""

NEVER: Final[int] = 2**62
"""Settle sample of a response that never settles (integer arrays only).

Larger than any record (the sample budget is far below it), so the order is
right: ``max`` over a batch is ``NEVER`` when one response never settles,
``sort`` puts it last and ``NEVER <= k_star`` is False.  ``2**62`` leaves
headroom in ``int64``: ``NEVER + tolerance`` does not wrap.  Scalar result
fields hold ``None`` instead and JSON holds ``null``: convert with
:func:`settle_json` (never write ``NEVER`` itself to a file).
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


def settle_indices(Y: Any, target: Any, eps: Any, *, axis: int = -1, start: int = 0) -> Array:
    """Settle sample of every response of a batch: the one settle rule, vectorised.

    Response ``i`` *settles at* ``k`` when it is inside the band
    (:func:`in_band`, edge tolerance ``SETTLE_RTOL``) at ``k`` and at every
    later sample of its record; the result is the first such ``k``, counted
    from ``start`` (clipped at 0), or :data:`NEVER` when the last sample is
    outside.  The last sample outside decides, so a response must be
    simulated well past its settle.

    Parameters
    ----------
    Y : array_like, shape (..., N, ...)
        Responses; ``axis`` is time (``N`` samples), the other axes are the
        batch.  NaN samples are outside the band.
    target, eps : float or array_like
        Final value and half-width of the band (``eps > 0``; ``inf``: no
        band), units of ``Y``; broadcast against the batch shape (``Y``'s
        shape without ``axis``): one value per response or one for all.
    axis : int
        The time axis of ``Y``.
    start : int
        Sample the command starts at (indices are counted from it).

    Returns
    -------
    ndarray of int64, batch shape
        Settle samples; :data:`NEVER` where a response never settles (an
        empty record never settles).

    Raises
    ------
    DimensionError
        ``Y`` is a scalar, ``axis`` is out of range or ``target``/``eps`` do
        not broadcast against the batch.
    ParameterError
        ``eps`` is not > 0 or ``target`` is not finite.

    Examples
    --------
    >>> Y = [[0.0, 0.5, 0.95, 1.02, 0.99, 1.0], [0.0, 0.5, 1.0, 1.0, 1.0, 2.0]]
    >>> k = settle_indices(Y, 1.0, 0.1)
    >>> k.tolist(), bool(k[1] == NEVER), int(k.max()) == NEVER
    ([2, 4611686018427387904], True, True)
    >>> settle_indices(Y, [1.0, 2.0], [0.1, 1.5]).tolist()  # one band per response
    [2, 1]
    """
    v = np.asarray(Y, dtype=float)
    if v.ndim == 0:
        msg = f"Y must have a time axis; got a scalar {v!r}; pass an array of samples"
        raise DimensionError(msg)
    ax = int(axis)
    if not -v.ndim <= ax < v.ndim:
        msg = f"axis must be in {-v.ndim}..{v.ndim - 1} for Y of shape {v.shape}; got {axis!r}"
        raise DimensionError(msg)
    v = np.moveaxis(v, ax, -1)
    batch = v.shape[:-1]
    t = np.asarray(target, dtype=float)
    e = np.asarray(eps, dtype=float)
    if not np.all(np.isfinite(t)):
        msg = f"target must be finite; got {target!r}; pass the final value of the response"
        raise ParameterError(msg)
    if not np.all(e > 0):
        msg = f"eps must be > 0 (a band half-width, inf: no band); got {eps!r}; pass e.g. 0.1"
        raise ParameterError(msg)
    try:
        t = np.broadcast_to(t, batch)[..., None]
        e = np.broadcast_to(e, batch)[..., None]
    except ValueError:
        msg = (
            f"target (shape {np.shape(target)}) and eps (shape {np.shape(eps)}) must broadcast "
            f"against the batch shape {batch} of Y {np.shape(Y)} (time axis {axis}); pass one "
            "value per response or one for all"
        )
        raise DimensionError(msg) from None
    n = v.shape[-1]
    if n == 0:
        return np.full(batch, NEVER, dtype=np.int64)
    out = ~in_band(v, t, e)
    after = n - np.argmax(out[..., ::-1], axis=-1)  # one past the last sample outside
    k = np.where(out.any(axis=-1), after, 0) - int(start)
    return np.where(out[..., -1], NEVER, np.maximum(k, 0)).astype(np.int64)


def settle_index(y: Any, target: Any, eps: Any, *, start: int = 0) -> int | None:
    """First sample from which ``y`` stays inside the band to its end (``None`` if never).

    A thin wrapper of :func:`settle_indices` (time on axis 0): counted from
    ``start`` (the command's first sample); ``y`` of shape ``(N, n_y)``
    settles when every output is inside (the latest of the outputs), with
    ``target``/``eps`` one value or one per output.

    Examples
    --------
    >>> settle_index([0.0, 0.5, 0.95, 1.02, 0.99, 1.0], 1.0, 0.1)
    2
    >>> settle_index([0.0, 0.5, 2.0], 1.0, 0.1) is None
    True
    """
    k = settle_indices(y, target, eps, axis=0, start=start)
    worst = int(k.max()) if k.size else NEVER
    return None if worst == NEVER else worst


def worst_settle(settles: Any) -> int | None:
    """The latest settle sample of several responses; ``None`` if one of them never settles.

    Parameters
    ----------
    settles : iterable of int or None, or array of int
        Settle samples: ``None`` (scalar fields) or :data:`NEVER` (arrays)
        for a response that never settles.

    Raises
    ------
    ParameterError
        ``settles`` is empty (there is no worst of no response).

    Examples
    --------
    >>> worst_settle([3, 7, 5]), worst_settle([3, None, 5]), worst_settle(np.array([3, NEVER]))
    (7, None, None)
    """
    vals = np.asarray(settles, dtype=object).reshape(-1).tolist()
    if not vals:
        msg = "settles is empty; pass the settle sample of at least one response"
        raise ParameterError(msg)
    worst = max(NEVER if v is None else int(v) for v in vals)
    return None if worst >= NEVER else worst


def settle_json(settles: Any) -> Any:
    """Settle samples for JSON: ``None`` (``null``) for never, plain ``int`` otherwise.

    Accepts a scalar (int, ``None`` or :data:`NEVER`) or an array / nested
    sequence of them; returns an ``int``/``None`` or a (nested) list.

    Examples
    --------
    >>> settle_json(np.array([[2, NEVER], [0, 5]])), settle_json(NEVER), settle_json(None)
    ([[2, None], [0, 5]], None, None)
    """
    if settles is None:
        return None
    arr = np.asarray(settles, dtype=object)
    if arr.ndim == 0:
        v = arr.item()
        return None if v is None or int(v) >= NEVER else int(v)
    return [settle_json(v) for v in arr]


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
        ``N - start`` if the last sample is outside (never settles), with a
        ``DeprecationWarning``: that count reads as a settle sample, and the
        next release returns ``(None, inf)`` instead.  Use
        :func:`settle_index` (``None``) or :func:`settle_indices`
        (:data:`NEVER`) to tell "never" apart.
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
    if k is None:
        n = max(v.size - int(start), 0)
        warnings.warn(
            f"settle_time: the response never settles (its last sample is outside the band "
            f"+-{e:g}); the {n} samples returned are the record, not a settle sample, and the "
            "next release returns (None, inf); use settle_index (None) or settle_indices "
            "(NEVER) to tell 'never' apart",
            DeprecationWarning,
            stacklevel=2,
        )
        return n, n * dt
    return k, k * dt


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
    nrpe_three_sigma, rpe_pp, pes_three_sigma, tpe_pp : float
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

    nrpe_three_sigma: float
    rpe_pp: float
    pes_three_sigma: float
    tpe_pp: float
    rpe: Array
    nrpe_sigma: Array
    revolutions: int
    status: str = "ok"
    diagnostics: dict[str, Any] = field(default_factory=dict)

    nrpe_3sigma = renamed("nrpe_3sigma", "nrpe_three_sigma")
    pes_3sigma = renamed("pes_3sigma", "pes_three_sigma")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`)."""
        return dataclass_to_dict(self)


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
    >>> round(m.rpe_pp, 1), round(m.nrpe_three_sigma, 1)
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
        nrpe_three_sigma=nrpe_3s,
        rpe_pp=float(rpe.max() - rpe.min()),
        pes_three_sigma=sigma3(x),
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
