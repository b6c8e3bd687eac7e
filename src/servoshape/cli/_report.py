"""``servoshape report --plant FILE --out DIR``: every method on one drive, as a page."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from .._io import write_json
from ..errors import ParameterError
from ._common import ConfigOpt, JsonOpt, emit, resolve_config


def report_cmd(
    ctx: typer.Context,
    plant: Annotated[
        str | None, typer.Option("--plant", help="Plant file (.toml/.json) or built-in name.")
    ] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Directory for the report.")] = None,
    distance: Annotated[
        float | None,
        typer.Option("--distance", help="Seek length, output units (default 1000 bands)."),
    ] = None,
    settle_band: Annotated[
        float | None,
        typer.Option("--settle-band", help="Settle half-width (default: the plant's)."),
    ] = None,
    quick: Annotated[bool, typer.Option("--quick", help="Fewer variants and filters.")] = False,
    json_out: JsonOpt = False,
    config: ConfigOpt = None,
) -> None:
    """Compare every method on one drive (plant file) and write DIR/report.html + summary.json."""
    from ..plants import resolve_plant
    from ..report import build_report
    from ..studies.drive import run_drive

    p = resolve_config(ctx, config, report_cmd)
    missing = [f"--{k}" for k in ("plant", "out") if p[k] is None]
    if missing:
        msg = f"report needs {' and '.join(missing)}; e.g. --plant drive.toml --out report"
        raise ParameterError(msg)
    root = Path(p["out"])
    if root.exists() and not root.is_dir():
        msg = f"--out must be a directory; got the file {str(root)!r}; pass a directory"
        raise ParameterError(msg)
    drive = resolve_plant(str(p["plant"]))
    summary = run_drive(
        drive,
        root / drive.name,
        distance=p["distance"],
        settle_band=p["settle_band"],
        quick=bool(p["quick"]),
    )
    page = build_report(
        root,
        command=f"servoshape report --plant {p['plant']} --out {root}",
        title=f"servoshape report: {drive.name}",
    )
    top: dict[str, Any] = {
        "plant": drive.name,
        "report": str(page),
        "summary": str(root / drive.name / "summary.json"),
        "bound_settle_ms": summary["bound_settle_ms"],
        "rows": summary["rows"],
        "units": summary["units"],
    }
    write_json(root / "summary.json", top)

    def human() -> None:
        from rich.console import Console

        con = Console()
        unit = drive.units.get("output", "")
        con.print(
            f"{drive.name}: {summary['distance']:g} {unit} seek, bound "
            f"{summary['bound_settle_ms']:.4g} ms; wrote {page}"
        )

    emit(top, bool(p["json_out"]), human)


def register(app: typer.Typer) -> None:
    """Add the ``report`` command to ``app``."""
    app.command("report")(report_cmd)
