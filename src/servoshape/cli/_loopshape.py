"""``servoshape loopshape``: design a band-limited Q filter (Chen et al. 2013)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from ..errors import ParameterError
from ..export import export_arrays
from ..loopshape import QDesign, design_q, robust_stability
from ._common import ConfigOpt, JsonOpt, emit, resolve_config

__all__ = ["register"]

_PLANTS = ("nss-v1",)


def _analyse_plant(name: str, q: QDesign) -> tuple[bool, bool, Any]:
    if name not in _PLANTS:
        msg = (
            f"--plant {name!r}: local loop shaping has a baseline loop for {list(_PLANTS)}; "
            "omit --plant for the Q design alone"
        )
        raise ParameterError(msg)
    from ..studies import chen2013

    fs = 1.0 / chen2013.notched_plant().dt
    if abs(q.fs - fs) > 1e-6 * fs:
        msg = f"--fs {q.fs:g}: plant {name} runs at {fs:g} Hz; pass --fs {fs:g}"
        raise ParameterError(msg)
    from ..loopshape import assemble_loop

    inv = chen2013.hdd_inverse(q.delay)
    loop = assemble_loop(chen2013.notched_plant(), chen2013.baseline_controller(), q, inv)
    from ..plants import get_plant

    cases = get_plant(name).cases()
    rc = robust_stability(loop, [chen2013.notched_plant(v, g) for v, g in cases])
    return loop.is_stable(), rc.all_stable, loop


def _plots(out: Path, q: QDesign, loop: Any) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .._io import atomic_open

    f = np.linspace(1.0, q.fs / 2, 3000)
    curves = {
        "q_magnitude.png": ("|Q| (dB)", q.q(f)),
        "one_minus_zmq_magnitude.png": ("|1 - z^-m Q| (dB)", q.one_minus_zmq(f)),
    }
    if loop is not None:
        curves["sensitivity_magnitude.png"] = ("|S| (dB)", loop.sensitivity(f))
    written = []
    for name, (ylabel, h) in curves.items():
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.plot(f, 20 * np.log10(np.maximum(np.abs(h), 1e-12)))
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        path = out / name
        with atomic_open(path, "wb") as fh:
            fig.savefig(fh, format="png", dpi=100)
        plt.close(fig)
        written.append(str(path))
    return written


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
        str | None, typer.Option("--plant", help="Analyse S and stability on this plant.")
    ] = None,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Directory for Q, 1 - z^-mQ and S PNGs.")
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
    stable: bool | None = None
    robust: bool | None = None
    loop = None
    if opts["plant"] is not None:
        stable, robust, loop = _analyse_plant(opts["plant"], q)
    att = q.attenuation_db()
    data: dict[str, Any] = {
        "q_num": q.q_num.tolist(),
        "q_den": q.q_den.tolist(),
        "k_poly": q.k_poly.tolist(),
        "attenuation_db_at_bands": [float(a) if np.isfinite(a) else None for a in att],
        "max_amplification_db": q.max_amplification_db(),
        "stable": stable,
        "robust_all_variants": robust,
    }
    if opts["plot"] is not None:
        data["plots"] = _plots(Path(opts["plot"]), q, loop)
    if opts["out"] is not None:
        # firmware form: coefficients in ascending powers of z^-1, int16 scaling in the header
        meta = {
            "bands_hz": list(q.bands_hz),
            "alpha": q.alpha,
            "delay": q.delay,
            "fs": q.fs,
            "b0": opts["b0"],
            "gain": opts["gain"],
        }
        arrays: dict[str, Any] = {"q_num": q.q_num, "q_den": q.q_den, "k_poly": q.k_poly}
        fw = None
        if loop is not None:  # the whole add-on: z^-m P^-1, m, Q, k (+ C step, verified)
            from ..firmware import addon_firmware, write_addon

            fw = addon_firmware(
                q,
                loop.inverse,
                prefix=str(opts["plant"]).replace("-", "_"),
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
        from rich.console import Console
        from rich.table import Table

        t = Table(title=f"Q filter: bands {list(q.bands_hz)} Hz, alpha {q.alpha}, m {q.delay}")
        t.add_column("item")
        t.add_column("value")
        t.add_row("q_num (z^-1 ascending)", np.array2string(q.q_num, precision=6))
        t.add_row("q_den", np.array2string(q.q_den, precision=6))
        t.add_row("K", np.array2string(q.k_poly, precision=6))
        t.add_row("|1 - z^-mQ| at bands (dB)", ", ".join(f"{a:.1f}" for a in att))
        t.add_row("max amplification (dB)", f"{data['max_amplification_db']:.2f}")
        t.add_row("stable / robust", f"{stable} / {robust}")
        Console().print(t)

    emit(data, opts["json_out"], human)


def register(app: typer.Typer) -> None:
    """Add the ``loopshape`` command to ``app``."""
    app.command("loopshape")(loopshape)
