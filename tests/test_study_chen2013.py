"""Tests of the Chen et al. (2013) reproduction study."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape._io import to_jsonable
from servoshape.loopshape import AddOnLoop, RobustFamily, design_q, robust_stability
from servoshape.studies import chen2013, get_study


@pytest.fixture(scope="module")
def summary(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    out = tmp_path_factory.mktemp("chen2013")
    return get_study("chen2013")(out, quick=True), out


def test_summary_contract(summary: tuple[dict[str, Any], Path]) -> None:
    s, out = summary
    json.dumps(to_jsonable(s))
    assert_allclose(s["three_sigma_before_pct"], 33.54, rtol=1e-9)
    assert [d["b0"] for d in s["designs"][:4]] == ["1", "1+z^-1", "1-z^-2", "IIR bandpass"]
    assert s["designs"][4]["b0"] == f"robust: {s['robust']['label']}"
    for d in s["designs"]:
        assert set(d) >= {"b0", "three_sigma_pct", "reduction_pct", "stable_all_variants"}
        assert d["nominal_stable"] is True
        assert 0.0 < d["reduction_pct"] < 60.0
        assert_allclose(d["reduction_pct"], 100 * (1 - d["three_sigma_pct"] / 33.54), rtol=1e-9)
        # nothing causal beats the minimum-variance bound
        assert d["three_sigma_pct"] > s["mv_bound_three_sigma_pct"]
    for fig in s["figures"]:
        assert (out / fig["file"]).stat().st_size > 1000
    assert (out / "table2.csv").read_text().count("\n") == 6
    assert "fig12_robust_sensitivity.png" in {fig["file"] for fig in s["figures"]}
    assert {"claim", "paper", "ours", "plant"} <= set(s["claims"][0])


def test_mv_bound_consistent(summary: tuple[dict[str, Any], Path]) -> None:
    s, _ = summary
    # exact spectrum reproduces the simulated baseline variance, and the AR estimate agrees
    assert_allclose(s["mv_spectrum_total_three_sigma_pct"], 33.54, rtol=0.06)
    assert_allclose(s["mv_bound_ar_three_sigma_pct"], s["mv_bound_three_sigma_pct"], rtol=0.08)
    assert s["mv_bound_three_sigma_pct"] < s["three_sigma_before_pct"]


def test_margins_in_summary(summary: tuple[dict[str, Any], Path]) -> None:
    s, _ = summary
    mb = s["baseline"]["margins"]
    # the baseline is tuned to cross over at 1.19 kHz with about 38 deg (plants/nss_loop.py)
    assert_allclose(mb["crossover_hz"], 1190.0, rtol=1e-6)
    assert 36.0 < mb["phase_margin_deg"] < 40.0
    for d in s["designs"]:
        m = d["margins"]
        assert m["stable"] is True  # all rows are nominally stable
        assert m["peak_s_db"] >= mb["peak_s_db"]  # the waterbed never lowers the peak
        assert m["gain_margin_db"] is not None


def test_paper_facts_in_summary(summary: tuple[dict[str, Any], Path]) -> None:
    pf = summary[0]["paper_facts"]
    assert_allclose(pf["q993_low_db"], -35.0, atol=0.6)
    assert 475.0 < pf["q945_passband_hz"] < 478.0


def test_baseline_loop() -> None:
    C = chen2013.baseline_controller()
    P = chen2013.notched_plant(force=False)
    f = np.linspace(300.0, 2000.0, 3401)
    L = np.abs(P.freqresp(f)[:, 0, 0] * C.freqresp(f)[:, 0, 0])
    assert_allclose(f[np.argmax(L < 1.0)], 1190.0, atol=1.0)
    base = chen2013.nominal_loop()
    assert base.is_stable()
    inv = chen2013.hdd_inverse()
    assert (inv.method, inv.relative_degree, inv.unstable_zeros.size) == ("zpetc", 1, 2)


def test_study_uses_the_plants_baseline_loop() -> None:
    # the study re-exports the loop from plants/ (library code must not import a study)
    from servoshape.loops import nss as nss_loop

    assert chen2013.notched_plant is nss_loop.notched_plant
    assert chen2013.hdd_inverse is nss_loop.hdd_inverse


def test_three_sigma_is_metrics_sigma3(summary: tuple[dict[str, Any], Path]) -> None:
    from servoshape.metrics import sigma3

    s, _ = summary
    assert chen2013.sigma3 is sigma3
    # the baseline is scaled to the paper's 33.54 %TP with that definition (ddof = 1)
    assert_allclose(s["three_sigma_before_pct"], 33.54, rtol=1e-12)


def test_audio_pes_peaks_at_880_and_1600() -> None:
    base = chen2013.nominal_loop()
    fs = 1.0 / base.plant.dt
    filt = chen2013._audio_filters(base, fs)
    f = np.linspace(300.0, 3000.0, 27001)
    So = np.abs(base.sensitivity(f))
    zi = np.exp(-2j * np.pi * f / fs)
    for (b, a), peak in zip(filt, (880.0, 1600.0)):
        F = np.polyval(b[::-1], zi) / np.polyval(a[::-1], zi)
        assert_allclose(f[np.argmax(np.abs(F) * So)], peak, atol=0.5)


def test_eps_scheduled_loop_equals_lti(rng: np.random.Generator) -> None:
    from servoshape.sim import simulate

    n = 1500
    torque = 1e-3 * np.sin(2 * np.pi * 15.0 * np.arange(n) * 1e-3)
    noise = 0.01 * rng.standard_normal(n)
    e_sched = chen2013.eps_simulate(torque, noise, np.full(n, 15.0))
    e_fixed = chen2013.eps_simulate(torque, noise, None, fixed=15.0)
    loop = chen2013.eps_loop(15.0)
    pes = simulate(loop.closed_loop(), np.column_stack([noise, torque]))[:, 0]
    assert_allclose(e_sched, -pes, atol=1e-10)
    assert_allclose(e_fixed, e_sched, atol=0)
    assert loop.is_stable()


def test_eps_results(summary: tuple[dict[str, Any], Path]) -> None:
    eps = summary[0]["eps"]
    assert_allclose(eps["constant_speed"]["three_sigma_before"], 0.20826, rtol=1e-9)
    assert eps["constant_speed"]["reduction_pct"] > 60.0
    vs = eps["variable_speed"]
    assert vs["three_sigma_scheduled_q"] < vs["three_sigma_fixed_q"] < vs["three_sigma_before"]
    assert eps["stable"] is True


# ----------------------------------------------------------------- robust design (beyond the paper)


def _robust_q(s: dict[str, Any]) -> Any:
    r = s["robust"]
    fs = 1.0 / chen2013.notched_plant().dt
    q = design_q(
        chen2013.HDD_BANDS,
        r["alpha"],
        chen2013.HDD_DELAY,
        fs,
        b0=r["b0"],
        bandpass=r["eta"],
        gain=r["gain"],
    )
    assert_allclose(q.q_num, s["designs"][4]["q_num"], rtol=0, atol=0)  # same computation
    return q


def _case_plants() -> list[Any]:
    return [chen2013.notched_plant(v, g) for v, g in chen2013._plant().cases()]


def test_robust_row_stable_on_all_30_cases(summary: tuple[dict[str, Any], Path]) -> None:
    s, _ = summary
    row = s["designs"][4]
    assert row["stable_all_variants"] is True
    q = _robust_q(s)
    variants = _case_plants()
    assert len(variants) == 30
    loop = chen2013.nominal_loop(q)
    rc = robust_stability(loop, variants)
    assert rc.all_stable
    assert float(np.max(rc.max_pole_radius)) <= 1.0 - chen2013.ROBUST_MARGIN
    assert_allclose(rc.max_pole_radius, s["robust"]["pole_radius_per_case"], atol=1e-10)
    # the required gain margin: Q scaled by 1.5 keeps all 30 cases stable too
    q15 = design_q(q.bands_hz, q.alpha, q.delay, q.fs, b0=q.b0, bandpass=q.eta, gain=1.0)
    scale = chen2013.ROBUST_GAIN_MARGIN * q.gain
    q15 = dataclasses.replace(q15, gain=scale)
    assert all(
        AddOnLoop(Pv, loop.controller, q15, loop.inverse).is_stable(margin=1e-4) for Pv in variants
    )
    # the paper's nominal designs are not all robust (the honest finding stays)
    assert [d["stable_all_variants"] for d in s["designs"][:4]] == [False, False, False, True]


def test_robust_row_attenuates_the_bands(summary: tuple[dict[str, Any], Path]) -> None:
    s, _ = summary
    q = _robust_q(s)
    # as designed: |1 - e^{-jmw} Q| = 1 - k at both bands, and S/S_o follows with the true plant
    # tolerance: 64 eps times the largest sum the modal evaluation adds (B_bp = 1 at a band)
    peak_terms = float(np.sum(2 * np.abs(q.residues) / (1 - np.asarray(q.alpha))))
    b0_norm = float(np.prod([np.sum(np.abs(f)) for f in q.b0.factors])) if q.b0.factors else 1.0
    tol = 64 * np.finfo(float).eps * (1 + q.gain * peak_terms * b0_norm)
    assert_allclose(np.abs(q.one_minus_zmq(list(chen2013.HDD_BANDS))), 1 - q.gain, atol=tol)
    att = s["designs"][4]["attenuation_db_at_bands"]
    assert_allclose(att, 20 * np.log10(1 - q.gain), atol=1.5)
    # its resonance zeros make |Q| small where the variants move the modes
    paper = chen2013.hdd_designs()["1"]
    for f_hz in (2850.0, 4750.0, 6970.0, 13000.0):
        assert abs(q.q([f_hz])[0]) < 0.3 * abs(paper.q([f_hz])[0])
    assert 20 * np.log10(abs(q.q([6970.0])[0])) < -30.0


def test_robust_three_sigma_between_bound_and_baseline(
    summary: tuple[dict[str, Any], Path],
) -> None:
    s, _ = summary
    r = s["robust"]
    row = s["designs"][4]
    assert s["mv_bound_three_sigma_pct"] < row["three_sigma_pct"] < s["three_sigma_before_pct"]
    assert_allclose(row["three_sigma_pct"], r["three_sigma_pct"], rtol=1e-12)
    # the frequency-domain proxy used in the search predicts the simulated reductions
    for lab, d in zip(["1", "1+z^-1", "1-z^-2", "IIR bandpass"], s["designs"], strict=False):
        pc = r["proxy_check"][lab]
        assert_allclose(pc["predicted_three_sigma_pct"], d["three_sigma_pct"], rtol=0.04)
    assert_allclose(r["predicted_three_sigma"], row["three_sigma_pct"], rtol=0.04)


def test_robust_search_is_deterministic(summary: tuple[dict[str, Any], Path]) -> None:
    s, _ = summary
    base = chen2013.nominal_loop()
    fs = 1.0 / base.plant.dt
    dist = s["disturbance"]
    sig = {"sensor": dist["sensor_sigma_track"], "force": dist["force_sigma_a_per_step"]}
    filt = chen2013._audio_filters(base, fs)
    psd = chen2013._pes_psd_full(base, filt, dist["audio_scale"], sig, 1 << 15) * 1e4
    variants = _case_plants()
    # the winner of run()'s search over ROBUST_FAMILY is the best robust member of any
    # sub-family that holds it: search the family cut to its alpha and gain neighbours and
    # its eta (the full search runs once, inside the fixture) -- the same winner, to the last bit
    r = s["robust"]
    full = chen2013.ROBUST_FAMILY

    def near(values: tuple[Any, ...], v: Any) -> tuple[Any, ...]:
        i = values.index(v)
        return values[max(0, i - 1) : i + 2]

    around = dataclasses.replace(
        full,
        alphas=near(full.alphas, r["alpha"][0]),
        gains=near(full.gains, r["gain"]),
        etas=(r["eta"],),
    )
    assert 1 < around.size < full.size
    rd = chen2013.robust_design(psd, family=around, variants=variants)
    assert rd.label == r["label"]
    assert_allclose(rd.predicted_three_sigma, r["predicted_three_sigma"], rtol=0, atol=0)
    assert_allclose(rd.pole_radius, r["pole_radius_per_case"], rtol=0, atol=0)
    small = RobustFamily(
        alphas=(0.85, 0.945),
        gains=(0.7, 0.8),
        rhos=(1.0,),
        n1=(0, 2),
        n2=(0,),
        notches=((), chen2013.ROBUST_FAMILY.notches[4]),
    )
    a = chen2013.robust_design(psd, family=small, variants=variants)
    b = chen2013.robust_design(psd, family=small, variants=variants)
    assert (a.label, a.n_checked, a.n_pole_evaluations) == (
        b.label,
        b.n_checked,
        b.n_pole_evaluations,
    )
    assert_allclose(a.pole_radius, b.pole_radius, rtol=0, atol=0)


def test_no_library_module_imports_the_study() -> None:
    # the baseline loop lives in plants/nss_loop.py; library code must not import a study
    import ast

    import servoshape

    root = Path(servoshape.__file__).parent
    offenders = []
    for path in root.rglob("*.py"):
        if "studies" in path.relative_to(root).parts:
            continue
        text = path.read_text()
        if "chen2013" not in text:  # no import of it can hide in a file without the name
            continue
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.ImportFrom):
                mod = node.module or ""
                hit = "studies" in mod and (
                    "chen2013" in mod or any(a.name == "chen2013" for a in node.names)
                )
            elif isinstance(node, ast.Import):
                hit = any("studies.chen2013" in a.name for a in node.names)
            else:
                continue
            if hit:
                offenders.append(str(path.relative_to(root)))
    assert offenders == []


def test_optimised_summary_headline(summary: tuple[dict[str, Any], Path]) -> None:
    s, _ = summary
    o = s["optimised"]
    keys = {
        "three_sigma_pct",
        "worst_three_sigma_pct",
        "drawn_drives",
        "drawn_stable_fraction",
        "q_stable",
        "achievable_bound_three_sigma_pct",
        "mv_bound_converged_three_sigma_pct",
    }
    assert keys <= set(o)
    # the headline is the worst over the simulated cases, the nominal beside it
    assert o["worst_three_sigma_pct"] == max(o["case_three_sigma_pct"].values())
    assert o["worst_three_sigma_pct"] >= o["three_sigma_pct"] * (1 - 0.02)
    assert o["q_stable"] is True
    assert o["q_pole_radius"] < 1.0
    assert o["q_max_entry"] < 1e3
    assert o["drawn_drives"] == 60
    assert o["drawn_stable_fraction"] == 1.0
    assert o["stable_all_variants"] is True
    # the reachable bound with the chosen inverse: above the MV bound (same grid; the grid's
    # own error is the spread of the MV bound between the coarse and the converged grid),
    # below every design's predicted 3 sigma
    tol = abs(o["mv_bound_converged_three_sigma_pct"] - o["mv_bound_three_sigma_pct"]) + 1e-9
    assert o["achievable_bound_three_sigma_pct"] >= o["mv_bound_converged_three_sigma_pct"] - tol
    predicted = [v["predicted_three_sigma_pct"] for v in s["robust"]["proxy_check"].values()]
    assert o["achievable_bound_three_sigma_pct"] <= min([*predicted, o["predicted_three_sigma"]])


def _closed_loop_a(P: Any, C: Any, Q: Any, inv: Any) -> np.ndarray:
    """The add-on loop's state matrix built by hand, column by column from one step."""
    M, m = inv.model, inv.delay
    assert np.all(P.D == 0)
    n = [P.n_states, C.n_states, Q.n_states, M.n_states, m]
    cut = np.cumsum([0, *n])

    def step(x: np.ndarray) -> np.ndarray:
        xp, xc, xq, xm, xd = (x[cut[i] : cut[i + 1]] for i in range(5))
        y = P.C[0] @ xp
        c = C.C[0] @ xc - C.D[0, 0] * y
        ud = xd[-1]  # u delayed by m samples (shift register, newest first)
        eq = M.C[0] @ xm + M.D[0, 0] * y - ud
        v = Q.C[0] @ xq + Q.D[0, 0] * eq
        u = c - v
        return np.concatenate(
            [
                P.A @ xp + P.B[:, 0] * u,
                C.A @ xc - C.B[:, 0] * y,
                Q.A @ xq + Q.B[:, 0] * eq,
                M.A @ xm + M.B[:, 0] * y,
                np.concatenate([[u], xd[:-1]]),
            ]
        )

    N = int(cut[-1])
    return np.column_stack([step(e) for e in np.eye(N)])


def test_drawn_drive_stability_by_an_independent_eigenvalue_check() -> None:
    w = 2 * np.pi * np.arange(4096) / 4096
    oq = chen2013.optimised_design(1.0 + 0.0 * w, n_fir=2, rotations=0, robust=False)
    drives = chen2013.drawn_drives(4, seed=3)
    assert [k for k, _P in drives] == [0, 1, 2, 3]
    ev = chen2013.evaluate_optimised(oq, [], np.zeros((10, 3)), 0, n_drawn=4, seed=3)
    radii = []
    for _k, P in drives:
        A = _closed_loop_a(P, oq.controller, oq.q_model, oq.inverse)
        radii.append(float(np.max(np.abs(np.linalg.eigvals(A)))))
        assert_allclose(radii[-1], np.max(np.abs(oq.closed_loop(P).poles())), rtol=1e-9)
    assert ev["drawn_stable_fraction"] == float(np.mean(np.array(radii) < 1.0))
    assert_allclose(ev["drawn_worst_pole_radius"], max(radii), rtol=1e-9)


def test_case_radius_covers_drawn_drives() -> None:
    """The g-radius of the +-2 % / +-30 % set holds the g of drives drawn at +-1 % / +-30 %."""
    from servoshape.qopt import _loop_parts

    nfft = 1 << 12
    rad = chen2013.case_radius(nfft=nfft, joint=4)
    fs = 1.0 / chen2013.notched_plant().dt
    f = np.arange(nfft // 2 + 1) * fs / nfft
    C, inv = chen2013.baseline_controller(), chen2013.hdd_inverse()
    cache: dict[str, Any] = {}
    cases = chen2013._plant().cases()
    inside = []
    for k, P in chen2013.drawn_drives(6, seed=2):
        v, g = cases[k]
        gi = _loop_parts(chen2013.notched_plant(v, g, force=False), C, inv, f, cache=cache)[1]
        gd = _loop_parts(P, C, inv, f, cache=cache)[1]
        inside.append(np.abs(gd - gi) <= rad[k])
    assert float(np.mean(inside)) >= 0.999
