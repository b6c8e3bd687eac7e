"""The band-limited Q of Chen et al. (2013): :func:`design_q` and its result :class:`QDesign`.

The minimum-order solution of the Diophantine equation (10) in modal form
(one residue per band, never the expanded band polynomials), fixed zeros
``B_0``, the IIR band-pass of Sec. 3.2.2 and the gain ``k``; every design is
verified after solving through its realised state-space model.
"""

from __future__ import annotations

__all__ = ["QDesign", "design_q"]

import dataclasses
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import signal

from ..budget import check_bytes, check_samples
from ..errors import DimensionError, ParameterError, check_finite, check_positive
from ..loops.addon import _sos_model
from ..lti import DiscreteModel
from .fixed_zeros import FixedZeros, parse_b0
from .kernel import check_delay, fir_model
from .polynomials import _prod, _zinv, band_polynomial

Array = np.ndarray


_BAND_TOL = 1e-6  # |1 - z^-m Q - (1 - k)| allowed at a band after realisation
_COEF_MAX = 1e4  # largest modal-section coefficient accepted (cancellation guard)


@dataclass(frozen=True)
class QDesign:
    """A band-limited Q filter ``Q = k B_0 B'_Q [B_bp] / A(alpha z^-1)``, held in modal form.

    ``B'_Q / A(alpha z^-1) = sum_i [c_i / (1 - p_i z^-1) + conj]`` with the
    poles ``p_i = alpha_i e^{j w_i}``: one residue ``c_i`` per band (a real
    second-order section each).  Everything -- :meth:`q`, :meth:`one_minus_zmq`,
    :meth:`to_model` -- is evaluated from these factors; the expanded
    polynomials :attr:`q_num`, :attr:`q_den`, :attr:`bprime` are available for
    export only (for many close bands their coefficients are large and
    must not be evaluated in direct form).  All polynomials are in ascending
    powers of ``z^-1``.

    Parameters
    ----------
    k_poly : numpy.ndarray
        ``K(z^-1)`` of eq. (10), shape (m + deg B_0,).
    residues : numpy.ndarray
        ``c_i`` (complex), shape (n,), one per band in band order.
    delay : int
        ``m`` (samples).
    alpha : tuple of float
        ``alpha`` per band.
    bands_hz : tuple of float
        Band centres (Hz).
    fs : float
        Sample rate (Hz).
    b0 : FixedZeros
        The fixed zeros.
    gain : float
        ``k``.
    eta : float or None
        Band-pass depth ``eta`` of ``B_bp = 1 - eta A/A(alpha)`` (Sec. 3.2.2), or None.
    verification : dict
        Checks made after solving (see :func:`design_q`): ``band_error``
        (largest ``|1 - z^-m Q - (1 - k)|`` at the bands through the realised
        model), ``max_coefficient`` (largest modal-section coefficient),
        ``pole_radius`` (of the realised ``Q``), ``max_amplification_db``.
    """

    k_poly: Array
    residues: Array
    delay: int
    alpha: tuple[float, ...]
    bands_hz: tuple[float, ...]
    fs: float
    b0: FixedZeros
    gain: float = 1.0
    eta: float | None = None
    verification: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def dt(self) -> float:
        """Sample period (s)."""
        return 1.0 / self.fs

    @property
    def n_bands(self) -> int:
        """Number of bands ``n``."""
        return len(self.bands_hz)

    def _w(self) -> Array:
        return np.asarray(2.0 * np.pi * np.asarray(self.bands_hz) / self.fs)

    def _poles(self) -> Array:
        """``p_i = alpha_i e^{j w_i}``, shape (n,) (the conjugates are implied)."""
        return np.asarray(np.asarray(self.alpha) * np.exp(1j * self._w()))

    @property
    def sections(self) -> Array:
        """Parallel real sections of ``B'_Q/A(alpha)``: rows ``[b0, b1, 1, a1, a2]``, shape (n, 5).

        Section ``i`` is ``(b0 + b1 z^-1)/(1 + a1 z^-1 + a2 z^-2)``; their sum
        times ``k B_0 [B_bp]`` is ``Q``.

        Examples
        --------
        >>> design_q([3000.0], 0.945, 2, 26400.0).sections.shape
        (1, 5)
        """
        p = self._poles()
        c = np.asarray(self.residues, complex)
        out = np.empty((p.size, 5))
        out[:, 0] = 2.0 * c.real
        out[:, 1] = -2.0 * (c * np.conj(p)).real
        out[:, 2] = 1.0
        out[:, 3] = -2.0 * p.real
        out[:, 4] = np.abs(p) ** 2
        return out

    @property
    def a_poly(self) -> Array:
        """``A(z^-1)`` coefficients (expanded; for export)."""
        return band_polynomial(self.bands_hz, 1.0, self.fs)

    @property
    def a_alpha_poly(self) -> Array:
        """``A(alpha z^-1)`` coefficients (expanded; for export)."""
        return band_polynomial(self.bands_hz, self.alpha, self.fs)

    @property
    def bprime(self) -> Array:
        """``B'_Q`` expanded, shape (2n,) (for export; evaluate with :meth:`q`)."""
        sec = self.sections
        dens = [s[2:] for s in sec]
        out = np.zeros(2 * len(dens))
        for i, s in enumerate(sec):
            term = np.convolve(s[:2], _prod([d for j, d in enumerate(dens) if j != i]))
            out[: term.size] += term
        return out

    @property
    def q_num(self) -> Array:
        """Numerator of the whole ``Q`` expanded (gain, ``B_0``, band-pass included)."""
        num = self.gain * np.convolve(self.b0.poly, self.bprime)
        if self.eta is not None:
            num = np.convolve(num, self.a_alpha_poly - self.eta * self.a_poly)
        return np.asarray(num)

    @property
    def q_den(self) -> Array:
        """Denominator of the whole ``Q`` expanded (``A(alpha)``, squared with a band-pass)."""
        den = self.a_alpha_poly
        return np.convolve(den, den) if self.eta is not None else den

    def _ratio(self, zi: Array) -> Array:
        """``A(z^-1)/A(alpha z^-1)`` from the second-order factors."""
        out = np.ones_like(zi)
        for f, al in zip(self.bands_hz, self.alpha, strict=True):
            c = math.cos(2.0 * math.pi * f / self.fs)
            out = out * (1 - 2 * c * zi + zi * zi) / (1 - 2 * al * c * zi + al * al * zi * zi)
        return out

    def q(self, freq: Any) -> Array:
        """``Q(e^{-j w})`` at ``freq`` (Hz), shape (nf,), from the modal form.

        Examples
        --------
        >>> qd = design_q([3000.0], 0.993, 2, 26400.0)
        >>> w0 = 2 * np.pi * 3000 / 26400
        >>> bool(abs(qd.q([3000.0])[0] - np.exp(2j * w0)) < 1e-12)
        True
        """
        return self._q_zi(_zinv(freq, self.fs))

    def _q_zi(self, zi: Array) -> Array:
        """``Q`` at given values of ``z^-1``."""
        zi = np.asarray(zi, complex)
        val = np.zeros_like(zi)
        for c, p in zip(self.residues, self._poles(), strict=True):
            val = val + c / (1.0 - p * zi) + np.conj(c) / (1.0 - np.conj(p) * zi)
        val = self.gain * val * self.b0.response_zi(zi)
        if self.eta is not None:
            val = val * (1.0 - self.eta * self._ratio(zi))
        return np.asarray(val)

    def one_minus_zmq(self, freq: Any) -> Array:
        """``1 - e^{-j m w} Q(e^{-j w})`` at ``freq`` (Hz), shape (nf,).

        It equals ``1 - k`` at every band (``K A/A(alpha)`` for ``k = 1``).
        """
        zi = _zinv(freq, self.fs)
        return np.asarray(1.0 - zi**self.delay * self._q_zi(zi))

    def attenuation_db(self) -> Array:
        """``20 log10 |1 - z^-m Q|`` at each band (dB), shape (n,); ``-inf`` when exact."""
        with np.errstate(divide="ignore"):
            return np.asarray(20 * np.log10(np.abs(self.one_minus_zmq(list(self.bands_hz)))))

    def max_amplification_db(self, n: int = 4096) -> float:
        """Max of ``20 log10 |1 - z^-m Q|`` over ``n`` frequencies in (0, fs/2] (dB)."""
        f = np.linspace(0.0, self.fs / 2, n + 1)[1:]
        return float(20 * np.log10(np.max(np.abs(self.one_minus_zmq(f)))))

    def sos(self) -> Array:
        """``B'_Q/A(alpha)`` as parallel sections in scipy's row layout ``[b0, b1, 0, 1, a1, a2]``.

        The rows are to be *summed* (parallel form), not cascaded; ``Q`` is
        their sum times ``k B_0 [B_bp]`` (see :meth:`to_model`).
        """
        sec = self.sections
        return np.column_stack([sec[:, :2], np.zeros(len(sec)), sec[:, 2:]])

    def cascade_sos(self) -> tuple[Array, int]:
        """``Q`` as cascaded second-order sections and a pure delay (firmware form).

        Zeros from the expanded numerator :attr:`q_num` (a few bands: its
        roots are well conditioned; an export verifies the result by
        simulation), poles from the design's factors.  Returns ``(sos, lag)``
        with scipy's row layout ``[b0, b1, b2, 1, a1, a2]`` and ``lag`` the
        leading zero coefficients of ``q_num``.

        Examples
        --------
        >>> sos, lag = design_q([3000.0], 0.945, 2, 26400.0).cascade_sos()
        >>> sos.shape[1], lag
        (6, 0)
        """
        num = np.asarray(self.q_num, dtype=float)
        lag = 0
        while lag < num.size - 1 and num[lag] == 0.0:
            lag += 1
        core = np.trim_zeros(num[lag:], "b")
        zeros = np.roots(core) if core.size > 1 else np.zeros(0)
        p = self._poles()
        poles = np.concatenate([p, np.conj(p)])
        if self.eta is not None:
            poles = np.concatenate([poles, poles])
        n = max(zeros.size, poles.size, 1)
        z = np.concatenate([zeros, np.zeros(n - zeros.size)])
        pp = np.concatenate([poles, np.zeros(n - poles.size)])
        sos = np.asarray(signal.zpk2sos(z, pp, float(core[0]), pairing="nearest"))
        return sos, lag

    def to_model(self) -> DiscreteModel:
        """``Q`` in state space (input e, output q): ``B_0`` FIR, parallel sections, band-pass.

        Examples
        --------
        >>> qd = design_q([3000.0], 0.945, 2, 26400.0)
        >>> G = qd.to_model()
        >>> bool(np.allclose(G.freqresp([500.0, 3000.0])[:, 0, 0], qd.q([500.0, 3000.0])))
        True
        """
        return _q_model(self)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON summary (coefficients in ascending powers of ``z^-1``).

        ``sections`` (rows ``[b0, b1, 1, a1, a2]``, summed) is the realisation
        to implement; ``q_num``/``q_den`` are the expanded polynomials.
        """
        return {
            "q_num": self.q_num.tolist(),
            "q_den": self.q_den.tolist(),
            "k_poly": self.k_poly.tolist(),
            "sections": self.sections.tolist(),
            "delay": self.delay,
            "alpha": list(self.alpha),
            "bands_hz": list(self.bands_hz),
            "fs": self.fs,
            "b0": self.b0.label,
            "gain": self.gain,
            "eta": self.eta,
            "verification": {k: _json_float(v) for k, v in self.verification.items()},
        }

    def plot(self, ax: Any = None, n: int = 2000) -> Any:
        """Plot ``|1 - z^-m Q|`` and ``|Q|`` in dB on two axes (matplotlib imported here).

        Parameters
        ----------
        ax : sequence of two matplotlib Axes, optional
            Created (one figure, shared x) when omitted.
        n : int
            Frequencies in [1 Hz, fs/2].

        Returns
        -------
        The two axes.
        """
        import matplotlib.pyplot as plt

        if ax is None:
            _fig, ax = plt.subplots(2, 1, sharex=True)
        f = np.linspace(1.0, self.fs / 2, n)
        ax[0].plot(f, 20 * np.log10(np.maximum(np.abs(self.one_minus_zmq(f)), 1e-300)))
        ax[0].set_ylabel("|1 - z^-m Q| (dB)")
        ax[0].grid(True, alpha=0.3)
        ax[1].plot(f, 20 * np.log10(np.maximum(np.abs(self.q(f)), 1e-300)))
        ax[1].set_ylabel("|Q| (dB)")
        ax[1].set_xlabel("frequency (Hz)")
        ax[1].grid(True, alpha=0.3)
        return ax


def _json_float(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _check_bands(bands_hz: Any, fs: float) -> tuple[float, ...]:
    raw = np.atleast_1d(check_finite("bands_hz", bands_hz)).astype(float).ravel()
    check_samples("bands_hz", raw.size, what="Q bands")
    check_bytes(
        "bands_hz", 16.0 * raw.size * 2 * raw.size, what="the pole-pair products of the bands"
    )
    bands = tuple(float(b) for b in raw)
    if not bands:
        msg = "bands_hz must hold at least one band frequency (Hz); got none"
        raise ParameterError(msg)
    for b in bands:
        if not 0.0 < b < fs / 2:
            msg = (
                f"every band must satisfy 0 < f < fs/2 = {fs / 2:g} Hz (A(z^-1) needs a "
                f"complex pair of zeros); got {b:g} Hz; move it inside the band"
            )
            raise ParameterError(msg)
    srt = sorted(bands)
    for lo, hi in itertools.pairwise(srt):
        if hi - lo <= 1e-9 * fs:
            msg = (
                f"bands must be distinct; got {lo:g} Hz twice; give each band once "
                "(a wider notch comes from a smaller alpha)"
            )
            raise ParameterError(msg)
    return bands


def _series_div(num: Array, den: Array, n: int) -> Array:
    """First ``n`` coefficients of the power series ``num(t)/den(t)`` (``den[0] != 0``)."""
    out = np.zeros(n, complex)
    nn = np.zeros(n, complex)
    nn[: min(n, num.size)] = num[:n]
    for i in range(n):
        acc = nn[i]
        for j in range(1, min(i, den.size - 1) + 1):
            acc -= den[j] * out[i - j]
        out[i] = acc / den[0]
    return out


def _series_mul(a: Array, b: Array, n: int) -> Array:
    return np.asarray(np.convolve(a, b)[:n])


def _taylor_poly(coef: Array, beta: complex, n: int) -> Array:
    """Taylor coefficients at ``beta`` (in ``t = zeta - beta``) of a polynomial, first ``n``."""
    c = np.asarray(coef, complex).copy()
    out = np.zeros(n, complex)
    for i in range(n):  # repeated synthetic division (Horner)
        if c.size == 0:
            break
        acc = 0j
        q = np.empty(c.size - 1, complex)
        for k in range(c.size - 1, -1, -1):
            acc = acc * beta + c[k]
            if k:
                q[k - 1] = acc
        out[i] = acc
        c = q
    return out


def _b0_roots(b0: FixedZeros) -> list[tuple[complex, int]]:
    """Distinct roots (in ``zeta = z^-1``) of ``B_0`` with their multiplicities."""
    roots: list[complex] = []
    for fac in b0.factors:
        f = np.trim_zeros(np.asarray(fac, float), "b")
        if f.size == 2:
            roots.append(complex(-f[0] / f[1]))
        elif f.size == 3:  # f0 + f1 t + f2 t^2 (stable form of the quadratic formula)
            d = np.sqrt(complex(f[1] * f[1] - 4 * f[0] * f[2]))
            qq = -0.5 * (f[1] + (d if f[1].real >= 0 else -d))
            roots += [qq / f[2], f[0] / qq]
        elif f.size > 3:
            roots += [complex(r) for r in np.roots(f[::-1])]
    groups: list[tuple[complex, int]] = []
    for r in roots:
        for i, (g, mu) in enumerate(groups):
            if abs(r - g) <= 1e-7 * max(1.0, abs(g)):
                groups[i] = ((g * mu + r) / (mu + 1), mu + 1)
                break
        else:
            groups.append((r, 1))
    return groups


def _k_polynomial(w: Array, al: Array, m: int, b0: FixedZeros) -> Array:
    """``K`` of ``A K + z^-m B_0 B' = A(alpha)`` without expanding ``A``.

    ``K = K_0 + z^-m R``: ``K_0`` is the first ``m`` terms of the series of
    ``F = A(alpha)/A = prod_i a_alpha,i / a_i`` (impulse response of the
    per-band cascade), and ``R`` (degree ``deg B_0 - 1``) matches
    ``(F - K_0)/zeta^m`` at the roots of ``B_0`` (Taylor coefficients up to
    each root's multiplicity; a small confluent Vandermonde system).
    """
    c = np.cos(w)
    sos = np.column_stack(
        [np.ones_like(c), -2 * al * c, al * al, np.ones_like(c), -2 * c, np.ones_like(c)]
    )
    imp = np.zeros(m)
    imp[0] = 1.0
    k0 = np.asarray(signal.sosfilt(sos, imp))
    d0 = b0.degree
    if d0 == 0:
        return k0
    rows: list[Array] = []
    rhs: list[complex] = []
    for beta, mu in _b0_roots(b0):
        t = np.arange(mu)
        # F(beta + t) as a product of per-band ratios of quadratics in t
        fser = np.zeros(mu, complex)
        fser[0] = 1.0
        for ci, ai in zip(c, al, strict=True):
            num = np.array(
                [
                    1 - 2 * ai * ci * beta + ai * ai * beta * beta,
                    -2 * ai * ci + 2 * ai * ai * beta,
                    ai * ai,
                ]
            )
            den = np.array([1 - 2 * ci * beta + beta * beta, -2 * ci + 2 * beta, 1.0])
            fser = _series_mul(fser, _series_div(num, den, mu), mu)
        g = fser - _taylor_poly(k0, beta, mu)
        # (beta + t)^-m = beta^-m (1 + t/beta)^-m
        binom = np.ones(mu, complex)
        for i in range(1, mu):
            binom[i] = binom[i - 1] * (-(m + i - 1)) / i / beta
        g = _series_mul(g, binom * beta ** (-m), mu)
        for ell in t:
            row = np.array(
                [
                    math.comb(k, int(ell)) * beta ** (k - ell) if k >= ell else 0.0
                    for k in range(d0)
                ],
                complex,
            )
            rows.append(row)
            rhs.append(complex(g[ell]))
    R = np.linalg.solve(np.array(rows), np.array(rhs)).real
    return np.concatenate([k0, R])


def _residues(w: Array, al: Array, m: int, b0: FixedZeros, k: Array) -> Array:
    """``c_i`` of ``B'/A(alpha) = sum c_i/(1 - p_i z^-1) + conj`` from factors (no expansion).

    ``c_p = -A(1/p) p^m K(1/p) / (B_0(1/p) prod_{q != p} (1 - q/p))``.
    """
    p = al * np.exp(1j * w)
    allp = np.concatenate([p, np.conj(p)])
    zp = 1.0 / p
    c = np.cos(w)
    A = np.prod(1.0 - 2.0 * c[None, :] * zp[:, None] + (zp * zp)[:, None], axis=1)
    # p^m K(1/p) = p^(m - N + 1) sum_j k_j p^(N - 1 - j),  N = k.size
    hk = np.zeros_like(p)
    for kj in k:
        hk = hk * p + kj
    hk = hk * p ** (m - k.size + 1)
    ratio = 1.0 - allp[None, :] / p[:, None]
    n = p.size
    ratio[np.arange(n), np.arange(n)] = 1.0
    den = np.prod(ratio, axis=1) * b0.response_zi(zp)
    with np.errstate(all="ignore"):
        return np.asarray(-A * hk / den)


def _parallel_sections(sec: Array, dt: float) -> DiscreteModel:
    """Sum of ``(b0 + b1 z^-1)/(1 + a1 z^-1 + a2 z^-2)`` (DF-II-transposed blocks)."""
    n = len(sec)
    A = np.zeros((2 * n, 2 * n))
    B = np.zeros((2 * n, 1))
    C = np.zeros((1, 2 * n))
    D = np.zeros((1, 1))
    for i, (b0, b1, _one, a1, a2) in enumerate(sec):
        j = 2 * i
        A[j : j + 2, j : j + 2] = [[-a1, 1.0], [-a2, 0.0]]
        B[j : j + 2, 0] = [b1 - a1 * b0, -a2 * b0]
        C[0, j] = 1.0
        D[0, 0] += b0
    return DiscreteModel(A, B, C, D, dt)


def _q_model(q: QDesign) -> DiscreteModel:
    dt = q.dt
    # B_0 is a low-degree FIR (a few Table 1 factors): one shift register for the product
    out = fir_model(q.gain * q.b0.poly, dt).series(_parallel_sections(q.sections, dt))
    if q.eta is not None:
        w, al = q._w(), np.asarray(q.alpha)
        c = np.cos(w)
        rows = np.column_stack(
            [np.ones_like(c), -2 * c, np.ones_like(c), np.ones_like(c), -2 * al * c, al * al]
        )
        casc = _sos_model(rows, dt, ("e",), ("y",))
        bp = DiscreteModel(casc.A, casc.B, -q.eta * casc.C, 1.0 - q.eta * casc.D, dt)
        out = out.series(bp)
    return DiscreteModel(out.A, out.B, out.C, out.D, dt, ("e",), ("q",))


def _verify(q: QDesign) -> dict[str, Any]:
    """Check a solved design against its own specification; raise with the reason if it fails."""
    bands = np.asarray(q.bands_hz)
    w = q._w()
    res = np.asarray(q.residues)
    coef = float(np.max(np.abs(q.sections[:, :2]))) if np.all(np.isfinite(res)) else math.inf
    band_err = math.inf
    radius = math.nan
    if math.isfinite(coef):
        G = q.to_model()
        zi = np.exp(-1j * w)
        val = 1.0 - zi**q.delay * G.freqresp(bands)[:, 0, 0]
        band_err = float(np.max(np.abs(val - (1.0 - q.gain))))
        radius = float(np.max(np.abs(np.linalg.eigvals(G.A)))) if G.n_states else 0.0
    ok = coef <= _COEF_MAX and band_err <= _BAND_TOL and radius < 1.0
    if not ok:
        raise ParameterError(_failure_reason(q, coef, band_err, radius))
    return {
        "band_error": band_err,
        "max_coefficient": coef,
        "pole_radius": radius,
        "max_amplification_db": q.max_amplification_db(),
    }


def _failure_reason(q: QDesign, coef: float, band_err: float, radius: float) -> str:
    spec = (
        f"|1 - z^-m Q| at the bands off its design value |1 - k| = {abs(1 - q.gain):g} by up to "
        f"{band_err:.3g} (tolerance {_BAND_TOL:g}), largest section coefficient {coef:.3g} "
        f"(limit {_COEF_MAX:g})"
    )
    zi = np.exp(-1j * q._w())
    b0v = np.abs(q.b0.response_zi(zi))
    scale = np.prod([np.sum(np.abs(f)) for f in q.b0.factors]) if q.b0.factors else 1.0
    if q.b0.factors and float(np.min(b0v)) < 1e-6 * scale:
        i = int(np.argmin(b0v))
        return (
            f"design_q: a fixed zero of B0 {q.b0.label!r} sits on (or within a hair of) the band "
            f"{q.bands_hz[i]:g} Hz, where Q must equal e^(j m w) but B0 forces it to 0 "
            f"({spec}); move the fixed zero off the band"
        )
    srt = np.sort(np.asarray(q.bands_hz))
    width = (1.0 - min(q.alpha)) * q.fs / math.pi
    if srt.size > 1:
        gaps = np.diff(srt)
        i = int(np.argmin(gaps))
        if gaps[i] < width:
            return (
                f"design_q: bands {srt[i]:.10g} and {srt[i + 1]:.10g} Hz are {gaps[i]:.3g} Hz "
                "apart, "
                f"far inside the notch width (1 - alpha) fs/pi = {width:.3g} Hz of alpha = "
                f"{min(q.alpha):g}, so the per-band sections cancel ({spec}); merge the bands, "
                "space them further apart or lower alpha"
            )
    if not radius < 1.0:
        return f"design_q: the realised Q has a pole of modulus {radius:.6g} >= 1 ({spec})"
    return (
        f"design_q: the design does not meet its specification with delay m = {q.delay} "
        f"({spec}); the delay is too long for these bands: shorten m, lower alpha or use "
        "fewer bands"
    )


def design_q(
    bands_hz: float | Sequence[float],
    alpha: float | Sequence[float],
    delay: int,
    fs: float,
    *,
    b0: str | FixedZeros = "1",
    bandpass: float | None = None,
    gain: float = 1.0,
    _verified: bool = True,
) -> QDesign:
    """Design the band-limited ``Q`` of Chen et al. (2013) from the Diophantine equation (10).

    The minimum-order solution of ``A(z^-1) K + z^-m B_0 B'_Q = A(alpha z^-1)``
    is computed without expanding the band polynomials (whose coefficients
    grow like binomials with the number of bands): ``K`` from the series of
    ``prod_i a_alpha,i / a_i`` (matched at the roots of ``B_0``), and
    ``B'_Q/A(alpha)`` as one residue per band,
    ``c_p = -A(1/p) p^m K(1/p) / (B_0(1/p) prod_{q != p}(1 - q/p))``, all from
    second-order factors.  ``Q = k B_0 B'_Q / A(alpha z^-1)``; with
    ``bandpass=eta`` the IIR band-pass ``B_bp = 1 - eta A/A(alpha)`` is
    cascaded (Sec. 3.2.2; ``B_bp = 1`` at every band because ``A`` is the
    product over all bands).  ``1 - e^{-j m w_i} Q(e^{-j w_i}) = 1 - k`` at
    every band.

    Every design is verified after solving, through its realised state-space
    model: ``|1 - z^-m Q - (1 - k)| <= 1e-6`` at every band, all poles of
    ``Q`` inside the unit circle and every modal-section coefficient
    ``<= 1e4`` in magnitude.  A design that fails raises a
    :class:`ParameterError` saying why (a fixed zero on a band, bands far
    closer than the notch width for ``alpha``, a delay too long).

    Parameters
    ----------
    bands_hz : float or sequence of float
        Band centres in Hz, each in (0, fs/2), distinct; shape (n,).
    alpha : float or sequence of float
        Pole radius in (0, 1), scalar or one per band (closer to 1: narrower).
    delay : int
        ``m >= 1`` samples (the delay of ``z^-m P^-1``).
    fs : float
        Sample rate in Hz.
    b0 : str or FixedZeros, optional
        Fixed zeros ``B_0`` (see :func:`parse_b0`), default ``"1"``.
    bandpass : float, optional
        ``eta`` in (0, 1] for the band-pass cascade, default none.
    gain : float, optional
        ``k`` in (0, 1], default 1.

    Returns
    -------
    QDesign

    Raises
    ------
    ParameterError
        Bad parameters, or a design that fails its verification.
    BudgetError
        If ``delay`` or the number of bands is over the size budget.

    Examples
    --------
    >>> qd = design_q([880.0, 1600.0], 0.945, 3, 26400.0, gain=0.8)
    >>> qd.k_poly.shape, qd.q_den.shape
    ((3,), (5,))
    >>> np.round(np.abs(qd.one_minus_zmq([880.0, 1600.0])), 12)
    array([0.2, 0.2])
    >>> many = design_q(np.arange(500.0, 2400.0, 200.0), 0.945, 3, 26400.0)
    >>> bool(many.verification["band_error"] < 1e-9)
    True
    """
    fs = check_positive("fs", fs, unit="Hz")
    bands = _check_bands(bands_hz, fs)
    al = np.atleast_1d(check_finite("alpha", alpha)).astype(float).ravel()
    if al.size == 1:
        al = np.full(len(bands), al[0])
    if al.size != len(bands):
        msg = f"alpha must be a scalar or one value per band ({len(bands)}); got {al.size}"
        raise DimensionError(msg)
    if np.any(al <= 0.0) or np.any(al >= 1.0):
        msg = f"alpha must lie in (0, 1) (pole radius of A(alpha z^-1)); got {al.tolist()}"
        raise ParameterError(msg)
    m = check_delay(delay)
    k = float(check_finite("gain", gain))
    if not 0.0 < k <= 1.0:
        msg = f"gain k must lie in (0, 1] (k < 1 trades depth for less waterbed); got {k:g}"
        raise ParameterError(msg)
    eta: float | None = None
    if bandpass is not None:
        eta = float(check_finite("bandpass", bandpass))
        if not 0.0 < eta <= 1.0:
            msg = f"bandpass eta must lie in (0, 1]; got {eta:g}"
            raise ParameterError(msg)
    fz = b0 if isinstance(b0, FixedZeros) else parse_b0(b0, fs)
    q = _solve_q(bands, al, m, fs, fz, k, eta)
    return dataclasses.replace(q, verification=_verify(q)) if _verified else q


def _solve_q(
    bands: tuple[float, ...],
    al: Array,
    m: int,
    fs: float,
    fz: FixedZeros,
    k: float,
    eta: float | None,
) -> QDesign:
    """The design without its verification (for callers that verify once, e.g. schedules)."""
    check_samples("delay", m + fz.degree, what="K(z^-1) coefficients (m + deg B0)")
    w = 2.0 * np.pi * np.asarray(bands) / fs
    with np.errstate(all="ignore"):
        kp = _k_polynomial(w, al, m, fz)
        res = _residues(w, al, m, fz, kp)
    return QDesign(
        k_poly=kp,
        residues=res,
        delay=m,
        alpha=tuple(float(x) for x in al),
        bands_hz=bands,
        fs=fs,
        b0=fz,
        gain=k,
        eta=eta,
    )
