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
cluster of ``workers`` processes, or a ``scheduler`` address) in chunks.
"""

from __future__ import annotations

__all__ = ["PlantFamily", "PopulationSeek", "scenario_epsilon", "scenario_seek"]

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import optimize, special

from .budget import check_count
from .errors import ParameterError, check_finite
from .lti import ContinuousModel, DiscreteModel, c2d, modal_sum
from .metrics import settle_index
from .plants import Plant, resolve_plant

Array = np.ndarray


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
    k_star : int or None
        Designed settle sample (minimum over the ``K`` scenarios).
    nominal_k_star : int
        LP minimum time of the nominal drive alone (the bound).
    ratio : float
        ``k_star / nominal_k_star``.
    n_design, n_verify : int
        Scenarios designed on; fresh drives verified.
    fraction_settled : float
        Fresh drives that settle by ``k_star``.
    settle_samples : ndarray, shape (n_verify,)
        Settle sample of each fresh drive (``-1``: never within the record).
    n_support : int
        Upper bound on the support scenarios (active at the design).
    epsilon, beta : float
        Scenario bound: with confidence ``1 - beta``, violation probability ``<= epsilon``.
    r : ndarray
        The designed reference (plant input on an open-loop plant).
    design_s, verify_s : float
        Wall times.
    diagnostics : dict
        Seed, spreads, the seek's status.
    """

    k_star: int | None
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
            "worst_settle_samples": int(self.settle_samples.max())
            if self.settle_samples.size
            else None,
            "n_support": self.n_support,
            "epsilon": self.epsilon,
            "beta": self.beta,
            "design_s": self.design_s,
            "verify_s": self.verify_s,
            **self.diagnostics,
        }


def _settles(models: Sequence[DiscreteModel], u: Array, target: float, eps: float) -> list[int]:
    from .sim import simulate

    out = []
    for m in models:
        y = np.asarray(simulate(m, u))[:, 0]
        k = settle_index(y, target, eps)
        out.append(-1 if k is None else int(k))
    return out


def _verify_chunk(
    models: list[ContinuousModel], dt: float, u: Array, target: float, eps: float
) -> list[int]:
    return _settles([c2d(m, dt) for m in models], u, target, eps)


def scenario_seek(
    family: PlantFamily | str,
    target: float,
    settle_band: float | None = None,
    *,
    n_design: int = 40,
    n_verify: int = 1000,
    seed: int = 0,
    beta: float = 1e-3,
    workers: int = 1,
    scheduler: str | None = None,
    tail: int = 4000,
    **seek_options: Any,
) -> PopulationSeek:
    """Design a seek on ``n_design`` drawn drives, verify it on ``n_verify`` fresh ones.

    Open-loop plants only for now (the reference is the plant input, as in
    the Zhou study): a drive settles when its position stays in the band.

    Parameters
    ----------
    family : PlantFamily or str
        The population (a plant name gives the default spreads).
    target : float
        Seek length (output units).
    settle_band : float, optional
        Band half-width (default: the plant's).
    n_design, n_verify : int
        Scenarios for the design; fresh drives for the verification.
    seed : int
        Draws are reproducible: design draws from ``seed``, fresh ones from ``seed + 1``.
    beta : float
        Confidence parameter of the scenario bound.
    workers : int
        ``> 1``: verify on a local dask cluster with that many processes.
    scheduler : str, optional
        Verify on this dask scheduler instead.
    tail : int
        Samples simulated after the command.
    **seek_options
        Passed to :func:`servoshape.seek.plant_seek_setup` (limits, horizons).

    Examples
    --------
    >>> fam = PlantFamily(resolve_plant("zhou2005"), freq_spread=0.05, zeta_spread=0.1)
    >>> res = scenario_seek(fam, 2000.0, 0.5, n_design=3, n_verify=20)
    >>> res.fraction_settled >= 0.5, res.k_star >= res.nominal_k_star
    (True, True)
    """
    from .seek import plant_seek_setup

    fam = family if isinstance(family, PlantFamily) else PlantFamily(resolve_plant(family))
    if fam.plant.controller is not None:
        msg = (
            f"scenario_seek: plant {fam.plant.name!r} has a feedback controller; population "
            "seeks are open-loop only here (use seek(models=...) for closed loops)"
        )
        raise ParameterError(msg)
    check_count("n_design", n_design, what="design scenarios")
    check_count("n_verify", n_verify, what="verification drives")
    t0 = time.perf_counter()
    nominal = plant_seek_setup(fam.plant, settle_band=settle_band, **seek_options)
    eps = nominal.settle_band
    if eps is None:
        msg = "settle_band: the plant has no default settle band; pass settle_band"
        raise ParameterError(msg)
    nom = nominal.run(target)
    if not nom.feasible or nom.k_star is None:
        msg = f"scenario_seek: the nominal seek is infeasible: {nom.diagnosis}"
        raise ParameterError(msg)
    design = fam.draw(n_design, seed=seed)
    setup = plant_seek_setup(fam.plant_with(design), robust=True, settle_band=eps, **seek_options)
    res = setup.run(target)
    design_s = time.perf_counter() - t0
    if not res.feasible or res.k_star is None:
        msg = f"scenario_seek: no reference settles all {n_design} drawn drives: {res.diagnosis}"
        raise ParameterError(msg)
    k = int(res.k_star)
    # support scenarios: drives with a settle row active at the design (upper bound)
    tol = 1e-6 * eps
    active = 0
    for y in res.model_y[1:]:
        dev = np.abs(y[k:] - float(target))
        if np.any(dev >= eps - tol):
            active += 1
    r = np.asarray(res.r, dtype=float)[:, 0]
    u = np.concatenate([r, np.zeros(int(tail))])
    t1 = time.perf_counter()
    fresh = fam.draw(n_verify, seed=seed + 1)
    dt = setup.dt
    if workers > 1 or scheduler is not None:
        settles = _verify_dask(fresh, dt, u, float(target), eps, workers, scheduler)
    else:
        settles = _verify_chunk(fresh, dt, u, float(target), eps)
    verify_s = time.perf_counter() - t1
    s_arr = np.asarray(settles, dtype=int)
    ok = (s_arr >= 0) & (s_arr <= k)
    return PopulationSeek(
        k_star=k,
        nominal_k_star=int(nom.k_star),
        ratio=k / int(nom.k_star),
        n_design=int(n_design),
        n_verify=int(n_verify),
        fraction_settled=float(np.mean(ok)) if ok.size else math.nan,
        settle_samples=s_arr,
        n_support=active,
        epsilon=scenario_epsilon(int(n_design), active, beta),
        beta=float(beta),
        r=r,
        design_s=design_s,
        verify_s=verify_s,
        diagnostics={
            "plant": fam.plant.name,
            "seed": int(seed),
            "freq_spread": fam.freq_spread,
            "zeta_spread": fam.zeta_spread,
            "gain_spread": fam.gain_spread,
            "settle_band": eps,
            "target": float(target),
            "seek_status": res.status,
            "k_star_minimal": res.k_star_minimal,
        },
    )


def _verify_dask(
    models: list[ContinuousModel],
    dt: float,
    u: Array,
    target: float,
    eps: float,
    workers: int,
    scheduler: str | None,
) -> list[int]:
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - optional extra
        msg = "dask.distributed is needed for workers > 1: pip install servoshape[sweep]"
        raise ParameterError(msg) from exc
    chunks = [models[i : i + 50] for i in range(0, len(models), 50)]
    if scheduler is not None:
        with Client(scheduler) as client:
            futs = client.map(_verify_chunk, chunks, dt=dt, u=u, target=target, eps=eps)
            parts = client.gather(futs)
    else:
        with (
            LocalCluster(
                n_workers=int(workers), threads_per_worker=1, processes=True, dashboard_address=None
            ) as cluster,
            Client(cluster) as client,
        ):
            futs = client.map(_verify_chunk, chunks, dt=dt, u=u, target=target, eps=eps)
            parts = client.gather(futs)
    return [s for part in parts for s in part]
