"""Tests of the boettcher2012 reproduction study (quick mode)."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal

from servoshape._io import to_jsonable
from servoshape.plants.boettcher2012 import U_MAX, boettcher_closed_loop
from servoshape.studies import get_study


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("boettcher2012")
    summary = get_study("boettcher2012")(out, quick=True)
    return out, summary


def _read(path: Path) -> dict[str, list[str]]:
    with path.open() as fh:
        rows = list(csv.reader(fh))
    return {h: [r[i] for r in rows[1:]] for i, h in enumerate(rows[0])}


def test_headline_figures_and_identification(study: tuple[Path, dict[str, Any]]) -> None:
    _, s = study
    assert abs(s["kmin_10_track"] - 10) <= 1
    assert abs(s["kmin_100_track_loose"] - 24) <= 1
    assert abs(s["kmin_10_track_full_plant"] - 10) <= 1
    assert abs(s["kmin_100_track_loose_full_plant"] - 24) <= 1
    assert s["identified_order"] == 12
    assert s["identified_stable"]
    assert s["identified_fit_pct"]["y_G"] > 97.0
    assert s["identified_fit_pct"]["y_C"] > 95.0
    assert s["identified_fr_err_below_1khz"] < 0.01
    json.dumps(to_jsonable(s))  # the summary is JSON-serialisable


def test_every_case_feasible_and_verified(study: tuple[Path, dict[str, Any]]) -> None:
    _, s = study
    cases = [c for group in s["studies"].values() for c in group]
    assert len(cases) == 3 + 3 + 3 + 2
    for c in cases:
        assert c["feasible"], c["label"]
        # designed on the identified model: in the band there exactly ...
        assert c["settle_model"] is not None
        assert c["settle_model"] <= c["k_star"]
        assert c["u_peak_model"] <= U_MAX * (1 + 1e-6)
        # ... and close on the full plant (model error only)
        assert c["band_violation_plant"] < 0.5 * c["eps"]
        assert c["u_peak_plant"] < 1.01 * U_MAX
    sweep = s["studies"]["kstar_sweep_10_track"]
    assert [c["k_star"] for c in sweep] == sorted([c["k_star"] for c in sweep], reverse=True)
    assert sweep[-1]["k_star"] == s["kmin_10_track"]
    # faster seeks need more command (Fig. 8): peak command grows as k* shrinks
    peaks = [c["u_peak_model"] for c in sweep]
    assert peaks == sorted(peaks)
    slow, fast = s["studies"]["track_100"][1], s["studies"]["track_100"][0]
    assert slow["k_star"] == 80
    assert slow["u_peak_model"] < 0.5 * fast["u_peak_model"]
    # loose band allows a shorter seek than the tight one (Fig. 12)
    assert s["kmin_10_track_loose"] < s["kmin_10_track"]
    # the plain step (baseline) is far slower than the shaped seek
    assert s["baseline"]["settle_tight"] > 5 * s["kmin_10_track"]


def test_step_sizes_scale(study: tuple[Path, dict[str, Any]]) -> None:
    """Fig. 10: every step size settles inside the band at the same k*."""
    out, _ = study
    data = _read(out / "study2_step_sizes.csv")
    labels = np.array(data["case"])
    y = np.array(data["y_G_model"], dtype=float)
    one = y[labels == "1 tracks"]
    ten = y[labels == "10 tracks"]
    assert one.size == ten.size > 0
    assert np.max(np.abs(one - 1.0)[10:]) <= 0.1 + 1e-6
    assert np.max(np.abs(ten - 10.0)[10:]) <= 0.1 + 1e-6


def test_files_and_independent_resimulation(study: tuple[Path, dict[str, Any]]) -> None:
    out, s = study
    for f in s["figures"]:
        assert (out / f["file"]).stat().st_size > 5000, f["file"]
    assert {
        "fig06_step_identification.png",
        "fig07_bode.png",
        "fig08_kstar_sweep.png",
        "fig13_100_track.png",
    } <= {f["file"] for f in s["figures"]}
    claims = {c["paper"] for c in s["claims"]}
    assert {"10 samples", "24 samples"} <= claims
    # re-simulate one full-plant curve with scipy from the stored reference
    data = _read(out / "study4_100_track.csv")
    labels = np.array(data["case"])
    sel = labels == "k*=80"
    r = np.array(data["r1"], dtype=float)[sel]
    T = boettcher_closed_loop(0)
    _, yout, _ = signal.dlsim((T.A, T.B, T.C, T.D, T.dt), r)
    assert_allclose(np.array(data["y_G_plant"], dtype=float)[sel], yout[:, 0], atol=1e-6)
    assert_allclose(np.array(data["u_G_plant"], dtype=float)[sel], yout[:, 1], atol=1e-4)
    step = _read(out / "identification_step.csv")
    noise = np.array(step["y_G_data"], float) - np.array(step["y_G_clean"], float)
    assert np.std(noise) == pytest.approx(0.01, rel=0.1)
