"""One seek, one answer: the same question through every front end (issue 10, item 1)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.cli import main
from servoshape.metrics import settle_index
from servoshape.seek import SeekResult, plant_seek_setup
from servoshape.studies.compare import compare

# boettcher2012, 5 tracks, band 0.05: the CLI and a sweep once disagreed (k* 7 vs 20)
PLANT, TARGET, BAND = "boettcher2012", 5.0, 0.05


@pytest.fixture(scope="module")
def api() -> SeekResult:
    return plant_seek_setup(PLANT, settle_band=BAND).run(TARGET)


def test_api_answer_is_verified_and_minimal(api: SeekResult) -> None:
    res = api
    assert res.feasible
    assert res.k_star_minimal
    # the seek's band and the metric agree sample for sample
    k = settle_index(res.y, TARGET, BAND)
    assert k is not None
    assert k <= res.k_star
    assert res.settle_samples == k


def test_cli_seek_gives_the_api_answer(api: SeekResult, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["seek", "--plant", PLANT, "--target", str(TARGET), "--settle-band", str(BAND)]
    assert main([*argv, "--min-time", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["k_star"] == api.k_star
    assert_allclose(np.asarray(out["r"]), api.r, rtol=1e-9, atol=1e-9)
    assert out["setup"]["options"]["control_horizon"] == 100
    assert out["setup"]["sources"]["settle_band"] == "argument"


def test_compare_gives_the_api_answer(api: SeekResult) -> None:
    res = compare(PLANT, TARGET, settle_band=BAND, variants=False, quick=True)
    assert res.diagnostics["seek_k_star"] == api.k_star
    assert_allclose(
        np.asarray(res.diagnostics["seek_reference"]),
        api.r,
        rtol=1e-9,
        atol=1e-9,
    )


def test_robust_honours_the_variant(tmp_path: Path) -> None:
    a = plant_seek_setup(PLANT, variant=3, robust=True)
    assert a.variants[0] == 3
    assert sorted(a.variants) == list(range(18))


def test_sweep_seek_task_gives_the_api_answer(api: SeekResult) -> None:
    from servoshape.sweep import run_task

    r = run_task("seek", {"plant": PLANT, "distance": TARGET, "settle_band": BAND})
    assert r["k_star_used"] == api.k_star
    assert r["control_horizon_used"] == api.control_horizon
    # the energy is a function of the reference: equal to rounding
    assert_allclose(r["energy"], api.energy, rtol=1e-9)
    assert r["settle_samples"] == api.settle_samples
