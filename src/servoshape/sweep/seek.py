"""Task kind ``seek``: a closed-/open-loop seek reference by :func:`servoshape.seek.seek`."""

from __future__ import annotations

__all__ = ["SeekParams"]

import functools
import math
from typing import Any, Literal

import numpy as np
import pydantic

from ._plant import check_plant
from .registry import Params, TaskContext, register_task_kind


@functools.lru_cache(maxsize=128)
def _seek_loop(plant: str, variant: int) -> Any:
    """The :class:`~servoshape.seek.ClosedLoop` of one plant variant, built once per process.

    A plant with a baseline controller gives the closed loop of eq. (1)-(9)
    with the references ``plant.extras["seek_references"]`` (default
    ``"r1"``, the set point, as in the paper's HDD study); a plant without one
    gives the open loop (``C = 0``, the reference is the plant input).  The
    model is exact ZOH at the controller period ``plant.dt``.  This is what
    ``servoshape seek --plant`` builds.
    """
    from ..plants import get_plant
    from ..seek import ClosedLoop

    p = get_plant(plant)
    G = p.discrete(variant, dt=p.dt)
    if p.controller is None:
        return ClosedLoop.from_plant(G)
    refs = str(p.extras.get("seek_references", "r1"))
    return ClosedLoop.from_plant(G, p.controller, references=refs)


def _seek_loops(plant: str, variant: int, robust: bool) -> tuple[Any, list[Any]]:
    """Nominal loop and the further models (every other variant when ``robust``)."""
    from ..plants import get_plant

    nominal = _seek_loop(plant, variant)
    if not robust:
        return nominal, []
    n = get_plant(plant).n_variants
    return nominal, [_seek_loop(plant, i) for i in range(n) if i != variant]


class SeekParams(Params):
    """Parameters of the ``seek`` kind: a closed-loop seek designed by :func:`servoshape.seek.seek`.

    ``plant`` with a baseline controller (``boettcher2012``, ``nss-v1``, ...)
    is seeked in closed loop (the set point ``r1`` is shaped); a plant
    without one (``zhou2005``, ``nss-v2-seek``) in open loop (the plant input
    is the reference).  ``distance`` is the target (tracks), ``settle_band``
    the half-width ``eps`` of the settle band (tracks), ``u_max`` /
    ``du_max`` the limits on the plant input and its rate per sample (plant
    input units, e.g. DAC; ``u_max`` defaults to the plant's
    ``limits["u_max"]``).  ``k_star = None`` is the minimum-time design
    (LP bisection), an integer a fixed settle sample; both end with the
    minimum-energy QP.  ``horizon`` (N) and ``control_horizon`` (M) default
    to :func:`~servoshape.seek.seek`'s automatic choice; ``boettcher2012``
    recommends ``horizon = 300``, ``control_horizon = 100``
    (``extras["seek_horizon"]``).  ``robust = true`` constrains every plant
    variant with one reference (``variant`` is the nominal model whose
    response is reported).  Times are samples of the controller period
    ``plant.dt``.
    """

    plant: str = "boettcher2012"
    variant: int = 0
    distance: float
    settle_band: float = pydantic.Field(gt=0)
    u_max: float | None = pydantic.Field(default=None, gt=0)
    du_max: float | None = pydantic.Field(default=None, gt=0)
    k_star: int | None = pydantic.Field(default=None, ge=0)
    horizon: int | None = pydantic.Field(default=None, ge=1)
    control_horizon: int | None = pydantic.Field(default=None, ge=1)
    robust: bool = False
    solver: Literal["auto", "highs", "daqp", "piqp", "clarabel", "cvxpy"] = "auto"

    @pydantic.model_validator(mode="after")
    def _check(self) -> SeekParams:
        check_plant(self.plant, self.variant)
        if not math.isfinite(self.distance):
            raise ValueError(f"distance must be finite (tracks); got {self.distance}")
        from ..plants import get_plant

        if self.u_max is None and "u_max" not in get_plant(self.plant).limits:
            msg = (
                f"u_max is required: plant {self.plant!r} has no 'u_max' in its limits; "
                "set u_max (plant input units) in [options]"
            )
            raise ValueError(msg)
        N, M = self.horizon, self.control_horizon
        if N is not None and M is not None and N < M:
            msg = (
                f"horizon N={N} must be >= control_horizon M={M}; lengthen horizon or "
                "shorten control_horizon"
            )
            raise ValueError(msg)
        if N is not None and self.k_star is not None and self.k_star >= N:
            msg = f"k_star={self.k_star} must be below horizon N={N}; lengthen horizon"
            raise ValueError(msg)
        return self


def _int_or(v: int | None, missing: int = -1) -> int:
    return missing if v is None else int(v)


@register_task_kind(
    "seek",
    SeekParams,
    [
        "feasible",
        "k_star_used",
        "k_star_minimal",
        "settle_samples",
        "settle_ms",
        "worst_settle_samples",
        "energy",
        "peak_u",
        "solve_ms",
        "solver_used",
        "seek_status",
        "blocking",
        "horizon_used",
        "control_horizon_used",
        "n_models",
    ],
    description="closed-/open-loop seek reference by LP bisection + QP (servoshape.seek)",
)
def _seek_task(p: SeekParams, ctx: TaskContext) -> dict[str, Any]:
    """One seek; an infeasible design is a result (``feasible = False``), not an error.

    Integers that do not exist (no ``k*``, never settles) are ``-1``, floats
    ``NaN``; ``peak_u`` is the largest ``|u_G|`` over every model;
    ``blocking`` names the blocking constraint group when infeasible.
    """
    from ..plants import get_plant
    from ..seek import seek

    plant = get_plant(p.plant)
    loop, models = _seek_loops(p.plant, p.variant, p.robust)
    u_max = p.u_max if p.u_max is not None else plant.limits["u_max"]
    res = seek(
        loop,
        p.distance,
        p.settle_band,
        u_max=u_max,
        du_max=p.du_max,
        k_star=p.k_star,
        horizon=p.horizon,
        control_horizon=p.control_horizon,
        solver=p.solver,
        models=models or None,
    )
    settle = _int_or(res.settle_samples)
    u_all = res.model_u if res.model_u.size else res.u
    return {
        "feasible": bool(res.feasible),
        "k_star_used": _int_or(res.k_star),
        "k_star_minimal": bool(res.k_star_minimal),
        "settle_samples": settle,
        "settle_ms": settle * plant.dt * 1e3 if settle >= 0 else math.nan,
        "worst_settle_samples": _int_or(res.worst_settle_samples),
        "energy": float(res.energy) if res.feasible else math.nan,
        "peak_u": float(np.max(np.abs(u_all))) if u_all.size else math.nan,
        "solve_ms": float(res.solve_ms),
        "solver_used": res.solver,
        "seek_status": res.status,
        "blocking": res.blocking or "",
        "horizon_used": int(res.horizon),
        "control_horizon_used": int(res.control_horizon),
        "n_models": 1 + len(models),
    }
