"""``servoshape simulate``: NSS track-following evaluation of a benchmark plant."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import typer

from ..errors import ParameterError
from ._common import CommandArgs, ConfigOpt, JsonOpt, check_seed, emit, resolve_config

# float64 records held per closed-loop case and sample while simulating (PES, command,
# feedback and the disturbance inputs), with margin for the filter states
_RECORDS_PER_CASE = 8


def min_revolutions(plant: Any) -> int:
    """Fewest revolutions whose PES, after the discarded start, holds 2 full revolutions.

    The same rule as :func:`servoshape.metrics.pes_metrics` (``k0 = ceil(discard /
    dt)`` samples dropped, then ``2 * sectors`` needed).
    """
    sectors = plant.track_following.sectors
    discard = plant.track_following.discard_s
    k0 = math.ceil(discard / float(plant.dt) - 1e-9) if discard > 0 else 0
    return max(3, math.ceil((k0 + 2 * sectors) / sectors))


def _check_size(plant: Any, revs: int, sectors: int) -> None:
    """Refuse a simulation over the sample or memory budget before anything is allocated."""
    from ..budget import check_bytes, check_samples

    n = float(revs) * sectors * max(1, int(getattr(plant, "multirate", 1) or 1))
    fix = "lower --revolutions"
    check_samples("--revolutions", n, what="PES samples per case", fix=fix)
    n_cases = max(1, len(list(plant.cases())))
    check_bytes(
        "--revolutions",
        n * n_cases * _RECORDS_PER_CASE * 8,
        what=f"closed-loop records of {n_cases} cases",
        fix=fix,
    )


class SimulateArgs(CommandArgs):
    """The options of ``servoshape simulate`` (flags and ``--config`` keys)."""

    plant: str
    revolutions: int
    seed: int | None


def simulate_cmd(
    ctx: typer.Context,
    plant: Annotated[
        str, typer.Argument(help="Plant name with a baseline controller (nss-v1, atsumi2022).")
    ],
    revolutions: Annotated[
        int,
        typer.Option(
            "--revolutions",
            help="Disk revolutions simulated (220 samples each; at least 4 for nss-v1, "
            "so that 2 remain after the discarded start).",
        ),
    ] = 50,
    seed: Annotated[int | None, typer.Option("--seed", help="Disturbance seed.")] = None,
    json_out: JsonOpt = False,
    config: ConfigOpt = None,
) -> None:
    """Closed-loop PES simulation with all NSS disturbances: NRPE 3σ, RPE p-p, PES 3σ per case.

    For the dual-stage atsumi2022 plant: the benchmark's own evaluation (3σ of the
    head position y_c and the PZT stroke per case).
    """
    from ..loops.track_following import evaluate_track_following
    from ..plants import resolve_plant

    a = resolve_config(ctx, config, SimulateArgs)
    draw_seed = check_seed("--seed", a.seed)
    p = resolve_plant(str(a.plant))
    if p.controller is None:
        msg = (
            f"plant {p.name!r} has no baseline controller to close the loop; "
            "choose a track-following plant such as nss-v1"
        )
        raise ParameterError(msg)
    if p.dual_stage is not None:  # dual-stage (atsumi2022): both paths closed
        _simulate_dual(p, json_out)
        return
    revs = int(a.revolutions)
    sectors = p.track_following.sectors
    least = min_revolutions(p)
    if revs < least:
        discard = p.track_following.discard_s
        msg = (
            f"--revolutions must be >= {least} for {p.name} (the PES metrics need 2 full "
            f"revolutions of {sectors} sectors after the first {discard * 1e3:g} ms are "
            f"discarded); got {revs}; pass e.g. --revolutions 50"
        )
        raise ParameterError(msg)
    _check_size(p, revs, sectors)
    res = evaluate_track_following(p, revolutions=revs, seed=draw_seed)
    data: dict[str, Any] = {"plant": p.name, **res.summary()}

    def human() -> None:
        from rich.console import Console
        from rich.table import Table

        t = Table(title=f"{p.name}: {revs} revolutions, seed {draw_seed} (%TP)")
        for col in ("variant", "loop gain", "NRPE 3σ", "RPE p-p", "PES 3σ", "stable"):
            t.add_column(col, justify="right")
        for row in data["cases"]:
            t.add_row(
                str(row["variant"]),
                f"{row['loop_gain']:g}",
                f"{row['nrpe_three_sigma_pct']:.2f}",
                f"{row['rpe_pp_pct']:.2f}",
                f"{row['pes_three_sigma_pct']:.2f}",
                "yes" if row["stable"] else "NO",
            )
        c = Console()
        c.print(t)
        nom, mean, worst = data, data["mean"], data["worst"]
        key = "nrpe_three_sigma_pct"
        c.print(
            f"nominal NRPE 3σ {nom[key]:.2f}, RPE p-p {nom['rpe_pp_pct']:.2f}; "
            f"mean {mean[key]:.2f} / {mean['rpe_pp_pct']:.2f}; "
            f"worst {worst[key]:.2f} / {worst['rpe_pp_pct']:.2f}"
        )

    bad = [
        f"variant {r['variant']} gain {r['loop_gain']:g}" for r in data["cases"] if not r["stable"]
    ]
    emit(
        data,
        json_out,
        human,
        ok=not bad,
        failure=f"plant {p.name!r}: the closed loop is unstable for {', '.join(bad)}",
    )


def _simulate_dual(p: Any, json_out: bool) -> None:
    """The atsumi2022 benchmark evaluation: 3 sigma of y_c and PZT stroke per case."""
    from ..loops.atsumi import evaluate_atsumi

    res = evaluate_atsumi(p)
    data: dict[str, Any] = {"plant": p.name, **res.summary()}

    def human() -> None:
        from rich.console import Console
        from rich.table import Table

        t = Table(title=f"{p.name}: {res.t_sim:g} s, first {res.t_discard:g} s discarded")
        for col in ("case", "3σ y_c (%TP)", "max |y_cp| (nm)", "stable"):
            t.add_column(col, justify="right")
        for row in data["cases"]:
            t.add_row(
                str(row["case"]),
                f"{row['three_sigma_pct']:.4f}",
                f"{row['pzt_stroke_nm']:.3f}",
                "yes" if row["stable"] else "NO",
            )
        c = Console()
        c.print(t)
        w = data["worst"]
        if data["all_stable"]:
            c.print(
                f"worst case {w['case']}: 3σ {w['three_sigma_pct']:.4f} %TP; max PZT stroke "
                f"{w['pzt_stroke_nm']:.3f} nm (limit {data['pzt_limit_nm']:g} nm)"
            )
        else:
            c.print("some case is unstable")

    ok = bool(data["all_stable"]) and bool(data["pzt_within_limit"])
    why = "a case is unstable" if not data["all_stable"] else "the PZT stroke limit is exceeded"
    emit(data, json_out, human, ok=ok, failure=f"plant {p.name!r}: {why}")


def register(app: typer.Typer) -> None:
    """Add the ``simulate`` command to ``app``."""
    app.command("simulate")(simulate_cmd)


_ = Path  # ConfigOpt's annotation refers to pathlib.Path
