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

Wiring (not done here): ``servoshape seek --plant FILE --uncertainty`` would
call ``seek_yield(plant, result, target, band, n=1000, seed=0)`` after the
design and add ``result.to_dict()`` as ``"drawn_drives"`` to its JSON and the
claim to its human output.
"""

from __future__ import annotations

__all__ = ["SeekYield", "drawn_loops", "play_on_loops", "seek_yield"]

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ParameterError
from .metrics import settle_indices, settle_json
from .plants import Plant, resolve_plant
from .seek import ClosedLoop
from .sim import simulate_many

Array = np.ndarray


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
        Fraction of the drives settled by ``k*`` and by ``k* + 1``.
    u_violations : int
        Drives whose plant input leaves ``+-u_max`` (0 without a limit).
    samples : int
        Length of each simulation.
    claim : str
        ``"settles by k* = K on X % of N drawn drives"``.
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
    _check_band(settle_band)
    loops = drawn_loops(p, n, seed, references=references)
    R = np.asarray(result.r, dtype=float)
    R = R.reshape(R.shape[0], -1)
    length = int(max(getattr(result, "verify_samples", 0) or 0, 10 * R.shape[0], 2000))
    limit = p.seek_defaults.u_max if u_max is None else u_max
    settle, bad = play_on_loops(loops, R, target, settle_band, length, u_max=limit)
    k = int(result.k_star)
    frac = float(np.mean(settle <= k))
    frac1 = float(np.mean(settle <= k + 1))
    claim = f"settles by k* = {k} on {100 * frac:.1f} % of {len(loops)} drawn drives"
    return SeekYield(len(loops), seed, k, settle, frac, frac1, int(np.sum(bad)), length, claim)


def _check_band(settle_band: float) -> None:
    if not (np.isfinite(settle_band) and settle_band > 0):
        msg = f"settle_band: must be finite and > 0 (output units), got {settle_band!r}"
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

    Returns
    -------
    settle : ndarray of int, shape (n_loops,)
        :func:`~servoshape.metrics.settle_indices` of each loop
        (:data:`~servoshape.metrics.NEVER` when it does not settle).
    over : ndarray of bool, shape (n_loops,)
        The plant input left ``+-u_max`` (or was not finite).
    """
    _check_band(settle_band)
    settle = np.empty(len(loops), dtype=np.int64)
    bad = np.zeros(len(loops), dtype=bool)
    groups: dict[int, list[int]] = {}
    for i, lp in enumerate(loops):
        groups.setdefault(lp.n_states, []).append(i)
    for idx in groups.values():
        y, u = _simulate_batch([loops[i] for i in idx], R, target, length)
        settle[idx] = settle_indices(y[:, :, 0], target, settle_band, axis=-1)
        if u_max is not None:
            over = ~np.isfinite(u) | (np.abs(u) > u_max * (1 + 1e-6))
            bad[idx] = over.reshape(len(idx), -1).any(axis=1)
    return settle, bad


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
