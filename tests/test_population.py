"""Drive populations: scenario bound, reproducible draws, a small scenario design."""

from __future__ import annotations

import dataclasses
import itertools
import math
import socket

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.errors import ParameterError
from servoshape.metrics import NEVER, SETTLE_RTOL, settle_index, settle_indices
from servoshape.plants import resolve_plant
from servoshape.population import (
    PlantFamily,
    PopulationSeek,
    discretize_many,
    scenario_epsilon,
    scenario_seek,
    settle_samples,
    simulate_batch,
)
from servoshape.population.verify import _settle_chunk
from servoshape.sim import simulate


def _wait_and_judge(K: int, s: int, beta: float, t: float) -> float:
    """Direct (not log-space) residual of the Campi-Garatti equation at ``t``."""
    lhs = beta / (K + 1) * sum(math.comb(m, s) * t ** (m - s) for m in range(s, K + 1))
    return lhs - math.comb(K, s) * t ** (K - s)


@pytest.mark.parametrize(("K", "s", "beta"), [(50, 0, 1e-3), (50, 3, 1e-3), (200, 10, 1e-6)])
def test_epsilon_solves_wait_and_judge(K: int, s: int, beta: float) -> None:
    eps = scenario_epsilon(K, s, beta)
    t = 1.0 - eps
    scale = math.comb(K, s) * t ** (K - s)
    assert abs(_wait_and_judge(K, s, beta, t)) <= 1e-8 * scale
    # the root is the only sign change: just above t the rhs wins, just below the lhs
    assert (
        _wait_and_judge(K, s, beta, t * (1 - 1e-4))
        > 0
        > _wait_and_judge(K, s, beta, t + 1e-4 * eps)
    )


def test_epsilon_grows_with_support_and_shrinks_with_scenarios() -> None:
    e = [scenario_epsilon(100, s) for s in (0, 2, 5, 10)]
    assert all(a < b for a, b in itertools.pairwise(e))
    assert scenario_epsilon(1000, 5) < scenario_epsilon(100, 5)
    with pytest.raises(ParameterError, match="n_support"):
        scenario_epsilon(10, 11)


def test_draws_reproducible_and_scattered() -> None:
    fam = PlantFamily(resolve_plant("zhou2005"), freq_spread=0.1, zeta_spread=0.3)
    a = fam.draw(4, seed=7)
    b = fam.draw(4, seed=7)
    c = fam.draw(4, seed=8)
    for x, y in zip(a, b, strict=True):
        assert_allclose(x.A, y.A, rtol=0, atol=0)
    assert not np.allclose(a[0].A, c[0].A)
    nom = np.array([m.freq for m in fam.plant.nominal.modes if m.freq > 0])
    for m in a:
        f = np.array([md.freq for md in m.modes if md.freq > 0])
        assert np.all(np.abs(f / nom - 1.0) <= 0.1 + 1e-12)
    with pytest.raises(ParameterError, match="freq_spread"):
        PlantFamily(resolve_plant("zhou2005"), freq_spread=1.5)


def test_batched_simulation_matches_engine() -> None:
    fam = PlantFamily(resolve_plant("zhou2005"))
    models = fam.draw(3, seed=2)
    A, B, C = discretize_many(models, 2e-5)
    rng = np.random.default_rng(0)
    u = rng.uniform(-1, 1, 200)
    Y = simulate_batch(A, B, C, u)
    from servoshape.lti import c2d

    for i, m in enumerate(models):
        y = np.asarray(simulate(c2d(m, 2e-5), u))[:, 0]
        scale = float(np.max(np.abs(y)))
        assert_allclose(Y[i], y, rtol=0, atol=1e-9 * scale)


def test_settle_samples_edges() -> None:
    Y = np.array([[5.0, 1.0, 1.0], [0.0, 1.0, 0.0], [1.0, 1.0, 1.0]])
    with pytest.warns(DeprecationWarning, match="settle_indices"):
        assert settle_samples(Y, 1.0, 0.1).tolist() == [1, -1, 0]
    assert settle_indices(Y, 1.0, 0.1).tolist() == [1, NEVER, 0]


def test_settle_samples_edge_of_band_is_the_one_rule() -> None:
    # regression (issue 18): a sample half an edge tolerance outside the band is inside
    # under metrics.in_band; the old strict '> band' of population said 3, metrics 2
    y = np.array([0.0, 0.5, 1.0 + 0.1 * (1.0 + 0.5 * SETTLE_RTOL), 1.0])
    assert settle_index(y, 1.0, 0.1) == 2
    assert settle_samples(y[None, :], 1.0, 0.1).tolist() == [2]
    assert settle_indices(y[None, :], 1.0, 0.1).tolist() == [2]


def test_a_drive_that_never_settles_is_the_worst_not_hidden_by_max() -> None:
    # regression (issue 18): with -1 for "never", max([3, -1]) reported 3
    fam = PlantFamily(resolve_plant("zhou2005"))
    models = fam.draw(2, seed=0)
    u = np.zeros(300)
    u[:20], u[20:40] = 1.0, -1.0
    s = _settle_chunk(models, 2e-5, u, 10.0 * 520.0, 5.0)  # a target no drive reaches
    assert s == [NEVER, NEVER]
    res = PopulationSeek(
        k_star=3, nominal_k_star=3, ratio=1.0, n_design=2, n_verify=2,
        fraction_settled=0.5, settle_samples=np.array([3, NEVER]), n_support=1,
        epsilon=0.5, beta=1e-3, r=np.zeros(3), design_s=0.0, verify_s=0.0,
    )  # fmt: skip
    assert res.to_dict()["worst_settle_samples"] is None
    done = dataclasses.replace(res, settle_samples=np.array([3, 5]))
    assert done.to_dict()["worst_settle_samples"] == 5


def test_small_scenario_design_settles_every_scenario() -> None:
    fam = PlantFamily(resolve_plant("zhou2005"), freq_spread=0.02, zeta_spread=0.05)
    target = 200.0
    res = scenario_seek(
        fam,
        target,
        0.1,
        n_design=6,
        n_verify=10,
        margin=0.2,
        control_horizon=110,
        tail_rows=120,
        tail=400,
    )
    assert res.k_star >= res.nominal_k_star
    assert 0 < res.n_support <= 6
    assert 0.0 < res.epsilon <= 1.0
    # every design scenario stays in the tightened band from k* on (re-simulated here)
    pool = fam.draw(6, seed=0)
    A, B, C = discretize_many(pool, fam.plant.input_dt)
    u = np.concatenate([res.r, np.zeros(800)])
    Y = simulate_batch(A, B, C, u)
    for band in (0.1, res.diagnostics["design_band"] + 1e-6 * 0.1):  # LP row tolerance
        s = settle_samples(Y, target, band)
        assert np.all((s >= 0) & (s <= res.k_star))
    assert np.all(np.abs(res.r) <= 1.0 + 1e-7)


def test_hold_command_ends_by_k_star_and_free_is_no_later() -> None:
    fam = PlantFamily(resolve_plant("zhou2005"), freq_spread=0.02, zeta_spread=0.05)
    kw = {"n_design": 4, "n_verify": 4, "margin": 0.2, "control_horizon": 110}
    kw |= {"tail_rows": 120, "tail": 400}
    hold = scenario_seek(fam, 200.0, 0.1, **kw)  # type: ignore[arg-type]
    free = scenario_seek(fam, 200.0, 0.1, hold=False, **kw)  # type: ignore[arg-type]
    assert np.all(hold.r[hold.k_star :] == 0.0)
    # the free command relaxes the hold LP: its nominal bound is no later
    assert free.nominal_k_star <= hold.nominal_k_star
    assert free.k_star >= free.nominal_k_star


def test_corners_are_the_box_vertices() -> None:
    fam = PlantFamily(resolve_plant("zhou2005"), freq_spread=0.1, zeta_spread=0.3)
    nom = np.array([m.freq for m in fam.plant.nominal.modes if m.freq > 0])
    zn = np.array([m.zeta for m in fam.plant.nominal.modes if m.freq > 0])
    cs = fam.corners([0, 1])
    assert len(cs) == 16
    seen = set()
    for c in cs:
        f = np.array([m.freq for m in c.modes if m.freq > 0]) / nom
        z = np.array([m.zeta for m in c.modes if m.freq > 0]) / zn
        assert_allclose(f[2:], 1.0, rtol=1e-12)
        assert_allclose(np.abs(f[:2] - 1.0), 0.1, rtol=1e-9)
        assert_allclose(np.abs(z[:2] - 1.0), 0.3, rtol=1e-9)
        seen.add(tuple(np.round(np.r_[f[:2], z[:2]], 6)))
    assert len(seen) == 16
    with pytest.raises(ParameterError, match="corner modes"):
        fam.corners([0, 0])
    with pytest.raises(ParameterError, match="corner modes"):
        fam.corners([7])


def test_corner_scenarios_are_met_in_the_design_band() -> None:
    fam = PlantFamily(resolve_plant("zhou2005"), freq_spread=0.05, zeta_spread=0.1)
    res = scenario_seek(
        fam, 200.0, 0.1, n_design=3, n_verify=3, margin=0.2, control_horizon=110,
        tail_rows=120, tail=400, corners=[0],
    )  # fmt: skip
    assert res.diagnostics["n_corners"] == 4
    A, B, C = discretize_many(fam.corners([0]), fam.plant.input_dt)
    Y = simulate_batch(A, B, C, np.concatenate([res.r, np.zeros(800)]))
    s = settle_samples(Y, 200.0, res.diagnostics["design_band"] + 1e-6 * 0.1)
    assert np.all((s >= 0) & (s <= res.k_star))
    with pytest.raises(ParameterError, match="corners"):
        scenario_seek(fam, 200.0, 0.1, n_design=2, n_verify=2, corners="all")


def test_population_bound_is_below_every_tuple_design() -> None:
    from servoshape.population import population_bound

    fam = PlantFamily(resolve_plant("zhou2005"), freq_spread=0.05, zeta_spread=0.1)
    kw = {"tuple_size": 2, "n_tuples": 3, "control_horizon": 110, "tail_rows": 120}
    hold = population_bound(fam, 200.0, 0.1, **kw)  # type: ignore[arg-type]
    free = population_bound(fam, 200.0, 0.1, hold=False, **kw)  # type: ignore[arg-type]
    # same tuples: the free command relaxes every tuple LP
    assert np.all(free.tuple_k <= hold.tuple_k)
    assert hold.tuple_k.min() <= hold.k_bound <= hold.tuple_k.max()
    # 3 tuples at 0.99^2: k below the smallest tuple k* is ruled out (0 of 3 succeed)
    assert hold.k_bound >= hold.tuple_k.min()
    with pytest.raises(ParameterError, match="coverage"):
        population_bound(fam, 200.0, 0.1, coverage=1.0)


@pytest.mark.slow
def test_dask_verification_matches_in_process(dask_default_ports_held: tuple[int, ...]) -> None:
    """Same verdicts on a local dask cluster, while dask's default ports are taken."""
    from servoshape.population.verify import _verify_dask

    for port in dask_default_ports_held:  # the condition holds: a second bind is refused
        with socket.socket() as s, pytest.raises(OSError, match="in use"):
            s.bind(("127.0.0.1", port))
    fam = PlantFamily(resolve_plant("zhou2005"))
    models = fam.draw(4, seed=3)
    u = np.zeros(300)
    u[:20], u[20:40] = 1.0, -1.0
    want = _settle_chunk(models, 2e-5, u, 520.0, 5.0)
    got = _verify_dask(models, 2e-5, u, 520.0, 5.0, workers=1, scheduler=None)
    assert got == want


def test_scenario_seek_rejects_bad_counts_and_lengths() -> None:
    fam = PlantFamily(resolve_plant("zhou2005"))
    with pytest.raises(ParameterError, match="n_design"):
        scenario_seek(fam, 200.0, 0.1, n_design=0)
    with pytest.raises(ParameterError, match="target"):
        scenario_seek(fam, float("nan"), 0.1)
    with pytest.raises(ParameterError, match="settle_band"):
        scenario_seek(fam, 200.0, -1.0)


def test_scenario_lps_have_work_limits_not_wall_seconds() -> None:
    """A work-limit stop says "unknown (work limit reached)", never infeasible; seconds are
    deprecated; the same design twice gives the same k* and LP work."""
    from servoshape.errors import SolverError
    from servoshape.population import population_bound
    from servoshape.seek.solvers.highs import WORK

    fam = PlantFamily(resolve_plant("zhou2005"), freq_spread=0.02, zeta_spread=0.05)
    kw = {"n_design": 4, "n_verify": 4, "control_horizon": 110, "tail_rows": 120, "tail": 300}
    with pytest.raises(SolverError, match=r"unknown \(work limit reached\)"):
        scenario_seek(fam, 200.0, 0.1, lp_work_limit=1, **kw)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="lp_work_limit must be >= 1"):
        scenario_seek(fam, 200.0, 0.1, lp_work_limit=0, **kw)  # type: ignore[arg-type]
    with pytest.warns(DeprecationWarning, match="lp_time_limit"):
        scenario_seek(fam, 200.0, 0.1, lp_time_limit=1.0, **kw)  # type: ignore[arg-type]
    runs = []
    for _ in range(2):
        WORK.reset()
        res = scenario_seek(fam, 200.0, 0.1, **kw)  # type: ignore[arg-type]
        runs.append((res.k_star, res.nominal_k_star, WORK.snapshot()))
    assert runs[0] == runs[1]
    # a lower bound takes an unfinished LP as feasible: with the tiniest limit every
    # tuple stops at its first k, so the bound is the bottom of the range, still valid
    tiny = population_bound(fam, 200.0, 0.1, tuple_size=2, n_tuples=2, control_horizon=110,
                            tail_rows=120, lp_work_limit=1)  # fmt: skip
    full = population_bound(fam, 200.0, 0.1, tuple_size=2, n_tuples=2, control_horizon=110,
                            tail_rows=120)  # fmt: skip
    assert tiny.k_bound <= full.k_bound


def test_an_unreachable_population_seek_is_refused_before_any_lp() -> None:
    fam = PlantFamily(resolve_plant("zhou2005"), freq_spread=0.02, zeta_spread=0.05)
    with pytest.raises(ParameterError, match=r"u_max=1 cannot move the nominal drive 1e\+06"):
        scenario_seek(fam, 1e6, 0.1, n_design=2, n_verify=2, control_horizon=50, tail_rows=20)


def _q_toy() -> tuple[object, object, list[object], np.ndarray]:
    from servoshape.loopshape import assemble_loop, stable_inverse
    from servoshape.lti import DiscreteModel

    P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    w = 2 * np.pi * np.arange(1024) / 1024
    peak = np.abs(1 - 1.6 * math.cos(0.63) * np.exp(-1j * w) + 0.64 * np.exp(-2j * w)) ** 2
    design = [P.scale_output(g) for g in (0.8, 1.25)]
    return assemble_loop(P, C), stable_inverse(P, 1), design, 1.0 + 20.0 / peak


def test_scenario_q_on_the_nominal_plant_predicts_the_design_variance() -> None:
    """A fresh drive equal to the nominal plant: ``sum |S|^2 Phi_o/|S_o|^2`` = the design's own."""
    from servoshape.lti import DiscreteModel
    from servoshape.population import scenario_q

    base, inv, design, psd = _q_toy()
    P = base.plant
    unstable = P.scale_output(40.0)  # the baseline loop itself fails at 40x gain
    assert not base.__class__(unstable, base.controller).is_stable()
    fresh: list[DiscreteModel] = [P, P.scale_output(1.1), unstable]
    kw = {"bands_hz": [100.0], "radii": [0.8], "n_fir": 4}
    pq = scenario_q(base, inv, design, fresh, psd, goal_three_sigma=1e6, **kw)
    # same spectrum, same S: only the grid sums differ in rounding
    assert_allclose(pq.three_sigma[0], pq.design.predicted_three_sigma, rtol=1e-9)
    for P_i, rad in zip(fresh, pq.pole_radius, strict=True):
        ref = float(np.max(np.abs(pq.design.closed_loop(P_i).poles())))
        assert_allclose(rad, ref, rtol=0, atol=0)
    assert math.isnan(pq.three_sigma[2])
    assert pq.fraction_stable == pytest.approx(2 / 3)
    assert pq.fraction_meeting == pytest.approx(2 / 3)
    tight = scenario_q(base, inv, design, fresh[:2], psd, goal_three_sigma=1e-9, **kw)
    assert tight.fraction_meeting == 0.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"goal_three_sigma": 0.0}, "goal_three_sigma must be > 0"), ({"fresh": []}, "fresh_plants")],
)
def test_scenario_q_bad_arguments(kwargs: dict[str, object], match: str) -> None:
    from servoshape.population import scenario_q

    base, inv, design, psd = _q_toy()
    fresh = kwargs.pop("fresh", [base.plant])
    goal = kwargs.pop("goal_three_sigma", 1.0)
    with pytest.raises(ParameterError, match=match):
        scenario_q(base, inv, design, fresh, psd, goal_three_sigma=goal, n_fir=2)
