"""Tests for servoshape.shapers: reference values, exact sampled zeros, DC gain, products."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.integrate import trapezoid

from servoshape.errors import ParameterError
from servoshape.shapers import (
    ShapeFilter,
    convolve,
    ei,
    ei_hump,
    mzv,
    negative,
    oatf,
    parse_shaper_spec,
    rect,
    si,
    zv,
    zvd,
    zvd_n,
    zvdd,
)

# reference/input-shaping.md section 6.3 (zeta = 0, band where V <= 5.05 %)
REF_63 = [
    ("zv", 2, 0.5, 0.968, 1.032),
    ("mzv", 3, 0.75, 0.951, 1.056),
    ("zvd", 3, 1.0, 0.856, 1.144),
    ("zvdd", 4, 1.5, 0.759, 1.241),
    ("zvddd", 5, 2.0, 0.686, 1.314),
    ("ei", 3, 1.0, 0.800, 1.200),
    ("ei2", 4, 1.5, 0.637, 1.363),
    ("ei3", 5, 2.0, 0.518, 1.482),
]


def _make(kind: str, f: float, z: float, dt: float) -> ShapeFilter:
    if kind in ("ei", "ei2", "ei3"):
        return parse_shaper_spec(f"{kind}:{f}:{z}:0.05", dt)
    return parse_shaper_spec(f"{kind}:{f}:{z}", dt)


@pytest.mark.parametrize(("kind", "n_imp", "dur", "lo", "hi"), REF_63)
def test_reference_table(kind: str, n_imp: int, dur: float, lo: float, hi: float) -> None:
    f0 = 1000.0
    fl = _make(kind, f0, 0.0, 1e-6)
    assert fl.amplitudes is not None
    assert fl.amplitudes.size == n_imp
    assert_allclose(fl.duration * f0, dur, atol=1e-9)
    band = fl.insensitivity(0.05)
    assert band is not None
    assert_allclose(np.array(band) / f0, [lo, hi], atol=6e-4)
    # the sampled taps at a fine rate give the same band
    bs = fl.insensitivity(0.05, sampled=True)
    assert bs is not None
    assert_allclose(np.array(bs) / f0, [lo, hi], atol=1.5e-3)


def test_residual_formula_independent() -> None:
    # section 6.1 formula evaluated by hand for ZVD at zeta 0.1, off-design
    f0, z, f = 500.0, 0.1, 560.0
    fl = zvd(f0, z, dt=1e-5)
    assert fl.amplitudes is not None
    assert fl.times is not None
    w = 2 * math.pi * f
    wd = w * math.sqrt(1 - z * z)
    A, t = fl.amplitudes, fl.times
    C = np.sum(A * np.exp(z * w * t) * np.cos(wd * t))
    S = np.sum(A * np.exp(z * w * t) * np.sin(wd * t))
    V = math.exp(-z * w * t[-1]) * math.hypot(C, S) / A.sum()
    assert_allclose(fl.residual(f, z), V, rtol=1e-12)
    # ZVD amplitudes: [1, 2K, K^2] normalised
    K = math.exp(-z * math.pi / math.sqrt(1 - z * z))
    assert_allclose(A, np.array([1, 2 * K, K * K]) / (1 + K) ** 2, rtol=1e-14)


FAMILIES = ["zv", "zvd", "zvdd", "zvddd", "mzv", "neg", "oatf", "rect", "rect2", "si"]


def _family(kind: str, f: float, z: float, dt: float) -> ShapeFilter:
    if kind == "rect2":
        return rect(f, z, dt=dt, order=2)
    if kind == "si":
        return si(f, z, 0.05, 0.3, dt=dt)
    return _make(kind, f, z, dt)


@pytest.mark.parametrize("kind", FAMILIES)
@pytest.mark.parametrize("dt", [1e-5, 2e-5, 3.79e-5])
def test_zero_at_design_mode(kind: str, dt: float) -> None:
    f0, z = 973.9, 0.08
    fl = _family(kind, f0, z, dt)
    assert_allclose(fl.dc_gain, 1.0, atol=1e-13)
    assert float(fl.residual_sampled(f0)) < 1e-10
    # explicit z-domain check: sum h_k z_p^{-k} = 0
    w = 2 * math.pi * f0
    zp = np.exp((-z * w + 1j * w * math.sqrt(1 - z * z)) * dt)
    k = np.arange(fl.samples)
    assert abs(np.sum(fl.taps * zp ** (-k.astype(float)))) * abs(zp) ** (fl.samples - 1) < 1e-10
    if kind not in ("neg",):
        assert fl.taps.min() >= -1e-12
    if kind == "neg":
        assert fl.taps.min() < 0


@pytest.mark.parametrize("kind", ["ei", "ei2", "ei3"])
@pytest.mark.parametrize("dt", [1e-5, 2e-5, 3.79e-5])
@pytest.mark.parametrize("z", [0.0, 0.05, 0.15])
def test_ei_residual_at_design(kind: str, dt: float, z: float) -> None:
    f0 = 973.9
    fl = _make(kind, f0, z, dt)
    if kind == "ei2":  # a zero at the design mode: exact in the design and in the taps
        assert float(fl.residual(f0)) < 1e-10
        assert float(fl.residual_sampled(f0)) < 1e-10
    else:  # V = v_tol at the design mode (a hump): exact in the design and in the taps
        assert abs(float(fl.residual(f0)) - 0.05) < 1e-10
        assert abs(float(fl.residual_sampled(f0)) - 0.05) < 1e-9
    assert fl.taps.min() >= 0.0
    assert_allclose(fl.dc_gain, 1.0, atol=1e-13)


def test_zvd_sampled_zero_multiplicity() -> None:
    # the sampled ZVDD keeps a triple zero: V ~ (df)^3 near the mode
    fl = zvdd(1000.0, 0.02, dt=3.79e-5)
    v1 = float(fl.residual_sampled(1010.0))
    v2 = float(fl.residual_sampled(1020.0))
    assert_allclose(v2 / v1, 8.0, rtol=0.05)


def test_convolution_residual_is_product() -> None:
    a = zvd(700.0, 0.05, dt=2e-5)
    b = rect(1600.0, 0.08, dt=2e-5)
    c = convolve(a, b)
    f = np.linspace(100, 5000, 50)
    for z in (0.0, 0.05, 0.2):
        assert_allclose(
            c.residual(f, z), a.residual(f, z) * b.residual(f, z), rtol=1e-10, atol=1e-15
        )
        assert_allclose(
            c.residual_sampled(f, z),
            a.residual_sampled(f, z) * b.residual_sampled(f, z),
            rtol=1e-9,
            atol=1e-14,
        )
    assert_allclose(c.dc_gain, 1.0, atol=1e-13)
    assert c.modes == ((700.0, 0.05), (1600.0, 0.08))


def test_convolved_impulses() -> None:
    c = convolve(zv(100.0, 0.0, dt=1e-4), zv(300.0, 0.0, dt=1e-4))
    assert c.amplitudes is not None
    assert c.times is not None
    assert_allclose(c.amplitudes, [0.25, 0.25, 0.25, 0.25])
    assert_allclose(c.times, [0.0, 1 / 600, 1 / 200, 1 / 200 + 1 / 600])


def test_rect_transform_and_rolloff() -> None:
    f0, z = 974.0, 0.7
    fl = rect(f0, z, dt=2e-5)
    T = 1 / (f0 * math.sqrt(1 - z * z))
    assert_allclose(fl.duration, T, rtol=1e-12)
    assert float(fl.residual(f0)) < 1e-12
    # numerical integral of the continuous definition (section 6.1) at another mode
    f, zt = 2500.0, 0.05
    w = 2 * math.pi * f
    wd = w * math.sqrt(1 - zt * zt)
    tau = np.linspace(0, T, 200001)
    wt = np.exp(-2 * math.pi * f0 * z * tau)
    integrand = wt * np.exp(-zt * w * (T - tau)) * np.exp(1j * wd * tau)
    V = abs(trapezoid(integrand, tau)) / trapezoid(wt, tau)  # scipy: np.trapezoid is numpy >= 2
    assert_allclose(fl.residual(f, zt), V, rtol=1e-6)
    # rolls off: high-frequency residual well below 1
    assert float(fl.residual(10 * f0, 0.01)) < 0.1
    # order 2 squares V and doubles the duration
    f2 = rect(f0, z, dt=2e-5, order=2)
    assert_allclose(f2.residual(f, zt), V**2, rtol=1e-6)
    assert_allclose(f2.duration, 2 * T, rtol=1e-12)


def test_oatf_taps() -> None:
    f0, z, dt = 1000.0, 0.05, 2e-5
    fl = oatf(f0, z, dt=dt, delay_samples=7)
    w = 2 * math.pi * f0
    wd = w * math.sqrt(1 - z * z)
    K = math.exp(-z * w * 7 * dt)
    c = math.cos(wd * 7 * dt)
    expect = np.array([1, -2 * K * c, K * K]) / (1 - 2 * K * c + K * K)
    assert_allclose(fl.taps[[0, 7, 14]], expect, rtol=1e-14)
    assert fl.samples == 15
    assert float(fl.residual_sampled(f0)) < 1e-13
    # Delta < Td/4 gives a negative middle tap
    assert oatf(f0, z, dt=dt, delay_samples=5).taps[5] < 0
    # default: shortest non-negative
    d = oatf(f0, z, dt=dt)
    assert d.taps.min() >= 0
    assert d.diagnostics["delay_samples"] == math.ceil(1 / (4 * f0 * math.sqrt(1 - z * z)) / dt)


def test_negative_um_zv() -> None:
    fl = negative(100.0, 0.0, dt=1e-6)
    assert fl.times is not None
    assert_allclose(fl.times * 100, [0, 1 / 6, 1 / 3], atol=1e-12)
    fz = negative(100.0, 0.1, dt=1e-6)
    assert fz.times is not None
    # Singhose's damped UM-ZV fit, t2/T = 0.16658 + 0.29277 z + 0.07544 z^2 + 0.21335 z^3
    assert_allclose(fz.times[1] * 100, 0.16658 + 0.029277 + 0.0007544 + 0.00021335, atol=2e-4)
    assert float(fz.residual(100.0)) < 1e-12


def test_si_band() -> None:
    fl = si(1000.0, 0.02, 0.05, 0.5, dt=2e-5)
    f = np.linspace(750, 1250, 401)
    assert np.max(fl.residual_sampled(f)) <= 0.05 + 1e-6
    assert fl.taps.min() >= 0
    # shorter than a ZVDD that also covers it? at least not longer than 3 periods
    assert fl.sampled_duration < 3e-3


def test_fine_sampling_converges_to_continuous() -> None:
    fl = zvd(1234.0, 0.03, dt=1e-7)
    f = np.linspace(500, 2000, 31)
    assert_allclose(fl.residual_sampled(f), fl.residual(f), atol=2e-3)


@settings(max_examples=30, deadline=None)
@given(
    f=st.floats(50.0, 3000.0),
    z=st.floats(0.0, 0.3),
    dt=st.floats(1e-5, 6e-5),
    kind=st.sampled_from(["zv", "zvd", "mzv", "oatf", "rect", "ei", "neg"]),
)
def test_exact_zero_property(f: float, z: float, dt: float, kind: str) -> None:
    if f * dt > 0.1:
        return
    fl = _make(kind, f, z, dt) if kind != "rect" else rect(f, z, dt=dt)
    assert_allclose(fl.dc_gain, 1.0, atol=1e-12)
    target = 0.05 if kind == "ei" else 0.0
    assert abs(float(fl.residual_sampled(f)) - target) < 1e-9


@pytest.mark.parametrize(
    ("spec", "dt", "match"),
    [
        ("zv:100:0", None, "pass --dt"),
        ("foo:100:0", 1e-4, "unknown family 'foo'"),
        ("zv:100", 1e-4, "expected zv:FREQ:ZETA"),
        ("ei:100:0", 1e-4, "expected ei:FREQ:ZETA:VTOL"),
        ("rect:100:0.1:1.5", 1e-4, "ORDER must be a whole number"),
        ("zv:abc:0", 1e-4, "must be a number"),
        ("zv:6000:0", 1e-4, "Nyquist"),
        ("zv:100:1.2", 1e-4, "0 <= zeta <= 0.99"),
        ("ei:100:0.05:0.7", 1e-4, "v_tol must be in"),
    ],
)
def test_spec_errors(spec: str, dt: float | None, match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        parse_shaper_spec(spec, dt)


def test_spec_forms() -> None:
    assert parse_shaper_spec("zvddd:100:0", 1e-4).amplitudes.size == 5  # type: ignore[union-attr]
    assert parse_shaper_spec("rect:974:0.7:3", 2e-5).name.endswith("^3")
    combo = parse_shaper_spec("rect:974:0.7+rect:1623:0.08", 2e-5)
    assert len(combo.modes) == 2
    assert parse_shaper_spec("si:1000:0.02:0.05:0.3", 2e-5).v_tol == 0.05
    assert zvd_n(100.0, 0.0, 0, dt=1e-4).name.startswith("zv(")
    assert mzv(100.0, 0.1, dt=1e-4).taps.size > 0
    assert ei(100.0, 0.1, 0.03, dt=1e-4).v_tol == 0.03
    assert ei_hump(100.0, 0.1, 0.03, humps=2, dt=1e-4).amplitudes.size == 4  # type: ignore[union-attr]
    d = zv(100.0, 0.0, dt=1e-4).to_dict()
    assert set(d) >= {
        "taps",
        "amplitudes",
        "times",
        "duration",
        "residual_at_design",
        "insensitivity_5pct",
    }


# ----------------------------------------------------------------------------- EI family
# Klipper's damped fits at V_tol = 5 % (reference section 1.2): times in 1/f, amplitudes
# unnormalised; the solved designs must agree with them to the fits' accuracy.
_KLIPPER_HUMP_FIT = {
    2: (
        [(0.49890, 0.16270, -0.54262, 6.16180), (0.99748, 0.18382, -1.58270, 8.17120),
         (1.49920, -0.09297, -0.28338, 1.85710)],
        [(0.16054, 0.76699, 2.26560, -1.22750), (0.33911, 0.45081, -2.58080, 1.73650),
         (0.34089, -0.61533, -0.68765, 0.42261), (0.15997, -0.60246, 1.00280, -0.93145)],
    ),
    3: (
        [(0.49974, 0.23834, 0.44559, 12.4720), (0.99849, 0.29808, -2.36460, 23.3990),
         (1.49870, 0.10306, -2.01390, 17.0320), (1.99960, -0.28231, 0.61536, 5.40450)],
        [(0.11275, 0.76632, 3.29160, -1.44380), (0.23698, 0.61164, -2.57850, 4.85220),
         (0.30008, -0.19062, -2.14560, 0.13744), (0.23775, -0.73297, 0.46885, -2.08650),
         (0.11244, -0.45439, 0.96382, -1.46000)],
    ),
}  # fmt: skip


def _klipper_ei(z: float, v: float) -> tuple[np.ndarray, np.ndarray]:
    a1 = (0.24968 + 0.24961 * v) + (0.80008 + 1.23328 * v) * z + (0.49599 + 3.17316 * v) * z**2
    a3 = (0.25149 + 0.21474 * v) + (-0.83249 + 1.41498 * v) * z + (0.85181 - 4.90094 * v) * z**2
    t2 = 0.4999 + z * (
        (0.46159 + 8.57843 * v) * v
        + z * ((4.26169 - 108.644 * v) * v + z * (1.75601 + 336.989 * v) * v)
    )
    amps = np.array([a1, 1 - a1 - a3, a3])
    return amps / amps.sum(), np.array([0.0, t2, 1.0]) / math.sqrt(1 - z * z)


@pytest.mark.parametrize(("humps", "z"), [(1, 0.05), (1, 0.1), (1, 0.2), (2, 0.05), (2, 0.1),
                                          (2, 0.2), (3, 0.05), (3, 0.1)])  # fmt: skip
def test_solved_ei_matches_klipper_fit(humps: int, z: float) -> None:
    fl = ei(1.0, z, 0.05, dt=1e-4) if humps == 1 else ei_hump(1.0, z, 0.05, humps=humps, dt=1e-4)
    assert fl.amplitudes is not None
    assert fl.times is not None
    if humps == 1:
        a_ref, t_ref = _klipper_ei(z, 0.05)
    else:
        tc, ac = _KLIPPER_HUMP_FIT[humps]
        t_ref = np.array([0.0] + [np.polyval(c[::-1], z) for c in tc])
        a_ref = np.array([np.polyval(c[::-1], z) for c in ac])
        a_ref = a_ref / a_ref.sum()
    # the fits are cubic/quadratic approximations (the 3-hump fit's humps reach 4.6-5.5 %
    # at zeta 0.1): measured agreement 1e-3 in amplitudes, 1.2e-2 periods in the last time
    assert_allclose(fl.amplitudes, a_ref, atol=3e-3)
    assert_allclose(fl.times, t_ref, atol=1.2e-2 if humps < 3 else 2e-2)


@pytest.mark.parametrize("humps", [1, 2, 3])
@pytest.mark.parametrize("v", [0.02, 0.05, 0.1])
@pytest.mark.parametrize("z", [0.0, 0.07, 0.15])
def test_ei_design_equations_hold(humps: int, v: float, z: float) -> None:
    f0 = 50.0
    fl = ei(f0, z, v, dt=1e-5) if humps == 1 else ei_hump(f0, z, v, humps=humps, dt=1e-5)
    r = np.linspace(0.3, 1.7, 20001)
    V = fl.residual(r * f0)
    # every hump inside the band sits at v_tol, every dip at zero
    i = np.arange(1, r.size - 1)
    peaks = i[(V[i] > V[i - 1]) & (V[i] >= V[i + 1])]
    dips = i[(V[i] < V[i - 1]) & (V[i] <= V[i + 1])]
    inside = peaks[V[peaks] < 0.5]
    assert inside.size == humps
    assert_allclose(V[inside], v, rtol=1e-5)
    assert np.all(V[dips] < 5e-4 * max(1.0, 1e4 * (r[1] - r[0])))
    if humps != 2:
        assert_allclose(float(fl.residual(f0)), v, rtol=1e-10)
    else:
        assert float(fl.residual(f0)) < 1e-10


def _band_error(fl: ShapeFilter, f0: float, z: float, lo: float, hi: float) -> float:
    f = np.linspace(lo * f0, hi * f0, 241)
    return float(np.max(np.abs(fl.residual_sampled(f, z) - fl.residual(f, z))))


@pytest.mark.parametrize(
    ("kind", "lo", "hi"), [("ei", 0.8, 1.2), ("ei2", 0.64, 1.36), ("ei3", 0.52, 1.48)]
)
@pytest.mark.parametrize(
    ("z", "v", "spp"),
    [(0.0, 0.05, 400), (0.05, 0.05, 400), (0.2, 0.05, 400), (0.1, 0.03, 400), (0.2, 0.03, 400),
     (0.2, 0.05, 4000), (0.1, 0.03, 4000)],
)  # fmt: skip
def test_sampled_ei_converges_to_continuous(
    kind: str, lo: float, hi: float, z: float, v: float, spp: int
) -> None:
    f0 = 45.0
    fl = (
        _make(kind, f0, z, 1.0 / (f0 * spp))
        if v == 0.05
        else parse_shaper_spec(f"{kind}:{f0}:{z}:{v}", 1.0 / (f0 * spp))
    )
    assert _band_error(fl, f0, z, lo, hi) < 1e-3
    assert fl.taps.min() >= 0.0
    # the 3-hump design at 45 Hz, zeta 0.2 peaks at v_tol over 0.8-1.2 f0 (issue 10)
    if kind == "ei3":
        f = np.linspace(0.8 * f0, 1.2 * f0, 161)
        assert float(np.max(fl.residual_sampled(f, z))) <= v + 1e-3


def test_ei_without_design_refuses() -> None:
    with pytest.raises(ParameterError, match=r"no damped ei3 design with v_tol=0.3"):
        ei_hump(100.0, 0.2, 0.3, humps=3, dt=1e-5)


# ----------------------------------------------------------------------------- known failures
def test_mzv_taps_nonnegative_issue10() -> None:
    fl = mzv(1623.0, 0.08, dt=2.7269480563217678e-05)
    assert fl.taps.min() >= 0.0
    assert abs(math.fsum(fl.taps) - 1.0) < 1e-14
    assert float(fl.residual_sampled(1623.0)) < 1e-12


def test_ei2_taps_nonnegative_issue10() -> None:
    fl = ei_hump(60.0, 0.05, 0.05, humps=2, dt=4.1125e-06)
    assert fl.taps.min() >= 0.0
    assert abs(math.fsum(fl.taps) - 1.0) < 1e-14


@pytest.mark.parametrize("z", [0.0, 0.3, 0.5, 0.7, 0.8, 0.9, 0.95, 0.99])
def test_negative_whole_damping_range(z: float) -> None:
    fl = negative(974.0, z, dt=2e-5)
    assert fl.times is not None
    assert 0 < fl.times[1] < fl.times[2] < 0.5 / (974.0 * math.sqrt(1 - z * z))
    assert float(fl.residual(974.0)) < 1e-9
    assert float(fl.residual_sampled(974.0)) < 1e-10
    assert_allclose(fl.dc_gain, 1.0, atol=1e-13)


# ----------------------------------------------------------------------------- property grid
POSITIVE = ["zv", "zvd", "zvdd", "mzv", "ei", "ei2", "ei3", "oatf", "rect", "rect2"]


def _positive(kind: str, f: float, z: float, dt: float) -> ShapeFilter:
    if kind == "rect2":
        return rect(f, z, dt=dt, order=2)
    if kind in ("ei2", "ei3"):
        return ei_hump(f, min(z, 0.2), 0.05, humps=int(kind[-1]), dt=dt)
    if kind == "ei":
        return ei(f, min(z, 0.4), 0.05, dt=dt)
    return _make(kind, f, z, dt)


@settings(max_examples=120, deadline=None)
@given(
    kind=st.sampled_from(POSITIVE),
    f=st.floats(20.0, 5000.0),
    z=st.floats(0.0, 0.99),
    spp=st.floats(4.5, 2000.0),
)
def test_positive_shaper_properties(kind: str, f: float, z: float, spp: float) -> None:
    dt = 1.0 / (f * spp)
    fl = _positive(kind, f, z, dt)
    zd = fl.modes[0][1]
    assert fl.taps.min() >= 0.0
    assert abs(math.fsum(fl.taps) - 1.0) < 1e-13
    target = fl.v_tol if kind in ("ei", "ei3") else 0.0
    assert target is not None
    assert abs(float(fl.residual_sampled(f, zd)) - target) < 1e-9


def test_si_fine_sampling_realises_its_impulse_design() -> None:
    # above SI_GRID samples per period the LP runs on a T_d/128 grid: an impulse design
    f0, z = 45.0, 0.08
    fl = si(f0, z, 0.05, 0.4, dt=1.0 / (f0 * 400))
    assert fl.amplitudes is not None
    assert fl.times is not None
    assert fl.taps.min() >= 0.0
    assert abs(math.fsum(fl.taps) - 1.0) < 1e-13
    f = np.linspace(0.8 * f0, 1.2 * f0, 241)
    assert float(np.max(fl.residual(f))) <= 0.05
    assert _band_error(fl, f0, z, 0.8, 1.2) < 1e-3
    assert float(fl.residual_sampled(f0)) < 1e-12


# ----------------------------------------------------------------------------- hostile specs
_EXTREME = ["nan", "inf", "-inf", "-1", "0", "1e-300", "1e300", "0.05", "0.3", "0.99", "1", "2",
            "974", "", "abc", "1e-5"]  # fmt: skip
_KINDS = sorted(
    {"zv", "zvd", "zvdd", "zvddd", "mzv", "ei", "ei2", "ei3", "oatf", "rect", "neg", "si"}
)


@settings(max_examples=150, deadline=None)
@given(
    kind=st.sampled_from(_KINDS),
    fields=st.lists(st.sampled_from(_EXTREME), min_size=0, max_size=5),
    dt=st.sampled_from([2e-5, 1e-300, 1e300, 1.0, 3.7e-5]),
)
def test_any_spec_builds_or_refuses_in_one_line(kind: str, fields: list[str], dt: float) -> None:
    from servoshape.budget import budget

    spec = ":".join([kind, *fields])
    with budget(samples=20_000, memory=2**28):
        try:
            fl = parse_shaper_spec(spec, dt)
        except ParameterError as exc:
            text = str(exc)
            assert text
            assert "\n" not in text
            return
    assert np.all(np.isfinite(fl.taps))
    assert abs(math.fsum(fl.taps) - 1.0) < 1e-12
    if kind != "neg":
        assert fl.taps.min() >= 0.0


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda f: f.residual(100.0, float("nan")), "zeta must satisfy"),
        (lambda f: f.residual_sampled(100.0, 1.0), "zeta must satisfy"),
        (lambda f: f.residual([100.0, float("inf")]), "freq must be finite"),
        (lambda f: f.insensitivity(float("nan")), "v_tol must be finite"),
        (lambda f: f.insensitivity(1.5), "v_tol must be in"),
        (lambda f: f.insensitivity(0.05, hump_tol=-1.0), "hump_tol must be >= 0"),
        (lambda f: f.insensitivity(0.05, mode=3), "mode must be a whole number in 0..0"),
    ],
)
def test_filter_methods_refuse_bad_input(call: object, match: str) -> None:
    fl = zvd(100.0, 0.05, dt=1e-4)
    with pytest.raises(ParameterError, match=match):
        call(fl)  # type: ignore[operator]


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: zvd_n(100.0, 0.0, 11, dt=1e-4), "n \\(number of D constraints\\)"),
        (lambda: zvd_n(100.0, 0.0, 1.5, dt=1e-4), "n \\(number of D constraints\\)"),  # type: ignore[arg-type]
        (lambda: ei_hump(100.0, 0.0, humps=4, dt=1e-4), "humps must be a whole number in 2..3"),
        (lambda: oatf(100.0, 0.0, dt=1e-4, delay_samples=0), "delay_samples must be"),
        (lambda: oatf(100.0, 0.0, dt=1e-4, delay_samples=10**12), "delay_samples: oatf taps"),
        (lambda: rect(100.0, 0.1, dt=1e-4, order=0), "order"),
        (lambda: si(100.0, 0.1, dt=1e-4, n_dir=2), "n_dir must be"),
        (lambda: si(100.0, 0.1, dt=1e-4, n_freq=float("nan")), "n_freq must be finite"),  # type: ignore[arg-type]
        (lambda: zv("abc", 0.0, dt=1e-4), "freq must be a finite number"),  # type: ignore[arg-type]
        (lambda: ei(100.0, 0.1, 1e-5, dt=1e-4), "v_tol must be in \\[0.001, 0.5\\)"),
        (lambda: convolve(), "at least one filter"),
    ],
)
def test_api_parameters_refused_by_name(call: object, match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        call()  # type: ignore[operator]
