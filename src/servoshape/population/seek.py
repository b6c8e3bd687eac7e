"""One open-loop seek for a drive population: :func:`scenario_seek`, verified on fresh drives."""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..budget import check_count, check_samples
from ..errors import ParameterError, SolverError
from ..metrics import settle_indices, worst_settle
from ..plants import resolve_plant
from .batch import discretize_many, simulate_batch
from .bound import scenario_epsilon
from .family import PlantFamily
from .scenario import _check_target, _lp_work, _markov, _min_k, _rigid_samples, _ScenarioLP
from .verify import _settle_chunk, _verify_dask

Array = np.ndarray
_log = logging.getLogger(__name__)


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
