"""``servoshape report --plant FILE --out DIR``: every method on one drive, as a page."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from .._io import unstaged, write_json
from ..errors import ParameterError
from ._common import (
    CommandArgs,
    ConfigOpt,
    DrawSeedOpt,
    JsonOpt,
    PlantOpt,
    TightenOpt,
    check_band_below_distance,
    check_seed,
    check_tighten,
    emit,
    resolve_config,
)


class ReportArgs(CommandArgs):
    """The options of ``servoshape report`` (flags and ``--config`` keys)."""

    plant: str | None
    out: Path | None
    distance: float | None
    settle_band: float | None
    frf: list[Path] | None
    band: list[float] | None
    table_lengths: int | None
    robust: bool
    uncertainty: bool
    tighten: float
    drawn_drives: int | None
    seed: int
    quick: bool


def report_cmd(
    ctx: typer.Context,
    plant: PlantOpt = None,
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
    robust: Annotated[
        bool,
        typer.Option(
            "--robust",
            help="Design the seek table for every variant at once, in the band tightened by "
            "--tighten (as seek-table --robust).",
        ),
    ] = False,
    uncertainty: Annotated[
        bool,
        typer.Option(
            "--uncertainty",
            help="Design the seek table for the drive line (variants + scenario drives from "
            "the file's [uncertainty] set), verified on --drawn-drives fresh ones.",
        ),
    ] = False,
    tighten: TightenOpt = 0.2,
    drawn_drives: Annotated[
        int | None,
        typer.Option(
            "--drawn-drives",
            help="Drives drawn from the [uncertainty] set to play the table on "
            "(default 1000, 100 with --quick; 0: none).",
        ),
    ] = None,
    seed: DrawSeedOpt = 0,
    quick: Annotated[bool, typer.Option("--quick", help="Fewer variants and filters.")] = False,
    json_out: JsonOpt = False,
    config: ConfigOpt = None,
) -> None:
    """Compare every method on one drive (plant file) and write DIR/report.html + summary.json."""
    from ..plants import resolve_plant
    from ..report import build_report
    from ..studies.drive import run_drive

    a = resolve_config(ctx, config, ReportArgs)
    if a.plant is None or a.out is None:
        given = {"plant": a.plant, "out": a.out}
        missing = [f"--{k}" for k, v in given.items() if v is None]
        msg = f"report needs {' and '.join(missing)}; e.g. --plant drive.toml --out report"
        raise ParameterError(msg)
    root = Path(a.out)
    if root.exists() and not root.is_dir():
        msg = f"--out must be a directory; got the file {str(root)!r}; pass a directory"
        raise ParameterError(msg)
    check_tighten(a.tighten)
    n_drawn = a.drawn_drives
    if n_drawn is not None and not (isinstance(n_drawn, int) and 0 <= n_drawn <= 100_000):
        msg = f"--drawn-drives must be an integer in 0..100000; got {n_drawn!r}"
        raise ParameterError(msg)
    draw_seed = check_seed("--seed", a.seed)
    design = "uncertainty" if a.uncertainty else ("robust" if a.robust else "nominal")
    drive = resolve_plant(str(a.plant))
    if design == "uncertainty" and drive.uncertainty is None:
        msg = (
            f"report --uncertainty: plant {drive.name!r} declares no [uncertainty] set; fit "
            "the plant with servoshape plant fit (it writes one) or pass --robust instead"
        )
        raise ParameterError(msg)
    if design == "uncertainty" and n_drawn == 0:
        msg = "report --uncertainty verifies on fresh drives: --drawn-drives must be >= 1; got 0"
        raise ParameterError(msg)
    if a.distance is not None:
        eps = a.settle_band
        check_band_below_distance(
            drive.seek_defaults.settle_band if eps is None else eps,
            a.distance,
            source="--settle-band" if eps is not None else f"the settle band of {drive.name!r}",
        )
    with unstaged():  # the page is built from the summaries written before it
        summary = run_drive(
            drive,
            root / drive.name,
            distance=a.distance,
            settle_band=a.settle_band,
            frf=list(a.frf or ()),
            bands=list(a.band or ()) or None,
            table_lengths=a.table_lengths,
            drawn_drives=n_drawn,
            table_design=design,
            tighten=float(a.tighten),
            seed=int(draw_seed),
            quick=bool(a.quick),
        )
        page = build_report(
            root,
            command=f"servoshape report --plant {a.plant} --out {root}",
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
        t = h.get("seek_table")
        if t is not None:
            held = (
                f"{t['rows_holding_on_every_variant']}/{t['rows']} rows settle by k*+1 on "
                "every variant"
            )
            if t["drawn_yield"] is not None:
                held += (
                    f", {100 * t['drawn_yield']:.1f} % of rows x {t['drawn_drives']} drawn drives"
                )
            con.print(escape(f"seek table ({t['designed_for']}): {held}"))
        for c in summary["claims"]:
            mark = {True: "ok", False: "FAILS"}.get(c.get("ok"), "-")
            line = f"  [{mark}] {c['claim']}: {c['ours']} (scope: {c.get('scope', '-')})"
            con.print(escape(line))

    emit(top, json_out, human)


def register(app: typer.Typer) -> None:
    """Add the ``report`` command to ``app``."""
    app.command("report")(report_cmd)
