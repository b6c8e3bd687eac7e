"""Fixed zeros ``B_0(z^-1)`` of Q (the paper's Table 1): the record and its parser."""

from __future__ import annotations

__all__ = ["FixedZeros", "parse_b0"]

import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._io import dataclass_to_dict
from ..errors import ParameterError
from .polynomials import _band_factors, _polyval_zinv, _prod, _zinv

Array = np.ndarray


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

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`)."""
        return dataclass_to_dict(self)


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
