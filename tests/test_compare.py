"""Tests of servoshape.studies.compare: every method on one plant against the LP bound.

The study's run(), the options and the row rules are in test_compare_run.py (a file of
its own, so that it runs beside this module's long fixture on another xdist worker).
"""

from __future__ import annotations

import json

import pytest
from numpy.testing import assert_allclose

from servoshape.studies.compare import CompareResult, compare


@pytest.fixture(scope="module")
def zhou() -> CompareResult:
    return compare("zhou2005", 2e4)


@pytest.fixture(scope="module")
def quick_results(zhou: CompareResult) -> dict[str, CompareResult]:
    return {
        "zhou2005": zhou,
        "nss-v2-seek": compare("nss-v2-seek", 10.0, quick=True),
        "boettcher2012": compare("boettcher2012", 10.0, quick=True),
    }


def test_json_keys(
    quick_results: dict[str, CompareResult], compare_row_keys: frozenset[str]
) -> None:
    for res in quick_results.values():
        d = res.to_dict()
        assert set(d) == {"bound_settle_ms", "rows"}
        assert all(set(r) == compare_row_keys for r in d["rows"])
        json.dumps(d)  # plain JSON types
        assert_allclose(d["bound_settle_ms"], res.bound_settle_samples * res.dt * 1e3, rtol=1e-12)


@pytest.mark.parametrize("name", ["zhou2005", "nss-v2-seek", "boettcher2012"])
def test_no_row_beats_the_bound(quick_results: dict[str, CompareResult], name: str) -> None:
    res = quick_results[name]
    methods = {r.method for r in res.rows}
    assert {"optimal", "zhou2005", "optimal+zvd", "zhou2005+rect", "lp/qp min-time"} <= methods
    assert ("step" in methods) == (name == "boettcher2012")
    for r in res.rows:
        assert r.limits_ok, r.method
        if r.settle_samples is not None:
            # one sample of tolerance for rounding
            assert r.settle_samples >= res.bound_settle_samples - 1, r.method
            assert_allclose(r.ratio_to_bound, r.settle_ms / res.bound_settle_ms, rtol=1e-12)
        assert r.peak_input <= res.u_max * (1 + 1e-6)
    # the minimum-time design meets the bound (open loop: it is the bound's design)
    assert_allclose(
        res.row("lp/qp min-time").ratio_to_bound, 1.0, atol=1.5 / res.bound_settle_samples
    )


@pytest.mark.parametrize("name", ["zhou2005", "nss-v2-seek", "boettcher2012"])
def test_robust_worst_not_worse_than_nominal_worst(
    quick_results: dict[str, CompareResult], name: str
) -> None:
    res = quick_results[name]
    rob = res.row("robust lp/qp").worst_settle_ms_over_variants
    nom = res.row("lp/qp min-time").worst_settle_ms_over_variants
    assert rob is not None
    assert nom is not None
    assert rob <= nom
    assert rob >= res.bound_settle_ms - res.dt * 1e3


def test_zhou2005_targets(zhou: CompareResult) -> None:
    # 2e4 tracks, 1 A, 100 tracks/sample, +-0.1 track, five variants
    assert zhou.n_variants == 5
    assert_allclose(zhou.bound_settle_samples, 302, atol=2)
    assert_allclose(zhou.bound_settle_ms, 6.04, atol=0.04)
    rob = zhou.row("robust lp/qp").worst_settle_ms_over_variants
    assert rob is not None
    assert_allclose(rob, 6.54, atol=0.06)
    assert rob <= 1.10 * zhou.bound_settle_ms
    shaped = zhou.row("zhou2005+rect")
    # the head is in the band after about 7.0 ms; the shaped command ends at 7.6 ms
    assert_allclose(shaped.position_settle_samples * zhou.dt * 1e3, 7.0, atol=0.15)
    assert_allclose(shaped.command_samples, 380, atol=2)
    assert_allclose(shaped.settle_ms, 7.6, atol=0.05)
    assert rob < 0.95 * shaped.position_settle_samples * zhou.dt * 1e3
    nominal_worst = zhou.row("lp/qp min-time").worst_settle_ms_over_variants
    assert nominal_worst is not None
    assert nominal_worst > 1.5 * rob
    # the unshaped profiles ring: residual vibration far above the band
    assert zhou.row("zhou2005").residual_pp > 10 * zhou.settle_band
    assert zhou.diagnostics["bound_free_command_samples"] <= zhou.bound_settle_samples
