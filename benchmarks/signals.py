"""Benchmark: how long a command takes to stop after SIGINT / SIGTERM (issue 20.2: <= 1 s).

Cases, each a fresh ``servoshape`` process in its own process group, signalled
as a terminal's Ctrl-C is (the whole group):

* ``sweep`` of 2000 ``sleep`` tasks of 5 ms, serial, signalled after 300
  stored parts (the issue's case: it used to store all 2000 first);
* the same sweep on a local dask cluster of 2 workers (tasks of 0.5 s);
* ``seek-table`` of 1..400 tracks on boettcher2012, signalled 6 s after it starts (past
  its ~2.5 s start-up: inside its solves, HiGHS or DAQP).

Rows: seconds from the signal to the exit, the exit code (130 / 143) and the
parts stored (a resumed sweep finishes them).  Wall time includes the load of
the moment (printed beside).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import update_section

CLI = [sys.executable, "-c", "from servoshape.cli import run; run()"]
COLUMNS = ("what", "signal", "stop after", "exit", "stored", "target")


def _parts(store: Path) -> int:
    d = store / "parts"
    return len(list(d.glob("*.parquet"))) if d.is_dir() else 0


def _sweep_case(sig: int, workers: int, n: int, seconds: float, after: int) -> dict[str, Any]:
    work = Path(tempfile.mkdtemp(prefix="signals_"))
    cfg = work / "s.toml"
    cfg.write_text(
        '[sweep]\nname = "s"\nkind = "sleep"\nstore = "s.sweep"\n'
        f"[grid]\nvalue = {{ start = 0, stop = {n - 1}, step = 1 }}\n"
        f"[options]\nseconds = {seconds}\n"
    )
    store = work / "s.sweep"
    proc = subprocess.Popen(
        [*CLI, "sweep", str(cfg), "--workers", str(workers), "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        cwd=work,
    )
    deadline = time.monotonic() + 300
    while _parts(store) < after and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    return _signal(proc, sig, store)


def _solver_case(sig: int, delay: float) -> dict[str, Any]:
    argv = ["seek-table", "--plant", "boettcher2012", "--lengths", "1:400", "--json"]
    proc = subprocess.Popen(
        [*CLI, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    time.sleep(delay)
    return _signal(proc, sig, None)


def _signal(proc: subprocess.Popen[bytes], sig: int, store: Path | None) -> dict[str, Any]:
    if proc.poll() is not None:
        return {"error": "finished before the signal"}
    t0 = time.monotonic()
    os.killpg(proc.pid, sig)
    try:
        _, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        return {"error": "still running 120 s after the signal"}
    return {
        "seconds": time.monotonic() - t0,
        "rc": proc.returncode,
        "stored": None if store is None else _parts(store),
        "line": err.decode(errors="replace").strip().splitlines()[-1:],
    }


def measure() -> list[list[object]]:
    rows = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        name = signal.Signals(sig).name
        cases: list[tuple[str, Any, tuple[Any, ...], str]] = [
            (
                "sweep, 2000 sleep tasks of 5 ms, serial, at 300 stored",
                _sweep_case,
                (sig, 0, 2000, 0.005, 300),
                "of 2000",
            ),
            (
                "sweep, 40 sleep tasks of 0.5 s, 2 dask workers, at 4 stored",
                _sweep_case,
                (sig, 2, 40, 0.5, 4),
                "of 40",
            ),
            ("seek-table boettcher2012 1..400, 6 s after start", _solver_case, (sig, 6.0), ""),
        ]
        for what, fn, args, of in cases:
            r = fn(*args)
            if "error" in r:
                rows.append([what, name, r["error"], "-", "-", "<= 1 s, exit 128 + signal"])
                continue
            stored = f"{r['stored']} {of}" if r["stored"] is not None else "-"
            rows.append(
                [what, name, f"{r['seconds']:.2f} s", r["rc"], stored, "<= 1 s, exit 128 + signal"]
            )
            print(json.dumps({"what": what, "signal": name, **r}), flush=True)
    return rows


def main_cli() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.parse_args()
    load0 = os.getloadavg()[0]
    rows = measure()
    load1 = os.getloadavg()[0]
    from _results import table

    print(table(rows, COLUMNS))
    update_section(
        "signals",
        "Stopping on SIGINT / SIGTERM (issue 20.2)",
        rows,
        "python benchmarks/signals.py",
        notes=(
            "Each case is a fresh process group signalled as a terminal does; 'stop after' is "
            "the wall time from the signal to the exit.  Stored parts stay and `--resume` "
            f"finishes them.  Load average {load0:.1f} at the start, {load1:.1f} at the end "
            "(2 cores)."
        ),
        columns=COLUMNS,
    )


if __name__ == "__main__":
    main_cli()
