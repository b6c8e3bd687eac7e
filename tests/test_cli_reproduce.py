"""``servoshape reproduce`` on a fake study registry."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import typer

import servoshape.cli as cli
import servoshape.studies as studies
from servoshape.cli import _reproduce
from servoshape.errors import ParameterError
from servoshape.report import new_figure, save_figure

CALLS: list[tuple[str, bool]] = []


def _alpha(out: Path, *, quick: bool = False) -> dict[str, Any]:
    CALLS.append(("alpha", quick))
    fig, ax = new_figure(figsize=(2.0, 1.4))
    ax.plot([0, 1, 2], [0, 1, 0])
    save_figure(fig, out / "tri.png", dpi=30)
    (out / "data.csv").write_text("k,y\n0,0\n")
    return {
        "claims": [{"claim": "alpha claim", "paper": 1.0, "ours": 1.01, "plant": "p", "ok": True}],
        "figures": [{"file": "tri.png", "caption": "triangle"}],
        "quick_seen": quick,
        "samples": 279,
    }


def _broken(out: Path, *, quick: bool = False) -> dict[str, Any]:
    CALLS.append(("broken", quick))
    raise ValueError("broken study: a_max must be > 0; got -1\nsecond line of detail")


def _gamma(out: Path, *, quick: bool = False) -> dict[str, Any]:
    CALLS.append(("gamma", quick))
    return {"claims": [{"claim": "gamma claim", "paper": "24", "ours": "24", "plant": "q"}]}


def _not_a_dict(out: Path, *, quick: bool = False) -> Any:
    CALLS.append(("listy", quick))
    return [1, 2, 3]


_FAKE = {"alpha": _alpha, "broken": _broken, "gamma": _gamma, "listy": _not_a_dict}


@pytest.fixture
def registry(monkeypatch):
    """A fake study registry and a command group holding ``reproduce``."""
    CALLS.clear()
    order = {"alpha": "alpha", "broken": "broken", "gamma": "gamma"}
    monkeypatch.setattr(studies, "STUDIES", order)

    def get_study(name: str):
        if name not in studies.STUDIES:
            raise ParameterError(f"unknown study {name!r}")
        return _FAKE[name]

    monkeypatch.setattr(studies, "get_study", get_study)
    app = typer.Typer(pretty_exceptions_enable=False)

    @app.callback()
    def _group() -> None:
        """Test group (so 'reproduce' is a sub-command, as in the real app)."""

    _reproduce.register(app)
    monkeypatch.setattr(cli, "app", app)
    return order


def _run(args: list[str], capsys) -> tuple[int, str, str]:
    rc = cli.main(args)
    out, err = capsys.readouterr()
    return rc, out, err


def _summary(root: Path, name: str) -> dict[str, Any]:
    return json.loads((root / name / "summary.json").read_text())


def test_real_app_has_the_command():
    assert "reproduce" in [c.name for c in cli.app.registered_commands]


def test_one_study_success(registry, tmp_path, capsys):
    rc, out, err = _run(["reproduce", "alpha", "--out", str(tmp_path), "--quick"], capsys)
    assert rc == 0, err
    assert CALLS == [("alpha", True)]
    s = _summary(tmp_path, "alpha")
    assert s["name"] == "alpha"
    assert s["status"] == "ok"
    assert isinstance(s["elapsed_s"], float)
    assert s["elapsed_s"] >= 0
    assert s["quick_seen"] is True
    assert s["samples"] == 279
    page = (tmp_path / "report.html").read_text()
    assert "alpha claim" in page
    assert "data:image/png;base64," in page
    assert "servoshape reproduce alpha --out" in page
    assert "--quick" in page
    assert "report:" in out
    assert "alpha" in out
    assert "✓ alpha: ok" in err  # progress lines go to stderr
    assert not (tmp_path / "broken").exists()


def test_failing_study_others_still_run_and_exit_is_nonzero(registry, tmp_path, capsys):
    rc, _out, err = _run(["reproduce", "all", "--out", str(tmp_path)], capsys)
    assert rc == 1
    assert [c[0] for c in CALLS] == ["alpha", "broken", "gamma"]  # registry order, kept going
    assert _summary(tmp_path, "alpha")["status"] == "ok"
    assert _summary(tmp_path, "gamma")["status"] == "ok"
    bad = _summary(tmp_path, "broken")
    assert bad["status"] == "failed"
    assert bad["error"] == "ValueError: broken study: a_max must be > 0; got -1"
    assert "second line" in (tmp_path / "broken" / "traceback.txt").read_text()
    last = err.strip().splitlines()[-1]
    assert last.startswith("error: 1 of 3 studies failed: broken (ValueError: broken study")
    page = (tmp_path / "report.html").read_text()
    assert "This study failed" in page
    assert "gamma claim" in page
    assert "alpha claim" in page


def test_json_output(registry, tmp_path, capsys):
    rc, out, _ = _run(["reproduce", "all", "--out", str(tmp_path), "--json"], capsys)
    assert rc == 1
    data = json.loads(out)  # stdout holds only the JSON document
    assert set(data) == {"out", "studies", "report"}
    assert data["out"] == str(tmp_path)
    assert data["report"] == str(tmp_path / "report.html")
    assert list(data["studies"]) == ["alpha", "broken", "gamma"]
    for name, row in data["studies"].items():
        assert {"status", "elapsed_s", "summary"} <= set(row)
        assert row["summary"] == str(tmp_path / name / "summary.json")
        assert Path(row["summary"]).is_file()
    assert data["studies"]["alpha"]["status"] == "ok"
    assert data["studies"]["broken"]["status"] == "failed"
    assert data["studies"]["broken"]["error"].startswith("ValueError: broken study")


def test_unknown_name_is_one_line_error_listing_valid_names(registry, tmp_path, capsys):
    rc, out, err = _run(["reproduce", "nope", "--out", str(tmp_path / "r")], capsys)
    assert rc == 2
    assert out == ""
    assert err.count("\n") == 1
    assert "unknown name 'nope'" in err
    assert "alpha, broken, gamma, all" in err
    assert CALLS == []
    assert not (tmp_path / "r").exists()


def test_report_includes_earlier_runs_and_clears_stale_traceback(registry, tmp_path, capsys):
    assert _run(["reproduce", "gamma", "--out", str(tmp_path)], capsys)[0] == 0
    (tmp_path / "gamma" / "traceback.txt").write_text("old failure")
    assert _run(["reproduce", "alpha", "--out", str(tmp_path)], capsys)[0] == 0
    page = (tmp_path / "report.html").read_text()
    assert 'id="study-gamma"' in page
    assert 'id="study-alpha"' in page
    assert _run(["reproduce", "gamma", "alpha", "gamma", "--out", str(tmp_path)], capsys)[0] == 0
    assert [c[0] for c in CALLS] == ["gamma", "alpha", "gamma", "alpha"]
    assert not (tmp_path / "gamma" / "traceback.txt").exists()


def test_config_file_supplies_options(registry, tmp_path, capsys):
    cfg = tmp_path / "r.toml"
    out_dir = tmp_path / "from-config"
    cfg.write_text(f"[reproduce]\nout = {json.dumps(str(out_dir))}\nquick = true\n")
    rc, out, _ = _run(["reproduce", "alpha", "--config", str(cfg), "--json"], capsys)
    assert rc == 0
    assert json.loads(out)["out"] == str(out_dir)
    assert CALLS == [("alpha", True)]
    cfg.write_text("quik = true\n")
    rc, _, err = _run(["reproduce", "alpha", "--config", str(cfg)], capsys)
    assert rc == 2
    assert "key 'quik'" in err


def test_study_returning_a_non_dict_is_recorded_as_failed(registry, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(studies.STUDIES, "listy", "listy")
    rc, _, err = _run(["reproduce", "listy", "--out", str(tmp_path)], capsys)
    assert rc == 1
    s = _summary(tmp_path, "listy")
    assert s["status"] == "failed"
    assert "run() must return a dict summary; got list" in s["error"]
    assert "listy" in err


def test_out_must_be_a_directory(registry, tmp_path, capsys):
    afile = tmp_path / "x.txt"
    afile.write_text("")
    rc, _, err = _run(["reproduce", "alpha", "--out", str(afile)], capsys)
    assert rc == 2
    assert "--out must be a directory" in err
    assert "x.txt" in err
