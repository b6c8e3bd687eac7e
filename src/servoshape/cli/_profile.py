"""``servoshape profile`` and ``servoshape shaper``: seek profiles and shape filters.

``profile`` computes a time-optimal seek command (Zhou & Misawa or the exact
discrete minimum time) in the paper's samples units -- distance in tracks,
``--v-max`` in tracks/sample, ``--gain`` ``K = Ka = Kb`` in tracks/sample^2 per
input unit -- optionally convolved with shape filters (``--shaper SPEC``,
FREQ in Hz, which needs ``--dt``).  ``shaper`` prints one filter.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from ..errors import ParameterError, check_positive
from ..export import export_arrays
from ..profiles import Profile, ShapedProfile, shape_profile, time_optimal_profile
from ..shapers import ShapeFilter, parse_shaper_spec
from ._common import ConfigOpt, JsonOpt, emit, resolve_config

__all__ = ["register"]

_SPEC_HELP = (
    "Shape filter, FREQ in Hz: zv|zvd|zvdd|mzv|oatf|neg:FREQ:ZETA, ei|ei2|ei3:FREQ:ZETA:VTOL, "
    "si:FREQ:ZETA:VTOL:WIDTH, rect:FREQ:ZETA[:ORDER]; join with + to convolve."
)


def _print_table(title: str, rows: list[tuple[str, Any]]) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=title)
    t.add_column("quantity")
    t.add_column("value", justify="right")
    for k, v in rows:
        t.add_row(k, "-" if v is None else (f"{v:.6g}" if isinstance(v, float) else str(v)))
    Console().print(t)


def profile_cmd(
    ctx: typer.Context,
    distance: Annotated[
        float | None, typer.Option("--distance", help="Seek length (tracks).")
    ] = None,
    a_max: Annotated[
        float | None, typer.Option("--a-max", help="Command limit (e.g. A), accelerating.")
    ] = None,
    v_max: Annotated[
        float | None, typer.Option("--v-max", help="Velocity limit (tracks/sample).")
    ] = None,
    gain: Annotated[
        float | None,
        typer.Option("--gain", help="K = Ka = Kb: tracks/sample^2 per input unit."),
    ] = None,
    decel_max: Annotated[
        float | None, typer.Option("--decel-max", help="Decelerating limit (optimal only).")
    ] = None,
    method: Annotated[str, typer.Option("--method", help="optimal or zhou2005.")] = "optimal",
    dt: Annotated[
        float | None,
        typer.Option("--dt", help="Sample period (s); needed for --shaper (FREQ in Hz)."),
    ] = None,
    shaper: Annotated[
        list[str] | None, typer.Option("--shaper", help=_SPEC_HELP + " Repeatable.")
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="Write u, position, velocity (.csv/.npz/.json/.h).")
    ] = None,
    config: ConfigOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Time-optimal seek command under current and velocity limits, optionally shaped."""
    p = resolve_config(ctx, config, profile_cmd)
    missing = [
        f"--{k.replace('_', '-')}" for k in ("distance", "a_max", "v_max", "gain") if p[k] is None
    ]
    if missing:
        msg = f"profile needs {', '.join(missing)} (on the command line or in --config)"
        raise ParameterError(msg)
    if p["method"] not in ("optimal", "zhou2005"):
        msg = f"--method must be 'optimal' or 'zhou2005'; got {p['method']!r}"
        raise ParameterError(msg)
    specs = list(p["shaper"] or [])
    k = check_positive("--gain", p["gain"])
    step = 1.0 if p["dt"] is None else check_positive("--dt", p["dt"], unit="s")
    if specs and p["dt"] is None:
        msg = (
            f"--shaper {specs[0]!r}: FREQ is in Hz, so the sample period is needed; "
            "pass --dt DT in s (e.g. --dt 2e-5)"
        )
        raise ParameterError(msg)
    # samples units at any dt: Kb = K/dt^2 with Ka = K keeps v in tracks/sample
    kb = k / step**2 if step * step > 0 else math.inf
    if not math.isfinite(kb):
        msg = (
            f"--dt {step!r} s: the position gain --gain/dt^2 = {k:g}/{step:g}^2 overflows; "
            "pass a larger --dt"
        )
        raise ParameterError(msg)
    base = time_optimal_profile(
        p["distance"],
        p["a_max"],
        p["v_max"],
        gain=kb,
        dt=step,
        velocity_gain=k,
        decel_max=p["decel_max"],
        method=p["method"],
    )
    filters: list[ShapeFilter] = [parse_shaper_spec(s, step) for s in specs]
    res: Profile | ShapedProfile = shape_profile(base, *filters) if filters else base
    data = res.to_dict()
    data["dt"] = p["dt"]
    data["method"] = base.method
    data["shapers"] = [f.name for f in filters]
    if isinstance(res, ShapedProfile):
        data["base_samples"] = base.samples
        data["limits_ok"] = res.limits_ok
    if p["out"] is not None:
        export_arrays(
            p["out"],
            {"u": res.u, "position": res.position, "velocity": res.velocity},
            metadata={"samples": res.samples, "method": base.method, "dt": step},
        )
        data["out"] = str(p["out"])

    def human() -> None:
        _print_table(
            f"{base.method} profile, {p['distance']:g} tracks",
            [
                ("samples", res.samples),
                ("duration (ms)", res.samples * step * 1e3 if p["dt"] else None),
                ("m1", base.m1),
                ("n1", base.n1),
                ("alpha", base.alpha),
                ("final position (tracks)", res.final_position),
                ("final velocity (tracks/sample)", res.final_velocity),
                ("peak |u|", res.peak_u),
                ("peak |v| (tracks/sample)", res.peak_v),
                ("shapers", ", ".join(data["shapers"]) or None),
            ],
        )

    emit(data, p["json_out"], human)


def shaper_cmd(
    ctx: typer.Context,
    spec: Annotated[str, typer.Argument(help=_SPEC_HELP)],
    dt: Annotated[float | None, typer.Option("--dt", help="Sample period (s).")] = None,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="PNG of V(f), impulse and sampled forms.")
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="Write the taps (.csv/.npz/.json/.h).")
    ] = None,
    config: ConfigOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """One shape filter realised exactly at the sample rate: taps, residual, insensitivity."""
    p = resolve_config(ctx, config, shaper_cmd)
    fl = parse_shaper_spec(p["spec"], p["dt"])
    data = fl.to_dict()
    if p["plot"] is not None:
        if Path(p["plot"]).suffix.lower() != ".png":
            msg = f"--plot must name a .png file; got {str(p['plot'])!r}"
            raise ParameterError(msg)
        fl.plot(p["plot"])
        data["plot"] = str(p["plot"])
    if p["out"] is not None:
        export_arrays(p["out"], {"taps": fl.taps}, metadata={"name": fl.name, "dt": fl.dt})
        data["out"] = str(p["out"])

    def human() -> None:
        band = data["insensitivity_5pct"]
        _print_table(
            fl.name,
            [
                ("taps", fl.samples),
                ("duration (ms)", fl.duration * 1e3),
                ("sampled duration (ms)", fl.sampled_duration * 1e3),
                ("min tap", float(np.min(fl.taps))),
                ("residual at design", max(data["residual_at_design"])),
                ("5% band low (Hz)", None if band is None else band["f_lo"]),
                ("5% band high (Hz)", None if band is None else band["f_hi"]),
            ],
        )

    emit(data, p["json_out"], human)


def register(app: typer.Typer) -> None:
    """Add ``profile`` and ``shaper`` to ``app``."""
    app.command("profile")(profile_cmd)
    app.command("shaper")(shaper_cmd)
