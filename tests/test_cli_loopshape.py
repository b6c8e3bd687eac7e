"""Tests of the ``servoshape loopshape`` command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.cli import main
from servoshape.loopshape import design_q


def _run(capsys: pytest.CaptureFixture[str], args: list[str]) -> tuple[int, dict, str]:
    rc = main(args)
    cap = capsys.readouterr()
    data = json.loads(cap.out) if rc == 0 and "--json" in args else {}
    return rc, data, cap.err


def test_loopshape_json_matches_library(capsys: pytest.CaptureFixture[str]) -> None:
    rc, data, _ = _run(
        capsys,
        [
            "loopshape",
            "--band",
            "880",
            "--band",
            "1600",
            "--alpha",
            "0.945",
            "--delay",
            "3",
            "--fs",
            "26400",
            "--gain",
            "0.8",
            "--b0",
            "1+z^-1",
            "--json",
        ],
    )
    assert rc == 0
    q = design_q([880.0, 1600.0], 0.945, 3, 26400.0, gain=0.8, b0="1+z^-1")
    assert_allclose(data["q_num"], q.q_num, rtol=1e-12)
    assert_allclose(data["q_den"], q.q_den, rtol=1e-12)
    assert_allclose(data["k_poly"], q.k_poly, rtol=1e-12)
    assert_allclose(data["attenuation_db_at_bands"], 20 * np.log10(0.2), atol=1e-9)
    assert data["stable"] is None
    assert data["robust_all_variants"] is None
    assert data["max_amplification_db"] > 0.0


def test_loopshape_plant_and_plots(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rc, data, _ = _run(
        capsys,
        [
            "loopshape",
            "--plant",
            "nss-v1",
            "--band",
            "880",
            "--band",
            "1600",
            "--alpha",
            "0.945",
            "--delay",
            "3",
            "--gain",
            "0.8",
            "--bandpass",
            "0.945",
            "--plot",
            str(tmp_path),
            "--json",
        ],
    )
    assert rc == 0
    assert data["stable"] is True
    assert data["robust_all_variants"] is True
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    assert names == ["q_design.png", "sensitivity_magnitude.png"]
    an = data["analysis"]
    assert len(an["cases"]) == 31  # nominal + 10 variants x 3 loop gains
    nominal = an["cases"][0]
    assert nominal["label"] == "nominal"
    # the baseline crosses over at 1.19 kHz with about 38 deg (plants/nss_loop.py)
    assert_allclose(nominal["before"]["crossover_hz"], 1190.0, rtol=1e-6)
    assert 36.0 < nominal["before"]["phase_margin_deg"] < 40.0
    for key in ("gain_margin_db", "phase_margin_deg", "delay_margin_samples"):
        assert nominal["after"][key] is not None
    assert nominal["after"]["peak_s_db"] >= nominal["before"]["peak_s_db"]
    assert an["worst_after"]["peak_s_db"] == max(c["after"]["peak_s_db"] for c in an["cases"])


def test_loopshape_config_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    cfg = tmp_path / "ls.toml"
    cfg.write_text("band = [3000.0]\nalpha = 0.993\ndelay = 2\n")
    rc, data, _ = _run(capsys, ["loopshape", "--config", str(cfg), "--json"])
    assert rc == 0
    q = design_q([3000.0], 0.993, 2, 26400.0)
    assert_allclose(data["q_num"], q.q_num, rtol=1e-12)


def test_loopshape_many_bands_notch(capsys: pytest.CaptureFixture[str]) -> None:
    # the 10-band design gave +11.4, +12.8, +19.2 ... dB at the bands
    bands = [str(500 + 200 * i) for i in range(10)]
    args = ["loopshape", "--fs", "26400", "--delay", "3", "--json"]
    for b in bands:
        args += ["--band", b]
    rc, data, _ = _run(capsys, args)
    assert rc == 0
    att = data["attenuation_db_at_bands"]
    assert all(a is None or a < -200.0 for a in att)
    assert data["verification"]["band_error"] <= 1e-6
    assert len(data["sections"]) == 10


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--band", "0"], "0 < f < fs/2"),
        (["--band", "1000", "--b0", "1+x"], "cannot read"),
        (["--band", "1000", "--alpha", "1.2"], "alpha must lie"),
        ([], "at least one band"),
        (["--band", "880", "--delay", "2", "--plant", "nss-v1"], "delay m=2 is too small"),
        (["--band", "880", "--delay", "3", "--plant", "zhou2005"], "baseline loop for"),
        (["--band", "880", "--delay", "3", "--plant", "nss-v1", "--fs", "20000"], "pass --fs"),
        (["--band", "1000", "--band", "1000.0001", "--delay", "2"], "far inside the notch width"),
        (["--band", "2000", "--b0", "notch:2000:1", "--delay", "2"], "a fixed zero of B0"),
    ],
)
def test_loopshape_errors(capsys: pytest.CaptureFixture[str], args: list[str], match: str) -> None:
    rc, _data, err = _run(capsys, ["loopshape", *args, "--json"])
    assert rc == 2
    assert match in err
    assert err.count("\n") == 1
