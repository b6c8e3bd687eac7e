"""Tests of servoshape.seek.seek_table: horizon policy, prove=False, warm starts."""

from __future__ import annotations

import numpy as np
import pytest

from servoshape.errors import ParameterError
from servoshape.lti import DiscreteModel
from servoshape.seek import ClosedLoop, seek, seek_table


def _loop() -> ClosedLoop:
    """Double integrator (dt = 1) with a one-sample input delay, PD controller."""
    A = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    G = DiscreteModel(A, [[0.0], [0.0], [1.0]], [[1.0, 0.0, 0.0]], [[0.0]], 1.0)
    C = DiscreteModel([[0.0]], [[1.0]], [[-0.2]], [[0.22]], 1.0)
    return ClosedLoop.from_plant(G, C, references="r1")


LENGTHS = [1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 20.0, 30.0, 45.0, 60.0]
OPTS = {"u_max": 1.0}


@pytest.fixture(scope="module")
def proven() -> object:
    return seek_table(_loop(), LENGTHS, 0.1, control_horizon=10, grow=True, **OPTS)


def test_proven_table_equals_independent_seeks(proven: object) -> None:
    tab = proven
    loop = _loop()
    for i, t in enumerate(LENGTHS):
        ref = seek(
            loop,
            t,
            0.1,
            horizon=int(tab.horizons[i]),  # type: ignore[attr-defined]
            control_horizon=int(tab.control_horizons[i]),  # type: ignore[attr-defined]
            objective="feasible",
            **OPTS,  # type: ignore[arg-type]
        )
        assert tab.k_star[i] == ref.k_star, t  # type: ignore[attr-defined]
        assert ref.k_star_minimal is True
        assert tab.k_star_minimal[i] is True  # type: ignore[attr-defined]
        assert tab.evidence[i] in ("proof", "bottom")  # type: ignore[attr-defined]
    assert bool(np.all(tab.minimal))  # type: ignore[attr-defined]


def test_horizon_policy_grows_so_every_length_is_feasible(proven: object) -> None:
    tab = proven
    assert tab.feasible_count == len(LENGTHS)  # type: ignore[attr-defined]
    M = tab.control_horizons  # type: ignore[attr-defined]
    assert M[0] == 10
    assert M[-1] > 10  # the longest seeks need more than the first horizon
    assert bool(np.all(np.diff(M) >= 0))
    # grown in steps (x1.5 at least): few rebuilds, and the horizon covers k*
    assert tab.rebuilds == len(np.unique(M))  # type: ignore[attr-defined]
    assert tab.rebuilds <= 5  # type: ignore[attr-defined]
    assert bool(np.all(tab.k_star <= M))  # type: ignore[attr-defined]
    # the same lengths with the first horizon fixed: the long ones do not fit
    fixed = seek_table(_loop(), LENGTHS, 0.1, control_horizon=10, horizon=30, **OPTS)
    assert fixed.feasible_count < len(LENGTHS)
    assert bool(np.all(fixed.control_horizons == 10))


def test_unproven_table_gives_feasible_references(proven: object) -> None:
    fast = seek_table(_loop(), LENGTHS, 0.1, control_horizon=10, grow=True, prove=False, **OPTS)
    tab = proven
    loop = _loop()
    assert fast.proofs == 0
    assert fast.feasible_count == len(LENGTHS)
    assert bool(np.all(fast.control_horizons == tab.control_horizons))  # type: ignore[attr-defined]
    for i, t in enumerate(LENGTHS):
        assert fast.k_star[i] >= tab.k_star[i]  # type: ignore[attr-defined]
        assert fast.evidence[i] in ("rejected", "bottom")
        assert fast.k_star_minimal[i] is (True if fast.evidence[i] == "bottom" else None)
        # re-simulated: r, then the residual r_s, stays in the band from k* on, |u| <= 1
        R = fast.r[i]
        tail = np.tile(loop.residual(t), (200, 1))
        sim = loop.simulate(np.vstack([R, tail]))
        k = int(fast.k_star[i])
        assert np.max(np.abs(sim["y"][k:, 0] - t)) <= 0.1 + 1e-6
        assert np.max(np.abs(sim["u"][:, 0])) <= 1.0 + 1e-6


def test_energy_and_unsorted_lengths() -> None:
    loop = _loop()
    lengths = [12.0, 3.0, 8.0]
    tab = seek_table(loop, lengths, 0.1, control_horizon=20, horizon=60, **OPTS)
    for i, t in enumerate(lengths):
        ref = seek(loop, t, 0.1, control_horizon=20, horizon=60, **OPTS)  # type: ignore[arg-type]
        assert tab.k_star[i] == ref.k_star
        np.testing.assert_allclose(tab.energy[i], ref.energy, rtol=1e-6)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"control_horizon": 0}, "control_horizon must be >= 1"),
        ({"control_horizon": 20, "horizon": 10}, "horizon N=10 must be >= control_horizon"),
        ({"margin": -1}, "margin must be an integer >= 0"),
        ({"bogus": 1.0}, "unknown options"),
    ],
)
def test_bad_options(kw: dict[str, object], match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        seek_table(_loop(), [1.0], 0.1, u_max=1.0, **kw)  # type: ignore[arg-type]
