"""The atsumi2022 dual-stage loop and the benchmark's own evaluation (loops/atsumi.py)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose
from typer.testing import CliRunner

from servoshape.errors import ParameterError, UnstableError
from servoshape.loops import atsumi as al
from servoshape.loops.track_following import closed_loop_cases
from servoshape.lti import ContinuousModel, c2d, lift
from servoshape.plants import atsumi as at
from servoshape.plants import get_plant

# The public Python port (liuzd1997/PyHDDBenchmark 8c508f5, MIT), Function_simulation
# unchanged, 3 std(y_c)/Tp*100 per case (shared/reference/hdd-models.md sec. 2.6).
PORT_SIGMA3 = (13.5110, 13.1727, 14.0803, 13.1725, 12.8029, 13.6637, 13.8824, 13.5830, 14.5424)
# The port normalises the PZT DC gain through a tf conversion; these are the DC gains it
# actually gets (computed from its plant.py with control 0.9.4 / scipy 1.11.3).
PORT_PZT_DC = (0.99982917, 1.00012160, 0.99995267, 1.04982063, 1.05012768, 1.04995031)
PORT_PZT_DC += (0.94983771, 0.95011552, 0.94995504)
# servoshape's figures with the exact PZT normalisation (pinned).
OURS_SIGMA3 = (13.5098, 13.1737, 14.0799, 13.1713, 12.8038, 13.6633, 13.8812, 13.5840, 14.5420)
OURS_STROKE_NM = (14.3316, 13.7044, 14.3018, 14.5669, 13.7563, 14.4167, 14.1371, 13.6176, 14.1238)


def test_vcm_path_alone_is_the_unstable_loop() -> None:
    # The diagnosis: the generic single-path loop closes only C_dv/F_mv on the VCM.
    p = get_plant("atsumi2022")
    with pytest.raises(UnstableError, match=r"largest pole modulus 1\.1135"):
        closed_loop_cases(p, cases=[(0, 1.0)])


@pytest.mark.parametrize("case", range(1, 10))
def test_dual_stage_loop_is_stable_for_every_case(case: int) -> None:
    L = al.dual_stage_loop(at.atsumi_vcm(case), at.atsumi_pzt(case), **at.atsumi_controllers())
    rho = float(np.max(np.abs(L.poles())))
    assert 0.985 < rho < 0.995  # lightly damped 7.7-8.4 kHz VCM mode, well inside
    assert L.inputs == ("d",)
    assert L.outputs[:4] == ("u_vcm[0]", "u_vcm[1]", "u_pzt[0]", "u_pzt[1]")


def test_dual_stage_loop_rejects_a_bad_filter_period() -> None:
    c = at.atsumi_controllers()
    fm = dataclasses.replace(c["fm_vcm"], dt=at.TS / 3)
    with pytest.raises(ParameterError, match="share one period"):
        al.dual_stage_loop(at.atsumi_vcm(2), at.atsumi_pzt(2), **{**c, "fm_vcm": fm})


def test_disturbances_follow_the_matlab_streams() -> None:
    d = al.atsumi_disturbances(0.002)
    n = round(0.002 / (at.TS / 20)) + 1
    assert d.df.shape == d.dp.shape == d.w_rv.shape == (n,)
    # rng(1, 'twister'); rand - 0.5 is numpy's legacy MT19937 stream
    assert_allclose(d.w_rv[:3], np.random.RandomState(1).rand(3) - 0.5, rtol=0, atol=0)
    assert d.df[0] == 0.0
    assert d.dp[0] == 0.0
    assert_allclose(d.rro[:420], at.atsumi_rro()[: d.rro.size])
    with pytest.raises(ParameterError, match="sources keys"):
        al.atsumi_disturbances(0.002, sources={"wind": 1.0})


def _reference_run(case: int, t_sim: float, t_discard: float) -> tuple[float, float]:
    """The benchmark's per-fine-step recursion, written out directly (slow, independent)."""
    dt = at.TS / 20
    ctl = at.atsumi_controllers()
    cv, cp, fv, fp = ctl["cd_vcm"], ctl["cd_pzt"], ctl["fm_vcm"], ctl["fm_pzt"]
    Pv, Pp = c2d(at.atsumi_vcm(case), dt), c2d(at.atsumi_pzt(case), dt)
    rv = c2d(at.atsumi_rv_model(), dt)
    fan = c2d(al._fan_model(), dt)
    n = round(t_sim / dt) + 1
    w = np.random.RandomState(1).rand(n) - 0.5
    wf = np.column_stack([np.random.RandomState(k).rand(n) - 0.5 for k in range(2, 15)])
    rro = at.atsumi_rro()
    xs = {k: np.zeros(m.n_states) for k, m in (("cv", cv), ("cp", cp), ("fv", fv), ("fp", fp))}
    xv, xp = np.zeros(Pv.n_states), np.zeros(Pp.n_states)
    xr, xf = np.zeros(rv.n_states), np.zeros(fan.n_states)
    yc, yp = np.zeros(n), np.zeros(n)
    udv = udp = ucv = ucp = 0.0
    for k in range(n):
        dp = float(fan.C[0] @ xf)
        yp[k] = float(Pp.C[0] @ xp)
        yc[k] = float(Pv.C[0] @ xv) + yp[k] + dp
        if k % 20 == 0:
            e = -yc[k] + rro[(k // 20) % 420]
            udv = float(cv.C[0] @ xs["cv"] + cv.D[0, 0] * e)
            udp = float(cp.C[0] @ xs["cp"] + cp.D[0, 0] * e)
            xs["cv"] = cv.A @ xs["cv"] + cv.B[:, 0] * e
            xs["cp"] = cp.A @ xs["cp"] + cp.B[:, 0] * e
        if k % 10 == 0:
            ucv = float(fv.C[0] @ xs["fv"] + fv.D[0, 0] * udv)
            ucp = float(fp.C[0] @ xs["fp"] + fp.D[0, 0] * udp)
            xs["fv"] = fv.A @ xs["fv"] + fv.B[:, 0] * udv
            xs["fp"] = fp.A @ xs["fp"] + fp.B[:, 0] * udp
        df = float(rv.C[0] @ xr)
        xr = rv.A @ xr + rv.B[:, 0] * w[k]
        xv = Pv.A @ xv + Pv.B[:, 0] * (ucv + df)
        xp = Pp.A @ xp + Pp.B[:, 0] * ucp
        xf = fan.A @ xf + fan.B @ wf[k]
    t = dt * (np.arange(n) - 1.0)
    s = int(np.argmax(t >= t_discard))
    win = slice(s, s + round((t_sim - t_discard) / dt))
    # Simulation_trackfollow.m: 3*std(yc), MATLAB std normalises by n - 1 (ddof = 1)
    s3 = 3 * float(np.std(yc[win], ddof=1))
    return s3 / at.TRACK_PITCH * 100, float(np.max(np.abs(yp[win])))


def test_lifted_modal_run_matches_the_direct_recursion() -> None:
    # Short record: the fast exact path against the benchmark's algorithm written out.
    # Both are exact; they differ by rounding only, amplified at most by the eigenvector
    # condition number (< 1e9 accepted, ~1e4 here) -> rtol 1e-9 on a nm-size signal.
    r = al.evaluate_atsumi(cases=[3], t_sim=0.006, t_discard=0.001)
    s3, stroke = _reference_run(3, 0.006, 0.001)
    assert r.diagnostics["n_window"] == round(0.005 / (at.TS / 20))
    assert_allclose(r.three_sigma[0], s3, rtol=1e-9)
    assert_allclose(r.pzt_stroke[0], stroke, rtol=1e-9)


def test_unstable_controller_is_reported_not_simulated() -> None:
    c = at.atsumi_controllers()
    bad = c["cd_pzt"].scale_output(4.0)
    r = al.evaluate_atsumi(cases=[2], cd_pzt=bad, t_sim=0.004, t_discard=0.001)
    assert not r.stable[0]
    assert r.status == "unstable"
    assert math.isnan(r.three_sigma[0])
    assert r.worst_three_sigma == math.inf
    assert r.summary()["all_stable"] is False


def test_bad_arguments() -> None:
    with pytest.raises(ParameterError, match="benchmark case numbers"):
        al.evaluate_atsumi(cases=[10], t_sim=0.004)
    with pytest.raises(ParameterError, match="t_discard must lie"):
        al.evaluate_atsumi(cases=[2], t_sim=0.004, t_discard=0.01)


@pytest.fixture(scope="module")
def full() -> al.AtsumiEvaluation:
    return al.evaluate_atsumi()


@pytest.mark.slow
def test_benchmark_figures_pinned(full: al.AtsumiEvaluation) -> None:
    # Deterministic (fixed MATLAB streams); the run is exact up to rounding times the
    # eigenvector condition number (~1e4): 1e-6 relative is far above that and far below
    # the 1e-4 %TP printed digits.
    assert full.cases == tuple(range(1, 10))
    assert bool(np.all(full.stable))
    assert_allclose(full.three_sigma, OURS_SIGMA3, atol=6e-5)
    assert_allclose(full.pzt_stroke * 1e9, OURS_STROKE_NM, atol=6e-5)
    # Against the port: the only modelling difference is its PZT DC normalisation
    # (off by <= 1.7e-4 relative), which moves 3 sigma by <= 0.0013 %TP here.
    assert_allclose(full.three_sigma, PORT_SIGMA3, atol=0.002)
    assert full.summary()["worst"]["case"] == 9
    assert abs(full.worst_three_sigma - 14.5424) < 0.01  # the manual's worst case, ~14.5 %TP
    assert full.summary()["pzt_within_limit"] is True  # < 50 nm


@pytest.mark.slow
def test_port_normalisation_reproduces_the_port_to_its_digits() -> None:
    # With the port's own (inexact) PZT gains the figures agree to the port's 4 decimals.
    p = get_plant("atsumi2022")
    gains = dict(zip(range(1, 10), PORT_PZT_DC, strict=True))
    pv = []
    for c, P in zip(p.extras["case_numbers"], p.dual_stage.variants, strict=True):
        f = gains[c] / at.CASES[c][1]
        pv.append(ContinuousModel(P.A, P.B, P.C * f, P.D))
    assert p.dual_stage is not None
    q = dataclasses.replace(p, dual_stage=dataclasses.replace(p.dual_stage, variants=tuple(pv)))
    r = al.evaluate_atsumi(q, cases=[1, 8])
    want = [PORT_SIGMA3[0], PORT_SIGMA3[7]]
    assert_allclose(r.three_sigma, want, atol=1e-4)  # 5e-5 printing + 5e-5 rounding of gains


@pytest.mark.slow
def test_cli_simulate_atsumi_json(
    full: al.AtsumiEvaluation, monkeypatch: pytest.MonkeyPatch
) -> None:
    from servoshape.cli import app

    seen: list[object] = []

    def once(plant: object) -> al.AtsumiEvaluation:  # the module's full run, not a second one
        seen.append(plant)
        return full

    monkeypatch.setattr(al, "evaluate_atsumi", once)
    out = CliRunner().invoke(app, ["simulate", "atsumi2022", "--json"])
    assert seen == [get_plant("atsumi2022")]
    assert out.exit_code == 0, out.output
    data = json.loads(out.output)
    assert data["plant"] == "atsumi2022"
    assert data["all_stable"] is True
    assert [row["case"] for row in data["cases"]] == list(range(1, 10))
    got = [row["three_sigma_pct"] for row in data["cases"]]
    assert_allclose(got, OURS_SIGMA3, atol=6e-5)


def test_addon_controller_is_chen_s_formula() -> None:
    # u = C e - v, v = Q (M (-e) - z^-m u), M = z^-m P^-1  =>  u/e = (C + Q M)/(1 - z^-m Q)
    from servoshape.loopshape import design_q, stable_inverse

    c = at.atsumi_controllers()
    Gp = lift(c["fm_pzt"].series(c2d(at.atsumi_pzt(2), at.TS / 2)), 2)
    inv = stable_inverse(Gp, 1)
    q = design_q([5850.0, 6660.0], (0.96, 0.985), 1, 1 / at.TS)
    K = al.addon_controller(c["cd_pzt"], q.to_model(), inv.model, 1)
    f = np.array([100.0, 2000.0, 5000.0, 6300.0, 8000.0, 15000.0])  # off the bands (S = 0)
    zm = np.exp(-2j * np.pi * f * at.TS)
    Cf = c["cd_pzt"].freqresp(f)[:, 0, 0]
    Qf, Mf = q.q(f), inv.freqresp(f)
    want = (Cf + Qf * Mf) / (1 - zm * Qf)
    got = K.freqresp(f)[:, 0, 0]
    # pointwise formula vs the realisation: rounding only (|1 - z^-m Q| >= 0.1 here)
    assert_allclose(got, want, rtol=1e-8)
    assert K.n_states == c["cd_pzt"].n_states + inv.model.n_states + 1 + q.to_model().n_states
    with pytest.raises(ParameterError, match="delay must be an integer >= 1"):
        al.addon_controller(c["cd_pzt"], q.to_model(), inv.model, 0)


def test_other_seed_is_another_realisation() -> None:
    a = al.atsumi_disturbances(0.002, seed=1)
    b = al.atsumi_disturbances(0.002)
    assert not np.allclose(a.w_rv, b.w_rv)
    assert_allclose(a.w_rv, np.random.RandomState([1, 1]).rand(a.w_rv.size) - 0.5, rtol=0)
    with pytest.raises(ParameterError, match="seed must be None"):
        al.atsumi_disturbances(0.002, seed=-1)


@pytest.mark.slow
def test_q_study_quick(tmp_path: Path) -> None:
    from servoshape.studies import get_study

    s = get_study("atsumi2022")(tmp_path, quick=True)
    assert s["baseline"]["all_stable"] is True
    assert s["q_filter"]["all_stable"] is True
    assert s["q_filter"]["pzt_within_limit"] is True
    # the fan peaks dominate above the servo bandwidth: the add-on must lower the worst case
    assert s["q_filter"]["three_sigma_pct"] < 0.9 * s["baseline"]["three_sigma_pct"]
    assert (tmp_path / "candidates.csv").read_text().startswith("alpha_5850,")
    assert len((tmp_path / "cases.csv").read_text().splitlines()) == 10
    # the optimised Q (servoshape.qopt on the VCM-closed PZT path) beside the grid design
    o = s["optimised_q"]
    assert o["all_stable"] is True
    assert o["pzt_within_limit"] is True
    assert o["three_sigma_pct"] < 0.9 * s["baseline"]["three_sigma_pct"]
    assert len((tmp_path / "cases.csv").read_text().splitlines()[0].split(",")) == 7


@pytest.mark.parametrize("case", [2, 7])
def test_pzt_equivalent_plant_has_the_dual_stage_poles(case: int) -> None:
    """The add-on loop on ``P_eq = P_p/(1 + P_v C_v)`` is the dual-stage loop with the add-on."""
    from servoshape.loopshape import design_q, stable_inverse
    from servoshape.plants.atsumi import TS, atsumi_controllers, atsumi_pzt, atsumi_vcm
    from servoshape.qopt import addon_closed_loop
    from servoshape.studies import atsumi2022 as st

    c = atsumi_controllers()
    inv = stable_inverse(st._pzt_path(2), 1)
    q = design_q(list(st.BANDS_HZ), (0.93, 0.975), 1, 1.0 / TS, gain=0.7).to_model()
    ours = addon_closed_loop(st.pzt_equivalent_plant(case), c["cd_pzt"], q, inv).poles()
    ctl = {**c, "cd_pzt": al.addon_controller(c["cd_pzt"], q, inv.model, 1)}
    ref = al.dual_stage_loop(atsumi_vcm(case), atsumi_pzt(case), **ctl).poles()
    assert ours.size == ref.size
    # lightly damped poles: compare the sorted moduli to the eigenvalue sensitivity of a
    # non-normal matrix of this size (a few 1e-8)
    assert_allclose(np.sort(np.abs(ours)), np.sort(np.abs(ref)), atol=1e-6)
