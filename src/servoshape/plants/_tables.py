"""Mode tables of the NSS/IEEJ HDD benchmark (facts, re-typed with citation).

Source: IEEJ/NSS "HDD Benchmark Problem" Ver.3.1 (M. Hirata, T. Hara et al.,
2007), files ``hdd_plantparam_v1.m`` and ``hdd_plantparam_v2.m``
(macs-lab/NSS-HDD-Benchmark, commit 11e873a), as tabulated in
``shared/reference/hdd-models.md`` sections 1.1-1.3.
"""

from __future__ import annotations

# (freq Hz, zeta, residue) per mode, mode 1 first
NSS_V1_MODES: tuple[tuple[float, float, float], ...] = (
    (90.0, 0.5, 1.0),
    (4100.0, 0.02, -1.0),
    (8200.0, 0.02, 1.0),
    (12300.0, 0.02, -1.0),
    (16400.0, 0.02, 1.0),
    (3000.0, 0.005, 0.01),
    (5000.0, 0.001, 0.03),
)

NSS_V2_MODES: tuple[tuple[float, float, float], ...] = (
    (90.0, 0.5, 1.0),
    (3000.0, 0.01, -0.01),
    (4100.0, 0.03, -1.0),
    (5000.0, 0.01, 0.3),
    (7000.0, 0.01, -1.0),
    (12300.0, 0.005, 1.0),
    (16400.0, 0.005, -1.0),
)

TRACK_PITCH = 2.54e-7  # m (100 kTPI)
MASS = 1e-3  # kg
KF_V1 = 0.9512  # N/A
KF_V2 = 1.0  # N/A
KP_V1 = KF_V1 / (MASS * TRACK_PITCH)  # track/(A s^2) = 3.7449e9
KP_V2 = KF_V2 / (MASS * TRACK_PITCH)  # 3.9370e9
TS = 60.0 / 7200.0 / 220.0  # 37.879 us, Fs = 26.4 kHz
TU = TS / 2.0  # plant-input period
TD = 10.0e-6  # input delay (s)

# Ver.1 variations in percent, modes 1..7 (hdd-models.md 1.3)
V1_DFN_ROWS = (
    (0, 0, 0, 0, 0, 0, 0),
    (0, 15, 15, 10, 10, 5, 5),
    (0, -15, -15, -10, -10, -5, -5),
    (0, 15, -15, -10, 10, 5, 5),
    (0, -15, 15, 10, -10, -5, -5),
)
V1_DGAIN_ROWS = ((0, 0, 0, 0, 0, 0, 0), (0, 0, 0, 0, 0, -200, -200))
V1_PERT_IDX = tuple((f, g) for f in range(5) for g in range(2))  # (Fn row, gain row)

# Ver.2 variations (percent), all 3x3x2 combinations, Fn row outer
V2_DFN_ROWS = ((0, 0, 0, 0, 0, 0, 0), (0, 1, 2.5, 0.5, 0.5, 0.5, 0.5), (0, -2, -5, -2, -2, -2, -2))
V2_DZETA_ROWS = ((0, 0, 0, 0, 0, 0, 0), (0, 0, 0, 0, -50, -50, -50), (0, 0, 0, 0, 100, 100, 100))
V2_DGAIN_ROWS = ((0, 0, 0, 0, 0, 0, 0), (0, -200, 20, -200, 0, 0, 0))
V2_PERT_IDX = tuple((f, z, g) for f in range(3) for z in range(3) for g in range(2))
