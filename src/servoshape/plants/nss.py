"""NSS/IEEJ HDD benchmark plants ``nss-v1`` (track following) and ``nss-v2-seek``.

Source: IEEJ / NSS "HDD Benchmark Problem" Ver.3.1 (M. Hirata, T. Hara,
H. Uchida et al., 2007-08-31), files ``hdd_plantparam_v1.m``,
``hdd_plantparam_v2.m``, ``SetPlantModel.m``, ``make_plant.m``,
``hdd_distparam_v1.m`` and ``example1/followdemo.m``
(macs-lab/NSS-HDD-Benchmark, commit 11e873a), as tabulated in
``shared/reference/hdd-models.md`` sections 1.1-1.7.  The numbers are
re-typed facts; the code is our own.

``nss-v1``
    ``P(s) = Kp * sum_i k_i / (s^2 + 2 zeta_i w_i s + w_i^2) * exp(-s Td)``
    from VCM current (A) to head position (track), ``Kp = 3.7449e9``
    track/(A s^2), 7 modes, ``Td = 10 us``; PES period ``Ts = 60/7200/220 s``
    (26.4 kHz), plant input at ``Ts/2``; 10 mechanical variants x loop gains
    (1, 1.1, 0.9) = 30 evaluation cases.  Baseline controller (H. Uchida,
    "PID + Notch Filter"): the PID ``C(z)`` at ``Ts`` and four notch filters in
    series at ``Ts/2`` (order 4100, 8200, 12300, 5000 Hz).
``nss-v2-seek``
    Ver.2 mechanics with mode 1 replaced by the rigid body ``1/s^2``,
    ``Kp = 3.9370e9``, 18 variants x loop gains (1, 1.05, 0.95); settle band
    0.1 track (example2).
"""

from __future__ import annotations

__all__ = [
    "NSS_FLUTTER",
    "NSS_NOTCHES",
    "NSS_RRO_HARMONICS",
    "nss_controller",
    "nss_notch_filter",
    "nss_v1_model",
    "nss_v2_seek_model",
]

from collections.abc import Sequence

import numpy as np

from ..lti import ContinuousModel, DiscreteModel, Mode, modal_sum
from ._base import Plant, SeekDefaults, TrackFollowing, register_plant
from ._tables import (
    KP_V1,
    KP_V2,
    NSS_V1_MODES,
    NSS_V2_MODES,
    TD,
    TRACK_PITCH,
    TS,
    TU,
    V1_DFN_ROWS,
    V1_DGAIN_ROWS,
    V1_PERT_IDX,
    V2_DFN_ROWS,
    V2_DGAIN_ROWS,
    V2_DZETA_ROWS,
    V2_PERT_IDX,
)

_SOURCE = (
    "IEEJ/NSS HDD Benchmark Problem Ver.3.1 (Hirata, Hara, Uchida et al., 2007), "
    "macs-lab/NSS-HDD-Benchmark 11e873a; shared/reference/hdd-models.md sec. 1"
)

# PID of followdemo.m: C(z) = (1/g) [Kp + Ki z^-1/(1 - z^-1) + Kd (1 - z^-1)]
PID_COEF = (2.0, 0.05, 70.0)  # coef_PID = [P, I, D]
PID_G_ADJUST = 1.665e3

# Notch filters at Ts/2 (A, B, C, D) in series order 4100, 8200, 12300, 5000 Hz.
NSS_NOTCHES: tuple[tuple[float, tuple[tuple[float, ...], ...]], ...] = (
    (4100.0, ((1.606, -0.8177), (1.0, 0.0), (0.935, 0.0), (-0.1059, 0.1206), (0.935,))),
    (8200.0, ((0.8627, -0.4936), (1.0, 0.0), (0.7434, 0.0), (-0.2204, 0.4382), (0.7434,))),
    (12300.0, ((0.2247, -0.4117), (1.0, 0.0), (0.6945, 0.0), (0.01887, 0.5033), (0.6945,))),
    (5000.0, ((1.533, -0.8506), (1.0, 0.0), (0.9308, 0.0), (-0.1097, 0.1333), (0.9308,))),
)

# Disturbances (hdd_distparam_v1.m, hdd-models.md 1.4)
NSS_FLUTTER: tuple[tuple[float, float, float], ...] = (
    # (freq Hz, zeta, Amp)
    (750.0, 0.01, 0.09),
    (780.0, 0.01, 0.17),
    (900.0, 0.01, 0.20),
    (1020.0, 0.01, 0.17),
    (1080.0, 0.005, 0.06),
    (1230.0, 0.01, 0.09),
    (1800.0, 0.005, 0.06),
    (3000.0, 0.002, 0.06),
    (5000.0, 0.002, 0.12),
)
NSS_RRO_HARMONICS: tuple[tuple[float, float], ...] = ((120.0, 0.15), (240.0, 0.03), (360.0, 0.006))
_DISTURBANCES = {
    "force_sigma": 1.0e-4,  # A, 1 sigma at Ts (plant input, generated at Tu)
    "sensor_sigma": 1.5e-2,  # track, 1 sigma at Ts
    "flutter": [list(r) for r in NSS_FLUTTER],  # (Hz, zeta, Amp)
    "rro_harmonics": [list(r) for r in NSS_RRO_HARMONICS],  # (Hz, amplitude track)
    "rro_sequence_std": 0.0144,  # track, written-in runout per revolution
    "sectors": 220,
    "rpm": 7200.0,
    "seeds": {"force": 1, "sensor": 2, "flutter": 3, "rro": 4},
}


def _modes(
    table: Sequence[tuple[float, float, float]],
    dfn: Sequence[float],
    dzeta: Sequence[float],
    dgain: Sequence[float],
) -> list[Mode]:
    return [
        Mode(f * (1 + a / 100.0), z * (1 + b / 100.0), k * (1 + c / 100.0))
        for (f, z, k), a, b, c in zip(table, dfn, dzeta, dgain, strict=True)
    ]


def nss_v1_model(variant: int = 0) -> ContinuousModel:
    """Continuous NSS Ver.1 plant of one mechanical variant (current A -> position track).

    Parameters
    ----------
    variant : int
        Variant index 0..9 (0 = nominal), the benchmark's ``pert_idx`` order.

    Returns
    -------
    ContinuousModel
        14-state block-diagonal modal sum with the 10 us input delay.

    Examples
    --------
    >>> P = nss_v1_model(0)
    >>> round(float(P.freqresp([0.0])[0, 0, 0].real))
    11707
    """
    f_row, g_row = V1_PERT_IDX[variant]
    zero = (0.0,) * 7
    modes = _modes(NSS_V1_MODES, V1_DFN_ROWS[f_row], zero, V1_DGAIN_ROWS[g_row])
    return modal_sum(KP_V1, modes, delay=TD, inputs=("current",), outputs=("position",))


def nss_v2_seek_model(variant: int = 0) -> ContinuousModel:
    """Continuous NSS Ver.2 seek-mode plant (mode 1 -> rigid body ``1/s^2``).

    Parameters
    ----------
    variant : int
        Variant index 0..17 (Fn row outer, then zeta row, then gain row).

    Returns
    -------
    ContinuousModel
        14-state block-diagonal modal sum with the 10 us input delay.

    Examples
    --------
    >>> P = nss_v2_seek_model(6)
    >>> [round(m.freq, 1) for m in P.modes][:3]
    [0.0, 3030.0, 4202.5]
    """
    f_row, z_row, g_row = V2_PERT_IDX[variant]
    table = ((0.0, 0.0, 1.0), *NSS_V2_MODES[1:])
    modes = _modes(table, V2_DFN_ROWS[f_row], V2_DZETA_ROWS[z_row], V2_DGAIN_ROWS[g_row])
    return modal_sum(KP_V2, modes, delay=TD, inputs=("current",), outputs=("position",))


def nss_controller() -> DiscreteModel:
    """Baseline PID of the NSS benchmark at ``Ts`` (error in track -> current in A).

    ``C(z) = (72 - 141.95 z^-1 + 70 z^-2) / (1665 (1 - z^-1))``, realised with
    an integrator state (``x1[k+1] = x1[k] + e[k]``) and a one-sample memory
    (``x2[k+1] = e[k]``) for the difference term.

    Examples
    --------
    >>> C = nss_controller()
    >>> round(float(C.D[0, 0] * 1665), 6)
    72.0
    """
    kp, ki, kd = PID_COEF
    g = PID_G_ADJUST
    A = np.array([[1.0, 0.0], [0.0, 0.0]])
    B = np.array([[1.0], [1.0]])
    C = np.array([[ki / g, -kd / g]])
    D = np.array([[(kp + kd) / g]])
    return DiscreteModel(A, B, C, D, TS, ("error",), ("current",))


def nss_notch_filter() -> DiscreteModel:
    """The four NSS notch filters in series at ``Ts/2`` (order 4100, 8200, 12300, 5000 Hz).

    Examples
    --------
    >>> N = nss_notch_filter()
    >>> N.n_states, round(float(N.dcgain()[0, 0]), 3)
    (8, 1.0)
    """
    out: DiscreteModel | None = None
    for _f, (a1, a2, b, c, d) in NSS_NOTCHES:
        blk = DiscreteModel(np.array([a1, a2]), np.array([b]).T, np.array([c]), np.array([d]), TU)
        out = blk if out is None else out.series(blk)
    assert out is not None
    return DiscreteModel(out.A, out.B, out.C, out.D, TU, ("current",), ("current",))


def _label_v1(i: int) -> str:
    f, g = V1_PERT_IDX[i]
    return f"#{i + 1} Fn row {f + 1}, gain row {g + 1}"


def _label_v2(i: int) -> str:
    f, z, g = V2_PERT_IDX[i]
    return f"#{i + 1} Fn row {f + 1}, zeta row {z + 1}, gain row {g + 1}"


@register_plant("nss-v1")
def _nss_v1() -> Plant:
    n = len(V1_PERT_IDX)
    return Plant(
        name="nss-v1",
        description="NSS/IEEJ HDD benchmark Ver.1: 26.4 kHz, 10 us delay, 7 modes, "
        "10 variants x 3 loop gains, PID + 4 notches",
        source=_SOURCE,
        dt=TS,
        input_dt=TU,
        variants=tuple(nss_v1_model(i) for i in range(n)),
        variant_labels=tuple(_label_v1(i) for i in range(n)),
        loop_gains=(1.0, 1.1, 0.9),
        units={"input": "A", "output": "track"},
        controller=nss_controller(),
        input_filter=nss_notch_filter(),
        extras={
            "track_pitch": TRACK_PITCH,
            "kp": KP_V1,
            "delay": TD,
            "disturbances": _DISTURBANCES,
        },
        track_following=TrackFollowing(sectors=220, discard_s=0.01),
    )


@register_plant("nss-v2-seek")
def _nss_v2_seek() -> Plant:
    n = len(V2_PERT_IDX)
    return Plant(
        name="nss-v2-seek",
        description="NSS/IEEJ HDD benchmark Ver.2 seek mode: rigid body + 6 modes, "
        "18 variants x 3 loop gains, 0.1 track settle band",
        source=_SOURCE,
        dt=TS,
        input_dt=TU,
        variants=tuple(nss_v2_seek_model(i) for i in range(n)),
        variant_labels=tuple(_label_v2(i) for i in range(n)),
        loop_gains=(1.0, 1.05, 0.95),
        units={"input": "A", "output": "track"},
        # no input limit in the benchmark: 0.03 A is the peak current of its own FSC seeks
        # (0.027-0.028 A for 10 tracks), rounded up; see studies/compare.py
        seek=SeekDefaults(u_max=0.03, settle_band=0.1),
        extras={
            "track_pitch": TRACK_PITCH,
            "kp": KP_V2,
            "delay": TD,
            "settle_band": 0.1,
            "overshoot_limit": 0.5,
            "seek_lengths": [1.0, 10.0],
        },
    )
