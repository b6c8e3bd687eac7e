"""``servoshape compare``: one seek on one plant with every method, against the LP bound."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import typer

from ..errors import ParameterError
from ._common import CommandArgs, ConfigOpt, JsonOpt, emit, plant_option, resolve_config

__all__ = ["register"]


def _cell(v: Any, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return "never" if math.isinf(v) else f"{v:.{digits}g}"
    return str(v)


class CompareArgs(CommandArgs):
    """The options of ``servoshape compare`` (flags and ``--config`` keys)."""

    plant: str | None
    distance: float | None
    settle_band: float | None
    no_variants: bool
    quick: bool
    out: Path | None


def compare_cmd(
    ctx: typer.Context,
    plant: Annotated[
        str | None,
        plant_option(help="zhou2005, nss-v2-seek, boettcher2012 or a plant file (.toml)."),
    ] = None,
    distance: Annotated[
        float | None, typer.Option("--distance", help="Seek length (tracks).")
    ] = None,
    settle_band: Annotated[
        float | None,
        typer.Option(
            "--settle-band",
            help="Half-width of the settle band (output units, < --distance; default: the "
            "plant's [seek] settings).",
        ),
    ] = None,
    no_variants: Annotated[
        bool,
        typer.Option("--no-variants", help="Nominal plant only (no worst case, no robust design)."),
    ] = False,
    quick: Annotated[
        bool, typer.Option("--quick", help="At most three variants, no SI filters.")
    ] = False,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Directory for the table CSV and the figure PNG."),
    ] = None,
    config: ConfigOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Run the same seek with every method and compare settle times with the LP bound."""
    from ..studies.compare import compare

    a = resolve_config(ctx, config, CompareArgs)
    if a.plant is None or a.distance is None:
        given = {"plant": a.plant, "distance": a.distance}
        missing = [f"--{k}" for k, v in given.items() if v is None]
        msg = f"compare needs {' and '.join(missing)}; e.g. --plant zhou2005 --distance 2e4"
        raise ParameterError(msg)
    res = compare(
        str(a.plant),
        float(a.distance),
        settle_band=a.settle_band,
        variants=not a.no_variants,
        quick=bool(a.quick),
    )
    files: list[str] = []
    if a.out is not None:
        outdir = Path(a.out)
        if outdir.exists() and not outdir.is_dir():
            msg = f"--out must be a directory; got the file {str(outdir)!r}; pass a directory"
            raise ParameterError(msg)
        outdir.mkdir(parents=True, exist_ok=True)
        stem = f"compare_{res.plant.replace('-', '_')}"
        files.append(str(res.write_csv(outdir / f"{stem}.csv")))
        res.plot(outdir / f"{stem}.png")
        files.append(str(outdir / f"{stem}.png"))

    def human() -> None:
        from rich.console import Console
        from rich.table import Table

        from ..plants import resolve_plant

        unit = resolve_plant(a.plant).units.get("output", "")
        t = Table(
            title=f"{res.plant}: {res.distance:g} {unit} seek, ±{res.settle_band:g} {unit}; "
            f"LP bound {res.bound_settle_ms:.4g} ms ({res.bound_settle_samples} samples)"
        )
        for col in (
            "method",
            "settle ms",
            "x bound",
            "residual p-p",
            "peak u",
            "energy",
            "worst ms",
        ):
            t.add_column(col, justify="left" if col == "method" else "right", no_wrap=True)
        for r in res.rows:
            t.add_row(
                r.method + ("" if r.limits_ok else " (limits!)"),
                _cell(r.settle_ms),
                _cell(r.ratio_to_bound, 3),
                _cell(r.residual_pp, 3),
                _cell(r.peak_input),
                _cell(r.energy, 3),
                _cell(r.worst_settle_ms_over_variants),
            )
        con = Console()
        con.print(t)
        for f in files:
            con.print(f"wrote {f}")

    # the seek that was compared (the band may be the plant's default), then the table
    data = {
        "plant": res.plant,
        "distance": res.distance,
        "settle_band": res.settle_band,
        **res.to_dict(),
        "files": files,
    }
    emit(data, json_out, human)


def register(app: typer.Typer) -> None:
    """Add the ``compare`` command to ``app``."""
    app.command("compare")(compare_cmd)
