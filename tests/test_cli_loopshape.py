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
        (["--band", "880", "--delay", "3", "--plant", "zhou2005"], "has no feedback controller"),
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


_WARN = ["loopshape", "--plant", "nss-v1", "--band", "2300", "--alpha", "0.95", "--gain", "0.2"]
_WARN += ["--delay", "3", "--json"]


@pytest.fixture(scope="module")
def warned() -> tuple[int, dict, str]:
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(_WARN)
    return rc, json.loads(out.getvalue()), err.getvalue()


def test_loopshape_warns_below_the_default_margins(warned: tuple[int, dict, str]) -> None:
    rc, data, err = warned
    assert rc == 0  # a stable loop with poor margins is a result, with warnings
    a = data["analysis"]
    stable = [c["after"] for c in a["cases"] if c["after"]["stable"]]
    gm = min(c["gain_margin_db"] for c in stable)
    peak = max(c["peak_s_db"] for c in stable)
    assert data["thresholds"] == {
        "min_gain_margin_db": 6.0,
        "min_phase_margin_deg": 30.0,
        "max_sensitivity_peak_db": 6.0,
    }
    by_option = {w.split("(")[1].split(")")[0]: w for w in data["warnings"]}
    assert f"gain margin {gm:.2f} dB < 6 dB" in by_option["--min-gain-margin"]
    assert f"peak |S| {peak:.2f} dB > 6 dB" in by_option["--max-sensitivity-peak"]
    pm = min(c["phase_margin_deg"] for c in stable)
    assert ("--min-phase-margin" in by_option) == (pm < 30.0)
    lines = err.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("warning: ")
    assert all(w in lines[0] for w in data["warnings"])


@pytest.mark.parametrize(
    ("extra", "expect"),
    [
        (["--min-gain-margin", "-100", "--max-sensitivity-peak", "100"], set()),
        (
            [
                "--min-gain-margin",
                "-100",
                "--max-sensitivity-peak",
                "100",
                "--min-phase-margin",
                "89",
            ],
            {"--min-phase-margin"},
        ),
    ],
)
def test_loopshape_margin_thresholds_are_options(
    capsys: pytest.CaptureFixture[str], extra: list[str], expect: set[str]
) -> None:
    rc, data, err = _run(capsys, [*_WARN, *extra])
    assert rc == 0
    assert {w.split("(")[1].split(")")[0] for w in data["warnings"]} == expect
    assert (err.strip() != "") == bool(expect)


def test_loopshape_fs_is_the_plant_rate(capsys: pytest.CaptureFixture[str]) -> None:
    from servoshape.loops.nss import baseline_loop

    fs = baseline_loop("nss-v1").fs
    args = ["loopshape", "--plant", "nss-v1", "--band", "880", "--alpha", "0.9", "--delay", "3"]
    rc, data, _ = _run(capsys, [*args, "--json", "--min-gain-margin", "-100"])
    assert rc == 0
    assert_allclose(data["fs"], fs, rtol=1e-12)
    rc, _, err = _run(capsys, [*args, "--fs", str(fs * 1.5)])
    assert rc == 2
    assert "--fs" in err
    assert f"{fs:g}" in err
    assert "omit --fs" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "opt", ["--min-gain-margin", "--min-phase-margin", "--max-sensitivity-peak"]
)
def test_loopshape_thresholds_must_be_finite(capsys: pytest.CaptureFixture[str], opt: str) -> None:
    rc, _, err = _run(capsys, ["loopshape", "--band", "880", "--delay", "3", opt, "nan"])
    assert rc == 2
    assert err.startswith(f"error: {opt} must be a finite number")
