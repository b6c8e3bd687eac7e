"""Tests of the fast seek paths: DAQP feasibility oracle, proven k*, galloping tables."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.lti import DiscreteModel
from servoshape.seek import ClosedLoop, seek, seek_table
from servoshape.seek.problem import _make_spec, _Problem
from servoshape.seek.solvers import DaqpFeasibility, HighsLP


def _plant(gain: float = 1.0, mode: tuple[float, float] | None = (0.6, 0.05)) -> DiscreteModel:
    """Double integrator (dt = 1) with a one-sample input delay and optionally a mode."""
    A = np.array([[1.0, 1.0, 0.5 * gain], [0.0, 1.0, gain], [0.0, 0.0, 0.0]])
    G = DiscreteModel(A, [[0.0], [0.0], [1.0]], [[1.0, 0.0, 0.0]], [[0.0]], 1.0)
    if mode is None:
        return G
    w, z = mode
    rr = np.exp(-z * w)
    Am = rr * np.array([[np.cos(w), np.sin(w)], [-np.sin(w), np.cos(w)]])
    F = DiscreteModel(Am, [[0.0], [1.0 - rr]], [[1.0, 0.3]], [[1.0]], 1.0)
    dc = float(F.dcgain()[0, 0])
    return DiscreteModel(F.A, F.B, F.C / dc, F.D / dc, 1.0).series(G)


def _loop(gain: float = 1.0, kp: float = 0.02, kd: float = 0.2) -> ClosedLoop:
    C = DiscreteModel([[0.0]], [[1.0]], [[-kd]], [[kp + kd]], 1.0)
    return ClosedLoop.from_plant(_plant(gain), C, references="r1")


def _random_system(rng: np.random.Generator, feasible_bias: float) -> tuple[np.ndarray, ...]:
    R, nv = int(rng.integers(6, 40)), int(rng.integers(2, 9))
    G = rng.standard_normal((R, nv))
    G /= np.max(np.abs(G), axis=1, keepdims=True)
    x0 = rng.standard_normal(nv)
    c = G @ x0
    w = rng.uniform(0.0, 1.0, R)
    shift = rng.standard_normal(R) * (1.0 - feasible_bias) * 2.0
    lo, hi = c - w + shift, c + w + shift
    one = rng.random(R) < 0.2  # some one-sided rows
    lo[one] = -np.inf
    clo = np.full(nv, -np.inf)
    chi = np.full(nv, np.inf)
    if rng.random() < 0.5:
        clo[:], chi[:] = -5.0, 5.0
    if rng.random() < 0.3:  # a single-entry row (merged into the variable bounds)
        G = np.vstack([G, np.eye(nv)[:1]])
        lo, hi = np.append(lo, x0[0] - 0.5), np.append(hi, x0[0] + 0.5)
    return G, lo, hi, clo, chi


@pytest.mark.parametrize("seed", range(4))
def test_daqp_oracle_agrees_with_highs_on_random_systems(seed: int) -> None:
    rng = np.random.default_rng(seed)
    conclusive = 0
    for trial in range(40):
        G, lo, hi, clo, chi = _random_system(rng, feasible_bias=(trial % 3) / 2.0)
        ref, _ = HighsLP(G).solve(lo, hi, clo, chi)
        oracle = DaqpFeasibility(G)
        claim, x = oracle.claim(lo, hi, clo, chi)
        proof, xp = oracle.prove(lo, hi, clo, chi, x_bound=1e6)
        assert claim in ("feasible", "rejected", "unknown")
        assert proof in ("feasible", "infeasible", "unknown")
        if claim == "feasible":
            assert x is not None
            assert oracle.check(x, lo, hi, clo, chi)
            assert ref == "feasible"
        if proof != "unknown" and ref != "unknown":
            assert proof == ref, (seed, trial)
            conclusive += 1
        if proof == "feasible":
            assert xp is not None
            assert oracle.check(xp, lo, hi, clo, chi)
    assert conclusive >= 30  # the fast path answers nearly always


def test_certificate_on_a_known_infeasible_system() -> None:
    G = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    lo = np.array([0.0, -np.inf, -1.0, 3.0])
    hi = np.array([np.inf, 1.0, 1.0, 4.0])  # x1 <= 1, x2 <= 1 but x1 + x2 >= 3
    free = np.full(2, np.inf)
    o = DaqpFeasibility(G)
    assert o.prove(lo, hi, -free, free)[0] == "infeasible"
    assert o.claim(lo, hi, -free, free)[0] == "rejected"
    hi2 = hi.copy()
    lo2 = lo.copy()
    lo2[3] = 1.5
    state, x = o.prove(lo2, hi2, -free, free)
    assert state == "feasible"
    assert x is not None
    assert x[0] + x[1] >= 1.5 - 1e-7


CASES = [(1.0, 10.0, 0.1, 1.0), (0.5, 4.0, 0.05, 1.5), (2.0, 25.0, 0.5, 2.0)]


@pytest.mark.parametrize(("gain", "t", "eps", "umax"), CASES)
def test_fast_kstar_is_proven_minimal_and_matches_highs(
    gain: float, t: float, eps: float, umax: float
) -> None:
    loop = _loop(gain)
    opts = {"u_max": umax, "horizon": 70, "control_horizon": 25}
    fast = seek(loop, t, eps, **opts)  # type: ignore[arg-type]
    ref = seek(loop, t, eps, solver="highs", **opts)  # type: ignore[arg-type]
    assert fast.k_star == ref.k_star
    assert fast.minimal_for_horizon is True  # for (N, M) = (70, 25)
    assert fast.solver.startswith("daqp")
    assert ref.solver.startswith("highs")
    # the trace: claims steer, but k*-1 carries a proof and k* a checked point
    states = dict(fast.trace)
    assert states[fast.k_star] == "feasible"
    assert states[fast.k_star - 1] == "infeasible"
    # independent check of both neighbours with the persistent HiGHS LP
    spec = _make_spec([loop], t, eps, umax, None, None, None, None, None, None, None, None, None)
    pb = _Problem([loop], spec, 70, 25)
    assert pb.feasible(fast.k_star, solver="highs")[0] == "feasible"
    assert pb.feasible(fast.k_star - 1, solver="highs")[0] == "infeasible"
    assert_allclose(fast.energy, ref.energy, rtol=1e-6)
    assert fast.settle_samples is not None
    assert fast.settle_samples <= fast.k_star


def test_claims_never_decide_infeasibility() -> None:
    """A search started from a bad hint still ends at the proven minimum."""
    from servoshape.seek.problem import _search

    loop = _loop(1.0)
    spec = _make_spec([loop], 10.0, 0.1, 1.0, None, None, None, None, None, None, None, None, None)
    ref = seek(loop, 10.0, 0.1, u_max=1.0, horizon=70, control_horizon=25, solver="highs")
    for hint in (0, 3, ref.k_star, 24):
        pb = _Problem([loop], spec, 70, 25)
        k, x, minimal = _search(pb, -1, 25, "daqp", hint)
        assert k == ref.k_star
        assert minimal is True
        assert x is not None
        proven = [s for kk, s in pb.trace if kk == k - 1]
        assert "infeasible" in proven
    pb = _Problem([loop], spec, 70, 25)
    k, _x, minimal = _search(pb, -1, 25, "daqp", None, lo_guess=20)  # a wrong bracket
    assert k == ref.k_star
    assert minimal is True


def test_open_loop_velocity_bound_structure() -> None:
    """Small version of the zhou2005 LP bound: auto horizons stay near k* and few solves run.

    Before: the control horizon doubled (60 -> 120 -> 240), every step a full
    proven LP on a dense problem, and the horizon N grew with 4 M.
    """
    G = _plant(1.0, mode=(0.5, 0.05))
    loop = ClosedLoop.from_plant(G)
    vel = np.zeros(G.n_states)
    vel[-2] = 1.0  # rigid-body velocity state of the double integrator (after the mode)
    res = seek(loop, 400.0, 0.1, u_max=1.0, output_bounds={"velocity": (vel, -6.0, 6.0)})
    assert res.feasible
    assert res.k_star_minimal is True  # equal to the horizon-free bound
    assert res.k_star == res.k_star_bound
    k = res.k_star
    assert k is not None
    assert k > 60  # longer than the default control horizon: it had to grow
    # grown by x1.5 to fit k*, then doubled (at most twice) towards the bound
    assert res.control_horizon <= 4 * (1.5 * k + 1)
    assert res.horizon <= res.control_horizon + 4 * res.control_horizon
    # the growth steps are claims (no proofs), the search a few claims, one proof
    assert len(res.trace) <= 20
    proofs = [s for _k, s in res.trace if s == "infeasible"]
    assert len(proofs) <= 1  # none when k* meets the bound (the bound is the proof)
    assert res.settle_samples is not None
    assert res.settle_samples <= k
    sim = loop.simulate(np.vstack([res.r, np.zeros((50, 1))]))
    assert np.max(np.abs(sim["x"][:, loop.plant_states[-2]])) <= 6.0 + 1e-6


def test_seek_table_matches_single_seeks_both_directions() -> None:
    """Warm-started table = independent seeks, also where k* goes down with the length."""
    loop = _loop(1.0)
    lengths = [6.0, 1.0, 10.0, 2.0, 14.0, 9.0]  # not sorted: k* moves up and down
    tab = seek_table(loop, lengths, 0.1, u_max=1.0, horizon=70, control_horizon=25)
    for t, k, minimal, e in zip(lengths, tab.k_star, tab.minimal, tab.energy):
        ref = seek(loop, t, 0.1, u_max=1.0, horizon=70, control_horizon=25, solver="highs")
        assert k == ref.k_star
        assert ref.minimal_for_horizon
        assert minimal == (k == ref.k_star_bound)
        assert_allclose(e, ref.energy, rtol=1e-6)
    assert len(set(np.diff(tab.k_star) > 0)) == 2


def test_robust_seek_uses_the_fast_oracle() -> None:
    def rigid(g: float) -> ClosedLoop:
        C = DiscreteModel([[0.0]], [[1.0]], [[-0.2]], [[0.22]], 1.0)
        return ClosedLoop.from_plant(_plant(g, mode=None), C, references="r1")

    loops = [rigid(g) for g in (0.8, 1.0, 1.25)]
    opts = {"u_max": 1.0, "horizon": 80, "control_horizon": 25}
    fast = seek(loops[0], 10.0, 0.2, models=loops[1:], **opts)  # type: ignore[arg-type]
    ref = seek(loops[0], 10.0, 0.2, models=loops[1:], solver="highs", **opts)  # type: ignore[arg-type]
    assert fast.solver.startswith("daqp")
    assert fast.k_star == ref.k_star
    assert fast.minimal_for_horizon is True
    assert max(fast.model_settle) <= fast.k_star
