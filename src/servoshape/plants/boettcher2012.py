"""``boettcher2012``: substitute closed loop for the drive of Boettcher et al. (2012).

Source: U. Boettcher, D. Fetzer, H. Li, R. A. de Callafon, F. E. Talke,
"Reference Signal Shaping for Closed-Loop Systems With Application to Seeking
in Hard Disk Drives", IEEE TCST 20(2), 2012, sec. IV
(``shared/seeds/002_79b13b13d9d2ef95.txt``); the substitute is specified in
``shared/DESIGN.md`` ("boettcher2012").  The paper's drive (3.5 inch, 7200 rpm,
180 servo sectors, low-bandwidth PID, +-3000 DAC units) is not public, so the
mechanics are the NSS/IEEJ benchmark Ver.2 seek-mode modes
(``plants/_tables.py``, ``shared/reference/hdd-models.md`` sec. 1.2-1.3).

Plant (DAC units -> tracks), ``Fs = 21.6 kHz`` (``dt = 1/21600 s``)::

    G(s) = K_dac [1/s^2 + sum_{i=2..7} k_i / (s^2 + 2 zeta_i w_i s + w_i^2)] e^{-s dt}

with the six NSS v2 modes 2..7 (3, 4.1, 5, 7, 12.3, 16.4 kHz; the two above
Nyquist alias at the sampling instants, which the exact ZOH model keeps),
mode 1 replaced by the rigid body, and one full sample of computation delay.
Variants: the 18 NSS v2 mechanical variants (frequency, damping and residue
rows, Fn row outer; variant 0 nominal).

Controller (track error -> DAC units): a PID with a first-order derivative
filter written as lead-lag times PI, designed for a 300 Hz crossover on the
rigid body ``K_dac/s^2``::

    C(s) = k_c (1 + s/w_z) / (1 + s/w_p) (1 + w_i/s),
    w_z = w_c/3, w_p = 4 w_c, w_i = w_c/10, |C(j w_c)| K_dac / w_c^2 = 1,

discretised with the bilinear (Tustin) map, so ``D_C != 0`` and its zeros
(0.991, 0.971) lie inside the unit circle.  On the 18 variants: crossover
302-303 Hz, phase margin 44 deg, peak sensitivity 1.48 (3.4 dB), loop gain
at the resonances above 2 kHz at most 0.62 (4.1 dB gain margin).  No
notch filter: the paper's PID is "low bandwidth" and its seeks ignore
disturbance rejection.  Output limit ``u_max = 3000`` DAC units.

Note: the slow controller zeros make the PID's integral state after a fast
seek decay with a ~115-sample time constant, so minimum-time designs need a
control horizon of about 100 samples (the reference keeps discharging it
while ``y_G`` stays in the band): the 10-track minimum is 10 samples with
``M = 100`` (and ``M = 150``) but 18 with ``M = 80`` and ~33 with
``M = k* + 20``.  Use ``Plant.seek_defaults`` (``N = 300``, ``M = 100``).

Calibration of the DAC-to-acceleration gain ``K_dac`` (tracks/s^2 per DAC
unit) against the paper's two headline figures: minimum time
``k*_min = 10`` samples for a 10-track seek with ``eps = 0.1`` track and
``k*_min = 24`` for a 100-track seek with ``eps = 10`` tracks, both with
``|u_G| <= 3000`` DAC, only ``r1`` shaped, ``P2 = 0``.  The PID is retuned
with ``K_dac`` (same 300 Hz crossover), so only the acceleration limit
``K_dac u_max`` changes.  A scan with ``servoshape.seek`` (LP bisection,
``N = 300``, ``M = 100``, nominal variant) gave

=========  ============  ======================
K_dac      10 tracks     100 tracks, eps = 10
=========  ============  ======================
5.5e4      11            26
6.0e4      10            25
6.5e4      10            24
7.0e4      10            23
7.6e4      10            22
=========  ============  ======================

so ``K_dac = 6.5e4`` tracks/s^2/DAC (``K_dac u_max dt^2 = 0.418``
tracks/sample^2) meets both figures exactly; any gain in 6.0e4..7.0e4 is
within +-1 sample.  Both figures hold with one gain, no change of structure
was needed.  Recorded in ``CALIBRATION`` and ``extras["calibration"]``.
"""

from __future__ import annotations

__all__ = [
    "CALIBRATION",
    "DAC_GAIN",
    "DT",
    "FS",
    "U_MAX",
    "boettcher_closed_loop",
    "boettcher_controller",
    "boettcher_plant_model",
]

import math
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..lti import ContinuousModel, DiscreteModel, Mode, c2d, modal_sum
from ._base import Plant, SeekDefaults, TrackFollowing, register_plant
from ._tables import NSS_V2_MODES, V2_DFN_ROWS, V2_DGAIN_ROWS, V2_DZETA_ROWS, V2_PERT_IDX

SECTORS = 180
RPM = 7200.0
FS = SECTORS * RPM / 60.0  # 21 600 Hz
DT = 1.0 / FS
U_MAX = 3000.0  # DAC units
DELAY_SAMPLES = 1
DAC_GAIN = 6.5e4  # tracks/s^2 per DAC unit (calibrated, see module docstring)

# PID design (Hz and ratios)
PID_CROSSOVER = 300.0
PID_ZERO_RATIO = 3.0  # w_z = w_c / 3
PID_POLE_RATIO = 4.0  # w_p = 4 w_c
PID_INTEGRAL_RATIO = 10.0  # w_i = w_c / 10

SEEK_HORIZON = 300
SEEK_CONTROL_HORIZON = 100

CALIBRATION: dict[str, Any] = {
    "dac_gain": DAC_GAIN,
    "unit": "tracks/s^2 per DAC unit",
    "accel_per_sample2_at_u_max": DAC_GAIN * U_MAX * DT**2,
    "kmin_10_track": 10,
    "kmin_100_track_loose": 24,
    "paper": {"kmin_10_track": 10, "kmin_100_track_loose": 24},
    "horizon": SEEK_HORIZON,
    "control_horizon": SEEK_CONTROL_HORIZON,
    "method": "scan of K_dac with servoshape.seek (LP bisection), nominal variant",
    "scan": {
        "5.5e4": (11, 26),
        "6.0e4": (10, 25),
        "6.5e4": (10, 24),
        "7.0e4": (10, 23),
        "7.6e4": (10, 22),
    },
    "gain_range_within_1_sample": (6.0e4, 7.0e4),
}


def _v2_modes(variant: int) -> list[Mode]:
    f_row, z_row, g_row = V2_PERT_IDX[variant]
    table = ((0.0, 0.0, 1.0), *NSS_V2_MODES[1:])
    return [
        Mode(f * (1 + a / 100.0), z * (1 + b / 100.0), k * (1 + c / 100.0))
        for (f, z, k), a, b, c in zip(
            table, V2_DFN_ROWS[f_row], V2_DZETA_ROWS[z_row], V2_DGAIN_ROWS[g_row], strict=True
        )
    ]


def boettcher_plant_model(variant: int = 0, *, gain: float = DAC_GAIN) -> ContinuousModel:
    """Continuous VCM plant of one NSS v2 variant, DAC units -> tracks, one-sample delay.

    Parameters
    ----------
    variant : int
        NSS v2 mechanical variant 0..17 (0 nominal).
    gain : float
        DAC-to-acceleration gain ``K_dac`` in tracks/s^2 per DAC unit.

    Returns
    -------
    ContinuousModel
        14-state modal sum with input delay ``dt = 1/21600 s``.

    Examples
    --------
    >>> P = boettcher_plant_model()
    >>> P.n_states, round(P.delay * 21600, 9)
    (14, 1.0)
    """
    if not 0 <= int(variant) < len(V2_PERT_IDX):
        msg = f"variant must be in 0..{len(V2_PERT_IDX) - 1}; got {variant}"
        raise ParameterError(msg)
    return modal_sum(
        float(gain),
        _v2_modes(int(variant)),
        delay=DELAY_SAMPLES * DT,
        inputs=("dac",),
        outputs=("position",),
    )


def boettcher_controller(
    *, gain: float = DAC_GAIN, crossover: float = PID_CROSSOVER
) -> DiscreteModel:
    """Track-following PID at 21.6 kHz, track error -> DAC units (Tustin).

    Parameters
    ----------
    gain : float
        The plant's ``K_dac`` (tracks/s^2 per DAC unit) the PID is tuned for.
    crossover : float
        Open-loop crossover frequency in Hz on the rigid body.

    Returns
    -------
    DiscreteModel
        Two-state controller (lead-lag and integrator), ``D != 0``.

    Examples
    --------
    >>> C = boettcher_controller()
    >>> L = C.freqresp([300.0])[0, 0, 0] * DAC_GAIN / (2 * np.pi * 300.0) ** 2
    >>> round(float(abs(L)), 2)
    1.0
    """
    wc = 2.0 * math.pi * float(crossover)
    wz, wp, wi = wc / PID_ZERO_RATIO, wc * PID_POLE_RATIO, wc / PID_INTEGRAL_RATIO
    num = np.polymul([1.0 / wz, 1.0], [1.0, wi])
    den = np.polymul([1.0 / wp, 1.0], [1.0, 0.0])
    s = 1j * wc
    mag = abs(np.polyval(num, s) / np.polyval(den, s)) * float(gain) / wc**2
    num = num / mag
    # controller canonical form of (n0 s^2 + n1 s + n2) / (d0 s^2 + d1 s): second order only
    n0, n1, n2 = num / den[0]
    d1, d2 = den[1] / den[0], den[2] / den[0]
    A = np.array([[-d1, -d2], [1.0, 0.0]])
    B = np.array([[1.0], [0.0]])
    C = np.array([[n1 - n0 * d1, n2 - n0 * d2]])
    D = np.array([[n0]])
    return _tustin(A, B, C, D, DT)


def _tustin(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, h: float) -> DiscreteModel:
    """Bilinear (Tustin) discretisation of a continuous state-space model."""
    n = A.shape[0]
    F = np.linalg.inv(np.eye(n) - 0.5 * h * A)
    Ad = F @ (np.eye(n) + 0.5 * h * A)
    Bd = F @ B * h
    Cd = C @ F
    Dd = D + 0.5 * h * (C @ F @ B)
    return DiscreteModel(Ad, Bd, Cd, Dd, h, ("error",), ("dac",))


def boettcher_closed_loop(
    variant: int = 0, *, gain: float = DAC_GAIN, controller: DiscreteModel | None = None
) -> DiscreteModel:
    """Closed loop from the set point ``r1`` (tracks) to ``[y_G, u_G]`` (tracks, DAC).

    ``u_G = C (r1 - y_G)``; eq. (1)-(9) of the paper with ``r2 = 0`` and
    ``D_G = 0`` (``M = I``).  States: controller, then plant.

    Examples
    --------
    >>> T = boettcher_closed_loop()
    >>> np.round(T.dcgain()[:, 0], 9).tolist()
    [1.0, 0.0]
    """
    G = c2d(boettcher_plant_model(variant, gain=gain), DT)
    K = boettcher_controller(gain=gain) if controller is None else controller
    Ac, Bc, Cc, Dc = K.A, K.B, K.C, K.D
    Ag, Bg, Cg = G.A, G.B, G.C
    nC = Ac.shape[0]
    A = np.block([[Ac, -Bc @ Cg], [Bg @ Cc, Ag - Bg @ Dc @ Cg]])
    B = np.vstack([Bc, Bg @ Dc])
    C = np.block([[np.zeros((1, nC)), Cg], [Cc, -Dc @ Cg]])
    D = np.vstack([np.zeros((1, 1)), Dc])
    return DiscreteModel(A, B, C, D, DT, ("r1",), ("y_G", "u_G"))


@register_plant("boettcher2012")
def _boettcher2012() -> Plant:
    n = len(V2_PERT_IDX)
    labels = []
    for i in range(n):
        f, z, g = V2_PERT_IDX[i]
        labels.append(f"#{i + 1} Fn row {f + 1}, zeta row {z + 1}, gain row {g + 1}")
    return Plant(
        name="boettcher2012",
        description="Boettcher et al. 2012 substitute drive: 21.6 kHz, VCM double integrator "
        "+ NSS v2 modes, 1-sample delay, 300 Hz PID, +-3000 DAC",
        source="Boettcher et al., IEEE TCST 20(2) 2012, sec. IV; substitute per "
        "shared/DESIGN.md (NSS v2 modes, hdd-models.md sec. 1.2-1.3)",
        dt=DT,
        input_dt=DT,
        variants=tuple(boettcher_plant_model(i) for i in range(n)),
        variant_labels=tuple(labels),
        units={"input": "DAC", "output": "track"},
        limits={"u_max": U_MAX},
        controller=boettcher_controller(),
        seek=SeekDefaults(
            u_max=U_MAX,
            settle_band=0.1,
            horizon=SEEK_HORIZON,
            control_horizon=SEEK_CONTROL_HORIZON,
            references="r1",
        ),
        track_following=TrackFollowing(sectors=SECTORS),
        extras={
            "dac_gain": DAC_GAIN,
            "delay_samples": DELAY_SAMPLES,
            "rpm": RPM,
            "pid": {
                "crossover_hz": PID_CROSSOVER,
                "zero_ratio": PID_ZERO_RATIO,
                "pole_ratio": PID_POLE_RATIO,
                "integral_ratio": PID_INTEGRAL_RATIO,
            },
            "settle_band_tight": 0.1,
            "calibration": CALIBRATION,
        },
    )
