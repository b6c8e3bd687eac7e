"""Tests of ``servoshape compare``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from servoshape.cli import main

BASE = ["compare", "--plant", "nss-v2-seek", "--distance", "10", "--no-variants", "--quick"]


def test_json(capsys: pytest.CaptureFixture[str], compare_row_keys: frozenset[str]) -> None:
    rc = main([*BASE, "--json"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) == {"plant", "distance", "settle_band", "bound_settle_ms", "rows", "files"}
    assert data["files"] == []
    assert data["bound_settle_ms"] > 0
    assert all(set(r) == compare_row_keys for r in data["rows"])
    assert all(r["worst_settle_ms_over_variants"] is None for r in data["rows"])
    assert all(r["ratio_to_bound"] >= 1.0 - 1e-9 for r in data["rows"])


def test_table_and_out(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main([*BASE, "--settle-band", "0.2", "--out", str(tmp_path)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "LP bound" in text
    assert "optimal" in text
    csv_text = (tmp_path / "compare_nss_v2_seek.csv").read_text()
    assert "optimal+zvd" in csv_text
    assert (tmp_path / "compare_nss_v2_seek.png").read_bytes()[:4] == b"\x89PNG"


def test_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text('plant = "nss-v2-seek"\ndistance = 10.0\nno_variants = true\nquick = true\n')
    rc = main(["compare", "--config", str(cfg), "--json"])
    assert rc == 0
    assert "rows" in json.loads(capsys.readouterr().out)


def test_errors(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["compare", "--plant", "nss-v1", "--distance", "10", "--json"])
    assert rc == 2
    assert "no seek set-up for compare" in capsys.readouterr().err
    rc = main(["compare", "--plant", "zhou2005"])
    assert rc == 2
    assert "--distance" in capsys.readouterr().err
