"""Tests of the model layer: exact ZOH with delay, lifting, modal form, interop."""

from __future__ import annotations

import control
import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal

from servoshape.errors import DimensionError, ParameterError
from servoshape.lti import (
    ContinuousModel,
    DiscreteModel,
    Mode,
    as_discrete,
    c2d,
    delay_line,
    lift,
    modal_form,
    modal_sum,
    series,
)


def _fine_sim(model: ContinuousModel, u: np.ndarray, dt: float, sub: int) -> np.ndarray:
    """Brute-force reference: simulate the held, delayed input on a grid dt/sub."""
    h = dt / sub
    n = model.n_states
    Phi, Gam = _zoh(model.A, model.B, h)
    x = np.zeros(n)
    y = []
    d = round(model.delay / h)
    assert abs(d * h - model.delay) < 1e-12, "choose sub so the delay is on the fine grid"
    u_fine = np.repeat(u, sub)
    u_del = np.concatenate([np.zeros(d), u_fine])[: u_fine.size]
    for k in range(u_fine.size):
        if k % sub == 0:
            y.append(model.C @ x + model.D @ np.atleast_1d(u_del[k]))
        x = Phi @ x + Gam @ np.atleast_1d(u_del[k])
    return np.array(y)[:, 0]


def _zoh(A, B, h):
    import scipy.linalg as sla

    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A * h
    M[:n, n:] = B * h
    E = sla.expm(M)
    return E[:n, :n], E[:n, n:]


@pytest.mark.parametrize(
    ("delay_samples", "sub"), [(0.0, 4), (0.25, 4), (0.264 * 0 + 0.5, 4), (1.75, 4), (2.0, 2)]
)
def test_c2d_fractional_delay_matches_fine_simulation(delay_samples, sub, rng):
    dt = 1e-4
    P = modal_sum(
        3e7,
        [Mode(0.0, 0.0, 1.0), Mode(2000.0, 0.02, -1.0), Mode(700.0, 0.1, 0.3)],
        delay=delay_samples * dt,
    )
    G = c2d(P, dt)
    u = rng.standard_normal(40)
    y_ref = _fine_sim(P, u, dt, sub)
    y = signal.dlsim((G.A, G.B, G.C, G.D, dt), u)[1][:, 0]
    assert_allclose(y, y_ref, rtol=1e-9, atol=1e-9 * np.max(np.abs(y_ref)))


def test_c2d_matches_python_control_without_delay():
    P = modal_sum(1e6, [Mode(0.0, 0.0, 1.0), Mode(4100.0, 0.02, -1.0)])
    G = c2d(P, 1 / 26400)
    ref = control.c2d(control.ss(P.A, P.B, P.C, P.D), 1 / 26400, "zoh")
    f = np.linspace(10, 13000, 50)
    H_ref = np.array([complex(ref(np.exp(2j * np.pi * fi / 26400))) for fi in f])
    assert_allclose(G.freqresp(f)[:, 0, 0], H_ref, rtol=1e-9)


def test_modal_sum_dc_gain_and_frequency_response():
    modes = [Mode(90.0, 0.5, 1.0), Mode(4100.0, 0.02, -1.0)]
    P = modal_sum(3.7e9, modes)
    s = 2j * np.pi * np.array([50.0, 1000.0, 4100.0])
    ref = sum(3.7e9 * m.residue / (s**2 + 2 * m.zeta * m.omega * s + m.omega**2) for m in modes)
    assert_allclose(P.freqresp([50.0, 1000.0, 4100.0])[:, 0, 0], ref, rtol=1e-12)


def test_modal_sum_with_s_residue():
    m = Mode(9000.0, 0.005, 0.1642 * 2 * np.pi * 9000.0, residue_s=0.0273)
    P = modal_sum(2 * np.pi * 9000.0, [m])
    s = 2j * np.pi * 3000.0
    w = m.omega
    ref = w * (0.0273 * s + 0.1642 * w) / (s**2 + 2 * 0.005 * w * s + w**2)
    assert_allclose(P.freqresp([3000.0])[0, 0, 0], ref, rtol=1e-12)


def test_continuous_delay_in_frequency_response():
    P = modal_sum(1.0, [Mode(0.0, 0.0, 1.0)], delay=1e-5)
    f = 1000.0
    s = 2j * np.pi * f
    assert_allclose(P.freqresp([f])[0, 0, 0], np.exp(-s * 1e-5) / s**2, rtol=1e-12)


def test_discrete_frequency_response_with_delay_matches_exact_formula():
    # pure integrator 1/s with delay tau: exact sampled tf known in closed form
    dt, tau = 1.0, 0.3
    P = ContinuousModel([[0.0]], [[1.0]], [[1.0]], [[0.0]], delay=tau)
    G = c2d(P, dt)
    z = np.exp(2j * np.pi * 0.1)
    ref = ((dt - tau) * z + tau) / (z * (z - 1))  # modified z-transform of the delayed integrator
    assert_allclose(G.freqresp([0.1])[0, 0, 0], ref, rtol=1e-12)


def test_markov_by_recurrence_equals_powers(rng):
    A = rng.standard_normal((4, 4)) * 0.3
    G = DiscreteModel(
        A,
        rng.standard_normal((4, 2)),
        rng.standard_normal((3, 4)),
        rng.standard_normal((3, 2)),
        0.1,
    )
    h = G.markov(6)
    assert_allclose(h[0], G.D)
    for k in range(1, 6):
        assert_allclose(h[k], G.C @ np.linalg.matrix_power(A, k - 1) @ G.B, rtol=1e-12)


def test_lift_held_and_free_inputs(rng):
    A = np.diag([0.9, 0.5])
    G = DiscreteModel(
        A, rng.standard_normal((2, 2)), rng.standard_normal((1, 2)), np.zeros((1, 2)), 0.5
    )
    L = lift(G, 2, held=[0], outputs="all")
    # simulate both over 10 slow steps
    u0 = rng.standard_normal(10)
    u1 = rng.standard_normal(20)
    u_fast = np.column_stack([np.repeat(u0, 2), u1])
    y_fast = signal.dlsim((G.A, G.B, G.C, G.D, 0.5), u_fast)[1][:, 0]
    u_slow = np.column_stack([u0, u1[0::2], u1[1::2]])
    y_slow = signal.dlsim((L.A, L.B, L.C, L.D, 1.0), u_slow)[1]
    assert_allclose(y_slow[:, 0], y_fast[0::2], atol=1e-12)
    assert_allclose(y_slow[:, 1], y_fast[1::2], atol=1e-12)
    assert L.dt == 1.0


def test_modal_form_preserves_markov(rng):
    P = modal_sum(1e3, [Mode(50.0, 0.1, 1.0), Mode(200.0, 0.02, -0.5)], delay=1.3e-3)
    G = c2d(P, 1e-3)
    M = modal_form(G)
    assert_allclose(M.markov(30), G.markov(30), rtol=1e-8, atol=1e-12)
    # block diagonal: no entry outside 2x2/1x1 diagonal blocks
    off = np.abs(M.A) > 1e-12
    assert np.count_nonzero(off) <= 2 * M.n_states


def test_delay_line_and_series():
    d = delay_line(1, 3, 1.0)
    assert_allclose(d.markov(5)[:, 0, 0], [0, 0, 0, 1, 0])
    g = DiscreteModel([[0.5]], [[1.0]], [[1.0]], [[0.0]], 1.0)
    s = d.series(g)
    assert_allclose(s.markov(6)[:, 0, 0], [0, 0, 0, 0, 1, 0.5])


def test_interop_roundtrip():
    G = DiscreteModel([[0.5, 0.1], [0.0, 0.2]], [[1.0], [0.5]], [[1.0, 0.0]], [[0.1]], 1e-3)
    for obj in (G.to_control(), G.to_dlti(), (G.A, G.B, G.C, G.D, G.dt), G.to_dict()):
        H = as_discrete(obj)
        assert_allclose(H.freqresp([1.0, 100.0]), G.freqresp([1.0, 100.0]), rtol=1e-12)
        assert H.dt == G.dt
    tf = control.tf([1.0, 0.5], [1.0, -0.3, 0.02], 0.01)
    H = as_discrete(tf)
    assert_allclose(
        H.freqresp([3.0])[0, 0, 0], complex(tf(np.exp(2j * np.pi * 3 * 0.01))), rtol=1e-12
    )


def test_series_of_continuous_blocks():
    g1 = modal_sum(1.0, [Mode(10.0, 0.5, 1.0)])
    g2 = modal_sum(2.0, [Mode(0.0, 0.0, 1.0)], delay=1e-3)
    s = series(g1, g2)
    f = [3.0]
    assert_allclose(s.freqresp(f), g1.freqresp(f) * g2.freqresp(f), rtol=1e-12)
    assert s.delay == 1e-3


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dt": 0.0}, "dt must be finite and > 0"),
        ({"dt": -1.0}, "dt must be finite and > 0"),
        ({"dt": float("nan")}, "dt must be finite"),
    ],
)
def test_discrete_model_rejects_bad_dt(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        DiscreteModel([[1.0]], [[1.0]], [[1.0]], [[0.0]], **kwargs)


def test_rejects_nan_and_bad_shapes():
    with pytest.raises(ParameterError, match="A must be finite"):
        DiscreteModel([[np.nan]], [[1.0]], [[1.0]], [[0.0]], 1.0)
    with pytest.raises(DimensionError, match="B must have 2 rows"):
        DiscreteModel(np.eye(2), [[1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    with pytest.raises(ParameterError, match="delay must be >= 0"):
        modal_sum(1.0, [Mode(1.0, 0.1, 1.0)], delay=-1e-3)
    with pytest.raises(ParameterError, match="zeta must be >= 0"):
        Mode(1.0, -0.1, 1.0)
    with pytest.raises(ParameterError, match="cannot use an object"):
        as_discrete(object())


@pytest.mark.parametrize(
    ("slow", "fast", "ratio"),
    [
        (1e-4, 1e-4 / 3, 3),
        (1.0 / (7200 / 60 * 420), 1.0 / (7200 / 60 * 420) / 2, 2),  # atsumi2022 Ts, Ts/2
        (1.0 / (7200 / 60 * 220), 1.0 / (7200 / 60 * 220) / 4, 4),  # nss Ts, Ts/4
        (2e-5, 2e-5, 1),
        (1e-3, 1e-3 / (5 * (1 + 0.5e-9)), 5),  # within RATE_RTOL
    ],
)
def test_rate_ratio_accepts_integer_ratios(slow: float, fast: float, ratio: int) -> None:
    from servoshape.lti import rate_ratio

    assert rate_ratio(slow, fast) == ratio


@pytest.mark.parametrize(
    ("slow", "fast", "match"),
    [
        (
            1e-3,
            1e-3 / (5 * (1 + 5e-9)),
            r"fast dt must divide dt: dt/fast dt = 5\.0000000\d must be",
        ),
        (1.9841e-05, 9.9206e-06, "must be an integer >= 1"),  # 4-digit rounded periods
        (1e-3, 2e-3, r"= 0\.5 must be an integer >= 1"),
        (1e-3, 0.0, r"fast dt must be finite and > 0 \(s\); got 0\.0"),
    ],
)
def test_rate_ratio_refuses(slow: float, fast: float, match: str) -> None:
    from servoshape.lti import rate_ratio

    with pytest.raises(ParameterError, match=match):
        rate_ratio(slow, fast)


# ------------------------------------------------------------------ the loop kernel


def _random_model(rng: np.random.Generator, n: int, m: int, p: int, dt: float, d: float = 0.0):
    from servoshape.lti import DiscreteModel

    A = rng.normal(size=(n, n))
    A *= 0.9 / max(1e-12, float(np.max(np.abs(np.linalg.eigvals(A)))))
    return DiscreteModel(
        A, rng.normal(size=(n, m)), rng.normal(size=(p, n)), d * rng.normal(size=(p, m)), dt
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_feedback_matches_python_control(seed: int) -> None:
    import control

    from servoshape.lti import feedback

    rng = np.random.default_rng(seed)
    G = _random_model(rng, 4, 1, 1, 1e-3, d=0.3)
    K = _random_model(rng, 2, 1, 1, 1e-3, d=0.5)
    ours = feedback(G, K)
    ref = control.feedback(G.to_control() * K.to_control(), 1)
    f = np.array([1.0, 30.0, 170.0, 420.0])
    # magnitude and phase: the response's `.complex` is python-control >= 0.10.2 only
    mag, phase, _ = control.frequency_response(ref, 2 * np.pi * f)
    # both are exact state-space algebra on well-conditioned random models
    assert_allclose(ours.freqresp(f)[:, 0, 0], mag * np.exp(1j * phase), rtol=1e-8)


def test_interconnect_refuses_an_ill_posed_loop() -> None:
    from servoshape.lti import DiscreteModel, feedback

    static = DiscreteModel(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[1.0]], 1.0)
    # u = -(y), y = u: I + D_G D_K = 1 - 1 = 0 with K = -1, sign -1
    neg = DiscreteModel(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[-1.0]], 1.0)
    with pytest.raises(ParameterError, match=r"not well defined: I - D M is singular"):
        feedback(static, neg)


def test_interconnect_checks_shapes_and_sample_periods() -> None:
    from servoshape.lti import DiscreteModel, interconnect

    a = DiscreteModel([[0.5]], [[1.0]], [[1.0]], [[0.0]], 1.0)
    b = DiscreteModel([[0.5]], [[1.0]], [[1.0]], [[0.0]], 2.0)
    with pytest.raises(ParameterError, match="one sample period"):
        interconnect([a, b], np.zeros((2, 2)), np.zeros((2, 1)), np.zeros((1, 2)), np.zeros((1, 1)))
    with pytest.raises(DimensionError, match="M must have shape"):
        interconnect([a], np.zeros((2, 2)), np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)))
