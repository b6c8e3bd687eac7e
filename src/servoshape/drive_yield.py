"""A seek design verified on drives drawn from the plant's uncertainty set.

:func:`seek_yield` plays a designed seek (:class:`~servoshape.seek.SeekResult`:
the references ``r(0..M-1)``, then the residual reference ``r_s`` -- ``r1 =
target``, ``r2 = 0`` -- for as long as the design's own verification) through
the loop of each of ``n`` drives drawn by :meth:`Plant.draw`, built by the same
set-up every front end uses (:func:`servoshape.seek.plant_seek_setup`), and
counts the drives that settle by the claimed ``k*`` by the one settle rule
(:func:`servoshape.metrics.settle_indices`; a drive that never settles is
:data:`~servoshape.metrics.NEVER`, the worst).  The claim reads "settles by k* on
X % of drives".


:func:`line_seek` designs for the line, not for one model: one reference
that settles every *scenario* drive (drawn with its own seed) within a
tightened band, then verified on fresh drives the design never saw; a round
that misses the yield adds the drives that failed to the scenarios and is
verified again on new fresh drives.  ``servoshape seek --uncertainty`` runs it;
:func:`line_table` is the same for a whole seek table (``servoshape
seek-table --uncertainty``), verified row by row by :func:`table_yield`.

:func:`seek_with_margin` is the design for a plant's *variants*: one
reference for every variant at once in a tightened band, then played on each
variant in the full band -- what ``--robust`` means in ``seek`` and the sweep
(a robust table is :func:`~servoshape.seek.seek_table` with ``models``,
verified by :func:`~servoshape.firmware.verify_seek_table`).
"""

from __future__ import annotations

__all__ = [
    "LineSeek",
    "LineTable",
    "MarginSeek",
    "SeekYield",
    "TableYield",
    "drawn_loops",
    "line_seek",
    "line_table",
    "play_on_loops",
    "seek_with_margin",
    "seek_yield",
    "seek_yield_on",
    "table_yield",
]

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._blas import one_blas_thread
from .errors import ParameterError
from .metrics import settle_indices, settle_json
from .plants import Plant, resolve_plant
from .seek import ClosedLoop
from .seek.precheck import check_settle_band
from .sim import simulate_many

Array = np.ndarray
# failing drives added to the scenarios per round of line_seek (the worst first)
_ADD_PER_ROUND = 8
# memory of one batch of drives played at once (play_on_loops)
_CHUNK_BYTES = 256e6


@dataclass(frozen=True)
class SeekYield:
    """How a seek design does on drawn drives.

    Attributes
    ----------
    n_drives : int
        Number of drawn drives.
    seed : int or None
        The draw's seed (the same seed gives the same drives).
    k_star : int
        The design's claimed settle sample.
    settle : ndarray of int, shape (n_drives,)
        Each drive's settle sample (:data:`~servoshape.metrics.NEVER` if it
        never settles in ``samples``).
    by_k_star, by_k_star_plus_1 : float
        Fraction of the drives settled by ``k*`` and by ``k* + 1`` with their
        plant input inside ``+-u_max`` (a drive over the limit counts as a
        miss: its amplifier would clip the designed input).
    u_violations : int
        Drives whose plant input leaves ``+-u_max`` (0 without a limit).
    samples : int
        Length of each simulation.
    claim : str
        ``"settles by k* = K on X % of N drawn drives"``.
    over : ndarray of bool, shape (n_drives,)
        The drives whose plant input left ``+-u_max``.
    """

    n_drives: int
    seed: int | None
    k_star: int
    settle: Array = field(repr=False)
    by_k_star: float
    by_k_star_plus_1: float
    u_violations: int
    samples: int
    claim: str
    over: Array = field(repr=False, default_factory=lambda: np.zeros(0, dtype=bool))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (median and worst settle instead of every drive)."""
        return {
            "n_drives": self.n_drives,
            "seed": self.seed,
            "k_star": self.k_star,
            "by_k_star": self.by_k_star,
            "by_k_star_plus_1": self.by_k_star_plus_1,
            # the median and the worst of the drives; null when they do not settle
            "settle_median": settle_json(int(np.sort(self.settle)[(self.settle.size - 1) // 2])),
            "settle_worst": settle_json(int(np.max(self.settle))),
            "u_violations": self.u_violations,
            "samples": self.samples,
            "claim": self.claim,
        }


def seek_yield(
    plant: str | Plant,
    result: Any,
    target: float,
    settle_band: float,
    *,
    n: int = 1000,
    seed: int | None = 0,
    references: str | None = None,
    u_max: float | None = None,
    workers: int = 1,
    scheduler: str | None = None,
) -> SeekYield:
    """Play a seek design on ``n`` drives drawn from the plant's uncertainty set.

    Parameters
    ----------
    plant : str or Plant
        A plant with an uncertainty set (a plant file's ``[uncertainty]``).
    result : SeekResult
        The design (``r``, ``k_star``, ``verify_samples``).
    target, settle_band : float
        Seek length and settle half-band, output units.
    n : int
        Number of drawn drives (>= 1; 1000 for a percentage to 0.1 %).
    seed : int, optional
        Seed of the draw.
    references : {"r1", "r2", "both"}, optional
        The design's free references (default: the plant's).
    u_max : float, optional
        Plant-input limit checked on every drive (default: the plant's).

    Returns
    -------
    SeekYield

    Raises
    ------
    ParameterError
        The design is not feasible, the plant has no uncertainty set, or the
        band is not > 0.

    Examples
    --------
    >>> import dataclasses
    >>> from servoshape.plants.files import EXAMPLE_DRIVE, load_plant_file
    >>> from servoshape.plants.uncertainty import Scatter, UncertaintySet
    >>> from servoshape.seek import plant_seek_setup
    >>> line = dataclasses.replace(
    ...     load_plant_file(EXAMPLE_DRIVE),
    ...     uncertainty=UncertaintySet(gain=Scatter("normal", 1e-4, relative=True)))
    >>> res = plant_seek_setup(line).run(10.0, 0.05)
    >>> y = seek_yield(line, res, 10.0, 0.05, n=20)
    >>> y.n_drives, y.k_star == res.k_star
    (20, True)
    """
    p = resolve_plant(plant)
    if not getattr(result, "feasible", False) or result.k_star is None:
        msg = "result: the seek design is not feasible (no k*); verify a feasible design"
        raise ParameterError(msg)
    check_settle_band(settle_band)
    loops = drawn_loops(p, n, seed, references=references)
    limit = p.seek_defaults.u_max if u_max is None else u_max
    return seek_yield_on(
        loops, result, target, settle_band, seed=seed, u_max=limit, workers=workers,
        scheduler=scheduler,
    )  # fmt: skip


def _rounds_dict(line: Any) -> dict[str, Any]:
    """The scenario rounds of a line design (:class:`LineSeek`, :class:`LineTable`)."""
    return {
        "scenarios": line.scenarios,
        "design_band": line.design_band,
        "rounds": line.rounds,
        "history": [{"scenarios": k, "by_k_star_plus_1": f} for k, f in line.history],
        "claim": line.claim,
    }


@dataclass(frozen=True)
class LineSeek:
    """A seek designed on scenario drives and verified on fresh ones.

    Attributes
    ----------
    result : SeekResult
        The design (its models: the nominal variants and the scenario drives).
    verified : SeekYield
        The last round's verification, on drives no round designed on.
    scenarios : int
        Scenario drives of the final design.
    design_band : float
        The tightened half-band the design settles in (output units).
    rounds : int
        Design rounds run (each adds the drives that failed to the scenarios).
    history : tuple of (int, float)
        Per round: scenario count and the fresh drives' fraction settled by ``k* + 1``.
    claim : str
        What the verification supports, with the drives it was verified on.
    """

    result: Any
    verified: SeekYield
    scenarios: int
    design_band: float
    rounds: int
    history: tuple[tuple[int, float], ...]
    claim: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return _rounds_dict(self)


def line_seek(
    plant: str | Plant,
    target: float,
    settle_band: float,
    *,
    scenarios: int = 8,
    tighten: float = 0.2,
    n_verify: int = 1000,
    seed: int = 0,
    required_yield: float = 0.99,
    max_rounds: int = 4,
    robust: bool = True,
    setup: Any = None,
    workers: int = 1,
    scheduler: str | None = None,
    **seek_options: Any,
) -> LineSeek:
    """One seek reference for a drive line: scenario design, then verification on fresh drives.

    The design settles the plant's variants and ``scenarios`` drives drawn
    from its uncertainty set by ``k*`` inside the band ``(1 - tighten) *
    settle_band`` (the margin for the drives it did not see; the QP's
    reference smoothing -- ``smoothing``, on by default -- keeps the design off
    the band edge between samples).  It is then played on ``n_verify`` fresh
    drives (another seed) and counted in the full band.  Below
    ``required_yield`` (by ``k* + 1``) the worst failing drives (8) join the scenarios
    and the next round is verified on new fresh drives, at most ``max_rounds``
    rounds.  The scenario count is empirical, not a scenario-theory
    guarantee (that needs thousands of drives for an M-sample reference):
    the claim is the verification's.

    Parameters
    ----------
    plant : str or Plant
        A plant (file) with an ``[uncertainty]`` set.
    target, settle_band : float
        Seek length and settle half-band (output units, band > 0).
    scenarios : int
        Drives drawn for the first design (>= 0).
    tighten : float
        Band fraction kept as margin, in ``[0, 1)``.
    n_verify : int
        Fresh drives per verification (>= 1).
    seed : int
        Round ``r`` (from 0) is verified on drives drawn with ``seed + 1000 r``; the
        first scenario drives are drawn with ``seed + 1``.
    required_yield : float
        Fraction of fresh drives that must settle by ``k* + 1``, in ``(0, 1]``.
    max_rounds : int
        Design rounds (>= 1).
    robust : bool
        Constrain every variant of the plant as well (``--robust``).
    setup : PlantSeek, optional
        The seek set-up to design with (default: ``plant_seek_setup(plant,
        robust=robust)``; the CLI passes its own, with the user's limits).
    workers, scheduler
        Where the fresh drives are played (:func:`play_on_loops`).
    **seek_options
        Limits and options of :meth:`PlantSeek.run` (``u_max``, ``k_star``,
        ``smoothing``, ...).

    Returns
    -------
    LineSeek

    Raises
    ------
    ParameterError
        A parameter out of range, or a plant without an uncertainty set.

    Examples
    --------
    >>> import dataclasses
    >>> from servoshape.plants.files import EXAMPLE_DRIVE, load_plant_file
    >>> from servoshape.plants.uncertainty import Scatter, UncertaintySet
    >>> line = dataclasses.replace(
    ...     load_plant_file(EXAMPLE_DRIVE),
    ...     uncertainty=UncertaintySet(gain=Scatter("normal", 0.02, relative=True)))
    >>> sc = line_seek(line, 10.0, 0.05, scenarios=5, n_verify=50)
    >>> sc.verified.n_drives, sc.verified.by_k_star_plus_1 >= 0.99
    (50, True)
    """
    from .seek import plant_seek_setup

    p = resolve_plant(plant)
    check_settle_band(settle_band)
    _check_line(scenarios, tighten, n_verify, required_yield, max_rounds)
    if setup is None:
        setup = plant_seek_setup(p, robust=robust)
    refs = p.seek_defaults.references
    band = float(settle_band) * (1.0 - float(tighten))
    u_lim = setup.options.get("u_max")
    pool = drawn_loops(p, scenarios, seed + 1, references=refs) if scenarios else []

    def design(pool: list[ClosedLoop], _rnd: int) -> Any:
        kw = dict(setup.seek_kwargs())
        kw["models"] = list(kw.get("models") or []) + pool
        kw.update(seek_options)
        kw.pop("grow_horizons", None)
        # many models: the claims' k* (the margin, not the proof, is what the line needs)
        kw.setdefault("prove_minimal", False)
        res = setup.run(target, band, **kw)
        if not res.feasible or res.k_star is None:
            msg = (
                f"scenario design: no reference settles the {len(pool)} scenario drives and "
                f"{len(setup.loops)} variant(s) within the tightened band {band:g}: "
                f"{res.diagnosis or res.status}; pass a smaller tighten, a wider settle band, "
                "or a narrower uncertainty set"
            )
            raise ParameterError(msg)
        return res

    def verify(fresh: list[ClosedLoop], res: Any, fresh_seed: int) -> SeekYield:
        return seek_yield_on(
            fresh, res, target, float(settle_band), seed=fresh_seed, u_max=u_lim,
            workers=workers, scheduler=scheduler,
        )  # fmt: skip

    def worst(verified: SeekYield) -> Array:
        # the worst drives this design failed on, latest-settling first
        miss = np.flatnonzero((verified.settle > verified.k_star + 1) | verified.over)
        out: Array = miss[np.argsort(-verified.settle[miss], kind="stable")]
        return out

    res, verified, pool, history = _scenario_rounds(
        p, pool, design, verify, worst, n_verify=n_verify, seed=seed, max_rounds=max_rounds,
        required_yield=required_yield,
    )  # fmt: skip
    claim = _line_claim(verified, history, len(setup.loops), band)
    return LineSeek(res, verified, history[-1][0], band, len(history), tuple(history), claim)


def _scenario_rounds(
    plant: Plant,
    pool: list[ClosedLoop],
    design: Any,
    verify: Any,
    worst: Any,
    *,
    n_verify: int,
    seed: int,
    max_rounds: int,
    required_yield: float,
) -> tuple[Any, Any, list[ClosedLoop], list[tuple[int, float]]]:
    """The cutting-plane rounds of a line design (:func:`line_seek`, :func:`line_table`).

    Round ``r`` designs on ``pool`` (``design(pool, r)``; ``None``: the added
    drives made the design infeasible, the last verified round stands), plays
    it on ``n_verify`` fresh drives drawn with ``seed + 1000 r`` (``verify``),
    and below ``required_yield`` (by ``k* + 1``) adds the first
    :data:`_ADD_PER_ROUND` drives of ``worst(verified)`` to the pool.

    Returns
    -------
    design, verified, pool, history
        The last verified design and its verification, the pool it was designed
        on, and per round ``(scenario count, fraction by k* + 1)``.
    """
    refs = plant.seek_defaults.references
    history: list[tuple[int, float]] = []
    best: Any = None
    verified: Any = None
    for rnd in range(max_rounds):
        got = design(pool, rnd)
        if got is None:
            pool = pool[: history[-1][0]]
            break
        best = got
        fresh_seed = seed + 1000 * rnd
        fresh = drawn_loops(plant, n_verify, fresh_seed, references=refs)
        verified = verify(fresh, best, fresh_seed)
        history.append((len(pool), float(verified.by_k_star_plus_1)))
        if verified.by_k_star_plus_1 >= required_yield or rnd == max_rounds - 1:
            break
        # a cutting-plane step: few but active drives, so the robust LP stays small
        pool = pool + [fresh[int(i)] for i in worst(verified)[:_ADD_PER_ROUND]]
    return best, verified, pool, history


def _line_claim(
    verified: Any, history: list[tuple[int, float]], n_variants: int, band: float
) -> str:
    """The claim of a line design: the verification's, with what it was designed on."""
    return (
        f"{verified.claim} (fresh drives, seed {verified.seed}; designed on "
        f"{history[-1][0]} scenario drives + {n_variants} variant(s) in the band "
        f"±{band:g}, {len(history)} round(s))"
    )


def seek_yield_on(
    loops: list[ClosedLoop],
    res: Any,
    target: float,
    band: float,
    *,
    seed: int | None = None,
    u_max: float | None = None,
    workers: int = 1,
    scheduler: str | None = None,
) -> SeekYield:
    """:func:`seek_yield` on loops already built (drawn drives, or a plant's variants).

    ``res`` is a feasible :class:`~servoshape.seek.SeekResult`; ``band`` the
    full settle half-band it is counted in; ``seed`` is only reported;
    ``workers`` / ``scheduler`` as in :func:`play_on_loops`.
    """
    R = np.asarray(res.r, dtype=float)
    R = R.reshape(R.shape[0], -1)
    length = int(max(getattr(res, "verify_samples", 0) or 0, 10 * R.shape[0], 2000))
    settle, bad = play_on_loops(
        loops, R, target, band, length, u_max=u_max, workers=workers, scheduler=scheduler
    )
    k = int(res.k_star)
    frac, frac1 = float(np.mean((settle <= k) & ~bad)), float(np.mean((settle <= k + 1) & ~bad))
    claim = f"settles by k* = {k} on {100 * frac:.1f} % of {len(loops)} drawn drives"
    return SeekYield(
        len(loops), seed, k, settle, frac, frac1, int(np.sum(bad)), length, claim, over=bad
    )


def _check_line(
    scenarios: Any, tighten: Any, n_verify: Any, required_yield: Any, max_rounds: Any
) -> None:
    """The parameters of a drive-line design (:func:`line_seek`, :func:`line_table`)."""
    checks = (
        ("scenarios", scenarios, isinstance(scenarios, int) and 0 <= scenarios <= 10_000,
         "an integer in 0..10000"),
        ("tighten", tighten, 0.0 <= tighten < 1.0, "a fraction in [0, 1)"),
        ("n_verify", n_verify, isinstance(n_verify, int) and 1 <= n_verify <= 100_000,
         "an integer in 1..100000"),
        ("required_yield", required_yield, 0.0 < required_yield <= 1.0, "a fraction in (0, 1]"),
        ("max_rounds", max_rounds, isinstance(max_rounds, int) and 1 <= max_rounds <= 20,
         "an integer in 1..20"),
    )  # fmt: skip
    for name, val, ok, rule in checks:
        if not ok:
            msg = f"{name} must be {rule}; got {val!r}"
            raise ParameterError(msg)


def drawn_loops(
    plant: Plant, n: int, seed: int | None, *, references: str | None = None
) -> list[ClosedLoop]:
    """The seek loops of ``n`` drives drawn from ``plant``'s uncertainty set (one per drive).

    Built once, so that many designs (a whole seek table) are played on the
    same drives.

    Raises
    ------
    ParameterError
        The plant has no uncertainty set (see :meth:`Plant.draw`).
    """
    from .seek import plant_seek_setup

    drives = plant.draw(n, seed)
    refs = references or plant.seek_defaults.references
    with one_blas_thread():  # two small expm per drive (see servoshape._blas)
        if plant.controller is not None:
            # what plant_seek_setup builds for a closed loop, without its per-call overhead
            return [
                ClosedLoop.from_plant(d.loop_plant(0), plant.controller, references=refs)
                for d in drives
            ]
        return [plant_seek_setup(d, references=references).loops[0] for d in drives]


def play_on_loops(
    loops: list[ClosedLoop],
    R: Array,
    target: float,
    settle_band: float,
    length: int,
    *,
    u_max: float | None = None,
    workers: int = 1,
    scheduler: str | None = None,
) -> tuple[Array, Array]:
    """Settle sample of each loop for the references ``R`` (then ``r_s``), and its limit check.

    Parameters
    ----------
    loops : list of ClosedLoop
        E.g. :func:`drawn_loops`.
    R : ndarray, shape (M, n_r)
        The designed references; after them each loop holds its residual
        reference (``r1 = target``, ``r2 = 0``).
    target, settle_band : float
        Seek length and settle half-band (output units).
    length : int
        Samples simulated.
    u_max : float, optional
        Plant-input limit.
    workers : int
        Dask worker processes of a local cluster (1: in this process).
    scheduler : str, optional
        A dask scheduler's address (instead of a local cluster).

    Returns
    -------
    settle : ndarray of int, shape (n_loops,)
        :func:`~servoshape.metrics.settle_indices` of each loop
        (:data:`~servoshape.metrics.NEVER` when it does not settle).
    over : ndarray of bool, shape (n_loops,)
        The plant input left ``+-u_max`` (or was not finite).
    """
    check_settle_band(settle_band)
    _check_workers(workers, scheduler)
    if workers > 1 or scheduler is not None:
        from ._dask import dask_map

        parts = dask_map(
            _play_chunk, loops, workers, scheduler, R=np.asarray(R, dtype=float),
            target=float(target), settle_band=float(settle_band), length=int(length),
            u_max=u_max,
        )  # fmt: skip
        if not parts:
            return np.empty(0, dtype=np.int64), np.zeros(0, dtype=bool)
        return np.concatenate([a for a, _ in parts]), np.concatenate([b for _, b in parts])
    settle = np.empty(len(loops), dtype=np.int64)
    bad = np.zeros(len(loops), dtype=bool)
    groups: dict[int, list[int]] = {}
    for i, lp in enumerate(loops):
        groups.setdefault(lp.n_states, []).append(i)
    # drives in chunks: the batch holds (drives, samples, signals), so memory stays bounded
    # whatever --drawn-drives asks for
    per_drive = 8.0 * length * (R.shape[1] + 2 * max((lp.n_states for lp in loops), default=0) + 4)
    chunk = max(1, int(_CHUNK_BYTES // per_drive))
    with one_blas_thread():
        for group in groups.values():
            for c in range(0, len(group), chunk):
                idx = group[c : c + chunk]
                y, u = _simulate_batch([loops[i] for i in idx], R, target, length)
                settle[idx] = settle_indices(y[:, :, 0], target, settle_band, axis=-1)
                if u_max is not None:
                    over = ~np.isfinite(u) | (np.abs(u) > u_max * (1 + 1e-6))
                    bad[idx] = over.reshape(len(idx), -1).any(axis=1)
    return settle, bad


def _play_rows(
    loops: list[ClosedLoop],
    plays: list[tuple[Array, float]],
    settle_band: float,
    u_max: float | None,
) -> tuple[Array, Array]:
    """Settle (rows, loops) and limit check of each ``(R, length)`` played on every loop."""
    settle = np.empty((len(plays), len(loops)), dtype=np.int64)
    over = np.zeros((len(plays), len(loops)), dtype=bool)
    for j, (R, length) in enumerate(plays):
        n = max(2000, 10 * R.shape[0])
        settle[j], over[j] = play_on_loops(loops, R, length, settle_band, n, u_max=u_max)
    return settle, over


def _play_chunk(loops: list[ClosedLoop], **kw: Any) -> tuple[Array, Array]:
    """:func:`play_on_loops` of one chunk, in a dask worker."""
    return play_on_loops(loops, **kw)


def _check_workers(workers: Any, scheduler: Any) -> None:
    if not (isinstance(workers, int) and not isinstance(workers, bool) and 1 <= workers <= 256):
        msg = f"workers must be an integer in 1..256 (dask processes); got {workers!r}"
        raise ParameterError(msg)
    if scheduler is not None and not (isinstance(scheduler, str) and scheduler.strip()):
        msg = (
            f"scheduler must be a dask scheduler address such as tcp://host:8786; got {scheduler!r}"
        )
        raise ParameterError(msg)


def _simulate_batch(
    loops: list[ClosedLoop], R: Array, target: float, length: int
) -> tuple[Array, Array]:
    """``y`` (n, length, n_y) and ``u`` (n, length, n_u) of loops of one state dimension.

    Each loop gets ``R`` then its residual reference ``r_s`` (what
    :meth:`ClosedLoop.simulate` plays), all through the one engine
    (:func:`servoshape.sim.simulate_many`).
    """
    n_r = R.shape[1]
    U = np.empty((len(loops), length, n_r))
    m = min(R.shape[0], length)
    U[:, :m] = R[:m]
    U[:, m:] = np.stack([lp.residual(target) for lp in loops])[:, None, :]
    Y = simulate_many([lp.model for lp in loops], U)
    ny, nu = loops[0].n_y, loops[0].n_u
    return Y[:, :, :ny], Y[:, :, ny : ny + nu]


@dataclass(frozen=True)
class TableYield:
    """How a seek table does on drawn drives: its rows played on every drive.

    Attributes
    ----------
    n_drives : int
        Number of drawn drives.
    seed : int or None
        The draw's seed.
    rows : ndarray of int, shape (R,)
        Table rows played (every row of a short table, else ``max_rows``
        spread over the lengths, the shortest and the longest included).
    k_star : ndarray of int, shape (R,)
        The rows' claimed settle samples.
    settle : ndarray of int, shape (R, n_drives)
        Settle sample of each row on each drive (:data:`~servoshape.metrics.NEVER`: never).
    over : ndarray of bool, shape (R, n_drives)
        The plant input left ``+-u_max`` (a miss: the amplifier would clip).
    by_k_star_plus_1 : float
        Fraction of rows x drives settled by ``k* + 1`` inside the limit.
    worst_row : int
        The row (table index) with the smallest such fraction.
    worst_row_yield : float
        That fraction.
    claim : str
        ``"rows settle by k*+1 on X % of R rows x N drawn drives"``.
    """

    n_drives: int
    seed: int | None
    rows: Array = field(repr=False)
    k_star: Array = field(repr=False)
    settle: Array = field(repr=False)
    over: Array = field(repr=False)
    by_k_star_plus_1: float
    worst_row: int
    worst_row_yield: float
    claim: str

    def misses(self) -> Array:
        """bool (R, n_drives): the row did not settle by ``k* + 1`` on the drive, or clipped."""
        miss: Array = (self.settle > self.k_star[:, None] + 1) | self.over
        return miss

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {
            "n_drives": self.n_drives,
            "seed": self.seed,
            "rows_verified": self.rows.tolist(),
            "by_k_star_plus_1": self.by_k_star_plus_1,
            "worst_row": self.worst_row,
            "worst_row_yield": self.worst_row_yield,
            "u_violations": int(np.sum(self.over)),
            "claim": self.claim,
        }


def table_yield(
    loops: list[ClosedLoop],
    table: Any,
    settle_band: float,
    *,
    u_max: float | None = None,
    max_rows: int = 64,
    seed: int | None = None,
    workers: int = 1,
    scheduler: str | None = None,
) -> TableYield:
    """Play the rows of a seek table on drawn drives (:func:`drawn_loops`) and count.

    Each row's reference (``M`` samples, then each loop's residual) is
    simulated on every loop for ``max(2000, 10 M)`` samples; the row settles
    on a drive by the one settle rule in the full ``settle_band``.

    Parameters
    ----------
    loops : list of ClosedLoop
        The drawn drives' seek loops.
    table : SeekTable
        A table whose rows are all feasible.
    settle_band : float
        Settle half-band (output units, > 0).
    u_max : float, optional
        Plant-input limit checked on every drive.
    max_rows : int
        Rows played at most (>= 2).
    seed : int, optional
        The draw's seed (reported).
    workers, scheduler
        As in :func:`play_on_loops` (one cluster for every row).

    Returns
    -------
    TableYield
    """
    from .metrics import NEVER

    check_settle_band(settle_band)
    if not (isinstance(max_rows, int) and max_rows >= 2):
        msg = f"max_rows must be an integer >= 2; got {max_rows!r}"
        raise ParameterError(msg)
    ks = np.asarray(table.k_star)
    if np.any(ks == NEVER):
        msg = "table: every row must be feasible before it is played on drawn drives"
        raise ParameterError(msg)
    order = np.argsort(np.abs(np.asarray(table.lengths, dtype=float)), kind="stable")
    if order.size > max_rows:
        pick = np.unique(np.rint(np.linspace(0, order.size - 1, max_rows)).astype(int))
        order = order[pick]
    rows = np.sort(order)
    refs = [np.asarray(table.r[i], dtype=float) for i in rows]
    plays = [(R.reshape(R.shape[0], -1), float(table.lengths[i])) for R, i in zip(refs, rows)]
    _check_workers(workers, scheduler)
    if workers > 1 or scheduler is not None:
        from ._dask import dask_map

        parts = dask_map(
            _play_rows, loops, workers, scheduler, plays=plays, settle_band=float(settle_band),
            u_max=u_max,
        )  # fmt: skip
        settle = np.concatenate([a for a, _ in parts], axis=1)
        over = np.concatenate([b for _, b in parts], axis=1)
    else:
        settle, over = _play_rows(loops, plays, float(settle_band), u_max)
    ok = (settle <= ks[rows][:, None] + 1) & ~over
    per_row = ok.mean(axis=1)
    w = int(np.argmin(per_row))
    frac = float(ok.mean())
    claim = (
        f"rows settle by k*+1 on {100 * frac:.1f} % of {rows.size} rows x {len(loops)} drawn "
        f"drives (worst row: length {float(table.lengths[rows[w]]):g}, "
        f"{100 * float(per_row[w]):.1f} %)"
    )
    return TableYield(
        len(loops), seed, rows, ks[rows], settle, over, frac, int(rows[w]),
        float(per_row[w]), claim,
    )  # fmt: skip


@dataclass(frozen=True)
class LineTable:
    """A seek table designed on scenario drives and verified on fresh ones.

    Attributes
    ----------
    table : SeekTable
        The design (``models``: the variants and the scenario drives).
    verified : TableYield
        The last round's verification, on drives no round designed on.
    models : list of ClosedLoop
        The loops the rows were designed for beyond the nominal one (variants,
        then scenario drives): a firmware export designs with these.
    scenarios : int
        Scenario drives of the final design.
    design_band : float
        The tightened half-band the rows settle in (output units).
    rounds : int
        Design rounds run.
    history : tuple of (int, float)
        Per round: scenario count and the fresh drives' fraction settled by ``k* + 1``.
    claim : str
        What the verification supports, with the drives it was verified on.
    """

    table: Any
    verified: TableYield
    models: list[ClosedLoop] = field(repr=False)
    scenarios: int
    design_band: float
    rounds: int
    history: tuple[tuple[int, float], ...]
    claim: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return _rounds_dict(self)


def line_table(
    plant: str | Plant,
    lengths: Any,
    settle_band: float,
    *,
    scenarios: int = 8,
    tighten: float = 0.2,
    n_verify: int = 1000,
    seed: int = 0,
    required_yield: float = 0.99,
    max_rounds: int = 2,
    max_rows: int = 64,
    setup: Any = None,
    workers: int = 1,
    scheduler: str | None = None,
    **table_options: Any,
) -> LineTable:
    """One seek table for a drive line: rows designed on scenario drives, verified on fresh ones.

    :func:`line_seek` for a whole table: every row is designed for the
    plant's variants and ``scenarios`` drawn drives at once
    (:func:`~servoshape.seek.seek_table` with ``models``) in the band
    ``(1 - tighten) * settle_band``, then played on ``n_verify`` fresh drives
    (:func:`table_yield`, the full band).  Below ``required_yield`` (rows x
    drives by ``k* + 1``) the 8 drives that missed on most rows join the
    scenarios and the table is designed again, at most ``max_rounds``
    rounds.  The scenario count is empirical; the claim is the verification's.

    Parameters
    ----------
    plant : str or Plant
        A plant (file) with an ``[uncertainty]`` set.
    lengths : array_like, shape (L,)
        Seek lengths (output units).
    settle_band : float
        Settle half-band (output units, > 0).
    scenarios, tighten, n_verify, seed, required_yield, max_rounds
        As in :func:`line_seek`.
    max_rows : int
        Rows played on the fresh drives at most (see :func:`table_yield`).
    setup : PlantSeek, optional
        The seek set-up (default ``plant_seek_setup(plant, robust=True)``).
    workers, scheduler
        Where the fresh drives are played (:func:`table_yield`).
    **table_options
        Options of :func:`~servoshape.seek.seek_table` (``u_max``, horizons, ``energy``).

    Returns
    -------
    LineTable

    Raises
    ------
    ParameterError
        A parameter out of range, a plant without an uncertainty set, or a
        row no reference settles on every scenario drive.

    Examples
    --------
    >>> import dataclasses
    >>> from servoshape.plants.files import EXAMPLE_DRIVE, load_plant_file
    >>> from servoshape.plants.uncertainty import Scatter, UncertaintySet
    >>> line = dataclasses.replace(
    ...     load_plant_file(EXAMPLE_DRIVE),
    ...     uncertainty=UncertaintySet(gain=Scatter("normal", 0.01, relative=True)))
    >>> lt = line_table(line, [5.0], 0.05, scenarios=2, n_verify=20, max_rounds=1,
    ...                 u_max=1.0, control_horizon=60, energy=False)
    >>> lt.verified.n_drives, lt.rounds, lt.table.models  # 3 variants + 2 scenario drives
    (20, 1, 5)
    """
    from .metrics import NEVER
    from .seek import plant_seek_setup, seek_table

    p = resolve_plant(plant)
    check_settle_band(settle_band)
    _check_line(scenarios, tighten, n_verify, required_yield, max_rounds)
    if setup is None:
        setup = plant_seek_setup(p, robust=True)
    refs = p.seek_defaults.references
    band = float(settle_band) * (1.0 - float(tighten))
    u_lim = table_options.get("u_max", setup.options.get("u_max"))
    loop, variants = setup.loops[0], list(setup.loops[1:])
    pool = drawn_loops(p, scenarios, seed + 1, references=refs) if scenarios else []

    def design(pool: list[ClosedLoop], rnd: int) -> Any:
        tab = seek_table(loop, lengths, band, models=variants + pool, **table_options)
        bad = np.flatnonzero(tab.k_star == NEVER)
        if bad.size and rnd:
            # the added drives make a row infeasible: the last verified round stands (it
            # missed the yield; the caller says so)
            return None
        if bad.size:
            msg = (
                f"scenario table: row {int(bad[0])} (length {float(tab.lengths[bad[0]]):g}) "
                f"does not settle the {len(pool)} scenario drives and {len(setup.loops)} "
                f"variant(s) within the tightened band {band:g}; pass a smaller tighten, a "
                "wider settle band, a longer control horizon or a narrower uncertainty set"
            )
            raise ParameterError(msg)
        return tab

    def verify(fresh: list[ClosedLoop], tab: Any, fresh_seed: int) -> TableYield:
        return table_yield(
            fresh, tab, float(settle_band), u_max=u_lim, max_rows=max_rows, seed=fresh_seed,
            workers=workers, scheduler=scheduler,
        )  # fmt: skip

    def worst(verified: TableYield) -> Array:
        # the drives that missed on most rows first
        count = verified.misses().sum(axis=0)
        order: Array = np.argsort(-count, kind="stable")
        out: Array = order[count[order] > 0]
        return out

    tab, verified, pool, history = _scenario_rounds(
        p, pool, design, verify, worst, n_verify=n_verify, seed=seed, max_rounds=max_rounds,
        required_yield=required_yield,
    )  # fmt: skip
    claim = _line_claim(verified, history, len(setup.loops), band)
    return LineTable(
        tab, verified, variants + pool, history[-1][0], band, len(history), tuple(history),
        claim,
    )  # fmt: skip


def _check_tighten(tighten: Any) -> None:
    if not (isinstance(tighten, float | int) and 0.0 <= tighten < 1.0):
        msg = (
            f"tighten must be a fraction in [0, 1) of the settle band; got {tighten!r}; pass "
            "e.g. 0.2 (the design keeps 20 % of the band as margin)"
        )
        raise ParameterError(msg)


@dataclass(frozen=True)
class MarginSeek:
    """A seek designed for every plant variant with a band margin, verified on each.

    Attributes
    ----------
    result : SeekResult
        The design: one reference for every variant at once, settling in
        ``design_band``.
    variants : SeekYield or None
        The design played on every variant (in order) in the full
        ``settle_band``; ``None`` when the design is infeasible.
    settle_band, design_band : float
        The band the claim is made in and the tightened band designed in
        (output units).
    tighten : float
        ``1 - design_band / settle_band``.
    late : ndarray of int
        Variants that settle after ``k*`` or leave ``+-u_max``.
    claim : str
        What the verification supports, with the variants it ran on.
    """

    result: Any
    variants: SeekYield | None
    settle_band: float
    design_band: float
    tighten: float
    late: Array = field(repr=False)
    claim: str

    @property
    def ok(self) -> bool:
        """Feasible, and every variant settled by ``k*`` inside the limit."""
        return bool(self.result.feasible and self.variants is not None and self.late.size == 0)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (the ``robust`` block of ``servoshape seek --robust``)."""
        v = self.variants
        return {
            "models": None if v is None else v.n_drives,
            "settle_band": self.settle_band,
            "design_band": self.design_band,
            "tighten": self.tighten,
            "settle": None if v is None else settle_json(v.settle),
            "late_variants": self.late.tolist(),
            "claim": self.claim,
        }


def seek_with_margin(
    setup: Any,
    target: float,
    *,
    settle_band: float | None = None,
    tighten: float = 0.2,
    **run_options: Any,
) -> MarginSeek:
    """One seek reference for every variant of a set-up, with a margin, verified on each.

    The reference is designed for all of ``setup.loops`` at once in the band
    ``(1 - tighten) * settle_band`` -- the margin for a drive that is not
    exactly any variant -- and then simulated on each variant in the full
    band (:func:`seek_yield_on`); ``late`` names the variants that settle
    after ``k*``.  ``servoshape seek --robust`` and the sweep's ``seek`` task
    with ``robust = true`` run it.

    Parameters
    ----------
    setup : PlantSeek
        :func:`~servoshape.seek.plant_seek_setup` with ``robust=True``.
    target : float
        Seek length (output units).
    settle_band : float, optional
        Full settle half-band (default: the set-up's).
    tighten : float
        Band fraction kept as margin, in [0, 1).
    **run_options
        Options of :meth:`PlantSeek.run <servoshape.seek.PlantSeek.run>` (``k_star``,
        ``solver``, ``smoothing``, ...).

    Returns
    -------
    MarginSeek

    Examples
    --------
    >>> from servoshape.plants.files import EXAMPLE_DRIVE
    >>> from servoshape.seek import plant_seek_setup
    >>> ps = plant_seek_setup(str(EXAMPLE_DRIVE), robust=True)
    >>> rs = seek_with_margin(ps, 10.0, progress=False)
    >>> rs.ok, rs.variants.n_drives, rs.design_band == 0.8 * rs.settle_band
    (True, 3, True)
    """
    _check_tighten(tighten)
    eps = setup.band(settle_band)
    band = eps * (1.0 - float(tighten))
    res = setup.run(target, band, **run_options)
    if not (res.feasible and res.k_star is not None):
        claim = f"infeasible in the design band ±{band:g}: {res.diagnosis or res.status}"
        return MarginSeek(res, None, eps, band, float(tighten), np.zeros(0, dtype=int), claim)
    u_max = run_options.get("u_max", setup.options.get("u_max"))
    v = seek_yield_on(list(setup.loops), res, float(target), eps, u_max=u_max)
    late = np.flatnonzero((v.settle > v.k_star) | v.over)
    claim = (
        f"designed for the {v.n_drives} variant(s) at once in ±{band:g}; settles by "
        f"k* = {v.k_star} in ±{eps:g} on {v.n_drives - late.size} of them"
    )
    return MarginSeek(res, v, eps, band, float(tighten), late, claim)
