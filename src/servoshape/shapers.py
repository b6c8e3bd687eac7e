"""Impulse shapers and shape filters realised exactly at the sample rate.

Families (``shared/reference/input-shaping.md`` sections 1.2, 4, 6):

* ZV, ZVD, ZVDD, ... (:func:`zvd_n`, any number of D), MZV;
* EI (any ``v_tol``), 2- and 3-hump EI;
* the negative unity-magnitude shaper UM-ZV (:func:`negative`);
* specified insensitivity (:func:`si`): a small LP over taps on the sample grid;
* OATF (Magee & Book): three taps at 0, D, 2D samples, zeros on the mode poles;
* the continuous rectangle-based shape filter (Zhou & Misawa): the exponentially
  weighted rectangle ``e^{-zeta w t}`` over one damped period, and its
  self-convolutions;
* multi-mode convolution (:func:`convolve`).

Every filter carries its continuous form (impulses, or a rectangle) and its
sampled taps at ``dt``.  An impulse between two samples is split linearly
between the neighbouring taps; the taps are then the closest (2-norm) to
that split with DC gain exactly 1 and the sampled residual at the design
mode equal to the continuous design's (exactly zero for zero-placing designs,
with the zero's multiplicity for ZV-D^n; ``v_tol`` for EI and 3-hump EI).
For every positive family the fit is constrained: a non-negative
least-squares problem with those conditions as equality constraints (DAQP,
then an exact polish on the free taps), so the taps are >= 0 and a shaped
command never leaves the limits of the command it shapes.  Only
:func:`negative` (and :func:`oatf` with a short ``delay_samples``) has
negative taps.  The EI family is solved from its residual equations, so the
sampled taps converge to it (``V`` within 1e-3 over the band from 400
samples per period on).  Tap counts are checked against the samples budget
(:mod:`servoshape.budget`) before anything is built; every parameter error is
a one-line :class:`~servoshape.errors.ParameterError` naming the parameter.

Residual vibration (reference section 6.1): for impulses ``(A_i, t_i)``,
``V = e^{-zeta w t_n} |sum A_i e^{zeta w t_i} e^{j w_d t_i}| / sum A``; for taps
``h_k`` the z-domain version ``V = |z_p^{L-1}| |sum h_k z_p^{-k}| / sum h`` with
``z_p = exp((-zeta w + j w_d) dt)``.  Convolved filters multiply their ``V``.
"""

from __future__ import annotations

__all__ = [
    "ShapeFilter",
    "convolve",
    "ei",
    "ei_hump",
    "mzv",
    "negative",
    "oatf",
    "parse_shaper_spec",
    "rect",
    "si",
    "zv",
    "zvd",
    "zvd_n",
    "zvdd",
]

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import brentq

from .budget import check_bytes, check_samples
from .errors import InfeasibleError, ParameterError, SolverError, check_finite, check_positive

Array = np.ndarray


# --------------------------------------------------------------------------- continuous forms
@dataclass(frozen=True)
class _Impulses:
    amplitudes: Array  # normalised to sum 1
    times: Array  # s, ascending, times[0] == 0

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def residual(self, freq: Array, zeta: float) -> Array:
        w = 2 * np.pi * np.asarray(freq, dtype=float)[..., None]
        wd = w * math.sqrt(1.0 - zeta * zeta)
        t = self.times
        terms = self.amplitudes * np.exp(-zeta * w * (t[-1] - t)) * np.exp(1j * wd * t)
        return np.asarray(np.abs(terms.sum(axis=-1)) / self.amplitudes.sum())


@dataclass(frozen=True)
class _Rect:
    freq: float  # design Hz
    zeta: float
    order: int = 1

    @property
    def period(self) -> float:
        return 1.0 / (self.freq * math.sqrt(1.0 - self.zeta**2))

    @property
    def duration(self) -> float:
        return self.order * self.period

    def residual(self, freq: Array, zeta: float) -> Array:
        T = self.period
        c = 2 * np.pi * self.freq * self.zeta
        w = 2 * np.pi * np.asarray(freq, dtype=float)
        wd = w * math.sqrt(1.0 - zeta * zeta)
        b = -c + zeta * w + 1j * wd
        with np.errstate(invalid="ignore", divide="ignore"):
            integ = np.where(np.abs(b) * T > 1e-12, np.expm1(b * T) / b, T)
        area = -math.expm1(-c * T) / c if c * T > 1e-12 else T
        v = np.exp(-zeta * w * T) * np.abs(integ) / area
        return np.asarray(v**self.order)


_Component = _Impulses | _Rect


def _true_zeta(zeta: Any) -> float:
    """A true damping ratio for evaluating ``V``: finite, ``0 <= zeta < 1``."""
    try:
        z = float(zeta)
    except (TypeError, ValueError) as exc:
        msg = f"zeta must be a number in [0, 1); got {zeta!r}"
        raise ParameterError(msg) from exc
    if not (math.isfinite(z) and 0.0 <= z < 1.0):
        msg = f"zeta must satisfy 0 <= zeta < 1 (damping ratio of the mode); got {zeta!r}"
        raise ParameterError(msg)
    return z


def _wd(freq: float, zeta: float) -> tuple[float, float]:
    w = 2 * math.pi * freq
    return w, w * math.sqrt(1.0 - zeta * zeta)


def _sp(freq: float, zeta: float) -> complex:
    w, wd = _wd(freq, zeta)
    return complex(-zeta * w, wd)


# --------------------------------------------------------------------------- result
@dataclass(frozen=True)
class ShapeFilter:
    """A shape filter: continuous design plus its exact sampled taps.

    Attributes
    ----------
    name : str
        Family and parameters, e.g. ``"zvd(1000Hz,0.02)"``.
    dt : float
        Sample period of the taps (s).
    taps : ndarray, shape (L,)
        FIR taps at ``k dt``; ``sum(taps) == 1`` (to round-off), every tap >= 0
        except for the negative shaper.
    amplitudes, times : ndarray or None
        Impulse form (amplitudes summing to 1, times in s) where one exists
        (``None`` for filters containing a rectangle or designed on the grid).
    modes : tuple of (float, float)
        Design modes ``(freq Hz, zeta)``.
    v_tol : float or None
        Design tolerance for EI/SI families.
    status : str
        ``"ok"``.
    diagnostics : dict
        Correction size, design residuals, minimum tap.
    """

    name: str
    dt: float
    taps: Array
    amplitudes: Array | None
    times: Array | None
    modes: tuple[tuple[float, float], ...]
    components: tuple[_Component, ...] = field(repr=False, default=())
    v_tol: float | None = None
    status: str = "ok"
    diagnostics: dict[str, Any] = field(default_factory=dict)

    @property
    def samples(self) -> int:
        """Number of taps ``L``."""
        return int(self.taps.size)

    @property
    def duration(self) -> float:
        """Continuous design duration (s): last impulse time or rectangle length(s)."""
        if self.components:
            return float(sum(c.duration for c in self.components))
        return self.sampled_duration

    @property
    def sampled_duration(self) -> float:
        """Duration of the taps ``(L - 1) dt`` (s)."""
        return (self.samples - 1) * self.dt

    @property
    def dc_gain(self) -> float:
        """``sum(taps)`` (1 by construction)."""
        return float(self.taps.sum())

    def residual(self, freq: Any, zeta: float | None = None) -> Array:
        """Continuous-design residual vibration ``V(freq, zeta)``.

        Parameters
        ----------
        freq : array_like
            Mode frequencies (Hz).
        zeta : float, optional
            True damping ratio (default: the first design mode's).

        Examples
        --------
        >>> f = zv(100.0, 0.0, dt=1e-4)
        >>> float(f.residual(100.0)) < 1e-12
        True
        """
        z = self.modes[0][1] if zeta is None else _true_zeta(zeta)
        fr = np.asarray(check_finite("freq", freq), dtype=float)
        if not self.components:
            return self.residual_sampled(fr, z)
        out = np.ones_like(fr)
        for c in self.components:
            out = out * c.residual(fr, z)
        return out

    def residual_sampled(self, freq: Any, zeta: float | None = None) -> Array:
        """Residual vibration of the sampled taps (z-domain), same normalisation.

        Examples
        --------
        >>> f = zv(123.0, 0.05, dt=1e-3)
        >>> float(f.residual_sampled(123.0)) < 1e-12
        True
        """
        z = self.modes[0][1] if zeta is None else _true_zeta(zeta)
        fr = np.asarray(check_finite("freq", freq), dtype=float)
        w = 2 * np.pi * fr[..., None]
        s = -z * w + 1j * w * math.sqrt(1.0 - z * z)
        k = np.arange(self.samples)
        r = np.exp(s * (self.samples - 1 - k) * self.dt)
        return np.asarray(np.abs((r * self.taps).sum(axis=-1)) / self.taps.sum())

    def insensitivity(
        self,
        v_tol: float = 0.05,
        *,
        mode: int = 0,
        zeta: float | None = None,
        sampled: bool = False,
        hump_tol: float = 0.01,
    ) -> tuple[float, float] | None:
        """Band ``(f_lo, f_hi)`` in Hz around a design mode where ``V <= v_tol (1 + hump_tol)``.

        The edges are refined by Brent root finding.  ``None`` if ``V`` at
        the design frequency already exceeds the threshold.

        Examples
        --------
        >>> lo, hi = zvd(1000.0, 0.0, dt=1e-6).insensitivity(0.05)
        >>> round(lo), round(hi)
        (856, 1144)
        """
        m = _count("mode", mode, 0, len(self.modes) - 1)
        f0, z0 = self.modes[m]
        z = z0 if zeta is None else _true_zeta(zeta)
        vt = _num("v_tol", v_tol)
        if not 0.0 < vt < 1.0:
            msg = f"v_tol must be in (0, 1) (a fraction, 0.05 = 5 %); got {vt!r}"
            raise ParameterError(msg)
        ht = _num("hump_tol", hump_tol)
        if ht < 0.0:
            msg = f"hump_tol must be >= 0 (relative allowance above v_tol); got {ht!r}"
            raise ParameterError(msg)
        thr = vt * (1.0 + ht)

        def g(x: float) -> float:
            fn = self.residual_sampled if sampled else self.residual
            return float(fn(np.array([x * f0]), z)[0]) - thr

        if g(1.0) > 0:
            return None
        grid = np.linspace(1.0, 3.0, 2001)
        fn = self.residual_sampled if sampled else self.residual
        vh = fn(grid * f0, z) - thr
        above = np.nonzero(vh > 0)[0]
        hi = 3.0 if above.size == 0 else brentq(g, grid[above[0] - 1], grid[above[0]], xtol=1e-12)
        grid = np.linspace(1.0, 0.02, 2001)
        vl = fn(grid * f0, z) - thr
        above = np.nonzero(vl > 0)[0]
        lo = 0.02 if above.size == 0 else brentq(g, grid[above[0]], grid[above[0] - 1], xtol=1e-12)
        return float(lo * f0), float(hi * f0)

    def to_dict(self) -> dict[str, Any]:
        """The CLI's JSON keys."""
        band = self.insensitivity(0.05)
        f0 = self.modes[0][0]
        if self.amplitudes is not None and self.times is not None:
            amps, times = self.amplitudes, self.times
        else:
            amps, times = self.taps, np.arange(self.samples) * self.dt
        return {
            "name": self.name,
            "taps": self.taps,
            "amplitudes": amps,
            "times": times,
            "duration": self.duration,
            "sampled_duration": self.sampled_duration,
            "residual_at_design": [
                float(self.residual_sampled(np.array([f]), z)[0]) for f, z in self.modes
            ],
            "insensitivity_5pct": None
            if band is None
            else {"f_lo": band[0], "f_hi": band[1], "width": (band[1] - band[0]) / f0},
        }

    def plot(self, path: str | Path | None = None, *, fmax_ratio: float = 3.0) -> Any:
        """Plot ``V(f)`` of the impulse/continuous form and of the sampled taps.

        Returns the matplotlib figure; saves it to ``path`` when given.
        """
        import matplotlib.pyplot as plt

        f0 = self.modes[0][0]
        fmax = min(fmax_ratio * max(f for f, _ in self.modes), 0.5 / self.dt)
        f = np.linspace(1e-3 * f0, fmax, 1500)
        fig, ax = plt.subplots(figsize=(6.4, 3.6))
        if self.components:
            ax.plot(f, 100 * self.residual(f), label="continuous design")
        ax.plot(f, 100 * self.residual_sampled(f), "--", label=f"sampled taps (dt={self.dt:g} s)")
        for fm, _ in self.modes:
            ax.axvline(fm, color="0.6", lw=0.8)
        ax.axhline(5.0, color="r", lw=0.8, ls=":")
        ax.set(xlabel="mode frequency (Hz)", ylabel="residual vibration V (%)", title=self.name)
        ax.set_yscale("log")
        ax.set_ylim(1e-3, 200)
        ax.legend()
        fig.tight_layout()
        if path is not None:
            from ._io import atomic_open

            with atomic_open(path, "wb") as fh:
                fig.savefig(fh, format="png", dpi=110)
            plt.close(fig)
        return fig


# --------------------------------------------------------------------------- realisation
ZETA_MAX = 0.99
"""Largest damping ratio any family accepts (as Klipper's ``max_damping_ratio``)."""


def _num(name: str, value: Any) -> float:
    """``value`` as a finite float, or a one-line ParameterError naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError) as exc:
        msg = f"{name} must be a finite number; got {value!r}; pass a number"
        raise ParameterError(msg) from exc
    if not math.isfinite(v):
        msg = f"{name} must be finite (no NaN or inf); got {v!r}; pass a finite number"
        raise ParameterError(msg)
    return v


def _count(name: str, value: Any, lo: int, hi: int | None = None) -> int:
    """``value`` as a whole number in ``[lo, hi]``, or a ParameterError naming ``name``."""
    v = _num(name, value)
    if v != math.floor(v) or v < lo or (hi is not None and v > hi):
        rng = f">= {lo}" if hi is None else f"in {lo}..{hi}"
        msg = f"{name} must be a whole number {rng}; got {value!r}"
        raise ParameterError(msg)
    return int(v)


def _check_mode(
    freq: float,
    zeta: float,
    dt: float,
    *,
    family: str,
    periods: float,
    zeta_max: float = ZETA_MAX,
) -> tuple[float, float, float]:
    """Validate a design mode and sample period; check the filter's size before building it.

    ``periods`` bounds the filter's length in damped periods, so the number
    of taps ``periods T_d / dt`` is checked against the samples budget
    (:func:`servoshape.budget.check_samples`) before anything is allocated.
    """
    f = check_positive("freq", _num("freq", freq), unit="Hz")
    z = _num("zeta", zeta)
    if not 0.0 <= z <= zeta_max:
        msg = (
            f"zeta must satisfy 0 <= zeta <= {zeta_max:g} for {family} (damping ratio of the "
            f"mode); got {z!r}; pass a damping ratio in that range"
        )
        raise ParameterError(msg)
    d = check_positive("dt", _num("dt", dt), unit="s")
    if f * d >= 0.5:
        msg = (
            f"freq={f:g} Hz is at or above the Nyquist frequency {0.5 / d:g} Hz for dt={d:g} s; "
            "use a smaller dt or a lower mode"
        )
        raise ParameterError(msg)
    with np.errstate(over="ignore"):
        n = periods / (f * math.sqrt(1.0 - z * z)) / d + 3.0
    check_samples(
        "freq",
        n,
        what=f"{family} taps ({periods:g} damped periods at dt={d:g} s)",
        fix="raise freq or dt",
    )
    return f, z, d


_Zero = tuple[complex, int, complex]  # discrete pole exponent s_p, multiplicity, target


def _constraint_rows(n: int, dt: float, zeros: list[_Zero]) -> tuple[Array, Array]:
    """Rows M, b of ``sum h = 1`` and the zero conditions, as real equations."""
    k = np.arange(n)
    rows = [np.ones(n)]
    rhs = [1.0]
    for sp, mult, target in zeros:
        r = np.exp(sp * (n - 1 - k) * dt)
        x = (k - (n - 1) / 2.0) / max(n, 1)
        for j in range(mult):
            row = r * x**j
            t = target if j == 0 else 0.0
            rows += [row.real, row.imag]
            rhs += [t.real, t.imag]
    return np.array(rows), np.array(rhs)


_EQ_TOL = 1e-12  # constraint error accepted after the exact polish (rows are O(1))


def _eq_ls(h0: Array, M: Array, b: Array) -> Array:
    """Closest point to ``h0`` (2-norm) on ``M x = b`` (minimum-norm correction)."""
    delta, *_ = np.linalg.lstsq(M, b - M @ h0, rcond=None)
    return np.asarray(h0 + delta)


def _nn_eq_ls(h0: Array, M: Array, b: Array) -> Array | None:
    """``argmin ||x - h0||`` subject to ``M x = b`` and ``x >= 0`` (DAQP), polished exactly.

    DAQP (dual active set) finds the active set; the free taps are then
    recomputed by an exact equality-constrained least-squares step, so the
    equations hold to round-off.  ``None`` if infeasible.
    """
    import daqp

    n, m = h0.size, M.shape[0]
    bu = np.concatenate([np.full(n, 1e30), b])
    bl = np.concatenate([np.zeros(n), b])
    sense = np.concatenate([np.zeros(n, dtype=np.int32), np.full(m, 5, dtype=np.int32)])
    x, _f, flag, _info = daqp.solve(
        np.eye(n),
        np.ascontiguousarray(-h0),
        np.ascontiguousarray(M),
        bu,
        bl,
        sense,
        primal_tol=1e-12,
        iter_limit=20000,
    )
    if flag not in (1, 2):
        return None
    x = np.asarray(x, dtype=float)
    free = x > 1e-14 * max(1.0, float(np.max(np.abs(x))))
    for _ in range(2 * n):
        out = np.zeros(n)
        if not free.any():
            return None
        out[free] = _eq_ls(h0[free], M[:, free], b)
        if out.min() >= 0.0:
            return out if float(np.max(np.abs(M @ out - b))) < _EQ_TOL else None
        free &= out > 0.0
    return None


def _fit_taps(
    h0: Array, support: Array, dt: float, zeros: list[_Zero], *, nonneg: bool = True
) -> Array:
    """Taps closest to ``h0`` on ``support`` with ``sum h = 1`` and the zero conditions exact.

    The minimum-norm correction is tried first (it is the answer whenever it
    keeps every tap >= 0); for a positive shaper (``nonneg``) whose correction
    would make a tap negative the fit is the non-negative least-squares
    problem with the sum and the zero conditions as equality constraints.
    Without enough free taps the support grows: first to every tap of the
    filter's length, then one more tap at the end at a time (a non-negative
    filter with a zero of multiplicity ``m`` on a damped pole needs about
    ``m / 2`` damped periods, so the shortest sampled one can be a few taps
    longer than the continuous design).
    """
    h = np.asarray(h0, dtype=float).copy()
    n = h.size
    sup = np.array(sorted({int(i) for i in support}))
    err = math.inf
    for _ in range(40):
        M, b = _constraint_rows(n, dt, zeros)
        trial = h.copy()
        trial[sup] = _eq_ls(h[sup], M[:, sup], b)
        err = float(np.max(np.abs(M @ trial - b)))
        if err < _EQ_TOL and (not nonneg or trial.min() >= 0.0):
            return trial
        if err < _EQ_TOL:
            x = _nn_eq_ls(h[sup], M[:, sup], b)
            if x is not None:
                out = h.copy()
                out[sup] = x
                return out
            if sup.size < n:  # free every tap of the filter's length
                sup = np.arange(n)
                continue
        # not enough freedom: one more tap at the end
        h = np.concatenate([h, [0.0]])
        n += 1
        sup = np.concatenate([sup, [n - 1]])
    msg = (
        f"could not place the sampled zero exactly with non-negative taps (constraint error "
        f"{err:.2e}); use a smaller dt"
    )
    raise SolverError(msg)


def _from_impulses(
    name: str,
    amps: Array,
    times: Array,
    dt: float,
    modes: tuple[tuple[float, float], ...],
    zeros: list[tuple[float, float, int]],
    *,
    match_residual: bool = False,
    v_tol: float | None = None,
    nonneg: bool = True,
) -> ShapeFilter:
    """Build a ShapeFilter from an impulse design: split, then fit exactly.

    Each impulse is split linearly between its two neighbouring samples;
    :func:`_fit_taps` then makes the DC gain 1 and puts the sampled residual
    at each design mode on the continuous design's (zero for zero-placing
    designs, with the zero's multiplicity; the design's complex residual
    with ``match_residual``), keeping the taps >= 0 for positive shapers.
    """
    amps = np.asarray(amps, dtype=float)
    amps = amps / amps.sum()
    times = np.asarray(times, dtype=float)
    times = times - times[0]
    pos = times / dt
    base = np.floor(pos + 1e-9).astype(int)
    frac = np.clip(pos - base, 0.0, 1.0)
    frac[frac < 1e-9] = 0.0
    n = int(np.max(base + (frac > 0))) + 1
    h0 = np.zeros(n)
    support: list[int] = []
    for a, k, f in zip(amps, base, frac):
        h0[k] += a * (1.0 - f)
        support.append(int(k))
        if f > 0:
            h0[k + 1] += a * f
            support.append(int(k + 1))
    comp = _Impulses(amps, times)
    zc: list[_Zero] = []
    for f0, z0, mult in zeros:
        target = 0j
        if match_residual:
            # the taps reproduce the continuous design's residual at the mode:
            # same modulus (V), phase moved to the sampled end time
            sp = _sp(f0, z0)
            t = times
            q = complex(np.sum(amps * np.exp(sp * (t[-1] - t))))
            target = q * complex(np.exp(1j * sp.imag * ((n - 1) * dt - t[-1])))
        zc.append((_sp(f0, z0), mult, target))
    h = _fit_taps(h0, np.array(support), dt, zc, nonneg=nonneg)
    return ShapeFilter(
        name=name,
        dt=dt,
        taps=h,
        amplitudes=amps,
        times=times,
        modes=modes,
        components=(comp,),
        v_tol=v_tol,
        diagnostics={
            "correction_norm": float(
                np.linalg.norm(h[: h0.size] - h0) + np.linalg.norm(h[h0.size :])
            ),
            "min_tap": float(h.min()),
        },
    )


# --------------------------------------------------------------------------- families
ZVD_N_MAX = 10
"""Most derivative constraints :func:`zvd_n` accepts (the zero's multiplicity is ``n + 1``)."""


def zvd_n(freq: float, zeta: float, n: int, *, dt: float) -> ShapeFilter:
    """ZV followed by ``n`` derivative constraints: ZV (n=0), ZVD (1), ZVDD (2), ...

    Impulses ``binom(n+1, j) K^j`` at ``j T_d / 2`` with ``K = e^{-zeta pi / sqrt(1-zeta^2)}``;
    the sampled taps get a zero of multiplicity ``n + 1`` on the discrete pole.

    Parameters
    ----------
    freq : float
        Mode frequency (Hz).
    zeta : float
        Damping ratio (0 <= zeta < 1).
    n : int
        Number of D (derivative) constraints, ``0 <= n <= ZVD_N_MAX`` (10).
    dt : float
        Sample period (s).

    Examples
    --------
    >>> f = zvd_n(1000.0, 0.0, 2, dt=1e-5)
    >>> f.amplitudes.round(3).tolist(), round(f.duration * 1000, 6)
    ([0.125, 0.375, 0.375, 0.125], 1.5)
    """
    n = _count("n (number of D constraints)", n, 0, ZVD_N_MAX)
    f, z, d = _check_mode(freq, zeta, dt, family=f"zv{'d' * n}", periods=(n + 1) / 2)
    df = math.sqrt(1 - z * z)
    K = math.exp(-z * math.pi / df)
    td = 1.0 / (f * df)
    j = np.arange(n + 2)
    amps = np.array([math.comb(n + 1, int(i)) for i in j]) * K**j
    label = "zv" if n == 0 else "zv" + "d" * n
    return _from_impulses(
        f"{label}({f:g}Hz,{z:g})", amps, j * td / 2, d, ((f, z),), [(f, z, n + 1)]
    )


def zv(freq: float, zeta: float, *, dt: float) -> ShapeFilter:
    """Zero-vibration shaper: ``[1, K]`` at ``[0, T_d/2]``.

    Examples
    --------
    >>> zv(100.0, 0.0, dt=1e-3).amplitudes.tolist()
    [0.5, 0.5]
    """
    return zvd_n(freq, zeta, 0, dt=dt)


def zvd(freq: float, zeta: float, *, dt: float) -> ShapeFilter:
    """ZVD shaper ``[1, 2K, K^2]`` at ``[0, T_d/2, T_d]``.

    Examples
    --------
    >>> zvd(100.0, 0.0, dt=1e-3).amplitudes.tolist()
    [0.25, 0.5, 0.25]
    """
    return zvd_n(freq, zeta, 1, dt=dt)


def zvdd(freq: float, zeta: float, *, dt: float) -> ShapeFilter:
    """ZVDD shaper (4 impulses over 1.5 T_d).

    Examples
    --------
    >>> zvdd(100.0, 0.0, dt=1e-3).samples
    16
    """
    return zvd_n(freq, zeta, 2, dt=dt)


def mzv(freq: float, zeta: float, *, dt: float) -> ShapeFilter:
    """Modified ZV: ``[1-1/sqrt2, (sqrt2-1)K', (1-1/sqrt2)K'^2]`` at ``[0, 0.375, 0.75] T_d``.

    ``K' = exp(-0.75 zeta pi / sqrt(1-zeta^2))`` (reference section 1.2).

    Examples
    --------
    >>> round(mzv(100.0, 0.0, dt=1e-5).duration * 100, 6)
    0.75
    """
    f, z, d = _check_mode(freq, zeta, dt, family="mzv", periods=0.75)
    df = math.sqrt(1 - z * z)
    K = math.exp(-0.75 * z * math.pi / df)
    r = 1 - 1 / math.sqrt(2)
    amps = np.array([r, (math.sqrt(2) - 1) * K, r * K * K])
    td = 1.0 / (f * df)
    return _from_impulses(
        f"mzv({f:g}Hz,{z:g})", amps, np.array([0.0, 0.375, 0.75]) * td, d, ((f, z),), [(f, z, 1)]
    )


V_TOL_MIN = 1e-3
"""Smallest tolerated residual of the EI and SI families (0.1 %)."""


def _check_vtol(v_tol: float) -> float:
    v = _num("v_tol", v_tol)
    if not V_TOL_MIN <= v < 0.5:
        msg = f"v_tol must be in [{V_TOL_MIN:g}, 0.5) (a fraction, 0.05 = 5 %); got {v}"
        raise ParameterError(msg)
    return v


EI_ZETA_MAX = {1: 0.4, 2: 0.3, 3: 0.2}
"""Largest damping ratio of the EI (1 hump), 2-hump and 3-hump EI designs."""

_EI_ZEROS = {1: 2, 2: 2, 3: 4}  # frequencies where V = 0 (the 2-hump design's own zero aside)
_EI_SIDE_HUMPS = {1: 0, 2: 2, 3: 2}  # humps away from the design frequency


def _ei_undamped(humps: int, v: float) -> Array:
    """Singhose's undamped EI-family amplitudes (impulses every half period)."""
    if humps == 1:
        return np.array([(1 + v) / 4, (1 - v) / 2, (1 + v) / 4])
    if humps == 2:
        X = (v * v * (math.sqrt(1 - v * v) + 1)) ** (1.0 / 3.0)
        a1 = (3 * X * X + 2 * X + 3 * v * v) / (16 * X)
        return np.array([a1, 0.5 - a1, 0.5 - a1, a1])
    a1 = (1 + 3 * v + 2 * math.sqrt(2 * v * (v + 1))) / 16
    a2 = (1 - v) / 4
    return np.array([a1, a2, 1 - 2 * (a1 + a2), a2, a1])


def _ei_equations(x: Array, humps: int, v: float, z: float) -> tuple[Array, Array]:
    """Residual equations of the damped EI-family design and their Jacobian.

    Unknowns (frequency 1 Hz, times in s = periods of ``1/f``): amplitudes
    ``A_0..A_{n-1}``, times ``t_1..t_{n-1}`` (``t_0 = 0``), the frequencies
    (in units of ``f``) of the zeros and of the side humps.  Equations:
    ``sum A = 1``; ``P(r) = 0`` (real and imaginary part) at each zero;
    ``|P(r)| = v`` and ``d|P|^2/dr = 0`` at each hump (the design frequency
    is a hump of EI and 3-hump EI, a zero of 2-hump EI); ``P(r) =
    sum A_i exp(2 pi r (zeta (t_i - t_n) + j sqrt(1 - zeta^2) t_i))`` is the
    residual of section 6.1 at the design damping.
    """
    n = humps + 2
    nz = _EI_ZEROS[humps]
    A = x[:n]
    t = np.concatenate([[0.0], x[n : 2 * n - 1]])
    rz = x[2 * n - 1 : 2 * n - 1 + nz]
    rh = x[2 * n - 1 + nz :]
    nv = x.size
    w0 = 2 * math.pi
    df = math.sqrt(1 - z * z)
    c = w0 * (z * (t - t[-1]) + 1j * df * t)
    dc = np.zeros((n, n - 1), dtype=complex)  # d c_i / d t_k, k = 1..n-1
    dc[np.arange(1, n), np.arange(n - 1)] += w0 * (z + 1j * df)
    dc[:, n - 2] += -w0 * z

    def block(r: Array, cols: Array | None) -> tuple[Array, Array, Array, Array]:
        E = np.exp(np.outer(r, c))
        P, D = E @ A, (E * c) @ A
        m = r.size
        dP = np.zeros((m, nv), dtype=complex)
        dD = np.zeros((m, nv), dtype=complex)
        dP[:, :n], dD[:, :n] = E, E * c
        dP[:, n : 2 * n - 1] = (E * A * r[:, None]) @ dc
        dD[:, n : 2 * n - 1] = (E * A * (1 + np.outer(r, c))) @ dc
        if cols is not None:
            dP[np.arange(m), cols] = D
            dD[np.arange(m), cols] = (E * c * c) @ A
        return P, D, dP, dD

    F: list[Array] = [np.array([A.sum() - 1.0])]
    J: list[Array] = [np.concatenate([np.ones(n), np.zeros(nv - n)])[None, :]]
    zc = 2 * n - 1 + np.arange(nz)
    hc = 2 * n - 1 + nz + np.arange(rh.size)
    r_zero, c_zero = rz, zc
    r_hump, c_hump = rh, hc
    if humps == 2:
        r_zero, c_zero = np.concatenate([rz, [1.0]]), np.concatenate([zc, [-1]])
    else:
        r_hump, c_hump = np.concatenate([rh, [1.0]]), np.concatenate([hc, [-1]])
    for r, cols, kind in ((r_zero, c_zero, "zero"), (r_hump, c_hump, "hump")):
        P, D, dP, dD = block(r, None)
        rows = np.nonzero(cols >= 0)[0]
        E = np.exp(np.outer(r[rows], c))
        dP[rows, cols[rows]] = D[rows]
        dD[rows, cols[rows]] = (E * c * c) @ A
        if kind == "zero":
            F += [P.real, P.imag]
            J += [dP.real, dP.imag]
        else:
            aP = np.abs(P)
            F += [aP - v, (np.conj(P) * D).real]
            J += [
                (np.conj(P)[:, None] * dP).real / aP[:, None],
                (np.conj(dP) * D[:, None] + np.conj(P)[:, None] * dD).real,
            ]
    return np.concatenate(F), np.vstack(J)


def _ei_start(humps: int, v: float) -> Array:
    """Unknowns of the undamped design: analytic amplitudes, zeros and humps located on a grid."""
    A = _ei_undamped(humps, v)
    t = 0.5 * np.arange(A.size)
    r = np.linspace(0.2, 1.8, 8001)
    P = np.exp(np.outer(r, 2j * math.pi * t)) @ A
    a = np.abs(P)
    i = np.arange(1, r.size - 1)
    mins = r[i[(a[i] < a[i - 1]) & (a[i] <= a[i + 1]) & (a[i] < 1e-3)]]
    maxs = r[i[(a[i] > a[i - 1]) & (a[i] >= a[i + 1])]]
    maxs = maxs[np.abs(maxs - 1.0) > 1e-3]
    mins = mins[np.abs(mins - 1.0) > 1e-3]
    maxs = maxs[np.argsort(np.abs(maxs - 1.0))][: _EI_SIDE_HUMPS[humps]]
    mins = mins[np.argsort(np.abs(mins - 1.0))][: _EI_ZEROS[humps]]
    return np.concatenate([A, t[1:], np.sort(mins), np.sort(maxs)])


def _ei_newton(x: Array, humps: int, v: float, z: float) -> Array | None:
    """Gauss-Newton (least-squares steps, halving line search); ``None`` if it stalls."""
    with np.errstate(all="ignore"):
        F, J = _ei_equations(x, humps, v, z)
        nf = float(np.linalg.norm(F))
        for _ in range(12):
            if nf < 1e-13:
                return x
            if not np.all(np.isfinite(J)):
                return None
            dx = np.linalg.lstsq(J, -F, rcond=None)[0]
            step = 1.0
            while True:
                xn = x + step * dx
                Fn, Jn = _ei_equations(xn, humps, v, z)
                nn = float(np.linalg.norm(Fn))
                if math.isfinite(nn) and nn < nf:
                    break
                step /= 2
                if step < 1.0 / 64:
                    return None
            x, F, J, nf = xn, Fn, Jn, nn
    return x if nf < 1e-12 else None


@lru_cache(maxsize=256)
def _ei_design(
    humps: int, v: float, z: float
) -> tuple[tuple[float, ...], tuple[float, ...], float]:
    """Damped EI-family design at 1 Hz: (amplitudes, times in s, zeta reached).

    Continuation in zeta from the undamped analytic design (Newton with a
    secant predictor, adaptive steps).  If the branch ends before ``z`` (two
    zeros merge, or an amplitude or time order breaks) the last zeta reached
    is returned with the design there.
    """
    n = humps + 2
    x = _ei_start(humps, v)
    zc, step = 0.0, min(0.05, z)
    xp: Array | None = None
    zp = 0.0
    while zc < z:
        zn = min(z, zc + step)
        x0 = x if xp is None else x + (x - xp) * (zn - zc) / (zc - zp)
        xn = _ei_newton(x0, humps, v, zn)
        ok = (
            xn is not None
            and float(xn[:n].min()) > 0
            and bool(np.all(np.diff(xn[n - 1 : 2 * n - 1]) > 0))
        )
        if ok and xn is not None:
            xp, zp, x, zc = x, zc, xn, zn
            step = min(1.5 * step, 0.1)
        else:
            step /= 2
            if step < 1e-3:
                break
    t = np.concatenate([[0.0], x[n : 2 * n - 1]])
    return tuple(float(a) for a in x[:n]), tuple(float(s) for s in t), zc


def _ei_family(humps: int, f: float, z: float, v: float) -> tuple[Array, Array]:
    """Amplitudes and times (s) of the damped EI-family design, or a ParameterError."""
    if z == 0.0:
        A = _ei_undamped(humps, v)
        return A, 0.5 * np.arange(A.size) / f
    amps, times, reached = _ei_design(humps, v, z)
    if reached < z:
        name = "ei" if humps == 1 else f"ei{humps}"
        msg = (
            f"zeta={z:g}: no damped {name} design with v_tol={v:g} (the design's zeros merge "
            f"near zeta {reached:.3g}); lower zeta or v_tol, or use si(...)"
        )
        raise ParameterError(msg)
    return np.array(amps), np.array(times) / f


def ei(freq: float, zeta: float, v_tol: float = 0.05, *, dt: float) -> ShapeFilter:
    """Extra-insensitive shaper (3 impulses): ``V(freq) = v_tol`` at a hump, zeros either side.

    ``zeta = 0``: the analytic ``[(1+V)/4, (1-V)/2, (1+V)/4]`` at ``[0, T/2, T]``.
    ``zeta > 0`` (up to 0.4): the damped design solved from its residual
    equations (``sum A = 1``, ``V(freq) = v_tol`` with ``dV/df = 0`` there,
    ``V = 0`` at two frequencies), by continuation in zeta from the undamped
    design; Klipper's and Vaughan's polynomial fit (reference section 1.2)
    approximates it to ~2e-3 in the times.  The sampled taps are >= 0,
    sum to 1 and have ``V(freq) = v_tol`` exactly; over the 0.8-1.2 freq band
    their ``V`` is within 1e-3 of the continuous design's from 400 samples
    per period on.

    Examples
    --------
    >>> f = ei(500.0, 0.0, 0.05, dt=1e-5)
    >>> round(float(f.residual_sampled(500.0)), 9)
    0.05
    >>> g = ei(500.0, 0.1, 0.05, dt=1e-5)
    >>> round(float(g.residual(500.0)), 9), round(float(g.residual_sampled(500.0)), 9)
    (0.05, 0.05)
    """
    f, z, d = _check_mode(freq, zeta, dt, family="ei", periods=1.25, zeta_max=EI_ZETA_MAX[1])
    V = _check_vtol(v_tol)
    amps, times = _ei_family(1, f, z, V)
    return _from_impulses(
        f"ei({f:g}Hz,{z:g},{V:g})",
        amps,
        times,
        d,
        ((f, z),),
        [(f, z, 1)],
        match_residual=True,
        v_tol=V,
    )


def ei_hump(
    freq: float, zeta: float, v_tol: float = 0.05, *, humps: int = 2, dt: float
) -> ShapeFilter:
    """Two- or three-hump EI shaper (4 or 5 impulses over about 1.5 or 2 periods).

    ``zeta = 0``: Singhose's analytic solution for any ``v_tol``.  ``zeta > 0``
    (up to 0.3 for 2 humps, 0.2 for 3): the damped design solved from its
    residual equations for any ``v_tol`` -- every hump exactly at ``v_tol``
    with zero slope, ``V = 0`` between and outside the humps (2-hump EI: also
    at ``freq``; 3-hump EI: ``freq`` is the middle hump) -- by continuation in
    zeta from the undamped design.  At ``v_tol = 0.05`` Klipper's cubic fits
    (reference section 1.2) approximate it.  Where no design exists (a large
    ``v_tol`` at a large zeta: two zeros merge) a ParameterError says so.
    The sampled taps are >= 0, sum to 1 and reproduce ``V(freq)`` (0 or
    ``v_tol``) exactly; their ``V`` is within 1e-3 of the continuous design's
    over the band from 400 samples per period on.

    Examples
    --------
    >>> f = ei_hump(1000.0, 0.0, 0.05, humps=3, dt=1e-6)
    >>> round(f.duration * 1000, 6), round(float(f.residual(1000.0)), 9)
    (2.0, 0.05)
    >>> g = ei_hump(1000.0, 0.1, 0.03, humps=2, dt=1e-5)
    >>> v = g.residual(np.linspace(700.0, 1300.0, 4001))
    >>> float(g.residual(1000.0)) < 1e-12, round(float(v.max()), 6)
    (True, 0.03)
    """
    humps = _count("humps", humps, 2, 3)
    f, z, d = _check_mode(
        freq, zeta, dt, family=f"ei{humps}", periods=humps + 0.5, zeta_max=EI_ZETA_MAX[humps]
    )
    V = _check_vtol(v_tol)
    amps, times = _ei_family(humps, f, z, V)
    return _from_impulses(
        f"ei{humps}({f:g}Hz,{z:g},{V:g})",
        amps,
        times,
        d,
        ((f, z),),
        [(f, z, 1)],
        match_residual=True,
        v_tol=V,
    )


def negative(freq: float, zeta: float, *, dt: float) -> ShapeFilter:
    """Negative unity-magnitude shaper UM-ZV: ``[1, -1, 1]`` at ``[0, t2, t3]``.

    ``t2, t3`` solve ``1 - e^{-s_p t2} + e^{-s_p t3} = 0`` exactly,
    ``s_p = -zeta w + j w_d``.  With ``tau = w_d t`` and ``b = zeta / sqrt(1 - zeta^2)``,
    ``y = e^{(b - j) tau2} - 1`` fixes ``tau3 = -arg y`` and the condition is the scalar
    ``ln|y| = b tau3``, which has exactly one root ``tau2`` in ``(0, pi)`` for every
    ``0 <= zeta <= 0.99`` (Brent; the undamped ``T/6, T/3`` at zeta 0).  As zeta grows the
    ``-1`` and ``+1`` impulses close up (``t3 - t2`` is 0.04 T_d at zeta 0.5,
    3e-4 T_d at 0.9): the filter tends to a single impulse.  Shorter than ZV
    (duration ``T/3`` at zeta 0) but the command may exceed the base limits.

    Examples
    --------
    >>> f = negative(100.0, 0.0, dt=1e-5)
    >>> f.amplitudes.tolist(), round(f.duration * 100 * 3, 9)
    ([1.0, -1.0, 1.0], 1.0)
    """
    f, z, d = _check_mode(freq, zeta, dt, family="neg", periods=0.5)
    _, wd = _wd(f, z)
    b = z / math.sqrt(1.0 - z * z)

    def parts(tau2: float) -> tuple[float, float]:
        y = complex(np.exp(complex(b, -1.0) * tau2)) - 1.0
        return math.log(abs(y)), -math.atan2(y.imag, y.real)

    def g(tau2: float) -> float:
        lny, tau3 = parts(tau2)
        return lny - b * tau3

    eps = 1e-9
    tau2 = float(brentq(g, eps, math.pi - eps, xtol=1e-15, rtol=4 * np.finfo(float).eps))
    tau3 = parts(tau2)[1]
    if not tau3 > tau2:  # pragma: no cover - only if round-off merges the impulses
        msg = (
            f"zeta={z:g}: the negative shaper's -1 and +1 impulses merge in round-off; "
            "pass a smaller zeta or use zv(...)"
        )
        raise ParameterError(msg)
    times = np.array([0.0, tau2 / wd, tau3 / wd])
    return _from_impulses(
        f"neg({f:g}Hz,{z:g})",
        np.array([1.0, -1.0, 1.0]),
        times,
        d,
        ((f, z),),
        [(f, z, 1)],
        nonneg=False,
    )


def oatf(freq: float, zeta: float, *, dt: float, delay_samples: int | None = None) -> ShapeFilter:
    """Magee & Book's optimal arbitrary time-delay filter: taps at 0, D, 2D samples.

    ``A = [1, -2 K cos(w_d D dt), K^2] / (1 - 2 K cos(w_d D dt) + K^2)``,
    ``K = e^{-zeta w D dt}``; its zeros sit exactly on the mode poles.  The
    default ``D`` is the smallest whole number of samples with ``D dt >= T_d/4``
    (non-negative taps, the shortest such filter).

    Examples
    --------
    >>> f = oatf(1000.0, 0.0, dt=2.5e-4)
    >>> f.taps.round(12).tolist()
    [0.5, 0.0, 0.5]
    """
    f, z, d = _check_mode(freq, zeta, dt, family="oatf", periods=0.5)
    w, wd = _wd(f, z)
    if delay_samples is None:
        D = max(1, math.ceil((2 * math.pi / wd) / 4 / d - 1e-9))
    else:
        D = _count("delay_samples", delay_samples, 1)
        check_samples("delay_samples", 2.0 * D + 1, what="oatf taps")
    K = math.exp(-z * w * D * d)
    c = math.cos(wd * D * d)
    if delay_samples is None:  # D dt >= T_d/4, so cos <= 0: drop the round-off of cos(pi/2)
        c = min(c, 0.0)
    norm = 1 - 2 * K * c + K * K
    taps = np.zeros(2 * D + 1)
    taps[0], taps[D], taps[2 * D] = 1 / norm, -2 * K * c / norm, K * K / norm
    comp = _Impulses(taps[[0, D, 2 * D]].copy(), np.array([0.0, D * d, 2 * D * d]))
    return ShapeFilter(
        name=f"oatf({f:g}Hz,{z:g},D={D})",
        dt=d,
        taps=taps,
        amplitudes=comp.amplitudes,
        times=comp.times,
        modes=((f, z),),
        components=(comp,),
        diagnostics={"delay_samples": D, "min_tap": float(taps.min())},
    )


def rect(freq: float, zeta: float, *, dt: float, order: int = 1) -> ShapeFilter:
    """Zhou & Misawa's rectangle-based shape filter and its self-convolutions.

    ``w(t) = e^{-zeta w t}`` on ``[0, T_d]``, ``T_d = 2 pi / w_d``: its transform
    ``(1 - e^{-(s + zeta w) T_d}) / (s + zeta w)`` vanishes at the mode poles
    (and at every ``-zeta w + j k w_d``) and rolls off as ``1/f`` above.  Taps
    are the integrals of ``w`` over each sample interval (fractional last
    tap), then corrected so that DC gain is 1 and the zero on the discrete
    pole is exact; ``order`` convolves the filter with itself.

    Examples
    --------
    >>> f = rect(6.12e3 / (2 * 3.141592653589793), 0.7, dt=2e-5)
    >>> f.samples, float(f.residual_sampled(974.0)) < 1e-2
    (72, True)
    """
    order = _count("order (number of rectangles convolved)", order, 1)
    f, z, d = _check_mode(freq, zeta, dt, family="rect", periods=float(order))
    comp = _Rect(f, z, 1)
    T = comp.period
    c = 2 * math.pi * f * z
    edges = np.minimum(np.arange(math.ceil(T / d - 1e-9) + 1) * d, T)

    def prim(t: Array) -> Array:
        return -np.expm1(-c * t) / c if c > 0 else t

    h0 = np.diff(prim(edges))
    h0 = h0 / h0.sum()
    h1 = _fit_taps(h0, np.arange(h0.size), d, [(_sp(f, z), 1, 0j)])
    taps = h1
    for _ in range(order - 1):
        taps = np.convolve(taps, h1)
    return ShapeFilter(
        name=f"rect({f:g}Hz,{z:g})" + (f"^{order}" if order > 1 else ""),
        dt=d,
        taps=taps,
        amplitudes=None,
        times=None,
        modes=((f, z),),
        components=(_Rect(f, z, order),),
        diagnostics={
            "correction_norm": float(np.linalg.norm(h1[: h0.size] - h0)),
            "min_tap": float(taps.min()),
        },
    )


SI_MAX_PERIODS = 20.0
"""Longest specified-insensitivity filter searched (damped periods)."""

SI_GRID = 128
"""Finest LP grid of :func:`si` (points per damped period); finer sampling realises the design."""


def si(
    freq: float,
    zeta: float,
    v_tol: float = 0.05,
    width: float = 0.4,
    *,
    dt: float,
    n_freq: int = 41,
    n_dir: int = 16,
) -> ShapeFilter:
    """Specified-insensitivity filter: shortest non-negative taps with ``V <= v_tol`` on a band.

    An LP (HiGHS) over taps ``h_k >= 0`` on the sample grid: ``sum h = 1``,
    an exact zero at the design mode, and ``|V(f)| <= v_tol`` for ``f`` on a
    grid over ``freq (1 +- width/2)`` (the modulus bounded by an inscribed
    ``n_dir``-gon, so the bound holds on the grid); the length is the smallest
    feasible one (bisection), the objective the centroid (least delay).
    Up to ``SI_GRID`` (128) samples per damped period the LP runs on the sample
    grid itself (the sampled ``V`` meets the bound on the band grid) and the
    taps are the design (``residual`` is ``residual_sampled``).  At finer
    sampling the LP runs on a grid of ``T_d / 128`` -- an impulse design, the
    filter's continuous form -- which is then realised at ``dt`` like every
    impulse shaper (non-negative fit, exact zero): its sampled ``V`` is within
    1e-3 of the design's over the band from 400 samples per period on, and the
    LP's size no longer grows with the sampling rate.

    Parameters
    ----------
    freq, zeta : float
        Design mode (Hz, damping ratio).
    v_tol : float
        Tolerated residual (fraction).
    width : float
        Band width as a fraction of ``freq`` (0.4 means 0.8-1.2 freq).
    dt : float
        Sample period (s).
    n_freq, n_dir : int
        Band grid size and polygon directions.

    Examples
    --------
    >>> f = si(1000.0, 0.0, 0.05, 0.4, dt=2e-5)
    >>> lo, hi = f.insensitivity(0.05, hump_tol=0.0, sampled=True)
    >>> lo <= 800.5 and hi >= 1199.5
    True
    """
    f, z, d = _check_mode(freq, zeta, dt, family="si", periods=SI_MAX_PERIODS)
    V = _check_vtol(v_tol)
    W = _num("width", width)
    if not 0.0 < W < 2.0:
        msg = f"width must be in (0, 2) (fraction of freq); got {W}"
        raise ParameterError(msg)
    nf = _count("n_freq", n_freq, 2)
    nd = _count("n_dir", n_dir, 3)
    td = 1.0 / (f * math.sqrt(1 - z * z))
    on_grid = td / d <= SI_GRID
    g = d if on_grid else td / SI_GRID  # the LP's time grid (s)
    n_max = SI_MAX_PERIODS * td / g + 3
    check_bytes("n_freq", 8.0 * nf * nd * n_max, what="si LP constraint matrix")
    from scipy.optimize import linprog

    fb = np.linspace(f * (1 - W / 2), f * (1 + W / 2), nf)
    if fb[-1] * d >= 0.5:
        msg = f"si: the band reaches {fb[-1]:g} Hz, above Nyquist {0.5 / d:g} Hz; narrow width"
        raise ParameterError(msg)
    th = 2 * np.pi * np.arange(nd) / nd
    bound = 0.995 * V * math.cos(math.pi / nd)

    def solve(n: int) -> Array | None:
        k = np.arange(n)
        w = 2 * np.pi * fb[:, None]
        s = -z * w + 1j * w * math.sqrt(1 - z * z)
        R = np.exp(s * (n - 1 - k) * g)  # (nf, n)
        A_ub = (np.cos(th)[:, None, None] * R.real + np.sin(th)[:, None, None] * R.imag).reshape(
            -1, n
        )
        Meq, beq = _constraint_rows(n, g, [(_sp(f, z), 1, 0j)])
        res = linprog(
            c=k / n,
            A_ub=A_ub,
            b_ub=np.full(A_ub.shape[0], bound),
            A_eq=Meq,
            b_eq=beq,
            bounds=(0, None),
            method="highs",
        )
        if res.status == 0:
            return np.asarray(res.x)
        if res.status == 2:
            return None
        msg = f"si: HiGHS failed ({res.message}) at {n} taps"
        raise SolverError(msg)

    lo = max(2, math.floor(0.5 * td / g))
    hi = max(lo + 1, math.ceil(td / g) + 1)
    sol = solve(hi)
    while sol is None:
        lo, hi = hi, 2 * hi
        if hi * g > SI_MAX_PERIODS * td:
            msg = f"si: no filter up to {hi} taps meets V <= {V} over width {W}"
            raise InfeasibleError(msg, blocking="band", suggestion="raise v_tol or narrow width")
        sol = solve(hi)
    best = sol
    while hi - lo > 1:
        mid = (lo + hi) // 2
        s_mid = solve(mid)
        if s_mid is None:
            lo = mid
        else:
            hi, best = mid, s_mid
    h = np.where(best > 1e-12, best, 0.0)
    name = f"si({f:g}Hz,{z:g},{V:g},{W:g})"
    band = (float(fb[0]), float(fb[-1]))
    if not on_grid:  # an impulse design on the fine grid, realised like every impulse shaper
        k = np.nonzero(h)[0]
        fl = _from_impulses(name, h[k], k * g, d, ((f, z),), [(f, z, 1)], v_tol=V)
        return replace(fl, diagnostics={**fl.diagnostics, "band": band, "design_grid": g})
    h = _fit_taps(h, np.nonzero(h)[0], d, [(_sp(f, z), 1, 0j)])
    return ShapeFilter(
        name=name,
        dt=d,
        taps=h,
        amplitudes=None,
        times=None,
        modes=((f, z),),
        components=(),
        v_tol=V,
        diagnostics={"band": band, "min_tap": float(h.min()), "design_grid": d},
    )


def convolve(*filters: ShapeFilter) -> ShapeFilter:
    """Multi-mode filter: the convolution of several filters at the same ``dt``.

    Taps are convolved (each factor's exact zeros are kept), the impulse form
    is convolved where every factor has one, and ``V`` is the product.

    Examples
    --------
    >>> f = convolve(zv(100.0, 0.0, dt=1e-4), zv(300.0, 0.0, dt=1e-4))
    >>> round(f.dc_gain, 12), float(f.residual_sampled(300.0, 0.0)) < 1e-12
    (1.0, True)
    """
    if not filters:
        msg = "convolve needs at least one filter"
        raise ParameterError(msg)
    dt = filters[0].dt
    for fl in filters[1:]:
        if not math.isclose(fl.dt, dt, rel_tol=1e-9):
            msg = f"convolve: all filters need the same dt; got {dt:g} and {fl.dt:g} s"
            raise ParameterError(msg)
    check_samples(
        "filters", sum(fl.samples - 1 for fl in filters) + 1.0, what="convolved filter taps"
    )
    taps = filters[0].taps
    for fl in filters[1:]:
        taps = np.convolve(taps, fl.taps)
    amps: Array | None = None
    times: Array | None = None
    if all(fl.amplitudes is not None for fl in filters):
        check_samples(
            "filters",
            math.prod(fl.amplitudes.size for fl in filters if fl.amplitudes is not None),
            what="convolved impulses",
            fix="convolve fewer filters",
        )
        a_acc, t_acc = np.array([1.0]), np.array([0.0])
        for fl in filters:
            assert fl.amplitudes is not None
            assert fl.times is not None
            a_acc = np.outer(a_acc, fl.amplitudes).ravel()
            t_acc = np.add.outer(t_acc, fl.times).ravel()
        order = np.argsort(t_acc, kind="stable")
        amps, times = a_acc[order], t_acc[order]
    comps: tuple[_Component, ...] = ()
    if all(fl.components for fl in filters):
        comps = tuple(c for fl in filters for c in fl.components)
    return ShapeFilter(
        name=" * ".join(fl.name for fl in filters),
        dt=dt,
        taps=taps,
        amplitudes=amps,
        times=times,
        modes=tuple(m for fl in filters for m in fl.modes),
        components=comps,
        diagnostics={"factors": [fl.name for fl in filters], "min_tap": float(taps.min())},
    )


# --------------------------------------------------------------------------- spec strings
_SPEC_ARGS = {
    "zv": 2,
    "zvd": 2,
    "zvdd": 2,
    "zvddd": 2,
    "mzv": 2,
    "ei": 3,
    "ei2": 3,
    "ei3": 3,
    "si": 4,
    "oatf": 2,
    "rect": (2, 3),
    "neg": 2,
}


def parse_shaper_spec(spec: str, dt: float | None) -> ShapeFilter:
    """Build a filter from a spec string like ``"zvd:1000:0.02"`` (FREQ in Hz).

    Forms: ``zv|zvd|zvdd|zvddd|mzv|oatf|neg:FREQ:ZETA``, ``ei|ei2|ei3:FREQ:ZETA:VTOL``,
    ``si:FREQ:ZETA:VTOL:WIDTH``, ``rect:FREQ:ZETA[:ORDER]``; several specs joined
    with ``+`` are convolved.

    Parameters
    ----------
    spec : str
        The spec.
    dt : float or None
        Sample period (s); required (FREQ is in Hz).

    Examples
    --------
    >>> parse_shaper_spec("zv:100:0", 1e-4).samples
    51
    >>> parse_shaper_spec("rect:974:0.7:2", 2e-5).name
    'rect(974Hz,0.7)^2'
    """
    if dt is None:
        msg = (
            f"shaper spec {spec!r}: FREQ is in Hz, so a sample period is needed; "
            "pass --dt DT (s), e.g. --dt 2e-5"
        )
        raise ParameterError(msg)
    if "+" in spec:
        return convolve(*(parse_shaper_spec(p, dt) for p in spec.split("+")))
    parts = spec.strip().split(":")
    kind = parts[0].lower()
    if kind not in _SPEC_ARGS:
        msg = f"shaper spec {spec!r}: unknown family {kind!r}; choose one of {sorted(_SPEC_ARGS)}"
        raise ParameterError(msg)
    want = _SPEC_ARGS[kind]
    allowed = want if isinstance(want, tuple) else (want,)
    if len(parts) - 1 not in allowed:
        form = {2: "FREQ:ZETA", 3: "FREQ:ZETA:VTOL", 4: "FREQ:ZETA:VTOL:WIDTH"}
        forms = " or ".join(f"{kind}:{form[n]}" for n in allowed)
        if kind == "rect":
            forms = "rect:FREQ:ZETA[:ORDER]"
        msg = f"shaper spec {spec!r}: expected {forms}; got {len(parts) - 1} fields"
        raise ParameterError(msg)
    try:
        nums = [float(x) for x in parts[1:]]
    except ValueError as exc:
        msg = f"shaper spec {spec!r}: every field after {kind!r} must be a number"
        raise ParameterError(msg) from exc
    fq, z = nums[0], nums[1]
    if kind.startswith("zv"):
        return zvd_n(fq, z, len(kind) - 2, dt=dt)
    if kind == "mzv":
        return mzv(fq, z, dt=dt)
    if kind == "ei":
        return ei(fq, z, nums[2], dt=dt)
    if kind in ("ei2", "ei3"):
        return ei_hump(fq, z, nums[2], humps=int(kind[-1]), dt=dt)
    if kind == "si":
        return si(fq, z, nums[2], nums[3], dt=dt)
    if kind == "oatf":
        return oatf(fq, z, dt=dt)
    if kind == "neg":
        return negative(fq, z, dt=dt)
    order = 1
    if len(nums) == 3:
        if not (math.isfinite(nums[2]) and nums[2] == math.floor(nums[2]) and nums[2] >= 1):
            msg = f"shaper spec {spec!r}: ORDER must be a whole number >= 1; got {parts[3]!r}"
            raise ParameterError(msg)
        order = int(nums[2])
    return rect(fq, z, dt=dt, order=order)
