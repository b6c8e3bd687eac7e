"""``servoshape identify``: a closed-loop model from a measured step response (GRA/ERA)."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from .._io import output_set, read_text
from ..errors import ConfigError, ParameterError
from ._common import CommandArgs, ConfigOpt, JsonOpt, emit, resolve_config

__all__ = ["StepTable", "parse_dc_gains", "read_step_csv", "read_step_table", "register"]

# time-like columns (value in s times the scale) and sample-index columns
_TIME_NAMES: dict[str, float] = {
    "t": 1.0,
    "time": 1.0,
    "time_s": 1.0,
    "t_s": 1.0,
    "seconds": 1.0,
    "sec": 1.0,
    "time_ms": 1e-3,
    "t_ms": 1e-3,
    "time_us": 1e-6,
    "t_us": 1e-6,
}
_SAMPLE_NAMES = ("k", "sample", "samples", "index", "idx", "n")


@dataclass(frozen=True)
class StepTable:
    """A step-response CSV as read by :func:`read_step_table`.

    Attributes
    ----------
    path : Path
        The file.
    names : list of str
        Output column names, in file order (the time column removed).
    data : ndarray, shape (L, ny)
        The output samples.
    time_name : str or None
        The time or sample-index column, if any.
    time_kind : {"time", "sample"} or None
        What that column holds.
    dt : float or None
        Sample period in s read from a time column (None for a sample index
        or no time column).
    lines : ndarray of int, shape (L,)
        File line number of every sample (for messages).
    """

    path: Path
    names: list[str]
    data: np.ndarray
    time_name: str | None
    time_kind: str | None
    dt: float | None
    lines: np.ndarray


def _where(path: Path, line: int) -> str:
    return f"STEP file {path}, line {line}"


def read_step_table(path: Path) -> StepTable:
    """Read and check a step-response CSV: header row, one column per output, optional time.

    Lines starting with ``#`` and blank lines are skipped.  A time column is
    found by name (``t``, ``time``, ``time_s``, ``time_ms``, ``time_us``, ...:
    seconds, or the unit of the suffix) or a sample-index column (``k``,
    ``sample``, ``index``, ...), anywhere in the header; two such columns are
    ambiguous and refused.  Time must increase by one constant step (sample
    index: by 1); values must be finite numbers; a last line without a
    newline whose number is cut short is refused as a truncated file.

    Raises
    ------
    ConfigError
        One line naming the file (and the line) for every problem above,
        a missing, empty or non-UTF-8 file, duplicate or empty column names.
    """
    p = Path(path)
    text = read_text(p, what="STEP file")
    rows: list[tuple[int, list[str]]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = next(csv.reader([line]))
        rows.append((lineno, [f.strip() for f in fields]))
    if not rows:
        msg = f"STEP file {p}: only comments or blank lines; add a header row and the data"
        raise ConfigError(msg)
    head_line, header = rows[0]
    if _is_number(header[0]):
        msg = (
            f"{_where(p, head_line)}: the first row {header[:4]} is numeric; add a header "
            "row with one name per column (e.g. t,y,u)"
        )
        raise ConfigError(msg)
    if any(not h for h in header):
        msg = f"{_where(p, head_line)}: a column has no name ({header}); name every column"
        raise ConfigError(msg)
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        msg = f"{_where(p, head_line)}: column names {dup} appear twice; make them unique"
        raise ConfigError(msg)
    if len(rows) < 2:
        msg = f"STEP file {p}: a header but no data rows; add the samples"
        raise ConfigError(msg)
    lower = [h.lower() for h in header]
    timeish = [i for i, h in enumerate(lower) if h in _TIME_NAMES or h in _SAMPLE_NAMES]
    if len(timeish) > 1:
        cols = [header[i] for i in timeish]
        msg = (
            f"{_where(p, head_line)}: columns {cols} all look like time or a sample index, "
            "which one is time is ambiguous; keep one of them (or rename the others)"
        )
        raise ConfigError(msg)
    tcol = timeish[0] if timeish else None
    names = [h for i, h in enumerate(header) if i != tcol]
    if not names:
        msg = f"{_where(p, head_line)}: no output columns beside the time column {header[0]!r}"
        raise ConfigError(msg)
    values = np.empty((len(rows) - 1, len(header)))
    lines = np.empty(len(rows) - 1, dtype=int)
    for r, (lineno, row) in enumerate(rows[1:]):
        if len(row) != len(header):
            msg = (
                f"{_where(p, lineno)}: {len(row)} fields but the header has "
                f"{len(header)}; fix the row (a truncated file?)"
            )
            raise ConfigError(msg)
        for c, cell in enumerate(row):
            try:
                v = float(cell)
            except ValueError:
                msg = (
                    f"{_where(p, lineno)}: column {header[c]!r} value {cell[:20]!r} is "
                    "not a number; fix the row"
                )
                raise ConfigError(msg) from None
            if not math.isfinite(v):
                msg = (
                    f"{_where(p, lineno)}: column {header[c]!r} value {cell!r} is not "
                    "finite; remove or fix the sample"
                )
                raise ConfigError(msg)
            values[r, c] = v
        lines[r] = lineno
    _check_not_cut(p, text, rows[1:], header)
    kind: str | None = None
    dt: float | None = None
    if tcol is not None:
        t = values[:, tcol]
        is_time = lower[tcol] in _TIME_NAMES
        kind = "time" if is_time else "sample"
        dt = _check_time(p, header[tcol], t, lines, is_time)
        if is_time:
            dt *= _TIME_NAMES[lower[tcol]]
        else:
            dt = None
    data = np.delete(values, tcol, axis=1) if tcol is not None else values
    return StepTable(p, names, data, header[tcol] if tcol is not None else None, kind, dt, lines)


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _check_not_cut(
    p: Path, text: str, rows: list[tuple[int, list[str]]], header: list[str]
) -> None:
    """A last line without a newline whose numbers are much shorter than the column's: cut."""
    if text.endswith(("\n", "\r")) or len(rows) < 3:
        return
    lineno, last = rows[-1]
    for c, cell in enumerate(last):
        lengths = [len(r[c]) for _, r in rows[:-1]]
        typical = float(np.median(lengths))
        digits = cell.lstrip("+-")
        if len(cell) < 0.6 * typical or digits.endswith((".", "e", "E", "e-", "e+")):
            msg = (
                f"{_where(p, lineno)}: the file ends without a newline inside column "
                f"{header[c]!r} ({cell!r}, the column's values have ~{typical:.0f} "
                "characters): the file looks truncated; export it again"
            )
            raise ConfigError(msg)


def _check_time(p: Path, name: str, t: np.ndarray, lines: np.ndarray, is_time: bool) -> float:
    """Time strictly increasing by one constant step; returns the step (column units)."""
    if t.size < 2:
        return 1.0
    d = np.diff(t)
    bad = np.flatnonzero(d <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        msg = (
            f"{_where(p, int(lines[i]))}: column {name!r} goes from {t[i - 1]:.10g} to "
            f"{t[i]:.10g}: the rows are out of time order or duplicated; sort the file by "
            f"{name} and remove duplicates"
        )
        raise ConfigError(msg)
    step = float(np.median(d))
    if not is_time:
        step = 1.0
        off = np.flatnonzero(np.abs(d - 1.0) > 1e-9)
    else:
        # printed times carry round-off: accept 1 % of the step
        off = np.flatnonzero(np.abs(d - step) > 1e-2 * step)
    if off.size:
        i = int(off[0]) + 1
        what = "sample index must increase by 1" if not is_time else f"step is {step:.6g}"
        msg = (
            f"{_where(p, int(lines[i]))}: column {name!r} jumps by {d[i - 1]:.6g} from "
            f"{t[i - 1]:.10g} to {t[i]:.10g} but the {what}: samples are missing or not "
            "uniformly spaced; resample the data on a uniform grid"
        )
        raise ConfigError(msg)
    return step


def read_step_csv(path: Path) -> tuple[list[str], np.ndarray]:
    """Read a step-response CSV: a header row of output names, one column per output.

    A time or sample-index column (``t``, ``time``, ``time_s``, ``k``,
    ``sample`` ...) is recognised by name and dropped; ``#`` lines are
    comments.  See :func:`read_step_table` for the checks.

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
        Missing file, no header, non-numeric or ragged rows, time out of order.

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "step.csv"
    >>> _ = p.write_text(chr(10).join(["# drive 3", "k,y,u", "0,0.0,5.0", "1,0.5,4.0"]))
    >>> names, data = read_step_csv(p)
    >>> names, data.shape
    (['y', 'u'], (2, 2))
    """
    tab = read_step_table(path)
    return tab.names, tab.data


def parse_dc_gains(items: list[str] | None) -> dict[str, float] | None:
    """``["u=0", "y=1"]`` -> ``{"u": 0.0, "y": 1.0}`` (the ``--dc-gain`` option).

    Examples
    --------
    >>> parse_dc_gains(["u=0", "y = 1"])
    {'u': 0.0, 'y': 1.0}
    """
    if not items:
        return None
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = str(item).partition("=")
        try:
            v = float(value)
        except ValueError:
            v = math.nan
        if not sep or not name.strip() or not math.isfinite(v):
            msg = (
                f"--dc-gain must be OUTPUT=VALUE with a finite value (e.g. --dc-gain u=0 "
                f"--dc-gain y=1); got {item!r}"
            )
            raise ParameterError(msg)
        out[name.strip()] = v
    return out


class IdentifyArgs(CommandArgs):
    """The options of ``servoshape identify`` (flags and ``--config`` keys)."""

    step_file: Path
    dt: float
    out: Path | None
    order: int | None
    max_order: int | None
    step: float
    pre: int
    method: str
    input_name: str
    dc_gain: list[str] | None
    order_rule: str
    plot: Path | None


def register(app: typer.Typer) -> None:
    """Add the ``identify`` command to ``app``."""

    @app.command("identify")
    def identify(
        ctx: typer.Context,
        step_file: Annotated[Path, typer.Argument(help="CSV: header row, one column per output")],
        dt: Annotated[
            float,
            typer.Option(
                "--dt", help="Sample period in s (default: the step of the file's time column)."
            ),
        ] = 0.0,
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
        dc_gain: Annotated[
            list[str] | None,
            typer.Option(
                "--dc-gain",
                help="Known DC gain OUTPUT=VALUE, imposed on the model (repeat; a loop "
                "with integral action: --dc-gain u=0 --dc-gain y=1).",
            ),
        ] = None,
        order_rule: Annotated[
            str, typer.Option("--order-rule", help="Order selection: bic, floor or gap.")
        ] = "bic",
        plot: Annotated[
            Path | None, typer.Option("--plot", help="PNG: step fit and Bode plot.")
        ] = None,
        json_out: JsonOpt = False,
        config: ConfigOpt = None,
    ) -> None:
        """Identify a discrete model from step data (r -> outputs, e.g. y,u) and save it."""
        from ..ident import identify_step

        a = resolve_config(ctx, config, IdentifyArgs)
        dt_opt = a.dt
        if not math.isfinite(dt_opt) or dt_opt < 0:
            msg = f"--dt must be the sample period in s (> 0); got {dt_opt}; pass --dt 4.63e-5"
            raise ParameterError(msg)
        if a.out is None:
            msg = "--out is required: the model JSON file to write (e.g. --out model.json)"
            raise ParameterError(msg)
        dc = parse_dc_gains(a.dc_gain)
        tab = read_step_table(a.step_file)
        names = tab.names
        dt = float(dt_opt or 0.0)
        if tab.dt is not None:
            if dt > 0 and abs(tab.dt - dt) > 1e-2 * dt:
                msg = (
                    f"STEP file {tab.path}: the time column {tab.time_name!r} has a step of "
                    f"{tab.dt:.6g} s but --dt is {dt:.6g} s; pass --dt {tab.dt:.6g} (or omit "
                    "--dt) or fix the time column"
                )
                raise ParameterError(msg)
            dt = dt if dt > 0 else tab.dt
        if dt <= 0:
            msg = (
                "--dt must be the sample period in s (> 0) when the file has no time column "
                f"({tab.path} has {'a sample index' if tab.time_kind else 'none'}); "
                "pass --dt 4.63e-5"
            )
            raise ParameterError(msg)
        res = identify_step(
            tab.data,
            dt,
            step=float(a.step),
            order=a.order,
            max_order=a.max_order,
            order_rule=str(a.order_rule),
            method=str(a.method),
            pre=int(a.pre),
            inputs=(str(a.input_name),),
            outputs=tuple(names),
            dc_gain=dc,
        )
        model_dict = res.model.to_dict()
        fig = _figure(res) if a.plot is not None else None
        # all outputs or none: the model appears only if the plot could be written too
        with output_set() as outputs:
            outputs.write_json(a.out, model_dict)
            if fig is not None and a.plot is not None:
                outputs.save_figure(a.plot, fig)
        payload = {
            "order": res.order,
            "fit_pct": {n: float(v) for n, v in zip(names, res.fit_pct)},
            "singular_values": res.singular_values[: max(2 * res.order, 20)],
            "stable": res.stable,
            "reflected": res.reflected,
            "order_rule": res.order_rule,
            "dt": dt,
            "time_column": tab.time_name,
            "dc_gain": {n: float(v) for n, v in zip(names, res.dc_gain)},
            "dc_constrained": list(res.dc_constrained),
            "out": str(a.out),
            "plot": None if a.plot is None else str(a.plot),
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
            dcs = ", ".join(
                f"{n} {v:.6g}" + (" (imposed)" if n in res.dc_constrained else "")
                for n, v in zip(names, res.dc_gain)
            )
            con.print(f"DC gain: {dcs}")
            con.print(f"model written to {a.out}", markup=False, highlight=False)

        emit(payload, json_out, human)


def _figure(res: Any) -> Any:
    """Two-panel figure: step data vs model (left) and model magnitude (right)."""
    from matplotlib.figure import Figure  # no pyplot, no global backend change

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
    return fig
