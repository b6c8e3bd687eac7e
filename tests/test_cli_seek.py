"""Tests of ``servoshape seek``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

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


def test_seek_csv_holds_the_designed_references(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """seek.csv's r1, r2 played through the loop land in the band by k* (r_s after M)."""
    import numpy as np

    from servoshape.metrics import settle_index
    from servoshape.plants import resolve_plant
    from servoshape.seek import plant_seek_setup

    drive = Path(__file__).resolve().parents[1] / "src/servoshape/plants/examples"
    plant = resolve_plant(str(drive / "example_drive.toml"))
    rc = main(
        [
            "seek",
            "--plant",
            str(drive / "example_drive.toml"),
            "--target",
            "2",
            "--k-star",
            "12",
            "--json",
            "--out",
            str(tmp_path / "o"),
        ]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    M, k = out["control_horizon"], out["k_star"]
    rows = np.loadtxt(tmp_path / "o" / "seek.csv", delimiter=",", skiprows=1)
    header = (tmp_path / "o" / "seek.csv").read_text().splitlines()[0]
    assert header == "k,r1,r2,y,u"
    R = rows[:, 1:3]
    assert rows.shape[0] == out["horizon"] > M
    # after the control horizon the design holds r1 = target, r2 = 0 (not the last values)
    np.testing.assert_allclose(R[M:], np.tile([2.0, 0.0], (rows.shape[0] - M, 1)), atol=0)
    np.testing.assert_allclose(R[:M], np.asarray(out["r"]), rtol=1e-15, atol=0)
    loop = plant_seek_setup(plant).loops[0]
    sim = loop.simulate(R)
    y = sim["y"][:, 0]
    eps = plant.seek_defaults.settle_band
    s = settle_index(y, 2.0, eps)
    assert s is not None
    assert s <= k
    np.testing.assert_allclose(y, rows[:, 3], rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    ("sigma", "design", "rc", "status"),
    [
        (1e-12, [], 0, "optimal"),
        # no scenarios, no margin: the nominal design, verified only -- it misses
        (0.2, ["--scenarios", "0", "--tighten", "0", "--rounds", "1"], 2, "verification_failed"),
        # the scenario design holds the yield on the fresh drives
        (0.05, ["--scenarios", "4", "--yield", "0.9"], 0, "optimal"),
    ],
)
def test_seek_uncertainty_verifies_on_drawn_drives(
    line_file: Any,
    capsys: pytest.CaptureFixture[str],
    sigma: float,
    design: list[str],
    rc: int,
    status: str,
) -> None:
    """A set too narrow to matter holds on every drawn drive; a 20 % gain scatter defeats a
    nominal design; a 5 % one is met by the scenario design."""
    path = line_file(sigma)
    argv = ["seek", "--plant", str(path), "--target", "10", "--min-time", "--json"]
    got = main([*argv, "--uncertainty", "--drawn-drives", "30", "--seed", "3", *design])
    data = json.loads(capsys.readouterr().out)
    assert got == rc
    assert data["status"] == status
    dd = data["drawn_drives"]
    assert dd["n_drives"] == 30
    assert dd["seed"] % 1000 == 3  # the last round's fresh drives (seed + 1000 per round)
    assert (dd["by_k_star_plus_1"] >= dd["required_yield"]) == (rc == 0)
    assert dd["claim"].startswith(f"settles by k* = {data['k_star']} on ")
    assert data["scenario_design"]["claim"].startswith(dd["claim"])


def test_seek_uncertainty_needs_a_plant_file(
    capsys: pytest.CaptureFixture[str], loop_model_file: Path
) -> None:
    argv = ["seek", "--model", str(loop_model_file), "--target", "1", "--settle-band", "0.01"]
    assert main([*argv, "--min-time", "--uncertainty"]) == 2
    assert "--uncertainty needs --plant" in capsys.readouterr().err


def test_seek_robust_keeps_a_margin_and_plays_every_variant(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """--robust: designed in the tightened band, each variant settles by k* in the full one."""
    from servoshape.plants.files import EXAMPLE_DRIVE

    argv = ["seek", "--plant", str(EXAMPLE_DRIVE), "--target", "10", "--min-time", "--json"]
    assert main([*argv, "--robust"]) == 0
    tight = json.loads(capsys.readouterr().out)
    assert main([*argv, "--robust", "--tighten", "0"]) == 0
    edge = json.loads(capsys.readouterr().out)
    rb = tight["robust"]
    assert rb["models"] == 3
    assert rb["design_band"] == pytest.approx(0.8 * rb["settle_band"], rel=1e-12)
    assert max(rb["settle"]) <= tight["k_star"]
    assert edge["k_star"] <= tight["k_star"]  # the margin costs samples, never gains them
    assert main([*argv, "--robust", "--tighten", "1.0"]) == 2
    assert "--tighten must be a fraction" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--drawn-drives", "0"], "--drawn-drives must be an integer in 1..100000; got 0"),
        (["--yield", "1.5"], "--yield must be a fraction in (0, 1]; got 1.5"),
        (["--rounds", "0"], "--rounds must be an integer in 1..20; got 0"),
        (["--workers", "0"], "--workers must be an integer in 1..256"),
        (["--scheduler", " "], "--scheduler must be a dask scheduler address"),
        (["--tighten", "-0.1"], "--tighten must be a fraction in [0, 1)"),
    ],
)
def test_uncertainty_options_checked_before_any_solve(
    extra: list[str], match: str, line_file: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    """Bad drive-line options of seek / seek-table: one line naming the option, exit 2."""
    path = str(line_file(0.01))
    for cmd in (["seek", "--target", "2", "--min-time"], ["seek-table", "--lengths", "1,2"]):
        assert main([cmd[0], "--plant", path, *cmd[1:], "--uncertainty", *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert match in err
        assert "\n" not in err
