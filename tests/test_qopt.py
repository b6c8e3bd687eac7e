"""Tests of the convex (Youla-parameter) Q design."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from servoshape import OptimisedQ, optimise_q
from servoshape.errors import ParameterError
from servoshape.loopshape import (
    _fixed_part,
    assemble_loop,
    design_q,
    mv_bound_from_psd,
    predict_pes_variance,
    stable_inverse,
)
from servoshape.lti import DiscreteModel
from servoshape.qopt import (
    _loop_parts,
    _rotation,
    achievable_bound,
    addon_closed_loop,
    delta_g_disc,
    youla_sensitivity,
)

EPS = float(np.finfo(float).eps)


def _toy() -> tuple[Any, Any, Any, list[DiscreteModel], np.ndarray]:
    """First-order plant with a model error (P_hat = P without its fast pole), two variants."""
    dt = 1e-3
    P = DiscreteModel([[0.9, 0.0], [0.1, 0.3]], [[1.0], [0.0]], [[0.0, 0.7]], [[0.0]], dt)
    P_hat = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt)
    C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt)
    inv = stable_inverse(P_hat, 2)
    base = assemble_loop(P, C)
    w = 2 * np.pi * np.arange(2048) / 2048
    peak = np.abs(1 - 1.9 * math.cos(0.63) * np.exp(-1j * w) + 0.9025 * np.exp(-2j * w)) ** 2
    psd = 0.2 + 1.0 / peak
    return base, inv, P_hat, [P.scale_output(g) for g in (0.7, 1.3)], psd


def _tol(*terms: np.ndarray) -> np.ndarray:
    """Round-off allowance: a few hundred ulps of the largest term entering each value."""
    return 256 * EPS * np.max(np.abs(np.vstack(terms)), axis=0)


def test_affine_youla_sensitivity_equals_addon_loop_nss() -> None:
    from servoshape.studies import chen2013

    base = chen2013.nominal_loop()
    inv = chen2013.hdd_inverse()
    fs = 1.0 / base.plant.dt
    f = np.linspace(1.0, fs / 2, 3001)
    for q in chen2013.hdd_designs().values():
        loop = assemble_loop(base.plant, base.controller, q, inv)
        S_ref = loop.sensitivity(f)
        Q = q.q(f)
        S, R = youla_sensitivity(base, inv, Q, f)
        S0, g0 = _loop_parts(base.plant, base.controller, inv, f)
        # conditioning: S = S0 (1 - R h0) with R = Q/(1 + Q g0): relative error grows with
        # |R h0| / |1 - R h0| and |Q g0| / |1 + Q g0|
        kappa = (1 + np.abs(R * (g0 + 1))) / np.abs(1 - R * (g0 + 1)) + np.abs(Q * g0) / np.abs(
            1 + Q * g0
        )
        assert np.all(np.abs(S - S_ref) <= 1e3 * EPS * (1 + kappa) * np.abs(S_ref) + 1e-300)
        # the model error is not negligible: S is not S_o (1 - z^-m Q) (the affine form needs R)
        zm = np.exp(-2j * np.pi * f / fs * q.delay)
        assert np.max(np.abs(S0 * (1 - zm * Q) - S_ref)) > 1e-3


def test_fixed_part_is_minus_g0() -> None:
    base, inv, _P_hat, _plants, _psd = _toy()
    f = np.array([3.0, 50.0, 170.0, 420.0])
    st = _fixed_part(base.plant, base.controller, inv)
    n = st.shape[0] - 1
    F = DiscreteModel(st[:n, :n], st[:n, n:], st[n:, :n], st[n:, n:], base.plant.dt)
    _S0, g0 = _loop_parts(base.plant, base.controller, inv, f)
    Ff = F.freqresp(f)[:, 0, 0]
    assert_allclose(Ff, -g0, rtol=0, atol=float(np.max(_tol(Ff, g0))) * 10)


def test_small_case_design_is_stable_and_beats_diophantine() -> None:
    base, inv, _P_hat, plants, psd = _toy()
    fs = 1.0 / base.plant.dt
    fpk = 0.63 / (2 * np.pi) * fs
    oq = optimise_q(base, inv, plants, psd, bands_hz=[fpk], radii=[0.9, 0.95], n_fir=8, delta=0.2)
    assert isinstance(oq, OptimisedQ)
    assert oq.all_stable
    assert np.all(oq.certificate >= 0.2 - 1e-6)
    # the Diophantine design at the peak, on the same spectrum (nominal proxy)
    qd = design_q([fpk], 0.95, 2, fs, gain=0.8)
    assert predict_pes_variance(base, inv, qd, psd) > oq.predicted_variance
    assert oq.predicted_variance < oq.baseline_variance
    assert oq.unconstrained_variance <= oq.predicted_variance * (1 + 1e-9)
    assert_allclose(oq.halfplane_variance, oq.predicted_variance, rtol=1e-12)  # no rotation

    # the state-space loop with the realised Q is S_o (1 - R h0) with R from the basis
    f = np.linspace(0.5, fs / 2 - 0.5, 400)
    S_cl = oq.closed_loop(base.plant).freqresp(f)[:, 0, 0]
    S0, g0 = _loop_parts(base.plant, base.controller, inv, f)
    zm = np.exp(-2j * np.pi * f / fs * inv.delay)
    R = oq.r(f)
    S_aff = S0 * (1 - R * (g0 + zm))
    assert_allclose(S_cl, S_aff, rtol=0, atol=1e-9 * float(np.max(np.abs(S0))))
    # ... and Q = R / (1 - R g0), so the same S as eq. (2) of AddOnLoop with this Q
    Q = oq.q(f)
    assert_allclose(Q, R / (1 - R * g0), rtol=1e-9)

    # the predicted variance is the closed loop's |S/S_o|^2 weighting of the spectrum
    N = psd.size
    fk = np.arange(N // 2 + 1) * fs / N
    fk[0] = 1e-6 * fs / N
    S0k, _g = _loop_parts(base.plant, base.controller, inv, fk)
    Sk = oq.closed_loop(base.plant).freqresp(fk)[:, 0, 0]
    wts = np.full(fk.size, 2.0 / N)
    wts[0] = wts[-1] = 1.0 / N
    var = float(np.sum(wts * psd[: N // 2 + 1] * np.abs(Sk / S0k) ** 2))
    assert_allclose(var, oq.predicted_variance, rtol=1e-8)

    # every variant loop is stable by its poles, as reported
    for Pv, r in zip(plants, oq.pole_radius, strict=True):
        p = addon_closed_loop(Pv, base.controller, oq.q_model, inv).poles()
        assert_allclose(float(np.max(np.abs(p))), r, rtol=1e-12)
        assert r < 1.0
    d = oq.to_dict()
    assert d["all_stable"] is True
    assert d["n_fir"] == 8


def test_tighter_certificate_costs_variance() -> None:
    base, inv, _P_hat, plants, psd = _toy()
    fpk = 0.63 / (2 * np.pi) / base.plant.dt
    loose = optimise_q(base, inv, plants, psd, bands_hz=[fpk], radii=[0.9], n_fir=6, delta=0.1)
    tight = optimise_q(base, inv, plants, psd, bands_hz=[fpk], radii=[0.9], n_fir=6, delta=0.9)
    assert tight.predicted_variance >= loose.predicted_variance * (1 - 1e-9)
    assert np.all(tight.certificate >= 0.9 - 1e-6)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"delta": 0.0}, "delta must lie in"),
        ({"delta": 1.5}, "delta must lie in"),
        ({"n_fir": 0, "bands_hz": ()}, "empty basis"),
        ({"n_fir": -1}, "n_fir must be"),
        ({"poles": [(600.0, 0.9)]}, "0 < freq < fs/2"),
        ({"poles": [(100.0, 1.0)]}, "0 < radius < 1"),
        ({"labels": ["only one"]}, "labels: expected 2"),
        ({"q_delta": 0.0}, "q_delta must lie in"),
        ({"objective": "mean"}, "objective must be"),
        ({"worst_method": "lp"}, "worst_method must be"),
    ],
)
def test_bad_arguments(kwargs: dict[str, Any], match: str) -> None:
    base, inv, _P_hat, plants, psd = _toy()
    with pytest.raises(ParameterError, match=match):
        optimise_q(base, inv, plants, psd, **kwargs)


def test_base_must_be_baseline() -> None:
    base, inv, _P_hat, plants, psd = _toy()
    q = design_q([100.0], 0.9, 2, 1000.0)
    with pytest.raises(ParameterError, match="baseline AddOnLoop"):
        optimise_q(assemble_loop(base.plant, base.controller, q, inv), inv, plants, psd)


@pytest.mark.slow
def test_nss_design_stable_on_all_30_cases_and_beats_table2() -> None:
    from servoshape.studies import chen2013

    base = chen2013.nominal_loop()
    inv = chen2013.hdd_inverse()
    fs = 1.0 / base.plant.dt
    filt = chen2013._audio_filters(base, fs)
    sig = {"sensor": 1.5e-2, "force": 1e-4 * math.sqrt(2.0)}
    psd = chen2013._pes_psd_full(base, filt, 0.03, sig, 1 << 14) * 1e4
    bl = chen2013.notched_plant
    cases = [bl(v, g) for v in range(10) for g in (1.0, 1.1, 0.9)]
    oq = optimise_q(
        base, inv, cases, psd, bands_hz=chen2013.HDD_BANDS, radii=(0.95, 0.98), n_fir=24
    )
    assert oq.all_stable
    assert oq.pole_radius.size == 30
    for q in chen2013.hdd_designs().values():
        assert oq.predicted_variance < predict_pes_variance(base, inv, q, psd)


def test_rotated_half_planes_do_not_increase_variance_and_stop() -> None:
    base, inv, _P_hat, plants, psd = _toy()
    fpk = 0.63 / (2 * np.pi) / base.plant.dt
    kw: dict[str, Any] = {"bands_hz": [fpk], "radii": [0.9], "n_fir": 6, "delta": 0.5}
    fixed = optimise_q(base, inv, plants, psd, **kw)
    turned = optimise_q(base, inv, plants, psd, rotations=100, **kw)
    assert_allclose(turned.halfplane_variance, fixed.predicted_variance, rtol=1e-9)
    assert turned.predicted_variance <= fixed.predicted_variance * (1 + 1e-9)
    assert turned.n_rotations < 100  # the gain rule ended it
    assert turned.all_stable
    assert np.all(turned.certificate >= 0.5 - 1e-6)


@given(
    mag=st.lists(st.floats(0.1, 10.0), min_size=3, max_size=8),
    phase=st.lists(st.floats(-math.pi, math.pi), min_size=3, max_size=8),
)
def test_rotation_keeps_the_present_design_feasible(mag: list[float], phase: list[float]) -> None:
    """``Re(rot w) = |w|``: the present design meets the turned rows whenever ``|w| >= delta``."""
    n = min(len(mag), len(phase))
    w = (np.asarray(mag[:n]) * np.exp(1j * np.asarray(phase[:n])))[None, :]
    rot = _rotation(w)
    assert_allclose(np.abs(rot), 1.0, rtol=4 * EPS)
    assert_allclose((rot * w).real, np.abs(w), rtol=16 * EPS)
    assert_allclose((rot * w).imag, 0.0, atol=16 * EPS * float(np.max(np.abs(w))))


def test_sensitivity_from_youla_form_equals_closed_loop() -> None:
    base, inv, _P_hat, plants, psd = _toy()
    fpk = 0.63 / (2 * np.pi) / base.plant.dt
    oq = optimise_q(base, inv, plants, psd, bands_hz=[fpk], radii=[0.9], n_fir=6, delta=0.5)
    f = np.linspace(1.0, 499.0, 37)
    for P in (base.plant, *plants):
        S_ss = oq.closed_loop(P).freqresp(f)[:, 0, 0]
        S = oq.sensitivity(f, P)
        assert_allclose(S, S_ss, rtol=1e-9, atol=1e-12)
    assert_allclose(oq.sensitivity(f), oq.closed_loop(base.plant).freqresp(f)[:, 0, 0], rtol=1e-9)


def test_q_itself_stable_balanced_and_worst_case_is_max_over_cases() -> None:
    base, inv, _P_hat, plants, psd = _toy()
    fpk = 0.63 / (2 * np.pi) / base.plant.dt
    kw: dict[str, Any] = {"bands_hz": [fpk], "radii": [0.9], "n_fir": 6, "delta": 0.3}
    oq = optimise_q(base, inv, plants, psd, q_delta=0.2, **kw)
    # Q's own poles (independent eigenvalues of its shipped realisation) inside the circle
    assert oq.q_stable
    assert float(np.max(np.abs(np.linalg.eigvals(oq.q_model.A)))) < 1.0
    assert oq.q_certificate >= 0.2 - 1e-6
    # balanced: both Gramians equal and diagonal
    A, B, C = oq.q_model.A, oq.q_model.B, oq.q_model.C
    Wc = sla.solve_discrete_lyapunov(A, B @ B.T)
    Wo = sla.solve_discrete_lyapunov(A.T, C.T @ C)
    scale = float(np.max(np.abs(Wc)))
    assert_allclose(Wc, Wo, atol=1e-8 * scale)
    assert_allclose(Wc - np.diag(np.diag(Wc)), 0.0, atol=1e-8 * scale)
    # ... and the same Q as R / (1 - R g_0) within the reported truncation bound
    f = np.linspace(1.0, 499.0, 41)
    _S0, g0 = _loop_parts(base.plant, base.controller, inv, f)
    R = oq.r(f)
    Q_exact = R / (1 - R * g0)
    assert math.isfinite(oq.q_balance_error)  # the balanced realisation was shipped
    assert np.max(np.abs(oq.q(f) - Q_exact)) <= 1e-3 * float(np.max(np.abs(Q_exact)))
    # the case variances are each plant's own |S_i / S_o,i|^2 weighting of its spectrum
    N = psd.size
    fs = 1.0 / base.plant.dt
    fk = np.arange(N // 2 + 1) * fs / N
    fk[0] = 1e-6 * fs / N
    wts = np.full(fk.size, 2.0 / N)
    wts[0] = wts[-1] = 1.0 / N
    S0n = _loop_parts(base.plant, base.controller, inv, fk)[0]
    ref = []
    for P in plants:
        S0i = _loop_parts(P, base.controller, inv, fk)[0]
        Si = oq.closed_loop(P).freqresp(fk)[:, 0, 0]
        phi_i = psd[: N // 2 + 1] * np.abs(S0i / S0n) ** 2
        ref.append(float(np.sum(wts * phi_i * np.abs(Si / S0i) ** 2)))
    assert_allclose(oq.case_variance, ref, rtol=1e-7)
    assert oq.worst_variance == max(oq.case_variance)
    assert_allclose(oq.to_dict()["worst_predicted_three_sigma"], 3 * math.sqrt(max(ref)), rtol=1e-7)
    # the worst-case objective does not do worse on the worst case than the nominal one
    for method in ("weights", "socp"):
        ow = optimise_q(base, inv, plants, psd, objective="worst", worst_method=method, **kw)
        assert ow.worst_variance <= oq.worst_variance * (1 + 1e-9)
        assert ow.all_stable
        assert ow.q_stable


def test_achievable_bound_against_long_fir_and_mv_bound() -> None:
    """Second computation: the unconstrained optimum of a long FIR R approaches it from above."""
    base, inv, _P_hat, _plants, psd = _toy()
    bound = achievable_bound(base, inv, psd)
    mv = mv_bound_from_psd(psd, inv.delay).variance
    # the model error costs: above the minimum-variance bound
    assert bound > mv * (1 + 1e-3)
    fir = optimise_q(base, inv, [], psd, n_fir=160, q_delta=None)
    # any causal R is at least the bound, a long one nearly reaches it (grid tolerance)
    assert fir.unconstrained_variance >= bound * (1 - 1e-6)
    assert_allclose(fir.unconstrained_variance, bound, rtol=2e-3)
    # a perfect model (P_hat = P) gives the minimum-variance bound itself
    perfect = achievable_bound(base, stable_inverse(base.plant, 2), psd)
    assert_allclose(perfect, mv, rtol=1e-9)


def test_delta_g_disc_is_the_image_of_the_plant_disc() -> None:
    base, inv, _P_hat, _plants, _psd = _toy()
    f = np.array([5.0, 60.0, 170.0, 430.0])
    P0 = base.plant.freqresp(f)[:, 0, 0]
    rho = 0.3 * np.abs(P0)
    centre, rad = delta_g_disc(base.plant, base.controller, inv, f, rho)
    Cf = base.controller.freqresp(f)[:, 0, 0]
    M = inv.freqresp(f)
    zm = np.exp(-2j * np.pi * f * base.plant.dt * inv.delay)
    phi = np.linspace(0.0, 2 * np.pi, 721)[:, None]
    P = P0[None, :] + rho[None, :] * np.exp(1j * phi)
    g = (M * P - zm) / (1 + Cf * P)
    dist = np.abs(g - centre[None, :])
    # the boundary maps onto the boundary circle (Moebius maps circles to circles)
    assert_allclose(dist, np.broadcast_to(rad, dist.shape), rtol=1e-9)


def test_plant_radius_certifies_the_gain_interval() -> None:
    """Rows on the disc |P - P_0| <= 0.25 |P_0| hold every gain in [0.75, 1.25] (eigenvalues)."""
    base, inv, _P_hat, _plants, psd = _toy()
    fpk = 0.63 / (2 * np.pi) / base.plant.dt
    N = psd.size
    fk = np.arange(N // 2 + 1) / (N * base.plant.dt)
    fk[0] = 1e-6 / (N * base.plant.dt)
    rho = 0.25 * np.abs(base.plant.freqresp(fk)[:, 0, 0])
    kw: dict[str, Any] = {"bands_hz": [fpk], "radii": [0.9], "n_fir": 6, "delta": 0.2}
    oq = optimise_q(base, inv, [base.plant], psd, plant_radius=rho[None, :], **kw)
    assert oq.robust_set
    assert oq.certificate[0] >= 0.2 - 1e-6
    for gain in np.linspace(0.75, 1.25, 11):
        Pv = base.plant.scale_output(gain)
        assert float(np.max(np.abs(oq.closed_loop(Pv).poles()))) < 1.0
    with pytest.raises(ParameterError, match="one uncertainty description"):
        optimise_q(base, inv, [base.plant], psd, plant_radius=rho[None], g_radius=rho[None])
