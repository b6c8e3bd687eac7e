"""Task kind ``profile``: a time-optimal seek profile (optionally shaped) and its residual."""

from __future__ import annotations

__all__ = ["ProfileParams"]

import math
from typing import Any, Literal

import numpy as np
import pydantic

from ..errors import ParameterError
from ._plant import check_plant, plant_model, simulate_siso
from ._plant import settle as _settle
from .registry import Params, TaskContext, register_task_kind


class ProfileParams(Params):
    """Parameters of the ``profile`` kind: a time-optimal seek and its residual on a plant.

    The profile is built in the plant's samples units (``dt = 1``: distance
    in tracks, ``a_max`` in A, ``v_max`` in tracks/sample, ``gain`` in
    tracks/sample^2/A; defaults from the plant's ``limits``) with
    :func:`servoshape.profiles.time_optimal_profile`, then applied to the
    plant variant (exact ZOH at the plant's input rate) followed by
    ``tail`` samples of zero input; the residual is the position error
    after the command ends: ``overshoot`` (beyond the target, tracks),
    ``settle_samples`` (after the command until ``|error| <= settle_band``
    for good) and ``residual``, the peak ``|error|`` from ``residual_delay``
    samples after the command on (the plant's low-frequency section lags the
    rigid body, so the first samples mostly measure that lag).  ``shaper``
    is a :func:`servoshape.shapers.parse_shaper_spec` string with FREQ in Hz
    (e.g. ``"zvd:974:0.7+zv:1623:0.08"``), designed at the plant's input
    sample period and convolved with the profile.
    """

    plant: str = "zhou2005"
    variant: int = 0
    distance: float
    method: Literal["optimal", "zhou2005"] = "optimal"
    a_max: float | None = pydantic.Field(default=None, gt=0)
    v_max: float | None = pydantic.Field(default=None, gt=0)
    gain: float | None = pydantic.Field(default=None, gt=0)
    tail: int = pydantic.Field(default=500, ge=2)
    settle_band: float = pydantic.Field(default=0.05, gt=0)
    residual_delay: int = pydantic.Field(default=50, ge=0)
    shaper: str | None = None

    @pydantic.model_validator(mode="after")
    def _check(self) -> ProfileParams:
        check_plant(self.plant, self.variant)
        if not math.isfinite(self.distance):
            raise ValueError(f"distance must be finite; got {self.distance}")
        if self.residual_delay >= self.tail:
            msg = (
                f"residual_delay ({self.residual_delay} samples) must be below tail "
                f"({self.tail} samples); lengthen tail or shorten residual_delay"
            )
            raise ValueError(msg)
        from ..plants import get_plant

        if self.shaper is not None:
            from ..shapers import parse_shaper_spec

            try:
                parse_shaper_spec(self.shaper, get_plant(self.plant).input_dt)
            except ParameterError as exc:
                raise ValueError(str(exc)) from exc
        lim = get_plant(self.plant).limits
        for key, name in (("u_max", "a_max"), ("v_max", "v_max"), ("accel_gain", "gain")):
            if getattr(self, name) is None and key not in lim:
                msg = (
                    f"{name} is required: plant {self.plant!r} has no {key!r} in its limits; "
                    f"set {name} in [options]"
                )
                raise ValueError(msg)
        return self


@register_task_kind(
    "profile",
    ProfileParams,
    [
        "samples",
        "filter_samples",
        "m1",
        "n1",
        "alpha",
        "case",
        "final_position",
        "final_velocity",
        "peak_u",
        "peak_v",
        "overshoot",
        "residual",
        "settle_samples",
        "settled",
    ],
    description="time-optimal seek profile (servoshape.profiles) and its residual on a plant",
)
def _profile_task(p: ProfileParams, ctx: TaskContext) -> dict[str, Any]:
    """Profile metrics plus the residual position error on the plant variant."""
    from ..plants import get_plant
    from ..profiles import time_optimal_profile

    plant = get_plant(p.plant)
    lim = plant.limits
    a_max = p.a_max if p.a_max is not None else lim["u_max"]
    v_max = p.v_max if p.v_max is not None else lim["v_max"]
    gain = p.gain if p.gain is not None else lim["accel_gain"]
    prof = time_optimal_profile(p.distance, a_max, v_max, gain=gain, dt=1.0, method=p.method)
    u, n_filt = prof.u, 0
    final_p, final_v, peak_u, peak_v = (
        prof.final_position,
        prof.final_velocity,
        prof.peak_u,
        prof.peak_v,
    )
    if p.shaper is not None:
        from ..profiles import rigid_response
        from ..shapers import parse_shaper_spec

        taps = np.asarray(parse_shaper_spec(p.shaper, plant.input_dt).taps, dtype=float)
        u, n_filt = np.convolve(prof.u, taps), int(taps.size)
        pos, vel = rigid_response(u, gain=gain, dt=1.0, velocity_gain=prof.velocity_gain)
        final_p, final_v = float(pos[-1]), float(vel[-1])
        peak_u, peak_v = float(np.max(np.abs(u))), float(np.max(np.abs(vel)))
    n = int(u.size)
    model = plant_model(p.plant, p.variant, None)
    y = simulate_siso(model, u, n + p.tail + 1)
    err = y[n + 1 :] - p.distance  # y[N] is the first sample after the command
    settle = _settle(err, p.settle_band)
    return {
        "samples": n,
        "filter_samples": n_filt,
        "m1": -1 if prof.m1 is None else int(prof.m1),
        "n1": -1 if prof.n1 is None else int(prof.n1),
        "alpha": math.nan if prof.alpha is None else float(prof.alpha),
        "case": prof.case,
        "final_position": final_p,
        "final_velocity": final_v,
        "peak_u": peak_u,
        "peak_v": peak_v,
        "overshoot": max(0.0, float(np.max(np.sign(p.distance) * err))),
        "residual": float(np.max(np.abs(err[p.residual_delay :]))),
        "settle_samples": settle,
        "settled": bool(settle < err.size),
    }
