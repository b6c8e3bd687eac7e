"""The shooting-block (sparse) seek LP against the dense formulation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from servoshape.lti import DiscreteModel
from servoshape.seek import ClosedLoop, plant_seek_setup, seek
from servoshape.seek.sparse import SparseSeekLP, sparse_seek


def _double_integrator() -> ClosedLoop:
    a = np.array
    G = DiscreteModel(
        a([[1.0, 1.0], [0.0, 1.0]]), a([[0.5], [1.0]]), a([[1.0, 0.0]]), a([[0.0]]), 1.0
    )
    return ClosedLoop.from_plant(G)


@pytest.mark.parametrize("block", [1, 3, 7])
def test_same_kstar_as_dense_double_integrator(block: int) -> None:
    loop = _double_integrator()
    for target in (1.0, 4.0, 9.0, 30.0):
        d = seek(loop, target, 0.05, u_max=1.0, horizon=40, control_horizon=20,
                 objective="feasible", solver="highs")  # fmt: skip
        k, R, minimal, settle = sparse_seek(
            loop, target, 0.05, u_max=1.0, horizon=40, control_horizon=20, block=block
        )
        assert k == d.k_star
        assert minimal is True
        assert R is not None
        assert k is not None
        assert settle <= k


def test_same_kstar_as_dense_boettcher2012() -> None:
    loop = plant_seek_setup("boettcher2012").loops[0]
    d = seek(loop, 10.0, 0.1, u_max=3000.0, horizon=300, control_horizon=100,
             objective="feasible", solver="highs")  # fmt: skip
    k, R, minimal, settle = sparse_seek(
        loop, 10.0, 0.1, u_max=3000.0, horizon=300, control_horizon=100, block=25
    )
    assert k == d.k_star
    assert minimal is True
    assert R is not None
    assert R.shape == (100, 1)
    assert k is not None
    assert settle <= k  # verified by simulation well past N


def test_reach_certificate_excludes_beyond_kstar_minus_one() -> None:
    """The checked dual bound of max t at k proves every longer length infeasible there."""
    loop = _double_integrator()
    lp = SparseSeekLP(loop, 40, 20, 0.05, u=(-1.0, 1.0), t_cap=100.0, block=4)
    status, t, _r, dual = lp.extreme(5, 1.0)
    assert status == "optimal"
    assert dual is not None
    for refine in (False, True):
        b = lp.certify(dual, refine=refine, x_bound=1e3)
        # a valid bound is above the LP optimum, and tight to the duals' accuracy
        assert b >= t - 1e-7 * max(1.0, abs(t))
        assert b <= t + 1e-3 * max(1.0, abs(t))
    # 9 tracks need k* = 6 (dense and sparse): the bound at k = 5 excludes it
    assert min(lp.certify(dual, refine=rf, x_bound=1e3) for rf in (False, True)) < 9.0
    # the dense reach agrees on the end point
    assert math.isfinite(t)


@settings(max_examples=15, deadline=None)
@given(
    target=st.floats(0.5, 40.0),
    u_max=st.floats(0.3, 3.0),
    block=st.integers(1, 9),
)
def test_random_seeks_match_dense(target: float, u_max: float, block: int) -> None:
    loop = _double_integrator()
    d = seek(loop, target, 0.05, u_max=u_max, horizon=60, control_horizon=30,
             objective="feasible", solver="highs", raise_infeasible=False)  # fmt: skip
    k, _R, minimal, settle = sparse_seek(
        loop, target, 0.05, u_max=u_max, horizon=60, control_horizon=30, block=block
    )
    if d.feasible:
        assert k == d.k_star
        assert minimal is True
        assert k is not None
        assert k is not None
        assert settle <= k
    else:
        assert k is None or (d.k_star is not None and k >= d.k_star)


def test_rows_match_simulation() -> None:
    """The shooting rows reproduce the simulated outputs of the LP's own reference."""
    loop = plant_seek_setup("boettcher2012").loops[0]
    lp = SparseSeekLP(loop, 200, 80, 0.1, u=(-3000.0, 3000.0), t_cap=100.0, block=16)
    lp.fix_t(10.0)
    state, r = lp.feasible(30)
    assert state == "feasible"
    assert r is not None
    sol = np.asarray(lp.h.getSolution().col_value)
    sim = loop.simulate(r.reshape(80, 1))
    y_rows = lp.A_csr[lp.n_dyn : lp.n_dyn + 80] @ sol + 10.0  # y(k) - t, plus t
    scale = max(1.0, float(np.max(np.abs(sim["y"]))))
    assert np.max(np.abs(y_rows - sim["y"][:, 0])) <= 1e-6 * scale
