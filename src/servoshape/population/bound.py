"""Bounds: the scenario bound of a design and the population lower bound on ``k*``.

:func:`scenario_epsilon` is Campi & Garatti's wait-and-judge bound (2018,
Thm. 1) on the violation probability of a scenario design;
:func:`population_bound` bounds from below the ``k*`` any one command can
reach on a fraction of the population (tuples of drawn drives, one LP each).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import optimize, special

from ..budget import check_count, check_samples
from ..errors import ParameterError
from ..plants import resolve_plant
from .batch import discretize_many
from .family import PlantFamily
from .scenario import _check_target, _lp_work, _markov, _min_k, _rigid_samples, _ScenarioLP

Array = np.ndarray
_log = logging.getLogger(__name__)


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
