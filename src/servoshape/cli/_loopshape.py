"""``servoshape loopshape``: design a band-limited Q filter (Chen et al. 2013)."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Annotated, Any

import typer

from ..errors import ParameterError
from ..export import export_arrays
from ..loopshape import LoopshapeAnalysis, QDesign, design_q
from ._common import ConfigOpt, JsonOpt, emit, resolve_config

__all__ = ["register"]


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


def loopshape(
    ctx: typer.Context,
    band: Annotated[
        list[float] | None, typer.Option("--band", help="Band centre in Hz (repeatable).")
    ] = None,
    alpha: Annotated[float, typer.Option("--alpha", help="Pole radius alpha in (0, 1).")] = 0.945,
    delay: Annotated[int, typer.Option("--delay", help="Delay m in samples (>= 1).")] = 1,
    fs: Annotated[float, typer.Option("--fs", help="Sample rate in Hz.")] = 26400.0,
    b0: Annotated[
        str, typer.Option("--b0", help="Fixed zeros, e.g. 1+z^-1, 1-z^-2, notch:FREQ:BETA.")
    ] = "1",
    bandpass: Annotated[
        float | None, typer.Option("--bandpass", help="IIR band-pass depth eta in (0, 1].")
    ] = None,
    gain: Annotated[float, typer.Option("--gain", help="Gain k in (0, 1].")] = 1.0,
    plant: Annotated[
        str | None,
        typer.Option(
            "--plant", help="Analyse margins, S, T and stability on this plant's baseline loop."
        ),
    ] = None,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Directory for the Q and S PNGs.")
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Write Q and K coefficients (.csv, .npz, .json or .h)."),
    ] = None,
    json_out: JsonOpt = False,
    config: ConfigOpt = None,
) -> None:
    """Design a band-limited Q filter from the Diophantine equation (Chen et al. 2013)."""
    opts = resolve_config(ctx, config, loopshape)
    bands = opts["band"]
    if not bands:
        msg = "--band: give at least one band centre in Hz, e.g. --band 880 --band 1600"
        raise ParameterError(msg)
    q = design_q(
        list(bands),
        opts["alpha"],
        opts["delay"],
        opts["fs"],
        b0=opts["b0"],
        bandpass=opts["bandpass"],
        gain=opts["gain"],
    )
    analysis: LoopshapeAnalysis | None = None
    loop = None
    if opts["plant"] is not None:
        from ..plants.nss_loop import baseline_loop

        base = baseline_loop(opts["plant"])
        analysis = base.analyse(q)
        loop = base.loop(q)
    att = q.attenuation_db()
    data: dict[str, Any] = {
        **q.to_dict(),
        "attenuation_db_at_bands": [float(a) if math.isfinite(a) else None for a in att],
        "max_amplification_db": q.verification["max_amplification_db"],
        "stable": None if analysis is None else analysis.stable,
        "robust_all_variants": None if analysis is None else analysis.robust_all_variants,
    }
    if analysis is not None:
        data["analysis"] = analysis.to_dict()
    if opts["plot"] is not None:
        data["plots"] = _plots(Path(opts["plot"]), q, analysis)
    if opts["out"] is not None:
        # firmware form: coefficients in ascending powers of z^-1, int16 scaling in the header
        meta = {
            "bands_hz": list(q.bands_hz),
            "alpha": q.alpha,
            "delay": q.delay,
            "fs": q.fs,
            "b0": opts["b0"],
            "gain": opts["gain"],
            "sections": "rows [b0, b1, 1, a1, a2] summed (parallel form), times gain and B0",
        }
        arrays: dict[str, Any] = {
            "q_num": q.q_num,
            "q_den": q.q_den,
            "k_poly": q.k_poly,
            "q_sections": q.sections,
        }
        fw = None
        if loop is not None:  # the whole add-on: z^-m P^-1, m, Q, k (+ C step, verified)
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
        res = export_arrays(Path(opts["out"]), arrays, metadata=meta)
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
        m = Table(title=f"Loop with Q on {opts['plant']}: margins before -> after Q")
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
        for lab, b, a in zip(analysis.labels, analysis.before, analysis.after, strict=True):
            m.add_row(
                lab,
                f"{_db(b.gain_margin_db)} -> {_db(a.gain_margin_db)}",
                f"{_db(b.phase_margin_deg)} -> {_db(a.phase_margin_deg)}",
                f"{_db(b.delay_margin_samples)} -> {_db(a.delay_margin_samples)}",
                f"{_db(b.peak_s_db)} -> {_db(a.peak_s_db)}",
                f"{_db(b.peak_t_db)} -> {_db(a.peak_t_db)}",
                f"{b.stable} -> {a.stable}",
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

    unstable = analysis is not None and not analysis.stable
    emit(
        data,
        opts["json_out"],
        human,
        ok=not unstable,
        failure=(
            f"the nominal loop of {opts['plant']!r} with this Q is unstable; lower --gain, move "
            "the band or change --alpha / --delay"
        ),
    )


def register(app: typer.Typer) -> None:
    """Add the ``loopshape`` command to ``app``."""
    app.command("loopshape")(loopshape)
