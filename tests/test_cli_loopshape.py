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
    assert names == ["one_minus_zmq_magnitude.png", "q_magnitude.png", "sensitivity_magnitude.png"]


def test_loopshape_config_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    cfg = tmp_path / "ls.toml"
    cfg.write_text("band = [3000.0]\nalpha = 0.993\ndelay = 2\n")
    rc, data, _ = _run(capsys, ["loopshape", "--config", str(cfg), "--json"])
    assert rc == 0
    q = design_q([3000.0], 0.993, 2, 26400.0)
    assert_allclose(data["q_num"], q.q_num, rtol=1e-12)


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
    ],
)
def test_loopshape_errors(capsys: pytest.CaptureFixture[str], args: list[str], match: str) -> None:
    rc, _data, err = _run(capsys, ["loopshape", *args, "--json"])
    assert rc == 2
    assert match in err
    assert err.count("\n") == 1
