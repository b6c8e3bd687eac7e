"""Benchmark: the atsumi2022 evaluation (9 cases) against the benchmark's Python port.

Ours: :func:`servoshape.loops.atsumi.evaluate_atsumi` -- all nine cases,
1.1 s at ``Ts/20`` each (1.1e6 fine steps), exact lifted loop run in modal
coordinates.  Anchor: the public port's ``Function_simulation``
(liuzd1997/PyHDDBenchmark 8c508f5, MIT), a per-fine-step Python loop, one case
per process.  The port takes minutes per case, so it is not re-run here: pass
the JSON of a run made on this machine with ``--port-json`` (default
``benchmarks/atsumi_port_case1.json``, the run recorded here; keys ``seconds``,
``sigma3_pct``, ``max_ycp_nm``, ``case``: a script that times one call of
``Function_simulation`` in the port's own environment), otherwise the
figures measured for shared/reference/hdd-models.md sec. 2.6 are used.  The
port's time for nine cases is nine times its one-case time (it runs each case
alone; its 9 processes share the 2 cores).

``--q`` also runs the Q-filter study (:mod:`servoshape.studies.atsumi2022`) and
records its worst-case 3 sigma before/after.  BLAS runs single-threaded (the
machine's 2 cores are shared).  ``--json`` prints the figures.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import update_section

from servoshape.loops.atsumi import evaluate_atsumi

# The port's figures (3 std(y_c)/Tp*100 per case, 8c508f5, shared/reference/hdd-models.md 2.6).
PORT_SIGMA3 = (13.5110, 13.1727, 14.0803, 13.1725, 12.8029, 13.6637, 13.8824, 13.5830, 14.5424)
PORT_REFERENCE = {"case": 1, "seconds": 414.0, "sigma3_pct": 13.5110, "max_ycp_nm": float("nan")}


def run(repeats: int, port_json: str | None, with_q: bool) -> dict[str, Any]:
    times, res = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = evaluate_atsumi()
        times.append(time.perf_counter() - t0)
    assert res is not None
    ours = statistics.median(times)
    port = dict(PORT_REFERENCE)
    measured = False
    if port_json:
        port.update(json.loads(Path(port_json).read_text()))
        measured = True
    c = int(port["case"])
    port9 = 9.0 * float(port["seconds"])
    dev = np.abs(res.three_sigma - np.array(PORT_SIGMA3))
    out: dict[str, Any] = {
        "ours_s": ours,
        "times_s": times,
        "port_one_case_s": float(port["seconds"]),
        "port_measured_here": measured,
        "port_nine_cases_s": port9,
        "speedup": port9 / ours,
        "sigma3_pct": res.three_sigma.tolist(),
        "pzt_stroke_nm": (res.pzt_stroke * 1e9).tolist(),
        "worst_pct": res.worst_three_sigma,
        "max_dev_vs_port_pct": float(dev.max()),
        "port_case": c,
        "port_case_sigma3_pct": float(port["sigma3_pct"]),
        "port_case_ycp_nm": float(port["max_ycp_nm"]),
    }
    if with_q:
        from servoshape.studies.atsumi2022 import run as study

        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            s = study(Path(tmp))
            out["q_study_s"] = time.perf_counter() - t0
        keys = ("baseline", "q_filter", "reduction_pct", "design", "optimised_q")
        out["q"] = {k: s[k] for k in keys}
        out["q"]["design_grid_s"] = s["timing_s"]["design_grid"]
    return out


def rows_of(r: dict[str, Any]) -> list[list[str]]:
    c = r["port_case"]
    src = "measured here" if r["port_measured_here"] else "reference sec. 2.6"
    rows = [
        [
            "atsumi2022 evaluation, 9 cases (3σ y_c, max abs y_cp)",
            "9 x 1.1 s at Ts/20 (1.1e6 steps)",
            f"{r['ours_s']:.2f} s",
            f"port Function_simulation, 9 x one case ({src})",
            f"{r['port_nine_cases_s']:.0f} s",
            f"{r['speedup']:.0f}x",
            f"worst {r['worst_pct']:.4f} %TP (case 9); max abs Δ vs port's 9 figures "
            f"{r['max_dev_vs_port_pct']:.4f} %TP",
        ],
        [
            f"case {c} against the port run",
            "1.1 s",
            f"3σ {r['sigma3_pct'][c - 1]:.4f} %TP, max abs y_cp {r['pzt_stroke_nm'][c - 1]:.3f} nm",
            "port, same case",
            f"3σ {r['port_case_sigma3_pct']:.4f} %TP, max abs y_cp {r['port_case_ycp_nm']:.3f} nm",
            "—",
            f"Δ {abs(r['sigma3_pct'][c - 1] - r['port_case_sigma3_pct']):.4f} %TP "
            "(the port's PZT DC normalisation)",
        ],
    ]
    if "q" in r:
        q = r["q"]
        d = q["design"]
        rows.append(
            [
                "Q add-on on the PZT path, bands 5850 + 6660 Hz",
                f"alpha {d['alpha']}, k {d['k']}, m {d['m']}; {d['candidates']} candidates",
                f"worst {q['q_filter']['sigma3_pct']:.4f} %TP (case {q['q_filter']['case']}), "
                f"PZT {q['q_filter']['pzt_stroke_nm']:.2f} nm",
                "example controllers",
                f"worst {q['baseline']['sigma3_pct']:.4f} %TP",
                "—",
                f"{q['reduction_pct']:.1f} % lower; all 9 stable: {q['q_filter']['all_stable']}; "
                f"PZT < 50 nm: {q['q_filter']['pzt_within_limit']}; "
                f"design grid {q['design_grid_s']:.0f} s",
            ]
        )
        o = q["optimised_q"]
        rows.append(
            [
                "optimised Q (servoshape.optimise_q) on the PZT path, same bands",
                f"{o['n_fir']} FIR taps + {o['pole_pairs']} pole pairs, δ {o['delta']:g}, "
                f"rotations {o['n_rotations']}; certificate on all 9 cases",
                f"worst {o['sigma3_pct']:.4f} %TP (case {o['case']}), "
                f"PZT {o['pzt_stroke_nm']:.2f} nm; design {o['design_seconds']:.1f} s",
                "Q add-on of the grid (row above)",
                f"worst {q['q_filter']['sigma3_pct']:.4f} %TP; design {q['design_grid_s']:.0f} s",
                f"{q['design_grid_s'] / o['design_seconds']:.1f}x faster",
                f"{o['reduction_pct']:.1f} % below the example controllers; all 9 stable: "
                f"{o['all_stable']}; PZT < 50 nm: {o['pzt_within_limit']}; predicted case 2 "
                f"{o['predicted_case2_sigma3_pct']:.2f} %TP (sampled PES)",
            ]
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--port-json",
        default=str(Path(__file__).with_name("atsumi_port_case1.json")),
        help="JSON of a port run on this machine (default: the recorded run)",
    )
    ap.add_argument("--q", action="store_true", help="also run the Q-filter study")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--no-write", action="store_true", help="do not touch RESULTS.md")
    a = ap.parse_args()
    r = run(a.repeats, a.port_json, a.q)
    if a.json:
        print(json.dumps(r, default=float))
    if not a.no_write:
        notes = (
            "Ours: exact lifted dual-stage loop at Ts, run per pole by lfilter, outputs at every "
            "Ts/20 step; BLAS single-threaded.  The machine is shared: the port's one case "
            "(benchmarks/atsumi_port_case1.json) ran while the load was ~10 on 2 cores, so its "
            "time is inflated; on a quieter machine it took 337-414 s per case "
            "(shared/reference/hdd-models.md 2.6), i.e. >= 3000 s for 9 cases, still >1000x "
            "ours.  The port (liuzd1997/PyHDDBenchmark 8c508f5, MIT) steps every matrix "
            "product in Python; its 9 cases are 9 runs of one case.  Its figures differ from "
            "ours by <= 0.0013 %TP only through its PZT DC normalisation (with its gains ours "
            "match its 4 printed decimals; tests/test_plant_atsumi.py).  Q row: "
            "servoshape.studies.atsumi2022 (grid over alpha and k, every candidate checked on "
            "all 9 cases, ranked on noise seed 1, reported on the benchmark's streams).  "
            "Optimised-Q row: servoshape.studies.atsumi2022.optimised_design "
            "(servoshape.optimise_q on the PZT path with the VCM loop closed, designed on the "
            "case-2 PES spectrum of noise seed 1, reported on the benchmark's streams)."
        )
        update_section(
            "atsumi",
            "atsumi2022: the benchmark's evaluation against its Python port",
            rows_of(r),
            "python benchmarks/atsumi.py --q",
            notes,
        )
    print(
        f"ours {r['ours_s']:.2f} s for 9 cases; port {r['port_nine_cases_s']:.0f} s "
        f"({r['speedup']:.0f}x); worst {r['worst_pct']:.4f} %TP"
    )


if __name__ == "__main__":
    main()
