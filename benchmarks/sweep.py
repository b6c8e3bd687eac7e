"""Speed-up of a CPU-bound sweep from 1 to 2 dask workers (LocalCluster, processes).

Two sweeps, each run on a fresh store with 1 and then 2 worker processes
(one thread each); the times are the wall time of ``run_sweep`` including
the cluster start, as a user sees it:

* ``simulate``: open-loop bang-bang responses of the five zhou2005 variants,
  each task a pure-Python state-space recursion of ``n_samples`` steps
  (~0.1-0.3 s per task on this machine);
* ``profile``: a seek table, the time-optimal profile for every length
  1..N tracks with its residual on the nominal plant (~2 ms per task, so
  per-task scheduling and store writes dominate).

A second section (``--store``) times the store's safety checks on a
1000-task seek-table store: validating the config and its fingerprint, the
check a ``--resume`` makes (fingerprint compare and a read of every part),
``sweep-status``, the export, and the refusal of a typo'd 5e6-task grid,
which is now refused by the task budget before anything is built (before it
ran silently for minutes).

Usage::

    python benchmarks/sweep.py            # full run, writes benchmarks/RESULTS.md
    python benchmarks/sweep.py --quick --json   # small run, prints {"speedup", "t1_s", "t2_s"}
    python benchmarks/sweep.py --store    # store checks only (section "sweep-store")
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).parent))

from _results import update_section

from servoshape.sweep import SweepConfig, run_sweep

COLUMNS = (
    "what",
    "size",
    "serial (no dask)",
    "1 worker",
    "2 workers",
    "speed-up 1→2",
    "task span 1 / 2 workers",
    "span speed-up",
    "check",
)


def _simulate_cfg(n_widths: int, n_samples: int) -> SweepConfig:
    return SweepConfig.from_dict(
        {
            "sweep": {"name": "bench-simulate", "kind": "simulate"},
            "grid": {"variant": [0, 1, 2, 3, 4], "width": list(range(10, 10 + 10 * n_widths, 10))},
            "options": {"plant": "zhou2005", "n_samples": n_samples},
        },
        source="benchmarks/sweep.py",
    )


def _seek_cfg(n: int) -> SweepConfig:
    return SweepConfig.from_dict(
        {
            "sweep": {"name": "bench-seek-table", "kind": "profile"},
            "grid": {"distance": {"start": 1, "stop": n, "step": 1}},
            "options": {"plant": "zhou2005", "tail": 500},
        },
        source="benchmarks/sweep.py",
    )


def _time(cfg: SweepConfig, n_workers: int, durable: bool) -> tuple[float, float, list[Any]]:
    """Wall time of run_sweep, span first task start -> last task end, result rows."""
    from servoshape.sweep import read_records

    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as d:
        res = run_sweep(cfg, store=Path(d) / "s", n_workers=n_workers, durable=durable)
        if not res.complete or res.n_failed:
            msg = f"benchmark sweep incomplete: {res}"
            raise RuntimeError(msg)
        rows = read_records(Path(d) / "s")
        span = max(r["finished_at"] for r in rows) - min(r["started_at"] for r in rows)
        keys = [k for k in rows[0] if k not in ("elapsed_s", "started_at", "finished_at", "worker")]
        # compared as JSON text so that NaN results (alpha of the optimal method) compare equal
        return res.elapsed_s, span, [json.dumps([r[k] for k in keys]) for r in rows]


def _measure(cfg: SweepConfig, durable: bool, serial: bool, repeats: int) -> dict[str, Any]:
    """Median wall / span times over ``repeats`` interleaved runs with 1 and 2 workers."""
    t0, _, ref = _time(cfg, 0, durable) if serial else (math.nan, math.nan, None)
    runs: dict[int, list[tuple[float, float]]] = {1: [], 2: []}
    same = True
    for _ in range(repeats):
        for n in (1, 2):
            wall, span, rows = _time(cfg, n, durable)
            runs[n].append((wall, span))
            ref = rows if ref is None else ref
            same &= rows == ref
    t1, t2 = (statistics.median(w for w, _ in runs[n]) for n in (1, 2))
    s1, s2 = (statistics.median(s for _, s in runs[n]) for n in (1, 2))
    return {
        "t0_s": t0,
        "t1_s": t1,
        "t2_s": t2,
        "speedup": t1 / t2,
        "span1_s": s1,
        "span2_s": s2,
        "span_speedup": s1 / s2,
        "identical": same,
    }


def _median_time(fn: Any, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def store_checks(repeats: int = 3, n: int = 1000) -> list[tuple[str, str, str, str]]:
    """Rows (what, size, median time, check) of the store's safety checks."""
    from servoshape.errors import BudgetError
    from servoshape.sweep import export_seek_table, store_status

    with tempfile.TemporaryDirectory(prefix="bench-store-") as d:
        store = Path(d) / "s"
        cfg = _seek_cfg(n)
        t = time.perf_counter()
        run_sweep(cfg, store=store, n_workers=0, durable=False)
        build = time.perf_counter() - t
        t_cfg = _median_time(lambda: _seek_cfg(n).digest, repeats)
        res: dict[str, Any] = {}

        def resume() -> None:
            res["r"] = run_sweep(cfg, store=store, n_workers=0, resume=True)

        t_resume = _median_time(resume, repeats)
        t_status = _median_time(lambda: store_status(store), repeats)
        t_export = _median_time(lambda: export_seek_table(store, Path(d) / "t.csv"), repeats)
        rows_out = sum(1 for ln in (Path(d) / "t.csv").read_text().splitlines()
                       if not ln.startswith("#")) - 1  # fmt: skip
        typo = {
            "sweep": {"name": "typo", "kind": "profile"},
            "grid": {"distance": {"start": 1, "stop": 5, "step": 1e-6}},  # 5e6 tasks
        }
        refused = []

        def refuse() -> None:
            try:
                SweepConfig.from_dict(typo, source="typo.toml")
            except BudgetError as exc:
                refused.append(str(exc))

        t_refuse = _median_time(refuse, repeats)
    r = res["r"]
    return [
        (f"run a {n}-task seek table, serial, --no-fsync (the store under test)", f"{n} parts",
         f"{build:.2f} s", "complete"),
        ("validate the config + fingerprint (every grid point)", f"{n} tasks",
         f"{t_cfg * 1e3:.0f} ms", "digest stable"),
        ("--resume of the complete store (fingerprint check + read every part)", f"{n} parts",
         f"{t_resume:.2f} s", f"{r.n_skipped} skipped, {r.n_run} run"),
        ("sweep-status (read every part)", f"{n} parts", f"{t_status:.2f} s", "counts"),
        ("sweep-export to CSV (one configuration only)", f"{n} rows", f"{t_export:.2f} s",
         f"{rows_out} rows"),
        ("typo'd grid (step 1e-6 over 1..5 tracks) refused by the task budget", "5e6 tasks",
         f"{t_refuse * 1e3:.2f} ms", "BudgetError" if len(refused) == repeats else "NOT REFUSED"),
    ]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print a table (or JSON) and, unless --quick, update RESULTS.md."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sweep, RESULTS.md untouched")
    ap.add_argument("--json", action="store_true", help="print JSON")
    ap.add_argument("--repeats", type=int, default=3, help="runs per worker count (median)")
    ap.add_argument("--store", action="store_true", help="only the store checks section")
    args = ap.parse_args(argv)
    load0 = os.getloadavg()[0]
    if args.store:
        t = time.perf_counter()
        rows_s = store_checks(args.repeats)
        notes_s = (
            f"Median of {args.repeats} runs, serial (no dask), on one 1000-task `profile` store "
            f"(1-min load average {load0:.1f} before, {os.getloadavg()[0]:.1f} after; "
            f"{time.perf_counter() - t:.0f} s in all). Before the fingerprint a resume read the "
            "same parts (no extra cost); the typo'd grid used to run silently (> 120 s)."
        )
        if not args.json:
            update_section(
                "sweep-store",
                "Sweep store checks: fingerprint, resume, status, export, task budget",
                rows_s,
                "python benchmarks/sweep.py --store",
                notes_s,
                columns=("what", "size", "median time", "check"),
            )
            for row in rows_s:
                print(" | ".join(row))
        else:
            print(json.dumps(rows_s))
        return 0
    if args.quick:
        sim = _simulate_cfg(2, 60_000)  # 10 tasks of ~0.2 s
        m = _measure(sim, durable=True, serial=False, repeats=1)
        out = {"speedup": m["speedup"], "t1_s": m["t1_s"], "t2_s": m["t2_s"]}
        if args.json:
            print(json.dumps(out))
        else:
            print(f"simulate x{sim.n_tasks}: 1 worker {m['t1_s']:.2f} s, 2 workers "
                  f"{m['t2_s']:.2f} s, speed-up {m['speedup']:.2f}")  # fmt: skip
        return 0
    sim = _simulate_cfg(8, 200_000)  # 40 tasks of ~0.7 s: long enough to amortise scheduling
    seek = _seek_cfg(500)
    t = time.perf_counter()
    ms = _measure(sim, durable=True, serial=True, repeats=args.repeats)
    mk = _measure(seek, durable=False, serial=True, repeats=args.repeats)
    wall = time.perf_counter() - t
    load1 = os.getloadavg()[0]
    rows = [
        (
            "simulate sweep (zhou2005 bang-bang, 200k-step recursion per task)",
            f"{sim.n_tasks} tasks",
            f"{ms['t0_s']:.2f} s",
            f"{ms['t1_s']:.2f} s",
            f"{ms['t2_s']:.2f} s",
            f"{ms['speedup']:.2f}x",
            f"{ms['span1_s']:.2f} s / {ms['span2_s']:.2f} s",
            f"{ms['span_speedup']:.2f}x",
            "results identical" if ms["identical"] else "RESULTS DIFFER",
        ),
        (
            "seek table (profile kind, 1..500 tracks, residual on plant, --no-fsync)",
            f"{seek.n_tasks} tasks",
            f"{mk['t0_s']:.2f} s",
            f"{mk['t1_s']:.2f} s",
            f"{mk['t2_s']:.2f} s",
            f"{mk['speedup']:.2f}x",
            f"{mk['span1_s']:.2f} s / {mk['span2_s']:.2f} s",
            f"{mk['span_speedup']:.2f}x",
            "results identical" if mk["identical"] else "RESULTS DIFFER",
        ),
    ]
    notes = (
        "Wall time of `run_sweep` on a fresh store, LocalCluster start and shutdown included "
        f"(median of {args.repeats} interleaved runs per worker count; serial: one run); "
        "'task span' is first task start to last task end (the parallel phase only). "
        "Results of every run are compared row by row. The machine has 2 cores shared with "
        "other engineers' jobs (1-min load "
        f"average {load0:.1f} before, {load1:.1f} after; whole benchmark {wall:.0f} s), and the "
        "client process (result writes, scheduler) shares those cores with the workers, so "
        "2x is the ceiling and less is expected. Short tasks (seek table) are dominated by "
        "per-task scheduling and store writes, which do not parallelise."
    )
    update_section(
        "sweep",
        "Sweeps on dask.distributed: 1 vs 2 workers",
        rows,
        "python benchmarks/sweep.py",
        notes,
        columns=COLUMNS,
    )
    if args.json:
        print(json.dumps({"simulate": ms, "seek_table": mk}))
    else:
        for r in rows:
            print(" | ".join(r))
        print(notes)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
