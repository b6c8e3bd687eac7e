"""Benchmark: verifying a design on drawn drives -- cost against the number of drives.

A seek designed for the example drive's variants (``drive_yield.seek_with_margin``,
2 um, the plant file's set-up) is played on ``n`` drives drawn from a 2 %
gain scatter (``drive_yield.drawn_loops`` + ``seek_yield_on``): in this process,
and on a local dask cluster of 1 and 2 workers (cluster start-up included).
Each cell runs in a fresh subprocess, so its peak memory (``ru_maxrss``) is its
own.  The anchor of the in-process rows is the same work with OpenBLAS's
default thread pool (what ``drawn_loops`` did before ``servoshape._blas``);
the anchor of the dask rows is the in-process run of the same ``n``.  Every
cell's settle samples are hashed: the same drives must give the same answer
wherever they are played.

``--quick`` stops at 1000 drives; ``--json`` prints the rows; a full run
writes its section of ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import update_section

TARGET = 2.0  # um
SCATTER = 0.02  # relative gain sigma of the drawn drives


def _cell(n: int, where: str, blas: str) -> dict[str, Any]:
    """One measurement (run in a fresh interpreter by :func:`_run`)."""
    import dataclasses
    import resource

    import numpy as np

    from servoshape.drive_yield import drawn_loops, seek_with_margin, seek_yield_on
    from servoshape.plants.files import EXAMPLE_DRIVE, load_plant_file
    from servoshape.plants.uncertainty import Scatter, UncertaintySet
    from servoshape.seek import plant_seek_setup

    line = dataclasses.replace(
        load_plant_file(EXAMPLE_DRIVE),
        uncertainty=UncertaintySet(gain=Scatter("normal", SCATTER, relative=True)),
    )
    ps = plant_seek_setup(line, robust=True)
    design = seek_with_margin(ps, TARGET, progress=False).result
    workers = {"here": 1, "dask1": 1, "dask2": 2}[where]
    t0 = time.perf_counter()
    if blas == "default":  # the pool as numpy leaves it: drawn_loops's body without the limit
        from servoshape.seek import ClosedLoop

        drives = line.draw(n, 7)
        refs = line.seek_defaults.references
        loops = [
            ClosedLoop.from_plant(d.loop_plant(0), line.controller, references=refs) for d in drives
        ]
    else:
        loops = drawn_loops(line, n, 7)
    t1 = time.perf_counter()
    kw: dict[str, Any] = {"workers": workers}
    if where == "dask1":  # a one-worker cluster: the overhead of dask alone
        from dask.distributed import Client, LocalCluster

        with (
            LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=":0") as cl,
            Client(cl) as client,
        ):
            kw = {"scheduler": client.scheduler.address}
            y = seek_yield_on(loops, design, TARGET, float(ps.settle_band), **kw)
    else:
        y = seek_yield_on(loops, design, TARGET, float(ps.settle_band), **kw)
    t2 = time.perf_counter()
    digest = hashlib.sha256(np.asarray(y.settle, dtype=np.int64).tobytes()).hexdigest()[:12]
    return {
        "n": n,
        "where": where,
        "blas": blas,
        "build_s": t1 - t0,
        "play_s": t2 - t1,
        "total_s": t2 - t0,
        "rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "by_k_star": y.by_k_star,
        "digest": digest,
    }


def _run(n: int, where: str, blas: str) -> dict[str, Any]:
    here = str(Path(__file__).parent)
    code = (
        f"import json, sys; sys.path.insert(0, {here!r}); import drawn_drives as b; "
        f"print(json.dumps(b._cell({n}, {where!r}, {blas!r})))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=os.environ
    )
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def _load() -> str:
    return " / ".join(f"{x:.1f}" for x in os.getloadavg())


def main_cli() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="100 and 1000 drives only")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON")
    a = ap.parse_args()
    sizes = (100, 1000) if a.quick else (100, 1000, 10000)
    load0 = _load()
    cells: list[dict[str, Any]] = []
    rows: list[list[Any]] = []
    for n in sizes:
        here = _run(n, "here", "one")
        base = _run(n, "here", "default")
        cells += [here, base]
        same = here["digest"] == base["digest"]
        rows.append([
            f"verify on {n} drawn drives, in this process",
            f"{n} drives, one 2 um seek",
            f"{here['total_s']:.2f} s (build {here['build_s']:.2f} + play {here['play_s']:.2f}), "
            f"{here['rss_mib']:.0f} MiB",
            "same, OpenBLAS default thread pool",
            f"{base['total_s']:.2f} s (build {base['build_s']:.2f}), {base['rss_mib']:.0f} MiB",
            f"{base['total_s'] / here['total_s']:.2f}x",
            f"settled by k*: {100 * here['by_k_star']:.1f} %; same drives, same answer: {same}",
        ])  # fmt: skip
        for where in ("dask1", "dask2"):
            c = _run(n, where, "one")
            cells.append(c)
            rows.append([
                f"verify on {n} drawn drives, {where[-1]} dask worker(s)",
                f"{n} drives",
                f"{c['total_s']:.2f} s (play {c['play_s']:.2f}, cluster start included), "
                f"{c['rss_mib']:.0f} MiB client",
                "in this process",
                f"{here['total_s']:.2f} s",
                f"{here['total_s'] / c['total_s']:.2f}x",
                f"same answer as in-process: {c['digest'] == here['digest']}",
            ])  # fmt: skip
    load1 = _load()
    if a.json:
        print(json.dumps({"cells": cells, "load": [load0, load1]}, indent=1))
    for r in rows:
        print(" | ".join(str(c) for c in r))
    if not a.quick:
        update_section(
            "drawn-drives",
            "Verification on drawn drives: cost against the number of drives (issue 19.5)",
            rows,
            "python benchmarks/drawn_drives.py",
            notes=(
                "Example drive (3 variants) with a 2 % gain scatter; one robust 2 um seek "
                "(seek_with_margin) played on n drawn drives for 2780 samples each.  "
                "'build' = drawing the drives and building their seek loops (two small expm "
                "each); 'play' = the batched simulation and the settle rule.  Each cell is a "
                "fresh subprocess (peak RSS its own); dask rows include the local cluster's "
                "start (a few seconds), so a cluster pays only once the play is longer than "
                f"that.  1-min / 5-min / 15-min load before: {load0}; after: {load1} "
                "(2 cores, shared with other jobs: times are of one run).  On this machine no "
                "local cluster paid, at any size: its workers share the two cores with the "
                "client (and here with two other jobs), start in seconds and receive every "
                "drive's loop pickled, so their play was 2-10x slower than this process's; a "
                "cluster of other machines (--scheduler) is where the 10 000-drive "
                "verification can pay."
            ),
        )


if __name__ == "__main__":
    main_cli()
