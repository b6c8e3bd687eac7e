"""Shared pieces of the CLI: ``--json`` output, exit status, ``--config`` files, errors.

Exit status
-----------
Every command ends with one of these codes (:data:`EXIT_CODES`), with or
without ``--json``:

====  ===========================================================
code  meaning
====  ===========================================================
0     success; the result is feasible / valid
2     bad input (one line on stderr naming the parameter or file),
      or the command ran but its result failed (infeasible seek,
      ...): with ``--json`` the JSON is still printed, with
      ``"status"``, and the reason goes to stderr in one line
1     internal error (a bug; ``SERVOSHAPE_DEBUG=1`` shows the traceback)
130   interrupted (Ctrl-C, SIGINT)
143   terminated (SIGTERM)
====  ===========================================================

A command reports a failed result with ``emit(data, as_json, human, ok=False,
failure="why")``: the data are printed as usual, then :class:`ResultFailed`
is raised, which :func:`servoshape.cli.main` turns into the one-line reason
and the exit code.  Outputs (``--out``, ``--plot``) are written only for a
result that succeeded: :func:`servoshape.cli.main` runs every command inside
:func:`servoshape._io.staged_outputs`, so every file written through
:mod:`servoshape._io` (``export_arrays``, firmware headers, ``write_json``,
figures) is staged and committed only when the command ends with status 0.
A command still should not build outputs for a result it calls failed (no
firmware for an unstable loop); files that must persist at once (sweep
parts, reports read back) go through :func:`servoshape._io.unstaged`.
Errors writing standard output (a full disk, a closed pipe) are one line
(:func:`stdout_error`), exit 2.
"""

from __future__ import annotations

import codecs
import contextlib
import functools
import json
import math
import sys
import tomllib
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import pydantic
import typer

from .._io import read_text, to_jsonable
from ..errors import ConfigError, ParameterError, PathError

__all__ = [
    "CLICK_ERRORS",
    "EXIT_CODES",
    "EXIT_FAILED",
    "EXIT_INTERNAL",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_TERMINATED",
    "GENERIC_PARAMS",
    "CommandArgs",
    "ConfigOpt",
    "JsonOpt",
    "LineOptions",
    "ResultFailed",
    "Terminated",
    "check_band_below_distance",
    "check_line_options",
    "check_seed",
    "echo_err",
    "emit",
    "ensure_encodable_streams",
    "resolve_config",
    "stdout_error",
]

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_FAILED = 2
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143

EXIT_CODES: dict[int, str] = {
    EXIT_OK: "success: the result is feasible / valid",
    EXIT_FAILED: "bad input, or a failed / infeasible result (JSON still printed with status)",
    EXIT_INTERNAL: "internal error (SERVOSHAPE_DEBUG=1 shows the traceback)",
    EXIT_INTERRUPTED: "interrupted (Ctrl-C / SIGINT)",
    EXIT_TERMINATED: "terminated (SIGTERM)",
}


class ResultFailed(Exception):
    """A command ran but its result is a failure; ``main`` prints ``message`` and exits ``code``.

    Parameters
    ----------
    message : str
        One line: what failed and the fix.
    code : int, optional
        Exit status (default :data:`EXIT_FAILED`, the same as a bad input).
    data : object, optional
        The result that was printed (for callers of the command functions).
    """

    def __init__(self, message: str, *, code: int = EXIT_FAILED, data: Any = None) -> None:
        super().__init__(message)
        self.code = int(code)
        self.data = data


class Terminated(KeyboardInterrupt):
    """Raised by the SIGTERM handler of :func:`servoshape.cli.main` (exit 143).

    A ``KeyboardInterrupt`` subclass so that every clean-up written for
    Ctrl-C also runs on SIGTERM.
    """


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


ERR_LINES = [0]  # lines written by echo_err (main prints no second line after an interrupt)


def echo_err(message: str) -> None:
    """Print ``message`` on stderr as one line (inner line breaks become spaces)."""
    ERR_LINES[0] += 1
    sys.stderr.write(" ".join(message.split("\n")).rstrip() + "\n")
    sys.stderr.flush()


SEED_MAX = 2**32 - 1  # numpy's legacy seeds and SeedSequence words are 32-bit


@typing.overload
def check_seed(option: str, value: int, *, offsets: int = 0) -> int: ...


@typing.overload
def check_seed(option: str, value: object, *, offsets: int = 0) -> int | None: ...


def check_seed(option: str, value: object, *, offsets: int = 0) -> int | None:
    """An integer seed in ``0 .. 2**32 - 1 - offsets`` (``None`` passes: a fresh seed).

    ``offsets`` reserves room for the derived seeds ``seed + 1 .. seed + offsets``.

    Raises
    ------
    ParameterError
        Naming ``option``, the range and the value received.

    Examples
    --------
    >>> check_seed("--seed", 7)
    7
    """
    if value is None:
        return None
    top = SEED_MAX - int(offsets)
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= top:
        msg = (
            f"{option} must be an integer seed in 0..{top}"
            + (f" (seed + {offsets} is used too)" if offsets else "")
            + f"; got {value!r}; e.g. {option} 0"
        )
        raise ParameterError(msg)
    return int(value)


def check_band_below_distance(band: Any, distance: Any, *, source: str = "--settle-band") -> None:
    """Refuse a settle band at least as wide as the seek (it starts settled: nothing to show).

    Both in output units; ``source`` names where the band came from (the
    option, or the plant's ``[seek]`` settings).  Non-finite or non-positive
    values are left to the commands' own checks.

    Raises
    ------
    ParameterError
        When ``band >= |distance|``.

    Examples
    --------
    >>> check_band_below_distance(0.1, 2e4)
    """
    try:
        b, d = float(band), abs(float(distance))
    except (TypeError, ValueError):
        return
    if math.isfinite(b) and math.isfinite(d) and b > 0 and d > 0 and not b < d:
        msg = (
            f"{source} {b:g} must be smaller than the seek --distance {d:g} (a seek that "
            "starts inside its settle band has nothing to settle); pass a narrower "
            "--settle-band or a longer --distance"
        )
        raise ParameterError(msg)


JsonOpt = Annotated[bool, typer.Option("--json", help="Print machine-readable JSON.")]


def plant_option(help: str = "Built-in plant name or plant file (.toml/.json).") -> Any:
    """The one ``--plant`` option (a command may say what it does with the plant)."""
    return typer.Option("--plant", help=help)


PlantOpt = Annotated[str | None, plant_option()]
# the margin of the robust and drive-line designs (seek, seek-table, report)
TightenOpt = Annotated[
    float,
    typer.Option(
        "--tighten", help="Band fraction kept as margin by --robust/--uncertainty, [0, 1)."
    ),
]
DrawSeedOpt = Annotated[int, typer.Option("--seed", help="Seed of the drawn drives.")]
# the drawn-drive verifications on dask (population, seek/seek-table --uncertainty)
WorkersOpt = Annotated[
    int,
    typer.Option(
        "--workers", help="Local dask worker processes for the drawn-drive verification (1: none)."
    ),
]
SchedulerOpt = Annotated[
    str | None,
    typer.Option("--scheduler", help="dask scheduler address (instead of a local cluster)."),
]
ConfigOpt = Annotated[
    Path | None,
    typer.Option(
        "--config",
        help="TOML file with this command's options (CLI flags win).",
        exists=False,
        dir_okay=False,
    ),
]


def emit(
    data: Any,
    as_json: bool,
    human: Callable[[], None] | None = None,
    *,
    ok: bool = True,
    failure: str | None = None,
    code: int = EXIT_FAILED,
) -> None:
    """Print ``data`` as JSON (``--json``) or call ``human()``; raise if the result failed.

    Parameters
    ----------
    data : object
        The command's result.  A failed result's dict without a ``"status"``
        key gets ``"status": "failed"``.
    as_json : bool
        Print JSON on stdout instead of calling ``human``.
    human : callable, optional
        The rich display.
    ok : bool, optional
        False for a failed or infeasible result: after printing,
        :class:`ResultFailed` (``failure``, ``code``) is raised, so the exit
        status is the same with and without ``--json``.
    failure : str, optional
        One-line reason printed on stderr when ``ok`` is False.
    code : int, optional
        Exit status of a failed result.

    Raises
    ------
    ResultFailed
        When ``ok`` is False.
    """
    if not ok and isinstance(data, dict) and "status" not in data:
        data = {**data, "status": "failed"}
    try:
        if as_json or human is None:
            sys.stdout.write(json.dumps(to_jsonable(data)) + "\n")
        else:
            human()
        sys.stdout.flush()
    except OSError as exc:  # a full disk or a closed pipe behind stdout
        raise stdout_error(exc) from exc
    if not ok:
        raise ResultFailed(failure or "the result failed (see its status)", code=code, data=data)


def stdout_error(exc: OSError) -> PathError:
    """The one-line error for a failed write on standard output (ENOSPC, EPIPE, EIO).

    Standard output is pointed at ``/dev/null`` afterwards, so that the
    interpreter's final flush cannot print a second error.
    """
    import errno
    import os

    from .._io import os_error_message

    with contextlib.suppress(OSError, ValueError, AttributeError):
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, sys.stdout.fileno())
        os.close(null)
    if exc.errno == errno.EPIPE:
        text = (
            "cannot write standard output: the reading end of the pipe was closed; "
            "read the whole output or write it to a file (--out / > FILE)"
        )
    else:
        text = os_error_message("standard output", exc).replace(
            "choose a writable path", "redirect the output elsewhere"
        )
    return PathError(text, path="<stdout>")


_ASCII = {
    "\u00b5": "u",  # micro sign
    "\u03bc": "u",
    "\u03c3": "sigma",
    "\u00b1": "+-",
    "\u2192": "->",
    "\u2190": "<-",
    "\u2264": "<=",
    "\u2265": ">=",
    "\u2248": "~",
    "\u00d7": "x",
    "\u2212": "-",
    "\u2013": "-",
    "\u2014": "--",
    "\u2026": "...",
    "\u00b0": "deg",
    "\u03b6": "zeta",
    "\u03c9": "omega",
    "\u0394": "Delta",
    "\u03b4": "delta",
    "\u03b1": "alpha",
    "\u2022": "*",
}
_ERRORS = "servoshape-ascii"


def _ascii_fallback(exc: UnicodeError) -> tuple[str, int]:
    if not isinstance(exc, UnicodeEncodeError):
        raise exc
    text = exc.object[exc.start : exc.end]
    return "".join(_ASCII.get(ch, "?") for ch in text), exc.end


codecs.register_error(_ERRORS, _ascii_fallback)


def ensure_encodable_streams() -> None:
    """Let stdout/stderr print servoshape's symbols (µ, σ, ±, →) under any locale.

    A stream whose encoding cannot encode them (``LC_ALL=C`` with UTF-8 mode
    off: ASCII) is reconfigured to write ASCII spellings (``u``, ``sigma``,
    ``+-``, ``->``) instead of raising ``UnicodeEncodeError``.
    """
    for stream in (sys.stdout, sys.stderr):
        enc = getattr(stream, "encoding", None) or "ascii"
        try:
            "\u00b5\u03c3\u00b1\u2192\u2500".encode(enc)
        except (UnicodeEncodeError, LookupError):
            reconfigure = getattr(stream, "reconfigure", None)
            if reconfigure is not None:
                try:
                    reconfigure(errors=_ERRORS)
                except (ValueError, OSError):  # pragma: no cover - exotic streams
                    pass


class CommandArgs(pydantic.BaseModel):
    """Base of every command's argument model (frozen; unknown fields are errors)."""

    model_config = pydantic.ConfigDict(frozen=True, extra="forbid")


ArgsT = TypeVar("ArgsT", bound=pydantic.BaseModel)

# the parameters every command has and no --config file sets (handled by the command itself)
GENERIC_PARAMS = ("config", "json_out", "ctx")


@functools.cache
def _file_model(model: type[pydantic.BaseModel]) -> type[pydantic.BaseModel]:
    """The model a ``--config`` file is validated with: every field of ``model``, optional."""
    fields: dict[str, Any] = {}
    for name, info in model.model_fields.items():
        ann: Any = info.annotation
        fields[name] = (ann | None, None)
    return pydantic.create_model(
        f"{model.__name__}File", __config__=pydantic.ConfigDict(extra="forbid"), **fields
    )


def _read_config(ctx: typer.Context, path: Path) -> dict[str, Any]:
    """The options of a ``--config`` file (its ``[command]`` table if it has one), ``_`` keys."""
    if not path.exists():
        msg = f"--config: file {str(path)!r} does not exist; pass a TOML file"
        raise ConfigError(msg)
    text = read_text(path, what="--config", allow_empty=True)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = f"--config {path}: not valid TOML ({exc})"
        raise ConfigError(msg) from exc
    # a [command] table may hold the options, e.g. [profile]
    name = ctx.info_name or ""
    if name in raw and isinstance(raw[name], dict):
        raw = raw[name]
    return {k.replace("-", "_"): v for k, v in raw.items()}


def _config_error(path: Path, exc: pydantic.ValidationError, valid: list[str]) -> ConfigError:
    """The one-line error for a bad key of a ``--config`` file (key, file, valid keys)."""
    err = exc.errors()[0]
    key = ".".join(str(p) for p in err["loc"]) or "?"
    msg = (
        f"--config {path}: key {key!r}: {err['msg']} (got {err.get('input')!r}); "
        f"valid keys: {valid}"
    )
    return ConfigError(msg)


def _from_file(ctx: typer.Context, key: str) -> bool:
    """True when option ``key`` was not given on the command line (a file may set it)."""
    source = ctx.get_parameter_source(key)
    # ParameterSource comes from click or typer's vendored copy: compare by name
    return source is None or getattr(source, "name", "") in ("DEFAULT", "DEFAULT_MAP")


def resolve_config(
    ctx: typer.Context,
    config: Path | None,
    model: type[ArgsT],
    *,
    skip: tuple[str, ...] = GENERIC_PARAMS,
) -> ArgsT:
    """The command's arguments: its flags, with a TOML config file merged under them.

    Keys are option names (``a-max`` or ``a_max``), optionally in a table
    named after the command (``[profile]``).  The file is validated against
    the fields of ``model`` (unknown keys and wrong types are errors naming
    the key, the file and the valid keys).  Options given on the command
    line win over the file.

    Parameters
    ----------
    ctx : typer.Context
        The command's context (its parameters and where each came from).
    config : Path or None
        The ``--config`` file.
    model : type of pydantic.BaseModel
        The command's argument model (``SeekArgs``): one field per parameter
        of the command but ``skip``.
    skip : tuple of str, optional
        The command's parameters that are not fields of ``model``.

    Returns
    -------
    pydantic.BaseModel
        An instance of ``model``: the flags, the file's values where no flag was given.

    Raises
    ------
    ConfigError
        A missing file, invalid TOML, an unknown key or a value of the wrong type.
    """
    params = {k: v for k, v in ctx.params.items() if k not in skip}
    if config is not None:
        path = Path(config)
        data = _read_config(ctx, path)
        try:
            validated = _file_model(model)(**data)
        except pydantic.ValidationError as exc:
            raise _config_error(path, exc, sorted(model.model_fields)) from exc
        for key in data:
            if _from_file(ctx, key):
                params[key] = getattr(validated, key)
    try:
        return model.model_validate(params)
    except pydantic.ValidationError as exc:  # a flag's value the model does not take
        err = exc.errors()[0]
        key = str(err["loc"][0]) if err["loc"] else "?"
        msg = (
            f"--{key.replace('_', '-')}: {err['msg']} (got {err.get('input')!r}); "
            "see the command's --help for the values it takes"
        )
        raise ParameterError(msg) from exc


def check_tighten(tighten: Any) -> None:
    """Validate ``--tighten`` (the band fraction kept as margin by ``--robust``/``--uncertainty``).

    Raises
    ------
    ParameterError
        Naming the option, the rule and the value received.
    """
    ok = isinstance(tighten, float | int) and not isinstance(tighten, bool)
    if not (ok and 0.0 <= tighten < 1.0):
        msg = (
            f"--tighten must be a fraction in [0, 1) of the settle band; got {tighten!r}; "
            "e.g. --tighten 0.2 keeps a fifth of the band as margin"
        )
        raise ParameterError(msg)


class LineOptions(typing.Protocol):
    """The drive-line options of ``--uncertainty`` (``seek``, ``seek-table``)."""

    @property
    def plant(self) -> str | None: ...
    @property
    def drawn_drives(self) -> int: ...
    @property
    def seed(self) -> int: ...
    @property
    def required_yield(self) -> float: ...
    @property
    def scenarios(self) -> int: ...
    @property
    def rounds(self) -> int: ...
    @property
    def tighten(self) -> float: ...
    @property
    def workers(self) -> int: ...
    @property
    def scheduler(self) -> str | None: ...


def check_line_options(a: LineOptions, command: str) -> None:
    """Validate the drive-line options of ``--uncertainty`` (``seek``, ``seek-table``).

    Raises
    ------
    ParameterError
        Naming the option, the rule and the value received.
    """
    if a.plant is None:
        msg = (
            f"{command}: --uncertainty needs --plant FILE (a plant file with an [uncertainty] set)"
        )
        raise ParameterError(msg)
    rules = (
        ("--drawn-drives", a.drawn_drives,
         isinstance(a.drawn_drives, int) and 1 <= a.drawn_drives <= 100_000,
         "an integer in 1..100000"),
        ("--seed", a.seed, isinstance(a.seed, int) and 0 <= a.seed < 2**32,
         "an integer in 0..2^32-1"),
        ("--yield", a.required_yield, 0.0 < a.required_yield <= 1.0, "a fraction in (0, 1]"),
        ("--scenarios", a.scenarios,
         isinstance(a.scenarios, int) and 0 <= a.scenarios <= 10_000,
         "an integer in 0..10000"),
        ("--rounds", a.rounds, isinstance(a.rounds, int) and 1 <= a.rounds <= 20,
         "an integer in 1..20"),
        ("--workers", a.workers,
         isinstance(a.workers, int) and 1 <= a.workers <= 256,
         "an integer in 1..256 (dask worker processes; 1: in this process)"),
        ("--scheduler", a.scheduler,
         a.scheduler is None or bool(str(a.scheduler).strip()),
         "a dask scheduler address such as tcp://host:8786"),
    )  # fmt: skip
    check_tighten(a.tighten)
    for name, val, ok, rule in rules:
        if not ok:
            msg = f"{name} must be {rule}; got {val!r}"
            raise ParameterError(msg)
