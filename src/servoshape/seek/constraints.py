"""Constraint rows (16)-(29) of Boettcher et al. (2012), scaled to unit infinity-norm.

Every constraint is a two-sided row ``lo <= g r + q <= hi`` over the stacked
references ``r`` (``M n_r`` variables).  Groups (built only when set):

``settle``
    ``|y_G(k) - y_t| <= eps`` for ``k >= k*`` (eq. 16), up to the horizon end.
``targeting``
    ``y_lo <= y_G(k) <= y_hi`` for ``k < k*`` (only with ``y_bounds``).
``u``, ``du``
    plant-input amplitude and rate (eq. 17-18).
``r``, ``dr``
    reference amplitude (eq. 22, variable bounds) and rate ``E r`` (eq. 26-28,
    plus the last step from ``r(M-1)`` to the residual ``r_s``).
``output:NAME``
    amplitude bounds on a further linear output ``c x(k)`` of the plant state.

The settle and targeting groups share the ``y_G`` rows; their bounds are set
per ``k*`` (rows before ``k*`` without targeting bounds are free), so a
bisection changes only row bounds.  Each row is divided by its infinity-norm
(plant-input rows can be 1e6 larger than output rows, pitfall P1); rows that do
not depend on ``r`` at all (e.g. ``y_G(0)`` with ``D = 0``) are kept aside as
constant checks.
"""

from __future__ import annotations

__all__ = ["ConstraintStack", "Limit", "as_limit", "reference_rate_matrix"]

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ParameterError

Array = np.ndarray
Limit = tuple[float, float]
INF = np.inf


def as_limit(name: str, value: Any) -> Limit | None:
    """Turn ``x`` (symmetric, > 0) or ``(lo, hi)`` into ``(lo, hi)``; ``None`` stays ``None``.

    Examples
    --------
    >>> as_limit("u_max", 3000)
    (-3000.0, 3000.0)
    >>> as_limit("y_bounds", (-1, 11))
    (-1.0, 11.0)
    """
    if value is None:
        return None
    if np.ndim(value) == 0:
        v = float(value)
        if not np.isfinite(v) or v <= 0:
            msg = (
                f"{name} must be a finite number > 0 (a symmetric limit) or (lo, hi); got {value!r}"
            )
            raise ParameterError(msg)
        return (-v, v)
    try:
        lo, hi = (float(x) for x in value)
    except (TypeError, ValueError) as exc:
        msg = f"{name} must be a number > 0 or a pair (lo, hi); got {value!r}"
        raise ParameterError(msg) from exc
    if np.isnan(lo) or np.isnan(hi) or not lo < hi or (np.isinf(lo) and np.isinf(hi)):
        msg = f"{name} = (lo, hi) needs lo < hi and at least one finite bound; got {value!r}"
        raise ParameterError(msg)
    return (lo, hi)


def reference_rate_matrix(M: int, n_r: int) -> Array:
    """The difference matrix E of eq. (28), shape (M n_r, M n_r): ``(E r)(k) = r(k) - r(k-1)``.

    Examples
    --------
    >>> reference_rate_matrix(3, 1).astype(int).tolist()
    [[1, 0, 0], [-1, 1, 0], [0, -1, 1]]
    """
    n = M * n_r
    return np.eye(n) - np.eye(n, k=-n_r)


@dataclass
class ConstraintStack:
    """All constraint rows of one seek problem (one or several models).

    Rows are stored raw (signal units) and scaled; :meth:`bounds` returns the
    scaled bounds for a given ``k*`` with groups relaxed or widened.

    Attributes
    ----------
    G : ndarray, shape (R, nv)
        Scaled coefficient rows (non-constant rows only).
    scale : ndarray, shape (R,)
        Infinity-norm of each raw row.
    q : ndarray, shape (R,)
        Offset of each row (``Omega x0 + Delta``, signal units).
    lo, hi : ndarray, shape (R,)
        Raw bounds of rows whose bounds do not depend on ``k*``.
    group : ndarray of int, shape (R,)
        Index into :attr:`names` (``y`` rows carry the index of ``settle``).
    is_y : ndarray of bool
        Rows on ``y_G`` (settle before/after ``k*``).
    k : ndarray of int
        Time index of each row.
    settle_lo, settle_hi, targ_lo, targ_hi : ndarray, shape (R,)
        Bounds of ``y`` rows after and before ``k*``.
    const_* : ndarray
        The same for the constant rows.
    col_lo, col_hi : ndarray, shape (nv,)
        Reference amplitude bounds (``-inf``/``inf`` when unset).
    names : list of str
        Group names present.
    col_k : ndarray of int, shape (nv,), optional
        Time index of each column (``hold`` only).
    col_hold : ndarray, shape (nv,), optional
        ``hold``: every column from ``k*`` on is fixed to this value (the
        reference's final value: a command that ends by the settle sample).
    """

    G: Array
    scale: Array
    q: Array
    lo: Array
    hi: Array
    group: Array
    is_y: Array
    k: Array
    settle_lo: Array
    settle_hi: Array
    targ_lo: Array
    targ_hi: Array
    row_model: Array
    row_sig: Array
    const_q: Array
    const_lo: Array
    const_hi: Array
    const_group: Array
    const_is_y: Array
    const_k: Array
    const_settle: Array
    const_targ: Array
    const_model: Array
    const_sig: Array
    col_lo: Array
    col_hi: Array
    names: list[str]
    has_targeting: bool
    col_k: Array | None = None
    col_hold: Array | None = None

    @property
    def n_rows(self) -> int:
        """Number of (non-constant) rows."""
        return int(self.G.shape[0])

    def raw_bounds(
        self,
        k_star: int,
        *,
        relax: tuple[str, ...] = (),
        widen: dict[str, float] | None = None,
        const: bool = False,
    ) -> tuple[Array, Array]:
        """Raw (signal-unit) bounds of every row for ``k*``."""
        if const:
            is_y, kk, grp = self.const_is_y, self.const_k, self.const_group
            lo, hi = self.const_lo.copy(), self.const_hi.copy()
            s_lo, s_hi = self.const_settle[0], self.const_settle[1]
            t_lo, t_hi = self.const_targ[0], self.const_targ[1]
        else:
            is_y, kk, grp = self.is_y, self.k, self.group
            lo, hi = self.lo.copy(), self.hi.copy()
            s_lo, s_hi, t_lo, t_hi = self.settle_lo, self.settle_hi, self.targ_lo, self.targ_hi
        after = is_y & (kk >= k_star)
        before = is_y & (kk < k_star)
        lo[after], hi[after] = s_lo[after], s_hi[after]
        lo[before], hi[before] = t_lo[before], t_hi[before]
        widen = widen or {}
        for name, factor in widen.items():
            sel = self._select(name, grp, after, before)
            lo[sel], hi[sel] = _widen(lo[sel], hi[sel], factor)
        for name in relax:
            sel = self._select(name, grp, after, before)
            lo[sel], hi[sel] = -INF, INF
        return lo, hi

    def _select(self, name: str, grp: Array, after: Array, before: Array) -> Array:
        if name == "settle":
            return after
        if name == "targeting":
            return before
        if name not in self.names:
            return np.zeros(grp.shape, dtype=bool)
        return np.asarray(grp == self.names.index(name))

    def bounds(
        self,
        k_star: int,
        *,
        relax: tuple[str, ...] = (),
        widen: dict[str, float] | None = None,
    ) -> tuple[Array, Array, Array, Array, bool]:
        """Scaled row bounds, column bounds and the constant-row verdict for ``k*``.

        Returns
        -------
        lo, hi : ndarray, shape (R,)
            ``(bound - q) / scale``.
        col_lo, col_hi : ndarray, shape (nv,)
            Variable bounds.
        const_ok : bool
            False if a row that does not depend on ``r`` already violates its
            bound (infeasible whatever ``r``).
        """
        lo, hi = self.raw_bounds(k_star, relax=relax, widen=widen)
        lo_s = (lo - self.q) / self.scale
        hi_s = (hi - self.q) / self.scale
        clo, chi = self.col_lo.copy(), self.col_hi.copy()
        if "r" in relax:
            clo[:], chi[:] = -INF, INF
        elif widen and "r" in widen:
            clo, chi = _widen(clo, chi, widen["r"])
        if self.col_hold is not None and self.col_k is not None and "hold" not in relax:
            sel = self.col_k >= k_star
            clo[sel] = chi[sel] = self.col_hold[sel]
        const_ok = True
        if self.const_q.size:
            c_lo, c_hi = self.raw_bounds(k_star, relax=relax, widen=widen, const=True)
            tol = 1e-9 * np.maximum(1.0, np.abs(self.const_q))
            const_ok = bool(
                np.all(self.const_q >= c_lo - tol) and np.all(self.const_q <= c_hi + tol)
            )
        return lo_s, hi_s, clo, chi, const_ok

    def blocking_constant_groups(self, k_star: int) -> list[str]:
        """Groups holding a constant row that violates its bound at ``k*``."""
        if not self.const_q.size:
            return []
        c_lo, c_hi = self.raw_bounds(k_star, const=True)
        bad = (self.const_q < c_lo - 1e-9) | (self.const_q > c_hi + 1e-9)
        out = []
        for i in np.flatnonzero(bad):
            if self.const_is_y[i]:
                out.append("settle" if self.const_k[i] >= k_star else "targeting")
            else:
                out.append(self.names[self.const_group[i]])
        return sorted(set(out))


def _widen(lo: Array, hi: Array, factor: float) -> tuple[Array, Array]:
    """Scale the half-width of ``[lo, hi]`` by ``factor`` about its centre (one-sided: outward)."""
    lo, hi = lo.copy(), hi.copy()
    both = np.isfinite(lo) & np.isfinite(hi)
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
    lo[both], hi[both] = c[both] - factor * h[both], c[both] + factor * h[both]
    one_lo = np.isfinite(lo) & ~both
    one_hi = np.isfinite(hi) & ~both
    lo[one_lo] -= (factor - 1.0) * np.maximum(np.abs(lo[one_lo]), 1.0)
    hi[one_hi] += (factor - 1.0) * np.maximum(np.abs(hi[one_hi]), 1.0)
    return lo, hi
