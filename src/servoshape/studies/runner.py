"""Run the registered studies into a results directory and rebuild its report.

:func:`run_studies` is what ``servoshape reproduce`` calls: each study runs
into ``out/NAME/`` and never stops the others (a failure is recorded with a
one-line error and its traceback file), then ``out/report.html`` is rebuilt
from every summary found there.
"""

from __future__ import annotations

import datetime as _dt
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .. import studies as _studies
from .._io import atomic_write_text, write_json
from ..errors import ParameterError

__all__ = ["run_studies"]


def _valid_names() -> list[str]:
    return [*_studies.STUDIES, "all"]


def _select(names: list[str]) -> list[str]:
    """Expand ``all`` and check every name against the registry (order kept, no repeats)."""
    valid = _valid_names()
    bad = [n for n in names if n not in valid]
    if bad:
        msg = (
            f"study: unknown name {bad[0]!r}; valid names are {', '.join(valid)}; "
            "pass one of them (or 'all')"
        )
        raise ParameterError(msg)
    chosen: list[str] = []
    for n in names:
        for m in list(_studies.STUDIES) if n == "all" else [n]:
            if m not in chosen:
                chosen.append(m)
    return chosen


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    first = text[0] if text else ""
    return f"{type(exc).__name__}: {first}" if first else type(exc).__name__


def _run_one(name: str, out: Path, *, quick: bool) -> dict[str, Any]:
    """Run study ``name`` into ``out/name`` and write its summary.json; never raises.

    A study that raises (or returns something that is not a JSON-able dict)
    gets ``status = "failed"`` with the one-line error; the traceback goes to
    ``out/name/traceback.txt``.
    """
    study_dir = out / name
    study_dir.mkdir(parents=True, exist_ok=True)
    tb_file = study_dir / "traceback.txt"
    summary_file = study_dir / "summary.json"
    t0 = time.perf_counter()
    summary: dict[str, Any]
    try:
        run: Callable[..., Any] = _studies.get_study(name)
        result = run(study_dir, quick=quick)
        if not isinstance(result, dict):
            msg = (
                f"study {name!r}: run() must return a dict summary; got {type(result).__name__}; "
                "return the summary dict"
            )
            raise TypeError(msg)
        summary = dict(result)
        status, error = "ok", None
    except Exception as exc:
        summary, status, error = {}, "failed", _one_line(exc)
        atomic_write_text(tb_file, traceback.format_exc())
    elapsed = time.perf_counter() - t0
    finished = _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat().replace("+00:00", "Z")
    meta: dict[str, Any] = {
        "name": name,
        "status": status,
        "elapsed_s": round(elapsed, 3),
        "quick": quick,
        "finished_at": finished,
    }
    if error is not None:
        meta["error"] = error
    try:
        write_json(summary_file, {**summary, **meta})
    except (TypeError, ValueError) as exc:  # a summary json.dumps cannot encode
        error = f"summary not JSON-serialisable: {_one_line(exc)}"
        meta.update(status="failed", error=error)
        atomic_write_text(tb_file, traceback.format_exc())
        write_json(summary_file, meta)
    if meta["status"] == "ok" and tb_file.exists():
        tb_file.unlink()  # a stale traceback of an earlier failed run
    row: dict[str, Any] = {
        "status": meta["status"],
        "elapsed_s": meta["elapsed_s"],
        "summary": str(summary_file),
    }
    if "error" in meta:
        row["error"] = meta["error"]
    return row


def run_studies(
    names: list[str],
    out: str | Path,
    *,
    quick: bool = False,
    command: str | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the named studies into ``out`` and rebuild ``out/report.html``.

    Parameters
    ----------
    names : list of str
        Study names from :data:`servoshape.studies.STUDIES`, or ``"all"``.
    out : str or pathlib.Path
        Results directory; ``out/NAME/`` is created for each study.
    quick : bool
        Pass ``quick=True`` to every study (smaller grids, for smoke tests).
    command : str, optional
        Command line shown in the report header.
    progress : bool
        Show a progress display on stderr.

    Returns
    -------
    dict
        ``{"out", "studies": {name: {"status", "elapsed_s", "summary"[, "error"]}},
        "report"}``.
    """
    from ..report import build_report

    chosen = _select(names)
    root = Path(out)
    if root.exists() and not root.is_dir():
        msg = f"--out must be a directory; got the file {str(root)!r}; pass a directory path"
        raise ParameterError(msg)
    root.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict[str, Any]] = {}

    from rich.console import Console

    console = Console(stderr=True, highlight=False, soft_wrap=True)
    if progress and console.is_terminal:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            SpinnerColumn,
            TextColumn,
            TimeElapsedColumn,
        )

        with Progress(
            SpinnerColumn(),
            TextColumn("[bold]reproduce[/] {task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=console,
            transient=True,
        ) as bar:
            task = bar.add_task("", total=len(chosen))
            for name in chosen:
                bar.update(task, description=name)
                results[name] = _run_one(name, root, quick=quick)
                bar.console.print(_line(name, results[name]))
                bar.advance(task)
    else:
        for i, name in enumerate(chosen, 1):
            if progress:
                console.print(f"[{i}/{len(chosen)}] {name} …", markup=False)
            results[name] = _run_one(name, root, quick=quick)
            if progress:
                console.print(_line(name, results[name]), markup=False)
    report = build_report(root, command=command, order=list(_studies.STUDIES))
    return {"out": str(root), "studies": results, "report": str(report)}


def _line(name: str, row: dict[str, Any]) -> str:
    if row["status"] == "ok":
        return f"✓ {name}: ok in {row['elapsed_s']:.1f} s"
    return f"✗ {name}: failed after {row['elapsed_s']:.1f} s — {row.get('error', '')}"
