"""DAQP back end (dual active set): the dense QP and the fast feasibility oracle.

Needs ``daqp`` (a core dependency).  Status map: DAQP's exit flags
(``DAQP_EXIT_*`` of ``daqp.h``) to :class:`~._base.SolverStatus`.
"""

from __future__ import annotations

__all__ = ["DAQP_STATUS", "MODULES", "DaqpFeasibility", "daqp_status", "qp_daqp"]

from typing import Any

import numpy as np

from ._base import BIG, QPResult, SolverStatus, finite_rows, map_status
from .highs import HighsLP

Array = np.ndarray
MODULES = ("daqp",)
S = SolverStatus

#: DAQP exit flag -> status.  2 (soft optimal) is optimal: no soft constraints
#: are posed here, so no soft slack can be positive.
DAQP_STATUS: dict[str, SolverStatus] = {
    "1": S.OPTIMAL,  # DAQP_EXIT_OPTIMAL
    "2": S.OPTIMAL,  # DAQP_EXIT_SOFT_OPTIMAL
    "4": S.INACCURATE,  # DAQP_EXIT_OPTIMAL_INEXACT (newer releases)
    "-1": S.INFEASIBLE,  # DAQP_EXIT_INFEASIBLE (a claim, not a proof)
    "-2": S.NUMERICAL,  # DAQP_EXIT_CYCLE
    "-3": S.UNBOUNDED,  # DAQP_EXIT_UNBOUNDED
    "-4": S.MAX_ITER,  # DAQP_EXIT_ITERLIMIT
    "-5": S.NUMERICAL,  # DAQP_EXIT_NONCONVEX (Hessian not factorable)
    "-6": S.NUMERICAL,  # DAQP_EXIT_OVERDETERMINED_INITIAL
    "-7": S.TIME_LIMIT,  # DAQP_EXIT_TIMELIMIT
    "-8": S.ERROR,  # DAQP_EXIT_UNSUPPORTED
}


def daqp_status(flag: Any) -> SolverStatus:
    """Map a DAQP exit flag through :data:`DAQP_STATUS` (unknown flags: ``UNKNOWN``).

    Examples
    --------
    >>> daqp_status(1), daqp_status(-4)
    (<SolverStatus.OPTIMAL: 'optimal'>, <SolverStatus.MAX_ITER: 'max_iter'>)
    >>> daqp_status(7)
    <SolverStatus.UNKNOWN: 'unknown'>
    """
    try:
        key = str(int(flag))
    except (TypeError, ValueError):
        return S.UNKNOWN
    return map_status(DAQP_STATUS, key)


def qp_daqp(
    H: Array,
    f: Array,
    G: Array,
    lo: Array,
    hi: Array,
    clo: Array,
    chi: Array,
    *,
    x_start: Array | None = None,
) -> QPResult:
    """Solve the dense QP with DAQP (dual active set); ``x_start`` warm-starts the active set.

    Examples
    --------
    >>> r = qp_daqp(np.eye(1), np.array([-2.0]), np.ones((1, 1)), np.array([-1.0]),
    ...             np.array([1.0]), np.array([-np.inf]), np.array([np.inf]))
    >>> r.status, round(float(r.x[0]), 6)
    (<SolverStatus.OPTIMAL: 'optimal'>, 1.0)
    """
    import daqp

    Gf, lof, hif = finite_rows(G, lo, hi)
    has_col = bool(np.any(np.isfinite(clo)) or np.any(np.isfinite(chi)))
    if has_col:
        bu = np.concatenate([np.where(np.isfinite(chi), chi, BIG), hif])
        bl = np.concatenate([np.where(np.isfinite(clo), clo, -BIG), lof])
    else:
        bu, bl = hif, lof
    sense = np.zeros(bu.size, dtype=np.int32)
    if Gf.shape[0] == 0:
        Gf = np.zeros((1, H.shape[0]))
        bu = np.concatenate([bu, [BIG]])
        bl = np.concatenate([bl, [-BIG]])
        sense = np.zeros(bu.size, dtype=np.int32)
    kw: dict[str, Any] = {}
    if x_start is not None:
        kw["primal_start"] = np.ascontiguousarray(x_start, dtype=float)
    x, _fval, flag, _info = daqp.solve(
        np.ascontiguousarray(H),
        np.ascontiguousarray(f),
        np.ascontiguousarray(Gf),
        np.ascontiguousarray(bu),
        np.ascontiguousarray(bl),
        sense,
        primal_tol=1e-9,
        iter_limit=20000,
        **kw,
    )
    st = daqp_status(flag)
    if st is S.OPTIMAL:
        return QPResult(np.asarray(x, float), st, "daqp", raw=str(flag))
    return QPResult(None, st, "daqp", f"DAQP exitflag {flag}", raw=str(flag))


# ---------------------------------------------------------------------- fast feasibility


def _crossed(lo: Array, hi: Array, rtol: float) -> Array:
    """``lo > hi`` by more than ``rtol * max(1, |hi|)`` (no overflow warnings for huge bounds)."""
    with np.errstate(over="ignore", invalid="ignore"):
        gap = lo - hi
        return np.asarray(gap > rtol * np.maximum(1.0, np.abs(np.where(np.isfinite(hi), hi, 0.0))))


def _split_single_rows(G: Array) -> tuple[Array, Array, Array]:
    """Rows of ``G`` with exactly one non-zero: (mask, column, coefficient)."""
    nz = G != 0.0
    single = np.count_nonzero(nz, axis=1) == 1
    col = np.argmax(nz, axis=1)
    coef = G[np.arange(G.shape[0]), col]
    return single, col, coef


class DaqpFeasibility:
    """Fast tri-state feasibility oracle for ``lo <= G x <= hi, clo <= x <= chi`` with DAQP.

    Two questions, both on the dense scaled rows:

    * :meth:`claim` -- the minimum-norm point (DAQP, ``H = I``).  ``"feasible"``
      only when the returned point satisfies every row (tolerance 1e-7 scaled);
      DAQP's infeasible exit is reported as ``"rejected"`` (a claim, not a proof);
      anything else is ``"unknown"``.
    * :meth:`prove` -- the phase-1 LP ``min t`` s.t. ``G x - t <= hi``,
      ``G x + t >= lo``, ``t >= 0`` (DAQP with proximal regularisation).  With
      ``t = 0`` the point is checked as above; with ``t > 0`` its multipliers
      ``y`` are a Farkas certificate, re-checked here in numpy: ``|G' y|`` tiny
      and ``sum_i y_i b_i < 0`` with ``b_i`` the bound on the side of ``y_i``.
      Then no ``x`` with ``|x|_inf <= x_bound`` is feasible.  Only a verified
      certificate gives ``"infeasible"``.

    Rows with a single non-zero (e.g. ``u_G = r2`` in the open loop) are merged
    into the variable bounds; rows with both bounds infinite are dropped.

    Parameters
    ----------
    G : ndarray, shape (R, nv)
        Constraint rows (scaled to unit infinity-norm).

    Examples
    --------
    >>> o = DaqpFeasibility(np.array([[1.0, 1.0], [1.0, -1.0]]))
    >>> lo, hi = np.array([1.0, -0.5]), np.array([2.0, 0.5])
    >>> o.claim(lo, hi, np.zeros(2), np.ones(2))[0]
    'feasible'
    >>> o.prove(np.array([3.0, -0.5]), np.array([4.0, 0.5]), np.zeros(2), np.ones(2))[0]
    'infeasible'
    """

    TOL = 1e-7
    MAX_PHASE1 = 200  # variables; above this :meth:`prove` defers to HiGHS

    def __init__(self, G: Array) -> None:
        self.G = np.ascontiguousarray(G, dtype=float)
        R, nv = self.G.shape
        self.n_rows, self.n_cols = R, nv
        single, col, coef = _split_single_rows(self.G) if R else (np.zeros(0, bool),) * 3
        self._single = np.asarray(single, dtype=bool)
        self._scol = np.asarray(col)[self._single].astype(int)
        self._scoef = np.asarray(coef)[self._single].astype(float)
        self._multi = ~self._single
        self._Gm = np.ascontiguousarray(self.G[self._multi])
        self._eye = np.eye(nv)
        self._zero = np.zeros(nv)
        self.n_claims = 0
        self.n_proofs = 0

    # -- bounds
    def _merged(self, lo: Array, hi: Array, clo: Array, chi: Array) -> tuple[Array, Array]:
        """Variable bounds intersected with the single-entry rows."""
        clo = np.array(clo, dtype=float)
        chi = np.array(chi, dtype=float)
        if self._scol.size:
            c = self._scoef
            slo, shi = lo[self._single] / c, hi[self._single] / c
            neg = c < 0
            slo[neg], shi[neg] = shi[neg], slo[neg]
            np.maximum.at(clo, self._scol, np.nan_to_num(slo, nan=-np.inf))
            np.minimum.at(chi, self._scol, np.nan_to_num(shi, nan=np.inf))
        return clo, chi

    def _rows(self, lo: Array, hi: Array) -> tuple[Array, Array, Array]:
        lo_m, hi_m = lo[self._multi], hi[self._multi]
        keep = np.isfinite(lo_m) | np.isfinite(hi_m)
        if np.all(keep):
            return self._Gm, lo_m, hi_m
        return self._Gm[keep], lo_m[keep], hi_m[keep]

    def check(self, x: Array, lo: Array, hi: Array, clo: Array, chi: Array) -> bool:
        """``x`` meets every row and bound within 1e-7 (scaled units)."""
        tol = self.TOL
        g = self.G @ x if self.n_rows else np.zeros(0)
        return bool(
            np.all(g >= lo - tol)
            and np.all(g <= hi + tol)
            and np.all(x >= clo - tol * np.maximum(1, np.abs(clo)))
            and np.all(x <= chi + tol * np.maximum(1, np.abs(chi)))
        )

    def claim(
        self, lo: Array, hi: Array, clo: Array, chi: Array, x_start: Array | None = None
    ) -> tuple[str, Array | None]:
        """Minimum-norm point: ``("feasible", x)``, ``("rejected", None)`` or ``("unknown", None)``.

        ``"rejected"`` is DAQP's infeasible exit: a claim that steers a search,
        never a proof.  ``x_start`` (clipped to the column bounds) warm-starts
        DAQP's active set; the answer is checked against every row either way.
        """
        import daqp

        self.n_claims += 1
        blo, bhi = self._merged(lo, hi, clo, chi)
        if np.any(_crossed(blo, bhi, 1e-12)):
            return "rejected", None
        Gr, lor, hir = self._rows(lo, hi)
        bu = np.concatenate([np.where(np.isfinite(bhi), bhi, BIG), np.minimum(hir, BIG)])
        bl = np.concatenate([np.where(np.isfinite(blo), blo, -BIG), np.maximum(lor, -BIG)])
        if Gr.shape[0] == 0:
            Gr = np.zeros((1, self.n_cols))
            bu, bl = np.append(bu, BIG), np.append(bl, -BIG)
        start: dict[str, Array] = {}
        if x_start is not None:
            start["primal_start"] = np.ascontiguousarray(np.clip(x_start, blo, bhi))
        x, _f, flag, _info = daqp.solve(
            self._eye,
            self._zero,
            Gr,
            bu,
            bl,
            np.zeros(bu.size, dtype=np.int32),
            primal_tol=1e-9,
            iter_limit=20000,
            **start,
        )
        st = daqp_status(flag)
        if st is S.OPTIMAL:
            xx = np.asarray(x, dtype=float)
            if self.check(xx, lo, hi, clo, chi):
                return "feasible", xx
            return "unknown", None
        if st is S.INFEASIBLE:
            return "rejected", None
        return "unknown", None

    def prove(
        self,
        lo: Array,
        hi: Array,
        clo: Array,
        chi: Array,
        x_bound: float = 1e9,
        x_start: Array | None = None,
    ) -> tuple[str, Array | None]:
        """Phase-1 LP with a checked answer: ``"feasible"`` (point), ``"infeasible"``
        (verified Farkas certificate for every ``|x|_inf <= x_bound``) or ``"unknown"``.

        ``x_start`` (e.g. the feasible point of ``k* + 1``) warm-starts DAQP's
        active set at ``(x_start, t0)``, ``t0`` its largest violation here."""
        self.n_proofs += 1
        nv = self.n_cols
        if nv > self.MAX_PHASE1:  # large: HiGHS proves faster than DAQP's proximal LP
            return "unknown", None
        blo, bhi = self._merged(lo, hi, clo, chi)
        if np.any(_crossed(blo, bhi, 1e-12)):  # two bounds of one variable contradict
            return ("infeasible", None) if np.any(_crossed(blo, bhi, 1e-9)) else ("unknown", None)
        Gr, lor, hir = self._rows(lo, hi)
        if x_start is not None and x_start.shape == (nv,) and Gr.shape[0] > 3 * nv:
            state, xx = self._subsets(Gr, lor, hir, blo, bhi, x_start, x_bound)
            if state == "infeasible":
                return state, None
            if state == "feasible" and xx is not None and self.check(xx, lo, hi, clo, chi):
                return state, xx
        state, xx = self._phase1(Gr, lor, hir, blo, bhi, x_start, x_bound)
        if state == "feasible" and xx is not None and not self.check(xx, lo, hi, clo, chi):
            return "unknown", None
        return state, xx

    #: rounds of :meth:`_subsets` before the phase-1 LP on every row
    SUBSET_ROUNDS = 4

    def _subsets(
        self,
        Gr: Array,
        lor: Array,
        hir: Array,
        blo: Array,
        bhi: Array,
        x_start: Array,
        x_bound: float,
    ) -> tuple[str, Array | None]:
        """Phase 1 on growing row subsets (cutting planes); ``"unknown"``: undecided.

        The ``2 nv`` rows nearest to active at the neighbour's point first; a
        subset without a solution already proves the whole system infeasible
        (its certificate is checked as the full one's).  A subset's point that
        violates other rows brings the ``nv`` most violated in, warm-started
        from it.  The LP on every row costs rows x iterations (boettcher2012,
        10 tracks, k* - 1: 752 one-sided rows, 375 iterations, 4 ms); two
        subsets of ~180 rows decide it in 2 ms.
        """
        nv = self.n_cols
        g = Gr @ x_start
        inside = np.zeros(Gr.shape[0], dtype=bool)
        inside[np.argsort(np.minimum(hir - g, g - lor))[: 2 * nv]] = True
        x = x_start
        for _ in range(self.SUBSET_ROUNDS):
            sub = np.flatnonzero(inside)
            state, xs = self._phase1(Gr[sub], lor[sub], hir[sub], blo, bhi, x, x_bound)
            if state != "feasible" or xs is None:
                return state, None
            g = Gr @ xs
            viol = np.maximum(g - hir, lor - g)
            viol[inside] = -np.inf
            bad = np.flatnonzero(viol > self.TOL)
            if bad.size == 0:
                return "feasible", xs  # every row met (the caller checks it again)
            inside[bad[np.argsort(-viol[bad])[:nv]]] = True
            x = xs
        return "unknown", None

    def _phase1(
        self,
        Gr: Array,
        lor: Array,
        hir: Array,
        blo: Array,
        bhi: Array,
        x_start: Array | None,
        x_bound: float,
    ) -> tuple[str, Array | None]:
        """Phase-1 LP on the rows given; ``"feasible"`` (t = 0), ``"infeasible"``, ``"unknown"``."""
        import daqp

        nv = self.n_cols
        fu, fl = np.isfinite(hir), np.isfinite(lor)
        nu_, nl_ = int(fu.sum()), int(fl.sum())
        A = np.empty((nu_ + nl_, nv + 1))
        A[:nu_, :nv] = Gr[fu]
        A[:nu_, nv] = -1.0
        A[nu_:, :nv] = Gr[fl]
        A[nu_:, nv] = 1.0
        bu = np.concatenate(
            [np.where(np.isfinite(bhi), bhi, BIG), [BIG], hir[fu], np.full(nl_, BIG)]
        )
        bl = np.concatenate(
            [np.where(np.isfinite(blo), blo, -BIG), [0.0], np.full(nu_, -BIG), lor[fl]]
        )
        if A.shape[0] == 0:
            A = np.zeros((1, nv + 1))
            bu, bl = np.append(bu, BIG), np.append(bl, -BIG)
        f = np.zeros(nv + 1)
        f[nv] = 1.0
        kw: dict[str, Any] = {}
        if x_start is not None and x_start.shape == (nv,):
            g0 = Gr @ x_start
            t0 = max(float(np.max(np.maximum(g0 - hir, lor - g0), initial=0.0)), 0.0)
            kw["primal_start"] = np.append(np.clip(x_start, blo, bhi), t0)
        x, _f, flag, _info = daqp.solve(
            np.zeros((nv + 1, nv + 1)),
            f,
            A,
            bu,
            bl,
            np.zeros(bu.size, dtype=np.int32),
            primal_tol=1e-9,
            iter_limit=20 * (nv + 1) + 500,
            eps_prox=1e-6,
            eta_prox=1e-10,
            **kw,
        )
        if daqp_status(flag) is not S.OPTIMAL:
            return "unknown", None
        z = np.asarray(x, dtype=float)
        t = float(z[nv])
        xx = z[:nv].copy()
        if t <= 1e-9:
            return "feasible", xx
        # t > 0: the rows binding at the least-violation point carry a Farkas
        # certificate (found by NNLS on them and checked); failing that, a
        # subset of rows without a solution (HiGHS, small) still proves it
        g = Gr @ xx
        up, dn = g - hir, lor - g
        viol = np.maximum(up, dn)
        tight = viol >= t * (1.0 - 1e-6) - 1e-12
        if _certificate(Gr, lor, hir, blo, bhi, xx, up >= dn, tight, x_bound):
            return "infeasible", None
        core = viol >= 0.5 * t
        state = _small_lp(Gr[core], lor[core], hir[core], blo, bhi)
        return ("infeasible", None) if state == "infeasible" else ("unknown", None)


def _certificate(
    G: Array,
    lo: Array,
    hi: Array,
    clo: Array,
    chi: Array,
    x: Array,
    upper: Array,
    tight: Array,
    x_bound: float,
) -> bool:
    """A Farkas certificate on the binding rows, by NNLS, checked in floating point.

    Rows oriented as ``a_i' x <= b_i`` (``G_i, hi_i`` on the upper side, ``-G_i,
    -lo_i`` on the lower), plus the variable bounds active at ``x``.  NNLS finds
    ``y >= 0`` with ``sum_i y_i a_i = 0`` and ``sum_rows y_i = 1`` (the phase-1
    stationarity).  Accepted when ``beta = y' b < -1e-9`` and
    ``|sum y_i a_i|_1 x_bound < -beta / 2`` (``y`` scaled to ``|y|_1 = 1``):
    then ``y' (A x) <= beta < 0`` contradicts ``y' (A x) = (A' y)' x`` for every
    ``|x|_inf <= x_bound``.
    """
    from scipy.optimize import nnls

    idx = np.flatnonzero(tight)
    if idx.size == 0:
        return False
    sgn = np.where(upper[idx], 1.0, -1.0)
    a = G[idx] * sgn[:, None]
    b = np.where(upper[idx], hi[idx], -lo[idx])
    nv = G.shape[1]
    tol = 1e-9 * np.maximum(1.0, np.abs(x))
    at_hi = np.flatnonzero(np.isfinite(chi) & (x >= chi - tol))
    at_lo = np.flatnonzero(np.isfinite(clo) & (x <= clo + tol))
    eye = np.eye(nv)
    a = np.vstack([a, eye[at_hi], -eye[at_lo]])
    b = np.concatenate([b, chi[at_hi], -clo[at_lo]])
    tcoef = np.concatenate([np.ones(idx.size), np.zeros(at_hi.size + at_lo.size)])
    Mx = np.vstack([a.T, tcoef[None, :]])
    d = np.zeros(nv + 1)
    d[nv] = 1.0
    try:
        y, _res = nnls(Mx, d, maxiter=50 * Mx.shape[1])
    except RuntimeError:
        return False
    pos = y > 0
    if not np.any(pos) or not np.all(np.isfinite(b[pos])):
        return False
    y = y / float(np.sum(y))
    beta = float(y[pos] @ b[pos])
    e1 = float(np.sum(np.abs(a.T @ y)))
    return beta < -1e-9 and e1 * x_bound < -0.5 * beta


def _small_lp(G: Array, lo: Array, hi: Array, clo: Array, chi: Array) -> str:
    """Feasibility of a small row subset with HiGHS (cold, dense-to-sparse): the state only."""
    lp = HighsLP(G)
    return lp.solve(lo, hi, clo, chi).state
