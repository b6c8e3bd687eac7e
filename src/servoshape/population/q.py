"""One ``Q`` filter for a drive population: designed on drawn loops, verified on fresh ones."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._dask import dask_map
from ..budget import check_count
from ..errors import ParameterError, check_finite

Array = np.ndarray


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
    from ..loopshape.kernel import PESModel as _PESModel
    from ..qopt import _loop_parts, optimise_q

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
        parts = dask_map(_q_chunk, fresh, n_w, scheduler, oq=oq, f=pes.f, phi_d=phi_d)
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
