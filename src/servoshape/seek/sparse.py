"""Sparse (state-space) seek LPs for long horizons: memory and time about linear in N.

The dense formulation condenses the dynamics into ``Psi`` (``N x M``, eq. 13),
so memory grows as ``N M`` and each row holds up to ``M`` non-zeros.  Here the
closed-loop states stay variables and the dynamics are equality rows, banded
in time.  On loops whose plant input depends directly on the reference
(``D_u`` of ``r -> u`` square and invertible, e.g. a PID with ``D_C != 0``)
the reference is replaced by the plant input: ``r(k) = D_u^-1 (u(k) - C_u
x(k))`` is a bijection between reference and input sequences (``x(0) = 0``),
so the problem is the same while the input limit becomes a column box
(bound flips in the dual simplex instead of ``M`` rows):

* columns ``u(0..M-1)`` (``M n_u``), ``x(1..M)`` (``M n``) and the length ``tau``
  (unit target: everything divided by the table's longest length ``T``);
* ``x(k+1) - A_u x(k) - B_u u(k) = 0`` for ``k < M`` with ``A_u = A - B D_u^-1
  C_u``, ``B_u = B D_u^-1`` (the closed loop driven through its input);
* output rows ``c x(k) + d u(k)`` for ``k < M`` (settle band, ``du``); after
  the control horizon the reference is ``r_s tau`` and the rows depend on
  ``x(M)`` and ``tau`` only (``C A^j x(M) + g_j tau``, dense in ``n``).

The states are scaled by the square root of the input-to-state Gramian (so
``|A|``, ``|B|`` are O(1)); one persistent HiGHS model serves a whole scan
over ``k*`` (only the settle rows' bounds change: warm dual simplex).

Certificates (``k* - 1`` infeasible): from HiGHS's row duals ``w`` of the
output rows, the dynamics' multipliers follow from the adjoint system (one
sparse LU of the block-bidiagonal dynamics), so every state column's reduced
cost is zero; with the input box exact, ``sense tau <= sum max(w lo, w hi) +
sum_k max(res_u(k) u_lo, res_u(k) u_hi) + |res_tau| tau_cap`` holds for *every*
reference (no ``|r| <= x_bound`` restriction), and is evaluated in numpy.
Feasible answers are re-checked by simulation of the original closed loop with
the reference rebuilt from ``u``.
"""

from __future__ import annotations

__all__ = ["SparseReachLP", "SparseSeek", "sparse_seek", "sparse_supported"]

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._io import dataclass_to_dict
from ..budget import check_bytes, check_samples
from ..errors import ParameterError
from ..loops.closed import ClosedLoop
from ..metrics import settle_json
from .solvers import SolverStatus
from .solvers.highs import HighsLP

Array = np.ndarray
Limit = tuple[float, float]
_TAU_CAP = 64.0
_WARM_JUMP = 16  # samples of k* beyond which a solve starts cold
_SHRINK = 1e-7  # the LP's band and box are shrunk by this (relative) for a margin on rows


def sparse_supported(loop: ClosedLoop, limits: dict[str, Any]) -> str | None:
    """``None`` if the sparse reach LP poses the problem of ``limits``, else why not.

    Needs one plant output, ``x0 = 0``, a square invertible feed-through from
    the references to the plant input, no marginally stable closed-loop pole,
    and only ``u_max`` / ``du_max`` limits.

    Examples
    --------
    >>> from servoshape.seek import plant_seek_setup
    >>> sparse_supported(plant_seek_setup("boettcher2012").loops[0], {"u_max": 3000.0})
    >>> sparse_supported(plant_seek_setup("boettcher2012").loops[0], {"r_max": 5.0})
    'r_max'
    """
    for key in ("r_max", "dr_max", "y_bounds"):
        if limits.get(key) is not None:
            return key
    if loop.n_y != 1:
        return "more than one output"
    m = loop.model
    nu, nr = loop.n_u, m.n_inputs
    if nu != nr:
        return "references and plant inputs differ in number"
    Du = m.D[loop.n_y : loop.n_y + nu]
    if Du.shape != (nu, nr) or np.linalg.cond(Du) > 1e8:
        return "the plant input does not depend directly on the reference (D_u singular)"
    p = np.abs(np.linalg.eigvals(m.A)) if m.n_states else np.zeros(0)
    if np.any(p >= 1.0 - 1e-7):
        return "marginally stable closed loop"
    return None


def sparse_bytes(N: int, M: int, n: int, n_u: int, n_sig: int) -> float:
    """Bytes of the sparse reach model (triplets, CSC, HiGHS copy, LU), as a float.

    Examples
    --------
    >>> sparse_bytes(4000, 2000, 18, 1, 2) < 2e8
    True
    """
    nnz = float(M) * (4.0 * n + 2.0 * n_u) + float(N) * n_sig * (n + 2.0) + float(M) * n * 8.0
    return 6.0 * 16.0 * nnz + 8.0 * 30.0 * (float(M) * (n + n_u) + float(N) * n_sig)


def _limit(lim: Any) -> Limit | None:
    if lim is None:
        return None
    if np.ndim(lim) == 0:
        v = float(lim)
        return (-v, v)
    a, b = (float(x) for x in lim)
    return (a, b)


@dataclass
class SparseDual:
    """Duals of one max/min LP (for :meth:`SparseReachLP.certify`)."""

    y: Array
    lo: Array
    hi: Array
    sense: float
    bound: float | None = None


class SparseReachLP:
    """The reach LP of one closed loop and horizon in state-space form (persistent HiGHS).

    Parameters
    ----------
    loop : ClosedLoop
        Closed loop accepted by :func:`sparse_supported`.
    N, M : int
        Optimisation and control horizons (``1 <= M <= N``).
    T : float
        Length unit (the longest length served): ``tau = t / T``.
    settle_band : float
        Settle half-width (output units).
    u_max, du_max : float or (lo, hi), optional
        Plant input and input-rate limits (plant units).
    work_limit : int, optional
        Simplex iterations per solve attempt (default ``max(20000, rows +
        columns)``): a deterministic limit; a solve stopped by it is
        ``"unknown"``, never infeasible.

    Examples
    --------
    >>> from servoshape.lti import DiscreteModel
    >>> G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> K = DiscreteModel([[0.0]], [[1.0]], [[-0.4]], [[0.5]], 1.0)  # PD, e(k) - e(k-1)
    >>> loop = ClosedLoop.from_plant(G, K, references="r1")
    >>> lp = SparseReachLP(loop, 60, 30, 9.0, 0.05, u_max=1.0)
    >>> [lp.extreme(k, 1.0)[0] for k in (5, 6)]
    ['optimal', 'optimal']
    """

    def __init__(
        self,
        loop: ClosedLoop,
        N: int,
        M: int,
        T: float,
        settle_band: float,
        *,
        u_max: Any = None,
        du_max: Any = None,
        work_limit: int | None = None,
    ) -> None:
        import scipy.sparse as sp

        N, M = int(N), int(M)
        if not 1 <= M <= N:
            msg = f"horizons must satisfy 1 <= M (control) <= N (optimisation); got M={M}, N={N}"
            raise ParameterError(msg)
        why = sparse_supported(loop, {})
        if why is not None:
            msg = f"the sparse seek LP needs a loop it can pose exactly; this one has {why}"
            raise ParameterError(msg)
        check_samples("horizon", N, what="the sparse seek horizon N")
        m = loop.model
        n, nu, ny = m.n_states, loop.n_u, loop.n_y
        u, du = _limit(u_max), _limit(du_max)
        sigs: list[tuple[int, Limit | None]] = [(0, None)]
        if du is not None:
            sigs += [(ny + nu + j, du) for j in range(nu)]
        check_bytes(
            "horizon",
            sparse_bytes(N, M, n, nu, len(sigs) + nu),
            what=f"the sparse seek model (N={N}, M={M}, {n} states)",
            fix="shorten horizon / control_horizon",
        )
        self.loop, self.N, self.M, self.n, self.nu = loop, N, M, n, nu
        self.T = float(T)
        self.eps = float(settle_band) / self.T
        self.r_s = np.asarray(loop.residual(np.array([1.0])), dtype=float).reshape(nu)
        A, B, C, D = m.A, m.B, m.C, m.D
        Cu, Du = C[ny : ny + nu], D[ny : ny + nu]
        Dui = np.linalg.inv(Du)
        Au = A - B @ Dui @ Cu
        Bu = B @ Dui
        # state scale: square root of the input-to-state Gramian over the horizon
        g = np.zeros(n)
        X = Bu.copy()
        for _ in range(min(M, 4000)):
            g += np.sum(X * X, axis=1)
            X = Au @ X
        s = np.where(g > 0, np.sqrt(g), 1.0)
        self.sc = s
        Aus = Au / s[:, None] * s[None, :]
        Bus = Bu / s[:, None]
        Acl = A / s[:, None] * s[None, :]
        Bcl = B / s[:, None]
        Ccl = C * s[None, :]
        self.Au, self.Bu, self.Dui, self.Cu = Au, Bu, Dui, Cu
        iu, ix = 0, M * nu
        it = ix + M * n
        self.nv, self.ix, self.it, self.ncol = M * nu, ix, it, it + 1
        Ri: list[Any] = []
        Ci: list[Any] = []
        Vi: list[Any] = []

        def put(r: Any, c: Any, v: Any) -> None:
            Ri.append(np.asarray(r, dtype=np.int64).reshape(-1))
            Ci.append(np.asarray(c, dtype=np.int64).reshape(-1))
            Vi.append(np.asarray(v, dtype=float).reshape(-1))

        # dynamics: row k*n + i: x_i(k+1) - (Au x(k))_i - (Bu u(k))_i = 0
        kk = np.arange(M)
        put(kk[:, None] * n + np.arange(n), ix + kk[:, None] * n + np.arange(n), np.ones((M, n)))
        ar, ac = np.nonzero(Aus)
        k1 = np.arange(1, M)
        put(
            k1[:, None] * n + ar, ix + (k1 - 1)[:, None] * n + ac, np.tile(-Aus[ar, ac], (M - 1, 1))
        )
        br, bc = np.nonzero(Bus)
        put(kk[:, None] * n + br, iu + kk[:, None] * nu + bc, np.tile(-Bus[br, bc], (M, 1)))
        row0 = M * n
        self.n_dyn = row0
        lo_l, hi_l, kind_l, k_l = (
            [np.zeros(row0)],
            [np.zeros(row0)],
            [np.zeros(row0, int)],
            [np.full(row0, -1)],
        )
        # output rows: (c_s - d_s Dui Cu) x(k) + d_s Dui u(k) for k < M, tail after
        xs_tail = []  # per tail step j: sum_{i<j} Acl^i Bcl r_s (scaled), built once
        Bt = Bcl @ self.r_s
        P = np.zeros(n)
        for _ in range(N - M):
            xs_tail.append(P)
            P = Acl @ P + Bt
        Xs = np.array(xs_tail) if xs_tail else np.zeros((0, n))
        tail_rows: list[tuple[int, Limit | None]] = list(sigs) + [
            (ny + j, u) for j in range(nu) if u is not None
        ]
        for s_i, lim in tail_rows:
            kind = 1 if s_i < ny else 2
            if s_i >= ny + nu or s_i < ny:  # y, du: rows for k < M as well
                cx = (C[s_i] - D[s_i] @ Dui @ Cu) * s
                du_ = D[s_i] @ Dui
                nz = np.flatnonzero(cx)
                put(
                    np.repeat(row0 + k1, nz.size),
                    ix + (k1 - 1)[:, None] * n + nz[None, :],
                    np.tile(cx[nz], M - 1),
                )
                for j in np.flatnonzero(du_):
                    put(row0 + kk, iu + kk * nu + j, np.full(M, du_[j]))
                if kind == 1:
                    put(row0 + kk, np.full(M, it), np.full(M, -1.0))
                lo_l.append(np.full(M, -self.eps if kind == 1 else lim[0] / self.T))  # type: ignore[index]
                hi_l.append(np.full(M, self.eps if kind == 1 else lim[1] / self.T))  # type: ignore[index]
                kind_l.append(np.full(M, kind))
                k_l.append(kk.copy())
                row0 += M
            # tail k = M + j: Ccl_s Acl^j x(M) + (Ccl_s Xs_j + D_s r_s - [s is y]) tau
            L = N - M
            if L:
                Pj = np.empty((L, n))
                c = Ccl[s_i].copy()
                for step in range(L):
                    Pj[step] = c
                    c = c @ Acl
                gt = Xs @ Ccl[s_i] + float(D[s_i] @ self.r_s) - (1.0 if kind == 1 else 0.0)
                jj = np.arange(L)
                put(np.repeat(row0 + jj, n), np.tile(ix + (M - 1) * n + np.arange(n), L), Pj)
                put(row0 + jj, np.full(L, it), gt)
                if kind == 1:
                    lo_l.append(np.full(L, -self.eps))
                    hi_l.append(np.full(L, self.eps))
                else:
                    lo_l.append(np.full(L, lim[0] / self.T))  # type: ignore[index]
                    hi_l.append(np.full(L, lim[1] / self.T))  # type: ignore[index]
                kind_l.append(np.full(L, kind))
                k_l.append(M + jj)
                row0 += L
        Afull = sp.coo_matrix(
            (np.concatenate(Vi), (np.concatenate(Ri), np.concatenate(Ci))), shape=(row0, self.ncol)
        ).tocsc()
        Afull.sum_duplicates()
        self.A = Afull  # exact (for certificates and checks)
        self.A_csr = Afull.tocsr()
        self.lo_b = np.concatenate(lo_l)
        self.hi_b = np.concatenate(hi_l)
        self.kind = np.concatenate(kind_l)
        self.k = np.concatenate(k_l)
        self.n_rows = row0
        self.col_lo = np.full(self.ncol, -np.inf)
        self.col_hi = np.full(self.ncol, np.inf)
        if u is not None:
            self.col_lo[: self.nv] = u[0] / self.T
            self.col_hi[: self.nv] = u[1] / self.T
        self.col_lo[-1], self.col_hi[-1] = -_TAU_CAP, _TAU_CAP
        self.u_lim = u
        self.du_lim = du
        self.cur_k: int | None = None
        self.n_solves = 0
        self.n_certs = 0
        self.iterations = 0
        self.limit_hit = False
        # simplex iterations per attempt: a cold solve took ~0.1 pivot per row and column
        self.work_limit = (
            int(work_limit) if work_limit is not None else max(20_000, row0 + self.ncol)
        )
        self._lu: Any = None
        self._bases: dict[tuple[int, float], Any] = {}
        self._build()

    def _build(self) -> None:
        Ah = self.A.copy()
        # entries far below their row's scale (1e-20 couplings of the balanced
        # rigid body) upset HiGHS's presolve; the exact matrix keeps them
        rmax = np.asarray(abs(self.A_csr).max(axis=1).todense()).reshape(-1)
        Ah.data[np.abs(Ah.data) < 1e-13 * rmax[Ah.indices]] = 0.0
        Ah.eliminate_zeros()
        cl, cu = self.col_lo.copy(), self.col_hi.copy()
        box = np.isfinite(cl[: self.nv])
        mid = 0.5 * (cl[: self.nv] + cu[: self.nv])
        half = 0.5 * (cu[: self.nv] - cl[: self.nv]) * (1 - _SHRINK)
        cl[: self.nv] = np.where(box, mid - half, cl[: self.nv])
        cu[: self.nv] = np.where(box, mid + half, cu[: self.nv])
        lo, hi = self._lp_bounds(None)
        # Devex pricing: after a move of k* the default steepest-edge weights are
        # recomputed from scratch (one B^-T solve per row), 3 s of a 3.5 s warm solve
        # at N = 1226; Devex took 0.5 s there (more pivots, none of that set-up)
        self.lp = HighsLP(
            Ah,
            lo=lo,
            hi=hi,
            clo=cl,
            chi=cu,
            options={"simplex_dual_edge_weight_strategy": 1},
            check=False,
            work_limit=self.work_limit,
        )
        self._cost = np.zeros(self.ncol)

    def bounds(self, k: int | None) -> tuple[Array, Array]:
        """Exact row bounds at ``k*`` (settle rows active for ``k >= k*``)."""
        on = (self.kind != 1) | ((self.k >= k) if k is not None else False)
        return np.where(on, self.lo_b, -np.inf), np.where(on, self.hi_b, np.inf)

    def _lp_bounds(self, k: int | None) -> tuple[Array, Array]:
        lo, hi = self.bounds(k)
        fin = np.flatnonzero(np.isfinite(lo) & np.isfinite(hi) & (hi > lo))
        mid, half = 0.5 * (lo[fin] + hi[fin]), 0.5 * (hi[fin] - lo[fin]) * (1 - _SHRINK)
        lo, hi = lo.copy(), hi.copy()
        lo[fin], hi[fin] = mid - half, mid + half
        return lo, hi

    def set_k(self, k: int) -> None:
        """Move the settle rows to ``k*`` (only changed bounds are sent)."""
        if k == self.cur_k:
            return
        lo, hi = self._lp_bounds(k)
        self.lp.set_row_bounds(lo, hi)
        self.cur_k = k

    def extreme(
        self, k: int, sense: float, *, cold: bool = False
    ) -> tuple[str, float, Array | None, SparseDual | None]:
        """Max (``sense=1``) or min of ``tau`` at ``k*``: status, tau, LP point, duals.

        Status ``"optimal"``, ``"infeasible"`` (HiGHS's proof) or ``"unknown"``:
        every attempt of the ladder (warm, cold, interior point) stopped at
        the work limit (:attr:`work_limit` simplex iterations each) or failed.
        ``cold=True``: start from no basis (presolve + dual simplex).
        """
        # the dual simplex is fast when k* only tightens rows (start from the optimum
        # of the nearest solved k* above, same sense); loosening rows it falls back to a
        # primal simplex that took seconds for 60 pivots here, and a long jump costs
        # more pivots than a cold solve (presolve + dual)
        above = [kk for (kk, ss) in self._bases if ss == sense and k <= kk <= k + _WARM_JUMP]
        if cold:
            self.lp.clear()
        elif above:
            self.lp.set_basis(self._bases[(min(above), sense)])
        elif self.cur_k is None or k > self.cur_k or k < self.cur_k - _WARM_JUMP:
            self.lp.clear()
        self.set_k(k)
        self._cost[-1] = -float(sense)
        self.lp.set_cost(self._cost)
        res = self.lp.solve(duals=True)
        self.n_solves += res.attempts
        self.iterations += res.iterations
        if res.status is SolverStatus.OPTIMAL:
            self._bases[(k, float(sense))] = self.lp.basis()
        if res.status is SolverStatus.INFEASIBLE:
            return "infeasible", math.nan, None, None
        if res.status is not SolverStatus.OPTIMAL or res.x is None or res.row_dual is None:
            self.limit_hit = self.limit_hit or res.limit_reached
            return "unknown", math.nan, None, None
        z = res.x
        tau = float(z[-1])
        lo, hi = self.bounds(k)
        d = SparseDual(np.asarray(res.row_dual, dtype=float), lo, hi, float(sense))
        return "optimal", tau, z, d

    def certify(self, d: SparseDual) -> float:
        """Checked bound on ``sense * tau`` over every input sequence in the box (``inf``: none).

        The multipliers of the output rows are HiGHS's; those of the dynamics
        solve the adjoint system, so the state columns' reduced costs vanish.
        """
        if d.bound is not None:
            return d.bound
        import scipy.sparse.linalg as spla

        self.n_certs += 1
        nd = self.n_dyn
        w = -d.y[nd:]
        lo, hi = d.lo[nd:], d.hi[nd:]
        w = np.where(np.isfinite(np.where(w > 0, hi, lo)), w, 0.0)  # inactive rows: no weight
        side = np.where(w > 0, hi, lo)
        nz = w != 0
        hval = float(np.sum(w[nz] * side[nz]))
        Aout = self.A_csr[nd:]
        g = np.asarray(Aout.T @ w).reshape(-1)
        if self._lu is None:
            Ad = self.A[:nd][:, self.ix : self.it]
            self._lu = spla.splu(Ad.T.tocsc())
        p = np.asarray(self._lu.solve(-g[self.ix : self.it]))
        if not np.all(np.isfinite(p)):
            d.bound = math.inf
            return d.bound
        g = g + np.asarray(self.A_csr[:nd].T @ p).reshape(-1)
        res = -g
        res[-1] += d.sense
        # state columns are free: their residual must be zero (to rounding)
        rx = res[self.ix : self.it]
        scale = float(np.max(np.abs(g))) if g.size else 1.0
        if np.max(np.abs(rx), initial=0.0) > 1e-9 * max(scale, 1.0):
            d.bound = math.inf
            return d.bound
        ru = res[: self.nv]
        clo, chi = self.col_lo[: self.nv], self.col_hi[: self.nv]
        if np.any(ru != 0) and not (np.all(np.isfinite(clo)) and np.all(np.isfinite(chi))):
            d.bound = math.inf
            return d.bound
        box = float(np.sum(np.maximum(ru * clo, ru * chi))) if ru.size else 0.0
        box += abs(float(res[-1])) * _TAU_CAP
        d.bound = hval + box
        return d.bound

    def origin_ok(self) -> bool:
        """``u = 0, tau = 0`` meets every bound (rows and box), at every ``k*``."""
        lo, hi = self.bounds(0)
        return bool(
            np.all(lo <= 0) and np.all(hi >= 0)
            and np.all(self.col_lo <= 0) and np.all(self.col_hi >= 0)
        )  # fmt: skip

    # -- checks on the original closed loop
    def reference(self, z: Array) -> Array:
        """The reference ``r(0..M-1)`` (unit target) rebuilt from the LP's input sequence."""
        M, nu = self.M, self.nu
        U = z[: self.nv].reshape(M, nu)
        x = np.zeros(self.n)
        R = np.empty((M, nu))
        for i in range(M):
            R[i] = self.Dui @ (U[i] - self.Cu @ x)
            x = self.Au @ x + self.Bu @ U[i]
        return R

    def check(self, R: Array, tau: float, k: int, rtol: float = 1e-6) -> bool:
        """The unit-target reference ``R`` meets every row of ``k*`` for length ``tau``.

        Simulates the original closed loop over ``N`` samples (``r = r_s tau``
        after ``M``); settled by ``k`` under the one settle rule
        (:func:`~servoshape.metrics.settle_indices`, edge tolerance
        ``SETTLE_RTOL``); the limits are allowed ``rtol`` of their size.
        """
        from ..metrics import settle_indices
        from .problem import _tail

        lp = self.loop
        sim = lp.simulate(R * self.T)
        Yt = _tail(lp, sim["x"][-1], self.r_s * tau * self.T, self.N - self.M)
        head = np.hstack([np.asarray(sim[key]).reshape(self.M, -1) for key in ("y", "u", "du")])
        Y = np.vstack([head, Yt]) / self.T
        ny, nu = lp.n_y, self.nu
        y = Y[:, 0]
        ok = bool(settle_indices(y, tau, self.eps) <= k)
        if self.u_lim is not None:
            uu = Y[:, ny : ny + nu]
            a, b = self.u_lim[0] / self.T, self.u_lim[1] / self.T
            tol = rtol * max(abs(a), abs(b))
            ok = ok and bool(np.all(uu >= a - tol) and np.all(uu <= b + tol))
        if self.du_lim is not None:
            dd = Y[:, ny + nu : ny + 2 * nu]
            a, b = self.du_lim[0] / self.T, self.du_lim[1] / self.T
            tol = rtol * max(abs(a), abs(b))
            ok = ok and bool(np.all(dd >= a - tol) and np.all(dd <= b + tol))
        return ok


@dataclass
class _Pt:
    status: str
    tau: float
    z: Array | None
    dual: SparseDual | None


@dataclass(frozen=True)
class SparseSeek:
    """Minimum ``k*`` of one length on a :class:`SparseReachLP` (see :func:`sparse_seek`).

    Attributes
    ----------
    k_star : int or None
        Minimum settle sample (None: not feasible within the horizon).
    r : ndarray, shape (M, n_r)
        Reference (plant units), checked by simulation; empty when infeasible.
    minimal : bool
        ``k* - 1`` excluded by a checked certificate (or ``k* = 0``).
    evidence : str
        ``"proof"``, ``"bottom"``, ``"unknown"`` or ``"infeasible"``.
    horizon, control_horizon : int
        ``N`` and ``M`` used.
    lp_count : int
        LP solves.
    iterations : int
        Simplex + interior-point iterations of every LP (the work done).
    """

    k_star: int | None
    r: Array
    minimal: bool
    evidence: str
    horizon: int
    control_horizon: int
    lp_count: int
    iterations: int = 0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`).

        ``k_star`` ``null`` when nothing settles.
        """
        return dataclass_to_dict(self, convert={"k_star": settle_json})


class SparseScan:
    """Reaches of one :class:`SparseReachLP`, cached per ``k*``; ``k*`` per length."""

    def __init__(self, lp: SparseReachLP) -> None:
        self.lp = lp
        self.pts: dict[tuple[int, float], _Pt] = {}

    def get(self, k: int, sense: float) -> _Pt:
        key = (k, sense)
        if key not in self.pts:
            st, tau, z, d = self.lp.extreme(k, sense)
            self.pts[key] = _Pt(st, tau, z, d)
        return self.pts[key]

    def reaches(self, k: int, tau: float) -> bool | None:
        """``tau`` inside the reach of ``k`` (None: the LP failed)."""
        sense = 1.0 if tau >= 0 else -1.0
        p = self.get(k, sense)
        if p.status == "infeasible":
            return False
        if p.status != "optimal":
            return None
        return sense * p.tau >= sense * tau

    def kstar(self, tau: float, guess: int) -> tuple[int | None, Array | None, str]:
        """Smallest ``k`` whose reach holds ``tau``, its checked reference and the evidence.

        Reaches are nested (no targeting rows): a secant on ``sqrt(reach)``
        (about linear in ``k`` for bang-bang seeks) between the bracket's ends
        steers the search from ``guess``; ``k* - 1`` is decided by its own LP.
        """
        K = min(self.lp.M, self.lp.N - 1)
        sense = 1.0 if tau >= 0 else -1.0
        lo, hi = -1, K + 1  # reach(lo) misses tau (lo = -1: virtual), reach(hi) holds it
        for k, s in list(self.pts):
            if s != sense or self.pts[(k, s)].status == "unknown":
                continue
            v = self.reaches(k, tau)
            if v:
                hi = min(hi, k)
            elif v is False:
                lo = max(lo, k)
        if hi > K:  # no solved k holds tau yet: the guess first, then the top of the horizon
            g = min(max(int(guess), lo + 1), K)
            v = self.reaches(g, tau)
            if v:
                hi = g
            else:
                if v is False:
                    lo = g
                top = self.reaches(K, tau) if g != K else v
                if not top:
                    p = self.get(K, sense)
                    ev = "unknown"
                    if p.status == "infeasible":
                        ev = "infeasible"
                    elif top is False and p.dual is not None:
                        ev = "infeasible" if sense * tau > self.lp.certify(p.dual) else "unknown"
                    return None, None, ev
                hi = K
            guess = self._next(lo, hi, tau, sense, bool(v)) if hi - lo > 1 else hi
        g = min(max(int(guess), lo + 1), hi)
        fails = 0
        while hi - lo > 1:
            v = self.reaches(g, tau)
            if v is None:
                fails += 1
                if fails > 3:
                    break
                mid = (lo + hi) // 2
                g = mid if mid != g else max(g - 1, lo + 1)
                continue
            if v:
                hi = g
            else:
                lo = g
            if hi - lo > 1:
                g = self._next(lo, hi, tau, sense, v)
        k = hi
        p = self.get(k, sense)
        if p.z is None:
            return None, None, "unknown"
        R, ok = self._point(k, tau, self.lp.reference(p.z), p)
        if not ok:
            return None, None, "unknown"
        if k == 0:
            return k, R, "bottom"
        if hi - lo > 1:
            return k, R, "unknown"
        q = self.get(k - 1, sense)
        if q.status == "infeasible":
            return k, R, "proof"
        if q.status == "optimal" and q.dual is not None and sense * tau > self.lp.certify(q.dual):
            return k, R, "proof"
        return k, R, "unknown"

    def _next(self, lo: int, hi: int, tau: float, sense: float, last: bool) -> int:
        """Next ``k`` to solve inside ``(lo, hi)``: the secant estimate's side of the last step."""
        b = self.pts[(hi, sense)]
        a = self.pts.get((lo, sense))
        fa = math.sqrt(max(sense * a.tau, 0.0)) if a is not None and a.status == "optimal" else 0.0
        fb = math.sqrt(max(sense * b.tau, 0.0))
        ft = math.sqrt(abs(tau))
        mid = (lo + hi) // 2
        if not fb > fa or not fa <= ft <= fb:
            return mid
        est = lo + (hi - lo) * (ft - fa) / (fb - fa)
        nxt = math.floor(est) if last else math.ceil(est)
        return min(max(int(nxt), lo + 1), hi - 1)

    def _point(self, k: int, tau: float, R: Array, p: _Pt) -> tuple[Array, bool]:
        """A reference for ``tau`` at ``k``: the extreme's one blended with the other end."""
        lp = self.lp
        if abs(p.tau - tau) <= 1e-12 * max(1.0, abs(tau)):
            return R, lp.check(R, tau, k)
        if lp.origin_ok() and p.tau != 0 and 0 <= tau / p.tau <= 1:
            # x0 = 0 and the rows are homogeneous in (r, tau) with the origin inside
            # every bound: the extreme's reference scaled by tau / tau_max meets them
            Rt = R * (tau / p.tau)
            return Rt, lp.check(Rt, tau, k)
        q = self.get(k, -1.0 if tau >= 0 else 1.0)  # the other extreme
        if q.status != "optimal" or q.z is None:
            return R, False
        Rq = lp.reference(q.z)
        w = (tau - q.tau) / (p.tau - q.tau)
        Rt = Rq + w * (R - Rq)
        return Rt, lp.check(Rt, tau, k)


def sparse_N(loop: ClosedLoop, M: int) -> int:
    """``N`` for ``M`` as :func:`~servoshape.seek.problem._default_N` (without its cap).

    Examples
    --------
    >>> from servoshape.seek import plant_seek_setup
    >>> sparse_N(plant_seek_setup("boettcher2012").loops[0], 358)
    907
    """
    p = np.abs(loop.poles())
    p = p[p < 1.0 - 1e-9]
    tail = M
    if p.size and float(np.max(p)) > 0:
        tail = max(tail, math.ceil(math.log(1e-2) / math.log(float(np.max(p)))))
    return int(M + min(tail, 4 * M))


def sparse_seek(
    loop: ClosedLoop,
    target: float,
    settle_band: float,
    *,
    horizon: int | None = None,
    control_horizon: int | None = None,
    u_max: Any = None,
    du_max: Any = None,
    guess: int | None = None,
    margin: int = 20,
    first_control_horizon: int = 100,
    max_control_horizon: int = 10**6,
    time_budget: float | None = None,
    work_budget: int | None = None,
) -> SparseSeek:
    """Minimum ``k*`` of one SISO seek on the sparse reach LP, certified.

    With ``control_horizon`` not given, ``M`` follows the seek-table policy:
    grown until ``M >= ceil(1.3 k*) + margin`` (``N`` from :func:`sparse_N`
    unless ``horizon`` is given), from ``first_control_horizon``; ``guess``
    is where the search over ``k*`` starts.  The growth stops (``k_star``
    None, evidence ``"unknown"``) before ``M`` would pass
    ``max_control_horizon`` or once ``work_budget`` simplex iterations have
    been spent (a deterministic budget: the same answer on an idle and on a
    loaded machine).  ``time_budget`` (seconds) is deprecated and ignored.

    Examples
    --------
    >>> from servoshape.lti import DiscreteModel
    >>> G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> K = DiscreteModel([[0.0]], [[1.0]], [[-0.4]], [[0.5]], 1.0)  # PD, e(k) - e(k-1)
    >>> res = sparse_seek(ClosedLoop.from_plant(G, K, references="r1"), 9.0, 0.05, u_max=1.0,
    ...                   horizon=60, control_horizon=30)
    >>> res.k_star, res.minimal
    (6, True)
    """
    if time_budget is not None:
        warnings.warn(
            "sparse_seek(time_budget=...) is deprecated and ignored (wall-clock limits made "
            "answers depend on machine load); pass work_budget (simplex iterations)",
            DeprecationWarning,
            stacklevel=2,
        )
    from .precheck import check_reach, check_seek_budget, check_settle_band

    check_settle_band(settle_band)
    top = int(control_horizon) if control_horizon is not None else int(max_control_horizon)
    cap = max(5 * top, int(horizon or 0))  # N <= sparse_N(M) <= 5 M, or the horizon given
    check_reach(loop, [target], settle_band, u_max, cap)
    if control_horizon is None:  # automatic horizons: the work grows with the settle time
        check_seek_budget(loop, [target], settle_band, u_max)
    T = abs(float(target)) if target != 0 else 1.0
    tau = float(target) / T
    M = int(control_horizon) if control_horizon is not None else int(first_control_horizon)
    grow = control_horizon is None
    g = guess
    lps = 0
    spent = 0
    while True:
        N = int(horizon) if horizon is not None and int(horizon) >= M else sparse_N(loop, M)
        lp = SparseReachLP(loop, N, M, T, settle_band, u_max=u_max, du_max=du_max)
        scan = SparseScan(lp)
        k, R, ev = scan.kstar(tau, min(M, N - 1) if g is None else g)
        lps += lp.n_solves
        spent += lp.iterations
        if grow and (k is None or math.ceil(1.3 * k) + margin > M) and M < 10**6:
            nxt = math.ceil(1.5 * M) if k is None else math.ceil(1.3 * k) + margin
            if nxt > max_control_horizon or (work_budget is not None and spent > work_budget):
                return SparseSeek(None, np.zeros((0, lp.nu)), False, "unknown", N, M, lps, spent)
            M, g = nxt, k
            continue
        break
    if k is None or R is None:
        return SparseSeek(None, np.zeros((0, lp.nu)), False, ev, N, M, lps, spent)
    return SparseSeek(k, R * T, ev in ("proof", "bottom"), ev, N, M, lps, spent)


def _guess(
    prev: list[tuple[int, float]], tau: float, known: tuple[int, float] | None, T: float, top: int
) -> int:
    """First ``k*`` to try for ``|tau|``: ``k ~ a + b sqrt(tau)`` through the last two
    solved lengths of the block, ``k ~ sqrt(tau)`` through one (or ``known``), else ``top``."""
    if len(prev) >= 2:
        (k1, t1), (k2, t2) = prev[-2], prev[-1]
        s1, s2 = math.sqrt(t1), math.sqrt(t2)
        if s1 != s2:
            return max(0, math.ceil(k2 + (k1 - k2) * (math.sqrt(tau) - s2) / (s1 - s2)))
    if prev:
        k1, t1 = prev[-1]
        return math.ceil(k1 * math.sqrt(tau / max(t1, 1e-300)))
    if known is not None and known[1] != 0:
        return math.ceil(known[0] * math.sqrt(tau * T / abs(known[1])))
    return top


@dataclass(frozen=True)
class SparseRow:
    """One length of a sparse table block (see :func:`sparse_lengths`)."""

    length: float
    k_star: int | None
    r: Array
    evidence: str
    horizon: int
    control_horizon: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`).

        ``k_star`` ``null`` when nothing settles.
        """
        return dataclass_to_dict(self, convert={"k_star": settle_json})


_BLOCK_RATIO = 2.0  # lengths of one sparse block span at most this factor


def sparse_lengths(
    loop: ClosedLoop,
    lengths: Any,
    settle_band: float,
    *,
    u_max: Any = None,
    du_max: Any = None,
    control_horizon: int | None = None,
    tail: int | None = None,
    margin: int = 20,
    seed: tuple[int, float] | None = None,
) -> tuple[list[SparseRow], dict[str, int]]:
    """Minimum ``k*`` of many lengths on sparse reach LPs, in blocks of similar length.

    Lengths are grouped by ``|t|`` into blocks spanning at most a factor 2;
    each block is one :class:`SparseReachLP` in units of its longest length,
    scanned from its longest length down (warm dual simplex).  Horizon policy
    (``control_horizon`` not given): the block's ``M`` covers ``ceil(1.3
    k*_max) + margin`` of its longest length (first guessed from ``seed`` =
    a known ``(k*, length)`` by ``k* ~ sqrt(length)``, rebuilt once when the
    guess was short); ``N = M + tail`` (``tail`` given) or :func:`sparse_N`.

    Returns the rows (in the order of ``lengths``) and counters (``lps``,
    ``certificates``, ``builds``).

    Examples
    --------
    >>> from servoshape.lti import DiscreteModel
    >>> G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> K = DiscreteModel([[0.0]], [[1.0]], [[-0.4]], [[0.5]], 1.0)  # PD
    >>> rows, info = sparse_lengths(ClosedLoop.from_plant(G, K, references="r1"),
    ...                             [4.0, 9.0, -9.0], 0.05, u_max=1.0, control_horizon=30)
    >>> [(r.k_star, r.evidence) for r in rows]
    [(4, 'proof'), (6, 'proof'), (6, 'proof')]
    """
    from .precheck import check_reach, check_seek_budget, check_settle_band, horizon_cap

    L = np.asarray(lengths, dtype=float).reshape(-1)
    check_settle_band(settle_band)
    cap = (
        horizon_cap(loop, sparse=True, horizon=tail)
        if control_horizon is None
        else int(control_horizon) + (int(tail) if tail is not None else 4 * int(control_horizon))
    )
    check_reach(loop, L, settle_band, u_max, cap)
    if control_horizon is None:  # automatic horizons: the work grows with the settle time
        check_seek_budget(loop, L, settle_band, u_max, what="seek table")
    info = {"lps": 0, "certificates": 0, "builds": 0}
    out: list[SparseRow | None] = [None] * L.size
    order = np.argsort(np.abs(L), kind="stable")
    blocks: list[list[int]] = []
    for i in order:
        if blocks and abs(L[i]) <= _BLOCK_RATIO * max(abs(L[blocks[-1][0]]), 1e-300):
            blocks[-1].append(int(i))
        else:
            blocks.append([int(i)])
    known = seed
    for blk in blocks:
        T = float(np.max(np.abs(L[blk])))
        if T == 0:
            T = 1.0
        if control_horizon is not None:
            M = int(control_horizon)
        elif known is not None and known[1] != 0:
            kg = known[0] * math.sqrt(T / abs(known[1]))
            M = math.ceil(1.3 * kg * 1.05) + margin
        else:
            M = 100
        for _attempt in range(40):
            N = M + int(tail) if tail is not None else sparse_N(loop, M)
            lp = SparseReachLP(loop, N, M, T, settle_band, u_max=u_max, du_max=du_max)
            info["builds"] += 1
            scan = SparseScan(lp)
            res: dict[int, tuple[int | None, Array | None, str]] = {}
            prev: list[tuple[int, float]] = []  # (k*, |tau|) solved in this block
            for i in sorted(blk, key=lambda j: -abs(L[j])):
                tau = float(L[i]) / T
                g = _guess(prev, abs(tau), known, T, min(M, N - 1))
                k, R, ev = scan.kstar(tau, g)
                res[i] = (k, R, ev)
                if k is not None and k > 0:
                    prev.append((k, abs(tau)))
                if not prev and k is None:
                    break  # the longest does not fit: grow first
            info["lps"] += lp.n_solves
            info["certificates"] += lp.n_certs
            top = res[max(blk, key=lambda j: abs(L[j]))]
            if control_horizon is not None:
                break
            if top[0] is None:
                M = math.ceil(1.5 * M)  # the longest seek does not fit this horizon
                continue
            need = math.ceil(1.3 * top[0]) + margin
            if need <= M:
                break
            M = need  # k* only drops as M grows: this covers it
        for i in blk:
            k, R, ev = res.get(i, (None, None, "unknown"))
            r = np.zeros((0, lp.nu)) if R is None else R * T
            out[i] = SparseRow(float(L[i]), k, r, ev, N, M)
            if k is not None and k > 0 and (known is None or abs(L[i]) >= abs(known[1])):
                known = (k, float(L[i]))
    return [o for o in out if o is not None], info


def sparse_at_k(
    loop: ClosedLoop,
    lengths: Any,
    ks: Any,
    settle_band: float,
    *,
    control_horizon: int,
    u_max: Any = None,
    du_max: Any = None,
    tail: int | None = None,
) -> tuple[list[tuple[str, Array]], dict[str, int]]:
    """Does each length settle by its own fixed ``k`` at control horizon ``M``?

    No search over ``k*`` and no proof: lengths are grouped by ``|t|`` into
    blocks spanning at most a factor 2 (as :func:`sparse_lengths`), each block
    is one :class:`SparseReachLP` (``N = M + tail``, or :func:`sparse_N`), and
    one max (or min) of the length per distinct ``k`` of the block (cold
    solves) serves every length that shares it.  A length inside its reach
    takes the reference of the LP point (scaled, or blended with the other
    end), checked by simulation of the closed loop
    (:meth:`SparseReachLP.check`: settled by ``k``, every limit).

    Returns, in the order of ``lengths``, ``(status, r)`` with status
    ``"feasible"`` (``r``: the checked reference, shape ``(M, n_r)``, plant
    units), ``"infeasible"`` (outside the reach at this ``M``: no claim about
    other horizons) or ``"unknown"`` (an LP stopped at its work limit or the
    check failed; ``r`` empty) -- and counters (``lps``, ``builds``).

    Examples
    --------
    >>> from servoshape.lti import DiscreteModel
    >>> G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> K = DiscreteModel([[0.0]], [[1.0]], [[-0.4]], [[0.5]], 1.0)  # PD
    >>> rows, info = sparse_at_k(ClosedLoop.from_plant(G, K, references="r1"),
    ...                          [9.0, 9.0, -4.0], [6, 5, 4], 0.05, u_max=1.0, control_horizon=30)
    >>> [s for s, _r in rows]
    ['feasible', 'infeasible', 'feasible']
    """
    L = np.asarray(lengths, dtype=float).reshape(-1)
    K = np.asarray(ks, dtype=np.int64).reshape(-1)
    if K.shape != L.shape:
        msg = f"ks must hold one k per length; got {K.size} for {L.size} lengths"
        raise ParameterError(msg)
    M = int(control_horizon)
    N = M + int(tail) if tail is not None else sparse_N(loop, M)
    info = {"lps": 0, "builds": 0}
    out: list[tuple[str, Array]] = [("unknown", np.zeros((0, loop.n_u)))] * L.size
    order = np.argsort(np.abs(L), kind="stable")
    blocks: list[list[int]] = []
    for i in order:
        if blocks and abs(L[i]) <= _BLOCK_RATIO * max(abs(L[blocks[-1][0]]), 1e-300):
            blocks[-1].append(int(i))
        else:
            blocks.append([int(i)])
    for blk in blocks:
        T = float(np.max(np.abs(L[blk]))) or 1.0
        lp = SparseReachLP(loop, N, M, T, settle_band, u_max=u_max, du_max=du_max)
        info["builds"] += 1
        scan = SparseScan(lp)
        none = np.zeros((0, lp.nu))
        for i in sorted(blk, key=lambda j: (-int(K[j]), -abs(L[j]))):
            k, tau = int(K[i]), float(L[i]) / T
            if not 0 <= k < N:
                out[i] = ("infeasible", none)
                continue
            sense = 1.0 if tau >= 0 else -1.0
            if (k, sense) not in scan.pts:
                # cold: k is far below M here, where the warm dual simplex from a
                # neighbour's basis stalled (boettcher2012, M = 556, k 29 -> 24: 15.7 s
                # warm, 1.6 s cold).  The max / min of the length, not the feasibility
                # of one length: that took 1.6 s against 1.0 s when it settled but
                # 4.8 s against 0.9 s to prove that it does not (M = 522, k = 53)
                st, t_, z, d = lp.extreme(k, sense, cold=True)
                scan.pts[(k, sense)] = _Pt(st, t_, z, d)
            v = scan.reaches(k, tau)
            p = scan.pts[(k, sense)]
            if v is False:
                out[i] = ("infeasible", none)
            elif v and p.z is not None:
                R, ok = scan._point(k, tau, lp.reference(p.z), p)
                out[i] = ("feasible", R * T) if ok else ("unknown", none)
        info["lps"] += lp.n_solves
    return out, info
