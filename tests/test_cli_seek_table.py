"""Tests of ``servoshape seek-table``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from servoshape.cli import main
from servoshape.cli._seek import _loops_from_plant
from servoshape.cli._seek_table import parse_lengths
from servoshape.errors import ParameterError
from servoshape.lti import DiscreteModel
from servoshape.seek import ClosedLoop, seek_table

# boettcher2012 with a short horizon: five lengths in about 0.1 s
PLANT = [
    "--plant",
    "boettcher2012",
    "--lengths",
    "1:5",
    "--settle-band",
    "0.5",
    "--control-horizon",
    "40",
    "--horizon",
    "120",
]


def _json(args: list[str], capsys: pytest.CaptureFixture[str], rc: int = 0) -> dict[str, object]:
    assert main(["seek-table", *args, "--json"]) == rc
    out: dict[str, object] = json.loads(capsys.readouterr().out)
    return out


def test_plant_matches_api(capsys: pytest.CaptureFixture[str]) -> None:
    out = _json(PLANT, capsys)
    loops, limits, _ = _loops_from_plant("boettcher2012", 0, False)
    api = seek_table(
        loops[0],
        np.arange(1.0, 6.0),
        0.5,
        horizon=120,
        control_horizon=40,
        energy=False,
        u_max=limits["u_max"],
    )
    assert out["k_star"] == api.k_star.tolist()
    assert out["lengths"] == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert out["minimal"] == api.minimal.tolist()
    assert out["feasible"] == 5
    assert out["certified"] == int(api.minimal.sum())
    assert (out["control_horizon"], out["horizon"]) == (40, 120)
    assert out["out"] is None
    assert {"solve_ms", "lp_count"} <= set(out)


def test_model_matches_api(
    tmp_path: Path, loop_model_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = loop_model_file
    args = ["--model", str(path), "--lengths", "2,5,10", "--settle-band", "0.2", "--u-max", "1"]
    out = _json([*args, "--horizon", "80", "--control-horizon", "25"], capsys)
    loop = ClosedLoop.from_model(DiscreteModel.from_dict(json.loads(path.read_text())))
    api = seek_table(
        loop, [2.0, 5.0, 10.0], 0.2, horizon=80, control_horizon=25, energy=False, u_max=1.0
    )
    assert out["k_star"] == api.k_star.tolist()
    assert out["feasible"] == 3


def test_human_output(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["seek-table", *PLANT]) == 0
    text = capsys.readouterr().out
    assert "seek table" in text
    assert "5/5 feasible" in text


def test_out_npz(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    dest = tmp_path / "table.npz"
    out = _json([*PLANT, "--out", str(dest)], capsys)
    assert out["out"] == str(dest)
    with np.load(dest) as z:
        assert z["k_star"].tolist() == out["k_star"]
        assert z["r"].shape == (5, 40)
        assert z["length"].tolist() == out["lengths"]
        assert z["minimal"].tolist() == [1] * 5
        assert float(z["meta_settle_band"]) == 0.5
        assert int(z["meta_control_horizon"]) == 40
        assert float(z["meta_u_max"]) == 3000.0
        assert float(z["meta_dt"]) == pytest.approx(1 / 21600)


def test_out_header_and_csv(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    h = tmp_path / "table.h"
    _json([*PLANT, "--out", str(h)], capsys)
    text = h.read_text()
    assert "static const float k_star[5]" in text
    assert "R_ROWS 5" in text
    assert "R_COLS 40" in text
    csv = tmp_path / "table.csv"
    out = _json([*PLANT, "--out", str(csv)], capsys)
    rows = [ln for ln in csv.read_text().splitlines() if not ln.startswith("#")]
    assert rows[0] == "length,k_star,minimal"
    assert [int(float(r.split(",")[1])) for r in rows[1:]] == out["k_star"]


def test_out_bad_extension(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["seek-table", *PLANT, "--out", str(tmp_path / "t.txt")]) == 2
    assert "--out" in capsys.readouterr().err


@pytest.mark.parametrize("spec", ["5:1", "a:b", "0:3:0", "1:2:3:4", "1,,2", "", "1:5,7"])
def test_bad_lengths(spec: str, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["seek-table", "--plant", "boettcher2012", "--settle-band", "0.5", "--lengths", spec]
    assert main(args) != 0
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert "--lengths" in err


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("1:5", [1, 2, 3, 4, 5]),
        ("3:3", [3]),
        ("0:1:0.25", [0, 0.25, 0.5, 0.75, 1]),
        ("10:35:10", [10, 20, 30]),
        ("1,2,5,10", [1, 2, 5, 10]),
        (" 7 ", [7]),
    ],
)
def test_parse_lengths(spec: str, expected: list[float]) -> None:
    assert parse_lengths(spec).tolist() == pytest.approx(expected)


def test_parse_lengths_too_many() -> None:
    with pytest.raises(ParameterError, match="at most"):
        parse_lengths("1:1e9")


@pytest.mark.parametrize(
    "args",
    [
        ["--lengths", "1:3", "--settle-band", "0.5"],
        ["--plant", "boettcher2012", "--model", "x.json", "--lengths", "1:3", "--settle-band", "1"],
    ],
)
def test_exactly_one_of_plant_model(args: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["seek-table", *args]) == 2
    assert "exactly one of --plant NAME or --model" in capsys.readouterr().err


def test_none_feasible(
    tmp_path: Path, loop_model_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = loop_model_file
    args = [
        "--model",
        str(path),
        "--lengths",
        "50,100",
        "--settle-band",
        "0.2",
        "--u-max",
        "0.01",
        "--horizon",
        "30",
        "--control-horizon",
        "10",
    ]
    # the same exit status with and without --json; the JSON still printed, with status
    out = _json([*args, "--out", str(tmp_path / "t.csv")], capsys, rc=2)
    assert out["feasible"] == 0
    assert out["status"] == "failed"
    assert out["k_star"] == [-1, -1]
    assert not (tmp_path / "t.csv").exists()  # no NaN-only table
    assert main(["seek-table", *args]) == 2
    assert "no length" in capsys.readouterr().err
