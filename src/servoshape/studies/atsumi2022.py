"""atsumi2022: the benchmark's own evaluation, then Chen's Q filter on the fan vibration.

Evaluation (the benchmark's)
    :func:`servoshape.loops.atsumi.evaluate_atsumi` with the example
    "Dual: VCM + Micro." controllers: worst case over the nine cases of 3 sigma
    of the continuous head position ``y_c`` (% of track), and the PZT stroke
    ``max |y_cp|`` (limit 50 nm).

Q filter on the fan-induced vibration (beyond the benchmark)
    The two strongest fan modes, 5850 Hz (zeta 0.04) and 6660 Hz (zeta
    0.008), lie above the servo bandwidth.  Chen, Oshima & Tomizuka's
    add-on (:mod:`servoshape.loopshape`: ``Q`` from the Diophantine equation
    with bands at 5850 and 6660 Hz, fixed zeros ``B_0 = 1``, gain ``k``) is
    wrapped around the **PZT** controller: ``u_p = C_dp e - v``, ``v =
    Q (z^-m P_p^-1 (-e) - z^-m u_p)`` with ``P_p`` the nominal (case 2) PZT
    path ``F_mp`` + PZT lifted to ``Ts`` (26 states, minimum phase, relative
    degree 1, so the exact inverse with ``m = 1``).  With the exact model the
    sensitivity becomes ``S = (1 - z^-m Q) / (1 + L - z^-m Q L_v)`` (``L =
    L_v + L_p``): zero at both bands whatever the VCM path does.

    Design: the pole radii ``alpha`` per band and ``k`` on a small grid; a
    candidate must keep all nine cases stable; it is ranked by its
    worst-case 3 sigma on an independent noise realisation (``seed=1``), with
    the PZT stroke under the limit; the winner is then evaluated on the
    benchmark's own streams (the figures reported).  The 5850 Hz mode is
    broad (zeta 0.04) and sits beside 5370 and 6660 Hz: the best designs open
    that band wide (``alpha`` 0.4 at 5850 Hz, 0.975 at 6660 Hz, ``k = 0.7``),
    so ``|1 - z^-m Q|`` is below -3 dB from 3.2 to 9.2 kHz (-10.5 dB at the
    bands) and at most +4.7 dB (towards Nyquist); smaller ``alpha``
    or larger ``k`` destabilise some of the nine cases (candidates.csv).
"""

from __future__ import annotations

__all__ = [
    "ALPHAS_5850",
    "ALPHAS_6660",
    "BANDS_HZ",
    "GAINS",
    "design_candidates",
    "optimised_design",
    "pzt_equivalent_plant",
    "run",
]

import csv
import itertools
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import signal

from .._io import atomic_open
from ..loops.atsumi import (
    addon_controller,
    dual_stage_loop,
    evaluate_atsumi,
    sampled_pes,
)
from ..loopshape import assemble_loop, design_q, stable_inverse
from ..lti import DiscreteModel, c2d, interconnect, lift
from ..plants import get_plant
from ..plants.atsumi import TRACK_PITCH, TS, atsumi_controllers, atsumi_pzt, atsumi_vcm
from ..qopt import OptimisedQ, optimise_q

BANDS_HZ = (5850.0, 6660.0)
ALPHAS_5850 = (0.3, 0.4, 0.5, 0.6)
ALPHAS_6660 = (0.95, 0.965, 0.975)
GAINS = (0.5, 0.7, 0.85, 1.0)
DELAY = 1
SELECT_SEED = 1
# optimised Q (servoshape.qopt) on the PZT path: basis and certificate
OPT_N_FIR = 32
OPT_RADII = (0.9, 0.95, 0.98, 0.99)
OPT_DELTA = 0.1
OPT_ROTATIONS = 10
OPT_PSD_POINTS = 1 << 12  # Welch segment of the baseline PES spectrum


def _pzt_path(case: int = 2) -> DiscreteModel:
    """The PZT path at ``Ts``: ``F_mp`` then the PZT (ZOH at ``Ts/2``), lifted (input held)."""
    c = atsumi_controllers()
    return lift(c["fm_pzt"].series(c2d(atsumi_pzt(case), TS / 2)), 2)


def pzt_equivalent_plant(case: int = 2) -> DiscreteModel:
    """The PZT path seen with the VCM loop closed: ``P_eq = P_p / (1 + P_v C_v)`` at ``Ts``.

    The dual-stage loop is the single loop ``P_eq``, ``C_p`` with the
    disturbance filtered by ``1/(1 + L_v)``, so ``1/(1 + P_eq C_p) (1 + L_v)^-1
    = 1/(1 + L_v + L_p)``: the add-on theory (and :func:`servoshape.optimise_q`)
    applies with ``P = P_eq`` and the PZT inverse ``z^-m P_p^-1`` (``g != 0``
    even with an exact PZT model: the VCM path is part of it).  Realised as
    the feedback interconnection (not reduced), so its closed loops have the
    poles of the dual-stage loop; ``P_eq`` alone is unstable (the VCM loop is
    unstable without the PZT path).

    Examples
    --------
    >>> from servoshape.loopshape import assemble_loop
    >>> c = atsumi_controllers()
    >>> loop = assemble_loop(pzt_equivalent_plant(2), c["cd_pzt"])
    >>> bool(np.max(np.abs(loop.poles())) < 1.0)
    True
    """
    c = atsumi_controllers()
    pp = _pzt_path(case)
    pv = lift(c["fm_vcm"].series(c2d(atsumi_vcm(case), TS / 2)), 2)
    # blocks [P_p, P_v, C_v]: P_p sees u, P_v sees C_v's output, C_v sees -(y_p + y_v)
    mx = np.zeros((3, 3))
    nx = np.zeros((3, 1))
    nx[0, 0], mx[1, 2], mx[2, 0], mx[2, 1] = 1.0, 1.0, -1.0, -1.0
    g = interconnect([pp, pv, c["cd_vcm"]], mx, nx, np.array([[1.0, 1.0, 0.0]]), np.zeros((1, 1)))
    return DiscreteModel(g.A, g.B, g.C, g.D, TS, ("u_pzt",), ("y",))


def optimised_design(
    *, t_sim: float = 1.1, seed: int = SELECT_SEED, cases: Sequence[int] = tuple(range(1, 10))
) -> OptimisedQ:
    """The convex-optimised ``Q`` (:func:`servoshape.optimise_q`) on the PZT path, all 9 cases.

    Minimises the predicted case-2 PES variance under the baseline PES
    spectrum (Welch, ``OPT_PSD_POINTS`` per segment, of :func:`sampled_pes` on
    noise ``seed``, not the benchmark's streams the design is reported on),
    with the certificate ``Re(1 + R Delta_g_i) >= OPT_DELTA`` on all nine
    cases (trivial on case 2); FIR taps plus fixed pole pairs at the two fan
    bands.  The closed loops of the nine cases are verified by their poles.

    Parameters
    ----------
    t_sim : float
        Simulated time of the spectrum's record (s; a quarter, at most 0.1 s, discarded).
    seed : int
        Noise realisation of the record
        (:func:`servoshape.loops.atsumi.atsumi_disturbances`).
    cases : sequence of int
        Benchmark cases carrying the certificate (case 2 is the nominal model).

    Returns
    -------
    OptimisedQ

    Examples
    --------
    >>> oq = optimised_design(t_sim=0.1, cases=(2, 9))
    >>> oq.all_stable, oq.pole_radius.size, oq.predicted_three_sigma < 10.0
    (True, 2, True)
    """
    e = sampled_pes(2, t_sim=t_sim, t_discard=min(0.1, t_sim / 4), seed=seed)
    nper = min(OPT_PSD_POINTS, 1 << int(math.log2(e.size // 4)))
    _f, psd = signal.welch(e / TRACK_PITCH * 100.0, fs=1.0, nperseg=nper, return_onesided=False)
    c = atsumi_controllers()
    plants = [pzt_equivalent_plant(n) for n in cases]
    return optimise_q(
        assemble_loop(pzt_equivalent_plant(2), c["cd_pzt"]),
        stable_inverse(_pzt_path(2), DELAY),
        plants,
        psd,
        bands_hz=BANDS_HZ,
        radii=OPT_RADII,
        n_fir=OPT_N_FIR,
        delta=OPT_DELTA,
        labels=[f"case {n}" for n in cases],
        rotations=OPT_ROTATIONS,
    )


def design_candidates(
    alphas_a: tuple[float, ...] = ALPHAS_5850,
    alphas_b: tuple[float, ...] = ALPHAS_6660,
    gains: tuple[float, ...] = GAINS,
) -> list[dict[str, Any]]:
    """The Q add-on PZT controllers of the grid, with their worst pole radius over 9 cases.

    Examples
    --------
    >>> rows = design_candidates((0.96,), (0.985,), (1.0,))
    >>> rows[0]["stable"], rows[0]["controller"].n_states
    (True, 36)
    """
    c = atsumi_controllers()
    inv = stable_inverse(_pzt_path(2), DELAY)
    fs = 1.0 / TS
    rows = []
    for a1, a2, k in itertools.product(alphas_a, alphas_b, gains):
        q = design_q(list(BANDS_HZ), (a1, a2), DELAY, fs, gain=k)
        C = addon_controller(c["cd_pzt"], q.to_model(), inv.model, DELAY)
        ctl = {**c, "cd_pzt": C}
        rad = max(
            float(np.max(np.abs(dual_stage_loop(atsumi_vcm(n), atsumi_pzt(n), **ctl).poles())))
            for n in range(1, 10)
        )
        rows.append(
            {
                "alpha_5850": a1,
                "alpha_6660": a2,
                "k": k,
                "m": DELAY,
                "q": q,
                "controller": C,
                "max_pole_radius": rad,
                "stable": rad < 1.0,
            }
        )
    return rows


def _case_rows(before: Any, after: Any) -> list[dict[str, Any]]:
    return [
        {
            "case": c,
            "three_sigma_before_pct": float(before.three_sigma[i]),
            "three_sigma_after_pct": float(after.three_sigma[i]),
            "pzt_before_nm": float(before.pzt_stroke[i] * 1e9),
            "pzt_after_nm": float(after.pzt_stroke[i] * 1e9),
        }
        for i, c in enumerate(before.cases)
    ]


def run(out: Path, *, quick: bool = False) -> dict[str, Any]:
    """Evaluate the atsumi2022 baseline and the Q add-on; write CSVs into ``out``.

    Parameters
    ----------
    out : pathlib.Path
        Output directory (created).
    quick : bool
        Short records (0.2 s) and a 2-point grid (for tests); the full run uses
        the benchmark's 1.1 s and the whole grid (48 candidates).

    Returns
    -------
    dict
        ``baseline``/``q_filter`` worst-case figures, per-case rows, the chosen
        design, timings and ``claims`` for the report.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    p = get_plant("atsumi2022")
    t_sim, t_discard = (0.2, 0.05) if quick else (1.1, 0.1)
    t_sel = 0.2 if quick else 0.5
    t0 = time.perf_counter()
    base = evaluate_atsumi(p, t_sim=t_sim, t_discard=t_discard)
    t_eval = time.perf_counter() - t0
    grid = ((0.93,), (0.975,), (0.7, 1.0)) if quick else ()
    t0 = time.perf_counter()
    cands = design_candidates(*grid)
    limit = float(p.limits["pzt_stroke"])
    for row in cands:
        row["select_worst_pct"] = float("inf")
        row["select_pzt_nm"] = float("nan")
        if row["stable"]:
            ev = evaluate_atsumi(
                p, cd_pzt=row["controller"], t_sim=t_sel, t_discard=0.05, seed=SELECT_SEED
            )
            row["select_worst_pct"] = ev.worst_three_sigma
            row["select_pzt_nm"] = float(np.max(ev.pzt_stroke) * 1e9)
    ok = [r for r in cands if r["stable"] and r["select_pzt_nm"] < limit * 1e9]
    best = min(ok, key=lambda r: r["select_worst_pct"])
    t_design = time.perf_counter() - t0
    after = evaluate_atsumi(p, cd_pzt=best["controller"], t_sim=t_sim, t_discard=t_discard)
    t0 = time.perf_counter()
    oq = optimised_design(t_sim=t_sel)
    t_opt = time.perf_counter() - t0
    c_opt = addon_controller(atsumi_controllers()["cd_pzt"], oq.q_model, oq.inverse.model, DELAY)
    opt = evaluate_atsumi(p, cd_pzt=c_opt, t_sim=t_sim, t_discard=t_discard)
    o_sum = opt.summary()
    with atomic_open(out / "candidates.csv", "w") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["alpha_5850", "alpha_6660", "k", "m", "max_pole_radius", "worst_pct_seed1"])
        for r in cands:
            w.writerow(
                [
                    r["alpha_5850"],
                    r["alpha_6660"],
                    r["k"],
                    r["m"],
                    f"{r['max_pole_radius']:.6f}",
                    f"{r['select_worst_pct']:.4f}",
                ]
            )
    rows = _case_rows(base, after)
    for row, s3, st in zip(rows, opt.three_sigma, opt.pzt_stroke, strict=True):
        row["three_sigma_optimised_pct"] = float(s3)
        row["pzt_optimised_nm"] = float(st * 1e9)
    with atomic_open(out / "cases.csv", "w") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(list(rows[0]))
        for row in rows:
            w.writerow([f"{v:.4f}" if isinstance(v, float) else v for v in row.values()])
    wb = best["q"].attenuation_db()
    b_sum, a_sum = base.summary(), after.summary()
    red = 100.0 * (1.0 - after.worst_three_sigma / base.worst_three_sigma)
    return {
        "plant": p.name,
        "quick": quick,
        "t_sim": t_sim,
        "baseline": b_sum["worst"] | {"all_stable": b_sum["all_stable"]},
        "q_filter": a_sum["worst"]
        | {"all_stable": a_sum["all_stable"], "pzt_within_limit": a_sum["pzt_within_limit"]},
        "reduction_pct": red,
        "optimised_q": o_sum["worst"]
        | {
            "all_stable": o_sum["all_stable"],
            "pzt_within_limit": o_sum["pzt_within_limit"],
            "reduction_pct": 100.0 * (1.0 - opt.worst_three_sigma / base.worst_three_sigma),
            "predicted_case2_three_sigma_pct": oq.predicted_three_sigma,
            "baseline_case2_three_sigma_pct": 3.0 * math.sqrt(oq.baseline_variance),
            "n_fir": oq.n_fir,
            "pole_pairs": len(oq.poles),
            "delta": oq.delta,
            "n_rotations": oq.n_rotations,
            "design_seconds": t_opt,
            "max_pole_radius": float(max(oq.nominal_pole_radius, *oq.pole_radius)),
            "designed_on": f"case 2 PES spectrum, seed {SELECT_SEED}, {t_sel:g} s",
        },
        "design": {
            "bands_hz": list(BANDS_HZ),
            "alpha": [best["alpha_5850"], best["alpha_6660"]],
            "k": best["k"],
            "m": DELAY,
            "b0": "1",
            "inverse": "exact z^-1 P_pzt^-1 (case 2, 26 states)",
            "one_minus_zmq_db_at_bands": [float(x) for x in np.atleast_1d(wb)],
            "candidates": len(cands),
            "stable_candidates": sum(bool(r["stable"]) for r in cands),
            "max_pole_radius": best["max_pole_radius"],
            "selected_on": f"seed {SELECT_SEED}, {t_sel:g} s",
        },
        "cases": rows,
        "timing_s": {
            "evaluate_9_cases": t_eval,
            "design_grid": t_design,
            "design_optimised": t_opt,
        },
        "figures": [],
        "claims": [
            {
                "claim": "atsumi2022 worst-case 3σ(y_c), example controllers",
                "paper": "≈ 14.5 %TP (manual); port 14.5424",
                "ours": f"{base.worst_three_sigma:.4f} %TP",
                "plant": p.name,
            },
            {
                "claim": "… with the Q add-on on the PZT path (5850/6660 Hz)",
                "paper": "—",
                "ours": f"{after.worst_three_sigma:.4f} %TP ({red:.1f} % lower), "
                f"PZT {a_sum['worst']['pzt_stroke_nm']:.1f} nm",
                "plant": p.name,
            },
            {
                "claim": "… with the optimised Q (Youla basis, certificate on all 9 cases)",
                "paper": "—",
                "ours": f"{opt.worst_three_sigma:.4f} %TP "
                f"({100.0 * (1.0 - opt.worst_three_sigma / base.worst_three_sigma):.1f} % lower), "
                f"PZT {o_sum['worst']['pzt_stroke_nm']:.1f} nm",
                "plant": p.name,
            },
        ],
    }
