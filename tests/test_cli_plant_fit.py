"""Tests of ``servoshape plant fit``: a measured FRF CSV to a plant file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.cli import main
from servoshape.lti import Mode, modal_sum
from servoshape.plants.files import load_plant_file

DT = 5e-5
TRUE = [(2200.0, 0.02, -0.6), (5200.0, 0.015, 0.8)]


def _write_csv(path: Path, *, variants: bool = False) -> Path:
    rng = np.random.default_rng(5)
    f = np.geomspace(30.0, 9000.0, 600)
    lines = [
        "# drive FRF from the analyser",
        "freq_hz,mag_db,phase_deg" + (",variant" if variants else ""),
    ]
    for label, scale in (("nominal", 1.0), ("hot", 0.97))[: 2 if variants else 1]:
        modes = [Mode(0.0, 0.0, 1.0)] + [Mode(fr * scale, z, r) for fr, z, r in TRUE]
        h = modal_sum(2e9, modes, delay=1.2 * DT).freqresp(f)[:, 0, 0]
        h = h * (
            1 + 0.01 * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)) / 2**0.5
        )
        for fi, hi in zip(f, h, strict=True):
            row = f"{fi:.6f},{20 * np.log10(abs(hi)):.6f},{np.degrees(np.angle(hi)):.6f}"
            lines.append(row + (f",{label}" if variants else ""))
    path.write_text("\n".join(lines) + "\n")
    return path


def _run_json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> Any:
    rc = main(argv)
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    return json.loads(cap.out)


def _run_err(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.count("\n") == 1  # one line, no traceback
    return err


def test_fit_writes_a_plant_file_show_accepts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv = _write_csv(tmp_path / "frf.csv", variants=True)
    out = tmp_path / "drive.toml"
    argv = ["plant", "fit", str(csv), "--dt", str(DT), "--out", str(out), "--json"]
    data = _run_json(capsys, [*argv, "--units-in", "A", "--units-out", "um"])
    assert data["out"] == str(out)
    assert [v["label"] for v in data["variants"]] == ["nominal", "hot"]
    nom = data["variants"][0]
    assert nom["n_modes"] == 2
    assert nom["rigid_body"] is not None
    assert_allclose([m["freq"] for m in nom["modes"]], [t[0] for t in TRUE], rtol=0.01)
    assert_allclose([m["zeta"] for m in nom["modes"]], [t[1] for t in TRUE], rtol=0.15)
    assert abs(nom["delay"] - 1.2 * DT) < 0.1 * DT
    assert nom["fit_error"]["mag_db_rms"] < 0.5
    assert set(nom["fit_error"]) >= {"mag_db_max", "mag_db_rms", "phase_deg_max", "phase_deg_rms"}
    p = load_plant_file(out)
    assert p.n_variants == 2
    assert p.units == {"input": "A", "output": "um"}
    shown = _run_json(capsys, ["plant", "show", str(out), "--out", str(tmp_path), "--json"])
    assert shown["variants"] == 2
    assert len(shown["modes"]) == 3  # rigid body + 2 resonances


def test_fixed_order_delay_and_rigid_body(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv = _write_csv(tmp_path / "frf.csv")
    out = tmp_path / "d.toml"
    data = _run_json(
        capsys,
        [
            "plant",
            "fit",
            str(csv),
            "--dt",
            str(DT),
            "--out",
            str(out),
            "--json",
            "--order",
            "2",
            "--delay",
            str(1.2 * DT),
            "--rigid-body",
            "yes",
        ],
    )
    assert data["variants"][0]["delay"] == pytest.approx(1.2 * DT)
    assert data["variants"][0]["n_modes"] == 2
    assert data["variants"][0]["residue_s_free"] is False


def test_human_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = _write_csv(tmp_path / "frf.csv")
    rc = main(["plant", "fit", str(csv), "--dt", str(DT), "--out", str(tmp_path / "d.toml")])
    assert rc == 0
    assert "dB RMS" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--order", "x"], "--order: must be 'auto' or an integer"),
        (["--delay", "-1"], "--delay: must be 'auto' or a delay in seconds"),
        (["--rigid-body", "maybe"], "--rigid-body: must be auto, yes or no"),
        (["--residue-s", "maybe"], "--residue-s: must be auto, yes or no"),
        (["--dt", "0"], "--dt must be finite and > 0"),
    ],
)
def test_bad_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], match: str
) -> None:
    csv = _write_csv(tmp_path / "frf.csv")
    out = tmp_path / "d.toml"
    argv = ["plant", "fit", str(csv), "--dt", str(DT), "--out", str(out), *extra]
    assert match in _run_err(capsys, argv)
    assert not out.exists()


def test_required_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = _write_csv(tmp_path / "frf.csv")
    assert "--dt: required" in _run_err(capsys, ["plant", "fit", str(csv), "--out", "x.toml"])
    assert "--out: required" in _run_err(capsys, ["plant", "fit", str(csv), "--dt", "5e-5"])
    err = _run_err(capsys, ["plant", "fit", str(csv), "--dt", "5e-5", "--out", "x.json"])
    assert "must end in .toml" in err


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("freq_hz,mag_db,phase_deg\n1,2,3\n2,nan,3\n", "line 3, column mag_db: must be finite"),
        ("freq_hz,re,im\n1,2,3\n1,2,3\n", "line 3, column freq_hz"),
        (b"\xfe\xff", "line 1: not valid UTF-8"),
        ("", "empty file"),
    ],
)
def test_bad_csv_exits_2_and_leaves_the_old_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str | bytes, match: str
) -> None:
    csv = tmp_path / "bad.csv"
    if isinstance(text, bytes):
        csv.write_bytes(text)
    else:
        csv.write_text(text)
    out = tmp_path / "d.toml"
    out.write_text("old")
    err = _run_err(capsys, ["plant", "fit", str(csv), "--dt", str(DT), "--out", str(out)])
    assert match in err
    assert "bad.csv" in err
    assert out.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv", "d.toml"]


def test_mode_above_nyquist_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = np.geomspace(100.0, 20000.0, 400)
    G = modal_sum(1e9, [Mode(0.0, 0.0, 1.0), Mode(2000.0, 0.02, 0.5), Mode(9000.0, 0.02, -0.5)])
    h = G.freqresp(f)[:, 0, 0]
    csv = tmp_path / "wide.csv"
    csv.write_text("freq_hz,re,im\n" + "".join(f"{a},{b.real},{b.imag}\n" for a, b in zip(f, h)))
    out = tmp_path / "d.toml"
    argv = [
        "plant",
        "fit",
        str(csv),
        "--dt",
        "1e-4",
        "--out",
        str(out),
        "--order",
        "2",
        "--delay",
        "0",
    ]
    err = _run_err(capsys, argv)
    assert "modes[2] at 9000 Hz" in err
    assert "Nyquist" in err
    assert not out.exists()
