"""The CLI plumbing: one-line errors, config files merged under CLI flags."""

from __future__ import annotations

import json
from typing import Annotated

import pydantic
import pytest
import typer

import servoshape.cli as cli
from servoshape.cli._common import CommandArgs, ConfigOpt, JsonOpt, emit, resolve_config
from servoshape.errors import ParameterError


class DemoArgs(CommandArgs):
    """The options of the demo command."""

    distance: float
    name: str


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
        a = resolve_config(ctx, config, DemoArgs)
        if a.distance < 0:
            msg = f"distance must be >= 0; got {a.distance}"
            raise ParameterError(msg)
        emit({"distance": a.distance, "name": a.name}, json_out)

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


# ---- every command's argument model is its parameters (flags and --config keys)

from servoshape.cli import (  # noqa: E402
    _compare,
    _identify,
    _loopshape,
    _plant_fit,
    _plants,
    _population,
    _profile,
    _report,
    _reproduce,
    _seek,
    _seek_table,
    _simulate,
    _sweep,
)
from servoshape.cli._common import GENERIC_PARAMS  # noqa: E402

ARGS: dict[tuple[str, ...], type[CommandArgs]] = {
    ("compare",): _compare.CompareArgs,
    ("identify",): _identify.IdentifyArgs,
    ("loopshape",): _loopshape.LoopshapeArgs,
    ("plant", "export"): _plants.PlantExportArgs,
    ("plant", "fit"): _plant_fit.PlantFitArgs,
    ("plant", "show"): _plants.PlantShowArgs,
    ("plants",): _plants.PlantsArgs,
    ("population",): _population.PopulationArgs,
    ("profile",): _profile.ProfileArgs,
    ("report",): _report.ReportArgs,
    ("reproduce",): _reproduce.ReproduceArgs,
    ("seek",): _seek.SeekArgs,
    ("seek-table",): _seek_table.SeekTableArgs,
    ("shaper",): _profile.ShaperArgs,
    ("simulate",): _simulate.SimulateArgs,
    ("sweep",): _sweep.SweepArgs,
    ("sweep-export",): _sweep.SweepExportArgs,
    ("sweep-status",): _sweep.SweepStatusArgs,
}


def _callbacks(app, prefix=()):
    """(command path, the function typer registered) of every command of ``app``."""
    for info in app.registered_commands:
        yield (*prefix, info.name or info.callback.__name__), info.callback
    for group in app.registered_groups:
        yield from _callbacks(group.typer_instance, (*prefix, group.name))


def _parameters(func):
    """The command's parameters (but the generic ones) -> type, ``Annotated`` stripped."""
    import typing

    hints = typing.get_type_hints(func, include_extras=True)
    hints.pop("return", None)
    return {
        name: typing.get_args(tp)[0] if typing.get_origin(tp) is Annotated else tp
        for name, tp in hints.items()
        if name not in GENERIC_PARAMS
    }


def test_every_command_has_an_args_model():
    assert sorted(path for path, _ in _callbacks(cli.app)) == sorted(ARGS)


@pytest.mark.parametrize("path", sorted(ARGS), ids=" ".join)
def test_args_model_fields_are_the_command_parameters(path):
    func = dict(_callbacks(cli.app))[path]
    params = _parameters(func)
    fields = ARGS[path].model_fields
    assert list(fields) == list(params), path  # the same names, in the same order
    for name, tp in params.items():
        assert fields[name].annotation == tp, (path, name)
    cfg = ARGS[path].model_config
    assert cfg.get("frozen") is True
    assert cfg.get("extra") == "forbid"


def _required_args(cmd, params) -> list[str]:
    """Placeholder values for the required parameters of a click command."""
    args: list[str] = []
    for param in cmd.params:
        if param.required:
            value = "1" if params[param.name] in (float, int) else "x"
            args += [value] if param.param_type_name == "argument" else [param.opts[0], value]
    return args


@pytest.mark.parametrize("path", sorted(ARGS), ids=" ".join)
def test_each_command_resolves_its_config_with_its_model(path, tmp_path, capsys):
    cmd = typer.main.get_command(cli.app)
    for name in path:
        cmd = cmd.commands[name]
    cfg = tmp_path / "c.toml"
    cfg.write_text("not_an_option = 1\n")
    required = _required_args(cmd, _parameters(dict(_callbacks(cli.app))[path]))
    rc, out, err = _run([*path, *required, "--config", str(cfg)], capsys)
    assert rc == 2, err
    assert out == ""
    assert "key 'not_an_option': Extra inputs are not permitted" in err
    assert err.endswith(f"valid keys: {sorted(ARGS[path].model_fields)}\n")


def test_a_flag_the_model_does_not_take_is_a_one_line_error(monkeypatch, capsys):
    """A typer parameter wider than its model field (a drift the signature test guards
    against) still ends in one line naming the option, exit 2, not a traceback."""

    class NarrowArgs(CommandArgs):
        """``count`` must be a positive int here, typer lets any int through."""

        count: Annotated[int, pydantic.Field(gt=0)]

    app = typer.Typer()

    @app.command("narrow")
    def narrow(
        ctx: typer.Context,
        count: Annotated[int, typer.Option()] = 1,
        config: ConfigOpt = None,
        json_out: JsonOpt = False,
    ) -> None:
        a = resolve_config(ctx, config, NarrowArgs)
        emit({"count": a.count}, json_out)

    @app.command("noop")  # two commands: a group, "narrow" is a subcommand
    def noop() -> None:
        """Nothing."""

    monkeypatch.setattr(cli, "app", app)
    rc, _, err = _run(["narrow", "--count", "-3"], capsys)
    assert rc == 2
    assert err.count("\n") == 1
    assert "--count: Input should be greater than 0 (got -3)" in err
    assert "Traceback" not in err
