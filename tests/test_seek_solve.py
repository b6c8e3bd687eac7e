"""Tests of servoshape.seek.problem: LP (31) + bisection, QP (32), SDP (39), diagnostics."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import linprog

from servoshape.errors import InfeasibleError, ParameterError
from servoshape.lti import DiscreteModel
from servoshape.seek import ClosedLoop, seek
from servoshape.seek.problem import _make_spec, _Problem


def _plant(gain: float = 1.0, mode: tuple[float, float] | None = (0.6, 0.05)) -> DiscreteModel:
    """Double integrator (ZOH, dt = 1) with a one-sample input delay and optionally a mode."""
    A = np.array([[1.0, 1.0, 0.5 * gain], [0.0, 1.0, gain], [0.0, 0.0, 0.0]])
    B = np.array([[0.0], [0.0], [1.0]])
    C = np.array([[1.0, 0.0, 0.0]])
    G = DiscreteModel(A, B, C, [[0.0]], 1.0)
    if mode is None:
        return G
    w, z = mode
    rr = np.exp(-z * w)
    Am = rr * np.array([[np.cos(w), np.sin(w)], [-np.sin(w), np.cos(w)]])
    F = DiscreteModel(Am, [[0.0], [1.0 - rr]], [[1.0, 0.3]], [[1.0]], 1.0)  # near unit DC gain
    dc = float(F.dcgain()[0, 0])
    F = DiscreteModel(F.A, F.B, F.C / dc, F.D / dc, 1.0)
    return F.series(G)


def _pd(kp: float, kd: float) -> DiscreteModel:
    return DiscreteModel([[0.0]], [[1.0]], [[-kd]], [[kp + kd]], 1.0)


def _loop(gain: float, kp: float, kd: float, refs: str = "r1") -> ClosedLoop:
    return ClosedLoop.from_plant(_plant(gain), _pd(kp, kd), references=refs)


def _independent_kmin(
    loop: ClosedLoop, t: float, eps: float, umax: float, N: int, M: int
) -> int | None:
    """k*_min by scipy linprog on matrices built from direct simulations."""
    nr = loop.n_r
    rs = loop.residual(t)
    base = loop.simulate(np.vstack([np.zeros((M, nr)), np.tile(rs, (N - M, 1))]))
    Y, U = [], []
    for i in range(M * nr):
        e = np.zeros((N, nr))
        e[i // nr, i % nr] = 1.0
        s = loop.simulate(e)
        Y.append(s["y"][:, 0])
        U.append(s["u"][:, 0])
    Ym, Um = np.array(Y).T, np.array(U).T
    y0, u0 = base["y"][:, 0], base["u"][:, 0]
    su = np.max(np.abs(Um), axis=1)
    su = np.where(su > 0, su, 1.0)
    for k in range(M + 1):
        sy = np.max(np.abs(Ym[k:]), axis=1)
        sy = np.where(sy > 0, sy, 1.0)
        A = np.vstack(
            [Ym[k:] / sy[:, None], -Ym[k:] / sy[:, None], Um / su[:, None], -Um / su[:, None]]
        )
        b = np.concatenate(
            [(t + eps - y0[k:]) / sy, (y0[k:] - t + eps) / sy, (umax - u0) / su, (umax + u0) / su]
        )
        res = linprog(np.zeros(M * nr), A_ub=A, b_ub=b, bounds=(None, None), method="highs")
        if res.status == 0:
            return k
    return None


CASES = [
    # gain, kp, kd, target, eps, u_max
    (1.0, 0.02, 0.2, 10.0, 0.1, 1.0),
    (0.5, 0.02, 0.15, 4.0, 0.05, 1.5),
    (2.0, 0.01, 0.1, 25.0, 0.5, 2.0),
    (1.0, 0.01, 0.1, 1.0, 0.02, 0.3),
]


@pytest.mark.parametrize(("gain", "kp", "kd", "t", "eps", "umax"), CASES)
def test_kmin_matches_independent_lp(
    gain: float, kp: float, kd: float, t: float, eps: float, umax: float
) -> None:
    loop = _loop(gain, kp, kd)
    assert np.max(np.abs(loop.poles())) < 1.0
    N, M = 70, 25
    res = seek(loop, t, eps, u_max=umax, horizon=N, control_horizon=M, objective="feasible")
    ref = _independent_kmin(loop, t, eps, umax, N, M)
    assert res.feasible
    assert ref is not None
    assert res.k_star == ref
    assert res.minimal_for_horizon is True  # for this (N, M); over every horizon only at the bound
    assert res.k_star_minimal is (res.k_star == res.k_star_bound)
    # the reported trace shows k* feasible and k*-1 infeasible
    states = dict(res.trace)
    assert states[res.k_star] == "feasible"
    if res.k_star > 0:
        assert states[res.k_star - 1] == "infeasible"


def test_feasibility_is_monotone_in_kstar() -> None:
    loop = _loop(1.0, 0.02, 0.2)
    spec = _make_spec([loop], 10.0, 0.1, 1.0, None, None, None, None, None, None, None, None, None)
    pb = _Problem([loop], spec, 70, 25)
    states = [pb.feasible(k)[0] for k in range(26)]
    assert "unknown" not in states
    first = states.index("feasible")
    assert all(s == "feasible" for s in states[first:])
    assert all(s == "infeasible" for s in states[:first])


def test_closed_loop_kmin_equals_open_loop_minimum_time() -> None:
    """With r2 free the reference shapes u_G freely: same minimum time as the open loop."""
    G = _plant(1.0, mode=None)
    opts = {"u_max": 1.0, "horizon": 120, "control_horizon": 30, "objective": "feasible"}
    ol = seek(ClosedLoop.from_plant(G), 10.0, 0.05, **opts)
    cl = seek(ClosedLoop.from_plant(G, _pd(0.02, 0.2), references="both"), 10.0, 0.05, **opts)
    assert ol.k_star_minimal
    assert cl.k_star_minimal
    assert ol.k_star == cl.k_star
    # a rest-to-rest bang-bang of the delayed double integrator reaches n^2 in 2n + 1
    # samples: with 2n + 1 = k* - 1 it falls short of the band, so k* is not trivial
    n = (ol.k_star - 2) // 2
    assert n * n < 10.0 - 0.05


@pytest.fixture(scope="module")
def qp_case() -> tuple[ClosedLoop, dict[str, object]]:
    loop = _loop(1.0, 0.02, 0.2)
    kmin = seek(loop, 10.0, 0.1, u_max=1.0, horizon=60, control_horizon=20).k_star
    assert kmin is not None
    return loop, {"u_max": 1.0, "horizon": 60, "control_horizon": 20, "k_star": kmin + 2}


@pytest.mark.parametrize("solver", ["piqp", "highs", "clarabel"])
def test_qp_backends_agree(qp_case: tuple[ClosedLoop, dict[str, object]], solver: str) -> None:
    if solver == "clarabel":
        pytest.importorskip("cvxpy", reason="needs the conic extra: pip install servoshape[conic]")
    loop, opts = qp_case
    ref = seek(loop, 10.0, 0.1, solver="daqp", **opts)  # type: ignore[arg-type]
    other = seek(loop, 10.0, 0.1, solver=solver, **opts)  # type: ignore[arg-type]
    assert ref.status == "optimal"
    assert other.status == "optimal"
    tol = 1e-6 if solver != "highs" else 1e-5
    assert_allclose(other.energy, ref.energy, rtol=tol)


def test_qp_energy_below_lp_point(qp_case: tuple[ClosedLoop, dict[str, object]]) -> None:
    loop, opts = qp_case
    lp = seek(loop, 10.0, 0.1, objective="feasible", **opts)  # type: ignore[arg-type]
    qp = seek(loop, 10.0, 0.1, **opts)  # type: ignore[arg-type]
    assert qp.energy <= lp.energy * (1 + 1e-9)
    assert qp.settle_samples is not None
    assert qp.settle_samples <= qp.k_star
    assert np.max(np.abs(qp.u)) <= 1.0 + 1e-6


def test_all_limit_groups_hold_in_simulation() -> None:
    loop = _loop(1.0, 0.02, 0.2, refs="both")
    res = seek(
        loop,
        8.0,
        0.1,
        u_max=1.0,
        du_max=0.5,
        r_max=12.0,
        dr_max=4.0,
        y_bounds=(-0.2, 8.3),
        horizon=80,
        control_horizon=25,
    )
    assert res.feasible
    assert res.status == "optimal"
    assert np.max(np.abs(res.u)) <= 1.0 + 1e-6
    assert np.max(np.abs(res.du)) <= 0.5 + 1e-6
    assert np.max(np.abs(res.r)) <= 12.0 + 1e-6
    dr = np.diff(np.vstack([np.zeros((1, 2)), res.r, loop.residual(8.0)]), axis=0)
    assert np.max(np.abs(dr)) <= 4.0 + 1e-6
    assert res.y.min() >= -0.2 - 1e-6
    assert res.y.max() <= 8.3 + 1e-6
    assert set(res.active) >= {"settle", "u", "du", "dr", "targeting", "r"}


def test_open_loop_tail_guard_and_velocity_bound() -> None:
    G = _plant(1.0, mode=None)
    loop = ClosedLoop.from_plant(G)
    free = seek(loop, 10.0, 0.05, u_max=1.0, control_horizon=20)
    assert free.settle_samples is not None
    assert free.settle_samples <= free.k_star
    assert free.verify_samples >= 10 * free.horizon
    vel = seek(
        loop,
        10.0,
        0.05,
        u_max=1.0,
        control_horizon=30,
        output_bounds={"velocity": ([0.0, 1.0, 0.0], -1.0, 1.0)},
    )
    x = loop.simulate(np.vstack([vel.r, np.zeros((5, 1))]))["x"]
    assert np.max(np.abs(x[:, 1])) <= 1.0 + 1e-6
    assert vel.k_star > free.k_star  # type: ignore[operator]


def test_infeasible_diagnosis_names_the_limit() -> None:
    loop = _loop(1.0, 0.02, 0.2)
    res = seek(loop, 10.0, 0.1, u_max=1.0, k_star=4, horizon=60, control_horizon=20)
    assert not res.feasible
    assert res.blocking in ("u", "settle")
    assert res.diagnosis is not None
    assert "k*=4" in res.diagnosis
    assert res.suggestion is not None
    assert "widen" in res.suggestion
    if res.blocking == "u":
        factor = float(res.suggestion.split("x", 1)[1].split()[0])
        ok = seek(
            loop, 10.0, 0.1, u_max=1.0 * factor * 1.001, k_star=4, horizon=60, control_horizon=20
        )
        assert ok.feasible
    with pytest.raises(InfeasibleError, match="block") as info:
        seek(
            loop,
            10.0,
            0.1,
            u_max=1.0,
            k_star=4,
            horizon=60,
            control_horizon=20,
            raise_infeasible=True,
        )
    assert info.value.blocking == res.blocking


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"solver": "osqp"}, "solver must be one of"),
        ({"u_max": -1.0}, "u_max must be"),
        ({"k_star": -2}, "k_star must be"),
        ({"objective": "time"}, "objective must be"),
        ({"weights": [0, 0, 0, 0]}, "weights must be"),
    ],
)
def test_bad_parameters(kw: dict[str, object], match: str) -> None:
    loop = _loop(1.0, 0.02, 0.2)
    with pytest.raises(ParameterError, match=match):
        seek(loop, 1.0, 0.1, **kw)  # type: ignore[arg-type]


def test_bad_settle_band() -> None:
    with pytest.raises(ParameterError, match="settle_band must be"):
        seek(_loop(1.0, 0.02, 0.2), 1.0, 0.0)


def test_nonzero_initial_state() -> None:
    """Start on the way (x0 != 0): the predicted and simulated outputs agree."""
    loop = _loop(1.0, 0.02, 0.2)
    x0 = np.zeros(loop.n_states)
    x0[loop.plant_states[2]] = 2.0  # plant position 2 (states: mode filter, position, ...)
    res = seek(loop, 6.0, 0.1, u_max=1.0, x0=x0, horizon=60, control_horizon=20)
    assert res.feasible
    assert res.settle_samples <= res.k_star
    sim = loop.simulate(np.vstack([res.r, np.tile(loop.residual(6.0), (40, 1))]), x0)
    assert_allclose(sim["y"][:60, 0], res.y, atol=1e-8)


# ------------------------------------------------------------------ the horizon-free bound


def _independent_window_kmin(
    loop: ClosedLoop, t: float, eps: float, umax: float, W: int
) -> int | None:
    """Smallest k with references free on 0..W-1, band on k..W-1, |u| <= umax (linprog)."""
    nr = loop.n_r
    Y, U = [], []
    for i in range(W * nr):
        e = np.zeros((W, nr))
        e[i // nr, i % nr] = 1.0
        s = loop.simulate(e)
        Y.append(s["y"][:, 0])
        U.append(s["u"][:, 0])
    Ym, Um = np.array(Y).T, np.array(U).T
    for k in range(W):
        A = np.vstack([Ym[k:], -Ym[k:], Um, -Um])
        b = np.concatenate([np.full(W - k, t + eps), np.full(W - k, eps - t), np.full(2 * W, umax)])
        res = linprog(np.zeros(W * nr), A_ub=A, b_ub=b, bounds=(None, None), method="highs")
        if res.status == 0:
            return k
    return None


@pytest.mark.parametrize(("gain", "kp", "kd", "t", "eps", "umax"), CASES)
def test_bound_matches_independent_window_lp_and_holds_for_every_horizon(
    gain: float, kp: float, kd: float, t: float, eps: float, umax: float
) -> None:
    from servoshape.seek.problem import k_star_bound

    loop = _loop(gain, kp, kd)
    W = 40
    b = k_star_bound(loop, t, eps, u_max=umax, window=W)
    assert b.window == W
    assert b.k == _independent_window_kmin(loop, t, eps, umax, W)
    # every design, on any horizon, settles no sooner than the bound
    for N, M in ((70, 25), (60, 8), (90, 45)):
        ref = _independent_kmin(loop, t, eps, umax, N, M)
        assert ref is None or ref >= b.k


def test_dense_and_sparse_bounds_agree(monkeypatch: pytest.MonkeyPatch) -> None:
    """The relaxation is one problem: the dense and the sparse back end give one bound."""
    from servoshape.seek import problem
    from servoshape.seek.problem import _k_bound, k_star_bound

    loop = _loop(1.0, 0.02, 0.2)
    spec = _make_spec([loop], 10.0, 0.1, 1.0, None, None, None, None, None, None, None, None, None)
    searched_dense = _k_bound([loop], spec, 30)
    # short windows search dense; with the threshold at 0 the sparse LP takes them
    monkeypatch.setattr(problem, "_DENSE_BOUND_SEARCH_WINDOW", 0)
    sparse = k_star_bound(loop, 10.0, 0.1, u_max=1.0, window=30)
    # an r limit far away keeps the dense relaxation (the sparse form takes no r limit)
    dense = k_star_bound(loop, 10.0, 0.1, u_max=1.0, r_max=1e6, window=30)
    assert (sparse.formulation, dense.formulation) == ("sparse", "dense")
    assert searched_dense.formulation == "dense"
    assert sparse.k == dense.k == searched_dense.k


def test_claim_names_the_horizon_when_k_star_is_above_the_bound() -> None:
    """A short control horizon: k* minimal for M only; the default horizons meet the bound."""
    loop = _loop(1.0, 0.02, 0.2)
    short = seek(loop, 10.0, 0.1, u_max=1.0, horizon=70, control_horizon=25, objective="feasible")
    assert short.feasible
    assert short.k_star_bound is not None
    assert short.k_star > short.k_star_bound
    assert short.k_star_minimal is False
    assert short.minimal_for_horizon is True
    assert short.claim == f"minimal for M = 25, N = 70 (bound {short.k_star_bound} for any horizon)"
    free = seek(loop, 10.0, 0.1, u_max=1.0, objective="feasible")
    assert free.k_star == free.k_star_bound == short.k_star_bound
    assert free.k_star_minimal is True
    assert free.claim.startswith("minimal over every horizon")
    assert free.to_dict()["k_star_bound"] == free.k_star


def test_boettcher2012_77_tracks_minimal_over_every_horizon() -> None:
    """issue 17: default options give k* = 27 (was 124 'minimal' at the tool's horizon)."""
    from servoshape.seek import plant_seek_setup

    res = plant_seek_setup("boettcher2012").run(77.0, progress=False)
    assert res.feasible
    assert res.k_star == res.k_star_bound == 27
    assert res.k_star_minimal is True
    assert res.settle_samples is not None
    assert res.settle_samples <= 27


def test_unproven_search_finds_the_proven_k_star_and_says_so() -> None:
    """prove_minimal=False takes the claims' k*: the same k* here, minimality not claimed
    for the horizon (the independent LP confirms k* - 1 is infeasible at that N, M)."""
    loop = _loop(1.0, 0.02, 0.2)
    kw = {"u_max": 1.0, "horizon": 70, "control_horizon": 25, "objective": "feasible"}
    proven = seek(loop, 10.0, 0.1, **kw)  # type: ignore[arg-type]
    quick = seek(loop, 10.0, 0.1, prove_minimal=False, **kw)  # type: ignore[arg-type]
    assert quick.k_star == proven.k_star == _independent_kmin(loop, 10.0, 0.1, 1.0, 70, 25)
    assert proven.minimal_for_horizon is True
    assert quick.minimal_for_horizon is False


def test_many_models_take_the_nominal_models_bound() -> None:
    """Above six models the horizon-free bound is the nominal model's: valid (the models
    include it), named in the formulation, and no growth is spent chasing it."""
    from servoshape.seek.problem import _BOUND_MAX_MODELS, k_star_bound

    loops = [_loop(g, 0.02, 0.2) for g in np.linspace(0.95, 1.05, _BOUND_MAX_MODELS + 1)]
    nominal = k_star_bound(loops[0], 10.0, 0.1, u_max=1.0, window=60)
    many = k_star_bound(loops[0], 10.0, 0.1, u_max=1.0, window=60, models=loops[1:])
    assert many.k == nominal.k
    assert many.formulation == f"{nominal.formulation}, nominal model"
    res = seek(loops[0], 10.0, 0.1, u_max=1.0, models=loops[1:], objective="feasible")
    assert res.feasible
    assert res.k_star_bound is not None
    assert res.k_star >= res.k_star_bound
    for y in np.asarray(res.model_y):  # every model settles by k*
        assert np.all(np.abs(y[res.k_star :] - 10.0) <= 0.1 * (1 + 1e-6))
