"""Tests of the servo metrics against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.errors import DimensionError, ParameterError
from servoshape.metrics import (
    overshoot,
    pes_metrics,
    residual_pp,
    settle_time,
    sigma3,
    spectrum,
)


@pytest.mark.parametrize(
    ("y", "target", "eps", "start", "samples"),
    [
        ([0.0, 0.5, 0.95, 1.02, 0.99, 1.0], 1.0, 0.1, 0, 2),
        ([0.0, 0.5, 0.95, 1.2, 0.99, 1.0], 1.0, 0.1, 0, 4),
        ([1.0, 1.0], 1.0, 0.1, 0, 0),
        ([0.0, 0.5, 0.95, 1.02], 1.0, 0.1, 1, 1),
        ([0.0, 0.0, 0.0], 1.0, 0.1, 0, 3),
    ],
)
def test_settle_time(y, target, eps, start, samples):
    n, s = settle_time(y, target, eps, dt=2e-3, start=start)
    assert n == samples
    assert_allclose(s, samples * 2e-3)


def test_residual_and_overshoot():
    y = [0.0, 1.0, 1.2, 0.9, 1.05, 1.0]
    assert_allclose(residual_pp(y, 2), 0.3, rtol=1e-12)
    assert_allclose(residual_pp(y, 3, length=2), 0.15, rtol=1e-12)
    assert_allclose(overshoot(y, 1.0), 0.2, rtol=1e-12)
    assert overshoot([0.0, 0.5, 0.9], 1.0) == 0.0
    assert_allclose(overshoot([0.0, -1.1, -1.0], -1.0), 0.1, rtol=1e-12)
    with pytest.raises(ParameterError, match="end must be an index"):
        residual_pp(y, 10)


def test_sigma3():
    assert_allclose(sigma3([1.0, 2.0, 3.0]), 3.0, rtol=1e-12)  # std ddof=1 = 1


def test_pes_metrics_hand_computed():
    # 2 sectors, 3 revolutions, no discard: sector values (1, 3, 2) and (0, 0, 3)
    pes = np.array([1.0, 0.0, 3.0, 0.0, 2.0, 3.0]) / 100.0
    m = pes_metrics(pes, dt=1.0, sectors=2, discard=0.0)
    assert m.revolutions == 3
    assert_allclose(m.rpe, [2.0, 1.0], rtol=1e-12)
    assert_allclose(m.rpe_pp, 1.0, rtol=1e-12)
    # per-sector var (ddof=1): sector0 [1,3,2] -> 1; sector1 [0,0,3] -> 3
    assert_allclose(m.nrpe_sigma**2, [1.0, 3.0], rtol=1e-12)
    assert_allclose(m.nrpe_3sigma, 3.0 * np.sqrt(2.0), rtol=1e-12)
    assert_allclose(m.tpe_pp, 3.0, rtol=1e-12)
    assert_allclose(m.pes_3sigma, 3.0 * np.std(pes * 100, ddof=1), rtol=1e-12)


def test_pes_metrics_discard_and_partial_revolution():
    dt = 1e-3
    pes = np.arange(25, dtype=float)
    m = pes_metrics(pes, dt=dt, sectors=5, discard=0.01, scale=1.0)
    assert m.diagnostics["discarded"] == 10
    assert m.revolutions == 3
    # kept samples 10..24 -> revolutions [10..14], [15..19], [20..24]
    assert_allclose(m.rpe, [15, 16, 17, 18, 19], rtol=1e-12)
    assert_allclose(m.nrpe_3sigma, 15.0, rtol=1e-12)  # std of (10,15,20) = 5


def test_pes_metrics_too_short():
    with pytest.raises(ParameterError, match="at least 2 full revolutions"):
        pes_metrics(np.zeros(300), discard=0.0)
    with pytest.raises(DimensionError, match="non-empty 1-D"):
        pes_metrics(np.zeros((3, 3)))


def test_spectrum_sine_and_parseval(rng):
    dt = 1e-4
    t = np.arange(2**15) * dt
    f0 = 400 / (4096 * dt)  # on a Welch bin
    x = 0.5 * np.sin(2 * np.pi * f0 * t)
    f, p = spectrum(x, dt, nperseg=4096)
    assert_allclose(f[np.argmax(p)], f0, rtol=1e-12)
    assert_allclose(np.sum(p) * (f[1] - f[0]), 0.125, rtol=0.02)
    _f2, p2 = spectrum(x, dt, nperseg=4096, scaling="spectrum")
    assert_allclose(p2.max(), 0.125, rtol=0.02)
    with pytest.raises(ParameterError, match="scaling must be"):
        spectrum(x, dt, scaling="psd")


def test_settle_time_band_edge_met_to_rounding_counts_inside():
    from servoshape.metrics import SETTLE_RTOL, settle_index, settle_time

    y = [0.0, 0.5, 0.9 - 1e-13, 1.1 + 1e-13, 1.0]
    assert settle_time(y, 1.0, 0.1) == (2, 2.0)
    # beyond the edge tolerance a sample is outside
    assert settle_time([0.0, 0.5, 0.89, 1.0], 1.0, 0.1) == (3, 3.0)
    over = 1.0 + 0.1 * (1.0 + 3 * SETTLE_RTOL)
    assert settle_time([0.0, 0.5, over, 1.0], 1.0, 0.1) == (3, 3.0)
    # never settles: the last sample is outside
    assert settle_index([0.0, 1.0, 2.0], 1.0, 0.1) is None
    assert settle_time([0.0, 1.0, 2.0], 1.0, 0.1) == (3, 3.0)


@pytest.mark.parametrize(
    ("y", "target", "eps", "expected"),
    [
        ([[0.0, 0.0], [1.0, 2.0], [1.0, 2.05]], [1.0, 2.0], [0.1, 0.1], 1),
        ([[0.0, 0.0], [1.0, 2.0], [1.0, 2.2]], [1.0, 2.0], [0.1, 0.1], None),
        ([1.0, 1.0, 1.0], 1.0, 0.1, 0),
    ],
)
def test_settle_index_multi_output_and_edge_cases(y, target, eps, expected):
    from servoshape.metrics import settle_index

    assert settle_index(np.asarray(y), target, eps) == expected
