"""Tests of the robust multi-model seek (stacked Psi of every model)."""

from __future__ import annotations

import numpy as np
import pytest

from servoshape.errors import DimensionError, ParameterError
from servoshape.lti import DiscreteModel
from servoshape.seek import ClosedLoop, robust_seek, seek


def _loop(gain: float) -> ClosedLoop:
    A = np.array([[1.0, 1.0, 0.5 * gain], [0.0, 1.0, gain], [0.0, 0.0, 0.0]])
    G = DiscreteModel(A, [[0.0], [0.0], [1.0]], [[1.0, 0.0, 0.0]], [[0.0]], 1.0)
    C = DiscreteModel([[0.0]], [[1.0]], [[-0.2]], [[0.22]], 1.0)
    return ClosedLoop.from_plant(G, C, references="r1")


GAINS = (0.8, 1.0, 1.25)
OPTS = {"u_max": 1.0, "horizon": 80, "control_horizon": 25}


@pytest.fixture(scope="module")
def designs() -> tuple[list[int], object]:
    singles = [seek(_loop(g), 10.0, 0.2, **OPTS).k_star for g in GAINS]  # type: ignore[arg-type]
    robust = robust_seek([_loop(g) for g in GAINS], 10.0, 0.2, **OPTS)  # type: ignore[arg-type]
    return singles, robust  # type: ignore[return-value]


def test_every_model_meets_the_constraints(designs: tuple[list[int], object]) -> None:
    _singles, res = designs
    assert res.feasible  # type: ignore[attr-defined]
    k = res.k_star  # type: ignore[attr-defined]
    for g, settle in zip(GAINS, res.model_settle):  # type: ignore[attr-defined]
        assert settle <= k
        loop = _loop(g)
        sim = loop.simulate(np.vstack([res.r, np.tile(loop.residual(10.0), (400, 1))]))  # type: ignore[attr-defined]
        assert np.max(np.abs(sim["u"])) <= 1.0 + 1e-6
        assert np.all(np.abs(sim["y"][k:, 0] - 10.0) <= 0.2 + 1e-6)
    assert res.worst_settle_samples == max(res.model_settle)  # type: ignore[attr-defined]
    assert res.model_y.shape == (3, 80)  # type: ignore[attr-defined]


def test_robust_kstar_not_below_any_single_model(designs: tuple[list[int], object]) -> None:
    singles, res = designs
    assert res.k_star >= max(singles)  # type: ignore[attr-defined]
    assert res.minimal_for_horizon  # type: ignore[attr-defined]


def test_nominal_design_fails_on_a_variant() -> None:
    """The point of the robust design: a nominal-only reference leaves the band elsewhere."""
    nom = seek(_loop(1.0), 10.0, 0.2, **OPTS)  # type: ignore[arg-type]
    loop = _loop(1.25)
    sim = loop.simulate(np.vstack([nom.r, np.tile(loop.residual(10.0), (400, 1))]))
    assert np.any(np.abs(sim["y"][nom.k_star :, 0] - 10.0) > 0.2)


def test_mismatched_models() -> None:
    G = DiscreteModel([[1.0]], [[1.0]], [[1.0]], [[0.0]], 1.0)
    other = ClosedLoop.from_plant(G, DiscreteModel([[0.0]], [[1.0]], [[0.0]], [[0.1]], 1.0))
    with pytest.raises(DimensionError, match="same references"):
        robust_seek([_loop(1.0), other], 1.0, 0.1, **OPTS)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="at least one loop"):
        robust_seek([], 1.0, 0.1)
