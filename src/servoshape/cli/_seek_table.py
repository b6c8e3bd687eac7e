"""``servoshape seek-table``: minimum-time closed-loop seeks for many lengths at once."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from ..errors import ParameterError
from ..export import export_arrays
from ._common import ConfigOpt, JsonOpt, emit, resolve_config
from ._seek import _loop_from_model, _loops_from_plant

__all__ = ["parse_lengths", "register"]

_MAX_LENGTHS = 100_000
_OUT_FORMATS = (".csv", ".h", ".json", ".npz")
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


def _write_table(out: Path, tab: Any, metadata: dict[str, Any]) -> None:
    """Export ``length``, ``k_star``, ``minimal`` (and ``r`` except in CSV) to ``out``."""
    n, m = tab.lengths.size, int(tab.control_horizon)
    fmt = Path(out).suffix.lower()
    arrays: dict[str, Any] = {
        "length": tab.lengths,
        "k_star": tab.k_star.astype(float),
        "minimal": tab.minimal.astype(int),
    }
    if fmt != ".csv":  # CSV holds 1-D columns only
        # infeasible rows: NaN (no reference); a C header holds finite numbers only
        fill = 0.0 if fmt == ".h" else math.nan
        r = np.full((n, m), fill)
        for i, ri in enumerate(tab.r):
            if ri.size:
                r[i] = np.asarray(ri, dtype=float)[:, 0]
        arrays["r"] = r
    # C header: integer columns exactly in int16 (shift 0)
    shifts = {"k_star": 0, "minimal": 0} if fmt == ".h" else None
    export_arrays(out, arrays, metadata=metadata, shifts=shifts)


def _rows(n: int, count: int = 9) -> list[int]:
    """Indices of the rows shown: all of a short table, else first, some middle, last."""
    if n <= count:
        return list(range(n))
    return sorted(set(np.rint(np.linspace(0, n - 1, count)).astype(int).tolist()))


def seek_table_command(
    ctx: typer.Context,
    lengths: Annotated[str, typer.Option("--lengths", help=_LENGTHS_HELP)],
    settle_band: Annotated[
        float, typer.Option("--settle-band", help="Settle half-width eps (output units).")
    ],
    plant: Annotated[str | None, typer.Option("--plant", help="Built-in plant name.")] = None,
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
        bool,
        typer.Option("--energy/--no-energy", help="Minimum-energy QP per length (slow)."),
    ] = False,
    variant: Annotated[int, typer.Option("--variant", help="Plant variant.")] = 0,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Export length, k_star, minimal and r (M samples per length, then hold "
            "the length) to FILE.csv|.npz|.json|.h (CSV: no r).",
        ),
    ] = None,
    json_out: JsonOpt = False,
    config: ConfigOpt = None,
) -> None:
    """Tabulate the minimum settle time of many seek lengths (certified) for firmware."""
    from ..seek import seek_table

    p = resolve_config(ctx, config, seek_table_command)
    if (p["plant"] is None) == (p["model"] is None):
        msg = "seek-table: give exactly one of --plant NAME or --model MODEL.json"
        raise ParameterError(msg)
    L = parse_lengths(p["lengths"])
    _check_out(p["out"])
    limits: dict[str, float] = {}
    if p["plant"] is not None:
        # the plant's seek horizons are not used: the table's horizon policy sets M
        loops, limits, _ = _loops_from_plant(p["plant"], int(p["variant"]), False)
        loop = loops[0]
    else:
        loop = _loop_from_model(p["model"])
    u_max_v = p["u_max"] if p["u_max"] is not None else limits.get("u_max")
    tab = seek_table(
        loop,
        L,
        p["settle_band"],
        horizon=p["horizon"],
        control_horizon=p["control_horizon"],
        energy=bool(p["energy"]),
        u_max=u_max_v,
        du_max=p["du_max"],
        r_max=p["r_max"],
        dr_max=p["dr_max"],
    )
    dt = float(loop.model.dt)
    feasible, certified = tab.feasible_count, int(np.sum(tab.minimal))
    data: dict[str, Any] = {
        "lengths": tab.lengths.tolist(),
        "k_star": tab.k_star.tolist(),
        "minimal": tab.minimal.tolist(),
        "feasible": feasible,
        "certified": certified,
        "control_horizon": tab.control_horizon,
        "horizon": tab.horizon,
        "solve_ms": tab.solve_ms,
        "lp_count": tab.lp_count,
        "out": None,
    }
    if p["out"] is not None and feasible > 0:  # no NaN-only table for a failed run
        meta: dict[str, Any] = {
            "dt": dt,
            "settle_band": float(p["settle_band"]),
            "control_horizon": int(tab.control_horizon),
            "horizon": int(tab.horizon),
        }
        for key, value in (
            ("u_max", u_max_v),
            ("du_max", p["du_max"]),
            ("r_max", p["r_max"]),
            ("dr_max", p["dr_max"]),
        ):
            if value is not None:
                meta[key] = float(value)
        _write_table(p["out"], tab, meta)
        data["out"] = str(p["out"])

    def human() -> None:
        from rich.console import Console
        from rich.table import Table

        con = Console()
        t = Table(title=f"seek table, band ±{p['settle_band']:g}, M = {tab.control_horizon}")
        t.add_column("length", justify="right")
        t.add_column("k*", justify="right")
        t.add_column("time (ms)", justify="right")
        t.add_column("minimal", justify="center")
        for i in _rows(tab.lengths.size):
            k = int(tab.k_star[i])
            ok = k >= 0
            t.add_row(
                f"{tab.lengths[i]:g}",
                str(k) if ok else "infeasible",
                f"{k * dt * 1e3:.3f}" if ok else "-",
                ("yes" if tab.minimal[i] else "unproven") if ok else "-",
            )
        con.print(t)
        con.print(
            f"{feasible}/{tab.lengths.size} feasible, {certified} certified minimal; "
            f"M = {tab.control_horizon}, N = {tab.horizon}; {tab.lp_count} LPs, "
            f"{tab.solve_ms:.0f} ms" + (f"; written to {data['out']}" if data["out"] else "")
        )

    msg = (
        f"seek-table: no length of {p['lengths']!r} settles within ±{p['settle_band']:g} "
        f"inside the horizon M = {tab.control_horizon}, N = {tab.horizon}; widen "
        "--settle-band, relax the limits or pass a longer --control-horizon/--horizon"
    )
    emit(data, bool(p["json_out"]), human, ok=feasible > 0, failure=msg)


def register(app: typer.Typer) -> None:
    """Add the ``seek-table`` command to ``app``."""
    app.command("seek-table")(seek_table_command)
