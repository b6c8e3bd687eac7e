"""HiGHS back end (highspy): the one persistent LP layer and the QP (active set).

Needs ``highspy`` (a core dependency; no module outside :mod:`servoshape.seek.solvers`
imports it).  :class:`HighsLP` is every LP of the package: bound, cost and row
edits that keep the basis, one retry ladder (warm -> cold -> interior point,
or the dual / primal strategies from one basis), and :class:`LPResult`.

* **Deterministic limits.**  Each attempt may take ``work_limit`` simplex
  iterations (HiGHS's ``simplex_iteration_limit``; ``ipm_iteration_limit``
  for the interior point); ``time_limit`` is infinite, so one input gives
  one answer and one iteration count on an idle and on a loaded machine.  A
  stop by the limit is :attr:`~._base.SolverStatus.MAX_ITER`, which callers
  report as "unknown (work limit reached)" -- never as infeasible; only
  HiGHS's proven infeasible status (or a checked dual certificate) is.
* **Interrupts.**  SIGINT / SIGTERM stop a run through HiGHS's interrupt
  callback (:mod:`._interrupt`) and reach the handler installed before the
  solve (exit 130 / 143 in the CLI).  Works with highspy 1.7 to 1.16.
* **Status map**: HiGHS's ``HighsModelStatus`` names to
  :class:`~._base.SolverStatus`; a feasible answer of the seek LP is checked
  against its rows before it is used.
"""

from __future__ import annotations

__all__ = [
    "HIGHS_STATUS",
    "LIMIT_TEXT",
    "MODULES",
    "WORK",
    "HighsLP",
    "LPResult",
    "arm_interrupts",
    "change_row_bounds",
    "highs_status",
    "qp_highs",
    "quiet_highs",
    "run_guarded",
]

import math
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from ..._io import dataclass_to_dict
from ...errors import ParameterError
from . import _interrupt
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


def _csc(G: Any) -> tuple[Array, Array, Array]:
    import scipy.sparse as sp

    A = sp.csc_matrix(G)
    A.eliminate_zeros()
    return A.indptr.astype(np.int32), A.indices.astype(np.int32), A.data.astype(float)


#: Simplex iterations per attempt when the caller gives no ``work_limit``:
#: ``max(WORK_MIN, WORK_PER_ROW x (rows + columns))`` -- a cold solve of these
#: LPs takes about one pivot per row, a warm one far fewer; a simplex run past
#: four per row is stalling (dense relaxed bound LPs cycle on degenerate vertices:
#: the example drive's 3-variant bound, 780 x 262, ran 20000 dual iterations in
#: 3.8 s where the interior point decides it in 16), and the ladder's next step
#: decides it sooner.
WORK_MIN = 4_000
WORK_PER_ROW = 4
#: Interior-point iterations of an ``"ipm"`` attempt, at most (HiGHS's IPM converges
#: in ~20-100; the attempt's ``work_limit`` caps it too).
IPM_ITERATIONS = 1000
LIMIT_TEXT = "unknown (work limit reached)"

#: The steps of :meth:`HighsLP.solve`'s retry ladder.
Step = Literal["warm", "dual", "primal", "cold", "ipm"]
_STRATEGY = {"dual": 1, "primal": 4}


@dataclass(frozen=True)
class LPResult:
    """Outcome of one :meth:`HighsLP.solve` (every attempt of its ladder).

    Attributes
    ----------
    status : SolverStatus
        :attr:`~SolverStatus.OPTIMAL` (a point, checked against the rows when
        the LP checks), :attr:`~SolverStatus.INFEASIBLE` (HiGHS's proof),
        :attr:`~SolverStatus.MAX_ITER` (an attempt stopped at the work limit
        and none finished: *unknown*, never infeasible), or another failure.
    x : ndarray or None
        Column values (only when optimal).
    row_dual, col_dual : ndarray or None
        Duals (only when optimal and asked for).
    iterations : int
        Simplex + interior-point iterations of all attempts (the work done:
        the same on an idle and on a loaded machine).
    attempts : int
        HiGHS runs made.
    step : str
        The ladder step that gave the answer (``""`` when none did).
    """

    status: SolverStatus
    x: Array | None
    row_dual: Array | None = None
    col_dual: Array | None = None
    iterations: int = 0
    attempts: int = 0
    step: str = ""

    @property
    def state(self) -> Feasibility:
        """``"feasible"``, ``"infeasible"`` (proven) or ``"unknown"``."""
        if self.status is S.OPTIMAL and self.x is not None:
            return "feasible"
        if self.status is S.INFEASIBLE:
            return "infeasible"
        return "unknown"

    @property
    def limit_reached(self) -> bool:
        """An attempt stopped at the work limit and none answered."""
        return self.status is S.MAX_ITER

    def __iter__(self) -> Iterator[Any]:
        """``state, x = lp.solve(...)``: the tuple form of earlier releases."""
        return iter((self.state, self.x))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`).

        ``status`` as its string.
        """
        return dataclass_to_dict(self)


@dataclass
class WorkCounter:
    """Process-wide totals of every :class:`HighsLP` run (see :data:`WORK`)."""

    runs: int = 0
    iterations: int = 0
    limit_stops: int = 0

    def reset(self) -> None:
        """Set every total to zero."""
        self.runs = self.iterations = self.limit_stops = 0

    def snapshot(self) -> tuple[int, int, int]:
        """``(runs, iterations, limit_stops)``."""
        return self.runs, self.iterations, self.limit_stops


#: Totals over the process (a deterministic measure of the work of a command).
WORK = WorkCounter()

_CALLBACKS: tuple[Any, ...] | None = None


def _interrupt_types() -> tuple[Any, ...]:
    """HiGHS's simplex / IPM interrupt callback types (empty: this highspy has none)."""
    global _CALLBACKS
    if _CALLBACKS is None:
        try:
            from highspy import cb

            types = getattr(cb, "HighsCallbackType", cb)
            _CALLBACKS = tuple(
                getattr(types, n)
                for n in ("kCallbackSimplexInterrupt", "kCallbackIpmInterrupt")
                if hasattr(types, n)
            )
        except ImportError:  # pragma: no cover - highspy without callbacks
            _CALLBACKS = ()
    return _CALLBACKS


def arm_interrupts(h: Any) -> bool:
    """Let SIGINT / SIGTERM stop a run of ``h`` (see :mod:`._interrupt`); False if unsupported.

    Examples
    --------
    >>> arm_interrupts(quiet_highs())
    True
    """
    types = _interrupt_types()
    if not types or not hasattr(h, "setCallback"):  # pragma: no cover - old highspy
        return False
    h.setCallback(_interrupt.poll, None)
    for t in types:
        h.startCallback(t)
    return True


def run_guarded(h: Any) -> SolverStatus:
    """``h.run()`` with signals recorded, not raised, inside HiGHS; then delivered.

    A SIGINT / SIGTERM during the run stops it (``kInterrupt``) and is handed
    to the handler that was installed before (``KeyboardInterrupt``, the
    CLI's exit 130 / 143); a handler that does not raise leaves the status
    :attr:`~SolverStatus.INTERRUPTED`.
    """
    with _interrupt.guard() as saved:
        h.run()
    _interrupt.redeliver(saved)
    return highs_status(h.getModelStatus())


class HighsLP:
    """Persistent HiGHS LP ``min c'x: lo <= G x <= hi, clo <= x <= chi`` (the one LP layer).

    Every LP of the package (the seek feasibility LP, the reach LPs of the
    tables, the sparse reach LP, the scenario LPs of the populations) is one
    of these.  Bound, cost and row edits keep HiGHS's basis, so the next
    :meth:`solve` is warm.  Limits are deterministic: each attempt may take
    ``work_limit`` simplex iterations (HiGHS's ``simplex_iteration_limit``;
    ``time_limit`` stays infinite), so one input gives one answer and one
    iteration count on an idle and on a loaded machine; a stop by the limit
    is :attr:`~SolverStatus.MAX_ITER` ("unknown (work limit reached)"),
    never infeasible.  SIGINT / SIGTERM stop a run (see :func:`run_guarded`).

    Parameters
    ----------
    G : ndarray or scipy sparse matrix, shape (R, nv)
        Constraint rows (scaled; ``R`` may be 0).
    cost : ndarray, shape (nv,), optional
        Linear cost (default 0: pure feasibility).
    lo, hi : ndarray, shape (R,), optional
        Row bounds (default free).
    clo, chi : ndarray, shape (nv,), optional
        Column bounds (default free).
    options : dict, optional
        Further HiGHS options (e.g. ``simplex_dual_edge_weight_strategy``).
    check : bool
        Accept an optimal point only if it meets the rows and columns within
        1e-7 (scaled units); otherwise the next step of the ladder runs.
    work_limit : int, optional
        Default simplex iterations per attempt (see :data:`WORK_MIN`).

    Examples
    --------
    >>> lp = HighsLP(np.array([[1.0, 1.0]]))
    >>> lp.solve(np.array([1.0]), np.array([2.0]), np.zeros(2), np.ones(2)).state
    'feasible'
    >>> res = lp.solve(np.array([3.0]), np.array([4.0]), np.zeros(2), np.ones(2))
    >>> res.status, res.state
    (<SolverStatus.INFEASIBLE: 'infeasible'>, 'infeasible')
    >>> lp.last_status[-1]
    <SolverStatus.INFEASIBLE: 'infeasible'>
    """

    def __init__(
        self,
        G: Any,
        cost: Array | None = None,
        *,
        lo: Array | None = None,
        hi: Array | None = None,
        clo: Array | None = None,
        chi: Array | None = None,
        options: dict[str, Any] | None = None,
        check: bool = True,
        work_limit: int | None = None,
    ) -> None:
        import highspy
        import scipy.sparse as sp

        self._hs = highspy
        self.inf = float(highspy.kHighsInf)
        if sp.issparse(G):
            self.G: Any = sp.csr_matrix(G, dtype=float)
        else:
            self.G = np.ascontiguousarray(G, dtype=float)
        R, nv = self.G.shape
        self.n_rows, self.n_cols = R, nv
        self.check = bool(check)
        self.h = quiet_highs()
        self.h.setOptionValue("primal_feasibility_tolerance", 1e-9)
        self.h.setOptionValue("dual_feasibility_tolerance", 1e-9)
        self.h.setOptionValue("time_limit", math.inf)  # deterministic limits only
        self._strategy = 1
        for key, val in (options or {}).items():
            self.h.setOptionValue(key, val)
            if key == "simplex_strategy":
                self._strategy = int(val)
        self.interruptible = arm_interrupts(self.h)
        self.lo = np.full(R, -np.inf) if lo is None else np.asarray(lo, dtype=float).copy()
        self.hi = np.full(R, np.inf) if hi is None else np.asarray(hi, dtype=float).copy()
        self.clo = np.full(nv, -np.inf) if clo is None else np.asarray(clo, dtype=float).copy()
        self.chi = np.full(nv, np.inf) if chi is None else np.asarray(chi, dtype=float).copy()
        self.cost = np.zeros(nv) if cost is None else np.asarray(cost, dtype=float).copy()
        lp = highspy.HighsLp()
        lp.num_col_ = nv
        lp.num_row_ = R
        lp.col_cost_ = self.cost.copy()
        lp.col_lower_ = self._inf(self.clo)
        lp.col_upper_ = self._inf(self.chi)
        lp.row_lower_ = self._inf(self.lo)
        lp.row_upper_ = self._inf(self.hi)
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
        self._extra: list[Any] = []  # rows added after construction (for the checks)
        self.work_limit = (
            int(work_limit) if work_limit is not None else max(WORK_MIN, WORK_PER_ROW * (R + nv))
        )
        self.n_solves = 0
        self.iterations = 0
        self.limit_stops = 0
        self.last_status: list[SolverStatus] = []

    def _inf(self, v: Array) -> Array:
        return np.asarray(np.clip(np.asarray(v, dtype=float), -self.inf, self.inf))

    # -- edits (each keeps the basis)
    def set_row_bounds(self, lo: Array, hi: Array) -> None:
        """Set every row's bounds; only those that differ are sent to HiGHS."""
        lo = np.asarray(lo, dtype=float)
        hi = np.asarray(hi, dtype=float)
        diff = np.flatnonzero((lo != self.lo) | (hi != self.hi))
        if diff.size:
            self.h.changeRowsBounds(
                int(diff.size), diff.astype(np.int32), self._inf(lo[diff]), self._inf(hi[diff])
            )
            self.lo[diff], self.hi[diff] = lo[diff], hi[diff]

    def set_col_bounds(self, clo: Array, chi: Array) -> None:
        """Set every column's bounds; only those that differ are sent to HiGHS."""
        clo = np.asarray(clo, dtype=float)
        chi = np.asarray(chi, dtype=float)
        diff = np.flatnonzero((clo != self.clo) | (chi != self.chi))
        if diff.size:
            self.h.changeColsBounds(
                int(diff.size), diff.astype(np.int32), self._inf(clo[diff]), self._inf(chi[diff])
            )
            self.clo[diff], self.chi[diff] = clo[diff], chi[diff]

    def set_cost(self, cost: Array) -> None:
        """Set the linear cost; only the entries that differ are sent."""
        cost = np.asarray(cost, dtype=float)
        diff = np.flatnonzero(cost != self.cost)
        if diff.size:
            self.h.changeColsCost(int(diff.size), diff.astype(np.int32), cost[diff])
            self.cost[diff] = cost[diff]

    def add_rows(self, A: Array, lo: Array, hi: Array) -> None:
        """Append rows ``lo <= A x <= hi`` (dense ``A``, shape (r, nv))."""
        A = np.ascontiguousarray(A, dtype=float)
        lo = np.asarray(lo, dtype=float)
        hi = np.asarray(hi, dtype=float)
        r, nc = A.shape
        if nc != self.n_cols:
            msg = f"add_rows: A has {nc} columns; the LP has {self.n_cols}"
            raise ParameterError(msg)
        starts = (np.arange(r) * nc).astype(np.int32)
        idx = np.tile(np.arange(nc, dtype=np.int32), r)
        self.h.addRows(r, self._inf(lo), self._inf(hi), r * nc, starts, idx, A.ravel())
        self._extra.append(A)
        self.lo = np.concatenate([self.lo, lo])
        self.hi = np.concatenate([self.hi, hi])
        self.n_rows += r
        self._rows = np.arange(self.n_rows, dtype=np.int32)

    def delete_rows(self, rows: Array) -> None:
        """Drop rows ``rows`` (indices into the current rows).

        Rows whose slack is basic can go without touching the rest of the basis:
        the next solve starts from it (HiGHS keeps a basis valid when the rows it
        deletes are basic).
        """
        import scipy.sparse as sp

        rows = np.unique(np.asarray(rows, dtype=np.int64))
        if not rows.size:
            return
        if rows[0] < 0 or rows[-1] >= self.n_rows:
            msg = f"delete_rows: row indices must be in [0, {self.n_rows}); got {rows[[0, -1]]}"
            raise ParameterError(msg)
        self.h.deleteRows(int(rows.size), rows.astype(np.int32))
        keep = np.ones(self.n_rows, dtype=bool)
        keep[rows] = False
        parts = [sp.csr_matrix(self.G)] + [sp.csr_matrix(A) for A in self._extra]
        self.G = sp.csr_matrix(sp.vstack(parts, format="csr")[np.flatnonzero(keep)])
        self._extra = []
        self.lo, self.hi = self.lo[keep], self.hi[keep]
        self.n_rows = int(keep.sum())
        self._rows = np.arange(self.n_rows, dtype=np.int32)

    def basic_rows(self) -> Array:
        """Boolean mask of the rows whose slack is basic in HiGHS's current basis."""
        st = self.h.getBasis().row_status
        basic = self._hs.HighsBasisStatus.kBasic
        return np.array([s == basic for s in st], dtype=bool)

    def basis(self) -> Any:
        """HiGHS's current basis (for :meth:`set_basis`)."""
        return self.h.getBasis()

    def set_basis(self, basis: Any) -> None:
        """Start the next solve from ``basis``."""
        self.h.setBasis(basis)

    def clear(self) -> None:
        """Drop the basis: the next solve is cold (presolve + dual simplex)."""
        self.h.clearSolver()

    # -- solves
    def solve(
        self,
        lo: Array | None = None,
        hi: Array | None = None,
        clo: Array | None = None,
        chi: Array | None = None,
        *,
        cold: bool = False,
        work_limit: int | None = None,
        duals: bool = False,
        ladder: tuple[Step, ...] = ("warm", "cold", "ipm"),
    ) -> LPResult:
        """Set the bounds given and solve; each ladder step tries until one answers.

        Steps: ``"warm"`` (from the current basis), ``"dual"`` / ``"primal"``
        (dual / primal simplex from the basis the solve started from),
        ``"cold"`` (basis dropped: presolve + simplex), ``"ipm"`` (cold
        interior point).  ``cold=True`` starts cold (a warm dual simplex can
        stall near the feasibility boundary where a cold solve with presolve
        is quick).  The ladder stops at an optimal point (checked when
        :attr:`check`) or at HiGHS's infeasibility proof; an attempt that
        reaches ``work_limit`` simplex iterations (default
        :attr:`work_limit`) passes to the next step, and if none answers the
        result is :attr:`~SolverStatus.MAX_ITER`.

        Returns
        -------
        LPResult
            ``duals=True`` adds the row and column duals of an optimal point.
        """
        if lo is not None and hi is not None:
            self.set_row_bounds(lo, hi)
        if clo is not None and chi is not None:
            self.set_col_bounds(clo, chi)
        limit = self.work_limit if work_limit is None else int(work_limit)
        if limit < 1:
            msg = f"work_limit must be >= 1 simplex iteration; got {work_limit!r}"
            raise ParameterError(msg)
        steps = list(ladder)
        if cold and steps and steps[0] == "warm":
            steps[0] = "cold"
            if len(steps) > 1 and steps[1] == "cold":  # the same deterministic run twice
                del steps[1]
        start_basis = None
        iters = 0
        statuses: list[SolverStatus] = []
        h = self.h
        h.setOptionValue("simplex_iteration_limit", limit)
        h.setOptionValue("ipm_iteration_limit", min(IPM_ITERATIONS, limit))
        for n, step in enumerate(steps):
            if step in _STRATEGY:
                if n and start_basis is not None:
                    h.setBasis(start_basis)
                h.setOptionValue("simplex_strategy", _STRATEGY[step])
            elif step in ("cold", "ipm"):
                h.clearSolver()
            if step == "ipm":
                h.setOptionValue("solver", "ipm")
            if n == 0 and len(steps) > 1 and steps[1] in _STRATEGY:
                start_basis = h.getBasis()
            try:
                status = run_guarded(h)
            finally:
                if step == "ipm":
                    h.setOptionValue("solver", "choose")
                if step in _STRATEGY:
                    h.setOptionValue("simplex_strategy", self._strategy)
            info = h.getInfo()
            done = max(int(info.simplex_iteration_count), 0) + max(int(info.ipm_iteration_count), 0)
            iters += done
            self.n_solves += 1
            self.iterations += done
            WORK.runs += 1
            WORK.iterations += done
            if status is S.TIME_LIMIT:  # pragma: no cover - time_limit is infinite here
                status = S.MAX_ITER
            if status is S.MAX_ITER:
                self.limit_stops += 1
                WORK.limit_stops += 1
            statuses.append(status)
            self.last_status.append(status)
            if status is S.INTERRUPTED:
                break
            if status is S.OPTIMAL:
                x = np.asarray(h.getSolution().col_value, dtype=float)
                if not self.check or self._check(x):
                    rd = cd = None
                    if duals:
                        sol = h.getSolution()
                        rd = np.asarray(sol.row_dual, dtype=float)
                        cd = np.asarray(sol.col_dual, dtype=float)
                    return LPResult(S.OPTIMAL, x, rd, cd, iters, n + 1, step)
                statuses[-1] = S.INACCURATE
            elif status is S.INFEASIBLE:
                return LPResult(S.INFEASIBLE, None, None, None, iters, n + 1, step)
        if S.INTERRUPTED in statuses:
            final = S.INTERRUPTED
        elif S.MAX_ITER in statuses:
            final = S.MAX_ITER
        elif S.INACCURATE in statuses:
            final = S.INACCURATE
        else:
            final = statuses[-1] if statuses else S.UNKNOWN
        return LPResult(final, None, None, None, iters, len(statuses), "")

    def feasibility(
        self, lo: Array, hi: Array, clo: Array, chi: Array, *, cold: bool = False
    ) -> tuple[Feasibility, Array | None]:
        """``(state, x)`` of :meth:`solve` (``x`` only when feasible)."""
        res = self.solve(lo, hi, clo, chi, cold=cold)
        return res.state, res.x

    def _check(self, x: Array) -> bool:
        lo, hi, clo, chi = self.lo, self.hi, self.clo, self.chi
        parts = []
        if self.G.shape[0]:
            parts.append(np.asarray(self.G @ x).reshape(-1))
        parts += [A @ x for A in self._extra]
        g = np.concatenate(parts) if parts else np.zeros(0)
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
    lp.set_row_bounds(lo2, hi2)
    lp.set_col_bounds(clo, chi)
    st = run_guarded(lp.h)
    raw = lp.h.getModelStatus()
    text = str(lp.h.modelStatusToString(raw))
    if st is S.OPTIMAL:
        x = np.asarray(lp.h.getSolution().col_value, float)
        return QPResult(x, st, "highs", text, raw=str(raw))
    return QPResult(None, st, "highs", text, raw=str(raw))
