"""``servoshape loopshape``: design a band-limited Q filter (Chen et al. 2013)."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Annotated, Any

import typer

from ..errors import ParameterError, ServoshapeError, check_positive
from ..export import export_arrays
from ..loopshape import LoopshapeAnalysis, QDesign, analyse_baseline, design_q
from ._common import (
    CommandArgs,
    ConfigOpt,
    JsonOpt,
    echo_err,
    emit,
    plant_option,
    resolve_config,
)

__all__ = ["margin_warnings", "register"]

DEFAULT_FS = 26400.0  # Hz, the NSS benchmark's controller rate (without --plant)


def _plots(out: Path, q: QDesign, analysis: LoopshapeAnalysis | None) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .._io import output_set

    written = []
    ax = q.plot()
    figs = [(ax[0].figure, out / "q_design.png")]
    if analysis is not None:
        _fig, ax1 = plt.subplots(figsize=(7, 3.5))
        analysis.plot(ax1)
        figs.append((ax1.figure, out / "sensitivity_magnitude.png"))
    try:
        with output_set() as files:  # both figures or neither, no directory left on failure
            for fig, path in figs:
                written.append(str(files.save_figure(path, fig, dpi=100)))
    finally:
        for fig, _path in figs:
            plt.close(fig)
    return written


def _db(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x:.2f}"


#: default thresholds of the margin warnings: GM (dB), PM (deg), peak |S| (dB)
MIN_GAIN_MARGIN_DB = 6.0
MIN_PHASE_MARGIN_DEG = 30.0
MAX_SENSITIVITY_PEAK_DB = 6.0


def margin_warnings(
    analysis: LoopshapeAnalysis,
    *,
    min_gain_margin_db: float = MIN_GAIN_MARGIN_DB,
    min_phase_margin_deg: float = MIN_PHASE_MARGIN_DEG,
    max_sensitivity_peak_db: float = MAX_SENSITIVITY_PEAK_DB,
) -> list[str]:
    """One line per margin of the loop with ``Q`` beyond its threshold (worst stable case).

    The gain margin (dB), phase margin (deg) and peak ``|S|`` (dB) of every
    case that is stable with ``Q`` (the nominal loop first) are compared with
    the thresholds; each violated margin gives one line with its worst value,
    the case, the nominal value before ``Q``, the option and the fix.

    Parameters
    ----------
    analysis : LoopshapeAnalysis
        The design on its baseline loop.
    min_gain_margin_db, min_phase_margin_deg, max_sensitivity_peak_db : float
        Thresholds (dB, deg, dB).

    Returns
    -------
    list of str
        Empty when every margin is within its threshold.
    """
    stable = [i for i, a in enumerate(analysis.after) if a.stable]
    checks = (
        ("gain margin", "gain_margin_db", "dB", min_gain_margin_db, "--min-gain-margin", False),
        (
            "phase margin",
            "phase_margin_deg",
            "deg",
            min_phase_margin_deg,
            "--min-phase-margin",
            False,
        ),
        ("peak |S|", "peak_s_db", "dB", max_sensitivity_peak_db, "--max-sensitivity-peak", True),
    )
    lines = []
    for what, key, unit, limit, opt, is_max in checks:
        values = [(float(getattr(analysis.after[i], key)), i) for i in stable]
        values = [(v, i) for v, i in values if not math.isnan(v)]
        if not values:
            continue
        value, i = max(values) if is_max else min(values)
        if (value > limit) if is_max else (value < limit):
            before = float(getattr(analysis.before[i], key))
            lines.append(
                f"{what} {value:.2f} {unit} {'>' if is_max else '<'} {limit:g} {unit} ({opt}) "
                f"on case {analysis.labels[i]!r} ({_db(before)} {unit} there before Q)"
            )
    return lines


class LoopshapeArgs(CommandArgs):
    """The options of ``servoshape loopshape`` (flags and ``--config`` keys)."""

    band: list[float] | None
    alpha: float
    delay: int
    fs: float | None
    b0: str
    bandpass: float | None
    gain: float
    plant: str | None
    plot: Path | None
    out: Path | None
    min_gain_margin: float
    min_phase_margin: float
    max_sensitivity_peak: float


def loopshape(
    ctx: typer.Context,
    band: Annotated[
        list[float] | None, typer.Option("--band", help="Band centre in Hz (repeatable).")
    ] = None,
    alpha: Annotated[float, typer.Option("--alpha", help="Pole radius alpha in (0, 1).")] = 0.945,
    delay: Annotated[int, typer.Option("--delay", help="Delay m in samples (>= 1).")] = 1,
    fs: Annotated[
        float | None,
        typer.Option(
            "--fs",
            help="Sample rate in Hz (default: the plant's controller rate with --plant, "
            "else 26400; a --fs that differs from the plant's is refused).",
        ),
    ] = None,
    b0: Annotated[
        str, typer.Option("--b0", help="Fixed zeros, e.g. 1+z^-1, 1-z^-2, notch:FREQ:BETA.")
    ] = "1",
    bandpass: Annotated[
        float | None, typer.Option("--bandpass", help="IIR band-pass depth eta in (0, 1].")
    ] = None,
    gain: Annotated[float, typer.Option("--gain", help="Gain k in (0, 1].")] = 1.0,
    plant: Annotated[
        str | None,
        plant_option(help="Analyse margins, S, T and stability on this plant's baseline loop."),
    ] = None,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Directory for the Q and S PNGs.")
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Write Q and K coefficients (.csv, .npz, .json or .h)."),
    ] = None,
    min_gain_margin: Annotated[
        float,
        typer.Option(
            "--min-gain-margin",
            help="Warn (JSON warnings, stderr) when a stable case's gain margin with Q is "
            "below this (dB).",
        ),
    ] = MIN_GAIN_MARGIN_DB,
    min_phase_margin: Annotated[
        float,
        typer.Option(
            "--min-phase-margin",
            help="Warn when a stable case's phase margin with Q is below this (deg).",
        ),
    ] = MIN_PHASE_MARGIN_DEG,
    max_sensitivity_peak: Annotated[
        float,
        typer.Option(
            "--max-sensitivity-peak",
            help="Warn when a stable case's peak |S| with Q is above this (dB).",
        ),
    ] = MAX_SENSITIVITY_PEAK_DB,
    json_out: JsonOpt = False,
    config: ConfigOpt = None,
) -> None:
    """Design a band-limited Q filter from the Diophantine equation (Chen et al. 2013).

    With --plant the loop with Q is analysed on every case of the plant: an
    unstable nominal loop is a failed result (exit 2, nothing written), and
    margins beyond --min-gain-margin / --min-phase-margin /
    --max-sensitivity-peak are warned about (one line each on stderr and in
    the JSON "warnings").
    """
    a = resolve_config(ctx, config, LoopshapeArgs)
    bands = a.band
    if not bands:
        msg = "--band: give at least one band centre in Hz, e.g. --band 880 --band 1600"
        raise ParameterError(msg)
    thresholds = {}
    for opt, key, unit, given in (
        ("--min-gain-margin", "min_gain_margin", "dB", a.min_gain_margin),
        ("--min-phase-margin", "min_phase_margin", "deg", a.min_phase_margin),
        ("--max-sensitivity-peak", "max_sensitivity_peak", "dB", a.max_sensitivity_peak),
    ):
        value = float(given)
        if not math.isfinite(value):
            msg = f"{opt} must be a finite number ({unit}); got {value!r}; e.g. {opt} 6"
            raise ParameterError(msg)
        thresholds[key] = value
    base = None
    fs = a.fs
    if fs is not None:
        fs = check_positive("--fs", fs, unit="Hz")
    if a.plant is not None:
        from ..loops.nss import baseline_loop

        base = baseline_loop(a.plant)
        if fs is None:
            fs = base.fs
        elif abs(fs - base.fs) > 1e-6 * base.fs:
            msg = (
                f"--fs {fs:g} Hz: plant {base.name!r} runs its controller at {base.fs:g} Hz "
                f"(dt = {1.0 / base.fs:g} s); omit --fs (the plant's rate is used) or pass "
                f"--fs {base.fs:g}"
            )
            raise ParameterError(msg)
    if fs is None:
        fs = DEFAULT_FS
    try:
        q = design_q(
            list(bands),
            a.alpha,
            a.delay,
            fs,
            b0=a.b0,
            bandpass=a.bandpass,
            gain=a.gain,
        )
    except ServoshapeError as exc:
        text = " ".join(str(exc).split())
        if "--" in text:  # already names the option
            raise
        msg = (
            f"--band {list(bands)} Hz, --alpha {a.alpha!r}, --delay {a.delay}, "
            f"--fs {fs:g} Hz: {text}"
        )
        if not isinstance(exc, ParameterError):  # the design failed its verification
            msg += "; move --alpha toward 0.9-0.99 and the bands into (0, fs/2), above fs * 1e-6"
        raise ParameterError(msg) from exc
    analysis: LoopshapeAnalysis | None = None
    loop = None
    if base is not None:
        analysis = analyse_baseline(base, q)
        loop = base.loop(q)
    unstable = analysis is not None and not analysis.stable
    warnings = (
        []
        if analysis is None or unstable
        else margin_warnings(
            analysis,
            min_gain_margin_db=thresholds["min_gain_margin"],
            min_phase_margin_deg=thresholds["min_phase_margin"],
            max_sensitivity_peak_db=thresholds["max_sensitivity_peak"],
        )
    )
    att = q.attenuation_db()
    data: dict[str, Any] = {
        **q.to_dict(),
        "attenuation_db_at_bands": [float(a) if math.isfinite(a) else None for a in att],
        "max_amplification_db": q.verification["max_amplification_db"],
        "stable": None if analysis is None else analysis.stable,
        "robust_all_variants": None if analysis is None else analysis.robust_all_variants,
        "warnings": warnings,
        "thresholds": {
            "min_gain_margin_db": thresholds["min_gain_margin"],
            "min_phase_margin_deg": thresholds["min_phase_margin"],
            "max_sensitivity_peak_db": thresholds["max_sensitivity_peak"],
        },
    }
    if analysis is not None:
        data["analysis"] = analysis.to_dict()
    if a.plot is not None and not unstable:
        data["plots"] = _plots(Path(a.plot), q, analysis)
    if a.out is not None and not unstable:  # no firmware for a failed design
        # firmware form: coefficients in ascending powers of z^-1, int16 scaling in the header
        meta = {
            "bands_hz": list(q.bands_hz),
            "alpha": q.alpha,
            "delay": q.delay,
            "fs": q.fs,
            "b0": a.b0,
            "gain": a.gain,
            "sections": "rows [b0, b1, 1, a1, a2] summed (parallel form), times gain and B0",
        }
        arrays: dict[str, Any] = {
            "q_num": q.q_num,
            "q_den": q.q_den,
            "k_poly": q.k_poly,
            "q_sections": q.sections,
        }
        fw = None
        if loop is not None and base is not None:  # the add-on: z^-m P^-1, m, Q, k (+ C step)
            from ..firmware import addon_firmware, write_addon

            fw = addon_firmware(
                q,
                loop.inverse,
                prefix=re.sub(r"[^0-9A-Za-z_]", "_", base.name).strip("_").lower() or "addon",
                plant=loop.plant,
                controller=loop.controller,
            )
            arrays.update({"inv_sos": fw.inv_sos, "q_sos": fw.q_sos})
            meta.update({"inv_lag": fw.inv_lag, "q_lag": fw.q_lag, **fw.error})
        res = export_arrays(Path(a.out), arrays, metadata=meta)
        data["out"] = str(res.path)
        if fw is not None and res.path.suffix.lower() == ".h":
            step = write_addon(res.path.with_name(res.path.stem + "_addon.h"), fw)
            data["addon_out"] = str(step)
            data["addon"] = {k: v for k, v in fw.to_dict().items() if not k.endswith("_sos")}

    def human() -> None:
        import numpy as np
        from rich.console import Console
        from rich.table import Table

        con = Console()
        t = Table(title=f"Q filter: bands {list(q.bands_hz)} Hz, alpha {q.alpha}, m {q.delay}")
        t.add_column("item")
        t.add_column("value")
        t.add_row("sections [b0 b1 1 a1 a2] (summed)", np.array2string(q.sections, precision=6))
        t.add_row("K (z^-1 ascending)", np.array2string(q.k_poly, precision=6, threshold=12))
        t.add_row("|1 - z^-mQ| at bands (dB)", ", ".join(f"{a:.1f}" for a in att))
        t.add_row("max amplification (dB)", f"{data['max_amplification_db']:.2f}")
        t.add_row("band error (verified)", f"{q.verification['band_error']:.2g}")
        con.print(t)
        if analysis is None:
            return
        m = Table(title=f"Loop with Q on {a.plant}: margins before -> after Q")
        for col in (
            "case",
            "GM dB",
            "PM deg",
            "DM samples",
            "peak |S| dB",
            "peak |T| dB",
            "stable",
        ):
            m.add_column(col)
        for lab, bef, aft in zip(analysis.labels, analysis.before, analysis.after, strict=True):
            m.add_row(
                lab,
                f"{_db(bef.gain_margin_db)} -> {_db(aft.gain_margin_db)}",
                f"{_db(bef.phase_margin_deg)} -> {_db(aft.phase_margin_deg)}",
                f"{_db(bef.delay_margin_samples)} -> {_db(aft.delay_margin_samples)}",
                f"{_db(bef.peak_s_db)} -> {_db(aft.peak_s_db)}",
                f"{_db(bef.peak_t_db)} -> {_db(aft.peak_t_db)}",
                f"{bef.stable} -> {aft.stable}",
            )
        con.print(m)
        for which in ("before", "after"):
            w = analysis.worst(which)
            con.print(
                f"worst over the cases {which} Q: GM {_db(w['gain_margin_db'])} dB, "
                f"PM {_db(w['phase_margin_deg'])} deg, DM {_db(w['delay_margin_samples'])} "
                f"samples, peak |S| {_db(w['peak_s_db'])} dB, peak |T| {_db(w['peak_t_db'])} dB"
            )
        if not analysis.stable:
            con.print("the nominal loop with this Q is UNSTABLE (see the stable column)")
        elif not analysis.robust_all_variants:
            con.print("some cases are unstable with this Q (see the stable column)")

    if warnings:  # one line on stderr, one JSON entry per margin
        echo_err(
            f"warning: the loop with this Q is beyond {len(warnings)} margin threshold(s): "
            + "; ".join(warnings)
            + "; lower --gain, move the band or change --alpha (or set the thresholds)"
        )
    emit(
        data,
        json_out,
        human,
        ok=not unstable,
        failure=(
            f"the nominal loop of {a.plant!r} with this Q is unstable (nothing written); "
            "lower --gain, move the band or change --alpha / --delay"
        ),
    )


def register(app: typer.Typer) -> None:
    """Add the ``loopshape`` command to ``app``."""
    app.command("loopshape")(loopshape)
