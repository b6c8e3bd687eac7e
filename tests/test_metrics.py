"""Tests of the servo metrics against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from numpy.testing import assert_allclose

from servoshape.errors import DimensionError, ParameterError
from servoshape.metrics import (
    NEVER,
    SETTLE_RTOL,
    overshoot,
    pes_metrics,
    residual_pp,
    settle_index,
    settle_indices,
    settle_json,
    settle_time,
    sigma3,
    spectrum,
    worst_settle,
)


@pytest.mark.parametrize(
    ("y", "target", "eps", "start", "samples"),
    [
        ([0.0, 0.5, 0.95, 1.02, 0.99, 1.0], 1.0, 0.1, 0, 2),
        ([0.0, 0.5, 0.95, 1.2, 0.99, 1.0], 1.0, 0.1, 0, 4),
        ([1.0, 1.0], 1.0, 0.1, 0, 0),
        ([0.0, 0.5, 0.95, 1.02], 1.0, 0.1, 1, 1),
    ],
)
def test_settle_time(y, target, eps, start, samples):
    n, s = settle_time(y, target, eps, dt=2e-3, start=start)
    assert n == samples
    assert_allclose(s, samples * 2e-3)


def test_settle_time_never_keeps_the_record_length_with_a_deprecation_warning():
    with pytest.warns(DeprecationWarning, match="never settles.*3 samples returned"):
        assert settle_time([0.0, 0.0, 0.0], 1.0, 0.1, dt=2e-3) == (3, 6e-3)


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
    assert_allclose(m.nrpe_three_sigma, 3.0 * np.sqrt(2.0), rtol=1e-12)
    assert_allclose(m.tpe_pp, 3.0, rtol=1e-12)
    assert_allclose(m.pes_three_sigma, 3.0 * np.std(pes * 100, ddof=1), rtol=1e-12)


def test_pes_metrics_discard_and_partial_revolution():
    dt = 1e-3
    pes = np.arange(25, dtype=float)
    m = pes_metrics(pes, dt=dt, sectors=5, discard=0.01, scale=1.0)
    assert m.diagnostics["discarded"] == 10
    assert m.revolutions == 3
    # kept samples 10..24 -> revolutions [10..14], [15..19], [20..24]
    assert_allclose(m.rpe, [15, 16, 17, 18, 19], rtol=1e-12)
    assert_allclose(m.nrpe_three_sigma, 15.0, rtol=1e-12)  # std of (10,15,20) = 5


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
    with pytest.warns(DeprecationWarning, match="never settles"):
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


# --------------------------------------------------------------------------- settle_indices


def _brute(y, target, eps, start=0):
    """Per-sample scan of the definition: in band at k and at every later sample."""
    n = len(y)
    inside = [abs(float(v) - target) <= eps * (1.0 + SETTLE_RTOL) for v in y]
    for k in range(n):
        if all(inside[k:]):
            return max(k - start, 0)
    return NEVER


# samples on a grid around the band edges (target 1, eps 0.25), at the edge
# itself, one tolerance inside it, and three tolerances beyond it
_EDGE = 0.25
_VALUES = [
    1.0,
    1.1,
    0.0,
    2.0,
    1.0 + _EDGE,
    1.0 - _EDGE,
    1.0 + _EDGE * (1 + 0.5 * SETTLE_RTOL),
    1.0 - _EDGE * (1 + 0.5 * SETTLE_RTOL),
    1.0 + _EDGE * (1 + 3 * SETTLE_RTOL),
    1.0 - _EDGE * (1 + 3 * SETTLE_RTOL),
    float("nan"),
]
_batches = hnp.arrays(
    float,
    hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=9),
    elements=st.sampled_from(_VALUES),
)


@settings(max_examples=300, deadline=None)
@given(Y=_batches, start=st.integers(0, 4))
def test_settle_indices_agrees_with_a_per_sample_scan(Y, start):
    got = settle_indices(Y, 1.0, _EDGE, start=start)
    want = [_brute(row, 1.0, _EDGE, start) for row in Y]
    assert got.dtype == np.int64
    assert got.tolist() == want
    for row, k in zip(Y, got.tolist(), strict=True):
        s = settle_index(row, 1.0, _EDGE, start=start)
        assert s == (None if k == NEVER else k)


@settings(max_examples=100, deadline=None)
@given(Y=_batches)
def test_settle_indices_time_axis_and_per_response_bands(Y):
    rows = settle_indices(Y, 1.0, _EDGE, axis=1)
    assert settle_indices(Y.T, 1.0, _EDGE, axis=0).tolist() == rows.tolist()
    assert settle_indices(Y[:, None, :], 1.0, _EDGE, axis=-1)[:, 0].tolist() == rows.tolist()
    # one target and band per response: scaled copies settle at the same samples
    scale = np.arange(1, Y.shape[0] + 1, dtype=float)
    Ys = Y * scale[:, None]
    assert settle_indices(Ys, scale, _EDGE * scale).tolist() == rows.tolist()
    # the batch's worst is NEVER as soon as one response never settles
    assert int(rows.max()) == max(_brute(r, 1.0, _EDGE) for r in Y)


@pytest.mark.parametrize(
    ("sample", "settled_at"),
    [
        (1.0 + _EDGE, 1),  # exactly on the edge: inside
        (1.0 - _EDGE * (1 + 0.9 * SETTLE_RTOL), 1),  # within the edge tolerance: inside
        (1.0 + _EDGE * (1 + 1.1 * SETTLE_RTOL), 2),  # beyond it: outside
        (1.0 - _EDGE * (1 + 1.1 * SETTLE_RTOL), 2),
    ],
)
def test_settle_indices_edge_of_band(sample, settled_at):
    y = np.array([0.0, sample, 1.0, 1.0])
    assert settle_indices(y, 1.0, _EDGE).item() == settled_at
    assert settle_index(y, 1.0, _EDGE) == settled_at


def test_settle_indices_all_never_and_empty_records():
    Y = np.array([[0.0, 0.0, 2.0], [1.0, 1.0, 0.0], [np.nan, np.nan, np.nan]])
    got = settle_indices(Y, 1.0, 0.1)
    assert got.tolist() == [NEVER, NEVER, NEVER]
    assert settle_json(got) == [None, None, None]
    assert worst_settle(got) is None
    assert settle_indices(np.zeros((2, 0)), 1.0, 0.1).tolist() == [NEVER, NEVER]
    assert settle_index([], 1.0, 0.1) is None


def test_never_is_the_worst_under_max_sort_and_compare():
    ks = np.array([5, NEVER, 3])
    assert int(ks.max()) == NEVER
    assert np.sort(ks)[-1] == NEVER
    assert not (NEVER <= 10**12)
    # a tolerance added to NEVER does not wrap in int64
    assert int((ks + 1).max()) > NEVER
    assert worst_settle([3, None, 5]) is None
    assert worst_settle([3, 9, 5]) == 9
    assert worst_settle(np.array([3, 9])) == 9
    with pytest.raises(ParameterError, match="settles is empty"):
        worst_settle([])
    assert settle_json(np.int64(7)) == 7
    assert type(settle_json(np.int64(7))) is int


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"Y": 1.0}, DimensionError, "Y must have a time axis"),
        ({"axis": 2}, DimensionError, "axis must be in -2..1"),
        ({"target": [1.0, 2.0, 3.0]}, DimensionError, "must broadcast against the batch shape"),
        ({"eps": 0.0}, ParameterError, "eps must be > 0"),
        ({"eps": [0.1, -1.0]}, ParameterError, "eps must be > 0"),
        ({"target": np.nan}, ParameterError, "target must be finite"),
    ],
)
def test_settle_indices_rejects(kwargs, error, match):
    args = {"Y": np.ones((2, 4)), "target": 1.0, "eps": 0.1} | kwargs
    with pytest.raises(error, match=match):
        settle_indices(args.pop("Y"), args.pop("target"), args.pop("eps"), **args)


def test_settle_indices_infinite_band_always_settles():
    assert settle_indices([[5.0, -3.0]], 0.0, np.inf).tolist() == [0]
