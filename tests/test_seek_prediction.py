"""Tests of servoshape.seek.prediction: Psi, Omega, Delta of eq. (10)-(13)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from servoshape.errors import ParameterError
from servoshape.lti import DiscreteModel
from servoshape.seek import ClosedLoop, prediction, reference_rate_matrix


def _loop(seed: int) -> ClosedLoop:
    rng = np.random.default_rng(seed)
    n = 3
    A = rng.normal(size=(n, n))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
    G = DiscreteModel(A, rng.normal(size=(n, 1)), rng.normal(size=(1, n)), [[0.0]], 1.0)
    C = DiscreteModel([[0.5]], [[1.0]], [[0.2]], [[0.3]], 1.0)
    return ClosedLoop.from_plant(G, C)


@settings(max_examples=15, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    M=st.integers(1, 12),
    extra=st.integers(0, 15),
    x0_scale=st.floats(0.0, 2.0),
)
def test_psi_r_plus_q_equals_simulation(seed: int, M: int, extra: int, x0_scale: float) -> None:
    loop = _loop(seed)
    rng = np.random.default_rng(seed + 1)
    N = M + extra
    r = rng.normal(size=(M, loop.n_r))
    x0 = x0_scale * rng.normal(size=loop.n_states)
    rs = loop.residual(rng.normal())
    P = prediction(loop.model, N, M, r_s=rs, x0=x0)
    full = np.vstack([r, np.tile(rs, (N - M, 1))])
    sim = loop.simulate(full, x0)
    Y = np.hstack([sim["y"], sim["u"], sim["du"]]).T
    assert_allclose(P.outputs(r), Y, rtol=1e-10, atol=1e-10)
    # paper layout: time-major stacking
    assert_allclose(P.psi_stacked @ r.reshape(-1) + P.q.T.reshape(-1), Y.T.reshape(-1), atol=1e-9)


def test_markov_blocks_are_cab() -> None:
    loop = _loop(3)
    m = loop.model
    P = prediction(m, 6, 4)
    S = P.psi_stacked
    ny, nr = m.n_outputs, m.n_inputs
    # block (k, i) = C A^{k-i-1} B, diagonal D (eq. 11)
    blk = lambda k, i: S[k * ny : (k + 1) * ny, i * nr : (i + 1) * nr]  # noqa: E731
    assert_allclose(blk(0, 0), m.D)
    assert_allclose(blk(3, 1), m.C @ m.A @ m.B, atol=1e-12)
    assert_allclose(blk(5, 3), m.C @ m.A @ m.B, atol=1e-12)
    assert_allclose(blk(1, 3), np.zeros((ny, nr)))
    assert_allclose(P.omega_stacked[4 * ny : 5 * ny], m.C @ np.linalg.matrix_power(m.A, 4))


def test_delta_is_step_response_after_m() -> None:
    G = DiscreteModel([[0.5]], [[1.0]], [[1.0]], [[2.0]], dt=1.0)
    P = prediction(G, 5, 2, r_s=[1.0])
    # y(M) = D r_s, y(M+1) = D r_s + CB r_s, ... (eq. 12)
    assert_allclose(P.Delta[0], [0.0, 0.0, 2.0, 3.0, 3.5])


def test_bad_horizon() -> None:
    G = DiscreteModel([[0.5]], [[1.0]], [[1.0]], [[0.0]], dt=1.0)
    with pytest.raises(ParameterError, match="1 <= M"):
        prediction(G, 3, 5)


@pytest.mark.parametrize(("M", "nr"), [(1, 1), (3, 2), (5, 1)])
def test_e_matrix_eq28(M: int, nr: int) -> None:
    E = reference_rate_matrix(M, nr)
    r = np.arange(M * nr, dtype=float) ** 2
    dr = E @ r
    R = r.reshape(M, nr)
    assert_allclose(dr.reshape(M, nr), np.diff(R, axis=0, prepend=0.0))
