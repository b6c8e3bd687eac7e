"""Tests of ``servoshape plants`` and ``servoshape plant show|export``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.cli import main
from servoshape.lti import DiscreteModel
from servoshape.plants import get_plant, list_plants
from servoshape.plants.files import EXAMPLE_PLANT, load_plant_file

PLANTS = list_plants()
LIST_KEYS = {"name", "description", "dt", "variants", "input_dt", "source", "units"}
LIST_KEYS |= {"has_controller"}


def _run_json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> Any:
    rc = main(argv)
    out = capsys.readouterr().out
    assert rc == 0, out
    return json.loads(out)


def _run_err(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1  # one line, no traceback
    return err


def test_plants_json(capsys: pytest.CaptureFixture[str]) -> None:
    data = _run_json(capsys, ["plants", "--json"])
    assert [d["name"] for d in data] == PLANTS
    assert {"atsumi2022", "diskdemo", "zhou2005"} <= set(PLANTS)
    for d in data:
        assert LIST_KEYS <= set(d)
        p = get_plant(d["name"])
        assert d["dt"] == p.dt
        assert d["input_dt"] == p.input_dt
        assert d["variants"] == p.n_variants
        assert d["has_controller"] is (p.controller is not None)
        assert isinstance(d["units"], dict)


def test_plants_human(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plants"]) == 0
    out = capsys.readouterr().out
    assert "built-in plants" in out
    assert "diskdemo" in out


@pytest.mark.parametrize("name", PLANTS)
def test_show_json_every_plant(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, name: str
) -> None:
    data = _run_json(capsys, ["plant", "show", name, "--json", "--out", str(tmp_path)])
    p = get_plant(name)
    assert LIST_KEYS | {"variant", "variant_label", "modes", "poles", "figure"} <= set(data)
    assert data["name"] == name
    assert len(data["modes"]) == len(p.nominal.modes)
    for m, want in zip(data["modes"], p.nominal.modes):
        assert m == {
            "freq": want.freq,
            "zeta": want.zeta,
            "residue": want.residue,
            "residue_s": want.residue_s,
        }
    png = tmp_path / f"{name}_bode.png"
    assert Path(data["figure"]) == png
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_show_human_and_variant(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["plant", "show", "diskdemo", "--variant", "3", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "freq [Hz]" in out
    assert "corner 3: f2 x1.1" in " ".join(out.split())
    argv = ["plant", "show", "diskdemo", "--json", "--variant", "3", "--out", str(tmp_path)]
    data = _run_json(capsys, argv)
    assert data["variant"] == 3
    assert_allclose(data["modes"][1]["freq"], 2200 * 1.1, rtol=1e-12)


def test_show_plant_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    data = _run_json(
        capsys, ["plant", "show", str(EXAMPLE_PLANT), "--json", "--out", str(tmp_path)]
    )
    assert data["name"] == "example-vcm"
    assert data["variants"] == 3
    assert len(data["modes"]) == 4
    assert (tmp_path / "example-vcm_bode.png").is_file()


def _model(data: dict[str, Any]) -> DiscreteModel:
    assert set(data) == {"A", "B", "C", "D", "dt"}
    return DiscreteModel.from_dict(data)


@pytest.mark.parametrize("name", PLANTS)
def test_export_round_trip_every_plant(capsys: pytest.CaptureFixture[str], name: str) -> None:
    p = get_plant(name)
    last = p.n_variants - 1
    G = _model(_run_json(capsys, ["plant", "export", name, "--variant", str(last), "--json"]))
    assert G.dt == p.input_dt
    ref = p.discrete(last)
    f = np.geomspace(10.0, 0.45 / p.input_dt, 40)
    assert_allclose(G.freqresp(f), ref.freqresp(f), rtol=1e-9)
    # the JSON model equals the continuous model at low frequency (ZOH, delay included)
    c = p.variant(last).freqresp(f[:3])
    assert_allclose(G.freqresp(f[:3]), c, rtol=0.02)


@pytest.mark.parametrize("dt", ["1e-4", "3.3e-5"])
def test_export_other_dt(capsys: pytest.CaptureFixture[str], dt: str) -> None:
    G = _model(_run_json(capsys, ["plant", "export", "diskdemo", "--dt", dt, "--json"]))
    ref = get_plant("diskdemo").discrete(0, float(dt))
    assert G.dt == float(dt)
    f = np.array([10.0, 300.0, 3000.0])
    assert_allclose(G.freqresp(f), ref.freqresp(f), rtol=1e-10)


def test_export_human(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plant", "export", "zhou2005"]) == 0
    assert "states" in capsys.readouterr().out


def test_export_file_and_reload(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    # a delay-free plant's export is itself a valid state-space plant file
    data = _run_json(capsys, ["plant", "export", "zhou2005", "--variant", "1", "--json"])
    path = tmp_path / "zhou_export.json"
    path.write_text(json.dumps(data))
    p = load_plant_file(path)
    f = np.array([10.0, 1000.0, 10000.0])
    assert_allclose(
        p.discrete().freqresp(f), get_plant("zhou2005").discrete(1).freqresp(f), rtol=1e-7
    )
    G = _model(_run_json(capsys, ["plant", "export", str(path), "--json"]))
    assert_allclose(G.freqresp(f), p.discrete().freqresp(f), rtol=1e-12)


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["plant", "export", "diskdemo", "--dt", "0", "--json"], "--dt must be finite and > 0"),
        (["plant", "export", "diskdemo", "--dt", "-1e-4", "--json"], "got -0.0001"),
        (["plant", "export", "diskdemo", "--dt", "nan", "--json"], "got nan"),
        (["plant", "export", "diskdemo", "--dt", "inf", "--json"], "got inf"),
        (["plant", "export", "diskdemo", "--variant", "17", "--json"], "variant must be in 0..16"),
        (["plant", "export", "diskdemo", "--variant", "-1", "--json"], "variant must be in"),
        (["plant", "show", "atsumi2022", "--variant", "9"], "variant must be in 0..8"),
        (["plant", "show", "no-such-plant"], "unknown plant 'no-such-plant'"),
        (["plant", "export", "missing.toml", "--json"], "plant file 'missing.toml' does not"),
    ],
)
def test_cli_errors(capsys: pytest.CaptureFixture[str], argv: list[str], match: str) -> None:
    err = _run_err(capsys, argv)
    assert err.startswith("error: ")
    assert match in err


def test_bad_plant_file_is_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("dt = 1e-4\n[[modes]]\nfreq = 10.0\nzeta = -0.1\nresidue = 1.0\n")
    err = _run_err(capsys, ["plant", "show", str(path), "--out", str(tmp_path)])
    assert "bad.toml: modes[0].zeta: must be >= 0, got -0.1" in err


def test_config_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    cfg = tmp_path / "cfg.toml"
    cfg.write_text("variant = 2\ndt = 1e-4\n")
    G = _model(_run_json(capsys, ["plant", "export", "diskdemo", "--config", str(cfg), "--json"]))
    ref = get_plant("diskdemo").discrete(2, 1e-4)
    assert_allclose(G.freqresp([100.0, 2000.0]), ref.freqresp([100.0, 2000.0]), rtol=1e-10)
    # the command line wins over the file
    G = _model(
        _run_json(
            capsys, ["plant", "export", "diskdemo", "--config", str(cfg), "--dt", "7e-5", "--json"]
        )
    )
    assert G.dt == 7e-5
    cfg.write_text("variantt = 2\n")
    err = _run_err(capsys, ["plant", "export", "diskdemo", "--config", str(cfg)])
    assert "variantt" in err
