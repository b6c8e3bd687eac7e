"""Benchmark: robust seek tables (``seek_table(models=...)``), reach LPs by constraint generation.

The reach LPs of a table designed for several loops at once stack every
model's settle and limit rows (the example drive's 3 variants, lengths
[0.05, 0.5, 5.0], band 0.8 x 0.005: 1921 x 214, dense).  They are solved on a
working set of rows, rows added while the LP point violates one
(:class:`servoshape.seek.table._ReachLP`, ``generate=True``); the anchor is
the same table with every row in HiGHS (``generate=False``), in the same run.
The deterministic figures are the HiGHS runs and simplex iterations
(:data:`servoshape.seek.solvers.highs.WORK`); the seconds depend on the load
of the shared 2-core machine, printed beside them.

Cases: the 3-variant table, and 5 models (3 variants + 2 drives drawn from a
5 % gain / butterfly-frequency uncertainty set, as ``line_table(...,
scenarios=2)`` draws them) for lengths [0.05, 0.5].  ``--quick`` runs the
3-variant case only; ``--json`` prints the rows; the full run writes its
section of ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import update_section

import servoshape.seek.table as table_mod
from servoshape.drive_yield import drawn_loops
from servoshape.plants.files import EXAMPLE_DRIVE, load_plant_file
from servoshape.plants.uncertainty import ModeScatter, Scatter, UncertaintySet
from servoshape.seek import plant_seek_setup, seek_table
from servoshape.seek.solvers.highs import WORK


def _load() -> str:
    return f"{os.getloadavg()[0]:.1f}"


def case(models: int) -> tuple[Any, list[Any], list[float], dict[str, Any], float]:
    """The nominal loop, the other models, the lengths, the limits and the band."""
    sc = Scatter("normal", 0.05, relative=True)
    uset = UncertaintySet(
        gain=sc, modes=(ModeScatter(), ModeScatter(freq=sc), ModeScatter(), ModeScatter())
    )
    plant = dataclasses.replace(load_plant_file(EXAMPLE_DRIVE), uncertainty=uset)
    eps = float(plant.seek_defaults.settle_band)
    ps = plant_seek_setup(plant, settle_band=eps, robust=True)
    lim = {k: ps.options.get(k) for k in ("u_max", "du_max", "r_max", "dr_max")}
    others = list(ps.loops[1:])
    lengths = [0.05, 0.5, 5.0]
    if models > len(ps.loops):
        refs = plant.seek_defaults.references
        others += drawn_loops(plant, models - len(ps.loops), 1, references=refs)
        lengths = [0.05, 0.5]
    return ps.loops[0], others, lengths, lim, 0.8 * eps


def run(models: int, generate: bool) -> dict[str, Any]:
    loop, others, lengths, lim, band = case(models)
    saved = table_mod._CG_MIN_ROWS
    table_mod._CG_MIN_ROWS = saved if generate else 10**12
    try:
        WORK.reset()
        load0 = _load()
        t0 = time.perf_counter()
        tab = seek_table(loop, lengths, band, models=others, **lim)
        sec = time.perf_counter() - t0
    finally:
        table_mod._CG_MIN_ROWS = saved
    runs, iters, stops = WORK.snapshot()
    return {
        "models": 1 + len(others),
        "lengths": lengths,
        "generate": generate,
        "seconds": round(sec, 2),
        "load": f"{load0}-{_load()}",
        "highs_runs": runs,
        "simplex_iterations": iters,
        "limit_stops": stops,
        "k_star": tab.k_star.tolist(),
        "minimal": tab.minimal.tolist(),
        "evidence": list(tab.evidence),
        "energy": [float(e) for e in tab.energy],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    out = []
    for models in (3,) if args.quick else (3, 5):
        full, cg = run(models, False), run(models, True)
        same = all(full[k] == cg[k] for k in ("k_star", "minimal", "evidence"))
        same = same and bool(np.allclose(full["energy"], cg["energy"], rtol=1e-4))
        out.append((full, cg, same))
    if args.json:
        print(json.dumps([[f, c, s] for f, c, s in out], indent=1))
    rows = []
    for full, cg, same in out:
        size = f"{full['models']} models, lengths {full['lengths']}"
        rows.append(
            (
                size,
                f"{cg['seconds']} s (load {cg['load']})",
                f"{cg['highs_runs']} / {cg['simplex_iterations']}",
                f"{full['seconds']} s (load {full['load']})",
                f"{full['highs_runs']} / {full['simplex_iterations']}",
                f"{full['seconds'] / cg['seconds']:.1f}x",
                f"{full['simplex_iterations'] / cg['simplex_iterations']:.1f}x",
                f"k* {cg['k_star']}, {'identical' if same else 'DIFFERENT'}"
                f" (minimal, evidence, energy 1e-4)",
            )
        )
        print(rows[-1])
    if not args.quick:
        update_section(
            "robust_reach",
            "Robust seek tables: reach LPs by constraint generation (benchmarks/robust_reach.py)",
            rows,
            "python benchmarks/robust_reach.py",
            notes=(
                "Ours: `seek_table(models=...)` with the reach LPs on a working set of rows "
                "(exact constraint generation); anchor: the same code with every row in "
                "HiGHS (`generate=False`), same run.  HiGHS runs / simplex iterations are "
                "deterministic (`servoshape.seek.solvers.highs.WORK`, the bound LPs "
                "included; a constraint-generation round is a run); seconds depend on the "
                "shared machine's load (1-min load average before-after).  The seconds "
                "fall more than the pivots: a pivot of the working set (~250-500 rows) "
                "costs a fraction of one of the full LP (1921 rows for 3 models, 3180 for "
                "5), and HiGHS's own scaling, off on these unit-scaled rows, tripled the "
                "pivots (the working-set walk from k* = 26 down to 5: 72706 with it, "
                "23061 without)."
            ),
            columns=(
                "table",
                "ours",
                "ours runs / iterations",
                "full LP",
                "full runs / iterations",
                "ratio (s)",
                "ratio (iterations)",
                "check",
            ),
        )


if __name__ == "__main__":
    main()
