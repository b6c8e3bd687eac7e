"""``zhou2005``: substitute for the unpublished 28th-order resonance model of Zhou & Misawa.

Source: L. Zhou, E. A. Misawa, "Vibration Suppression Control Profile
Generation with Both Acceleration and Velocity Constraints", ACC 2005, section
IV (``shared/seeds/000_7184a60efbafe5d5.txt``); the substitute R(s) is
specified in ``shared/DESIGN.md`` ("zhou2005").

``H(s) = (Kc / Ts^2) R(s) / s^2`` from current (A) to position (tracks), with
``Kc = 1.3 tracks/sample^2/A`` and ``Ts = 2e-5 s``; ``R(s)`` is a product of
unit-DC-gain second-order sections: the two modes the paper shapes
(6.12e3 rad/s, zeta 0.7 and 1.02e4 rad/s, zeta 0.08) and three unmodelled
modes (4.5 kHz zeta 0.02, 9 kHz zeta 0.015, 14 kHz zeta 0.01).  Limits: 1 A,
100 tracks/sample.  Variants: every mode frequency scaled by 0.9, 0.95, 1,
1.05, 1.1 (variant 0 is the nominal, then 0.9, 0.95, 1.05, 1.1).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..errors import ParameterError
from ..lti import ContinuousModel, Mode, modal_sum, series
from ._base import Plant, SeekDefaults, register_plant

TS = 2e-5
KC = 1.3  # tracks/sample^2/A
# (omega rad/s, zeta) of R(s)
R_MODES: tuple[tuple[float, float], ...] = (
    (6.12e3, 0.7),
    (1.02e4, 0.08),
    (2 * math.pi * 4500.0, 0.02),
    (2 * math.pi * 9000.0, 0.015),
    (2 * math.pi * 14000.0, 0.01),
)
FREQ_SCALES = (1.0, 0.9, 0.95, 1.05, 1.1)


def _section(omega: float, zeta: float) -> ContinuousModel:
    """Unit-DC-gain second-order section w^2/(s^2 + 2 zeta w s + w^2) in scaled form."""
    A = np.array([[0.0, omega], [-omega, -2.0 * zeta * omega]])
    B = np.array([[0.0], [omega]])
    C = np.array([[1.0, 0.0]])
    return ContinuousModel(A, B, C, np.zeros((1, 1)))


def zhou_model(
    scale: float = 1.0,
    *,
    freq_scales: Sequence[float] | None = None,
    zeta_scales: Sequence[float] | None = None,
    gain_scale: float = 1.0,
) -> ContinuousModel:
    """The zhou2005 plant with every mode frequency multiplied by ``scale``.

    ``freq_scales`` / ``zeta_scales`` (one factor per mode of ``R_MODES``)
    scale each mode on top of ``scale``; ``gain_scale`` the rigid-body gain
    (drive-population draws, :mod:`servoshape.population`).
    """
    n = len(R_MODES)
    fs = [1.0] * n if freq_scales is None else [float(v) for v in freq_scales]
    zs = [1.0] * n if zeta_scales is None else [float(v) for v in zeta_scales]
    if len(fs) != n or len(zs) != n:
        msg = (
            f"freq_scales and zeta_scales need {n} factors (one per mode); got {len(fs)}, {len(zs)}"
        )
        raise ParameterError(msg)
    kb = KC / TS**2 * float(gain_scale)
    rigid = modal_sum(kb, [Mode(0.0, 0.0, 1.0)], inputs=("current",), outputs=("position",))
    wz = [(w * scale * f, z * g) for (w, z), f, g in zip(R_MODES, fs, zs, strict=True)]
    sections = [_section(w, z) for w, z in wz]
    m = series(*sections, rigid)
    modes = tuple(Mode(w / (2 * math.pi), z, 1.0) for w, z in wz)
    return ContinuousModel(
        m.A,
        m.B,
        m.C,
        m.D,
        0.0,
        ("current",),
        ("position",),
        (Mode(0.0, 0.0, 1.0), *modes),
        kb,
    )


def _scaled(
    freq_scales: Sequence[float], zeta_scales: Sequence[float], gain_scale: float
) -> ContinuousModel:
    return zhou_model(freq_scales=freq_scales, zeta_scales=zeta_scales, gain_scale=gain_scale)


@register_plant("zhou2005")
def _zhou2005() -> Plant:
    variants = tuple(zhou_model(s) for s in FREQ_SCALES)
    return Plant(
        name="zhou2005",
        description="Zhou & Misawa 2005 long-seek plant (substitute R(s)), 50 kHz, 1 A, "
        "100 tracks/sample",
        source="Zhou & Misawa, ACC 2005, sec. IV; substitute R(s) per shared/DESIGN.md",
        dt=TS,
        input_dt=TS,
        variants=variants,
        variant_labels=tuple(f"freq x{s:g}" for s in FREQ_SCALES),
        units={"input": "A", "output": "track"},
        limits={"u_max": 1.0, "v_max": 100.0, "accel_gain": KC},
        seek=SeekDefaults(u_max=1.0, v_max=100.0, accel_gain=KC, settle_band=0.1),
        extras={
            "mode_omegas": [w for w, _ in R_MODES],
            "mode_zetas": [z for _, z in R_MODES],
        },
        # rebuild hook for drive populations: per-mode factors -> model (R(s) is a
        # product of sections, not a modal sum)
        scaled_model=_scaled,
    )
