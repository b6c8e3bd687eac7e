"""Tests of the NSS benchmark plants and the track-following validation anchors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.loops.track_following import evaluate_track_following
from servoshape.plants import get_plant
from servoshape.plants.nss import NSS_NOTCHES, nss_controller, nss_notch_filter

TS = 60.0 / 7200.0 / 220.0


@pytest.fixture(scope="module")
def v1():
    return get_plant("nss-v1")


@pytest.fixture(scope="module")
def v2():
    return get_plant("nss-v2-seek")


def test_v1_record(v1):
    assert v1.n_variants == 10
    assert v1.loop_gains == (1.0, 1.1, 0.9)
    assert len(v1.cases()) == 30
    assert_allclose(v1.dt, TS, rtol=1e-15)
    assert_allclose(v1.input_dt, TS / 2, rtol=1e-15)
    assert v1.multirate == 2
    assert_allclose(v1.nominal.delay, 10e-6, rtol=1e-15)
    assert_allclose(v1.nominal.gain, 3.7449e9, rtol=1e-4)
    assert v1.units == {"input": "A", "output": "track"}
    assert_allclose(v1.extras["track_pitch"], 2.54e-7)


@pytest.mark.parametrize(
    ("variant", "freqs", "k67"),
    [
        (0, (90, 4100, 8200, 12300, 16400, 3000, 5000), (0.01, 0.03)),
        (1, (90, 4100, 8200, 12300, 16400, 3000, 5000), (-0.01, -0.03)),
        (2, (90, 4715, 9430, 13530, 18040, 3150, 5250), (0.01, 0.03)),
        (5, (90, 3485, 6970, 11070, 14760, 2850, 4750), (-0.01, -0.03)),
        (6, (90, 4715, 6970, 11070, 18040, 3150, 5250), (0.01, 0.03)),
        (9, (90, 3485, 9430, 13530, 14760, 2850, 4750), (-0.01, -0.03)),
    ],
)
def test_v1_variant_table(v1, variant, freqs, k67):
    modes = v1.variant(variant).modes
    assert_allclose([m.freq for m in modes], freqs, rtol=1e-12)
    assert_allclose([m.residue for m in modes[5:]], k67, rtol=1e-12)
    assert_allclose([m.residue for m in modes[:5]], (1, -1, 1, -1, 1), rtol=1e-12)


def test_v1_gains(v1):
    P = v1.nominal
    kp = 3.7449e9
    # mode 1 alone: Kp/(2 pi 90)^2 = 11711 track/A; full DC gain: sum of residue/w^2
    assert_allclose(kp / (2 * math.pi * 90) ** 2, 11711, rtol=1e-4)
    dc = sum(P.gain * m.residue / m.omega**2 for m in P.modes)
    assert_allclose(P.freqresp([0.0])[0, 0, 0].real, dc, rtol=1e-9)
    assert_allclose(dc, 11706.7, rtol=1e-5)
    assert_allclose(abs(P.freqresp([1000.0])[0, 0, 0]), 99.8, rtol=2e-3)
    # delay: phase of exp(-s Td) at 1 kHz relative to the undelayed model
    H0 = P.with_delay(0.0).freqresp([1000.0])[0, 0, 0]
    assert_allclose(
        np.angle(P.freqresp([1000.0])[0, 0, 0] / H0), -2 * math.pi * 1000 * 10e-6, rtol=1e-9
    )


def test_v1_discrete_dc(v1):
    G = v1.discrete(0)
    assert_allclose(G.dt, TS / 2)
    assert_allclose(G.dcgain()[0, 0], v1.nominal.freqresp([0.0])[0, 0, 0].real, rtol=1e-9)


@pytest.mark.parametrize(
    ("variant", "freqs"),
    [
        (6, (0, 3030, 4202.5, 5025, 7035, 12361.5, 16482)),
        (12, (0, 2940, 3895, 4900, 6860, 12054, 16072)),
        (0, (0, 3000, 4100, 5000, 7000, 12300, 16400)),
    ],
)
def test_v2_seek_variant_freqs(v2, variant, freqs):
    assert_allclose([m.freq for m in v2.variant(variant).modes], freqs, rtol=1e-12)


def test_v2_seek_record(v2):
    assert v2.n_variants == 18
    assert v2.loop_gains == (1.0, 1.05, 0.95)
    assert v2.controller is None
    assert_allclose(v2.nominal.gain, 3.9370e9, rtol=1e-4)
    assert v2.extras["settle_band"] == 0.1
    z2 = [m.zeta for m in v2.variant(2).modes]  # Fn row 1, zeta row 2
    z4 = [m.zeta for m in v2.variant(4).modes]  # zeta row 3
    assert_allclose(z2[4:], (0.005, 0.0025, 0.0025), rtol=1e-12)
    assert_allclose(z4[4:], (0.02, 0.01, 0.01), rtol=1e-12)
    k = [m.residue for m in v2.variant(1).modes]
    assert_allclose(k, (1, 0.01, -1.2, -0.3, -1, 1, -1), rtol=1e-12)
    # rigid body: |P(j w)| = Kp / w^2 at low frequency
    f = 1.0
    assert_allclose(
        abs(v2.nominal.freqresp([f])[0, 0, 0]), 3.9370e9 / (2 * math.pi * f) ** 2, rtol=1e-3
    )


def test_controller_tf():
    C = nss_controller()
    assert_allclose(C.dt, TS)
    for f in (10.0, 500.0, 3000.0):
        z = np.exp(2j * np.pi * f * TS)
        want = (72 - 141.95 / z + 70 / z**2) / (1665 * (1 - 1 / z))
        assert_allclose(C.freqresp([f])[0, 0, 0], want, rtol=1e-12)


@pytest.mark.parametrize("index", range(4))
def test_notch_table(index):
    f0, (a1, a2, b, c, d) = NSS_NOTCHES[index]
    # tf num/den from the table of hdd-models.md 1.6
    want = {
        4100.0: ((0.935, -1.60063, 0.87731), (1, -1.606, 0.8177), 4094, 0.9687, 4015, 0.9043),
        8200.0: ((0.7434, -0.80518, 0.6927), (1, -0.8627, 0.4936), 8195, 0.9653, 7645, 0.7026),
        12300.0: ((0.6945, -0.14295, 0.63547), (1, -0.2247, 0.4117), 12294, 0.9566, 11721, 0.6416),
        5000.0: ((0.9308, -1.52903, 0.91581), (1, -1.533, 0.8506), 5002, 0.9919, 4956, 0.9223),
    }[f0]
    A = np.array([a1, a2])
    # H(z) = C (zI - A)^-1 B + D with A = [[a11, a12], [1, 0]], B = [b, 0]
    num = d[0] * np.poly(A) + np.array([0.0, c[0] * b[0], c[1] * b[0]])
    assert_allclose(num, want[0], atol=1e-4)
    assert_allclose(np.poly(A), want[1], atol=1e-12)
    tu = TS / 2
    zero = np.roots(num)[0]
    pole = np.roots(np.poly(A))[0]
    assert_allclose(abs(np.angle(zero)) / (2 * np.pi * tu), want[2], atol=1.5)
    assert_allclose(abs(zero), want[3], atol=1e-4)
    assert_allclose(abs(np.angle(pole)) / (2 * np.pi * tu), want[4], atol=1.5)
    assert_allclose(abs(pole), want[5], atol=1e-4)
    dc = num.sum() / np.poly(A).sum()
    assert_allclose(dc, 1.0, atol=1e-3)


def test_notch_series():
    N = nss_notch_filter()
    assert_allclose(N.dt, TS / 2)
    assert_allclose(N.dcgain()[0, 0], 1.0, atol=1e-3)
    # attenuation at each notch zero frequency
    for f in (4094.0, 8195.0, 12294.0, 5002.0):
        assert abs(N.freqresp([f])[0, 0, 0]) < 0.35


def test_nominal_validation(v1):
    """NSS anchor: NRPE 3 sigma ~ 8.2 %TP, RPE p-p ~ 11.4 %TP (own noise, 200 revolutions)."""
    r = evaluate_track_following(v1, revolutions=200, cases=[(0, 1.0)])
    assert_allclose(r.nrpe_three_sigma[0], 8.17, rtol=0.05)
    assert_allclose(r.rpe_pp[0], 11.4, rtol=0.1)
    assert_allclose(r.pes_three_sigma[0], 10.28, rtol=0.05)


@pytest.mark.parametrize(
    ("source", "nrpe", "pes3"),
    [("sensor", 5.13, 5.13), ("flutter", 5.47, 5.48), ("force", 3.21, 3.21), ("rro", 0.01, 6.38)],
)
def test_single_sources(v1, source, nrpe, pes3):
    others = {k: 0.0 for k in ("sensor", "flutter", "force", "rro") if k != source}
    r = evaluate_track_following(v1, revolutions=100, cases=[(0, 1.0)], sources=others)
    assert_allclose(r.nrpe_three_sigma[0], nrpe, rtol=0.1, atol=0.01)
    assert_allclose(r.pes_three_sigma[0], pes3, rtol=0.1)


def test_all_cases_in_bands(v1):
    r = evaluate_track_following(v1, revolutions=60, seed=11)
    assert len(r.cases) == 30
    assert bool(np.all(r.stable))
    assert np.all((r.nrpe_three_sigma > 7.0) & (r.nrpe_three_sigma < 10.0)), r.nrpe_three_sigma
    assert np.all((r.rpe_pp > 10.0) & (r.rpe_pp < 14.0)), r.rpe_pp
    s = r.summary()
    assert_allclose(s["mean"]["nrpe_three_sigma_pct"], 8.39, rtol=0.05)
    assert_allclose(s["worst"]["nrpe_three_sigma_pct"], 9.44, rtol=0.06)
