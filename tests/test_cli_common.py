"""The CLI plumbing: one-line errors, config files merged under CLI flags."""

from __future__ import annotations

import json
from typing import Annotated

import pytest
import typer

import servoshape.cli as cli
from servoshape.cli._common import ConfigOpt, JsonOpt, emit, resolve_config
from servoshape.errors import ParameterError


@pytest.fixture
def demo_app(monkeypatch):
    app = typer.Typer()

    @app.command("demo")
    def demo(
        ctx: typer.Context,
        distance: Annotated[float, typer.Option(help="distance")] = 1.0,
        name: Annotated[str, typer.Option()] = "x",
        config: ConfigOpt = None,
        json_out: JsonOpt = False,
    ) -> None:
        p = resolve_config(ctx, config, demo)
        if p["distance"] < 0:
            msg = f"distance must be >= 0; got {p['distance']}"
            raise ParameterError(msg)
        emit({"distance": p["distance"], "name": p["name"]}, json_out)

    @app.command("other")
    def other() -> None:
        raise RuntimeError("unexpected failure")

    monkeypatch.setattr(cli, "app", app)
    return app


def _run(args, capsys):
    rc = cli.main(args)
    out, err = capsys.readouterr()
    return rc, out, err


def test_config_file_supplies_defaults_and_cli_wins(demo_app, tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text('distance = 5.0\nname = "cfg"\n')
    rc, out, _ = _run(["demo", "--config", str(cfg), "--json"], capsys)
    assert rc == 0
    assert json.loads(out) == {"distance": 5.0, "name": "cfg"}
    rc, out, _ = _run(["demo", "--config", str(cfg), "--name", "cli", "--json"], capsys)
    assert json.loads(out) == {"distance": 5.0, "name": "cli"}


def test_config_table_named_after_command(demo_app, tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[demo]\ndistance = 2.5\n")
    rc, out, _ = _run(["demo", "--config", str(cfg), "--json"], capsys)
    assert rc == 0
    assert json.loads(out)["distance"] == 2.5


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("distanc = 5.0\n", "key 'distanc'.*Extra inputs"),
        ('distance = "far"\n', "key 'distance'.*valid number"),
        ("distance = \n", "not valid TOML"),
    ],
)
def test_bad_config_is_one_line_error_naming_key_and_file(demo_app, tmp_path, capsys, text, match):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    rc, out, err = _run(["demo", "--config", str(cfg)], capsys)
    assert rc == 2
    assert out == ""
    assert err.count("\n") == 1
    assert str(cfg) in err
    import re

    assert re.search(match, err)


def test_missing_config_file(demo_app, tmp_path, capsys):
    rc, _, err = _run(["demo", "--config", str(tmp_path / "nope.toml")], capsys)
    assert rc == 2
    assert "does not exist" in err


def test_servoshape_error_is_one_line_and_nonzero(demo_app, capsys):
    rc, _, err = _run(["demo", "--distance", "-1"], capsys)
    assert rc == 2
    assert err == "error: distance must be >= 0; got -1.0\n"


def test_unexpected_error_has_no_traceback(demo_app, capsys):
    rc, _, err = _run(["other"], capsys)
    assert rc == 1
    assert "Traceback" not in err
    assert err.startswith("error: RuntimeError: unexpected failure")


def test_usage_error_exit_code(demo_app, capsys):
    rc, _, err = _run(["demo", "--distance", "abc"], capsys)
    assert rc == 2
    assert "Invalid value" in err
