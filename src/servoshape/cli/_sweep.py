"""``servoshape sweep``, ``sweep-status``, ``sweep-export``: parameter sweeps on dask."""

from __future__ import annotations

import shlex
import signal
from pathlib import Path
from typing import Annotated, Any

import typer

from ..errors import ParameterError
from ._common import CommandArgs, ConfigOpt, JsonOpt, echo_err, emit, resolve_config

__all__ = ["register"]


def _table(title: str, data: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=title, show_header=False)
    t.add_column("key", style="bold")
    t.add_column("value")
    for k, v in data.items():
        if isinstance(v, list):
            v = ", ".join(str(x) for x in v) or "-"
        t.add_row(k, f"{v:.3f}" if isinstance(v, float) else str(v))
    Console().print(t)


class SweepArgs(CommandArgs):
    """The options of ``servoshape sweep`` (flags and ``--config`` keys)."""

    spec: Path
    scheduler: str | None
    workers: int
    resume: bool
    force_new: bool
    out: Path | None
    progress: bool | None
    scheduler_timeout: float
    fsync: bool


def sweep(
    ctx: typer.Context,
    spec: Annotated[
        Path,
        typer.Argument(help="Sweep TOML file ([sweep] name/kind/seed/store, [grid], [options])."),
    ],
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            help="Address of a running dask scheduler (tcp://host:port) or its scheduler "
            "file; default: a local cluster.",
        ),
    ] = None,
    workers: Annotated[
        int,
        typer.Option(
            "--workers",
            help="Local-cluster worker processes (1 thread each); 0 runs serially in process.",
        ),
    ] = 2,
    resume: Annotated[
        bool,
        typer.Option(
            "--resume",
            help="Continue an existing store made with the same configuration; only missing, "
            "failed and damaged tasks run (damaged parts are moved to STORE/quarantine).",
        ),
    ] = False,
    force_new: Annotated[
        bool,
        typer.Option(
            "--force-new",
            help="Replace an existing store (atomically) and start over.",
        ),
    ] = False,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Result store directory (default: [sweep] store)."),
    ] = None,
    progress: Annotated[
        bool | None,
        typer.Option(
            "--progress/--no-progress",
            help="Progress bar on stderr (default: when stderr is a terminal and not --json).",
        ),
    ] = None,
    scheduler_timeout: Annotated[
        float,
        typer.Option("--scheduler-timeout", help="Seconds to wait for --scheduler to answer."),
    ] = 20.0,
    fsync: Annotated[
        bool,
        typer.Option(
            "--fsync/--no-fsync",
            help="fsync each stored result (power-loss safe); --no-fsync is still safe "
            "against a killed sweep and faster for short tasks.",
        ),
    ] = True,
    json_out: JsonOpt = False,
    config: ConfigOpt = None,
) -> int:
    """Run a parameter sweep; every finished task is stored at once (resumable).

    Exit status: 0 all tasks stored ok, 1 some failed or were lost, 2 a bad
    sweep file or store (one line on stderr), 130 / 143 stopped by SIGINT /
    SIGTERM (every finished task stored; --resume finishes the sweep).
    """
    from ..sweep import SweepInterrupted, load_config, run_sweep

    a = resolve_config(ctx, config, SweepArgs)
    if a.workers < 0:
        msg = f"--workers must be >= 0 (0 = serial in this process); got {a.workers}"
        raise ParameterError(msg)
    if a.resume and a.force_new:
        msg = "--resume and --force-new exclude each other: continue the store or replace it"
        raise ParameterError(msg)
    cfg = load_config(a.spec)
    again = f"servoshape sweep {shlex.quote(str(a.spec))}"
    if a.out is not None:
        again += f" --out {shlex.quote(str(a.out))}"
    try:
        res = run_sweep(
            cfg,
            store=a.out,
            resume=a.resume,
            force_new=a.force_new,
            scheduler=a.scheduler,
            n_workers=a.workers,
            progress=a.progress is not False and not json_out,
            durable=a.fsync,
            timeout=a.scheduler_timeout,
        )
    except SweepInterrupted as exc:
        name = signal.Signals(exc.signum).name
        if exc.n_stored >= exc.n_tasks:
            echo_err(
                f"interrupted by {name}: all {exc.n_tasks} tasks stored in {exc.store}; "
                "the sweep is complete (sweep-status shows it)"
            )
        else:
            echo_err(
                f"interrupted by {name}: {exc.n_stored} of {exc.n_tasks} tasks stored in "
                f"{exc.store}; `{again} --resume` finishes it"
            )
        raise typer.Exit(exc.exit_code) from None
    data = res.to_dict()
    emit(data, json_out, lambda: _table(f"sweep {res.name}", data))
    if res.quarantined:
        echo_err(
            f"warning: {len(res.quarantined)} damaged parts moved to {res.store / 'quarantine'} "
            f"and recomputed: {', '.join(Path(q).name for q in res.quarantined)}"
        )
    for note in res.notes:
        echo_err(f"warning: {note}")
    if res.n_failed or res.n_lost:
        echo_err(
            f"warning: {res.n_failed} tasks failed (stored with status 'error') and "
            f"{res.n_lost} were lost (worker died); `{again} --resume` reruns both"
        )
        return 1
    return 0


class SweepStatusArgs(CommandArgs):
    """The options of ``servoshape sweep-status`` (flags and ``--config`` keys)."""

    store: Path


def sweep_status(
    ctx: typer.Context,
    store: Annotated[Path, typer.Argument(help="Result store directory.")],
    json_out: JsonOpt = False,
    config: ConfigOpt = None,
) -> int:
    """Show how many tasks of a sweep store are done, failed, missing or damaged."""
    from ..sweep import store_status

    a = resolve_config(ctx, config, SweepStatusArgs)
    data = store_status(a.store)
    emit(data, json_out, lambda: _table(f"store {data['store']}", data))
    return 0


class SweepExportArgs(CommandArgs):
    """The options of ``servoshape sweep-export`` (flags and ``--config`` keys)."""

    store: Path
    out: Path
    variant: int | None
    partial: bool


def sweep_export(
    ctx: typer.Context,
    store: Annotated[Path, typer.Argument(help="A finished 'profile' sweep store.")],
    out: Annotated[
        Path, typer.Option("--out", help="Seek-table file (.csv, .npz, .json or .h).")
    ] = Path("seek_table.csv"),
    variant: Annotated[
        int | None, typer.Option("--variant", help="Only this plant variant.")
    ] = None,
    partial: Annotated[
        bool,
        typer.Option(
            "--partial",
            help="Export the finished tasks of an incomplete store (missing, failed and "
            "damaged tasks left out) instead of refusing it.",
        ),
    ] = False,
    json_out: JsonOpt = False,
    config: ConfigOpt = None,
) -> int:
    """Export a finished profile sweep as a seek table (one row per seek length).

    Only results of the store's own configuration (its fingerprint) are
    read; a store with missing, failed or damaged tasks is refused unless
    --partial.
    """
    from ..sweep.export import write_seek_table

    a = resolve_config(ctx, config, SweepExportArgs)
    path, n_rows, st = write_seek_table(a.store, a.out, variant=a.variant, partial=a.partial)
    data = {
        "out": str(path),
        "rows": n_rows,
        "complete": st["complete"],
        "n_missing": st["n_missing"],
        "n_failed": st["n_failed"],
        "n_damaged": st["n_damaged"],
        "fingerprint": st["digest"],
    }
    emit(data, json_out, lambda: _table("seek table", data))
    return 0


def register(app: typer.Typer) -> None:
    """Add ``sweep``, ``sweep-status`` and ``sweep-export`` to ``app``."""
    app.command("sweep")(sweep)
    app.command("sweep-status")(sweep_status)
    app.command("sweep-export")(sweep_export)
