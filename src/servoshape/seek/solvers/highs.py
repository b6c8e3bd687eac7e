"""HiGHS back end (highspy): the persistent feasibility LP and the QP (active set).

Needs ``highspy`` (a core dependency).  Status map: HiGHS's
``HighsModelStatus`` names to :class:`~._base.SolverStatus`; a feasible
answer of the LP is also checked against its rows before it is used.
"""

from __future__ import annotations

__all__ = [
    "HIGHS_STATUS",
    "MODULES",
    "HighsLP",
    "change_row_bounds",
    "highs_status",
    "qp_highs",
    "quiet_highs",
]

import os
import sys
from typing import Any, Literal

import numpy as np

from ._base import BIG, QPResult, SolverStatus, finite_rows, map_status

Array = np.ndarray
MODULES = ("highspy",)
S = SolverStatus

#: ``HighsModelStatus`` member name -> status (every member of highspy 1.7-1.12).
HIGHS_STATUS: dict[str, SolverStatus] = {
    "kOptimal": S.OPTIMAL,
    "kInfeasible": S.INFEASIBLE,
    "kUnbounded": S.UNBOUNDED,
    "kUnboundedOrInfeasible": S.INFEASIBLE_OR_UNBOUNDED,
    "kTimeLimit": S.TIME_LIMIT,
    "kIterationLimit": S.MAX_ITER,
    "kSolutionLimit": S.MAX_ITER,
    "kObjectiveBound": S.ERROR,  # an objective bound set by the caller (never here)
    "kObjectiveTarget": S.ERROR,
    "kInterrupt": S.INTERRUPTED,
    "kHighsInterrupt": S.INTERRUPTED,
    "kMemoryLimit": S.ERROR,
    "kLoadError": S.ERROR,
    "kModelError": S.ERROR,
    "kPresolveError": S.NUMERICAL,
    "kSolveError": S.NUMERICAL,
    "kPostsolveError": S.NUMERICAL,
    "kModelEmpty": S.ERROR,
    "kNotset": S.UNKNOWN,
    "kUnknown": S.UNKNOWN,
}

Feasibility = Literal["feasible", "infeasible", "unknown"]


def highs_status(status: Any) -> SolverStatus:
    """Map a ``HighsModelStatus`` (or its name) through :data:`HIGHS_STATUS`.

    Examples
    --------
    >>> import highspy
    >>> highs_status(highspy.HighsModelStatus.kOptimal), highs_status("kWhatever")
    (<SolverStatus.OPTIMAL: 'optimal'>, <SolverStatus.UNKNOWN: 'unknown'>)
    """
    name = status if isinstance(status, str) else str(getattr(status, "name", status))
    return map_status(HIGHS_STATUS, name.rsplit(".", 1)[-1])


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
        h = highspy.Highs()  # type: ignore[no-untyped-call, unused-ignore]
    else:
        saved = os.dup(fd)
        try:
            with open(os.devnull, "w") as null:
                os.dup2(null.fileno(), fd)
                h = highspy.Highs()  # type: ignore[no-untyped-call, unused-ignore]
        finally:
            os.dup2(saved, fd)
            os.close(saved)
    h.setOptionValue("output_flag", False)
    # HiGHS's worker pool costs 10x in wall time on a loaded 2-core machine;
    # these LPs are small and dense, so run serially.  (presolve stays on:
    # without it the dual simplex returned kUnknown on infeasible neighbours.)
    h.setOptionValue("threads", 1)
    return h


def change_row_bounds(h: Any, lo: Array, hi: Array, lo_cur: Array, hi_cur: Array) -> None:
    """Send only the row bounds of a persistent HiGHS model that differ from the current ones.

    ``lo``/``hi`` may hold ``+-inf``; they are clipped to HiGHS's infinity.
    Keeping the rest untouched keeps the basis, so the next solve is warm.
    """
    import highspy

    diff = np.flatnonzero((lo != lo_cur) | (hi != hi_cur))
    if diff.size:
        inf = float(highspy.kHighsInf)
        h.changeRowsBounds(
            int(diff.size),
            diff.astype(np.int32),
            np.clip(lo[diff], -inf, inf),
            np.clip(hi[diff], -inf, inf),
        )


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
    >>> lp.last_status[-1]
    <SolverStatus.INFEASIBLE: 'infeasible'>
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
        self.last_status: list[SolverStatus] = []

    def _inf(self, v: Array) -> Array:
        inf = float(self._hs.kHighsInf)
        return np.asarray(np.clip(np.asarray(v, dtype=float), -inf, inf))

    def solve(
        self, lo: Array, hi: Array, clo: Array, chi: Array, *, cold: bool = False
    ) -> tuple[Feasibility, Array | None]:
        """Set the bounds and solve; return ``(state, x)`` (``x`` only when feasible).

        ``"feasible"`` needs status optimal *and* a point that meets the rows
        (tolerance 1e-7 in scaled units); ``"infeasible"`` is HiGHS's
        infeasible status; every other status is ``"unknown"``.  An unknown
        answer is retried once from a cold start and once with the
        interior-point method before it is reported.  ``cold=True`` drops the
        previous basis first: near the feasibility boundary a warm dual
        simplex can stall for minutes (pitfall P4) where a cold solve with
        presolve takes a fraction of a second.
        """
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
            status = highs_status(self.h.getModelStatus())
            self.last_status.append(status)
            if attempt == 2:
                self.h.setOptionValue("solver", "choose")
            if status is S.OPTIMAL:
                x = np.asarray(self.h.getSolution().col_value, dtype=float)
                if self._check(x, lo, hi, clo, chi):
                    return "feasible", x
            elif status is S.INFEASIBLE:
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


def qp_highs(
    H: Array, f: Array, G: Array, lo: Array, hi: Array, clo: Array, chi: Array
) -> QPResult:
    """Solve the QP with the HiGHS QP solver (active set).

    Examples
    --------
    >>> r = qp_highs(np.eye(1), np.array([-2.0]), np.ones((1, 1)), np.array([-1.0]),
    ...              np.array([1.0]), np.array([-np.inf]), np.array([np.inf]))
    >>> r.status, round(float(r.x[0]), 6)
    (<SolverStatus.OPTIMAL: 'optimal'>, 1.0)
    """
    import highspy
    import scipy.sparse as sp

    Gf, lof, hif = finite_rows(G, lo, hi)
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
    raw = lp.h.getModelStatus()
    st = highs_status(raw)
    text = str(lp.h.modelStatusToString(raw))
    if st is S.OPTIMAL:
        x = np.asarray(lp.h.getSolution().col_value, float)
        return QPResult(x, st, "highs", text, raw=str(raw))
    return QPResult(None, st, "highs", text, raw=str(raw))
