"""Benchmark: the convex-optimised Q (``servoshape.qopt``) against the structured grid search.

On ``nss-v1`` with the chen2013 study's synthetic audio vibration (the full
run's disturbance: 220 000 samples, baseline PES scaled to 33.54 %TP), in
the same run:

* ``optimised_design`` (Youla basis: ``OPT_N_FIR`` FIR taps + 8 pole pairs at
  the audio bands, certificate ``Re(1 + R Delta_g) >= 0.1`` on all 30 cases,
  up to ``OPT_ROTATIONS`` half-plane rotations), and the same without
  rotations (the exact convex optimum of the basis under the fixed half-plane
  certificate; the rotations leave that certificate for a pointwise one);
* the anchor: ``robust_design`` (the grid search over 9072 structured Q).

Each design is then simulated in the time domain with the study's
disturbance (3 sigma of the PES, nominal plant) and checked on all 30 cases
by its closed-loop poles; the minimum-variance bound (m = 3) and the goal
1.15 x bound are printed beside them.  ``--repeats`` sets the timing repeats
(median); ``--json`` prints the rows; the run writes its section of
``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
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
from servoshape.studies import chen2013 as ch


def setup() -> dict[str, Any]:
    """The study's full-run disturbance and exact baseline PES spectrum (%TP^2)."""
    p = ch._plant()
    fs = 1.0 / p.dt
    rng = np.random.default_rng(ch._SEED)
    n = p.extras.get("sectors", 220) * 1000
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
    return {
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    d = setup()
    psd, variants, w, k0 = d["psd"], d["variants"], d["w"], d["discard"]
    bound = mv_bound_from_psd(psd, ch.HDD_DELAY).three_sigma
    goal = 1.15 * bound
    plant = ch.notched_plant()

    oq, t_opt = timed(lambda: ch.optimised_design(psd, variants=variants), args.repeats)
    oq0, t_opt0 = timed(
        lambda: ch.optimised_design(psd, variants=variants, rotations=0), args.repeats
    )
    rd, t_grid = timed(lambda: ch.robust_design(psd, variants=variants), args.repeats)

    def sim_opt(q: Any) -> tuple[float, float]:
        s = sigma3(ch._simulate(q.closed_loop(plant), w)[k0:, 0] * 100)
        r = max(float(np.max(np.abs(q.closed_loop(P).poles()))) for P in (plant, *variants))
        return s, r

    s_opt, r_opt = sim_opt(oq)
    s_opt0, r_opt0 = sim_opt(oq0)
    inv = ch.hdd_inverse()
    gl = assemble_loop(plant, ch.baseline_controller(), rd.q, inv)
    s_grid = sigma3(ch._simulate(gl.closed_loop(), w)[k0:, 0] * 100)
    r_grid = max(
        float(np.max(np.abs(assemble_loop(P, gl.controller, rd.q, inv).poles())))
        for P in (plant, *variants)
    )

    def check(s: float, r: float) -> str:
        ok = "meets" if s <= goal and r < 1.0 else "misses"
        return (
            f"3σ {s:.2f} %TP simulated (= {s / bound:.3f} x MV bound {bound:.2f}; goal "
            f"<= {goal:.2f}: {ok}), worst pole radius {r:.6f} over nominal + 30 cases"
        )

    rows = [
        [
            f"optimised Q (Youla basis, {oq.n_rotations} rotations)",
            f"{oq.theta.size} coefs, {oq.n_rows} rows, 30 cases",
            f"{t_opt:.2f} s",
            "grid search (robust_design)",
            f"{t_grid:.2f} s",
            f"{t_grid / t_opt:.2f}",
            check(s_opt, r_opt) + f"; predicted {oq.predicted_three_sigma:.2f}",
        ],
        [
            "optimised Q, fixed half-planes (convex optimum under Re(1 + R Δg) >= δ)",
            f"{oq0.theta.size} coefs, {oq0.n_rows} rows, 30 cases",
            f"{t_opt0:.2f} s",
            "grid search (robust_design)",
            f"{t_grid:.2f} s",
            f"{t_grid / t_opt0:.2f}",
            check(s_opt0, r_opt0) + f"; predicted {oq0.predicted_three_sigma:.2f}",
        ],
        [
            "grid search (anchor)",
            f"{rd.n_candidates} candidates, {rd.n_checked} checked",
            f"{t_grid:.2f} s",
            "-",
            "-",
            "-",
            check(s_grid, r_grid) + f"; {rd.label}",
        ],
    ]
    notes = (
        f"nss-v1, synthetic audio vibration of the chen2013 study (baseline {d['baseline']:.2f} "
        f"%TP 3σ), m = 3. The basis optimum without any robustness rows (nominal plant only) is "
        f"{oq.unconstrained_three_sigma:.2f} %TP predicted: the distance from it to the rows "
        "above is the price of the certificate on the 30 cases. Each rotation turns the "
        "half-plane at every grid point to the phase of the previous design's 1 + R Δg_i "
        "(the ratio of the two Nyquist curves stays in Re > 0, so neither winds); the "
        "rotated design is kept only if its 31 closed loops verify by their poles."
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
        f"python benchmarks/qopt.py --repeats {args.repeats}",
        notes,
    )


if __name__ == "__main__":
    main()
