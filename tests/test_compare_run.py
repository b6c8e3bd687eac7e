"""Tests of servoshape.studies.compare: the study's run(), the options and the row rules.

The comparison on the full zhou2005 seek (the module fixture of test_compare.py, the
longest set-up of the suite) is in test_compare.py; these tests need none of it, and
in a file of their own they run on another pytest-xdist worker (``--dist loadfile``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.errors import ParameterError
from servoshape.studies.compare import compare, run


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


def test_run_quick(tmp_path: Path, compare_row_keys: frozenset[str]) -> None:
    summary = run(tmp_path, quick=True)
    assert set(summary["plants"]) == {"zhou2005", "nss-v2-seek", "boettcher2012"}
    for name, plant in summary["plants"].items():
        assert plant["bound_settle_ms"] > 0
        assert all(compare_row_keys <= set(r) for r in plant["rows"])
        stem = f"compare_{name.replace('-', '_')}"
        assert (tmp_path / f"{stem}.csv").read_text().startswith("bound_settle_ms")
        assert (tmp_path / f"{stem}.png").read_bytes()[:4] == b"\x89PNG"
    assert {f["file"] for f in summary["figures"]} == {
        f"compare_{n.replace('-', '_')}.png" for n in summary["plants"]
    }
    assert any("robust" in c["claim"] for c in summary["claims"])
    json.dumps(summary)
    # quick boettcher2012 agrees with compare(..., quick=True) (same settings)
    b = summary["plants"]["boettcher2012"]
    quick_b = compare("boettcher2012", 10.0, quick=True)
    assert_allclose(b["bound_settle_ms"], quick_b.bound_settle_ms, rtol=0)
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
