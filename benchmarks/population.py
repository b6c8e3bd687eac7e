"""Benchmark: population-robust seek on zhou2005 (issue 13.3) against the nominal design.

The family: every mode's frequency x U(0.9, 1.1) and damping x U(0.7, 1.3)
(``PlantFamily(zhou2005, 0.1, 0.3)``).  Timed in one run:

* the anchor, the nominal minimum-time seek ``plant_seek_setup("zhou2005")
  .run(2e4)`` (free command) and the same with ``hold_from_settle=True``
  (the command ends by k*: the fair bound for a seek, which is over at k*);
* the scenario design (cutting-plane HiGHS LP on a pool of ``K`` drawn
  drives, design band tightened by ``margin``, command ending by k*), its
  input and the nominal hold input simulated on the same 1000 fresh drives
  (seed + 1) on a local dask.distributed cluster, judged in the full band
  0.1 track;
* the population bound: ``n`` drawn 10-drive tuples, each one's own minimum
  k* (one LP per tuple, full band); with 95 % confidence no input settles
  99 % of the drives before ``k_bound`` (see ``population_bound``).

Defaults (the RESULTS.md row): K = 100, margin 0.45, corners of the sensitive
modes (``--corners auto``: modes 0 and 1 on zhou2005), 6 violators per
round, 5 hold and 3 free-command bound tuples, 2 local dask workers.
``--quick``: K = 20, 200 fresh drives, 2 bound tuples, no RESULTS.md row;
``--json`` prints the summary.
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

from servoshape.metrics import settle_indices, settle_json
from servoshape.plants import resolve_plant
from servoshape.population import (
    PlantFamily,
    discretize_many,
    population_bound,
    scenario_seek,
    simulate_batch,
)
from servoshape.seek import plant_seek_setup


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--n-design", type=int, default=100)
    ap.add_argument("--margin", type=float, default=0.45)
    ap.add_argument("--bound-tuples", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scheduler", default=None)
    ap.add_argument("--corners", choices=("auto", "none"), default="auto")
    ap.add_argument("--add-per-round", type=int, default=6)
    ap.add_argument("--free-bound-tuples", type=int, default=3)
    args = ap.parse_args(argv)
    n_design = 20 if args.quick else int(args.n_design)
    n_verify = 200 if args.quick else 1000
    n_tuples = 2 if args.quick else int(args.bound_tuples)
    target, band = 2e4, 0.1
    fam = PlantFamily(resolve_plant("zhou2005"), freq_spread=0.1, zeta_spread=0.3)
    t0 = time.perf_counter()
    setup = plant_seek_setup("zhou2005")
    nom = setup.run(target)
    nom_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    nom_hold = setup.run(target, hold_from_settle=True)
    hold_s = time.perf_counter() - t0
    k_free = int(nom.k_star or 0)
    k_hold = int(nom_hold.k_star or 0)
    res = scenario_seek(
        fam,
        target,
        band,
        n_design=n_design,
        n_verify=n_verify,
        margin=args.margin,
        workers=args.workers,
        scheduler=args.scheduler,
        hold=True,
        max_rounds=60,
        corners=args.corners if args.corners == "auto" else [],
        add_per_round=args.add_per_round,
    )
    # the anchors' fractions: the nominal inputs on the same fresh drives
    fresh = fam.draw(n_verify, seed=1)
    A, B, C = discretize_many(fresh, fam.plant.input_dt)
    L = max(int(res.diagnostics["horizon"]) + 3000, 4000)
    fracs = {}
    for name, r, k in (("free", nom.r, k_free), ("hold", nom_hold.r, k_hold)):
        u = np.zeros(L)
        rr = np.asarray(r, dtype=float)[:, 0]
        u[: rr.size] = rr
        s = settle_indices(simulate_batch(A, B, C, u), target, band)
        fracs[name] = float(np.mean(s <= k))  # NEVER > k
    # NEVER (never settles) sorts last; null in the JSON if the 99 % quantile is one
    k_99 = settle_json(int(np.quantile(res.settle_samples, 0.99, method="higher")))
    bnd = population_bound(fam, target, band, tuple_size=10, n_tuples=n_tuples, hold=True)
    n_free = 1 if args.quick else int(args.free_bound_tuples)
    bnd_free = population_bound(fam, target, band, tuple_size=10, n_tuples=n_free, hold=False)
    out: dict[str, Any] = {
        **res.to_dict(),
        "rounds": len(res.diagnostics["rounds"]),
        "seek_nominal_k_star": k_free,
        "seek_nominal_hold_k_star": k_hold,
        "ratio_to_free_bound": res.k_star / k_free,
        "ratio_to_hold_bound": res.k_star / k_hold,
        "fresh_k99": k_99,
        "nominal_free_fraction_settled": fracs["free"],
        "nominal_hold_fraction_settled": fracs["hold"],
        "nominal_seek_s": nom_s,
        "nominal_hold_seek_s": hold_s,
        "bound": bnd.to_dict(),
        "bound_free": bnd_free.to_dict(),
    }
    if args.json:
        print(json.dumps(out, default=str))
    if not args.quick:
        from _results import update_section

        size = (
            f"2e4 tracks, K={n_design}, margin {args.margin:g}, "
            f"{res.diagnostics['n_corners']} corners, {n_verify} fresh"
        )
        ok_frac = res.fraction_settled >= 0.99
        ok_k = res.k_star / k_hold <= 1.10
        rows = [
            [
                "scenario seek (command ends by k*): fresh drives settled by k*",
                size,
                f"{res.fraction_settled:.3f}",
                "nominal seek, free / ends by k* (each by its own k*)",
                f"{fracs['free']:.3f} / {fracs['hold']:.3f}",
                "-",
                f"goal >= 0.99: {'met' if ok_frac else 'missed'}",
            ],
            [
                "scenario seek: designed k* / nominal LP bound",
                size,
                f"k*={res.k_star} (99 % of fresh by {k_99})",
                "nominal k*: free / ends by k*",
                f"{k_free} / {k_hold}",
                f"{res.k_star / k_free:.3f} / {res.k_star / k_hold:.3f}",
                f"goal <= 1.10 x {k_hold} = {1.1 * k_hold:.0f}: {'met' if ok_k else 'missed'}",
            ],
            [
                "population bound: no input settles 99 % of drives before k",
                f"{n_tuples} tuples of 10 drives, 95 % conf.",
                f"k >= {bnd.k_bound} ({bnd.k_bound / k_hold:.3f} x {k_hold})",
                "tuple minimum k* (sorted)",
                " ".join(str(int(v)) for v in np.sort(bnd.tuple_k)),
                "-",
                f"{bnd.seconds:.0f} s; goal {1.1 * k_hold:.0f}: "
                + ("out of reach" if bnd.k_bound > 1.1 * k_hold else "not ruled out")
                + f"; design k* = {res.k_star / bnd.k_bound:.3f} x bound",
            ],
            [
                "population bound, free command (input may act after k)",
                f"{n_free} tuples of 10 drives, 95 % conf.",
                f"k >= {bnd_free.k_bound} ({bnd_free.k_bound / k_free:.3f} x {k_free})",
                "tuple minimum k* (sorted)",
                " ".join(str(int(v)) for v in np.sort(bnd_free.tuple_k)),
                "-",
                f"{bnd_free.seconds:.0f} s; goal 1.10 x {k_free} = {1.1 * k_free:.0f}: "
                + ("out of reach" if bnd_free.k_bound > 1.1 * k_free else "not ruled out"),
            ],
            [
                "scenario seek: design time (all rounds)",
                size,
                f"{res.design_s:.1f} s",
                "nominal seek: free / ends by k*",
                f"{nom_s:.1f} / {hold_s:.1f} s",
                f"{nom_s / res.design_s:.3f} / {hold_s / res.design_s:.3f}",
                f"{len(res.diagnostics['rounds'])} rounds, s={res.n_support}",
            ],
            [
                "scenario seek: verification (batched c2d + simulation, dask local)",
                f"{n_verify} drives, {args.workers} workers",
                f"{res.verify_s:.1f} s",
                "-",
                "-",
                "-",
                f"eps={res.epsilon:.3f} at beta={res.beta:g} (K={n_design}, s={res.n_support})",
            ],
        ]
        notes = (
            "The design's command ends by k* (as `seek(..., hold_from_settle=True)`), so the "
            f"fair bound is the nominal hold bound {k_hold}; the free-command bound {k_free} "
            "is shown too.  epsilon: Campi & Garatti 2018 wait-and-judge bound on the "
            "probability that a fresh drive leaves the *design* band after k*, with K pool "
            "draws and s = the final working set of the cutting plane (a compression set).  "
            "Population bound: an input settling a fraction q of drives by k settles a drawn "
            "10-tuple with probability q^10, so P{tuple k* <= k} >= 0.99^10 = 0.904; k below "
            "the bound fail that test (Clopper-Pearson, 95 %)."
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
