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


# ---- exit status: failed results, OS errors, interrupts


@pytest.fixture
def status_app(monkeypatch):
    import errno
    import os
    import signal

    app = typer.Typer()

    @app.command("result")
    def result(ok: bool = True, json_out: JsonOpt = False) -> None:
        emit({"value": 1}, json_out, lambda: print("human"), ok=ok, failure="the result failed")

    @app.command("oserr")
    def oserr() -> None:
        raise PermissionError(errno.EACCES, "Permission denied", "/ro/x.json")

    @app.command("sigterm")
    def sigterm() -> None:
        os.kill(os.getpid(), signal.SIGTERM)

    @app.command("ctrlc")
    def ctrlc() -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "app", app)
    return app


@pytest.mark.parametrize("as_json", [False, True])
def test_failed_result_exits_2_with_and_without_json(status_app, capsys, as_json):
    rc, out, err = _run(["result", "--no-ok", *(["--json"] if as_json else [])], capsys)
    assert rc == 2
    assert err == "error: the result failed\n"
    if as_json:
        assert json.loads(out) == {"value": 1, "status": "failed"}
    else:
        assert out == "human\n"
    rc, out, err = _run(["result", *(["--json"] if as_json else [])], capsys)
    assert rc == 0
    assert err == ""


def test_os_error_is_one_line_naming_the_path(status_app, capsys):
    rc, _, err = _run(["oserr"], capsys)
    assert rc == 2
    assert err == (
        "error: cannot use '/ro/x.json': permission denied (read-only or not yours); "
        "check the path and its permissions\n"
    )


def test_sigterm_and_ctrl_c_in_process(status_app, capsys):
    import signal

    before = signal.getsignal(signal.SIGTERM)
    assert _run(["sigterm"], capsys)[::2] == (143, "terminated\n")
    assert signal.getsignal(signal.SIGTERM) is before  # the handler is restored
    assert _run(["ctrlc"], capsys)[::2] == (130, "interrupted\n")


def test_usage_error_is_one_line(demo_app, capsys):
    rc, _, err = _run(["demo", "--distance", "abc"], capsys)
    assert rc == 2
    assert len(err.splitlines()) == 1
    assert "'--distance'" in err


def test_ascii_streams_get_ascii_spellings():
    import io

    from servoshape.cli._common import ensure_encodable_streams

    buf = io.BytesIO()
    stream = io.TextIOWrapper(buf, encoding="ascii")
    import sys

    saved = sys.stdout
    sys.stdout = stream
    try:
        ensure_encodable_streams()
        print("band ±0.1 µm, 3σ → ok")
        stream.flush()
    finally:
        sys.stdout = saved
    assert buf.getvalue() == b"band +-0.1 um, 3sigma -> ok\n"
