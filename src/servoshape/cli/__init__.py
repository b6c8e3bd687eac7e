"""The ``servoshape`` command line (typer).

Each command group lives in its own module with a ``register(app)`` function;
this module only assembles them and turns every way a command can end into
one line on stderr and a documented exit status:

====  ==============================================================
code  meaning
====  ==============================================================
0     success; the result is feasible / valid
2     bad input (the line names the parameter or file), or a failed
      or infeasible result -- with ``--json`` the JSON is still
      printed on stdout (with ``"status"``), the exit status is the
      same as without ``--json``
1     internal error (``SERVOSHAPE_DEBUG=1`` re-raises it with its
      traceback)
130   interrupted (Ctrl-C / SIGINT)
143   terminated (SIGTERM)
====  ==============================================================

Output files are all-or-nothing: every command runs inside
:func:`servoshape._io.staged_outputs`, and its files (``--out``, ``--plot``)
are committed only when it ends with status 0 -- a bad input, an error, an
interrupt or a result the command calls failed (unstable, infeasible,
unverified) leaves none of its outputs behind.  Sweeps and reports write
through :func:`servoshape._io.unstaged` (a sweep's stored parts persist; a
report reads back what it wrote).
"""

from __future__ import annotations

import errno
import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any, NoReturn

import typer

from .._io import OutputSet, staged_outputs
from ..errors import ServoshapeError
from . import (
    _compare,
    _identify,
    _loopshape,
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
from ._common import (
    CLICK_ERRORS,
    ERR_LINES,
    EXIT_FAILED,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_TERMINATED,
    ResultFailed,
    Terminated,
    echo_err,
    ensure_encodable_streams,
    stdout_error,
)

__all__ = ["app", "main", "run"]

app = typer.Typer(
    name="servoshape",
    help="Vibration-free motion for precision servos: seek profiles, shape filters, "
    "closed-loop reference shaping, local loop shaping, on public HDD benchmark plants.\n\n"
    "Exit status: 0 success / feasible; 2 bad input or a failed / infeasible result "
    "(--json still prints the JSON, with its status); 1 internal error; "
    "130 interrupted (Ctrl-C); 143 terminated (SIGTERM).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    # help texts are plain: "[seek]", "[uncertainty]" name plant-file tables, not markup
    rich_markup_mode=None,
)

for _mod in (
    _plants,
    _simulate,
    _profile,
    _seek,
    _seek_table,
    _identify,
    _loopshape,
    _reproduce,
    _report,
    _compare,
    _population,
    _sweep,
):
    _mod.register(app)


_SIGNALLED: list[int] = []  # the signals received during the current command


def _on_sigterm(signum: int, frame: FrameType | None) -> None:
    _SIGNALLED.append(signum)
    raise Terminated


def _on_sigint(signum: int, frame: FrameType | None) -> None:
    _SIGNALLED.append(signum)
    raise KeyboardInterrupt


@contextmanager
def _signals_raise() -> Iterator[None]:
    """SIGTERM raises :class:`Terminated`, SIGINT ``KeyboardInterrupt``; both are recorded.

    Typer turns a ``KeyboardInterrupt`` into a quiet exit 130, so the record
    (not the exception) tells which signal ended the command.  Only in the
    main thread; a SIGINT that is ignored stays ignored.
    """
    _SIGNALLED.clear()
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous_term = signal.signal(signal.SIGTERM, _on_sigterm)
    previous_int = signal.getsignal(signal.SIGINT)
    if previous_int is signal.default_int_handler:
        signal.signal(signal.SIGINT, _on_sigint)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous_term)
        if previous_int is signal.default_int_handler:
            signal.signal(signal.SIGINT, previous_int)


_START = [0]  # ERR_LINES when the command started


def _interrupt_code(exc: BaseException | None = None, code: int | None = None) -> int:
    term = isinstance(exc, Terminated) or (
        exc is None and bool(_SIGNALLED) and _SIGNALLED[-1] == signal.SIGTERM
    )
    _SIGNALLED.clear()
    if ERR_LINES[0] != _START[0] and code is not None:
        return code  # the command said what happened (e.g. a sweep: what is stored)
    if term:
        echo_err("terminated")
        return EXIT_TERMINATED
    echo_err("interrupted")
    return EXIT_INTERRUPTED


def _cause(exc: BaseException) -> BaseException | None:
    seen: BaseException | None = exc.__cause__ or exc.__context__
    while seen is not None:
        if isinstance(seen, KeyboardInterrupt):
            return seen
        seen = seen.__cause__ or seen.__context__
    return None


def main(argv: list[str] | None = None) -> int:
    """Run the CLI and return its exit status (see the module docstring for the codes).

    Servoshape errors print one line (``error: ...``) and return 2, as does a
    failed result (:class:`~servoshape.cli._common.ResultFailed`); usage
    errors print typer's message and return its code; OS errors on a file
    print one line naming it and return 2; Ctrl-C returns 130 and SIGTERM
    143 with one line; any other failure prints one line and returns 1
    (``SERVOSHAPE_DEBUG=1`` re-raises it).
    """
    ensure_encodable_streams()
    try:
        with _signals_raise(), staged_outputs() as files:
            code = _run(argv)
            return _commit(files) if code == 0 else code  # a failed command leaves no file
    except KeyboardInterrupt as exc:  # a signal that arrived outside the command
        return _interrupt_code(exc)


def run() -> NoReturn:
    """The ``servoshape`` console script: run :func:`main` and end the process with its code.

    A command ended by SIGINT / SIGTERM (130 / 143) ends the process at once
    (``os._exit``, after flushing stdout, stderr and logging) instead of through the
    interpreter's teardown of every imported module, which alone takes 0.3-0.9 s on a
    loaded machine: a signal ends any command within 1 s.  Nothing is lost by it: the
    one line is printed, an interrupted command has discarded its staged outputs,
    and a sweep has stored its parts, released its lock and stopped its workers,
    all before :func:`main` returns.  Other exit codes end the process normally.
    """
    code = main()
    if code in (EXIT_INTERRUPTED, EXIT_TERMINATED):
        import logging

        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass  # a closed or broken stream: nothing more can be said
        logging.shutdown()
        os._exit(code)
    sys.exit(code)


def _commit(files: OutputSet) -> int:
    """Commit the files a successful command staged (every ``--out``); 2 if that fails."""
    try:
        files.commit()
    except ServoshapeError as exc:
        echo_err(f"error: {exc}")
        return EXIT_FAILED
    return 0


# (app, its registered commands and groups) -> its click command; see _command
_COMMAND: dict[str, tuple[Any, int, int, Any]] = {}


def _command() -> Any:
    """The click command of :data:`app`, built once per process.

    ``app(...)`` (typer's ``__call__``) rebuilds it from the type hints of
    every command on each call: about 50 ms, most of an in-process
    :func:`main` that stops at a bad option (the test suite makes hundreds of
    such calls).  The click command is reusable (click makes a new context
    per call); it is rebuilt when ``app`` is another object or has gained a
    command.  Typer's ``__call__`` adds nothing else here: with
    ``pretty_exceptions_enable=False`` its exception hook is Python's own.
    """
    key = (app, len(app.registered_commands), len(app.registered_groups))
    hit = _COMMAND.get("app")
    if hit is None or hit[:3] != key:
        hit = (*key, typer.main.get_command(app))
        _COMMAND["app"] = hit
    return hit[3]


def _run(argv: list[str] | None) -> int:
    result: Any = None
    _START[0] = ERR_LINES[0]
    try:
        result = _command()(args=argv, standalone_mode=False)
    except ResultFailed as exc:
        echo_err(f"error: {exc}")
        return exc.code
    except ServoshapeError as exc:
        echo_err(f"error: {exc}")
        return EXIT_FAILED
    except typer.Exit as exc:
        interrupt = _cause(exc)
        if interrupt is not None or _SIGNALLED:  # typer turns KeyboardInterrupt into Exit(130)
            return _interrupt_code(interrupt, int(getattr(exc, "exit_code", 0) or 0) or None)
        return int(getattr(exc, "exit_code", 0) or 0)
    except typer.Abort as exc:
        return _interrupt_code(_cause(exc))
    except CLICK_ERRORS as exc:
        # one line: click's message (names the option), no usage block
        text = exc.format_message()  # type: ignore[attr-defined]
        ctx = getattr(exc, "ctx", None)
        where = f" (see {ctx.command_path} --help)" if ctx is not None else ""
        echo_err(f"error: {text}{where}")
        return int(getattr(exc, "exit_code", 2))
    except KeyboardInterrupt as exc:
        return _interrupt_code(exc)
    except OSError as exc:
        if os.environ.get("SERVOSHAPE_DEBUG"):
            raise
        from .._io import os_error_message

        if exc.filename is not None:
            echo_err(f"error: {os_error_message(exc.filename, exc, 'use')}")
            return EXIT_FAILED
        if exc.errno in (errno.EPIPE, errno.ENOSPC, errno.EDQUOT):  # stdout, outside emit
            echo_err(f"error: {stdout_error(exc)}")
            return EXIT_FAILED
        echo_err(f"error: {type(exc).__name__}: {exc} (set SERVOSHAPE_DEBUG=1 for a traceback)")
        return EXIT_INTERNAL
    except Exception as exc:
        if os.environ.get("SERVOSHAPE_DEBUG"):
            raise
        text = " ".join(str(exc).split())
        echo_err(f"error: {type(exc).__name__}: {text} (set SERVOSHAPE_DEBUG=1 for a traceback)")
        return EXIT_INTERNAL
    if _SIGNALLED or result == EXIT_INTERRUPTED:  # typer swallowed a KeyboardInterrupt
        return _interrupt_code(None, result if isinstance(result, int) and result else None)
    return result if isinstance(result, int) else 0
