"""Benchmark: population-robust seek on zhou2005 (issue 13.3) against the nominal design.

The family: every mode's frequency x U(0.9, 1.1) and damping x U(0.7, 1.3)
(``PlantFamily(zhou2005, 0.1, 0.3)``).  The scenario design (cutting-plane
HiGHS LP on a pool of ``K`` drawn drives, design band tightened by
``margin``) and the nominal minimum-time seek (``plant_seek_setup("zhou2005")
.run(2e4)``, the anchor, and the same with ``hold_from_settle=True``: the
command ends by k*) are timed in one run; both inputs are simulated on the
same 1000 fresh drives (seed + 1) and judged in the full band 0.1 track.
``--quick``: K = 20, 200 fresh drives, no RESULTS.md row; ``--json`` prints
the summary.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from servoshape.plants import resolve_plant
from servoshape.population import (
    PlantFamily,
    discretize_many,
    scenario_seek,
    settle_samples,
    simulate_batch,
)
from servoshape.seek import plant_seek_setup


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--n-design", type=int, default=100)
    ap.add_argument("--margin", type=float, default=0.3)
    args = ap.parse_args(argv)
    n_design = 20 if args.quick else int(args.n_design)
    n_verify = 200 if args.quick else 1000
    target, band = 2e4, 0.1
    fam = PlantFamily(resolve_plant("zhou2005"), freq_spread=0.1, zeta_spread=0.3)
    t0 = time.perf_counter()
    setup = plant_seek_setup("zhou2005")
    nom = setup.run(target)
    nom_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    nom_hold = setup.run(target, hold_from_settle=True)
    hold_s = time.perf_counter() - t0
    res = scenario_seek(fam, target, band, n_design=n_design, n_verify=n_verify, margin=args.margin)
    # the anchor's fraction: the nominal input on the same fresh drives
    fresh = fam.draw(n_verify, seed=1)
    A, B, C = discretize_many(fresh, fam.plant.input_dt)
    L = int(res.diagnostics["horizon"]) + 3000
    u = np.zeros(max(L, 4000))
    r_nom = np.asarray(nom.r, dtype=float)[:, 0]
    u[: r_nom.size] = r_nom
    s_nom = settle_samples(simulate_batch(A, B, C, u), target, band)
    k_nom = int(nom.k_star or 0)
    frac_nom = float(np.mean((s_nom >= 0) & (s_nom <= k_nom)))
    k_hold = int(nom_hold.k_star or 0)
    out: dict[str, Any] = {
        **res.to_dict(),
        "rounds": len(res.diagnostics["rounds"]),
        "seek_nominal_k_star": k_nom,
        "seek_nominal_hold_k_star": k_hold,
        "ratio_to_seek_bound": res.k_star / k_nom,
        "ratio_to_hold_bound": res.k_star / k_hold,
        "nominal_fraction_settled": frac_nom,
        "nominal_seek_s": nom_s,
        "nominal_hold_seek_s": hold_s,
    }
    if args.json:
        print(json.dumps(out, default=str))
    if not args.quick:
        from _results import update_section

        size = f"2e4 tracks, K={n_design}, margin {args.margin:g}, {n_verify} fresh"
        rows = [
            [
                "scenario seek: fraction of fresh drives settled by k*",
                size,
                f"{res.fraction_settled:.3f}",
                "nominal seek (free command)",
                f"{frac_nom:.3f}",
                "-",
                f"goal >= 0.99: {'met' if res.fraction_settled >= 0.99 else 'missed'}",
            ],
            [
                "scenario seek: k* / nominal LP bound",
                size,
                f"k*={res.k_star}",
                "nominal k* (free / ends by k*)",
                f"{k_nom} / {k_hold}",
                f"{res.k_star / k_nom:.3f} / {res.k_star / k_hold:.3f}",
                f"goal <= 1.10: {'met' if res.k_star / k_nom <= 1.10 else 'missed'}",
            ],
            [
                "scenario seek: design time (all rounds)",
                size,
                f"{res.design_s:.1f} s",
                "nominal seek",
                f"{nom_s:.1f} s",
                f"{nom_s / res.design_s:.3f}",
                f"{len(res.diagnostics['rounds'])} rounds, s={res.n_support}",
            ],
            [
                "scenario seek: verification (batched c2d + simulation)",
                f"{n_verify} drives",
                f"{res.verify_s:.1f} s",
                "-",
                "-",
                "-",
                f"eps={res.epsilon:.3f} at beta={res.beta:g} (K={n_design}, s={res.n_support})",
            ],
        ]
        notes = (
            "epsilon: Campi & Garatti 2018 wait-and-judge bound on the probability that a "
            "fresh drive leaves the *design* band after k*, with K pool draws and s = the "
            "final working set of the cutting plane (a compression set)."
        )
        update_section(
            "population",
            "Population-robust seek (issue 13.3, zhou2005 +-10 % freq, +-30 % damping)",
            rows,
            "python benchmarks/population.py",
            notes,
        )
    return out


if __name__ == "__main__":
    main()
