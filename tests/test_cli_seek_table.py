"""Tests of ``servoshape seek-table``."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from servoshape.cli import main
from servoshape.cli._seek_table import parse_lengths
from servoshape.errors import ParameterError
from servoshape.lti import DiscreteModel
from servoshape.seek import ClosedLoop, plant_seek_setup, seek_table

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


def _json(args: list[str], capsys: pytest.CaptureFixture[str]) -> dict[str, object]:
    assert main(["seek-table", *args, "--json"]) == 0
    out: dict[str, object] = json.loads(capsys.readouterr().out)
    return out


def test_plant_matches_api(capsys: pytest.CaptureFixture[str]) -> None:
    out = _json(PLANT, capsys)
    ps = plant_seek_setup("boettcher2012")
    api = seek_table(
        ps.loops[0],
        np.arange(1.0, 6.0),
        0.5,
        horizon=120,
        control_horizon=40,
        energy=False,
        u_max=ps.options["u_max"],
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
    assert "static const float boettcher2012_k_star[5]" in text
    assert "BOETTCHER2012_R_ROWS 5" in text
    assert "BOETTCHER2012_R_COLS 40" in text
    assert "dt = 4.62962963e-05 s" in text
    csv = tmp_path / "table.csv"
    out = _json([*PLANT, "--out", str(csv)], capsys)
    rows = [ln for ln in csv.read_text().splitlines() if not ln.startswith("#")]
    assert rows[0] == "length,k_star,minimal,settle_float"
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
    assert main(["seek-table", *args, "--json"]) == 2  # --json tells the truth too
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert out["feasible"] == 0
    assert out["status"] == "infeasible"
    assert out["k_star"] == [None, None]  # null: infeasible (was -1)
    assert "row 0 (length 50)" in cap.err
    dest = tmp_path / "t.h"
    assert main(["seek-table", *args, "--out", str(dest)]) == 2
    assert "row 0 (length 50)" in capsys.readouterr().err
    assert not dest.exists()


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed: no compiled check")
def test_header_compiles_and_reads_back_the_verified_int16(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    h = tmp_path / "tab.h"
    out = _json([*PLANT, "--out", str(h), "--prefix", "hdd"], capsys)
    ver = out["verification"]
    assert isinstance(ver, dict)
    assert ver["ok"] is True
    rows = ver["rows"]
    # every row: int16 within 1 sample of float, on every variant of the plant
    for row in rows:
        assert len(row["settle_float"]) == len(row["settle_int16"]) >= 1
        for f, q in zip(row["settle_float"], row["settle_int16"], strict=True):
            assert q <= f + 1
    prog = tmp_path / "main.c"
    prog.write_text(
        '#include <stdio.h>\n#include "tab.h"\nint main(void) {\n'
        "for (int i = 0; i < HDD_R_ROWS; i++) for (int j = 0; j < HDD_R_COLS; j++) {\n"
        "  int k = i * HDD_R_COLS + j;\n"
        "  int s = HDD_R_Q_SHIFT_OF(i);\n"
        '  printf("%d %d %.9g %.17g\\n", i, (int)hdd_r_q[k], (double)hdd_r[k],'
        " (double)hdd_r_q[k] / (double)(1L << s));\n}\nreturn 0;\n}\n"
    )
    text = h.read_text()
    macro = (
        "#define HDD_R_Q_SHIFT_OF(i) (hdd_r_q_shift[i])"
        if "hdd_r_q_shift" in text
        else "#define HDD_R_Q_SHIFT_OF(i) ((void)(i), HDD_R_Q_SHIFT)"
    )
    prog.write_text(macro + "\n" + prog.read_text())
    exe = tmp_path / "main"
    subprocess.run(
        ["gcc", "-std=c99", "-Wall", "-Werror", "-o", str(exe), str(prog)],
        check=True,
        cwd=tmp_path,
        capture_output=True,
    )
    lines = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout
    got = np.array([[float(v) for v in ln.split()] for ln in lines.splitlines()])
    ps = plant_seek_setup("boettcher2012", robust=True)
    loops, limits = list(ps.loops), ps.options
    from servoshape.firmware import firmware_seek_table

    _ideal, chk, _tab = firmware_seek_table(
        loops[0],
        np.arange(1.0, 6.0),
        0.5,
        loops=loops[1:],
        horizon=120,
        control_horizon=40,
        energy=True,  # the CLI default for a .h export
        u_max=limits["u_max"],
    )
    assert_allclose(got[:, 1], chk.r_q[:, :, 0].ravel(), atol=0)  # the Python int16 values
    assert_allclose(got[:, 2], chk.r[:, :, 0].astype(np.float32).ravel(), rtol=2e-7, atol=0)
    back = chk.r_q[:, :, 0] / 2.0 ** chk.r_shift[:, :1]
    assert_allclose(got[:, 3], back.ravel(), rtol=0, atol=0)
    assert [r["settle_int16"][0] for r in rows] == chk.settle_int16[0].tolist()


def test_verification_fails_and_writes_nothing(
    tmp_path: Path, loop_model_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dest = tmp_path / "t.h"
    args = ["--model", str(loop_model_file), "--lengths", "1,2", "--settle-band", "1e-7"]
    args += ["--u-max", "1", "--horizon", "60", "--control-horizon", "30", "--out", str(dest)]
    assert main(["seek-table", *args, "--json"]) == 2
    cap = capsys.readouterr()
    assert json.loads(cap.out)["status"] == "verification_failed"
    err = cap.err.strip()
    assert "\n" not in err
    assert "int16" in err
    assert not dest.exists()


def test_json_and_header_say_the_same_table(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A plant file's header and the JSON: the same k*, minimal flags and horizons."""
    import re

    drive = Path(__file__).resolve().parents[1] / "src/servoshape/plants/examples"
    h = tmp_path / "t.h"
    out = _json(
        ["--plant", str(drive / "example_drive.toml"), "--lengths", "1:4", "--out", str(h)],
        capsys,
    )
    text = h.read_text()

    def array(name: str) -> list[float]:
        m = re.search(rf"static const float example_drive_{name}\[\d+\] = \{{([^}}]*)\}}", text)
        assert m is not None, name
        return [float(v.rstrip("f")) for v in m.group(1).split(",")]

    head = text.splitlines()[0]
    assert f"control_horizon = {out['control_horizon']};" in head
    assert f"horizon = {out['horizon']};" in head
    assert array("k_star") == [float(k) for k in out["k_star"]]  # type: ignore[union-attr]
    assert array("minimal") == [float(m) for m in out["minimal"]]  # type: ignore[union-attr]
    M = int(re.search(r"(\d+) reference samples", text).group(1))  # type: ignore[union-attr]
    assert M == out["control_horizon"] == max(out["control_horizons"])  # type: ignore[arg-type]


def _dlsim_settle(loop: ClosedLoop, R: np.ndarray, target: float, eps: float) -> int:
    """Settle sample of ``R`` (then the residual reference) by scipy's dlsim, not sim.py."""
    from scipy.signal import dlsim

    m = loop.model
    U = np.vstack([R, np.tile(loop.residual(target), (600, 1))])
    _, y, _ = dlsim((m.A, m.B, m.C, m.D, float(m.dt)), U)
    out = np.abs(y[:, 0] - target) > eps * (1 + 1e-9)
    bad = np.flatnonzero(out)
    return 0 if not bad.size else int(bad[-1]) + 1


def test_robust_table_settles_every_variant_by_its_k_star(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--robust: every row designed for every variant in the tightened band; each row's
    stored reference, simulated independently on each variant, settles by k* in the band."""
    from servoshape.plants.files import EXAMPLE_DRIVE

    dest = tmp_path / "robust.npz"
    args = ["--plant", str(EXAMPLE_DRIVE), "--lengths", "2,8", "--control-horizon", "60"]
    nominal = _json(args, capsys)
    out = _json([*args, "--robust", "--tighten", "0.2", "--out", str(dest)], capsys)
    rb = out["robust"]
    assert isinstance(rb, dict)
    assert rb["models"] == 3
    assert_allclose(rb["design_band"], 0.8 * rb["settle_band"], rtol=1e-12)
    ks = np.array(out["k_star"])
    assert np.all(ks >= np.array(nominal["k_star"]))
    loops = plant_seek_setup(str(EXAMPLE_DRIVE), robust=True).loops
    eps = float(rb["settle_band"])
    with np.load(dest) as z:
        r = np.stack([z["r1"], z["r2"]], axis=2)  # the example drive: set point + feed-forward
        for i, t in enumerate(out["lengths"]):  # type: ignore[arg-type]
            for lp in loops:
                assert _dlsim_settle(lp, r[i], float(t), eps) <= ks[i], (t, lp)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--robust"], "--robust needs --plant"),
        (["--tighten", "1.5"], "--tighten must be a fraction"),
    ],
)
def test_robust_bad_input(
    args: list[str], match: str, loop_model_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base = ["--model", str(loop_model_file), "--lengths", "1", "--settle-band", "0.1"]
    assert main(["seek-table", *base, *args]) == 2
    assert match in capsys.readouterr().err


@pytest.mark.parametrize(
    ("design", "rc"),
    [
        # no scenarios, no margin, no other variant: a nominal table, verified only -- it misses
        (["--scenarios", "0", "--tighten", "0", "--rounds", "1"], 2),
        # the scenario design holds the yield on the fresh drives
        (["--scenarios", "4"], 0),
    ],
)
def test_uncertainty_table_is_verified_on_fresh_drawn_drives(
    tmp_path: Path,
    line_file: Any,
    capsys: pytest.CaptureFixture[str],
    design: list[str],
    rc: int,
) -> None:
    """--uncertainty: rows designed for the variants + drawn scenario drives, then every row
    played on fresh drives by the one settle rule; below --yield: exit 2, no file."""
    path = line_file(0.02)
    dest = tmp_path / "line.npz"
    argv = ["seek-table", "--plant", str(path), "--lengths", "2,8", "--control-horizon", "60"]
    got = main([*argv, "--uncertainty", "--drawn-drives", "40", "--seed", "5", *design,
                "--out", str(dest), "--json"])  # fmt: skip
    data = json.loads(capsys.readouterr().out)
    assert got == rc
    dd = data["drawn_drives"]
    assert dd["n_drives"] == 40
    assert dd["rows_verified"] == [0, 1]
    assert (dd["by_k_star_plus_1"] >= dd["required_yield"]) == (rc == 0)
    assert data["scenario_design"]["claim"].startswith(dd["claim"])
    # no header: the exported rows are the scenario design, and both blocks say so
    assert dd["table"] == "the exported rows (the scenario design)"
    assert data["scenario_design"]["table"] == "the exported rows"
    assert dest.exists() == (rc == 0)
    if rc == 0:
        assert data["robust"]["models"] == 3 + data["scenario_design"]["scenarios"]


def test_table_yield_counts_rows_times_drives() -> None:
    """table_yield: the rows of a table played on loops, by the one settle rule."""
    from servoshape.drive_yield import table_yield
    from servoshape.plants.files import EXAMPLE_DRIVE

    loops = plant_seek_setup(str(EXAMPLE_DRIVE), robust=True).loops
    tab = seek_table(loops[0], [2.0, 8.0, 20.0], 0.005, control_horizon=60, energy=False,
                     u_max=1.0)  # fmt: skip
    ty = table_yield(loops[:1], tab, 0.005, u_max=1.0)
    assert ty.by_k_star_plus_1 == 1.0  # the design loop itself
    assert ty.settle.shape == (3, 1)
    assert np.all(ty.settle[:, 0] <= tab.k_star)
    few = table_yield(loops, tab, 0.005, u_max=1.0, max_rows=2)
    assert few.rows.tolist() == [0, 2]  # the shortest and the longest
    with pytest.raises(ParameterError, match="max_rows"):
        table_yield(loops, tab, 0.005, max_rows=1)
    with pytest.raises(ParameterError, match=r"workers must be an integer in 1\.\.256"):
        table_yield(loops, tab, 0.005, workers=0)


def test_table_yield_on_dask_is_the_same_count() -> None:
    """On a local dask cluster of 2 workers (loops in chunks): the same settle, drive by drive."""
    pytest.importorskip("dask.distributed")
    from servoshape.drive_yield import table_yield
    from servoshape.plants.files import EXAMPLE_DRIVE

    loops = plant_seek_setup(str(EXAMPLE_DRIVE), robust=True).loops
    tab = seek_table(loops[0], [2.0, 20.0], 0.005, control_horizon=60, energy=False,
                     u_max=1.0)  # fmt: skip
    here = table_yield(loops, tab, 0.005, u_max=1.0)
    on_dask = table_yield(loops, tab, 0.005, u_max=1.0, workers=2)
    assert_array_equal(on_dask.settle, here.settle)
    assert_array_equal(on_dask.over, here.over)


def test_a_nominal_table_says_where_it_does_not_hold(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Designed for variant 0 only: rows late on another variant give a warning (JSON and
    stderr) naming --robust; the robust table of the same rows has none."""
    from servoshape.plants.files import EXAMPLE_DRIVE

    args = ["--plant", str(EXAMPLE_DRIVE), "--lengths", "2,8,20", "--control-horizon", "60"]
    assert main(["seek-table", *args, "--out", str(tmp_path / "n.npz"), "--json"]) == 0
    captured = capsys.readouterr()
    nominal = json.loads(captured.out)
    assert len(nominal["warnings"]) == 1
    assert "--robust" in nominal["warnings"][0]
    assert captured.err.startswith("warning: ")
    robust = _json([*args, "--robust"], capsys)
    assert robust["warnings"] == []


@pytest.mark.parametrize("suffix", [".npz", ".json", ".csv"])
def test_a_float_file_reports_the_check_of_its_float_rows(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], suffix: str
) -> None:
    """A float table file is verified as float rows: no int16 verdict (that is the header's)."""
    out = _json([*PLANT, "--out", str(tmp_path / f"t{suffix}")], capsys)
    ver = out["verification"]
    assert isinstance(ver, dict)
    assert ver["scope"].startswith("float rows on ")
    assert "settle_int16" not in str(ver)
    assert "scaling" not in ver
    assert ver["ok"] is (not ver["late_rows"])
    assert out["settle_int16"] is None
