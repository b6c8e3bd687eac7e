"""``servoshape population``: one seek designed for a drive population, verified on fresh draws."""

from __future__ import annotations

from typing import Annotated

import typer

from ..errors import ParameterError
from ._common import (
    CommandArgs,
    ConfigOpt,
    JsonOpt,
    SchedulerOpt,
    WorkersOpt,
    check_band_below_distance,
    check_seed,
    emit,
    resolve_config,
)

__all__ = ["register"]


class PopulationArgs(CommandArgs):
    """The options of ``servoshape population`` (flags and ``--config`` keys)."""

    plant: str | None
    distance: float
    settle_band: float | None
    freq_scatter: float
    damping_scatter: float
    gain_scatter: float
    design: int
    verify: int
    margin: float
    free_command: bool
    corners: str
    bound_tuples: int
    seed: int
    workers: int
    scheduler: str | None


def population_cmd(
    ctx: typer.Context,
    plant: Annotated[
        str | None,
        typer.Argument(help="An open-loop rigid-body plant: zhou2005 or a plant file (.toml)."),
    ] = None,
    distance: Annotated[
        float, typer.Option("--distance", help="Seek length (output units, e.g. tracks).")
    ] = 2e4,
    settle_band: Annotated[
        float | None,
        typer.Option(
            "--settle-band",
            help="Half-width of the settle band (default: the plant's [seek] settings).",
        ),
    ] = None,
    freq_scatter: Annotated[
        float,
        typer.Option("--freq-scatter", help="Each mode's frequency x U(1 - s, 1 + s)."),
    ] = 0.1,
    damping_scatter: Annotated[
        float,
        typer.Option("--damping-scatter", help="Each mode's damping x U(1 - s, 1 + s)."),
    ] = 0.3,
    gain_scatter: Annotated[
        float, typer.Option("--gain-scatter", help="The gain x U(1 - s, 1 + s).")
    ] = 0.0,
    design: Annotated[
        int, typer.Option("--design", help="K: drawn design drives (the scenario pool).")
    ] = 100,
    verify: Annotated[int, typer.Option("--verify", help="Fresh drives simulated.")] = 1000,
    margin: Annotated[
        float,
        typer.Option(
            "--margin",
            help="Design band tightening in [0, 1): slack for fresh drives (0.45: the "
            "benchmark's zhou2005 design).",
        ),
    ] = 0.45,
    free_command: Annotated[
        bool,
        typer.Option(
            "--free-command",
            help="Let the input act after k* (default: the command ends by k*).",
        ),
    ] = False,
    corners: Annotated[
        str,
        typer.Option(
            "--corners",
            help="Extreme drives added as fixed scenarios: auto (the sensitive modes), "
            "none, or mode indices such as 0,1.",
        ),
    ] = "auto",
    bound_tuples: Annotated[
        int,
        typer.Option(
            "--bound-tuples",
            help="Also bound the best k* any input reaches on 99 % of drives "
            "(this many 10-drive tuples; 0: off).",
        ),
    ] = 0,
    seed: Annotated[int, typer.Option("--seed", help="Design draws; fresh ones use seed + 1.")] = 0,
    workers: WorkersOpt = 2,
    scheduler: SchedulerOpt = None,
    config: ConfigOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Design one seek for a drive population (scenario LP) and verify it on fresh drives."""
    from ..plants import resolve_plant
    from ..population import PlantFamily, population_bound, scenario_seek

    a = resolve_config(ctx, config, PopulationArgs)
    draw_seed = check_seed("--seed", a.seed, offsets=2)  # fresh drives seed + 1, bound + 2
    if a.plant is None:
        msg = "population needs PLANT (a plant name or file); e.g. servoshape population zhou2005"
        raise ParameterError(msg)
    if int(a.bound_tuples) < 0:
        msg = f"--bound-tuples must be >= 0 (0: no bound); got {a.bound_tuples!r}"
        raise ParameterError(msg)
    spec = str(a.corners).strip()
    corner_arg: str | list[int]
    if spec in ("auto", "none", ""):
        corner_arg = "auto" if spec == "auto" else []
    else:
        try:
            corner_arg = [int(v) for v in spec.split(",")]
        except ValueError:
            msg = (
                f"--corners must be auto, none or comma-separated mode indices (0,1); got {spec!r}"
            )
            raise ParameterError(msg) from None
    fam = PlantFamily(
        resolve_plant(str(a.plant)),
        freq_spread=float(a.freq_scatter),
        zeta_spread=float(a.damping_scatter),
        gain_spread=float(a.gain_scatter),
    )
    band = a.settle_band
    check_band_below_distance(
        fam.plant.seek_defaults.settle_band if band is None else band,
        a.distance,
        source="--settle-band" if band is not None else f"the settle band of {fam.plant.name!r}",
    )
    res = scenario_seek(
        fam,
        float(a.distance),
        a.settle_band,
        n_design=int(a.design),
        n_verify=int(a.verify),
        margin=float(a.margin),
        seed=int(draw_seed),
        workers=int(a.workers),
        scheduler=a.scheduler,
        hold=not a.free_command,
        corners=corner_arg,
    )
    data = res.to_dict()
    data.pop("rounds", None)
    data["rounds"] = len(res.diagnostics["rounds"])
    # the designed command itself: the plant input, one value per sample (zero after it)
    data["command"] = [float(v) for v in res.r]
    data["command_dt"] = float(fam.plant.input_dt)
    data["command_units"] = fam.plant.units.get("input", "")
    if int(a.bound_tuples) > 0:
        b = population_bound(
            fam,
            float(a.distance),
            a.settle_band,
            n_tuples=int(a.bound_tuples),
            hold=not a.free_command,
            seed=int(draw_seed) + 2,
        )
        data["bound"] = b.to_dict()

    def human() -> None:
        from rich.console import Console
        from rich.table import Table

        t = Table(title=f"{fam.plant.name}: {float(a.distance):g} seek over a drive population")
        t.add_column("quantity")
        t.add_column("value", justify="right")
        rows = [
            ("designed k* (samples)", str(res.k_star)),
            ("nominal k* (same LP)", str(res.nominal_k_star)),
            ("k* / nominal", f"{res.ratio:.3f}"),
            (f"fresh drives settled by k* ({res.n_verify})", f"{res.fraction_settled:.3f}"),
            (f"scenario eps (K={res.n_design}, s={res.n_support})", f"{res.epsilon:.3f}"),
            ("design / verify s", f"{res.design_s:.1f} / {res.verify_s:.1f}"),
        ]
        if "bound" in data:
            rows.append(("no input reaches 99 % before k", str(data["bound"]["k_bound"])))
        for r in rows:
            t.add_row(*r)
        Console().print(t)

    emit(data, json_out, human)


def register(app: typer.Typer) -> None:
    """Add the ``population`` command to ``app``."""
    app.command("population")(population_cmd)
