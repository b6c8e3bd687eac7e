"""Tests of servoshape.studies.compare: every method on one plant against the LP bound."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.errors import ParameterError
from servoshape.studies.compare import CompareResult, compare, run

KEYS = {
    "method",
    "settle_ms",
    "ratio_to_bound",
    "residual_pp",
    "peak_input",
    "energy",
    "worst_settle_ms_over_variants",
}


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


def test_json_keys(quick_results: dict[str, CompareResult]) -> None:
    for res in quick_results.values():
        d = res.to_dict()
        assert set(d) == {"bound_settle_ms", "rows"}
        assert all(set(r) == KEYS for r in d["rows"])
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


def test_no_variants_nominal_only() -> None:
    res = compare("nss-v2-seek", 10.0, variants=False, quick=True, settle_band=0.2)
    assert res.n_variants == 1
    assert all(r.worst_settle_ms_over_variants is None for r in res.rows)
    assert "robust lp/qp" not in {r.method for r in res.rows}
    assert res.settle_band == 0.2


def test_errors() -> None:
    with pytest.raises(ParameterError, match="no seek set-up for compare"):
        compare("nss-v1", 10.0)
    with pytest.raises(ParameterError, match="distance must be > 0"):
        compare("zhou2005", -5.0)
    with pytest.raises(ParameterError, match="settle_band"):
        compare("zhou2005", 10.0, settle_band=0.0)


def test_run_quick(tmp_path: Path, quick_results: dict[str, CompareResult]) -> None:
    summary = run(tmp_path, quick=True)
    assert set(summary["plants"]) == {"zhou2005", "nss-v2-seek", "boettcher2012"}
    for name, plant in summary["plants"].items():
        assert plant["bound_settle_ms"] > 0
        assert all(set(KEYS) <= set(r) for r in plant["rows"])
        stem = f"compare_{name.replace('-', '_')}"
        assert (tmp_path / f"{stem}.csv").read_text().startswith("bound_settle_ms")
        assert (tmp_path / f"{stem}.png").read_bytes()[:4] == b"\x89PNG"
    assert {f["file"] for f in summary["figures"]} == {
        f"compare_{n.replace('-', '_')}.png" for n in summary["plants"]
    }
    assert any("robust" in c["claim"] for c in summary["claims"])
    json.dumps(summary)
    # quick boettcher2012 agrees with the fixture (same settings)
    b = summary["plants"]["boettcher2012"]
    assert_allclose(b["bound_settle_ms"], quick_results["boettcher2012"].bound_settle_ms, rtol=0)
    assert not any(r["settle_ms"] is not None and math.isnan(r["settle_ms"]) for r in b["rows"])
    assert np.isfinite(b["bound_settle_ms"])


def test_a_variant_that_never_settles_is_none_and_inf_not_hidden() -> None:
    """Issue 18: "never" is None in the row's sample fields (was -1), inf in ms."""
    from servoshape.plants import get_plant
    from servoshape.studies.compare import _Bench, _measure, _Run

    plant = get_plant("zhou2005")
    bench = _Bench(plant, 1e-3, [], 1.0, None, 1.0, (), None)
    n = 50
    settled = np.concatenate([np.linspace(0.0, 10.0, 10), np.full(n - 10, 10.0)])
    drifting = settled + np.linspace(0.0, 1.0, n)  # leaves the band and stays out
    run = _Run([settled, drifting], np.zeros(5), 5, "closed loop")
    row = _measure(bench, "m", run, 10.0, 0.1)
    assert row.settle_samples == 9
    assert row.position_settle_samples == 9
    assert row.worst_settle_samples is None
    assert row.worst_settle_ms_over_variants == np.inf
    nominal_never = _measure(bench, "m", _Run([drifting, settled], np.zeros(5), 5, "closed loop"),
                             10.0, 0.1)  # fmt: skip
    assert nominal_never.settle_samples is None
    assert nominal_never.position_settle_samples is None
    assert nominal_never.settle_ms == np.inf
