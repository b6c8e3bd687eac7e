"""Tests of servoshape.seek.precheck: proofs of infeasibility before any LP."""

from __future__ import annotations

import math

import numpy as np
import pytest

from servoshape.errors import ParameterError
from servoshape.lti import DiscreteModel
from servoshape.seek import ClosedLoop, plant_seek_setup, seek_table
from servoshape.seek.precheck import (
    check_reach,
    check_seek_budget,
    check_settle_band,
    horizon_cap,
    reach_bound,
    settle_lower_bound,
)
from servoshape.seek.sparse import sparse_lengths, sparse_seek


def _pd_loop() -> ClosedLoop:
    G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    K = DiscreteModel([[0.0]], [[1.0]], [[-0.4]], [[0.5]], 1.0)
    return ClosedLoop.from_plant(G, K, references="r1")


@pytest.mark.parametrize("band", [0.0, -0.1, math.nan, math.inf, "x"])
def test_the_band_is_checked_before_any_search(band: object) -> None:
    match = "settle_band must be finite and > 0"
    with pytest.raises(ParameterError, match=match):
        check_settle_band(band)
    with pytest.raises(ParameterError, match=match):
        seek_table(_pd_loop(), [1.0, 2.0], band, u_max=1.0)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match=match):
        sparse_seek(_pd_loop(), 2.0, band, u_max=1.0)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match=match):
        sparse_lengths(_pd_loop(), [2.0], band, u_max=1.0)  # type: ignore[arg-type]


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("plant", ["boettcher2012", "zhou2005"])
def test_the_reach_bound_bounds_every_input_in_the_box(plant: str, seed: int) -> None:
    """|y(n)| of random bang-bang inputs (and the best one, sign(h)) never exceeds it."""
    loop = plant_seek_setup(plant).loops[0]
    G = loop._cache["plant"]
    u_max = 2.5
    n = 300
    rng = np.random.default_rng(seed)
    h = G.markov(n + 1)[:, 0, 0]
    for u in (u_max * rng.choice([-1.0, 1.0], n), u_max * np.sign(h[n:0:-1])):
        y = float(np.sum(h[n:0:-1] * u) + h[0] * 0.0)  # y(n) from x(0) = 0
        assert abs(y) <= reach_bound(G, n, u_max) * (1 + 1e-9)
    # the sign-matched input attains it (the bound is exact, not only valid)
    best = float(np.sum(np.abs(h[1 : n + 1]))) * u_max
    np.testing.assert_allclose(reach_bound(G, n, u_max), best, rtol=1e-9)


@pytest.mark.parametrize(
    ("plant", "targets"),
    [("boettcher2012", [1.0, 10.0, 300.0]), ("zhou2005", [1.0, 50.0, 400.0])],
)
def test_feasible_seeks_pass_the_precheck(plant: str, targets: list[float]) -> None:
    """Never refuse a feasible problem: even at the settled k* itself the bound holds."""
    setup = plant_seek_setup(plant)
    loop, u_max, eps = setup.loops[0], setup.options["u_max"], float(setup.settle_band or 0)
    for t in targets:
        res = setup.run(t)
        assert res.feasible, (plant, t)
        check_reach(loop, [t], eps, u_max, int(res.k_star) + 1)  # y(k*) is in the band
        check_reach(loop, [t], eps, u_max, horizon_cap(loop, sparse=True))
    tab = seek_table(loop, targets, eps, u_max=u_max, energy=False)
    assert np.all(tab.k_star > 0)


def test_an_unreachable_length_is_refused_naming_u_max_and_its_fix() -> None:
    setup = plant_seek_setup("boettcher2012")
    loop = setup.loops[0]
    with pytest.raises(ParameterError, match=r"u_max=2e-09 cannot move the output 3 ") as err:
        seek_table(loop, [1.0, 2.0, 3.0], 0.1, u_max=2e-9)
    text = str(err.value)
    assert "reach bound" in text
    fix = float(text.split("pass u_max >= ")[1].split()[0])
    cap = horizon_cap(loop, sparse=True)
    check_reach(loop, [3.0], 0.1, fix, cap)  # the u_max it names passes
    with pytest.raises(ParameterError, match="cannot move"):
        check_reach(loop, [3.0], 0.1, fix / 1.1, cap)
    with pytest.raises(ParameterError, match="cannot move the output 5 "):
        setup.run(5.0, u_max=1e-9)
    with pytest.raises(ParameterError, match="cannot move"):
        sparse_lengths(loop, [4.0, 5.0], 0.1, u_max=1e-9)


def test_loops_without_a_plant_or_limit_pass_unchecked() -> None:
    loop = _pd_loop()
    check_reach(loop, [1e9], 0.1, None, 10)
    bare = ClosedLoop(loop.model, loop.n_y, loop.n_u, loop.r1, loop.plant_states)
    check_reach(bare, [1e9], 0.1, 1e-9, 10)
    assert reach_bound(loop._cache["plant"], 0, 1.0) == 0.0


def test_plant_seek_checks_over_the_sparse_fallbacks_horizons() -> None:
    """The cap of PlantSeek.run is the sparse fallback's (N <= 5 x 5000), not the dense one."""
    from servoshape.seek.setup import _SPARSE_MAX_M

    setup = plant_seek_setup("boettcher2012")
    G = setup.loops[0]._cache["plant"]
    u = 1.5 * 2.9 / reach_bound(G, 5 * _SPARSE_MAX_M, 1.0)
    assert reach_bound(G, 4000, u) < 2.9  # the dense cap alone would refuse it
    kw = {**setup.seek_kwargs(), "u_max": u}
    setup._precheck(3.0, 0.1, kw, setup._may_go_sparse({"u_max": u}))  # passes
    with pytest.raises(ParameterError, match="in the 4000 samples"):
        setup._precheck(3.0, 0.1, kw, False)


@pytest.mark.parametrize(
    ("target", "band", "u_max"), [(8.1, 0.1, 1.0), (1e6, 0.1, 1.0), (0.05, 0.1, 1.0), (50, 1, 3.0)]
)
def test_settle_lower_bound_is_the_first_sample_the_reach_bound_allows(
    target: float, band: float, u_max: float
) -> None:
    """A brute-force scan of R(k) gives the same first k (a double integrator, R(k) = u k^2/2)."""
    G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    k = settle_lower_bound(G, target, band, u_max)
    need = abs(target) - band
    brute = next(n for n in range(0, 10**4) if need <= 0 or 0.5 * u_max * n * n >= need)
    assert k == brute


def test_a_seek_past_the_budget_is_refused_in_a_second_naming_the_budget() -> None:
    """boettcher2012: 1e5 tracks (k* = 1126, ~10 s) pass, 1e6 (k* >= 2189, > 25 min) are
    refused before any solve by the seek table, the sparse seek and the CLI; the
    budget is raised per block (or by SERVOSHAPE_SEEK)."""
    from servoshape.budget import budget
    from servoshape.cli import main
    from servoshape.errors import BudgetError

    loop = plant_seek_setup("boettcher2012").loops[0]
    check_seek_budget(loop, [1.0, 1e5], 0.1, 3000.0)  # no error
    match = r"length 1e\+06 needs k\* >= 2189 samples .* seek budget of 1500 samples"
    with pytest.raises(BudgetError, match=match):
        check_seek_budget(loop, [1e5, 1e6], 0.1, 3000.0)
    with pytest.raises(BudgetError, match="seek table: length 2e\\+06 needs"):
        sparse_lengths(loop, [1e6, 2e6], 0.1, u_max=3000.0)
    with pytest.raises(BudgetError, match="seek: length 1e\\+06"):
        sparse_seek(loop, 1e6, 0.1, u_max=3000.0)
    with budget(seek=5000):
        check_seek_budget(loop, [1e6], 0.1, 3000.0)  # raised: passes
    assert main(["seek-table", "--plant", "boettcher2012", "--lengths", "1e6,2e6"]) == 2


def test_the_seek_budget_comes_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    from servoshape.budget import current

    monkeypatch.setenv("SERVOSHAPE_SEEK", "4k")
    assert current().seek == 4000
    monkeypatch.delenv("SERVOSHAPE_SEEK")
    assert current().seek == 1500
