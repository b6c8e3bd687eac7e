"""Task kind ``simulate``: an open-loop input applied to a plant variant, residual metrics."""

from __future__ import annotations

__all__ = ["SimulateParams"]

import math
from typing import Any, Literal

import numpy as np
import pydantic

from ._plant import check_plant, plant_model, simulate_siso
from ._plant import settle as _settle
from .registry import Params, TaskContext, register_task_kind


class SimulateParams(Params):
    """Parameters of the ``simulate`` kind: an open-loop input applied to a plant variant.

    ``input``: ``"impulse"`` (one sample of ``amplitude``), ``"pulse"``
    (``width`` samples of ``amplitude``) or ``"bangbang"`` (``width`` samples
    of ``+amplitude`` then ``width`` of ``-amplitude``, a rest-to-rest move of
    a rigid body).  After the input the response tends to a line (a coasting
    rigid body, or a constant); the line is fitted to the last quarter of the
    ``n_samples`` horizon and the outputs measure the tail's deviation from
    it.  Units: ``amplitude`` in plant input units (A),
    ``settle_band`` and ``noise`` in plant output units (tracks), ``dt`` in s.
    """

    plant: str = "zhou2005"
    variant: int = 0
    input: Literal["impulse", "pulse", "bangbang"] = "bangbang"
    amplitude: float = 1.0
    width: int = pydantic.Field(default=50, ge=1)
    n_samples: int = pydantic.Field(default=2000, ge=4)
    dt: float | None = pydantic.Field(default=None, gt=0)
    settle_band: float = pydantic.Field(default=0.01, gt=0)
    noise: float = pydantic.Field(default=0.0, ge=0)

    @pydantic.model_validator(mode="after")
    def _check(self) -> SimulateParams:
        check_plant(self.plant, self.variant)
        if not math.isfinite(self.amplitude):
            raise ValueError(f"amplitude must be finite; got {self.amplitude}")
        n_in = {"impulse": 1, "pulse": self.width, "bangbang": 2 * self.width}[self.input]
        if self.n_samples < n_in + 4:
            msg = (
                f"n_samples must exceed the input length ({n_in} samples) by >= 4 so that "
                f"there is a tail to measure; got {self.n_samples}"
            )
            raise ValueError(msg)
        return self


@register_task_kind(
    "simulate",
    SimulateParams,
    [
        "input_samples",
        "y_peak",
        "y_final",
        "v_final",
        "residual_pp",
        "residual_rms",
        "settle_samples",
        "settled",
    ],
    description="open-loop impulse / pulse / bang-bang response metrics of a plant variant",
)
def _simulate_task(p: SimulateParams, ctx: TaskContext) -> dict[str, Any]:
    """Residual vibration after an open-loop input (detrended tail of the position)."""
    model = plant_model(p.plant, p.variant, p.dt)
    a = p.amplitude
    if p.input == "impulse":
        u = np.array([a])
    elif p.input == "pulse":
        u = np.full(p.width, a)
    else:
        u = np.concatenate([np.full(p.width, a), np.full(p.width, -a)])
    y = simulate_siso(model, u, p.n_samples)
    if p.noise:
        y = y + np.random.default_rng(ctx.seed).normal(0.0, p.noise, y.size)
    tail = y[u.size :]
    k = np.arange(tail.size, dtype=float)
    # after the input the plant tends to a line (rigid body coasting); fit the asymptote
    # on the last quarter of the horizon and measure the tail's deviation from it
    last = max(2, tail.size // 4)
    slope, icpt = np.polyfit(k[-last:], tail[-last:], 1)
    resid = tail - (slope * k + icpt)
    settle = _settle(resid, p.settle_band)
    return {
        "input_samples": int(u.size),
        "y_peak": float(np.max(np.abs(y))),
        "y_final": float(y[-1]),
        "v_final": float(slope / model.dt),
        "residual_pp": float(np.ptp(resid)),
        "residual_rms": float(np.sqrt(np.mean(resid**2))),
        "settle_samples": settle,
        "settled": bool(settle < resid.size),
    }
