"""Benchmark: one Q for a drive population (``servoshape.scenario_q``) on nss-v1.

A population around ``nss-v1`` (every mode's frequency x U(0.95, 1.05),
damping x U(0.7, 1.3), gain x U(0.9, 1.1)): the optimised Q of the chen2013
study's basis (``studies.chen2013.OPT_*``) designed with its certificate on
``K`` drawn drives, then verified on ``--verify`` fresh drives (another seed)
on a local dask cluster: stability by the closed-loop poles of each add-on
loop, and the PES 3 sigma predicted from the nominal disturbance at the
output.  The anchor is the design on the 30 shipped cases, verified on the
same fresh drives in the same run.  Writes the ``population-q`` section of
``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--design", type=int, default=1000, help="K: drawn design drives")
    ap.add_argument("--verify", type=int, default=1000, help="fresh drives")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--no-write", action="store_true")
    a = ap.parse_args(argv)

    from qopt import setup

    from servoshape.loops.nss import notched_model
    from servoshape.loopshape import mv_bound_from_psd
    from servoshape.plants import get_plant
    from servoshape.population import PlantFamily, scenario_q
    from servoshape.studies import chen2013 as ch

    d = setup()
    psd = d["psd"]
    goal = 1.15 * mv_bound_from_psd(psd, ch.HDD_DELAY).three_sigma
    fam = PlantFamily(get_plant("nss-v1"), freq_spread=0.05, zeta_spread=0.3, gain_spread=0.1)
    design = [notched_model(m) for m in fam.draw(a.design, seed=1)]
    fresh = [notched_model(m) for m in fam.draw(a.verify, seed=2)]
    kw: dict[str, Any] = {
        "bands_hz": ch.HDD_BANDS,
        "radii": ch.OPT_RADII,
        "n_fir": ch.OPT_N_FIR,
        "delta": ch.OPT_DELTA,
        "rotations": ch.OPT_ROTATIONS,
    }
    base, inv = ch.nominal_loop(), ch.hdd_inverse()
    runs = {
        "population": scenario_q(
            base, inv, design, fresh, psd, goal_three_sigma=goal, workers=a.workers, **kw
        ),
        "shipped": scenario_q(
            base, inv, d["variants"], fresh, psd, goal_three_sigma=goal, workers=a.workers, **kw
        ),
    }
    out = {k: {**v.to_dict(), "design": None} for k, v in runs.items()}
    for k, v in runs.items():
        out[k]["nominal_predicted_three_sigma"] = v.design.predicted_three_sigma
    if a.json:
        print(json.dumps(out, indent=1))
    p, s = out["population"], out["shipped"]
    rows = [
        [
            "population Q: fresh drives stable",
            f"K={a.design} drawn, {a.verify} fresh, ±5 % freq, ±30 % damping, ±10 % gain",
            f"{p['fraction_stable']:.3f}",
            "Q designed on the 30 shipped cases",
            f"{s['fraction_stable']:.3f}",
            "-",
            f"worst pole radius {p['worst_pole_radius']:.6f} / {s['worst_pole_radius']:.6f}",
        ],
        [
            f"population Q: fresh drives stable with 3σ <= {goal:.2f} %TP (1.15 x MV bound)",
            f"{a.verify} fresh",
            f"{p['fraction_meeting']:.3f}",
            "Q designed on the 30 shipped cases",
            f"{s['fraction_meeting']:.3f}",
            "-",
            f"median 3σ {p['median_three_sigma']:.2f} / {s['median_three_sigma']:.2f} %TP; "
            f"nominal predicted {p['nominal_predicted_three_sigma']:.2f} / "
            f"{s['nominal_predicted_three_sigma']:.2f}",
        ],
        [
            "population Q: design / verification time",
            f"K={a.design}; {a.verify} fresh on {a.workers} dask workers",
            f"{p['design_s']:.1f} s / {p['verify_s']:.1f} s",
            "Q designed on the 30 shipped cases",
            f"{s['design_s']:.1f} s / {s['verify_s']:.1f} s",
            f"{s['design_s'] / p['design_s']:.2f}",
            "-",
        ],
    ]
    print("\n".join(" | ".join(r) for r in rows))
    if not a.no_write:
        from _results import update_section

        update_section(
            "population-q",
            "Population-robust Q (issue 13.3, nss-v1 drawn drives)",
            rows,
            f"python benchmarks/population_q.py --design {a.design} --verify {a.verify}",
            "servoshape.scenario_q: the chen2013 optimised-Q basis with its certificate on every "
            "design drive; fresh drives from another seed; stability by the poles of each "
            "add-on loop, 3σ predicted from the nominal output disturbance "
            "(Phi_o/|S_o|^2) through each drive's own S. The scenario approach gives no useful "
            "a-priori confidence for a 144-coefficient design at this K; the fractions are the "
            "empirical figures.",
        )
    return out


if __name__ == "__main__":
    main()
