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
between the neighbouring taps and then corrected by a minimum-norm
least-squares step so that the taps have DC gain exactly 1 and the sampled
residual at the design mode equals the continuous design's (exactly zero for
zero-placing designs, with the zero's multiplicity for ZV-D^n).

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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import brentq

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
        FIR taps at ``k dt``; ``sum(taps) == 1``.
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
        z = self.modes[0][1] if zeta is None else float(zeta)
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
        z = self.modes[0][1] if zeta is None else float(zeta)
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
        f0, z0 = self.modes[mode]
        z = z0 if zeta is None else float(zeta)
        thr = v_tol * (1.0 + hump_tol)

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
def _check_mode(freq: float, zeta: float, dt: float) -> tuple[float, float, float]:
    f = check_positive("freq", freq, unit="Hz")
    z = float(check_finite("zeta", zeta))
    if not 0.0 <= z < 1.0:
        msg = f"zeta must satisfy 0 <= zeta < 1 (an oscillating mode); got {z}"
        raise ParameterError(msg)
    d = check_positive("dt", dt, unit="s")
    if f * d >= 0.5:
        msg = (
            f"freq={f:g} Hz is at or above the Nyquist frequency {0.5 / d:g} Hz for dt={d:g} s; "
            "use a smaller dt or a lower mode"
        )
        raise ParameterError(msg)
    return f, z, d


def _constraint_rows(
    n: int, dt: float, zeros: list[tuple[complex, int, complex]]
) -> tuple[Array, Array]:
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


def _correct(
    h0: Array, support: Array, dt: float, zeros: list[tuple[complex, int, complex]]
) -> Array:
    """Minimum-norm correction of ``h0`` on ``support`` so the constraints hold exactly."""
    h = h0.copy()
    n = h.size
    sup = np.array(sorted(set(int(i) for i in support)))
    for _ in range(8):
        M, b = _constraint_rows(n, dt, zeros)
        res = b - M @ h
        delta, *_ = np.linalg.lstsq(M[:, sup], res, rcond=None)
        trial = h.copy()
        trial[sup] += delta
        err = float(np.max(np.abs(M @ trial - b)))
        if err < 1e-11:
            return trial
        # not enough freedom: widen the support by one more tap at the end
        h = np.concatenate([h, [0.0]])
        n += 1
        sup = np.concatenate([sup, [n - 1]])
    msg = f"could not place the sampled zero exactly (constraint error {err:.2e}); use a smaller dt"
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
) -> ShapeFilter:
    """Build a ShapeFilter from an impulse design: split, then correct exactly."""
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
    zc: list[tuple[complex, int, complex]] = []
    for f0, z0, mult in zeros:
        target = 0j
        if match_residual:
            sp = _sp(f0, z0)
            t = times
            q = complex(np.sum(amps * np.exp(sp * (t[-1] - t))))
            if v_tol is not None and abs(q) > 0:
                q = q / abs(q) * v_tol  # the taps meet the design's V_tol exactly
            target = q * complex(np.exp(1j * sp.imag * ((n - 1) * dt - t[-1])))
        zc.append((_sp(f0, z0), mult, target))
    h = _correct(h0, np.array(support), dt, zc)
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
        Number of D (derivative) constraints, >= 0.
    dt : float
        Sample period (s).

    Examples
    --------
    >>> f = zvd_n(1000.0, 0.0, 2, dt=1e-5)
    >>> f.amplitudes.round(3).tolist(), round(f.duration * 1000, 6)
    ([0.125, 0.375, 0.375, 0.125], 1.5)
    """
    f, z, d = _check_mode(freq, zeta, dt)
    n = int(n)
    if n < 0:
        msg = f"n (number of D constraints) must be >= 0; got {n}"
        raise ParameterError(msg)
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
    f, z, d = _check_mode(freq, zeta, dt)
    df = math.sqrt(1 - z * z)
    K = math.exp(-0.75 * z * math.pi / df)
    r = 1 - 1 / math.sqrt(2)
    amps = np.array([r, (math.sqrt(2) - 1) * K, r * K * K])
    td = 1.0 / (f * df)
    return _from_impulses(
        f"mzv({f:g}Hz,{z:g})", amps, np.array([0.0, 0.375, 0.75]) * td, d, ((f, z),), [(f, z, 1)]
    )


def _check_vtol(v_tol: float) -> float:
    v = float(check_finite("v_tol", v_tol))
    if not 0.0 < v < 0.5:
        msg = f"v_tol must be in (0, 0.5) (a fraction, 0.05 = 5 %); got {v}"
        raise ParameterError(msg)
    return v


def ei(freq: float, zeta: float, v_tol: float = 0.05, *, dt: float) -> ShapeFilter:
    """Extra-insensitive shaper (3 impulses) with ``V(freq) = v_tol``.

    ``zeta = 0``: the analytic ``[(1+V)/4, (1-V)/2, (1+V)/4]`` at ``[0, T/2, T]``;
    ``zeta > 0`` (up to 0.4): the damped polynomial fit used by Klipper and
    Vaughan's toolbox (reference section 1.2), times in ``T_d``.  The sampled
    taps have ``V(freq) = v_tol`` exactly (the fit itself is within ~1e-3).

    Examples
    --------
    >>> f = ei(500.0, 0.0, 0.05, dt=1e-5)
    >>> round(float(f.residual_sampled(500.0)), 9)
    0.05
    """
    f, z, d = _check_mode(freq, zeta, dt)
    V = _check_vtol(v_tol)
    if z > 0.4:
        msg = f"ei: the damped EI fit holds for zeta <= 0.4; got zeta={z}; use si(...) instead"
        raise ParameterError(msg)
    td = 1.0 / (f * math.sqrt(1 - z * z))
    if z == 0.0:
        amps = np.array([(1 + V) / 4, (1 - V) / 2, (1 + V) / 4])
        t2 = 0.5
    else:
        a1 = (0.24968 + 0.24961 * V) + (0.80008 + 1.23328 * V) * z + (0.49599 + 3.17316 * V) * z**2
        a3 = (0.25149 + 0.21474 * V) + (-0.83249 + 1.41498 * V) * z + (0.85181 - 4.90094 * V) * z**2
        amps = np.array([a1, 1 - a1 - a3, a3])
        t2 = 0.4999 + z * (
            (0.46159 + 8.57843 * V) * V
            + z * ((4.26169 - 108.644 * V) * V + z * (1.75601 + 336.989 * V) * V)
        )
    return _from_impulses(
        f"ei({f:g}Hz,{z:g},{V:g})",
        amps,
        np.array([0.0, t2, 1.0]) * td,
        d,
        ((f, z),),
        [(f, z, 1)],
        match_residual=True,
        v_tol=V,
    )


_HUMP_FIT = {
    2: (
        [(0.49890, 0.16270, -0.54262, 6.16180), (0.99748, 0.18382, -1.58270, 8.17120),
         (1.49920, -0.09297, -0.28338, 1.85710)],
        [(0.16054, 0.76699, 2.26560, -1.22750), (0.33911, 0.45081, -2.58080, 1.73650),
         (0.34089, -0.61533, -0.68765, 0.42261), (0.15997, -0.60246, 1.00280, -0.93145)],
    ),
    3: (
        [(0.49974, 0.23834, 0.44559, 12.4720), (0.99849, 0.29808, -2.36460, 23.3990),
         (1.49870, 0.10306, -2.01390, 17.0320), (1.99960, -0.28231, 0.61536, 5.40450)],
        [(0.11275, 0.76632, 3.29160, -1.44380), (0.23698, 0.61164, -2.57850, 4.85220),
         (0.30008, -0.19062, -2.14560, 0.13744), (0.23775, -0.73297, 0.46885, -2.08650),
         (0.11244, -0.45439, 0.96382, -1.46000)],
    ),
}  # fmt: skip


def ei_hump(
    freq: float, zeta: float, v_tol: float = 0.05, *, humps: int = 2, dt: float
) -> ShapeFilter:
    """Two- or three-hump EI shaper (4 or 5 impulses over 1.5 or 2 periods).

    ``zeta = 0``: Singhose's analytic solution for any ``v_tol``;
    ``zeta > 0`` with ``v_tol = 0.05``: the damped cubic fits (reference
    section 1.2; valid to zeta 0.3 / 0.2); ``zeta > 0`` with another
    ``v_tol``: the analytic solution with damped amplitudes ``A_j K^j`` and
    times in ``T_d`` (zero at ``freq`` kept, humps approximate).  The sampled
    taps of the 2-hump shaper have an exact zero at ``freq``; those of the
    3-hump shaper have ``V(freq) = v_tol`` exactly.

    Examples
    --------
    >>> f = ei_hump(1000.0, 0.0, 0.05, humps=3, dt=1e-6)
    >>> round(f.duration * 1000, 6), round(float(f.residual(1000.0)), 9)
    (2.0, 0.05)
    """
    f, z, d = _check_mode(freq, zeta, dt)
    V = _check_vtol(v_tol)
    if humps not in (2, 3):
        msg = f"humps must be 2 or 3; got {humps}"
        raise ParameterError(msg)
    df = math.sqrt(1 - z * z)
    if z > 0 and math.isclose(V, 0.05, rel_tol=1e-12):
        zmax = 0.3 if humps == 2 else 0.2
        if z > zmax:
            msg = f"ei{humps}: the damped fit holds for zeta <= {zmax}; got {z}; use si(...)"
            raise ParameterError(msg)
        tc, ac = _HUMP_FIT[humps]
        times = np.array([0.0] + [np.polyval(c[::-1], z) for c in tc]) / f
        amps = np.array([np.polyval(c[::-1], z) for c in ac])
    else:
        if humps == 2:
            X = (V * V * (math.sqrt(1 - V * V) + 1)) ** (1.0 / 3.0)
            a1 = (3 * X * X + 2 * X + 3 * V * V) / (16 * X)
            amps0 = np.array([a1, 0.5 - a1, 0.5 - a1, a1])
        else:
            a1 = (1 + 3 * V + 2 * math.sqrt(2 * V * (V + 1))) / 16
            a2 = (1 - V) / 4
            amps0 = np.array([a1, a2, 1 - 2 * (a1 + a2), a2, a1])
        K = math.exp(-z * math.pi / df)
        j = np.arange(amps0.size)
        amps = np.asarray(amps0 * K**j, dtype=float)
        times = np.asarray(j * 0.5 / (f * df), dtype=float)
    return _from_impulses(
        f"ei{humps}({f:g}Hz,{z:g},{V:g})",
        amps,
        times,
        d,
        ((f, z),),
        [(f, z, 1)],
        match_residual=humps == 3,
        v_tol=V,
    )


def negative(freq: float, zeta: float, *, dt: float) -> ShapeFilter:
    """Negative unity-magnitude shaper UM-ZV: ``[1, -1, 1]`` at ``[0, t2, t3]``.

    ``t2, t3`` solve ``1 - e^{-s_p t2} + e^{-s_p t3} = 0`` exactly (Newton from
    the undamped ``T/6, T/3``), ``s_p = -zeta w + j w_d``.  Shorter than ZV
    (duration ``T/3`` at zeta 0) but the command may exceed the base limits.

    Examples
    --------
    >>> f = negative(100.0, 0.0, dt=1e-5)
    >>> f.amplitudes.tolist(), round(f.duration * 100 * 3, 9)
    ([1.0, -1.0, 1.0], 1.0)
    """
    f, z, d = _check_mode(freq, zeta, dt)
    sp = _sp(f, z)
    T = 1.0 / f
    x = np.array([T / 6, T / 3])
    for _ in range(50):
        e2, e3 = np.exp(-sp * x[0]), np.exp(-sp * x[1])
        r = 1 - e2 + e3
        J = np.array([[sp * e2, -sp * e3]])
        Jr = np.array([[J[0, 0].real, J[0, 1].real], [J[0, 0].imag, J[0, 1].imag]])
        step = np.linalg.solve(Jr, [-r.real, -r.imag])
        x = x + step
        if np.max(np.abs(step)) < 1e-15 * T:
            break
    times = np.array([0.0, x[0], x[1]])
    return _from_impulses(
        f"neg({f:g}Hz,{z:g})", np.array([1.0, -1.0, 1.0]), times, d, ((f, z),), [(f, z, 1)]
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
    f, z, d = _check_mode(freq, zeta, dt)
    w, wd = _wd(f, z)
    if delay_samples is None:
        D = max(1, math.ceil((2 * math.pi / wd) / 4 / d - 1e-9))
    else:
        D = int(delay_samples)
        if D < 1:
            msg = f"delay_samples must be >= 1; got {delay_samples}"
            raise ParameterError(msg)
    K = math.exp(-z * w * D * d)
    c = math.cos(wd * D * d)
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
    f, z, d = _check_mode(freq, zeta, dt)
    order = int(order)
    if order < 1:
        msg = f"order must be >= 1 (number of rectangles convolved); got {order}"
        raise ParameterError(msg)
    comp = _Rect(f, z, 1)
    T = comp.period
    c = 2 * math.pi * f * z
    edges = np.minimum(np.arange(math.ceil(T / d - 1e-9) + 1) * d, T)

    def prim(t: Array) -> Array:
        return -np.expm1(-c * t) / c if c > 0 else t

    h0 = np.diff(prim(edges))
    h0 = h0 / h0.sum()
    h1 = _correct(h0, np.arange(h0.size), d, [(_sp(f, z), 1, 0j)])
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
    f, z, d = _check_mode(freq, zeta, dt)
    V = _check_vtol(v_tol)
    W = float(check_finite("width", width))
    if not 0.0 < W < 2.0:
        msg = f"width must be in (0, 2) (fraction of freq); got {W}"
        raise ParameterError(msg)
    from scipy.optimize import linprog

    fb = np.linspace(f * (1 - W / 2), f * (1 + W / 2), int(n_freq))
    if fb[-1] * d >= 0.5:
        msg = f"si: the band reaches {fb[-1]:g} Hz, above Nyquist {0.5 / d:g} Hz; narrow width"
        raise ParameterError(msg)
    th = 2 * np.pi * np.arange(n_dir) / n_dir
    bound = 0.995 * V * math.cos(math.pi / n_dir)

    def solve(n: int) -> Array | None:
        k = np.arange(n)
        w = 2 * np.pi * fb[:, None]
        s = -z * w + 1j * w * math.sqrt(1 - z * z)
        R = np.exp(s * (n - 1 - k) * d)  # (nf, n)
        A_ub = (np.cos(th)[:, None, None] * R.real + np.sin(th)[:, None, None] * R.imag).reshape(
            -1, n
        )
        Meq, beq = _constraint_rows(n, d, [(_sp(f, z), 1, 0j)])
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

    td = 1.0 / (f * math.sqrt(1 - z * z))
    lo = max(2, math.floor(0.5 * td / d))
    hi = max(lo + 1, math.ceil(td / d) + 1)
    sol = solve(hi)
    while sol is None:
        lo, hi = hi, 2 * hi
        if hi * d > 20 * td:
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
    h = _correct(h, np.nonzero(h)[0], d, [(_sp(f, z), 1, 0j)])
    return ShapeFilter(
        name=f"si({f:g}Hz,{z:g},{V:g},{W:g})",
        dt=d,
        taps=h,
        amplitudes=None,
        times=None,
        modes=((f, z),),
        components=(),
        v_tol=V,
        diagnostics={"band": (float(fb[0]), float(fb[-1])), "min_tap": float(h.min())},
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
    taps = filters[0].taps
    for fl in filters[1:]:
        taps = np.convolve(taps, fl.taps)
    amps: Array | None = None
    times: Array | None = None
    if all(fl.amplitudes is not None for fl in filters):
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
        if nums[2] != int(nums[2]) or nums[2] < 1:
            msg = f"shaper spec {spec!r}: ORDER must be a whole number >= 1; got {parts[3]!r}"
            raise ParameterError(msg)
        order = int(nums[2])
    return rect(fq, z, dt=dt, order=order)
