"""Benchmark: ``servoshape.fit_frf`` on FRFs generated from known modal models.

Each case is a random drive (seeded): rigid body ``1/s^2`` plus ``n`` resonances
between 600 Hz and 0.9 of the band top, damping 0.005-0.04, residues of mixed
sign (0.2-1 of the rigid-body gain), an input delay of 0.5-2 samples, at
dt = 50 us (20 kHz), measured on 2000 log-spaced points from 20 Hz to 9.8 kHz
with 1 % complex noise (``H (1 + 0.01 n)``, ``n`` unit complex Gaussian).

Rows, each timed in the same run (median of repeats):

* ``fit_frf`` with the order given (VF + delay grid + LM), the accuracy targets
  checked (every mode within 1 % in frequency and 15 % in damping, magnitude
  error <= 0.5 dB RMS, delay within 0.1 sample, time <= 2 s for 8 modes);
* ``fit_frf(order="auto")``: the same and whether it picks the true order;
* ``fit_frf(refine=False)``: our VF stage alone (no Levenberg-Marquardt);
* the anchor: a plain relaxed VF (Gustavsen 2006) as usually run - unweighted,
  linearly spaced starting poles, 10 iterations, given the *true* delay and order.

``--quick`` runs fewer cases; ``--json`` prints the rows; the full run writes
its section of ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import update_section

from servoshape.frf import FRF, _residues, _vector_fit, fit_frf
from servoshape.lti import Mode, modal_sum

DT = 5e-5


def drive(n_modes: int, seed: int) -> tuple[FRF, dict[str, Any]]:
    """A random drive and its noisy 2000-point FRF."""
    rng = np.random.default_rng(seed)
    f = np.geomspace(20.0, 9800.0, 2000)
    while True:
        fr = np.sort(rng.uniform(600.0, 0.9 * f[-1], n_modes))
        if n_modes < 2 or np.min(np.diff(np.log(fr))) > 0.06:
            break
    zeta = rng.uniform(0.005, 0.04, n_modes)
    res = rng.uniform(0.2, 1.0, n_modes) * rng.choice([-1.0, 1.0], n_modes)
    delay = rng.uniform(0.5, 2.0) * DT
    gain = 3.7e9
    modes = [Mode(0.0, 0.0, 1.0)] + [Mode(*m) for m in zip(fr, zeta, res, strict=True)]
    G = modal_sum(gain, modes, delay=delay)
    h = G.freqresp(f)[:, 0, 0]
    noise = (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)) / np.sqrt(2)
    truth = {"freq": fr, "zeta": zeta, "residue": res * gain, "delay": delay}
    return FRF(f, h * (1 + 0.01 * noise), f"seed {seed}"), truth


def _score(freq: np.ndarray, zeta: np.ndarray, delay: float, truth: dict[str, Any]) -> dict:
    ok_n = freq.size == truth["freq"].size
    if ok_n:
        ef = float(np.max(np.abs(freq / truth["freq"] - 1)))
        ez = float(np.max(np.abs(zeta / truth["zeta"] - 1)))
    else:
        ef = ez = float("inf")
    return {
        "order_ok": ok_n,
        "freq_err": ef,
        "zeta_err": ez,
        "delay_err_samples": abs(delay - truth["delay"]) / DT,
    }


def _db_rms(model_h: np.ndarray, h: np.ndarray) -> float:
    return float(np.sqrt(np.mean((20 * np.log10(np.abs(model_h / h))) ** 2)))


def ours(frf: FRF, truth: dict[str, Any], **kw: Any) -> dict[str, Any]:
    # the VF-only comparison row may miss the poor-fit limit; the benchmark scores it anyway
    fit = fit_frf(frf, dt=DT, accept_poor_fit=True, **kw)
    v = fit.nominal
    fr = np.array([m.freq for m in v.modes if m.freq > 0])
    ze = np.array([m.zeta for m in v.modes if m.freq > 0])
    return {**_score(fr, ze, v.delay, truth), "db_rms": v.err_db_rms, "n": v.n_modes}


def plain_vf(frf: FRF, truth: dict[str, Any], *, weighted: bool = False) -> dict[str, Any]:
    """Relaxed VF, linear starting poles, true delay and order (the anchor).

    Unweighted as usually run, or with our weight ``1/|H|`` (``weighted``).
    """
    n = truth["freq"].size
    s = 2j * np.pi * frf.freq
    hd = frf.response * np.exp(s * truth["delay"])
    w = 2 * np.pi * np.linspace(frf.freq[0], frf.freq[-1], n)
    poles = -0.01 * w + 1j * w
    ones = 1 / np.abs(frf.response) if weighted else np.ones(s.size)
    with threadpool_limits(limits=1, user_api="blas"):  # as fit_frf does
        poles = _vector_fit(s, hd, ones, poles, rigid=True, iterations=10)
        m = _residues(s, hd, ones, poles, rigid=True).with_tau(truth["delay"])
    out = _score(m.w / (2 * np.pi), m.z, truth["delay"], truth)
    return {**out, "db_rms": _db_rms(m.response(s), frf.response), "n": int(m.w.size)}


def _timed(fn: Callable[[], dict[str, Any]], repeats: int) -> tuple[float, dict[str, Any]]:
    """Median wall time; the result carries the median CPU time as ``cpu_s``."""
    times, cpus, out = [], [], {}
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(times), {**out, "cpu_s": statistics.median(cpus)}


def _meets(r: dict[str, Any]) -> bool:
    return bool(
        r["order_ok"]
        and r["freq_err"] <= 0.01
        and r["zeta_err"] <= 0.15
        and r["db_rms"] <= 0.5
        and r["delay_err_samples"] <= 0.1
    )


def _fmt(r: dict[str, Any]) -> str:
    if not r["order_ok"]:
        return f"{r['n']} modes found (wrong order), {r['db_rms']:.3g} dB RMS"
    return (
        f"f {100 * r['freq_err']:.3g} %, zeta {100 * r['zeta_err']:.3g} %, "
        f"{r['db_rms']:.3g} dB RMS, delay {r['delay_err_samples']:.3g} smp"
        + (" — targets met" if _meets(r) else " — targets MISSED")
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    cases = [(3, 1), (5, 2), (8, 3)] if args.quick else [(3, 1), (5, 2), (8, 3), (8, 4), (8, 5)]
    repeats = 1 if args.quick else 3
    rows, data = [], []
    for n, seed in cases:
        frf, truth = drive(n, seed)
        t_anchor, r_anchor = _timed(lambda frf=frf, truth=truth: plain_vf(frf, truth), repeats)
        variants: list[tuple[str, dict[str, Any]]] = [
            ("fit_frf order given", {"order": n}),
            ("fit_frf order auto", {}),
            ("fit_frf VF only (refine=False)", {"order": n, "refine": False}),
        ]
        for what, kw in variants:
            t, r = _timed(lambda frf=frf, truth=truth, kw=kw: ours(frf, truth, **kw), repeats)
            rows.append(
                [
                    what,
                    f"{n} modes, seed {seed}, 2000 pts",
                    f"{t:.3g} s (CPU {r['cpu_s']:.3g} s)",
                    "plain VF (unweighted, true delay+order)",
                    f"{t_anchor:.3g} s",
                    f"{t_anchor / t:.2g}",
                    _fmt(r),
                ]
            )
            data.append({"what": what, "modes": n, "seed": seed, "time_s": t, **r})
        rows.append(
            [
                "anchor: plain VF",
                f"{n} modes, seed {seed}, 2000 pts",
                f"{t_anchor:.3g} s (CPU {r_anchor['cpu_s']:.3g} s)",
                "-",
                "-",
                "-",
                _fmt(r_anchor),
            ]
        )
        data.append({"what": "plain VF", "modes": n, "seed": seed, "time_s": t_anchor, **r_anchor})
        t_w, r_w = _timed(lambda frf=frf, truth=truth: plain_vf(frf, truth, weighted=True), repeats)
        rows.append(
            [
                "plain VF weighted 1/abs(H)",
                f"{n} modes, seed {seed}, 2000 pts",
                f"{t_w:.3g} s (CPU {r_w['cpu_s']:.3g} s)",
                "-",
                "-",
                "-",
                _fmt(r_w),
            ]
        )
        data.append({"what": "plain VF weighted", "modes": n, "seed": seed, "time_s": t_w, **r_w})
    if not args.quick:
        # robustness: 30 more random drives, order given and auto
        met, auto_ok, worst_cpu = 0, 0, 0.0
        for seed in range(100, 130):
            n = 3 + seed % 6
            frf, truth = drive(n, seed)
            for kw in ({"order": n}, {}):
                c0 = time.process_time()
                r = ours(frf, truth, **kw)
                worst_cpu = max(worst_cpu, time.process_time() - c0)
                met += _meets(r)
                auto_ok += not kw and r["order_ok"]
        rows.append(
            [
                "fit_frf on 30 more random drives (seeds 100-129, 3-8 modes)",
                "order given and auto, 60 fits",
                f"worst CPU {worst_cpu:.3g} s",
                "-",
                "-",
                "-",
                f"targets met in {met}/60 fits; auto found the true order in {auto_ok}/30",
            ]
        )
        data.append({"what": "sweep", "met": met, "of": 60, "auto_order_ok": auto_ok})
    if args.json:
        print(json.dumps(data))
    if not args.quick:
        notes = (
            "Targets (issue 11): every mode within 1 % in frequency and 15 % in damping, "
            "magnitude error <= 0.5 dB RMS, delay within 0.1 sample, 8 modes in <= 2 s. "
            "Errors are the worst mode of each case; 'delay' is |fitted - true| in samples. "
            "The anchor is a plain relaxed vector fit (unweighted, linearly spaced starting "
            "poles, 10 iterations) handed the true delay and order; it is not asked to find "
            "either. 'plain VF weighted' is the same with our weight 1/|H|. Times are wall "
            "clock (median of 3) with the CPU time of the process beside "
            "them: on the shared 2-core machine the wall time depends on the load of the moment "
            "(the load average is printed below)."
            f" Load average at the end of the run: {os.getloadavg()[0]:.1f}."
        )
        update_section(
            "fit", "FRF fit (benchmarks/fit.py)", rows, "python benchmarks/fit.py", notes
        )
    for r in rows:
        print(" | ".join(str(c) for c in r))


if __name__ == "__main__":
    main()
