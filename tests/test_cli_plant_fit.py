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
    # the column and the line where the band passes Nyquist (5000 Hz at dt 1e-4)
    line = 2 + int(np.argmax(f > 5000.0))
    assert f"the measured band (column freq_hz) passes Nyquist at line {line}" in err
    assert not out.exists()


# ---------------------------------------------------------------- units and poor fits


def _transform(src: Path, dst: Path, header: str, row: Any) -> Path:
    """Rewrite the CSV of ``_write_csv``: a new header and each row through ``row``."""
    lines = src.read_text().splitlines()
    out = [lines[0], header]
    for line in lines[2:]:
        f, m, p = (float(x) for x in line.split(",")[:3])
        out.append(",".join(f"{v:.9g}" for v in row(f, m, p)))
    dst.write_text("\n".join(out) + "\n")
    return dst


def _polar_to_reim(f: float, m: float, p: float) -> tuple[float, float, float]:
    h = 10 ** (m / 20) * np.exp(1j * np.radians(p))
    return f, h.real, h.imag


def _swapped_reim(f: float, m: float, p: float) -> tuple[float, float, float]:
    a, re, im = _polar_to_reim(f, m, p)
    return a, im, re


# held-out style: several unit mix-ups of the same drive, each refused naming the column
_MIXUPS = [
    (  # radians under a degrees header
        "freq_hz,mag_db,phase_deg",
        lambda f, m, p: (f, m, np.radians(p)),
        [],
        r"column phase_deg \(lines 3-\d+\): every value lies within \+-pi.*phase_rad",
    ),
    (  # the frequency column in kHz
        "freq_hz,mag_db,phase_deg",
        lambda f, m, p: (f / 1000, m, p),
        [],
        r"line \d+, column freq_hz: the highest frequency 9 Hz .* kHz .*x 1000: 9000 Hz",
    ),
    (  # the frequency column in rad/s
        "freq_hz,mag_db,phase_deg",
        lambda f, m, p: (2 * np.pi * f, m, p),
        [],
        r"line \d+, column freq_hz: the frequencies pass the Nyquist frequency .*rad/s",
    ),
    (  # --dt in ms
        "freq_hz,mag_db,phase_deg",
        lambda f, m, p: (f, m, p),
        ["--dt", "0.05"],
        r"column freq_hz: the frequencies pass the Nyquist frequency 10 Hz .*dt is not in s",
    ),
    (  # a linear magnitude under mag_db
        "freq_hz,mag_db,phase_deg",
        lambda f, m, p: (f, 10 ** (m / 20), p),
        [],
        r"line 3, column mag_db: .* dB is not a decibel value.*column named mag",
    ),
    (  # the phase with the wrong sign (the conjugate response)
        "freq_hz,mag_db,phase_deg",
        lambda f, m, p: (f, m, -p),
        [],
        r"poor fit: relative RMS error .* the noise .*--accept-poor-fit",
    ),
    (  # degrees under a radians header
        "freq_hz,mag_db,phase_rad",
        lambda f, m, p: (f, m, p),
        [],
        r"column phase_rad \(lines 3-\d+\): the values span .* degrees, not radians",
    ),
    (  # re and im swapped
        "freq_hz,re,im",
        lambda f, m, p: _swapped_reim(f, m, p),
        [],
        r"poor fit: ",
    ),
]


@pytest.mark.parametrize(("header", "row", "extra", "match"), _MIXUPS)
def test_unit_mixups_are_refused_naming_the_users_file_and_column(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    header: str,
    row: Any,
    extra: list[str],
    match: str,
) -> None:
    import re

    src = _write_csv(tmp_path / "measured.csv")
    csv = _transform(src, tmp_path / "mixed.csv", header, row)
    out = tmp_path / "d.toml"
    argv = ["plant", "fit", str(csv), "--dt", str(DT), "--out", str(out), *extra]
    err = _run_err(capsys, argv)
    assert re.search(match, err), err
    assert err.startswith(f"error: {csv}")
    # no temporary file is named, only the user's
    assert all(p.startswith(str(tmp_path)) for p in re.findall(r"/tmp\S*", err)), err
    assert not out.exists()


def test_the_same_data_with_the_right_units_fits(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = _write_csv(tmp_path / "measured.csv")
    for header, row in (
        ("freq_hz,mag_db,phase_rad", lambda f, m, p: (f, m, np.radians(p))),
        ("freq_hz,mag,phase_deg", lambda f, m, p: (f, 10 ** (m / 20), p)),
        ("freq_hz,re,im", _polar_to_reim),
    ):
        csv = _transform(src, tmp_path / "ok.csv", header, row)
        out = tmp_path / "ok.toml"
        data = _run_json(
            capsys, ["plant", "fit", str(csv), "--dt", str(DT), "--out", str(out), "--json"]
        )
        nom = data["variants"][0]
        assert_allclose([m["freq"] for m in nom["modes"]], [t[0] for t in TRUE], rtol=0.01)
        assert data["warnings"] == []
        assert nom["poor_fit"] is None


def test_accept_poor_fit_writes_with_a_warning(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = _write_csv(tmp_path / "measured.csv")
    csv = _transform(
        src, tmp_path / "conj.csv", "freq_hz,mag_db,phase_deg", lambda f, m, p: (f, m, -p)
    )
    out = tmp_path / "d.toml"
    argv = ["plant", "fit", str(csv), "--dt", str(DT), "--out", str(out), "--json"]
    rc = main([*argv, "--accept-poor-fit"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    data = json.loads(cap.out)
    assert len(data["warnings"]) == 1
    assert "poor fit" in data["warnings"][0]
    assert data["warnings"][0].startswith(str(csv))
    assert "warning: " in cap.err
    text = out.read_text()
    assert "# WARNING (accepted with --accept-poor-fit): " in text
    load_plant_file(out)


def test_fit_writes_the_uncertainty_and_the_line_spread(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv = _write_csv(tmp_path / "frf.csv", variants=True)
    out = tmp_path / "drive.toml"
    data = _run_json(
        capsys, ["plant", "fit", str(csv), "--dt", str(DT), "--out", str(out), "--json"]
    )
    nom = data["variants"][0]
    u = nom["uncertainty"]
    assert u["reliable"] is True
    assert len(u["modes"]) == 3
    # the Jacobian sigma of a 1 %-noise fit: a small fraction of a Hz, well above 0
    assert all(0 < m["freq"] < 2.0 for m in u["modes"][1:])
    spread = data["spread"]
    assert spread["n_drives"] == 2
    f = [v["modes"][0]["freq"] for v in data["variants"]]
    assert_allclose(spread["modes"][1]["std"]["freq"], np.std(f, ddof=1), rtol=1e-9)
    plant = load_plant_file(out)
    assert plant.uncertainty is not None
    sc = plant.uncertainty.modes[1].freq
    assert sc is not None
    assert_allclose(sc.width, np.hypot(u["modes"][1]["freq"], np.std(f, ddof=1)), rtol=1e-9)
    assert len(plant.draw(10, seed=1)) == 10


def test_a_plant_file_that_fails_to_load_is_named_as_the_target(tmp_path: Path) -> None:
    from servoshape.errors import ConfigError
    from servoshape.plants.files import write_modal_plant_file

    target = tmp_path / "mine.toml"
    bad = 'name = "x"\ndt = 5e-5\ndelay = 1.0\n[[modes]]\nfreq = 0.0\nzeta = 0.0\nresidue = 1.0\n'
    with pytest.raises(ConfigError, match=r"delay: must be < 100\*dt") as info:
        write_modal_plant_file(target, bad)
    assert str(info.value).startswith(f"{target}: ")
    assert not target.exists()


def test_several_files_are_several_drives_of_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    both = _write_csv(tmp_path / "both.csv", variants=True).read_text().splitlines()
    for label in ("nominal", "hot"):
        rows = [",".join(r.split(",")[:3]) for r in both[2:] if r.endswith("," + label)]
        (tmp_path / f"{label}.csv").write_text("freq_hz,mag_db,phase_deg\n" + "\n".join(rows))
    out = tmp_path / "line.toml"
    files = [str(tmp_path / "nominal.csv"), str(tmp_path / "hot.csv")]
    argv = ["plant", "fit", *files, "--dt", str(DT), "--out", str(out), "--json"]
    data = _run_json(capsys, argv)
    assert [v["label"] for v in data["variants"]] == ["nominal", "hot"]
    ref = _run_json(
        capsys,
        ["plant", "fit", str(tmp_path / "both.csv"), "--dt", str(DT), "--out", str(out), "--json"],
    )
    assert_allclose(
        data["spread"]["modes"][1]["std"]["freq"], ref["spread"]["modes"][1]["std"]["freq"]
    )
    err = _run_err(capsys, ["plant", "fit", files[0], files[0], "--dt", str(DT), "--out", str(out)])
    assert "drive 'nominal' is also in" in err


def test_the_plant_file_keeps_the_drives_labels(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The first drive is the nominal variant under its own name, in the fit and the file."""
    from servoshape.plants.files import load_plant_file

    both = _write_csv(tmp_path / "both.csv", variants=True).read_text().splitlines()
    for label, stem in (("nominal", "drive_a"), ("hot", "drive_b")):
        rows = [",".join(r.split(",")[:3]) for r in both[2:] if r.endswith("," + label)]
        (tmp_path / f"{stem}.csv").write_text("freq_hz,mag_db,phase_deg\n" + "\n".join(rows))
    out = tmp_path / "line.toml"
    files = [str(tmp_path / "drive_a.csv"), str(tmp_path / "drive_b.csv")]
    data = _run_json(capsys, ["plant", "fit", *files, "--dt", str(DT), "--out", str(out), "--json"])
    labels = tuple(v["label"] for v in data["variants"])
    assert labels == ("drive_a", "drive_b")
    assert load_plant_file(out).variant_labels == labels
