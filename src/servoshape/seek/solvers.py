"""Solver back ends for the seek LP (31), QP (32) and SDP (39).

* :class:`HighsLP` -- one persistent highspy model; between bisection steps
  only row/column bounds change, so every re-solve starts from the previous
  basis.  Tri-state answers: ``"feasible"``, ``"infeasible"``, ``"unknown"``.
* :func:`qp_daqp` -- condensed dense QP with DAQP (dual active set).
* :func:`qp_piqp` -- the same QP with PIQP's dense interior-point solver.
* :func:`qp_highs` -- the same QP with the HiGHS QP solver.
* :func:`sdp_cvxpy` -- the SDP (39) through cvxpy + Clarabel (optional extra
  ``servoshape[conic]``).
* :func:`lp_cvxpy`, :func:`qp_cvxpy` -- the LP/QP posed in cvxpy with its
  default solvers (the way the paper used CVX; a reference, slow).

All QPs are ``min 0.5 x' H x + f' x`` subject to ``lo <= G x <= hi`` and
``clo <= x <= chi``.
"""

from __future__ import annotations

__all__ = [
    "DaqpFeasibility",
    "HighsLP",
    "QPResult",
    "lp_cvxpy",
    "qp_cvxpy",
    "qp_daqp",
    "qp_highs",
    "qp_piqp",
    "quiet_highs",
    "sdp_cvxpy",
]

import os
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import SolverError

Array = np.ndarray
BIG = 1e30


@dataclass(frozen=True)
class QPResult:
    """Outcome of one QP solve: ``status`` is ``"optimal"``, ``"infeasible"`` or ``"failed"``."""

    x: Array | None
    status: str
    solver: str
    detail: str = ""


def quiet_highs() -> Any:
    """A ``highspy.Highs`` with its start-up banner kept off stdout (``--json`` stays clean).

    Examples
    --------
    >>> h = quiet_highs()
    >>> type(h).__name__
    'Highs'
    """
    import highspy

    sys.stdout.flush()
    fd = 1  # the process's stdout, whatever sys.stdout is (pytest, typer)
    try:
        os.fstat(fd)
    except OSError:  # pragma: no cover - no stdout at all
        fd = -1
    if fd < 0:  # pragma: no cover
        h = highspy.Highs()
    else:
        saved = os.dup(fd)
        try:
            with open(os.devnull, "w") as null:
                os.dup2(null.fileno(), fd)
                h = highspy.Highs()
        finally:
            os.dup2(saved, fd)
            os.close(saved)
    h.setOptionValue("output_flag", False)
    # HiGHS's worker pool costs 10x in wall time on a loaded 2-core machine;
    # these LPs are small and dense, so run serially.  (presolve stays on:
    # without it the dual simplex returned kUnknown on infeasible neighbours.)
    h.setOptionValue("threads", 1)
    return h


def _csc(G: Array) -> tuple[Array, Array, Array]:
    import scipy.sparse as sp

    A = sp.csc_matrix(G)
    A.eliminate_zeros()
    return A.indptr.astype(np.int32), A.indices.astype(np.int32), A.data.astype(float)


class HighsLP:
    """Persistent HiGHS feasibility LP ``find x: lo <= G x <= hi, clo <= x <= chi``.

    Parameters
    ----------
    G : ndarray, shape (R, nv)
        Constraint rows (scaled).
    cost : ndarray, shape (nv,), optional
        Linear cost (default 0: pure feasibility).

    Examples
    --------
    >>> lp = HighsLP(np.array([[1.0, 1.0]]))
    >>> lp.solve(np.array([1.0]), np.array([2.0]), np.zeros(2), np.ones(2))[0]
    'feasible'
    >>> lp.solve(np.array([3.0]), np.array([4.0]), np.zeros(2), np.ones(2))[0]
    'infeasible'
    """

    TIME_LIMIT = 60.0  # seconds per run; a stall ends as "unknown"

    def __init__(self, G: Array, cost: Array | None = None) -> None:
        import highspy

        self._hs = highspy
        self.G = np.ascontiguousarray(G, dtype=float)
        R, nv = self.G.shape
        self.n_rows, self.n_cols = R, nv
        self.h = quiet_highs()
        self.h.setOptionValue("primal_feasibility_tolerance", 1e-9)
        self.h.setOptionValue("dual_feasibility_tolerance", 1e-9)
        lp = highspy.HighsLp()
        lp.num_col_ = nv
        lp.num_row_ = R
        lp.col_cost_ = np.zeros(nv) if cost is None else np.asarray(cost, float)
        lp.col_lower_ = np.full(nv, -highspy.kHighsInf)
        lp.col_upper_ = np.full(nv, highspy.kHighsInf)
        lp.row_lower_ = np.full(R, -highspy.kHighsInf)
        lp.row_upper_ = np.full(R, highspy.kHighsInf)
        start, index, value = _csc(self.G)
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = start
        lp.a_matrix_.index_ = index
        lp.a_matrix_.value_ = value
        lp.a_matrix_.num_col_ = nv
        lp.a_matrix_.num_row_ = R
        self.h.passModel(lp)
        self._rows = np.arange(R, dtype=np.int32)
        self._cols = np.arange(nv, dtype=np.int32)
        self.n_solves = 0
        self.iterations = 0
        self.last_status: list[str] = []

    def _inf(self, v: Array) -> Array:
        inf = float(self._hs.kHighsInf)
        return np.clip(np.asarray(v, dtype=float), -inf, inf)

    def solve(
        self, lo: Array, hi: Array, clo: Array, chi: Array, *, cold: bool = False
    ) -> tuple[str, Array | None]:
        """Set the bounds and solve; return ``(state, x)`` (``x`` only when feasible).

        An ``unknown`` answer is retried once from a cold start and once with
        the interior-point method before it is reported; a claimed feasible
        point is checked against the rows (tolerance 1e-7 in scaled units).
        ``cold=True`` drops the previous basis first: near the feasibility
        boundary a warm dual simplex can stall for minutes (pitfall P4) where a
        cold solve with presolve takes a fraction of a second.
        """
        hs = self._hs
        if self.n_rows:
            self.h.changeRowsBounds(self.n_rows, self._rows, self._inf(lo), self._inf(hi))
        self.h.changeColsBounds(self.n_cols, self._cols, self._inf(clo), self._inf(chi))
        for attempt in range(3):
            if attempt == 1 or (attempt == 0 and cold):
                self.h.clearSolver()
            if attempt == 2:
                self.h.setOptionValue("solver", "ipm")
            # HiGHS's time limit is on the model's cumulative run clock: re-arm it
            # per run (60 s), or one stall would leave every later run "unknown"
            self.h.setOptionValue("time_limit", self.h.getRunTime() + self.TIME_LIMIT)
            self.h.run()
            self.n_solves += 1
            self.iterations += int(self.h.getInfo().simplex_iteration_count)
            status = self.h.getModelStatus()
            self.last_status.append(str(status))
            if attempt == 2:
                self.h.setOptionValue("solver", "choose")
            if status == hs.HighsModelStatus.kOptimal:
                x = np.asarray(self.h.getSolution().col_value, dtype=float)
                if self._check(x, lo, hi, clo, chi):
                    return "feasible", x
            elif status == hs.HighsModelStatus.kInfeasible:
                return "infeasible", None
        return "unknown", None

    def _check(self, x: Array, lo: Array, hi: Array, clo: Array, chi: Array) -> bool:
        g = self.G @ x if self.n_rows else np.zeros(0)
        tol = 1e-7
        return bool(
            np.all(g >= lo - tol)
            and np.all(g <= hi + tol)
            and np.all(x >= clo - tol * np.maximum(1, np.abs(clo)))
            and np.all(x <= chi + tol * np.maximum(1, np.abs(chi)))
        )


def _finite_rows(G: Array, lo: Array, hi: Array) -> tuple[Array, Array, Array]:
    keep = np.isfinite(lo) | np.isfinite(hi)
    return (
        G[keep],
        np.where(np.isfinite(lo[keep]), lo[keep], -BIG),
        np.where(np.isfinite(hi[keep]), hi[keep], BIG),
    )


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
    ('optimal', 1.0)
    """
    import daqp

    Gf, lof, hif = _finite_rows(G, lo, hi)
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
    if flag in (1, 2):
        return QPResult(np.asarray(x, float), "optimal", "daqp")
    if flag == -1:
        return QPResult(None, "infeasible", "daqp", "DAQP exitflag -1 (primal infeasible)")
    return QPResult(None, "failed", "daqp", f"DAQP exitflag {flag}")


def qp_piqp(H: Array, f: Array, G: Array, lo: Array, hi: Array, clo: Array, chi: Array) -> QPResult:
    """Solve the dense QP with PIQP (proximal interior point), tight tolerances.

    Examples
    --------
    >>> r = qp_piqp(np.eye(1), np.array([-2.0]), np.ones((1, 1)), np.array([-1.0]),
    ...             np.array([1.0]), np.array([-np.inf]), np.array([np.inf]))
    >>> r.status, round(float(r.x[0]), 6)
    ('optimal', 1.0)
    """
    import piqp

    Gf, lof, hif = _finite_rows(G, lo, hi)
    s = piqp.DenseSolver()
    s.settings.eps_abs = 1e-10
    s.settings.eps_rel = 1e-11
    s.settings.max_iter = 500
    kw: dict[str, Any] = {}
    if np.any(np.isfinite(clo)):
        kw["x_l"] = np.where(np.isfinite(clo), clo, -np.inf)
    if np.any(np.isfinite(chi)):
        kw["x_u"] = np.where(np.isfinite(chi), chi, np.inf)
    if Gf.shape[0]:
        kw["G"] = np.asfortranarray(Gf)
        kw["h_l"] = np.where(lof <= -BIG, -np.inf, lof)
        kw["h_u"] = np.where(hif >= BIG, np.inf, hif)
    s.setup(np.asfortranarray(H), np.asarray(f, float), **kw)
    status = s.solve()
    name = str(status).upper()
    if "SOLVED" in name:
        return QPResult(np.asarray(s.result.x, float).copy(), "optimal", "piqp")
    if "PRIMAL_INFEASIBLE" in name:
        return QPResult(None, "infeasible", "piqp", name)
    return QPResult(None, "failed", "piqp", name)


def qp_highs(
    H: Array, f: Array, G: Array, lo: Array, hi: Array, clo: Array, chi: Array
) -> QPResult:
    """Solve the QP with the HiGHS QP solver (active set).

    Examples
    --------
    >>> r = qp_highs(np.eye(1), np.array([-2.0]), np.ones((1, 1)), np.array([-1.0]),
    ...              np.array([1.0]), np.array([-np.inf]), np.array([np.inf]))
    >>> r.status, round(float(r.x[0]), 6)
    ('optimal', 1.0)
    """
    import highspy
    import scipy.sparse as sp

    Gf, lof, hif = _finite_rows(G, lo, hi)
    lp = HighsLP(Gf, cost=f)
    T = sp.csc_matrix(np.tril(H))
    lp.h.passHessian(
        H.shape[0],
        int(T.nnz),
        highspy.HessianFormat.kTriangular,
        T.indptr.astype(np.int32),
        T.indices.astype(np.int32),
        T.data.astype(float),
    )
    inf = highspy.kHighsInf
    lo2 = np.where(lof <= -BIG, -inf, lof)
    hi2 = np.where(hif >= BIG, inf, hif)
    if lp.n_rows:
        lp.h.changeRowsBounds(lp.n_rows, lp._rows, lo2, hi2)
    lp.h.changeColsBounds(lp.n_cols, lp._cols, lp._inf(clo), lp._inf(chi))
    lp.h.run()
    st = lp.h.getModelStatus()
    if st == highspy.HighsModelStatus.kOptimal:
        return QPResult(np.asarray(lp.h.getSolution().col_value, float), "optimal", "highs")
    if st == highspy.HighsModelStatus.kInfeasible:
        return QPResult(None, "infeasible", "highs")
    return QPResult(None, "failed", "highs", lp.h.modelStatusToString(st))


def _cvxpy() -> Any:
    try:
        import cvxpy as cp
    except ImportError as exc:  # pragma: no cover - depends on the installation
        msg = (
            "solver='clarabel'/'cvxpy' needs cvxpy and clarabel; install the extra "
            "with: pip install 'servoshape[conic]'"
        )
        raise SolverError(msg) from exc
    return cp


def sdp_cvxpy(
    H: Array, f: Array, G: Array, lo: Array, hi: Array, clo: Array, chi: Array
) -> QPResult:
    """Solve the QP as the SDP (39) with cvxpy + Clarabel.

    With ``H = 2 Theta_1`` and the Cholesky factor ``Theta_1 = L L'``, the
    cost is ``J = |L' r + w|^2 + c`` and ``gamma >= J`` is the linear matrix
    inequality ``[[gamma - c, (L' r + w)'], [L' r + w, I]] >= 0`` -- the
    Schur complement (37) after a congruence with ``diag(1, L')``, which
    avoids forming ``Theta_1^-1``.  ``M_constr`` of (38) is diagonal, so its
    PSD condition is the elementwise rows ``lo <= G r <= hi``.

    Examples
    --------
    >>> r = sdp_cvxpy(np.eye(1), np.array([-2.0]), np.ones((1, 1)), np.array([-1.0]),
    ...               np.array([1.0]), np.array([-np.inf]), np.array([np.inf]))
    >>> r.status, round(float(r.x[0]), 4)
    ('optimal', 1.0)
    """
    cp = _cvxpy()
    n = H.shape[0]
    Th = 0.5 * (H + H.T) / 2.0  # Theta_1 with J = r' Th r + f' r
    Th = Th + 1e-12 * np.trace(Th) / n * np.eye(n)
    L = np.linalg.cholesky(Th)
    w = np.linalg.solve(L, 0.5 * f)  # J = |L' r + w|^2 - |w|^2
    c = -float(w @ w)
    r = cp.Variable(n)
    gamma = cp.Variable()
    v = L.T @ r + w
    Mopt = cp.bmat(
        [
            [cp.reshape(gamma - c, (1, 1), order="C"), cp.reshape(v, (1, n), order="C")],
            [cp.reshape(v, (n, 1), order="C"), np.eye(n)],
        ]
    )
    cons = [0.5 * (Mopt + Mopt.T) >> 0]
    Gf, lof, hif = _finite_rows(G, lo, hi)
    if Gf.shape[0]:
        fin_u, fin_l = hif < BIG, lof > -BIG
        if np.any(fin_u):
            cons.append(Gf[fin_u] @ r <= hif[fin_u])
        if np.any(fin_l):
            cons.append(Gf[fin_l] @ r >= lof[fin_l])
    if np.any(np.isfinite(chi)):
        m = np.isfinite(chi)
        cons.append(r[np.flatnonzero(m)] <= chi[m])
    if np.any(np.isfinite(clo)):
        m = np.isfinite(clo)
        cons.append(r[np.flatnonzero(m)] >= clo[m])
    prob = cp.Problem(cp.Minimize(gamma), cons)
    try:
        prob.solve(solver="CLARABEL", tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11)
    except cp.error.SolverError as exc:
        return QPResult(None, "failed", "clarabel", str(exc))
    if prob.status in ("optimal", "optimal_inaccurate") and r.value is not None:
        return QPResult(np.asarray(r.value, float), "optimal", "clarabel", prob.status)
    if "infeasible" in str(prob.status):
        return QPResult(None, "infeasible", "clarabel", prob.status)
    return QPResult(None, "failed", "clarabel", str(prob.status))


def _cvxpy_rows(
    cp: Any, r: Any, G: Array, lo: Array, hi: Array, clo: Array, chi: Array
) -> list[Any]:
    cons = []
    fu, fl = np.isfinite(hi), np.isfinite(lo)
    if np.any(fu):
        cons.append(G[fu] @ r <= hi[fu])
    if np.any(fl):
        cons.append(G[fl] @ r >= lo[fl])
    if np.any(np.isfinite(chi)):
        m = np.isfinite(chi)
        cons.append(r[np.flatnonzero(m)] <= chi[m])
    if np.any(np.isfinite(clo)):
        m = np.isfinite(clo)
        cons.append(r[np.flatnonzero(m)] >= clo[m])
    return cons


def lp_cvxpy(G: Array, lo: Array, hi: Array, clo: Array, chi: Array) -> tuple[str, Array | None]:
    """Feasibility LP posed in cvxpy (default solver, no warm start, pitfall P4)."""
    cp = _cvxpy()
    r = cp.Variable(G.shape[1])
    prob = cp.Problem(cp.Minimize(0), _cvxpy_rows(cp, r, G, lo, hi, clo, chi))
    try:
        prob.solve(warm_start=False)
    except cp.error.SolverError:
        return "unknown", None
    if prob.status == "optimal" and r.value is not None:
        return "feasible", np.asarray(r.value, float)
    if prob.status == "infeasible":
        return "infeasible", None
    return "unknown", None


def qp_cvxpy(
    H: Array, f: Array, G: Array, lo: Array, hi: Array, clo: Array, chi: Array
) -> QPResult:
    """The QP posed in cvxpy with its default solver."""
    cp = _cvxpy()
    n = H.shape[0]
    Hs = 0.5 * (H + H.T) + 1e-12 * np.trace(H) / n * np.eye(n)
    L = np.linalg.cholesky(Hs)
    r = cp.Variable(n)
    prob = cp.Problem(
        cp.Minimize(0.5 * cp.sum_squares(L.T @ r) + f @ r),
        _cvxpy_rows(cp, r, G, lo, hi, clo, chi),
    )
    try:
        prob.solve(warm_start=False)
    except cp.error.SolverError as exc:
        return QPResult(None, "failed", "cvxpy", str(exc))
    if prob.status in ("optimal", "optimal_inaccurate") and r.value is not None:
        return QPResult(np.asarray(r.value, float), "optimal", "cvxpy", prob.status)
    if "infeasible" in str(prob.status):
        return QPResult(None, "infeasible", "cvxpy", prob.status)
    return QPResult(None, "failed", "cvxpy", str(prob.status))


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
        if flag in (1, 2):
            xx = np.asarray(x, dtype=float)
            if self.check(xx, lo, hi, clo, chi):
                return "feasible", xx
            return "unknown", None
        if flag == -1:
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
            # rows nearest to active at the neighbour's point first: a subset
            # without a solution already proves the whole system infeasible
            g0 = Gr @ x_start
            slack = np.minimum(hir - g0, g0 - lor)
            sub = np.argsort(slack)[: 2 * nv]
            state, _ = self._phase1(Gr[sub], lor[sub], hir[sub], blo, bhi, x_start, x_bound)
            if state == "infeasible":
                return state, None
        state, xx = self._phase1(Gr, lor, hir, blo, bhi, x_start, x_bound)
        if state == "feasible" and xx is not None and not self.check(xx, lo, hi, clo, chi):
            return "unknown", None
        return state, xx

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
        if flag not in (1, 2):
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
    return lp.solve(lo, hi, clo, chi)[0]
