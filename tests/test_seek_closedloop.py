"""Tests of servoshape.loops.closed: eq. (1)-(9) of Boettcher et al. (2012)."""

from __future__ import annotations

import control
import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.errors import DimensionError, ParameterError
from servoshape.lti import DiscreteModel
from servoshape.seek import ClosedLoop


def _rand_model(rng: np.random.Generator, n: int, nu: int, ny: int, d: bool) -> DiscreteModel:
    A = rng.normal(size=(n, n))
    A *= 0.8 / max(1e-9, np.max(np.abs(np.linalg.eigvals(A))))
    D = rng.normal(size=(ny, nu)) if d else np.zeros((ny, nu))
    return DiscreteModel(A, rng.normal(size=(n, nu)), rng.normal(size=(ny, n)), D, 1.0)


def _eq8(G: DiscreteModel, C: DiscreteModel) -> tuple[np.ndarray, ...]:
    """The matrices of eq. (8), typed literally from the paper."""
    AG, BG, CG, DG = G.A, G.B, G.C, G.D
    AC, BC, CC, DC = C.A, C.B, C.C, C.D
    p, m = G.n_inputs, G.n_outputs
    M = np.linalg.inv(np.eye(m) + DG @ DC)
    nC, nG = C.n_states, G.n_states
    Z = np.zeros
    A = np.block(
        [
            [AC - BC @ M @ DG @ CC, -BC @ M @ CG, Z((nC, p))],
            [BG @ CC - BG @ DC @ M @ DG @ CC, AG - BG @ DC @ M @ CG, Z((nG, p))],
            [CC - DC @ M @ DG @ CC, -DC @ M @ CG, Z((p, p))],
        ]
    )
    B = np.block(
        [
            [BC - BC @ M @ DG @ DC, -BC @ M @ DG],
            [BG @ DC - BG @ DC @ M @ DG @ DC, BG - BG @ DC @ M @ DG],
            [DC - DC @ M @ DG @ DC, -DC @ M @ DG + np.eye(p)],
        ]
    )
    Cm = np.block(
        [
            [M @ DG @ CC, M @ CG, Z((m, p))],
            [CC - DC @ M @ DG @ CC, -DC @ M @ CG, Z((p, p))],
            [CC - DC @ M @ DG @ CC, -DC @ M @ CG, -np.eye(p)],
        ]
    )
    Dm = np.block(
        [
            [M @ DG @ DC, M @ DG],
            [DC - DC @ M @ DG @ DC, np.eye(p) - DC @ M @ DG],
            [DC - DC @ M @ DG @ DC, np.eye(p) - DC @ M @ DG],
        ]
    )
    return A, B, Cm, Dm


@pytest.mark.parametrize(
    ("nG", "nC", "p", "m", "dG"),
    [(3, 2, 1, 1, False), (4, 1, 1, 1, True), (4, 3, 2, 2, True), (2, 2, 2, 1, True)],
)
def test_matrices_equal_eq8(nG: int, nC: int, p: int, m: int, dG: bool) -> None:
    rng = np.random.default_rng(nG * 100 + nC * 10 + p + m)
    G = _rand_model(rng, nG, p, m, dG)
    C = _rand_model(rng, nC, m, p, True)
    loop = ClosedLoop.from_plant(G, C)
    A, B, Cm, Dm = _eq8(G, C)
    assert_allclose(loop.model.A, A, atol=1e-12)
    assert_allclose(loop.model.B, B, atol=1e-12)
    assert_allclose(loop.model.C, Cm, atol=1e-12)
    assert_allclose(loop.model.D, Dm, atol=1e-12)
    assert loop.n_r == m + p
    assert loop.n_states == nG + nC + p


def test_signals_match_loop_simulation(rng: np.random.Generator) -> None:
    """Simulate plant and controller separately and compare y_G, u_G, du_G."""
    G = _rand_model(rng, 3, 1, 1, False)
    C = _rand_model(rng, 2, 1, 1, True)
    loop = ClosedLoop.from_plant(G, C)
    K = 30
    r = rng.normal(size=(K, 2))
    xg, xc, u_prev = np.zeros(3), np.zeros(2), 0.0
    ys, us, dus = [], [], []
    for k in range(K):
        y = float((G.C @ xg)[0])  # D_G = 0
        e = r[k, 0] - y
        yc = float((C.C @ xc)[0] + C.D[0, 0] * e)
        u = yc + r[k, 1]
        ys.append(y)
        us.append(u)
        dus.append(u - u_prev)
        xg = G.A @ xg + G.B[:, 0] * u
        xc = C.A @ xc + C.B[:, 0] * e
        u_prev = u
    sim = loop.simulate(r)
    assert_allclose(sim["y"][:, 0], ys, atol=1e-10)
    assert_allclose(sim["u"][:, 0], us, atol=1e-10)
    assert_allclose(sim["du"][:, 0], dus, atol=1e-10)


def test_singular_feedthrough_is_an_error() -> None:
    G = DiscreteModel(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[1.0]], 1.0)
    C = DiscreteModel(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[-1.0]], 1.0)
    with pytest.raises(
        ParameterError, match=r"I \+ D_G D_C.*not well defined: I - D M is singular"
    ):
        ClosedLoop.from_plant(G, C)


def test_dimension_mismatch() -> None:
    G = DiscreteModel([[1.0]], [[1.0]], [[1.0]], [[0.0]], 1.0)
    C = DiscreteModel([[0.5]], [[1.0, 1.0]], [[1.0]], [[0.0, 0.0]], 1.0)
    with pytest.raises(DimensionError, match="controller C must have 1 inputs"):
        ClosedLoop.from_plant(G, C)


def test_open_loop_has_only_r2() -> None:
    G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    loop = ClosedLoop.from_plant(G)
    assert loop.n_r == 1
    assert loop.r1 == ()
    sim = loop.simulate(np.array([[1.0], [0.0], [0.0]]))
    assert_allclose(sim["y"][:, 0], [0.0, 0.5, 1.5])
    assert_allclose(sim["u"][:, 0], [1.0, 0.0, 0.0])
    assert_allclose(sim["du"][:, 0], [1.0, -1.0, 0.0])


def test_python_control_objects_accepted() -> None:
    G = control.ss([[1.0]], [[1.0]], [[1.0]], [[0.0]], 0.001)
    C = control.tf([0.2], [1.0], 0.001)
    loop = ClosedLoop.from_plant(G, C, references="r1")
    assert loop.n_r == 1
    assert_allclose(loop.model.dcgain()[0, 0], 1.0, rtol=1e-9)


def test_from_model_differencing(rng: np.random.Generator) -> None:
    T = _rand_model(rng, 4, 1, 2, True)
    loop = ClosedLoop.from_model(T, y_outputs=[0], u_outputs=[1])
    r = rng.normal(size=(20, 1))
    sim = loop.simulate(r)
    direct = T.to_dlti()
    from scipy import signal

    _, yd, _ = signal.dlsim(direct, r)
    assert_allclose(sim["y"][:, 0], yd[:, 0], atol=1e-10)
    assert_allclose(sim["u"][:, 0], yd[:, 1], atol=1e-10)
    assert_allclose(sim["du"][:, 0], np.diff(yd[:, 1], prepend=0.0), atol=1e-10)


def test_references_option() -> None:
    G = DiscreteModel([[1.0]], [[1.0]], [[1.0]], [[0.0]], 1.0)
    C = DiscreteModel(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[0.3]], 1.0)
    both = ClosedLoop.from_plant(G, C)
    r1 = ClosedLoop.from_plant(G, C, references="r1")
    assert_allclose(r1.model.B, both.model.B[:, :1])
    with pytest.raises(ParameterError, match="references must be"):
        ClosedLoop.from_plant(G, C, references="x")
