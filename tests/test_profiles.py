"""Tests for servoshape.profiles: Zhou & Misawa's construction and the minimum-time profile."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.optimize import linprog

from servoshape.errors import ParameterError
from servoshape.profiles import (
    max_distance,
    rigid_response,
    shape_profile,
    time_optimal_profile,
)
from servoshape.shapers import negative, rect, zvd


def _lp_feasible(
    n: int, dist: float, a: float, d: float, vmax: float, kb: float, dt: float, ka: float
) -> bool:
    """Independent check: is a rest-to-rest move of ``dist`` feasible in ``n`` samples?

    Variables u[0..n-1] and the velocities v[1..n] (v = Ka cumsum u, written as
    sparse difference equations); position p[n] = Kb dt^2 sum (n - i - 1/2) u[i].
    """
    if n <= 0:
        return dist == 0.0
    # x = [u (n), v (n)]
    rows, cols, vals = [], [], []
    for k in range(n):  # v[k+1] - v[k] - Ka u[k] = 0
        rows += [k, k]
        cols += [n + k, k]
        vals += [1.0, -ka]
        if k > 0:
            rows.append(k)
            cols.append(n + k - 1)
            vals.append(-1.0)
    A = sp.csr_matrix((vals, (rows, cols)), shape=(n, 2 * n))
    pos = np.concatenate([kb * dt * dt * (n - np.arange(n) - 0.5), np.zeros(n)])
    end = np.zeros(2 * n)
    end[2 * n - 1] = 1.0  # v[n] = 0
    A_eq = sp.vstack([A, sp.csr_matrix(pos), sp.csr_matrix(end)]).tocsr()
    b_eq = np.concatenate([np.zeros(n), [dist, 0.0]])
    bounds = [(-d, a)] * n + [(-vmax, vmax)] * n
    res = linprog(np.zeros(2 * n), A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs")
    return bool(res.status == 0)


@pytest.mark.parametrize(
    ("method", "samples", "m1", "n1"),
    [("zhou2005", 279, 76, 127), ("optimal", 277, None, None)],
)
def test_paper_case(method: str, samples: int, m1: int | None, n1: int | None) -> None:
    p = time_optimal_profile(2e4, 1.0, 100.0, gain=1.3, method=method)  # type: ignore[arg-type]
    assert p.samples == samples
    assert p.m1 == m1
    assert p.n1 == n1
    assert_allclose(p.final_position, 2e4, rtol=1e-12)
    assert abs(p.final_velocity) < 1e-9
    assert p.peak_u <= 1.0 + 1e-12
    assert p.peak_v <= 100.0 + 1e-9
    assert_allclose(p.samples * 2e-5 * 1e3, samples * 0.02, rtol=1e-12)


def test_zhou_eq15_values() -> None:
    p = time_optimal_profile(2e4, 1.0, 100.0, gain=1.3, method="zhou2005")
    n = 2e4 / (1.3 * 76) - 76
    alpha = n - math.floor(n)
    assert_allclose(p.alpha, alpha, rtol=1e-14)
    delta = (1 - alpha) * 1.3 * 76 / (1.3 * (2 * 76 + 127 - 1))
    assert_allclose(p.u[0], 1 - delta, rtol=1e-14)
    assert_allclose(p.u[-1], -(1 - delta), rtol=1e-14)
    assert_allclose(p.u[1:76], 1.0)
    assert_allclose(p.u[76 : 76 + 127], 0.0)
    assert_allclose(p.u[76 + 127 : -1], -1.0)
    # eq. (10): the unmodified command lands at Kb A m1 (m1 + n1)
    u14 = np.concatenate([np.ones(76), np.zeros(127), -np.ones(76)])
    pos, vel = rigid_response(u14, gain=1.3)
    assert_allclose(pos[-1], 1.3 * 76 * (76 + 127), rtol=1e-13)
    assert vel[-1] == pytest.approx(0.0, abs=1e-12)


def test_physical_units_match_samples_units() -> None:
    ts = 2e-5
    p = time_optimal_profile(2e4, 1.0, 100.0 / ts, gain=1.3 / ts**2, dt=ts, method="zhou2005")
    q = time_optimal_profile(2e4, 1.0, 100.0, gain=1.3, method="zhou2005")
    assert p.samples == q.samples == 279
    assert_allclose(p.u, q.u, rtol=1e-9)
    assert_allclose(p.final_position, 2e4, rtol=1e-9)


@pytest.mark.parametrize("dist", [0.5, 1.0, 3.0, 50.0, 100.0, 5000.0])
def test_short_seek_zhou_lands(dist: float) -> None:
    p = time_optimal_profile(dist, 1.0, 100.0, gain=1.3, method="zhou2005")
    assert_allclose(p.final_position, dist, rtol=1e-12)
    assert abs(p.final_velocity) < 1e-12
    assert p.peak_u <= 1.0 + 1e-12
    assert p.peak_v <= 100.0 + 1e-9
    if p.n1 is not None and p.n1 < 0:
        assert p.case == "short"
        assert_allclose(np.abs(p.u), p.u[0])  # reduced-amplitude bang-bang
        assert p.u[0] <= 1.0


def test_negative_distance_mirrors() -> None:
    p = time_optimal_profile(-1234.5, 1.0, 30.0, gain=0.7)
    q = time_optimal_profile(1234.5, 1.0, 30.0, gain=0.7)
    assert_allclose(p.u, -q.u)
    assert_allclose(p.final_position, -1234.5, rtol=1e-12)


def test_zero_distance() -> None:
    p = time_optimal_profile(0.0, 1.0, 1.0)
    assert p.samples == 0
    assert p.final_position == 0.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"a_max": -1.0}, "a_max must be finite and > 0"),
        ({"v_max": 0.0}, "v_max must be finite and > 0"),
        ({"method": "fast"}, "method must be 'optimal' or 'zhou2005'"),
        ({"method": "zhou2005", "decel_max": 0.5}, "decel_max=0.5 differs"),
        ({"method": "zhou2005", "v_max": 0.5}, "m1 = 0"),
    ],
)
def test_errors(kwargs: dict, match: str) -> None:
    args = {"distance": 100.0, "a_max": 1.0, "v_max": 10.0, **kwargs}
    with pytest.raises(ParameterError, match=match):
        time_optimal_profile(**args)


# seeded table of seek lengths (0.5 .. 1e5) over random limits and gains, checked by LP
_RNG = np.random.default_rng(7)
_DISTS = [0.5, 1e5, *(10 ** _RNG.uniform(math.log10(0.5), 5, size=12)).tolist()]
# v_max at least dist/2500 tracks/sample keeps every LP below ~3000 samples
_CASES = [
    (
        float(dist),
        float(_RNG.uniform(0.3, 2.0)),
        float(_RNG.uniform(0.3, 2.0)) if i % 2 else None,
        float(max(10 ** _RNG.uniform(0, 2.5), dist / 2500)),
        float(_RNG.uniform(0.5, 3.0)),
    )
    for i, dist in enumerate(_DISTS)
]


@pytest.mark.parametrize(("dist", "a", "dec", "vmax", "k"), _CASES)
def test_optimal_is_lp_minimum(
    dist: float, a: float, dec: float | None, vmax: float, k: float
) -> None:
    p = time_optimal_profile(dist, a, vmax, gain=k, decel_max=dec)
    d = a if dec is None else dec
    assert_allclose(p.final_position, dist, rtol=1e-9)
    assert abs(p.final_velocity) <= 1e-9 * max(1.0, vmax)
    assert np.max(p.u) <= a * (1 + 1e-12)
    assert np.min(p.u) >= -d * (1 + 1e-12)
    assert p.peak_v <= vmax * (1 + 1e-9)
    n = p.samples
    assert _lp_feasible(n, dist, a, d, vmax, k, 1.0, k)
    # one sample fewer is infeasible (unless within LP tolerance of the boundary)
    margin = dist - max_distance(n - 1, a, vmax, gain=k, decel_max=dec)
    assert margin > 0
    if margin > 1e-6 * dist:
        assert not _lp_feasible(n - 1, dist, a, d, vmax, k, 1.0, k)


@settings(max_examples=25, deadline=None)
@given(
    dist=st.floats(0.5, 1e5),
    a=st.floats(0.1, 5.0),
    vmax=st.floats(1.0, 500.0),
    k=st.floats(0.2, 5.0),
    method=st.sampled_from(["optimal", "zhou2005"]),
)
def test_landing_property(dist: float, a: float, vmax: float, k: float, method: str) -> None:
    if method == "zhou2005" and vmax / (k * a) < 1:
        return
    p = time_optimal_profile(dist, a, vmax, gain=k, method=method)  # type: ignore[arg-type]
    assert_allclose(p.final_position, dist, rtol=1e-9)
    assert abs(p.final_velocity) <= 1e-9 * vmax
    assert p.peak_u <= a * (1 + 1e-12)
    assert p.peak_v <= vmax * (1 + 1e-9)
    q = time_optimal_profile(dist, a, vmax, gain=k)
    assert q.samples <= p.samples
    # optimal: the envelope of N-1 samples cannot reach
    assert max_distance(q.samples - 1, a, vmax, gain=k) < dist


def test_shaped_profiles_keep_limits_and_land() -> None:
    p = time_optimal_profile(2e4, 1.0, 100.0, gain=1.3, dt=1.0, method="zhou2005")
    # dt = 1 sample: mode frequencies in cycles/sample
    f1 = 6.12e3 * 2e-5 / (2 * math.pi)
    sp1 = shape_profile(p, rect(f1, 0.7, dt=1.0), zvd(0.03, 0.02, dt=1.0))
    assert sp1.limits_ok
    assert sp1.peak_u <= 1.0 + 1e-12
    assert sp1.peak_v <= 100.0 + 1e-9
    assert_allclose(sp1.final_position, 2e4, rtol=1e-12)
    assert abs(sp1.final_velocity) < 1e-9
    assert sp1.samples == p.samples + sum(f - 1 for f in sp1.diagnostics["filter_samples"])


def test_negative_shaper_reports_peak() -> None:
    p = time_optimal_profile(200.0, 1.0, 100.0, gain=1.0)
    neg = negative(0.05, 0.0, dt=1.0)
    sp_ = shape_profile(p, neg)
    assert not sp_.limits_ok
    assert sp_.status == "limits exceeded"
    assert sp_.peak_u > 1.0
    assert_allclose(sp_.peak_u, np.max(np.abs(np.convolve(p.u, neg.taps))), rtol=1e-12)
    assert_allclose(sp_.final_position, 200.0, rtol=1e-12)


def test_shape_profile_errors() -> None:
    p = time_optimal_profile(200.0, 1.0, 100.0)
    with pytest.raises(ParameterError, match="at least one filter"):
        shape_profile(p)
    with pytest.raises(ParameterError, match="design the filter at the profile's sample period"):
        shape_profile(p, zvd(0.05, 0.0, dt=0.5))


# ------------------------------------------------------------------ shaped: property grid
from servoshape.budget import budget  # noqa: E402
from servoshape.errors import BudgetError  # noqa: E402
from servoshape.shapers import ei, ei_hump, mzv, oatf, zv, zvdd  # noqa: E402


def test_mzv_shaped_seek_keeps_current_limit_issue10() -> None:
    dt = 2.7269480563217678e-05
    p = time_optimal_profile(2e4, 1.0, 100.0, gain=1.3 / dt**2, dt=dt, velocity_gain=1.3,
                             method="zhou2005")  # fmt: skip
    sp_ = shape_profile(p, mzv(1623.0, 0.08, dt=dt))
    assert sp_.limits_ok
    assert sp_.peak_u <= 1.0
    e2 = ei_hump(60.0, 0.05, 0.05, humps=2, dt=4.1125e-06)
    q = time_optimal_profile(2e4, 1.0, 100.0, gain=1.3 / 4.1125e-06**2, dt=4.1125e-06,
                             velocity_gain=1.3)  # fmt: skip
    assert shape_profile(q, e2).peak_u <= 1.0


_SHAPERS = {
    "zv": lambda f, z, dt: zv(f, z, dt=dt),
    "zvdd": lambda f, z, dt: zvdd(f, z, dt=dt),
    "mzv": lambda f, z, dt: mzv(f, z, dt=dt),
    "ei": lambda f, z, dt: ei(f, min(z, 0.4), 0.05, dt=dt),
    "ei2": lambda f, z, dt: ei_hump(f, min(z, 0.3), 0.05, humps=2, dt=dt),
    "ei3": lambda f, z, dt: ei_hump(f, min(z, 0.2), 0.05, humps=3, dt=dt),
    "oatf": lambda f, z, dt: oatf(f, z, dt=dt),
    "rect": lambda f, z, dt: rect(f, z, dt=dt),
}


@settings(max_examples=60, deadline=None)
@given(
    kind=st.sampled_from(sorted(_SHAPERS)),
    dist=st.floats(0.5, 3e4),
    vmax=st.floats(5.0, 150.0),
    spp=st.floats(5.0, 300.0),
    z=st.floats(0.0, 0.9),
    method=st.sampled_from(["optimal", "zhou2005"]),
)
def test_shaped_profile_properties(
    kind: str, dist: float, vmax: float, spp: float, z: float, method: str
) -> None:
    # samples units (dt = 1): the mode at 1/spp cycles per sample
    k, a = 1.3, 1.0
    if method == "zhou2005" and vmax / (k * a) < 1:
        return
    p = time_optimal_profile(dist, a, vmax, gain=k, method=method)  # type: ignore[arg-type]
    fl = _SHAPERS[kind](1.0 / spp, z, 1.0)
    s = shape_profile(p, fl)
    assert fl.taps.min() >= 0.0
    assert s.limits_ok
    assert s.peak_u <= a  # exactly: the shaped samples stay in the base command's hull
    assert s.peak_v <= vmax * (1 + 1e-14)
    assert_allclose(s.final_position, dist, rtol=1e-11)
    assert abs(s.final_velocity) <= 1e-11 * vmax


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"distance": 1e300}, "distance"),
        ({"a_max": 1e-300}, "a_max"),
        ({"v_max": 1e-300, "method": "optimal"}, "distance"),
        ({"gain": 1e-300}, "distance"),
        ({"dt": 1e-300}, "distance"),
    ],
)
def test_profile_size_checked_before_allocating(kwargs: dict, name: str) -> None:
    args = {"distance": 2e4, "a_max": 1.0, "v_max": 100.0, "gain": 1.3, **kwargs}
    with pytest.raises(BudgetError, match=rf"^{name}: the \w+ profile would be"):
        time_optimal_profile(**args)


def test_profile_budget_is_configurable() -> None:
    with budget(samples=200), pytest.raises(BudgetError, match="over the budget of 200"):
        time_optimal_profile(2e4, 1.0, 100.0, gain=1.3)
    p = time_optimal_profile(2e4, 1.0, 100.0, gain=1.3)
    with budget(samples=300), pytest.raises(BudgetError, match="filters: the shaped profile"):
        shape_profile(p, zvd(0.005, 0.0, dt=1.0))
    with pytest.raises(BudgetError, match="samples: max_distance"):
        max_distance(10**12, 1.0, 100.0)
