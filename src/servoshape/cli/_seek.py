"""``servoshape seek``: closed-loop reference shaping (Boettcher et al. 2012)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from .._io import atomic_open, write_json
from ..errors import ConfigError, ParameterError
from ._common import ConfigOpt, JsonOpt, emit, resolve_config


def _loops_from_plant(
    name: str, variant: int, robust: bool
) -> tuple[list[Any], dict[str, float], dict[str, int]]:
    from ..plants import get_plant
    from ..seek import ClosedLoop

    plant = get_plant(name)
    ctrl = plant.controller
    idx = list(range(plant.n_variants)) if robust else [variant]
    if not robust:
        plant.variant(variant)  # range check with a clear message
    loops = []
    for i in idx:
        G = plant.discrete(i, dt=plant.dt)
        refs = "both" if ctrl is None else str(plant.extras.get("seek_references", "r1"))
        loops.append(
            ClosedLoop.from_plant(G, ctrl, references=refs)
            if ctrl is not None
            else ClosedLoop.from_plant(G)
        )
    # a plant may recommend seek horizons (boettcher2012's slow PID zeros need M ~ 100)
    horizons = {
        key: int(plant.extras[src])
        for key, src in (("horizon", "seek_horizon"), ("control_horizon", "seek_control_horizon"))
        if src in plant.extras
    }
    return loops, dict(plant.limits), horizons


def _loop_from_model(path: Path) -> Any:
    from ..lti import DiscreteModel
    from ..seek import ClosedLoop

    p = Path(path)
    if not p.is_file():
        msg = f"--model: file {str(p)!r} does not exist; pass a closed-loop model JSON file"
        raise ConfigError(msg)
    try:
        data = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        msg = f"--model {p}: not valid JSON ({exc})"
        raise ConfigError(msg) from exc
    if not isinstance(data, dict):
        msg = f"--model {p}: expected an object with A, B, C, D, dt; got {type(data).__name__}"
        raise ConfigError(msg)
    try:
        model = DiscreteModel.from_dict(data)
    except ParameterError as exc:
        msg = f"--model {p}: {exc}"
        raise ConfigError(msg) from exc
    outs = list(data.get("outputs") or [])
    y_idx, u_idx = 0, 1
    if "y" in outs and "u" in outs:
        y_idx, u_idx = outs.index("y"), outs.index("u")
    if model.n_outputs < 2:
        msg = (
            f"--model {p}: the closed-loop model needs 2 outputs (plant output y, plant "
            f"input u); got {model.n_outputs}"
        )
        raise ConfigError(msg)
    return ClosedLoop.from_model(model, y_outputs=[y_idx], u_outputs=[u_idx])


def _write_out(out: Path, data: dict[str, Any]) -> None:
    out = Path(out)
    write_json(out / "seek.json", data)
    r = np.asarray(data.get("r") or [], dtype=float).reshape(-1)
    y = np.asarray(data.get("y") or [], dtype=float)
    u = np.asarray(data.get("u") or [], dtype=float)
    with atomic_open(out / "seek.csv") as fh:
        fh.write("k,r,y,u\n")
        for k in range(max(y.size, r.size)):
            rv = r[k] if k < r.size else (r[-1] if r.size else float("nan"))
            yv = y[k] if k < y.size else float("nan")
            uv = u[k] if k < u.size else float("nan")
            fh.write(f"{k},{rv:.12g},{yv:.12g},{uv:.12g}\n")


def seek_command(
    ctx: typer.Context,
    target: Annotated[float, typer.Option("--target", help="Seek length / target (e.g. tracks).")],
    settle_band: Annotated[
        float, typer.Option("--settle-band", help="Settle half-width eps (same unit).")
    ],
    plant: Annotated[str | None, typer.Option("--plant", help="Built-in plant name.")] = None,
    model: Annotated[
        Path | None, typer.Option("--model", help="Closed-loop model JSON (r -> y, u).")
    ] = None,
    u_max: Annotated[float | None, typer.Option("--u-max", help="Plant-input limit.")] = None,
    du_max: Annotated[
        float | None, typer.Option("--du-max", help="Plant-input rate limit.")
    ] = None,
    r_max: Annotated[float | None, typer.Option("--r-max", help="Reference limit.")] = None,
    dr_max: Annotated[float | None, typer.Option("--dr-max", help="Reference rate limit.")] = None,
    min_time: Annotated[bool, typer.Option("--min-time", help="Minimum settle time.")] = False,
    k_star: Annotated[int | None, typer.Option("--k-star", help="Fixed settle sample.")] = None,
    horizon: Annotated[int | None, typer.Option("--horizon", help="Horizon N.")] = None,
    control_horizon: Annotated[
        int | None, typer.Option("--control-horizon", help="Control horizon M.")
    ] = None,
    weights: Annotated[
        list[float] | None, typer.Option("--weights", help="Weights y_G u_G du_G r (repeat).")
    ] = None,
    solver: Annotated[
        str, typer.Option("--solver", help="auto|highs|daqp|piqp|clarabel|cvxpy")
    ] = "auto",
    variant: Annotated[int, typer.Option("--variant", help="Plant variant.")] = 0,
    robust: Annotated[bool, typer.Option("--robust", help="Every plant variant at once.")] = False,
    out: Annotated[
        Path | None, typer.Option("--out", help="Write seek.json and seek.csv here.")
    ] = None,
    json_out: JsonOpt = False,
    config: ConfigOpt = None,
) -> None:
    """Design a minimum-time / minimum-energy closed-loop seek reference."""
    from ..seek import seek

    p = resolve_config(ctx, config, seek_command)
    if (p["plant"] is None) == (p["model"] is None):
        msg = "seek: give exactly one of --plant NAME or --model MODEL.json"
        raise ParameterError(msg)
    if p["min_time"] and p["k_star"] is not None:
        msg = "seek: --min-time and --k-star exclude each other; pass one"
        raise ParameterError(msg)
    if not p["min_time"] and p["k_star"] is None:
        msg = "seek: pass --min-time (minimum settle time) or --k-star K (fixed settle sample)"
        raise ParameterError(msg)
    limits: dict[str, float] = {}
    horizons: dict[str, int] = {}
    if p["plant"] is not None:
        loops, limits, horizons = _loops_from_plant(
            p["plant"], int(p["variant"]), bool(p["robust"])
        )
    else:
        if p["robust"]:
            msg = "seek: --robust needs --plant (it uses every variant of the plant)"
            raise ParameterError(msg)
        loops = [_loop_from_model(p["model"])]
    u_max_v = p["u_max"] if p["u_max"] is not None else limits.get("u_max")
    w = p["weights"] or None
    res = seek(
        loops[0],
        p["target"],
        p["settle_band"],
        u_max=u_max_v,
        du_max=p["du_max"],
        r_max=p["r_max"],
        dr_max=p["dr_max"],
        k_star=p["k_star"],
        horizon=p["horizon"] if p["horizon"] is not None else horizons.get("horizon"),
        control_horizon=(
            p["control_horizon"]
            if p["control_horizon"] is not None
            else horizons.get("control_horizon")
        ),
        weights=w,
        solver=p["solver"],
        models=loops[1:] or None,
    )
    data = {
        "feasible": res.feasible,
        "k_star": res.k_star,
        "r": res.r[:, 0].tolist() if res.r.size else [],
        "y": res.y.tolist(),
        "u": res.u.tolist(),
        "settle_samples": res.settle_samples,
        "energy": res.energy if res.feasible else None,
        "solve_ms": res.solve_ms,
        "solver": res.solver,
        "status": res.status,
        "k_star_minimal": res.k_star_minimal,
    }
    if not res.feasible:
        data["diagnosis"] = res.diagnosis
        data["blocking"] = res.blocking
        data["suggestion"] = res.suggestion
    if len(loops) > 1:
        data["worst_settle_samples"] = res.worst_settle_samples
        data["model_settle_samples"] = list(res.model_settle)
    if p["out"] is not None and res.feasible:  # no header-only files for a failed seek
        _write_out(p["out"], data)

    def human() -> None:
        from rich.console import Console

        con = Console()
        if res.feasible:
            con.print(
                f"[bold]seek[/bold] target {p['target']:g}, band ±{p['settle_band']:g}: "
                f"k* = {res.k_star} samples (settles at {res.settle_samples}), energy "
                f"{res.energy:.6g}, {res.solver}, {res.solve_ms:.1f} ms"
            )
            if len(loops) > 1:
                con.print(f"worst settle over {len(loops)} models: {res.worst_settle_samples}")
        else:
            con.print(f"[bold red]infeasible[/bold red]: {res.diagnosis}")

    emit(
        data,
        bool(p["json_out"]),
        human,
        ok=bool(res.feasible),
        failure=f"seek infeasible: {res.diagnosis or res.status}",
    )


def register(app: typer.Typer) -> None:
    """Add the ``seek`` command to ``app``."""
    app.command("seek")(seek_command)
