"""Task kind ``loopshape``: a Chen 2013 Q filter on the nss-v1 baseline loop."""

from __future__ import annotations

__all__ = ["LoopshapeParams"]

import functools
from types import ModuleType
from typing import Any, Literal

import numpy as np
import pydantic

from ..errors import ServoshapeError
from .registry import Params, TaskContext, canonical, register_task_kind

_ATTEN_FLOOR_DB = -400.0


def _nss_loop() -> ModuleType:
    """The module holding the NSS baseline loop (the one import of it in this kind).

    It provides ``notched_plant``, ``baseline_controller`` and ``hdd_inverse``.
    """
    from ..loops import nss as nss_loop

    return nss_loop


@functools.lru_cache(maxsize=4)
def _ls_base(plant: str) -> tuple[Any, Any, tuple[Any, ...]]:
    """Nominal notched plant, baseline controller and the evaluation cases (built once)."""
    from ..plants import get_plant

    chen2013 = _nss_loop()
    cases = tuple(chen2013.notched_plant(v, g) for v, g in get_plant(plant).cases())
    return chen2013.notched_plant(), chen2013.baseline_controller(), cases


@functools.lru_cache(maxsize=16)
def _ls_inverse(plant: str, delay: int) -> Any:
    """``z^-m P_hat^-1`` of the chen2013 inverse model for delay ``m`` (built once)."""
    return _nss_loop().hdd_inverse(delay)


class LoopshapeParams(Params):
    """Parameters of the ``loopshape`` kind: a Q filter (Chen et al. 2013) on a baseline loop.

    ``Q`` comes from :func:`servoshape.loopshape.design_q` with band centres
    ``bands`` (Hz), pole radius ``alpha``, delay ``delay`` (m, samples),
    fixed zeros ``b0`` (a :func:`~servoshape.loopshape.parse_b0` spec such
    as ``"1"``, ``"1+z^-1"``, ``"1-z^-2"``), optional IIR band-pass depth
    ``bandpass`` (eta) and gain ``gain`` (k), at the plant's sample rate.
    It is added to the baseline loop of :mod:`servoshape.studies.chen2013`
    (``nss-v1``: notched plant at Ts, 1.19 kHz PID, ZPETC inverse of the
    first mode, which needs ``delay >= 3``) and checked against every
    evaluation case of the plant (10 variants x 3 loop gains).  The
    defaults are the paper's Table 2 design (880 and 1600 Hz, alpha 0.945,
    m = 3, k = 0.8).
    """

    plant: Literal["nss-v1"] = "nss-v1"
    bands: tuple[float, ...] = pydantic.Field(default=(880.0, 1600.0), min_length=1)
    alpha: float = pydantic.Field(default=0.945, gt=0, lt=1)
    delay: int = pydantic.Field(default=3, ge=1)
    b0: str = "1"
    bandpass: float | None = pydantic.Field(default=None, gt=0, le=1)
    gain: float = pydantic.Field(default=0.8, gt=0, le=1)

    @pydantic.model_validator(mode="after")
    def _check(self) -> LoopshapeParams:
        try:
            _ls_design(self)
            _ls_inverse(self.plant, self.delay)
        except ServoshapeError as exc:
            raise ValueError(str(exc)) from exc
        return self


def _ls_design(p: LoopshapeParams) -> Any:
    from ..loopshape import design_q
    from ..plants import get_plant

    fs = 1.0 / get_plant(p.plant).dt
    return design_q(list(p.bands), p.alpha, p.delay, fs, b0=p.b0, bandpass=p.bandpass, gain=p.gain)


@register_task_kind(
    "loopshape",
    LoopshapeParams,
    [
        "attenuation_db",
        "attenuation_worst_db",
        "max_amplification_db",
        "max_s_db",
        "stable",
        "robust_all_variants",
        "worst_pole_radius",
        "max_delta_t",
        "n_cases",
    ],
    description="local loop shaping Q filter (Chen 2013) on the nss-v1 baseline loop",
)
def _loopshape_task(p: LoopshapeParams, ctx: TaskContext) -> dict[str, Any]:
    """Attenuation, waterbed and nominal / robust stability of one Q design.

    ``attenuation_db``: ``20 log10 |S / S_o|`` at each band with the nominal
    plant (dB, JSON list in band order, floored at -400 dB where it is an
    exact zero); ``attenuation_worst_db`` its maximum (the shallowest band);
    ``max_amplification_db``: the peak of ``|1 - z^-m Q|`` (dB);
    ``max_s_db``: the peak of the nominal ``|S|`` (dB); ``stable``: nominal
    closed-loop poles inside the unit circle; ``robust_all_variants``: the
    same for every case; ``worst_pole_radius`` and ``max_delta_t`` (the
    small-gain measure ``max |Delta T|``) are maxima over the cases.
    """
    from ..loopshape import assemble_loop, robust_stability

    P, C, cases = _ls_base(p.plant)
    q = _ls_design(p)
    loop = assemble_loop(P, C, q, _ls_inverse(p.plant, p.delay))
    wb = loop.waterbed()
    atten = [max(float(a), _ATTEN_FLOOR_DB) for a in wb["attenuation_db_at_bands"]]
    rc = robust_stability(loop, list(cases))
    return {
        "attenuation_db": canonical([round(a, 9) for a in atten]),
        "attenuation_worst_db": max(atten),
        "max_amplification_db": q.max_amplification_db(),
        "max_s_db": float(wb["max_s_db"]),
        "stable": loop.is_stable(),
        "robust_all_variants": rc.all_stable,
        "worst_pole_radius": float(np.max(rc.max_pole_radius)),
        "max_delta_t": float(np.max(rc.max_delta_t)),
        "n_cases": len(cases),
    }
