"""The sparse (state-space) reach LP against the dense formulation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from servoshape.errors import ParameterError
from servoshape.lti import DiscreteModel
from servoshape.seek import ClosedLoop, plant_seek_setup, seek, seek_table
from servoshape.seek.sparse import (
    SparseReachLP,
    SparseScan,
    sparse_lengths,
    sparse_seek,
    sparse_supported,
)


def _pd_loop(kp: float = 0.1, kd: float = 0.4) -> ClosedLoop:
    """Double integrator (dt = 1) under a PD ``kp e + kd (e(k) - e(k-1))``: D_u != 0."""
    a = np.array
    G = DiscreteModel(
        a([[1.0, 1.0], [0.0, 1.0]]), a([[0.5], [1.0]]), a([[1.0, 0.0]]), a([[0.0]]), 1.0
    )
    K = DiscreteModel(a([[0.0]]), a([[1.0]]), a([[-kd]]), a([[kp + kd]]), 1.0)
    return ClosedLoop.from_plant(G, K, references="r1")


def test_supported_names_the_reason() -> None:
    loop = _pd_loop()
    assert sparse_supported(loop, {"u_max": 1.0}) is None
    assert sparse_supported(loop, {"r_max": 1.0}) == "r_max"
    assert sparse_supported(loop, {"y_bounds": (0, 1)}) == "y_bounds"
    G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    assert sparse_supported(ClosedLoop.from_plant(G), {}) == "marginally stable closed loop"
    with pytest.raises(ParameterError, match="pose exactly"):
        SparseReachLP(ClosedLoop.from_plant(G), 40, 20, 1.0, 0.05)


@pytest.mark.parametrize(("kp", "kd"), [(0.1, 0.4), (0.05, 0.3)])
def test_same_kstar_as_dense(kp: float, kd: float) -> None:
    loop = _pd_loop(kp, kd)
    for target in (0.5, 4.0, 9.0, 30.0, -12.0):
        d = seek(loop, target, 0.05, u_max=1.0, horizon=60, control_horizon=30,
                 objective="feasible", solver="highs")  # fmt: skip
        s = sparse_seek(loop, target, 0.05, u_max=1.0, horizon=60, control_horizon=30)
        assert s.k_star == d.k_star
        assert s.minimal is True
        assert d.minimal_for_horizon is True  # minimal for (N, M) = (60, 30)
        assert s.r.shape == (30, 1)


def test_same_kstar_as_dense_boettcher2012() -> None:
    loop = plant_seek_setup("boettcher2012").loops[0]
    for target in (10.0, -3.0):
        d = seek(loop, target, 0.1, u_max=3000.0, horizon=300, control_horizon=100,
                 objective="feasible")  # fmt: skip
        s = sparse_seek(loop, target, 0.1, u_max=3000.0, horizon=300, control_horizon=100)
        assert s.k_star == d.k_star
        assert s.minimal is True
        sim = loop.simulate(s.r)  # the reference meets the limit and settles by k*
        assert np.max(np.abs(sim["u"])) <= 3000.0 * (1 + 1e-6)


def test_certificate_bounds_every_input_and_is_tight() -> None:
    """The checked dual bound is above the LP optimum and within the duals' accuracy."""
    lp = SparseReachLP(_pd_loop(), 60, 30, 10.0, 0.05, u_max=1.0)
    for k in (3, 5, 8):
        status, tau, z, dual = lp.extreme(k, 1.0)
        assert status == "optimal"
        assert z is not None
        assert dual is not None
        b = lp.certify(dual)
        assert tau - 1e-7 <= b <= tau + 1e-6
        # the LP's own point meets the rows of the original loop (simulated)
        R = lp.reference(z)
        assert lp.check(R * (tau / tau), tau, k)


def test_lp_rows_reproduce_the_simulated_loop() -> None:
    loop = plant_seek_setup("boettcher2012").loops[0]
    lp = SparseReachLP(loop, 300, 100, 50.0, 0.1, u_max=3000.0)
    status, tau, z, _d = lp.extreme(60, 1.0)
    assert status == "optimal"
    assert z is not None
    R = lp.reference(z)
    sim = loop.simulate(R * lp.T)
    u_lp = z[: lp.nv] * lp.T
    scale = 3000.0
    assert np.max(np.abs(sim["u"][:, 0] - u_lp)) <= 1e-6 * scale
    assert lp.check(R, tau, 60)


def test_table_sparse_equals_dense_at_a_fixed_horizon() -> None:
    loop = _pd_loop()
    lengths = [0.5, 1.0, 4.0, 9.0, 30.0, -7.0, 200.0]
    d = seek_table(loop, lengths, 0.05, u_max=1.0, horizon=60, control_horizon=30,
                   energy=False, formulation="dense")  # fmt: skip
    s = seek_table(loop, lengths, 0.05, u_max=1.0, horizon=60, control_horizon=30,
                   energy=False, formulation="sparse")  # fmt: skip
    np.testing.assert_array_equal(s.k_star, d.k_star)
    assert s.k_star_minimal == d.k_star_minimal
    assert set(s.formulations) == {"sparse"}
    assert set(d.formulations) == {"dense"}
    assert s.evidence[-1] == "infeasible"  # 200 does not fit M = 30: certified


def test_auto_goes_sparse_past_the_dense_horizon() -> None:
    loop = _pd_loop()
    t = seek_table(loop, [2.0, 5.0], 0.05, u_max=1.0, control_horizon=450, energy=False)
    assert t.formulations == ("sparse", "sparse")
    d = seek_table(loop, [2.0, 5.0], 0.05, u_max=1.0, control_horizon=60, energy=False)
    assert d.formulations == ("dense", "dense")
    np.testing.assert_array_equal(t.k_star, d.k_star)
    with pytest.raises(ParameterError, match="formulation"):
        seek_table(loop, [1.0], 0.05, u_max=1.0, formulation="banded")
    with pytest.raises(ParameterError, match="cannot pose"):
        seek_table(loop, [1.0], 0.05, r_max=5.0, u_max=1.0, formulation="sparse")


def test_blocks_follow_the_horizon_policy() -> None:
    loop = _pd_loop()
    rows, info = sparse_lengths(loop, [3.0, 40.0, 900.0], 0.05, u_max=1.0)
    assert info["builds"] >= 3  # three blocks (factor > 2 apart)
    for r in rows:
        assert r.k_star is not None
        assert r.evidence == "proof"
        assert r.control_horizon >= int(np.ceil(1.3 * r.k_star)) + 20


@settings(max_examples=12, deadline=None)
@given(target=st.floats(0.3, 40.0), u_max=st.floats(0.3, 3.0), sign=st.sampled_from([1, -1]))
def test_kstar_feasible_and_one_less_excluded(target: float, u_max: float, sign: int) -> None:
    """Property: the scan's k* is feasible (simulated) and k* - 1 certified infeasible."""
    loop = _pd_loop()
    tau = sign * target
    lp = SparseReachLP(loop, 80, 40, abs(tau), 0.05, u_max=u_max)
    scan = SparseScan(lp)
    k, R, ev = scan.kstar(tau / abs(tau), 5)
    if k is None:
        assert ev in ("infeasible", "unknown")
        return
    assert R is not None
    assert lp.check(R, tau / abs(tau), k)
    assert ev in ("proof", "bottom")
    if k > 0:
        _s, _t1, _z, dual = lp.extreme(k - 1, float(sign))
        assert dual is not None
        assert sign * (tau / abs(tau)) > lp.certify(dual)
        d = seek(loop, tau, 0.05, u_max=u_max, horizon=80, control_horizon=40,
                 objective="feasible", solver="highs")  # fmt: skip
        assert d.k_star == k
