"""Reproduction of Chen, Oshima & Tomizuka (2013): inverse-based local loop shaping.

Two case studies of the paper's Sec. 4, on our own substitutes for the data
the paper does not publish.

HDD audio-vibration rejection (Sec. 4.1, Table 2, Figs. 3-9)
    Plant ``nss-v1`` (the NSS/IEEJ benchmark the paper uses): notch filters at
    ``Ts/2`` in front of the plant, the PID output held over ``Ts``; the
    notched plant lifted to ``Ts`` is ``P`` of Fig. 2.

    The baseline loop (notched plant, controller, inverse) is built in
    :mod:`servoshape.loops.nss` and re-exported here.

    *Baseline controller* (ours; the paper's is not published beyond "PID,
    1.19 kHz"): ``C(z) = g/1665 [4 + 0.05 z^-1/(1 - z^-1) + 120 (1 - z^-1)]
    (1 - 0.4)/(1 - 0.4 z^-1)``, i.e. the NSS PID structure with P = 4,
    D = 120 and a first-order roll-off pole at ``z = 0.4``; ``g`` is set so the
    open-loop gain crosses 0 dB at 1.19 kHz (phase margin about 38 deg).  A
    plain gain increase of the NSS PID (which crosses at 990 Hz) to
    1.19 kHz destabilises some of the 30 cases; this one keeps all 30 stable.

    *Inverse model*: ``P_hat`` = the first NSS mode (90 Hz, with the 10 us
    delay) behind the four notches, lifted to ``Ts`` -- relative degree 1
    with two non-minimum-phase zeros (-1.163 +- 0.477j), so its ZPETC
    inverse needs ``m = 1 + 2 = 3``, the paper's ``m``.

    *Disturbance* (synthetic, seeded; the paper scales measured audio data):
    an output disturbance made of two independent white-noise sequences
    through second-order resonators, centres tuned so that the baseline PES
    spectrum peaks at 880 Hz and 1600 Hz, -3 dB widths 150 Hz and 200 Hz (chosen
    from a few trials so that the B0 = 1 reduction lands near the paper's 29 %;
    the other Table 2 columns are then outcomes), with equal PES peak heights;
    plus the NSS sensor noise (1.5e-2 track) and force noise (1e-4 A at Ts,
    free per Ts/2 step).  The audio part is scaled so that the baseline PES
    3 sigma is exactly 33.54 %TP.  No RRO or flutter.

    *Minimum-variance bound*: with a perfect model ``PES = (1 - z^-m Q)
    PES_o``, so the best causal ``Q`` leaves the ``m``-step-ahead prediction
    error of the baseline PES.  Computed from the exact baseline PES spectrum
    (cepstral factorisation) and cross-checked by a long AR model fitted to
    the simulated baseline PES.

Robust design over the 30 nss-v1 cases (beyond the paper)
    The paper designs ``Q`` on the nominal plant; on the 30 benchmark cases
    (10 mechanical variants x loop gain 1, 1.1, 0.9) three of its four
    Table 2 designs are unstable, because the variants move resonances
    (8.2 kHz -> 6.97 kHz, 3 kHz -> 2.85 kHz, 5 kHz -> 4.75 kHz) off the
    notches where ``|Q|`` is still -10 to -16 dB.  :func:`robust_design`
    searches :data:`ROBUST_FAMILY` with
    :func:`servoshape.loopshape.design_q_robust`: fixed zeros
    ``(1 + rho z^-1)^n1 (1 - z^-1)^n2`` (rho 0.5/0.7/1, n1 0..2, n2 0..1)
    times resonance zeros ``beta e^{+-j w_p}`` at none, 6.97 kHz, 6.97 +
    2.85 kHz, 6.97 + 4.75 kHz or all three (beta 0.95 or 1), with or without
    the IIR band-pass (eta = 0.945), alpha 0.8..0.945 and k 0.5..1 (9072
    candidates).  Candidates are ranked by the nominal PES variance
    predicted from the exact baseline PES spectrum times ``|S/S_o|^2``
    (checked against the simulation for all designs, ``robust.proxy_check``)
    and the best one whose closed-loop poles stay within ``|z| <= 1 - 1e-4``
    on all 30 cases, also with ``Q`` scaled by 1.5, wins; it is then
    simulated like the Table 2 designs (extra row, ``robust:`` label).

Optimised Q that survives the next drive (beyond the paper)
    :func:`optimised_design` (:func:`servoshape.optimise_q`): robust rows on
    the uncertainty disc of every case (:func:`case_radius`: each mode
    ``UNC_FREQ`` in frequency, ``UNC_ZETA`` in damping, a sampled cover),
    ``Q`` itself stable and balanced.  The headline is the worst simulated
    PES 3 sigma over the 30 cases (nominal beside it); the design is checked
    on ``DRAW_N`` drives drawn ``DRAW_FREQ`` / ``DRAW_ZETA`` around the cases
    by their closed-loop poles (:func:`evaluate_optimised`); beside the
    converged MV bound (2^17 grid) the bound reachable with the ZPETC inverse
    (:func:`servoshape.qopt.achievable_bound`).

EPS harmonic cancellation (Sec. 4.2)
    ``G(s) = 1/(J s + B)`` with ``J = 5e-4 kg m^2``, ``B = 5e-3 N m s/rad``
    (a 0.1 s mechanical time constant, plausible for an EPS assist motor),
    sampled at 1 ms with 3 ms transport delay plus the ZOH sample, i.e. the
    paper's 4 ms input-to-output delay and ``m = 4``.  Baseline velocity PI
    ``C = Kp + Ki Ts/(1 - z^-1)`` crossing at 5 Hz with its zero at 1 Hz.
    Disturbance: a motor torque ripple whose frequency is 15 Hz at constant
    steering speed (amplitude scaled so the baseline error 3 sigma is the
    paper's 0.20826 rad/s) plus white velocity-sensor noise of 3 sigma
    0.05 rad/s (our choice, near the paper's compensated level, so the
    reduction measures how much of the harmonic is removed).  Variable speed:
    the ripple frequency follows the steering speed, 15 Hz x (1 + 0.4 sin),
    and ``Q`` is re-designed on that frequency at every sample
    (:class:`servoshape.loopshape.ScheduledQ`, state carried across changes).
"""

from __future__ import annotations

import functools
import math
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from scipy import signal

from .._io import atomic_open, write_json
from ..errors import ParameterError
from ..loops.nss import (
    CROSSOVER_HZ,
    baseline_controller,
    hdd_inverse,
    nominal_loop,
    notched_model,
    notched_plant,
)
from ..loopshape import (
    AddOnLoop,
    InverseModel,
    QDesign,
    RobustDesign,
    RobustFamily,
    ScheduledQ,
    assemble_loop,
    design_q,
    design_q_robust,
    loop_margins,
    mv_bound_from_psd,
    mv_bound_from_signal,
    predict_pes_variance,
    robust_stability,
    stable_inverse,
)
from ..lti import ContinuousModel, DiscreteModel, Mode, c2d, modal_sum
from ..metrics import sigma3
from ..plants import Plant, get_plant
from ..qopt import OptimisedQ, achievable_bound, optimise_q
from ..report.figures import save_figure

__all__ = [
    "BASELINE_3SIGMA_PCT",
    "DRAW_FREQ",
    "DRAW_N",
    "DRAW_SEED",
    "DRAW_ZETA",
    "GOAL_DRAWN_FRACTION",
    "GOAL_WORST_PCT",
    "HDD_ALPHA",
    "HDD_BANDS",
    "HDD_DELAY",
    "HDD_GAIN",
    "OPT_DELTA",
    "OPT_N_FIR",
    "OPT_OBJECTIVE",
    "OPT_Q_DELTA",
    "OPT_RADII",
    "OPT_ROTATIONS",
    "PAPER_TABLE2",
    "ROBUST_FAMILY",
    "ROBUST_GAIN_MARGIN",
    "ROBUST_MARGIN",
    "TABLE2_DESIGNS",
    "UNC_FREQ",
    "UNC_GAIN",
    "UNC_INFLATE",
    "UNC_JOINT",
    "UNC_ZETA",
    "baseline_controller",
    "case_psd",
    "case_radius",
    "drawn_drives",
    "eps_loop",
    "eps_simulate",
    "evaluate_optimised",
    "hdd_designs",
    "hdd_inverse",
    "nominal_loop",
    "notched_plant",
    "optimised_design",
    "robust_design",
    "run",
]

BASELINE_3SIGMA_PCT = 33.54  # %TP, the paper's baseline
PAPER_TABLE2: dict[str, tuple[float, float]] = {
    "1": (23.79, 29.07),
    "1+z^-1": (24.33, 27.46),
    "1-z^-2": (24.76, 26.18),
    "IIR bandpass": (26.21, 21.85),
}
HDD_BANDS = (880.0, 1600.0)
HDD_ALPHA = 0.945
HDD_GAIN = 0.8
HDD_DELAY = 3
# (label, b0 spec, band-pass eta)
TABLE2_DESIGNS: tuple[tuple[str, str, float | None], ...] = (
    ("1", "1", None),
    ("1+z^-1", "1+z^-1", None),
    ("1-z^-2", "1-z^-2", None),
    ("IIR bandpass", "1", HDD_ALPHA),
)

# robust design over the 30 nss-v1 cases (beyond the paper); see the module notes
_RES_HZ = (6970.0, 2850.0, 4750.0)  # low ends of the variant spread of the 8.2k/3k/5k modes
ROBUST_FAMILY = RobustFamily(
    alphas=(0.8, 0.825, 0.85, 0.875, 0.9, 0.945),
    gains=(0.5, 0.6, 0.7, 0.8, 0.9, 1.0),
    rhos=(0.5, 0.7, 1.0),
    n1=(0, 1, 2),
    n2=(0, 1),
    notches=(
        (),
        *(
            tuple((fp, beta) for fp in (_RES_HZ[0], *extra))
            for beta in (0.95, 1.0)
            for extra in ((), (_RES_HZ[1],), (_RES_HZ[2],), _RES_HZ[1:])
        ),
    ),
    etas=(None, HDD_ALPHA),
)
ROBUST_MARGIN = 1e-4  # every closed-loop pole radius <= 1 - 1e-4, all 30 cases
ROBUST_GAIN_MARGIN = 1.5  # ... also with Q scaled by 1.5
# optimised Q (beyond the paper): Youla basis, certificate, sequential rotations (servoshape.qopt)
OPT_N_FIR = 128
OPT_RADII = (0.9, 0.95, 0.98)  # fixed pole pairs of R, all inside |z| <= 0.98
OPT_DELTA = 0.1
OPT_Q_DELTA = 0.05  # Re(1 - R g_0) >= OPT_Q_DELTA: Q itself stable
OPT_ROTATIONS = 0  # fixed half-planes: the convex certificate (rotations need phase resolution)
# the nominal objective under the robust rows: the worst-case objective (optimise_q's
# "worst") lowers the worst case further (20.8 vs 24.2 %TP predicted with 24 taps) but its
# Gauss-Newton steps took 4-15 min on the shared 2-core machine against 9 s
OPT_OBJECTIVE = "nominal"
# the certified uncertainty set around every case (each mode's frequency / damping, gain)
UNC_FREQ = 0.02
UNC_ZETA = 0.3
UNC_GAIN = 0.0
UNC_INFLATE = 1.25  # covers the gaps between the samples
UNC_JOINT = 24  # random joint moves of all modes per mechanical variant
# the verification drives drawn around the 30 cases
DRAW_FREQ = 0.01
DRAW_ZETA = 0.3
DRAW_N = 1000
DRAW_SEED = 17
# the goal: worst case over the 30 below the grid design's, >= 99.9 % of drawn drives
GOAL_WORST_PCT = 29.23
GOAL_DRAWN_FRACTION = 0.999

# synthetic audio vibration: target PES peaks, resonator -3 dB widths (Hz)
_AUDIO_PEAKS = (880.0, 1600.0)
_AUDIO_WIDTHS = (150.0, 200.0)
_SEED = 2013

# EPS
EPS_TS = 1e-3
EPS_J = 5e-4  # kg m^2
EPS_B = 5e-3  # N m s / rad
EPS_DELAY = 4
EPS_F0 = 15.0  # Hz
EPS_ALPHA = 0.98
EPS_BASE_3SIGMA = 0.20826  # rad/s (paper, constant speed)
EPS_VAR_BASE_3SIGMA = 0.19402  # rad/s (paper, variable speed)
EPS_NOISE_3SIGMA = 0.05  # rad/s, our sensor-noise choice


def _plant() -> Plant:
    return get_plant("nss-v1")


def hdd_designs(fs: float | None = None) -> dict[str, QDesign]:
    """The four Table 2 designs: two bands, alpha 0.945, k 0.8, m 3."""
    fs = 1.0 / _plant().dt if fs is None else fs
    return {
        label: design_q(HDD_BANDS, HDD_ALPHA, HDD_DELAY, fs, b0=b0, bandpass=eta, gain=HDD_GAIN)
        for label, b0, eta in TABLE2_DESIGNS
    }


def robust_design(
    baseline_psd: np.ndarray,
    *,
    family: RobustFamily = ROBUST_FAMILY,
    variants: list[DiscreteModel] | None = None,
) -> RobustDesign:
    """A ``Q`` stable on all 30 ``nss-v1`` cases (beyond the paper; see the module notes).

    :func:`servoshape.loopshape.design_q_robust` over ``family`` with the
    two audio bands, ``m = 3``, pole radius ``<= 1 - ROBUST_MARGIN`` on every
    case, also with ``Q`` scaled by ``ROBUST_GAIN_MARGIN``.

    Parameters
    ----------
    baseline_psd : numpy.ndarray
        Baseline PES spectrum on the full-circle grid (``var = mean``), shape (N,).
    family : RobustFamily
        The searched family (default :data:`ROBUST_FAMILY`).
    variants : list of DiscreteModel, optional
        The 30 case plants ``notched_plant(v, g)`` in ``Plant.cases()`` order
        (built when omitted).

    Returns
    -------
    RobustDesign

    Examples
    --------
    >>> fam = RobustFamily(alphas=(0.945,), gains=(0.5,), rhos=(1.0,), n1=(2,), n2=(0,),
    ...                    notches=(((6970.0, 0.95), (2850.0, 0.95), (4750.0, 0.95)),))
    >>> rd = robust_design(np.ones(4096), family=fam)
    >>> rd.q.gain, rd.worst_pole_radius <= 1 - ROBUST_MARGIN
    (0.5, True)
    """
    p = _plant()
    cases = p.cases()
    plants = [notched_plant(v, g) for v, g in cases] if variants is None else variants
    return design_q_robust(
        HDD_BANDS,
        HDD_DELAY,
        nominal_loop(),
        hdd_inverse(),
        plants,
        baseline_psd,
        family=family,
        labels=[f"variant {v + 1}, gain {g:g}" for v, g in cases],
        margin=ROBUST_MARGIN,
        gain_margin=ROBUST_GAIN_MARGIN,
    )


@functools.lru_cache(maxsize=4)
def _grid_parts(nfft: int) -> dict[str, Any]:
    """Responses shared by every variant on the half grid: hold + notches, C, inverse."""
    p = _plant()
    fs = 1.0 / p.dt
    f = np.arange(nfft // 2 + 1) * fs / nfft
    f[0] = 1e-9 * fs
    nu = (f, f - fs)
    assert p.input_filter is not None
    hold = [
        (1.0 + np.exp(-2j * np.pi * v * p.input_dt)) * p.input_filter.freqresp(v)[:, 0, 0] / 2.0
        for v in nu
    ]
    inv = hdd_inverse()
    return {
        "f": f,
        "nu": nu,
        "hold": hold,
        "C": baseline_controller().freqresp(f)[:, 0, 0],
        "M": inv.freqresp(f),
        "zm": np.exp(-2j * np.pi * f / fs * inv.delay),
    }


def _mode_parts(variant: int, nfft: int) -> list[tuple[Mode, list[np.ndarray]]]:
    """Per-mode pieces of the notched, held, lifted plant on the half grid of ``nfft`` points.

    The lifted plant at ``Ts`` is ``P(f) = 1/2 sum_{l=0,1} H(nu_l) (1 + z_f^-1)``
    over the two fast-rate images ``nu_0 = f``, ``nu_1 = f - fs`` (``H`` the
    notches times the mode at ``Ts/2``, ``z_f`` the fast shift), exactly; each
    mode contributes one such pair (the plant is a modal sum).
    """
    p = _plant()
    gp = _grid_parts(nfft)
    m = p.variant(variant)
    out = []
    for md in m.modes:
        Pd = c2d(modal_sum(m.gain, [md], delay=m.delay), p.input_dt)
        out.append((md, [gp["hold"][k] * Pd.freqresp(gp["nu"][k])[:, 0, 0] for k in range(2)]))
    return out


def _moved(pr: list[np.ndarray], s: list[np.ndarray], md: Mode, a: Any, z: Any) -> np.ndarray:
    """The mode's lifted response moved to frequency ``a f_j`` and damping ``z`` (broadcasting)."""
    w = 2.0 * np.pi * md.freq
    w2 = a * w
    return np.asarray(
        sum(
            pr[k]
            * (s[k] ** 2 + 2.0 * md.zeta * w * s[k] + w * w)
            / (s[k] ** 2 + 2.0 * z * w2 * s[k] + w2 * w2)
            for k in range(2)
        )
    )


def _g_of(P: np.ndarray, gp: dict[str, Any]) -> np.ndarray:
    """``g = (M P - z^-m)/(1 + C P)`` from responses (broadcasting over leading axes)."""
    return np.asarray((gp["M"] * P - gp["zm"]) / (1.0 + gp["C"] * P))


def case_radius(
    *,
    freq_spread: float = UNC_FREQ,
    zeta_spread: float = UNC_ZETA,
    gain_spread: float = UNC_GAIN,
    nfft: int = 1 << 15,
    joint: int = UNC_JOINT,
    seed: int = _SEED,
) -> np.ndarray:
    """Frequency-wise radius of ``g = S_o (z^-m P_hat^-1 P - z^-m)`` over the uncertainty set.

    The set around each of the 30 cases: every flexible mode moved in
    frequency by up to ``freq_spread`` and in damping by up to
    ``zeta_spread`` (relative), all at once, and the gain by up to
    ``gain_spread``.  For every mode a grid of its frequency (steps of
    ``0.5 zeta_min``, half the half-power width, near the mode; the two
    extremes everywhere, where the response is monotone in the frequency)
    and damping (low, nominal, high) gives perturbed plants ``P_i + Delta
    P_j`` (the plant is a modal sum; :func:`_mode_parts` is the exact
    fast-rate decomposition, the moved mode its continuous-time denominator
    ratio at each fast-rate image), and their ``g`` exactly (a Moebius map
    of ``P``).  The radius is the larger of (a) the sum over the modes of
    each mode's largest ``|g - g_i|`` plus the gain's and (b) the largest
    over ``joint`` random joint moves of all modes and the gain (``g`` is not
    linear in ``P`` where ``|1 + C P|`` is small), times ``UNC_INFLATE`` for
    the gaps between the samples.  A dense cover, not a proof for the whole
    continuous set: the tests check it against exact drawn drives, and every
    design is verified on drawn drives by its closed-loop poles.

    Parameters
    ----------
    freq_spread, zeta_spread, gain_spread : float
        Relative spreads of mode frequency, mode damping and gain.
    nfft : int
        Full-circle grid (the radius is on its half grid).
    joint : int
        Random joint moves per mechanical variant.
    seed : int
        Seed of the joint moves.

    Returns
    -------
    numpy.ndarray
        Radius of ``g`` (dimensionless), shape (30, nfft/2 + 1), in ``Plant.cases()`` order.

    Examples
    --------
    >>> case_radius(nfft=1 << 10, joint=2).shape
    (30, 513)
    """
    p = _plant()
    fs = 1.0 / p.dt
    cases = p.cases()
    gp = _grid_parts(int(nfft))
    f = gp["f"]
    s = [2j * np.pi * f, 2j * np.pi * (f - fs)]
    rng = np.random.default_rng(seed)
    out = np.zeros((len(cases), f.size))
    for v in sorted({v for v, _g in cases}):
        parts = _mode_parts(v, int(nfft))
        idx = [i for i, (vv, _g) in enumerate(cases) if vv == v]
        G = np.array([cases[i][1] for i in idx])[:, None]
        P0: np.ndarray = np.sum([pr[0] + pr[1] for _md, pr in parts], axis=0)
        g0 = _g_of(G * P0, gp)
        dev = np.zeros((len(idx), f.size))
        for md, pr in parts:
            if md.freq <= 0.0:
                continue
            pj = pr[0] + pr[1]
            zetas = (md.zeta * (1.0 - zeta_spread), md.zeta, md.zeta * (1.0 + zeta_spread))
            nfs = max(3, math.ceil(2.0 * freq_spread / (0.5 * zetas[0])) + 1)
            near = np.flatnonzero(
                np.abs(f - md.freq) <= (3.0 * freq_spread + 20.0 * md.zeta) * md.freq
            )
            dj = np.zeros((len(idx), f.size))
            a_all = np.linspace(1.0 - freq_spread, 1.0 + freq_spread, nfs)
            for j, a in enumerate(a_all):
                sel = np.arange(f.size) if j in (0, nfs - 1) else near
                sub = {k: gp[k][sel] for k in ("M", "zm", "C")}
                for z in zetas:
                    pp = _moved([pr[0][sel], pr[1][sel]], [s[0][sel], s[1][sel]], md, a, z)
                    gq = _g_of(G * (P0[sel] + pp - pj[sel]), sub)
                    dj[:, sel] = np.maximum(dj[:, sel], np.abs(gq - g0[:, sel]))
            dev += dj
        for eps in (-gain_spread, gain_spread):
            if eps:
                dev += np.abs(_g_of(G * (1.0 + eps) * P0, gp) - g0)
        jmax = np.zeros((len(idx), f.size))
        for _ in range(int(joint)):
            Pj = sum(
                _moved(
                    pr,
                    s,
                    md,
                    rng.uniform(1.0 - freq_spread, 1.0 + freq_spread),
                    md.zeta * rng.uniform(1.0 - zeta_spread, 1.0 + zeta_spread),
                )
                if md.freq > 0.0
                else pr[0] + pr[1]
                for md, pr in parts
            )
            eps = rng.uniform(-gain_spread, gain_spread) if gain_spread else 0.0
            jmax = np.maximum(jmax, np.abs(_g_of(G * (1.0 + eps) * Pj, gp) - g0))
        out[idx] = UNC_INFLATE * np.maximum(dev, jmax)
    return out


def drawn_drives(
    n: int,
    seed: int,
    *,
    freq_spread: float = DRAW_FREQ,
    zeta_spread: float = DRAW_ZETA,
) -> list[tuple[int, DiscreteModel]]:
    """``n`` drives drawn around the 30 ``nss-v1`` cases (case ``k mod 30`` for draw ``k``).

    Every mode's frequency scaled by ``U(1 - freq_spread, 1 + freq_spread)``
    and damping by ``U(1 - zeta_spread, 1 + zeta_spread)``, independently;
    the case's loop gain kept.  Built exactly (modal sum, notches, hold, lift).

    Returns
    -------
    list of (int, DiscreteModel)
        The case index and the loop plant (input A, output track) of each drive.

    Examples
    --------
    >>> [k for k, _P in drawn_drives(3, seed=1)]
    [0, 1, 2]
    """
    p = _plant()
    cases = p.cases()
    rng = np.random.default_rng(seed)
    out = []
    for k in range(int(n)):
        ci = k % len(cases)
        v, g = cases[ci]
        m = p.variant(v)
        modes = [
            Mode(
                md.freq * rng.uniform(1.0 - freq_spread, 1.0 + freq_spread),
                md.zeta * rng.uniform(1.0 - zeta_spread, 1.0 + zeta_spread),
                md.residue,
                md.residue_s,
            )
            if md.freq > 0.0
            else md
            for md in m.modes
        ]
        model = modal_sum(m.gain, modes, delay=m.delay)
        out.append((ci, notched_model(model, force=False).scale_output(g)))
    return out


def _grid_case_three_sigma(
    q: QDesign, variants: list[DiscreteModel], per_case: np.ndarray
) -> list[float]:
    """Predicted 3 sigma of a structured ``Q`` on every case: ``mean(Phi_o,i |S_i/S_o,i|^2)``."""
    N = per_case.shape[1]
    f = np.arange(N // 2 + 1) / (N * _plant().dt)
    f[0] = 1e-6 / (N * _plant().dt)
    wts = np.full(f.size, 2.0 / N)
    wts[0] = wts[-1] = 1.0 / N
    C, inv = baseline_controller(), hdd_inverse()
    out = []
    for Pv, pc in zip(variants, per_case, strict=True):
        r = AddOnLoop(Pv, C, q, inv).sensitivity(f) / AddOnLoop(Pv, C).sensitivity(f)
        out.append(3.0 * math.sqrt(float(np.sum(wts * pc[: N // 2 + 1] * np.abs(r) ** 2))))
    return out


def evaluate_optimised(
    oq: OptimisedQ,
    variants: list[DiscreteModel],
    w: np.ndarray,
    discard: int,
    *,
    n_drawn: int = DRAW_N,
    seed: int = DRAW_SEED,
    all_cases: bool = True,
) -> dict[str, Any]:
    """Time-domain worst case and drawn-drive stability of an optimised ``Q``.

    The PES 3 sigma (``metrics.sigma3``, in the units of ``w`` x 100) is
    simulated on every case (``all_cases``) or on the case of the largest
    predicted variance; ``worst_three_sigma_pct`` is the largest simulated.
    ``n_drawn`` drives from :func:`drawn_drives` are checked by the
    closed-loop poles of the add-on loop with ``Q``'s shipped (balanced)
    realisation.

    Returns
    -------
    dict
        ``worst_three_sigma_pct``, ``worst_case``, ``case_three_sigma_pct``
        (simulated, per simulated case), ``drawn_drives``,
        ``drawn_stable_fraction``, ``drawn_worst_pole_radius``,
        ``drawn_unstable_cases``, ``q_stable``, ``q_pole_radius``,
        ``q_states``, ``q_max_entry``, ``drawn_check_seconds``.
    """
    order = (
        list(range(len(variants)))
        if all_cases
        else [int(np.argmax(oq.case_variance))]
        if oq.case_variance.size
        else []
    )
    sims = {
        i: sigma3(_simulate(oq.closed_loop(variants[i]), w)[discard:, 0] * 100.0) for i in order
    }
    worst_i = max(sims, key=lambda i: sims[i]) if sims else None
    t0 = time.perf_counter()
    rad = []
    bad = []
    for ci, P in drawn_drives(n_drawn, seed):
        r = float(np.max(np.abs(oq.closed_loop(P).poles())))
        rad.append(r)
        if not r < 1.0:
            bad.append(ci)
    radius = np.array(rad)
    return {
        "worst_three_sigma_pct": math.nan if worst_i is None else sims[worst_i],
        "worst_case": None if worst_i is None else oq.labels[worst_i],
        "case_three_sigma_pct": {oq.labels[i]: v for i, v in sims.items()},
        "worst_predicted_three_sigma_pct": oq.worst_three_sigma,
        "drawn_drives": int(n_drawn),
        "drawn_stable_fraction": float(np.mean(radius < 1.0)) if radius.size else math.nan,
        "drawn_worst_pole_radius": float(np.max(radius, initial=0.0)),
        "drawn_unstable_cases": sorted({oq.labels[c] for c in bad}),
        "q_stable": oq.q_stable,
        "q_pole_radius": oq.q_pole_radius,
        "q_states": oq.q_model.n_states,
        "q_max_entry": oq.q_max_entry,
        "drawn_check_seconds": time.perf_counter() - t0,
    }


def case_psd(
    variants: list[DiscreteModel], filt: Any, scale: float, sig: dict[str, float], nfft: int
) -> np.ndarray:
    """Each case's own baseline PES spectrum (full circle, track^2), shape (n, nfft)."""
    C = baseline_controller()
    return np.array([_pes_psd_full(AddOnLoop(Pv, C), filt, scale, sig, nfft) for Pv in variants])


def optimised_design(
    baseline_psd: np.ndarray,
    *,
    variants: list[DiscreteModel] | None = None,
    n_fir: int = OPT_N_FIR,
    rotations: int = OPT_ROTATIONS,
    objective: str = OPT_OBJECTIVE,
    per_case_psd: np.ndarray | None = None,
    g_radius: np.ndarray | None = None,
    robust: bool = True,
) -> OptimisedQ:
    """The convex-optimised ``Q`` on ``nss-v1`` (beyond the paper; :mod:`servoshape.qopt`).

    :func:`servoshape.qopt.optimise_q` with ``m = 3``: ``R`` = ``n_fir`` FIR
    taps plus fixed pole pairs at the two audio bands (radii
    :data:`OPT_RADII`, all ``<= 0.98``), minimising ``objective``
    (:data:`OPT_OBJECTIVE`: the nominal predicted variance; ``"worst"``: the
    worst over the 30 cases, each through its own ``S``), certificate
    ``Re(1 + R Delta_g_i) - r_i |R| >= OPT_DELTA`` with ``r_i`` the radius of
    every case's uncertainty set (:func:`case_radius`: modes ``UNC_FREQ`` in frequency,
    ``UNC_ZETA`` in damping, gain ``UNC_GAIN``), ``Q`` itself stable
    (``Re(1 - R g_0) >= OPT_Q_DELTA``), ``rotations`` half-plane rotations.

    Parameters
    ----------
    baseline_psd : numpy.ndarray
        Baseline PES spectrum on the full-circle grid (``var = mean``), shape (N,).
    variants : list of DiscreteModel, optional
        The 30 case plants (built when omitted).
    n_fir : int
        FIR taps of the basis.
    rotations : int
        Half-plane rotations.
    objective : {"worst", "nominal"}
        What is minimised (:func:`servoshape.optimise_q`).
    per_case_psd : numpy.ndarray, optional
        Each case's baseline PES spectrum, shape (30, N) (default: the nominal
        disturbance through each case's baseline loop).
    g_radius : numpy.ndarray, optional
        The uncertainty radius of ``Delta g``, shape (30, N/2 + 1) (default
        :func:`case_radius` on the grid of ``baseline_psd`` when ``robust``).
    robust : bool
        Certify the uncertainty discs (False: the 30 cases only).

    Returns
    -------
    OptimisedQ

    Examples
    --------
    >>> w = 2 * np.pi * np.arange(4096) / 4096
    >>> oq = optimised_design(1.0 + 0.0 * w, n_fir=2, rotations=0)
    >>> oq.all_stable, oq.q_stable, oq.pole_radius.size
    (True, True, 30)
    """
    p = _plant()
    cases = p.cases()
    plants = [notched_plant(v, g) for v, g in cases] if variants is None else variants
    rad = g_radius
    if rad is None and robust:
        rad = case_radius(nfft=int(np.asarray(baseline_psd).size))
    return optimise_q(
        nominal_loop(),
        hdd_inverse(),
        plants,
        baseline_psd,
        bands_hz=HDD_BANDS,
        radii=OPT_RADII,
        n_fir=n_fir,
        delta=OPT_DELTA,
        labels=[f"variant {v + 1}, gain {g:g}" for v, g in cases],
        rotations=rotations,
        objective=objective,
        case_psd=per_case_psd,
        g_radius=rad,
        q_delta=OPT_Q_DELTA,
    )


# --------------------------------------------------------------------------- simulation


def _simulate(model: DiscreteModel, u: np.ndarray) -> np.ndarray:
    """Exact simulation (``servoshape.sim`` when present, else a state recursion)."""
    try:
        from ..sim import simulate

        return np.asarray(simulate(model, u))
    except ImportError:  # pragma: no cover - sim is part of the package
        x = np.zeros(model.n_states)
        U = np.atleast_2d(u.T).T
        Bu = U @ model.B.T
        X = np.empty((U.shape[0], model.n_states))
        for k in range(U.shape[0]):
            X[k] = x
            x = model.A @ x + Bu[k]
        return np.asarray(X @ model.C.T + U @ model.D.T)


def _resonator(f0: float, width: float, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """Second-order band-pass (unit peak gain) at f0 with -3 dB width ``width`` (Hz)."""
    r = math.exp(-math.pi * width / fs)
    w = 2 * math.pi * f0 / fs
    a = np.array([1.0, -2 * r * math.cos(w), r * r])
    b = np.array([1.0, 0.0, -1.0])
    g = abs(np.polyval(a[::-1], np.exp(-1j * w)) / np.polyval(b[::-1], np.exp(-1j * w)))
    return b * g, a


def _audio_filters(base: AddOnLoop, fs: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Resonators whose baseline PES spectra peak at 880 / 1600 Hz with equal heights."""
    f = np.linspace(300.0, 3000.0, 27001)
    So = np.abs(base.sensitivity(f))
    filt = []
    for peak, width in zip(_AUDIO_PEAKS, _AUDIO_WIDTHS, strict=True):
        centre = peak
        for _ in range(20):  # fixed point: move the centre until the PES peak sits at `peak`
            b, a = _resonator(centre, width, fs)
            _w, h = signal.freqz(b, a, worN=f, fs=fs)
            fpk = f[np.argmax(np.abs(h) * So)]
            if abs(fpk - peak) < 0.2:
                break
            centre += peak - fpk
        b, a = _resonator(centre, width, fs)
        _w, h = signal.freqz(b, a, worN=f, fs=fs)
        filt.append((b / float(np.max(np.abs(h) * So)), a))
    return filt


def _welch(x: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    n = min(4096, x.size // 4)
    f, pxx = signal.welch(x, fs=fs, nperseg=n)
    return f, pxx


# --------------------------------------------------------------------------- EPS


def eps_plant() -> DiscreteModel:
    """EPS motor velocity plant ``1/(J s + B)`` at 1 ms, 4-sample input-output delay."""
    one = np.ones((1, 1))
    cont = ContinuousModel(-EPS_B / EPS_J * one, one / EPS_J, one, 0 * one, delay=3e-3)
    d = c2d(cont, EPS_TS)
    return DiscreteModel(d.A, d.B, d.C, d.D, EPS_TS, ("torque",), ("velocity",))


def eps_controller() -> DiscreteModel:
    """Baseline velocity PI crossing at 5 Hz, zero at 1 Hz (rad/s error -> N m)."""
    P = eps_plant()
    kp = 1.0 / abs(P.freqresp([5.0])[0, 0, 0])
    ki = kp * 2 * math.pi * 1.0
    # C = kp + ki Ts / (1 - z^-1): x[k+1] = x[k] + e[k], u = ki Ts x + (kp + ki Ts) e
    one = np.ones((1, 1))
    return DiscreteModel(
        one, one, ki * EPS_TS * one, (kp + ki * EPS_TS) * one, EPS_TS, ("error",), ("torque",)
    )


def eps_loop(freq: float = EPS_F0) -> AddOnLoop:
    """EPS loop with a single-band ``Q`` at ``freq`` (m = 4, exact inverse)."""
    P = eps_plant()
    q = design_q([freq], EPS_ALPHA, EPS_DELAY, 1.0 / EPS_TS)
    Pd = DiscreteModel(P.A, np.hstack([P.B, P.B]), P.C, np.hstack([P.D, P.D]), EPS_TS)
    return assemble_loop(Pd, eps_controller(), q, stable_inverse(P, EPS_DELAY))


def eps_simulate(
    torque: np.ndarray, noise: np.ndarray, freqs: np.ndarray | None, *, fixed: float | None = None
) -> np.ndarray:
    """EPS loop sample by sample, ``Q`` scheduled on ``freqs`` (Hz) or fixed; returns the error.

    ``freqs=None`` and ``fixed=None`` runs the baseline.  Blocks: plant with
    the torque ripple at its input, PI, exact ``z^-4 P^-1``, ``z^-4`` and the
    DF-II-transposed scheduled ``Q``.

    Parameters
    ----------
    torque : numpy.ndarray
        Torque ripple at the plant input (N m), shape (N,).
    noise : numpy.ndarray
        Velocity-sensor noise (rad/s), shape (N,).
    freqs : numpy.ndarray or None
        Disturbance frequency per sample (Hz), shape (N,).
    fixed : float, optional
        Run a fixed ``Q`` at this frequency instead of the schedule.

    Returns
    -------
    numpy.ndarray
        Velocity error ``-(y + noise)`` (rad/s), shape (N,).
    """
    P = eps_plant()
    Cc = eps_controller()
    inv = stable_inverse(P, EPS_DELAY).model
    n = torque.size
    use_q = freqs is not None or fixed is not None
    sq = ScheduledQ(EPS_ALPHA, EPS_DELAY, 1.0 / EPS_TS) if use_q else None
    xp = np.zeros(P.n_states)
    xc = np.zeros(Cc.n_states)
    xi = np.zeros(inv.n_states)
    dl = np.zeros(EPS_DELAY)
    err = np.empty(n)
    Ap, Bp, Cp = P.A, P.B[:, 0], P.C[0]
    Ac, Bc, Ccc, Dc = Cc.A, Cc.B[:, 0], Cc.C[0], float(Cc.D[0, 0])
    Ai, Bi, Ci, Di = inv.A, inv.B[:, 0], inv.C[0], float(inv.D[0, 0])
    for k in range(n):
        ym = float(Cp @ xp) + noise[k]
        e = -ym
        c = float(Ccc @ xc) + Dc * e
        v = 0.0
        if sq is not None:
            uhat = float(Ci @ xi) + Di * ym
            fk = fixed if fixed is not None else float(freqs[k])  # type: ignore[index]
            v = sq.step(uhat - dl[-1], fk)
            xi = Ai @ xi + Bi * ym
        u = c - v
        dl[1:] = dl[:-1]
        dl[0] = u
        xp = Ap @ xp + Bp * (u + torque[k])
        xc = Ac @ xc + Bc * e
        err[k] = e
    return err


def _eps_study(out: Path, quick: bool, rng: np.random.Generator) -> dict[str, Any]:
    fs = 1.0 / EPS_TS
    n = 6000 if quick else 30000
    t = np.arange(n) * EPS_TS
    discard = 2000
    noise = rng.standard_normal(n) * EPS_NOISE_3SIGMA / 3.0
    phase0 = rng.uniform(0, 2 * math.pi)
    zero = np.zeros(n)
    # constant speed: ripple at 15 Hz, unit torque amplitude, scaled afterwards
    rip = np.sin(2 * math.pi * EPS_F0 * t + phase0)
    e_r = eps_simulate(rip, zero, None)
    e_n = eps_simulate(zero, noise, None)
    a = _scale_to(e_r[discard:], e_n[discard:], EPS_BASE_3SIGMA)
    base = a * e_r + e_n
    comp = eps_simulate(a * rip, noise, None, fixed=EPS_F0)
    s_base, s_comp = sigma3(base[discard:]), sigma3(comp[discard:])
    # variable speed: the frequency follows the steering speed
    fvar = EPS_F0 * (1.0 + 0.4 * np.sin(2 * math.pi * 0.25 * t))
    ph = phase0 + 2 * math.pi * np.cumsum(fvar) * EPS_TS
    rip_v = np.sin(ph)
    ev_r = eps_simulate(rip_v, zero, None)
    av = _scale_to(ev_r[discard:], e_n[discard:], EPS_VAR_BASE_3SIGMA)
    vbase = av * ev_r + e_n
    vfixed = eps_simulate(av * rip_v, noise, None, fixed=EPS_F0)
    vsched = eps_simulate(av * rip_v, noise, fvar)
    sv = [sigma3(x[discard:]) for x in (vbase, vfixed, vsched)]
    loop = eps_loop()
    stable = loop.is_stable()
    figs = _eps_figures(out, t, base, comp, vbase, vsched, fvar, fs, discard)
    return {
        "plant": {"J": EPS_J, "B": EPS_B, "ts": EPS_TS, "delay_samples": EPS_DELAY},
        "alpha": EPS_ALPHA,
        "constant_speed": {
            "three_sigma_before": s_base,
            "three_sigma_after": s_comp,
            "reduction_pct": 100 * (1 - s_comp / s_base),
            "paper_reduction_pct": 74.77,
        },
        "variable_speed": {
            "three_sigma_before": sv[0],
            "three_sigma_fixed_q": sv[1],
            "three_sigma_scheduled_q": sv[2],
            "reduction_pct": 100 * (1 - sv[2] / sv[0]),
            "paper": {"before": 0.19402, "after": 0.102},
        },
        "stable": stable,
        "figures": figs,
    }


def _scale_to(x: np.ndarray, y: np.ndarray, target3s: float) -> float:
    """``a`` with ``sigma3(a x + y) = target3s`` (a > 0; the ``ddof=1`` std of metrics.sigma3)."""
    x = x - x.mean()
    y = y - y.mean()
    vx, cxy, vy = float(x @ x), float(x @ y), float(y @ y)
    n = x.size
    t2 = (target3s / 3.0) ** 2 * (n - 1)
    disc = cxy * cxy - vx * (vy - t2)
    if disc < 0 or vy >= t2:
        msg = "the noise alone exceeds the target 3 sigma; lower the noise level"
        raise ParameterError(msg)
    return float((-cxy + math.sqrt(disc)) / vx)


# --------------------------------------------------------------------------- figures


def _fig_path(out: Path, name: str) -> Path:
    return out / name


def _db(x: np.ndarray) -> np.ndarray:
    return np.asarray(20 * np.log10(np.maximum(np.abs(x), 1e-12)))


def _eps_figures(
    out: Path,
    t: np.ndarray,
    base: np.ndarray,
    comp: np.ndarray,
    vbase: np.ndarray,
    vsched: np.ndarray,
    fvar: np.ndarray,
    fs: float,
    discard: int,
) -> list[dict[str, str]]:
    import matplotlib.pyplot as plt

    figs = []
    fig, ax = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    ax[0].plot(t, vbase, lw=0.6, label="baseline")
    ax[0].plot(t, vsched, lw=0.6, label="scheduled Q")
    ax[0].set_ylabel("velocity error (rad/s)")
    ax[0].legend()
    ax[1].plot(t, fvar)
    ax[1].set_ylabel("ripple frequency (Hz)")
    ax[1].set_xlabel("time (s)")
    save_figure(fig, _fig_path(out, "fig10_eps_variable_speed.png"), dpi=110)
    figs.append(
        {
            "file": "fig10_eps_variable_speed.png",
            "caption": "EPS variable-speed test: error without and with the scheduled Q",
        }
    )
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for x, lab in ((base, "baseline"), (comp, "with Q")):
        f, p = _welch(x[discard:], fs)
        ax.semilogy(f, p, label=lab)
    ax.set_xlim(0, 60)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("PSD ((rad/s)^2/Hz)")
    ax.legend()
    save_figure(fig, _fig_path(out, "fig11_eps_spectra.png"), dpi=110)
    figs.append(
        {"file": "fig11_eps_spectra.png", "caption": "EPS constant speed: error spectra (15 Hz)"}
    )
    return figs


def _hdd_figures(
    out: Path,
    designs: dict[str, QDesign],
    base: AddOnLoop,
    loops: dict[str, AddOnLoop],
    pes: dict[str, np.ndarray],
    fs: float,
) -> list[dict[str, str]]:
    import matplotlib.pyplot as plt

    figs: list[dict[str, str]] = []
    f = np.linspace(5.0, fs / 2, 4000)

    def add(fig: Any, name: str, caption: str) -> None:
        save_figure(fig, _fig_path(out, name), dpi=110)
        figs.append({"file": name, "caption": caption})

    # Fig. 3 / 4: alpha 0.993 and 0.945 at 3 kHz, m = 2
    ex = {a: design_q([3000.0], a, 2, fs) for a in (0.945, 0.993)}
    fig, ax = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for a, q in ex.items():
        ax[0].plot(f, _db(q.one_minus_zmq(f)), label=f"alpha={a}")
        ax[1].plot(f, _db(q.q(f)), label=f"alpha={a}")
    ax[0].set_ylabel("|1 - z^-m Q| (dB)")
    ax[1].set_ylabel("|Q| (dB)")
    ax[1].set_xlabel("frequency (Hz)")
    ax[0].legend()
    add(fig, "fig3_q_examples.png", "Fig. 3: Q and 1 - z^-mQ, 3 kHz, m = 2")
    So = base.sensitivity(f)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(f, _db(So), ":", label="S_o")
    for a, q in ex.items():
        ax.plot(f, _db(So * q.one_minus_zmq(f)), label=f"S_o(1 - z^-mQ), alpha={a}")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("|S| (dB)")
    ax.legend()
    add(fig, "fig4_sensitivity_examples.png", "Fig. 4: sensitivity with the Fig. 3 designs")
    # Fig. 5: B0 = 1, 1 + 0.7 z^-1, IIR band-pass
    f5 = {
        "B0 = 1": design_q([3000.0], 0.945, 2, fs),
        "B0 = 1 + 0.7z^-1": design_q([3000.0], 0.945, 2, fs, b0="1+0.7z^-1"),
        "IIR band-pass": design_q([3000.0], 0.945, 2, fs, bandpass=0.945),
    }
    fig, ax = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for lab, q in f5.items():
        ax[0].plot(f, _db(q.one_minus_zmq(f)), label=lab)
        ax[1].plot(f, _db(q.q(f)), label=lab)
    ax[0].set_ylabel("|1 - z^-m Q| (dB)")
    ax[1].set_ylabel("|Q| (dB)")
    ax[1].set_xlabel("frequency (Hz)")
    ax[0].legend()
    add(fig, "fig5_fixed_zeros.png", "Fig. 5: fixed zeros and the IIR band-pass cascade")
    # Fig. 6: plant
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for v in range(_plant().n_variants):
        ax.semilogx(f, _db(notched_plant(v, force=False).freqresp(f)[:, 0, 0]), lw=0.6)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("|P| (dB track/A)")
    add(fig, "fig6_plant.png", "Fig. 6: notched nss-v1 plant at Ts, 10 variants")
    # Fig. 7: PES spectra
    fig, ax = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for i, key in enumerate(("baseline", "1")):
        fr, pxx = _welch(pes[key], fs)
        ax[i].plot(fr, 10 * np.log10(pxx))
        ax[i].set_ylabel("PSD (dB %TP^2/Hz)")
        ax[i].set_title("baseline" if key == "baseline" else "with Q (B0 = 1)")
    ax[1].set_xlabel("frequency (Hz)")
    add(fig, "fig7_pes_spectra.png", "Fig. 7: PES spectra without and with local loop shaping")
    # Fig. 8: HDD Q designs and S
    fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for lab, q in designs.items():
        ax[0].plot(f, _db(q.one_minus_zmq(f)), label=f"B0 = {lab}")
        ax[1].plot(f, _db(q.q(f)), label=f"B0 = {lab}")
        ax[2].plot(f, _db(loops[lab].sensitivity(f)), label=f"B0 = {lab}")
    ax[2].plot(f, _db(So), "k:", label="S_o")
    ax[0].set_ylabel("|1 - z^-m Q| (dB)")
    ax[1].set_ylabel("|Q| (dB)")
    ax[2].set_ylabel("|S| (dB)")
    ax[2].set_xlabel("frequency (Hz)")
    ax[0].legend(fontsize=7)
    add(fig, "fig8_hdd_q.png", "Fig. 8: HDD two-band Q (880/1600 Hz), 1 - z^-mQ and S")
    # Fig. 9: time traces
    fig, ax = plt.subplots(figsize=(7, 3.5))
    n = min(2000, pes["baseline"].size)
    tt = np.arange(n) / fs * 1e3
    ax.plot(tt, pes["baseline"][:n], lw=0.6, label="baseline")
    ax.plot(tt, pes["1"][:n], lw=0.6, label="with Q (B0 = 1)")
    ax.set_xlabel("time (ms)")
    ax.set_ylabel("PES (%TP)")
    ax.legend()
    add(fig, "fig9_pes_time.png", "Fig. 9: PES time traces")
    return figs


def _robust_figure(
    out: Path,
    q_paper: QDesign,
    rd: RobustDesign,
    base: AddOnLoop,
    variants: list[DiscreteModel],
    inv: InverseModel,
    fs: float,
) -> list[dict[str, str]]:
    """|S| of the paper's B0 = 1 design and of the robust design on all 30 cases."""
    import matplotlib.pyplot as plt

    f = np.linspace(5.0, fs / 2, 3000)
    So = _db(base.sensitivity(f))
    fig, ax = plt.subplots(2, 1, figsize=(7, 6), sharex=True, sharey=True)
    for a, (q, title) in zip(
        ax, ((q_paper, "paper B0 = 1 (k = 0.8, alpha = 0.945)"), (rd.q, f"robust: {rd.label}"))
    ):
        for Pv in variants:
            loop = AddOnLoop(Pv, base.controller, q, inv)
            stable = loop.is_stable()
            a.plot(f, _db(loop.sensitivity(f)), lw=0.5, color="C0" if stable else "C3")
        nom = AddOnLoop(base.plant, base.controller, q, inv)
        a.plot(f, _db(nom.sensitivity(f)), "k", lw=1.2, label="nominal")
        a.plot(f, So, "k:", lw=1.0, label="S_o nominal")
        a.set_title(title, fontsize=8)
        a.set_ylabel("|S| (dB)")
        a.set_ylim(-40, 30)
        a.legend(fontsize=7, loc="lower right")
    ax[1].set_xlabel("frequency (Hz)")
    name = "fig12_robust_sensitivity.png"
    save_figure(fig, _fig_path(out, name), dpi=110)
    return [
        {
            "file": name,
            "caption": (
                "Beyond the paper: |S| on all 30 nss-v1 cases (blue stable, red unstable "
                "loop) for the paper's B0 = 1 design and the robust design"
            ),
        }
    ]


def _optimised_figure(
    out: Path,
    rows: list[dict[str, Any]],
    opt: dict[str, Any],
    pes: dict[str, np.ndarray],
    bound: float,
    s0: float,
    fs: float,
) -> list[dict[str, str]]:
    """3 sigma of every design beside the bounds, and the PES spectra (optimised vs the rest)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    labels = [
        "baseline",
        *(str(r["b0"]).split(":")[0] for r in rows),
        "optimised (nominal)",
        "optimised (worst of 30)",
    ]
    vals = [
        s0,
        *(float(r["three_sigma_pct"]) for r in rows),
        float(opt["three_sigma_pct"]),
        float(opt["worst_three_sigma_pct"]),
    ]
    ok = [
        True,
        *(bool(r["stable_all_variants"]) for r in rows),
        bool(opt["stable_all_variants"]),
        bool(opt["stable_all_variants"]),
    ]
    ax[0].bar(range(len(vals)), vals, color=["C0" if o else "C3" for o in ok])
    ax[0].axhline(bound, color="k", ls="--", lw=1.0, label=f"MV bound {bound:.2f}")
    ach = float(opt["achievable_bound_three_sigma_pct"])
    ax[0].axhline(ach, color="C2", ls=":", lw=1.2, label=f"reachable with the inverse {ach:.2f}")
    ax[0].axhline(
        float(opt["goal_worst_three_sigma_pct"]),
        color="C1",
        ls="-.",
        lw=1.0,
        label=f"grid design, worst case {opt['goal_worst_three_sigma_pct']:.2f}",
    )
    ax[0].set_xticks(range(len(vals)))
    ax[0].set_xticklabels(labels, rotation=30, fontsize=7)
    ax[0].set_ylabel("PES 3 sigma (%TP)")
    ax[0].legend(fontsize=7)
    for key, lab in (
        ("baseline", "baseline"),
        ("1", "B0 = 1"),
        ("robust", "grid search"),
        ("optimised", "optimised"),
    ):
        fr, pxx = _welch(pes[key], fs)
        ax[1].semilogy(fr, pxx, lw=0.8, label=lab)
    ax[1].set_xlim(0, 4000)
    ax[1].set_xlabel("frequency (Hz)")
    ax[1].set_ylabel("PES PSD (%TP^2/Hz)")
    ax[1].legend(fontsize=7)
    name = "fig13_optimised_q.png"
    save_figure(fig, _fig_path(out, name), dpi=110)
    return [
        {
            "file": name,
            "caption": (
                "Beyond the paper: simulated PES 3 sigma of the Table 2 designs (red: unstable "
                "on some of the 30 cases), the grid-searched robust Q and the convex-optimised "
                "Q (nominal plant and worst of the 30 cases) beside the minimum-variance bound "
                "and the bound reachable with the chosen inverse; PES spectra on the nominal "
                f"plant. Optimised Q stable on {100 * opt['drawn_stable_fraction']:.1f} % of "
                f"{opt['drawn_drives']} drawn drives"
            ),
        }
    ]


# --------------------------------------------------------------------------- run


def _pes_psd_full(
    loop: AddOnLoop, filt: Any, scale: float, sig: dict[str, float], nfft: int
) -> Any:
    """Exact two-sided PES spectrum of a loop on the full-circle grid (track^2 per rad/sample)."""
    fs = 1.0 / loop.plant.dt
    fgrid = np.arange(nfft) * fs / nfft
    H = loop.closed_loop().freqresp(fgrid)[:, 0, :]  # pes from [d, force0, force1]
    Hd = H[:, 0]
    psd = sig["sensor"] ** 2 * np.abs(Hd) ** 2
    for j in range(1, H.shape[1]):
        psd = psd + sig["force"] ** 2 * np.abs(H[:, j]) ** 2
    zi = np.exp(-2j * np.pi * fgrid / fs)
    for b, a in filt:
        F = np.polyval(b[::-1], zi) / np.polyval(a[::-1], zi)
        psd = psd + (scale**2) * np.abs(Hd * F) ** 2
    return psd


def run(out: Path, *, quick: bool = False) -> dict[str, Any]:
    """Run the Chen et al. (2013) reproduction; write figures/CSV into ``out``.

    Parameters
    ----------
    out : pathlib.Path
        Output directory (created).
    quick : bool
        Short records (for tests); the full run simulates 1000 revolutions.

    Returns
    -------
    dict
        The summary (see the module notes and ``studies/__init__``).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    p = _plant()
    fs = 1.0 / p.dt
    rng = np.random.default_rng(_SEED)
    tp_pct = 100.0  # track -> %TP
    n = 40_000 if quick else p.track_following.sectors * 1000
    discard = 2000
    sig = {"sensor": 1.5e-2, "force": 1.0e-4 * math.sqrt(p.dt / p.input_dt)}
    dist = p.extras.get("disturbances", {})
    sig["sensor"] = float(dist.get("sensor_sigma", sig["sensor"]))
    sig["force"] = float(dist.get("force_sigma", 1e-4)) * math.sqrt(p.dt / p.input_dt)

    base = nominal_loop()
    filt = _audio_filters(base, fs)
    audio = np.zeros(n)
    for b, a in filt:
        audio += signal.lfilter(b, a, rng.standard_normal(n))
    sensor = rng.standard_normal(n) * sig["sensor"]
    force = rng.standard_normal((n, p.multirate)) * sig["force"]
    zeros = np.zeros((n, p.multirate))

    cl0 = base.closed_loop()
    pes_audio = _simulate(cl0, np.column_stack([audio, zeros]))[:, 0]
    pes_noise = _simulate(cl0, np.column_stack([sensor, force]))[:, 0]
    scale = _scale_to(
        pes_audio[discard:] * tp_pct, pes_noise[discard:] * tp_pct, BASELINE_3SIGMA_PCT
    )
    d_out = scale * audio + sensor
    w = np.column_stack([d_out, force])
    pes: dict[str, np.ndarray] = {"baseline": (scale * pes_audio + pes_noise)[discard:] * tp_pct}
    s0 = sigma3(pes["baseline"])

    designs = hdd_designs(fs)
    inv = hdd_inverse()
    loops = {
        lab: assemble_loop(notched_plant(), baseline_controller(), q, inv)
        for lab, q in designs.items()
    }
    cases = p.cases()
    variants = [notched_plant(v, g) for v, g in cases]
    labels = [f"variant {v + 1}, gain {g:g}" for v, g in cases]
    base_rc = robust_stability(base, variants, labels)
    rows = []
    for lab, q in designs.items():
        loop = loops[lab]
        pes[lab] = _simulate(loop.closed_loop(), w)[discard:, 0] * tp_pct
        s = sigma3(pes[lab])
        rc = robust_stability(loop, variants, labels)
        wb = loop.waterbed()
        rows.append(
            {
                "b0": lab,
                "three_sigma_pct": s,
                "reduction_pct": 100.0 * (1.0 - s / s0),
                "stable_all_variants": rc.all_stable,
                "nominal_stable": loop.is_stable(),
                "max_pole_radius": float(np.max(rc.max_pole_radius)),
                "max_delta_t": float(np.max(rc.max_delta_t)),
                "max_s_db": wb["max_s_db"],
                "s_db_at_bands": wb["s_db_at_bands"],
                "attenuation_db_at_bands": wb["attenuation_db_at_bands"],
                "max_amplification_db": q.max_amplification_db(),
                "q_high_freq_db": float(_db(q.q([fs / 2 * 0.999]))[0]),
                "margins": loop_margins(loop).to_dict(),
                "paper_three_sigma_pct": PAPER_TABLE2[lab][0],
                "paper_reduction_pct": PAPER_TABLE2[lab][1],
                "q_num": q.q_num.tolist(),
                "q_den": q.q_den.tolist(),
                "k_poly": q.k_poly.tolist(),
            }
        )

    # minimum-variance bound: m-step prediction error of the baseline PES
    nfft = 1 << 15
    psd = _pes_psd_full(base, filt, scale, sig, nfft)
    mv_spec = mv_bound_from_psd(psd * tp_pct**2, HDD_DELAY)
    mv_ar = mv_bound_from_signal(pes["baseline"], HDD_DELAY, order=64 if quick else 128)
    spec_var_check = float(3.0 * math.sqrt(np.mean(psd)) * tp_pct)

    # beyond the paper: the best structured Q that is stable on all 30 cases
    t0 = time.perf_counter()
    rd = robust_design(psd * tp_pct**2, variants=variants)
    search_s = time.perf_counter() - t0
    rloop = assemble_loop(notched_plant(), baseline_controller(), rd.q, inv)
    pes["robust"] = _simulate(rloop.closed_loop(), w)[discard:, 0] * tp_pct
    s_rob = sigma3(pes["robust"])
    rc_rob = robust_stability(rloop, variants, labels)
    wb_rob = rloop.waterbed()
    f_s = np.linspace(5.0, fs / 2, 4000)
    rows.append(
        {
            "b0": f"robust: {rd.label}",
            "three_sigma_pct": s_rob,
            "reduction_pct": 100.0 * (1.0 - s_rob / s0),
            "stable_all_variants": rc_rob.all_stable,
            "nominal_stable": rloop.is_stable(),
            "max_pole_radius": float(np.max(rc_rob.max_pole_radius)),
            "max_delta_t": float(np.max(rc_rob.max_delta_t)),
            "max_s_db": wb_rob["max_s_db"],
            "s_db_at_bands": wb_rob["s_db_at_bands"],
            "attenuation_db_at_bands": wb_rob["attenuation_db_at_bands"],
            "max_amplification_db": rd.q.max_amplification_db(),
            "q_high_freq_db": float(_db(rd.q.q([fs / 2 * 0.999]))[0]),
            "margins": loop_margins(rloop).to_dict(),
            "paper_three_sigma_pct": None,
            "paper_reduction_pct": None,
            "q_num": rd.q.q_num.tolist(),
            "q_den": rd.q.q_den.tolist(),
            "k_poly": rd.q.k_poly.tolist(),
        }
    )
    predicted = {
        lab: 3.0 * math.sqrt(predict_pes_variance(base, inv, q, psd)) * tp_pct
        for lab, q in designs.items()
    }
    robust_summary = {
        **rd.to_dict(),
        "three_sigma_pct": s_rob,
        "reduction_pct": 100.0 * (1.0 - s_rob / s0),
        "pole_radius_per_case": rd.pole_radius.tolist(),
        "case_labels": list(rd.labels),
        "gain_margin": ROBUST_GAIN_MARGIN,
        "search_seconds": search_s,
        "family": {
            "alphas": list(ROBUST_FAMILY.alphas),
            "gains": list(ROBUST_FAMILY.gains),
            "rhos": list(ROBUST_FAMILY.rhos),
            "n1": list(ROBUST_FAMILY.n1),
            "n2": list(ROBUST_FAMILY.n2),
            "notches": [[list(pair) for pair in opt] for opt in ROBUST_FAMILY.notches],
            "etas": list(ROBUST_FAMILY.etas),
        },
        "max_s_db_all_variants": float(
            max(
                _db(AddOnLoop(Pv, rloop.controller, rd.q, inv).sensitivity(f_s)).max()
                for Pv in variants
            )
        ),
        "baseline_max_s_db_all_variants": float(
            max(_db(AddOnLoop(Pv, rloop.controller).sensitivity(f_s)).max() for Pv in variants)
        ),
        "proxy_check": {
            lab: {
                "predicted_three_sigma_pct": predicted[lab],
                "simulated_three_sigma_pct": r["three_sigma_pct"],
            }
            for lab, r in zip(designs, rows, strict=False)
        },
    }
    robust_summary["proxy_check"]["robust"] = {
        "predicted_three_sigma_pct": rd.predicted_three_sigma,
        "simulated_three_sigma_pct": s_rob,
    }

    # beyond the paper: Q by convex optimisation (Youla basis), verified by simulation
    t0 = time.perf_counter()
    # quick: a short basis (smoke test of the path; the full run is the measured design)
    q_kw: dict[str, Any] = {"n_fir": 24, "rotations": 0} if quick else {}
    per_case = case_psd(variants, filt, scale, sig, nfft) * tp_pct**2
    oq = optimised_design(psd * tp_pct**2, variants=variants, per_case_psd=per_case, **q_kw)
    opt_s = time.perf_counter() - t0
    pes["optimised"] = _simulate(oq.closed_loop(notched_plant()), w)[discard:, 0] * tp_pct
    s_opt = sigma3(pes["optimised"])
    opt_eval = evaluate_optimised(
        oq, variants, w, discard, n_drawn=60 if quick else DRAW_N, all_cases=not quick
    )
    # the bounds: MV (converged on a finer grid in the full run) and the reachable one
    # with the chosen inverse (qopt.achievable_bound), each on the grid it was computed on
    fine = nfft if quick else 1 << 17
    psd_fine = psd if fine == nfft else _pes_psd_full(base, filt, scale, sig, fine)
    mv_fine = mv_bound_from_psd(psd_fine * tp_pct**2, HDD_DELAY).three_sigma
    ach = 3.0 * math.sqrt(achievable_bound(base, inv, psd_fine * tp_pct**2))
    grid_worst = max(_grid_case_three_sigma(rd.q, variants, per_case))
    # the design's own verification: closed-loop poles of the nominal loop and every case
    opt_radius = [oq.nominal_pole_radius, *(float(r) for r in oq.pole_radius)]
    optimised_summary = {
        **oq.to_dict(),
        **opt_eval,
        "three_sigma_pct": s_opt,
        "nominal_three_sigma_pct": s_opt,
        "reduction_pct": 100.0 * (1.0 - s_opt / s0),
        "mv_bound_three_sigma_pct": mv_spec.three_sigma,
        "mv_bound_converged_three_sigma_pct": mv_fine,
        "mv_bound_grid": {"coarse": nfft, "converged": fine},
        "achievable_bound_three_sigma_pct": ach,
        "ratio_to_achievable_bound": s_opt / ach,
        "worst_ratio_to_achievable_bound": opt_eval["worst_three_sigma_pct"] / ach,
        "grid_design_worst_predicted_three_sigma_pct": grid_worst,
        "goal_worst_three_sigma_pct": GOAL_WORST_PCT,
        "goal_drawn_stable_fraction": GOAL_DRAWN_FRACTION,
        "meets_goal": bool(
            opt_eval["worst_three_sigma_pct"] < GOAL_WORST_PCT
            and opt_eval["drawn_stable_fraction"] >= GOAL_DRAWN_FRACTION
            and oq.q_stable
            and max(opt_radius) < 1.0
        ),
        "stable_all_variants": bool(max(opt_radius[1:]) < 1.0),
        "nominal_pole_radius_check": opt_radius[0],
        "pole_radius_per_case": opt_radius[1:],
        "case_labels": list(oq.labels),
        "uncertainty_set": {
            "freq_spread": UNC_FREQ,
            "zeta_spread": UNC_ZETA,
            "gain_spread": UNC_GAIN,
            "inflate": UNC_INFLATE,
            "joint_samples": UNC_JOINT,
        },
        "drawn_set": {"freq_spread": DRAW_FREQ, "zeta_spread": DRAW_ZETA, "seed": DRAW_SEED},
        "design_seconds": opt_s,
        "grid_search_seconds": search_s,
        "max_s_db_all_variants": float(
            max(_db(oq.sensitivity(f_s, Pv)).max() for Pv in (notched_plant(), *variants))
        ),
    }
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        figs = _hdd_figures(out, designs, base, loops, pes, fs)
        figs += _robust_figure(out, designs["1"], rd, base, variants, inv, fs)
        figs += _optimised_figure(out, rows, optimised_summary, pes, mv_spec.three_sigma, s0, fs)
    eps = _eps_study(out, quick, np.random.default_rng(_SEED + 1))
    figs += eps.pop("figures")

    with atomic_open(out / "table2.csv", "w") as fh:
        fh.write("b0,three_sigma_pct,reduction_pct,stable_all_variants,paper_three_sigma_pct\n")
        for r in rows:
            paper = "" if r["paper_three_sigma_pct"] is None else r["paper_three_sigma_pct"]
            fh.write(
                f'"{r["b0"]}",{r["three_sigma_pct"]:.4f},{r["reduction_pct"]:.4f},'
                f"{r['stable_all_variants']},{paper}\n"
            )
    fr, p0 = _welch(pes["baseline"], fs)
    _fr, p1 = _welch(pes["1"], fs)
    with atomic_open(out / "pes_spectra.csv", "w") as fh:
        fh.write("freq_hz,baseline_psd,b0_1_psd\n")
        for a_, b_, c_ in zip(fr, p0, p1):
            fh.write(f"{a_:.3f},{b_:.6e},{c_:.6e}\n")

    q1 = designs["1"]
    ex993 = design_q([3000.0], 0.993, 2, fs)
    ex945 = design_q([3000.0], 0.945, 2, fs)
    fgrid = np.linspace(1.0, fs / 2, 200_001)
    qa = np.abs(ex945.q(fgrid))
    pb = fgrid[qa >= 10 ** (-3 / 20)]
    claims = [
        {
            "claim": "alpha 0.993, m 2, 3 kHz: |Q| at low / high frequency (dB)",
            "paper": "-35 / -50",
            "ours": f"{_db(ex993.q([100.0]))[0]:.1f} / {_db(ex993.q([fs / 2]))[0]:.1f}",
            "plant": "-",
            "tolerance": "2 dB (values read off the paper's Fig. 3)",
            "ok": bool(
                abs(_db(ex993.q([100.0]))[0] + 35.0) <= 2.0
                and abs(_db(ex993.q([fs / 2]))[0] + 50.0) <= 2.0
            ),
        },
        {
            "claim": "alpha 0.945: -3 dB pass band of Q (Hz)",
            "paper": "~475",
            "ours": f"{pb.max() - pb.min():.1f}",
            "plant": "-",
            "tolerance": "2 %",
            "ok": bool(abs((pb.max() - pb.min()) / 475.0 - 1.0) <= 0.02),
        },
        {
            "claim": "baseline PES 3 sigma (%TP)",
            "paper": "33.54",
            "ours": f"{s0:.2f} (scaled)",
            "plant": "nss-v1",
        },
    ]
    for r in rows[: len(designs)]:
        claims.append(
            {
                "claim": f"Table 2, B0 = {r['b0']}: 3 sigma %TP (reduction %)",
                "paper": f"{r['paper_three_sigma_pct']} ({r['paper_reduction_pct']})",
                "ours": f"{r['three_sigma_pct']:.2f} ({r['reduction_pct']:.2f})",
                "plant": "nss-v1",
                "tolerance": "3 points of reduction (synthetic disturbance, see the study)",
                "ok": bool(abs(r["reduction_pct"] - float(r["paper_reduction_pct"])) <= 3.0),
            }
        )
    n_stable = {lab: int(np.sum(robust_stability(loops[lab], variants).stable)) for lab in designs}
    claims.append(
        {
            "claim": (
                f"beyond the paper: robust Q ({rd.label}) stable on all {len(variants)} nss-v1 "
                "cases: 3 sigma %TP (reduction %), worst pole radius"
            ),
            "paper": "- (paper designs on the nominal plant; ours stable on "
            + ", ".join(f"B0 = {lab}: {n}/{len(variants)}" for lab, n in n_stable.items())
            + ")",
            "ours": (f"{s_rob:.2f} ({100.0 * (1.0 - s_rob / s0):.2f}), {rd.worst_pole_radius:.5f}"),
            "plant": "nss-v1, 30 cases",
            "ok": bool(rd.worst_pole_radius < 1.0 and s_rob < s0),
        }
    )
    claims.append(
        {
            "claim": (
                "beyond the paper: Q by convex optimisation (Youla basis, "
                f"{oq.n_fir} FIR taps + {len(oq.poles)} pole pairs, certificate on the "
                f"uncertainty discs of all {len(variants)} cases, Q itself stable): worst "
                "simulated 3 sigma over the cases %TP (nominal), drawn-drive stability"
            ),
            "paper": (
                f"- (grid design's worst {GOAL_WORST_PCT:.2f}; MV bound "
                f"{mv_fine:.2f}, reachable with the ZPETC inverse {ach:.2f})"
            ),
            "ours": (
                f"{opt_eval['worst_three_sigma_pct']:.2f} ({s_opt:.2f}); stable on "
                f"{100 * opt_eval['drawn_stable_fraction']:.2f} % of "
                f"{opt_eval['drawn_drives']} drives (+-{100 * DRAW_FREQ:g} % frequency, "
                f"+-{100 * DRAW_ZETA:g} % damping); Q pole radius {oq.q_pole_radius:.5f}; "
                f"design {opt_s:.1f} s"
            ),
            "plant": "nss-v1, 30 cases + drawn drives",
            "tolerance": (
                f"goal: worst < {GOAL_WORST_PCT} %TP, >= {100 * GOAL_DRAWN_FRACTION:g} % of "
                "drawn drives stable, Q stable"
            ),
            "ok": optimised_summary["meets_goal"],
        }
    )
    claims.append(
        {
            "claim": "EPS constant speed: 3 sigma reduction (%)",
            "paper": "74.77",
            "ours": f"{eps['constant_speed']['reduction_pct']:.2f}",
            "plant": "EPS 1/(Js+B)",
            "tolerance": "3 points",
            "ok": bool(abs(eps["constant_speed"]["reduction_pct"] - 74.77) <= 3.0),
        }
    )
    claims.append(
        {
            "claim": "EPS variable speed: 3 sigma before -> after (rad/s)",
            "paper": "0.19402 -> 0.102",
            "ours": (
                f"{eps['variable_speed']['three_sigma_before']:.4f} -> "
                f"{eps['variable_speed']['three_sigma_scheduled_q']:.4f}"
            ),
            "plant": "EPS 1/(Js+B)",
            "tolerance": "at least the paper's reduction",
            "ok": bool(eps["variable_speed"]["three_sigma_scheduled_q"] <= 0.102),
        }
    )
    summary: dict[str, Any] = {
        "three_sigma_before_pct": s0,
        "designs": rows,
        "mv_bound_three_sigma_pct": mv_spec.three_sigma,
        "mv_bound_ar_three_sigma_pct": mv_ar.three_sigma,
        "mv_spectrum_total_three_sigma_pct": spec_var_check,
        "robust": robust_summary,
        "optimised": optimised_summary,
        "baseline": {
            "controller": "PID P=4 I=0.05 D=120 (1/1665 units) x (1-0.4)/(1-0.4z^-1), "
            "gain set for 1.19 kHz crossover",
            "crossover_hz": CROSSOVER_HZ,
            "stable_all_variants": base_rc.all_stable,
            "max_pole_radius": float(np.max(base_rc.max_pole_radius)),
            "max_s_db": base.waterbed()["max_s_db"],
            "margins": loop_margins(base).to_dict(),
        },
        "inverse": {
            "method": inv.method,
            "unstable_zeros": [[float(z.real), float(z.imag)] for z in inv.unstable_zeros],
            "relative_degree": inv.relative_degree,
            "delay": HDD_DELAY,
        },
        "disturbance": {
            "audio_scale": scale,
            "audio_peaks_hz": list(_AUDIO_PEAKS),
            "audio_widths_hz": list(_AUDIO_WIDTHS),
            "sensor_sigma_track": sig["sensor"],
            "force_sigma_a_per_step": sig["force"],
            "samples": n,
            "seed": _SEED,
        },
        "paper_facts": {
            "q993_low_db": float(_db(ex993.q([100.0]))[0]),
            "q993_high_db": float(_db(ex993.q([fs / 2]))[0]),
            "q945_passband_hz": float(pb.max() - pb.min()),
            "q945_passband_approx_hz": (1 - 0.945**2) / ((1 + 0.945**2) * math.pi / fs),
            "hdd_max_amplification_db": q1.max_amplification_db(),
        },
        "eps": eps,
        "figures": figs,
        "claims": claims,
    }
    write_json(out / "table2.json", rows)
    return summary
