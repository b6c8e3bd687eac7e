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


def _write_csv(
    path: Path, data: np.ndarray, header: str, time_col: bool = True, dt: float | None = None
) -> Path:
    lines = [header]
    for k, row in enumerate(data):
        t = str(k) if dt is None else f"{k * dt:.9g}"
        vals = ([t] if time_col else []) + [repr(float(v)) for v in row]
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
    csv = _write_csv(tmp_path / "s.csv", y, "t,y,u", dt=DT)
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


# ---- CSV handling: comments, time columns by name, order, truncation, contradictions


def _lines(y: np.ndarray, header: str, times: list[str]) -> list[str]:
    return [header] + [",".join([t] + [repr(float(v)) for v in row]) for t, row in zip(times, y)]


def test_comments_and_time_s_column_give_dt_and_are_not_outputs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    y = step_response(_system(), 120)
    times = [f"{k * DT:.9g}" for k in range(len(y))]
    text = ["# drive 7, 2026-12-18", "# step of 1 on r", *_lines(y, "time_s,y,u", times)]
    text.insert(5, "# a comment between rows")
    csv = tmp_path / "s.csv"
    csv.write_text("\n".join(text) + "\n")
    rc = main(["identify", str(csv), "--out", str(tmp_path / "m.json"), "--json"])
    assert rc == 0, capsys.readouterr().err
    data = json.loads(capsys.readouterr().out)
    assert data["time_column"] == "time_s"
    assert data["dt"] == pytest.approx(DT, rel=1e-9)  # read from the time column
    assert data["model"]["outputs"] == ["y", "u"]
    assert data["order"] == 3
    # the time column may sit anywhere; milliseconds are understood
    cols = ["y", "time_ms", "u"]
    rows = [f"{r[0]!r},{k * DT * 1e3:.9g},{r[1]!r}" for k, r in enumerate(y.tolist())]
    csv.write_text("\n".join([",".join(cols), *rows]) + "\n")
    assert main(["identify", str(csv), "--out", str(tmp_path / "m.json"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["dt"] == pytest.approx(DT, rel=1e-9)


def _bad_time_files() -> list[tuple[str, str, list[str], str]]:
    y = step_response(_system(), 60)
    t = [f"{k * DT:.9g}" for k in range(len(y))]
    swapped = t.copy()
    swapped[20], swapped[21] = swapped[21], swapped[20]
    gap = t[:30] + [f"{(k + 1) * DT:.9g}" for k in range(30, len(y))]
    body = _lines(y, "t,y,u", t)
    cut = "\n".join(body)[: -len(body[-1]) // 2]  # the last number cut in half, no newline
    return [
        ("out_of_order", "\n".join(_lines(y, "t,y,u", swapped)) + "\n", [], "out of time order"),
        ("duplicate", "\n".join(_lines(y, "t,y,u", t[:5] + t[4:-1])) + "\n", [], "duplicated"),
        ("gap", "\n".join(_lines(y, "t,y,u", gap)) + "\n", [], "uniformly spaced"),
        ("dt_mismatch", "\n".join(body) + "\n", ["--dt", "2e-3"], "has a step of 0.001 s"),
        ("ambiguous", "\n".join(_lines(y, "k,t,y", t)) + "\n", [], "ambiguous"),
        ("cut", cut, [], "truncated"),
        ("sample_jump", "\n".join(_lines(y, "k,y,u", [str(k * 2) for k in range(60)])), [], "by 1"),
        ("duplicate_names", "y,y\n" + "1,2\n" * 20, ["--dt", "1e-3"], "appear twice"),
        ("only_comments", "# nothing\n# here\n", ["--dt", "1e-3"], "only comments"),
        ("empty", "", ["--dt", "1e-3"], "is empty"),
        ("header_only", "y,u\n", ["--dt", "1e-3"], "no data rows"),
        ("nan_value", "y\n" + "1\n" * 10 + "nan\n" + "2\n" * 10, ["--dt", "1e-3"], "line 12"),
        ("constant", "y,u\n" + "3.5,2\n" * 40, ["--dt", "1e-3"], "y is constant"),
        ("no_dt", "y,u\n" + "1,2\n3,4\n" * 20, [], "--dt must be"),
        ("nan_dt", "y,u\n" + "1,2\n3,4\n" * 20, ["--dt", "nan"], "--dt must be"),
    ]


@pytest.mark.parametrize(
    ("content", "args", "match"),
    [c[1:] for c in _bad_time_files()],
    ids=[c[0] for c in _bad_time_files()],
)
def test_bad_step_files_are_one_line_errors_with_the_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str, args: list[str], match: str
) -> None:
    csv = tmp_path / "bad.csv"
    csv.write_text(content)
    rc = main(["identify", str(csv), *args, "--out", str(tmp_path / "m.json")])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert match in err
    assert len(err.strip().splitlines()) == 1
    assert "Traceback" not in err
    assert not (tmp_path / "m.json").exists()


def test_non_utf8_file_names_the_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = tmp_path / "latin1.csv"
    csv.write_bytes(b"y,u\n1,2\n3,4\n# d\xe9cembre\n5,6\n")
    assert main(["identify", str(csv), "--dt", "1e-3", "--out", str(tmp_path / "m.json")]) == 2
    err = capsys.readouterr().err
    assert f"{csv}, line 4: not UTF-8" in err
    assert len(err.strip().splitlines()) == 1


def test_plot_failure_leaves_no_model_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import errno
    import tempfile

    csv = _write_csv(tmp_path / "s.csv", step_response(_system(), 80), "k,y,u")
    ro = tmp_path / "ro"
    ro.mkdir()
    real = tempfile.mkstemp

    def mkstemp(*args: object, **kwargs: object) -> tuple[int, str]:
        if str(kwargs.get("dir")) == str(ro):  # a read-only directory (even for root)
            raise PermissionError(errno.EACCES, "Permission denied", str(ro))
        return real(*args, **kwargs)  # type: ignore[call-overload, no-any-return]

    monkeypatch.setattr(tempfile, "mkstemp", mkstemp)
    args = ["identify", str(csv), "--dt", "1e-3", "--out", str(tmp_path / "m.json")]
    assert main([*args, "--plot", str(ro / "p.png")]) == 2
    err = capsys.readouterr().err
    assert f"cannot write {str(ro / 'p.png')!r}: permission denied" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "m.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ro", "s.csv"]  # no temporaries


def test_plot_on_existing_directory_leaves_no_model_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv = _write_csv(tmp_path / "s.csv", step_response(_system(), 80), "k,y,u")
    (tmp_path / "p.png").mkdir()
    args = ["identify", str(csv), "--dt", "1e-3", "--out", str(tmp_path / "m.json")]
    assert main([*args, "--plot", str(tmp_path / "p.png")]) == 2
    err = capsys.readouterr().err
    assert "existing directory" in err
    assert str(tmp_path / "p.png") in err
    assert not (tmp_path / "m.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.png", "s.csv"]  # no temporaries


def test_dc_gain_option(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    G = _system()
    rng = np.random.default_rng(4)
    y = step_response(G, 150) + 1e-3 * rng.normal(size=(150, 2))
    csv = _write_csv(tmp_path / "s.csv", y, "k,y,u")
    base = ["identify", str(csv), "--dt", "1e-3", "--out", str(tmp_path / "m.json"), "--json"]
    assert main([*base, "--dc-gain", "y=2.5", "--dc-gain", "u=-1"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert_allclose([data["dc_gain"]["y"], data["dc_gain"]["u"]], [2.5, -1.0], atol=1e-9)
    assert data["dc_constrained"] == ["y", "u"]
    for bad, match in (("y", "OUTPUT=VALUE"), ("y=inf", "finite"), ("w=1", "unknown output")):
        assert main([*base, "--dc-gain", bad]) == 2
        assert match in capsys.readouterr().err
