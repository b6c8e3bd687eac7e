"""The report for one drive: what holds on the drive, not only on its model.

:func:`run_drive` is what ``servoshape report --plant FILE --out DIR`` runs:

* the plant (modes, variants, controller, seek set-up) and, given the measured
  FRF tables (``frf=``), the fitted model against the measurement with its
  residuals per drive;
* the cross-method comparison of :func:`servoshape.studies.compare.compare`
  (profiles and shapers, the optimised seek, the minimum-time bound, robust over
  the file's variants);
* for a plant with a feedback controller: S, T and the margins per variant and
  loop gain, a seek table designed on the nominal loop and simulated on every
  variant, and a loop-shaping Q (Chen) with its margins before and after.

Every claim carries its **scope** (``"model"``: the nominal model only;
``"variants"``: every variant of the file; ``"measured"``: the FRF tables), and
the headline is the worst case over the variants, never the nominal alone.  It
writes its figures and data beside a ``summary.json`` that the HTML report
reads; units come from the plant file.
"""

from __future__ import annotations

__all__ = ["run_drive"]

import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._io import write_json
from ..errors import ParameterError
from ..metrics import NEVER, settle_json
from ..plants import Plant, resolve_plant


def _plant_summary(p: Plant) -> dict[str, Any]:
    nom = p.nominal
    return {
        "name": p.name,
        "description": p.description,
        "dt": p.dt,
        "input_dt": p.input_dt,
        "delay_s": nom.delay,
        "variants": list(p.variant_labels),
        "units": dict(p.units),
        "controller_states": None if p.controller is None else p.controller.n_states,
        "modes": [{"freq_hz": m.freq, "zeta": m.zeta, "residue": m.residue} for m in nom.modes],
        "seek": p.seek_defaults.to_dict(),
    }


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _fit_section(p: Plant, frf_paths: Sequence[str | Path]) -> tuple[dict[str, Any], list[Any]]:
    """The fitted model against each measured FRF: residuals per drive (dB, deg).

    Each FRF table's drives are matched to the plant's variants by label, else
    in order (the order ``servoshape plant fit`` writes them).
    """
    from ..frf import read_frf

    frfs = [f for path in frf_paths for f in read_frf(path)]
    labels = list(p.variant_labels)
    rows: list[dict[str, Any]] = []
    curves: list[dict[str, Any]] = []
    for j, frf in enumerate(frfs):
        idx = labels.index(frf.label) if frf.label in labels else j
        if idx >= p.n_variants:
            msg = (
                f"frf: {frf.source} holds drive {frf.label!r} (#{j + 1}) but plant {p.name!r} "
                f"has {p.n_variants} variant(s); pass the FRF tables the plant was fitted to"
            )
            raise ParameterError(msg)
        model = p.variant(idx).freqresp(frf.freq)[:, 0, 0]
        ratio = model / frf.response
        err_db = 20.0 * np.log10(np.abs(ratio))
        err_deg = np.degrees(np.angle(ratio))
        rows.append(
            {
                "drive": frf.label,
                "variant": labels[idx],
                "points": int(frf.freq.size),
                "rms_db": float(np.sqrt(np.mean(err_db**2))),
                "worst_db": float(np.max(np.abs(err_db))),
                "rms_deg": float(np.sqrt(np.mean(err_deg**2))),
                "worst_deg": float(np.max(np.abs(err_deg))),
            }
        )
        curves.append(
            {"label": frf.label, "freq": frf.freq, "measured": frf.response, "model": model}
        )
    worst = {k: max(r[k] for r in rows) for k in ("rms_db", "worst_db", "rms_deg", "worst_deg")}
    return {"drives": rows, "worst": worst, "sources": [str(x) for x in frf_paths]}, curves


def _loop_margins(p: Plant, *, n_freq: int = 400) -> tuple[dict[str, Any], list[Any]]:
    """Margins, sensitivity peaks and S / T curves of the drive's loop, per variant and gain."""
    from ..loops.nss import baseline_loop
    from ..loopshape import AddOnLoop, loop_margins

    bl = baseline_loop(p)
    f = np.geomspace(max(1.0, bl.fs / 2e4), 0.999 * bl.fs / 2, n_freq)
    rows, curves = [], []
    for label, case in zip(bl.case_labels, bl.cases, strict=True):
        loop = AddOnLoop(case, bl.controller)
        mg = loop_margins(loop)
        rows.append({"case": label, **mg.to_dict()})
        curves.append(
            {"label": label, "freq": f, "s": loop.sensitivity(f), "t": loop.complementary(f)}
        )
    keys = ("gain_margin_db", "phase_margin_deg", "delay_margin_samples")
    worst: dict[str, float] = {k: min(float(r[k]) for r in rows) for k in keys}
    worst["peak_s_db"] = max(float(r["peak_s_db"]) for r in rows)
    worst["peak_t_db"] = max(float(r["peak_t_db"]) for r in rows)
    crossover = float(rows[0].get("crossover_hz") or math.nan)
    out = {
        "cases": rows,
        "worst": worst,
        "all_stable": all(r["stable"] for r in rows),
        "crossover_hz": _finite(crossover),
    }
    return out, curves


TABLE_DESIGNS = ("nominal", "robust", "uncertainty")


def _table_section(
    p: Plant,
    eps: float,
    dist: float,
    n: int,
    *,
    drives: int = 0,
    seed: int = 0,
    design: str = "nominal",
    tighten: float = 0.2,
    scenarios: int = 8,
) -> dict[str, Any]:
    """A seek table on ``n`` log-spaced lengths up to ``dist``, simulated on every variant.

    ``design`` says what the rows are designed for, as ``servoshape
    seek-table`` does: ``"nominal"`` the nominal loop, ``"robust"`` every
    variant at once in the band ``(1 - tighten) eps`` (``--robust``),
    ``"uncertainty"`` the variants and scenario drives drawn from the plant's
    uncertainty set, verified on ``drives`` fresh ones
    (:func:`servoshape.drive_yield.line_table`, ``--uncertainty``).  Each
    row's settle time is measured on every variant's loop with the one
    settle rule in the full band ``eps``; a row that never settles in the
    record is ``None``.  With ``drives > 0`` and an uncertainty set in the
    plant, every row is also played on that many drawn drives (the fresh
    drives of the line design for ``"uncertainty"``).
    """
    from ..drive_yield import line_table
    from ..firmware import verify_seek_table
    from ..seek import plant_seek_setup, seek_table

    if design not in TABLE_DESIGNS:
        msg = f"design must be one of {', '.join(TABLE_DESIGNS)}; got {design!r}"
        raise ParameterError(msg)
    ps = plant_seek_setup(p, settle_band=eps, robust=True)
    o = ps.options
    limits: dict[str, Any] = {k: o.get(k) for k in ("u_max", "du_max", "r_max", "dr_max")}
    lengths = np.unique(np.round(np.geomspace(min(10.0 * eps, dist), dist, n), 12))
    band = float(eps) if design == "nominal" else float(eps) * (1.0 - float(tighten))
    line: Any = None
    if design == "uncertainty":
        try:
            line = line_table(
                p, lengths, float(eps), scenarios=scenarios, tighten=float(tighten),
                n_verify=max(int(drives), 1), seed=seed, setup=ps, **limits,
            )  # fmt: skip
            tab = line.table
        except ParameterError as exc:  # a row no reference settles on every scenario drive
            return {
                "lengths": lengths.tolist(),
                "dt": float(ps.dt),
                "variants": [p.variant_labels[v] for v in ps.variants],
                "design": design,
                "design_band": band,
                "rows": [{"length": float(L), "k_star": None} for L in lengths],
                "status": "infeasible",
                "reason": str(exc),
            }
    else:  # seek-table's design: --robust is every variant at once, in the tightened band
        models = list(ps.loops[1:]) if design == "robust" else []
        tab = seek_table(ps.loops[0], lengths, band, models=models, **limits)
    rows: list[dict[str, Any]] = []
    out: dict[str, Any] = {
        "lengths": lengths.tolist(),
        "k_star": tab.k_star.tolist(),
        "minimal": tab.minimal.tolist(),
        "control_horizon": int(tab.control_horizon),
        "horizon": int(tab.horizon),
        "dt": float(ps.dt),
        "variants": [p.variant_labels[v] for v in ps.variants],
        "design": design,
        "design_band": band,
        "designed_for_models": int(tab.models),
        "rows": rows,
    }
    if tab.feasible_count < lengths.size:
        out["status"] = "infeasible"
        out["reason"] = (
            f"a row does not settle{' every variant' if design != 'nominal' else ''} within "
            f"±{band:g} inside the horizon M = {tab.control_horizon}"
        )
        for L, k in zip(lengths, tab.k_star, strict=True):
            rows.append({"length": float(L), "k_star": settle_json(int(k))})
        return out
    chk = verify_seek_table(tab, ps.loops, eps)
    never = chk.settle_float == NEVER
    worst = np.where(never.any(axis=0), np.nan, chk.settle_float.max(axis=0).astype(float))
    for j, (L, k) in enumerate(zip(lengths, tab.k_star, strict=True)):
        per = {
            out["variants"][i]: (None if never[i, j] else int(chk.settle_float[i, j]))
            for i in range(chk.settle_float.shape[0])
        }
        rows.append(
            {
                "length": float(L),
                "k_star": int(k),
                "certified": bool(tab.minimal[j]),
                "worst_settle_samples": None if math.isnan(worst[j]) else int(worst[j]),
                "settle_samples": per,
                "holds_on_every_variant": bool(not never[:, j].any() and worst[j] <= k + 1),
            }
        )
    out["worst_settle_samples"] = [None if math.isnan(w) else int(w) for w in worst]
    out["rows_holding_on_every_variant"] = sum(r["holds_on_every_variant"] for r in rows)
    out["status"] = "ok"
    if line is not None:
        # the line design's own verification: fresh drives no design round saw
        ver = line.verified
        pos = {int(i): j for j, i in enumerate(ver.rows)}
        ok = (ver.settle <= ver.k_star[:, None] + 1) & ~ver.over
        for i, row in enumerate(rows):
            if i in pos:
                row["drawn_by_k_star_plus_1"] = float(np.mean(ok[pos[i]]))
        out["drawn"] = {
            "drives": ver.n_drives,
            "seed": ver.seed,
            "fraction": ver.by_k_star_plus_1,
            "scenario_design": line.to_dict(),
        }
    elif drives > 0 and p.uncertainty is not None:
        from ..drive_yield import drawn_loops, play_on_loops

        loops = drawn_loops(p, drives, seed)
        held = 0
        for j, row in enumerate(rows):
            st, _ = play_on_loops(loops, chk.r[j], row["length"], eps, int(chk.horizon))
            row["drawn_by_k_star_plus_1"] = float(np.mean(st <= row["k_star"] + 1))
            held += int(np.sum(st <= row["k_star"] + 1))
        out["drawn"] = {"drives": drives, "seed": seed, "fraction": held / (drives * len(rows))}
    elif drives > 0:
        out["drawn"] = {
            "drives": 0,
            "reason": "the plant file declares no [uncertainty] set (plant fit writes one)",
        }
    return out


def _loopshape_section(p: Plant, bands: Sequence[float] | None, crossover: float | None) -> Any:
    """A Q filter (Chen) on the drive's loop: attenuation, margins before / after, robustness.

    Without ``bands`` the example band is half the nominal crossover (where
    ``|S| < 1``, so the waterbed cost stays small), stated as such in the
    summary.  The delay ``m`` is the smallest that makes ``z^-m P^-1`` causal.
    """
    from ..errors import ServoshapeError
    from ..loops.nss import baseline_loop
    from ..loopshape import analyse_baseline, design_q

    bl = baseline_loop(p)
    chosen = "argument"
    if not bands:
        if crossover is None:
            return {"status": "skipped", "reason": "the loop has no gain crossover; pass bands"}
        bands, chosen = [round(0.5 * crossover, 1)], "half the nominal crossover (example)"
    alpha, gain = 0.99, 0.3
    last = ""
    for m in range(1, 16):
        try:
            q = design_q(list(bands), alpha, m, bl.fs, gain=gain)
            an = analyse_baseline(bl, q)
        except ServoshapeError as exc:  # m too small for a causal inverse: try the next
            last = str(exc)
            continue
        att = q.attenuation_db()
        return {
            "status": "ok" if an.stable and an.robust_all_variants else "unstable",
            "bands_hz": [float(b) for b in bands],
            "bands_from": chosen,
            "alpha": alpha,
            "delay": m,
            "gain": gain,
            "attenuation_db_at_bands": [_finite(float(a)) for a in att],
            "stable": bool(an.stable),
            "robust_all_variants": bool(an.robust_all_variants),
            "worst_before": an.worst("before"),
            "worst_after": an.worst("after"),
        }
    return {"status": "failed", "reason": last}


def _table_headline(table: dict[str, Any], designed_for: str) -> dict[str, Any]:
    """What the seek table holds on: every variant, and the drawn drives when there are any."""
    rows = table["rows"]
    drawn = table.get("drawn", {})
    ok = table["status"] == "ok"
    return {
        "design": table["design"],
        "designed_for": designed_for,
        "status": table["status"],
        "rows": len(rows),
        "rows_holding_on_every_variant": table.get("rows_holding_on_every_variant") if ok else 0,
        "drawn_drives": int(drawn.get("drives", 0)),
        "drawn_yield": drawn.get("fraction") if ok and drawn.get("drives") else None,
    }


def run_drive(
    plant: str | Plant,
    out: str | Path,
    *,
    distance: float | None = None,
    settle_band: float | None = None,
    frf: Sequence[str | Path] = (),
    bands: Sequence[float] | None = None,
    table_lengths: int | None = None,
    drawn_drives: int | None = None,
    table_design: str = "nominal",
    tighten: float = 0.2,
    seed: int = 0,
    quick: bool = False,
) -> dict[str, Any]:
    """Write the drive study of ``plant`` into ``out`` and return its summary.

    Parameters
    ----------
    plant : str or Plant
        A plant file (or built-in name) with a seek set-up (``[seek] u_max``).
    out : str or Path
        Directory for the figures, the CSV data and ``summary.json``.
    distance : float, optional
        Seek length in output units (default: 1000 settle bands).
    settle_band : float, optional
        Band half-width (default: the plant's ``[seek] settle_band``).
    frf : sequence of path, optional
        The measured FRF tables (CSV, as ``servoshape plant fit`` reads them):
        the report shows the fitted model against them with residuals.
    bands : sequence of float, optional
        Loop-shaping band centres in Hz (default: one example band at half
        the nominal crossover).
    table_lengths : int, optional
        Rows of the seek table (log-spaced up to ``distance``; default 8, 4 quick).
    drawn_drives : int, optional
        Drives drawn from the plant's uncertainty set to play every table row
        on (default 1000, 100 quick; 0 skips it).
    table_design : {"nominal", "robust", "uncertainty"}
        What the seek table's rows are designed for: the nominal loop, every
        variant with the band margin ``tighten`` (``report --robust``), or the
        drive line (``report --uncertainty``: variants + scenario drives,
        verified on ``drawn_drives`` fresh ones; needs an ``[uncertainty]`` set).
    tighten : float
        Band fraction kept as margin by the robust and line designs, in [0, 1).
    seed : int
        Seed of the drawn drives.
    quick : bool
        Fewer variants, filter families and table rows (smoke tests).

    Returns
    -------
    dict
        The summary (also written to ``out/summary.json``).
    """
    from ..report.drive_figures import fit_figure, loop_figure, table_figure
    from ..report.figures import save_figure
    from .compare import compare

    t0 = time.perf_counter()
    p = resolve_plant(plant)
    eps = settle_band if settle_band is not None else p.seek_defaults.settle_band
    if eps is None:
        msg = (
            f"settle_band: plant {p.name!r} has no [seek] settle_band; pass --settle-band "
            "(output units, > 0)"
        )
        raise ParameterError(msg)
    dist = 1000.0 * float(eps) if distance is None else float(distance)
    if not math.isfinite(dist) or dist <= 0:
        msg = f"distance must be finite and > 0 (output units); got {distance!r}"
        raise ParameterError(msg)
    n_rows = (4 if quick else 8) if table_lengths is None else int(table_lengths)
    n_drawn = (100 if quick else 1000) if drawn_drives is None else int(drawn_drives)
    if n_rows < 1:
        msg = f"table_lengths must be an integer >= 1; got {table_lengths!r}"
        raise ParameterError(msg)
    if table_design not in TABLE_DESIGNS:
        msg = f"table_design must be one of {', '.join(TABLE_DESIGNS)}; got {table_design!r}"
        raise ParameterError(msg)
    if not (isinstance(tighten, float | int) and 0.0 <= tighten < 1.0):
        msg = f"tighten must be a fraction in [0, 1) of the settle band; got {tighten!r}"
        raise ParameterError(msg)
    if table_design == "uncertainty" and p.uncertainty is None:
        msg = (
            f"the line design needs an [uncertainty] set; plant {p.name!r} declares none "
            "(servoshape plant fit writes one); drop --uncertainty or use --robust"
        )
        raise ParameterError(msg)
    if table_design == "uncertainty" and n_drawn < 1:
        msg = f"drawn_drives must be >= 1 for the line design; got {n_drawn}"
        raise ParameterError(msg)
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    unit = p.units.get("output", "")
    in_unit = p.units.get("input", "")
    scope_v = f"variants ({p.n_variants})" if p.n_variants > 1 else "model (no variants in file)"
    figures: list[dict[str, str]] = []
    claims: list[dict[str, Any]] = []

    res = compare(p, dist, settle_band=float(eps), variants=p.n_variants > 1, quick=quick)
    stem = "compare"
    res.write_csv(root / f"{stem}.csv")
    save_figure(res.plot(), root / f"{stem}.png")
    figures.append(
        {
            "file": f"{stem}.png",
            "caption": f"{p.name}: {dist:g} {unit} seek with every method against the "
            f"minimum-time bound ({res.bound_settle_ms:.4g} ms)",
        }
    )
    rows = [r.to_dict() for r in res.rows]

    def worst_ms(r: Any) -> float:
        w = r.worst_settle_ms_over_variants
        v = r.settle_ms if w is None else w
        return float(v) if math.isfinite(v) else math.inf

    best = min(res.rows, key=worst_ms)
    best_nom = min(res.rows, key=lambda r: r.settle_ms if math.isfinite(r.settle_ms) else math.inf)
    claims.append(
        {
            "claim": f"minimum-time bound, {dist:g} {unit} seek",
            "paper": "-",
            "ours": f"{res.bound_settle_ms:.4g} ms ({res.bound_settle_samples} samples)",
            "plant": p.name,
            "scope": "model",
        }
    )
    claims.append(
        {
            "claim": "fastest method, worst case over the variants"
            if p.n_variants > 1
            else "fastest method (nominal model; the file has no variants)",
            "paper": "-",
            "ours": f"{best.method}: {worst_ms(best):.4g} ms worst "
            f"(nominal {best.settle_ms:.4g} ms; {worst_ms(best) / res.bound_settle_ms:.3f}x "
            "the nominal bound)",
            "plant": p.name,
            "scope": scope_v,
            "ok": bool(math.isfinite(worst_ms(best))),
        }
    )
    if best_nom.method != best.method:
        claims.append(
            {
                "claim": "fastest on the nominal model only",
                "paper": "-",
                "ours": f"{best_nom.method}: {best_nom.settle_ms:.4g} ms nominal, "
                f"{worst_ms(best_nom):.4g} ms worst over the variants",
                "plant": p.name,
                "scope": "model",
            }
        )
    summary: dict[str, Any] = {
        "status": "ok",
        "plant": _plant_summary(p),
        "distance": dist,
        "settle_band": float(eps),
        "units": dict(p.units),
        "bound_settle_ms": res.bound_settle_ms,
        "bound_settle_samples": res.bound_settle_samples,
        "headline": {
            "method": best.method,
            "worst_settle_ms": _finite(worst_ms(best)),
            "nominal_settle_ms": _finite(float(best.settle_ms)),
            "scope": scope_v,
        },
        "rows": rows,
        "claims": claims,
        "diagnostics": {k: v for k, v in res.diagnostics.items() if k != "seek_reference"},
        "figures": figures,
    }
    if frf:
        fit, curves = _fit_section(p, frf)
        summary["fit"] = fit
        save_figure(
            fit_figure(curves, unit=f"{unit}/{in_unit}" if in_unit else unit), root / "fit.png"
        )
        figures.append(
            {"file": "fit.png", "caption": "measured FRF against the fitted plant, residuals"}
        )
        w = fit["worst"]
        claims.append(
            {
                "claim": "fitted plant against the measured FRF, worst drive",
                "paper": "-",
                "ours": f"{w['rms_db']:.3g} dB / {w['rms_deg']:.3g} deg RMS "
                f"(worst point {w['worst_db']:.3g} dB / {w['worst_deg']:.3g} deg)",
                "plant": p.name,
                "scope": f"measured ({len(fit['drives'])} FRF drive(s))",
            }
        )
    if p.controller is not None:
        loop, curves = _loop_margins(p)
        summary["loop"] = loop
        save_figure(
            loop_figure(curves, title=f"{p.name}: S and T per variant and loop gain"),
            root / "loop.png",
        )
        figures.append({"file": "loop.png", "caption": "|S| and |T| per variant and loop gain"})
        worst = loop["worst"]
        claims.append(
            {
                "claim": "baseline loop, worst case over the variants",
                "paper": "-",
                "ours": f"GM {worst['gain_margin_db']:.3g} dB, PM {worst['phase_margin_deg']:.3g} "
                f"deg, peak |S| {worst['peak_s_db']:.3g} dB",
                "plant": p.name,
                "scope": f"variants x loop gains ({len(loop['cases'])})",
                "ok": bool(loop["all_stable"]),
            }
        )
        table = _table_section(
            p, float(eps), dist, n_rows, drives=n_drawn, seed=seed, design=table_design,
            tighten=tighten,
        )  # fmt: skip
        designed_for = {
            "nominal": "the nominal loop",
            "robust": f"every variant, band ±{table['design_band']:g}",
            "uncertainty": f"variants + scenario drives, band ±{table['design_band']:g}",
        }[table_design]
        summary["headline"]["seek_table"] = _table_headline(table, designed_for)
        summary["seek_table"] = table
        if table["status"] == "ok":
            save_figure(
                table_figure(
                    table["lengths"],
                    table["k_star"],
                    [np.nan if w is None else w for w in table["worst_settle_samples"]],
                    dt=table["dt"],
                    unit=unit,
                ),
                root / "seek_table.png",
            )
            figures.append(
                {
                    "file": "seek_table.png",
                    "caption": f"seek table: designed k* ({designed_for}) and the worst settle "
                    "over the variants",
                }
            )
            drawn = table.get("drawn", {})
            if drawn.get("drives"):
                claims.append(
                    {
                        "claim": "seek-table rows x drawn drives settling by k* + 1",
                        "paper": "-",
                        "ours": f"{100 * drawn['fraction']:.1f} % of {len(table['rows'])} rows "
                        f"x {drawn['drives']} drives (seed {drawn['seed']})",
                        "plant": p.name,
                        "scope": f"drawn drives ({drawn['drives']}, the file's uncertainty set)",
                        "ok": bool(drawn["fraction"] >= 0.99),
                    }
                )
            n_ok, n_all = table["rows_holding_on_every_variant"], len(table["rows"])
            claims.append(
                {
                    "claim": "seek-table rows settling by k* + 1 on every variant",
                    "paper": "-",
                    "ours": f"{n_ok}/{n_all} rows (designed for {designed_for})",
                    "plant": p.name,
                    "scope": scope_v,
                    "ok": bool(n_ok == n_all),
                }
            )
        ls = _loopshape_section(p, bands, loop["crossover_hz"])
        summary["loopshape"] = ls
        if ls["status"] in ("ok", "unstable"):
            wb, wa = ls["worst_before"], ls["worst_after"]
            att = ", ".join(
                "n/a" if a is None else f"{a:.3g} dB" for a in ls["attenuation_db_at_bands"]
            )
            claims.append(
                {
                    "claim": f"loop-shaping Q at {ls['bands_hz']} Hz ({ls['bands_from']})",
                    "paper": "-",
                    "ours": f"|1 - z^-mQ| {att}; worst GM {wb['gain_margin_db']:.3g} -> "
                    f"{wa['gain_margin_db']:.3g} dB, peak |S| {wb['peak_s_db']:.3g} -> "
                    f"{wa['peak_s_db']:.3g} dB",
                    "plant": p.name,
                    "scope": scope_v,
                    "ok": bool(ls["stable"] and ls["robust_all_variants"]),
                }
            )
    summary["elapsed_s"] = round(time.perf_counter() - t0, 3)
    write_json(root / "summary.json", summary)
    return summary
