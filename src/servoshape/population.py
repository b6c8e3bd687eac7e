"""Drive populations: designs that hold for the next thousand drives, not only the samples.

A drive line is a population.  :class:`PlantFamily` describes one around a
nominal plant (each flexible mode's frequency and damping scattered
independently and uniformly, the gain too); :func:`scenario_seek` designs one
seek reference on ``K`` drawn drives (the scenario approach: the robust
multi-model LP/QP of :func:`servoshape.seek.seek` over the draws), then
verifies it by simulation on ``n_verify`` fresh draws and reports the
fraction that settle by the designed ``k*`` beside the a-posteriori scenario
bound on the violation probability.

Scenario bound (Campi & Garatti, "Wait-and-judge scenario optimization",
Math. Programming 167, 2018, Thm. 1): with ``K`` scenarios and ``s`` support
scenarios, ``P{V > eps(s)} <= beta`` where ``eps(s) = 1 - t(s)`` and ``t(s)``
solves ``beta / (K + 1) * sum_{m=s}^{K} C(m, s) t^(m-s) = C(K, s) t^(K-s)``.
The support count is bounded above by the scenarios with an active settle
row at the design (a support scenario must be active), so the reported
``epsilon`` is conservative.

Verification runs in-process by default, or on dask.distributed (a local
cluster of ``workers`` processes, or a ``scheduler`` address) in chunks; the
CLI (``servoshape population``) and the benchmark use a local cluster.

The designed command ends by ``k*`` by default (``hold``), as
``seek(..., hold_from_settle=True)``.  ``corners`` adds the extreme drives of
the sensitive modes as fixed scenarios.  :func:`population_bound` bounds from
below the ``k*`` *any* command can reach on a fraction of the population
(tuples of drawn drives, one LP each).

Every LP is one :class:`~servoshape.seek.solvers.highs.HighsLP` with a
deterministic work limit (simplex iterations, never wall seconds), so a design
is the same on an idle and on a loaded machine; an LP stopped by the limit is
"unknown (work limit reached)", never infeasible.
"""

from __future__ import annotations

__all__ = [
    "PlantFamily",
    "PopulationBound",
    "PopulationQ",
    "PopulationSeek",
    "discretize_many",
    "population_bound",
    "scenario_epsilon",
    "scenario_q",
    "scenario_seek",
    "settle_samples",
    "simulate_batch",
]

import dataclasses
import functools
import itertools
import logging
import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import optimize, special

from .budget import check_bytes, check_count, check_samples
from .errors import ParameterError, SolverError, check_finite
from .lti import ContinuousModel, c2d, modal_sum
from .metrics import NEVER, settle_indices, worst_settle
from .plants import Plant, resolve_plant

Array = np.ndarray
_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PlantFamily:
    """A population of drives around a nominal plant.

    Parameters
    ----------
    plant : Plant
        The nominal drive (its variant 0); a modal-sum plant, or one with an
        ``extras["scaled_model"]`` hook (``zhou2005``'s product form).
    freq_spread : float
        Each flexible mode's frequency is scaled by ``U(1 - s, 1 + s)``.
    zeta_spread : float
        Each mode's damping is scaled by ``U(1 - s, 1 + s)``.
    gain_spread : float
        The overall gain is scaled by ``U(1 - s, 1 + s)``.

    Examples
    --------
    >>> fam = PlantFamily(resolve_plant("zhou2005"), freq_spread=0.1, zeta_spread=0.3)
    >>> len(fam.draw(3, seed=1))
    3
    """

    plant: Plant
    freq_spread: float = 0.1
    zeta_spread: float = 0.3
    gain_spread: float = 0.0

    def __post_init__(self) -> None:
        for name in ("freq_spread", "zeta_spread", "gain_spread"):
            v = float(check_finite(name, getattr(self, name)))
            if not 0.0 <= v < 1.0:
                msg = f"{name} must be in [0, 1) (a relative scatter); got {v!r}"
                raise ParameterError(msg)

    @property
    def n_modes(self) -> int:
        """Number of flexible modes scattered."""
        return len(self._flex())

    def _flex(self) -> list[int]:
        return [i for i, m in enumerate(self.plant.nominal.modes) if m.freq > 0.0]

    def _builder(self) -> Callable[[Array, Array, float], ContinuousModel]:
        nom = self.plant.nominal
        hook = self.plant.extras.get("scaled_model")
        flex = self._flex()
        if callable(hook):

            def build_hook(fs: Array, zs: Array, g: float) -> ContinuousModel:
                model: ContinuousModel = hook(list(fs), list(zs), g)
                return model

            return build_hook
        if not nom.modes:
            msg = (
                f"plant {self.plant.name!r} has no modal table; a population needs a modal "
                "plant (a plant file with modes) to scatter"
            )
            raise ParameterError(msg)
        probe = modal_sum(nom.gain, nom.modes, delay=nom.delay)
        f = np.array([10.0, 300.0, 3000.0])
        if not np.allclose(_freqresp(probe, f), _freqresp(nom, f), rtol=1e-6):
            msg = (
                f"plant {self.plant.name!r}: its modal table does not reproduce its model; "
                "give the plant an extras['scaled_model'] hook"
            )
            raise ParameterError(msg)

        def build(fs: Array, zs: Array, g: float) -> ContinuousModel:
            modes = list(nom.modes)
            for j, i in enumerate(flex):
                modes[i] = modes[i].scaled(freq=float(fs[j]), zeta=float(zs[j]))
            return modal_sum(nom.gain * g, modes, delay=nom.delay)

        return build

    def draw(self, n: int, *, seed: int | np.random.Generator = 0) -> list[ContinuousModel]:
        """``n`` drawn drives (continuous models), reproducible with ``seed``."""
        n = check_count("n", n, what="drawn drives")
        rng = np.random.default_rng(seed)
        build = self._builder()
        k = self.n_modes
        out = []
        for _ in range(n):
            fs = rng.uniform(1.0 - self.freq_spread, 1.0 + self.freq_spread, k)
            zs = rng.uniform(1.0 - self.zeta_spread, 1.0 + self.zeta_spread, k)
            g = float(rng.uniform(1.0 - self.gain_spread, 1.0 + self.gain_spread))
            out.append(build(fs, zs, g))
        return out

    def corners(self, modes: Sequence[int]) -> list[ContinuousModel]:
        """The extreme drives of ``modes``: every mode's frequency and damping at ``1 +- s``.

        ``modes`` index the flexible modes (0: the first); the other modes and
        the gain stay nominal; ``4 ** len(modes)`` drives (fewer for a zero
        spread).

        Examples
        --------
        >>> fam = PlantFamily(resolve_plant("zhou2005"), freq_spread=0.1, zeta_spread=0.3)
        >>> len(fam.corners([0, 1]))
        16
        """
        k = self.n_modes
        idx = [int(i) for i in modes]
        if any(not 0 <= i < k for i in idx) or len(set(idx)) != len(idx):
            msg = f"corner modes must be distinct flexible-mode indices in [0, {k}); got {idx}"
            raise ParameterError(msg)
        check_count("modes", 4.0 ** len(idx), what="corner drives")
        fv = sorted({1.0 - self.freq_spread, 1.0 + self.freq_spread})
        zv = sorted({1.0 - self.zeta_spread, 1.0 + self.zeta_spread})
        build = self._builder()
        out = []
        for combo in itertools.product(*[list(itertools.product(fv, zv)) for _ in idx]):
            fs, zs = np.ones(k), np.ones(k)
            for i, (f, z) in zip(idx, combo, strict=True):
                fs[i], zs[i] = f, z
            out.append(build(fs, zs, 1.0))
        return out

    def plant_with(self, models: Sequence[ContinuousModel]) -> Plant:
        """The plant with ``models`` as its variants (nominal first)."""
        labels = ("nominal", *(f"draw {i}" for i in range(len(models))))
        return dataclasses.replace(
            self.plant, variants=(self.plant.nominal, *models), variant_labels=labels
        )


def _freqresp(model: ContinuousModel, f: Array) -> Array:
    s = 2j * np.pi * np.asarray(f, dtype=float)
    n = model.A.shape[0]
    out = [
        (model.C @ np.linalg.solve(si * np.eye(n) - model.A, model.B) + model.D)[0, 0]
        * np.exp(-si * model.delay)
        for si in s
    ]
    return np.asarray(out)


def scenario_epsilon(n_scenarios: int, n_support: int, beta: float = 1e-3) -> float:
    """Violation-probability bound of a scenario design (Campi & Garatti 2018, Thm. 1).

    Parameters
    ----------
    n_scenarios : int
        ``K``, the scenarios the design was computed on.
    n_support : int
        ``s``, its support scenarios (``0 <= s <= K``).
    beta : float
        Confidence parameter: the bound holds with probability ``>= 1 - beta``.

    Returns
    -------
    float
        ``eps(s)``: with confidence ``1 - beta`` a fresh drive violates the
        design with probability at most this.

    Examples
    --------
    >>> round(scenario_epsilon(1000, 0, 1e-3), 4)
    0.0091
    >>> scenario_epsilon(100, 100) == 1.0
    True
    """
    K, s = int(n_scenarios), int(n_support)
    if K < 1 or not 0 <= s <= K:
        msg = f"need 1 <= n_scenarios and 0 <= n_support <= n_scenarios; got K={K}, s={s}"
        raise ParameterError(msg)
    if not 0.0 < beta < 1.0:
        msg = f"beta must be in (0, 1); got {beta!r}"
        raise ParameterError(msg)
    if s == K:
        return 1.0
    m = np.arange(s, K + 1)
    log_c = special.gammaln(m + 1) - special.gammaln(s + 1) - special.gammaln(m - s + 1)
    log_ck = float(special.gammaln(K + 1) - special.gammaln(s + 1) - special.gammaln(K - s + 1))

    def g(t: float) -> float:
        # log of lhs minus log of rhs, with the sum taken in log space
        lhs = math.log(beta / (K + 1)) + float(special.logsumexp(log_c + (m - s) * math.log(t)))
        rhs = log_ck + (K - s) * math.log(t)
        return lhs - rhs

    # g > 0 as t -> 0 and g(1) = log(beta / (s + 1)) < 0: one root in (0, 1)
    lo, hi = 1e-300, 1.0
    t = optimize.brentq(g, lo, hi, xtol=1e-15, rtol=1e-12)
    return float(1.0 - t)


@dataclass(frozen=True)
class PopulationSeek:
    """Outcome of :func:`scenario_seek`.

    Attributes
    ----------
    k_star : int
        Designed settle sample: every design scenario settles in the
        tightened band by it.
    nominal_k_star : int
        Minimum time of the nominal drive alone (the bound; same LP, full band).
    ratio : float
        ``k_star / nominal_k_star``.
    n_design, n_verify : int
        Drawn design scenarios (the pool ``K``); fresh drives verified.
    fraction_settled : float
        Fresh drives that settle in the full band by ``k_star``.
    settle_samples : ndarray, shape (n_verify,)
        Settle sample of each fresh drive (first sample from which it stays
        in the band, :func:`servoshape.metrics.settle_indices`;
        :data:`~servoshape.metrics.NEVER`: never within the record, the worst
        value under ``max``; formerly ``-1``, which ``max`` hid).
    n_support : int
        Size of the compression set: the scenarios the LP was finally
        solved on (the design on them is the design on the whole pool).
    epsilon, beta : float
        Scenario bound: with confidence ``1 - beta`` a fresh drive violates
        the tightened band with probability ``<= epsilon``.
    r : ndarray, shape (M,)
        The designed plant input (zero after it).
    design_s, verify_s : float
        Wall times of the design (cutting-plane rounds) and the verification.
    diagnostics : dict
        Seed, spreads, band, rounds, LP sizes.
    """

    k_star: int
    nominal_k_star: int
    ratio: float
    n_design: int
    n_verify: int
    fraction_settled: float
    settle_samples: Array
    n_support: int
    epsilon: float
    beta: float
    r: Array
    design_s: float
    verify_s: float
    diagnostics: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (no per-drive arrays)."""
        return {
            "k_star": self.k_star,
            "nominal_k_star": self.nominal_k_star,
            "ratio_to_nominal": self.ratio,
            "n_design": self.n_design,
            "n_verify": self.n_verify,
            "fraction_settled": self.fraction_settled,
            "worst_settle_samples": worst_settle(self.settle_samples)  # null: one never settles
            if self.settle_samples.size
            else None,
            "n_support": self.n_support,
            "epsilon": self.epsilon,
            "beta": self.beta,
            "design_s": self.design_s,
            "verify_s": self.verify_s,
            **self.diagnostics,
        }


# --------------------------------------------------------------------------- batched engine


def discretize_many(models: Sequence[ContinuousModel], dt: float) -> tuple[Array, Array, Array]:
    """Stacked exact ZOH models ``(A, B, C)`` of shapes (n, s, s), (n, s), (n, s).

    Single-input single-output models with one state count (a family's
    draws); ``D`` must be zero (a sampled plant with a strictly proper model).

    Examples
    --------
    >>> fam = PlantFamily(resolve_plant("zhou2005"))
    >>> A, B, C = discretize_many(fam.draw(2, seed=0), 2e-5)
    >>> A.shape, B.shape
    ((2, 12, 12), (2, 12))
    """
    ds = [c2d(m, dt) for m in models]
    if not ds:
        msg = "discretize_many: models is empty; pass at least one model"
        raise ParameterError(msg)
    n = ds[0].n_states
    for d in ds:
        if d.n_states != n or d.n_inputs != 1 or d.n_outputs != 1 or np.any(d.D != 0.0):
            msg = (
                "discretize_many: every model must be SISO, strictly proper and of one "
                f"state count; got {d.n_outputs}x{d.n_inputs}, {d.n_states} states"
            )
            raise ParameterError(msg)
    return (
        np.stack([d.A for d in ds]),
        np.stack([d.B[:, 0] for d in ds]),
        np.stack([d.C[0] for d in ds]),
    )


def simulate_batch(A: Array, B: Array, C: Array, u: Array) -> Array:
    """Outputs of ``n`` SISO models driven by one input, shape (n, len(u)).

    ``y_i(k) = C_i x_i(k)``, ``x_i(k+1) = A_i x_i(k) + B_i u(k)``, ``x_i(0) = 0``;
    one batched matrix-vector product per sample for all models.

    Examples
    --------
    >>> A = np.array([[[1.0]], [[0.5]]]); B = np.ones((2, 1)); C = np.ones((2, 1))
    >>> simulate_batch(A, B, C, np.ones(3))
    array([[0. , 1. , 2. ],
           [0. , 1. , 1.5]])
    """
    u = np.asarray(u, dtype=float)
    n, s = B.shape
    check_bytes("u", 8.0 * n * u.size, what="batched outputs")
    Y = np.empty((n, u.size))
    x = np.zeros((n, s))
    At = np.ascontiguousarray(np.transpose(A, (0, 2, 1)))
    for k in range(u.size):
        Y[:, k] = np.einsum("ms,ms->m", C, x)
        x = np.matmul(x[:, None, :], At)[:, 0, :] + B * u[k]
    return Y


def settle_samples(Y: Array, target: float, band: float) -> Array:
    """Per row of ``Y``: first sample from which it stays within ``target +- band``.

    The one settle rule (:func:`servoshape.metrics.settle_indices`, edge
    tolerance ``SETTLE_RTOL``).  Deprecated: ``-1`` where the last sample is
    outside (with a ``DeprecationWarning``; ``max`` hides it); call
    :func:`~servoshape.metrics.settle_indices`, which returns
    :data:`~servoshape.metrics.NEVER` there.

    Examples
    --------
    >>> settle_samples(np.array([[0.0, 0.9, 1.0], [0.0, 1.0, 1.0]]), 1.0, 0.2)
    array([1, 1])
    """
    k = settle_indices(Y, target, band, axis=1)
    if np.any(k == NEVER):
        warnings.warn(
            "population.settle_samples: -1 marks a row that never settles, which max() hides; "
            "use servoshape.metrics.settle_indices (NEVER, the worst value) instead; "
            "settle_samples is removed in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
    return np.where(k == NEVER, -1, k)


def _settle_chunk(
    models: list[ContinuousModel], dt: float, u: Array, target: float, band: float
) -> list[int]:
    A, B, C = discretize_many(models, dt)
    return [int(v) for v in settle_indices(simulate_batch(A, B, C, u), target, band)]


# --------------------------------------------------------------------------- scenario LP


class _ScenarioLP:
    """Persistent feasibility LP of an open-loop seek over a growing scenario set.

    Variables: the plant input ``u`` (``M``), and ``p(k) = R u - target`` for
    ``k0 <= k < N`` (``R``: the nominal rigid body, shared by every drive).
    Scenario ``i`` adds rows ``|p(k) + F_i(k) u| <= band`` where ``F_i`` is its
    flexible part (its Markov parameters minus the rigid body's): the drives'
    rows differ in small entries only, so the LP stays well conditioned.
    Rows with ``k < k*`` are freed by bounds, so the bisection over ``k*``
    only changes row bounds (warm starts).  One
    :class:`~servoshape.seek.solvers.highs.HighsLP` (the package's LP layer:
    warm -> cold -> interior point, ``work_limit`` simplex iterations per
    attempt, a stop at the limit is "unknown", never infeasible).
    """

    def __init__(
        self,
        h_rigid: Array,
        M: int,
        N: int,
        k0: int,
        target: float,
        u_max: float,
        v_max: float | None,
        ka: float,
        work_limit: int | None = None,
        hold: bool = False,
    ) -> None:
        from .seek.solvers.highs import HighsLP

        self.M, self.N, self.k0 = M, N, k0
        self.hold, self.u_max = bool(hold), float(u_max)
        self.hr = h_rigid
        nP = N - k0
        rows, lo, hi = [], [], []
        if v_max is not None:
            V = np.tril(np.ones((M, M)), -1)[1:] * ka
            rows.append(np.hstack([V, np.zeros((M - 1, nP))]))
            lo.append(np.full(M - 1, -v_max))
            hi.append(np.full(M - 1, v_max))
        rows.append(np.hstack([np.ones((1, M)), np.zeros((1, nP))]))  # the drive stops
        lo.append(np.zeros(1))
        hi.append(np.zeros(1))
        R = _toeplitz(h_rigid, N, M)[k0:]
        rows.append(np.hstack([R, -np.eye(nP)]))
        lo.append(np.full(nP, target))
        hi.append(np.full(nP, target))
        self.lp = HighsLP(
            np.vstack(rows),
            lo=np.concatenate(lo),
            hi=np.concatenate(hi),
            clo=np.concatenate([np.full(M, -u_max), np.full(nP, -np.inf)]),
            chi=np.concatenate([np.full(M, u_max), np.full(nP, np.inf)]),
            check=False,
            work_limit=work_limit,
        )
        self.base = int(self.lp.n_rows)
        self.n_scen = 0
        self.k: int | None = None
        self.band = 0.0
        self.limit_hit = False

    def add(self, h_markov: Array) -> None:
        nP = self.N - self.k0
        F = _toeplitz(h_markov - self.hr, self.N, self.M)[self.k0 :]
        self.lp.add_rows(np.hstack([F, np.eye(nP)]), np.full(nP, -np.inf), np.full(nP, np.inf))
        self.n_scen += 1
        self.k = None

    def feasible(self, k: int, band: float) -> tuple[str, Array | None]:
        nP = self.N - self.k0
        if self.k != k or self.band != band:
            on = np.arange(self.k0, self.N) >= k
            lo = self.lp.lo.copy()
            hi = self.lp.hi.copy()
            scen = np.tile(on, self.n_scen)
            lo[self.base :] = np.where(scen, -band, -np.inf)
            hi[self.base :] = np.where(scen, band, np.inf)
            self.lp.set_row_bounds(lo, hi)
            if self.hold:  # the command ends by k*: u(j) = 0 for j >= k
                ub = np.where(np.arange(self.M) < k, self.u_max, 0.0)
                self.lp.set_col_bounds(
                    np.concatenate([-ub, np.full(nP, -np.inf)]),
                    np.concatenate([ub, np.full(nP, np.inf)]),
                )
            self.k, self.band = k, band
        res = self.lp.solve()
        _log.debug(
            "scenario LP k=%d band=%g scenarios=%d: %s, %d iterations",
            k,
            band,
            self.n_scen,
            res.status,
            res.iterations,
        )
        self.limit_hit = self.limit_hit or res.limit_reached
        if res.state == "feasible" and res.x is not None:
            return "feasible", res.x[: self.M].copy()
        return res.state, None


def _check_target(target: float, settle_band: float | None) -> None:
    t = float(check_finite("target", target))
    if t == 0.0:
        msg = "target (the seek length) must be nonzero; got 0; pass the distance to seek"
        raise ParameterError(msg)
    if settle_band is not None:
        b = float(check_finite("settle_band", settle_band))
        if not b > 0.0:
            msg = f"settle_band must be > 0 (a band half-width); got {b!r}; pass e.g. 0.1"
            raise ParameterError(msg)


def _markov(A: Array, B: Array, C: Array, N: int) -> Array:
    """Markov parameters ``h_i(k) = C_i A_i^(k-1) B_i`` (``h_i(0) = 0``), shape (n, N)."""
    out = np.zeros((A.shape[0], N))
    x = B.copy()
    for k in range(1, N):
        out[:, k] = np.einsum("ms,ms->m", C, x)
        x = np.einsum("mij,mj->mi", A, x)
    return out


def _rigid_samples(target: float, u_max: float, v_max: float | None, ka: float) -> int:
    """Bang(-coast)-bang time of the rigid body, samples (the horizon's scale)."""
    vm = v_max if v_max is not None else math.inf
    t_acc = min(math.sqrt(abs(target) / (ka * u_max)), vm / (ka * u_max))
    k_rigid = int(2 * t_acc + max(0.0, abs(target) / vm - t_acc)) if vm < math.inf else 0
    return max(k_rigid, int(2 * math.sqrt(abs(target) / (ka * u_max))))


def _toeplitz(h: Array, N: int, M: int) -> Array:
    """``(N, M)`` lower-triangular Toeplitz matrix of one SISO Markov sequence ``h``."""
    from .seek.prediction import toeplitz

    out: Array = toeplitz(np.asarray(h, dtype=float)[:N, None, None], N, M)[0]
    return out


def _min_k(
    lp: _ScenarioLP, lo: int, hi: int, band: float, *, unknown_feasible: bool = False
) -> tuple[int, Array] | None:
    """Smallest ``k`` in ``(lo, hi]`` the LP finds feasible (monotone in ``k``).

    Gallops up from ``lo + 1`` (steps 1, 2, 4, ...: a round of the cutting
    plane moves ``k*`` by a few samples), then bisects the last step
    (:func:`~servoshape.seek.search.smallest_feasible`).  An unresolved solve
    (a work limit reached) counts as not shown feasible (a design must be
    shown feasible), or with ``unknown_feasible`` as feasible (a lower bound
    must be proven; ``x`` is then empty).
    """
    from .seek.search import smallest_feasible

    def test(k: int) -> tuple[str, Array | None]:
        state, x = lp.feasible(k, band)
        return state, (np.zeros(0) if x is None else x)

    got = smallest_feasible(
        test,
        lo,
        hi,
        start="bottom",
        unknown="feasible" if unknown_feasible else "infeasible",
    )
    if got.k is None:
        return None
    return got.k, got.x


def _lp_work(lp_time_limit: float | None, lp_work_limit: int | None) -> int | None:
    """The LP work limit; ``lp_time_limit`` (seconds) is deprecated and ignored."""
    if lp_time_limit is not None:
        warnings.warn(
            "lp_time_limit (seconds) is deprecated and ignored: wall-clock limits made "
            "answers depend on machine load; pass lp_work_limit (simplex iterations per "
            "LP attempt)",
            DeprecationWarning,
            stacklevel=3,
        )
    if lp_work_limit is not None and int(lp_work_limit) < 1:
        msg = f"lp_work_limit must be >= 1 simplex iteration; got {lp_work_limit!r}"
        raise ParameterError(msg)
    return None if lp_work_limit is None else int(lp_work_limit)


def scenario_seek(
    family: PlantFamily | str,
    target: float,
    settle_band: float | None = None,
    *,
    n_design: int = 200,
    n_verify: int = 1000,
    margin: float = 0.3,
    control_horizon: int | None = None,
    tail_rows: int = 250,
    add_per_round: int = 4,
    max_rounds: int = 25,
    seed: int = 0,
    beta: float = 1e-3,
    workers: int = 1,
    scheduler: str | None = None,
    tail: int = 3000,
    lp_time_limit: float | None = None,
    hold: bool = True,
    corners: Sequence[int] | str = (),
    corner_threshold: float = 10.0,
    lp_work_limit: int | None = None,
) -> PopulationSeek:
    """Design one open-loop seek for a drive population; verify it on fresh drives.

    Sampling and discarding by cutting planes: a pool of ``n_design`` drawn
    drives (the scenarios ``K``) is designed for with a persistent HiGHS LP
    over a small working set (the nominal drive, then the worst violators of
    each round); each round finds the minimum ``k*`` at which one input
    (``|u| <= u_max``, rigid-body velocity ``<= v_max``, ``sum u = 0``) keeps
    every working drive in the *tightened* band ``(1 - margin) * band`` from
    ``k*`` on, simulates the whole pool, and adds the worst violators until
    none is left.  The design on the working set is then the design on the
    whole pool (adding constraints it meets changes neither ``k*`` nor the
    point), so the working set is a compression set and Campi & Garatti's
    bound with ``K = n_design`` and ``s`` = its size applies.  Finally the
    input is simulated on ``n_verify`` fresh drives, judged in the full band.

    Parameters
    ----------
    family : PlantFamily or str
        The population (a plant name gives the default spreads).
    target : float
        Seek length (output units).
    settle_band : float, optional
        Band half-width (default: the plant's).
    n_design, n_verify : int
        Pool of design scenarios; fresh drives for the verification.
    margin : float
        Band tightening of the design, in ``[0, 1)``: slack fresh drives keep.
    control_horizon : int, optional
        ``M``, samples of the input (default ``1.5 x`` the nominal ``k*``).
    tail_rows : int
        Settle rows after ``M`` (``N = M + tail_rows``).
    add_per_round, max_rounds : int
        Violators added per round; rounds before giving up.
    seed : int
        Pool draws from ``seed``, fresh ones from ``seed + 1``.
    beta : float
        Confidence parameter of the scenario bound.
    workers : int
        ``> 1``: verify on a local dask cluster with that many processes.
    scheduler : str, optional
        Verify on this dask scheduler instead.
    tail : int
        Samples simulated after ``N`` to judge settling.
    lp_time_limit : float, optional
        Deprecated and ignored (wall seconds); use ``lp_work_limit``.
    lp_work_limit : int, optional
        Simplex iterations per LP attempt (default: the LP layer's, about 10
        per row and column).  A deterministic limit: a design stopped by it
        says "unknown (work limit reached)", never infeasible.
    hold : bool
        The command ends by ``k*`` (``u(k) = 0`` for ``k >= k*``, as
        ``seek(..., hold_from_settle=True)``): the seek is over at ``k*``.
        ``False`` lets the input act after ``k*`` (the free-command bound).
    corners : sequence of int or "auto"
        Flexible modes whose extreme drives (:meth:`PlantFamily.corners`, all
        ``4^p`` frequency/damping corners) join the design as fixed
        constraints beside the random pool.  ``"auto"``: the modes whose
        one-at-a-time corners leave the nominal design's output more than
        ``corner_threshold`` bands off after its ``k*`` (at most 3, worst first).
    corner_threshold : float
        Bands of deviation that make a mode sensitive (``corners="auto"``).

    Examples
    --------
    >>> fam = PlantFamily(resolve_plant("zhou2005"), freq_spread=0.02, zeta_spread=0.05)
    >>> res = scenario_seek(fam, 200.0, 0.1, n_design=6, n_verify=10, margin=0.2,
    ...                     control_horizon=110, tail_rows=120, tail=400)
    >>> bool(res.k_star >= res.nominal_k_star), res.n_support <= 6
    (True, True)
    """
    fam = family if isinstance(family, PlantFamily) else PlantFamily(resolve_plant(family))
    plant = fam.plant
    if plant.controller is not None:
        msg = (
            f"scenario_seek: plant {plant.name!r} has a feedback controller; population "
            "seeks are open-loop only here (use seek(models=...) for closed loops)"
        )
        raise ParameterError(msg)
    n_design = check_count("n_design", n_design, what="design scenarios")
    n_verify = check_count("n_verify", n_verify, what="verification drives")
    for name, v in (("n_design", n_design), ("n_verify", n_verify), ("workers", workers)):
        if int(v) < 1:
            msg = f"{name} must be >= 1; got {v!r}; pass a positive count"
            raise ParameterError(msg)
    _check_target(target, settle_band)
    work = _lp_work(lp_time_limit, lp_work_limit)
    if not 0.0 <= margin < 1.0:
        msg = f"margin must be in [0, 1) (a band tightening); got {margin!r}"
        raise ParameterError(msg)
    sd = plant.seek_defaults
    eps = float(settle_band if settle_band is not None else (sd.settle_band or 0.0))
    if eps <= 0.0:
        msg = "settle_band: the plant has no default settle band; pass settle_band (> 0)"
        raise ParameterError(msg)
    if sd.u_max is None or sd.accel_gain is None:
        msg = (
            f"scenario_seek: plant {plant.name!r} needs seek defaults u_max and accel_gain "
            "(a rigid-body plant)"
        )
        raise ParameterError(msg)
    u_max = float(np.max(np.abs(sd.u_max)))
    v_max = None if sd.v_max is None else float(sd.v_max)
    ka = float(sd.accel_gain)
    dt = float(plant.input_dt)
    target = float(target)
    t0 = time.perf_counter()
    # a generous horizon from the rigid-body bang-bang time, refined by the nominal LP
    k_rigid = _rigid_samples(target, u_max, v_max, ka)
    M = int(control_horizon) if control_horizon is not None else int(1.5 * k_rigid) + 40
    N = M + int(tail_rows)
    check_samples("control_horizon", float(M) * N, what="scenario LP matrix")
    h_rigid = np.zeros(N)
    h_rigid[1:] = ka * (np.arange(1, N) - 0.5)
    k0 = max(0, min(k_rigid - 40, M - 1))

    def markov(A: Array, B: Array, C: Array) -> Array:
        return _markov(A, B, C, N)

    A0, B0, C0 = discretize_many([plant.nominal], dt)
    h_nom = markov(A0, B0, C0)[0]
    # a proof before any LP: |y(k)| <= u_max sum_j |h(j)| for every input |u| <= u_max
    # (seek.precheck's reach bound), so the nominal drive cannot reach the band by N
    reach = u_max * float(np.sum(np.abs(h_nom)))
    if reach * (1.0 + 1e-3) < abs(target) - eps:
        msg = (
            f"u_max={u_max:g} cannot move the nominal drive {abs(target):g} (less the band "
            f"{eps:g}): by the reach bound |y(k)| <= u_max * sum |h(j)| no input gets further "
            f"than {reach:.3g} in the N={N} samples of the design; pass a longer "
            f"control_horizon or a u_max >= {u_max * (abs(target) - eps) / reach * 1.002:.3g}"
            if reach > 0
            else f"u_max={u_max:g}: the nominal drive does not respond within N={N} samples"
        )
        raise ParameterError(msg)
    lp_nom = _ScenarioLP(h_rigid, M, N, k0, target, u_max, v_max, ka, work, hold)
    lp_nom.add(h_nom)
    got = _min_k(lp_nom, k0, M, eps)
    if got is None:
        if lp_nom.limit_hit:
            msg = (
                f"scenario_seek: the nominal seek of {target:g} is unknown (work limit "
                f"reached) within control_horizon={M}: an LP stopped at "
                f"{lp_nom.lp.work_limit} simplex iterations; pass a larger lp_work_limit"
            )
            raise SolverError(msg)
        msg = (
            f"scenario_seek: the nominal seek of {target:g} is not feasible within "
            f"control_horizon={M}; pass a longer control_horizon"
        )
        raise ParameterError(msg)
    k_nom = got[0]
    if isinstance(corners, str):
        if corners != "auto":
            msg = f"corners must be 'auto' or a list of mode indices; got {corners!r}"
            raise ParameterError(msg)
        corner_modes = _sensitive_modes(
            fam, dt, got[1], k_nom, target, eps, N + int(tail), corner_threshold
        )
    else:
        corner_modes = [int(i) for i in corners]
    corner_models = fam.corners(corner_modes) if corner_modes else []
    Hc = markov(*discretize_many(corner_models, dt)) if corner_models else np.zeros((0, N))
    pool = fam.draw(n_design, seed=seed)
    Ap, Bp, Cp = discretize_many(pool, dt)
    Hp = markov(Ap, Bp, Cp)
    band_d = (1.0 - margin) * eps
    working: list[int] = []
    lp = _ScenarioLP(h_rigid, M, N, k0, target, u_max, v_max, ka, work, hold)
    lp.add(h_nom)
    for h in Hc:
        lp.add(h)
    lo = k_nom - 1
    rounds: list[dict[str, Any]] = []
    k = k_nom
    n_tail = int(tail_rows)
    longer = False
    for _ in range(int(max_rounds)):
        got = _min_k(lp, lo, M, band_d) if not longer else None
        while (got is None and control_horizon is None and M < 4 * k_nom) or longer:
            # no k* <= M: a longer input (x1.5); a working drive leaving the band after
            # N: more settle rows; the working set is re-added
            if longer:
                if n_tail >= 8 * int(tail_rows):
                    msg = (
                        "scenario_seek: working drives leave the band after "
                        f"{n_tail} settle rows past M; pass a larger tail_rows"
                    )
                    raise ParameterError(msg)
                n_tail = 2 * n_tail
            else:
                lo = M - 1
                M = int(1.5 * M)
            longer = False
            N = M + n_tail
            check_samples("control_horizon", float(M) * N, what="scenario LP matrix")
            h_rigid = np.zeros(N)
            h_rigid[1:] = ka * (np.arange(1, N) - 0.5)
            Hn = markov(A0, B0, C0)
            Hp = markov(Ap, Bp, Cp)
            if corner_models:
                Hc = markov(*discretize_many(corner_models, dt))
            lp = _ScenarioLP(h_rigid, M, N, k0, target, u_max, v_max, ka, work, hold)
            lp.add(Hn[0])
            for h in Hc:
                lp.add(h)
            for i in working:
                lp.add(Hp[i])
            got = _min_k(lp, lo, M, band_d)
        if got is None and lp.limit_hit:
            msg = (
                f"scenario_seek: unknown (work limit reached): an LP over the "
                f"{len(working)} working scenarios stopped at {lp.lp.work_limit} simplex "
                "iterations; pass a larger lp_work_limit"
            )
            raise SolverError(msg)
        if got is None:
            msg = (
                f"scenario_seek: no input of {M} samples keeps the {len(working)} working "
                f"scenarios in the band {band_d:g}; pass a longer control_horizon or a "
                "smaller margin"
            )
            raise ParameterError(msg)
        L = N + int(tail)
        u = np.zeros(L)
        k, x = got
        u[:M] = x
        # LP rows hold to its feasibility tolerance: judge with a hair above band_d
        s_pool = settle_indices(simulate_batch(Ap, Bp, Cp, u), target, band_d + 1e-6 * eps)
        bad_all = np.flatnonzero(s_pool > k)  # NEVER > k
        bad = np.array([i for i in bad_all if i not in working], dtype=int)
        rounds.append(
            {
                "k_star": k,
                "working": len(working),
                "violators": int(bad_all.size),
                "s": round(time.perf_counter() - t0, 2),
            }
        )
        _log.info("scenario_seek round %d: %s", len(rounds), rounds[-1])
        if bad_all.size == 0:
            break
        if bad.size == 0:  # only working drives, after the rows end: a longer tail
            longer = True
            lo = k - 1
            continue
        Y = simulate_batch(Ap[bad], Bp[bad], Cp[bad], u)
        dev = np.abs(Y[:, k:] - target).max(axis=1)
        for i in bad[np.argsort(-dev)][: int(add_per_round)]:
            lp.add(Hp[int(i)])
            working.append(int(i))
        lo = k - 1
    else:
        msg = (
            f"scenario_seek: {rounds[-1]['violators']} pool drives still violate the design "
            f"after max_rounds={max_rounds}; raise max_rounds or add_per_round"
        )
        raise ParameterError(msg)
    design_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    fresh = fam.draw(n_verify, seed=seed + 1)
    if workers > 1 or scheduler is not None:
        settles = _verify_dask(fresh, dt, u, target, eps, workers, scheduler)
    else:
        settles = _settle_chunk(fresh, dt, u, target, eps)
    verify_s = time.perf_counter() - t1
    s_arr = np.asarray(settles, dtype=int)
    ok = s_arr <= k  # NEVER > k
    n_s = len(working)
    return PopulationSeek(
        k_star=int(k),
        nominal_k_star=int(k_nom),
        ratio=k / k_nom,
        n_design=n_design,
        n_verify=n_verify,
        fraction_settled=float(np.mean(ok)),
        settle_samples=s_arr,
        n_support=n_s,
        epsilon=scenario_epsilon(n_design, n_s, beta),
        beta=float(beta),
        r=u[:M].copy(),
        design_s=design_s,
        verify_s=verify_s,
        diagnostics={
            "plant": plant.name,
            "seed": int(seed),
            "freq_spread": fam.freq_spread,
            "zeta_spread": fam.zeta_spread,
            "gain_spread": fam.gain_spread,
            "settle_band": eps,
            "design_band": band_d,
            "target": target,
            "control_horizon": M,
            "horizon": N,
            "rounds": rounds,
            "corner_modes": corner_modes,
            "n_corners": len(corner_models),
        },
    )


@dataclass(frozen=True)
class PopulationBound:
    """Outcome of :func:`population_bound`: no input reaches the coverage sooner.

    Attributes
    ----------
    k_bound : int
        With confidence ``1 - beta``: no input of the LP's class (``|u| <=
        u_max``, rigid velocity ``<= v_max``, ``sum u = 0``, ``M`` samples;
        ending by ``k`` when ``hold``) settles a fraction ``coverage`` of the
        population by any ``k < k_bound``.
    tuple_k : ndarray, shape (n_tuples,)
        Minimum settle sample of each drawn ``m``-tuple (one input for all
        ``m`` drives, full band).
    tuple_size, coverage, beta : int, float, float
        ``m``, the fraction ``q``, the confidence parameter.
    hold : bool
        Whether the command had to end by ``k``.
    seconds : float
        Wall time.
    """

    k_bound: int
    tuple_k: Array
    tuple_size: int
    coverage: float
    beta: float
    hold: bool
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {
            "k_bound": self.k_bound,
            "tuple_k": [int(v) for v in self.tuple_k],
            "tuple_size": self.tuple_size,
            "coverage": self.coverage,
            "beta": self.beta,
            "hold": self.hold,
            "seconds": self.seconds,
        }


def population_bound(
    family: PlantFamily | str,
    target: float,
    settle_band: float | None = None,
    *,
    tuple_size: int = 10,
    n_tuples: int = 5,
    coverage: float = 0.99,
    beta: float = 0.05,
    hold: bool = True,
    seed: int = 2,
    control_horizon: int | None = None,
    tail_rows: int = 250,
    lp_time_limit: float | None = None,
    lp_work_limit: int | None = None,
) -> PopulationBound:
    """Lower bound on the settle sample any one input can reach on a fraction of drives.

    If one input settles a fraction ``q`` of the population by ``k``, it
    settles all ``m`` drives of an independently drawn ``m``-tuple with
    probability ``q^m``, so the tuple's own minimum settle sample ``T`` (the
    LP over those ``m`` drives, full band) satisfies ``P{T <= k} >= q^m``.
    Drawing ``n_tuples`` tuples, every ``k`` whose Clopper-Pearson upper
    confidence limit of ``P{T <= k}`` stays below ``q^m`` is ruled out.  An
    LP solve that does not finish counts as feasible (the bound stays valid).

    Parameters
    ----------
    family : PlantFamily or str
        The population.
    target, settle_band : float
        Seek length and band half-width (output units; band default: the plant's).
    tuple_size, n_tuples : int
        ``m`` drives per tuple; tuples drawn.
    coverage : float
        The fraction ``q`` in ``(0, 1)``.
    beta : float
        Confidence parameter of the binomial limit.
    hold : bool
        The command ends by ``k`` (as :func:`scenario_seek`'s default).
    seed : int
        Tuple draws (distinct from the design's ``seed`` and ``seed + 1``).
    control_horizon, tail_rows, lp_time_limit, lp_work_limit
        As :func:`scenario_seek` (an LP stopped by the work limit counts as
        feasible here: the bound stays valid).

    Returns
    -------
    PopulationBound

    Examples
    --------
    >>> fam = PlantFamily(resolve_plant("zhou2005"), freq_spread=0.02, zeta_spread=0.05)
    >>> b = population_bound(fam, 200.0, 0.1, tuple_size=2, n_tuples=2,
    ...                      control_horizon=110, tail_rows=120)
    >>> bool(b.tuple_k.min() <= b.k_bound <= b.tuple_k.max())
    True
    """
    from scipy import stats

    fam = family if isinstance(family, PlantFamily) else PlantFamily(resolve_plant(family))
    plant = fam.plant
    m = check_count("tuple_size", tuple_size, what="drives per tuple")
    n = check_count("n_tuples", n_tuples, what="tuples")
    for name, v in (("tuple_size", m), ("n_tuples", n)):
        if v < 1:
            msg = f"{name} must be >= 1; got {v!r}; pass a positive count"
            raise ParameterError(msg)
    _check_target(target, settle_band)
    work = _lp_work(lp_time_limit, lp_work_limit)
    if not 0.0 < coverage < 1.0:
        msg = f"coverage must be in (0, 1) (a fraction of drives); got {coverage!r}"
        raise ParameterError(msg)
    if not 0.0 < beta < 1.0:
        msg = f"beta must be in (0, 1); got {beta!r}"
        raise ParameterError(msg)
    sd = plant.seek_defaults
    eps = float(settle_band if settle_band is not None else (sd.settle_band or 0.0))
    if eps <= 0.0 or sd.u_max is None or sd.accel_gain is None:
        msg = (
            f"population_bound: plant {plant.name!r} needs u_max, accel_gain and a settle "
            "band (pass settle_band > 0)"
        )
        raise ParameterError(msg)
    u_max = float(np.max(np.abs(sd.u_max)))
    v_max = None if sd.v_max is None else float(sd.v_max)
    ka = float(sd.accel_gain)
    t0 = time.perf_counter()
    k_rigid = _rigid_samples(float(target), u_max, v_max, ka)
    M = int(control_horizon) if control_horizon is not None else int(1.5 * k_rigid) + 40
    N = M + int(tail_rows)
    check_samples("control_horizon", float(M) * N * m, what="tuple LP matrix")
    h_rigid = np.zeros(N)
    h_rigid[1:] = ka * (np.arange(1, N) - 0.5)
    k0 = max(0, min(k_rigid - 40, M - 1))
    draws = fam.draw(m * n, seed=seed)
    H = _markov(*discretize_many(draws, float(plant.input_dt)), N)
    ks = []
    for j in range(n):
        lp = _ScenarioLP(h_rigid, M, N, k0, float(target), u_max, v_max, ka, work, hold)
        for h in H[j * m : (j + 1) * m]:
            lp.add(h)
        got = _min_k(lp, k0, M, eps, unknown_feasible=True)
        # not settled within the horizon: at least M + 1 (a valid lower bound)
        ks.append(M + 1 if got is None else got[0])
        _log.info("population_bound tuple %d/%d: k = %d", j + 1, n, ks[-1])
    T = np.sort(np.asarray(ks, dtype=int))
    qm = float(coverage) ** m
    k_bound = k0
    for i, t in enumerate(T):
        # k < t: at most i tuples have T <= k; upper confidence limit of P{T <= k}
        upper = 1.0 if i >= n else float(stats.beta.ppf(1.0 - beta, i + 1, n - i))
        if upper < qm:
            k_bound = int(t)
        else:
            break
    return PopulationBound(
        k_bound=int(k_bound),
        tuple_k=np.asarray(ks, dtype=int),
        tuple_size=m,
        coverage=float(coverage),
        beta=float(beta),
        hold=bool(hold),
        seconds=time.perf_counter() - t0,
    )


def _sensitive_modes(
    fam: PlantFamily,
    dt: float,
    u_nom: Array,
    k: int,
    target: float,
    band: float,
    L: int,
    threshold: float = 10.0,
) -> list[int]:
    """Flexible modes whose one-at-a-time corners move the nominal design's output most."""
    u = np.zeros(L)
    u[: u_nom.size] = u_nom
    worst = []
    for i in range(fam.n_modes):
        A, B, C = discretize_many(fam.corners([i]), dt)
        Y = simulate_batch(A, B, C, u)
        worst.append(float(np.abs(Y[:, k:] - target).max()))
    order = [int(i) for i in np.argsort(worst)[::-1] if worst[i] > threshold * band]
    _log.info("scenario_seek: corner deviations %s, corner modes %s", worst, order[:3])
    return sorted(order[:3])


def _verify_dask(
    models: list[ContinuousModel],
    dt: float,
    u: Array,
    target: float,
    eps: float,
    workers: int,
    scheduler: str | None,
) -> list[int]:
    parts = _dask_map(
        _settle_chunk, models, workers, scheduler, dt=dt, u=u, target=target, band=eps
    )
    return [int(s) for part in parts for s in part]


def _dask_map(
    fn: Callable[..., Any], items: Sequence[Any], workers: int, scheduler: str | None, **kw: Any
) -> list[Any]:
    """``fn(chunk, **kw)`` over about ``4 workers`` chunks of ``items`` on dask.distributed.

    A local cluster of ``workers`` processes, or the ``scheduler`` address.
    """
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - optional extra
        msg = "dask.distributed is needed for workers > 1: pip install servoshape[sweep]"
        raise ParameterError(msg) from exc
    size = max(1, math.ceil(len(items) / max(1, 4 * int(workers))))
    chunks = [list(items[i : i + size]) for i in range(0, len(items), size)]
    # the fixed arguments ride in the function (dask would make array keywords tasks)
    task = functools.partial(fn, **kw)
    if scheduler is not None:
        with Client(scheduler) as client:
            return list(client.gather(client.map(task, chunks, pure=False)))
    with (
        LocalCluster(
            n_workers=int(workers), threads_per_worker=1, processes=True, dashboard_address=":0"
        ) as cluster,
        Client(cluster) as client,
    ):
        return list(client.gather(client.map(task, chunks, pure=False)))


# --------------------------------------------------------------------------- Q filters


@dataclass(frozen=True)
class PopulationQ:
    """A ``Q`` designed on drawn loops and verified on fresh ones (see :func:`scenario_q`).

    Attributes
    ----------
    design : OptimisedQ
        The convex-optimised ``Q`` (certificate on the nominal and the design drives).
    n_design, n_verify : int
        Design drives (``K``) and fresh drives.
    pole_radius : ndarray, shape (n_verify,)
        Largest closed-loop pole modulus per fresh drive.
    three_sigma : ndarray, shape (n_verify,)
        Predicted PES 3 sigma per fresh drive (units of the spectrum's square
        root; NaN when unstable).
    goal_three_sigma : float
        The 3 sigma a drive must meet.
    fraction_stable, fraction_meeting : float
        Fresh drives stable; stable and at or under the goal.
    design_s, verify_s : float
        Wall times (s).
    """

    design: Any
    n_design: int
    n_verify: int
    pole_radius: Array
    three_sigma: Array
    goal_three_sigma: float
    fraction_stable: float
    fraction_meeting: float
    design_s: float
    verify_s: float

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON summary (the design's figures and the verification)."""
        ok = np.isfinite(self.three_sigma)
        return {
            "design": self.design.to_dict(),
            "n_design": self.n_design,
            "n_verify": self.n_verify,
            "fraction_stable": self.fraction_stable,
            "fraction_meeting": self.fraction_meeting,
            "goal_three_sigma": self.goal_three_sigma,
            "worst_three_sigma": float(np.max(self.three_sigma[ok])) if ok.any() else None,
            "median_three_sigma": float(np.median(self.three_sigma[ok])) if ok.any() else None,
            "worst_pole_radius": float(np.max(self.pole_radius, initial=0.0)),
            "design_s": self.design_s,
            "verify_s": self.verify_s,
        }


def _q_chunk(plants: list[Any], oq: Any, f: Array, phi_d: Array) -> list[tuple[float, float]]:
    """Pole radius and predicted 3 sigma of the add-on loop with ``oq`` on each plant."""
    out = []
    for P in plants:
        p = oq.closed_loop(P).poles()
        rad = float(np.max(np.abs(p))) if p.size else 0.0
        s3 = math.nan
        if rad < 1.0:
            S = oq.sensitivity(f, P)
            s3 = 3.0 * math.sqrt(float(np.sum(np.abs(S) ** 2 * phi_d)))
        out.append((rad, s3))
    return out


def scenario_q(
    base: Any,
    inverse: Any,
    design_plants: Sequence[Any],
    fresh_plants: Sequence[Any],
    baseline_psd: Any,
    *,
    goal_three_sigma: float,
    workers: int = 1,
    scheduler: str | None = None,
    **optimise_kw: Any,
) -> PopulationQ:
    """Design one ``Q`` on ``K`` drawn loops, verify it on fresh drawn loops.

    :func:`servoshape.optimise_q` with the certificate on every design plant
    (the scenario design), then on each fresh plant: stability by the
    closed-loop poles of the add-on loop, and the PES 3 sigma predicted from
    the nominal disturbance seen at the output, ``Phi_d = Phi_o / |S_o|^2``
    (``Phi_o`` the nominal baseline PES spectrum), as ``sum |S_i|^2 Phi_d``
    with ``S_i`` the fresh loop's sensitivity (exact, from the Youla form).
    The verification runs in-process (``workers=1``) or on dask.distributed.

    Parameters
    ----------
    base : AddOnLoop
        Baseline loop on the nominal plant (no ``Q``).
    inverse : InverseModel
        ``z^-m P_hat^-1``.
    design_plants, fresh_plants : sequence of DiscreteModel
        Drawn loop plants (``K`` for the design; ``>= 1`` fresh ones).
    baseline_psd : array_like
        Nominal baseline PES spectrum, full circle, ``var = mean`` (as
        :func:`servoshape.optimise_q`).
    goal_three_sigma : float
        The 3 sigma a fresh drive must meet (units of ``sqrt(psd)``).
    workers : int
        1: in-process; more: a local dask cluster of that many processes.
    scheduler : str, optional
        A dask scheduler address (instead of the local cluster).
    **optimise_kw
        Passed to :func:`servoshape.optimise_q` (basis, ``delta``, rotations).

    Returns
    -------
    PopulationQ

    Examples
    --------
    >>> from servoshape.loopshape import assemble_loop, stable_inverse
    >>> from servoshape.lti import DiscreteModel
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> w = 2 * np.pi * np.arange(1024) / 1024
    >>> psd = 1.0 + 20.0 / np.abs(1 - 1.6 * np.cos(0.63) * np.exp(-1j * w)
    ...                           + 0.64 * np.exp(-2j * w)) ** 2
    >>> pq = scenario_q(assemble_loop(P, C), stable_inverse(P, 1),
    ...                 [P.scale_output(g) for g in (0.8, 1.2)],
    ...                 [P.scale_output(g) for g in (0.9, 1.1)], psd,
    ...                 goal_three_sigma=100.0, bands_hz=[100.0], radii=[0.8], n_fir=4)
    >>> pq.fraction_stable, pq.fraction_meeting
    (1.0, 1.0)
    """
    from .loopshape.kernel import PESModel as _PESModel
    from .qopt import _loop_parts, optimise_q

    goal = float(check_finite("goal_three_sigma", goal_three_sigma))
    if not goal > 0.0:
        msg = f"goal_three_sigma must be > 0 (a PES 3 sigma); got {goal!r}"
        raise ParameterError(msg)
    fresh = list(fresh_plants)
    if not fresh:
        msg = "fresh_plants: give at least one fresh drive to verify on"
        raise ParameterError(msg)
    n_w = check_count("workers", workers, what="dask workers")
    t0 = time.perf_counter()
    oq = optimise_q(base, inverse, list(design_plants), baseline_psd, **optimise_kw)
    design_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    pes = _PESModel(base, inverse, np.asarray(baseline_psd, dtype=float))
    S0, _g = _loop_parts(base.plant, base.controller, inverse, pes.f)
    phi_d = pes.wpsd / np.abs(S0) ** 2
    if n_w <= 1 and scheduler is None:
        rows = _q_chunk(fresh, oq, pes.f, phi_d)
    else:
        parts = _dask_map(_q_chunk, fresh, n_w, scheduler, oq=oq, f=pes.f, phi_d=phi_d)
        rows = [r for part in parts for r in part]
    rad = np.array([r[0] for r in rows])
    s3 = np.array([r[1] for r in rows])
    stable = rad < 1.0
    meet = stable & (np.nan_to_num(s3, nan=np.inf) <= goal)
    return PopulationQ(
        design=oq,
        n_design=len(design_plants),
        n_verify=len(fresh),
        pole_radius=rad,
        three_sigma=s3,
        goal_three_sigma=goal,
        fraction_stable=float(np.mean(stable)),
        fraction_meeting=float(np.mean(meet)),
        design_s=design_s,
        verify_s=time.perf_counter() - t0,
    )
