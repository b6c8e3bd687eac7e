"""Minimum-time and minimum-energy seeks: LP (31) + bisection (Table I), QP (32), SDP (39).

:func:`seek` is the one entry point: it builds the prediction (eq. 10-13)
for every model once, stacks the constraint rows (16)-(29) scaled to unit
infinity-norm, finds ``k*_min`` and solves the minimum-energy QP at that
``k*``, then checks the answer by simulating well past the horizon.

The search over ``k*`` (:func:`_search`) steers with fast DAQP claims (the
minimum-norm point of the rows, ~1 ms; a feasible claim is a point checked
against every row) and proves only the neighbour ``k* - 1`` infeasible: a
phase-1 LP whose Farkas certificate is re-derived by NNLS on the binding rows
and checked in numpy, or HiGHS (cold) when that is inconclusive or the
problem is large.  ``solver="highs"`` keeps the old Table I with one
persistent HiGHS LP per step (a cross-check).

Monotonicity that makes the bisection valid: raising ``k*`` turns settle
rows ``y_G(k*)`` back into (looser or free) targeting rows and changes
nothing else, so the feasible set only grows with ``k*``; hence one proof at
``k* - 1`` covers every smaller ``k*``.
"""

from __future__ import annotations

__all__ = ["SeekResult", "seek"]

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import DimensionError, InfeasibleError, ParameterError
from ..lti import DiscreteModel
from .closedloop import ClosedLoop
from .constraints import ConstraintStack, Limit, as_limit
from .prediction import Prediction, prediction
from .solvers import (
    DaqpFeasibility,
    HighsLP,
    QPResult,
    lp_cvxpy,
    qp_cvxpy,
    qp_daqp,
    qp_highs,
    qp_piqp,
    sdp_cvxpy,
)

Array = np.ndarray
SOLVERS = ("auto", "highs", "daqp", "piqp", "clarabel", "cvxpy")
_DEFAULT_M = 60
_MAX_M = 1000
_MAX_N = 4000


@dataclass(frozen=True)
class SeekResult:
    """Outcome of :func:`seek`.

    Attributes
    ----------
    feasible : bool
        A reference meeting every constraint was found (and verified).
    k_star : int or None
        Settle sample ``k*`` used (the minimum when ``k_star=None``).
    r : ndarray, shape (M, n_r)
        Reference ``r(0..M-1)``; ``r_s`` afterwards.
    y, u, du : ndarray, shape (N,)
        ``y_G`` (first plant output), ``u_G`` and ``du_G`` (first plant
        input) of the nominal model, simulated.
    energy : float
        Cost ``y'^T P1 y' + r^T P2 r`` of eq. (32) (mean over the models).
    settle_samples : int or None
        First sample from which ``y_G`` stays in the band, by simulation to
        ``verify_samples`` (nominal model).
    status : str
        ``"optimal"``, ``"feasible"`` (LP point, no QP), ``"infeasible"``,
        ``"unknown"`` or ``"tail_violation"`` (leaves the band after ``N``).
    solver : str
        Back ends used, e.g. ``"highs+daqp"``.
    solve_ms : float
        Wall time of the whole call in ms.
    active : dict
        Constraint group -> number of active rows at the answer.
    diagnosis : str or None
        Why it is infeasible and what would make it feasible.
    blocking : str or None
        The constraint group that blocks (infeasible only).
    suggestion : str or None
        The smallest change found that makes it feasible.
    horizon, control_horizon : int
        ``N`` and ``M`` used.
    k_star_minimal : bool or None
        For minimum time: ``k*`` feasible and ``k* - 1`` proven infeasible.
    trace : tuple
        ``(k*, state)`` of every feasibility solve, in order: ``"feasible"``
        (checked point), ``"infeasible"`` (proven: certificate or HiGHS),
        ``"rejected"`` (DAQP's fast claim, not a proof), ``"unknown"``.
    model_y, model_u, model_du : ndarray, shape (n_models, N)
        Per-model outputs (robust designs; one row otherwise).
    model_settle : tuple of int or None
        Per-model settle samples.
    worst_settle_samples : int or None
        Maximum over the models.
    verify_samples : int
        Length of the verification simulation.
    """

    feasible: bool
    k_star: int | None
    r: Array
    y: Array
    u: Array
    du: Array
    energy: float
    settle_samples: int | None
    status: str
    solver: str
    solve_ms: float
    active: dict[str, int] = field(default_factory=dict)
    diagnosis: str | None = None
    blocking: str | None = None
    suggestion: str | None = None
    horizon: int = 0
    control_horizon: int = 0
    k_star_minimal: bool | None = None
    trace: tuple[tuple[int, str], ...] = ()
    model_y: Array = field(default_factory=lambda: np.zeros((0, 0)))
    model_u: Array = field(default_factory=lambda: np.zeros((0, 0)))
    model_du: Array = field(default_factory=lambda: np.zeros((0, 0)))
    model_settle: tuple[int | None, ...] = ()
    worst_settle_samples: int | None = None
    verify_samples: int = 0

    def to_dict(self) -> dict[str, Any]:
        """The CLI's JSON keys (plus diagnostics)."""
        d: dict[str, Any] = {
            "feasible": self.feasible,
            "k_star": self.k_star,
            "r": self.r.tolist(),
            "y": self.y.tolist(),
            "u": self.u.tolist(),
            "du": self.du.tolist(),
            "settle_samples": self.settle_samples,
            "energy": self.energy if math.isfinite(self.energy) else None,
            "solve_ms": self.solve_ms,
            "solver": self.solver,
            "status": self.status,
            "active": dict(self.active),
            "horizon": self.horizon,
            "control_horizon": self.control_horizon,
            "k_star_minimal": self.k_star_minimal,
        }
        if not self.feasible:
            d["diagnosis"] = self.diagnosis
            d["blocking"] = self.blocking
            d["suggestion"] = self.suggestion
        if len(self.model_settle) > 1:
            d["worst_settle_samples"] = self.worst_settle_samples
            d["model_settle_samples"] = list(self.model_settle)
        return d

    def plot(self) -> Any:  # pragma: no cover - plotting
        """Plot r, y_G and u_G (matplotlib imported here); returns the figure."""
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(3, 1, sharex=True)
        ax[0].step(np.arange(self.r.shape[0]), self.r[:, 0], where="post")
        ax[0].set_ylabel("r")
        ax[1].plot(self.y)
        ax[1].set_ylabel("y_G")
        ax[2].step(np.arange(self.u.size), self.u, where="post")
        ax[2].set_ylabel("u_G")
        ax[2].set_xlabel("sample")
        return fig


# ---------------------------------------------------------------------- the problem


@dataclass
class _Spec:
    target: Array
    eps: Array
    u: Limit | None
    du: Limit | None
    r: Limit | None
    dr: Limit | None
    y_bounds: Limit | None
    outputs: dict[str, tuple[Array, Limit]]
    weights: Array  # (w_y, w_u, w_du, w_r)
    r_final: Array | None
    r_prev: Array
    x0: list[Array | None]


class _Problem:
    """Predictions, rows and solver state for one (N, M) and a list of models."""

    def __init__(self, loops: list[ClosedLoop], spec: _Spec, N: int, M: int) -> None:
        self.loops, self.spec, self.N, self.M = loops, spec, N, M
        nom = loops[0]
        self.n_r, self.ny, self.nu = nom.n_r, nom.n_y, nom.n_u
        self.nv = M * self.n_r
        self.r_s = nom.residual(spec.target) if spec.r_final is None else spec.r_final
        self.models: list[DiscreteModel] = []
        self.preds: list[Prediction] = []
        for i, lp in enumerate(loops):
            aug = _augment(lp, spec.outputs)
            self.models.append(aug)
            if aug is lp.model:  # reuse the loop's cached Markov parameters (pitfall P2)
                pr = prediction(
                    aug,
                    N,
                    M,
                    r_s=self.r_s,
                    x0=spec.x0[i],
                    markov=lp.markov(N),
                    omega=lp.free_response(N),
                )
            else:
                pr = prediction(aug, N, M, r_s=self.r_s, x0=spec.x0[i])
            self.preds.append(pr)
        self.stack = _build_stack(self)
        self._lp: HighsLP | None = None
        self._fast: DaqpFeasibility | None = None
        self.used_highs = False
        self.n_claims = 0
        self._H: tuple[Array, Array, float] | None = None
        self.trace: list[tuple[int, str]] = []

    def retarget(self, t: float, eps: float) -> None:
        """Move a SISO problem with ``x0 = 0`` to target ``t``: q scales with ``t``."""
        if not hasattr(self, "_unit"):
            if self.spec.target[0] != 1.0 or any(x is not None for x in self.spec.x0):
                msg = "retarget needs a problem built for target 1 with x0 = 0"
                raise ParameterError(msg)
            st = self.stack
            self._unit = (
                st.q.copy(),
                st.const_q.copy(),
                [(p.Delta.copy(), p.q.copy(), p.r_s.copy()) for p in self.preds],
            )
        q1, cq1, pu = self._unit
        st = self.stack
        st.q = q1 * t
        st.const_q = cq1 * t
        st.settle_lo[:] = t - eps
        st.settle_hi[:] = t + eps
        if st.const_q.size:
            st.const_settle[0][:] = t - eps
            st.const_settle[1][:] = t + eps
        self.spec.target = np.array([t])
        self.r_s = pu[0][2] * t
        self.preds = [
            Prediction(p.Psi, p.Omega, d * t, q * t, p.N, p.M, rs * t)
            for p, (d, q, rs) in zip(self.preds, pu)
        ]
        self._H = None

    # -- feasibility
    @property
    def lp(self) -> HighsLP:
        if self._lp is None:
            self._lp = HighsLP(self.stack.G)
        return self._lp

    @property
    def fast(self) -> DaqpFeasibility:
        if self._fast is None:
            self._fast = DaqpFeasibility(self.stack.G)
        return self._fast

    def x_bound(self, x_ref: Array | None = None) -> float:
        """``|r|_inf`` range a Farkas certificate must cover (1e6 x the problem's scale)."""
        st = self.stack
        fin = np.concatenate([st.col_lo[np.isfinite(st.col_lo)], st.col_hi[np.isfinite(st.col_hi)]])
        if fin.size == st.col_lo.size + st.col_hi.size:
            return float(np.max(np.abs(fin))) if fin.size else 1.0
        ref = [1.0, float(np.max(np.abs(self.r_s))) if self.r_s.size else 0.0]
        ref.append(float(np.max(np.abs(self.spec.target))))
        if x_ref is not None and x_ref.size:
            ref.append(float(np.max(np.abs(x_ref))))
        return 1e6 * max(ref)

    def feasible(
        self,
        k: int,
        *,
        relax: tuple[str, ...] = (),
        widen: dict[str, float] | None = None,
        solver: str = "auto",
        log: bool = True,
        x_ref: Array | None = None,
    ) -> tuple[str, Array | None]:
        """Proven tri-state feasibility of ``k*``: feasible / infeasible / unknown.

        ``solver="auto"`` (or ``"daqp"``): DAQP's minimum-norm point (checked
        against every row), else the phase-1 LP with a numpy-checked Farkas
        certificate, else the persistent HiGHS LP.  ``"highs"``: HiGHS only;
        ``"cvxpy"``: the LP posed in cvxpy.
        """
        lo, hi, clo, chi, ok = self.stack.bounds(k, relax=relax, widen=widen)
        if not ok:
            state, x = "infeasible", None
        elif solver == "cvxpy":
            state, x = lp_cvxpy(self.stack.G, lo, hi, clo, chi)
        elif solver == "highs":
            state, x = self.lp.solve(lo, hi, clo, chi)
        else:
            state, x = self.fast.claim(lo, hi, clo, chi)
            if state != "feasible":
                state, x = self.fast.prove(lo, hi, clo, chi, self.x_bound(x_ref))
            if state == "unknown":
                self.used_highs = True
                state, x = self.lp.solve(lo, hi, clo, chi, cold=True)
        if log:
            self.trace.append((k, state))
        return state, x

    def prove(self, k: int, x_ref: Array | None = None) -> tuple[str, Array | None]:
        """Proven answer for ``k*`` without a first claim: phase-1 LP + certificate, then HiGHS."""
        lo, hi, clo, chi, ok = self.stack.bounds(k)
        if not ok:
            state, x = "infeasible", None
        else:
            state, x = self.fast.prove(lo, hi, clo, chi, self.x_bound(x_ref), x_ref)
            if state == "unknown":
                self.used_highs = True
                state, x = self.lp.solve(lo, hi, clo, chi, cold=True)
        self.trace.append((k, state))
        return state, x

    @property
    def prove_first(self) -> bool:
        """The proof is cheap (DAQP phase-1): skip the claim at ``k* - 1``."""
        return self.nv <= DaqpFeasibility.MAX_PHASE1

    def claim(self, k: int, x_start: Array | None = None) -> tuple[str, Array | None]:
        """Fast DAQP claim for ``k*`` (a search step): ``"feasible"`` (checked point),
        ``"rejected"`` (DAQP's infeasible exit -- not a proof) or ``"unknown"``;
        ``x_start`` warm-starts DAQP."""
        lo, hi, clo, chi, ok = self.stack.bounds(k)
        state, x = ("infeasible", None) if not ok else self.fast.claim(lo, hi, clo, chi, x_start)
        self.trace.append((k, state))
        self.n_claims += 1
        return state, x

    # -- QP
    def objective(self) -> tuple[Array, Array, float]:
        """Normalised ``H, f`` (0.5 x'Hx + f'x) and the normaliser."""
        if self._H is None:
            w = self.spec.weights
            nv = self.nv
            H = np.zeros((nv, nv))
            f = np.zeros(nv)
            for pred in self.preds:
                for s, (wt, t) in enumerate(self._signal_weights(w)):
                    if wt == 0.0:
                        continue
                    P = pred.Psi[s]
                    H += wt * (P.T @ P)
                    f += wt * (P.T @ (pred.q[s] - t))
            H /= len(self.preds)
            f /= len(self.preds)
            if w[3]:
                H += w[3] * np.eye(nv)
            sigma = float(np.max(np.abs(H))) or 1.0
            self._H = (2.0 * H / sigma, 2.0 * f / sigma, sigma)
        return self._H

    def _signal_weights(self, w: Array) -> list[tuple[float, float]]:
        out = [(float(w[0]), float(self.spec.target[j])) for j in range(self.ny)]
        out += [(float(w[1]), 0.0)] * self.nu + [(float(w[2]), 0.0)] * self.nu
        return out

    def energy(self, x: Array) -> float:
        w = self.spec.weights
        total = 0.0
        for pred in self.preds:
            Y = pred.outputs(x)
            for s, (wt, t) in enumerate(self._signal_weights(w)):
                if wt:
                    total += wt * float(np.sum((Y[s] - t) ** 2))
        return total / len(self.preds) + float(w[3]) * float(x @ x)

    def qp(self, k: int, solver: str, x_start: Array | None = None) -> QPResult:
        H, f, _ = self.objective()
        lo, hi, clo, chi, ok = self.stack.bounds(k)
        if not ok:
            return QPResult(None, "infeasible", solver)
        args = (H, f, self.stack.G, lo, hi, clo, chi)
        if solver in ("auto", "daqp"):
            # the same QP with single-entry rows as variable bounds, free rows dropped
            blo, bhi = self.fast._merged(lo, hi, clo, chi)
            Gr, lor, hir = self.fast._rows(lo, hi)
            res = qp_daqp(H, f, Gr, lor, hir, blo, bhi, x_start=x_start)
            if res.status != "optimal" and solver == "auto":
                res2 = qp_piqp(*args)
                return res2 if res2.status == "optimal" else res
            return res
        if solver == "piqp":
            return qp_piqp(*args)
        if solver == "highs":
            return qp_highs(*args)
        if solver == "clarabel":
            return sdp_cvxpy(*args)
        return qp_cvxpy(*args)

    def active(self, x: Array, k: int) -> dict[str, int]:
        lo, hi, clo, chi, _ = self.stack.bounds(k)
        g = self.stack.G @ x
        tol = 1e-6
        act = (np.abs(g - lo) <= tol) | (np.abs(g - hi) <= tol)
        out: dict[str, int] = {}
        st = self.stack
        for name in st.names:
            if name == "settle":
                sel = st.is_y & (st.k >= k)
            elif name == "targeting":
                sel = st.is_y & (st.k < k)
            else:
                sel = (st.group == st.names.index(name)) & ~st.is_y
            out[name] = int(np.sum(act & sel))
        if np.any(np.isfinite(clo)) or np.any(np.isfinite(chi)):
            scl = np.maximum(1.0, np.abs(np.where(np.isfinite(chi), chi, 1.0)))
            out["r"] = int(np.sum((np.abs(x - clo) <= tol * scl) | (np.abs(x - chi) <= tol * scl)))
        return out

    # -- verification by simulation
    def verify(self, x: Array, k: int) -> tuple[list[dict[str, Array]], list[int], bool, int]:
        """Simulate every model with ``r`` then ``r_s`` well past ``N``."""
        R = x.reshape(self.M, self.n_r)
        L = max(10 * self.N, 2000)
        L = min(L, 40000)
        sims: list[dict[str, Array]] = []
        settles: list[int] = []
        ok = True
        for i, lp in enumerate(self.loops):
            x0 = self.spec.x0[i]
            sim = lp.simulate(R, x0)
            Ytail = _tail(lp, sim["x"][-1], self.r_s, L - self.M)
            Yhead = np.hstack([sim["y"], sim["u"], sim["du"]])
            Y = np.vstack([Yhead, Ytail])
            ny, nu = lp.n_y, lp.n_u
            y, u, du = Y[:, :ny], Y[:, ny : ny + nu], Y[:, ny + nu :]
            dev = np.abs(y - self.spec.target) - self.spec.eps * (1 + 1e-6) - 1e-9
            bad = np.flatnonzero(np.any(dev > 0, axis=1))
            settle = int(bad[-1] + 1) if bad.size else 0
            settles.append(settle)
            if settle > k:
                ok = False
            for lim, sig in ((self.spec.u, u), (self.spec.du, du)):
                if lim is not None:
                    tol = 1e-6 * max(1.0, max(abs(v) for v in lim if math.isfinite(v)))
                    if np.any(sig < lim[0] - tol) or np.any(sig > lim[1] + tol):
                        ok = False
            sims.append({"y": y, "u": u, "du": du})
        return sims, settles, ok, L


def _augment(lp: ClosedLoop, outputs: dict[str, tuple[Array, Limit]]) -> DiscreteModel:
    """The loop model with the extra ``output_bounds`` rows appended (D = 0)."""
    m = lp.model
    if not outputs:
        return m
    rows = []
    for name, (c, _lim) in outputs.items():
        c = np.asarray(c, dtype=float).reshape(-1)
        full = np.zeros(m.n_states)
        if c.size == len(lp.plant_states):
            full[list(lp.plant_states)] = c
        elif c.size == m.n_states:
            full = c
        else:
            msg = (
                f"output_bounds[{name!r}]: c_row must have {len(lp.plant_states)} entries "
                f"(plant states) or {m.n_states} (closed-loop states); got {c.size}"
            )
            raise DimensionError(msg)
        rows.append(full)
    C = np.vstack([m.C, *rows])
    D = np.vstack([m.D, np.zeros((len(rows), m.n_inputs))])
    return DiscreteModel(m.A, m.B, C, D, m.dt)


def _tail(lp: ClosedLoop, xM: Array, r_s: Array, L: int) -> Array:
    """Outputs ``(y_G, u_G, du_G)`` for ``L`` samples from state ``xM`` with ``r = r_s``.

    Uses the augmented autonomous system ``z = (x, r_s)`` in blocks: rows
    ``C_a A_a^j`` for one block by recurrence, then a jump by ``A_a^B``.
    """
    m = lp.model
    n, nr = m.n_states, m.n_inputs
    z = np.concatenate([xM, r_s])
    if L <= 0:
        return np.zeros((0, m.n_outputs))
    eig = lp._cache.get("tail_eig")
    if eig is None:
        eig = _tail_eig(lp)
        lp._cache["tail_eig"] = eig
    if eig is not False:
        lam, CV, Vinv, xeq_map, Dm = eig
        # x(k) = x_eq + V diag(lam^k) V^-1 (x(M) - x_eq), y = C x + D r_s
        xeq = xeq_map @ r_s
        c0 = Vinv @ (xM - xeq)
        P = _powers(lam, L)
        Y = np.real((P * c0[None, :]) @ CV.T) + (m.C @ xeq + Dm @ r_s)[None, :]
        return np.asarray(Y)
    Aa = np.block([[m.A, m.B], [np.zeros((nr, n)), np.eye(nr)]])
    Ca = np.hstack([m.C, m.D])
    Bk = min(L, 500)
    rows = np.empty((Bk, Ca.shape[0], n + nr))
    X = np.eye(n + nr)
    for j in range(Bk):
        rows[j] = Ca @ X
        X = Aa @ X
    jump = X
    out = []
    done = 0
    while done < L:
        out.append(rows @ z)
        z = jump @ z
        done += Bk
    return np.vstack(out)[:L]


def _powers(lam: Array, L: int, block: int = 128) -> Array:
    """``lam ** k`` for ``k < L``, shape (L, n): one block by running products, then blocks."""
    B = min(block, L)
    P = np.empty((L, lam.size), dtype=complex)
    P[0] = 1.0
    if B > 1:
        P[1:B] = np.cumprod(np.broadcast_to(lam.astype(complex), (B - 1, lam.size)), axis=0)
    step = P[B - 1] * lam
    for j in range(B, L, B):
        e = min(j + B, L)
        P[j:e] = P[j - B : e - B] * step
    return P


def _marginal_left_basis(A: Array, tol: float = 1e-7) -> Array | None:
    """Orthonormal basis ``W`` (n, k) of the left invariant subspace of ``|z| >= 1 - tol``.

    ``W' A = Lambda W'``: the modes that never decay (rigid body, integrators).
    """
    import scipy.linalg as sla

    n = A.shape[0]
    if n == 0:
        return None
    lim = (1 - tol) ** 2
    _T, Z, k = sla.schur(A.T, output="real", sort=lambda re, im: re * re + im * im >= lim)
    if k == 0:
        return None
    return np.asarray(Z[:, :k])


def _terminal_rows(
    m: DiscreteModel, W: Array, N: int, M: int, r_s: Array, x0: Array | None
) -> tuple[Array, Array]:
    """Rows of ``W' ((A - I) x(N) + B r_s) = 0``: the non-decaying modes are at rest at ``N``.

    ``x(N) = A^N x0 + sum_{i<M} A^{N-1-i} B r(i) + sum_{j<N-M} A^j B r_s``,
    the products built by the recurrence ``X <- A X``.
    """
    n, nr = m.n_states, m.n_inputs
    AB = np.empty((N, n, nr))
    X = m.B.copy()
    for j in range(N):
        AB[j] = X
        X = m.A @ X
    K = W.T @ (m.A - np.eye(n))
    cols = [K @ AB[N - 1 - i] for i in range(M)]
    G = np.hstack(cols)
    xN = AB[: N - M].sum(axis=0) @ r_s
    if x0 is not None:
        P = np.eye(n)
        for _ in range(N):
            P = m.A @ P
        xN = xN + P @ x0
    q = K @ xN + W.T @ (m.B @ r_s)
    return G, q


def _tail_eig(lp: ClosedLoop) -> Any:
    """Eigen-decomposition for the tail, or False (poles on the unit circle / defective)."""
    m = lp.model
    n = m.n_states
    if n == 0:
        return False
    lam, V = np.linalg.eig(m.A)
    if np.any(np.abs(lam - 1.0) < 1e-9) or np.linalg.cond(V) > 1e8:
        return False
    xeq_map = np.linalg.solve(np.eye(n) - m.A, m.B)
    return lam, m.C @ V, np.linalg.inv(V), xeq_map, m.D


def _build_stack(pb: _Problem) -> ConstraintStack:
    spec, N, M, nv = pb.spec, pb.N, pb.M, pb.nv
    names: list[str] = ["settle"]
    if spec.y_bounds is not None:
        names.append("targeting")
    G_l, q_l, lo_l, hi_l, grp_l, isy_l, k_l = [], [], [], [], [], [], []
    sl_l, sh_l, tl_l, th_l, mod_l, sig_l = [], [], [], [], [], []
    kk = np.arange(N)
    ny, nu = pb.ny, pb.nu

    def add(
        G: Array,
        q: Array,
        lo: float,
        hi: float,
        g: int,
        isy: bool,
        model: int,
        sig: int,
        settle: tuple[float, float] = (0.0, 0.0),
        targ: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        R = G.shape[0]
        G_l.append(G)
        q_l.append(q)
        lo_l.append(np.full(R, lo))
        hi_l.append(np.full(R, hi))
        grp_l.append(np.full(R, g))
        isy_l.append(np.full(R, isy))
        k_l.append(kk[:R] if isy or R == N else np.arange(R))
        sl_l.append(np.full(R, settle[0]))
        sh_l.append(np.full(R, settle[1]))
        tl_l.append(np.full(R, targ[0]))
        th_l.append(np.full(R, targ[1]))
        mod_l.append(np.full(R, model))
        sig_l.append(np.full(R, sig))

    targ = spec.y_bounds if spec.y_bounds is not None else (-np.inf, np.inf)
    for mi, pred in enumerate(pb.preds):
        for j in range(ny):
            t, e = float(spec.target[j]), float(spec.eps[j])
            add(pred.Psi[j], pred.q[j], -np.inf, np.inf, 0, True, mi, j, (t - e, t + e), targ)
        for gname, lim, base in (("u", spec.u, ny), ("du", spec.du, ny + nu)):
            if lim is None:
                continue
            if gname not in names:
                names.append(gname)
            for j in range(nu):
                s = base + j
                add(pred.Psi[s], pred.q[s], lim[0], lim[1], names.index(gname), False, mi, s)
        for oi, (oname, (_c, lim)) in enumerate(spec.outputs.items()):
            gname = f"output:{oname}"
            if gname not in names:
                names.append(gname)
            s = ny + 2 * nu + oi
            add(pred.Psi[s], pred.q[s], lim[0], lim[1], names.index(gname), False, mi, s)
    for mi, (_lp, mdl) in enumerate(zip(pb.loops, pb.models)):
        W = _marginal_left_basis(mdl.A)
        if W is None:
            continue
        if "terminal" not in names:
            names.append("terminal")
        Gt, qt = _terminal_rows(mdl, W, N, M, pb.r_s, spec.x0[mi])
        for row in range(Gt.shape[0]):
            add(
                Gt[row : row + 1],
                qt[row : row + 1],
                0.0,
                0.0,
                names.index("terminal"),
                False,
                mi,
                -2,
            )
    if spec.dr is not None:
        names.append("dr")
        nr = pb.n_r
        E = np.zeros(((M + 1) * nr, nv))
        E[: M * nr] = np.eye(nv) - np.eye(nv, k=-nr)
        E[M * nr :, (M - 1) * nr :] = -np.eye(nr)
        qd = np.concatenate([-spec.r_prev, np.zeros((M - 1) * nr), pb.r_s])
        add(E, qd, spec.dr[0], spec.dr[1], names.index("dr"), False, -1, -1)
    G = np.vstack(G_l)
    q = np.concatenate(q_l)
    scale = np.max(np.abs(G), axis=1) if G.size else np.zeros(0)
    cat = np.concatenate
    lo, hi, grp, isy, krow = cat(lo_l), cat(hi_l), cat(grp_l), cat(isy_l), cat(k_l)
    sl, sh, tl, th, mod, sig = cat(sl_l), cat(sh_l), cat(tl_l), cat(th_l), cat(mod_l), cat(sig_l)
    # constant rows: no dependence on r (relative to the group's largest row)
    ref = np.zeros_like(scale)
    for g in np.unique(grp):
        sel = grp == g
        ref[sel] = np.max(scale[sel]) if np.any(sel) else 0.0
    const = scale <= 1e-13 * np.maximum(ref, 1e-300)
    keep = ~const
    col_lo = np.full(nv, -np.inf)
    col_hi = np.full(nv, np.inf)
    if spec.r is not None:
        names.append("r")
        col_lo[:], col_hi[:] = spec.r
    return ConstraintStack(
        G=G[keep] / scale[keep, None],
        scale=scale[keep],
        q=q[keep],
        lo=lo[keep],
        hi=hi[keep],
        group=grp[keep],
        is_y=isy[keep],
        k=krow[keep],
        settle_lo=sl[keep],
        settle_hi=sh[keep],
        targ_lo=tl[keep],
        targ_hi=th[keep],
        row_model=mod[keep],
        row_sig=sig[keep],
        const_q=q[const],
        const_lo=lo[const],
        const_hi=hi[const],
        const_group=grp[const],
        const_is_y=isy[const],
        const_k=krow[const],
        const_settle=np.vstack([sl[const], sh[const]]),
        const_targ=np.vstack([tl[const], th[const]]),
        const_model=mod[const],
        const_sig=sig[const],
        col_lo=col_lo,
        col_hi=col_hi,
        names=names,
        has_targeting=spec.y_bounds is not None,
    )


# ---------------------------------------------------------------------- search


def _bisect(pb: _Problem, lo: int, hi: int, solver: str) -> tuple[int | None, Array | None, bool]:
    """Table I over ``k*`` in ``(lo, hi]``: ``lo`` is not feasible (or virtual), ``hi`` tested.

    Returns ``(k_min, x, minimal)``; ``minimal`` is True when ``k_min - 1`` was
    proven infeasible (or is below the range).  ``unknown`` answers are never
    taken as infeasible: they move the lower end but clear ``minimal``.
    """
    state, x = pb.feasible(hi, solver=solver)
    if state != "feasible":
        return None, None, False
    best, best_x = hi, x
    lo_proven = lo < 0
    while best - lo > 1:
        mid = (best + lo) // 2
        state, xm = pb.feasible(mid, solver=solver)
        if state == "feasible":
            best, best_x = mid, xm
        else:
            lo = mid
            lo_proven = state == "infeasible"
    return best, best_x, lo_proven


def _search(
    pb: _Problem,
    lo: int,
    hi: int,
    solver: str,
    hint: int | None = None,
    *,
    grow: bool = False,
    lo_guess: int | None = None,
) -> tuple[int | None, Array | None, bool]:
    """Minimum ``k*`` in ``(lo, hi]``: fast DAQP claims, then a proof at ``k* - 1``.

    Without ``hint`` the top ``hi`` is claimed first, then Table I bisects
    ``(lo_guess or lo, hi]``; with ``hint`` the search gallops from it (down
    while feasible, up while not, the step doubling) and bisects the bracket.
    Every step is a DAQP claim (:meth:`_Problem.claim`, ~1 ms); only ``k* - 1``
    needs a proof (phase-1 LP + checked Farkas certificate, or HiGHS): by
    monotonicity it covers every smaller ``k*``, so guesses and claims steer the
    search but never decide minimality.  Should the proof find ``k* - 1``
    feasible after all (a wrong claim), the search continues below it.
    ``grow=True``: return ``None`` as soon as ``hi`` is not claimed feasible (the
    caller lengthens the control horizon).  ``"highs"``/``"cvxpy"``: Table I
    with proven LPs (:func:`_bisect`).

    Returns ``(k_min, x, minimal)`` as :func:`_bisect`; ``unknown`` is never
    taken as infeasible (it clears ``minimal``).
    """
    if solver in ("highs", "cvxpy"):
        return _bisect(pb, lo, hi, solver)
    lo0 = lo

    def top() -> tuple[Array | None, bool]:
        state, x = pb.claim(hi)
        if state == "feasible":
            return x, True
        if grow:
            return None, False
        state, x = pb.feasible(hi)  # a proven answer for the top of the range
        return x, state == "feasible"

    gallop = False
    if hint is None or hint >= hi:
        x, ok = top()
        if not ok:
            return None, None, False
        best, best_x = hi, x
        if lo_guess is not None and lo < lo_guess < hi:
            lo = lo_guess
    else:
        h = max(int(hint), lo + 1)
        state, x = pb.claim(h)
        if state == "feasible":
            best, best_x, gallop = h, x, True
        else:
            lo, step, found = h, 1, None
            while found is None and lo + step < hi:
                k = lo + step
                state, x = pb.claim(k)
                if state == "feasible":
                    found = (k, x)
                else:
                    lo, step = k, 2 * step
            if found is None:
                x, ok = top()
                if not ok:
                    return None, None, False
                found = (hi, x)
            best, best_x = found
    while True:
        # gallop down from best (near a hint), then bisect (lo, best)
        step = 1
        while gallop and best - lo > 1:
            k = max(best - step, lo + 1)
            if k == best - 1 and pb.prove_first:  # the neighbour: prove it directly
                state, x = pb.prove(k, best_x)
                if state == "infeasible":
                    return best, best_x, True
                if state != "feasible":
                    return best, best_x, False
                best, best_x, step = k, x, 2 * step
                continue
            state, x = pb.claim(k)
            if state == "feasible":
                best, best_x, step = k, x, 2 * step
            else:
                lo = k
                break
        while best - lo > 1:
            mid = (best + lo) // 2
            if mid == best - 1 and pb.prove_first:
                break  # proven just below
            state, x = pb.claim(mid)
            if state == "feasible":
                best, best_x = mid, x
            else:
                lo = mid
        if best - 1 <= lo0:
            return best, best_x, True
        state, x = pb.prove(best - 1, best_x)
        if state == "infeasible":
            return best, best_x, True
        if state != "feasible":
            return best, best_x, False
        best, best_x, lo = best - 1, x, lo0  # a wrong claim: do not trust the others
        gallop = True


def _default_N(loops: list[ClosedLoop], M: int, k_hi: int) -> int:
    """``k*_max`` plus a settling tail from the slowest decaying closed-loop pole."""
    rho = 0.0
    for lp in loops:
        p = np.abs(lp.poles())
        p = p[p < 1.0 - 1e-9]
        if p.size:
            rho = max(rho, float(np.max(p)))
    tail = M
    if rho > 0:
        tail = max(tail, math.ceil(math.log(1e-2) / math.log(rho)))
    return int(min(max(k_hi, M) + min(tail, 4 * M), _MAX_N))


def _check_solver(solver: str) -> str:
    if solver not in SOLVERS:
        msg = f"solver must be one of {list(SOLVERS)}; got {solver!r}"
        raise ParameterError(msg)
    return solver


def _weights(weights: Any) -> Array:
    if weights is None:
        return np.array([1.0, 1.0, 0.0, 0.0])
    if isinstance(weights, dict):
        allowed = {"y", "u", "du", "r"}
        bad = set(weights) - allowed
        if bad:
            msg = f"weights: unknown keys {sorted(bad)}; use {sorted(allowed)}"
            raise ParameterError(msg)
        w = np.array(
            [float(weights.get(k, d)) for k, d in zip(("y", "u", "du", "r"), (1, 1, 0, 0))]
        )
    else:
        w = np.asarray(weights, dtype=float).reshape(-1)
        if w.size < 1 or w.size > 4:
            msg = f"weights must have 1 to 4 entries (y_G, u_G, du_G, r); got {w.size}"
            raise ParameterError(msg)
        w = np.concatenate([w, np.zeros(4 - w.size)])
    if not np.all(np.isfinite(w)) or np.any(w < 0) or (not np.any(w[:3] > 0) and w[3] == 0):
        msg = f"weights must be finite, >= 0 and not all 0 (P1, P2 >= 0); got {w.tolist()}"
        raise ParameterError(msg)
    return w


def _make_spec(
    loops: list[ClosedLoop],
    target: Any,
    settle_band: Any,
    u_max: Any,
    du_max: Any,
    r_max: Any,
    dr_max: Any,
    y_bounds: Any,
    output_bounds: Any,
    weights: Any,
    x0: Any,
    r_final: Any,
    r_prev: Any,
) -> _Spec:
    nom = loops[0]
    for lp in loops[1:]:
        if (lp.n_r, lp.n_y, lp.n_u) != (nom.n_r, nom.n_y, nom.n_u):
            msg = (
                "models: every loop needs the same references and outputs as the first "
                f"(n_r, n_y, n_u) = {(nom.n_r, nom.n_y, nom.n_u)}; got {(lp.n_r, lp.n_y, lp.n_u)}"
            )
            raise DimensionError(msg)
    t = np.broadcast_to(np.asarray(target, dtype=float), (nom.n_y,)).copy()
    if not np.all(np.isfinite(t)):
        msg = f"target must be finite; got {target!r}"
        raise ParameterError(msg)
    eps = np.broadcast_to(np.asarray(settle_band, dtype=float), (nom.n_y,)).copy()
    if not np.all(np.isfinite(eps)) or np.any(eps <= 0):
        msg = (
            "settle_band must be finite and > 0 (half-width around the target); "
            f"got {settle_band!r}"
        )
        raise ParameterError(msg)
    outs: dict[str, tuple[Array, Limit]] = {}
    for name, val in (output_bounds or {}).items():
        try:
            c, lo, hi = val
        except (TypeError, ValueError) as exc:
            msg = f"output_bounds[{name!r}] must be (c_row, lo, hi); got {val!r}"
            raise ParameterError(msg) from exc
        lim = as_limit(f"output_bounds[{name!r}]", (lo, hi))
        assert lim is not None
        outs[str(name)] = (np.asarray(c, dtype=float), lim)
    if x0 is None:
        x0s: list[Array | None] = [None] * len(loops)
    else:
        x0a = np.asarray(x0, dtype=float)
        x0s = [x0a if x0a.ndim == 1 else x0a[i] for i in range(len(loops))]
    rf = None if r_final is None else np.asarray(r_final, dtype=float).reshape(nom.n_r)
    rp = np.zeros(nom.n_r) if r_prev is None else np.asarray(r_prev, dtype=float).reshape(nom.n_r)
    return _Spec(
        target=t,
        eps=eps,
        u=as_limit("u_max", u_max),
        du=as_limit("du_max", du_max),
        r=as_limit("r_max", r_max),
        dr=as_limit("dr_max", dr_max),
        y_bounds=as_limit("y_bounds", y_bounds),
        outputs=outs,
        weights=_weights(weights),
        r_final=rf,
        r_prev=rp,
        x0=x0s,
    )


def seek(
    loop: ClosedLoop,
    target: Any,
    settle_band: Any,
    *,
    u_max: Any = None,
    du_max: Any = None,
    r_max: Any = None,
    dr_max: Any = None,
    y_bounds: Any = None,
    output_bounds: dict[str, Any] | None = None,
    k_star: int | None = None,
    horizon: int | None = None,
    control_horizon: int | None = None,
    weights: Any = None,
    objective: str = "energy",
    solver: str = "auto",
    x0: Any = None,
    models: Sequence[ClosedLoop] | None = None,
    r_final: Any = None,
    r_prev: Any = None,
    raise_infeasible: bool = False,
) -> SeekResult:
    """Design the reference of a closed-loop seek (Boettcher et al. 2012).

    Minimum time (``k_star=None``): bisection over the settle sample ``k*``
    (Table I) with fast DAQP feasibility claims, then a proof that ``k* - 1``
    is infeasible (the LP (31) as a phase-1 LP with a checked Farkas
    certificate, or HiGHS); ``k*`` is reported minimal only with that proof.
    Then the minimum-energy QP (32) at that ``k*``.  The answer is verified
    by simulating every model well past ``N``.

    Parameters
    ----------
    loop : ClosedLoop
        The closed loop (nominal model).
    target : float or array_like, shape (n_y,)
        Target ``y_t`` of the plant output(s) (e.g. tracks).
    settle_band : float or array_like
        Half-width ``eps`` of the settle band (same unit), ``> 0``.
    u_max, du_max, r_max, dr_max : float or (lo, hi), optional
        Limits on the plant input, its rate per sample, the references and
        their rate per sample (symmetric when a number).
    y_bounds : (lo, hi), optional
        Targeting bounds on ``y_G`` before ``k*`` (default none).
    output_bounds : dict, optional
        ``name -> (c_row, lo, hi)``: bounds on ``c_row @ x_G(k)`` (plant
        states; or all closed-loop states), e.g. a velocity limit.
    k_star : int, optional
        Settle sample; ``None`` = minimum time.
    horizon : int, optional
        Optimisation horizon ``N`` (default ``k*_max`` + a tail from the
        slowest closed-loop pole; extended automatically if the simulated
        answer leaves the band after ``N``).
    control_horizon : int, optional
        Control horizon ``M`` (default 60, or ``k_star + 20``; grown by x1.5
        automatically when no ``k* <= M`` is feasible).
    weights : sequence or dict, optional
        Diagonal weights ``(y_G, u_G, du_G, r)`` of ``P1``/``P2`` (default
        ``(1, 1, 0, 0)``, eq. 40).
    objective : {"energy", "feasible"}
        ``"energy"``: the QP (32); ``"feasible"``: return the LP point.
    solver : {"auto", "highs", "daqp", "piqp", "clarabel", "cvxpy"}
        QP back end (``"clarabel"``: the SDP (39) via cvxpy; ``"cvxpy"``:
        LPs and QP posed in cvxpy, the slow reference; ``"highs"``: HiGHS for
        the LPs and the QP).  ``"auto"``: DAQP, PIQP if DAQP fails.  The
        feasibility search uses the DAQP oracle with a proven ``k* - 1`` for
        every value but ``"highs"`` and ``"cvxpy"`` (their own LPs, Table I).
    x0 : array_like, shape (n,) or (n_models, n), optional
        Initial closed-loop state(s) (default 0).
    models : sequence of ClosedLoop, optional
        Further models for a robust design: one reference, every model
        constrained; the cost is the mean over the models.
    r_final : array_like, shape (n_r,), optional
        Residual reference ``r_s`` (default ``r1 = target``, ``r2 = 0``).
    r_prev : array_like, shape (n_r,), optional
        Reference before ``k = 0`` for the rate rows (default 0).
    raise_infeasible : bool
        Raise :class:`InfeasibleError` instead of returning ``feasible=False``.

    Returns
    -------
    SeekResult

    Raises
    ------
    ParameterError
        For bad limits, horizons or solver names.
    InfeasibleError
        With ``raise_infeasible=True`` when no reference exists.

    Examples
    --------
    >>> G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> res = seek(ClosedLoop.from_plant(G), 10.0, 0.1, u_max=1.0, control_horizon=12,
    ...            horizon=30)
    >>> res.feasible, res.k_star, res.k_star_minimal, res.settle_samples <= res.k_star
    (True, 6, True, True)
    """
    t0 = time.perf_counter()
    if not isinstance(loop, ClosedLoop):
        msg = (
            f"seek expects a ClosedLoop; got {type(loop).__name__}; build one with "
            "ClosedLoop.from_plant(G, C) or ClosedLoop.from_model(model)"
        )
        raise ParameterError(msg)
    solver = _check_solver(solver)
    if objective not in ("energy", "feasible"):
        msg = f"objective must be 'energy' or 'feasible'; got {objective!r}"
        raise ParameterError(msg)
    loops = [loop] + [m for m in (models or []) if m is not loop]
    spec = _make_spec(
        loops,
        target,
        settle_band,
        u_max,
        du_max,
        r_max,
        dr_max,
        y_bounds,
        output_bounds,
        weights,
        x0,
        r_final,
        r_prev,
    )
    if k_star is not None and (int(k_star) != k_star or k_star < 0):
        msg = f"k_star must be an integer >= 0 (samples) or None for minimum time; got {k_star!r}"
        raise ParameterError(msg)
    auto_M = control_horizon is None
    auto_N = horizon is None
    M = (
        int(control_horizon)
        if control_horizon is not None
        else (_DEFAULT_M if k_star is None else max(_DEFAULT_M // 2, int(k_star) + 20))
    )
    if M < 1:
        msg = f"control_horizon must be >= 1 sample; got {control_horizon}"
        raise ParameterError(msg)
    lp_solver = solver if solver in ("cvxpy", "highs") else "daqp"
    hint: int | None = None
    lo_guess: int | None = None
    while True:
        k_hi = M if k_star is None else int(k_star)
        N = int(horizon) if horizon is not None else _default_N(loops, M, k_hi)
        if N < M or (k_star is not None and N <= k_star):
            msg = (
                f"horizon N={N} must be >= control_horizon M={M} and > k_star={k_star}; "
                "pass a longer horizon"
            )
            raise ParameterError(msg)
        pb = _Problem(loops, spec, N, M)
        minimal: bool | None = None
        if k_star is None:
            can_grow = auto_M and M < _MAX_M
            k, x, minimal_b = _search(
                pb, -1, min(M, N - 1), lp_solver, hint, grow=can_grow, lo_guess=lo_guess
            )
            minimal = minimal_b
            if k is None and can_grow:
                # no k* <= M claimed: a longer control horizon (x1.5); the last M
                # is only a guess for the bracket (the final proof decides)
                lo_guess = min(M, N - 1)
                M = min(max(M + 1, (3 * M) // 2), _MAX_M)
                continue
        else:
            k = int(k_star)
            state, x = pb.feasible(k, solver=lp_solver)
            if state != "feasible":
                k = None
        if k is None or x is None:
            return _infeasible(pb, k_star, solver, t0, raise_infeasible)
        used = lp_solver + ("+highs" if pb.used_highs and lp_solver == "daqp" else "")
        status = "feasible"
        if objective == "energy":
            res = pb.qp(k, solver, x)
            used = f"{used}+{res.solver}" if lp_solver != res.solver else used
            if res.status == "optimal" and res.x is not None:
                x = res.x
                status = "optimal"
            else:
                status = "feasible"
                used += f"({res.status}: LP point)"
        sims, settles, ok, L = pb.verify(x, k)
        if not ok and auto_N and N < _MAX_N:
            horizon = min(2 * N, _MAX_N)
            hint = k
            continue
        if not ok:
            status = "tail_violation"
        break
    R = x.reshape(M, pb.n_r)
    nom = sims[0]
    return SeekResult(
        feasible=True,
        k_star=k,
        r=R,
        y=nom["y"][:N, 0].copy(),
        u=nom["u"][:N, 0].copy(),
        du=nom["du"][:N, 0].copy(),
        energy=pb.energy(x),
        settle_samples=settles[0],
        status=status,
        solver=used,
        solve_ms=(time.perf_counter() - t0) * 1e3,
        active=pb.active(x, k),
        diagnosis=None
        if ok
        else (
            f"the simulated output leaves the settle band after the horizon N={N} "
            f"(settles at sample {max(settles)}); pass a longer horizon"
        ),
        horizon=N,
        control_horizon=M,
        k_star_minimal=minimal,
        trace=tuple(pb.trace),
        model_y=np.vstack([s["y"][:N, 0] for s in sims]),
        model_u=np.vstack([s["u"][:N, 0] for s in sims]),
        model_du=np.vstack([s["du"][:N, 0] for s in sims]),
        model_settle=tuple(settles),
        worst_settle_samples=max(settles),
        verify_samples=L,
    )


# ---------------------------------------------------------------------- diagnosis


def _limit_text(name: str, spec: _Spec) -> tuple[str, float] | None:
    lim = {"u": spec.u, "du": spec.du, "r": spec.r, "dr": spec.dr, "targeting": spec.y_bounds}
    if name in lim and lim[name] is not None:
        lo, hi = lim[name]  # type: ignore[misc]
        return {
            "u": "u_max",
            "du": "du_max",
            "r": "r_max",
            "dr": "dr_max",
            "targeting": "y_bounds",
        }[name], float(max(abs(lo), abs(hi)))
    if name == "settle":
        return "settle_band", float(np.max(spec.eps))
    if name.startswith("output:"):
        lo, hi = spec.outputs[name[7:]][1]
        return f"output_bounds[{name[7:]!r}]", float(
            max(abs(v) for v in (lo, hi) if math.isfinite(v))
        )
    return None


def _widen_factor(pb: _Problem, k: int, group: str) -> float | None:
    """Smallest scale factor on ``group``'s limits that makes ``k`` feasible (bisection)."""
    lo, hi = 1.0, 2.0
    while pb.feasible(k, widen={group: hi}, log=False)[0] != "feasible":
        if hi >= 2**30:
            return None
        lo, hi = hi, hi * 2
    for _ in range(30):
        if hi / lo - 1 < 1e-4:
            break
        mid = math.sqrt(lo * hi)
        if pb.feasible(k, widen={group: mid}, log=False)[0] == "feasible":
            hi = mid
        else:
            lo = mid
    return hi


def _diagnose(pb: _Problem, k: int) -> tuple[str, str | None, str | None]:
    """Relax each group alone; the blocking group is the one needing the least widening.

    Every group whose relaxation alone makes ``k`` feasible is a candidate;
    for those with a numeric limit the smallest sufficient scale factor is
    found by bisection, and the group with the smallest factor is reported
    (the limit the user can most easily change), the others listed.
    """
    st = pb.stack
    groups = [g for g in st.names if g != "targeting" or st.has_targeting]
    const_bad = st.blocking_constant_groups(k)
    alone: list[str] = []
    for g in groups:
        state, _ = pb.feasible(k, relax=(g,), log=False)
        if state == "feasible":
            alone.append(g)
    parts = [f"no reference meets every constraint with k*={k}, M={pb.M}, N={pb.N}"]
    if not const_bad and not alone:
        parts.append(
            f"no single constraint group ({', '.join(groups)}) blocks alone; several "
            "limits together are too tight"
        )
        suggestion = "relax several limits or lengthen the seek (k_star / control_horizon)"
        return "; ".join(parts), "+".join(groups), suggestion
    factors: dict[str, tuple[str, float, float]] = {}
    if not const_bad:
        for g in alone:
            info = _limit_text(g, pb.spec)
            if info is None:
                continue
            f = _widen_factor(pb, k, g)
            if f is not None:
                factors[g] = (info[0], info[1], f)
    if const_bad:
        blocking = const_bad[0]
    elif factors:
        blocking = min(factors, key=lambda g: factors[g][2])
    else:
        blocking = alone[0]
    parts.append(
        f"the {blocking!r} constraints block it (relaxing "
        f"{'it' if len(alone) <= 1 else 'any of ' + ', '.join(alone)} alone makes it feasible)"
    )
    if blocking in factors:
        pname, val, f = factors[blocking]
        suggestion = f"widen {pname} by x{f:.4g} (to about {val * f:.6g})"
        others = [f"{factors[g][0]} by x{factors[g][2]:.4g}" for g in factors if g != blocking]
        if others:
            suggestion += f" (or widen {', '.join(others)})"
    else:
        suggestion = f"relax the {blocking} constraints"
    # a longer seek: the smallest feasible k* within this horizon
    if blocking in ("settle", "u", "du", "targeting") or blocking.startswith("output:"):
        for kk in range(k + 1, pb.N):
            if pb.feasible(kk, log=False)[0] == "feasible":
                suggestion += f", or allow k*={kk} samples"
                break
    parts.append(suggestion)
    return "; ".join(parts), blocking, suggestion


def _infeasible(
    pb: _Problem, k_star: int | None, solver: str, t0: float, raise_it: bool
) -> SeekResult:
    k = pb.M if k_star is None else int(k_star)
    k = min(k, pb.N - 1)
    diagnosis, blocking, suggestion = _diagnose(pb, k)
    if k_star is None:
        diagnosis = f"minimum time: no k* <= {k} is feasible; " + diagnosis
    if raise_it:
        raise InfeasibleError(diagnosis, blocking=blocking, suggestion=suggestion)
    empty = np.zeros(0)
    return SeekResult(
        feasible=False,
        k_star=None,
        r=np.zeros((0, pb.n_r)),
        y=empty,
        u=empty,
        du=empty,
        energy=math.nan,
        settle_samples=None,
        status="unknown" if any(s == "unknown" for _, s in pb.trace) else "infeasible",
        solver=solver if solver in ("highs", "cvxpy") else "daqp",
        solve_ms=(time.perf_counter() - t0) * 1e3,
        diagnosis=diagnosis,
        blocking=blocking,
        suggestion=suggestion,
        horizon=pb.N,
        control_horizon=pb.M,
        trace=tuple(pb.trace),
    )


# ---------------------------------------------------------------------- seek tables
