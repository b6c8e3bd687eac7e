"""``servoshape seek``: closed-loop reference shaping (Boettcher et al. 2012)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
import typer

from .._io import atomic_open, read_text, write_json
from ..errors import ConfigError, ParameterError
from ..metrics import settle_json
from ..seek.solvers import SolverName
from ._common import (
    CommandArgs,
    ConfigOpt,
    DrawSeedOpt,
    JsonOpt,
    PlantOpt,
    SchedulerOpt,
    TightenOpt,
    WorkersOpt,
    check_line_options,
    check_tighten,
    emit,
    resolve_config,
)

if TYPE_CHECKING:  # pragma: no cover
    from ..seek import SeekResult


def _loop_from_model(path: Path) -> Any:
    from ..lti import DiscreteModel
    from ..seek import ClosedLoop

    p = Path(path)
    if not p.is_file():
        msg = f"--model: file {str(p)!r} does not exist; pass a closed-loop model JSON file"
        raise ConfigError(msg)
    try:
        data = json.loads(read_text(p, what="--model"))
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
    ins = [str(n) for n in (data.get("inputs") or [])]
    r2 = [i for i, n in enumerate(ins) if n.startswith("r2")]  # "r2", "r2[0]": feed-forward
    return ClosedLoop.from_model(model, y_outputs=[y_idx], u_outputs=[u_idx], r2_inputs=r2)


def _write_out(out: Path, data: dict[str, Any], res: SeekResult) -> None:
    """``seek.json`` and ``seek.csv``: ``k``, the designed reference(s), ``y``, ``u``.

    The reference column holds exactly what was designed for every ``k``
    (``SeekResult.reference``: ``r`` for ``k < M``, the residual ``r_s`` after).
    """
    out = Path(out)
    write_json(out / "seek.json", data)
    y = np.asarray(res.y, dtype=float).reshape(-1)
    u = np.asarray(res.u, dtype=float).reshape(-1)
    n = max(y.size, int(np.asarray(res.r).shape[0]))
    r = res.reference(n)
    n_r = r.shape[1]
    names = ["r"] if n_r == 1 else [f"r{j + 1}" for j in range(n_r)]
    with atomic_open(out / "seek.csv") as fh:
        fh.write(",".join(["k", *names, "y", "u"]) + "\n")
        for k in range(n):
            yv = y[k] if k < y.size else float("nan")
            uv = u[k] if k < u.size else float("nan")
            fh.write(",".join([str(k), *(f"{v:.17g}" for v in r[k]), f"{yv:.12g}", f"{uv:.12g}"]))
            fh.write("\n")


class SeekArgs(CommandArgs):
    """The options of ``servoshape seek`` (flags and ``--config`` keys)."""

    target: float
    settle_band: float | None
    plant: str | None
    model: Path | None
    u_max: float | None
    du_max: float | None
    r_max: float | None
    dr_max: float | None
    min_time: bool
    k_star: int | None
    horizon: int | None
    control_horizon: int | None
    weights: list[float] | None
    solver: SolverName
    smoothing: float
    variant: int
    robust: bool
    uncertainty: bool
    scenarios: int
    rounds: int
    tighten: float
    drawn_drives: int
    seed: int
    workers: int
    scheduler: str | None
    required_yield: float
    out: Path | None


def seek_command(
    ctx: typer.Context,
    target: Annotated[float, typer.Option("--target", help="Seek length / target (e.g. tracks).")],
    settle_band: Annotated[
        float | None,
        typer.Option(
            "--settle-band", help="Settle half-width eps (output units; default: the plant's)."
        ),
    ] = None,
    plant: PlantOpt = None,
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
        SolverName, typer.Option("--solver", help="LP/QP back end (seek.solvers registry).")
    ] = "auto",
    smoothing: Annotated[
        float,
        typer.Option("--smoothing", help="Relative weight of sum |dr|^2 in the QP (0: off)."),
    ] = 0.1,
    variant: Annotated[int, typer.Option("--variant", help="Plant variant.")] = 0,
    robust: Annotated[bool, typer.Option("--robust", help="Every plant variant at once.")] = False,
    uncertainty: Annotated[
        bool,
        typer.Option(
            "--uncertainty",
            help=(
                "Design on drives drawn from the plant file's [uncertainty] set (scenarios, "
                "tightened band) and verify on --drawn-drives fresh ones."
            ),
        ),
    ] = False,
    scenarios: Annotated[
        int, typer.Option("--scenarios", help="Scenario drives of the --uncertainty design.")
    ] = 8,
    rounds: Annotated[
        int,
        typer.Option(
            "--rounds", help="Scenario design rounds of --uncertainty (1: design and verify once)."
        ),
    ] = 4,
    tighten: TightenOpt = 0.2,
    drawn_drives: Annotated[
        int, typer.Option("--drawn-drives", help="Drives drawn for --uncertainty (>= 1).")
    ] = 1000,
    seed: DrawSeedOpt = 0,
    workers: WorkersOpt = 1,
    scheduler: SchedulerOpt = None,
    required_yield: Annotated[
        float,
        typer.Option("--yield", help="Fraction of drawn drives that must settle by k* + 1 (0..1]."),
    ] = 0.99,
    out: Annotated[
        Path | None, typer.Option("--out", help="Write seek.json and seek.csv here.")
    ] = None,
    json_out: JsonOpt = False,
    config: ConfigOpt = None,
) -> None:
    """Design a minimum-time / minimum-energy closed-loop seek reference."""
    from ..seek import plant_seek_setup, seek

    a = resolve_config(ctx, config, SeekArgs)
    if (a.plant is None) == (a.model is None):
        msg = "seek: give exactly one of --plant NAME or --model MODEL.json"
        raise ParameterError(msg)
    if a.min_time and a.k_star is not None:
        msg = "seek: --min-time and --k-star exclude each other; pass one"
        raise ParameterError(msg)
    if not a.min_time and a.k_star is None:
        msg = "seek: pass --min-time (minimum settle time) or --k-star K (fixed settle sample)"
        raise ParameterError(msg)
    if a.uncertainty:
        check_line_options(a, "seek")
    if a.robust:
        check_tighten(a.tighten)
    w = a.weights or None
    run_kw: dict[str, Any] = {
        "k_star": a.k_star,
        "weights": w,
        "solver": a.solver,
        "smoothing": a.smoothing,
        "progress": False if json_out else None,
    }
    setup: dict[str, Any] | None = None
    drawn: Any = None
    rob: Any = None  # --robust: the design and its verification on every variant
    sc: Any = None
    if a.plant is not None:
        ps = plant_seek_setup(
            a.plant,
            variant=int(a.variant),
            robust=bool(a.robust),
            u_max=a.u_max,
            du_max=a.du_max,
            r_max=a.r_max,
            dr_max=a.dr_max,
            settle_band=a.settle_band,
            horizon=a.horizon,
            control_horizon=a.control_horizon,
        )
        if a.uncertainty:
            from ..drive_yield import line_seek

            eps0 = ps.settle_band if ps.settle_band is not None else float("nan")
            sc = line_seek(
                a.plant, a.target, float(eps0), scenarios=a.scenarios,
                tighten=a.tighten, n_verify=a.drawn_drives, seed=a.seed,
                required_yield=a.required_yield, max_rounds=a.rounds, setup=ps,
                workers=a.workers, scheduler=a.scheduler,
                **run_kw,
            )  # fmt: skip
            res, drawn = sc.result, sc.verified
        elif a.robust and len(ps.loops) > 1:
            # every variant at once, in the tightened band: the margin for the drive that
            # is not exactly any variant; then played on each variant in the full band
            from ..drive_yield import seek_with_margin

            rob = seek_with_margin(ps, a.target, tighten=a.tighten, **run_kw)
            res = rob.result
        else:
            res = ps.run(a.target, **run_kw)
        setup = ps.to_dict()
        eps = ps.settle_band
        n_loops = len(ps.loops)
        units = ps.units.get("output", "")
    else:
        if a.robust:
            msg = "seek: --robust needs --plant (it uses every variant of the plant)"
            raise ParameterError(msg)
        if a.settle_band is None:
            msg = "seek: --settle-band is required with --model (output units, > 0)"
            raise ParameterError(msg)
        assert a.model is not None  # exactly one of --plant / --model (checked above)
        loop = _loop_from_model(a.model)
        eps = float(a.settle_band)
        res = seek(
            loop,
            a.target,
            eps,
            u_max=a.u_max,
            du_max=a.du_max,
            r_max=a.r_max,
            dr_max=a.dr_max,
            horizon=a.horizon,
            control_horizon=a.control_horizon,
            **run_kw,
        )
        n_loops = 1
        units = ""
    data = res.to_dict()
    if setup is not None:
        data["setup"] = setup
    failure = f"seek infeasible: {res.diagnosis or res.status}"
    if drawn is not None and res.k_star is not None:
        # the claim answers the user's question: does the design hold on the drive line?
        data["drawn_drives"] = drawn.to_dict()
        data["drawn_drives"]["required_yield"] = a.required_yield
        data["scenario_design"] = sc.to_dict()
        if drawn.by_k_star_plus_1 < a.required_yield:
            failure = (
                f"seek --uncertainty: the design settles by k*+1 = {res.k_star + 1} on "
                f"{100 * drawn.by_k_star_plus_1:.1f} % of {drawn.n_drives} fresh drawn drives "
                f"after {sc.rounds} scenario round(s), below --yield {a.required_yield:g}; "
                "pass more --scenarios, a larger --tighten, a wider --settle-band, or fit a "
                "plant file whose uncertainty set is narrower"
            )
            data["status"] = "verification_failed"
    if rob is not None and rob.variants is not None:
        data["robust"] = rob.to_dict()
        if rob.late.size:
            v, j = rob.variants, int(rob.late[0])
            failure = (
                f"seek --robust: variant {j} settles at {settle_json(int(v.settle[j]))}"
                f"{' (over u_max)' if v.over[j] else ''}, after k* = {v.k_star}; "
                "pass a larger --tighten or longer horizons"
            )
            data["status"] = "verification_failed"
    ok = bool(res.feasible) and data["status"] != "verification_failed"
    if a.out is not None and ok:  # no files for a failed seek
        _write_out(a.out, data, res)

    def human() -> None:
        from rich.console import Console

        con = Console()
        if res.feasible:
            unit = f" {units}" if units else ""
            con.print(
                f"[bold]seek[/bold] target {a.target:g}{unit}, band ±{eps:g}{unit}: "
                f"k* = {res.k_star} samples (settles at {res.settle_samples}), energy "
                f"{res.energy:.6g}, {res.solver}, {res.solve_ms:.1f} ms"
            )
            if res.claim:
                con.print(f"k* = {res.k_star}: {res.claim}")
            if n_loops > 1:
                con.print(f"worst settle over {n_loops} models: {res.worst_settle_samples}")
            if drawn is not None:
                con.print(f"drive line: {sc.claim} (by k*+1: "
                          f"{100 * drawn.by_k_star_plus_1:.1f} %)")  # fmt: skip
        else:
            con.print(f"[bold red]infeasible[/bold red]: {res.diagnosis}")

    emit(
        data,
        json_out,
        human,
        ok=ok,
        failure=failure,
    )


def register(app: typer.Typer) -> None:
    """Add the ``seek`` command to ``app``."""
    app.command("seek")(seek_command)
