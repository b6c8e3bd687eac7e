"""Shared pieces of the CLI: ``--json`` output, ``--config`` files, error helpers."""

from __future__ import annotations

import json
import sys
import tomllib
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import pydantic
import typer

from .._io import to_jsonable
from ..errors import ConfigError

__all__ = ["CLICK_ERRORS", "ConfigOpt", "JsonOpt", "echo_err", "emit", "resolve_config"]


def _click_errors() -> tuple[type[Exception], ...]:
    # typer >= 0.2x vendors click as typer._click; older versions use click itself.
    errs: list[type[Exception]] = []
    try:
        from typer._click.exceptions import ClickException as VendoredClickException

        errs.append(VendoredClickException)
    except ImportError:  # pragma: no cover - depends on the typer version
        pass
    try:
        import click

        errs.append(click.ClickException)
    except ImportError:  # pragma: no cover
        pass
    return tuple(errs)


CLICK_ERRORS = _click_errors()


def echo_err(message: str) -> None:
    """Print one line on stderr."""
    sys.stderr.write(message.rstrip("\n") + "\n")
    sys.stderr.flush()


JsonOpt = Annotated[bool, typer.Option("--json", help="Print machine-readable JSON.")]
ConfigOpt = Annotated[
    Path | None,
    typer.Option(
        "--config",
        help="TOML file with this command's options (CLI flags win).",
        exists=False,
        dir_okay=False,
    ),
]


def emit(data: Any, as_json: bool, human: Callable[[], None] | None = None) -> None:
    """Print ``data`` as JSON (``--json``) or call ``human()`` for the rich display."""
    if as_json or human is None:
        sys.stdout.write(json.dumps(to_jsonable(data)) + "\n")
        sys.stdout.flush()
    else:
        human()


def _strip(tp: Any) -> Any:
    if typing.get_origin(tp) is Annotated:
        return typing.get_args(tp)[0]
    return tp


def resolve_config(
    ctx: typer.Context,
    config: Path | None,
    func: Callable[..., Any],
    *,
    skip: tuple[str, ...] = ("config", "json_out", "ctx"),
) -> dict[str, Any]:
    """Merge a TOML config file into the command's parameters.

    Keys are option names (``a-max`` or ``a_max``).  The file is validated
    with a pydantic model built from ``func``'s annotations (unknown keys and
    wrong types are errors naming the key and the file).  Options given on
    the command line win over the file.

    Returns
    -------
    dict
        Parameter name -> value, every parameter of the command.
    """
    params = dict(ctx.params)
    if config is None:
        return params
    path = Path(config)
    if not path.is_file():
        msg = f"--config: file {str(path)!r} does not exist; pass a TOML file"
        raise ConfigError(msg)
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        msg = f"--config {path}: not valid TOML ({exc})"
        raise ConfigError(msg) from exc
    # a [command] table may hold the options, e.g. [profile]
    name = ctx.info_name or ""
    if name in raw and isinstance(raw[name], dict):
        raw = raw[name]
    hints = typing.get_type_hints(func, include_extras=True)
    fields: dict[str, Any] = {}
    for pname, tp in hints.items():
        if pname in skip or pname == "return" or pname not in params:
            continue
        base = _strip(tp)
        if base is typer.Context:
            continue
        fields[pname] = (base | None, None)
    model = pydantic.create_model(
        f"{name or 'command'}_config", __config__=pydantic.ConfigDict(extra="forbid"), **fields
    )
    data = {k.replace("-", "_"): v for k, v in raw.items()}
    try:
        validated = model(**data)
    except pydantic.ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(p) for p in err["loc"]) or "?"
        msg = (
            f"--config {path}: key {key!r}: {err['msg']} (got {err.get('input')!r}); "
            f"valid keys: {sorted(fields)}"
        )
        raise ConfigError(msg) from exc
    for key in data:
        source = ctx.get_parameter_source(key)
        # ParameterSource comes from click or typer's vendored copy: compare by name
        if source is None or getattr(source, "name", "") in ("DEFAULT", "DEFAULT_MAP"):
            params[key] = getattr(validated, key)
    return params
