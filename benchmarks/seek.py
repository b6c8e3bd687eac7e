"""Benchmark of the closed-loop seek (Boettcher et al. 2012) against the same problem in cvxpy.

Case: the minimum-time + minimum-energy 10-track seek, M = 60, N = 200,
eps = 0.1 track, |u| <= 3000 DAC units: bisection over k* with LPs, then the
QP -- ours (persistent HiGHS LP + DAQP) and the same rows posed in cvxpy with
its default solvers (as the paper did with CVX), in the same run.  Then the
seek table for every length 1..1000 tracks (``seek_table``: the reach LPs with
the length as a variable, one warm-started scan over k*, every k* certified
minimal by a checked dual bound; one horizon M >= ceil(1.3 k*_max) + 20 grown
from 100; no QP) against the issue's 20 s target.  ``--sample-step S`` adds
per-length ``seek()`` bisections (Table I, persistent HiGHS LP) on every S-th
length at the table's (N, M) as a second anchor (minutes per length there).

Loop: the ``boettcher2012`` plant when it exists, else a stand-in built here:
21.6 kHz, VCM double integrator with the NSS v2 seek-mode modes (mode 1 ->
rigid body), one sample of computation delay, a PID (crossover 500 Hz), the
DAC gain chosen so that the 10-track minimum time is 10 samples.

Then (full run only) the zhou2005 open-loop LP bound through ``seek`` (2e4
tracks, |u| <= 1 A, |v| <= 100 tracks/sample, default horizons).

BLAS runs single-threaded (``OPENBLAS_NUM_THREADS=1`` unless set) for both
sides: on the loaded 2-core machine the BLAS thread pool doubled the CPU time
of these small dense products.

Usage: ``python benchmarks/seek.py [--quick] [--json]``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy is imported

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from servoshape.lti import DiscreteModel, Mode, c2d, modal_sum
from servoshape.plants._tables import NSS_V2_MODES
from servoshape.seek import ClosedLoop, seek, seek_table

FS = 21600.0
DT = 1.0 / FS
GAIN = 7.6e4  # track/(DAC s^2): 10-track minimum time = 10 samples at eps = 0.1


def standin_loop(gain: float = GAIN) -> ClosedLoop:
    """The stand-in closed loop described in the module docstring."""
    modes = [Mode(0.0, 0.0, 1.0)] + [Mode(f, z, k) for f, z, k in NSS_V2_MODES[1:]]
    G = c2d(modal_sum(gain, modes, delay=DT, inputs=("u",), outputs=("y",)), DT)
    wc = 2 * math.pi * 500.0
    wz, wi = wc, 0.02 * wc
    kc = wc**2 / (math.sqrt(2.0) * gain)
    kp, kd, ki = kc, kc / (wz * DT), kc * wi * DT
    C = DiscreteModel([[1.0, 0.0], [0.0, 0.0]], [[1.0], [1.0]], [[ki, -kd]], [[kp + ki + kd]], DT)
    return ClosedLoop.from_plant(G, C, references="r1", label="stand-in 21.6 kHz VCM + PID")


def get_loop() -> tuple[ClosedLoop, float, str]:
    try:
        from servoshape.plants import get_plant, list_plants

        if "boettcher2012" in list_plants():
            p = get_plant("boettcher2012")
            G = p.discrete(0, dt=p.dt)
            loop = ClosedLoop.from_plant(G, p.controller, references="r1")
            return loop, float(p.limits.get("u_max", 3000.0)), "boettcher2012"
    except Exception:
        pass
    return standin_loop(), 3000.0, "stand-in (no boettcher2012 plant yet)"


def run_pair(loop: ClosedLoop, u_max: float, reps: int) -> dict[str, Any]:
    opts = {"u_max": u_max, "control_horizon": 60, "horizon": 200}
    ours, theirs = [], []
    r_o = r_c = None
    for _ in range(reps):
        t = time.perf_counter()
        r_o = seek(loop, 10.0, 0.1, **opts)  # type: ignore[arg-type]
        ours.append((time.perf_counter() - t) * 1e3)
        t = time.perf_counter()
        r_c = seek(loop, 10.0, 0.1, solver="cvxpy", **opts)  # type: ignore[arg-type]
        theirs.append((time.perf_counter() - t) * 1e3)
    assert r_o is not None
    assert r_c is not None
    mo, mc = statistics.median(ours), statistics.median(theirs)
    return {
        "speedup": mc / mo,
        "median_ms": mo,
        "cvxpy_median_ms": mc,
        "same_kstar": r_o.k_star == r_c.k_star,
        "k_star": r_o.k_star,
        "k_star_cvxpy": r_c.k_star,
        "k_star_minimal": r_o.k_star_minimal,
        "energy": r_o.energy,
        "energy_cvxpy": r_c.energy,
        "energy_rel_diff": abs(r_o.energy - r_c.energy) / abs(r_c.energy),
        "settle_samples": r_o.settle_samples,
        "lps": len(r_o.trace),
        "solver": r_o.solver,
    }


def zhou_bound() -> dict[str, Any]:
    """The zhou2005 minimum-time LP bound posed through :func:`seek` (default horizons)."""
    from servoshape.plants import get_plant

    p = get_plant("zhou2005")
    G = p.discrete(0)
    c = np.zeros(G.n_states)
    c[-1] = G.dt  # rigid-body velocity (tracks/s) -> tracks/sample
    loop = ClosedLoop.from_plant(G)
    t = time.perf_counter()
    r = seek(loop, 2e4, 0.1, u_max=1.0, output_bounds={"velocity": (c, -100.0, 100.0)})
    return {
        "seconds": time.perf_counter() - t,
        "k_star": r.k_star,
        "minimal": r.k_star_minimal,
        "M": r.control_horizon,
        "N": r.horizon,
        "settle_samples": r.settle_samples,
        "solver": r.solver,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    ap.add_argument(
        "--sample-step", type=int, default=0, help="also seek() every n-th length (minutes each)"
    )
    ap.add_argument(
        "--sparse-growth", action="store_true", help="only the sparse-vs-dense cost table"
    )
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds per run (growth)")
    ap.add_argument("--growth-json", default=None, help="render saved growth rows (JSON lines)")
    ap.add_argument("--log-lengths", type=int, default=41, help="log-spaced lengths 1e3..1e5")
    ap.add_argument(
        "--single-seek",
        type=float,
        default=None,
        help="only one sparse seek of this length (its own RESULTS.md section; e.g. 1e6)",
    )
    a = ap.parse_args(argv)
    if a.single_seek is not None:
        return single_main(a.single_seek, a.timeout)
    if a.sparse_growth:
        return sparse_main(a.timeout, a.growth_json, a.log_lengths)
    loop, u_max, which = get_loop()
    seek(loop, 10.0, 0.1, u_max=u_max, control_horizon=60, horizon=200)  # warm-up
    res = run_pair(loop, u_max, 3 if a.quick else 7)
    res["loop"] = which
    if a.quick:
        out = {k: res[k] for k in ("speedup", "median_ms", "cvxpy_median_ms", "same_kstar")}
        print(json.dumps(out) if a.json else out)
        return 0
    # the seek table 1..1000 tracks, and per-length seek() on a sample at its (N, M)
    t = time.perf_counter()
    lengths = np.arange(1, 1001, dtype=float)
    tab = seek_table(loop, lengths, 0.1, u_max=u_max, energy=False)
    secs = time.perf_counter() - t
    sample = lengths[:: a.sample_step] if a.sample_step > 0 else lengths[:0]
    t = time.perf_counter()
    agree = 0
    for v in sample:
        one = seek(
            loop,
            float(v),
            0.1,
            u_max=u_max,
            horizon=tab.horizon,
            control_horizon=tab.control_horizon,
            objective="feasible",
            solver="highs",
        )
        agree += int(one.k_star == tab.k_star[int(v) - 1] and one.k_star_minimal is True)
    per_seek = (time.perf_counter() - t) / max(sample.size, 1)
    res["table"] = {
        "lengths": int(lengths.size),
        "seconds": secs,
        "feasible": tab.feasible_count,
        "certified": int(np.sum(tab.minimal)),
        "kstar_1_10_100_1000": [int(tab.k_star[i]) for i in (0, 9, 99, 999)],
        "lps": tab.lp_count,
        "certificates": tab.proofs,
        "builds": tab.rebuilds,
        "M": tab.control_horizon,
        "N": tab.horizon,
        "seek_sample": int(sample.size),
        "seek_agree": agree,
        "seek_seconds_each": per_seek,
    }
    zhou = zhou_bound()
    res["zhou2005"] = zhou
    from _results import update_section

    rows = [
        [
            "10-track min-time + min-energy seek (LP bisection + QP)",
            "M=60, N=200",
            f"{res['median_ms']:.1f} ms",
            "same problem in cvxpy (default solvers)",
            f"{res['cvxpy_median_ms']:.0f} ms",
            f"{res['speedup']:.1f}x",
            f"k*={res['k_star']} (cvxpy {res['k_star_cvxpy']}), energy rel diff "
            f"{res['energy_rel_diff']:.1e}",
        ],
        [
            "seek table 1..1000 tracks (1000 lengths), every k* certified, no QP",
            f"M={res['table']['M']}, N={res['table']['N']} ({res['table']['builds']} builds)",
            f"{res['table']['seconds']:.1f} s",
            "target",
            "20 s",
            f"{20.0 / res['table']['seconds']:.2f}x",
            f"{res['table']['feasible']}/1000 feasible, {res['table']['certified']} certified "
            f"minimal, k*(1/10/100/1000)={res['table']['kstar_1_10_100_1000']}, "
            f"{res['table']['lps']} LPs",
        ],
        *(
            [
                [
                    "the same table (as above)",
                    "same",
                    f"{res['table']['seconds']:.1f} s",
                    f"seek() per length at the table's (N, M), every {a.sample_step}th, x1000",
                    f"{res['table']['seek_seconds_each'] * 1000:.0f} s",
                    f"{res['table']['seek_seconds_each'] * 1000 / res['table']['seconds']:.1f}x",
                    f"k* and certificate agree on {res['table']['seek_agree']}/"
                    f"{res['table']['seek_sample']} sampled lengths",
                ]
            ]
            if a.sample_step > 0
            else []
        ),
        [
            "zhou2005 open-loop LP bound through seek (2e4 tracks, abs(v) <= 100)",
            f"M={zhou['M']}, N={zhou['N']}",
            f"{zhou['seconds']:.2f} s",
            "before this change",
            "296 s",
            f"{296.0 / zhou['seconds']:.0f}x",
            f"k*={zhou['k_star']} (minimal {zhou['minimal']}), simulated settle "
            f"{zhou['settle_samples']}, {zhou['solver']}",
        ],
    ]
    update_section(
        "seek",
        "Closed-loop seek (Boettcher 2012)",
        rows,
        "python benchmarks/seek.py",
        notes=f"Loop: {which}.  Machine shared with other jobs (load average "
        f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores at the end): times are noisy, "
        "the ratios are of one run.  Table k* is minimal over every horizon: the first scan "
        "(M grown from 100 until it covers 1.3 k*_max + 20), then the rows above their "
        "horizon-free bound tested at k = bound with M doubled (one fixed-k sparse reach LP "
        "per distinct k).  Certified: k*-1 excluded by a numpy-checked dual bound of the "
        "reach LP, or k* = the bound.  The 10-track seek and zhou2005 also compute that "
        "bound (zhou2005: M grown to meet it).",
    )
    print(json.dumps(res, default=float) if a.json else res)
    return 0


# -------------------------------------------------------------- sparse cost growth

# (length, N, M): the horizons the table policy (M >= ceil(1.3 k*) + 20, N from the
# slowest pole) reaches for these lengths on boettcher2012 (sparse_seek grown from 100)
_GROWTH = (
    (100.0, 500, 200),
    (1000.0, 907, 358),
    (1e4, 1522, 761),
    (1e5, 3426, 1713),
)
_CHILD = """
import json, resource, sys, time
import numpy as np
from threadpoolctl import threadpool_limits
from servoshape.errors import ServoshapeError
from servoshape.seek import plant_seek_setup, seek, seek_table
from servoshape.seek.sparse import sparse_seek
kind, T, N, M = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
loop = plant_seek_setup("boettcher2012").loops[0]
t = time.perf_counter()
out = {}
try:
    with threadpool_limits(limits=1, user_api="blas"):
        if kind == "sparse":
            r = sparse_seek(loop, T, 0.1, u_max=3000.0, horizon=N or None,
                            control_horizon=M or None)
            out = {"k": r.k_star, "minimal": r.minimal, "N": r.horizon, "M": r.control_horizon,
                   "lps": r.lp_count}
        elif kind == "dense":
            r = seek(loop, T, 0.1, u_max=3000.0, horizon=N or None, control_horizon=M or None,
                     objective="feasible", solver="highs")
            out = {"k": r.k_star, "minimal": r.k_star_minimal, "N": r.horizon,
                   "M": r.control_horizon}
        else:  # table: 1..999 plus log-spaced 1e3..T (kind = table-auto / table-dense)
            n_log = int(sys.argv[5])
            L = np.unique(np.concatenate([np.arange(1, 1000), np.round(
                np.logspace(3, np.log10(T), n_log))]))
            tab = seek_table(loop, L, 0.1, u_max=3000.0, energy=False,
                             formulation=kind.split("-")[1])
            f = np.array(tab.formulations)
            out = {"lengths": int(L.size), "feasible": tab.feasible_count,
                   "certified": int(tab.minimal.sum()), "dense": int((f == "dense").sum()),
                   "sparse": int((f == "sparse").sum()), "lps": tab.lp_count,
                   "builds": tab.rebuilds, "M_max": int(tab.control_horizons.max()),
                   "k_1000": int(tab.k_star[list(L).index(1000.0)]),
                   "k_max": int(tab.k_star[-1]), "M": int(tab.control_horizons[0])}
except ServoshapeError as e:
    out = {"refused": str(e)[:160]}
out["s"] = time.perf_counter() - t
out["maxrss_MiB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(out))
"""


def _child(args: list[str], timeout: float) -> dict[str, Any]:
    """One measurement in a fresh subprocess (its own peak RSS); stopped after ``timeout``."""
    import subprocess

    try:
        p = subprocess.run(
            [sys.executable, "-c", _CHILD, *args],
            capture_output=True, text=True, timeout=timeout, env=dict(os.environ), check=False,
        )  # fmt: skip
        lines = p.stdout.strip().splitlines()
        out: dict[str, Any] = json.loads(lines[-1]) if lines else {"error": p.stderr[-300:]}
    except subprocess.TimeoutExpired:
        out = {"timeout": timeout}
    print(json.dumps({"args": args, **out}), flush=True)
    return out


def sparse_growth(timeout: float, cases: Any = _GROWTH) -> list[dict[str, Any]]:
    """Time and peak RSS of one seek (no QP) per (T, N, M), sparse vs dense, fresh processes."""
    rows = []
    for T, N, M in cases:
        row: dict[str, Any] = {"T": T, "N": N, "M": M}
        for kind in ("sparse", "dense"):
            row[kind] = _child([kind, str(T), str(N), str(M)], timeout)
        rows.append(row)
    return rows


def _cell(d: dict[str, Any], key: str = "k") -> str:
    if "timeout" in d:
        return f"> {d['timeout']:.0f} s (stopped)"
    if "refused" in d:
        return f"refused: {d['refused'][:70]}"
    if "error" in d:
        return "error"
    return f"{d['s']:.1f} s, {d['maxrss_MiB']:.0f} MiB" + (f", k*={d[key]}" if key in d else "")


def _ratio(ours: dict[str, Any], anchor: dict[str, Any]) -> str:
    if "s" in ours and "s" in anchor and "refused" not in anchor:
        return f"{anchor['s'] / ours['s']:.2f}x"
    if "s" in ours and "timeout" in anchor:
        return f"> {anchor['timeout'] / ours['s']:.1f}x"
    return "-"


def single_main(length: float, timeout: float) -> int:
    """One sparse seek of ``length`` tracks (horizon policy) in a fresh process, its own row.

    The growth table's last row (issue 19.5): measured, or stopped at ``timeout``
    and said so; the load average is printed beside it.
    """
    from _results import update_section

    load0 = os.getloadavg()[0]
    # past the seek budget the search is refused; this run is meant to be waited for
    os.environ.setdefault("SERVOSHAPE_SEEK", str(10**6))
    one = _child(["sparse", str(float(length)), "0", "0"], timeout)
    load1 = os.getloadavg()[0]
    row = [
        f"single seek {length:g} tracks, horizon policy (M grown from 100), certified, no QP",
        f"N={one.get('N', '?')}, M={one.get('M', '?')}",
        _cell(one),
        "the 1e5-track seek of the growth table above (10.0 s quiet, 32.1 s at load 3-4)",
        "-",
        "-",
        f"minimal {one.get('minimal')}, {one.get('lps', '?')} LPs" if "k" in one else "-",
    ]
    update_section(
        f"seek-single-{length:g}",
        f"Seek cost growth: one {length:g}-track seek (boettcher2012)",
        [row],
        f"python benchmarks/seek.py --single-seek {length:g} --timeout {timeout:g}",
        notes=(
            f"Load average {load0:.1f} at the start and {load1:.1f} at the end (2 cores).  "
            "A stopped cell is a timeout, not a result."
        ),
    )
    return 0


def sparse_main(timeout: float, saved: str | None = None, n_log: int = 41) -> int:
    from _results import update_section

    if saved:  # re-render rows measured by an earlier run (its printed JSON lines)
        with open(saved) as fh:
            got = [json.loads(x) for x in fh if x.startswith("{")]
        by = {tuple(g["args"]): g for g in got}
        kinds = ("sparse", "dense")
        rows = [
            {"T": T, "N": N, "M": M, **{k: by[(k, str(T), str(N), str(M))] for k in kinds}}
            for T, N, M in _GROWTH
        ]
        tab_a = by[("table-auto", "100000.0", "0", "0", str(n_log))]
        tab_d = by[("table-dense", "100000.0", "0", "0", str(n_log))]
        one = by[("sparse", "100000.0", "0", "0")]
        one_d = by[("dense", "100000.0", "0", "0")]
    else:
        rows = sparse_growth(timeout)
        tab_a = _child(["table-auto", "100000.0", "0", "0", str(n_log)], 4 * timeout)
        tab_d = _child(["table-dense", "100000.0", "0", "0", str(n_log)], 2 * timeout)
        one = _child(["sparse", "100000.0", "0", "0"], 2 * timeout)
        one_d = _child(["dense", "100000.0", "0", "0"], timeout)
    table = [
        [
            f"seek {r['T']:g} tracks (k* search, certified, no QP)",
            f"N={r['N']}, M={r['M']}",
            _cell(r["sparse"]),
            "dense Psi rows, HiGHS (seek solver='highs'), same N, M",
            _cell(r["dense"]),
            _ratio(r["sparse"], r["dense"]),
            (
                f"sparse minimal {r['sparse'].get('minimal')}, "
                + (
                    f"same k*: {r['sparse'].get('k') == r['dense'].get('k')}"
                    if "k" in r["dense"]
                    else "dense did not finish"
                )
            ),
        ]
        for r in rows
    ]
    lengths = tab_a.get("lengths", "?")
    table.append(
        [
            f"seek table 1..1e5 tracks ({lengths} lengths: 1..999 + {n_log} log-spaced "
            "1e3..1e5), every k* certified, no QP",
            f"auto: {tab_a.get('dense', '?')} dense (M={tab_a.get('M', '?')}) + "
            f"{tab_a.get('sparse', '?')} sparse (M up to {tab_a.get('M_max', '?')})",
            _cell(tab_a, "k_max"),
            "target 120 s, 4096 MiB; the dense formulation on the same lengths",
            _cell(tab_d, "k_max")
            + (
                f" -- {tab_d['certified']}/{tab_d['lengths']} certified, {tab_d['feasible']} "
                f"feasible, k*(1000)={tab_d['k_1000']} at M={tab_d['M']} (M capped at 1000)"
                if "certified" in tab_d
                else ""
            ),
            "- (no valid dense table)"
            if tab_d.get("certified", 0) < tab_d.get("lengths", 1)
            else _ratio(tab_a, tab_d),
            f"{tab_a.get('feasible', '?')}/{lengths} feasible, "
            f"{tab_a.get('certified', '?')} certified minimal, k*(1000)="
            f"{tab_a.get('k_1000', '?')}, {tab_a.get('lps', '?')} LPs, "
            f"{tab_a.get('builds', '?')} builds",
        ]
    )
    table.append(
        [
            "single seek 1e5 tracks, horizon policy (M grown from 100), certified, no QP",
            f"N={one.get('N', '?')}, M={one.get('M', '?')}",
            _cell(one),
            "target 30 s; dense seek() (default horizons, solver='highs')",
            _cell(one_d),
            _ratio(one, one_d),
            f"minimal {one.get('minimal')}, {one.get('lps', '?')} LPs",
        ]
    )
    update_section(
        "seek-sparse",
        "Seek cost growth with N: sparse (state-space) reach LP vs dense (boettcher2012)",
        table,
        "python benchmarks/seek.py --sparse-growth",
        notes="Each cell is a fresh subprocess (time, peak RSS = ru_maxrss; BLAS one thread).  "
        "Sparse: servoshape.seek.sparse -- columns u(0..M-1) (the plant input, boxed: the "
        "reference is rebuilt from it, r = D_u^-1 (u - C_u x)), x(1..M) and the length; "
        "dynamics rows banded in time, rows after M on x(M); k* by a secant search on "
        "sqrt(reach) with warm dual simplex from the nearest solved k* above; k* - 1 "
        "excluded by HiGHS's duals with the dynamics' multipliers from the adjoint (checked "
        "in numpy, valid for every reference); references checked by simulation.  "
        "seek_table(formulation='auto') keeps the dense reach scan while M <= 360 and sends "
        "the lengths that horizon does not cover to sparse blocks (a factor 2 of length "
        "each, own horizon by the same policy).  A stopped cell is a timeout, not a result.  "
        "k* is minimal for each length's own (N, M) (SeekTable.control_horizons); on this "
        "loop a longer M settles sooner, so sparse blocks (own M) and the dense part differ "
        "in M.  The machine ran two other test suites during this run (load average 3-4 on "
        "2 cores): times are inflated, the 1e5 seek took 14 s on a lighter load.",
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
