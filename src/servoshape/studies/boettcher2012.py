"""Reproduction of Boettcher et al. (2012), sec. IV: identified closed loop and shaped seeks.

The paper identified a 12th-order closed-loop model ``r1 -> [y_G, y_C]`` of a
real drive from a 10-track step (GRA), designed shaped references on it
(LP feasibility + bisection for the minimum settle sample ``k*``, QP (32)
for minimum energy) and verified them on the drive.  Here the drive is the
``boettcher2012`` substitute plant (NSS v2 modes, 300 Hz PID, +-3000 DAC) and
"experiment" becomes "full plant":

1. simulate a 10-track step of the full closed loop (nominal variant), add
   seeded white measurement noise (``NOISE_Y`` = 0.01 track on ``y_G``,
   ``NOISE_U`` = 2 DAC units on ``y_C``), identify a 12th-order model with
   :func:`servoshape.ident.identify_step` (Figs. 6-7);
2. design every seek on the identified model with :func:`servoshape.seek.seek`
   (``|u_G| <= 3000``, only ``r1`` shaped, ``P2 = 0``; horizon ``N = 300``,
   control horizon ``M = 100``, see the plant's docstring);
3. apply each reference to the full 17-state closed loop and report the
   settle sample, the band violation and the peak command there.

The four studies of sec. IV-C: (1) 10 tracks, ``k*`` from 20 down to the
minimum (Figs. 8-9); (2) 1..10 tracks at the 10-track minimum ``k*``
(Figs. 10-11); (3) tight (``eps = 0.1`` track) vs loose (``eps`` = 10 % of the
step) bands (Fig. 12); (4) 100 tracks at minimum time vs ``k* = 80``
(Fig. 13); plus the plain step as the baseline (Fig. 6).

Weights: ``P1`` of eq. (40) weighs ``y_G - y_t`` (tracks) and ``u_G`` (DAC
units) with 1 each and ``du_G`` with 0; ``P2 = 0``.  In these raw units the
command term dominates (a 3000-DAC command against a 0.1-track band), so the
QP is in effect minimum command energy inside the constraints, as the paper's
smooth, sub-saturating commands at longer ``k*`` suggest; the weights are kept
exactly as printed in the paper (``weights=(1, 1, 0, 0)``).
"""

from __future__ import annotations

__all__ = ["run"]

import csv
import time
from pathlib import Path
from typing import Any

import numpy as np

from .._io import atomic_open
from ..ident import IdentResult, identify_step, step_response
from ..lti import DiscreteModel
from ..metrics import settle_index
from ..plants import get_plant
from ..plants.boettcher2012 import boettcher_closed_loop
from ..report.figures import save_figure

Array = np.ndarray

NOISE_Y = 0.01  # track, 1 sigma
NOISE_U = 2.0  # DAC units, 1 sigma
SEED = 2012
STEP_TRACKS = 10.0
STEP_SAMPLES = 600
ORDER = 12
TIGHT = 0.1  # track
WEIGHTS = (1.0, 1.0, 0.0, 0.0)
SIM_SAMPLES = 300
FULL_STROKE = 1e5  # tracks: the full-stroke seek of the full run (sparse formulation)


def _settle(y: Array, target: float, eps: float) -> int | None:
    """First sample from which ``y`` stays in the band (the one rule: metrics.settle_index)."""
    return settle_index(y, target, eps)


def _reference(r: Array, target: float, n: int) -> Array:
    R = np.full((n, 1), float(target))
    m = min(len(r), n)
    R[:m, 0] = np.asarray(r, dtype=float).reshape(len(r), -1)[:m, 0]
    return R


def _write_csv(path: Path, columns: dict[str, Any]) -> None:
    cols = {k: np.asarray(v) for k, v in columns.items()}
    n = max(len(v) for v in cols.values())
    with atomic_open(path, "w") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(list(cols))
        for i in range(n):
            row = []
            for v in cols.values():
                if i >= len(v):
                    row.append("")
                elif v.dtype.kind in "US":
                    row.append(str(v[i]))
                else:
                    row.append(f"{float(v[i]):.10g}")
            w.writerow(row)


def _new_figure(rows: int, cols: int, size: tuple[float, float]) -> tuple[Any, Any]:
    from matplotlib.figure import Figure  # no pyplot, no global backend change

    fig = Figure(figsize=size)
    axes = np.atleast_2d(fig.subplots(rows, cols, squeeze=False))
    return fig, axes


class _Designer:
    """Seeks on the identified model, verified on the full plant."""

    def __init__(self, ident_loop: Any, true_loop: Any, horizon: int, control_horizon: int):
        self.ident_loop = ident_loop
        self.true_loop = true_loop
        self.N = horizon
        self.M = control_horizon

    def case(self, target: float, eps: float, k_star: int | None, label: str) -> dict[str, Any]:
        from ..seek import seek

        res = seek(
            self.ident_loop,
            target,
            eps,
            u_max=3000.0,
            k_star=k_star,
            horizon=self.N,
            control_horizon=self.M,
            weights=WEIGHTS,
        )
        R = _reference(res.r, target, SIM_SAMPLES)
        sim_id = self.ident_loop.simulate(R)
        sim_pl = self.true_loop.simulate(R)
        y_m, u_m = sim_id["y"][:, 0], sim_id["u"][:, 0]
        y_p, u_p = sim_pl["y"][:, 0], sim_pl["u"][:, 0]
        ks = res.k_star if res.k_star is not None else 0
        viol = float(np.max(np.abs(y_p[ks:] - target)) - eps) if res.feasible else float("nan")
        return {
            "label": label,
            "target": target,
            "eps": eps,
            "feasible": bool(res.feasible),
            "k_star": res.k_star,
            "k_star_minimal": res.k_star_minimal,
            "status": res.status,
            "energy": float(res.energy),
            "settle_model": _settle(y_m, target, eps),
            "settle_plant": _settle(y_p, target, eps),
            "band_violation_plant": max(viol, 0.0) if np.isfinite(viol) else None,
            "u_peak_model": float(np.max(np.abs(u_m))),
            "u_peak_plant": float(np.max(np.abs(u_p))),
            "solve_ms": float(res.solve_ms),
            "_r": R[:, 0],
            "_y_model": y_m,
            "_u_model": u_m,
            "_y_plant": y_p,
            "_u_plant": u_p,
        }


def _public(case: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in case.items() if not k.startswith("_")}


def _case_csv(path: Path, cases: list[dict[str, Any]]) -> None:
    cols: dict[str, list[Any]] = {
        "case": [],
        "k": [],
        "r1": [],
        "y_G_model": [],
        "u_G_model": [],
        "y_G_plant": [],
        "u_G_plant": [],
    }
    for c in cases:
        n = len(c["_r"])
        cols["case"] += [c["label"]] * n
        cols["k"] += list(range(n))
        cols["r1"] += list(c["_r"])
        cols["y_G_model"] += list(c["_y_model"])
        cols["u_G_model"] += list(c["_u_model"])
        cols["y_G_plant"] += list(c["_y_plant"])
        cols["u_G_plant"] += list(c["_u_plant"])
    _write_csv(path, cols)


def _plot_columns(path: Path, cases: list[dict[str, Any]], title: str, show: int = 60) -> None:
    """Columns = cases; rows r1, y_G, y_G zoom around the band, y_C (Fig. 8 layout)."""
    n = len(cases)
    fig, axes = _new_figure(4, n, (2.3 * n + 1.0, 8.5))
    for j, c in enumerate(cases):
        k = np.arange(show)
        t, eps = c["target"], c["eps"]
        ax = axes[0, j]
        ax.plot(k, c["_r"][:show], "k-", lw=1)
        ax.set_title(c["label"], fontsize=8)
        ax = axes[1, j]
        ax.plot(k, c["_y_model"][:show], "-", lw=1.2, label="identified model")
        ax.plot(k, c["_y_plant"][:show], ".", ms=3, label="full plant")
        ax = axes[2, j]
        ax.plot(k, c["_y_model"][:show], "-", lw=1.2)
        ax.plot(k, c["_y_plant"][:show], ".", ms=3)
        ax.axhline(t + eps, ls="--", color="gray", lw=0.8)
        ax.axhline(t - eps, ls="--", color="gray", lw=0.8)
        if c["k_star"] is not None:
            ax.axvline(c["k_star"], ls=":", color="r", lw=0.8)
        ax.set_ylim(t - 4 * eps, t + 4 * eps)
        ax = axes[3, j]
        ax.plot(k, c["_u_model"][:show], "-", lw=1.2)
        ax.plot(k, c["_u_plant"][:show], ".", ms=3)
        ax.axhline(3000, ls="--", color="gray", lw=0.8)
        ax.axhline(-3000, ls="--", color="gray", lw=0.8)
        ax.set_xlabel("sample k", fontsize=8)
        for a in axes[:, j]:
            a.grid(True, alpha=0.3)
            a.tick_params(labelsize=7)
    axes[0, 0].set_ylabel("r1 [track]")
    axes[1, 0].set_ylabel("y_G [track]")
    axes[2, 0].set_ylabel("y_G zoom")
    axes[3, 0].set_ylabel("y_C [DAC]")
    axes[1, 0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=100)


def _plot_family(path: Path, cases: list[dict[str, Any]], title: str, show: int = 40) -> None:
    """Overlay: r1, y_G, normalised y_G error zoom, y_C (Figs. 10-13 layout)."""
    fig, axes = _new_figure(4, 1, (7.5, 9.0))
    k = np.arange(show)
    for c in cases:
        (ln,) = axes[0, 0].plot(k, c["_r"][:show], "-", lw=1, label=c["label"])
        col = ln.get_color()
        axes[1, 0].plot(k, c["_y_model"][:show], "-", color=col, lw=1.2)
        axes[1, 0].plot(k, c["_y_plant"][:show], ".", color=col, ms=3)
        err = (c["_y_plant"][:show] - c["target"]) / c["eps"]
        axes[2, 0].plot(k, err, ".-", color=col, ms=3, lw=0.6)
        axes[3, 0].plot(k, c["_u_model"][:show], "-", color=col, lw=1.2)
        axes[3, 0].plot(k, c["_u_plant"][:show], ".", color=col, ms=3)
    axes[2, 0].axhline(1, ls="--", color="gray", lw=0.8)
    axes[2, 0].axhline(-1, ls="--", color="gray", lw=0.8)
    axes[2, 0].set_ylim(-3, 3)
    for v in (3000, -3000):
        axes[3, 0].axhline(v, ls="--", color="gray", lw=0.8)
    axes[0, 0].set_ylabel("r1 [track]")
    axes[1, 0].set_ylabel("y_G [track]")
    axes[2, 0].set_ylabel("(y_G - y_t)/eps (plant)")
    axes[3, 0].set_ylabel("y_C [DAC]")
    axes[3, 0].set_xlabel("sample k (lines: identified model, dots: full plant)")
    axes[0, 0].legend(fontsize=7, ncol=2)
    for a in axes[:, 0]:
        a.grid(True, alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=100)


def _identify(true_cl: DiscreteModel) -> tuple[IdentResult, Array, Array]:
    clean = step_response(true_cl, STEP_SAMPLES, step=STEP_TRACKS)
    rng = np.random.default_rng(SEED)
    noisy = clean + rng.normal(size=clean.shape) * np.array([NOISE_Y, NOISE_U])
    res = identify_step(noisy, true_cl.dt, step=STEP_TRACKS, order=ORDER, outputs=("y_G", "y_C"))
    return res, clean, noisy


def run(out: Path, *, quick: bool = False) -> dict[str, Any]:
    """Run the boettcher2012 study; write PNG figures and CSV data into ``out``.

    Parameters
    ----------
    out : Path
        Output directory (created).
    quick : bool
        Fewer cases (k* sweep 20/14/min, step sizes 1/5/10) for tests.

    Returns
    -------
    dict
        ``kmin_10_track``, ``kmin_100_track_loose``, ``identified_order``,
        ``identified_fit_pct``, ``studies``, ``figures``, ``claims`` and more.

    Examples
    --------
    >>> ORDER, NOISE_Y, _settle(np.array([0.0, 9.95, 10.2, 10.05, 9.98]), 10.0, 0.1)
    (12, 0.01, 3)

    The full run (about 20 s, plus about 10 s for the 1e5-track full-stroke seek;
    ``quick=True`` about 12 s, without it)::

        summary = run(Path("out/boettcher2012"))
        summary["kmin_10_track"], summary["kmin_100_track_loose"]  # (10, 24)
    """
    from ..seek import ClosedLoop, seek

    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plant = get_plant("boettcher2012")
    N = int(plant.seek_defaults.horizon or 300)
    M = int(plant.seek_defaults.control_horizon or 100)
    true_cl = boettcher_closed_loop(0)
    true_loop = ClosedLoop.from_model(true_cl, y_outputs=[0], u_outputs=[1], label="full plant")

    # ---- identification (Figs. 6-7)
    ident, clean, noisy = _identify(true_cl)
    id_loop = ClosedLoop.from_model(ident.model, y_outputs=[0], u_outputs=[1], label="identified")
    figs: list[dict[str, str]] = []

    def fig(name: str, caption: str) -> None:
        figs.append({"file": name, "caption": caption})

    ident.plot_step(path=out / "fig06_step_identification.png")
    fig(
        "fig06_step_identification.png",
        f"10-track closed-loop step (plain step reference, the baseline): noisy data of the full "
        f"plant (dots) and the identified {ident.order}th-order model (lines), cf. Fig. 6",
    )
    ident.plot_freqresp(true_cl, path=out / "fig07_bode.png")
    fig(
        "fig07_bode.png",
        "Bode plot r1 -> y_G and r1 -> y_C: identified model (solid) vs true closed loop "
        "(dashed), cf. Fig. 7",
    )
    k = np.arange(STEP_SAMPLES)
    _write_csv(
        out / "identification_step.csv",
        {
            "k": k,
            "y_G_data": noisy[:, 0],
            "y_C_data": noisy[:, 1],
            "y_G_clean": clean[:, 0],
            "y_C_clean": clean[:, 1],
            "y_G_model": ident.fitted[:, 0],
            "y_C_model": ident.fitted[:, 1],
        },
    )
    f = np.logspace(1, np.log10(0.5 / true_cl.dt), 200)
    H_id, H_true = ident.model.freqresp(f)[:, 0, 0], true_cl.freqresp(f)[:, 0, 0]
    _write_csv(
        out / "identification_bode.csv",
        {
            "freq_hz": f,
            "mag_db_identified": 20 * np.log10(np.abs(H_id)),
            "mag_db_true": 20 * np.log10(np.abs(H_true)),
            "phase_deg_identified": np.degrees(np.unwrap(np.angle(H_id))),
            "phase_deg_true": np.degrees(np.unwrap(np.angle(H_true))),
        },
    )
    low = f < 1000.0
    fr_err_low = float(np.max(np.abs(H_id[low] - H_true[low])))

    # ---- baseline: the plain step reference on the full plant
    base_y, base_u = clean[:, 0], clean[:, 1]
    baseline = {
        "settle_tight": _settle(base_y, STEP_TRACKS, TIGHT),
        "overshoot_tracks": float(np.max(base_y) - STEP_TRACKS),
        "u_peak": float(np.max(np.abs(base_u))),
    }

    des = _Designer(id_loop, true_loop, N, M)
    # ---- minimum times on the identified model and on the full plant
    kw: dict[str, Any] = {
        "u_max": 3000.0,
        "horizon": N,
        "control_horizon": M,
        "objective": "feasible",
    }
    kmin10 = seek(id_loop, 10.0, TIGHT, **kw)
    kmin100 = seek(id_loop, 100.0, 10.0, **kw)
    kmin10_true = seek(true_loop, 10.0, TIGHT, **kw)
    kmin100_true = seek(true_loop, 100.0, 10.0, **kw)
    k10 = int(kmin10.k_star) if kmin10.k_star is not None else None
    k100 = int(kmin100.k_star) if kmin100.k_star is not None else None
    if k10 is None or k100 is None:
        msg = "boettcher2012 study: no feasible minimum-time seek on the identified model"
        raise RuntimeError(msg)

    # ---- study 1: 10 tracks, k* from 20 down to the minimum (Figs. 8-9)
    ks = [20, 14, k10] if quick else [20, 18, 16, 14, 12, k10]
    ks = sorted({k for k in ks if k >= k10}, reverse=True)
    s1 = [des.case(10.0, TIGHT, kk, f"k*={kk}") for kk in ks]
    _plot_columns(
        out / "fig08_kstar_sweep.png",
        s1,
        f"10-track seek, eps = 0.1 track, k* = {ks[0]} ... {k10} (minimum): designed on the "
        "identified model, applied to the full plant",
    )
    fig(
        "fig08_kstar_sweep.png",
        "Shaped r1, y_G (with zoom) and y_C for k* from 20 to the minimum, cf. Fig. 8",
    )
    fl, axl = _new_figure(1, 1, (7.5, 3.5))
    for c in (s1[1] if len(s1) > 1 else s1[0], s1[-1]):
        axl[0, 0].plot(c["_y_plant"], ".-", ms=2, lw=0.6, label=f"{c['label']} full plant")
    axl[0, 0].axhline(10 + TIGHT, ls="--", color="gray", lw=0.8)
    axl[0, 0].axhline(10 - TIGHT, ls="--", color="gray", lw=0.8)
    axl[0, 0].set_ylim(9.5, 10.5)
    axl[0, 0].set_xlabel("sample k")
    axl[0, 0].set_ylabel("y_G [track]")
    axl[0, 0].legend(fontsize=8)
    axl[0, 0].grid(True, alpha=0.3)
    fl.tight_layout()
    save_figure(fl, out / "fig09_long.png", dpi=100)
    fig(
        "fig09_long.png",
        "y_G over a longer span on the full plant (stability after the seek), cf. Fig. 9",
    )
    _case_csv(out / "study1_kstar_sweep.csv", s1)

    # ---- study 2: step sizes 1..10 at the 10-track minimum k* (Figs. 10-11)
    sizes = [1, 5, 10] if quick else list(range(1, 11))
    s2 = [des.case(float(s), TIGHT, k10, f"{s} tracks") for s in sizes]
    _plot_family(
        out / "fig10_step_sizes.png",
        s2,
        f"Step sizes {sizes[0]}..{sizes[-1]} tracks at k* = {k10}, eps = 0.1 track",
    )
    fig(
        "fig10_step_sizes.png",
        f"r1, y_G, normalised error and y_C for 1..10 tracks at k* = {k10}, cf. Figs. 10-11",
    )
    _case_csv(out / "study2_step_sizes.csv", s2)

    # ---- study 3: tight vs loose band, 10 tracks (Fig. 12)
    loose10 = seek(id_loop, 10.0, 1.0, **kw)
    s3 = [
        des.case(10.0, TIGHT, k10, f"tight eps=0.1, k*={k10}"),
        des.case(10.0, 1.0, loose10.k_star, f"loose eps=1, k*={loose10.k_star}"),
        des.case(10.0, 1.0, k10, f"loose eps=1, k*={k10}"),
    ]
    _plot_family(out / "fig12_tight_loose.png", s3, "10 tracks: tight vs loose band")
    fig(
        "fig12_tight_loose.png",
        "Tight (eps = 0.1 track) vs loose (eps = 10 % of the step) bands, cf. Fig. 12",
    )
    _case_csv(out / "study3_tight_loose.csv", s3)

    # ---- study 4: 100 tracks, minimum time vs k* = 80 (Fig. 13)
    s4 = [
        des.case(100.0, 10.0, k100, f"k*={k100} (minimum)"),
        des.case(100.0, 10.0, 80, "k*=80"),
    ]
    _plot_family(out / "fig13_100_track.png", s4, "100 tracks, eps = 10 tracks", show=100)
    fig(
        "fig13_100_track.png",
        f"100-track seek, loose band: minimum time k* = {k100} vs k* = 80, cf. Fig. 13",
    )
    _case_csv(out / "study4_100_track.csv", s4)

    # ---- beyond the paper: a full-stroke seek (1e5 tracks) on the plant's own set-up;
    # its default horizons cannot hold it, so the sparse formulation answers
    full: dict[str, Any] | None = None
    if not quick:
        from ..seek import plant_seek_setup

        t_full = time.perf_counter()
        fr = plant_seek_setup("boettcher2012").run(FULL_STROKE)
        full = {
            "target_tracks": FULL_STROKE,
            "k_star": fr.k_star,
            "k_star_minimal": fr.k_star_minimal,
            "feasible": fr.feasible,
            "formulation": fr.formulation,
            "horizon": fr.horizon,
            "control_horizon": fr.control_horizon,
            "seconds": time.perf_counter() - t_full,
        }
    fit = [float(v) for v in ident.fit_pct]
    claims = [
        {
            "claim": "minimum seek time, 10 tracks, eps = 0.1 track, |u| <= 3000",
            "paper": "10 samples",
            "ours": f"{k10} samples (identified model), {kmin10_true.k_star} (full plant)",
            "plant": "boettcher2012",
            "ok": k10 is not None and abs(k10 - 10) <= 1,
        },
        {
            "claim": "minimum seek time, 100 tracks, eps = 10 tracks",
            "paper": "24 samples",
            "ours": f"{k100} samples (identified model), {kmin100_true.k_star} (full plant)",
            "plant": "boettcher2012",
            "ok": k100 is not None and abs(k100 - 24) <= 1,
        },
        {
            "claim": "closed-loop model identified from a 10-track step",
            "paper": "12th order (GRA), good fit",
            "ours": f"order {ident.order}, fit y_G {fit[0]:.2f} %, y_C {fit[1]:.2f} % "
            f"(noise 0.01 track / 2 DAC)",
            "plant": "boettcher2012",
            "ok": ident.order == 12 and min(fit) > 95.0,
        },
        {
            "claim": "shaped seek has no residual vibration on the real loop",
            "paper": "Figs. 8-9 (experiment inside the band)",
            "ours": "max band violation on the full plant, study 1: "
            f"{max(c['band_violation_plant'] or 0.0 for c in s1):.3g} track",
            "plant": "boettcher2012",
        },
    ]
    if full is not None:
        ms = (full["k_star"] or 0) * get_plant("boettcher2012").dt * 1e3
        claims.append(
            {
                "claim": "full-stroke seek, 1e5 tracks, eps = 0.1 track (beyond the paper)",
                "paper": "—",
                "ours": f"k* = {full['k_star']} samples ({ms:.1f} ms), "
                f"certified minimal: {full['k_star_minimal']}, {full['formulation']} LP "
                f"(M = {full['control_horizon']}), {full['seconds']:.1f} s",
                "plant": "boettcher2012",
                "ok": bool(full["feasible"] and full["k_star_minimal"]),
            }
        )
    return {
        "full_stroke": full,
        "kmin_10_track": k10,
        "kmin_100_track_loose": k100,
        "kmin_10_track_full_plant": kmin10_true.k_star,
        "kmin_100_track_loose_full_plant": kmin100_true.k_star,
        "kmin_10_track_loose": loose10.k_star,
        "identified_order": ident.order,
        "identified_fit_pct": {"y_G": fit[0], "y_C": fit[1]},
        "identified_stable": ident.stable,
        "identified_fr_err_below_1khz": fr_err_low,
        "noise": {"y_G_track": NOISE_Y, "y_C_dac": NOISE_U, "seed": SEED},
        "horizon": N,
        "control_horizon": M,
        "weights": list(WEIGHTS),
        "baseline": baseline,
        "studies": {
            "kstar_sweep_10_track": [_public(c) for c in s1],
            "step_sizes": [_public(c) for c in s2],
            "tight_vs_loose": [_public(c) for c in s3],
            "track_100": [_public(c) for c in s4],
        },
        "figures": figs,
        "claims": claims,
        "quick": quick,
        "runtime_s": time.perf_counter() - t_start,
    }
