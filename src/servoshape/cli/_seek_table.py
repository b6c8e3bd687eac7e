"""``servoshape seek-table``: minimum-time closed-loop seeks for many lengths at once."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from ..errors import InfeasibleError, ParameterError
from ..export import c_identifier
from ..firmware import SeekTableCheck, export_seek_table, firmware_seek_table, verify_seek_table
from ..firmware.seek_table import ScalingChoice
from ..metrics import NEVER, settle_json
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
    echo_err,
    emit,
    resolve_config,
)
from ._seek import _loop_from_model

__all__ = ["parse_lengths", "register"]

_MAX_LENGTHS = 100_000
_OUT_FORMATS = (".csv", ".h", ".json", ".npz")
_SCALINGS: dict[str, ScalingChoice] = {"auto": "auto", "array": "array", "row": "row"}
# rich renders help as markup: ":b:" would become an emoji and "[y, u]" a style tag
_LENGTHS_HELP = "Seek lengths: A:B[:S] (A to B inclusive, step S, default 1) or a list 1,2,5,10."
_FIX = "pass A:B (A..B inclusive, e.g. 1:100), A:B:S (step S > 0, e.g. 10:1000:10) or 1,2,5,10"


def _number(text: str, spec: str) -> float:
    """One finite number of a ``--lengths`` spec (or a ParameterError naming the spec)."""
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not math.isfinite(v):
        msg = f"--lengths: {text.strip()!r} is not a finite number (in {spec!r}); {_FIX}"
        raise ParameterError(msg)
    return v


def parse_lengths(spec: str) -> np.ndarray:
    """Parse a ``--lengths`` spec into an array of seek lengths.

    Parameters
    ----------
    spec : str
        ``A:B`` (``A, A+1, ..., B``), ``A:B:S`` (``A, A+S, ...`` up to ``B``
        inclusive, ``S > 0``) or a comma list ``1,2,5,10`` (kept in order).

    Returns
    -------
    ndarray, shape (L,)
        The lengths (float).

    Raises
    ------
    ParameterError
        For an empty spec, a part that is not a finite number, ``B < A``, a
        step ``S <= 0``, a wrong number of ``:`` parts or more than 100000
        lengths; the message names ``--lengths``, the rule, the value and the fix.

    Examples
    --------
    >>> parse_lengths("1:4").tolist()
    [1.0, 2.0, 3.0, 4.0]
    >>> parse_lengths("10:40:10").tolist(), parse_lengths("1, 2.5,10").tolist()
    ([10.0, 20.0, 30.0, 40.0], [1.0, 2.5, 10.0])
    """
    text = str(spec).strip()
    if not text:
        msg = f"--lengths: the spec is empty; {_FIX}"
        raise ParameterError(msg)
    if ":" in text:
        if "," in text:
            msg = f"--lengths: use either A:B[:S] or a comma list, not both; got {text!r}; {_FIX}"
            raise ParameterError(msg)
        parts = text.split(":")
        if len(parts) not in (2, 3):
            msg = f"--lengths: a range has 2 or 3 ':'-separated parts; got {text!r}; {_FIX}"
            raise ParameterError(msg)
        a, b = _number(parts[0], text), _number(parts[1], text)
        s = _number(parts[2], text) if len(parts) == 3 else 1.0
        if s <= 0:
            msg = f"--lengths: the step S of A:B:S must be > 0; got S = {s:g} in {text!r}; {_FIX}"
            raise ParameterError(msg)
        if b < a:
            msg = f"--lengths: A:B needs B >= A; got {text!r}; {_FIX} (or 'B:A' if swapped)"
            raise ParameterError(msg)
        count = math.floor((b - a) / s * (1 + 1e-12) + 1e-9) + 1
        if count > _MAX_LENGTHS:
            msg = (
                f"--lengths: at most {_MAX_LENGTHS} lengths; {text!r} gives {count}; "
                "use a larger step S in A:B:S"
            )
            raise ParameterError(msg)
        return a + s * np.arange(count, dtype=float)
    items = text.split(",")
    if any(not it.strip() for it in items):
        msg = f"--lengths: the comma list {text!r} has an empty item; {_FIX}"
        raise ParameterError(msg)
    if len(items) > _MAX_LENGTHS:
        msg = f"--lengths: at most {_MAX_LENGTHS} lengths; got {len(items)}; use A:B:S"
        raise ParameterError(msg)
    return np.array([_number(it, text) for it in items], dtype=float)


def _check_out(out: Path | None) -> None:
    """Reject an ``--out`` extension export cannot write, before any solve."""
    if out is not None and Path(out).suffix.lower() not in _OUT_FORMATS:
        msg = (
            f"--out: the extension picks the format and must be one of "
            f"{', '.join(_OUT_FORMATS)}; got {str(out)!r}; e.g. --out seek_table.h"
        )
        raise ParameterError(msg)


def _rows(n: int, count: int = 9) -> list[int]:
    """Indices of the rows shown: all of a short table, else first, some middle, last."""
    if n <= count:
        return list(range(n))
    return sorted(set(np.rint(np.linspace(0, n - 1, count)).astype(int).tolist()))


class SeekTableArgs(CommandArgs):
    """The options of ``servoshape seek-table`` (flags and ``--config`` keys)."""

    lengths: str
    settle_band: float | None
    plant: str | None
    model: Path | None
    u_max: float | None
    du_max: float | None
    r_max: float | None
    dr_max: float | None
    horizon: int | None
    control_horizon: int | None
    energy: bool | None
    variant: int
    robust: bool
    tighten: float
    uncertainty: bool
    scenarios: int
    rounds: int
    drawn_drives: int
    seed: int
    workers: int
    scheduler: str | None
    required_yield: float
    prefix: str | None
    scaling: str
    units: str | None
    out: Path | None


def seek_table_command(
    ctx: typer.Context,
    lengths: Annotated[str, typer.Option("--lengths", help=_LENGTHS_HELP)],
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
    u_max: Annotated[
        float | None, typer.Option("--u-max", help="Plant-input limit (default: the plant's).")
    ] = None,
    du_max: Annotated[
        float | None, typer.Option("--du-max", help="Plant-input rate limit.")
    ] = None,
    r_max: Annotated[float | None, typer.Option("--r-max", help="Reference limit.")] = None,
    dr_max: Annotated[float | None, typer.Option("--dr-max", help="Reference rate limit.")] = None,
    horizon: Annotated[
        int | None, typer.Option("--horizon", help="Horizon N (default: the table policy).")
    ] = None,
    control_horizon: Annotated[
        int | None,
        typer.Option(
            "--control-horizon",
            help="Control horizon M (default: grown to cover 1.3 k*_max + 20).",
        ),
    ] = None,
    energy: Annotated[
        bool | None,
        typer.Option(
            "--energy/--no-energy",
            help="Minimum-energy QP per length (smooth references; slower). Default: on for a "
            ".h firmware export, off otherwise.",
        ),
    ] = None,
    variant: Annotated[int, typer.Option("--variant", help="Plant variant.")] = 0,
    robust: Annotated[
        bool,
        typer.Option(
            "--robust",
            help="Design every row for every plant variant at once, in the band tightened "
            "by --tighten (the margin for drives the variants do not describe).",
        ),
    ] = False,
    tighten: TightenOpt = 0.2,
    uncertainty: Annotated[
        bool,
        typer.Option(
            "--uncertainty",
            help="Design every row for the variants and --scenarios drives drawn from the plant "
            "file's [uncertainty] set (tightened band), verify on --drawn-drives fresh ones.",
        ),
    ] = False,
    scenarios: Annotated[
        int, typer.Option("--scenarios", help="Scenario drives of the --uncertainty design.")
    ] = 8,
    rounds: Annotated[
        int, typer.Option("--rounds", help="Scenario design rounds of --uncertainty.")
    ] = 2,
    drawn_drives: Annotated[
        int, typer.Option("--drawn-drives", help="Fresh drives --uncertainty verifies on.")
    ] = 1000,
    seed: DrawSeedOpt = 0,
    workers: WorkersOpt = 1,
    scheduler: SchedulerOpt = None,
    required_yield: Annotated[
        float,
        typer.Option(
            "--yield", help="Fraction of rows x drawn drives that must settle by k* + 1 (0..1]."
        ),
    ] = 0.99,
    prefix: Annotated[
        str | None,
        typer.Option("--prefix", help="C identifier prefix (default: from the plant/model name)."),
    ] = None,
    scaling: Annotated[
        str,
        typer.Option("--scaling", help="int16 scaling of a .h table: auto|array|row."),
    ] = "auto",
    units: Annotated[
        str | None, typer.Option("--units", help="Output units for the header (default: plant's).")
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Export length, k_star, settle samples, r and u (M samples per length, then "
            "hold the length) to FILE.csv|.npz|.json|.h (CSV: no r, u); a .h table is "
            "verified in int16 first; nothing is written if any row fails.",
        ),
    ] = None,
    json_out: JsonOpt = False,
    config: ConfigOpt = None,
) -> None:
    """Tabulate the minimum settle time of many seek lengths (certified) for firmware."""
    from ..seek import plant_seek_setup, seek_table

    a = resolve_config(ctx, config, SeekTableArgs)
    if (a.plant is None) == (a.model is None):
        msg = "seek-table: give exactly one of --plant NAME or --model MODEL.json"
        raise ParameterError(msg)
    L = parse_lengths(a.lengths)
    _check_out(a.out)
    line = bool(a.uncertainty)
    if line:
        check_line_options(a, "seek-table")
    robust = bool(a.robust) or line
    if robust and a.plant is None:
        msg = "seek-table: --robust needs --plant (it designs for every variant of the plant)"
        raise ParameterError(msg)
    check_tighten(a.tighten)
    limits: dict[str, Any] = {}
    others: list[Any] = []
    unit_name = a.units
    input_unit: str | None = None
    if a.plant is not None:
        # the plant's seek horizons are not used: the table's horizon policy sets M
        ps = plant_seek_setup(
            a.plant,
            variant=int(a.variant),
            u_max=a.u_max,
            du_max=a.du_max,
            r_max=a.r_max,
            dr_max=a.dr_max,
            settle_band=a.settle_band,
            robust=robust or a.out is not None,
        )
        loop = ps.loops[0]
        others = list(ps.loops[1:])  # verify the exported table on every variant
        limits = ps.options
        name = ps.plant
        if unit_name is None:
            unit_name = ps.units.get("output") or None
        input_unit = ps.units.get("input") or None
    else:
        assert a.model is not None  # exactly one of --plant / --model (checked above)
        loop = _loop_from_model(a.model)
        name = Path(a.model).stem
    eps = a.settle_band if a.settle_band is not None else limits.get("settle_band")
    if eps is None:
        msg = (
            "seek-table: --settle-band is required (output units, > 0); the plant has no "
            "default settle band"
        )
        raise ParameterError(msg)
    prefix = a.prefix if a.prefix is not None else _default_prefix(name)
    if a.out is not None:
        c_identifier("r", prefix)  # a bad --prefix fails before any solve
    int16_scaling = _SCALINGS.get(a.scaling)
    if int16_scaling is None:
        msg = f"--scaling must be auto, array or row; got {a.scaling!r}"
        raise ParameterError(msg)
    u_max_v = a.u_max if a.u_max is not None else limits.get("u_max")
    opts: dict[str, Any] = {
        "horizon": a.horizon,
        "control_horizon": a.control_horizon,
        "energy": bool(a.energy) if a.energy is not None else _is_header(a.out),
        "u_max": u_max_v,
        "du_max": limits.get("du_max", a.du_max),
        "r_max": limits.get("r_max", a.r_max),
        "dr_max": limits.get("dr_max", a.dr_max),
    }
    # --robust: one reference per row for every variant, designed in the tightened band
    # and verified in the full one (on every variant, below)
    eps_design = float(eps) * (1.0 - float(a.tighten)) if robust else float(eps)
    lt: Any = None
    if line:  # the scenario design: rows for the variants and drawn drives at once
        from ..drive_yield import line_table
        from ..plants import resolve_plant

        lt = line_table(
            resolve_plant(a.plant), L, float(eps), scenarios=a.scenarios,
            tighten=float(a.tighten), n_verify=a.drawn_drives, seed=a.seed,
            required_yield=a.required_yield, max_rounds=a.rounds, setup=ps,
            workers=a.workers, scheduler=a.scheduler, **opts,
        )  # fmt: skip
        others_design = list(lt.models)
    else:
        others_design = others
    if robust and others_design:
        opts["models"] = others_design
    header = a.out is not None and Path(a.out).suffix.lower() == ".h"
    check: SeekTableCheck | None = None
    failure = ""
    if header:
        try:
            ideal, check, tab = firmware_seek_table(
                loop, L, eps, loops=others, scaling=int16_scaling, design_band=eps_design, **opts
            )
        except InfeasibleError as exc:  # an infeasible row or int16 too coarse
            tab = lt.table if lt is not None else seek_table(loop, L, eps_design, **opts)
            ideal, failure = tab, str(exc)
    else:
        tab = lt.table if lt is not None else seek_table(loop, L, eps_design, **opts)
        ideal = tab
        if (a.out is not None or robust) and tab.feasible_count == tab.lengths.size:
            check = verify_seek_table(tab, [loop, *others], eps, u_max=u_max_v)
    dt = float(loop.model.dt)
    feasible = ideal.feasible_count
    n = ideal.lengths.size
    if feasible < n:
        i = int(np.flatnonzero(ideal.k_star == NEVER)[0])
        failure = failure or (
            f"seek-table: row {i} (length {ideal.lengths[i]:g}) does not settle within "
            f"±{eps_design:g}{' on every variant' if robust else ''} inside the horizon "
            f"M = {ideal.control_horizon}, N = "
            f"{ideal.horizon} ({n - feasible}/{n} rows infeasible); widen --settle-band, relax "
            "the limits or pass a longer --control-horizon/--horizon"
        )
    if check is not None and header and not check.ok:
        failure = f"seek-table --out {a.out}: {check.message}"
    late = np.zeros(0, dtype=int)
    warnings: list[str] = []
    if check is not None and not failure:
        # the claim: every row settles by its k* on every variant, in the full band
        sf = np.asarray(check.settle_float)
        kk = np.asarray((tab if header else ideal).k_star)
        miss = (sf == NEVER) | (sf > kk[None, :])
        late = np.flatnonzero(miss.any(axis=0))
        if late.size and not robust:  # designed for variant 0 only: say where it does not hold
            j = int(np.flatnonzero(miss.any(axis=1))[0])
            warnings.append(
                f"{late.size}/{n} rows settle after their k* on plant variant(s) other than "
                f"the design's (first: variant {j}); the table holds on its model only -- pass "
                "--robust (every variant, a band margin) or --uncertainty"
            )
        if late.size and robust:
            i = int(late[0])
            j = int(np.flatnonzero(miss[:, i])[0])
            failure = (
                f"seek-table --robust: row {i} (length {L[i]:g}) settles at "
                f"{settle_json(sf[j, i])} on variant {j}, after its k* = {int(kk[i])} "
                f"({late.size} row(s) late); pass a larger --tighten or a longer "
                "--control-horizon"
            )
    drawn: Any = None
    if lt is not None and not failure:
        # the claim answers the user's question: do the rows hold on the drive line? (the
        # exported rows of a header are the guarded redesign: played on the same fresh drives)
        drawn = lt.verified
        if header and tab is not lt.table:
            from ..drive_yield import drawn_loops, table_yield
            from ..plants import resolve_plant

            fresh = drawn_loops(resolve_plant(a.plant), a.drawn_drives, drawn.seed)
            drawn = table_yield(
                fresh, tab, float(eps), u_max=u_max_v, seed=drawn.seed, workers=a.workers,
                scheduler=a.scheduler,
            )  # fmt: skip
        if drawn.by_k_star_plus_1 < a.required_yield:
            failure = (
                f"seek-table --uncertainty: {drawn.claim}, below --yield "
                f"{a.required_yield:g} after {lt.rounds} scenario round(s); pass more "
                "--scenarios or --rounds, a larger --tighten, a wider --settle-band, or fit a "
                "plant file whose uncertainty set is narrower"
            )
    status = "ok" if not failure else ("infeasible" if feasible < n else "verification_failed")
    # the table the user gets: the exported (int16-guarded) one for a header, so the
    # JSON, the printed table and the header's arrays and metadata say the same k*, M, N
    prod = tab if header and not failure else ideal
    # minimal for the band eps: the float design's certificate, where the row kept its k*
    minimal = np.asarray(ideal.minimal, dtype=bool) & (prod.k_star == ideal.k_star)
    data: dict[str, Any] = {
        "status": status,
        "lengths": prod.lengths.tolist(),
        "k_star": settle_json(prod.k_star),  # null: infeasible
        "minimal": minimal.tolist(),
        "feasible": feasible,
        "certified": int(np.sum(minimal)),
        "control_horizon": int(prod.control_horizon),
        "horizon": int(prod.horizon),
        "control_horizons": np.asarray(prod.control_horizons).tolist(),
        "horizons": np.asarray(prod.horizons).tolist(),
        "k_star_design": settle_json(ideal.k_star),
        "solve_ms": tab.solve_ms + (ideal.solve_ms if ideal is not tab else 0.0),
        "lp_count": tab.lp_count,
        "out": None,
    }
    if robust:
        data["robust"] = {
            "models": 1 + len(others_design),
            "settle_band": float(eps),
            "design_band": eps_design,
            "tighten": float(a.tighten),
            "claim": (
                f"every row designed for {1 + len(others_design)} model(s) at once in "
                f"±{eps_design:g}; verified by simulation on each in ±{float(eps):g}: "
                f"{n - late.size}/{n} rows settle by k* on each of the {1 + len(others)} "
                "variant(s)"
                if check is not None
                else "not verified (infeasible rows)"
            ),
        }
    if drawn is not None:
        # two tables when a header's int16 guard redesigned the rows: say which is which
        redesigned = drawn is not lt.verified
        data["drawn_drives"] = drawn.to_dict()
        data["drawn_drives"]["required_yield"] = a.required_yield
        data["drawn_drives"]["table"] = (
            "the exported rows (the int16-guarded redesign of the scenario design)"
            if redesigned
            else "the exported rows (the scenario design)"
        )
        data["scenario_design"] = lt.to_dict()
        data["scenario_design"]["table"] = (
            "the float scenario design, before the int16-guarded redesign that was exported "
            "(its yield is in drawn_drives)"
            if redesigned
            else "the exported rows"
        )
    if check is not None:
        if header:
            data["verification"] = check.to_dict()
        else:  # the file holds float rows: its check is theirs (no int16 verdict)
            data["verification"] = {
                "scope": f"float rows on {check.settle_float.shape[0]} loop(s)",
                "ok": not late.size,
                "late_rows": late.tolist(),
                "rows": [
                    {k: r[k] for k in ("length", "k_star", "settle_float")} for r in check.rows()
                ],
            }
        data["settle_float"] = settle_json(check.settle_float[0])
        data["settle_int16"] = settle_json(check.settle_int16[0]) if header else None
        data["prefix"] = prefix
    data["warnings"] = warnings
    if failure:
        data["error"] = failure
    if a.out is not None and not failure and check is not None:
        meta: dict[str, Any] = {
            "control_horizon": int(prod.control_horizon),
            "horizon": int(prod.horizon),
        }
        for key, value in (
            ("u_max", u_max_v),
            ("du_max", a.du_max),
            ("r_max", a.r_max),
            ("dr_max", a.dr_max),
        ):
            if value is not None:
                meta[key] = float(value)
        if robust:  # what the rows were designed for (the header says it beside k*)
            meta["designed_for_models"] = 1 + len(others_design)
            meta["design_band"] = eps_design
        export_seek_table(
            a.out,
            check,
            prefix=prefix,
            units=unit_name or "output units",
            u_units=input_unit or "plant-input units",
            metadata=meta,
            minimal=minimal.astype(int),
        )
        data["out"] = str(a.out)

    def human() -> None:
        from rich.console import Console
        from rich.table import Table

        con = Console()
        t = Table(title=f"seek table, band ±{eps:g}, M = {prod.control_horizon}")
        t.add_column("length", justify="right")
        t.add_column("k*", justify="right")
        t.add_column("time (ms)", justify="right")
        t.add_column("minimal", justify="center")
        if check is not None:
            t.add_column("settle float", justify="right")
            t.add_column("settle int16" if header else "", justify="right")
        for i in _rows(prod.lengths.size):
            k = int(prod.k_star[i])
            ok = k != NEVER
            cells = [
                f"{prod.lengths[i]:g}",
                str(k) if ok else "infeasible",
                f"{k * dt * 1e3:.3f}" if ok else "-",
                ("yes" if minimal[i] else "unproven") if ok else "-",
            ]
            if check is not None:
                sf, sq = int(check.settle_float[0, i]), int(check.settle_int16[0, i])
                cells.append("never" if sf == NEVER else str(sf))
                cells.append(("never" if sq == NEVER else str(sq)) if header else "")
            t.add_row(*cells)
        con.print(t)
        con.print(
            f"{feasible}/{prod.lengths.size} feasible, {data['certified']} certified minimal; "
            f"M = {prod.control_horizon}, N = {prod.horizon}; {data['lp_count']} LPs, "
            f"{data['solve_ms']:.0f} ms"
            + (f"; written to {data['out']}" if data["out"] else "")
            + (f"; int16 scaling: {check.scaling}" if check is not None and header else "")
        )

    for w in warnings:
        echo_err(f"warning: {w}")
    emit(data, json_out, human)
    if failure:  # exit 2 with --json too; nothing was written
        raise InfeasibleError(failure, suggestion="widen --settle-band or lengthen the horizon")


def _default_prefix(name: str) -> str:
    """A C prefix from a plant or model name (``my-vcm`` -> ``my_vcm``)."""
    ident = re.sub(r"[^0-9A-Za-z_]", "_", name).strip("_").lower() or "seek"
    return ident if not ident[0].isdigit() else "s_" + ident


def _is_header(out: Path | None) -> bool:
    return out is not None and Path(out).suffix.lower() == ".h"


def register(app: typer.Typer) -> None:
    """Add the ``seek-table`` command to ``app``."""
    app.command("seek-table")(seek_table_command)
