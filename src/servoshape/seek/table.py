"""Seek tables: the minimum settle time of every seek length from one parametric LP.

A seek of length ``t`` (SISO, ``x0 = 0``) has rows that are affine in ``t``:
the free response and the residual reference scale with ``t`` and the settle
band is ``t +- eps``.  So with the length as one more LP variable the set
``{(r, t)}`` feasible at ``k*`` is one polyhedron, and its projection on
``t`` is an interval: the *reach* ``[t_min(k*), t_max(k*)]``.  Two LPs per
``k*`` (max and min of ``t``) replace a bisection per length, and

* every length in the reach is feasible at ``k*``, with a reference
  interpolated between the two end points (or the origin, which is always
  feasible when ``0`` meets every bound) -- checked against every row;
* a length outside the reach of ``k* - 1`` is infeasible there.  The dual of
  the max/min LP, refined by least squares on its support and re-checked in
  numpy, is a certificate that bounds ``t`` for every reference with
  ``|r|_inf <= x_bound`` (the Farkas argument of :mod:`.solvers`).

When the settle band of every length lies inside the targeting bounds (or
there are none), raising ``k*`` only loosens rows, the reaches are nested and
one descending scan from the longest length's ``k*`` decides every length.
Otherwise every ``k*`` of the horizon is scanned and the smallest feasible one
is kept.

The LP is one persistent HiGHS model; between ``k*`` values only the bounds of
the settle rows at one sample change, so each solve is a warm dual simplex.
With ``M`` far beyond ``k*`` (a long hold of a tight band while the PID
integrator discharges) the dual simplex can stall on degenerate vertices; the
solve then restarts from the same basis with the primal simplex, and an
interior point run is the last resort (each attempt limited to a number of
simplex iterations -- a deterministic work limit -- by the one LP layer,
:class:`~servoshape.seek.solvers.highs.HighsLP`; a stop at the limit is
"unknown", never infeasible).
With several models (a robust table) the reach LPs are solved by exact
constraint generation on a working set of their rows (:class:`_ReachLP`);
the answers and certificates are those of the full LP.
Rows after the control horizon depend on ``r`` only through the state
``x(M)``: they are posed on ``z = x(M)`` (``n`` columns instead of ``M``) with
the equality ``Gamma r = z``, which cuts the non-zeros about three-fold.
"""

from __future__ import annotations

__all__ = ["SeekTable", "seek_table"]

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .._blas import one_blas_thread
from .._io import dataclass_to_dict
from ..errors import ParameterError
from ..loops.closed import ClosedLoop
from ..metrics import NEVER, settle_json
from .problem import _MAX_M, SMOOTHING, _check_solver, _default_N, _make_spec, _Problem
from .solvers import SolverName, SolverStatus
from .solvers.highs import HighsLP, LPResult, Step

Array = np.ndarray
_TAU_CAP = 64.0  # |t| <= 64 x the longest length in the reach LPs
# first control horizon of a table: short seeks on HDD loops need ~100 samples of
# reference after the move to hold a tight band while the PID integrator discharges
# (boettcher2012: the 10-track minimum of 10 samples needs M >= 90)
_TABLE_M0 = 100
_DENSE_M = 360  # formulation="auto": the dense reach LPs up to this control horizon
_WORK_MIN = 4000  # simplex iterations per reach-LP attempt, at least (see _ReachLP)
_WORK_PER_ROW = 1  # ... and per row and column of the LP
_MAX_UNKNOWN = 3  # failed reach LPs in a row before a table walk stops looking lower
# constraint generation (robust tables): the reach LP of several models solved on a
# working set of its rows, rows added while the point violates them (see _ReachLP)
_CG_MIN_ROWS = 400  # rows of the full LP, at least
_CG_STRIDE = 16  # seed: every 16th sample of every row kind, model and signal
_CG_ADD = 32  # rows added per round and model, at most (the peaks of the violation)
_CG_TOL = 1e-9  # violation of a row (unit-scaled) that adds it
_CG_SCALE = 0  # HiGHS's simplex_scale_strategy (the rows are unit-scaled already)
_CG_AGE = 3  # solves a working row stays idle (basic, off its bounds) before it is dropped
_CG_PRUNE_ROUNDS = 16  # rounds of one solve that may drop rows (then the set only grows)
_CG_WORK = 4  # a solve's rounds together: at most 4 ladders' worth of simplex iterations
# the size budget of a table's growth towards the horizon-free bounds (control horizon)
_TABLE_MAX_M = 2000


@dataclass(frozen=True)
class SeekTable:
    """Minimum-time (+ minimum-energy) seeks for many lengths at one horizon.

    Attributes
    ----------
    lengths : ndarray, shape (L,)
        Seek lengths (targets, output units).
    k_star : ndarray of int, shape (L,)
        Minimum settle sample per length; :data:`servoshape.metrics.NEVER` if
        infeasible within the horizon (no reference settles; formerly ``-1``,
        JSON ``null`` through :func:`servoshape.metrics.settle_json`).
    energy : ndarray, shape (L,)
        QP cost per length (NaN without QP or infeasible).
    r : list of ndarray
        Reference per length, shape (M, n_r) (empty when infeasible).
    minimal : ndarray of bool, shape (L,)
        ``k*`` feasible and equal to ``k_star_bound``: no horizon settles the
        length sooner (``minimal_for_horizon``: ``k* - 1`` proven infeasible
        at the row's own horizon only).
    lp_count : int
        LP solves made (reach LPs, QPs not counted).
    solve_ms : float
        Wall time in ms.
    horizon, control_horizon : int
        ``N`` and ``M`` of the table (``k*`` is the minimum for these).
    horizons, control_horizons : ndarray of int, shape (L,)
        ``N`` and ``M`` per length (all equal: one problem serves the table).
    k_star_minimal : tuple of bool or None
        Per length: ``True`` (``k* == k_star_bound``: minimal over every
        horizon), ``False`` (above the bound, or not proven), ``None``
        (infeasible).
    evidence : tuple of str
        Per length, what decided ``k* - 1``: ``"proof"`` (checked dual
        certificate, or HiGHS found no length at all feasible there),
        ``"bottom"`` (``k* = 0``), ``"unknown"``, ``"infeasible"``.
    proofs : int
        Certificates checked.
    rebuilds : int
        Problems built (1 + horizon growths).
    reach : ndarray, shape (K, 2)
        ``[t_min, t_max]`` per ``k*`` in :attr:`reach_k` (NaN where not
        solved; clipped to the table's length range).
    reach_k : ndarray of int, shape (K,)
        The ``k*`` values whose reach was solved, increasing.
    x_bound : float
        ``|r|_inf`` range the dense certificates cover (the sparse ones
        cover every reference: the plant input box is exact there).
    formulations : tuple of str
        Per length, ``"dense"`` or ``"sparse"`` (see ``formulation``).
    k_star_bound : ndarray of int, shape (L,)
        Per length, a lower bound on ``k*`` for **every** horizon
        (:func:`~servoshape.seek.problem.k_star_bound`, one window for the
        table); 0 where none was proven.  ``minimal`` / ``k_star_minimal``
        are True only where ``k* == k_star_bound``.
    minimal_for_horizon : ndarray of bool, shape (L,)
        ``k* - 1`` proven infeasible for the row's own ``(N, M)`` (the weaker
        claim; scaled rows inherit it from the row they were scaled from).
    scaled_from : ndarray of int, shape (L,)
        Index of the longer length whose design, scaled by the length ratio,
        is this row's reference (it settles sooner than the row's own
        design); -1 for the row's own design.
    bound_window : int
        Samples the bounds' relaxed problem constrains.
    models : int
        Loops every row was designed to settle (1: the nominal loop only;
        more: the robust table of ``seek_table(models=...)``).
    """

    lengths: Array
    k_star: Array
    energy: Array
    r: list[Array]
    minimal: Array
    lp_count: int
    solve_ms: float
    horizon: int
    control_horizon: int
    horizons: Array = field(default_factory=lambda: np.zeros(0, dtype=int))
    control_horizons: Array = field(default_factory=lambda: np.zeros(0, dtype=int))
    k_star_minimal: tuple[bool | None, ...] = ()
    evidence: tuple[str, ...] = ()
    proofs: int = 0
    rebuilds: int = 1
    reach: Array = field(default_factory=lambda: np.zeros((0, 2)))
    reach_k: Array = field(default_factory=lambda: np.zeros(0, dtype=int))
    x_bound: float = 0.0
    formulations: tuple[str, ...] = ()
    k_star_bound: Array = field(default_factory=lambda: np.zeros(0, dtype=int))
    minimal_for_horizon: Array = field(default_factory=lambda: np.zeros(0, dtype=bool))
    scaled_from: Array = field(default_factory=lambda: np.zeros(0, dtype=int))
    bound_window: int = 0
    models: int = 1

    @property
    def feasible_count(self) -> int:
        """Number of lengths with a feasible reference."""
        return int(np.sum(self.k_star != NEVER))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`).

        ``k_star`` through :func:`~servoshape.metrics.settle_json` (``NEVER`` is ``null``);
        NaN (``energy``, ``reach``) is ``null``.
        """
        return dataclass_to_dict(self, convert={"k_star": settle_json})


# ---------------------------------------------------------------------- the reach LP


@dataclass
class _Dual:
    """HiGHS's row duals of one max/min LP and the row bounds they were solved with."""

    y: Array
    lo: Array
    hi: Array
    sense: float
    z: Array  # the LP point (r, tau): its active rows widen the refinement's support
    raw: float | None = None  # bound from ``y`` as it is
    refined: float | None = None  # bound after least-squares refinement


@dataclass
class _Reach:
    """Solved reach of one ``k*``: status, end points (``tau``) and their duals."""

    status: str  # "optimal" / "infeasible" / "unknown"
    hi: float = math.nan  # max tau (LP)
    lo: float = math.nan  # min tau (LP)
    x_hi: Array | None = None
    x_lo: Array | None = None
    dual_hi: _Dual | None = None  # None: the end is the origin or the cap (nothing proven)
    dual_lo: _Dual | None = None


class _ReachLP:
    """Rows of a unit-target problem with ``tau = t / T`` as a variable, in HiGHS.

    Dense form (for checks and certificates): ``A [r; tau]`` within
    ``[lo, hi]`` of the active rows.  Row kinds: 0 fixed, 1 settle (active for
    ``k >= k*``), 2 targeting (active for ``k < k*``).

    ``generate`` (default: several models and at least ``_CG_MIN_ROWS`` rows):
    exact constraint generation.  HiGHS holds a working set of the rows (a
    seed of every ``_CG_STRIDE``-th sample, then the rows the points violated);
    each optimum is checked against every row in numpy and the most violated
    rows (the peaks along ``k`` of each model's signals) are added until none
    is violated -- then it is the full LP's optimum.  An infeasible working
    set proves the full LP infeasible (fewer rows); its duals, zero on the
    other rows, are duals of the full LP, and :meth:`certify` checks them
    against every row.  Rows idle (basic, off their bounds) for ``_CG_AGE``
    solves are dropped, keeping the basis.  On the example drive (3 variants,
    1921 x 214) the working set holds ~300 rows and the pivots halve.
    """

    def __init__(
        self,
        pb: _Problem,
        T: float,
        tau_lo: float,
        tau_hi: float,
        x_bound: float,
        *,
        generate: bool | None = None,
    ):
        st = pb.stack
        self.nv = pb.nv
        self.tau_lo, self.tau_hi, self.x_bound = tau_lo, tau_hi, x_bound
        s = st.scale
        centre = 0.5 * (st.settle_lo + st.settle_hi)  # the unit target (1) on y rows
        half = 0.5 * (st.settle_hi - st.settle_lo)
        blocks_G, blocks_c, blocks_lo, blocks_hi, kinds, ks, srcs = [], [], [], [], [], [], []

        # src: the stack row each row comes from (-1: a row without r)
        def add(
            G: Array, c: Array, lo: Array, hi: Array, kind: Array, k: Array, src: Array
        ) -> None:
            blocks_G.append(G)
            blocks_c.append(c)
            blocks_lo.append(lo)
            blocks_hi.append(hi)
            kinds.append(kind)
            ks.append(k)
            srcs.append(src)

        y = st.is_y
        c = np.where(y, (st.q - centre) / s, st.q / s) * T
        lo = np.where(y, -half / s, st.lo / s)
        hi = np.where(y, half / s, st.hi / s)
        add(st.G, c, lo, hi, np.where(y, 1, 0), st.k, np.arange(y.size))
        if st.has_targeting and np.any(y):
            add(
                st.G[y],
                st.q[y] / s[y] * T,
                st.targ_lo[y] / s[y],
                st.targ_hi[y] / s[y],
                np.full(int(y.sum()), 2),
                st.k[y],
                np.flatnonzero(y),
            )
        if st.const_q.size:  # rows without r: bounds on the length alone
            cy = st.const_is_y
            cc = 0.5 * (st.const_settle[0] + st.const_settle[1])
            ch = 0.5 * (st.const_settle[1] - st.const_settle[0])
            cf = np.where(cy, st.const_q - cc, st.const_q) * T
            cs = np.maximum(np.abs(cf), 1.0)
            n0 = st.const_q.size
            add(
                np.zeros((n0, self.nv)),
                cf / cs,
                np.where(cy, -ch, st.const_lo) / cs,
                np.where(cy, ch, st.const_hi) / cs,
                np.where(cy, 1, 0),
                st.const_k,
                np.full(n0, -1),
            )
            if st.has_targeting and np.any(cy):
                ct = st.const_q[cy] * T
                cts = np.maximum(np.abs(ct), 1.0)
                add(
                    np.zeros((int(cy.sum()), self.nv)),
                    ct / cts,
                    st.const_targ[0][cy] / cts,
                    st.const_targ[1][cy] / cts,
                    np.full(int(cy.sum()), 2),
                    st.const_k[cy],
                    np.full(int(cy.sum()), -1),
                )
        A = np.hstack([np.vstack(blocks_G), np.concatenate(blocks_c)[:, None]])
        # rows to unit infinity-norm with the length column included: a row the
        # reference hardly moves (y(1) behind the delay) has a large length
        # coefficient and bound, which HiGHS's dual simplex does not survive
        rs = np.max(np.abs(A), axis=1)
        rs = np.where(rs > 0, rs, 1.0)
        self.A = A / rs[:, None]
        self.row_scale = rs
        self.lo_b = np.concatenate(blocks_lo) / rs
        self.hi_b = np.concatenate(blocks_hi) / rs
        self.kind = np.concatenate(kinds)
        self.k = np.concatenate(ks)
        self.src = np.concatenate(srcs)
        on = self.src >= 0
        srow = np.where(on, self.src, 0)
        self._grp = np.where(on, st.row_model[srow], -1)  # model of each row (-1: none)
        # rows by (model, kind, signal, k): consecutive samples of one signal side by side
        sig = np.where(on, st.row_sig[srow], -3)
        self._order = np.lexsort((self.k, sig, self.kind, self._grp))
        key = np.stack([self._grp, self.kind, sig], axis=1)[self._order]
        ko = self.k[self._order]
        self._chain = np.all(key[1:] == key[:-1], axis=1) & (ko[1:] == ko[:-1] + 1)
        # rows after the control horizon on model outputs: posed on x(M) in HiGHS
        self.tail = on & (st.k[srow] >= pb.M) & (st.row_sig[srow] >= 0) & (st.row_model[srow] == 0)
        self.col_lo = np.append(st.col_lo, tau_lo)
        self.col_hi = np.append(st.col_hi, tau_hi)
        self.n_rows = self.A.shape[0]
        self.cur_k: int | None = None
        self.n_solves = 0
        self.n_certs = 0
        self.iterations = 0
        self.work_limit: int | None = None  # simplex iterations per attempt (see _build_highs)
        self.rounds = 0  # constraint-generation rounds that added rows
        if generate is None:
            generate = len(pb.models) > 1 and self.n_rows >= _CG_MIN_ROWS
        self.generate = bool(generate)
        self._build_highs(pb)

    # -- HiGHS model
    def _state_rows(self, pb: _Problem) -> tuple[Array, Array] | None:
        """``(Z, Gamma)``: tail rows as ``Z[i] @ x(M)`` and ``x(M) = Gamma r``, or None."""
        sel = np.flatnonzero(self.tail)
        if sel.size < 4 * pb.models[0].n_states:
            return None
        m = pb.models[0]
        n, M, N, nr = m.n_states, pb.M, pb.N, pb.n_r
        Gam = np.empty((n, M * nr))
        X = m.B.copy()
        for i in range(M - 1, -1, -1):  # columns of r(i) are A^(M-1-i) B
            Gam[:, i * nr : (i + 1) * nr] = X
            X = m.A @ X
        CA = np.empty((N - M, m.n_outputs, n))
        P = m.C.copy()
        for j in range(N - M):
            CA[j] = P
            P = P @ m.A
        st, src = pb.stack, self.src[sel]
        Z = CA[self.k[sel] - M, st.row_sig[src]] / (st.scale[src] * self.row_scale[sel])[:, None]
        err = np.max(np.abs(Z @ Gam - self.A[sel, : self.nv]))
        if not np.isfinite(err) or err > 1e-9:  # not the structure assumed: stay dense
            return None
        return Z, Gam

    def _build_highs(self, pb: _Problem) -> None:
        import scipy.sparse as sp

        nv = self.nv
        Ax = self.A[:, :nv]
        tau = self.A[:, nv]
        zr = self._state_rows(pb)
        if zr is None:
            Afull = sp.csr_matrix(self.A)
            n_z = 0
        else:
            Z, Gam = zr
            n_z = Z.shape[1]
            # z_j in units of its own reach: Gamma_j r / sigma_j, so that both the
            # equality rows and the state rows have O(1) coefficients
            sig = np.max(np.abs(Gam), axis=1)
            sig = np.where(sig > 0, sig, 1.0)
            dense = Ax.copy()
            dense[self.tail] = 0.0
            zpart = np.zeros((self.n_rows, n_z))
            zpart[self.tail] = Z * sig[None, :]
            top = sp.hstack(
                [sp.csr_matrix(dense), sp.csr_matrix(zpart), sp.csr_matrix(tau[:, None])]
            )
            eq = sp.hstack(
                [sp.csr_matrix(Gam / sig[:, None]), -sp.identity(n_z), sp.csr_matrix((n_z, 1))]
            )
            Afull = sp.vstack([top, eq])
        self.n_z = n_z
        ncol = nv + n_z + 1
        cl = np.concatenate([self.col_lo[:nv], np.full(n_z, -np.inf), [self.tau_lo]])
        cu = np.concatenate([self.col_hi[:nv], np.full(n_z, np.inf), [self.tau_hi]])
        free = np.full(self.n_rows, np.inf)
        if self.generate:
            # constraint generation: HiGHS holds the equality rows, then a working set of
            # rows (self._work, in HiGHS's order); rows are added as a point violates them
            Afull = sp.csr_matrix(Afull)
            self._top = Afull[: self.n_rows]
            seed = self._seed()
            self._work = seed
            self._off = n_z
            G = sp.vstack([Afull[self.n_rows :], self._top[seed]])
            lo0 = np.concatenate([np.zeros(n_z), -free[seed]])
            hi0 = np.concatenate([np.zeros(n_z), free[seed]])
        else:
            self._work = np.arange(self.n_rows)
            self._off = 0
            G = Afull
            lo0 = np.concatenate([-free, np.zeros(n_z)])
            hi0 = np.concatenate([free, np.zeros(n_z)])
        self._in_work = np.zeros(self.n_rows, dtype=bool)
        self._in_work[self._work] = True
        self._seeded = np.zeros(self.n_rows, dtype=bool)
        self._seeded[self._work] = True
        self._age = np.zeros(self.n_rows, dtype=np.int64)  # solves a working row stayed idle
        # the rows are unit-scaled already; HiGHS's own scaling tripled the pivots of the
        # robust reach LPs (example drive, 3 variants, k* = 26 .. 5: 72706 vs 23061)
        opts = {"simplex_scale_strategy": _CG_SCALE} if self.generate else None
        self.lp = HighsLP(G, lo=lo0, hi=hi0, clo=cl, chi=cu, check=False, options=opts)
        self.ncol = ncol
        # a warm reach LP takes tens to hundreds of pivots; a stalled dual simplex is cut
        # after about one pivot per row and column and the other strategy takes over
        # (the full LP's size: the same limit with or without constraint generation)
        self.work_limit = max(_WORK_MIN, _WORK_PER_ROW * (self.n_rows + n_z + ncol))
        self._first = 0
        self._cost = np.zeros(ncol)
        self._lo_cur = np.full(self.n_rows, -np.inf)
        self._hi_cur = np.full(self.n_rows, np.inf)

    def _seed(self) -> Array:
        """First working rows of constraint generation: every row of the nominal model
        and the rows without a model, and every ``_CG_STRIDE``-th sample of the others."""
        keep = (self._grp < 0) | (self.k % _CG_STRIDE == 0)
        return np.flatnonzero(keep)

    def _lp_bounds(self, lo: Array, hi: Array) -> tuple[Array, Array]:
        """HiGHS's row bounds (working rows and equality rows) from the full rows' ``lo, hi``."""
        z = np.zeros(self.n_z)
        w = self._work
        if self._off:
            return np.concatenate([z, lo[w]]), np.concatenate([z, hi[w]])
        return np.concatenate([lo[w], z]), np.concatenate([hi[w], z])

    def _add_rows(self, rows: Array) -> None:
        """Append full rows ``rows`` to the working set (bounds of the current ``k*``)."""
        self.lp.add_rows(self._top[rows].toarray(), self._lo_cur[rows], self._hi_cur[rows])
        self._work = np.concatenate([self._work, rows])
        self._in_work[rows] = True
        self.rounds += 1

    def _limit(self) -> int:
        assert self.work_limit is not None
        return self.work_limit

    def _prune(self, z: Array) -> None:
        """Drop working rows (not the seed) idle for ``_CG_AGE`` solves: basic in HiGHS's
        basis and off their bounds at ``z``; the basis stays valid (the next solve is warm)."""
        w = self._work
        basic = self.lp.basic_rows()[self._off : self._off + w.size]
        g = self.A[w] @ z
        slack = np.minimum(g - self._lo_cur[w], self._hi_cur[w] - g)
        idle = basic & (slack > 1e-7)
        self._age[w] = np.where(idle, self._age[w] + 1, 0)
        drop = idle & (self._age[w] >= _CG_AGE) & ~self._seeded[w]
        if not np.any(drop):
            return
        self.lp.delete_rows(self._off + np.flatnonzero(drop))
        self._in_work[w[drop]] = False
        self._age[w[drop]] = 0
        self._work = w[~drop]

    def _violated(self, z: Array) -> Array:
        """Rows outside the working set that ``z = (r, tau)`` violates, the worst first:
        per model (and for the rows without one) the ``_CG_ADD`` most violated."""
        g = self.A @ z
        v = np.maximum(self._lo_cur - g, g - self._hi_cur)
        v[self._in_work] = 0.0
        bad = v > _CG_TOL
        if np.count_nonzero(bad) <= _CG_ADD:
            b = np.flatnonzero(bad)
            return b[np.argsort(-v[b], kind="stable")]
        # neighbouring samples of one signal violate together: the peaks of each run
        # (local maxima along k within a model's signal) go first, spread over the horizon
        vs = v[self._order]
        same = self._chain  # row order[i] and order[i + 1]: one signal, consecutive k
        left = np.concatenate([[True], ~same | (vs[1:] >= vs[:-1])])
        right = np.concatenate([~same | (vs[:-1] >= vs[1:]), [True]])
        peak = np.zeros(self.n_rows, dtype=bool)
        peak[self._order] = left & right
        cand = np.flatnonzero(bad & peak)
        grp = self._grp[cand]
        out = []
        for gi in np.unique(grp):
            b = cand[grp == gi]
            out.append(b[np.argsort(-v[b], kind="stable")[:_CG_ADD]])
        return np.concatenate(out)

    # -- bounds of k*
    def bounds(self, k: int) -> tuple[Array, Array]:
        """Row bounds of ``k*`` (``-inf``/``inf`` on inactive rows)."""
        kd = self.kind
        on = (kd == 0) | ((kd == 1) & (self.k >= k)) | ((kd == 2) & (self.k < k))
        return np.where(on, self.lo_b, -np.inf), np.where(on, self.hi_b, np.inf)

    def set_k(self, k: int) -> None:
        if k == self.cur_k:
            return
        lo, hi = self.bounds(k)
        self.lp.set_row_bounds(*self._lp_bounds(lo, hi))
        self._lo_cur, self._hi_cur = lo, hi
        self.cur_k = k

    def origin_ok(self, k: int) -> bool:
        """``r = 0, t = 0`` meets every row of ``k*`` (then the reach contains 0)."""
        lo, hi = self.bounds(k)
        inside = (self.col_lo[: self.nv] <= 0) & (self.col_hi[: self.nv] >= 0)
        return bool(np.all(lo <= 1e-12) and np.all(hi >= -1e-12) and np.all(inside))

    # -- solves
    def extreme(self, k: int, sense: float) -> tuple[str, float, Array | None, _Dual | None]:
        """Max (``sense=1``) or min (``-1``) of ``tau`` at ``k*``: status, tau, r, duals.

        Status ``"optimal"``, ``"infeasible"`` (HiGHS's proof) or ``"unknown"``
        (the work limit was reached, or no attempt answered: never taken as
        infeasible).
        """
        self.set_k(k)
        self._cost[-1] = -sense
        self.lp.set_cost(self._cost)
        rounds, spent = 0, 0
        while True:
            res = self._run()
            spent += res.iterations
            # infeasible working rows: the full LP (more rows) is infeasible too
            if res.status is SolverStatus.INFEASIBLE:
                return "infeasible", math.nan, None, None
            if res.status is not SolverStatus.OPTIMAL or res.x is None or res.row_dual is None:
                return "unknown", math.nan, None, None
            col = res.x
            x, tau = col[: self.nv], float(col[-1])
            if not self.generate:
                break
            # the optimum of the working rows is the full LP's once it meets every row
            z = np.append(x, tau)
            bad = self._violated(z)
            if not bad.size:
                break
            if spent >= _CG_WORK * 3 * self._limit():  # a deterministic work limit
                return "unknown", math.nan, None, None
            rounds += 1
            if rounds <= _CG_PRUNE_ROUNDS:  # then the working set only grows: it ends
                self._prune(z)
            self._add_rows(bad)
        # the working rows' duals, zero on the others: a dual of the full LP, and the
        # certificates are checked on every row (certify)
        ydual = np.zeros(self.n_rows)
        w = self._off
        ydual[self._work] = np.asarray(res.row_dual)[w : w + self._work.size]
        if self.generate:
            self._prune(np.append(x, tau))
        if sense * tau >= (self.tau_hi if sense > 0 else -self.tau_lo) - 1e-12:
            return "optimal", tau, x, None  # at the cap: nothing to certify
        return "optimal", tau, x, _Dual(ydual, self._lo_cur, self._hi_cur, sense, np.append(x, tau))

    # simplex strategies: dual is fast while k* only tightens rows, but on this loop it
    # can stall on short k* (degenerate vertices) where the primal simplex from the
    # same basis is quick; the one that last worked goes first, and an interior
    # point run (cold) is the last resort -- each attempt within the LP's work limit
    _STRATEGIES: tuple[Step, Step] = ("dual", "primal")

    def _run(self) -> LPResult:
        first = self._STRATEGIES[self._first]
        other = self._STRATEGIES[1 - self._first]
        res = self.lp.solve(duals=True, ladder=(first, other, "ipm"), work_limit=self.work_limit)
        self.n_solves += res.attempts
        self.iterations += res.iterations
        if res.step in self._STRATEGIES:
            self._first = self._STRATEGIES.index(res.step)
        return res

    def certify(self, d: _Dual, *, refine: bool) -> float:
        """Certified bound on ``sense * tau`` from the LP duals ``d`` (``inf`` if none).

        For any multipliers ``y``: ``y' A z <= sum_i max(y_i lo_i, y_i hi_i)``
        on the active rows, so with ``res = sense e_tau - A' y``:
        ``sense tau <= h(y) + max over the column box of res' z`` (free columns
        within ``|r| <= x_bound``).  ``refine=True``: ``y`` is first corrected by
        least squares on its support so that ``res`` is zero to rounding.
        Cached on ``d``; the raw bound is tried first by the callers.
        """
        cached = d.refined if refine else d.raw
        if cached is not None:
            return cached
        import scipy.linalg as sla

        self.n_certs += 1
        ydual = d.y
        big = max(float(np.max(np.abs(ydual))), 1e-300)
        sup = np.abs(ydual) > 1e-14 * big
        if refine:  # rows active at the point may carry multipliers HiGHS left at 0
            g = self.A @ d.z
            sup |= (np.abs(g - d.lo) <= 1e-9) | (np.abs(g - d.hi) <= 1e-9)
        sup = np.flatnonzero(sup)
        best = math.inf
        if sup.size:
            e = np.zeros(self.nv + 1)
            e[-1] = d.sense
            As = self.A[sup]
            for sgn in (1.0, -1.0):
                y = sgn * ydual[sup]
                if (As[:, -1] @ y) * d.sense <= 0:
                    continue
                if refine:
                    for _ in range(2):  # A_S' y = e on the support
                        dy = sla.lstsq(As.T, e - As.T @ y, lapack_driver="gelsy")[0]
                        y = y + dy
                best = min(best, self._bound(y, As, d.lo[sup], d.hi[sup], e))
        if refine:
            d.refined = best
        else:
            d.raw = best
        return best

    def _bound(self, y: Array, As: Array, lo: Array, hi: Array, e: Array) -> float:
        side = np.where(y > 0, hi, lo)
        nz = y != 0
        if not np.all(np.isfinite(side[nz])):
            return math.inf
        h = float(np.sum(y[nz] * side[nz]))
        d = e - As.T @ y
        X = self.x_bound
        clo = np.where(np.isfinite(self.col_lo), self.col_lo, -X)
        chi = np.where(np.isfinite(self.col_hi), self.col_hi, X)
        return h + float(np.sum(np.maximum(d * clo, d * chi)))

    def reach(self, k: int, up: bool, down: bool) -> _Reach:
        """The reach of ``k*``: the ends asked for (both when the origin is not feasible).

        With the origin feasible an end not asked for is the origin itself
        (``t = 0``, ``r = 0``) and carries no certificate.
        """
        origin = self.origin_ok(k)
        if not origin:
            up = down = True
        zero = np.zeros(self.nv)
        out = _Reach("optimal", 0.0, 0.0, zero, zero)
        for sense, want in ((1.0, up), (-1.0, down)):
            if not want:
                continue
            status, tau, x, dual = self.extreme(k, sense)
            if status == "infeasible" and origin:  # the origin is a point: tolerance trouble
                status = "unknown"
            if status != "optimal":
                out.status = status
                return out
            if sense > 0:
                out.hi, out.x_hi, out.dual_hi = tau, x, dual
            else:
                out.lo, out.x_lo, out.dual_lo = tau, x, dual
        return out


# ---------------------------------------------------------------------- the table


def _point(rc: _Reach, tau: float) -> Array | None:
    """The reference for ``tau`` inside the reach: interpolation of its ends."""
    if rc.x_hi is None or rc.x_lo is None:
        return None
    if rc.hi - rc.lo <= 0:
        return rc.x_hi.copy()
    w = min(max((tau - rc.lo) / (rc.hi - rc.lo), 0.0), 1.0)
    return np.asarray(rc.x_lo + w * (rc.x_hi - rc.x_lo))


def _inside(rc: _Reach | None, tau: float) -> bool:
    return rc is not None and rc.status == "optimal" and rc.lo <= tau <= rc.hi


def _excluded(lp: _ReachLP, rc: _Reach | None, tau: float) -> bool:
    """``tau`` proven outside the reach ``rc``: HiGHS found no point at all, or a
    checked dual bound (raw first, refined when the raw one is too loose)."""
    if rc is None or rc.status == "unknown":
        return False
    if rc.status == "infeasible":
        return True
    if tau > rc.hi:
        d, sense = rc.dual_hi, 1.0
    elif tau < rc.lo:
        d, sense = rc.dual_lo, -1.0
    else:
        return False
    if d is None:
        return False
    return any(sense * tau > lp.certify(d, refine=refine) for refine in (False, True))


def seek_table(
    loop: ClosedLoop,
    lengths: Any,
    settle_band: float,
    *,
    horizon: int | None = None,
    control_horizon: int | None = None,
    energy: bool = True,
    solver: SolverName = "auto",
    grow: bool | None = None,
    margin: int = 20,
    smoothing: float = SMOOTHING,
    formulation: str = "auto",
    models: Sequence[ClosedLoop] = (),
    **limits: Any,
) -> SeekTable:
    """Minimum-time seeks for every length from the reach LPs of one problem.

    The minimum ``k*`` of every length, with ``k* - 1`` certified infeasible,
    from two LPs per ``k*`` (see the module docstring); the references come
    from the reach end points and are checked against every row of their
    length.  ``energy=True`` then solves the minimum-energy QP (32) per
    length, warm-started at that point.

    Horizon policy (``grow``): one ``(N, M)`` serves the table, and ``M`` must
    cover ``ceil(1.3 k*_max) + margin`` of the longest seek.  While the longest
    seek does not fit, ``M`` grows x1.5; once it fits, ``M`` is set to that
    cover (``k*`` only drops as ``M`` grows, so one step suffices).  ``N``
    follows ``M`` (``N - M`` kept when ``horizon`` is given, else the default
    tail of :func:`seek`).  One horizon keeps the table monotone: a longer seek
    never settles sooner.  ``k*`` is minimal for that ``(N, M)`` only: on HDD
    loops with an integrator a longer ``M`` (a longer shaped hold after the
    move) can settle much sooner, so firmware tables should fix
    ``control_horizon`` (the stored reference length) explicitly.

    With the policy on, each row's ``k*`` is then compared with its
    horizon-free bound (:func:`~servoshape.seek.problem.k_star_bound`, one
    window for the table): a row above it is tried at ``k = bound`` only,
    with ``M`` doubled per step up to 2000 (one reach LP per distinct ``k``,
    the sparse one whenever the loop allows); a design there is minimal over
    every horizon, whatever the other lengths, and a row that never meets
    its bound keeps its design, minimal for its own horizon only.

    Parameters
    ----------
    loop : ClosedLoop
        The closed loop (one output; one reference, or both the set point
        ``r1`` and the feed-forward ``r2``; ``x0 = 0``).
    lengths : array_like, shape (L,)
        Seek lengths in output units (any order and sign).
    settle_band : float
        Settle half-width (output units).
    horizon, control_horizon : int, optional
        ``N`` and ``M`` (the first ones when the policy grows them).  Default:
        ``M = 100`` and ``N`` as in :func:`seek`.
    energy : bool
        Also solve the minimum-energy QP per length.
    solver : SolverName
        QP back end (see :func:`seek`).
    grow : bool, optional
        Apply the horizon policy; default: only when ``control_horizon`` is
        not given.
    margin : int
        Samples added to ``1.3 k*_max`` by the horizon policy.
    smoothing : float
        Relative weight of the reference-smoothness term of the QP (see
        :func:`seek`; the reach LPs and ``k*`` do not depend on it).
    formulation : {"auto", "dense", "sparse"}
        ``"dense"``: the reach LPs on the condensed rows (``N x M``).
        ``"sparse"``: the state-space reach LPs of :mod:`.sparse` (memory and
        time about linear in ``N``), in blocks of lengths within a factor 2,
        each with its own horizon (the policy per block).  ``"auto"``: dense
        while the horizon policy keeps ``M <= 360``; the lengths that horizon
        does not cover (``ceil(1.3 k*) + margin > M``) go sparse, as does a
        fixed ``control_horizon > 360`` -- when the loop and limits allow the
        sparse form (:func:`~servoshape.seek.sparse.sparse_supported`),
        else dense.  Sparse lengths carry no QP (``energy`` NaN; the
        reference is the LP point).  With ``models`` the table is dense.
    models : sequence of ClosedLoop
        More loops (plant variants, drawn drives) that every row must settle
        as well: one reference per length designed for all of them at once
        (the robust table; ``k*`` is the joint minimum and its horizon-free
        bound the relaxation of all models at once -- of the nominal model
        alone beyond six).  Each needs the references and output of ``loop``.
    **limits
        ``u_max``, ``du_max``, ``r_max``, ``dr_max``, ``weights``, ``y_bounds``
        as in :func:`seek`.

    Returns
    -------
    SeekTable

    Raises
    ------
    ParameterError
        For unknown options, bad horizons or solver names, or a loop with
        more than one reference or output.

    Examples
    --------
    >>> from servoshape.lti import DiscreteModel
    >>> G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> tab = seek_table(ClosedLoop.from_plant(G), [1.0, 4.0, 9.0, 30.0], 0.05, u_max=1.0,
    ...                  horizon=40, control_horizon=20, energy=False)
    >>> tab.k_star.tolist(), tab.k_star_minimal
    ([2, 4, 6, 11], (True, True, True, True))
    """
    # the products here are small and dense (see servoshape._blas)
    with one_blas_thread():
        t0 = time.perf_counter()
        others = list(models)
        tab = _seek_table(
            loop, lengths, settle_band, horizon, control_horizon, energy, solver, grow, margin,
            smoothing, formulation, limits, others,
        )  # fmt: skip
        tab = _bounded(_monotone(tab, limits), [loop, *others], float(settle_band), limits)
        if grow is None:
            grow = control_horizon is None
        if grow:
            tab = _grown(
                tab, loop, float(settle_band), energy, solver, margin, smoothing, formulation,
                limits, others,
            )  # fmt: skip
        return replace(tab, solve_ms=(time.perf_counter() - t0) * 1e3, models=1 + len(others))


def _with_rows(
    tab: SeekTable,
    ks: Array,
    en: Array,
    rs: list[Any],
    Ms: Array,
    Ns: Array,
    mins: list[Any],
    ev: list[str],
    forms: list[str],
    own: Array,
    src: Array,
    **extra: Any,
) -> SeekTable:
    """``tab`` with its per-row fields replaced (the table's M, N: the largest row's)."""
    big = int(np.argmax(Ms))
    return replace(
        tab,
        k_star=ks,
        energy=en,
        r=rs,
        control_horizons=Ms,
        horizons=Ns,
        control_horizon=int(Ms[big]),
        horizon=int(Ns[big]),
        k_star_minimal=tuple(mins),
        evidence=tuple(ev),
        formulations=tuple(forms),
        minimal=own,
        minimal_for_horizon=own.copy(),
        scaled_from=src,
        **extra,
    )


def _merge(tab: SeekTable, idx: Array, sub: SeekTable) -> SeekTable:
    """``tab`` with rows ``idx`` replaced by ``sub``'s rows where those settle sooner."""
    ks, en = tab.k_star.copy(), tab.energy.copy()
    rs = list(tab.r)
    Ms, Ns = tab.control_horizons.copy(), tab.horizons.copy()
    mins, ev, forms = list(tab.k_star_minimal), list(tab.evidence), list(tab.formulations)
    own = (tab.minimal_for_horizon if tab.minimal_for_horizon.size else tab.minimal).copy()
    src = tab.scaled_from.copy() if tab.scaled_from.size == ks.size else np.full(ks.size, -1)
    for j, i in enumerate(int(v) for v in idx):
        k = int(sub.k_star[j])
        if k == NEVER or (ks[i] != NEVER and ks[i] <= k):
            continue
        ks[i], en[i], rs[i] = k, sub.energy[j], sub.r[j]
        Ms[i], Ns[i] = sub.control_horizons[j], sub.horizons[j]
        mins[i], ev[i], forms[i] = sub.k_star_minimal[j], sub.evidence[j], sub.formulations[j]
        own[i] = bool(sub.minimal[j])
        src[i] = -1
    return _with_rows(
        tab,
        ks,
        en,
        rs,
        Ms,
        Ns,
        mins,
        ev,
        forms,
        own,
        src,
        lp_count=tab.lp_count + sub.lp_count,
        proofs=tab.proofs + sub.proofs,
        rebuilds=tab.rebuilds + sub.rebuilds,
    )


def _limits_hold_zero(limits: dict[str, Any]) -> bool:
    """Every limit (and the targeting bounds) admits 0, so a scaled-down design meets it."""
    for key in ("u_max", "du_max", "r_max", "dr_max", "y_bounds"):
        v = limits.get(key)
        if v is None or np.ndim(v) == 0:
            continue  # a number is a symmetric limit
        lo, hi = (float(x) for x in v)
        if not lo <= 0.0 <= hi:
            return False
    return True


def _monotone(tab: SeekTable, limits: dict[str, Any]) -> SeekTable:
    """A longer seek never settles sooner: rows take a longer length's design, scaled.

    The loop is linear, ``x0 = 0`` and the band is absolute (``t +- eps``):
    scaling the reference of length ``t2`` by ``a = t1 / t2`` (``0 < a <= 1``)
    scales every output, so ``|a y - t1| = a |y - t2| <= eps`` from its
    ``k*`` on, and ``a u``, ``a du``, ``a r``, ``a dr`` stay inside every limit
    that admits 0 (the residual ``r_s`` scales with the length too).  So
    ``k*(t1) <= k*(t2)``; a row whose own design settles later takes the
    scaled one (``scaled_from``).
    """
    n = tab.lengths.size
    src = tab.scaled_from.copy() if tab.scaled_from.size == n else np.full(n, -1)
    if not n or not _limits_hold_zero(limits):
        own0 = tab.minimal_for_horizon if tab.minimal_for_horizon.size else tab.minimal
        return replace(tab, scaled_from=src, minimal_for_horizon=own0.copy())
    ks = tab.k_star.copy()
    rs = list(tab.r)
    en = tab.energy.copy()
    Ms, Ns = tab.control_horizons.copy(), tab.horizons.copy()
    mins, ev, forms = list(tab.k_star_minimal), list(tab.evidence), list(tab.formulations)
    own = (tab.minimal_for_horizon if tab.minimal_for_horizon.size else tab.minimal).copy()
    L = tab.lengths
    for sign in (1.0, -1.0):
        idx = [int(i) for i in np.flatnonzero(np.sign(L) == sign)]
        idx.sort(key=lambda i: -abs(float(L[i])))  # longest first
        best = -1
        for i in idx:
            if best >= 0 and ks[best] != NEVER and (ks[i] == NEVER or ks[best] < ks[i]):
                a = float(L[i]) / float(L[best])
                ks[i] = ks[best]
                rs[i] = np.asarray(tab.r[best]) * a
                en[i] = math.nan
                Ms[i], Ns[i] = Ms[best], Ns[best]
                mins[i], ev[i], forms[i] = mins[best], f"scaled:{ev[best]}", forms[best]
                own[i] = bool(own[best])
                src[i] = best if src[best] < 0 else src[best]
                continue
            if ks[i] != NEVER and (best < 0 or ks[i] <= ks[best]):
                best = i
    return _with_rows(tab, ks, en, rs, Ms, Ns, mins, ev, forms, own, src)


def _bounded(
    tab: SeekTable,
    loops: list[ClosedLoop],
    eps: float,
    limits: dict[str, Any],
    prior: Array | None = None,
) -> SeekTable:
    """Per length the horizon-free bound; ``minimal`` only where ``k*`` meets it.

    One window for the table (:func:`~servoshape.seek.problem.bound_window`
    of the largest feasible ``k*``; a longer window only tightens a bound),
    on the sparse reach LP with the length as a variable when it poses the
    loop (one reach per ``k*`` serves every length), else the dense
    relaxation per length (with several loops, a robust table: the
    relaxation of all of them at once, see
    :func:`~servoshape.seek.problem._k_bound`).  ``prior``: bounds proven
    before (kept where larger; the window reported is then the larger of the
    two).
    """
    from .problem import _k_bound, bound_window
    from .sparse import SparseReachLP, SparseScan, sparse_supported

    n = tab.lengths.size
    ks = tab.k_star
    feas = ks[ks != NEVER]
    W = bound_window(int(feas.max()) if feas.size else int(tab.control_horizon))
    bound = np.zeros(n, dtype=int)
    L = tab.lengths
    plain = all(limits.get(k) is None for k in ("r_max", "dr_max", "y_bounds"))
    get = limits.get
    if len(loops) == 1 and plain and sparse_supported(loops[0], {}) is None and n:
        T = float(np.max(np.abs(L))) or 1.0
        scan = SparseScan(
            SparseReachLP(loops[0], W, W, T, eps, u_max=get("u_max"), du_max=get("du_max"))
        )
        for i in np.argsort(-np.abs(L)):
            if ks[i] == NEVER:  # no design to certify (infeasible or undecided row)
                continue
            k, _R, evd = scan.kstar(float(L[i]) / T, int(ks[i]))
            if evd == "infeasible":
                bound[i] = W
            elif k is not None and evd in ("proof", "bottom"):
                bound[i] = int(k)
    else:
        # the relaxation of every model at once (of the nominal model beyond
        # _BOUND_MAX_MODELS, see _k_bound); the row's k* as the hint: a minimal row
        # costs one proof at k* - 1.  Shortest first: the bound is monotone in the
        # length (below), so a row whose k* a shorter row's bound already reaches
        # needs no proof of its own
        mono = _limits_hold_zero(limits)
        reached = {1.0: 0, -1.0: 0}  # per direction, the largest bound of a shorter row
        for i in sorted(range(n), key=lambda j: abs(float(L[j]))):
            sg = 1.0 if L[i] >= 0 else -1.0
            if ks[i] == NEVER:
                continue
            if mono and reached[sg] >= ks[i]:
                bound[i] = reached[sg]
                continue
            spec = _make_spec(
                loops, float(L[i]), eps, get("u_max"), get("du_max"), get("r_max"),
                get("dr_max"), get("y_bounds"), None, None, None, None, None, SMOOTHING,
            )  # fmt: skip
            bound[i] = _k_bound(loops, spec, W, hint=int(ks[i])).k
            reached[sg] = max(reached[sg], int(bound[i]))
    if prior is not None:
        bound = np.maximum(bound, prior)
        W = max(W, tab.bound_window)
    # the bound is monotone in the length too (the same scaling argument)
    for sign in (1.0, -1.0) if _limits_hold_zero(limits) else ():
        idx = sorted(np.flatnonzero(np.sign(L) == sign), key=lambda i: abs(float(L[i])))
        run = 0
        for i in idx:
            run = max(run, int(bound[i]))
            bound[i] = run
    return _meets(replace(tab, k_star_bound=bound, bound_window=W))


def _meets(tab: SeekTable) -> SeekTable:
    """``minimal`` / ``k_star_minimal`` from the table's horizon-free bounds."""
    ks, bound = tab.k_star, tab.k_star_bound
    meets = (ks != NEVER) & (ks <= bound)
    mins = tuple(None if ks[i] == NEVER else bool(meets[i]) for i in range(ks.size))
    return replace(tab, minimal=meets, k_star_minimal=mins)


def _grown(
    tab: SeekTable,
    loop: ClosedLoop,
    eps: float,
    energy: bool,
    solver: SolverName,
    margin: int,
    smoothing: float,
    formulation: str,
    limits: dict[str, Any],
    others: list[ClosedLoop],
) -> SeekTable:
    """Rows above their horizon-free bound: one fixed-``k`` test per doubled control horizon.

    ``M`` doubles (up to the deterministic size budget ``_TABLE_MAX_M``) from
    the largest ``M`` the pending rows were tried at.  A row with a design
    but ``k*`` above its bound tests ``k = bound`` only (:func:`_at_bound`:
    one reach LP per distinct ``k``): a design there is minimal over every
    horizon by the bound's proof, so no search over ``k*`` and no per-``M``
    proof is spent.  A row without a design yet (infeasible within its
    ``M``) takes a full search at the new ``M`` (:func:`_seek_table`), then
    its bound.  A row that never meets its bound keeps its earlier design
    (minimal for its own horizon only); a row whose ``k* - 1`` was undecided
    ("unknown": a work limit) is not regrown.  ``k*`` of a certified row is
    its bound, whatever the other lengths of the table.
    """
    from .sparse import sparse_supported

    L = tab.lengths
    tried = tab.control_horizons.copy()  # the largest M each row was tried at
    sparse_ok = not others and formulation != "dense" and sparse_supported(loop, limits) is None
    while True:
        ks, bound = tab.k_star, tab.k_star_bound
        undecided = np.array([e == "unknown" for e in tab.evidence], dtype=bool)
        todo = np.flatnonzero(((ks == NEVER) | (ks > bound)) & ~undecided)
        if not todo.size:
            break
        M0 = int(np.max(tried[todo]))
        M2 = min(2 * M0, _TABLE_MAX_M)
        if M2 <= M0:
            break
        tried[todo] = M2
        never = todo[ks[todo] == NEVER]
        above = todo[ks[todo] != NEVER]
        if above.size:
            # the sparse LP whenever it poses the loop: a cold dense reach LP at a k far
            # below M stalls (boettcher2012, 25 tracks, k = 15 at M = 262: 4.6 s dense,
            # 0.2 s sparse); dense only for rows that keep their QP (energy, M <= 360)
            sparse = sparse_ok and (formulation == "sparse" or M2 > _DENSE_M or not energy)
            sub = _at_bound(
                loop, L[above], bound[above], M2, eps, energy, solver, smoothing, limits, sparse,
                others,
            )  # fmt: skip
            tab = _merge(tab, above, sub)
        if never.size:  # no design yet: a full search at M2, as the first scan's
            sub = _seek_table(
                loop, L[never], eps, None, M2, energy, solver, False, margin, smoothing,
                formulation, limits, others,
            )  # fmt: skip
            tab = _merge(tab, never, sub)
            if np.any(sub.k_star != NEVER):  # new designs: their bounds
                tab = _bounded(tab, [loop, *others], eps, limits, prior=tab.k_star_bound)
        tab = _meets(_monotone(tab, limits))
    return tab


def _at_bound(
    loop: ClosedLoop,
    lengths: Array,
    ks: Array,
    M: int,
    eps: float,
    energy: bool,
    solver: SolverName,
    smoothing: float,
    limits: dict[str, Any],
    sparse: bool,
    others: list[ClosedLoop],
) -> SeekTable:
    """Rows for ``lengths`` designed at their own fixed ``k`` with control horizon ``M``.

    Sparse: :func:`~servoshape.seek.sparse.sparse_at_k` (references checked
    by simulation).  Dense: one reach LP (:class:`_ReachLP`) per distinct
    ``k``; a length inside takes the interpolated reference, checked against
    every row (or the feasibility LP when it misses one), then the QP with
    ``energy``.  A row that does not settle by its ``k`` (or whose LP failed)
    has ``k_star`` :data:`NEVER`; the others are minimal (``k`` is the
    caller's proven bound) with evidence ``"proof"`` (``"bottom"`` at 0).
    """
    n = lengths.size
    kk = np.full(n, NEVER, dtype=np.int64)
    en = np.full(n, np.nan)
    rs: list[Array] = [np.zeros((0, loop.n_r))] * n
    lps = builds = 0
    if sparse:
        from .sparse import sparse_at_k, sparse_N

        get = limits.get
        rows, info = sparse_at_k(
            loop, lengths, ks, eps, control_horizon=M, u_max=get("u_max"), du_max=get("du_max")
        )
        N = sparse_N(loop, M)
        lps, builds = info["lps"], info["builds"]
        for i, (status, r) in enumerate(rows):
            if status == "feasible":
                kk[i], rs[i] = int(ks[i]), r
    else:
        pb = _unit_problem(loop, eps, limits, smoothing, M, None, others)
        N = pb.N
        builds = 1
        T = float(np.max(np.abs(lengths))) or 1.0
        rsmax = float(np.max(np.abs(pb.r_s))) if pb.r_s.size else 0.0
        lp = _ReachLP(pb, T, -_TAU_CAP, _TAU_CAP, 1e6 * max(1.0, T, T * rsmax))
        e = float(pb.spec.eps[0])
        K = min(pb.M, pb.N - 1)
        for k in sorted({int(v) for v in ks}, reverse=True):
            sel = [i for i in range(n) if int(ks[i]) == k]
            if not 0 <= k <= K:
                continue
            taus = lengths[sel] / T
            rc = lp.reach(k, bool(np.any(taus > 0)), bool(np.any(taus < 0)))
            for i in sel:
                tau = float(lengths[i]) / T
                if not _inside(rc, tau):
                    continue
                pb.retarget(float(lengths[i]), e)
                x = _checked(pb, k, _point(rc, tau))
                if x is None:  # the interpolated point missed a row: solve it
                    state, x = pb.feasible(k, log=False)
                    if state != "feasible" or x is None:
                        continue
                if energy:
                    res = pb.qp(k, solver, x)
                    if res.optimal and res.x is not None:
                        x = res.x
                        en[i] = pb.energy(x)
                kk[i], rs[i] = k, x.reshape(pb.M, pb.n_r)
        lps = lp.n_solves
    ok = kk != NEVER
    return SeekTable(
        lengths=lengths,
        k_star=kk,
        energy=en,
        r=rs,
        minimal=ok.copy(),
        lp_count=lps,
        solve_ms=0.0,
        horizon=N,
        control_horizon=M,
        horizons=np.full(n, N),
        control_horizons=np.full(n, M),
        k_star_minimal=tuple(bool(v) if v else None for v in ok),
        evidence=tuple(("bottom" if k == 0 else "proof") if k != NEVER else "unknown" for k in kk),
        rebuilds=builds,
        formulations=("sparse" if sparse else "dense",) * n,
    )


def _seek_table(
    loop: ClosedLoop,
    lengths: Any,
    settle_band: float,
    horizon: int | None,
    control_horizon: int | None,
    energy: bool,
    solver: SolverName,
    grow: bool | None,
    margin: int,
    smoothing: float,
    formulation: str,
    limits: dict[str, Any],
    others: list[ClosedLoop],
) -> SeekTable:
    t0 = time.perf_counter()
    solver = _check_solver(solver)
    L = np.asarray(lengths, dtype=float).reshape(-1)
    if not L.size:
        msg = "lengths must hold at least one seek length; got an empty list"
        raise ParameterError(msg)
    if not np.all(np.isfinite(L)):
        msg = f"lengths must be finite; got {L[~np.isfinite(L)][:3].tolist()}"
        raise ParameterError(msg)
    allowed = {"u_max", "du_max", "r_max", "dr_max", "weights", "y_bounds"}
    bad = set(limits) - allowed
    if bad:
        msg = f"seek_table: unknown options {sorted(bad)}; allowed {sorted(allowed)}"
        raise ParameterError(msg)
    if loop.n_y != 1:
        msg = (
            f"seek_table needs one plant output; the loop has n_y={loop.n_y} -- use seek() "
            "per target for MIMO loops"
        )
        raise ParameterError(msg)
    if grow is None:
        grow = control_horizon is None
    M = _TABLE_M0 if control_horizon is None else int(control_horizon)
    if M < 1:
        msg = f"control_horizon must be >= 1 sample; got {control_horizon}"
        raise ParameterError(msg)
    if horizon is not None and int(horizon) < M:
        msg = f"horizon N={horizon} must be >= control_horizon M={M}; pass a longer horizon"
        raise ParameterError(msg)
    if int(margin) != margin or margin < 0:
        msg = f"margin must be an integer >= 0 (samples); got {margin!r}"
        raise ParameterError(msg)
    tail = None if horizon is None else int(horizon) - M
    get = limits.get
    from .precheck import check_reach, check_settle_band, horizon_cap

    # proofs before any LP: a band > 0, and lengths within the reach of u_max
    check_settle_band(settle_band)
    cap = horizon_cap(loop, sparse=formulation != "dense", horizon=horizon)
    check_reach(loop, L, settle_band, get("u_max"), cap)

    def build(m: int) -> _Problem:
        return _unit_problem(loop, settle_band, limits, smoothing, m, tail, others)

    T = float(np.max(np.abs(L))) if np.any(L != 0) else 1.0
    taus = [float(t) for t in np.unique(L / T)]
    up, down = any(t > 0 for t in taus), any(t < 0 for t in taus)
    ext = sorted({max(taus), min(taus)})  # in the reach => (convex) every length is
    rebuilds = 0
    lps: list[_ReachLP] = []
    guess: int | None = None  # k* of the extremes at the last horizon (an upper bound)
    if formulation not in ("auto", "dense", "sparse"):
        msg = f"formulation must be 'auto', 'dense' or 'sparse'; got {formulation!r}"
        raise ParameterError(msg)
    from .sparse import sparse_lengths, sparse_supported

    why = "several models (a robust table is dense)" if others else sparse_supported(loop, limits)
    if formulation == "sparse" and why is not None:
        msg = f"formulation='sparse' cannot pose this table ({why}); use 'dense' or 'auto'"
        raise ParameterError(msg)
    sparse_ok = why is None and formulation != "dense"
    all_sparse = formulation == "sparse" or (sparse_ok and not grow and M > _DENSE_M)
    to_sparse: set[float] = set()  # lengths (output units) posed sparse
    if all_sparse:
        to_sparse = {float(v) for v in L}
        taus = []
    elif sparse_ok and grow:
        # the lengths the dense policy covers within M <= _DENSE_M (k* <= kc there, by one
        # sparse reach LP per direction) stay dense, in their own units; the rest go sparse
        kc = (_DENSE_M - margin) * 10 // 13
        lo_c, hi_c = _sparse_cover(loop, _DENSE_M, tail, T, settle_band, limits, kc, up, down)
        out = {float(v) for v in L if not lo_c <= v / T <= hi_c}
        if out:
            to_sparse = out
            dl = [float(v) for v in L if float(v) not in out]
            T = max((abs(v) for v in dl), default=1.0) or 1.0
            taus = sorted({v / T for v in dl})
            if taus:
                up, down = any(t > 0 for t in taus), any(t < 0 for t in taus)
                ext = sorted({max(taus), min(taus)})
    nested, x_bound, eps = True, 0.0, float(settle_band)
    blk: _Block | None = None
    while taus:
        pb = build(M)
        rebuilds += 1
        if rebuilds == 1:
            eps = float(pb.spec.eps[0])
            ylim = pb.spec.y_bounds
            # settle band inside the targeting bounds: reaches only grow with k*
            nested = ylim is None or bool(np.all(ylim[0] <= L - eps) and np.all(L + eps <= ylim[1]))
            rsmax = float(np.max(np.abs(pb.r_s))) if pb.r_s.size else 0.0
            x_bound = 1e6 * max(1.0, T, T * rsmax)
        K = min(pb.M, pb.N - 1)
        blk = _Block(pb, _ReachLP(pb, T, -_TAU_CAP, _TAU_CAP, x_bound), K, up, down)
        assert blk is not None
        lps.append(blk.lp)
        if not grow or pb.M >= _MAX_M:
            break
        if not all(_inside(blk.get(K), t) for t in ext):
            M = min(math.ceil(1.5 * pb.M), _MAX_M)  # the longest seek does not fit
            continue
        if not nested:
            break
        k_ext = blk.first_k(ext, K if guess is None else min(guess, K))
        need = math.ceil(1.3 * k_ext) + margin
        if need <= pb.M:
            break
        M, guess = min(need, _MAX_M), k_ext  # k* only drops with M: this covers it
    if taus and blk is not None and nested:
        blk.scan_nested(taus, K if guess is None else min(guess, K))
    elif taus and blk is not None:
        blk.scan_all(taus)
    srows: dict[float, Any] = {}
    sinfo = {"lps": 0, "certificates": 0, "builds": 0}
    if to_sparse:
        st = sorted(to_sparse, key=abs)  # lengths
        seed = None
        if taus and blk is not None:  # the longest dense length's k* seeds the first sparse M
            dk = [(blk.kstar[t], t * T) for t in taus if t in blk.kstar and blk.kstar[t] > 0]
            seed = max(dk, key=lambda q: abs(q[1])) if dk else None
        rows_, sinfo = sparse_lengths(
            loop, st, settle_band, u_max=get("u_max"), du_max=get("du_max"),
            control_horizon=None if grow else M, tail=tail, margin=margin, seed=seed,
        )  # fmt: skip
        srows = dict(zip(st, rows_))
    n = L.size
    ks = np.full(n, NEVER, dtype=np.int64)
    en = np.full(n, np.nan)
    Ms = np.zeros(n, dtype=int)
    Ns = np.zeros(n, dtype=int)
    mins: list[bool | None] = []
    ev: list[str] = []
    rs: list[Array] = []
    forms: list[str] = []
    for i, t in enumerate(L):
        tau = t / T
        if float(t) in srows:
            row = srows[float(t)]
            forms.append("sparse")
            Ms[i], Ns[i] = row.control_horizon, row.horizon
            ks[i] = NEVER if row.k_star is None else row.k_star
            ev.append(row.evidence)
            mins.append(None if row.k_star is None else row.evidence in ("proof", "bottom"))
            rs.append(row.r)
            continue
        forms.append("dense")
        assert blk is not None
        pb = blk.pb
        Ms[i], Ns[i] = pb.M, pb.N
        if float(tau) not in blk.kstar:  # beyond the reach of the longest k* of the horizon
            mins.append(None)
            ev.append("infeasible" if _excluded(blk.lp, blk.reach.get(blk.K), tau) else "unknown")
            rs.append(np.zeros((0, pb.n_r)))
            continue
        k = blk.kstar[float(tau)]
        pb.retarget(float(t), eps)
        x = _checked(pb, k, _point(blk.reach[k], tau))
        if x is None:  # the interpolated point missed a row by more than 1e-7: solve it
            state, x = pb.feasible(k, log=False)
            if state != "feasible" or x is None:
                mins.append(None)
                ev.append("unknown")
                rs.append(np.zeros((0, pb.n_r)))
                continue
        ks[i] = k
        if k == 0:
            mins.append(True)
            ev.append("bottom")
        else:
            proven = _excluded(blk.lp, blk.reach.get(k - 1), tau)
            mins.append(bool(proven))
            ev.append("proof" if proven else "unknown")
        if energy:
            res = pb.qp(k, solver, x)
            if res.optimal and res.x is not None:
                x = res.x
                en[i] = pb.energy(x)
        rs.append(x.reshape(pb.M, pb.n_r))
    reach = blk.reach if blk is not None and taus else {}
    kk = np.array(sorted(reach), dtype=int)
    nan2 = [math.nan, math.nan]
    rv = np.array(
        [[c.lo * T, c.hi * T] if c.status == "optimal" else nan2 for c in (reach[k] for k in kk)]
    ).reshape(-1, 2)
    big = int(np.argmax(Ms)) if n else 0
    return SeekTable(
        lengths=L,
        k_star=ks,
        energy=en,
        r=rs,
        minimal=np.array([m is True for m in mins], dtype=bool),
        lp_count=sum(lp.n_solves for lp in lps) + sinfo["lps"],
        solve_ms=(time.perf_counter() - t0) * 1e3,
        horizon=int(Ns[big]),
        control_horizon=int(Ms[big]),
        horizons=Ns,
        control_horizons=Ms,
        k_star_minimal=tuple(mins),
        evidence=tuple(ev),
        proofs=sum(lp.n_certs for lp in lps) + sinfo["certificates"],
        rebuilds=rebuilds + sinfo["builds"],
        reach=rv,
        reach_k=kk,
        x_bound=x_bound,
        formulations=tuple(forms),
    )


def _unit_problem(
    loop: ClosedLoop,
    settle_band: float,
    limits: dict[str, Any],
    smoothing: float,
    M: int,
    tail: int | None,
    others: Sequence[ClosedLoop] = (),
) -> _Problem:
    """The dense problem of a unit target at control horizon ``M`` (``N = M + tail``)."""
    get = limits.get
    loops = [loop, *others]
    spec = _make_spec(
        loops, 1.0, settle_band, get("u_max"), get("du_max"), get("r_max"),
        get("dr_max"), get("y_bounds"), None, get("weights"), None, None, None,
        smoothing,
    )  # fmt: skip
    n = M + tail if tail is not None else _default_N(loops, M, M)
    return _Problem(loops, spec, n, M)


def _sparse_cover(
    loop: ClosedLoop,
    M: int,
    tail: int | None,
    T: float,
    settle_band: float,
    limits: dict[str, Any],
    k: int,
    up: bool,
    down: bool,
) -> tuple[float, float]:
    """``[t_min, t_max] / T`` settled by ``k`` at control horizon ``M`` (sparse reach LP).

    Lengths outside are not covered by a dense table at ``M`` under the horizon
    policy; a failed LP gives the empty interval (everything goes sparse).
    """
    from .sparse import SparseReachLP, sparse_N

    N = M + tail if tail is not None else sparse_N(loop, M)
    lp = SparseReachLP(
        loop, N, M, T, settle_band, u_max=limits.get("u_max"), du_max=limits.get("du_max")
    )
    out = [0.0, 0.0]
    for i, (sense, want) in enumerate(((-1.0, down), (1.0, up))):
        if want:
            st, tau, _z, _d = lp.extreme(min(k, N - 1), sense)
            out[i] = tau * (1 - 1e-9) if st == "optimal" else 0.0
    return out[0], out[1]


def _smallest(pred: Any, lo: int, hi: int, guess: int, *, halve: bool = False) -> int:
    """Smallest ``k`` in ``(lo, hi]`` with ``pred(k)`` (monotone, ``pred(hi)`` true).

    Gallops from ``guess`` (steps 1, 2, 4, ...) before bisecting: the warm-started
    LP pays for each jump in pivots, so short steps near the answer are cheap.
    ``halve``: a step down never goes below half the last feasible ``k`` (on
    the HDD loops a warm dual simplex from ``k = 19`` to ``3`` stalled at its
    work limit: 1.4 s against 0.1 s for the steps around it).
    """
    g = min(max(guess, lo + 1), hi)
    step = 1
    if pred(g):
        hi = g
        while hi - lo > 1:
            k = max(hi - step, lo + 1, hi // 2 if halve else 0)
            if not pred(k):
                lo = k
                break
            hi, step = k, 2 * step
    else:
        lo = g
        while lo + step < hi:
            k = lo + step
            if pred(k):
                hi = k
                break
            lo, step = k, 2 * step
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if pred(mid):
            hi = mid
        else:
            lo = mid
    return hi


class _Block:
    """One horizon ``(N, M)`` of a table: its reach LP, solved reaches and ``k*`` per length."""

    def __init__(self, pb: _Problem, lp: _ReachLP, K: int, up: bool, down: bool) -> None:
        self.pb, self.lp, self.K, self.up, self.down = pb, lp, K, up, down
        self.reach: dict[int, _Reach] = {}
        self.kstar: dict[float, int] = {}

    def get(self, k: int) -> _Reach:
        if k not in self.reach:
            self.reach[k] = self.lp.reach(k, self.up, self.down)
        return self.reach[k]

    def first_k(self, taus: list[float], guess: int) -> int:
        """Smallest ``k*`` whose reach holds every ``tau`` (nested; searched from ``guess``)."""
        return _smallest(lambda k: all(_inside(self.get(k), t) for t in taus), -1, self.K, guess)

    def scan_nested(self, taus: list[float], guess: int) -> None:
        """``k*`` of every length: the extremes' ``k*``, then a walk down.

        Nested reaches: a length feasible at ``k`` is feasible at every larger
        ``k``, so each length's ``k*`` is where it drops out of the reach.
        """
        top = self.get(self.K)
        taus = [t for t in taus if _inside(top, t)]  # the others do not fit this horizon
        if not taus:
            return
        hi = self.first_k([max(taus), min(taus)], guess)
        if len(taus) * 2 * max(hi.bit_length(), 1) < hi:
            self._search_each(taus, hi)
            return
        # smallest k* each pending length is known feasible at; an LP that fails
        # ("unknown") decides nothing, so the walk looks further down (a length in a
        # smaller k*'s reach is in every larger one) -- at most _MAX_UNKNOWN in a row
        feas = dict.fromkeys(taus, hi)
        k, misses = hi, 0
        while feas and k > 0 and misses < _MAX_UNKNOWN:
            rc = self.get(k - 1)
            k -= 1
            if rc.status == "unknown":
                misses += 1
                continue
            misses = 0
            for t in list(feas):
                if _inside(rc, t):
                    feas[t] = k
                else:
                    self.kstar[t] = feas.pop(t)
        self.kstar.update(feas)  # k = 0 reached, or too many failed LPs in a row

    def _search_each(self, taus: list[float], hi: int) -> None:
        """``k*`` per length by a search from the next longer length's ``k*`` down.

        For a few lengths far below ``hi`` (a walk costs one LP per ``k``, a
        search about ``2 log2(hi)``).  Nested reaches: ``{k : tau in reach(k)}``
        holds every ``k`` above the smallest, so a search finds it; a failed LP
        counts as "not inside" (``k*`` may come out higher, never lower) and
        ``k* - 1`` is decided by its own reach, as in the walk.
        """
        prev: dict[bool, tuple[int, float]] = {}  # per sign: (k*, |tau|) of the last length
        for t in sorted(taus, key=abs, reverse=True):
            top, guess = self.K, hi
            last = prev.get(t >= 0)
            if last is not None and _inside(self.get(last[0]), t):
                top = last[0]  # the reach of the longer length's k* holds this one
                guess = math.ceil(top * math.sqrt(abs(t) / last[1])) if last[1] > 0 else top
            elif not _inside(self.get(top), t):
                continue
            k = _smallest(lambda k, t=t: _inside(self.get(k), t), -1, top, guess, halve=True)
            self.kstar[t] = k
            prev[t >= 0] = (k, abs(t))

    def scan_all(self, taus: list[float]) -> None:
        """``k*`` as the smallest feasible ``k`` over the whole horizon (reaches not nested)."""
        for k in range(self.K, -1, -1):
            rc = self.get(k)
            for t in taus:
                if _inside(rc, t):
                    self.kstar[t] = k


def _checked(pb: _Problem, k: int, x: Array | None) -> Array | None:
    """``x`` if it meets every row of the (retargeted) problem at ``k*`` within 1e-7."""
    if x is None or x.shape != (pb.nv,):
        return None
    lo, hi, clo, chi, ok = pb.stack.bounds(k)
    return x if ok and pb.fast.check(x, lo, hi, clo, chi) else None
