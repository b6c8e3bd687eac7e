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

    def solve(self, lo: Array, hi: Array, clo: Array, chi: Array) -> tuple[str, Array | None]:
        """Set the bounds and solve; return ``(state, x)`` (``x`` only when feasible).

        An ``unknown`` answer is retried once from a cold start and once with
        the interior-point method before it is reported; a claimed feasible
        point is checked against the rows (tolerance 1e-7 in scaled units).
        """
        hs = self._hs
        if self.n_rows:
            self.h.changeRowsBounds(self.n_rows, self._rows, self._inf(lo), self._inf(hi))
        self.h.changeColsBounds(self.n_cols, self._cols, self._inf(clo), self._inf(chi))
        for attempt in range(3):
            if attempt == 1:
                self.h.clearSolver()
            if attempt == 2:
                self.h.setOptionValue("solver", "ipm")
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


def qp_daqp(H: Array, f: Array, G: Array, lo: Array, hi: Array, clo: Array, chi: Array) -> QPResult:
    """Solve the dense QP with DAQP (dual active set).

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
    x, _fval, flag, _info = daqp.solve(
        np.ascontiguousarray(H),
        np.ascontiguousarray(f),
        np.ascontiguousarray(Gf),
        np.ascontiguousarray(bu),
        np.ascontiguousarray(bl),
        sense,
        primal_tol=1e-9,
        iter_limit=20000,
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
