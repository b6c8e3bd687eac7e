"""Cheap infeasibility proofs before any LP: the settle band, and the reach of ``u_max``.

**Reach.**  With ``x(0) = 0`` the plant output is ``y(k) = sum_j h(j) u(k-1-j)``
(``h``: the plant's Markov parameters from its input to its output, the
plant the controller drives), so any input with ``|u| <= u_max`` gives

    ``|y(k)| <= u_max * sum_{j < k} |h(j)|  =: R(k)``,

whatever the controller, the references or the loop (closed or open) do:
the bound is on the plant alone.  ``R`` grows with ``k``; a search over
horizons up to ``N_cap`` samples (the largest any formulation may build,
:func:`horizon_cap`) can only settle a length ``t`` if ``R(N_cap) >= |t| -
eps`` (the output must be inside the band by the last row).  A length that
fails this is infeasible for every horizon the tool can pose -- a proof --
and is refused in milliseconds, with the ``u_max`` the bound needs.
The Markov parameters are summed by chunks (``h(j + qL) = (C A^(qL)) (A^j B)``),
``L + N_cap / L`` small products instead of ``N_cap``.

**Band.**  The settle band must be finite and > 0 (checked before any search).
"""

from __future__ import annotations

__all__ = [
    "check_reach",
    "check_seek_budget",
    "check_settle_band",
    "horizon_cap",
    "reach_bound",
    "settle_lower_bound",
]

import math
from typing import Any

import numpy as np

from ..budget import current
from ..errors import ParameterError
from ..loops.closed import ClosedLoop
from ..lti import DiscreteModel

Array = np.ndarray
_CHUNK = 1024
_SAFETY = 1e-3  # relative margin on the bound (rounding in the sums): refuse only below it


def check_settle_band(settle_band: Any, parameter: str = "settle_band") -> float:
    """``settle_band`` as a float, or :class:`ParameterError` unless finite and > 0.

    Examples
    --------
    >>> check_settle_band(0.1)
    0.1
    >>> check_settle_band(0.0)
    Traceback (most recent call last):
    ...
    servoshape.errors.ParameterError: settle_band must be finite and > 0 ...
    """
    try:
        v = float(np.max(np.abs(np.asarray(settle_band, dtype=float))))
        lo = float(np.min(np.asarray(settle_band, dtype=float)))
    except (TypeError, ValueError):
        v, lo = math.nan, math.nan
    if not (math.isfinite(v) and lo > 0.0):
        msg = (
            f"{parameter} must be finite and > 0 (the settle band half-width, output units); "
            f"got {settle_band!r}; pass e.g. 0.1"
        )
        raise ParameterError(msg)
    return float(settle_band) if np.ndim(settle_band) == 0 else v


def _u_bound(u_max: Any, n_u: int) -> Array | None:
    """Per plant input, ``max |u|`` allowed by ``u_max`` (scalar, per input, or (lo, hi))."""
    if u_max is None:
        return None
    a = np.asarray(u_max, dtype=float)
    if a.ndim == 0:
        return np.full(n_u, abs(float(a)))
    if a.shape == (2,) and n_u == 1:
        return np.array([float(np.max(np.abs(a)))])
    out: Array | None = None
    if a.size == n_u:
        out = np.abs(a.reshape(n_u))
    elif a.shape == (2, n_u):
        out = np.max(np.abs(a), axis=0)
    return out


def reach_bound(G: DiscreteModel, n: int, u_max: Any, output: int = 0) -> float:
    """``max |y(n)|`` over inputs ``|u| <= u_max`` from rest: ``u_max * sum_{j<n} |h(j)|``.

    Parameters
    ----------
    G : DiscreteModel
        The plant (input to output), at the loop's sample period.
    n : int
        Samples (``>= 0``).
    u_max : float or array_like
        Input bound (scalar, one per input, or ``(lo, hi)``).
    output : int
        Output index.

    Examples
    --------
    >>> G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> reach_bound(G, 4, 1.0)  # a double integrator: 0.5 * 4^2 = 8 (+ D)
    8.0
    """
    ub = _u_bound(u_max, G.n_inputs)
    if ub is None:
        return math.inf
    D = np.abs(G.D[output]) @ ub
    if n <= 0:
        return float(D)
    A, B, c = G.A, G.B, G.C[output]
    L = min(_CHUNK, n)
    X = np.empty((L, A.shape[0], B.shape[1]))  # A^j B, j < L
    P = B.copy()
    for j in range(L):
        X[j] = P
        P = A @ P
    AL = np.linalg.matrix_power(A, L)
    total = float(D)
    row = c.copy()  # c A^(qL)
    done = 0
    while done < n:
        m = min(L, n - done)
        h = np.einsum("s,jsi->ji", row, X[:m])  # h(done + j), j < m
        total += float(np.sum(np.abs(h) @ ub))
        if not math.isfinite(total):
            return math.inf
        done += m
        row = row @ AL
    return total


def horizon_cap(loop: ClosedLoop, *, sparse: bool, horizon: int | None = None) -> int:
    """The longest horizon ``N`` any search of this loop can build (an upper bound).

    Dense formulations stop at ``seek.problem._MAX_N`` (or the ``horizon``
    given); the sparse one grows ``M`` until its model
    (:func:`~servoshape.seek.sparse.sparse_bytes`) leaves the memory budget,
    with ``N <= 5 M`` (:func:`~servoshape.seek.sparse.sparse_N`) or ``M +
    tail``.
    """
    from .problem import _MAX_N

    cap = max(_MAX_N, int(horizon or 0))
    if sparse:
        from .sparse import sparse_bytes

        mem = float(current().memory)
        n, nu = loop.model.n_states, loop.n_u
        lo, hi = 1, 2
        while sparse_bytes(hi, hi, n, nu, 2) <= mem and hi < 10**12:
            lo, hi = hi, 2 * hi
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if sparse_bytes(mid, mid, n, nu, 2) <= mem:
                lo = mid
            else:
                hi = mid
        cap = max(cap, 5 * lo + int(horizon or 0))
    return cap


def _plant_and_longest(
    loop: ClosedLoop, lengths: Any, u_max: Any
) -> tuple[DiscreteModel, float] | None:
    """The loop's plant and its longest length, or ``None``: nothing to check (no plant
    kept, several outputs, no ``u_max`` or no lengths)."""
    G = loop._cache.get("plant")
    if u_max is None or not isinstance(G, DiscreteModel) or loop.n_y != 1:
        return None
    L = np.abs(np.asarray(lengths, dtype=float).reshape(-1))
    if not L.size:
        return None
    return G, float(np.max(L))


def check_reach(
    loop: ClosedLoop,
    lengths: Any,
    settle_band: float,
    u_max: Any,
    n_cap: int,
    *,
    parameter: str = "u_max",
) -> None:
    """Refuse lengths that no input within ``u_max`` can reach in ``n_cap`` samples.

    Needs the plant of the loop (:meth:`ClosedLoop.from_plant` keeps it);
    loops without one, several outputs or no ``u_max`` pass unchecked.

    Raises
    ------
    ParameterError
        Naming ``u_max``, the rule (the reach bound), the value, and the
        ``u_max`` the longest length needs.

    Examples
    --------
    >>> G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> check_reach(ClosedLoop.from_plant(G), [3.0], 0.1, 1e-9, 100)
    Traceback (most recent call last):
    ...
    servoshape.errors.ParameterError: u_max=1e-09 cannot move the output 3 ...
    """
    got = _plant_and_longest(loop, lengths, u_max)
    if got is None:
        return
    G, t = got
    need = t - float(settle_band)
    if need <= 0:
        return
    reach = reach_bound(G, int(n_cap), u_max)
    if reach * (1.0 + _SAFETY) >= need:
        return
    ub = _u_bound(u_max, G.n_inputs)
    u_now = float(np.max(ub)) if ub is not None and ub.size else math.nan
    fix = u_now * need / reach if reach > 0 else math.inf
    msg = (
        f"{parameter}={u_now:g} cannot move the output {t:g} (less the settle band "
        f"{float(settle_band):g}): by the reach bound |y(k)| <= u_max * sum |h(j)| of the "
        f"plant, no input within {parameter} gets further than {reach:.3g} in the "
        f"{n_cap} samples of the longest horizon this search can build; pass "
        f"{parameter} >= {fix * (1.0 + 2 * _SAFETY):.3g} or shorter lengths"
    )
    raise ParameterError(msg)


def settle_lower_bound(G: DiscreteModel, target: float, settle_band: float, u_max: Any) -> int:
    """Fewest samples any input within ``u_max`` needs to bring ``G``'s output into the band.

    The smallest ``k`` with ``R(k) >= |target| - settle_band`` (the reach bound
    of the module docstring): a lower bound on every seek's ``k*``.  ``0`` when
    the band already holds the target; :data:`math.inf` is never returned (the
    search stops at ``2**40`` samples).

    Examples
    --------
    >>> G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> settle_lower_bound(G, 8.1, 0.1, 1.0)  # a double integrator: R(4) = 8
    4
    """
    need = abs(float(target)) - float(settle_band)
    if need <= 0:
        return 0
    lo, hi = 0, 1
    while reach_bound(G, hi, u_max) < need and hi < 2**40:
        lo, hi = hi, 2 * hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if reach_bound(G, mid, u_max) < need:
            lo = mid
        else:
            hi = mid
    return hi


def check_seek_budget(
    loop: ClosedLoop, lengths: Any, settle_band: float, u_max: Any, *, what: str = "seek"
) -> None:
    """Refuse lengths whose settle time must exceed the seek budget, before any solve.

    A search with automatic horizons grows its LP with the settle time; past
    the budget (:class:`~servoshape.budget.Budgets` ``seek``, environment
    ``SERVOSHAPE_SEEK``) one seek takes tens of minutes.  Loops without a
    plant, several outputs or no ``u_max`` pass unchecked.

    Raises
    ------
    BudgetError
        Naming the length, its lower bound on ``k*``, the budget and the fix.

    Examples
    --------
    >>> from servoshape.budget import budget
    >>> G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> with budget(seek=100):
    ...     check_seek_budget(ClosedLoop.from_plant(G), [1e6], 0.1, 1.0)
    Traceback (most recent call last):
    ...
    servoshape.errors.BudgetError: seek: length 1e+06 needs k* >= 1415 samples ...
    """
    from ..errors import BudgetError

    got = _plant_and_longest(loop, lengths, u_max)
    if got is None:
        return
    G, t = got
    limit = int(current().seek)
    # the reach bound grows with k: one bound at the budget decides every length
    if reach_bound(G, limit, u_max) * (1.0 + _SAFETY) >= t - float(settle_band):
        return
    k_lb = settle_lower_bound(G, t, settle_band, u_max)
    msg = (
        f"{what}: length {t:g} needs k* >= {k_lb} samples (the reach bound of u_max), beyond "
        f"the seek budget of {limit} samples (SERVOSHAPE_SEEK; a search that long takes "
        "tens of minutes); pass shorter lengths, or raise the budget "
        f"(SERVOSHAPE_SEEK={2 * k_lb}) for a long run"
    )
    raise BudgetError(msg)
