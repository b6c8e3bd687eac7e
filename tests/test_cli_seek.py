"""Tests of ``servoshape seek``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from servoshape.cli import main
from servoshape.lti import DiscreteModel
from servoshape.seek import ClosedLoop, seek


def test_model_min_time_json(
    tmp_path: Path, loop_model_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = loop_model_file
    rc = main(
        [
            "seek",
            "--model",
            str(path),
            "--target",
            "10",
            "--settle-band",
            "0.2",
            "--u-max",
            "1",
            "--min-time",
            "--horizon",
            "80",
            "--control-horizon",
            "25",
            "--json",
            "--out",
            str(tmp_path / "out"),
        ]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert {
        "feasible",
        "k_star",
        "r",
        "y",
        "u",
        "settle_samples",
        "energy",
        "solve_ms",
        "solver",
    } <= set(out)
    assert out["feasible"] is True
    assert out["settle_samples"] <= out["k_star"]
    # the same seek through the API (from_model differencing adds x_M)
    loop = ClosedLoop.from_model(DiscreteModel.from_dict(json.loads(path.read_text())))
    api = seek(loop, 10.0, 0.2, u_max=1.0, horizon=80, control_horizon=25)
    assert out["k_star"] == api.k_star
    assert (tmp_path / "out" / "seek.json").is_file()
    assert (tmp_path / "out" / "seek.csv").read_text().startswith("k,r,y,u")


def test_infeasible_exits_2_with_and_without_json(
    tmp_path: Path, loop_model_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = loop_model_file
    args = [
        "seek",
        "--model",
        str(path),
        "--target",
        "10",
        "--settle-band",
        "0.2",
        "--u-max",
        "1",
        "--k-star",
        "3",
        "--horizon",
        "60",
        "--control-horizon",
        "20",
    ]
    assert main([*args, "--json", "--out", str(tmp_path / "o")]) == 2
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["feasible"] is False
    assert "block" in out["diagnosis"]
    assert captured.err.startswith("error: seek infeasible")
    assert not (tmp_path / "o").exists()  # no header-only seek.csv
    assert main(args) == 2
    assert "error:" in capsys.readouterr().err


def test_plant_open_loop_robust(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(
        [
            "seek",
            "--plant",
            "zhou2005",
            "--target",
            "20",
            "--settle-band",
            "0.5",
            "--min-time",
            "--control-horizon",
            "60",
            "--horizon",
            "160",
            "--robust",
            "--json",
        ]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["feasible"] is True
    assert out["worst_settle_samples"] <= out["k_star"]
    assert max(abs(v) for v in out["u"]) <= 1.0 + 1e-6  # zhou2005 u_max = 1 A by default


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--target", "1", "--settle-band", "0.1", "--min-time"], "exactly one of"),
        (["--plant", "zhou2005", "--target", "1", "--settle-band", "0.1"], "--min-time"),
        (
            ["--model", "nope.json", "--target", "1", "--settle-band", "0.1", "--min-time"],
            "does not exist",
        ),
    ],
)
def test_bad_input(args: list[str], match: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["seek", *args]) == 2
    assert match in capsys.readouterr().err


def test_config_file(
    tmp_path: Path, loop_model_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = loop_model_file
    cfg = tmp_path / "seek.toml"
    cfg.write_text("u_max = 1.0\nhorizon = 80\ncontrol_horizon = 25\n")
    rc = main(
        [
            "seek",
            "--model",
            str(path),
            "--target",
            "10",
            "--settle-band",
            "0.2",
            "--min-time",
            "--config",
            str(cfg),
            "--json",
        ]
    )
    assert rc == 0
    assert json.loads(capsys.readouterr().out)["feasible"] is True
