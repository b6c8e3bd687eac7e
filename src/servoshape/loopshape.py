"""Inverse-based local loop shaping (Chen, Oshima & Tomizuka, 2013).

The add-on structure of the paper's Fig. 2 wraps a stabilising feedback
controller ``C`` with a stable inverse model ``z^-m P^-1`` and a filter
``Q``; the sensitivity becomes (eq. 2)

    S = (1 - z^-m Q) / (1 + P C + z^-m Q (P^-1 P - 1)),

so ``1 - z^-m Q`` is stamped onto the baseline ``S_o = 1/(1 + P C)`` where the
model is good.  ``Q = B_Q / A(alpha z^-1)`` comes from the Diophantine
equation (10)

    A(z^-1) K(z^-1) + z^-m B_Q(z^-1) = A(alpha z^-1),

with ``A(gamma z^-1) = prod_i (1 - 2 gamma cos(w_i) z^-1 + gamma^2 z^-2)``,
``1 - z^-m Q = K A(z^-1)/A(alpha z^-1)`` (eq. 5) vanishing at every band.

What is here:

* :func:`design_q` -- the minimum-order solution for any number of bands and
  any delay ``m >= 1`` (a square Sylvester system with a conditioning
  check), fixed zeros ``B_0`` (Table 1, any product, :func:`parse_b0`), the
  IIR band-pass cascade of Sec. 3.2.2 and the gain ``k``; the result
  :class:`QDesign` evaluates ``Q`` and ``1 - z^-m Q`` pointwise from factors
  and realises ``Q`` as second-order sections in state space.
* :func:`stable_inverse` -- ``z^-m P^-1`` for a minimum-phase model, or the
  ZPETC approximate inverse (Tomizuka 1987) for non-minimum-phase zeros.
* :func:`assemble_loop` / :class:`AddOnLoop` -- the loop of Fig. 2 in state
  space (closed-loop poles, simulation model) and ``S``, ``T`` of eq. (1)-(2)
  evaluated pointwise with the true plant; :func:`robust_stability` checks
  the loop against plant variants (closed-loop poles and ``|Delta T| < 1``).
* :func:`mv_bound_from_signal`, :func:`mv_bound_from_psd` -- the
  ``m``-step-ahead prediction-error variance, the minimum-variance limit of
  any causal ``Q`` behind an ``m``-sample delay.
* :class:`ScheduledQ` -- a single-band ``Q`` re-designed at every sample on a
  time-varying frequency, in direct form II transposed so coefficient
  changes carry the state (no bumps).

Polynomials are low order (two coefficients per band) and are stored in
ascending powers of ``z^-1``; frequency responses are evaluated from the
second-order factors, and simulation uses second-order sections.
"""

from __future__ import annotations

__all__ = [
    "AddOnLoop",
    "Diophantine",
    "FixedZeros",
    "InverseModel",
    "LoopshapeAnalysis",
    "MVBound",
    "Margins",
    "QDesign",
    "RobustCheck",
    "RobustDesign",
    "RobustFamily",
    "ScheduledQ",
    "analyse_addon",
    "analyse_baseline",
    "assemble_loop",
    "band_polynomial",
    "design_q",
    "design_q_robust",
    "loop_margins",
    "mv_bound_from_psd",
    "mv_bound_from_signal",
    "parse_b0",
    "predict_pes_variance",
    "robust_stability",
    "solve_diophantine",
    "stable_inverse",
]

import dataclasses
import itertools
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import scipy.linalg as sla
from scipy import signal

from .budget import check_bytes, check_samples
from .errors import (
    DimensionError,
    InfeasibleError,
    ParameterError,
    check_finite,
    check_positive,
)
from .loops.addon import (
    AddOnLoop,
    InverseModel,
    _sos_model,
    assemble_loop,
    stable_inverse,
)
from .lti import DiscreteModel, delay_line, interconnect

if TYPE_CHECKING:  # pragma: no cover - typing only
    from .loops.nss import BaselineLoop

Array = np.ndarray

_COND_MAX = 1e11
_SCREEN_TOL = 1e-6  # pole-radius slack of the direct-form screen in design_q_robust


# --------------------------------------------------------------------------- polynomials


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


# --------------------------------------------------------------------------- fixed zeros


@dataclass(frozen=True)
class FixedZeros:
    """A fixed numerator part ``B_0(z^-1)`` of Q (the paper's Table 1), as factors.

    Parameters
    ----------
    label : str
        The specification it was parsed from (e.g. ``"1+z^-1"``).
    factors : tuple of numpy.ndarray
        FIR factors, ascending powers of ``z^-1``, each with constant term 1.

    Examples
    --------
    >>> parse_b0("(1+z^-1)*(1-0.5z^-1)").poly
    array([ 1. ,  0.5, -0.5])
    """

    label: str
    factors: tuple[Array, ...] = ()

    @property
    def poly(self) -> Array:
        """The product polynomial, ascending powers of ``z^-1``."""
        return _prod(self.factors)

    @property
    def degree(self) -> int:
        """Degree in ``z^-1``."""
        return int(sum(len(f) - 1 for f in self.factors))

    def response(self, freq: Any, fs: float) -> Array:
        """``B_0(e^{-j 2 pi f / fs})`` at ``freq`` (Hz), shape (nf,), from the factors."""
        return self.response_zi(_zinv(freq, fs))

    def response_zi(self, zi: Any) -> Array:
        """``B_0`` at given values of ``z^-1``, shape of ``zi``, from the factors."""
        zi = np.asarray(zi, complex)
        out = np.ones_like(zi)
        for fac in self.factors:
            out = out * _polyval_zinv(fac, zi)
        return np.asarray(out)


_TERM = re.compile(r"([+-]?)\s*(\d*\.?\d*(?:[eE][+-]?\d+)?)\s*\*?\s*(z\^-(\d+)|z\^\{-(\d+)\})?")


def _parse_poly(text: str, spec: str) -> Array:
    s = text.replace(" ", "")
    if not s:
        msg = f"b0 spec {spec!r}: empty factor; write e.g. '1+z^-1' or '1-0.7z^-1'"
        raise ParameterError(msg)
    coefs: dict[int, float] = {}
    pos = 0
    while pos < len(s):
        m = _TERM.match(s, pos)
        if m is None or m.end() == pos:
            msg = (
                f"b0 spec {spec!r}: cannot read {s[pos:]!r}; terms look like 1, -0.7z^-1, "
                "+z^-2 (powers of z^-1 only)"
            )
            raise ParameterError(msg)
        sign, num, zpart = m.group(1), m.group(2), m.group(3)
        if not num and not zpart:
            if m.end() >= len(s):
                msg = f"b0 spec {spec!r}: dangling sign at {s[pos:]!r}"
            else:
                msg = (
                    f"b0 spec {spec!r}: cannot read {s[pos:]!r}; terms look like 1, "
                    "-0.7z^-1, +z^-2 (powers of z^-1 only)"
                )
            raise ParameterError(msg)
        if pos > 0 and not sign:
            msg = f"b0 spec {spec!r}: terms must be joined by + or - (at {s[pos:]!r})"
            raise ParameterError(msg)
        value = float(num) if num else 1.0
        if sign == "-":
            value = -value
        power = int(m.group(4) or m.group(5) or 0) if zpart else 0
        coefs[power] = coefs.get(power, 0.0) + value
        pos = m.end()
    deg = max(coefs)
    poly = np.zeros(deg + 1)
    for p, v in coefs.items():
        poly[p] = v
    if poly[0] == 0.0:
        msg = (
            f"b0 spec {spec!r}: factor {text!r} has no constant term; a pure delay in B0 "
            "breaks Q(e^-jw0) = e^(jm w0); start each factor with 1"
        )
        raise ParameterError(msg)
    return np.asarray(poly / poly[0])


def parse_b0(spec: str, fs: float | None = None) -> FixedZeros:
    """Parse a fixed-zero specification ``B_0(z^-1)`` (Table 1 modules and products).

    Grammar: factors joined by ``*``; a factor is a polynomial in ``z^-1``
    (``1``, ``1+z^-1``, ``1+0.7z^-1``, ``1-z^-2``, ``1-1.2z^-1+0.36z^-2``),
    optionally in parentheses with a power ``(1+z^-1)^2``, or
    ``notch:FREQ:BETA`` for ``1 - 2 beta cos(w_p) z^-1 + beta^2 z^-2`` at
    ``FREQ`` Hz (needs ``fs``).  Each factor is normalised to constant term 1.

    Parameters
    ----------
    spec : str
        The specification.
    fs : float, optional
        Sample rate in Hz (needed by ``notch:`` factors).

    Returns
    -------
    FixedZeros

    Raises
    ------
    ParameterError
        On a malformed specification (the message shows the offending text).

    Examples
    --------
    >>> parse_b0("1-z^-2").poly
    array([ 1.,  0., -1.])
    >>> parse_b0("notch:6600:0.5", fs=26400.0).poly.round(12)
    array([1.  , 0.  , 0.25])
    """
    if not isinstance(spec, str):
        msg = f"b0 spec must be a string like '1+z^-1'; got {type(spec).__name__}"
        raise ParameterError(msg)
    text = spec.strip()
    if text in ("", "1"):
        return FixedZeros(label="1", factors=())
    factors: list[Array] = []
    for raw in _split_factors(text, spec):
        part = raw.strip()
        if part.lower().startswith("notch:"):
            bits = part.split(":")
            if len(bits) != 3:
                msg = f"b0 spec {spec!r}: notch factors are 'notch:FREQ:BETA'; got {part!r}"
                raise ParameterError(msg)
            if fs is None:
                msg = f"b0 spec {spec!r}: a notch factor needs the sample rate fs"
                raise ParameterError(msg)
            try:
                fp, beta = float(bits[1]), float(bits[2])
            except ValueError as exc:
                msg = f"b0 spec {spec!r}: FREQ and BETA must be numbers; got {part!r}"
                raise ParameterError(msg) from exc
            if not 0.0 <= fp <= fs / 2 or not 0.0 < beta <= 1.0:
                msg = (
                    f"b0 spec {spec!r}: notch needs 0 <= FREQ <= fs/2 = {fs / 2:g} Hz and "
                    f"0 < BETA <= 1; got FREQ={fp:g}, BETA={beta:g}"
                )
                raise ParameterError(msg)
            factors.append(_band_factors([fp], [beta], fs)[0])
            continue
        power = 1
        pm = re.fullmatch(r"\((.*)\)\s*\^\s*(\d+)", part)
        if pm:
            part, power = pm.group(1), int(pm.group(2))
        elif part.startswith("(") and part.endswith(")"):
            part = part[1:-1]
        poly = _parse_poly(part, spec)
        if len(poly) > 1:
            factors.extend([poly] * power)
    return FixedZeros(label=text, factors=tuple(factors))


def _split_factors(text: str, spec: str) -> list[str]:
    parts, depth, cur = [], 0, ""
    for ch in text:
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
            if depth < 0:
                msg = f"b0 spec {spec!r}: unbalanced parentheses"
                raise ParameterError(msg)
        if ch == "*" and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    if depth != 0:
        msg = f"b0 spec {spec!r}: unbalanced parentheses"
        raise ParameterError(msg)
    parts.append(cur)
    return parts


# --------------------------------------------------------------------------- Diophantine


@dataclass(frozen=True)
class Diophantine:
    """Minimum-order solution of ``A K + z^-m B_0 B' = C`` (the paper's eq. 10 with eq. 11).

    Parameters
    ----------
    k : numpy.ndarray
        ``K(z^-1)``, shape (m + deg B_0,), ascending powers of ``z^-1``.
    bprime : numpy.ndarray
        ``B'_Q(z^-1)``, shape (deg A,).
    cond : float
        Condition number of the column-equilibrated Sylvester matrix.
    residual : float
        Max absolute coefficient residual of the identity.
    """

    k: Array
    bprime: Array
    cond: float
    residual: float


def solve_diophantine(
    a: Any, c: Any, delay: int, b0: Any = (1.0,), *, cond_max: float = _COND_MAX
) -> Diophantine:
    """Solve ``A(z^-1) K(z^-1) + z^-m B_0(z^-1) B'(z^-1) = C(z^-1)`` for minimum-order K, B'.

    ``deg K = m + deg B_0 - 1`` and ``deg B' = deg A - 1`` make the
    coefficient-matching (Sylvester) system square; it is solvable iff ``A``
    and ``z^-m B_0`` have no common root and ``deg C <= deg A + m + deg B_0 - 1``.

    Parameters
    ----------
    a : array_like
        ``A(z^-1)``, shape (nA + 1,), ascending powers, ``a[0] != 0``.
    c : array_like
        Right-hand side, ascending powers (``A(alpha z^-1)`` in the paper).
    delay : int
        ``m >= 1``.
    b0 : array_like, optional
        Fixed factor ``B_0(z^-1)`` with ``b0[0] != 0`` (default 1).
    cond_max : float, optional
        Largest accepted condition number of the equilibrated system.

    Returns
    -------
    Diophantine

    Raises
    ------
    ParameterError
        If the system is singular or ill conditioned (``A`` and ``B_0``
        share a root, or bands coincide) or ``C`` has too high a degree.

    Examples
    --------
    >>> sol = solve_diophantine([1.0, -1.0], [1.0, -0.5], 1)
    >>> sol.k, sol.bprime
    (array([1.]), array([0.5]))
    """
    a = np.trim_zeros(np.atleast_1d(check_finite("a", a)).astype(float), "b")
    c = np.trim_zeros(np.atleast_1d(check_finite("c", c)).astype(float), "b")
    b0 = np.trim_zeros(np.atleast_1d(check_finite("b0", b0)).astype(float), "b")
    m = int(delay)
    if m != delay or m < 1:
        msg = f"delay must be an integer >= 1 (samples); got {delay!r}"
        raise ParameterError(msg)
    if a.size < 2 or a[0] == 0.0 or b0.size == 0 or b0[0] == 0.0:
        msg = (
            "solve_diophantine needs A of degree >= 1 with A(0) != 0 and B0(0) != 0; "
            f"got A={a.tolist()}, B0={b0.tolist()}"
        )
        raise ParameterError(msg)
    na, n0 = a.size - 1, b0.size - 1
    nk, nb = m + n0 - 1, na - 1
    n = na + m + n0
    check_bytes("delay", 8.0 * n * n * 3, what="the Sylvester matrix of the Diophantine equation")
    if c.size > n:
        msg = (
            f"the right-hand side has degree {c.size - 1} but the minimum-order solution "
            f"covers degree {n - 1} (deg A + m + deg B0 - 1); lower its degree"
        )
        raise ParameterError(msg)
    M = np.zeros((n, nk + 1 + nb + 1))
    for i in range(nk + 1):
        M[i : i + na + 1, i] = a
    zb = np.concatenate([np.zeros(m), b0])
    for i in range(nb + 1):
        M[i : i + zb.size, nk + 1 + i] = zb
    rhs = np.zeros(n)
    rhs[: c.size] = c
    scale = np.linalg.norm(M, axis=0)
    Ms = M / scale
    cond = float(np.linalg.cond(Ms))
    if not np.isfinite(cond) or cond > cond_max:
        msg = (
            f"the Diophantine equation is singular or ill conditioned (condition {cond:.3g} "
            f"> {cond_max:.0e}): A(z^-1) and z^-m B0(z^-1) (nearly) share a root; move "
            "coincident bands apart, keep bands away from 0 Hz and Nyquist, and do not put "
            "a fixed zero of B0 on a band"
        )
        raise ParameterError(msg)
    x = np.linalg.solve(Ms, rhs) / scale
    res = float(np.max(np.abs(M @ x - rhs)))
    return Diophantine(k=x[: nk + 1], bprime=x[nk + 1 :], cond=cond, residual=res)


# --------------------------------------------------------------------------- Q design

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


def _fir_model(poly: Array, dt: float) -> DiscreteModel:
    """``poly(z^-1)`` (ascending) as a shift-register state space."""
    d = poly.size - 1
    if d == 0:
        return DiscreteModel(
            np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), poly.reshape(1, 1), dt
        )
    A = np.zeros((d, d))
    A[1:, :-1] = np.eye(d - 1)
    B = np.zeros((d, 1))
    B[0, 0] = 1.0
    return DiscreteModel(A, B, poly[1:].reshape(1, d), poly[:1].reshape(1, 1), dt)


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
    out = _fir_model(q.gain * q.b0.poly, dt).series(_parallel_sections(q.sections, dt))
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
    m = _check_delay(delay)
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


# --------------------------------------------------------------------------- the loop of Fig. 2
# The add-on loop, its inverse block and their realisation live in loops/addon.py (the one
# loop kernel); they are re-exported here, where the loop-shaping API has always named them.


@dataclass(frozen=True)
class RobustCheck:
    """Stability of an add-on loop against plant variants.

    Parameters
    ----------
    labels : tuple of str
        One label per case.
    stable : numpy.ndarray
        Closed-loop-pole stability per case, shape (n,).
    max_pole_radius : numpy.ndarray
        Largest closed-loop pole modulus per case, shape (n,).
    max_delta_t : numpy.ndarray
        ``max_w |Delta T|`` per case (the sufficient test of Sec. 2), shape (n,).
    """

    labels: tuple[str, ...]
    stable: Array
    max_pole_radius: Array
    max_delta_t: Array

    @property
    def all_stable(self) -> bool:
        """True if every case has all closed-loop poles inside the unit circle."""
        return bool(np.all(self.stable))

    @property
    def all_small_gain(self) -> bool:
        """True if ``|Delta T| < 1`` at every frequency for every case."""
        return bool(np.all(self.max_delta_t < 1.0))


def robust_stability(
    nominal: AddOnLoop,
    plants: Sequence[DiscreteModel],
    labels: Sequence[str] | None = None,
    *,
    n_freq: int = 2048,
) -> RobustCheck:
    """Check an add-on loop against plant variants (closed-loop poles and ``|Delta T| < 1``).

    For each true plant ``P~`` the loop is re-assembled with the same ``C``,
    ``Q`` and ``z^-m P^-1`` and its closed-loop poles are computed (exact);
    ``Delta = P~/P - 1`` is evaluated pointwise against the nominal loop's
    ``T`` (eq. 1), giving the small-gain margin ``max |Delta T|``.

    Parameters
    ----------
    nominal : AddOnLoop
        The loop with the nominal plant.
    plants : sequence of DiscreteModel
        True plants (same input layout as the nominal plant).
    labels : sequence of str, optional
        One label per plant.
    n_freq : int
        Frequencies in (0, fs/2] for the small-gain test.

    Returns
    -------
    RobustCheck

    Examples
    --------
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> rc = robust_stability(assemble_loop(P, C), [P.scale_output(1.1)])
    >>> rc.all_stable
    True
    """
    labs = tuple(labels) if labels is not None else tuple(f"case {i}" for i in range(len(plants)))
    if len(labs) != len(plants):
        msg = f"labels: expected {len(plants)} labels, got {len(labs)}"
        raise DimensionError(msg)
    fs = 1.0 / nominal.plant.dt
    f = np.linspace(0.0, fs / 2, n_freq + 1)[1:]
    T = nominal.complementary(f)
    P0 = nominal.plant.freqresp(f)[:, 0, 0]
    stable, rad, mdt = [], [], []
    for Pv in plants:
        loop = AddOnLoop(Pv, nominal.controller, nominal.q, nominal.inverse)
        p = loop.poles()
        r = float(np.max(np.abs(p))) if p.size else 0.0
        stable.append(r < 1.0)
        rad.append(r)
        Pt = Pv.freqresp(f)[:, 0, 0]
        mdt.append(float(np.max(np.abs((Pt / P0 - 1.0) * T))))
    return RobustCheck(labs, np.asarray(stable), np.asarray(rad), np.asarray(mdt))


# --------------------------------------------------------------------------- margins


@dataclass(frozen=True)
class Margins:
    """Classical margins and sensitivity peaks of one loop (the loop broken at the plant input).

    With ``Q`` the loop of Fig. 2 is the feedback ``u = -C_eff y`` with
    ``C_eff = (C + Q z^-m P_hat^-1)/(1 - z^-m Q)``, so the open loop is
    ``L = P C_eff`` and ``S = 1/(1 + L)`` is eq. (2).  Margins are read on
    ``(0, fs/2]``; a rigid-body or integrating loop (``|L| -> inf`` at DC)
    is handled like any other.

    Parameters
    ----------
    gain_margin_db : float
        Smallest gain *increase* that destabilises: ``-20 log10 |L|`` at the
        phase crossovers with ``|L| < 1`` (dB; ``inf`` if none).
    gain_margin_hz : float
        Where (Hz; NaN if none).
    gain_margin_low_db : float
        Smallest gain *decrease* that destabilises (conditionally stable
        loops): ``20 log10 |L|`` at phase crossovers with ``|L| > 1``
        (dB; ``inf`` if none).
    phase_margin_deg : float
        ``180 + arg L`` at the gain crossovers, smallest (deg; ``inf`` if none).
    crossover_hz : float
        The gain crossover of that phase margin (Hz; NaN if none).
    delay_margin_s : float
        Extra loop delay that destabilises: smallest ``PM_i / w_i`` over the
        gain crossovers (s; ``inf`` if none).
    delay_margin_samples : float
        The same in samples of ``dt``.
    peak_s_db, peak_s_hz, peak_t_db, peak_t_hz : float
        ``max |S|`` and ``max |T|`` (dB) and where (Hz).
    stable : bool
        All closed-loop poles inside the unit circle.
    """

    gain_margin_db: float
    gain_margin_hz: float
    gain_margin_low_db: float
    phase_margin_deg: float
    crossover_hz: float
    delay_margin_s: float
    delay_margin_samples: float
    peak_s_db: float
    peak_s_hz: float
    peak_t_db: float
    peak_t_hz: float
    stable: bool

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (``inf``/NaN as ``None``)."""
        return {k: _json_float(v) for k, v in dataclasses.asdict(self).items()}


def _siso_evaluator(model: DiscreteModel) -> Any:
    """``f -> H(e^{j 2 pi f dt})`` of input 0 / output 0, reduced once.

    Diagonalised when the eigenvectors are well conditioned; otherwise
    ``(zI - T) x = Z^H B`` (complex Schur form) is solved by back substitution for all points at
    once (unitary reduction: stable for defective ``A`` such as delay lines).
    """
    A, B, C, D = model.A, model.B[:, :1], model.C[:1], complex(model.D[0, 0])
    dt = model.dt
    n = A.shape[0]
    if n == 0:
        return lambda f: np.full(np.shape(f), D, complex)
    lam, V = np.linalg.eig(A)
    if np.linalg.cond(V) < 1e8:  # diagonalisable and well conditioned: one sum per point
        wv = (C @ V)[0] * np.linalg.solve(V, B)[:, 0]

        def ev_diag(f: Array) -> Array:
            z = np.exp(2j * np.pi * np.atleast_1d(np.asarray(f, float)) * dt)
            return np.asarray((1.0 / (z[:, None] - lam[None, :])) @ wv + D)

        return ev_diag
    T, Z = sla.schur(A.astype(complex), output="complex")
    cz = (C @ Z)[0]
    bz = (Z.conj().T @ B)[:, 0]
    diag = np.diag(T)

    def ev(f: Array) -> Array:
        z = np.exp(2j * np.pi * np.atleast_1d(np.asarray(f, float)) * dt)
        X = np.empty((n, z.size), complex)
        for i in range(n - 1, -1, -1):
            acc = bz[i] + T[i, i + 1 :] @ X[i + 1 :] if i < n - 1 else np.full(z.size, bz[i])
            X[i] = acc / (z - diag[i])
        return np.asarray(cz @ X + D)

    return ev


def _open_loop_fn(loop: AddOnLoop, cache: dict[int, Any] | None = None) -> Any:
    """``f -> L(f)`` with ``L = P (C + Q z^-m P_hat^-1)/(1 - z^-m Q)`` (loop broken at u).

    ``cache`` (keyed by ``id`` of the models) shares the evaluators of the
    controller and the inverse between loops on several plants.
    """
    memo: dict[int, Any] = {} if cache is None else cache

    def get(model: DiscreteModel) -> Any:
        key = id(model)
        if key not in memo:
            ev = _siso_evaluator(model)
            grid: dict[bytes, Array] = {}

            def shared(f: Array) -> Array:
                fa = np.atleast_1d(np.asarray(f, float))
                if fa.size < 64:  # bisection steps: evaluate
                    return np.asarray(ev(fa))
                k = fa.tobytes()
                if k not in grid:  # the common grid: evaluate once for all loops
                    grid[k] = np.asarray(ev(fa))
                return grid[k]

            memo[key] = (model, shared)
        return memo[key][1]

    P = _siso_evaluator(loop.plant)
    Cf = get(loop.controller)
    if loop.q is None or loop.inverse is None:
        return lambda f: P(f) * Cf(f)
    q, M = loop.q, get(loop.inverse.model)
    dt, m = loop.plant.dt, loop.q.delay

    def full(f: Array) -> Array:
        zi = np.exp(-2j * np.pi * np.asarray(f) * dt)
        Q = q._q_zi(zi)
        return np.asarray(P(f) * (Cf(f) + Q * M(f)) / (1.0 - zi**m * Q))

    return full


def _bisect(fun: Any, lo: Array, hi: Array, its: int = 32) -> Array:
    """Vectorised bisection of sign changes of ``fun`` on the brackets ``[lo, hi]``."""
    lo, hi = np.array(lo, float), np.array(hi, float)
    glo = fun(lo) > 0
    for _ in range(its):
        mid = 0.5 * (lo + hi)
        gm = fun(mid) > 0
        same = gm == glo
        lo = np.where(same, mid, lo)
        hi = np.where(same, hi, mid)
    return np.asarray(0.5 * (lo + hi))


def loop_margins(
    loop: AddOnLoop, *, n_freq: int = 6000, _cache: dict[int, Any] | None = None
) -> Margins:
    """Gain, phase and delay margins and the peaks of ``|S|``, ``|T|`` of an add-on loop.

    Parameters
    ----------
    loop : AddOnLoop
        The loop (with or without ``Q``).
    n_freq : int
        Grid points (half log-spaced from ``1e-5 fs``, half linear) on
        which crossings are located before they are refined by bisection.

    Returns
    -------
    Margins

    Examples
    --------
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> mg = loop_margins(assemble_loop(P, C))
    >>> mg.stable, round(mg.phase_margin_deg, 1) > 30
    (True, True)
    """
    fs = 1.0 / loop.plant.dt
    n = max(int(n_freq) // 2, 16)
    f = np.unique(
        np.concatenate([np.geomspace(1e-5 * fs, fs / 2, n), np.linspace(0, fs / 2, n)[1:]])
    )
    Lf = _open_loop_fn(loop, _cache)
    L = Lf(f)
    S = 1.0 / (1.0 + L)
    T = L / (1.0 + L)
    iS, iT = int(np.argmax(np.abs(S))), int(np.argmax(np.abs(T)))
    # gain crossovers: sign changes of log|L|; phase lag to -1 there: phi in [0, 360)
    pm, fc, dm = math.inf, math.nan, math.inf
    lgv = np.log(np.abs(L))
    idx = np.nonzero(np.sign(lgv[:-1]) != np.sign(lgv[1:]))[0]
    if idx.size:
        fx = _bisect(lambda x: np.log(np.abs(Lf(x))), f[idx], f[idx + 1])
        lag = (np.degrees(np.angle(Lf(fx))) + 180.0) % 360.0
        signed = np.where(lag <= 180.0, lag, lag - 360.0)  # a lead margin is negative
        j = int(np.argmin(np.abs(signed)))
        pm, fc = float(signed[j]), float(fx[j])
        dm = float(np.min(np.radians(lag) / (2 * np.pi * fx)))
    # phase crossovers: L crosses the negative real axis
    gm, fgm, gml = math.inf, math.nan, math.inf
    imv = L.imag
    idx = np.nonzero(
        (np.sign(imv[:-1]) != np.sign(imv[1:])) & ((L[:-1].real < 0) | (L[1:].real < 0))
    )[0]
    if idx.size:
        fx = _bisect(lambda x: Lf(x).imag, f[idx], f[idx + 1])
        Lx = Lf(fx)
        neg = Lx.real < 0
        mag = 20 * np.log10(np.abs(Lx[neg]))
        fneg = fx[neg]
        up = mag < 0
        if np.any(up):
            j = int(np.argmax(mag[up]))
            gm, fgm = float(-mag[up][j]), float(fneg[up][j])
        if np.any(~up):
            gml = float(np.min(mag[~up]))
    return Margins(
        gain_margin_db=gm,
        gain_margin_hz=fgm,
        gain_margin_low_db=gml,
        phase_margin_deg=pm,
        crossover_hz=fc,
        delay_margin_s=dm,
        delay_margin_samples=dm * fs,
        peak_s_db=float(20 * np.log10(np.abs(S[iS]))),
        peak_s_hz=float(f[iS]),
        peak_t_db=float(20 * np.log10(np.abs(T[iT]))),
        peak_t_hz=float(f[iT]),
        stable=loop.is_stable(),
    )


@dataclass(frozen=True)
class LoopshapeAnalysis:
    """A ``Q`` design analysed on a baseline loop and its plant cases, before and after ``Q``.

    Parameters
    ----------
    q : QDesign
        The design.
    labels : tuple of str
        One label per case (the first is the nominal plant).
    before, after : tuple of Margins
        Margins of the baseline loop and of the loop with ``Q``, per case.
    robust : RobustCheck
        Closed-loop poles and the small-gain measure of the loop with ``Q``
        on the cases.
    waterbed : dict
        :meth:`AddOnLoop.waterbed` of the nominal loop with ``Q``.
    loop : AddOnLoop
        The nominal loop with ``Q``.
    """

    q: QDesign
    labels: tuple[str, ...]
    before: tuple[Margins, ...]
    after: tuple[Margins, ...]
    robust: RobustCheck
    waterbed: dict[str, Any]
    loop: AddOnLoop = field(repr=False, compare=False)

    def plot(self, ax: Any = None, n: int = 3000) -> Any:
        """Plot the nominal ``|S|`` without and with ``Q`` in dB (matplotlib imported here)."""
        import matplotlib.pyplot as plt

        if ax is None:
            _fig, ax = plt.subplots(figsize=(7, 3.5))
        fs = 1.0 / self.loop.plant.dt
        f = np.linspace(1.0, fs / 2, n)
        base = AddOnLoop(self.loop.plant, self.loop.controller)
        for lp, lab in ((base, "baseline S_o"), (self.loop, "with Q")):
            ax.plot(f, 20 * np.log10(np.maximum(np.abs(lp.sensitivity(f)), 1e-300)), label=lab)
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel("|S| (dB)")
        ax.grid(True, alpha=0.3)
        ax.legend()
        return ax

    @property
    def stable(self) -> bool:
        """Nominal loop with ``Q`` stable."""
        return bool(self.after[0].stable)

    @property
    def robust_all_variants(self) -> bool:
        """Every case stable with ``Q``."""
        return self.robust.all_stable

    def worst(self, which: Literal["before", "after"] = "after") -> dict[str, float]:
        """Worst margins over the cases (smallest GM, PM, DM; largest peaks)."""
        rows = self.before if which == "before" else self.after
        return {
            "gain_margin_db": min(r.gain_margin_db for r in rows),
            "phase_margin_deg": min((r.phase_margin_deg for r in rows), key=abs),
            "delay_margin_samples": min(r.delay_margin_samples for r in rows),
            "peak_s_db": max(r.peak_s_db for r in rows),
            "peak_t_db": max(r.peak_t_db for r in rows),
        }

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form: per case ``before``/``after`` margins, worst values, robustness."""
        return {
            "stable": self.stable,
            "robust_all_variants": self.robust_all_variants,
            "cases": [
                {"label": lab, "before": b.to_dict(), "after": a.to_dict()}
                for lab, b, a in zip(self.labels, self.before, self.after, strict=True)
            ],
            "worst_before": {k: _json_float(v) for k, v in self.worst("before").items()},
            "worst_after": {k: _json_float(v) for k, v in self.worst("after").items()},
            "max_pole_radius": self.robust.max_pole_radius.tolist(),
            "max_delta_t": self.robust.max_delta_t.tolist(),
            "waterbed": {
                k: (_json_float(v) if isinstance(v, float) else v) for k, v in self.waterbed.items()
            },
        }


def analyse_addon(
    plant: DiscreteModel,
    controller: DiscreteModel,
    q: QDesign,
    inverse: InverseModel,
    cases: Sequence[DiscreteModel],
    labels: Sequence[str],
    *,
    n_freq: int = 6000,
) -> LoopshapeAnalysis:
    """Margins before and after ``Q`` on the nominal plant and every case, plus robustness.

    Parameters
    ----------
    plant : DiscreteModel
        Nominal plant (input 0 control, output 0 measurement).
    controller : DiscreteModel
        Baseline controller.
    q : QDesign
        The design (``q.fs`` = plant rate).
    inverse : InverseModel
        ``z^-m P_hat^-1`` with ``m = q.delay``.
    cases : sequence of DiscreteModel
        True plants to analyse besides the nominal one, shape (n,).
    labels : sequence of str
        One label per case.
    n_freq : int
        Frequency grid of :func:`loop_margins`.

    Returns
    -------
    LoopshapeAnalysis
        Cases in the order nominal, then ``cases``.

    Examples
    --------
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> q = design_q([100.0], 0.9, 1, 1000.0, gain=0.5)
    >>> an = analyse_addon(P, C, q, stable_inverse(P, 1), [P.scale_output(1.2)], ["+20 %"])
    >>> an.labels, an.stable, an.robust_all_variants
    (('nominal', '+20 %'), True, True)
    """
    labs = ("nominal", *labels)
    if len(labs) != len(cases) + 1:
        msg = f"labels: expected {len(cases)} labels (one per case), got {len(labels)}"
        raise DimensionError(msg)
    nominal = assemble_loop(plant, controller, q, inverse)
    before, after = [], []
    cache: dict[int, Any] = {}
    for Pv in (plant, *cases):
        before.append(loop_margins(AddOnLoop(Pv, controller), n_freq=n_freq, _cache=cache))
        after.append(
            loop_margins(AddOnLoop(Pv, controller, q, inverse), n_freq=n_freq, _cache=cache)
        )
    rc = robust_stability(nominal, list(cases), list(labels))
    return LoopshapeAnalysis(q, labs, tuple(before), tuple(after), rc, nominal.waterbed(), nominal)


def analyse_baseline(base: BaselineLoop, q: QDesign) -> LoopshapeAnalysis:
    """Margins before/after ``q`` on a baseline loop's nominal plant and every case.

    Parameters
    ----------
    base : servoshape.loops.nss.BaselineLoop
        From :func:`servoshape.loops.nss.baseline_loop` (``nss-v1`` or a plant file
        with a controller).
    q : QDesign
        Designed at the loop's sample rate.

    Raises
    ------
    ParameterError
        If ``q`` was designed for another sample rate.

    Examples
    --------
    >>> from servoshape.loops.nss import baseline_loop
    >>> base = baseline_loop("nss-v1")
    >>> an = analyse_baseline(base, design_q([3000.0], 0.993, 3, base.fs, gain=0.5))
    >>> len(an.labels), an.stable
    (31, True)
    """
    if abs(q.fs - base.fs) > 1e-6 * base.fs:
        msg = f"--fs {q.fs:g}: plant {base.name} runs at {base.fs:g} Hz; pass --fs {base.fs:g}"
        raise ParameterError(msg)
    return analyse_addon(
        base.plant, base.controller, q, base.inverse(q.delay), base.cases, base.case_labels
    )


# --------------------------------------------------------------------------- minimum variance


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


MAX_DELAY = 1000
"""Longest delay ``m`` (samples) of the add-on: Chen's designs use 1-3; a delay of
thousands of samples is a unit mistake (seconds for samples) and would only build a
useless, huge delay line."""


def _check_delay(delay: int) -> int:
    m = int(delay) if isinstance(delay, int | np.integer) else -1
    if m < 1:
        msg = f"delay must be an integer >= 1 (samples); got {delay!r}"
        raise ParameterError(msg)
    if m > MAX_DELAY:
        msg = (
            f"delay must be <= {MAX_DELAY} samples (the add-on's z^-m); got {m}; give m in "
            "samples of the controller period (Chen's designs use 1-3)"
        )
        raise ParameterError(msg)
    return m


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
    m = _check_delay(delay)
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
    m = _check_delay(delay)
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


# --------------------------------------------------------------------------- scheduled Q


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
        self.delay = _check_delay(delay)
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


# --------------------------------------------------------------------------- robust design


@dataclass(frozen=True)
class RobustFamily:
    """The structured family of ``Q`` designs searched by :func:`design_q_robust`.

    Every candidate is ``design_q(bands, alpha, m, fs, b0=B_0, bandpass=eta,
    gain=k)`` with the fixed zeros of the paper's Table 1 combined as in
    Sec. 3.2.1,

        B_0 = (1 + rho z^-1)^n1 (1 - z^-1)^n2 prod_j (1 - 2 beta_j cos(w_j) z^-1 + beta_j^2 z^-2),

    where the last product (zeros ``beta_j e^{+-j w_j}``) is one of the
    ``notches`` options, placed on the uncertain resonance regions of the
    plant variants so that ``|Q|`` is small where ``P_hat^-1 P - 1`` is large.
    The family is the Cartesian product of the tuples below (``rho`` is
    dropped when ``n1 = 0``).

    Parameters
    ----------
    alphas : tuple of float
        Pole radii ``alpha`` of ``A(alpha z^-1)``, each in (0, 1).
    gains : tuple of float
        Gains ``k``, each in (0, 1].
    rhos : tuple of float
        ``rho`` of ``(1 + rho z^-1)``, each in (0, 1] (Table 1: [0.5, 1]).
    n1 : tuple of int
        Powers of ``(1 + rho z^-1)`` (high-frequency zeros), each >= 0.
    n2 : tuple of int
        Powers of ``(1 - z^-1)`` (low-frequency zeros), each >= 0.
    notches : tuple of tuple of (float, float)
        Options for the resonance zeros: each option is a tuple of
        ``(freq_hz, beta)`` pairs (``()``: none).
    etas : tuple of float or None
        IIR band-pass depths ``eta`` (Sec. 3.2.2); ``None``: no band-pass.

    Examples
    --------
    >>> fam = RobustFamily(alphas=(0.945,), gains=(0.8,), rhos=(0.7,), n1=(0, 1), n2=(0,))
    >>> [b0 for b0, _a, _e, _k in fam.candidates()]
    ['1', '1+0.7z^-1']
    >>> fam.size
    2
    """

    alphas: tuple[float, ...] = (0.93, 0.945, 0.96)
    gains: tuple[float, ...] = (0.5, 0.6, 0.7, 0.8, 0.9)
    rhos: tuple[float, ...] = (0.5, 0.7, 0.9, 1.0)
    n1: tuple[int, ...] = (0, 1, 2)
    n2: tuple[int, ...] = (0, 1)
    notches: tuple[tuple[tuple[float, float], ...], ...] = ((),)
    etas: tuple[float | None, ...] = (None,)

    def b0_specs(self) -> list[str]:
        """The distinct ``B_0`` specifications (:func:`parse_b0` syntax), in family order."""
        specs: list[str] = []
        for n1 in self.n1:
            for rho in self.rhos if n1 else (None,):
                for n2 in self.n2:
                    for notch in self.notches:
                        parts = []
                        if n1 and rho is not None:
                            fac = f"1+{_fmt(rho)}z^-1" if rho != 1.0 else "1+z^-1"
                            parts.append(f"({fac})^{n1}" if n1 > 1 else fac)
                        if n2:
                            parts.append(f"(1-z^-1)^{n2}" if n2 > 1 else "1-z^-1")
                        parts += [f"notch:{_fmt(fp)}:{_fmt(bt)}" for fp, bt in notch]
                        spec = "*".join(parts) if parts else "1"
                        if spec not in specs:
                            specs.append(spec)
        return specs

    def candidates(self) -> list[tuple[str, float, float | None, float]]:
        """All ``(b0 spec, alpha, eta, k)`` tuples, in a fixed order."""
        return [
            (b0, float(a), None if e is None else float(e), float(k))
            for b0 in self.b0_specs()
            for a in self.alphas
            for e in self.etas
            for k in self.gains
        ]

    @property
    def size(self) -> int:
        """Number of candidates."""
        return len(self.candidates())


def _fmt(x: float) -> str:
    return f"{float(x):g}"


@dataclass(frozen=True)
class RobustDesign:
    """Result of :func:`design_q_robust`: the best robustly stable ``Q`` of a family.

    Parameters
    ----------
    q : QDesign
        The winning design.
    b0 : str
        Its fixed zeros (:func:`parse_b0` syntax).
    label : str
        A one-line description (structure, ``alpha``, ``eta``, ``k``).
    predicted_variance : float
        Predicted nominal PES variance ``sum |S/S_o|^2 Phi_o`` (units of the
        baseline spectrum).
    baseline_variance : float
        The baseline PES variance ``mean(Phi_o)``.
    pole_radius : numpy.ndarray
        Largest closed-loop pole modulus per plant case, shape (n,).
    nominal_pole_radius : float
        Largest closed-loop pole modulus with the nominal plant.
    labels : tuple of str
        One label per plant case.
    margin : float
        Required stability margin: every radius ``<= 1 - margin``.
    n_candidates : int
        Size of the family.
    n_checked : int
        Candidates whose poles were examined (best-first, up to the winner).
    n_pole_evaluations : int
        Closed-loop eigenvalue problems solved.
    rejected : tuple of (str, float, str)
        Better-ranked candidates that failed: ``(label, predicted 3 sigma,
        first failing case)``, in ranking order.
    """

    q: QDesign
    b0: str
    label: str
    predicted_variance: float
    baseline_variance: float
    pole_radius: Array
    nominal_pole_radius: float
    labels: tuple[str, ...]
    margin: float
    n_candidates: int
    n_checked: int
    n_pole_evaluations: int
    rejected: tuple[tuple[str, float, str], ...] = ()

    @property
    def predicted_three_sigma(self) -> float:
        """``3 sqrt(predicted_variance)``."""
        return 3.0 * math.sqrt(self.predicted_variance)

    @property
    def predicted_reduction_pct(self) -> float:
        """Predicted 3-sigma reduction against the baseline (%)."""
        return 100.0 * (1.0 - math.sqrt(self.predicted_variance / self.baseline_variance))

    @property
    def worst_pole_radius(self) -> float:
        """Largest closed-loop pole modulus over all cases (and the nominal plant)."""
        return float(max(np.max(self.pole_radius), self.nominal_pole_radius))

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON summary."""
        return {
            "label": self.label,
            "b0": self.b0,
            "alpha": list(self.q.alpha),
            "eta": self.q.eta,
            "gain": self.q.gain,
            "predicted_three_sigma": self.predicted_three_sigma,
            "predicted_reduction_pct": self.predicted_reduction_pct,
            "worst_pole_radius": self.worst_pole_radius,
            "margin": self.margin,
            "n_candidates": self.n_candidates,
            "n_checked": self.n_checked,
            "n_pole_evaluations": self.n_pole_evaluations,
            "q": self.q.to_dict(),
        }


def _fixed_part(plant: DiscreteModel, controller: DiscreteModel, inverse: InverseModel) -> Array:
    """The loop of Fig. 2 without ``Q``: from the ``Q`` output ``v`` to its input ``e_q``.

    Returns the stacked ``[[A, B], [C, D]]`` of ``e_q = z^-m P^-1 y - z^-m u``
    with ``u = C(-y) - v``, ``y = P u`` (disturbances zero).
    """
    P = plant.select([0], [0])
    dl = delay_line(1, inverse.delay, plant.dt)
    blocks = [P, controller, inverse.model, dl]
    # block outputs Y = [y, c, uhat, udel]; block inputs U = [u, e, y_inv, u_del]
    Mx = np.zeros((4, 4))
    Nx = np.zeros((4, 1))
    Mx[0, 1], Nx[0, 0] = 1.0, -1.0  # u = c - v
    Mx[1, 0] = -1.0  # e = -y
    Mx[2, 0] = 1.0  # inverse sees y
    Mx[3, 1], Nx[3, 0] = 1.0, -1.0  # delay sees u
    Cy = np.array([[0.0, 0.0, 1.0, -1.0]])
    g = interconnect(blocks, Mx, Nx, Cy, np.zeros((1, 1)))
    return np.block([[g.A, g.B], [g.C, g.D]])


def _max_radius_with_q(fixed: Array, qss: tuple[Array, Array, Array, float]) -> float:
    """Largest closed-loop pole modulus of the fixed part ``[[A, B], [C, D]]`` closed by ``Q``."""
    n = fixed.shape[0] - 1
    Ag, Bg, Cg, Dg = fixed[:n, :n], fixed[:n, n:], fixed[n:, :n], float(fixed[n, n])
    Aq, Bq, Cq, Dq = qss
    s = 1.0 / (1.0 - Dq * Dg)
    top = np.hstack([Ag + s * Dq * (Bg @ Cg), s * (Bg @ Cq)])
    bot = np.hstack([(1.0 + Dg * s * Dq) * (Bq @ Cg), Aq + Dg * s * (Bq @ Cq)])
    ev = np.linalg.eigvals(np.vstack([top, bot]))
    return float(np.max(np.abs(ev)))


def _q_companion(q: QDesign) -> tuple[Array, Array, Array, float]:
    """A direct-form realisation of ``Q`` (cheap; used only to reject clear failures)."""
    n = max(q.q_num.size, q.q_den.size)
    b = np.zeros(n)
    a = np.zeros(n)
    b[: q.q_num.size] = q.q_num
    a[: q.q_den.size] = q.q_den
    A, B, C, D = signal.tf2ss(b, a)
    return A, B, C, float(D[0, 0])


def _q_sos(q: QDesign) -> tuple[Array, Array, Array, float]:
    qm = q.to_model()
    return qm.A, qm.B, qm.C, float(qm.D[0, 0])


def _check_psd(psd: Any) -> Array:
    S = np.asarray(check_finite("baseline_psd", psd), float).ravel()
    if S.size < 8 or S.size % 2 or np.any(S < 0):
        msg = (
            "baseline_psd must be the baseline PES spectrum on the full-circle grid "
            f"w_k = 2 pi k / N (N even, >= 8, non-negative); got N={S.size}"
        )
        raise ParameterError(msg)
    return S


class _PESModel:
    """Nominal ``|S/S_o|^2`` weighting of the baseline PES spectrum on the half grid."""

    def __init__(self, base: AddOnLoop, inverse: InverseModel, psd: Array) -> None:
        fs = 1.0 / base.plant.dt
        N = psd.size
        k = np.arange(N // 2 + 1)
        self.f = k * fs / N
        wts = np.full(k.size, 2.0 / N)
        wts[0] = wts[-1] = 1.0 / N
        self.wpsd = wts * psd[: N // 2 + 1]
        # DC is evaluated just above 0 Hz: an integrator in C or P has its pole at z = 1
        fe = self.f.copy()
        fe[0] = 1e-6 * fs / N
        P = base.plant.freqresp(fe)[:, 0, 0]
        Cf = base.controller.freqresp(fe)[:, 0, 0]
        self.zi = np.exp(-2j * np.pi * self.f / fs)
        self.zm = self.zi**inverse.delay
        # S / S_o = (1 - z^-m Q) / (1 + Q S_o (z^-m P^-1 P - z^-m))
        self.g = (inverse.freqresp(fe) * P - self.zm) / (1.0 + P * Cf)
        self.baseline = float(np.sum(self.wpsd))

    def coarse(self, bins: int) -> _PESModel:
        """The same model on about ``bins`` points (each carrying its bin's spectral mass)."""
        n = self.f.size
        b = max(1, (n - 1) // max(int(bins), 1))
        if b == 1:
            return self
        idx = np.arange(0, n, b)
        edges = np.concatenate([[0], (idx[:-1] + idx[1:] + 1) // 2])
        out = object.__new__(_PESModel)
        out.f, out.zi, out.zm, out.g = self.f[idx], self.zi[idx], self.zm[idx], self.g[idx]
        out.wpsd = np.add.reduceat(self.wpsd, edges)
        out.baseline = self.baseline
        return out

    def variance(self, q: QDesign) -> float:
        return self.variance_of(q._q_zi(self.zi))

    def variance_of(self, Q: Array) -> float:
        r = (1.0 - self.zm * Q) / (1.0 + Q * self.g)
        return float(np.sum((r.real**2 + r.imag**2) * self.wpsd))


def predict_pes_variance(
    base: AddOnLoop, inverse: InverseModel, q: QDesign, baseline_psd: Any
) -> float:
    """Nominal PES variance with ``Q`` from the baseline PES spectrum (frequency-domain proxy).

    With any output disturbance ``d`` and plant-input noise entering before
    the measurement, the PES is ``S (d + P_w w)``, so its spectrum is
    ``|S/S_o|^2 Phi_o`` with ``Phi_o`` the baseline PES spectrum and
    ``S/S_o = (1 - z^-m Q)/(1 + Q S_o (z^-m P^-1 P - z^-m))`` evaluated with
    the nominal plant (eq. 2).  Exact for the nominal LTI loop, up to the
    frequency grid.

    Parameters
    ----------
    base : AddOnLoop
        The baseline loop (nominal plant and ``C``, no ``Q``).
    inverse : InverseModel
        ``z^-m P^-1`` (``m`` must equal ``q.delay``).
    q : QDesign
        The filter to assess.
    baseline_psd : array_like
        Baseline PES spectrum on the full-circle grid ``w_k = 2 pi k / N``,
        normalised so that ``var = mean(psd)`` (as :func:`mv_bound_from_psd`);
        shape (N,), N even.

    Returns
    -------
    float
        Predicted PES variance (units of ``baseline_psd``).

    Examples
    --------
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> base = assemble_loop(P, C)
    >>> q = design_q([100.0], 0.9, 1, 1000.0)
    >>> psd = np.ones(1024)  # white PES of unit variance
    >>> v = predict_pes_variance(base, stable_inverse(P, 1), q, psd)
    >>> bool(v > 1.0)  # white PES: any causal Q behind a delay only adds (waterbed)
    True
    """
    if inverse.delay != q.delay:
        msg = f"inverse has delay m={inverse.delay} but Q has m={q.delay}; use one m for both"
        raise ParameterError(msg)
    return _PESModel(base, inverse, _check_psd(baseline_psd)).variance(q)


def design_q_robust(
    bands_hz: float | Sequence[float],
    delay: int,
    base: AddOnLoop,
    inverse: InverseModel,
    plants: Sequence[DiscreteModel],
    baseline_psd: Any,
    *,
    family: RobustFamily | None = None,
    labels: Sequence[str] | None = None,
    margin: float = 1e-4,
    gain_margin: float = 1.0,
    max_checks: int = 2000,
    rank_bins: int = 2048,
) -> RobustDesign:
    """Best ``Q`` of a structured family that keeps every plant variant stable.

    Beyond the paper (which designs for the nominal plant): every candidate
    of ``family`` (:class:`RobustFamily`: fixed zeros of Table 1 combined,
    resonance zeros, band-pass ``eta``, ``alpha``, ``k``) is ranked by its
    predicted nominal PES variance (:func:`predict_pes_variance`, the
    baseline PES spectrum weighted by ``|S/S_o|^2``); candidates are then
    examined best-first, and the first whose add-on loop has every
    closed-loop pole inside ``|z| <= 1 - margin`` for the nominal plant and
    for every plant in ``plants`` wins.  So the result is the
    lowest-predicted-variance member of the family subject to robust
    stability.  The search is deterministic (fixed candidate order, ties
    broken by that order); the plant that rejected the last candidate is
    checked first for the next one, which changes the work, not the result.

    Parameters
    ----------
    bands_hz : float or sequence of float
        Band centres (Hz), as for :func:`design_q`.
    delay : int
        ``m`` (samples), equal to ``inverse.delay``.
    base : AddOnLoop
        The baseline loop (nominal plant, controller ``C``, no ``Q``).
    inverse : InverseModel
        ``z^-m P_hat^-1``.
    plants : sequence of DiscreteModel
        True plants to be robust against (input 0 the control, output 0 the
        measurement), shape (n,).
    baseline_psd : array_like
        Baseline PES spectrum on the full-circle grid ``w_k = 2 pi k / N``
        with ``var = mean(psd)``, shape (N,), N even.
    family : RobustFamily, optional
        The search family (default :class:`RobustFamily()`).
    labels : sequence of str, optional
        One label per plant.
    margin : float
        Stability margin on the pole radius, in [0, 1).
    gain_margin : float
        ``>= 1``: the loops must also meet the pole-radius margin with ``Q``
        scaled by this factor (a gain margin of the add-on path; 1: none).
    max_checks : int
        Most candidates whose poles are examined before giving up.
    rank_bins : int
        The ranking uses the spectrum merged into about this many bins over
        [0, fs/2] (midpoint rule; 0.1 % of the variance at 2048 on nss-v1);
        the winner's ``predicted_variance`` is re-evaluated on the full grid.

    Returns
    -------
    RobustDesign

    Raises
    ------
    InfeasibleError
        If no examined candidate is robustly stable.
    ParameterError, DimensionError
        Bad arguments.

    Examples
    --------
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> base = assemble_loop(P, C)
    >>> w = 2 * np.pi * np.arange(2048) / 2048
    >>> psd = 1.0 + 50.0 / np.abs(1 - 1.6 * np.cos(0.63) * np.exp(-1j * w)
    ...                           + 0.64 * np.exp(-2j * w)) ** 2
    >>> fam = RobustFamily(alphas=(0.9,), gains=(0.5, 1.0), n1=(0,), n2=(0,))
    >>> rd = design_q_robust([100.0], 1, base, stable_inverse(P, 1),
    ...                      [P.scale_output(g) for g in (0.5, 1.5)], psd, family=fam)
    >>> rd.q.gain, rd.worst_pole_radius < 1.0, rd.predicted_reduction_pct > 0
    (1.0, True, True)
    """
    fam = RobustFamily() if family is None else family
    if not isinstance(fam, RobustFamily):
        msg = f"family must be a RobustFamily; got {type(fam).__name__}"
        raise ParameterError(msg)
    if not isinstance(base, AddOnLoop) or base.q is not None:
        msg = "base must be the baseline AddOnLoop (assemble_loop(P, C) without q)"
        raise ParameterError(msg)
    if not isinstance(inverse, InverseModel):
        msg = f"inverse must be an InverseModel (stable_inverse); got {type(inverse).__name__}"
        raise ParameterError(msg)
    m = _check_delay(delay)
    if inverse.delay != m:
        msg = f"inverse has delay m={inverse.delay} but delay={m}; use one m for both"
        raise ParameterError(msg)
    mg = float(check_finite("margin", margin))
    if not 0.0 <= mg < 1.0:
        msg = f"margin must lie in [0, 1) (pole radius <= 1 - margin); got {mg:g}"
        raise ParameterError(msg)
    gm = float(check_finite("gain_margin", gain_margin))
    if gm < 1.0:
        msg = f"gain_margin must be >= 1 (Q scaled by it must stay stable); got {gm:g}"
        raise ParameterError(msg)
    scales = (1.0,) if gm == 1.0 else (gm, 1.0)
    plants = list(plants)
    labs = tuple(labels) if labels is not None else tuple(f"case {i}" for i in range(len(plants)))
    if len(labs) != len(plants):
        msg = f"labels: expected {len(plants)} labels (one per plant), got {len(labs)}"
        raise DimensionError(msg)
    fs = 1.0 / base.plant.dt
    pes = _PESModel(base, inverse, _check_psd(baseline_psd))
    rank = pes.coarse(rank_bins)
    fixed = [_fixed_part(base.plant, base.controller, inverse)]
    fixed += [_fixed_part(Pv, base.controller, inverse) for Pv in plants]
    case_names = ("nominal", *labs)

    # rank: Q is linear in k, so Q(e^-jw) is evaluated once per (B0, alpha, eta)
    cands = fam.candidates()
    ranked: list[tuple[float, int]] = []
    unit: dict[tuple[str, float, float | None], Array | None] = {}
    for i, (b0, a, eta, k) in enumerate(cands):
        key = (b0, a, eta)
        if key not in unit:
            try:  # ranking only: the examined candidates are verified below
                q1 = design_q(bands_hz, a, m, fs, b0=b0, bandpass=eta, gain=1.0, _verified=False)
            except ParameterError:
                unit[key] = None  # e.g. a resonance zero on a band: not a member
            else:
                unit[key] = q1._q_zi(rank.zi)
        Q1 = unit[key]
        if Q1 is not None:
            ranked.append((rank.variance_of(k * Q1), i))
    ranked.sort()

    # best-first: reject with the cheap direct-form realisation when a pole is clearly
    # outside (radius > 1 - margin + _SCREEN_TOL); accept only on the SOS realisation
    order = list(range(len(fixed)))
    rejected: list[tuple[str, float, str]] = []
    n_eval = 0
    for n_checked, (var, i) in enumerate(ranked[:max_checks], start=1):
        b0, a, eta, k = cands[i]
        try:
            q = design_q(bands_hz, a, m, fs, b0=b0, bandpass=eta, gain=k)
        except ParameterError:  # fails its own specification: not a member
            rejected.append(
                (f"B0={b0}, alpha={_fmt(a)}, k={_fmt(k)}", 3.0 * math.sqrt(var), "design")
            )
            continue
        bad = -1
        for real in (_q_companion, _q_sos):
            Aq, Bq, Cq, Dq = real(q)
            tol = _SCREEN_TOL if real is _q_companion else 0.0
            radii = np.full(len(fixed), np.nan)
            for g in scales:
                for j in order:
                    r = _max_radius_with_q(fixed[j], (Aq, Bq, g * Cq, g * Dq))
                    radii[j] = r if g == 1.0 else max(radii[j], r)
                    n_eval += 1
                    if not r <= 1.0 - mg + tol:
                        bad = j
                        break
                if bad >= 0:
                    break
            if bad >= 0:
                break
        if bad >= 0:
            order.remove(bad)
            order.insert(0, bad)
            rejected.append((_robust_label(q, b0), 3.0 * math.sqrt(var), case_names[bad]))
            continue
        return RobustDesign(
            q=q,
            b0=b0,
            label=_robust_label(q, b0),
            predicted_variance=pes.variance(q),
            baseline_variance=pes.baseline,
            pole_radius=radii[1:],
            nominal_pole_radius=float(radii[0]),
            labels=labs,
            margin=mg,
            n_candidates=len(cands),
            n_checked=n_checked,
            n_pole_evaluations=n_eval,
            rejected=tuple(rejected),
        )
    msg = (
        f"design_q_robust: none of the {min(len(ranked), max_checks)} best of {len(cands)} "
        f"candidates keeps all {len(plants)} plants stable with pole radius <= 1 - {mg:g}; "
        "add resonance zeros (RobustFamily.notches) where the variants move the "
        "resonances, lower the gains, or raise max_checks"
    )
    raise InfeasibleError(msg, blocking="robust stability", suggestion="RobustFamily.notches")


def _robust_label(q: QDesign, b0: str) -> str:
    parts = [f"B0={b0}", f"alpha={_fmt(q.alpha[0])}"]
    if len(set(q.alpha)) > 1:
        parts[1] = "alpha=" + "/".join(_fmt(a) for a in q.alpha)
    if q.eta is not None:
        parts.append(f"eta={_fmt(q.eta)}")
    parts.append(f"k={_fmt(q.gain)}")
    return ", ".join(parts)
