"""``servoshape reproduce``: run the paper reproductions and write the HTML report."""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Annotated

import typer

from .._io import unstaged
from ..studies.runner import run_studies
from ._common import CommandArgs, ConfigOpt, JsonOpt, echo_err, emit, resolve_config

__all__ = ["register", "run_studies"]


def _command_line(names: list[str], out: Path, quick: bool) -> str:
    args = ["servoshape", "reproduce", *names, "--out", str(out)]
    if quick:
        args.append("--quick")
    return shlex.join(args)


class ReproduceArgs(CommandArgs):
    """The options of ``servoshape reproduce`` (flags and ``--config`` keys)."""

    study: list[str]
    out: Path
    quick: bool


def register(app: typer.Typer) -> None:
    """Add ``reproduce`` to ``app``."""

    @app.command("reproduce")
    def reproduce(
        ctx: typer.Context,
        study: Annotated[
            list[str],
            typer.Argument(
                help="Study to run: zhou2005, boettcher2012, chen2013 (any registered study) "
                "or 'all' (registry order).  Several names may be given.",
                show_default=False,
            ),
        ],
        out: Annotated[
            Path,
            typer.Option(
                "--out", "-o", help="Results directory (DIR/NAME/ per study, DIR/report.html)."
            ),
        ] = Path("results"),
        quick: Annotated[
            bool, typer.Option("--quick", help="Small grids and short horizons (smoke test).")
        ] = False,
        json_out: JsonOpt = False,
        config: ConfigOpt = None,
    ) -> None:
        """Run paper reproductions into DIR and write DIR/report.html.

        Each study writes DIR/NAME/summary.json, its figures (PNG) and data
        (CSV).  The report is rebuilt from every summary in DIR, earlier runs
        included.  A failing study is recorded as failed, the others still
        run, and the command exits with status 1.
        """
        a = resolve_config(ctx, config, ReproduceArgs)
        names = list(a.study)
        out_dir = Path(a.out)
        is_quick = bool(a.quick)
        with unstaged():  # each study's files persist; the report reads them back
            result = run_studies(
                names, out_dir, quick=is_quick, command=_command_line(names, out_dir, is_quick)
            )

        def human() -> None:
            from rich.console import Console
            from rich.table import Table

            table = Table(title=f"servoshape reproduce → {result['out']}")
            for col in ("study", "status", "time (s)", "summary"):
                table.add_column(col)
            for name, row in result["studies"].items():
                mark = "[green]ok[/]" if row["status"] == "ok" else "[red]failed[/]"
                table.add_row(name, mark, f"{row['elapsed_s']:.1f}", row["summary"])
            console = Console()
            console.print(table)
            console.print(f"report: {result['report']}", markup=False, highlight=False)

        emit(result, json_out, human)
        failed = {n: r for n, r in result["studies"].items() if r["status"] != "ok"}
        if failed:
            echo_err(
                f"error: {len(failed)} of {len(result['studies'])} studies failed: "
                + "; ".join(f"{n} ({r.get('error', '')})" for n, r in failed.items())
            )
            raise typer.Exit(code=1)
