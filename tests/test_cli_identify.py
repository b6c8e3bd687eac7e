"""Tests of ``servoshape identify``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.cli import main
from servoshape.ident import step_response
from servoshape.lti import DiscreteModel

DT = 1e-3


def _system() -> DiscreteModel:
    A = np.array([[0.9, 0.3, 0.0], [-0.3, 0.9, 0.0], [0.0, 0.0, 0.5]])
    return DiscreteModel(
        A, [[1.0], [0.5], [1.0]], [[1.0, 0.0, 1.0], [0.2, -1.0, 0.5]], [[0.0], [2.0]], DT
    )


def _write_csv(path: Path, data: np.ndarray, header: str, time_col: bool = True) -> Path:
    lines = [header]
    for k, row in enumerate(data):
        vals = ([str(k)] if time_col else []) + [repr(float(v)) for v in row]
        lines.append(",".join(vals))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_identify_json_and_model_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    G = _system()
    y = step_response(G, 120, step=10.0)
    csv = _write_csv(tmp_path / "step.csv", y, "k,y,u")
    out = tmp_path / "model.json"
    rc = main(
        [
            "identify",
            str(csv),
            "--dt",
            str(DT),
            "--step",
            "10",
            "--out",
            str(out),
            "--plot",
            str(tmp_path / "fig.png"),
            "--json",
        ]
    )
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert data["order"] == 3
    assert_allclose([data["fit_pct"]["y"], data["fit_pct"]["u"]], 100.0, atol=1e-6)
    assert len(data["singular_values"]) >= 4
    saved = json.loads(out.read_text())
    assert set(saved) == {"A", "B", "C", "D", "dt", "inputs", "outputs"}
    assert saved["inputs"] == ["r"]
    assert saved["outputs"] == ["y", "u"]
    assert saved == data["model"]
    M = DiscreteModel.from_dict(saved)
    assert_allclose(M.markov(30), G.markov(30), atol=1e-8)
    assert (tmp_path / "fig.png").stat().st_size > 1000


def test_identify_order_option_human_and_no_time_column(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    y = step_response(_system(), 120)
    csv = _write_csv(tmp_path / "s.csv", y, "pos,dac", time_col=False)
    out = tmp_path / "m.json"
    rc = main(["identify", str(csv), "--dt", "0.001", "--order", "2", "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "order 2 (user)" in text
    assert json.loads(out.read_text())["outputs"] == ["pos", "dac"]


def test_identify_config_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    y = step_response(_system(), 120, step=2.0)
    csv = _write_csv(tmp_path / "s.csv", y, "t,y,u")
    cfg = tmp_path / "c.toml"
    out = tmp_path / "m.json"
    cfg.write_text(f'dt = 0.001\nstep = 2.0\nmax-order = 10\nout = "{out}"\n')
    rc = main(["identify", str(csv), "--config", str(cfg), "--json"])
    assert rc == 0
    assert json.loads(capsys.readouterr().out)["order"] == 3
    assert out.is_file()


@pytest.mark.parametrize(
    ("content", "args", "match"),
    [
        ("y,u\n1,2\n", ["--dt", "0.001"], "at least 8"),
        ("1,2\n3,4\n", ["--dt", "0.001"], "header"),
        ("y,u\n1,2\n3\n", ["--dt", "0.001"], "fields"),
        ("y,u\n1,x\n3,4\n", ["--dt", "0.001"], "not a number"),
        ("y\n" + "1\n" * 30, ["--dt", "0"], "--dt"),
        ("y\n" + "nan\n" * 30, ["--dt", "0.001"], "finite"),
    ],
)
def test_identify_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str, args: list[str], match: str
) -> None:
    csv = tmp_path / "bad.csv"
    csv.write_text(content)
    rc = main(["identify", str(csv), *args, "--out", str(tmp_path / "m.json")])
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("error:")
    assert match in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "m.json").exists()


def test_identify_missing_file_and_out(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["identify", str(tmp_path / "none.csv"), "--dt", "1e-3", "--out", "x.json"]) == 2
    assert "does not exist" in capsys.readouterr().err
    csv = _write_csv(tmp_path / "s.csv", step_response(_system(), 50), "k,y,u")
    assert main(["identify", str(csv), "--dt", "1e-3"]) == 2
    assert "--out is required" in capsys.readouterr().err
