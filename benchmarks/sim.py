"""Benchmark: servoshape.sim against python-control ``forced_response`` on the same systems.

Rows: the 30 nss-v1 closed loops (25 states, 3 inputs -> PES) over 2^17 samples,
and a 25-state random stable SISO system over 2^17 samples.  Each is timed for
our engine and for the anchor in the same run; outputs must agree to 1e-9
relative.  Every timed repeat of ours starts with an empty decomposition
cache, so preparation is counted once per distinct system; a separate row
times a warm-cache re-run (preparation skipped).  ``--quick`` uses 6
closed-loop cases; ``--json`` prints one JSON object ``{"speedup",
"max_rel_err", ...}``; the full run writes its rows to ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import control
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from servoshape.loops.track_following import closed_loop_cases
from servoshape.lti import DiscreteModel
from servoshape.plants import get_plant
from servoshape.sim import _clear_cache, simulate


def _times(fn: Callable[[], Any], repeats: int) -> tuple[list[float], Any]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return times, out


def _median_time(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    times, out = _times(fn, repeats)
    return statistics.median(times), out


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def run(quick: bool) -> dict[str, Any]:
    n = 2**17
    rng = np.random.default_rng(0)
    plant = get_plant("nss-v1")
    models = [L.select(outputs=[0]) for L in closed_loop_cases(plant)]
    if quick:
        models = models[:6]
    U = rng.standard_normal((n, 3)) * np.array([0.05, 1.4e-4, 1.4e-4])
    T = np.arange(n) * plant.dt
    ctl = [m.to_control() for m in models]

    def ours_cold() -> list[np.ndarray]:
        _clear_cache()  # preparation counted once per distinct system
        return [simulate(m, U)[:, 0] for m in models]

    def ours_warm() -> list[np.ndarray]:
        return [simulate(m, U)[:, 0] for m in models]

    # ours is timed before and after the (long) anchor run: the median then
    # samples the same period of machine load as the anchor
    reps = 2 if quick else 3
    before, ours = _times(ours_cold, reps)
    warm_before, warm = _times(ours_warm, reps)
    anchor_t, ref = _median_time(
        lambda: [np.asarray(control.forced_response(s, T, U.T).outputs) for s in ctl], 1
    )
    after, _ = _times(ours_cold, reps)
    warm_after, _ = _times(ours_warm, reps)
    ours_t = statistics.median(before + after)
    warm_t = statistics.median(warm_before + warm_after)
    err_cl = max(_rel(a, b) for a, b in zip([*ours, *warm], [*ref, *ref], strict=True))

    A = rng.standard_normal((25, 25))
    A *= 0.98 / np.max(np.abs(np.linalg.eigvals(A)))
    G = DiscreteModel(A, rng.standard_normal((25, 1)), rng.standard_normal((1, 25)), [[0.0]], 1.0)
    u = rng.standard_normal(n)
    gs = G.to_control()

    def r_cold() -> np.ndarray:
        _clear_cache()
        return simulate(G, u)[:, 0]

    r_before, r_ours = _times(r_cold, 4)
    r_anchor_t, r_ref = _median_time(
        lambda: np.asarray(control.forced_response(gs, np.arange(n), u).outputs), 1 if quick else 3
    )
    r_after, _ = _times(r_cold, 4)
    r_t = statistics.median(r_before + r_after)
    err_r = _rel(r_ours, r_ref)
    return {
        "speedup": anchor_t / ours_t,
        "max_rel_err": max(err_cl, err_r),
        "closed_loop": {
            "cases": len(models),
            "samples": n,
            "ours_s": ours_t,
            "anchor_s": anchor_t,
            "speedup": anchor_t / ours_t,
            "max_rel_err": err_cl,
            "ours_warm_s": warm_t,
            "speedup_warm": anchor_t / warm_t,
        },
        "random25": {
            "samples": n,
            "ours_s": r_t,
            "anchor_s": r_anchor_t,
            "speedup": r_anchor_t / r_t,
            "max_rel_err": err_r,
        },
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="6 closed-loop cases, fewer repeats")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    res = run(args.quick)
    cl, rr = res["closed_loop"], res["random25"]
    if args.json:
        print(json.dumps(res))
    else:
        print(
            f"closed loop x{cl['cases']}: ours {cl['ours_s']:.3f} s, forced_response "
            f"{cl['anchor_s']:.3f} s, x{cl['speedup']:.1f}, rel err {cl['max_rel_err']:.1e}"
        )
        print(
            f"closed loop x{cl['cases']}, warm cache: ours {cl['ours_warm_s']:.3f} s, "
            f"x{cl['speedup_warm']:.1f}"
        )
        print(
            f"random 25-state: ours {rr['ours_s'] * 1e3:.1f} ms, forced_response "
            f"{rr['anchor_s']:.3f} s, x{rr['speedup']:.1f}, rel err {rr['max_rel_err']:.1e}"
        )
    if not args.quick:
        from _results import update_section

        rows = [
            (
                f"nss-v1 closed loops (25 states, 3 inputs) x{cl['cases']}",
                f"{cl['samples']} samples",
                f"{cl['ours_s']:.3f} s",
                "control.forced_response",
                f"{cl['anchor_s']:.2f} s",
                f"{cl['speedup']:.0f}x",
                f"max rel err {cl['max_rel_err']:.1e}",
            ),
            (
                f"same, warm decomposition cache (preparation skipped) x{cl['cases']}",
                f"{cl['samples']} samples",
                f"{cl['ours_warm_s']:.3f} s",
                "control.forced_response",
                f"{cl['anchor_s']:.2f} s",
                f"{cl['speedup_warm']:.0f}x",
                f"max rel err {cl['max_rel_err']:.1e}",
            ),
            (
                "random stable 25-state SISO",
                f"{rr['samples']} samples",
                f"{rr['ours_s'] * 1e3:.1f} ms",
                "control.forced_response",
                f"{rr['anchor_s']:.2f} s",
                f"{rr['speedup']:.0f}x",
                f"max rel err {rr['max_rel_err']:.1e}",
            ),
        ]
        update_section(
            "sim",
            "Simulation engine (servoshape.sim.simulate)",
            rows,
            "python benchmarks/sim.py",
            notes="Real modal form (one eigendecomposition when poles are simple; Schur + "
            "Sylvester only for repeated-pole clusters), blocks grouped into sections of order "
            "<= 8 run by np.convolve + scipy.signal.lfilter, checked against Markov parameters. "
            "Rows 1 and 3: the decomposition cache is cleared before every timed repeat, so "
            "preparation is counted once per distinct system per repeat. Row 2: the same 30 "
            "models re-run with the cache warm (preparation skipped).",
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
