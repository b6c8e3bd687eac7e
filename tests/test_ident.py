"""Tests of servoshape.ident (realization-based identification from step data)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from servoshape.errors import ParameterError, UnstableError
from servoshape.ident import (
    IdentResult,
    fit_percent,
    identify_step,
    plot_freqresp,
    plot_step_fit,
    step_response,
)
from servoshape.lti import DiscreteModel

DT = 1e-3
FREQ = np.linspace(0.0, 0.5 / DT, 157)


def _random_stable(n: int, ny: int, seed: int) -> DiscreteModel:
    """A random stable modal system (pairs of complex poles, one real pole if n is odd)."""
    rng = np.random.default_rng(seed)
    blocks = []
    left = n
    while left >= 2:
        r, th = rng.uniform(0.5, 0.95), rng.uniform(0.1, 2.8)
        blocks.append(r * np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]]))
        left -= 2
    if left:
        blocks.append(np.array([[rng.uniform(-0.9, 0.9)]]))
    A = sla.block_diag(*blocks)
    return DiscreteModel(
        A, rng.normal(size=(n, 1)), rng.normal(size=(ny, n)), rng.normal(size=(ny, 1)), DT
    )


def _fr_err(a: DiscreteModel, b: DiscreteModel) -> float:
    Ha, Hb = a.freqresp(FREQ), b.freqresp(FREQ)
    return float(np.max(np.abs(Ha - Hb)) / np.max(np.abs(Hb)))


# (order, outputs, seed, step amplitude)
EXACT_CASES = [(2, 1, 0, 1.0), (4, 2, 1, 2.5), (6, 2, 2, -3.0), (8, 1, 3, 10.0), (5, 3, 4, 0.2)]


@pytest.mark.parametrize(("n", "ny", "seed", "amp"), EXACT_CASES)
@pytest.mark.parametrize("method", ["gra", "era"])
def test_exact_recovery_and_order(n: int, ny: int, seed: int, amp: float, method: str) -> None:
    G = _random_stable(n, ny, seed)
    y = step_response(G, 250, step=amp)
    res = identify_step(y, DT, step=amp, method=method)
    assert isinstance(res, IdentResult)
    assert res.order == n
    assert res.order_rule == "bic"
    assert _fr_err(res.model, G) < 1e-8
    assert_allclose(res.fit_pct, 100.0, atol=1e-6)
    assert res.stable
    assert res.balanced


@pytest.mark.parametrize("rule", ["bic", "floor", "gap"])
def test_order_selection_rules_exact(rule: str) -> None:
    G = _random_stable(6, 2, 7)
    res = identify_step(step_response(G, 300), DT, order_rule=rule)
    assert res.order == 6


def test_offset_known_and_from_pre_samples() -> None:
    G = _random_stable(4, 2, 11)
    level = np.array([1234.0, -50.0])
    y = step_response(G, 200, step=2.0) + level
    known = identify_step(y, DT, step=2.0, offset=level)
    assert _fr_err(known.model, G) < 1e-8
    assert_allclose(known.offset, level)
    pre = np.vstack([np.tile(level, (15, 1)), y])
    res = identify_step(pre, DT, step=2.0, pre=15)
    assert _fr_err(res.model, G) < 1e-8
    assert_allclose(res.offset, level, rtol=1e-12)
    assert_allclose(res.fitted, y, atol=1e-6)
    assert res.data.shape == (200, 2)
    # ignoring the offset is wrong: the constant is absorbed by D only, B is still right
    wrong = identify_step(y, DT, step=2.0)
    assert _fr_err(wrong.model, G) > 1.0


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_noise_order_and_fit(seed: int) -> None:
    G = _random_stable(6, 2, seed)
    rng = np.random.default_rng(100 + seed)
    y = step_response(G, 400, step=2.0)
    noisy = y + 1e-3 * np.std(y, axis=0) * rng.normal(size=y.shape)
    res = identify_step(noisy, DT, step=2.0)
    assert res.order == 6
    assert np.all(res.fit_pct > 99.5)
    assert np.all(res.fit_pct < 100.0)
    # the model is close to the truth (noise level 1e-3 of the response)
    assert _fr_err(res.model, G) < 0.05
    # the floor rule: singular value 6 above 3x the noise floor, value 7 below it
    assert res.singular_values[5] > 3 * res.noise_floor > res.singular_values[6]


def test_fit_decreases_with_noise() -> None:
    G = _random_stable(4, 1, 5)
    y = step_response(G, 300)
    rng = np.random.default_rng(3)
    e = rng.normal(size=y.shape) * np.std(y)
    fits = [identify_step(y + s * e, DT, order=4).fit_pct[0] for s in (0.0, 0.01, 0.1)]
    assert fits[0] > fits[1] > fits[2]
    # the fit against the noisy data is bounded by the noise share (residual ~ noise)
    assert fits[2] == pytest.approx(
        100 * (1 - 0.1 * np.linalg.norm(e) / np.linalg.norm(y - y.mean())), abs=3.0
    )


def test_cross_check_python_control_era() -> None:
    control = pytest.importorskip("control")
    G = _random_stable(6, 1, 9)
    y = step_response(G, 200)
    ours = identify_step(y, DT, order=6, method="gra")
    markov = np.concatenate([y[:1], np.diff(y, axis=0)])[:, 0]
    YY = markov.reshape(1, 1, -1)
    sys_true, _ = control.eigensys_realization(YY, 6, m=60, n=60, dt=True)
    sys_dt, _ = control.eigensys_realization(YY, 6, m=60, n=60, dt=DT)
    z = np.exp(2j * np.pi * FREQ * DT)
    h_ours = ours.model.freqresp(FREQ)[:, 0, 0]
    h_ct = np.array([complex(sys_true(zi)) for zi in z])
    assert np.max(np.abs(h_ct - h_ours)) / np.max(np.abs(h_ours)) < 1e-8
    # pitfall: dt=Ts multiplies B by Ts (unit-area impulse); dividing it out restores the model
    assert_allclose(np.asarray(sys_dt.B) / DT, np.asarray(sys_true.B), rtol=1e-9, atol=1e-12)
    wrong = np.array([complex(sys_dt(zi)) for zi in z])
    assert np.max(np.abs(wrong - h_ours)) / np.max(np.abs(h_ours)) > 0.5


def test_balanced_gramians() -> None:
    G = _random_stable(5, 2, 21)
    m = identify_step(step_response(G, 200), DT).model
    Wc = sla.solve_discrete_lyapunov(m.A, m.B @ m.B.T)
    Wo = sla.solve_discrete_lyapunov(m.A.T, m.C.T @ m.C)
    assert_allclose(Wc, Wo, atol=1e-8 * np.max(Wc))
    assert_allclose(Wc, np.diag(np.diag(Wc)), atol=1e-8 * np.max(Wc))


def _unstable() -> DiscreteModel:
    A = np.diag([1.02, 0.5])
    return DiscreteModel(A, [[1.0], [1.0]], [[1.0, 1.0]], [[0.0]], DT)


def test_unstable_report_reflect_error() -> None:
    y = step_response(_unstable(), 80)
    rep = identify_step(y, DT, order=2, stabilize="report")
    assert not rep.stable
    assert rep.reflected == 0
    assert rep.max_pole == pytest.approx(1.02, rel=1e-8)
    ref = identify_step(y, DT, order=2, stabilize="reflect")
    assert ref.stable
    assert ref.reflected == 1
    assert_allclose(np.sort(np.abs(ref.model.poles())), [0.5, 1 / 1.02], rtol=1e-6)
    with pytest.raises(UnstableError, match="unstable"):
        identify_step(y, DT, order=2, stabilize="error")


@pytest.mark.parametrize(
    ("kwargs", "data", "match"),
    [
        ({}, np.ones(5), "at least 8"),
        ({"order": 10}, np.arange(20.0), "at least"),
        ({}, np.array([0.0, 1.0, np.nan, 2.0] * 5), "finite"),
        ({"order": 10, "rows": 5}, np.arange(60.0), "too high"),
        ({"step": 0.0}, np.arange(30.0), "non-zero"),
        ({"method": "n4sid"}, np.arange(30.0), "method"),
        ({"order_rule": "aic"}, np.arange(30.0), "order_rule"),
        ({"pre": 40}, np.arange(30.0), "pre"),
        ({"order": 0}, np.arange(30.0), "order must"),
        ({"max_order": 500}, np.arange(30.0), "max_order"),
        ({}, np.zeros((3, 4, 5)), "shape"),
    ],
)
def test_errors(kwargs: dict, data: np.ndarray, match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        identify_step(data, DT, **kwargs)


def test_order_above_rank() -> None:
    G = _random_stable(2, 1, 1)
    with pytest.raises(ParameterError, match="exceeds the rank"):
        identify_step(step_response(G, 100), DT, order=6)


@given(
    y=st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=30),
    a=st.floats(0.1, 100.0),
    b=st.floats(-100.0, 100.0),
)
@settings(max_examples=50, deadline=None)
def test_fit_percent_properties(y: list[float], a: float, b: float) -> None:
    Y = np.asarray(y)
    if np.ptp(Y) < 1e-6:
        return
    assert_allclose(fit_percent(Y, Y), 100.0)
    yhat = Y[::-1]
    f1 = fit_percent(Y, yhat)
    assert_allclose(fit_percent(a * Y + b, a * yhat + b), f1, rtol=1e-9, atol=1e-6)
    assert f1[0] <= 100.0
    # the mean as the model gives exactly 0 %
    assert_allclose(fit_percent(Y, np.full_like(Y, Y.mean())), 0.0, atol=1e-9)


def test_figures(tmp_path) -> None:
    G = _random_stable(4, 2, 2)
    res = identify_step(step_response(G, 150), DT, outputs=("y", "u"))
    fig = plot_freqresp(res, G, path=tmp_path / "bode.png")
    assert len(fig.axes) == 2
    assert len(fig.axes[0].lines) == 4  # two outputs x (identified, reference)
    assert (tmp_path / "bode.png").stat().st_size > 1000
    fig2 = plot_step_fit(res, path=tmp_path / "step.png")
    assert len(fig2.axes) == 2
    assert (tmp_path / "step.png").stat().st_size > 1000
    assert res.summary()["order"] == 4


# ---- order selection and closed-loop structure on the boettcher2012 loop (noise-free truth)


def _boettcher_step(noise_scale: float, seed: int) -> tuple[DiscreteModel, np.ndarray, np.ndarray]:
    from servoshape.plants.boettcher2012 import boettcher_closed_loop

    true_cl = boettcher_closed_loop(0)
    clean = step_response(true_cl, 600, step=10.0)  # as studies/boettcher2012.py
    rng = np.random.default_rng(seed)
    noisy = clean + noise_scale * rng.normal(size=clean.shape) * np.array([0.01, 2.0])
    return true_cl, clean, noisy


@pytest.mark.parametrize(("noise_scale", "seed"), [(1.0, 2012), (10.0, 7)])
def test_auto_order_holds_on_noisy_data_against_the_noise_free_truth(
    noise_scale: float, seed: int
) -> None:
    true_cl, clean, noisy = _boettcher_step(noise_scale, seed)
    res = identify_step(noisy, true_cl.dt, step=10.0)
    fit_truth = fit_percent(clean, res.fitted)
    best_fixed = max(
        float(
            np.min(fit_percent(clean, identify_step(noisy, true_cl.dt, step=10.0, order=n).fitted))
        )
        for n in (4, 8, 12, 16, 20)
    )
    # neither the rigid-body pair (order 2) nor a noise-chasing order (24+)
    assert 3 <= res.order <= 20
    # the selected model predicts the noise-free response as well as the best fixed order
    assert float(np.min(fit_truth)) >= best_fixed - 1.0
    if noise_scale == 1.0:  # the paper's noise: the paper's order and an accurate model
        assert res.order == 12
        assert np.all(fit_truth > 99.5)


def test_dc_gain_constraints_give_a_loop_with_integral_action() -> None:
    true_cl, clean, noisy = _boettcher_step(1.0, 2012)
    free = identify_step(noisy, true_cl.dt, step=10.0, order=12, outputs=("y", "u"))
    fixed = identify_step(
        noisy, true_cl.dt, step=10.0, order=12, outputs=("y", "u"), dc_gain={"u": 0.0, "y": 1.0}
    )
    # unconstrained, noise leaves a DC current at the end of a seek; constrained it is 0
    assert abs(free.dc_gain[1]) > 1e-4
    assert_allclose(fixed.dc_gain, [1.0, 0.0], atol=1e-9)
    assert fixed.dc_constrained == ("y", "u")
    assert np.all(fit_percent(clean, fixed.fitted) > fit_percent(clean, free.fitted) - 0.5)
    # by index and as a list give the same model
    by_list = identify_step(noisy, true_cl.dt, step=10.0, order=12, dc_gain=[1.0, 0.0])
    assert_allclose(by_list.dc_gain, [1.0, 0.0], atol=1e-9)


@pytest.mark.parametrize(
    ("dc_gain", "match"),
    [
        ({"v": 0.0}, "unknown output 'v'"),
        ({5: 0.0}, "index 5"),
        ([0.0], "one entry per output"),
        ({"y0": float("nan")}, "finite"),
    ],
)
def test_dc_gain_errors(dc_gain: object, match: str) -> None:
    G = _random_stable(3, 2, 1)
    with pytest.raises(ParameterError, match=match):
        identify_step(step_response(G, 100), DT, dc_gain=dc_gain)  # type: ignore[arg-type]


@pytest.mark.parametrize("level", [0.0, 3.5, -1e6])
def test_constant_data_are_named_constant(level: float) -> None:
    with pytest.raises(ParameterError, match="y is constant"):
        identify_step(np.full((50, 2), level), DT)
