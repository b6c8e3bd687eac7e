"""Benchmark: the convex-optimised Q (``servoshape.qopt``) against the structured grid search.

On ``nss-v1`` with the chen2013 study's synthetic audio vibration (the full
run's disturbance: 220 000 samples, baseline PES scaled to 33.54 %TP), in
the same run:

* ``optimised_design`` (Youla basis: ``OPT_N_FIR`` FIR taps + pole pairs at
  the audio bands, robust rows ``Re(1 + R Delta_g) - r |R| >= 0.1`` on the
  uncertainty disc of every case (``case_radius``), ``Q`` itself stable);
* the anchor: ``robust_design`` (the grid search over 9072 structured Q).

Both are simulated on every one of the 30 cases (worst-case 3 sigma, the
headline, nominal beside it) and checked by their closed-loop poles on
``--drives`` drives drawn around the cases; the minimum-variance bound and
the bound reachable with the ZPETC inverse are printed on the 2^15 and 2^17
grids.  The load (``uptime``) is printed before and after.  ``--repeats``
sets the timing repeats (median); ``--json`` prints the rows; the run
writes its section of ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from scipy import signal

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import update_section

from servoshape.loopshape import assemble_loop, mv_bound_from_psd
from servoshape.metrics import sigma3
from servoshape.qopt import achievable_bound
from servoshape.studies import chen2013 as ch


def setup() -> dict[str, Any]:
    """The study's full-run disturbance and exact baseline PES spectrum (%TP^2)."""
    p = ch._plant()
    fs = 1.0 / p.dt
    rng = np.random.default_rng(ch._SEED)
    n = p.track_following.sectors * 1000
    discard = 2000
    dist = p.extras.get("disturbances", {})
    sig = {
        "sensor": float(dist.get("sensor_sigma", 1.5e-2)),
        "force": float(dist.get("force_sigma", 1e-4)) * math.sqrt(p.dt / p.input_dt),
    }
    base = ch.nominal_loop()
    filt = ch._audio_filters(base, fs)
    audio = np.zeros(n)
    for b, a in filt:
        audio += signal.lfilter(b, a, rng.standard_normal(n))
    sensor = rng.standard_normal(n) * sig["sensor"]
    force = rng.standard_normal((n, p.multirate)) * sig["force"]
    cl0 = base.closed_loop()
    pa = ch._simulate(cl0, np.column_stack([audio, np.zeros((n, p.multirate))]))[:, 0]
    pn = ch._simulate(cl0, np.column_stack([sensor, force]))[:, 0]
    scale = ch._scale_to(pa[discard:] * 100, pn[discard:] * 100, ch.BASELINE_3SIGMA_PCT)
    psd = ch._pes_psd_full(base, filt, scale, sig, 1 << 15) * 1e4
    variants = [ch.notched_plant(v, g) for v, g in p.cases()]
    per_case = ch.case_psd(variants, filt, scale, sig, 1 << 15) * 1e4
    return {
        "per_case": per_case,
        "filt": filt,
        "scale": scale,
        "sig": sig,
        "w": np.column_stack([scale * audio + sensor, force]),
        "discard": discard,
        "psd": psd,
        "variants": variants,
        "baseline": sigma3((scale * pa + pn)[discard:] * 100),
    }


def timed(fn: Callable[[], Any], repeats: int) -> tuple[Any, float]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, statistics.median(times)


def load() -> str:
    """The machine's load average (``uptime``)."""
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):  # pragma: no cover - no uptime
        return "uptime unavailable"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--drives", type=int, default=ch.DRAW_N)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    load0 = load()
    print("load before:", load0, flush=True)
    d = setup()
    psd, variants, w, k0 = d["psd"], d["variants"], d["w"], d["discard"]
    per_case = d["per_case"]
    bound = mv_bound_from_psd(psd, ch.HDD_DELAY).three_sigma
    plant = ch.notched_plant()
    inv = ch.hdd_inverse()
    base = ch.nominal_loop()

    t0 = time.perf_counter()
    radius = ch.case_radius(nfft=psd.size)
    t_radius = time.perf_counter() - t0
    oq, t_opt = timed(
        lambda: ch.optimised_design(psd, variants=variants, per_case_psd=per_case, g_radius=radius),
        args.repeats,
    )
    rd, t_grid = timed(lambda: ch.robust_design(psd, variants=variants), args.repeats)
    print(
        f"designs: optimised {t_opt:.1f} s (+ radius {t_radius:.1f} s), grid {t_grid:.1f} s",
        flush=True,
    )

    ev = ch.evaluate_optimised(oq, variants, w, k0, n_drawn=args.drives, all_cases=True)
    s_nom = sigma3(ch._simulate(oq.closed_loop(plant), w)[k0:, 0] * 100)
    # the grid design on every case (simulated) and on the same drawn drives (poles)
    C = ch.baseline_controller()
    grid_sims = [
        sigma3(ch._simulate(assemble_loop(P, C, rd.q, inv).closed_loop(), w)[k0:, 0] * 100)
        for P in variants
    ]
    grid_drawn = [
        float(np.max(np.abs(assemble_loop(P, C, rd.q, inv).poles()))) < 1.0
        for _k, P in ch.drawn_drives(args.drives, ch.DRAW_SEED)
    ]
    fine = 1 << 17
    psd_fine = ch._pes_psd_full(base, d["filt"], d["scale"], d["sig"], fine) * 1e4
    mv_fine = mv_bound_from_psd(psd_fine, ch.HDD_DELAY).three_sigma
    ach = 3 * math.sqrt(achievable_bound(base, inv, psd_fine))
    ach_coarse = 3 * math.sqrt(oq.achievable_variance)
    goal = ch.GOAL_WORST_PCT
    load1 = load()
    rows = [
        [
            "optimised Q (Youla basis, robust rows on the uncertainty discs, Q stable)",
            f"{oq.theta.size} coefs, {oq.n_rows} rows, 30 cases x disc",
            f"{t_opt:.1f} s (+ {t_radius:.1f} s radius)",
            "grid search (robust_design)",
            f"{t_grid:.1f} s",
            f"{t_grid / t_opt:.2f}",
            (
                f"worst 3σ {ev['worst_three_sigma_pct']:.2f} %TP simulated ({ev['worst_case']}; "
                f"goal < {goal}: {'meets' if ev['worst_three_sigma_pct'] < goal else 'misses'}), "
                f"nominal {s_nom:.2f}; stable on {100 * ev['drawn_stable_fraction']:.2f} % of "
                f"{ev['drawn_drives']} drawn drives (worst pole radius "
                f"{ev['drawn_worst_pole_radius']:.6f}); Q pole radius {oq.q_pole_radius:.5f}, "
                f"{oq.q_model.n_states} balanced states, max entry {oq.q_max_entry:.3g}"
            ),
        ],
        [
            "grid search (anchor)",
            f"{rd.n_candidates} candidates, {rd.n_checked} checked",
            f"{t_grid:.1f} s",
            "-",
            "-",
            "-",
            (
                f"worst 3σ {max(grid_sims):.2f} %TP simulated, nominal {grid_sims[0]:.2f}; "
                f"stable on {100 * float(np.mean(grid_drawn)):.2f} % of the same drives; {rd.label}"
            ),
        ],
        [
            "bounds (nominal plant)",
            "grid 2^15 / 2^17",
            "-",
            "-",
            "-",
            "-",
            (
                f"MV bound {bound:.3f} / {mv_fine:.3f} %TP; reachable with the ZPETC inverse "
                f"(qopt.achievable_bound) {ach_coarse:.3f} / {ach:.3f}; optimised nominal "
                f"{s_nom / ach:.3f} x, worst {ev['worst_three_sigma_pct'] / ach:.3f} x the "
                "reachable bound"
            ),
        ],
    ]
    notes = (
        f"nss-v1, synthetic audio vibration of the chen2013 study (baseline {d['baseline']:.2f} "
        "%TP 3σ), m = 3, 220 000-sample simulations. Uncertainty set of the certificate: every "
        f"mode ±{100 * ch.UNC_FREQ:g} % frequency, ±{100 * ch.UNC_ZETA:g} % damping around each "
        f"case (chen2013.case_radius, a sampled cover x {ch.UNC_INFLATE}); drawn drives "
        f"±{100 * ch.DRAW_FREQ:g} % frequency / ±{100 * ch.DRAW_ZETA:g} % damping around the 30 "
        f"cases (seed {ch.DRAW_SEED}), checked by the closed-loop poles. Objective: nominal "
        "predicted variance (the worst-case objective of optimise_q is slower; see the study). "
        f"Load before: `{load0}`; after: `{load1}`."
    )
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        for r in rows:
            print(" | ".join(str(c) for c in r))
    update_section(
        "qopt",
        "Optimised Q filters (convex, Youla basis) vs the structured grid search",
        rows,
        f"python benchmarks/qopt.py --repeats {args.repeats} --drives {args.drives}",
        notes,
    )


if __name__ == "__main__":
    main()
