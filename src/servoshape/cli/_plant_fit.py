"""``servoshape plant fit FRF.csv --dt S --out plant.toml``: a measured FRF to a plant file.

Reads the FRF table (:func:`servoshape.frf.read_frf`), fits the modal model
(:func:`servoshape.frf.fit_frf`) and writes a modal plant file that
``servoshape plant show`` and :func:`servoshape.load_plant_file` accept; each
``variant`` of the CSV becomes a variant of the plant, and the file's
``[uncertainty]`` section holds the fit's parameter uncertainties (and the
line's spread when there are several drives).  The units of the columns are
checked (a ``phase_deg`` column in radians, a frequency column in kHz or
rad/s) and a fit whose residual is far above the noise of the data is
refused unless ``--accept-poor-fit`` is given (then it is written with the
warning in the JSON ``warnings`` and a comment in the file).  The file is
checked by loading it before it is moved into place, so a failed fit writes
nothing, and errors name the user's files, never a temporary one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from ..errors import ConfigError, ParameterError, check_positive
from ..frf import FRF, MAX_ORDER, fit_frf, read_frf
from ._common import CommandArgs, ConfigOpt, JsonOpt, emit, resolve_config

__all__ = ["fit"]


def _order(text: str) -> int | str:
    t = str(text).strip().lower()
    if t == "auto":
        return "auto"
    try:
        n = int(t)
    except ValueError:
        n = -1
    if not 0 <= n <= MAX_ORDER:
        msg = f"--order: must be 'auto' or an integer 0..{MAX_ORDER} (resonances), got {text!r}"
        raise ParameterError(msg)
    return n


def _delay(text: str) -> float | str:
    t = str(text).strip().lower()
    if t == "auto":
        return "auto"
    try:
        d = float(t)
    except ValueError:
        d = -1.0
    if not d >= 0 or d == float("inf"):
        msg = f"--delay: must be 'auto' or a delay in seconds >= 0, got {text!r}"
        raise ParameterError(msg)
    return d


def _rigid(text: str, option: str = "--rigid-body") -> bool | str:
    t = str(text).strip().lower()
    table: dict[str, bool | str] = {"auto": "auto", "yes": True, "no": False}
    if t not in table:
        msg = f"{option}: must be auto, yes or no, got {text!r}"
        raise ParameterError(msg)
    return table[t]


def _read_drives(paths: list[Path]) -> list[FRF]:
    """The drives of every file; with several files a file without ``variant`` is its stem."""
    drives: list[FRF] = []
    seen: dict[str, str] = {}
    for p in paths:
        for d in read_frf(p):
            if len(paths) > 1 and d.label == "nominal":
                d = FRF(d.freq, d.response, p.stem, d.source, d.lines, d.freq_column)
            if d.label in seen:
                msg = (
                    f"{p}: drive {d.label!r} is also in {seen[d.label]}; give each drive its own "
                    "label (file name or variant column)"
                )
                raise ConfigError(msg)
            seen[d.label] = str(p)
            drives.append(d)
    return drives


class PlantFitArgs(CommandArgs):
    """The options of ``servoshape plant fit`` (flags and ``--config`` keys)."""

    frf: list[Path]
    dt: float | None
    out: Path | None
    order: str
    delay: str
    rigid_body: str
    residue_s: str
    max_order: int
    name: str | None
    units_in: str | None
    units_out: str | None
    accept_poor_fit: bool


def fit(
    ctx: typer.Context,
    frf: Annotated[
        list[Path],
        typer.Argument(
            help=(
                "FRF table(s) (.csv): freq_hz + mag_db,phase_deg ...; several files (or a "
                "variant column) are several drives of one line, the first is the nominal."
            )
        ),
    ],
    dt: Annotated[
        float | None,
        typer.Option("--dt", help="The drive's controller sample period, s (required)."),
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="Plant file to write (.toml, required).")
    ] = None,
    order: Annotated[
        str, typer.Option("--order", help="Number of resonances, or 'auto' (BIC).")
    ] = "auto",
    delay: Annotated[
        str, typer.Option("--delay", help="Input delay in s, or 'auto' (searched).")
    ] = "auto",
    rigid_body: Annotated[
        str, typer.Option("--rigid-body", help="Fit a rigid body 1/s^2: auto, yes or no.")
    ] = "auto",
    residue_s: Annotated[
        str,
        typer.Option("--residue-s", help="Fit numerators b s + k: auto (BIC), yes or no."),
    ] = "auto",
    max_order: Annotated[
        int, typer.Option("--max-order", help="Largest order tried by --order auto.")
    ] = 12,
    name: Annotated[
        str | None, typer.Option("--name", help="Plant name (default: the file stem).")
    ] = None,
    units_in: Annotated[
        str | None, typer.Option("--units-in", help="Plant input unit, e.g. A.")
    ] = None,
    units_out: Annotated[
        str | None, typer.Option("--units-out", help="Plant output unit, e.g. um.")
    ] = None,
    accept_poor_fit: Annotated[
        bool,
        typer.Option(
            "--accept-poor-fit",
            help="Write a fit whose residual is far above the data's noise (with a warning).",
        ),
    ] = False,
    json_out: JsonOpt = False,
    config: ConfigOpt = None,
) -> None:
    """Fit a modal plant (rigid body, resonances, delay) to a measured FRF; write a plant file."""
    a = resolve_config(ctx, config, PlantFitArgs)
    if a.dt is None:
        msg = "--dt: required (the drive's controller sample period in s), e.g. --dt 5e-5"
        raise ParameterError(msg)
    period = check_positive("--dt", a.dt, unit="s")
    if a.out is None:
        msg = "--out: required (the plant file to write, .toml), e.g. --out drive.toml"
        raise ParameterError(msg)
    target = Path(a.out)
    if target.suffix.lower() != ".toml":
        msg = f"--out: the plant file must end in .toml, got {str(target)!r}"
        raise ParameterError(msg)
    units: dict[str, str] = {}
    if a.units_in:
        units["input"] = str(a.units_in)
    if a.units_out:
        units["output"] = str(a.units_out)
    result = fit_frf(
        _read_drives([Path(p) for p in a.frf]),
        dt=period,
        order=_order(a.order),  # type: ignore[arg-type]
        delay=_delay(a.delay),  # type: ignore[arg-type]
        rigid_body=_rigid(a.rigid_body),  # type: ignore[arg-type]
        residue_s=_rigid(a.residue_s, "--residue-s"),  # type: ignore[arg-type]
        max_order=int(a.max_order),
        accept_poor_fit=bool(a.accept_poor_fit),
    )
    text = result.to_toml(name=a.name, units=units or None)
    # the file is loaded (as the target, so errors name it) before it replaces anything
    from ..plants.files import write_modal_plant_file

    write_modal_plant_file(target, text)
    data: dict[str, Any] = {**result.to_dict(), "out": str(target)}
    uset, how = result.uncertainty_set()
    data["uncertainty"] = None if uset is None else uset.to_dict()
    data["uncertainty_note"] = how
    if result.warnings:
        import sys

        for w in result.warnings:
            print(f"warning: {w}", file=sys.stderr)

    def human() -> None:
        from rich.console import Console
        from rich.table import Table

        con = Console()
        for v in result.variants:
            t = Table(
                title=(
                    f"{v.label}: {v.n_modes} resonance(s)"
                    + (", rigid body" if v.rigid_body else "")
                    + f", delay {v.delay:.4g} s ({v.delay / period:.3g} samples)"
                )
            )
            for col in ("#", "freq [Hz]", "zeta", "residue", "residue_s"):
                t.add_column(col, justify="right")
            sig = v.uncertainty.modes if v.uncertainty is not None else (None,) * len(v.modes)
            for i, (m, sm) in enumerate(zip(v.modes, sig, strict=True)):

                def pm(x: float, dx: float | None, fmt: str) -> str:
                    return f"{x:{fmt}}" + (f" ± {dx:.2g}" if dx else "")

                t.add_row(
                    str(i),
                    pm(m.freq, None if sm is None else sm.freq, ".6g"),
                    pm(m.zeta, None if sm is None else sm.zeta, ".4g"),
                    pm(m.residue, None if sm is None else sm.residue, ".6g"),
                    f"{m.residue_s:.4g}",
                )
            con.print(t)
            u = v.uncertainty
            if u is not None:
                con.print(
                    f"uncertainty (1 sigma, Jacobian): gain {u.gain:.3g}, delay {u.delay:.3g} s; "
                    + ("reliable" if u.reliable else f"unreliable: {u.note}")
                )
            con.print(
                f"gain {v.gain:.6g}; fit error over {v.band[0]:.4g}-{v.band[1]:.4g} Hz "
                f"({v.n_points} points): {v.err_db_rms:.3g} dB RMS, {v.err_db_max:.3g} dB max, "
                f"{v.err_deg_rms:.3g} deg RMS, {v.err_deg_max:.3g} deg max"
            )
        con.print(f"plant file: {target}")

    emit(data, json_out, human)
