"""Sparse (state-space) seek LPs for long horizons: memory and time about linear in N.

The dense formulation condenses the dynamics into ``Psi`` (``N x M``, eq. 13),
so memory grows as ``N M`` and each row holds up to ``M`` non-zeros.  Here the
closed-loop states stay variables and the dynamics are equality rows:

* columns ``r(0..M-1)`` (``M n_r``), ``x(1..N)`` (``N n``) and the length ``t``;
* ``x(k+1) - A x(k) - B r(k) = 0`` for ``k < M`` and
  ``x(k+1) - A x(k) - B r_s t = 0`` after the control horizon (``x(0) = 0``);
* output rows on ``x(k)`` (and ``r(k)`` through ``D``): the settle band
  ``|y(k) - t| <= eps`` for ``k >= k*``, the limits on ``u`` and ``du``;
  the reference rate ``dr`` (incl. ``r_s t - r(M-1)``); the rest rows of the
  non-decaying modes at ``N`` (as the dense problem).

So the constraint matrix has ``O(N n^2)`` non-zeros, banded in time.  One
persistent HiGHS model serves a whole search: between ``k*`` values only the
bounds of the settle rows change (warm dual simplex).  With ``t`` fixed the LP
is the feasibility problem of :func:`~servoshape.seek.seek`; with ``t`` free,
its maximum and minimum are the *reach* of :mod:`.table`.

Certificates: the LP duals of the output rows ``w`` determine the dynamics'
multipliers by the adjoint recursion ``lam(k-1) = A' lam(k) - C' w(k)`` (which
makes every state column's reduced cost exactly zero), so a bound on ``t`` is
checked in numpy over the reference box ``|r| <= x_bound`` as in the dense
reach LP.  ``refine=True`` first re-solves the duals on the simplex basis
(sparse LU: ``B' y = c_B``), which removes HiGHS's dual tolerance.

The minimum-energy QP (32) is posed on the same rows with a block-diagonal
Hessian on the states and solved by PIQP's sparse interface.
"""

from __future__ import annotations

__all__ = ["SparseSeekLP", "sparse_seek", "sparse_supported"]

import math
from typing import Any

import numpy as np

from ..budget import check_bytes
from ..errors import ParameterError
from .closedloop import ClosedLoop
from .solvers import quiet_highs

Array = np.ndarray
Limit = tuple[float, float]


def sparse_supported(spec: Any, loops: list[ClosedLoop]) -> str | None:
    """``None`` if the sparse path poses the same problem as the dense one, else why not."""
    if len(loops) != 1:
        return "robust models"
    lp = loops[0]
    if lp.n_y != 1:
        return "more than one output"
    if spec.y_bounds is not None:
        return "y_bounds (targeting rows)"
    if spec.outputs:
        return "output_bounds"
    if spec.x0[0] is not None and np.any(np.asarray(spec.x0[0]) != 0):
        return "x0 != 0"
    if spec.r_final is not None:
        return "r_final"
    if np.any(np.asarray(spec.r_prev) != 0):
        return "r_prev != 0"
    if getattr(spec, "hold", False):
        return "hold_from_settle"
    return None


def sparse_bytes(N: int, M: int, n: int, n_r: int, block: int = 1) -> float:
    """Bytes of the shooting-block model (triplets, CSR/CSC and HiGHS copies), as a float.

    Examples
    --------
    >>> sparse_bytes(1000, 100, 4, 1, 10) < 2e7
    True
    """
    Lb = max(1, int(block))
    per_row = n + 0.5 * (Lb + 1) * n_r + 2  # an output row: c A^o s_j + its block's rho
    nnz = 3.0 * float(N) * per_row + float(N) / Lb * n * (n + Lb * n_r + 1) + 3.0 * M * n_r
    return 6.0 * 16.0 * nnz + 8.0 * 40.0 * (float(N) + float(M) * n_r)


class SparseSeekLP:
    """The seek rows of one closed loop in state-space form, as one persistent HiGHS LP.

    Parameters
    ----------
    loop : ClosedLoop
        SISO-output closed loop (``x0 = 0``).
    N, M : int
        Optimisation and control horizons.
    eps : float
        Settle half-width.
    u, du, r, dr : (lo, hi) or None
        Limits on the plant input, its rate, the reference and its rate.
    t_cap : float
        ``|t| <= t_cap`` (the length column's box).

    Examples
    --------
    >>> from servoshape.lti import DiscreteModel
    >>> G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> lp = SparseSeekLP(ClosedLoop.from_plant(G), 40, 20, 0.05, u=(-1.0, 1.0), t_cap=100.0)
    >>> lp.fix_t(9.0)
    >>> lp.feasible(6)[0], lp.feasible(5)[0]
    ('feasible', 'infeasible')
    """

    def __init__(
        self,
        loop: ClosedLoop,
        N: int,
        M: int,
        eps: float,
        *,
        u: Limit | None = None,
        du: Limit | None = None,
        r: Limit | None = None,
        dr: Limit | None = None,
        t_cap: float = 1.0,
        block: int = 1,
    ) -> None:
        import highspy
        import scipy.linalg as sla
        import scipy.sparse as sp

        from .problem import _marginal_left_basis

        if not 1 <= M <= N:
            msg = f"horizons must satisfy 1 <= M (control) <= N (optimisation); got M={M}, N={N}"
            raise ParameterError(msg)
        m = loop.model
        n, nr = m.n_states, m.n_inputs
        self.loop, self.N, self.M, self.n, self.nr = loop, int(N), int(M), n, nr
        check_bytes(
            "horizon",
            sparse_bytes(N, M, n, nr, block),
            what=f"the sparse seek model (N={N}, M={M}, {n} states)",
            fix="shorten horizon / control_horizon",
        )
        self._hs = highspy
        self.eps, self.u, self.du, self.rlim, self.dr = float(eps), u, du, r, dr
        self.r_s = np.asarray(loop.residual(np.array([1.0])), dtype=float).reshape(nr)
        # diagonal similarity (powers of 2) balancing A: HDD loops come in coordinates
        # with |A| ~ 1e7, where HiGHS's row tolerances let the states drift from the
        # simulated ones; balanced, |A| is O(1) and the rows agree with simulation
        A, (sc, _perm) = sla.matrix_balance(m.A, permute=False, separate=True)
        sc = np.where(sc > 0, sc, 1.0)
        B = m.B / sc[:, None]
        C = m.C * sc[None, :]
        D = m.D
        self.Ab, self.Bb, self.Cb, self.state_scale = A, B, C, sc
        ny, nu = loop.n_y, loop.n_u
        self.nv = M * nr
        Lb = max(1, min(int(block), N))
        nb = (N - 1) // Lb  # shooting states s_j = x(j Lb), j = 1..nb (s_0 = x(0) = 0)
        self.Lb, self.nb = Lb, nb
        ns = nb * n
        self.ix = self.nv
        self.it = self.nv + ns
        self.ncol = self.it + 1
        it = self.it
        # powers A^o (o <= Lb) and the products A^o B, C A^o
        Ap = [np.eye(n)]
        for _ in range(Lb):
            Ap.append(A @ Ap[-1])
        AB = [P @ B for P in Ap]  # A^o B
        rows: list[Any] = []  # (coo triplets, lo, hi, kind, k): kinds 0 dyn, 1 settle, 2 fixed
        sigs: list[tuple[int, Limit | None, int]] = [(0, None, 1)]
        if u is not None:
            sigs.append((ny, u, 2))
        if du is not None:
            sigs.append((ny + nu, du, 2))
        self.sigs = sigs

        def rho(i: Array, coef: Array, rr: Array) -> tuple[Array, Array, Array]:
            """Triplets of ``coef * rho(i)`` in rows ``rr``: ``r(i)`` for ``i < M``, else ``r_s t``.

            ``coef`` has shape (len(i), nr) (one coefficient per reference channel).
            """
            inr = i < M
            R1 = np.repeat(rr[inr], nr)
            C1 = (i[inr][:, None] * nr + np.arange(nr)[None, :]).reshape(-1)
            V1 = coef[inr].reshape(-1)
            tv = coef[~inr] @ self.r_s
            return (
                np.concatenate([R1, rr[~inr]]),
                np.concatenate([C1, np.full(int((~inr).sum()), it)]),
                np.concatenate([V1, tv]),
            )

        def state_rows(c: Array, d: Array, ks: Array, row0: int) -> tuple[Array, Array, Array]:
            """Triplets of ``c x(k) + d rho(k)`` for times ``ks`` (rows row0 + index)."""
            Ri, Ci, Vi = [], [], []
            j = np.minimum(ks // Lb, nb)
            o = ks - j * Lb
            rr_all = row0 + np.arange(ks.size)
            for oo in range(Lb + 1):
                sel = np.flatnonzero(o == oo)
                if not sel.size:
                    continue
                jj, rr = j[sel], rr_all[sel]
                has = jj >= 1
                if np.any(has):  # c A^o s_j
                    cs = c @ Ap[oo]
                    Ri.append(np.repeat(rr[has], n))
                    Ci.append((self.ix + (jj[has] - 1)[:, None] * n + np.arange(n)).reshape(-1))
                    Vi.append(np.tile(cs, int(has.sum())))
                for pp in range(oo + 1):  # rho(j Lb + p): c A^(o-1-p) B (p < o), d (p = o)
                    cf = d if pp == oo else c @ AB[oo - 1 - pp]
                    i = jj * Lb + pp
                    t3 = rho(i, np.tile(cf, (i.size, 1)), rr)
                    Ri.append(t3[0])
                    Ci.append(t3[1])
                    Vi.append(t3[2])
            return np.concatenate(Ri), np.concatenate(Ci), np.concatenate(Vi)

        row0 = 0
        # shooting equalities: A^Lb s_j + sum_p A^(Lb-1-p) B rho(j Lb + p) - s_(j+1) = 0
        if nb:
            Ri, Ci, Vi = [], [], []
            for st_i in range(n):
                rr = np.arange(nb) * n + st_i
                jj = np.arange(nb)
                Ri.append(rr)
                Ci.append(self.ix + jj * n + st_i)
                Vi.append(np.full(nb, -1.0))
                has = jj >= 1
                Ri.append(np.repeat(rr[has], n))
                Ci.append((self.ix + (jj[has] - 1)[:, None] * n + np.arange(n)).reshape(-1))
                Vi.append(np.tile(Ap[Lb][st_i], int(has.sum())))
                for pp in range(Lb):
                    i = jj * Lb + pp
                    t3 = rho(i, np.tile(AB[Lb - 1 - pp][st_i], (nb, 1)), rr)
                    Ri.append(t3[0])
                    Ci.append(t3[1])
                    Vi.append(t3[2])
            rows.append(
                (
                    (np.concatenate(Ri), np.concatenate(Ci), np.concatenate(Vi)),
                    np.zeros(ns),
                    np.zeros(ns),
                    np.zeros(ns, dtype=int),
                    np.zeros(ns, dtype=int),
                )
            )
            row0 += ns
        self.n_dyn = ns
        kk = np.arange(N)
        for s_i, lim, kind in sigs:
            t3 = state_rows(C[s_i], D[s_i], kk, row0)
            if kind == 1:  # y(k) - t
                t3 = (
                    np.append(t3[0], row0 + kk),
                    np.append(t3[1], np.full(N, it)),
                    np.append(t3[2], np.full(N, -1.0)),
                )
                lo, hi = np.full(N, -self.eps), np.full(N, self.eps)
            else:
                assert lim is not None
                lo, hi = np.full(N, lim[0]), np.full(N, lim[1])
            rows.append((t3, lo, hi, np.full(N, kind), kk))
            row0 += N
        if dr is not None:  # r(0) - 0, r(k) - r(k-1), r_s t - r(M-1)
            nrr = (M + 1) * nr
            Er = (sp.eye(nrr, M * nr) - sp.eye(nrr, M * nr, k=-nr)).tocoo()
            tv = np.zeros(nrr)
            tv[M * nr :] = self.r_s
            tz = np.flatnonzero(tv)
            t3 = (
                np.concatenate([row0 + Er.row, row0 + tz]),
                np.concatenate([Er.col, np.full(tz.size, it)]),
                np.concatenate([Er.data, tv[tz]]),
            )
            rows.append(
                (t3, np.full(nrr, dr[0]), np.full(nrr, dr[1]), np.full(nrr, 2), np.arange(nrr))
            )
            row0 += nrr
        W = _marginal_left_basis(A)  # non-decaying modes at rest at N
        if W is not None:
            K = W.T @ (A - np.eye(n))
            nt = K.shape[0]
            Ri, Ci, Vi = [], [], []
            for q in range(nt):
                t3 = state_rows(K[q], np.zeros(nr), np.array([N]), row0 + q)
                Ri.append(t3[0])
                Ci.append(t3[1])
                Vi.append(t3[2])
            tw = W.T @ (B @ self.r_s)
            Ri.append(row0 + np.arange(nt))
            Ci.append(np.full(nt, it))
            Vi.append(tw)
            t3 = (np.concatenate(Ri), np.concatenate(Ci), np.concatenate(Vi))
            rows.append((t3, np.zeros(nt), np.zeros(nt), np.full(nt, 2), np.full(nt, N)))
            row0 += nt
        A_all = sp.coo_matrix(
            (
                np.concatenate([b[0][2] for b in rows]),
                (np.concatenate([b[0][0] for b in rows]), np.concatenate([b[0][1] for b in rows])),
            ),
            shape=(row0, self.ncol),
        ).tocsr()
        A_all.sum_duplicates()
        A_all.eliminate_zeros()

        self.A_csr = A_all
        self.lo_b = np.concatenate([b[1] for b in rows])
        self.hi_b = np.concatenate([b[2] for b in rows])
        self.kind = np.concatenate([b[3] for b in rows])
        self.k = np.concatenate([b[4] for b in rows])
        self.n_rows = A_all.shape[0]
        self.settle = np.flatnonzero(self.kind == 1)
        cl = np.full(self.ncol, -np.inf)
        cu = np.full(self.ncol, np.inf)
        if r is not None:
            cl[: self.nv], cu[: self.nv] = r
        cl[-1], cu[-1] = -t_cap, t_cap
        self.col_lo, self.col_hi = cl, cu
        self.t_cap = float(t_cap)
        self._build(A_all.tocsc())
        self.cur_k: int | None = None
        self.n_solves = 0
        self.n_certs = 0

    # -- HiGHS model
    def _build(self, Ac: Any) -> None:
        hs = self._hs
        inf = float(hs.kHighsInf)
        h = quiet_highs()
        h.setOptionValue("primal_feasibility_tolerance", 1e-9)
        h.setOptionValue("dual_feasibility_tolerance", 1e-9)
        lp = hs.HighsLp()
        lp.num_col_, lp.num_row_ = self.ncol, self.n_rows
        lp.col_cost_ = np.zeros(self.ncol)
        lp.col_lower_ = np.clip(self.col_lo, -inf, inf)
        lp.col_upper_ = np.clip(self.col_hi, -inf, inf)
        lo = np.where(self.kind == 1, -np.inf, self.lo_b)
        hi = np.where(self.kind == 1, np.inf, self.hi_b)
        lp.row_lower_ = np.clip(lo, -inf, inf)
        lp.row_upper_ = np.clip(hi, -inf, inf)
        lp.a_matrix_.format_ = hs.MatrixFormat.kColwise
        lp.a_matrix_.start_ = Ac.indptr.astype(np.int32)
        lp.a_matrix_.index_ = Ac.indices.astype(np.int32)
        lp.a_matrix_.value_ = Ac.data.astype(float)
        lp.a_matrix_.num_col_, lp.a_matrix_.num_row_ = self.ncol, self.n_rows
        h.passModel(lp)
        self.h = h
        self._lo_cur, self._hi_cur = lo, hi

    def bounds(self, k: int) -> tuple[Array, Array]:
        """Row bounds at ``k*`` (settle rows active for ``k >= k*``)."""
        on = (self.kind != 1) | (self.k >= k)
        return np.where(on, self.lo_b, -np.inf), np.where(on, self.hi_b, np.inf)

    def set_k(self, k: int) -> None:
        """Move the settle rows to ``k*`` (only changed bounds are sent)."""
        if k == self.cur_k:
            return
        lo, hi = self.bounds(k)
        diff = np.flatnonzero((lo != self._lo_cur) | (hi != self._hi_cur))
        if diff.size:
            inf = float(self._hs.kHighsInf)
            self.h.changeRowsBounds(
                int(diff.size),
                diff.astype(np.int32),
                np.clip(lo[diff], -inf, inf),
                np.clip(hi[diff], -inf, inf),
            )
        self._lo_cur, self._hi_cur = lo, hi
        self.cur_k = k

    def fix_t(self, t: float) -> None:
        """Fix the length column to ``t`` (the single-seek feasibility problem)."""
        self.h.changeColBounds(self.ncol - 1, float(t), float(t))
        self.col_lo[-1] = self.col_hi[-1] = float(t)
        self.h.changeColCost(self.ncol - 1, 0.0)

    def _run(self) -> Any:
        hs = self._hs
        done = (hs.HighsModelStatus.kOptimal, hs.HighsModelStatus.kInfeasible)
        self.h.run()
        self.n_solves += 1
        ms = self.h.getModelStatus()
        if ms in done:
            return ms
        self.h.clearSolver()  # a cold start (presolve + dual simplex), then IPM
        self.h.run()
        self.n_solves += 1
        ms = self.h.getModelStatus()
        if ms in done:
            return ms
        self.h.clearSolver()
        self.h.setOptionValue("solver", "ipm")
        self.h.run()
        self.n_solves += 1
        self.h.setOptionValue("solver", "simplex")
        return self.h.getModelStatus()

    def feasible(self, k: int) -> tuple[str, Array | None]:
        """Feasibility of ``k*``: ``"feasible"`` with ``r``, ``"infeasible"`` or ``"unknown"``."""
        hs = self._hs
        self.set_k(k)
        ms = self._run()
        if ms == hs.HighsModelStatus.kInfeasible:
            return "infeasible", None
        if ms != hs.HighsModelStatus.kOptimal:
            return "unknown", None
        col = np.asarray(self.h.getSolution().col_value)
        return "feasible", col[: self.nv].copy()

    # -- reach (t free): the interface of table._ReachLP, tau = t / T
    def extreme(self, k: int, sense: float) -> tuple[str, float, Array | None, Any]:
        """Max (``sense=1``) or min of ``t`` at ``k*``: status, t, r, dual record."""
        from .table import _Dual

        hs = self._hs
        self.set_k(k)
        self.h.changeColCost(self.ncol - 1, -sense)
        ms = self._run()
        if ms == hs.HighsModelStatus.kInfeasible:
            return "infeasible", math.nan, None, None
        if ms != hs.HighsModelStatus.kOptimal:
            return "unknown", math.nan, None, None
        sol = self.h.getSolution()
        col = np.asarray(sol.col_value)
        t = float(col[-1])
        if sense * t >= self.t_cap - 1e-9 * self.t_cap:
            return "optimal", t, col[: self.nv].copy(), None
        y = np.asarray(sol.row_dual)
        d = _Dual(y, self._lo_cur, self._hi_cur, sense, col)
        d.basis = self._basis()  # type: ignore[attr-defined]
        return "optimal", t, col[: self.nv].copy(), d

    def _basis(self) -> tuple[Array, Array]:
        """Basic rows and columns of the last solve (boolean masks)."""
        b = self.h.getBasis()
        basic = self._hs.HighsBasisStatus.kBasic
        cs = np.fromiter((s == basic for s in b.col_status), dtype=bool, count=self.ncol)
        rs = np.fromiter((s == basic for s in b.row_status), dtype=bool, count=self.n_rows)
        return rs, cs

    def certify(self, d: Any, *, refine: bool, x_bound: float) -> float:
        """Checked bound on ``sense * t`` from the duals ``d`` (``inf`` if none).

        Only the multipliers of the non-dynamics rows are taken from ``d``;
        those of the dynamics follow from the adjoint recursion, so every
        state column's reduced cost is zero and the bound is
        ``sum_i max(w_i lo_i, w_i hi_i) + max over the box of res' (r, t)``
        with ``|r| <= x_bound`` where ``r`` is free.  ``refine``: the duals
        are first re-solved on the simplex basis (sparse LU).
        """
        cached = d.refined if refine else d.raw
        if cached is not None:
            return float(cached)
        self.n_certs += 1
        y = np.asarray(d.y, dtype=float)
        if refine:
            yb = self._basis_duals(d)
            if yb is None:
                d.refined = math.inf
                return math.inf
            y = yb
        # HiGHS's row duals: reduced cost c - A'y; for max t (cost -sense t) the
        # multipliers of "sense t <= sum y (bounds)" are -y
        w = -y[self.n_dyn :]
        b = self._bound(w, d.lo[self.n_dyn :], d.hi[self.n_dyn :], d.sense, x_bound)
        if refine:
            d.refined = b
        else:
            d.raw = b
        return b

    def _basis_duals(self, d: Any) -> Array | None:
        import scipy.sparse.linalg as sla

        rs, cs = d.basis
        nb_rows = np.flatnonzero(~rs)
        b_cols = np.flatnonzero(cs)
        if nb_rows.size != b_cols.size:
            return None
        Bt = self.A_csr[nb_rows][:, b_cols].T.tocsc()
        c = np.zeros(self.ncol)
        c[-1] = -d.sense
        try:
            ysub = sla.spsolve(Bt, c[b_cols])
        except RuntimeError:
            return None
        if not np.all(np.isfinite(ysub)):
            return None
        y = np.zeros(self.n_rows)
        y[nb_rows] = ysub
        return y

    def _dyn_solve(self, rhs: Array) -> Array | None:
        import scipy.sparse.linalg as sla

        if getattr(self, "_lu", None) is None:
            Ad = self.A_csr[: self.n_dyn][:, self.ix : self.it]
            self._lu = sla.splu(Ad.T.tocsc())
        p = self._lu.solve(rhs)
        return np.asarray(p) if np.all(np.isfinite(p)) else None

    def _bound(self, w: Array, lo: Array, hi: Array, sense: float, x_bound: float) -> float:
        """``sense t <= h(w) + max_box res'(r, t)`` with the dynamics' multipliers by adjoint."""
        side = np.where(w > 0, hi, lo)
        nz = w != 0
        if not np.all(np.isfinite(side[nz])):
            return math.inf
        h = float(np.sum(w[nz] * side[nz]))
        # g = A_out' w over (r, s, t); the s part is cancelled by the multipliers p of
        # the shooting rows: A_dyn[:, s]' p = -g_s (block bidiagonal, sparse LU)
        Aout = self.A_csr[self.n_dyn :]
        g = np.asarray(Aout.T @ w)
        if self.n_dyn:
            p = self._dyn_solve(-g[self.ix : self.it])
            if p is None:
                return math.inf
            g = g + np.asarray(self.A_csr[: self.n_dyn].T @ p)
        res_r = -g[: self.nv]
        res_t = sense - float(g[-1])
        clo = np.where(np.isfinite(self.col_lo[: self.nv]), self.col_lo[: self.nv], -x_bound)
        chi = np.where(np.isfinite(self.col_hi[: self.nv]), self.col_hi[: self.nv], x_bound)
        box = float(np.sum(np.maximum(res_r * clo, res_r * chi)))
        box += max(res_t * -self.t_cap, res_t * self.t_cap)
        return h + box


def sparse_seek(
    loop: ClosedLoop,
    target: float,
    settle_band: float,
    *,
    horizon: int,
    control_horizon: int,
    u_max: float | None = None,
    du_max: float | None = None,
    block: int = 50,
) -> tuple[int | None, Array | None, bool, int]:
    """Minimum ``k*`` of one SISO seek on the shooting-block LP (bisection, HiGHS).

    Returns ``(k_star, r, minimal, settle)``: ``r`` has shape ``(M, n_r)``,
    ``minimal`` is HiGHS's infeasibility verdict at ``k* - 1`` and ``settle``
    the settle sample of the simulated answer (state recurrence, then the
    tail with ``r_s`` held; 10 N samples).

    Examples
    --------
    >>> from servoshape.lti import DiscreteModel
    >>> G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> k, r, ok, settle = sparse_seek(ClosedLoop.from_plant(G), 9.0, 0.05, u_max=1.0,
    ...                                horizon=40, control_horizon=20, block=5)
    >>> k, ok, settle <= k
    (6, True, True)
    """
    from .problem import _tail

    N, M = int(horizon), int(control_horizon)
    u = None if u_max is None else (-float(u_max), float(u_max))
    du = None if du_max is None else (-float(du_max), float(du_max))
    lp = SparseSeekLP(
        loop, N, M, float(settle_band), u=u, du=du, t_cap=2 * abs(target) + 1, block=block
    )
    lp.fix_t(float(target))
    state, x = lp.feasible(min(M, N - 1))
    if state != "feasible" or x is None:
        return None, None, False, -1
    lo, hi, best = -1, min(M, N - 1), x
    proven = True
    while hi - lo > 1:
        mid = (lo + hi) // 2
        state, xm = lp.feasible(mid)
        if state == "feasible" and xm is not None:
            hi, best = mid, xm
        else:
            lo = mid
            proven = state == "infeasible"
    R = best.reshape(M, lp.nr)
    sim = loop.simulate(R)
    L = max(10 * N, 2000)
    r_s = np.asarray(loop.residual(np.array([float(target)])), dtype=float)
    Yt = _tail(loop, sim["x"][-1], r_s, L - M)
    y = np.concatenate([sim["y"][:, 0], Yt[:, 0]])
    bad = np.flatnonzero(np.abs(y - target) > settle_band * (1 + 1e-6) + 1e-9)
    settle = int(bad[-1] + 1) if bad.size else 0
    return hi, R, proven or hi == 0, settle
