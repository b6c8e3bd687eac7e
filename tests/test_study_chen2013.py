"""Tests of the Chen et al. (2013) reproduction study."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape._io import to_jsonable
from servoshape.studies import chen2013, get_study


@pytest.fixture(scope="module")
def summary(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    out = tmp_path_factory.mktemp("chen2013")
    return get_study("chen2013")(out, quick=True), out


def test_summary_contract(summary: tuple[dict[str, Any], Path]) -> None:
    s, out = summary
    json.dumps(to_jsonable(s))
    assert_allclose(s["three_sigma_before_pct"], 33.54, rtol=1e-9)
    assert [d["b0"] for d in s["designs"]] == ["1", "1+z^-1", "1-z^-2", "IIR bandpass"]
    for d in s["designs"]:
        assert set(d) >= {"b0", "three_sigma_pct", "reduction_pct", "stable_all_variants"}
        assert d["nominal_stable"] is True
        assert 0.0 < d["reduction_pct"] < 60.0
        assert_allclose(d["reduction_pct"], 100 * (1 - d["three_sigma_pct"] / 33.54), rtol=1e-9)
        # nothing causal beats the minimum-variance bound
        assert d["three_sigma_pct"] > s["mv_bound_three_sigma_pct"]
    for fig in s["figures"]:
        assert (out / fig["file"]).stat().st_size > 1000
    assert (out / "table2.csv").read_text().count("\n") == 5
    assert {"claim", "paper", "ours", "plant"} <= set(s["claims"][0])


def test_mv_bound_consistent(summary: tuple[dict[str, Any], Path]) -> None:
    s, _ = summary
    # exact spectrum reproduces the simulated baseline variance, and the AR estimate agrees
    assert_allclose(s["mv_spectrum_total_three_sigma_pct"], 33.54, rtol=0.06)
    assert_allclose(s["mv_bound_ar_three_sigma_pct"], s["mv_bound_three_sigma_pct"], rtol=0.08)
    assert s["mv_bound_three_sigma_pct"] < s["three_sigma_before_pct"]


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
