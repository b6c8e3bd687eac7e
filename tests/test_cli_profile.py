"""Tests for ``servoshape profile`` and ``servoshape shaper``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.cli import main
from servoshape.shapers import parse_shaper_spec

PAPER = ["profile", "--distance", "2e4", "--a-max", "1", "--v-max", "100", "--gain", "1.3"]


def _json(args: list[str], capsys: pytest.CaptureFixture[str]) -> dict:
    rc = main([*args, "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    return json.loads(out)


@pytest.mark.parametrize(
    ("method", "samples", "m1", "n1"), [("zhou2005", 279, 76, 127), ("optimal", 277, None, None)]
)
def test_profile_paper_case(
    method: str, samples: int, m1: int | None, n1: int | None, capsys: pytest.CaptureFixture[str]
) -> None:
    d = _json([*PAPER, "--method", method], capsys)
    assert set(d) >= {
        "samples",
        "u",
        "m1",
        "n1",
        "alpha",
        "final_position",
        "final_velocity",
        "peak_u",
        "peak_v",
    }
    assert d["samples"] == samples == len(d["u"])
    assert d["m1"] == m1
    assert d["n1"] == n1
    assert (d["alpha"] is None) == (method == "optimal")
    assert_allclose(d["final_position"], 2e4, rtol=1e-12)
    assert abs(d["final_velocity"]) < 1e-9
    assert d["peak_u"] <= 1 + 1e-12
    assert d["peak_v"] <= 100 + 1e-9


def test_profile_shaped_with_dt(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "cmd.h"
    d = _json(
        [
            *PAPER,
            "--method",
            "zhou2005",
            "--dt",
            "2e-5",
            "--shaper",
            "rect:974:0.7",
            "--shaper",
            "rect:1623:0.08",
            "--out",
            str(out),
        ],
        capsys,
    )
    assert d["base_samples"] == 279
    extra = sum(parse_shaper_spec(s, 2e-5).samples - 1 for s in ("rect:974:0.7", "rect:1623:0.08"))
    assert d["samples"] == 279 + extra
    assert d["limits_ok"] is True
    assert_allclose(d["final_position"], 2e4, rtol=1e-12)
    text = out.read_text()
    assert "static const float u[" in text
    assert "static const int16_t u_q[" in text


@pytest.mark.parametrize("ext", [".csv", ".npz", ".json"])
def test_profile_out(ext: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / f"p{ext}"
    d = _json([*PAPER, "--out", str(out)], capsys)
    assert out.exists()
    if ext == ".npz":
        with np.load(out) as z:
            assert_allclose(z["u"], d["u"])


def test_profile_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "p.toml"
    cfg.write_text(
        '[profile]\ndistance = 2e4\na-max = 1.0\nv-max = 100.0\ngain = 1.3\nmethod = "zhou2005"\n'
    )
    d = _json(["profile", "--config", str(cfg)], capsys)
    assert d["samples"] == 279


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ([*PAPER, "--shaper", "zv:1000:0.02"], "pass --dt DT"),
        ([*PAPER, "--method", "bang"], "--method must be 'optimal' or 'zhou2005'"),
        (["profile", "--distance", "10"], "profile needs --a-max, --v-max, --gain"),
        ([*PAPER, "--dt", "2e-5", "--shaper", "zz:1:0"], "unknown family 'zz'"),
        ([*PAPER, "--out", "x.txt"], "extension must be one of"),
        (["shaper", "zv:1000:0.02"], "pass --dt DT"),
    ],
)
def test_errors_one_line(args: list[str], match: str, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(args)
    _, err = capsys.readouterr()
    assert rc == 2
    assert match in err
    assert len(err.strip().splitlines()) == 1


def test_shaper_json_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    png = tmp_path / "v.png"
    d = _json(["shaper", "zvd:1000:0", "--dt", "1e-6", "--plot", str(png)], capsys)
    assert set(d) >= {
        "taps",
        "amplitudes",
        "times",
        "duration",
        "residual_at_design",
        "insensitivity_5pct",
    }
    assert_allclose(d["amplitudes"], [0.25, 0.5, 0.25])
    assert_allclose(d["duration"], 1e-3, rtol=1e-12)
    assert d["residual_at_design"][0] < 1e-12
    assert_allclose(d["insensitivity_5pct"]["width"], 0.289, atol=1e-3)
    assert png.read_bytes()[:4] == b"\x89PNG"
    # a filter without impulse form reports taps at k dt
    r = _json(["shaper", "rect:974:0.7", "--dt", "2e-5"], capsys)
    assert_allclose(r["times"], np.arange(len(r["taps"])) * 2e-5)
    assert_allclose(sum(r["taps"]), 1.0, atol=1e-13)


def test_human_output(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*PAPER, "--method", "zhou2005"]) == 0
    out, _ = capsys.readouterr()
    assert "279" in out
    assert main(["shaper", "ei:1000:0.05:0.05", "--dt", "2e-5"]) == 0
    out, _ = capsys.readouterr()
    assert "ei(1000Hz" in out


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["shaper", "zv:1e-300:0.1", "--dt", "2e-5"], "freq: zv taps"),
        (["shaper", "zv:1000:1e-300", "--dt", "1e-300"], "freq: zv taps"),
        (["shaper", "zv:nan:0.1", "--dt", "2e-5"], "freq must be finite"),
        (["shaper", "zv:inf:0.1", "--dt", "2e-5"], "freq must be finite"),
        (["shaper", "zv:-5:0.1", "--dt", "2e-5"], "freq must be finite and > 0"),
        (["shaper", "zv:1e300:0.1", "--dt", "2e-5"], "Nyquist"),
        (["shaper", "zv:1000:nan", "--dt", "2e-5"], "zeta must be finite"),
        (["shaper", "zv:1000:-0.1", "--dt", "2e-5"], "zeta must satisfy"),
        (["shaper", "neg:974:0.995", "--dt", "2e-5"], "zeta must satisfy 0 <= zeta <= 0.99"),
        (["shaper", "ei:1000:0.5:0.05", "--dt", "2e-5"], "zeta must satisfy 0 <= zeta <= 0.4"),
        (["shaper", "ei3:1000:0.2:0.3", "--dt", "2e-5"], "no damped ei3 design"),
        (["shaper", "ei:1000:0.1:nan", "--dt", "2e-5"], "v_tol must be finite"),
        (["shaper", "ei2:1000:0.1:1e-300", "--dt", "2e-5"], "v_tol"),
        (["shaper", "ei2:1000:0.1:0.7", "--dt", "2e-5"], "v_tol must be in"),
        (["shaper", "si:1000:0.1:0.05:inf", "--dt", "2e-5"], "width must be finite"),
        (["shaper", "si:1000:0.1:0.05:3", "--dt", "2e-5"], "width must be in"),
        (["shaper", "rect:1000:0.1:1e12", "--dt", "2e-5"], "freq: rect taps"),
        (["shaper", "rect:1000:0.1:nan", "--dt", "2e-5"], "ORDER"),
        (["shaper", "zv:1000:0.1", "--dt", "nan"], "dt must be finite"),
        (["shaper", "zv:1000:0.1", "--dt", "-1"], "dt must be finite and > 0"),
        (["shaper", "zv:1000:0.1", "--dt", "0"], "dt must be finite and > 0"),
        (["shaper", "zv:1000", "--dt", "2e-5"], "expected zv:FREQ:ZETA"),
        (["shaper", "zv:1000:0.1:", "--dt", "2e-5"], "expected zv:FREQ:ZETA"),
        (["shaper", "zv::0.1", "--dt", "2e-5"], "must be a number"),
        (["shaper", "zv:1000:0.1+", "--dt", "2e-5"], "unknown family ''"),
        ([*PAPER[:2], "1e300", *PAPER[3:]], "distance: the optimal profile would be"),
        (["profile", "--distance", "2e4", "--a-max", "1e-300", "--v-max", "100", "--gain", "1.3"],
         "a_max: the optimal profile would be"),
        ([*PAPER, "--gain", "1e-300"], "the optimal profile would be"),
        ([*PAPER, "--dt", "1e-300", "--shaper", "zv:1000:0.1"], "--dt 1e-300 s"),
        ([*PAPER, "--dt", "1e-100", "--shaper", "zv:1000:0.1"], "freq: zv taps"),
        ([*PAPER, "--a-max", "nan"], "a_max must be finite"),
        ([*PAPER, "--distance", "inf"], "distance must be finite"),
    ],
)  # fmt: skip
def test_bad_inputs_one_line(
    args: list[str], match: str, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = main(args)
    _, err = capsys.readouterr()
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert match in lines[0]
    assert "Traceback" not in err


@pytest.mark.parametrize("zeta", ["0.7", "0.9", "0.99"])
def test_negative_shaper_high_damping(zeta: str, capsys: pytest.CaptureFixture[str]) -> None:
    d = _json(["shaper", f"neg:974:{zeta}", "--dt", "2e-5"], capsys)
    assert d["residual_at_design"][0] < 1e-10
    assert_allclose(sum(d["taps"]), 1.0, atol=1e-13)


def test_shaped_mzv_limits_ok(capsys: pytest.CaptureFixture[str]) -> None:
    d = _json(
        [*PAPER, "--method", "zhou2005", "--dt", "2.7269480563217678e-05", "--shaper",
         "mzv:1623:0.08"],
        capsys,
    )  # fmt: skip
    assert d["limits_ok"] is True
    assert d["peak_u"] <= 1.0


def test_profile_plant_settle_is_null_when_a_variant_never_settles() -> None:
    """Issue 18: never is None (JSON null), not max(record length, n)."""
    import numpy as np

    from servoshape.cli._profile import _simulate_on, _verify_int16
    from servoshape.plants import resolve_plant
    from servoshape.plants.files import EXAMPLE_DRIVE

    drive = resolve_plant(EXAMPLE_DRIVE)
    rows = _simulate_on(drive, np.zeros(10), 5.0)["variants"]  # never leaves 0
    assert [(r["settle_samples"], r["settle_ms"]) for r in rows] == [(None, None)] * len(rows)
    # float and int16 both never settle: reported, not judged late
    chk = _verify_int16(drive, np.zeros(10), 5.0)
    assert chk["ok"]
    assert {r["settle_int16"] for r in chk["variants"]} == {None}
