"""The drive report (:mod:`servoshape.studies.drive`): what holds on the drive, with scope."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.errors import ParameterError
from servoshape.plants import resolve_plant
from servoshape.plants.files import EXAMPLE_DRIVE
from servoshape.studies.drive import (
    _fit_section,
    _loop_margins,
    _table_headline,
    _table_section,
    run_drive,
)


@pytest.mark.parametrize(
    ("scale", "rms_db", "rms_deg"),
    [
        (1.0, 0.0, 0.0),
        # the model is 1/scale times the measurement: -20 log10(1.1) dB everywhere
        (1.1, 20 * math.log10(1.1), 0.0),
        (np.exp(1j * np.radians(5.0)), 0.0, 5.0),
    ],
)
def test_fit_section_residuals_are_exact(
    tmp_path: Path, write_plant_frf: Any, scale: complex, rms_db: float, rms_deg: float
) -> None:
    p = resolve_plant(str(EXAMPLE_DRIVE))
    frf = write_plant_frf(tmp_path / "frf.csv", p, scale)
    fit, curves = _fit_section(p, [frf])
    assert [r["variant"] for r in fit["drives"]] == list(p.variant_labels)
    assert len(curves) == p.n_variants
    # repr() round trip of the CSV values: the residual is at rounding level
    assert_allclose(fit["worst"]["rms_db"], rms_db, atol=1e-9)
    assert_allclose(fit["worst"]["rms_deg"], rms_deg, atol=1e-9)
    assert_allclose(fit["worst"]["worst_db"], rms_db, atol=1e-9)


def test_fit_section_refuses_more_drives_than_variants(tmp_path: Path) -> None:
    p = resolve_plant(str(EXAMPLE_DRIVE))
    f = tmp_path / "frf.csv"
    h = p.variant(0).freqresp([10.0, 20.0])[:, 0, 0]
    rows = [f"{x},{y.real},{y.imag},drive{j}" for j in range(5) for x, y in zip([10, 20], h)]
    f.write_text("freq_hz,re,im,variant\n" + "\n".join(rows) + "\n")
    with pytest.raises(ParameterError, match="has 3 variant"):
        _fit_section(p, [f])


def test_loop_curves_match_margins() -> None:
    """The S curve's peak agrees with loop_margins' peak |S| on every case (grid-limited)."""
    p = resolve_plant(str(EXAMPLE_DRIVE))
    loop, curves = _loop_margins(p, n_freq=4000)
    assert len(curves) == len(loop["cases"]) == 9
    for row, c in zip(loop["cases"], curves, strict=True):
        peak = 20 * np.log10(np.max(np.abs(c["s"])))
        # a 4000-point log grid resolves a peak of this damping to ~0.05 dB
        assert_allclose(peak, row["peak_s_db"], atol=0.1)
        assert_allclose(np.abs(c["s"] + c["t"]), 1.0, rtol=1e-9)  # S + T = 1 without Q


def test_table_rows_are_measured_on_every_variant() -> None:
    p = resolve_plant(str(EXAMPLE_DRIVE))
    eps = float(p.seek_defaults.settle_band)
    tab = _table_section(p, eps, 1000 * eps, 3)
    assert tab["status"] == "ok"
    assert len(tab["rows"]) == 3
    for row in tab["rows"]:
        per = row["settle_samples"]
        assert set(per) == set(tab["variants"])
        # the nominal loop is the one the row was designed on
        assert per[tab["variants"][0]] <= row["k_star"] + 1
        vals = [v for v in per.values() if v is not None]
        worst = None if len(vals) < len(per) else max(vals)
        assert row["worst_settle_samples"] == worst
        assert row["holds_on_every_variant"] == (worst is not None and worst <= row["k_star"] + 1)


@pytest.mark.slow
def test_run_drive_headline_is_the_worst_case(tmp_path: Path, write_plant_frf: Any) -> None:
    p = resolve_plant(str(EXAMPLE_DRIVE))
    frf = write_plant_frf(tmp_path / "frf.csv", p)
    s = run_drive(p, tmp_path / "out", frf=[frf], quick=True)
    rows = {r["method"]: r for r in s["rows"]}
    h = s["headline"]
    best = rows[h["method"]]
    worst = best["worst_settle_ms_over_variants"]
    assert_allclose(h["worst_settle_ms"], worst, rtol=1e-12)
    # no method is faster in its worst case than the headline
    for r in rows.values():
        w = r["worst_settle_ms_over_variants"]
        assert w is None or not math.isfinite(w) or w >= worst - 1e-12
    assert all("scope" in c for c in s["claims"])
    files = {f["file"] for f in s["figures"]}
    assert {"compare.png", "fit.png", "loop.png", "seek_table.png"} <= files
    for name in files:
        assert (tmp_path / "out" / name).stat().st_size > 1000
    assert s["loopshape"]["status"] in ("ok", "unstable")
    on_disk = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert on_disk["headline"] == json.loads(json.dumps(h))


def test_table_rows_on_drawn_drives() -> None:
    """An uncertainty set too narrow to matter reproduces the nominal rows on every drive."""
    import dataclasses

    from servoshape.plants.uncertainty import Scatter, UncertaintySet

    p = resolve_plant(str(EXAMPLE_DRIVE))
    eps = float(p.seek_defaults.settle_band)
    line = dataclasses.replace(
        p, uncertainty=UncertaintySet(gain=Scatter("normal", 1e-12, relative=True))
    )
    tab = _table_section(line, eps, 1000 * eps, 2, drives=12, seed=4)
    assert tab["drawn"]["drives"] == 12
    for row in tab["rows"]:
        nominal = row["settle_samples"][tab["variants"][0]]
        # every drawn drive is the nominal drive to 1e-12: the row holds exactly as designed
        assert row["drawn_by_k_star_plus_1"] == float(nominal <= row["k_star"] + 1)
    no_set = _table_section(p, eps, 1000 * eps, 1, drives=5)
    assert no_set["drawn"]["drives"] == 0
    assert "[uncertainty]" in no_set["drawn"]["reason"]


def test_robust_and_line_table_rows_hold_on_every_variant(line_file: Any) -> None:
    """design="robust" / "uncertainty": rows for every variant in 0.8 eps, settled by k* in eps.

    Without scenario drives the line design's first round is the robust
    design, verified on fresh drawn drives; its yield is the mean of its rows'.
    """
    p = resolve_plant(str(line_file(0.01)))
    eps = float(p.seek_defaults.settle_band)
    nom = _table_section(p, eps, 20 * eps, 2)
    rob = _table_section(p, eps, 20 * eps, 2, design="robust", tighten=0.2)
    assert (rob["status"], rob["design"], rob["designed_for_models"]) == ("ok", "robust", 3)
    assert_allclose(rob["design_band"], 0.8 * eps, rtol=1e-12)
    for r_nom, r_rob in zip(nom["rows"], rob["rows"], strict=True):
        # more models and a narrower band can only delay the settle sample
        assert r_rob["k_star"] >= r_nom["k_star"]
        assert r_rob["worst_settle_samples"] <= r_rob["k_star"]
        assert r_rob["holds_on_every_variant"]
    line = _table_section(p, eps, 20 * eps, 2, drives=20, seed=5, design="uncertainty", scenarios=0)
    # the line design starts from the robust one; a round below the yield adds the fresh
    # drives that missed as scenarios, which can only delay a row
    sd = line["drawn"]["scenario_design"]
    if sd["rounds"] == 1:
        assert line["k_star"] == rob["k_star"]
    assert all(a >= b for a, b in zip(line["k_star"], rob["k_star"], strict=True))
    d = line["drawn"]
    assert (d["drives"], d["seed"] is not None) == (20, True)
    assert d["scenario_design"]["history"][0]["scenarios"] == 0
    per_row = [r["drawn_by_k_star_plus_1"] for r in line["rows"]]
    assert_allclose(d["fraction"], np.mean(per_row), rtol=1e-12)


def test_a_line_design_no_row_can_meet_is_reported_not_raised(
    line_file: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    """line_table refusing (a row no reference settles) gives an infeasible section + reason."""
    import servoshape.drive_yield as dy
    from servoshape.errors import ParameterError

    def refuse(*_a: Any, **_k: Any) -> Any:
        raise ParameterError("scenario table: row 1 does not settle the scenario drives")

    monkeypatch.setattr(dy, "line_table", refuse)
    p = resolve_plant(str(line_file(0.01)))
    eps = float(p.seek_defaults.settle_band)
    tab = _table_section(p, eps, 20 * eps, 2, drives=5, design="uncertainty")
    assert (tab["status"], tab["design"]) == ("infeasible", "uncertainty")
    assert "does not settle the scenario drives" in tab["reason"]
    assert [r["k_star"] for r in tab["rows"]] == [None, None]
    head = _table_headline(tab, "the line")
    assert (head["rows_holding_on_every_variant"], head["drawn_yield"]) == (0, None)
