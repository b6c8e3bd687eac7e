"""Tests of the NSS disturbance models."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal

from servoshape.disturbances import flutter_model, nss_disturbances, rro_sequence
from servoshape.errors import ParameterError
from servoshape.plants.nss import NSS_FLUTTER

TS = 60.0 / 7200.0 / 220.0


@pytest.fixture(scope="module")
def dist():
    return nss_disturbances(220 * 200)


def test_shapes_and_reproducible(dist):
    assert dist.force.shape == (88000,)
    assert dist.sensor.shape == dist.flutter.shape == dist.rro.shape == (44000,)
    again = nss_disturbances(220 * 200)
    assert_allclose(again.output, dist.output, rtol=0, atol=0)
    other = nss_disturbances(220 * 200, seed=5)
    assert not np.allclose(other.sensor, dist.sensor)


def test_sources_independent(dist):
    c = np.corrcoef(dist.force[::2], dist.sensor)[0, 1]
    assert abs(c) < 0.02


@pytest.mark.parametrize(("name", "std"), [("force", 1e-4 * math.sqrt(2)), ("sensor", 1.5e-2)])
def test_white_noise_levels(dist, name, std):
    assert_allclose(np.std(getattr(dist, name)), std, rtol=0.01)


def test_flutter_filters_peak_gain():
    for G, (f, _z, amp) in zip(flutter_model(TS), NSS_FLUTTER, strict=True):
        # continuous peak gain pk = Amp sqrt(2 Ts) at w, times the ZOH sinc factor
        zoh = abs(np.sinc(f * TS))
        assert_allclose(abs(G.freqresp([f])[0, 0, 0]), amp * math.sqrt(2 * TS) * zoh, rtol=0.02)


def test_flutter_exact_zoh():
    """Our flutter filters equal scipy's continuous ZOH simulation of the benchmark tf."""
    f, z, amp = NSS_FLUTTER[2]
    w = 2 * math.pi * f
    pk = amp * math.sqrt(2 * TS)
    sys = signal.lti([pk * 2 * z * w * w], [1.0, 2 * z * w, w * w])
    rng = np.random.default_rng(3)
    u = rng.standard_normal(500)
    t = np.arange(500) * TS
    _, yref, _ = signal.lsim(sys, u, t, interp=False)
    from servoshape.sim import simulate

    y = simulate(flutter_model(TS)[2], u)[:, 0]
    assert_allclose(y, yref, rtol=1e-7, atol=1e-9 * np.max(np.abs(yref)))


def test_flutter_variance(dist):
    # theory: sum over filters of sigma_in^2 * sum_k h_k^2 (Markov parameters)
    var = 0.0
    for G in flutter_model(TS):
        h = G.markov(40000)[:, 0, 0]
        var += float(np.sum(h**2)) / (2 * TS)
    assert_allclose(np.var(dist.flutter), var, rtol=0.1)


def test_rro_periodic_and_levels(dist):
    r = dist.rro
    assert_allclose(r[:220], r[220 * 7 : 220 * 8], rtol=0, atol=1e-15)
    seq = dist.diagnostics["rro_sequence"]
    assert_allclose(np.std(seq), 0.0144, rtol=1e-12)
    # harmonic amplitudes 0.15, 0.03, 0.006 track at 120, 240, 360 Hz
    X = np.fft.rfft(r[:220] - seq) / 110
    assert_allclose(np.abs(X[[1, 2, 3]]), [0.15, 0.03, 0.006], rtol=1e-9)


def test_rro_sequence_seeded():
    assert_allclose(rro_sequence(seed=3), rro_sequence(seed=3), rtol=0, atol=0)
    with pytest.raises(ParameterError, match="sectors must be an integer >= 2"):
        rro_sequence(1)


def test_scaled_and_errors(dist):
    d0 = dist.scaled(rro=0.0, flutter=0.0)
    assert_allclose(d0.output, dist.sensor, rtol=0, atol=0)
    with pytest.raises(ParameterError, match="unknown disturbance source"):
        dist.scaled(wind=1.0)
    with pytest.raises(ParameterError, match="n_samples must be an integer >= 1"):
        nss_disturbances(0)
