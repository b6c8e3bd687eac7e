"""The ``servoshape`` command line (typer).

Each command group lives in its own module with a ``register(app)`` function;
this module only assembles them and turns servoshape errors into one-line
messages with a non-zero exit status.
"""

from __future__ import annotations

import os

import click
import typer

from ..errors import ServoshapeError
from . import _compare, _loopshape, _plants, _profile, _reproduce, _seek, _simulate, _sweep

__all__ = ["app", "main"]

app = typer.Typer(
    name="servoshape",
    help="Vibration-free motion for precision servos: seek profiles, shape filters, "
    "closed-loop reference shaping, local loop shaping, on public HDD benchmark plants.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

for _mod in (_plants, _simulate, _profile, _seek, _loopshape, _reproduce, _compare, _sweep):
    _mod.register(app)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; servoshape errors print one line and exit with status 2."""
    try:
        result = app(args=argv, standalone_mode=False)
    except ServoshapeError as exc:
        click.echo(f"error: {exc}", err=True)
        return 2
    except click.exceptions.Exit as exc:
        return int(exc.exit_code or 0)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        return 130
    except click.ClickException as exc:
        exc.show()
        return int(exc.exit_code or 0)
    except (OSError, ValueError, RuntimeError) as exc:
        if os.environ.get("SERVOSHAPE_DEBUG"):
            raise
        click.echo(
            f"error: {type(exc).__name__}: {exc} (set SERVOSHAPE_DEBUG=1 for a traceback)", err=True
        )
        return 1
    return result if isinstance(result, int) else 0
