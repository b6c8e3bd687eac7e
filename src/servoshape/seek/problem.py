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

__all__ = ["HorizonBound", "SeekResult", "bound_window", "k_star_bound", "seek", "with_bound"]

import dataclasses
import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .._io import dataclass_to_dict
from ..budget import check_bytes
from ..errors import DimensionError, InfeasibleError, ParameterError, ServoshapeWarning
from ..loops.closed import ClosedLoop
from ..lti import DiscreteModel
from ..metrics import settle_index, worst_settle
from ._progress import Progress
from .constraints import ConstraintStack, Limit, as_limit
from .prediction import Prediction, prediction, prediction_bytes
from .solvers import (
    SOLVER_NAMES,
    DaqpFeasibility,
    HighsLP,
    QPResult,
    SolverName,
    SolverStatus,
    check_solver,
    lp_cvxpy,
    qp_daqp,
    solve_qp,
)
from .solvers.highs import Step

Array = np.ndarray
SOLVERS = SOLVER_NAMES  # kept for importers: the names of seek(solver=...)
_DEFAULT_M = 60
#: Default relative weight of the reference-smoothness term of the QP (see :func:`seek`).
SMOOTHING = 0.1
Objective = Literal["energy", "feasible"]
_MAX_M = 1000
# a proof's LP with more rows per column than this is "tall": the cold simplex first (see
# _Problem._highs), else the interior point first
_TALL_ROWS_PER_COLUMN = 10
# up to this window (samples) the horizon-free bound first tries one dense proof at the
# design's k* - 1 (boettcher2012, 10 tracks: 6 ms, where the sparse scan takes 150 ms)
_DENSE_BOUND_MAX_WINDOW = 600
# and up to this one it searches dense (10 tracks, 125 samples: 25 ms vs the sparse
# scan's 150 ms; 100 tracks, 235 samples: 7.5 s vs 0.5 s)
_DENSE_BOUND_SEARCH_WINDOW = 160
# above this many models the bound is the nominal model's, and the horizons do not grow
_BOUND_MAX_MODELS = 6
_MAX_N = 4000


@dataclass(frozen=True)
class SeekResult:
    """Outcome of :func:`seek`.

    Attributes
    ----------
    feasible : bool
        A reference meeting its whole specification was found: every
        constraint row and the simulation well past ``N`` (status
        ``"optimal"`` or ``"feasible"``).  ``"tail_violation"`` is not feasible.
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
        ``verify_samples`` (nominal model; :func:`~servoshape.metrics.settle_index`);
        ``None`` (JSON ``null``) when it never settles (formerly
        ``verify_samples``).
    status : str
        ``"optimal"``, ``"feasible"`` (LP point, no QP), ``"infeasible"``,
        ``"unknown"`` or ``"tail_violation"`` (the reference meets the rows
        up to ``N`` but the simulated answer leaves the band or a limit
        after it; ``r`` is returned for inspection, ``feasible`` is False).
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
        For minimum time: ``k*`` equals the horizon-independent bound
        ``k_star_bound``, so no horizon settles sooner (``minimal_for_horizon``
        is the weaker claim for this ``(N, M)`` alone).
    trace : tuple
        ``(k*, state)`` of every feasibility solve, in order: ``"feasible"``
        (checked point), ``"infeasible"`` (proven: certificate or HiGHS),
        ``"rejected"`` (DAQP's fast claim, not a proof), ``"unknown"``.
    model_y, model_u, model_du : ndarray, shape (n_models, N)
        Per-model outputs (robust designs; one row otherwise).
    model_settle : tuple of int or None
        Per-model settle samples (``None``: never settles).
    worst_settle_samples : int or None
        Maximum over the models; ``None`` when one of them never settles
        (:func:`~servoshape.metrics.worst_settle`).
    verify_samples : int
        Length of the verification simulation.
    references : tuple of str
        Names of the reference inputs (``r1[i]`` set point, ``r2[i]`` feed-forward).
    smoothing : float
        Relative weight of the reference-smoothness term ``sum |dr|^2`` in
        the QP (0: off; see :func:`seek`).
    smoothing_weights : tuple of float
        The absolute weight per reference channel.
    r_hf : float or None
        High-frequency content of the reference: RMS of ``r - r_s`` above a
        quarter of the sample rate, largest over the channels (reference
        units; see :func:`hf_rms`).
    overshoot : float or None
        Largest excursion of ``y_G`` beyond the target in the direction of the
        move (output units, nominal model; <= 0 when none).
    formulation : str
        ``"dense"`` (this module) or ``"sparse"`` (:func:`~servoshape.seek.sparse_seek`,
        chosen by :meth:`~servoshape.seek.PlantSeek.run` for seeks longer than
        the plant's default horizons reach).
    k_star_bound : int or None
        Minimum time: a lower bound on ``k*`` that holds for **every** horizon
        (:func:`k_star_bound`: no reference settles by ``k_star_bound - 1``
        with any control horizon ``M`` and any ``N >= bound_window``).
        ``None`` for a fixed ``k*`` or an infeasible seek.
    bound_window : int
        Samples ``0 .. bound_window - 1`` the bound's relaxed problem constrains.
    minimal_for_horizon : bool or None
        ``k* - 1`` proven infeasible for this result's ``(N, M)``.
    claim : str
        What ``k*`` is proven to be, in words: ``"minimal over every horizon"``
        when ``k* == k_star_bound`` (then ``k_star_minimal`` is True), else
        ``"minimal for M = ..., N = ... (bound B for any horizon)"``.
    r_final : ndarray, shape (n_r,)
        The residual reference ``r_s`` the design holds from ``k = M`` on
        (``r1 = target``, ``r2 = 0`` unless ``r_final`` was given); empty when
        no design was made.  :meth:`reference` extends ``r`` with it.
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
    references: tuple[str, ...] = ()
    smoothing: float = 0.0
    smoothing_weights: tuple[float, ...] = ()
    r_hf: float | None = None
    overshoot: float | None = None
    formulation: str = "dense"
    r_final: Array = field(default_factory=lambda: np.zeros(0))
    k_star_bound: int | None = None
    bound_window: int = 0
    minimal_for_horizon: bool | None = None
    claim: str = ""

    def reference(self, n: int) -> Array:
        """The designed reference for ``k = 0 .. n-1``: ``r(k)`` for ``k < M``, ``r_s`` after.

        The one definition of the design's reference extension (eq. 10-13):
        what the optimiser assumed after the control horizon, and what
        ``seek --out`` writes to ``seek.csv``.

        Parameters
        ----------
        n : int
            Number of samples (>= 0).

        Returns
        -------
        ndarray, shape (n, n_r)
        """
        n = int(n)
        R = np.asarray(self.r, dtype=float)
        R = R.reshape(R.shape[0], -1) if R.size else np.zeros((0, max(self.r_final.size, 1)))
        if n <= R.shape[0]:
            return R[:n].copy()
        if self.r_final.size != R.shape[1]:
            msg = (
                f"reference(n={n}): this result holds no residual reference r_final "
                f"(got {self.r_final.size} values for {R.shape[1]} channel(s)), so the "
                "reference after the control horizon is not defined; use a feasible design"
            )
            raise ParameterError(msg)
        return np.vstack([R, np.tile(self.r_final, (n - R.shape[0], 1))])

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
            "references": list(self.references),
            "smoothing": self.smoothing,
            "smoothing_weights": list(self.smoothing_weights),
            "r_hf": self.r_hf,
            "overshoot": self.overshoot,
            "formulation": self.formulation,
            "r_final": self.r_final.tolist(),
            "k_star_bound": self.k_star_bound,
            "bound_window": self.bound_window,
            "minimal_for_horizon": self.minimal_for_horizon,
            "claim": self.claim,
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
    smoothing: float = SMOOTHING
    hold: bool = False


class _Problem:
    """Predictions, rows and solver state for one (N, M) and a list of models."""

    def __init__(
        self,
        loops: list[ClosedLoop],
        spec: _Spec,
        N: int,
        M: int,
        progress: Progress | None = None,
        relaxed: bool = False,
    ) -> None:
        self.loops, self.spec, self.N, self.M = loops, spec, N, M
        #: the horizon-free relaxation of :func:`k_star_bound` (``N = M``: rows on the
        #: window only, no terminal rows, no step to ``r_s``, ``r_s`` inside the r/dr limits)
        self.relaxed = bool(relaxed)
        if self.relaxed and N != M:
            msg = f"the relaxed seek problem needs N == M (the window); got N={N}, M={M}"
            raise ParameterError(msg)
        nom = loops[0]
        self.n_r, self.ny, self.nu = nom.n_r, nom.n_y, nom.n_u
        self.nv = M * self.n_r
        self.progress = progress if progress is not None else Progress(False)
        n_out = nom.model.n_outputs + len(spec.outputs)
        # Psi + Omega per model, the stacked rows twice (raw and scaled), Markov parameters
        est = len(loops) * (
            prediction_bytes(N, M, nom.n_states, self.n_r, n_out)
            + 2 * 8.0 * n_out * N * self.nv
            + 8.0 * N * nom.n_states * n_out
        )
        check_bytes(
            "horizon",
            est,
            what=(
                f"the seek's prediction matrices and rows (N={N}, M={M}, {n_out} outputs, "
                f"{len(loops)} model(s))"
            ),
            fix="shorten horizon / control_horizon",
        )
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
                state, x = self._highs(lo, hi, clo, chi)
        if log:
            self.trace.append((k, state))
        self.progress.tick(f"k*={k}: {state} (M={self.M}, N={self.N})")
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
                state, x = self._highs(lo, hi, clo, chi)
        self.trace.append((k, state))
        self.progress.tick(f"proving k*={k}: {state} (M={self.M}, N={self.N})")
        return state, x

    def _highs(self, lo: Array, hi: Array, clo: Array, chi: Array) -> tuple[str, Array | None]:
        """HiGHS's answer where DAQP's phase 1 had none: interior point first, then simplex.

        The condensed rows are dense.  On a squat LP a cold simplex can stall on
        degenerate vertices or end in a solve error (the example drive's 3-variant
        bound LP, 780 x 262: 3.3 s, no answer) where the interior point (then
        crossover, the point checked) decides in ~20 iterations; on a tall one
        (many rows per column) each interior-point iteration costs rows x columns^2
        and the cold dual simplex is faster (zhou2005's 2e4-track seek, 11340 x
        454: 6.5 s interior point, the whole comparison 72 s -> 44 s simplex first).
        """
        G = self.stack.G
        tall = G.shape[0] > _TALL_ROWS_PER_COLUMN * max(G.shape[1], 1)
        ladder: tuple[Step, ...] = ("cold", "ipm") if tall else ("ipm", "cold")
        res = self.lp.solve(lo, hi, clo, chi, ladder=ladder)
        return res.state, res.x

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
        self.progress.tick(f"k*={k}: {state} (M={self.M}, N={self.N})")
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
            lam = self.smoothing_weights(H)
            if np.any(lam > 0):
                # sum_j lam_j |E_j r + q_j|^2: the rate rows of eq. (26)-(28) incl. r_s
                E, qd = self.rate_rows()
                wr = np.tile(lam, self.M + 1)
                H += E.T @ (wr[:, None] * E)
                f += E.T @ (wr * qd)
            sigma = float(np.max(np.abs(H))) or 1.0
            self._H = (2.0 * H / sigma, 2.0 * f / sigma, sigma)
        return self._H

    def smoothing_weights(self, H: Array | None = None) -> Array:
        """Absolute weight per reference channel of ``sum |dr|^2`` in the QP.

        ``spec.smoothing`` times the mean diagonal of the paper's cost Hessian
        (scale free; one weight for every channel: a per-channel scale would
        make a channel the cost hardly sees, e.g. ``r1`` near Nyquist behind
        a controller zero at ``z = -1``, the cheapest to chatter).
        """
        rho = float(self.spec.smoothing)
        if rho <= 0:
            return np.zeros(self.n_r)
        if H is None:
            if "_lam" in self.__dict__:
                return np.asarray(self.__dict__["_lam"])
            return np.zeros(self.n_r)
        mean = float(np.mean(np.diag(H)))
        lam = np.full(self.n_r, rho * (mean if mean > 0 else 1.0))
        self.__dict__["_lam"] = lam
        return np.asarray(lam)

    def rate_rows(self) -> tuple[Array, Array]:
        """``E, q``: ``E r + q`` are the steps from ``r_prev`` through ``r`` to ``r_s``."""
        nr, M, nv = self.n_r, self.M, self.nv
        E = np.zeros(((M + 1) * nr, nv))
        E[: M * nr] = np.eye(nv) - np.eye(nv, k=-nr)
        E[M * nr :, (M - 1) * nr :] = -np.eye(nr)
        qd = np.concatenate([-self.spec.r_prev, np.zeros((M - 1) * nr), self.r_s])
        return E, qd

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

    def qp(self, k: int, solver: SolverName, x_start: Array | None = None) -> QPResult:
        """The minimum-energy QP (32) at ``k*``; ``"auto"``: DAQP, then PIQP if DAQP fails."""
        H, f, _ = self.objective()
        lo, hi, clo, chi, ok = self.stack.bounds(k)
        if not ok:
            return QPResult(None, SolverStatus.INFEASIBLE, solver, "constant rows violated")
        if solver in ("auto", "daqp"):
            # the same QP with single-entry rows as variable bounds, free rows dropped
            blo, bhi = self.fast._merged(lo, hi, clo, chi)
            Gr, lor, hir = self.fast._rows(lo, hi)
            res = qp_daqp(H, f, Gr, lor, hir, blo, bhi, x_start=x_start)
            if not res.optimal and solver == "auto":
                res2 = solve_qp("piqp", H, f, self.stack.G, lo, hi, clo, chi)
                return res2 if res2.optimal else res
            return res
        return solve_qp(solver, H, f, self.stack.G, lo, hi, clo, chi)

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
    def verify(
        self, x: Array, k: int
    ) -> tuple[list[dict[str, Array]], list[int | None], bool, int]:
        """Simulate every model with ``r`` then ``r_s`` well past ``N``."""
        R = x.reshape(self.M, self.n_r)
        L = max(10 * self.N, 2000)
        L = min(L, 40000)
        sims: list[dict[str, Array]] = []
        settles: list[int | None] = []
        ok = True
        for i, lp in enumerate(self.loops):
            x0 = self.spec.x0[i]
            sim = lp.simulate(R, x0)
            Ytail = _tail(lp, sim["x"][-1], self.r_s, L - self.M)
            Yhead = np.hstack([sim["y"], sim["u"], sim["du"]])
            Y = np.vstack([Yhead, Ytail])
            ny, nu = lp.n_y, lp.n_u
            y, u, du = Y[:, :ny], Y[:, ny : ny + nu], Y[:, ny + nu :]
            # the one settle rule (metrics.in_band): what every front end reports
            settle = settle_index(y, self.spec.target, self.spec.eps)  # None: never
            settles.append(settle)
            if settle is None or settle > k:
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
    ``C_a A_a^j`` for one block (cached on the loop, :func:`_tail_rows`), then a
    jump by ``A_a^B``.
    """
    m = lp.model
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
    Bk = min(L, 500)
    key = f"tail_rows:{Bk}"
    cached = lp._cache.get(key)
    if cached is None:  # the loop's own rows: every verification of this loop reuses them
        cached = _tail_rows(m, Bk)
        lp._cache[key] = cached
    rows, jump = cached
    out = []
    done = 0
    while done < L:
        out.append(rows @ z)
        z = jump @ z
        done += Bk
    return np.vstack(out)[:L]


def _tail_rows(m: DiscreteModel, Bk: int) -> tuple[Array, Array]:
    """Rows ``C_a A_a^j`` (``j < Bk``) of the system ``z = (x, r_s)`` and the jump ``A_a^Bk``.

    Built by doubling (``rows[j + h] = rows[j] A_a^h``): ``log2(Bk)`` products
    instead of ``Bk`` small ones (500 Python steps cost ~2 ms per verification).
    """
    n, nr = m.n_states, m.n_inputs
    Aa = np.block([[m.A, m.B], [np.zeros((nr, n)), np.eye(nr)]])
    Ca = np.hstack([m.C, m.D])
    rows = np.empty((Bk, Ca.shape[0], n + nr))
    rows[0] = Ca
    P = Aa  # A_a^h, h = the rows filled so far
    h = 1
    while h < Bk:
        e = min(2 * h, Bk)
        rows[h:e] = rows[: e - h] @ P
        P = P @ P
        h *= 2
    jump = np.linalg.matrix_power(Aa, Bk)
    return rows, jump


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


def _loop_marginal_basis(lp: ClosedLoop, m: DiscreteModel) -> Array | None:
    """:func:`_marginal_left_basis` of ``m.A``, cached on the loop when ``m`` is its model."""
    if m is not lp.model:
        return _marginal_left_basis(m.A)
    if "marginal_left" not in lp._cache:  # a Schur form per problem cost 0.3 ms
        lp._cache["marginal_left"] = _marginal_left_basis(m.A)
    W = lp._cache["marginal_left"]
    return None if W is None else np.asarray(W)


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
        W = None if pb.relaxed else _loop_marginal_basis(_lp, mdl)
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
        E, qd = pb.rate_rows()
        dlo, dhi = spec.dr
        if pb.relaxed:  # no step to r_s at the window's end; a held r_s makes zero steps
            E, qd = E[: M * pb.n_r], qd[: M * pb.n_r]
            dlo, dhi = min(dlo, 0.0), max(dhi, 0.0)
        add(E, qd, dlo, dhi, names.index("dr"), False, -1, -1)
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
        if pb.relaxed:  # a design holds r_s (unconstrained) from its own M on
            rs = np.tile(np.asarray(pb.r_s, dtype=float).reshape(-1), M)
            col_lo[:] = np.minimum(col_lo, rs)
            col_hi[:] = np.maximum(col_hi, rs)
    col_k: Array | None = None
    col_hold: Array | None = None
    if spec.hold:
        names.append("hold")
        col_k = np.repeat(np.arange(M), pb.n_r)
        col_hold = np.tile(np.asarray(pb.r_s, dtype=float), M)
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
        col_k=col_k,
        col_hold=col_hold,
    )


# ---------------------------------------------------------------------- search


def _bisect(pb: _Problem, lo: int, hi: int, solver: str) -> tuple[int | None, Array | None, bool]:
    """Table I over ``k*`` in ``(lo, hi]``: ``lo`` is not feasible (or virtual), ``hi`` tested.

    Returns ``(k_min, x, minimal)``; ``minimal`` is True when ``k_min - 1`` was
    proven infeasible (or is below the range).  ``unknown`` answers are never
    taken as infeasible: they move the lower end but clear ``minimal``
    (:func:`~servoshape.seek.search.smallest_feasible`).
    """
    from .search import smallest_feasible

    got = smallest_feasible(lambda k: pb.feasible(k, solver=solver), lo, hi)
    return got.k, got.x, got.proven


def _search(
    pb: _Problem,
    lo: int,
    hi: int,
    solver: str,
    hint: int | None = None,
    *,
    grow: bool = False,
    lo_guess: int | None = None,
    prove: bool = True,
    known: tuple[int, Array] | None = None,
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
    caller lengthens the control horizon).  ``known=(k, x)``: ``k`` in ``(lo, hi]``
    already shown feasible by the checked point ``x`` (a proof's answer): it is
    the top of the search, never claimed again.  ``"highs"``/``"cvxpy"``: Table I
    with proven LPs (:func:`_bisect`).

    Returns ``(k_min, x, minimal)`` as :func:`_bisect`; ``unknown`` is never
    taken as infeasible (it clears ``minimal``).
    """
    if solver in ("highs", "cvxpy"):
        return _bisect(pb, lo, hi, solver)
    lo0 = lo
    top_k = hi if known is None else int(known[0])

    def top() -> tuple[Array | None, bool]:
        if known is not None:
            return known[1], True
        state, x = pb.claim(hi)
        if state == "feasible":
            return x, True
        if grow:
            return None, False
        state, x = pb.feasible(hi)  # a proven answer for the top of the range
        return x, state == "feasible"

    gallop = False
    if hint is None or hint >= top_k:
        x, ok = top()
        if not ok:
            return None, None, False
        best, best_x = top_k, x
        if lo_guess is not None and lo < lo_guess < hi:
            lo = lo_guess
    else:
        h = max(int(hint), lo + 1)
        above = None if known is None else known[1]  # the nearest point above warm-starts
        state, x = pb.claim(h, above)
        if state == "feasible":
            best, best_x, gallop = h, x, True
        else:
            lo, step, found = h, 1, None
            while found is None and lo + step < top_k:
                k = lo + step
                state, x = pb.claim(k, above)
                if state == "feasible":
                    found = (k, x)
                else:
                    lo, step = k, 2 * step
            if found is None:
                x, ok = top()
                if not ok:
                    return None, None, False
                found = (top_k, x)
            best, best_x = found
    while True:
        # gallop down from best (near a hint), then bisect (lo, best)
        step = 1
        while gallop and best - lo > 1:
            k = max(best - step, lo + 1)
            if k == best - 1 and pb.prove_first and prove:  # the neighbour: prove it directly
                state, x = pb.prove(k, best_x)
                if state == "infeasible":
                    return best, best_x, True
                if state != "feasible":
                    return best, best_x, False
                best, best_x, step = k, x, 2 * step
                continue
            state, x = pb.claim(k, best_x)
            if state == "feasible":
                best, best_x, step = k, x, 2 * step
            else:
                lo = k
                break
        while best - lo > 1:
            mid = (best + lo) // 2
            if mid == best - 1 and pb.prove_first and prove:
                break  # proven just below
            state, x = pb.claim(mid, best_x)  # warm: DAQP's active set from the point above
            if state == "feasible":
                best, best_x = mid, x
            else:
                lo = mid
        if best - 1 <= lo0:
            return best, best_x, True
        if not prove:  # the caller takes the claims' k* (not proven minimal)
            return best, best_x, False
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


def _check_solver(solver: str) -> SolverName:
    return check_solver(solver)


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
    smoothing: float = SMOOTHING,
    hold: bool = False,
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
        smoothing=_smoothing(smoothing),
        hold=bool(hold),
    )


def _smoothing(value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        msg = f"smoothing must be a number >= 0 (relative weight, 0 = off); got {value!r}"
        raise ParameterError(msg) from exc
    if not math.isfinite(v) or v < 0:
        msg = f"smoothing must be finite and >= 0 (relative weight, 0 = off); got {value!r}"
        raise ParameterError(msg)
    return v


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
    objective: Objective = "energy",
    solver: SolverName = "auto",
    smoothing: float = SMOOTHING,
    x0: Any = None,
    models: Sequence[ClosedLoop] | None = None,
    r_final: Any = None,
    r_prev: Any = None,
    raise_infeasible: bool = False,
    progress: bool | None = None,
    hold_from_settle: bool = False,
    grow_horizons: bool | None = None,
    max_control_horizon: int | None = None,
    prove_minimal: bool = True,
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
    smoothing : float
        Relative weight of the reference-smoothness term ``sum_k |dr(k)|^2``
        (the steps from ``r_prev`` through ``r`` to ``r_s``) added to the QP
        cost with the weight ``smoothing`` times the mean diagonal of the
        paper's cost Hessian, the same for every channel (default 0.1; 0
        turns it off).  It only enters
        the QP, never the feasibility LPs, so ``k*`` is unchanged; it removes
        reference components the cost does not see (e.g. at Nyquist through
        a controller with a zero at ``z = -1``).  A hard rate limit is
        ``dr_max``.
    solver : SolverName
        One of :data:`~servoshape.seek.solvers.SOLVER_NAMES`: the QP back end
        (``"clarabel"``: the SDP (39) via cvxpy; ``"cvxpy"``:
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
    progress : bool, optional
        Show a progress bar on stderr when the seek runs longer than 2 s
        (default: only when stderr is a terminal; ``False`` never).
    hold_from_settle : bool
        Fix the reference to its final value ``r_s`` from ``k*`` on (constraint
        group ``hold``).  On an open-loop plant this is a feedforward command
        that ends by the settle sample, so the seek is over at ``k*`` (the
        ``compare`` bound); raising ``k*`` frees columns, so the bisection
        stays valid.
    grow_horizons : bool, optional
        Minimum time: after the first design, double ``M`` (``N`` by the
        default policy) until ``k*`` meets the horizon-independent bound
        :func:`k_star_bound` or ``M`` reaches ``max_control_horizon``
        (a deterministic size budget).  Default: True when
        ``control_horizon`` is not given; with True a given
        ``control_horizon`` / ``horizon`` is where the growth starts.
    max_control_horizon : int, optional
        Largest ``M`` the growth tries (default 1000).
    prove_minimal : bool
        ``False``: take the search's DAQP claims for ``k*`` without the proof
        at ``k* - 1`` (``k_star_minimal`` stays unproven unless the
        horizon-free bound meets it) -- for designs on many models (scenario
        drives), whose proof is a large LP the answer does not need.

    Returns
    -------
    SeekResult

    Warns
    -----
    ServoshapeWarning
        When a set-point-only design (every reference an ``r1``) overshoots
        the target by more than the settle band before settling (pass
        ``y_bounds`` to forbid it, or free the feed-forward ``r2``).

    Raises
    ------
    ParameterError
        For bad limits, horizons or solver names.
    BudgetError
        When the prediction matrices of ``(N, M)`` would exceed the memory budget.
    SolverError
        When the chosen back end is not installed (naming the extra).
    InfeasibleError
        With ``raise_infeasible=True`` when no reference exists.

    Examples
    --------
    >>> G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> res = seek(ClosedLoop.from_plant(G), 10.0, 0.1, u_max=1.0, control_horizon=12,
    ...            horizon=30)
    >>> res.feasible, res.k_star, res.k_star_minimal, res.settle_samples <= res.k_star
    (True, 6, True, True)
    >>> res.k_star_bound, res.claim.split(" (")[0]
    (6, 'minimal over every horizon')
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
        smoothing,
        hold_from_settle,
    )
    if k_star is not None and (int(k_star) != k_star or k_star < 0):
        msg = f"k_star must be an integer >= 0 (samples) or None for minimum time; got {k_star!r}"
        raise ParameterError(msg)
    for name, val in (("horizon", horizon), ("control_horizon", control_horizon)):
        if val is not None and (int(val) != val or val < 1):
            msg = f"{name} must be an integer >= 1 (samples) or None for the default; got {val!r}"
            raise ParameterError(msg)
    steady = _steady_state_block(loops, spec)
    if steady is not None:
        return _blocked_result(loops, spec, steady, solver, t0, raise_infeasible)
    grow = control_horizon is None if grow_horizons is None else bool(grow_horizons)
    max_M = _MAX_M if max_control_horizon is None else int(max_control_horizon)
    if max_M < 1:
        msg = f"max_control_horizon must be an integer >= 1 (samples); got {max_control_horizon!r}"
        raise ParameterError(msg)
    bar = Progress(progress, label=f"seek {float(np.max(np.abs(spec.target))):g}")
    try:
        res = _seek(loops, spec, k_star, horizon, control_horizon, objective, solver,
                    raise_infeasible, bar, t0, prove=prove_minimal)  # fmt: skip
        if k_star is not None or not res.feasible or res.k_star is None:
            return res
        bound = _k_bound(
            loops, spec, bound_window(res.k_star), bar, hint=res.k_star, design=res.reference
        )
        M = res.control_horizon
        own = len(loops) <= _BOUND_MAX_MODELS  # the bound is this problem's, not the nominal's
        while grow and own and res.k_star > bound.k and M < max_M:
            # one fixed-k design per doubled M: k = the bound is minimal over every horizon
            # once feasible, and no per-horizon proof is spent on the M in between
            M = min(2 * M, max_M)
            if not _claimed(loops, spec, bound.k, M, bar):
                continue
            nxt = _seek(loops, spec, bound.k, None, M, objective, solver, False, bar, t0,
                        diagnose=False)  # fmt: skip
            if nxt.feasible and nxt.k_star is not None:
                res = dataclasses.replace(nxt, k_star_minimal=None)
        return with_bound(res, bound, t0)
    finally:
        bar.close()


# ---------------------------------------------------------------------- horizon-free bound


@dataclass(frozen=True)
class HorizonBound:
    """A lower bound on the minimum ``k*`` that holds for every horizon.

    Attributes
    ----------
    k : int
        No reference settles by ``k - 1`` (``k*_min >= k`` for any control
        horizon ``M`` and any ``N >= window``); 0 when nothing was proven.
    window : int
        Samples ``0 .. window - 1`` of the relaxed problem.
    formulation : str
        ``"dense"`` or ``"sparse"``: the back end that solved the relaxation,
        with ``", nominal model"`` when it holds the nominal model only (more
        than six models: valid for all, since they include it, but weaker).
    """

    k: int
    window: int
    formulation: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`)."""
        return dataclass_to_dict(self)


def bound_window(k: int) -> int:
    """The window of :func:`k_star_bound` for a design that settles at ``k``.

    ``k`` plus a tail of ``max(100, k / 4)`` samples held in the band: a
    short tail lets the relaxation park the output in the band while the
    loop's slow states still move (boettcher2012, 1 track: bound 4 on 16
    samples, 5 -- the minimum -- on 120); a longer window only tightens
    the bound.

    Examples
    --------
    >>> bound_window(27), bound_window(1126)
    (128, 1409)
    """
    k = max(int(k), 0)
    return k + max(100, math.ceil(k / 4)) + 1


def _claimed(loops: list[ClosedLoop], spec: _Spec, k: int, M: int, bar: Progress) -> bool:
    """A DAQP claim (not a proof) that ``k`` settles with control horizon ``M``.

    The growth's screen: a claim costs a fraction of a proven infeasibility
    on a long horizon (boettcher2012, 100 tracks, M = 404: the proof 59 s).
    """
    N = _default_N(loops, M, k)
    if N <= k:
        return False
    return _Problem(loops, spec, N, M, bar).claim(k)[0] == "feasible"


def _sparse_bound_ok(loops: list[ClosedLoop], spec: _Spec) -> bool:
    from .sparse import sparse_supported

    plain = (
        len(loops) == 1
        and spec.target.size == 1
        and spec.r is None
        and spec.dr is None
        and spec.y_bounds is None
        and not spec.outputs
        and spec.x0[0] is None
        and not spec.hold
        and spec.r_final is None
    )
    return plain and sparse_supported(loops[0], {}) is None


def _k_bound(
    loops: list[ClosedLoop],
    spec: _Spec,
    window: int,
    bar: Progress | None = None,
    hint: int | None = None,
    design: Callable[[int], Array] | None = None,
) -> HorizonBound:
    """:func:`k_star_bound` on a built spec: dense on short windows, else the sparse reach LP.

    ``hint``: a ``k`` known feasible (a design's ``k*``); the dense search
    starts there, so a minimal design costs one proof at ``hint - 1``.
    ``design``: that design's reference (``n -> (n, n_r)``, e.g.
    :meth:`SeekResult.reference`), a point of the relaxation at ``hint`` that
    warm-starts the proof (a start only: the proof checks its own answer).
    """
    W = max(int(window), 1)
    if len(loops) > _BOUND_MAX_MODELS:
        # many models (a scenario design): the nominal model's bound -- a reference that
        # settles every model settles the nominal, so it holds, weaker but at 1/len cost
        b = _k_bound(loops[:1], dataclasses.replace(spec, x0=spec.x0[:1]), W, bar, hint, design)
        return HorizonBound(b.k, b.window, f"{b.formulation}, nominal model")
    pb: _Problem | None = None
    known: tuple[int, Array] | None = None
    if hint is not None and 0 < hint < W <= _DENSE_BOUND_MAX_WINDOW:
        # a minimal design's bound is one dense proof at hint - 1
        pb = _Problem(loops, spec, W, W, bar, relaxed=True)
        x_d = None if design is None else np.asarray(design(W), dtype=float).reshape(-1)
        state, x_h = pb.prove(int(hint) - 1, x_d if x_d is not None and x_d.size == pb.nv else None)
        if state == "infeasible":
            return HorizonBound(int(hint), W, "dense")
        if state == "feasible" and x_h is not None:
            known = (int(hint) - 1, x_h)  # the search below starts from this checked point
    if W > _DENSE_BOUND_SEARCH_WINDOW and _sparse_bound_ok(loops, spec):
        from .sparse import SparseReachLP, SparseScan

        t = float(spec.target[0])
        T = abs(t) if t != 0 else 1.0
        lp = SparseReachLP(loops[0], W, W, T, float(spec.eps[0]), u_max=spec.u, du_max=spec.du)
        k, _R, ev = SparseScan(lp).kstar(t / T, max(W - 1, 0))
        if ev == "infeasible":
            return HorizonBound(W, W, "sparse")
        if k is not None and ev in ("proof", "bottom"):
            return HorizonBound(int(k), W, "sparse")
    if pb is None:
        pb = _Problem(loops, spec, W, W, bar, relaxed=True)
    start = None if hint is None or hint >= W - 1 else int(hint)
    if known is not None:
        # below a feasible hint - 1 the bound is usually far lower (boettcher2012, 10
        # tracks: 10 under k* = 24); the reach of u_max, a necessary condition, is
        # where the search starts (a guess: only the proofs decide)
        start = _reach_guess(loops[0], spec, W)
    _search(pb, -1, W - 1, "daqp", start, known=known)
    proven = [k for k, state in pb.trace if state == "infeasible"]
    return HorizonBound(max(proven) + 1 if proven else 0, W, "dense")


def _reach_guess(loop: ClosedLoop, spec: _Spec, W: int) -> int | None:
    """First ``k < W`` at which the plant can reach the band from rest with ``|u| <= u_max``.

    ``|y(k)| <= u_max sum_{j<k} |h(j)|`` (:func:`~servoshape.seek.precheck.reach_bound`)
    must reach ``|t| - eps`` for ``y(k)`` to be in the band, so no ``k`` below
    this settles: a lower end for the bound's search.  ``None`` without the
    plant (:meth:`ClosedLoop.from_plant` keeps it), ``u_max``, one output or
    ``x0 = 0``.
    """
    from .precheck import _u_bound

    G = loop._cache.get("plant")
    ub = None if spec.u is None else _u_bound(spec.u, loop.n_u)
    if not isinstance(G, DiscreteModel) or ub is None or spec.target.size != 1:
        return None
    if spec.x0[0] is not None or G.n_outputs < 1:
        return None
    H = loop._cache.get(f"plant_markov:{W}")
    if H is None:
        H = G.markov(W + 1)[:, 0, :]  # D, CB, CAB, ... of the first output
        loop._cache[f"plant_markov:{W}"] = H
    reach = np.cumsum(np.abs(H) @ ub)  # reach[k] = max |y(k)|
    need = abs(float(spec.target[0])) - float(spec.eps[0])
    k = int(np.searchsorted(reach, need))
    return k if 0 < k < W else None


def k_star_bound(
    loop: ClosedLoop,
    target: Any,
    settle_band: Any,
    *,
    window: int,
    u_max: Any = None,
    du_max: Any = None,
    r_max: Any = None,
    dr_max: Any = None,
    y_bounds: Any = None,
    output_bounds: dict[str, Any] | None = None,
    models: Sequence[ClosedLoop] | None = None,
    x0: Any = None,
    r_final: Any = None,
    r_prev: Any = None,
    hold_from_settle: bool = False,
) -> HorizonBound:
    """A lower bound on the minimum settle sample ``k*`` that holds for every horizon.

    The relaxed problem keeps every constraint of :func:`seek` on the samples
    ``0 .. window - 1`` only -- targeting before ``k``, the settle band from
    ``k`` to ``window - 1``, the limits on ``u``, ``du``, ``r``, ``dr`` and the
    bounded outputs -- with the references free on the whole window (no
    control horizon, no terminal rows, the residual ``r_s`` admitted by the
    ``r`` / ``dr`` limits since a design holds it unconstrained after its
    ``M``).  Every design of :func:`seek` that settles by ``k``, with any
    control horizon ``M`` and any ``N >= window``, restricted to the window,
    is a point of it; so when the relaxation at ``k`` is infeasible (proven:
    a checked Farkas certificate, HiGHS, or the sparse LP's checked duals),
    no horizon settles by ``k``.  Its feasible set grows with ``k`` (as the
    full problem's), so a bisection finds the bound; a longer window only
    tightens it.

    Parameters
    ----------
    loop, target, settle_band, u_max, du_max, r_max, dr_max, y_bounds, output_bounds, models,
    x0, r_final, r_prev, hold_from_settle
        As :func:`seek`.
    window : int
        Samples constrained (>= 1).

    Returns
    -------
    HorizonBound

    Examples
    --------
    >>> G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> k_star_bound(ClosedLoop.from_plant(G), 10.0, 0.1, u_max=1.0, window=20).k
    6
    """
    if int(window) != window or window < 1:
        msg = f"window must be an integer >= 1 (samples); got {window!r}"
        raise ParameterError(msg)
    loops = [loop] + [m for m in (models or []) if m is not loop]
    spec = _make_spec(
        loops, target, settle_band, u_max, du_max, r_max, dr_max, y_bounds, output_bounds,
        None, x0, r_final, r_prev, SMOOTHING, hold_from_settle,
    )  # fmt: skip
    return _k_bound(loops, spec, int(window))


def with_bound(res: SeekResult, bound: HorizonBound, t0: float | None = None) -> SeekResult:
    """``res`` with the horizon-free bound, ``k_star_minimal`` and the claim set from it."""
    import dataclasses

    k = res.k_star
    if k is None:
        return res
    own = res.k_star_minimal if res.minimal_for_horizon is None else res.minimal_for_horizon
    at = f"M = {res.control_horizon}, N = {res.horizon}"
    if k <= bound.k:
        claim = (
            f"minimal over every horizon (k*-1 = {k - 1} settles on no horizon: "
            f"{bound.formulation} bound on {bound.window} samples; designed at {at})"
        )
    elif own:
        claim = f"minimal for {at} (bound {bound.k} for any horizon)"
    else:
        claim = f"feasible at {at}, not proven minimal there (bound {bound.k} for any horizon)"
    extra: dict[str, Any] = {}
    if t0 is not None:
        extra["solve_ms"] = (time.perf_counter() - t0) * 1e3
    return dataclasses.replace(
        res,
        k_star_bound=int(bound.k),
        bound_window=int(bound.window),
        minimal_for_horizon=own,
        k_star_minimal=bool(res.feasible and k <= bound.k),
        claim=claim,
        **extra,
    )


def _seek(
    loops: list[ClosedLoop],
    spec: _Spec,
    k_star: int | None,
    horizon: int | None,
    control_horizon: int | None,
    objective: Objective,
    solver: SolverName,
    raise_infeasible: bool,
    bar: Progress,
    t0: float,
    floor: int | None = None,
    *,
    diagnose: bool = True,
    prove: bool = True,
) -> SeekResult:
    """One design on one horizon policy; ``floor``: a proven horizon-free bound on ``k*``
    (the search starts there and needs no proof below it); ``diagnose=False``: an
    infeasible answer skips the blocking-constraint search (a probe's, not the user's)."""
    auto_M = control_horizon is None
    auto_N = horizon is None
    M = (
        int(control_horizon)
        if control_horizon is not None
        else (_DEFAULT_M if k_star is None else max(_DEFAULT_M // 2, int(k_star) + 20))
    )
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
        pb = _Problem(loops, spec, N, M, bar)
        minimal: bool | None = None
        if k_star is None:
            can_grow = auto_M and M < _MAX_M
            lo_s = -1 if floor is None else int(floor) - 1
            k, x, minimal_b = _search(
                pb,
                lo_s,
                min(M, N - 1),
                lp_solver,
                hint if hint is not None else floor,
                grow=can_grow,
                lo_guess=lo_guess,
                prove=prove,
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
            return _infeasible(pb, k_star, solver, t0, raise_infeasible, diagnose=diagnose)
        used = lp_solver + ("+highs" if pb.used_highs and lp_solver == "daqp" else "")
        status = "feasible"
        if objective == "energy":
            res = pb.qp(k, solver, x)
            used = f"{used}+{res.solver}" if lp_solver != res.solver else used
            if res.optimal and res.x is not None:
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
    diagnosis = None
    if not ok:
        worst = worst_settle(settles)
        settled = "never settles" if worst is None else f"settles at sample {worst}"
        diagnosis = (
            f"the reference meets every row up to the horizon N={N}, but the simulated answer "
            f"leaves the settle band or a limit after it ({settled} "
            f"of {L} simulated, k*={k}); pass a longer horizon, or check the model's "
            "steady state"
        )
        if raise_infeasible:
            raise InfeasibleError(diagnosis, blocking="tail", suggestion="pass a longer horizon")
    ov = _overshoot(nom["y"], spec, x0=spec.x0[0], loop=loops[0])
    lam = pb.smoothing_weights()
    result = SeekResult(
        feasible=ok,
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
        diagnosis=diagnosis,
        blocking=None if ok else "tail",
        suggestion=None if ok else "pass a longer horizon",
        horizon=N,
        control_horizon=M,
        k_star_minimal=minimal if ok else None,
        trace=tuple(pb.trace),
        model_y=np.vstack([s["y"][:N, 0] for s in sims]),
        model_u=np.vstack([s["u"][:N, 0] for s in sims]),
        model_du=np.vstack([s["du"][:N, 0] for s in sims]),
        model_settle=tuple(settles),
        worst_settle_samples=worst_settle(settles),
        verify_samples=L,
        references=tuple(loops[0].model.inputs),
        smoothing=float(spec.smoothing) if objective == "energy" else 0.0,
        smoothing_weights=tuple(float(v) for v in lam) if objective == "energy" else (),
        r_hf=hf_rms(R, pb.r_s),
        overshoot=ov,
        r_final=np.asarray(pb.r_s, dtype=float).reshape(-1).copy(),
    )
    _warn_overshoot(result, loops[0], spec)
    return result


def hf_rms(r: Array, r_s: Array | None = None) -> float:
    """RMS of the reference's content above a quarter of the sample rate (reference units).

    The deviation ``r(k) - r_s`` over ``k < M`` (zero afterwards, where the
    reference is ``r_s``) is high-passed at ``fs/4`` by FFT on ``2 M``
    samples; the largest per-channel RMS over ``k < M`` is returned.  A seek
    reference rising smoothly to its set point gives a small fraction of the
    move; chatter at Nyquist gives its amplitude.

    Examples
    --------
    >>> hf_rms(np.ones((8, 1)), np.ones(1))
    0.0
    >>> round(hf_rms(np.array([[1.0], [-1.0]] * 8), np.zeros(1)), 2)
    0.99
    """
    R = np.asarray(r, dtype=float)
    R = R.reshape(R.shape[0], -1)
    if R.size == 0:
        return 0.0
    rs = R[-1] if r_s is None else np.asarray(r_s, float).reshape(R.shape[1])
    e = np.vstack([R - rs[None, :], np.zeros_like(R)])
    F = np.fft.rfft(e, axis=0)
    F[np.fft.rfftfreq(e.shape[0]) <= 0.25] = 0.0
    h = np.fft.irfft(F, n=e.shape[0], axis=0)[: R.shape[0]]
    return float(np.max(np.sqrt(np.mean(h**2, axis=0))))


def _overshoot(y: Array, spec: _Spec, *, x0: Array | None, loop: ClosedLoop) -> float | None:
    """Largest excursion of ``y_G`` past the target in the direction of the move."""
    if y.size == 0:
        return None
    y0 = np.zeros(spec.target.size)
    if x0 is not None:
        y0 = loop.model.C[: spec.target.size] @ np.asarray(x0, float)
    move = spec.target - y0
    sgn = np.where(move >= 0, 1.0, -1.0)
    ex = (y[:, : spec.target.size] - spec.target) * sgn
    return float(np.max(ex))


def _warn_overshoot(res: SeekResult, loop: ClosedLoop, spec: _Spec) -> None:
    set_point_only = bool(loop.r1) and len(loop.r1) == loop.n_r
    if not set_point_only or res.overshoot is None or not res.feasible:
        return
    eps = float(np.min(spec.eps))
    if res.overshoot > eps * (1 + 1e-6) and spec.y_bounds is None:
        warnings.warn(
            f"seek found a set-point-only design that overshoots the target by {res.overshoot:.4g} "
            f"(settle band {eps:g}) before settling at k*={res.k_star}; pass y_bounds to "
            "forbid it, or free the feed-forward reference (ClosedLoop.from_plant(..., "
            "references='both'))",
            ServoshapeWarning,
            stacklevel=3,
        )


def _steady_state_block(loops: list[ClosedLoop], spec: _Spec) -> str | None:
    """Why holding ``r_s`` can never settle within the limits, or None (a necessary check).

    For a stable loop the outputs tend to ``DC r_s``; if that is outside the
    settle band or the input limit, no ``k*``, ``M`` or ``N`` helps (the
    search would grow the horizons to their caps first).
    """
    for i, lp in enumerate(loops):
        m = lp.model
        if m.n_states and np.max(np.abs(lp.poles())) >= 1.0 - 1e-9:
            continue  # integrators: the terminal rows handle the steady state
        rs = lp.residual(spec.target) if spec.r_final is None else spec.r_final
        try:
            dc = m.dcgain() if m.n_states else m.D
        except np.linalg.LinAlgError:
            continue
        ss = dc @ rs
        ny, nu = lp.n_y, lp.n_u
        who = f" of model {i}" if len(loops) > 1 else ""
        y_ss, u_ss = ss[:ny], ss[ny : ny + nu]
        off = np.abs(y_ss - spec.target) - spec.eps
        if np.any(off > 1e-9 * np.maximum(1.0, np.abs(spec.target))):
            j = int(np.argmax(off))
            g = dc[j] @ (rs / max(float(np.max(np.abs(rs))), 1e-300))
            return (
                f"the steady state{who} with the residual reference r_s={rs.tolist()} is "
                f"y_G={y_ss[j]:.6g}, outside the settle band {spec.target[j]:g} +- "
                f"{spec.eps[j]:g} (r -> y_G DC gain {g:.6g}, not 1), so no k* settles; "
                "fix the model's DC gain (identify with r -> y DC gain 1) or pass r_final"
            )
        if spec.u is not None:
            lo, hi = spec.u
            tol = 1e-9 * max(1.0, max(abs(v) for v in (lo, hi) if math.isfinite(v)))
            bad = (u_ss < lo - tol) | (u_ss > hi + tol)
            if np.any(bad):
                j = int(np.argmax(bad))
                g = dc[ny + j] @ (rs / max(float(np.max(np.abs(rs))), 1e-300))
                return (
                    f"the steady state{who} with the residual reference r_s={rs.tolist()} "
                    f"needs u_G={u_ss[j]:.6g}, beyond u_max ({lo:g}, {hi:g}) (r -> u_G DC gain "
                    f"{g:.6g}; a loop with integral action has 0), so no k* meets the input "
                    "limit; identify the loop with r -> u DC gain 0, raise u_max or pass r_final"
                )
    return None


def _blocked_result(
    loops: list[ClosedLoop],
    spec: _Spec,
    why: str,
    solver: str,
    t0: float,
    raise_it: bool,
) -> SeekResult:
    blocking = "u" if "u_max" in why else "settle"
    suggestion = why.rsplit("; ", 1)[-1]
    if raise_it:
        raise InfeasibleError(why, blocking=blocking, suggestion=suggestion)
    empty = np.zeros(0)
    return SeekResult(
        feasible=False,
        k_star=None,
        r=np.zeros((0, loops[0].n_r)),
        y=empty,
        u=empty,
        du=empty,
        energy=math.nan,
        settle_samples=None,
        status="infeasible",
        solver="steady-state check",
        solve_ms=(time.perf_counter() - t0) * 1e3,
        diagnosis=why,
        blocking=blocking,
        suggestion=suggestion,
        references=tuple(loops[0].model.inputs),
        smoothing=float(spec.smoothing),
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
        kk = _first_feasible(pb, k, pb.N - 1)
        if kk is not None:
            suggestion += f", or allow k*={kk} samples"
    parts.append(suggestion)
    return "; ".join(parts), blocking, suggestion


def _first_feasible(pb: _Problem, lo: int, hi: int) -> int | None:
    """Smallest feasible ``k*`` in ``(lo, hi]`` by bisection (feasible sets grow with ``k*``)."""
    if hi <= lo or pb.feasible(hi, log=False)[0] != "feasible":
        return None
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if pb.feasible(mid, log=False)[0] == "feasible":
            hi = mid
        else:
            lo = mid
    return hi


def _infeasible(
    pb: _Problem,
    k_star: int | None,
    solver: SolverName,
    t0: float,
    raise_it: bool,
    *,
    diagnose: bool = True,
    prove: bool = True,
) -> SeekResult:
    k = pb.M if k_star is None else int(k_star)
    k = min(k, pb.N - 1)
    if diagnose:
        diagnosis, blocking, suggestion = _diagnose(pb, k)
    else:
        diagnosis, blocking, suggestion = f"no design settles by {k}", None, None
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
        references=tuple(pb.loops[0].model.inputs),
        smoothing=float(pb.spec.smoothing),
    )


# ---------------------------------------------------------------------- seek tables
