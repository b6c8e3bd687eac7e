"""``servoshape identify``: a closed-loop model from a measured step response (GRA/ERA)."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from .._io import write_json
from ..errors import ConfigError, ParameterError
from ._common import ConfigOpt, JsonOpt, emit, resolve_config

__all__ = ["read_step_csv", "register"]

_TIME_COLUMNS = ("t", "k", "time", "sample")


def read_step_csv(path: Path) -> tuple[list[str], np.ndarray]:
    """Read a step-response CSV: a header row of output names, one column per output.

    A first column named ``t``, ``k``, ``time`` or ``sample`` is ignored.

    Parameters
    ----------
    path : Path
        The CSV file.

    Returns
    -------
    names : list of str
        Output names (header).
    data : ndarray, shape (L, ny)
        The samples.

    Raises
    ------
    ConfigError
        Missing file, no header, non-numeric or ragged rows.

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "step.csv"
    >>> _ = p.write_text(chr(10).join(["k,y,u", "0,0.0,5.0", "1,0.5,4.0"]))
    >>> names, data = read_step_csv(p)
    >>> names, data.shape
    (['y', 'u'], (2, 2))
    """
    p = Path(path)
    if not p.is_file():
        msg = f"STEP file {str(p)!r} does not exist; pass a CSV with a header row (e.g. y,u)"
        raise ConfigError(msg)
    with p.open(newline="") as fh:
        rows = [r for r in csv.reader(fh) if r and any(c.strip() for c in r)]
    if len(rows) < 2:
        msg = f"STEP file {p}: needs a header row and at least one data row; got {len(rows)} rows"
        raise ConfigError(msg)
    header = [h.strip() for h in rows[0]]
    try:
        float(header[0])
    except ValueError:
        pass
    else:
        msg = (
            f"STEP file {p}: the first row {rows[0][:4]} is numeric; add a header row "
            "with one name per output (e.g. y,u)"
        )
        raise ConfigError(msg)
    skip = 1 if header[0].lower() in _TIME_COLUMNS else 0
    names = header[skip:]
    if not names:
        msg = f"STEP file {p}: no output columns after the time column {header[0]!r}"
        raise ConfigError(msg)
    data = []
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            msg = (
                f"STEP file {p}, line {i}: {len(row)} fields but the header has "
                f"{len(header)}; fix the row"
            )
            raise ConfigError(msg)
        try:
            data.append([float(c) for c in row[skip:]])
        except ValueError as exc:
            msg = f"STEP file {p}, line {i}: a value is not a number ({exc}); fix the row"
            raise ConfigError(msg) from exc
    return names, np.asarray(data, dtype=float)


def register(app: typer.Typer) -> None:
    """Add the ``identify`` command to ``app``."""

    @app.command("identify")
    def identify(
        ctx: typer.Context,
        step_file: Annotated[Path, typer.Argument(help="CSV: header row, one column per output")],
        dt: Annotated[float, typer.Option("--dt", help="Sample period in s.")] = 0.0,
        out: Annotated[Path | None, typer.Option("--out", help="Model JSON file to write.")] = None,
        order: Annotated[
            int | None, typer.Option("--order", help="Model order (default: selected).")
        ] = None,
        max_order: Annotated[
            int | None, typer.Option("--max-order", help="Largest order for the selection.")
        ] = None,
        step: Annotated[float, typer.Option("--step", help="Step amplitude (input units).")] = 1.0,
        pre: Annotated[
            int, typer.Option("--pre", help="Samples recorded before the step (offset).")
        ] = 0,
        method: Annotated[str, typer.Option("--method", help="gra or era.")] = "gra",
        input_name: Annotated[str, typer.Option("--input", help="Input name.")] = "r",
        plot: Annotated[
            Path | None, typer.Option("--plot", help="PNG: step fit and Bode plot.")
        ] = None,
        json_out: JsonOpt = False,
        config: ConfigOpt = None,
    ) -> None:
        """Identify a discrete model from step data (r -> outputs, e.g. y,u) and save it."""
        from ..ident import identify_step

        opts: dict[str, Any] = resolve_config(ctx, config, identify)
        if opts["dt"] is None or opts["dt"] <= 0:
            msg = f"--dt must be the sample period in s (> 0); got {opts['dt']}; pass --dt 4.63e-5"
            raise ParameterError(msg)
        if opts["out"] is None:
            msg = "--out is required: the model JSON file to write (e.g. --out model.json)"
            raise ParameterError(msg)
        names, data = read_step_csv(opts["step_file"])
        res = identify_step(
            data,
            float(opts["dt"]),
            step=float(opts["step"]),
            order=opts["order"],
            max_order=opts["max_order"],
            method=str(opts["method"]),
            pre=int(opts["pre"]),
            inputs=(str(opts["input_name"]),),
            outputs=tuple(names),
        )
        model_dict = res.model.to_dict()
        write_json(opts["out"], model_dict)
        if opts["plot"] is not None:
            _figure(res, Path(opts["plot"]))
        payload = {
            "order": res.order,
            "fit_pct": {n: float(v) for n, v in zip(names, res.fit_pct)},
            "singular_values": res.singular_values[: max(2 * res.order, 20)],
            "stable": res.stable,
            "reflected": res.reflected,
            "order_rule": res.order_rule,
            "out": str(opts["out"]),
            "model": model_dict,
        }

        def human() -> None:
            from rich.console import Console

            con = Console()
            fits = ", ".join(f"{n} {v:.2f} %" for n, v in zip(names, res.fit_pct))
            con.print(f"order {res.order} ({res.order_rule}), method {res.method}")
            con.print(f"fit: {fits}")
            sv = " ".join(f"{v:.3g}" for v in res.singular_values[: res.order + 3])
            con.print(f"singular values: {sv}")
            con.print(
                f"stable: {res.stable} (max |pole| {res.max_pole:.6f}, reflected {res.reflected})"
            )
            con.print(f"model written to {opts['out']}")

        emit(payload, json_out, human)


def _figure(res: Any, path: Path) -> None:
    """Two-panel PNG: step data vs model (left) and model magnitude (right)."""
    from matplotlib.figure import Figure  # no pyplot, no global backend change

    from .._io import atomic_open

    fig = Figure(figsize=(11, 4))
    ax1, ax2 = fig.subplots(1, 2)
    k = np.arange(res.data.shape[0])
    f = np.logspace(np.log10(res.model.fs / 2000), np.log10(res.model.fs / 2), 300)
    H = res.model.freqresp(f)
    for i, name in enumerate(res.model.outputs):
        scale = np.max(np.abs(res.data[:, i])) or 1.0
        ax1.plot(k, res.data[:, i] / scale, ".", ms=2, label=f"{name} data / {scale:.3g}")
        ax1.plot(k, res.fitted[:, i] / scale, "-", lw=1, label=f"model ({res.fit_pct[i]:.1f} %)")
        ax2.semilogx(f, 20 * np.log10(np.abs(H[:, i, 0]) + 1e-300), label=name)
    ax1.set_xlabel("sample k")
    ax1.legend(fontsize=7)
    ax2.set_xlabel("frequency [Hz]")
    ax2.set_ylabel("magnitude [dB]")
    ax2.legend(fontsize=7)
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"identified order {res.order}")
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=100)
