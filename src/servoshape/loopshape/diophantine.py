"""The Diophantine equation ``A K + z^-m B_0 B' = C`` (eq. 10) by a square Sylvester system."""

from __future__ import annotations

__all__ = ["Diophantine", "solve_diophantine"]

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._io import dataclass_to_dict
from ..budget import check_bytes
from ..errors import ParameterError, check_finite

Array = np.ndarray

_COND_MAX = 1e11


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

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`)."""
        return dataclass_to_dict(self)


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
