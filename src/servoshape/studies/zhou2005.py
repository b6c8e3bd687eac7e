"""Reproduction of Zhou & Misawa (ACC 2005), section IV, on the ``zhou2005`` plant, and beyond.

Paper part: the time-optimal current command for a 2e4-track seek
(``method="zhou2005"``: 279 samples = 5.58 ms at Ts = 2e-5 s), its velocity,
position and the position near the target; the rectangle-based shape filter
for mode 1 (6.12e3 rad/s, zeta 0.7), the shaped command and response; the
combined filter for modes 1 and 2 (1.02e4 rad/s, zeta 0.08) and its response;
the 2e5-track long seek.

Beyond the paper: ZV, ZVD, EI, SI and rectangle filters for the two modes,
with the paper's and the exact minimum-time profile; for each the command
length, settle time (+-0.1 track), residual, and the worst over the five
plant variants (mode frequencies x0.9 ... x1.1); and the LP minimum-time
bound for the flexible plant (settle in +-0.1 track and stay, |u| <= 1 A,
|v| <= 100 tracks/sample) as the physical limit: the open-loop case of
``servoshape.seek.seek`` (the velocity limit as a bound on a further linear
output), with k* - 1 proven infeasible.
"""

from __future__ import annotations

__all__ = ["run"]

import csv
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from .._io import atomic_open
from ..export import export_arrays
from ..lti import DiscreteModel
from ..metrics import settle_index
from ..plants import get_plant
from ..profiles import Method, Profile, time_optimal_profile
from ..report.figures import save_figure
from ..seek import ClosedLoop, seek
from ..shapers import ShapeFilter, convolve, ei, rect, si, zv, zvd

Array = np.ndarray

DISTANCE = 2e4
LONG_DISTANCE = 2e5
BAND = 0.1  # tracks
TAIL = 1500  # samples simulated after the command


def _model(plant_dt: float, G: DiscreteModel) -> DiscreteModel:
    """Plant with a second output: the rigid-body velocity in tracks/sample."""
    c_v = np.zeros((1, G.n_states))
    c_v[0, -1] = plant_dt  # the rigid block's velocity state is in tracks/s
    return DiscreteModel(
        G.A, G.B, np.vstack([G.C, c_v]), np.zeros((2, 1)), G.dt, outputs=("position", "velocity")
    )


def _simulate(model: DiscreteModel, u: Array, tail: int = TAIL) -> Array:
    """Outputs (position, velocity) for ``u`` followed by ``tail`` zeros, shape (N, 2)."""
    uu = np.concatenate([u, np.zeros(tail)])
    try:
        from ..sim import simulate

        return np.asarray(simulate(model, uu))
    except ImportError:  # pragma: no cover - servoshape.sim is part of the package
        from scipy.signal import dlsim

        _, y, _ = dlsim((model.A, model.B, model.C, model.D, model.dt), uu)
        return np.asarray(y)


def _metrics(y: Array, n_cmd: int, target: float, dt: float, band: float = BAND) -> dict[str, Any]:
    pos = y[:, 0]
    last = settle_index(pos, target, band)  # None: never within the record
    after = pos[n_cmd:]
    return {
        "settle_samples": last,
        "settle_ms": last * dt * 1e3 if last is not None else math.inf,
        "residual_pp_tracks": float(after.max() - after.min()),
        "final_error_tracks": float(pos[-1] - target),
    }


def _case(
    models: list[DiscreteModel], u: Array, target: float, dt: float
) -> tuple[dict[str, Any], Array]:
    ys = [_simulate(m, u) for m in models]
    nominal = _metrics(ys[0], u.size, target, dt)
    worst = [_metrics(y, u.size, target, dt) for y in ys]
    out: dict[str, Any] = {
        "samples": int(u.size),
        "command_ms": u.size * dt * 1e3,
        "settle_ms": nominal["settle_ms"],
        "residual_pp_tracks": nominal["residual_pp_tracks"],
        "peak_current": float(np.max(np.abs(u))),
        "peak_velocity": float(np.max(np.abs(ys[0][:, 1]))),
        "worst_settle_ms": max(w["settle_ms"] for w in worst),
        "worst_residual_pp_tracks": max(w["residual_pp_tracks"] for w in worst),
    }
    return out, ys[0]


def _lp_bound(
    model: DiscreteModel, target: float, *, u_max: float, v_max: float
) -> tuple[int, Array]:
    """Minimum settle sample of the flexible plant: the open-loop case of :func:`seek.seek`.

    ``|u| <= u_max``, ``|v[k]| <= v_max`` on the rigid-body velocity output
    and ``|y[k] - target| <= BAND`` from ``k*`` on; returns ``k*`` and the
    input over the control horizon (zero after it).  The control horizon
    (360 samples) leaves the command free well past the ~290-sample minimum,
    so the bound does not depend on it.
    """
    G = model.select(outputs=[0])
    res = seek(
        ClosedLoop.from_plant(G),
        target,
        BAND,
        u_max=u_max,
        output_bounds={"velocity": (model.C[1], -v_max, v_max)},
        control_horizon=360,
        horizon=700,
    )
    if not res.feasible or res.k_star is None:
        msg = f"zhou2005 LP bound: no feasible seek ({res.diagnosis})"
        raise RuntimeError(msg)
    return int(res.k_star), np.asarray(res.u[: res.control_horizon])


def _filters(dt: float, f1: float, z1: float, f2: float, z2: float) -> dict[str, ShapeFilter]:
    return {
        "zv": convolve(zv(f1, z1, dt=dt), zv(f2, z2, dt=dt)),
        "zvd": convolve(zvd(f1, z1, dt=dt), zvd(f2, z2, dt=dt)),
        # the damped EI fit stops at zeta 0.4: mode 1 (zeta 0.7) gets a ZVD
        "ei": convolve(zvd(f1, z1, dt=dt), ei(f2, z2, 0.05, dt=dt)),
        "si": convolve(si(f1, z1, 0.05, 0.2, dt=dt), si(f2, z2, 0.05, 0.2, dt=dt)),
        "rect": convolve(rect(f1, z1, dt=dt), rect(f2, z2, dt=dt)),
    }


def _plot_series(
    path: Path,
    t_ms: Array,
    ys: list[tuple[Array, str]],
    title: str,
    ylabel: str,
    ylim: tuple[float, float] | None = None,
    step: bool = False,
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.4))
    for y, label in ys:
        if step:
            ax.step(t_ms[: y.size], y, where="post", label=label)
        else:
            ax.plot(t_ms[: y.size], y, label=label)
    ax.set(xlabel="time (ms)", ylabel=ylabel, title=title)
    if ylim is not None:
        ax.set_ylim(*ylim)
    if len(ys) > 1:
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=100)


def run(out: Path, *, quick: bool = False) -> dict[str, Any]:
    """Run the zhou2005 study; write PNG figures and CSV data into ``out``.

    Parameters
    ----------
    out : Path
        Output directory (created).
    quick : bool
        Skip the LP bound, the long seek and the SI filters (tests).

    Returns
    -------
    dict
        The summary (``command_samples``, ``command_ms``, ``cases``, ``beyond``,
        ``bound``, ``figures``, ``claims``).

    Examples
    --------
    >>> import tempfile
    >>> s = run(Path(tempfile.mkdtemp()), quick=True)  # doctest: +SKIP
    >>> s["command_samples"]  # doctest: +SKIP
    279
    """
    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plant = get_plant("zhou2005")
    dt = plant.dt
    K = plant.limits["accel_gain"]
    u_max, v_max = plant.limits["u_max"], plant.limits["v_max"]
    (w1, z1), (w2, z2) = [
        (plant.extras["mode_omegas"][i], plant.extras["mode_zetas"][i]) for i in (0, 1)
    ]
    f1, f2 = w1 / (2 * math.pi), w2 / (2 * math.pi)
    models = [_model(dt, plant.discrete(i)) for i in range(plant.n_variants)]

    def profile(dist: float, method: Method) -> Profile:
        # samples units at Ts: Kb = K/Ts^2 with Ka = K keeps v in tracks/sample
        return time_optimal_profile(
            dist, u_max, v_max, gain=K / dt**2, dt=dt, velocity_gain=K, method=method
        )

    base = profile(DISTANCE, "zhou2005")
    r1 = rect(f1, z1, dt=dt)
    r2 = rect(f2, z2, dt=dt)
    r12 = convolve(r1, r2)
    u_to = base.u
    u_1 = np.convolve(base.u, r1.taps)
    u_12 = np.convolve(base.u, r12.taps)
    cases: dict[str, Any] = {}
    sims: dict[str, Array] = {}
    for name, u in (("time_optimal", u_to), ("shaped_mode1", u_1), ("shaped_modes12", u_12)):
        cases[name], sims[name] = _case(models, u, DISTANCE, dt)
    cases["time_optimal"].update({"m1": base.m1, "n1": base.n1, "alpha": base.alpha})

    long_seek: dict[str, Any] | None = None
    if not quick:
        lb = profile(LONG_DISTANCE, "zhou2005")
        lo_to, _ = _case(models, lb.u, LONG_DISTANCE, dt)
        lo_12, _ = _case(models, np.convolve(lb.u, r12.taps), LONG_DISTANCE, dt)
        long_seek = {
            "distance": LONG_DISTANCE,
            "m1": lb.m1,
            "n1": lb.n1,
            "alpha": lb.alpha,
            "time_optimal": lo_to,
            "shaped_modes12": lo_12,
        }

    # ---- LP bound for the flexible plant
    bound: dict[str, Any] | None = None
    if not quick:
        t0 = time.perf_counter()
        k_b, u_b = _lp_bound(models[0], DISTANCE, u_max=u_max, v_max=v_max)
        yb = _simulate(models[0], u_b, tail=TAIL)
        mb = _metrics(yb, u_b.size, DISTANCE, dt, band=BAND * (1 + 1e-6))
        bound = {
            "settle_samples": k_b,
            "settle_ms": k_b * dt * 1e3,
            "simulated_settle_samples": mb["settle_samples"],
            "solve_s": time.perf_counter() - t0,
            "method": "servoshape.seek open-loop LP (DAQP search, certified k*-1)",
        }

    # ---- beyond the paper
    opt = profile(DISTANCE, "optimal")
    fams = _filters(dt, f1, z1, f2, z2)
    if quick:
        fams = {k: v for k, v in fams.items() if k in ("zv", "zvd", "rect")}
    rows: list[dict[str, Any]] = []
    for pname, prof in (("zhou2005", base), ("optimal", opt)):
        plain, _ = _case(models, prof.u, DISTANCE, dt)
        entries = [("none", prof.u, "")]
        entries += [(fn, np.convolve(prof.u, fl.taps), fl.name) for fn, fl in fams.items()]
        for fname, u, desc in entries:
            c = plain if fname == "none" else _case(models, u, DISTANCE, dt)[0]
            rows.append(
                {
                    "method": f"{pname}+{fname}" if fname != "none" else pname,
                    "filters": desc,
                    "samples": c["samples"],
                    "settle_ms": c["settle_ms"],
                    "ratio_to_bound": None
                    if bound is None
                    else c["settle_ms"] / bound["settle_ms"],
                    "residual_pp_tracks": c["residual_pp_tracks"],
                    "worst_settle_ms": c["worst_settle_ms"],
                    "worst_residual_pp_tracks": c["worst_residual_pp_tracks"],
                    "peak_current": c["peak_current"],
                }
            )

    # ---- data
    t_ms = np.arange(u_to.size + TAIL) * dt * 1e3
    export_arrays(
        out / "time_optimal.csv",
        {
            "t_ms": t_ms,
            "u": u_to,
            "velocity": sims["time_optimal"][:, 1],
            "position": sims["time_optimal"][:, 0],
        },
    )
    for name, u in (("shaped_mode1", u_1), ("shaped_modes12", u_12)):
        tt = np.arange(u.size + TAIL) * dt * 1e3
        export_arrays(
            out / f"{name}.csv",
            {"t_ms": tt, "u": u, "velocity": sims[name][:, 1], "position": sims[name][:, 0]},
        )
    export_arrays(
        out / "filters.csv",
        {
            "k": np.arange(r12.samples),
            "rect_mode1": r1.taps,
            "rect_mode2": r2.taps,
            "rect_modes12": r12.taps,
        },
    )
    cols = [
        "method",
        "filters",
        "samples",
        "settle_ms",
        "ratio_to_bound",
        "residual_pp_tracks",
        "worst_settle_ms",
        "worst_residual_pp_tracks",
        "peak_current",
    ]
    with atomic_open(out / "beyond.csv", "w") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(cols)
        for r in rows:
            w.writerow(["" if r[c] is None else r[c] for c in cols])

    # ---- figures (one per paper figure)
    figs: list[dict[str, str]] = []

    def fig(name: str, caption: str) -> None:
        figs.append({"file": name, "caption": caption})

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fgrid = np.logspace(2, math.log10(0.5 / dt), 600)
    H = np.ones(fgrid.size, dtype=complex)
    for w, z in zip(plant.extras["mode_omegas"], plant.extras["mode_zetas"]):
        s = 2j * np.pi * fgrid
        H *= w * w / (s * s + 2 * z * w * s + w * w)
    f7, ax = plt.subplots(figsize=(6.4, 3.4))
    ax.semilogx(fgrid, 20 * np.log10(np.abs(H)))
    ax.set(xlabel="frequency (Hz)", ylabel="|R| (dB)", title="Fig. 7: resonance structure R(s)")
    ax.grid(alpha=0.3)
    f7.tight_layout()
    save_figure(f7, out / "fig07_resonance.png", dpi=100)
    fig("fig07_resonance.png", "Bode magnitude of the substitute R(s) (5 modes)")

    spec: list[tuple[str, str, Array, str, str, tuple[float, float] | None, bool]] = []
    for label, key, u, n0 in (
        ("time-optimal", "time_optimal", u_to, 8),
        ("mode-1 shaped", "shaped_mode1", u_1, 13),
        ("modes-1+2 shaped", "shaped_modes12", u_12, 18),
    ):
        y = sims[key]
        spec.append(
            (
                f"fig{n0:02d}_{key}_current.png",
                f"Fig. {n0}: {label} current command",
                u,
                "current (A)",
                "",
                None,
                True,
            )
        )
        if n0 == 8:
            spec.append(
                (
                    "fig09_time_optimal_velocity.png",
                    "Fig. 9: velocity, time-optimal",
                    y[:, 1],
                    "velocity (tracks/sample)",
                    "",
                    None,
                    False,
                )
            )
            spec.append(
                (
                    "fig10_time_optimal_position.png",
                    "Fig. 10: position, time-optimal",
                    y[:, 0],
                    "position (tracks)",
                    "",
                    None,
                    False,
                )
            )
            spec.append(
                (
                    "fig11_time_optimal_near_target.png",
                    "Fig. 11: position near the target, time-optimal",
                    y[:, 0] - DISTANCE,
                    "position - target (tracks)",
                    "",
                    (-0.5, 0.5),
                    False,
                )
            )
        else:
            spec.append(
                (
                    f"fig{n0 + 1:02d}_{key}_velocity.png",
                    f"Fig. {n0 + 1}: velocity, {label}",
                    y[:, 1],
                    "velocity (tracks/sample)",
                    "",
                    None,
                    False,
                )
            )
            spec.append(
                (
                    f"fig{n0 + 2:02d}_{key}_near_target.png",
                    f"Fig. {n0 + 2}: position near the target, {label}",
                    y[:, 0] - DISTANCE,
                    "position - target (tracks)",
                    "",
                    (-0.5, 0.5),
                    False,
                )
            )
    for fname, caption, y, ylabel, _, ylim, step in spec:
        _plot_series(
            out / fname,
            t_ms if y.size <= t_ms.size else np.arange(y.size) * dt * 1e3,
            [(y, "")],
            caption,
            ylabel,
            ylim,
            step,
        )
        fig(fname, caption)
    for fname, caption, fl in (
        ("fig12_rect_mode1.png", "Fig. 12: rectangle filter, mode 1", r1),
        ("fig16_rect_mode2.png", "Fig. 16: rectangle filter, mode 2", r2),
        ("fig17_rect_modes12.png", "Fig. 17: combined filter, modes 1+2", r12),
    ):
        _plot_series(
            out / fname,
            np.arange(fl.samples) * dt * 1e3,
            [(fl.taps, "")],
            caption,
            "tap",
            None,
            True,
        )
        fig(fname, caption)
    # beyond: near-target responses of the families
    fb, ax = plt.subplots(figsize=(6.8, 3.8))
    for fn, fl in fams.items():
        u = np.convolve(base.u, fl.taps)
        y = _simulate(models[0], u, tail=400)
        ax.plot(np.arange(y.shape[0]) * dt * 1e3, y[:, 0] - DISTANCE, label=fn)
    yt = sims["time_optimal"][:, 0]
    ax.plot(np.arange(yt.size) * dt * 1e3, yt - DISTANCE, "k:", label="time-optimal")
    ax.axhline(BAND, color="r", lw=0.6)
    ax.axhline(-BAND, color="r", lw=0.6)
    if bound is not None:
        ax.axvline(bound["settle_ms"], color="0.4", ls="--", lw=0.8, label="LP bound")
    ax.set(
        xlim=(4.0, 10.0),
        ylim=(-0.5, 0.5),
        xlabel="time (ms)",
        ylabel="position - target (tracks)",
        title="Beyond: shaped seeks near the target",
    )
    ax.legend(fontsize=7, ncol=3)
    fb.tight_layout()
    save_figure(fb, out / "beyond_near_target.png", dpi=100)
    fig("beyond_near_target.png", "Near-target position for each filter family (zhou2005 profile)")

    c_to, c_1, c_12 = cases["time_optimal"], cases["shaped_mode1"], cases["shaped_modes12"]
    claims = [
        {
            "claim": "time-optimal command length",
            "paper": "5.6 ms",
            "ours": f"{base.samples} samples = {base.samples * dt * 1e3:.2f} ms",
            "plant": "zhou2005",
            # 279 samples at Ts = 20 us is the paper's 5.6 ms to its printed precision
            "ok": abs(base.samples * dt * 1e3 - 5.6) < 0.05,
        },
        {
            "claim": "m1, n1",
            "paper": "eq. (4), (13)",
            "ours": f"m1={base.m1}, n1={base.n1}",
            "plant": "zhou2005",
            "ok": (base.m1, base.n1) == (76, 127),
        },
        {
            "claim": "mode-1 rectangle filter removes mode-1 residual, mode 2 remains",
            "paper": "Fig. 15",
            "ours": f"residual {c_to['residual_pp_tracks']:.3g} -> {c_1['residual_pp_tracks']:.3g} "
            "tracks p-p",
            "plant": "zhou2005",
            "ok": c_1["residual_pp_tracks"] < 0.1 * c_to["residual_pp_tracks"],
        },
        {
            "claim": "modes-1+2 filter suppresses the residual (incl. unmodelled modes)",
            "paper": "Fig. 20",
            "ours": (
                f"{c_12['residual_pp_tracks']:.3g} tracks p-p, settle {c_12['settle_ms']:.2f} ms"
            ),
            "plant": "zhou2005",
            "ok": c_12["residual_pp_tracks"] < min(0.1, 0.1 * c_1["residual_pp_tracks"]),
        },
    ]
    summary: dict[str, Any] = {
        "command_samples": base.samples,
        "command_ms": base.samples * dt * 1e3,
        "m1": base.m1,
        "n1": base.n1,
        "alpha": base.alpha,
        "optimal_samples": opt.samples,
        "cases": cases,
        "long_seek": long_seek,
        "bound": bound,
        "beyond": rows,
        "figures": figs,
        "claims": claims,
        "quick": quick,
        "runtime_s": time.perf_counter() - t_start,
    }
    return summary
