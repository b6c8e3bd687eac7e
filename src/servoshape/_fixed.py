"""Fixed-point helpers and C literals shared by :mod:`~servoshape.export` and
:mod:`~servoshape.firmware` (one definition each).

* :func:`int_shift`: the largest Q shift ``s`` with every ``round(x * 2^s)``
  inside the signed ``bits`` range (int16 by default), optionally capped;
* :func:`c_literal`: a C floating literal of a value, ``float`` (``1.5f``,
  9 significant digits: exact for float32) or ``double`` (``repr``: exact).
"""

from __future__ import annotations

__all__ = ["c_literal", "int_shift"]

import math
from typing import Any, Literal

import numpy as np

#: Lowest shift tried (a value near the float range needs ``2^-100`` and less).
_MIN_SHIFT = -1100


def int_shift(x: Any, bits: int = 16, cap: int | None = None) -> int:
    """Largest shift ``s`` with ``|round(x * 2^s)| <= 2^(bits-1) - 1`` for every value.

    Parameters
    ----------
    x : array_like
        Finite values (any shape).
    bits : int
        Word length of the signed integer (16: int16).
    cap : int, optional
        Largest shift returned (e.g. 15 for coefficients whose ``1.0`` must
        stay representable as ``2^15``).

    Returns
    -------
    int
        The shift; ``bits - 1`` (or ``cap``) for an all-zero array.

    Examples
    --------
    >>> int_shift([1.0]), int_shift([0.5, -0.25]), int_shift([40000.0]), int_shift([1e-9], cap=15)
    (14, 15, -1, 15)
    """
    a = np.asarray(x, dtype=float)
    top = 2 ** (bits - 1) - 1
    peak = float(np.max(np.abs(a))) if a.size else 0.0
    if peak == 0.0:
        s = bits - 1
    else:
        s = math.floor(math.log2(top / peak))
        while s > _MIN_SHIFT and np.max(np.abs(np.round(a * 2.0**s))) > top:
            s -= 1
    return int(s if cap is None else min(s, cap))


def c_literal(v: float, kind: Literal["float", "double"] = "float") -> str:
    """A C literal of ``v``: ``"float"`` (``9g`` digits and an ``f`` suffix) or ``"double"``.

    Always carries a decimal point or an exponent, so C never reads an integer.

    Examples
    --------
    >>> c_literal(1.0), c_literal(0.1), c_literal(1.0, "double"), c_literal(1e-30, "double")
    ('1.0f', '0.1f', '1.0', '1e-30')
    """
    if kind == "float":
        text = f"{float(v):.9g}"
        if not any(c in text for c in ".e"):
            text += ".0"
        return text + "f"
    text = repr(float(v))
    if not any(ch in text for ch in ".en"):
        text += ".0"
    return text
