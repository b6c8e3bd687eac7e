"""``servoshape plants`` and ``servoshape plant show|export``: the benchmark plants.

``plants`` lists the built-in plants; ``plant show NAME`` prints the mode
table and writes a Bode plot of every variant; ``plant export NAME`` prints
the exact ZOH discrete model (input delay included) as JSON.  ``NAME`` may
also be the path of a ``.toml``/``.json`` plant file
(:mod:`servoshape.plants.files`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from ..errors import ParameterError, ServoshapeError, check_positive
from ..lti import ContinuousModel
from ..plants import Plant, get_plant, list_plants
from ._common import CommandArgs, ConfigOpt, JsonOpt, emit, resolve_config

__all__ = ["register"]

NameArg = Annotated[
    str, typer.Argument(help="Built-in plant name (see 'servoshape plants') or a .toml/.json file.")
]
VariantOpt = Annotated[int, typer.Option("--variant", help="Variant index (0 = nominal).")]


def _resolve_plant(name: str) -> Plant:
    """A built-in plant by name, or a plant file (the one rule: plants.resolve_plant)."""
    from ..plants import resolve_plant

    return resolve_plant(name)


def _summary(p: Plant) -> dict[str, Any]:
    return {
        "name": p.name,
        "description": p.description,
        "dt": p.dt,
        "input_dt": p.input_dt,
        "variants": p.n_variants,
        "loop_gains": list(p.loop_gains),
        "source": p.source,
        "units": dict(p.units),
        "has_controller": p.controller is not None,
        "seek": p.seek_defaults.to_dict(),
        "n_states": p.nominal.n_states,
        "delay": p.nominal.delay,
    }


def _poles(model: ContinuousModel) -> list[dict[str, float]]:
    """Natural frequency (Hz) and damping of each pole (one entry per conjugate pair)."""
    if model.n_states == 0:
        return []
    lam = np.linalg.eigvals(model.A)
    out = []
    for p in sorted((x for x in lam if x.imag >= 0), key=lambda x: (abs(x), x.imag)):
        w = abs(p)
        out.append({"freq": w / (2 * math.pi), "zeta": float(-p.real / w) if w > 0 else 1.0})
    return out


def _bode_png(p: Plant, out: Path, highlight: int) -> Path:
    """Write the Bode magnitude/phase of every variant (continuous, delay included)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .._io import output_set

    nyq = 0.5 / p.input_dt
    f = np.geomspace(max(1.0, nyq * 1e-4), nyq, 1500)
    fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(8, 6), layout="constrained")
    for i, model in enumerate(p.variants):
        h = model.freqresp(f)[:, 0, 0]
        mag = 20 * np.log10(np.maximum(np.abs(h), 1e-300))
        ph = np.degrees(np.unwrap(np.angle(h)))
        style: dict[str, Any] = (
            {"color": "k", "lw": 1.6, "zorder": 3, "label": p.variant_labels[i]}
            if i == highlight
            else {"lw": 0.7, "alpha": 0.6}
        )
        ax_m.semilogx(f, mag, **style)
        ax_p.semilogx(f, ph, **style)
    ax_m.set_ylabel(f"|P| [dB {p.units.get('output', 'y')}/{p.units.get('input', 'u')}]")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [Hz]")
    ax_m.set_title(f"{p.name}: {p.n_variants} variant(s), up to Nyquist of input_dt")
    ax_m.legend(loc="lower left", fontsize=8)
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    target = out / f"{p.name}_bode.png"
    try:
        with output_set() as files:  # nothing (not even the directory) is left on failure
            files.save_figure(target, fig, dpi=110)
    finally:
        plt.close(fig)
    return target


class PlantsArgs(CommandArgs):
    """The options of ``servoshape plants`` (none: a ``--config`` file may hold no key)."""


def _plants(ctx: typer.Context, json_out: JsonOpt = False, config: ConfigOpt = None) -> None:
    """List the built-in benchmark plants."""
    resolve_config(ctx, config, PlantsArgs)
    data = [_summary(get_plant(n)) for n in list_plants()]

    def human() -> None:
        from rich.console import Console
        from rich.table import Table

        t = Table(title="servoshape built-in plants")
        for col in ("name", "dt [s]", "input_dt [s]", "variants", "units", "ctrl", "description"):
            t.add_column(col)
        for d in data:
            t.add_row(
                d["name"],
                f"{d['dt']:.6g}",
                f"{d['input_dt']:.6g}",
                str(d["variants"]),
                f"{d['units'].get('input', '?')} -> {d['units'].get('output', '?')}",
                "yes" if d["has_controller"] else "no",
                d["description"],
            )
        Console().print(t)

    emit(data, json_out, human)


class PlantShowArgs(CommandArgs):
    """The options of ``servoshape plant show`` (flags and ``--config`` keys)."""

    name: str
    variant: int
    out: Path


def _show(
    ctx: typer.Context,
    name: NameArg,
    variant: VariantOpt = 0,
    out: Annotated[
        Path, typer.Option("--out", help="Directory for NAME_bode.png.", file_okay=False)
    ] = Path("."),
    json_out: JsonOpt = False,
    config: ConfigOpt = None,
) -> None:
    """Show a plant's mode table and write a Bode plot of all variants to DIR/NAME_bode.png."""
    a = resolve_config(ctx, config, PlantShowArgs)
    p = _resolve_plant(a.name)
    index = int(a.variant)
    model = p.variant(index)
    png = _bode_png(p, Path(a.out), index)
    modes = [
        {"freq": m.freq, "zeta": m.zeta, "residue": m.residue, "residue_s": m.residue_s}
        for m in model.modes
    ]
    data = {
        **_summary(p),
        "variant": index,
        "variant_label": p.variant_labels[index],
        "variant_labels": list(p.variant_labels),
        "gain": model.gain,
        "modes": modes,
        "poles": _poles(model),
        "limits": dict(p.limits),
        "figure": str(png),
    }

    def human() -> None:
        from rich.console import Console
        from rich.table import Table

        con = Console()
        con.print(f"[bold]{p.name}[/bold]: {p.description}")
        con.print(f"source: {p.source}")
        con.print(
            f"dt = {p.dt:.6g} s, input_dt = {p.input_dt:.6g} s, delay = {model.delay:.6g} s, "
            f"{model.n_states} states, variant {index} ({p.variant_labels[index]}) "
            f"of {p.n_variants}"
        )
        if modes:
            t = Table(title=f"modes (gain {model.gain:.6g})")
            for col in ("#", "freq [Hz]", "zeta", "residue", "residue_s"):
                t.add_column(col, justify="right")
            for i, m in enumerate(modes):
                t.add_row(
                    str(i),
                    f"{m['freq']:.6g}",
                    f"{m['zeta']:.4g}",
                    f"{m['residue']:.6g}",
                    f"{m['residue_s']:.6g}",
                )
        else:
            t = Table(title="poles (no modal table)")
            for col in ("#", "freq [Hz]", "zeta"):
                t.add_column(col, justify="right")
            for i, q in enumerate(data["poles"]):
                t.add_row(str(i), f"{q['freq']:.6g}", f"{q['zeta']:.4g}")
        con.print(t)
        con.print(f"Bode plot: {png}")

    emit(data, json_out, human)


def _discrete(p: Plant, index: int, period: float, *, given: bool) -> Any:
    """``p.discrete(index, period)``, refusing a period whose model is not finite (names --dt)."""
    from ..budget import check_samples

    delay = float(p.variant(index).delay)
    if given and delay > 0:  # the input delay becomes delay / dt states
        check_samples("--dt", delay / period, what="delay states", fix="pass a larger --dt")
    try:
        G = p.discrete(index, period)
        finite = all(np.all(np.isfinite(m)) for m in (G.A, G.B, G.C, G.D))
    except (ServoshapeError, ValueError, OverflowError, MemoryError) as exc:
        if not given:
            raise
        finite = False
        reason = (
            "the matrices hold NaN or inf"
            if isinstance(exc, ServoshapeError)
            else f"{type(exc).__name__}: {' '.join(str(exc).split())}"
        )
    else:
        reason = "the matrices hold NaN or inf"
    if not finite:
        msg = (
            f"--dt {period:g} s: the ZOH model of {p.name!r} at this period is not finite "
            f"({reason}); pass a period near the plant's input_dt {p.input_dt:g} s"
        )
        raise ParameterError(msg)
    return G


class PlantExportArgs(CommandArgs):
    """The options of ``servoshape plant export`` (flags and ``--config`` keys)."""

    name: str
    variant: int
    dt: float | None


def _export(
    ctx: typer.Context,
    name: NameArg,
    variant: VariantOpt = 0,
    dt: Annotated[
        float | None,
        typer.Option("--dt", help="Sample period in s (default: the plant's input_dt)."),
    ] = None,
    json_out: JsonOpt = False,
    config: ConfigOpt = None,
) -> None:
    """Print the exact ZOH discrete model (input delay included) from plant input to position."""
    a = resolve_config(ctx, config, PlantExportArgs)
    p = _resolve_plant(a.name)
    index = int(a.variant)
    p.variant(index)  # clear error for a bad index before anything else
    period = p.input_dt if a.dt is None else check_positive("--dt", a.dt, unit="s")
    G = _discrete(p, index, period, given=a.dt is not None)
    data = {"A": G.A, "B": G.B, "C": G.C, "D": G.D, "dt": G.dt}

    def human() -> None:
        from rich.console import Console

        Console().print(
            f"{p.name} variant {index} ({p.variant_labels[index]}): discrete model at "
            f"dt = {G.dt:.6g} s with {G.n_states} states (ZOH, delay {p.variant(index).delay:g} s "
            "included); use --json for the matrices"
        )

    emit(data, json_out, human)


def register(app: typer.Typer) -> None:
    """Add ``plants`` and the ``plant`` group (``show``, ``export``) to ``app``."""
    app.command("plants")(_plants)
    plant = typer.Typer(
        help="Inspect and export one plant.", no_args_is_help=True, rich_markup_mode=None
    )
    plant.command("show")(_show)
    plant.command("export")(_export)
    from ._plant_fit import fit

    plant.command("fit")(fit)
    app.add_typer(plant, name="plant")
