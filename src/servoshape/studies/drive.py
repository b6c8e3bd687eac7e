"""The report for one drive: every method on a user's plant file, against the bound.

:func:`run_drive` is what ``servoshape report --plant FILE --out DIR`` runs:
the plant (modes, variants, controller, seek set-up), the cross-method
comparison of :func:`servoshape.studies.compare.compare` on it (profiles and
shapers, the optimised seek, the minimum-time bound, robust over the file's
variants) and, for a plant with a feedback controller, the loop's margins per
variant.  It writes its figures and data beside a ``summary.json`` that the
HTML report reads; units come from the plant file.
"""

from __future__ import annotations

__all__ = ["run_drive"]

import math
import time
from pathlib import Path
from typing import Any

from .._io import write_json
from ..errors import ParameterError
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


def _loop_margins(p: Plant) -> dict[str, Any]:
    """Margins and sensitivity peaks of the drive's own loop, per variant and loop gain."""
    from ..loopshape import assemble_loop, loop_margins
    from ..plants.nss_loop import baseline_loop

    bl = baseline_loop(p)
    rows = []
    for label, case in zip(bl.case_labels, bl.cases, strict=True):
        mg = loop_margins(assemble_loop(case, bl.controller))
        rows.append({"case": label, **mg.to_dict()})
    keys = ("gain_margin_db", "phase_margin_deg", "delay_margin_samples")
    worst: dict[str, float] = {k: min(float(r[k]) for r in rows) for k in keys}
    worst["peak_s_db"] = max(float(r["peak_s_db"]) for r in rows)
    worst["peak_t_db"] = max(float(r["peak_t_db"]) for r in rows)
    return {"cases": rows, "worst": worst, "all_stable": all(r["stable"] for r in rows)}


def run_drive(
    plant: str | Plant,
    out: str | Path,
    *,
    distance: float | None = None,
    settle_band: float | None = None,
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
    quick : bool
        Fewer variants and filter families (smoke tests).

    Returns
    -------
    dict
        The summary (also written to ``out/summary.json``).
    """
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
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    unit = p.units.get("output", "")
    res = compare(p, dist, settle_band=float(eps), variants=p.n_variants > 1, quick=quick)
    stem = "compare"
    res.write_csv(root / f"{stem}.csv")
    fig = res.plot()
    save_figure(fig, root / f"{stem}.png")
    rows = [r.to_dict() for r in res.rows]
    best = min(res.rows, key=lambda r: r.settle_ms if math.isfinite(r.settle_ms) else math.inf)
    claims = [
        {
            "claim": f"minimum-time bound, {dist:g} {unit} seek",
            "paper": "-",
            "ours": f"{res.bound_settle_ms:.4g} ms ({res.bound_settle_samples} samples)",
            "plant": p.name,
        },
        {
            "claim": "fastest method / bound",
            "paper": "-",
            "ours": f"{best.method}: {best.settle_ms:.4g} ms ({best.ratio_to_bound:.3f}x)",
            "plant": p.name,
            "ok": bool(best.ratio_to_bound >= 1.0 - 1e-9),
        },
    ]
    summary: dict[str, Any] = {
        "status": "ok",
        "plant": _plant_summary(p),
        "distance": dist,
        "settle_band": float(eps),
        "units": dict(p.units),
        "bound_settle_ms": res.bound_settle_ms,
        "bound_settle_samples": res.bound_settle_samples,
        "rows": rows,
        "claims": claims,
        "diagnostics": {k: v for k, v in res.diagnostics.items() if k != "seek_reference"},
        "figures": [
            {
                "file": f"{stem}.png",
                "caption": f"{p.name}: {dist:g} {unit} seek with every method against the "
                f"minimum-time bound ({res.bound_settle_ms:.4g} ms)",
            }
        ],
    }
    if p.controller is not None:
        summary["loop"] = _loop_margins(p)
        worst = summary["loop"]["worst"]
        claims.append(
            {
                "claim": "baseline loop, worst case over the variants",
                "paper": "-",
                "ours": f"GM {worst['gain_margin_db']:.3g} dB, PM {worst['phase_margin_deg']:.3g} "
                f"deg, peak |S| {worst['peak_s_db']:.3g} dB",
                "plant": p.name,
                "ok": bool(summary["loop"]["all_stable"]),
            }
        )
    summary["elapsed_s"] = round(time.perf_counter() - t0, 3)
    write_json(root / "summary.json", summary)
    return summary
