"""Task kind ``seek``: a closed-/open-loop seek reference by :func:`servoshape.seek.seek`."""

from __future__ import annotations

__all__ = ["SeekParams"]

import functools
import math
from typing import Any

import numpy as np
import pydantic

from ..errors import ParameterError
from ..metrics import NEVER
from ..seek.solvers import SolverName
from ._plant import check_plant
from .registry import Params, TaskContext, register_task_kind


@functools.lru_cache(maxsize=128)
def _setup(
    plant: str,
    variant: int,
    robust: bool,
    u_max: float | None,
    du_max: float | None,
    settle_band: float,
    horizon: int | None,
    control_horizon: int | None,
) -> Any:
    """The plant's seek set-up (:func:`servoshape.seek.plant_seek_setup`), built once per process.

    The same set-up ``servoshape seek --plant``, ``compare`` and the studies
    use: the plant's limits, horizons and references unless a task option
    overrides them.
    """
    from ..seek import plant_seek_setup

    return plant_seek_setup(
        plant,
        variant=variant,
        robust=robust,
        u_max=u_max,
        du_max=du_max,
        settle_band=settle_band,
        horizon=horizon,
        control_horizon=control_horizon,
    )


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
    to the plant's seek set-up (``Plant.seek_defaults``; ``boettcher2012``:
    ``N = 300``, ``M = 100``), else :func:`~servoshape.seek.seek`'s automatic
    choice.  ``smoothing`` is the reference-smoothness weight of
    :func:`~servoshape.seek.seek`.  ``robust = true`` designs one reference
    for every plant variant in the band tightened by ``tighten`` and plays it
    on each variant in the full band (:func:`servoshape.drive_yield.seek_with_margin`,
    as ``servoshape seek --robust``; ``variant`` is the nominal model whose
    response is reported).  ``uncertainty = true`` is the drive-line design
    of ``servoshape seek --uncertainty``
    (:func:`servoshape.drive_yield.line_seek`: ``scenarios`` drawn drives,
    verified on ``drawn_drives`` fresh ones, ``rounds`` rounds towards
    ``required_yield``, draws from ``seed``).  The ``verified_*`` outputs
    say what the design was verified on.  Times are samples of the
    controller period ``plant.dt``.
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
    tighten: float = pydantic.Field(default=0.2, ge=0, lt=1)
    uncertainty: bool = False
    scenarios: int = pydantic.Field(default=8, ge=0, le=10_000)
    drawn_drives: int = pydantic.Field(default=1000, ge=1, le=100_000)
    rounds: int = pydantic.Field(default=4, ge=1, le=20)
    required_yield: float = pydantic.Field(default=0.99, gt=0, le=1)
    seed: int = pydantic.Field(default=0, ge=0, lt=2**32)
    solver: SolverName = "auto"
    smoothing: float = pydantic.Field(default=0.1, ge=0)

    @pydantic.model_validator(mode="after")
    def _check(self) -> SeekParams:
        check_plant(self.plant, self.variant)
        if not math.isfinite(self.distance):
            raise ValueError(f"distance must be finite (tracks); got {self.distance}")
        from ..plants import resolve_plant

        if self.uncertainty and self.k_star is not None:
            msg = "uncertainty = true designs the minimum time; drop k_star"
            raise ValueError(msg)
        plant = resolve_plant(self.plant)
        if self.uncertainty and plant.uncertainty is None:
            msg = (
                f"uncertainty = true needs a plant with an [uncertainty] set; plant "
                f"{self.plant!r} declares none (servoshape plant fit writes one)"
            )
            raise ValueError(msg)
        if plant.seek_defaults.u_max is None and self.u_max is None:
            msg = (
                f"u_max is required: plant {self.plant!r} has no u_max in its seek set-up; "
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


def _no_design(p: SeekParams, setup: Any, reason: str, ver: dict[str, Any]) -> dict[str, Any]:
    """The row of a task whose design does not exist (the drive-line design refused)."""
    return {
        "feasible": False,
        "k_star_used": NEVER,
        "k_star_minimal": False,
        "settle_samples": NEVER,
        "settle_ms": math.nan,
        "worst_settle_samples": NEVER,
        "energy": math.nan,
        "peak_u": math.nan,
        "solve_ms": math.nan,
        "solver_used": "",
        "seek_status": "infeasible",
        "blocking": reason,
        "horizon_used": NEVER,
        "control_horizon_used": NEVER,
        "n_models": len(setup.loops) + p.scenarios,
        "r_hf": math.nan,
        "overshoot": math.nan,
        **ver,
        "design_band": p.settle_band * (1.0 - p.tighten),
        "verified_on": "drawn drives",
        "verified_drives": 0,
    }


def _int_or(v: int | None, missing: int = NEVER) -> int:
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
        "r_hf",
        "overshoot",
        "design_band",
        "verified_on",
        "verified_drives",
        "verified_by_k_star",
        "verified_by_k_star_plus_1",
    ],
    # 2: NEVER (was -1) for a missing k* / settle sample; 3: robust keeps a band margin
    # (tighten) and is verified on every variant, uncertainty = the drive-line design
    version=3,
    description="closed-/open-loop seek reference by LP bisection + QP (servoshape.seek)",
)
def _seek_task(p: SeekParams, ctx: TaskContext) -> dict[str, Any]:
    """One seek; an infeasible design is a result (``feasible = False``), not an error.

    Integers that do not exist (no ``k*``, never settles) are
    :data:`servoshape.metrics.NEVER` (the worst value under ``max``/``sort``;
    ``-1`` before kind version 2), floats ``NaN``; ``peak_u`` is the largest
    ``|u_G|`` over every model; ``blocking`` names the blocking constraint
    group when infeasible.
    """
    setup = _setup(
        p.plant,
        p.variant,
        p.robust or p.uncertainty,
        p.u_max,
        p.du_max,
        p.settle_band,
        p.horizon,
        p.control_horizon,
    )
    run_kw: dict[str, Any] = {
        "k_star": p.k_star,
        "solver": p.solver,
        "smoothing": p.smoothing,
        "progress": False,
    }
    # what the design was verified on: nothing beyond its model, every variant, drawn drives
    ver: dict[str, Any] = {
        "design_band": float(p.settle_band),
        "verified_on": "model",
        "verified_drives": 1,
        "verified_by_k_star": math.nan,
        "verified_by_k_star_plus_1": math.nan,
    }
    vy: Any = None
    if p.uncertainty:
        from ..drive_yield import line_seek

        try:
            line = line_seek(
                p.plant, p.distance, p.settle_band, scenarios=p.scenarios, tighten=p.tighten,
                n_verify=p.drawn_drives, seed=p.seed, required_yield=p.required_yield,
                max_rounds=p.rounds, setup=setup, **run_kw,
            )  # fmt: skip
        except ParameterError as exc:
            # the options were validated above: what is left is "no reference settles the
            # scenario drives" -- an infeasible design, stored as a result, not a failure
            return _no_design(p, setup, str(exc), ver)
        res, vy = line.result, line.verified
        ver.update(design_band=p.settle_band * (1.0 - p.tighten), verified_on="drawn drives")
    elif p.robust and len(setup.loops) > 1:
        from ..drive_yield import seek_with_margin

        rob = seek_with_margin(setup, p.distance, tighten=p.tighten, **run_kw)
        res, vy = rob.result, rob.variants
        ver.update(design_band=rob.design_band, verified_on="variants")
    else:
        res = setup.run(p.distance, **run_kw)
    if vy is not None:
        ver.update(
            verified_drives=vy.n_drives,
            verified_by_k_star=vy.by_k_star,
            verified_by_k_star_plus_1=vy.by_k_star_plus_1,
        )
    models = setup.loops[1:]
    settle = _int_or(res.settle_samples)
    u_all = res.model_u if res.model_u.size else res.u
    return {
        "feasible": bool(res.feasible),
        "k_star_used": _int_or(res.k_star),
        "k_star_minimal": bool(res.k_star_minimal),
        "settle_samples": settle,
        "settle_ms": settle * setup.dt * 1e3 if settle != NEVER else math.nan,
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
        "r_hf": float(res.r_hf) if res.r_hf is not None else math.nan,
        "overshoot": float(res.overshoot) if res.overshoot is not None else math.nan,
        **ver,
    }
