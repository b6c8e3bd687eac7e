"""Tests of servoshape.loopshape (Chen, Oshima & Tomizuka 2013)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy import signal

from servoshape.budget import budget
from servoshape.errors import (
    BudgetError,
    DimensionError,
    InfeasibleError,
    ParameterError,
    ServoshapeWarning,
)
from servoshape.loopshape import (
    MAX_DELAY,
    AddOnLoop,
    InverseModel,
    QDesign,
    RobustFamily,
    ScheduledQ,
    analyse_addon,
    assemble_loop,
    band_polynomial,
    design_q,
    design_q_robust,
    loop_margins,
    mv_bound_from_psd,
    mv_bound_from_signal,
    parse_b0,
    predict_pes_variance,
    robust_stability,
    solve_diophantine,
    stable_inverse,
)
from servoshape.lti import DiscreteModel, delay_line

FS = 26400.0
EPS = float(np.finfo(float).eps)


def _db(x: np.ndarray) -> np.ndarray:
    return 20 * np.log10(np.abs(x))


def _horner(coef: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Value and the running-error scale ``sum |c_k| |z|^k`` of a polynomial (ascending)."""
    val = np.zeros_like(z, dtype=complex)
    scale = np.zeros(z.shape)
    for c in coef[::-1]:
        val = val * z + c
        scale = scale * np.abs(z) + abs(c)
    return val, scale


def _factored_reference(q: QDesign, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``1 - z^-m Q`` from ``K`` and the factored ``R = A/A(alpha)``, and its error bound.

    ``1 - z^-m Q = 1 - k (1 - K R)(1 - eta R)`` (the Diophantine identity
    ``z^-m B_0 B' = A(alpha) - A K`` divided by ``A(alpha)``), evaluated
    without any expanded band polynomial.  The bound is 64 eps times the
    sum of the magnitudes of everything added (the condition of the
    evaluation) for both the reference and the modal form it is compared with.
    """
    zi = np.exp(-2j * np.pi * f / q.fs)
    ratios = []
    for b, al in zip(q.bands_hz, q.alpha, strict=True):
        c = math.cos(2 * math.pi * b / q.fs)
        den = 1 - 2 * al * c * zi + al * al * zi * zi
        # a_i(z^-1) = 1 - 2c z^-1 + z^-2 sums terms of size ~4: absolute error ~4 eps
        ratios.append(((1 - 2 * c * zi + zi * zi) / den, 4.0 / np.abs(den)))
    R = np.prod([r for r, _e in ratios], axis=0)
    # absolute error of the product: each factor's error times the others' magnitude
    r_err = sum(
        e * np.prod([np.abs(r) for j, (r, _e) in enumerate(ratios) if j != i], axis=0)
        for i, (_r, e) in enumerate(ratios)
    )
    K, kscale = _horner(q.k_poly, zi)
    eta = 0.0 if q.eta is None else q.eta
    ref = 1.0 - q.gain * (1.0 - K * R) * (1.0 - eta * R)
    ref_scale = 1.0 + q.gain * (1.0 + kscale * (np.abs(R) + r_err)) * (1.0 + eta * np.abs(R))
    ref_scale = ref_scale + q.gain * eta * r_err * (1.0 + kscale * np.abs(R))
    # the modal form sums one term per pole; bound each term's magnitude
    terms = np.zeros(f.shape)
    for cc, p in zip(q.residues, q._poles(), strict=True):
        terms += np.abs(cc / (1 - p * zi)) + np.abs(np.conj(cc) / (1 - np.conj(p) * zi))
    b0 = np.ones(f.shape)
    for fac in q.b0.factors:
        b0 = b0 * _horner(np.asarray(fac), zi)[1]
    modal_scale = 1.0 + q.gain * terms * b0 * (1.0 + eta * np.abs(R))
    return ref, 64 * EPS * (ref_scale + modal_scale)


# ----------------------------------------------------------------- paper facts (Sec. 3.1)


def test_paper_alpha_0993_q_levels() -> None:
    q = design_q([3000.0], 0.993, 2, FS)
    assert_allclose(_db(q.q([20.0, 100.0, 500.0])), -35.0, atol=0.6)
    high = _db(q.q([11000.0, 12500.0, FS / 2]))
    assert np.all(high < -47.0)
    assert np.all(high > -51.0)
    assert_allclose(abs(q.q([3000.0])[0]), 1.0, atol=1e-12)


def test_paper_alpha_0945_passband() -> None:
    q = design_q([3000.0], 0.945, 2, FS)
    f = np.linspace(1.0, FS / 2, 400_001)
    band = f[np.abs(q.q(f)) >= 10 ** (-3 / 20)]
    width = band.max() - band.min()
    assert 475.0 < width < 478.0
    approx = (1 - 0.945**2) / ((1 + 0.945**2) * math.pi / FS)
    assert_allclose(approx, 474.88, atol=0.01)


def test_equation_9_closed_form_m1() -> None:
    a, f0 = 0.95, 3000.0
    w0 = 2 * math.pi * f0 / FS
    q = design_q([f0], a, 1, FS)
    assert_allclose(q.q_num, [-2 * (a - 1) * math.cos(w0), a * a - 1], atol=4 * EPS)
    assert_allclose(q.k_poly, [1.0], atol=4 * EPS)


_MANY10 = [500.0 + 200.0 * i for i in range(10)]  # the 10 bands, 500..2300 Hz
_MANY12 = [500.0 + 200.0 * i for i in range(12)]  # 12 bands, 500..2700 Hz (nss-v1 rate)


@pytest.mark.parametrize(
    ("bands", "alpha", "m", "b0", "eta"),
    [
        ([3000.0], 0.993, 2, "1", None),
        ([3000.0], 0.945, 2, "1+0.7z^-1", None),
        ([3000.0], 0.945, 2, "1", 0.945),
        ([880.0, 1600.0], 0.945, 3, "1", None),
        ([880.0, 1600.0], 0.945, 3, "1+z^-1", None),
        ([880.0, 1600.0], 0.945, 3, "1-z^-2", None),
        ([880.0, 1600.0], 0.945, 3, "1", 0.945),
        ([500.0, 2500.0, 6000.0], [0.9, 0.95, 0.98], 5, "(1+z^-1)^2*(1-z^-1)", 0.5),
        ([15.0], 0.98, 4, "1", None),
        ([1000.0], 0.9, 1, "notch:8000:0.9", None),
        (_MANY10, 0.945, 3, "1", None),
        (_MANY12, 0.945, 3, "1", None),
        (_MANY12, 0.945, 3, "(1+z^-1)^2*(1-z^-1)", 0.945),
        (_MANY12, 0.945, 40, "1", None),
    ],
)
def test_one_minus_zmq_vanishes_at_bands(bands, alpha, m, b0, eta) -> None:
    q = design_q(bands, alpha, m, FS, b0=b0, bandpass=eta)
    # at the bands: the realised model and the modal evaluation, against the factored form
    fb = np.asarray(bands)
    ref, tol = _factored_reference(q, fb)
    assert np.all(np.abs(ref) <= tol)  # the reference itself vanishes (A = 0 there)
    assert np.all(np.abs(q.one_minus_zmq(fb)) <= tol)
    G = q.to_model()
    zi = np.exp(-2j * np.pi * fb / FS)
    assert np.all(np.abs(1 - zi**m * G.freqresp(fb)[:, 0, 0]) <= q.verification["band_error"] + tol)
    assert q.verification["band_error"] <= 1e-6
    # everywhere: modal form vs factored reference, pointwise tolerance from the conditioning
    f = np.linspace(10.0, FS / 2 - 10, 257)
    ref, tol = _factored_reference(q, f)
    assert np.all(np.abs(q.one_minus_zmq(f) - ref) <= tol)


@pytest.mark.parametrize("bands", [_MANY10, _MANY12])
def test_many_bands_notch_instead_of_amplifying(bands) -> None:
    # the expanded-polynomial design gave +11..+19 dB (10 bands) and +62..+76 dB (12)
    q = design_q(bands, 0.945, 3, FS)
    assert np.all(q.attenuation_db() < -200.0)
    assert q.verification["max_coefficient"] < 10.0
    assert q.verification["max_amplification_db"] < 20.0
    assert q.verification["pole_radius"] < 1.0


@pytest.mark.parametrize("k", [0.8, 0.5, 1.0])
def test_gain_k_leaves_one_minus_k(k: float) -> None:
    q = design_q([880.0, 1600.0], 0.945, 3, FS, gain=k)
    _ref, tol = _factored_reference(q, np.array([880.0, 1600.0]))
    assert np.all(np.abs(q.one_minus_zmq([880.0, 1600.0]) - (1.0 - k)) <= tol)


def test_b0_nyquist_zero() -> None:
    q = design_q([3000.0], 0.945, 2, FS, b0="1+z^-1")
    _ref, tol = _factored_reference(q, np.array([FS / 2]))
    assert abs(q.q([FS / 2])[0]) <= tol[0]
    q0 = design_q([3000.0], 0.945, 2, FS, b0="1-z^-1")
    _ref, tol = _factored_reference(q0, np.array([0.0]))
    assert abs(q0.q([0.0])[0]) <= tol[0]


def test_b0_roots_divide_the_identity() -> None:
    # A(alpha) - A K vanishes at every root of z^-m B0 (here a double root at z^-1 = -1)
    bands, m = [880.0, 1600.0, 4000.0], 3
    q = design_q(bands, 0.93, m, FS, b0="(1+z^-1)^2*(1-0.5z^-1)")
    for beta in (-1.0 + 0j, 2.0 + 0j):
        a, sa = _horner(band_polynomial(bands, 1.0, FS), np.array([beta]))
        aa, saa = _horner(band_polynomial(bands, 0.93, FS), np.array([beta]))
        k, sk = _horner(q.k_poly, np.array([beta]))
        assert abs(aa[0] - a[0] * k[0]) <= 64 * EPS * (saa[0] + sa[0] * sk[0])


def test_k_is_power_series_of_ratio() -> None:
    # B0 = 1: K = first m terms of A(alpha z^-1)/A(z^-1) (direct-form series, two bands)
    bands, m = [700.0, 2100.0], 4
    a = band_polynomial(bands, 1.0, FS)
    aa = band_polynomial(bands, 0.93, FS)
    imp = np.zeros(m)
    imp[0] = 1.0
    series = signal.lfilter(aa, a, imp)
    g = np.abs(signal.lfilter([1.0], a, np.r_[1.0, np.zeros(m - 1)]))
    q = design_q(bands, 0.93, m, FS)
    assert_allclose(q.k_poly, series, atol=64 * EPS * np.sum(np.abs(aa)) * np.sum(g) ** 2)
    assert q.k_poly.size == m
    assert q.bprime.size == a.size - 1


def test_bandpass_multiband_unity_at_every_band() -> None:
    bands = [880.0, 1600.0]
    a = band_polynomial(bands, 1.0, FS)
    aa = band_polynomial(bands, 0.945, FS)
    zi = np.exp(-2j * np.pi * np.asarray(bands) / FS)
    bbp = 1 - 0.945 * np.polyval(a[::-1], zi) / np.polyval(aa[::-1], zi)
    assert_allclose(bbp, 1.0, atol=1e-12)
    # a cascade of one band-pass per band does not keep B0 = 1 at the bands
    casc = np.ones(2, complex)
    for b in bands:
        ai = band_polynomial([b], 1.0, FS)
        aai = band_polynomial([b], 0.945, FS)
        casc *= 1 - 0.945 * np.polyval(ai[::-1], zi) / np.polyval(aai[::-1], zi)
    assert np.max(np.abs(casc - 1.0)) > 0.05


# ----------------------------------------------------------------- Diophantine (hypothesis)


_B0S = ["1", "1+z^-1", "1-z^-2", "1+0.6z^-1", "1-0.7z^-1", "(1+z^-1)^2", "(1+0.8z^-1)*(1-z^-1)"]


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(200.0, 12000.0), min_size=1, max_size=3),
    st.floats(0.8, 0.995),
    st.integers(1, 6),
    st.sampled_from(_B0S),
)
def test_diophantine_identity(bands, alpha, m, b0) -> None:
    bands = sorted(bands)
    if any(hi - lo < 300.0 for lo, hi in itertools.pairwise(bands)):
        return
    q = design_q(bands, alpha, m, FS, b0=b0)
    a = band_polynomial(bands, 1.0, FS)
    aa = band_polynomial(bands, alpha, FS)
    b0p = parse_b0(b0).poly
    bq = np.convolve(b0p, q.bprime)
    lhs = np.convolve(a, q.k_poly)
    zb = np.concatenate([np.zeros(m), bq])
    n = max(lhs.size, zb.size)
    total = np.pad(lhs, (0, n - lhs.size)) + np.pad(zb, (0, n - zb.size))
    l1 = np.sum(np.abs(a)) * np.sum(np.abs(q.k_poly)) + np.sum(np.abs(b0p)) * np.sum(
        np.abs(q.bprime)
    )
    # bprime is a sum of 2n products of n factors: its coefficients carry n eps relative error
    tol = 64 * len(bands) * EPS * (l1 + np.sum(np.abs(aa)))
    assert np.max(np.abs(total - np.pad(aa, (0, n - aa.size)))) <= tol
    # minimum order (paper): deg B_Q = deg K + deg A - m, deg A(alpha) <= deg B_Q + m
    assert bq.size - 1 == q.k_poly.size - 1 + a.size - 1 - m
    assert aa.size - 1 <= bq.size - 1 + m
    assert np.all(np.abs(np.roots(q.q_den)) < 1.0)


def test_near_coincident_bands_refused() -> None:
    # 1e-4 Hz apart with a 460 Hz notch width: the per-band sections cancel; refuse, say why
    with pytest.raises(ParameterError, match="far inside the notch width") as exc:
        design_q([1000.0, 1000.0001], 0.945, 2, FS)
    assert "\n" not in str(exc.value)
    # 1 Hz apart still meets its specification
    q = design_q([1000.0, 1001.0], 0.945, 2, FS)
    assert q.verification["band_error"] <= 1e-6


def test_solve_diophantine_doc_case() -> None:
    sol = solve_diophantine([1.0, -1.0], [1.0, -0.5], 1)
    assert_allclose(sol.k, [1.0])
    assert_allclose(sol.bprime, [0.5])
    assert sol.residual < 1e-15


def test_long_delay_is_cheap_and_checked() -> None:
    # the Sylvester form needed (m + 2n)^2 floats (74.5 GiB for m = 100000): the longest
    # allowed m designs fast, a longer one is refused by the delay rule
    q = design_q([1000.0], 0.945, MAX_DELAY, FS)
    assert q.k_poly.size == MAX_DELAY
    assert q.verification["band_error"] <= 1e-6
    with pytest.raises(ParameterError, match="delay must be <= 1000 samples"):
        design_q([1000.0], 0.945, 100_000, FS)
    with budget(samples=100), pytest.raises(BudgetError, match="delay"):
        design_q([1000.0], 0.945, MAX_DELAY, FS)
    P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1 / FS)
    with budget(memory=2**30), pytest.raises(BudgetError, match="delay"):
        stable_inverse(P, 100_000)
    with budget(memory=2**30), pytest.raises(BudgetError, match="delay"):
        solve_diophantine([1.0, -1.0], [1.0, -0.5], 100_000)


# ----------------------------------------------------------------- errors


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"bands_hz": [0.0]}, "0 < f < fs/2"),
        ({"bands_hz": [FS / 2]}, "0 < f < fs/2"),
        ({"bands_hz": [1000.0, 1000.0]}, "distinct"),
        ({"bands_hz": [2000.0], "b0": "notch:2000.000001:1"}, "a fixed zero of B0"),
        ({"bands_hz": [2000.0], "b0": "notch:2000:1"}, "a fixed zero of B0"),
        ({"alpha": 1.0}, r"alpha must lie in \(0, 1\)"),
        ({"alpha": [0.9, 0.9]}, "one value per band"),
        ({"delay": 0}, "delay must be an integer >= 1"),
        ({"gain": 1.5}, r"gain k must lie in \(0, 1\]"),
        ({"bandpass": 0.0}, "bandpass eta"),
    ],
)
def test_design_errors(kwargs, match) -> None:
    args = {"bands_hz": [3000.0], "alpha": 0.945, "delay": 2, "fs": FS}
    args.update(kwargs)
    with pytest.raises(ParameterError, match=match) as exc:
        design_q(**args)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize(
    ("spec", "poly"),
    [
        ("1", [1.0]),
        ("1+z^-1", [1.0, 1.0]),
        ("1+0.7z^-1", [1.0, 0.7]),
        ("1-0.7z^-1", [1.0, -0.7]),
        ("1-z^-1", [1.0, -1.0]),
        ("1-z^-2", [1.0, 0.0, -1.0]),
        ("(1+z^-1)^2", [1.0, 2.0, 1.0]),
        ("(1+0.5z^-1)*(1-z^-1)", [1.0, -0.5, -0.5]),
        ("2+z^-1", [1.0, 0.5]),
        ("1 - 1.2z^-1 + 0.36z^-2", [1.0, -1.2, 0.36]),
    ],
)
def test_parse_b0_table(spec: str, poly: list[float]) -> None:
    assert_allclose(parse_b0(spec).poly, poly, atol=1e-15)


def test_parse_b0_notch() -> None:
    w = 2 * math.pi * 5000.0 / FS
    assert_allclose(
        parse_b0("notch:5000:0.9", fs=FS).poly, [1.0, -1.8 * math.cos(w), 0.81], atol=1e-15
    )


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("1+x", "cannot read"),
        ("z^-1", "no constant term"),
        ("(1+z^-1", "unbalanced"),
        ("notch:5000", "notch:FREQ:BETA"),
        ("notch:abc:0.5", "must be numbers"),
        ("notch:5000:1.5", "BETA <= 1"),
        ("1+", "dangling sign"),
    ],
)
def test_parse_b0_errors(spec: str, match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        parse_b0(spec, fs=FS)


def test_parse_b0_notch_needs_fs() -> None:
    with pytest.raises(ParameterError, match="needs the sample rate"):
        parse_b0("notch:5000:0.5")


# ----------------------------------------------------------------- realisation


@pytest.mark.parametrize("b0", ["1", "1+z^-1", "1-z^-2"])
@pytest.mark.parametrize("eta", [None, 0.945])
def test_to_model_matches_coefficients(b0: str, eta: float | None) -> None:
    q = design_q([880.0, 1600.0], 0.945, 3, FS, b0=b0, bandpass=eta, gain=0.8)
    G = q.to_model()
    f = np.linspace(0.0, FS / 2, 41)
    assert_allclose(G.freqresp(f)[:, 0, 0], q.q(f), rtol=1e-8, atol=1e-10)
    imp = np.zeros(60)
    imp[0] = 1.0
    # direct form (independent): error bound eps * |num|_1 * (sum |g|)^2, g = impulse of 1/den
    g = np.sum(np.abs(signal.lfilter([1.0], q.q_den, imp)))
    tol = 64 * EPS * np.sum(np.abs(q.q_num)) * g * g
    assert_allclose(G.markov(60)[:, 0, 0], signal.lfilter(q.q_num, q.q_den, imp), atol=tol)
    assert G.is_stable()


# ----------------------------------------------------------------- inverse


def _first_order(a: float = 0.9, b: float = 0.1, dt: float = 1e-3) -> DiscreteModel:
    return DiscreteModel([[a]], [[1.0]], [[b]], [[0.0]], dt=dt)


def test_exact_inverse_min_phase() -> None:
    P = DiscreteModel(
        [[1.2, -0.5], [1.0, 0.0]], [[1.0], [0.0]], [[1.0, 0.4]], [[0.0]], dt=1e-3
    )  # zero at -0.4
    inv = stable_inverse(P, 2)
    assert inv.method == "exact"
    f = np.linspace(0.0, 499.0, 31)
    prod = inv.freqresp(f) * P.freqresp(f)[:, 0, 0] * np.exp(2j * np.pi * f * 1e-3 * 2)
    assert_allclose(prod, 1.0, atol=1e-10)


def test_zpetc_inverse_nmp() -> None:
    # zero at -1.5 (outside): H = (z + 1.5)/((z - 0.5)(z - 0.8))
    P = DiscreteModel([[1.3, -0.4], [1.0, 0.0]], [[1.0], [0.0]], [[1.0, 1.5]], [[0.0]], dt=1e-3)
    with pytest.warns(ServoshapeWarning, match="ZPETC"):
        inv = stable_inverse(P, 2)
    assert inv.method == "zpetc"
    assert_allclose(inv.unstable_zeros, [-1.5], atol=1e-12)
    f = np.linspace(0.0, 499.0, 31)
    prod = inv.freqresp(f) * P.freqresp(f)[:, 0, 0] * np.exp(2j * np.pi * f * 1e-3 * 2)
    assert_allclose(np.angle(prod), 0.0, atol=1e-9)  # zero phase error
    w = 2 * np.pi * f * 1e-3
    assert_allclose(np.abs(prod), np.abs(np.exp(1j * w) + 1.5) ** 2 / 2.5**2, rtol=1e-9)
    assert inv.model.is_stable()
    with pytest.raises(ParameterError, match="m >= relative degree 1"):
        stable_inverse(P, 1, on_nmp="quiet")
    with pytest.raises(ParameterError, match="exact inverse is unstable"):
        stable_inverse(P, 2, on_nmp="raise")


def test_inverse_errors() -> None:
    P = _first_order()
    with pytest.raises(ParameterError, match="m >= relative degree 1"):
        stable_inverse(P, 0)
    M = DiscreteModel([[0.5]], [[1.0, 1.0]], [[1.0]], [[0.0, 0.0]], dt=1.0)
    with pytest.raises(DimensionError, match="SISO"):
        stable_inverse(M, 1)


# ----------------------------------------------------------------- loop of Fig. 2


def _toy_loop(perfect: bool = True) -> tuple[AddOnLoop, DiscreteModel]:
    dt = 1e-3
    P = DiscreteModel([[1.2, -0.5], [1.0, 0.0]], [[1.0], [0.0]], [[1.0, 0.4]], [[0.0]], dt=dt)
    C = DiscreteModel([[1.0]], [[1.0]], [[0.02]], [[0.3]], dt=dt)
    q = design_q([60.0, 150.0], 0.95, 2, 1 / dt, gain=0.9)
    Ph = P if perfect else P.scale_output(1.1)
    return assemble_loop(P, C, q, stable_inverse(Ph, 2)), C


@pytest.mark.parametrize("perfect", [True, False])
def test_sensitivity_pointwise_equals_state_space(perfect: bool) -> None:
    loop, _C = _toy_loop(perfect)
    f = np.linspace(1.0, 499.0, 37)
    cl = loop.closed_loop()
    assert_allclose(cl.freqresp(f)[:, 0, 0], loop.sensitivity(f), rtol=1e-8, atol=1e-12)
    assert loop.is_stable()


def test_perfect_model_factorisation() -> None:
    loop, C = _toy_loop(True)
    base = AddOnLoop(loop.plant, C)
    f = np.linspace(1.0, 499.0, 23)
    assert loop.q is not None
    assert_allclose(loop.sensitivity(f), base.sensitivity(f) * loop.q.one_minus_zmq(f), rtol=1e-9)
    assert_allclose(loop.sensitivity(f) + loop.complementary(f), 1.0, atol=1e-12)
    wb = loop.waterbed()
    assert_allclose(wb["attenuation_db_at_bands"], 20 * math.log10(0.1), atol=1e-6)


def test_robust_stability_detects_unstable_variant() -> None:
    loop, _C = _toy_loop(True)
    rc = robust_stability(
        loop, [loop.plant, loop.plant.scale_output(1.05), loop.plant.scale_output(40.0)]
    )
    assert rc.stable.tolist()[:2] == [True, True]
    assert not rc.stable[2]
    assert not rc.all_stable
    assert rc.max_delta_t[0] < 1e-12


def test_assemble_errors() -> None:
    P = _first_order()
    C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=2e-3)
    with pytest.raises(ParameterError, match="differ"):
        assemble_loop(P, C)
    q = design_q([100.0], 0.9, 1, 1000.0)
    with pytest.raises(ParameterError, match="needs inverse"):
        assemble_loop(P, DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3), q)


# ----------------------------------------------------------------- robust design


def _toy_robust() -> tuple[AddOnLoop, InverseModel, list[DiscreteModel], np.ndarray]:
    loop, C = _toy_loop(False)
    base = AddOnLoop(loop.plant, C)
    assert loop.inverse is not None
    N = 4096
    w = 2 * np.pi * np.arange(N) / N
    zi = np.exp(-1j * w)
    # baseline PES: white floor plus two resonant peaks at 60 and 150 Hz (fs = 1 kHz)
    psd = 1.0 + sum(
        30.0 / np.abs(1 - 2 * 0.97 * np.cos(2 * np.pi * f0 / 1000) * zi + 0.97**2 * zi**2) ** 2
        for f0 in (60.0, 150.0)
    )
    plants = [loop.plant.scale_output(g) for g in (0.7, 1.0, 1.3, 2.5)]
    return base, loop.inverse, plants, psd


_TOY_FAMILY = RobustFamily(
    alphas=(0.9, 0.95),
    gains=(0.5, 0.9),
    rhos=(0.7, 1.0),
    n1=(0, 1),
    n2=(0, 1),
    notches=((), ((400.0, 0.9),)),
    etas=(None, 0.5),
)


def test_predicted_variance_equals_closed_loop_spectrum() -> None:
    base, inv, _plants, psd = _toy_robust()
    q = design_q([60.0, 150.0], 0.95, 2, 1000.0, gain=0.9, b0="1+0.7z^-1")
    loop = assemble_loop(base.plant, base.controller, q, inv)
    f = np.arange(psd.size) * 1000.0 / psd.size
    f[0] = 1e-6 * 1000.0 / psd.size  # C has an integrator: DC just above 0 Hz
    ratio = loop.closed_loop().freqresp(f)[:, 0, 0] / base.closed_loop().freqresp(f)[:, 0, 0]
    expected = float(np.mean(np.abs(ratio) ** 2 * psd))
    assert_allclose(predict_pes_variance(base, inv, q, psd), expected, rtol=1e-10)


def test_robust_family_specs_parse() -> None:
    specs = _TOY_FAMILY.b0_specs()
    assert specs[0] == "1"
    assert "(1+0.7z^-1)*(1-z^-1)*notch:400:0.9" not in specs  # factors are joined plainly
    assert "1+0.7z^-1*1-z^-1*notch:400:0.9" in specs
    for spec in specs:
        parse_b0(spec, 1000.0)
    # n1 = 0 drops rho: 1 + 2 rhos for n1 in (0, 1), times n2 (2) and notches (2)
    assert len(specs) == 3 * 2 * 2
    assert _TOY_FAMILY.size == len(specs) * 2 * 2 * 2


def test_robust_design_is_stable_on_all_plants_and_optimal() -> None:
    base, inv, plants, psd = _toy_robust()
    rd = design_q_robust(
        [60.0, 150.0], 2, base, inv, plants, psd, family=_TOY_FAMILY, gain_margin=1.2
    )
    loop = assemble_loop(base.plant, base.controller, rd.q, inv)
    rc = robust_stability(loop, plants)
    # the fast pole check agrees with the full loop assembly
    assert_allclose(rd.pole_radius, rc.max_pole_radius, rtol=0, atol=1e-10)
    assert rc.all_stable
    assert rd.worst_pole_radius <= 1 - rd.margin
    assert_allclose(rd.nominal_pole_radius, np.max(np.abs(loop.poles())), atol=1e-10)
    # designed attenuation at the bands: |1 - z^-m Q| = 1 - k
    assert_allclose(np.abs(rd.q.one_minus_zmq([60.0, 150.0])), 1 - rd.q.gain, atol=1e-10)
    # optimal over the family: every better-predicted candidate fails on some case
    better = []
    for b0, a, eta, k in _TOY_FAMILY.candidates():
        q = design_q([60.0, 150.0], a, 2, 1000.0, b0=b0, bandpass=eta, gain=k)
        if predict_pes_variance(base, inv, q, psd) < rd.predicted_variance:
            better.append(q)
    assert len(better) == len(rd.rejected) > 0
    for q in better:
        q12 = dataclasses.replace(q, gain=1.2 * q.gain)
        radii = [
            np.max(np.abs(AddOnLoop(Pv, base.controller, qq, inv).poles()))
            for qq in (q, q12)
            for Pv in [base.plant, *plants]
        ]
        assert max(radii) > 1 - 1e-4
    assert 0.0 < rd.predicted_reduction_pct < 100.0


def test_robust_design_is_deterministic() -> None:
    base, inv, plants, psd = _toy_robust()
    a = design_q_robust([60.0, 150.0], 2, base, inv, plants, psd, family=_TOY_FAMILY)
    b = design_q_robust([60.0, 150.0], 2, base, inv, plants[::-1], psd, family=_TOY_FAMILY)
    assert a.label == b.label
    assert_allclose(a.q.q_num, b.q.q_num, rtol=0, atol=0)
    assert_allclose(a.predicted_variance, b.predicted_variance, rtol=0, atol=0)
    assert_allclose(a.pole_radius, b.pole_radius[::-1], rtol=0, atol=0)


def test_robust_design_errors() -> None:
    base, inv, plants, psd = _toy_robust()
    args = ([60.0, 150.0], 2, base, inv)
    with pytest.raises(InfeasibleError, match="none of the"):
        design_q_robust(*args, [base.plant.scale_output(60.0)], psd, family=_TOY_FAMILY)
    with pytest.raises(ParameterError, match="gain_margin must be >= 1"):
        design_q_robust(*args, plants, psd, gain_margin=0.5)
    with pytest.raises(ParameterError, match="margin must lie"):
        design_q_robust(*args, plants, psd, margin=1.0)
    with pytest.raises(DimensionError, match="labels"):
        design_q_robust(*args, plants, psd, labels=["a"])
    with pytest.raises(ParameterError, match="baseline_psd"):
        design_q_robust(*args, plants, psd[:-1])
    with pytest.raises(ParameterError, match="inverse has delay"):
        design_q_robust([60.0, 150.0], 3, base, inv, plants, psd)
    loop, _C = _toy_loop(False)
    with pytest.raises(ParameterError, match="baseline AddOnLoop"):
        design_q_robust([60.0, 150.0], 2, loop, inv, plants, psd)


# ----------------------------------------------------------------- minimum variance


@pytest.mark.parametrize(("a", "m"), [(0.8, 1), (0.8, 2), (0.9, 3), (-0.5, 4)])
def test_mv_ar1_closed_form(a: float, m: int) -> None:
    exact = (1 - a ** (2 * m)) / (1 - a * a)
    w = 2 * np.pi * np.arange(8192) / 8192
    psd = 1.0 / np.abs(1 - a * np.exp(-1j * w)) ** 2
    mv = mv_bound_from_psd(psd, m)
    assert_allclose(mv.variance, exact, rtol=1e-9)
    assert_allclose(mv.innovation_variance, 1.0, rtol=1e-9)
    assert_allclose(mv.impulse, a ** np.arange(m), atol=1e-9)


def test_mv_ar2_closed_form(rng: np.random.Generator) -> None:
    r, th = 0.95, 0.4
    den = [1.0, -2 * r * math.cos(th), r * r]
    m = 3
    imp = np.zeros(m)
    imp[0] = 1.0
    h = signal.lfilter([1.0], den, imp)
    exact = 4.0 * float(np.sum(h * h))  # sigma_e = 2
    w = 2 * np.pi * np.arange(16384) / 16384
    zi = np.exp(-1j * w)
    psd = 4.0 / np.abs(1 + den[1] * zi + den[2] * zi**2) ** 2
    assert_allclose(mv_bound_from_psd(psd, m).variance, exact, rtol=1e-8)
    x = signal.lfilter([2.0], den, rng.standard_normal(300_000))
    est = mv_bound_from_signal(x, m, order=8)
    assert_allclose(est.variance, exact, rtol=0.03)
    assert_allclose(est.three_sigma, 3 * math.sqrt(est.variance))


def test_mv_errors() -> None:
    with pytest.raises(ParameterError, match="delay must be an integer >= 1"):
        mv_bound_from_psd(np.ones(16), 0)
    with pytest.raises(ParameterError, match="positive on an even grid"):
        mv_bound_from_psd(np.ones(15), 1)
    with pytest.raises(ParameterError, match="10\\*order"):
        mv_bound_from_signal(np.ones(50), 1, order=10)


# ----------------------------------------------------------------- scheduled Q


def test_scheduled_constant_equals_fixed(rng: np.random.Generator) -> None:
    u = rng.standard_normal(500)
    sq = ScheduledQ(0.98, 4, 1000.0, gain=0.9)
    y = sq.filter(u, np.full(500, 15.0))
    q = design_q([15.0], 0.98, 4, 1000.0, gain=0.9)
    assert_allclose(y, signal.lfilter(q.q_num, q.q_den, u), rtol=0, atol=1e-13)
    assert sq.coefficient_changes == 1


def test_scheduled_switch_is_bumpless() -> None:
    fs = 1000.0
    n = 800
    t = np.arange(n) / fs
    u = np.sin(2 * np.pi * 15.0 * t)
    freqs = np.where(np.arange(n) < 400, 15.0, 15.5)
    sq = ScheduledQ(0.98, 4, fs)
    y = sq.filter(u, freqs)
    steady = np.max(np.abs(np.diff(y[300:400])))
    jump = np.max(np.abs(np.diff(y[398:404])))
    assert jump <= 1.05 * steady
    # a reset at the switch (state not carried) is a bump
    sq2 = ScheduledQ(0.98, 4, fs)
    y2a = sq2.filter(u[:400], freqs[:400])
    sq2.reset()
    y2b = sq2.filter(u[400:], freqs[400:])
    y2 = np.concatenate([y2a, y2b])
    assert np.max(np.abs(np.diff(y2[398:404]))) > 2 * steady
    assert_allclose(y[:400], y2[:400], atol=0)


def test_scheduled_errors() -> None:
    sq = ScheduledQ(0.98, 4, 1000.0)
    with pytest.raises(DimensionError, match="one value per sample"):
        sq.filter(np.ones(5), np.ones(4))
    with pytest.raises(ParameterError, match="0 < f < fs/2"):
        sq.step(1.0, 600.0)


# ----------------------------------------------------------------- margins and analysis


def _pi_loop() -> tuple[DiscreteModel, DiscreteModel]:
    dt = 1e-3
    P = DiscreteModel([[1.2, -0.5], [1.0, 0.0]], [[1.0], [0.0]], [[1.0, 0.4]], [[0.0]], dt=dt)
    C = DiscreteModel([[1.0]], [[1.0]], [[0.02]], [[0.3]], dt=dt)
    return P, C


def test_margins_match_python_control() -> None:
    P, C = _pi_loop()
    mg = loop_margins(assemble_loop(P, C))
    L = control.series(control.ss(C.A, C.B, C.C, C.D, C.dt), control.ss(P.A, P.B, P.C, P.D, P.dt))
    gm, pm, _sm, wpc, wgc, _wms = control.stability_margins(L)
    # both refine a crossing to machine precision; compare at a few hundred eps
    assert_allclose(mg.gain_margin_db, 20 * math.log10(gm), rtol=1e-8)
    assert_allclose(mg.gain_margin_hz, wpc / (2 * math.pi), rtol=1e-8)
    assert_allclose(mg.phase_margin_deg, pm, rtol=1e-8)
    assert_allclose(mg.crossover_hz, wgc / (2 * math.pi), rtol=1e-8)
    # delay margin: the phase margin used up by a pure delay at the crossover
    assert_allclose(mg.delay_margin_s * 2 * math.pi * mg.crossover_hz, math.radians(pm), rtol=1e-8)
    assert mg.delay_margin_samples == pytest.approx(mg.delay_margin_s / P.dt, rel=1e-12)
    assert mg.stable
    json.dumps(mg.to_dict(), allow_nan=False)


def test_delay_margin_is_where_the_loop_goes_unstable() -> None:
    P, C = _pi_loop()
    mg = loop_margins(assemble_loop(P, C))
    d = math.floor(mg.delay_margin_samples)
    for extra, stable in ((d, True), (d + 1, False)):
        Pd = delay_line(1, extra, P.dt).series(P)
        assert assemble_loop(Pd, C).is_stable() is stable


def test_peaks_of_s_and_t_match_the_grid() -> None:
    loop, _C = _toy_loop(True)
    mg = loop_margins(loop)
    f = np.linspace(0.5, 500.0, 20001)
    assert mg.peak_s_db >= float(np.max(_db(loop.sensitivity(f)))) - 0.05
    assert mg.peak_t_db >= float(np.max(_db(loop.complementary(f)))) - 0.05
    assert_allclose(_db(loop.sensitivity([mg.peak_s_hz]))[0], mg.peak_s_db, atol=1e-9)


def test_analysis_before_and_after_q() -> None:
    loop, C = _toy_loop(True)
    assert loop.q is not None
    assert loop.inverse is not None
    cases = [loop.plant.scale_output(g) for g in (0.8, 1.25)]
    an = analyse_addon(loop.plant, C, loop.q, loop.inverse, cases, ["-20 %", "+25 %"])
    assert an.labels == ("nominal", "-20 %", "+25 %")
    base = loop_margins(AddOnLoop(loop.plant, C))
    assert an.before[0] == base
    assert an.after[0] == loop_margins(loop)
    # Q adds waterbed: the peak of |S| does not go down
    assert an.after[0].peak_s_db >= an.before[0].peak_s_db - 1e-9
    d = an.to_dict()
    json.dumps(d, allow_nan=False)
    assert [c["label"] for c in d["cases"]] == list(an.labels)
    assert d["worst_after"]["peak_s_db"] == max(m.peak_s_db for m in an.after)


def test_rigid_body_inverse_does_not_warn() -> None:
    # double integrator at z = 1 (rigid body): expected, no warning (warnings are errors here)
    dt = 1e-4
    P = DiscreteModel([[1.0, dt], [0.0, 1.0]], [[dt * dt / 2], [dt]], [[1.0, 0.0]], [[0.0]], dt)
    # its ZOH zero at z = -1 is on the unit circle: ZPETC, m >= 1 + 1 (quietly)
    inv = stable_inverse(P, 2, on_nmp="quiet")
    assert inv.method == "zpetc"
    assert inv.model.is_stable()
    unstable = DiscreteModel([[1.2]], [[1.0]], [[1.0]], [[0.0]], dt)
    with pytest.warns(ServoshapeWarning, match="other than z = 1"):
        stable_inverse(unstable, 1)
