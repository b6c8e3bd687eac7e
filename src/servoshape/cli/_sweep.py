"""``servoshape sweep``, ``sweep-status``, ``sweep-export``: parameter sweeps on dask."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from ..errors import ParameterError
from ._common import ConfigOpt, JsonOpt, echo_err, emit, resolve_config

__all__ = ["register"]


def _table(title: str, data: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=title, show_header=False)
    t.add_column("key", style="bold")
    t.add_column("value")
    for k, v in data.items():
        t.add_row(k, f"{v:.3f}" if isinstance(v, float) else str(v))
    Console().print(t)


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
        typer.Option("--resume", help="Continue an existing store; only missing tasks run."),
    ] = False,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Result store directory (default: [sweep] store)."),
    ] = None,
    progress: Annotated[
        bool, typer.Option("--progress/--no-progress", help="Progress bar on stderr.")
    ] = True,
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
    """Run a parameter sweep; every finished task is stored at once (resumable)."""
    from ..sweep import load_config, run_sweep

    p = resolve_config(ctx, config, sweep)
    if p["workers"] < 0:
        msg = f"--workers must be >= 0 (0 = serial in this process); got {p['workers']}"
        raise ParameterError(msg)
    cfg = load_config(p["spec"])
    res = run_sweep(
        cfg,
        store=p["out"],
        resume=p["resume"],
        scheduler=p["scheduler"],
        n_workers=p["workers"],
        progress=p["progress"],
        durable=p["fsync"],
    )
    data = res.to_dict()
    emit(data, p["json_out"], lambda: _table(f"sweep {res.name}", data))
    if res.n_failed or res.n_lost:
        echo_err(
            f"warning: {res.n_failed} tasks failed (stored with status 'error') and "
            f"{res.n_lost} were lost (worker died); `servoshape sweep {p['spec']} --resume` "
            "reruns both"
        )
        return 1
    return 0


def sweep_status(
    ctx: typer.Context,
    store: Annotated[Path, typer.Argument(help="Result store directory.")],
    json_out: JsonOpt = False,
    config: ConfigOpt = None,
) -> int:
    """Show how many tasks of a sweep store are done, failed or missing."""
    from ..sweep import store_status

    p = resolve_config(ctx, config, sweep_status)
    data = store_status(p["store"])
    emit(data, p["json_out"], lambda: _table(f"store {data['store']}", data))
    return 0


def sweep_export(
    ctx: typer.Context,
    store: Annotated[Path, typer.Argument(help="A finished 'profile' sweep store.")],
    out: Annotated[
        Path, typer.Option("--out", help="Seek-table file (.csv, .npz, .json or .h).")
    ] = Path("seek_table.csv"),
    variant: Annotated[
        int | None, typer.Option("--variant", help="Only this plant variant.")
    ] = None,
    json_out: JsonOpt = False,
    config: ConfigOpt = None,
) -> int:
    """Export a finished profile sweep as a seek table (one row per seek length)."""
    from ..sweep import export_seek_table, read_records

    p = resolve_config(ctx, config, sweep_export)
    path = export_seek_table(p["store"], p["out"], variant=p["variant"])
    rows = [r for r in read_records(p["store"]) if p["variant"] in (None, r["variant"])]
    data = {"out": str(path), "rows": len(rows)}
    emit(data, p["json_out"], lambda: _table("seek table", data))
    return 0


def register(app: typer.Typer) -> None:
    """Add ``sweep``, ``sweep-status`` and ``sweep-export`` to ``app``."""
    app.command("sweep")(sweep)
    app.command("sweep-status")(sweep_status)
    app.command("sweep-export")(sweep_export)
