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
from ..profiles import Method, Profile, ShapedProfile, shape_profile, time_optimal_profile
from ..shapers import ShapeFilter, parse_shaper_spec
from ._common import CommandArgs, ConfigOpt, JsonOpt, emit, plant_option, resolve_config

__all__ = ["register"]

_METHODS: dict[str, Method] = {"optimal": "optimal", "zhou2005": "zhou2005"}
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


class ProfileArgs(CommandArgs):
    """The options of ``servoshape profile`` (flags and ``--config`` keys)."""

    distance: float | None
    a_max: float | None
    v_max: float | None
    gain: float | None
    decel_max: float | None
    method: str
    dt: float | None
    shaper: list[str] | None
    out: Path | None
    plant: str | None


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
    plant: Annotated[
        str | None,
        plant_option(
            help="Built-in plant or plant file: limits, gain and dt from its seek set-up; "
            "the profile is then simulated on every variant.",
        ),
    ] = None,
    json_out: JsonOpt = False,
) -> None:
    """Time-optimal seek command under current and velocity limits, optionally shaped."""
    a = resolve_config(ctx, config, ProfileArgs)
    drive = None
    distance, a_max, v_max, gain, dt = a.distance, a.a_max, a.v_max, a.gain, a.dt
    if a.plant is not None:
        from ..plants import resolve_plant

        drive = resolve_plant(str(a.plant))
        sd = drive.seek_defaults
        a_max = sd.u_max if a_max is None else a_max
        v_max = sd.v_max if v_max is None else v_max
        gain = drive.accel_gain() if gain is None else gain
        dt = drive.input_dt if dt is None else dt
        if gain is None:
            msg = (
                f"--plant {drive.name!r}: no rigid-body mode, so no acceleration gain; "
                "pass --gain (output units / sample^2 per input unit)"
            )
            raise ParameterError(msg)
        if v_max is None and distance is not None and a_max is not None:
            # no velocity limit in the set-up: one the bang-bang seek never reaches
            reach = math.sqrt(abs(float(gain) * float(a_max) * float(distance)))
            v_max = 10.0 * reach + 1.0
    if distance is None or a_max is None or v_max is None or gain is None:
        given = {"distance": distance, "a_max": a_max, "v_max": v_max, "gain": gain}
        missing = [f"--{k.replace('_', '-')}" for k, v in given.items() if v is None]
        msg = f"profile needs {', '.join(missing)} (on the command line or in --config)"
        raise ParameterError(msg)
    profile_method = _METHODS.get(a.method)
    if profile_method is None:
        msg = f"--method must be 'optimal' or 'zhou2005'; got {a.method!r}"
        raise ParameterError(msg)
    specs = list(a.shaper or [])
    k = check_positive("--gain", gain)
    step = 1.0 if dt is None else check_positive("--dt", dt, unit="s")
    if specs and dt is None:
        msg = (
            f"--shaper {specs[0]!r}: FREQ is in Hz, so the sample period is needed; "
            "pass --dt DT in s (e.g. --dt 2e-5)"
        )
        raise ParameterError(msg)
    # samples units at any dt: Kb = K/dt^2 with Ka = K keeps v in tracks/sample
    try:
        kb = k / step**2 if step * step > 0 else math.inf
    except OverflowError:  # step**2 beyond the float range
        kb = 0.0
    if not math.isfinite(kb) or not kb > 0:
        msg = (
            f"--dt {step!r} s: the position gain --gain/dt^2 = {k:g}/{step:g}^2 is outside "
            "the float range; pass a --dt nearer the drive's sample period (e.g. 2e-5)"
        )
        raise ParameterError(msg)
    base = time_optimal_profile(
        distance,
        a_max,
        v_max,
        gain=kb,
        dt=step,
        velocity_gain=k,
        decel_max=a.decel_max,
        method=profile_method,
    )
    filters: list[ShapeFilter] = [parse_shaper_spec(s, step) for s in specs]
    res: Profile | ShapedProfile = shape_profile(base, *filters) if filters else base
    data = res.to_dict()
    data["dt"] = dt
    data["method"] = base.method
    data["shapers"] = [f.name for f in filters]
    if isinstance(res, ShapedProfile):
        data["base_samples"] = base.samples
        data["limits_ok"] = res.limits_ok
    if drive is not None:
        data["plant"] = _simulate_on(drive, res.u, float(distance))
    if a.out is not None:
        meta: dict[str, Any] = {"samples": res.samples, "method": base.method, "dt": step}
        if drive is not None and Path(a.out).suffix.lower() == ".h":
            # the int16 command is what firmware plays: simulate it before writing
            check = _verify_int16(drive, res.u, float(distance))
            q_u = check.pop("q")
            data["int16"] = check
            meta["int16_settle_samples"] = [r["settle_int16"] for r in check["variants"]]
            quantised = {"u": (q_u, check["shift"])}
        else:
            check, quantised = None, None
        if check is None or check["ok"]:
            export_arrays(
                a.out,
                {"u": res.u, "position": res.position, "velocity": res.velocity},
                metadata=meta,
                quantised=quantised,
            )
            data["out"] = str(a.out)
    unit = drive.units.get("output", "track") if drive is not None else "tracks"

    def human() -> None:
        _print_table(
            f"{base.method} profile, {distance:g} {unit}",
            [
                ("samples", res.samples),
                ("duration (ms)", res.samples * step * 1e3 if dt else None),
                ("m1", base.m1),
                ("n1", base.n1),
                ("alpha", base.alpha),
                (f"final position ({unit})", res.final_position),
                (f"final velocity ({unit}/sample)", res.final_velocity),
                ("peak |u|", res.peak_u),
                (f"peak |v| ({unit}/sample)", res.peak_v),
                ("shapers", ", ".join(data["shapers"]) or None),
                *(
                    (
                        f"settle on {row['variant']} (samples)",
                        "never" if row["settle_samples"] is None else row["settle_samples"],
                    )
                    for row in (data.get("plant") or {}).get("variants", [])
                ),
            ],
        )

    int16 = data.get("int16") or {}
    emit(
        data,
        json_out,
        human,
        ok=bool(data.get("limits_ok", True)) and bool(int16.get("ok", True)),
        failure=int16.get("message")
        or "the shaped command exceeds the profile's current or velocity limit",
    )


def _verify_int16(drive: Any, u: Any, distance: float) -> dict[str, Any]:
    """Settle of the float and of the int16 command on every variant (within 1 sample)."""
    from ..export import dequantise, quantise_int16

    cmd = np.asarray(u, dtype=float)
    _q, shift = quantise_int16(cmd, "array")
    # first-order error feedback: each sample carries the rounding error so far, so the
    # integer command sums exactly to the float one (the rigid body ends at rest) and the
    # position error stays within n/2 LSB; every value is within one LSB of the float
    x = cmd * 2.0 ** int(shift)
    q = np.empty(x.size, dtype=np.int64)
    carry = 0.0
    for i, v in enumerate(x):
        q[i] = int(np.clip(np.round(v + carry), -32767, 32767))
        carry += v - q[i]
    back = dequantise(q, shift)
    fl = _simulate_on(drive, cmd, distance)["variants"]
    qd = _simulate_on(drive, back, distance)["variants"]
    rows = []
    message = ""
    for a, b in zip(fl, qd, strict=True):
        sf, sq = a.get("settle_samples"), b.get("settle_samples")
        rows.append({"variant": a["variant"], "settle_float": sf, "settle_int16": sq})
        # None: never settles (the key is absent without a settle band)
        never = "settle_samples" in b and sq is None and sf is not None
        if (never or (sf is not None and sq is not None and sq > sf + 1)) and not message:
            v = a["variant"]
            what = f"never settles on {v!r}" if sq is None else f"settles on {v!r} at sample {sq}"
            message = (
                f"--out: the int16 command (shift {int(shift)}) {what}, the float one at "
                f"{sf} (more than 1 later); nothing written; "
                "export float (.csv/.npz/.json) or widen the settle band"
            )
    return {
        "ok": not message,
        "message": message,
        "q": q,
        "shift": int(shift),
        "max_error": float(np.max(np.abs(back - cmd))) if cmd.size else 0.0,
        "variants": rows,
    }


def _simulate_on(drive: Any, u: Any, distance: float) -> dict[str, Any]:
    """The command applied open loop to every variant: settle sample and residual p-p."""
    from ..metrics import settle_index
    from ..sim import simulate

    cmd = np.asarray(u, dtype=float)
    n = cmd.size
    uu = np.concatenate([cmd, np.zeros(max(2000, 2 * n))])
    eps = drive.seek_defaults.settle_band
    rows = []
    for i, label in enumerate(drive.variant_labels):
        y = np.asarray(simulate(drive.discrete(i), uu))[:, 0]
        tail = y[n:]
        row: dict[str, Any] = {
            "variant": label,
            "residual_pp": float(tail.max() - tail.min()),
            "final_position": float(y[-1]),
        }
        if eps is not None:
            k = settle_index(y, distance, float(eps))  # None (null): never in the simulation
            row["settle_samples"] = None if k is None else int(max(k, n))
            row["settle_ms"] = None if k is None else int(max(k, n)) * drive.input_dt * 1e3
        rows.append(row)
    return {
        "name": drive.name,
        "settle_band": eps,
        "units": dict(drive.units),
        "variants": rows,
    }


class ShaperArgs(CommandArgs):
    """The options of ``servoshape shaper`` (flags and ``--config`` keys)."""

    spec: str
    dt: float | None
    plot: Path | None
    out: Path | None
    plant: str | None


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
    plant: Annotated[
        str | None,
        plant_option(help="Built-in plant or plant file: dt = its plant-input period."),
    ] = None,
    config: ConfigOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """One shape filter realised exactly at the sample rate: taps, residual, insensitivity."""
    a = resolve_config(ctx, config, ShaperArgs)
    dt = a.dt
    if a.plant is not None and dt is None:
        from ..plants import resolve_plant

        dt = resolve_plant(str(a.plant)).input_dt
    fl = parse_shaper_spec(a.spec, dt)
    data = fl.to_dict()
    data["dt"] = fl.dt
    if a.plot is not None:
        if Path(a.plot).suffix.lower() != ".png":
            msg = f"--plot must name a .png file; got {str(a.plot)!r}"
            raise ParameterError(msg)
        fl.plot(a.plot)
        data["plot"] = str(a.plot)
    if a.out is not None:
        export_arrays(a.out, {"taps": fl.taps}, metadata={"name": fl.name, "dt": fl.dt})
        data["out"] = str(a.out)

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

    emit(data, json_out, human)


def register(app: typer.Typer) -> None:
    """Add ``profile`` and ``shaper`` to ``app``."""
    app.command("profile")(profile_cmd)
    app.command("shaper")(shaper_cmd)
