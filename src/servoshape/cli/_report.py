"""``servoshape report --plant FILE --out DIR``: every method on one drive, as a page."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from .._io import unstaged, write_json
from ..errors import ParameterError
from ._common import ConfigOpt, JsonOpt, check_band_below_distance, emit, resolve_config


def report_cmd(
    ctx: typer.Context,
    plant: Annotated[
        str | None, typer.Option("--plant", help="Plant file (.toml/.json) or built-in name.")
    ] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Directory for the report.")] = None,
    distance: Annotated[
        float | None,
        typer.Option("--distance", help="Seek length, output units (default: 1000 settle bands)."),
    ] = None,
    settle_band: Annotated[
        float | None,
        typer.Option(
            "--settle-band", help="Settle half-width (default: the plant's [seek] settings)."
        ),
    ] = None,
    frf: Annotated[
        list[Path] | None,
        typer.Option(
            "--frf", help="Measured FRF table (CSV) the plant was fitted to; repeat per file."
        ),
    ] = None,
    band: Annotated[
        list[float] | None,
        typer.Option(
            "--band", help="Loop-shaping band centre in Hz; repeat (default: half the crossover)."
        ),
    ] = None,
    table_lengths: Annotated[
        int | None,
        typer.Option("--table-lengths", help="Seek-table rows, log-spaced (default 8, 4 quick)."),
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
    if p["distance"] is not None:
        band = p["settle_band"]
        check_band_below_distance(
            drive.seek_defaults.settle_band if band is None else band,
            p["distance"],
            source="--settle-band" if band is not None else f"the settle band of {drive.name!r}",
        )
    with unstaged():  # the page is built from the summaries written before it
        summary = run_drive(
            drive,
            root / drive.name,
            distance=p["distance"],
            settle_band=p["settle_band"],
            frf=list(p["frf"] or ()),
            bands=list(p["band"] or ()) or None,
            table_lengths=p["table_lengths"],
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
        "headline": summary["headline"],
        "claims": summary["claims"],
        "rows": summary["rows"],
        "units": summary["units"],
    }
    write_json(root / "summary.json", top)

    def human() -> None:
        from rich.console import Console
        from rich.markup import escape

        con = Console()
        unit = drive.units.get("output", "")
        h = summary["headline"]
        con.print(
            f"{drive.name}: {summary['distance']:g} {unit} seek, bound "
            f"{summary['bound_settle_ms']:.4g} ms (nominal model); fastest {h['method']}: "
            f"{h['worst_settle_ms']} ms worst over {h['scope']} (nominal "
            f"{h['nominal_settle_ms']} ms); wrote {page}"
        )
        for c in summary["claims"]:
            mark = {True: "ok", False: "FAILS"}.get(c.get("ok"), "-")
            line = f"  [{mark}] {c['claim']}: {c['ours']} (scope: {c.get('scope', '-')})"
            con.print(escape(line))

    emit(top, bool(p["json_out"]), human)


def register(app: typer.Typer) -> None:
    """Add the ``report`` command to ``app``."""
    app.command("report")(report_cmd)
