"""The scenario LP: one persistent HiGHS LP of an open-loop seek over a growing set of drives.

:class:`_ScenarioLP` holds the rows of the drives added so far; :func:`_min_k`
finds the smallest ``k*`` it shows feasible.  Every LP has a deterministic
work limit (simplex iterations, :func:`_lp_work`): a stop at the limit is
"unknown", never infeasible.
"""

from __future__ import annotations

import logging
import math
import warnings

import numpy as np

from ..errors import ParameterError, check_finite

Array = np.ndarray
_log = logging.getLogger(__name__)


class _ScenarioLP:
    """Persistent feasibility LP of an open-loop seek over a growing scenario set.

    Variables: the plant input ``u`` (``M``), and ``p(k) = R u - target`` for
    ``k0 <= k < N`` (``R``: the nominal rigid body, shared by every drive).
    Scenario ``i`` adds rows ``|p(k) + F_i(k) u| <= band`` where ``F_i`` is its
    flexible part (its Markov parameters minus the rigid body's): the drives'
    rows differ in small entries only, so the LP stays well conditioned.
    Rows with ``k < k*`` are freed by bounds, so the bisection over ``k*``
    only changes row bounds (warm starts).  One
    :class:`~servoshape.seek.solvers.highs.HighsLP` (the package's LP layer:
    warm -> cold -> interior point, ``work_limit`` simplex iterations per
    attempt, a stop at the limit is "unknown", never infeasible).
    """

    def __init__(
        self,
        h_rigid: Array,
        M: int,
        N: int,
        k0: int,
        target: float,
        u_max: float,
        v_max: float | None,
        ka: float,
        work_limit: int | None = None,
        hold: bool = False,
    ) -> None:
        from ..seek.solvers.highs import HighsLP

        self.M, self.N, self.k0 = M, N, k0
        self.hold, self.u_max = bool(hold), float(u_max)
        self.hr = h_rigid
        nP = N - k0
        rows, lo, hi = [], [], []
        if v_max is not None:
            V = np.tril(np.ones((M, M)), -1)[1:] * ka
            rows.append(np.hstack([V, np.zeros((M - 1, nP))]))
            lo.append(np.full(M - 1, -v_max))
            hi.append(np.full(M - 1, v_max))
        rows.append(np.hstack([np.ones((1, M)), np.zeros((1, nP))]))  # the drive stops
        lo.append(np.zeros(1))
        hi.append(np.zeros(1))
        R = _toeplitz(h_rigid, N, M)[k0:]
        rows.append(np.hstack([R, -np.eye(nP)]))
        lo.append(np.full(nP, target))
        hi.append(np.full(nP, target))
        self.lp = HighsLP(
            np.vstack(rows),
            lo=np.concatenate(lo),
            hi=np.concatenate(hi),
            clo=np.concatenate([np.full(M, -u_max), np.full(nP, -np.inf)]),
            chi=np.concatenate([np.full(M, u_max), np.full(nP, np.inf)]),
            check=False,
            work_limit=work_limit,
        )
        self.base = int(self.lp.n_rows)
        self.n_scen = 0
        self.k: int | None = None
        self.band = 0.0
        self.limit_hit = False

    def add(self, h_markov: Array) -> None:
        nP = self.N - self.k0
        F = _toeplitz(h_markov - self.hr, self.N, self.M)[self.k0 :]
        self.lp.add_rows(np.hstack([F, np.eye(nP)]), np.full(nP, -np.inf), np.full(nP, np.inf))
        self.n_scen += 1
        self.k = None

    def feasible(self, k: int, band: float) -> tuple[str, Array | None]:
        nP = self.N - self.k0
        if self.k != k or self.band != band:
            on = np.arange(self.k0, self.N) >= k
            lo = self.lp.lo.copy()
            hi = self.lp.hi.copy()
            scen = np.tile(on, self.n_scen)
            lo[self.base :] = np.where(scen, -band, -np.inf)
            hi[self.base :] = np.where(scen, band, np.inf)
            self.lp.set_row_bounds(lo, hi)
            if self.hold:  # the command ends by k*: u(j) = 0 for j >= k
                ub = np.where(np.arange(self.M) < k, self.u_max, 0.0)
                self.lp.set_col_bounds(
                    np.concatenate([-ub, np.full(nP, -np.inf)]),
                    np.concatenate([ub, np.full(nP, np.inf)]),
                )
            self.k, self.band = k, band
        res = self.lp.solve()
        _log.debug(
            "scenario LP k=%d band=%g scenarios=%d: %s, %d iterations",
            k,
            band,
            self.n_scen,
            res.status,
            res.iterations,
        )
        self.limit_hit = self.limit_hit or res.limit_reached
        if res.state == "feasible" and res.x is not None:
            return "feasible", res.x[: self.M].copy()
        return res.state, None


def _check_target(target: float, settle_band: float | None) -> None:
    t = float(check_finite("target", target))
    if t == 0.0:
        msg = "target (the seek length) must be nonzero; got 0; pass the distance to seek"
        raise ParameterError(msg)
    if settle_band is not None:
        b = float(check_finite("settle_band", settle_band))
        if not b > 0.0:
            msg = f"settle_band must be > 0 (a band half-width); got {b!r}; pass e.g. 0.1"
            raise ParameterError(msg)


def _markov(A: Array, B: Array, C: Array, N: int) -> Array:
    """Markov parameters ``h_i(k) = C_i A_i^(k-1) B_i`` (``h_i(0) = 0``), shape (n, N)."""
    out = np.zeros((A.shape[0], N))
    x = B.copy()
    for k in range(1, N):
        out[:, k] = np.einsum("ms,ms->m", C, x)
        x = np.einsum("mij,mj->mi", A, x)
    return out


def _rigid_samples(target: float, u_max: float, v_max: float | None, ka: float) -> int:
    """Bang(-coast)-bang time of the rigid body, samples (the horizon's scale)."""
    vm = v_max if v_max is not None else math.inf
    t_acc = min(math.sqrt(abs(target) / (ka * u_max)), vm / (ka * u_max))
    k_rigid = int(2 * t_acc + max(0.0, abs(target) / vm - t_acc)) if vm < math.inf else 0
    return max(k_rigid, int(2 * math.sqrt(abs(target) / (ka * u_max))))


def _toeplitz(h: Array, N: int, M: int) -> Array:
    """``(N, M)`` lower-triangular Toeplitz matrix of one SISO Markov sequence ``h``."""
    from ..seek.prediction import toeplitz

    out: Array = toeplitz(np.asarray(h, dtype=float)[:N, None, None], N, M)[0]
    return out


def _min_k(
    lp: _ScenarioLP, lo: int, hi: int, band: float, *, unknown_feasible: bool = False
) -> tuple[int, Array] | None:
    """Smallest ``k`` in ``(lo, hi]`` the LP finds feasible (monotone in ``k``).

    Gallops up from ``lo + 1`` (steps 1, 2, 4, ...: a round of the cutting
    plane moves ``k*`` by a few samples), then bisects the last step
    (:func:`~servoshape.seek.search.smallest_feasible`).  An unresolved solve
    (a work limit reached) counts as not shown feasible (a design must be
    shown feasible), or with ``unknown_feasible`` as feasible (a lower bound
    must be proven; ``x`` is then empty).
    """
    from ..seek.search import smallest_feasible

    def test(k: int) -> tuple[str, Array | None]:
        state, x = lp.feasible(k, band)
        return state, (np.zeros(0) if x is None else x)

    got = smallest_feasible(
        test,
        lo,
        hi,
        start="bottom",
        unknown="feasible" if unknown_feasible else "infeasible",
    )
    if got.k is None:
        return None
    return got.k, got.x


def _lp_work(lp_time_limit: float | None, lp_work_limit: int | None) -> int | None:
    """The LP work limit; ``lp_time_limit`` (seconds) is deprecated and ignored."""
    if lp_time_limit is not None:
        warnings.warn(
            "lp_time_limit (seconds) is deprecated and ignored: wall-clock limits made "
            "answers depend on machine load; pass lp_work_limit (simplex iterations per "
            "LP attempt)",
            DeprecationWarning,
            stacklevel=3,
        )
    if lp_work_limit is not None and int(lp_work_limit) < 1:
        msg = f"lp_work_limit must be >= 1 simplex iteration; got {lp_work_limit!r}"
        raise ParameterError(msg)
    return None if lp_work_limit is None else int(lp_work_limit)
