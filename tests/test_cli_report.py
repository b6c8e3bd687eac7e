"""``servoshape report --plant FILE --out DIR`` (the drive study)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from servoshape.cli import main
from servoshape.plants.files import EXAMPLE_DRIVE


@pytest.mark.slow
def test_report_on_a_plant_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], write_plant_frf: Any
) -> None:
    out = tmp_path / "rep"
    frf = write_plant_frf(tmp_path / "frf.csv", str(EXAMPLE_DRIVE))
    argv = ["report", "--plant", str(EXAMPLE_DRIVE), "--out", str(out), "--quick", "--json"]
    rc = main(
        [
            *argv,
            "--frf",
            str(frf),
            "--table-lengths",
            "2",
            "--band",
            "300",
            "--robust",
            "--distance",
            "0.5",
        ]
    )
    data = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert (out / "report.html").is_file()
    top = json.loads((out / "summary.json").read_text())
    assert top["plant"] == "example-drive"
    assert top["units"]["output"] == "um"
    study = json.loads((out / "example-drive" / "summary.json").read_text())
    assert study["loop"]["all_stable"]
    methods = {r["method"] for r in study["rows"]}
    assert {"lp/qp min-time", "optimal+zv", "robust lp/qp"} <= methods
    # no method beats the minimum-time bound
    assert all(r["ratio_to_bound"] >= 1.0 - 1e-9 for r in study["rows"])
    assert data["bound_settle_ms"] == study["bound_settle_ms"]
    assert data["headline"] == study["headline"]
    assert study["fit"]["worst"]["rms_db"] < 1e-9  # the FRF is the plant's own response
    assert len(study["seek_table"]["rows"]) == 2
    # --robust: every row designed for the 3 variants with a margin, and it holds on each
    t = data["headline"]["seek_table"]
    assert (t["design"], t["rows"], t["rows_holding_on_every_variant"]) == ("robust", 2, 2)
    assert study["seek_table"]["designed_for_models"] == 3
    assert study["loopshape"]["bands_hz"] == [300.0]
    assert all("scope" in c for c in data["claims"])
    page = (out / "report.html").read_text()
    assert "example-drive" in page
    assert "um" in page


def test_report_needs_plant_and_out(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["report", "--plant", str(EXAMPLE_DRIVE)]) == 2
    assert "--out" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--tighten", "1.5"], "--tighten must be a fraction in [0, 1)"),
        (["--uncertainty"], "declares no [uncertainty] set"),
        (["--drawn-drives", "-3"], "--drawn-drives must be an integer in 0..100000"),
        (["--seed", "-1"], "--seed must be an integer"),
    ],
)
def test_report_robust_options_checked(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], match: str
) -> None:
    """Bad --robust/--uncertainty options: one line, exit 2, nothing written, before any solve."""
    out = tmp_path / "rep"
    assert main(["report", "--plant", str(EXAMPLE_DRIVE), "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert match in err
    assert "\n" not in err
    assert not out.exists()
