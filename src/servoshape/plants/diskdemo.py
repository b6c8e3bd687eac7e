"""``diskdemo``: the MATLAB "Digital Servo Control of a Hard-Disk Drive" plant and controllers.

Source: MathWorks, *Digital Servo Control of a Hard-Disk Drive*,
https://mathworks.com/help/control/ug/digital-servo-control-of-a-hard-disk-drive.html
and ``diskdemo.m`` (P. Gahinet 2000, rev. 1.22 2002; model data from Franklin,
Powell, Workman, *Digital Control of Dynamic Systems*, ch. 14), as tabulated in
``shared/reference/hdd-models.md`` section 3.  Only the published numbers are
used; the code is ours.

Model, from VCM current ``i_c`` (A) to the position error signal (PES, model
units; the demo calls it "% of track width"):

``G(s) = G_r(s) G_f(s)``, ``G_r(s) = exp(-1e-5 s) 1e6 / (s (s + 12.5))``,
``G_f(s) = sum_i w_i (a_i s + b_i w_i) / (s^2 + 2 zeta_i w_i s + w_i^2)``.

Each resonance is a :class:`~servoshape.lti.Mode` with ``residue = b_i w_i^2``
and ``residue_s = a_i w_i`` (built in modal state space, never as polynomials).
Sample period ``Ts = 7e-5`` s, no multirate.  Controllers (at ``Ts``):

* ``C1 = 50 (z - 0.963)^2 / ((z - 1)(z + 0.706))`` -- the plant's
  ``controller``;
* ``C2 = 2 C1 notch_d`` with the notch
  ``(s^2 + 2*0.06*w0 s + w0^2)/(s^2 + 2 w0 s + w0^2)``, ``w0 = 2 pi 4000``,
  discretised by the matched pole-zero method (``extras["C2"]``,
  ``extras["notch"]``).

Variants: 0 is the nominal model; 1..16 the demo's robustness corners
(``zeta_2 x {0.5, 1.5}``, ``f_2 x {0.9, 1.1}``, ``zeta_3 x {0.5, 1.5}``,
``f_3 x {0.8, 1.2}``, in MATLAB ``ndgrid`` order: ``zeta_2`` fastest).
"""

from __future__ import annotations

__all__ = [
    "DISKDEMO_MODES",
    "TS",
    "diskdemo_c1",
    "diskdemo_c2",
    "diskdemo_model",
    "diskdemo_notch",
]

import itertools
import math

import numpy as np

from ..lti import ContinuousModel, DiscreteModel, Mode, modal_sum, series
from ._base import Plant, register_plant

TS = 7e-5  # s (14.3 kHz)
DELAY = 1e-5  # s
RIGID_GAIN = 1e6
RIGID_POLE = 12.5  # rad/s
# (a_i, b_i, zeta_i, f_i [Hz]) of the four resonances of G_f
DISKDEMO_MODES: tuple[tuple[float, float, float, float], ...] = (
    (0.0000115, -0.00575, 0.05, 70.0),
    (0.0, 0.0230, 0.005, 2200.0),
    (0.0, 0.8185, 0.05, 4000.0),
    (0.0273, 0.1642, 0.005, 9000.0),
)
NOTCH_FREQ = 4000.0  # Hz
NOTCH_ZETA_NUM = 0.06
NOTCH_ZETA_DEN = 1.0
C1_GAIN = 50.0
C1_ZERO = 0.963
C1_POLE = -0.706
SPECS = {
    "gain_100hz_db_min": 20.0,
    "bandwidth_hz_min": 800.0,
    "gain_margin_db_min": 10.0,
    "phase_margin_deg_min": 45.0,
    "peak_T_db_max": 3.0,
}


def _rigid() -> ContinuousModel:
    """``1e6 / (s (s + 12.5))`` with the 1e-5 s delay, states scaled to unit gain split."""
    g = math.sqrt(RIGID_GAIN)
    A = np.array([[0.0, 1.0], [0.0, -RIGID_POLE]])
    return ContinuousModel(A, np.array([[0.0], [g]]), np.array([[g, 0.0]]), np.zeros((1, 1)), DELAY)


def _modes(f2: float = 1.0, z2: float = 1.0, f3: float = 1.0, z3: float = 1.0) -> tuple[Mode, ...]:
    scales = ((1.0, 1.0), (f2, z2), (f3, z3), (1.0, 1.0))
    out = []
    for (a, b, zeta, f), (fs, zs) in zip(DISKDEMO_MODES, scales):
        w = 2.0 * math.pi * f * fs
        out.append(Mode(f * fs, zeta * zs, residue=b * w * w, residue_s=a * w))
    return tuple(out)


def diskdemo_model(
    f2: float = 1.0, z2: float = 1.0, f3: float = 1.0, z3: float = 1.0
) -> ContinuousModel:
    """The diskdemo head-assembly model ``G = G_r G_f`` with modes 2 and 3 scaled.

    Parameters
    ----------
    f2, z2 : float, optional
        Factors on the frequency and damping of the 2200 Hz mode.
    f3, z3 : float, optional
        Factors on the frequency and damping of the 4000 Hz mode.

    Returns
    -------
    ContinuousModel
        10 states (rigid part, then two per resonance), input delay 1e-5 s,
        current (A) in, PES out.

    Examples
    --------
    >>> G = diskdemo_model()
    >>> G.n_states, G.delay
    (10, 1e-05)
    >>> round(float(abs(G.freqresp([100.0])[0, 0, 0])), 2)  # ~ 1e6/w^2 at 100 Hz
    2.56
    """
    modes = _modes(f2, z2, f3, z3)
    gf = modal_sum(1.0, modes, inputs=("current",), outputs=("pes",))
    m = series(_rigid(), gf)
    return ContinuousModel(m.A, m.B, m.C, m.D, m.delay, ("current",), ("pes",), modes, RIGID_GAIN)


def _first_order(zero: float, pole: float, dt: float) -> DiscreteModel:
    """``(z - zero)/(z - pole) = 1 + (pole - zero)/(z - pole)``."""
    m = np.array
    return DiscreteModel(m([[pole]]), m([[1.0]]), m([[pole - zero]]), m([[1.0]]), dt)


def diskdemo_c1(dt: float = TS) -> DiscreteModel:
    """Controller ``C1 = 50 (z - 0.963)^2 / ((z - 1)(z + 0.706))`` (error in, current out).

    Examples
    --------
    >>> C1 = diskdemo_c1()
    >>> C1.n_states, C1.dt
    (2, 7e-05)
    """
    c = _first_order(C1_ZERO, 1.0, dt).series(_first_order(C1_ZERO, C1_POLE, dt))
    return c.scale_output(C1_GAIN)


def diskdemo_notch(dt: float = TS) -> DiscreteModel:
    """The 4 kHz notch discretised by the matched pole-zero method (unit DC gain).

    Continuous notch ``(s^2 + 2*0.06*w0 s + w0^2)/(s^2 + 2 w0 s + w0^2)``: its
    zeros ``s_z`` and poles ``s_p`` map to ``exp(s dt)``, and the gain is chosen
    so that the DC gain stays 1 (MATLAB ``c2d(..., 'matched')``).

    Examples
    --------
    >>> N = diskdemo_notch()
    >>> round(float(N.dcgain()[0, 0]), 12)
    1.0
    """
    w0 = 2.0 * math.pi * NOTCH_FREQ
    # zeros: -zn w0 +- j w0 sqrt(1 - zn^2); poles: double real at -w0 (zeta = 1)
    zn = NOTCH_ZETA_NUM
    sz = complex(-zn * w0, w0 * math.sqrt(1.0 - zn * zn))
    qz = np.exp(sz * dt)
    p = math.exp(-w0 * dt)
    # denominator (z - p)^2 -> companion-free cascade of two real first-order poles
    # numerator z^2 + n1 z + n2 with n1 = -2 Re(qz), n2 = |qz|^2
    n1 = -2.0 * qz.real
    n2 = abs(qz) ** 2
    k = (1.0 - p) ** 2 / (1.0 + n1 + n2)  # DC gain 1
    # k (z^2 + n1 z + n2)/(z - p)^2 = k + k((n1 + 2p) z + (n2 - p^2))/(z - p)^2
    # realise (c1 z + c0)/(z - p)^2 as states x1 -> x2 with a Jordan block
    c1 = k * (n1 + 2.0 * p)
    c0 = k * (n2 - p * p)
    # (c1 z + c0)/(z-p)^2 = c1/(z-p) + (c0 + c1 p)/(z-p)^2
    A = np.array([[p, 0.0], [1.0, p]])
    B = np.array([[1.0], [0.0]])
    C = np.array([[c1, c0 + c1 * p]])
    return DiscreteModel(A, B, C, np.array([[k]]), dt)


def diskdemo_c2(dt: float = TS) -> DiscreteModel:
    """Controller ``C2 = 2 C1 notch_d`` (error in, current out).

    Examples
    --------
    >>> C2 = diskdemo_c2()
    >>> C2.n_states
    4
    """
    return diskdemo_c1(dt).series(diskdemo_notch(dt)).scale_output(2.0)


def _corner_order() -> tuple[tuple[float, float, float, float], ...]:
    # MATLAB ndgrid(z2, w2, z3, w3) in column-major order: z2 fastest, w3 slowest
    return tuple(
        (f2, z2, f3, z3)
        for f3, z3, f2, z2 in itertools.product((0.8, 1.2), (0.5, 1.5), (0.9, 1.1), (0.5, 1.5))
    )


@register_plant("diskdemo")
def _diskdemo() -> Plant:
    corners = _corner_order()
    variants = (diskdemo_model(), *(diskdemo_model(*c) for c in corners))
    labels = (
        "nominal",
        *(
            f"corner {i + 1}: f2 x{f2:g} zeta2 x{z2:g} f3 x{f3:g} zeta3 x{z3:g}"
            for i, (f2, z2, f3, z3) in enumerate(corners)
        ),
    )
    return Plant(
        name="diskdemo",
        description="MATLAB diskdemo HDD plant (2 rigid + 4 flexible modes), 14.3 kHz, "
        "10 us delay, C1/C2 controllers, 16 robustness corners",
        source="MathWorks 'Digital Servo Control of a Hard-Disk Drive' (diskdemo.m); "
        "Franklin, Powell, Workman ch. 14; shared/reference/hdd-models.md sec. 3",
        dt=TS,
        input_dt=TS,
        variants=variants,
        variant_labels=labels,
        units={"input": "A", "output": "PES (model units)"},
        limits={},
        controller=diskdemo_c1(),
        extras={
            "C2": diskdemo_c2(),
            "notch": diskdemo_notch(),
            "specs": dict(SPECS),
            "rigid": "1e6/(s (s + 12.5)), input delay 1e-5 s",
            "corners": corners,
        },
    )
