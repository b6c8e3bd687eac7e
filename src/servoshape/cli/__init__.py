"""The ``servoshape`` command line (typer).

Each command group lives in its own module with a ``register(app)`` function;
this module only assembles them and turns servoshape errors into one-line
messages with a non-zero exit status.
"""

from __future__ import annotations

import os

import typer

from ..errors import ServoshapeError
from . import (
    _compare,
    _identify,
    _loopshape,
    _plants,
    _profile,
    _report,
    _reproduce,
    _seek,
    _seek_table,
    _simulate,
    _sweep,
)
from ._common import CLICK_ERRORS, echo_err

__all__ = ["app", "main"]

app = typer.Typer(
    name="servoshape",
    help="Vibration-free motion for precision servos: seek profiles, shape filters, "
    "closed-loop reference shaping, local loop shaping, on public HDD benchmark plants.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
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
    _sweep,
):
    _mod.register(app)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI and return its exit status.

    Servoshape errors print one line (``error: ...``) and return 2; usage
    errors print typer's message and return its code; any other failure
    prints one line and returns 1 (``SERVOSHAPE_DEBUG=1`` re-raises it).
    """
    try:
        result = app(args=argv, standalone_mode=False)
    except ServoshapeError as exc:
        echo_err(f"error: {exc}")
        return 2
    except typer.Exit as exc:
        return int(getattr(exc, "exit_code", 0) or 0)
    except typer.Abort:
        echo_err("aborted")
        return 130
    except CLICK_ERRORS as exc:
        exc.show()  # type: ignore[attr-defined]
        return int(getattr(exc, "exit_code", 2))
    except KeyboardInterrupt:
        echo_err("interrupted")
        return 130
    except Exception as exc:
        if os.environ.get("SERVOSHAPE_DEBUG"):
            raise
        echo_err(f"error: {type(exc).__name__}: {exc} (set SERVOSHAPE_DEBUG=1 for a traceback)")
        return 1
    return result if isinstance(result, int) else 0
