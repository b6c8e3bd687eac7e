"""Tests of servoshape.seek.seek_table: the reach LPs, certificates, horizon policy."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from servoshape.errors import ParameterError
from servoshape.lti import DiscreteModel
from servoshape.metrics import NEVER
from servoshape.seek import ClosedLoop, seek, seek_table
from servoshape.seek.problem import _make_spec, _Problem
from servoshape.seek.table import _ReachLP


def _loop() -> ClosedLoop:
    """Double integrator (dt = 1) with a one-sample input delay, PD controller."""
    A = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    G = DiscreteModel(A, [[0.0], [0.0], [1.0]], [[1.0, 0.0, 0.0]], [[0.0]], 1.0)
    C = DiscreteModel([[0.0]], [[1.0]], [[-0.2]], [[0.22]], 1.0)
    return ClosedLoop.from_plant(G, C, references="r1")


LENGTHS = [1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 20.0, 30.0, 45.0, 60.0]
OPTS = {"u_max": 1.0}


@pytest.fixture(scope="module")
def table() -> object:
    return seek_table(_loop(), LENGTHS, 0.1, control_horizon=25, grow=True, energy=False, **OPTS)


def test_table_equals_independent_seeks(table: object) -> None:
    """k* per length = the bisection of seek() at the same (N, M), both certified."""
    tab = table
    loop = _loop()
    for i, t in enumerate(LENGTHS):
        ref = seek(
            loop,
            t,
            0.1,
            horizon=int(tab.horizons[i]),  # type: ignore[attr-defined]
            control_horizon=int(tab.control_horizons[i]),  # type: ignore[attr-defined]
            objective="feasible",
            solver="highs",
            **OPTS,  # type: ignore[arg-type]
        )
        assert tab.k_star[i] == ref.k_star, t  # type: ignore[attr-defined]
        assert ref.minimal_for_horizon is True
        assert tab.minimal_for_horizon[i]  # type: ignore[attr-defined]
        assert tab.k_star_minimal[i] is bool(tab.k_star[i] == tab.k_star_bound[i])  # type: ignore[attr-defined]
        assert tab.evidence[i] in ("proof", "bottom")  # type: ignore[attr-defined]
    assert bool(np.all(tab.minimal_for_horizon))  # type: ignore[attr-defined]


def test_one_sample_less_is_infeasible_by_an_independent_lp(table: object) -> None:
    pytest.importorskip("cvxpy", reason="needs the conic extra: pip install servoshape[conic]")
    tab = table
    loop = _loop()
    for i, t in enumerate(LENGTHS):
        k = int(tab.k_star[i])  # type: ignore[attr-defined]
        kw = {
            "horizon": int(tab.horizons[i]),  # type: ignore[attr-defined]
            "control_horizon": int(tab.control_horizons[i]),  # type: ignore[attr-defined]
            "objective": "feasible",
            "solver": "cvxpy",
        }
        at = seek(loop, t, 0.1, k_star=k, **kw, **OPTS)  # type: ignore[arg-type]
        below = seek(loop, t, 0.1, k_star=k - 1, **kw, **OPTS)  # type: ignore[arg-type]
        assert at.feasible, t
        assert not below.feasible, t


def test_references_hold_the_band_and_the_limit(table: object) -> None:
    """Re-simulated: r, then the residual r_s, stays in the band from k* on, |u| <= 1."""
    tab = table
    loop = _loop()
    for i, t in enumerate(LENGTHS):
        R = tab.r[i]  # type: ignore[attr-defined]
        assert R.shape == (tab.control_horizons[i], 1)  # type: ignore[attr-defined]
        sim = loop.simulate(np.vstack([R, np.tile(loop.residual(t), (300, 1))]))
        k = int(tab.k_star[i])  # type: ignore[attr-defined]
        assert np.max(np.abs(sim["y"][k:, 0] - t)) <= 0.1 + 1e-6
        assert np.max(np.abs(sim["u"][:, 0])) <= 1.0 + 1e-6


def test_horizon_policy_grows_one_horizon_to_cover_the_longest_seek(table: object) -> None:
    tab = table
    M = tab.control_horizons  # type: ignore[attr-defined]
    k = tab.k_star  # type: ignore[attr-defined]
    # one policy horizon for the table; rows above their horizon-free bound grow further
    assert int(M.min()) > 25  # grown from the first
    grown = M > M.min()
    assert bool(np.all(k[grown] == tab.k_star_bound[grown]))  # type: ignore[attr-defined]
    assert 1.3 * k.max() + 20 <= tab.control_horizon  # type: ignore[attr-defined]
    assert 2 <= tab.rebuilds <= 8  # type: ignore[attr-defined]
    assert bool(np.all(np.diff(k) >= 0))  # longer seeks never take less time
    # the same lengths with the first horizon fixed: the long ones do not fit
    fixed = seek_table(_loop(), LENGTHS, 0.1, control_horizon=10, horizon=30, energy=False, **OPTS)
    assert 0 < fixed.feasible_count < len(LENGTHS)
    assert fixed.evidence[-1] == "infeasible"
    assert bool(np.all(fixed.control_horizons == 10))


def test_reach_curve_is_monotone_and_brackets_every_k_star(table: object) -> None:
    tab = table
    reach, kk = tab.reach, tab.reach_k  # type: ignore[attr-defined]
    assert reach.shape == (kk.size, 2)
    assert bool(np.all(np.diff(kk) > 0))
    ok = np.isfinite(reach[:, 1])
    assert bool(np.all(np.diff(reach[ok, 1]) >= -1e-9))  # longer k*: longer reach
    # from the block of each length: its reach at k* holds it (checked via seek above)
    assert float(np.nanmax(reach[:, 1])) >= max(LENGTHS)


def test_unsorted_signed_lengths_and_energy() -> None:
    loop = _loop()
    lengths = [12.0, -3.0, 8.0, 3.0, 0.0]
    tab = seek_table(loop, lengths, 0.1, control_horizon=20, horizon=60, **OPTS)
    for i, t in enumerate(lengths):
        ref = seek(loop, t, 0.1, control_horizon=20, horizon=60, **OPTS)  # type: ignore[arg-type]
        assert tab.k_star[i] == ref.k_star, t
        np.testing.assert_allclose(tab.energy[i], ref.energy, rtol=1e-6, atol=1e-9)
    # the loop is symmetric: -3 and 3 take as long
    assert tab.k_star[1] == tab.k_star[3]
    assert tab.evidence[4] == "bottom"


def test_tight_targeting_bounds_take_the_full_scan() -> None:
    """Targeting bounds inside the band of a length: reaches are not nested."""
    loop = _loop()
    lengths = [2.0, 4.0]
    kw = {"control_horizon": 20, "horizon": 60, "y_bounds": (-0.05, 3.0), **OPTS}
    tab = seek_table(loop, lengths, 0.1, energy=False, **kw)  # type: ignore[arg-type]
    for i, t in enumerate(lengths):
        ref = seek(loop, t, 0.1, objective="feasible", solver="highs", **kw)  # type: ignore[arg-type]
        assert tab.k_star[i] == (ref.k_star if ref.feasible else NEVER), t
        if ref.feasible:
            assert tab.minimal_for_horizon[i]
            assert tab.k_star_minimal[i] is bool(tab.k_star[i] == tab.k_star_bound[i])


@settings(max_examples=15, deadline=None)
@given(
    gain=st.floats(0.5, 2.0),
    u_max=st.floats(0.5, 3.0),
    eps=st.floats(0.02, 0.5),
    t=st.floats(0.5, 40.0),
)
def test_certificate_bounds_the_lp_optimum(gain: float, u_max: float, eps: float, t: float) -> None:
    """The checked dual bound is >= the LP maximum and tight to 1e-6 (relative)."""
    A = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    G = DiscreteModel(A, [[0.0], [0.0], [gain]], [[1.0, 0.0, 0.0]], [[0.0]], 1.0)
    C = DiscreteModel([[0.0]], [[1.0]], [[-0.2]], [[0.22]], 1.0)
    loop = ClosedLoop.from_plant(G, C, references="r1")
    args = (1.0, eps, u_max, None, None, None, None, None, None, None, None, None)
    pb = _Problem([loop], _make_spec([loop], *args), 80, 30)
    lp = _ReachLP(pb, t, -64.0, 64.0, 1e6 * t)
    for k in (25, 12, 6):
        status, tau, _x, dual = lp.extreme(k, 1.0)
        assert status == "optimal"
        if tau >= 64.0 * (1.0 - 1e-9):
            continue  # at the length cap the LP has no certificate, by design
        assert dual is not None
        bound = lp.certify(dual, refine=True)
        assert tau <= bound <= tau + 1e-6 * max(1.0, abs(tau))


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"control_horizon": 0}, "control_horizon must be >= 1"),
        ({"control_horizon": 20, "horizon": 10}, "horizon N=10 must be >= control_horizon"),
        ({"margin": -1}, "margin must be an integer >= 0"),
        ({"bogus": 1.0}, "unknown options"),
        ({"solver": "nope"}, "solver"),
    ],
)
def test_bad_options(kw: dict[str, object], match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        seek_table(_loop(), [1.0], 0.1, u_max=1.0, **kw)  # type: ignore[arg-type]


def test_bad_lengths_and_mimo_loops() -> None:
    with pytest.raises(ParameterError, match="at least one seek length"):
        seek_table(_loop(), [], 0.1, u_max=1.0)
    with pytest.raises(ParameterError, match="lengths must be finite"):
        seek_table(_loop(), [1.0, np.nan], 0.1, u_max=1.0)
    G = DiscreteModel(np.eye(2), np.eye(2), np.eye(2), np.zeros((2, 2)), 1.0)
    with pytest.raises(ParameterError, match="needs one plant output"):
        seek_table(ClosedLoop.from_plant(G), [1.0], 0.1)


@pytest.mark.parametrize(
    "limits",
    [
        {"du_max": 0.4},  # each set moves some k* (unconstrained: 3, 5, 14, 19)
        {"r_max": 12.0},  # 20 tracks cannot be reached: infeasible
        {"r_max": 21.0},
        {"dr_max": 2.0},
        {"du_max": 0.5, "dr_max": 3.0, "r_max": 22.0},
    ],
)
def test_every_constraint_group_matches_seek(limits: dict[str, float]) -> None:
    """Rate, reference and reference-rate rows scale with the length like the others."""
    loop = _loop()
    lengths = [1.0, 4.0, 10.0, 20.0]
    kw = {"control_horizon": 30, "horizon": 80, **OPTS, **limits}
    tab = seek_table(loop, lengths, 0.1, energy=False, **kw)  # type: ignore[arg-type]
    for i, t in enumerate(lengths):
        ref = seek(loop, t, 0.1, objective="feasible", solver="highs", **kw)  # type: ignore[arg-type]
        assert tab.k_star[i] == (ref.k_star if ref.feasible else NEVER), (t, limits)
        if ref.feasible:
            assert tab.minimal_for_horizon[i]
            assert tab.k_star_minimal[i] is bool(tab.k_star[i] == tab.k_star_bound[i])


def test_a_failed_reach_lp_does_not_stop_the_walk(monkeypatch: pytest.MonkeyPatch) -> None:
    """An "unknown" LP decides nothing: lengths below it still get their k*, unproven at it."""
    ref = seek_table(_loop(), LENGTHS, 0.1, control_horizon=25, energy=False, **OPTS)
    k_fail = int(ref.k_star[LENGTHS.index(12.0)]) - 1  # the certificate of 12 tracks
    real = _ReachLP.extreme

    def flaky(self: _ReachLP, k: int, sense: float) -> tuple[str, float, None, None]:
        if k == k_fail:
            return "unknown", float("nan"), None, None
        return real(self, k, sense)  # type: ignore[return-value]

    monkeypatch.setattr(_ReachLP, "extreme", flaky)
    tab = seek_table(_loop(), LENGTHS, 0.1, control_horizon=25, energy=False, **OPTS)
    np.testing.assert_array_equal(tab.k_star, ref.k_star)
    for i, k in enumerate(tab.k_star):
        expected = "unknown" if k - 1 == k_fail else ref.evidence[i]
        assert tab.evidence[i] == expected, LENGTHS[i]


def test_boettcher2012_table_is_non_decreasing_in_length(monkeypatch: pytest.MonkeyPatch) -> None:
    """Sparse blocks with their own horizons once let 90 tracks settle after 130 (130 vs 107
    samples); the 130-track design scaled by 90/130 settles 90 tracks by the same k*, and
    the grown table is non-decreasing and certified over every horizon."""
    from servoshape.metrics import settle_index
    from servoshape.seek import plant_seek_setup
    from servoshape.seek import table as tmod

    loop = plant_seek_setup("boettcher2012").loops[0]
    L = [60.0, 90.0, 130.0, 190.0, 270.0]
    lim = {"u_max": 3000.0}
    seen: list[tmod.SeekTable] = []  # the raw first scan, as seek_table passes it on
    monotone = tmod._monotone

    def spy(tab: tmod.SeekTable, limits: dict[str, float]) -> tmod.SeekTable:
        seen.append(tab)
        return monotone(tab, limits)

    monkeypatch.setattr(tmod, "_monotone", spy)
    full = seek_table(loop, L, 0.1, u_max=3000.0, energy=False, formulation="sparse")
    raw = seen[0]
    assert raw.formulations == ("sparse",) * 5
    assert np.any(np.diff(raw.k_star) < 0), raw.k_star.tolist()  # the defect, before
    mono = monotone(raw, lim)
    assert np.all(np.diff(mono.k_star) >= 0), mono.k_star.tolist()
    assert mono.scaled_from.tolist()[:3] == [2, 2, -1], mono.scaled_from.tolist()
    assert np.all(np.diff(full.k_star) >= 0), full.k_star.tolist()
    assert full.minimal.all(), (full.k_star.tolist(), full.k_star_bound.tolist())
    assert np.all(full.k_star <= mono.k_star)
    assert np.all(full.k_star_bound <= full.k_star)
    for tab in (mono, full):
        for i, t in enumerate(L):
            R = np.asarray(tab.r[i])
            N = int(tab.horizons[i])
            sim = loop.simulate(np.vstack([R, np.tile(loop.residual(t), (N - R.shape[0], 1))]))
            s = settle_index(sim["y"][:, 0], t, 0.1)
            assert s is not None
            assert s <= tab.k_star[i]
            assert float(np.max(np.abs(sim["u"]))) <= 3000.0 * (1 + 1e-7)


def test_monotone_rows_need_limits_that_admit_zero() -> None:
    """A limit that excludes 0 (here du in [0.01, 1]) voids the scaling argument."""
    from servoshape.seek.table import _limits_hold_zero

    assert _limits_hold_zero({"u_max": 1.0, "du_max": (-1.0, 2.0), "y_bounds": (-0.5, 9.0)})
    assert not _limits_hold_zero({"du_max": (0.01, 1.0)})
    assert not _limits_hold_zero({"y_bounds": (0.5, 9.0)})


def test_a_certified_k_star_does_not_depend_on_the_other_lengths() -> None:
    """issue 20: k*(3) once came out 7 or 11 depending on the table's longest length."""
    from servoshape.seek import plant_seek_setup

    loop = plant_seek_setup("boettcher2012").loops[0]
    got = {}
    for L in ([3.0], [1.0, 3.0], [3.0, 100.0]):
        tab = seek_table(loop, L, 0.1, u_max=3000.0, energy=False)
        i = L.index(3.0)
        assert tab.minimal[i], (L, tab.k_star.tolist(), tab.k_star_bound.tolist())
        got[tuple(L)] = int(tab.k_star[i])
    assert len(set(got.values())) == 1, got


def _variant(gain: float) -> ClosedLoop:
    """:func:`_loop` with the plant gain scaled (a drive of the same line)."""
    A = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    G = DiscreteModel(A, [[0.0], [0.0], [gain]], [[1.0, 0.0, 0.0]], [[0.0]], 1.0)
    C = DiscreteModel([[0.0]], [[1.0]], [[-0.2]], [[0.22]], 1.0)
    return ClosedLoop.from_plant(G, C, references="r1")


@pytest.mark.parametrize("gains", [(1.15,), (0.9, 1.2)])
def test_robust_table_settles_every_model_and_matches_the_robust_seek(
    gains: tuple[float, ...],
) -> None:
    """models=: one reference per row settles every model by k*; k* = seek(models=...)'s."""
    loop, others = _loop(), [_variant(g) for g in gains]
    lengths = [1.0, 3.0, 8.0, 20.0]
    tab = seek_table(loop, lengths, 0.1, control_horizon=30, energy=False, models=others, **OPTS)
    nominal = seek_table(loop, lengths, 0.1, control_horizon=30, energy=False, **OPTS)
    assert tab.models == 1 + len(gains)
    assert np.all(tab.k_star >= nominal.k_star)  # a joint design never settles sooner
    assert np.any(tab.k_star > nominal.k_star)  # the variants cost samples here
    for i, t in enumerate(lengths):
        k = int(tab.k_star[i])
        R = np.vstack([tab.r[i], np.tile(loop.residual(t), (300, 1))])
        for lp in (loop, *others):
            sim = lp.simulate(R)
            assert np.max(np.abs(sim["y"][k:, 0] - t)) <= 0.1 + 1e-6, (t, lp)
            assert np.max(np.abs(sim["u"][:, 0])) <= 1.0 + 1e-6
        ref = seek(
            loop, t, 0.1, horizon=int(tab.horizons[i]),
            control_horizon=int(tab.control_horizons[i]), objective="feasible",
            solver="highs", models=others, **OPTS,  # type: ignore[arg-type]
        )  # fmt: skip
        assert ref.k_star == k, t
        # the joint horizon-free bound (one relaxation of every model) certifies the row
        assert tab.k_star_bound[i] <= k
        assert tab.k_star_minimal[i] is bool(tab.k_star_bound[i] == k)
    assert tab.minimal_for_horizon.all()


def test_robust_table_is_dense_only() -> None:
    with pytest.raises(ParameterError, match="several models"):
        seek_table(_loop(), [1.0], 0.1, formulation="sparse", models=[_variant(1.1)], **OPTS)  # type: ignore[arg-type]


@settings(max_examples=12, deadline=None)
@given(
    g1=st.floats(0.7, 0.95),
    g2=st.floats(1.05, 1.4),
    u_max=st.floats(0.5, 3.0),
    eps=st.floats(0.02, 0.5),
    t=st.floats(0.5, 40.0),
)
def test_constraint_generation_gives_the_full_lps_reach(
    g1: float, g2: float, u_max: float, eps: float, t: float
) -> None:
    """The reach LP on a working set of rows (added while violated) is the full LP's.

    Same status and ``tau`` at every ``k`` and sense; the dual of the working rows
    (zero on the others) is a certificate of the full LP, checked on every row.
    """
    loops = [_loop(), _variant(g1), _variant(g2)]
    args = (1.0, eps, u_max, None, None, None, None, None, None, None, None, None)
    pb = _Problem(loops, _make_spec(loops, *args), 80, 30)
    full = _ReachLP(pb, t, -64.0, 64.0, 1e6 * t, generate=False)
    cg = _ReachLP(pb, t, -64.0, 64.0, 1e6 * t, generate=True)
    assert not full.generate
    assert cg.generate
    assert cg.lp.n_rows < full.lp.n_rows  # the seed is a subset
    for k in (29, 20, 12, 6, 3, 1):
        for sense in (1.0, -1.0):
            s_full, tau_full, _x, _d = full.extreme(k, sense)
            s_cg, tau_cg, x, dual = cg.extreme(k, sense)
            assert s_cg == s_full, (k, sense)
            if s_cg != "optimal":
                continue
            assert abs(tau_cg - tau_full) <= 1e-7 * max(1.0, abs(tau_full)), (k, sense)
            assert x is not None
            lo, hi = cg.bounds(k)
            g = cg.A @ np.append(x, tau_cg)
            assert np.all(g >= lo - 1e-7)  # every row holds
            assert np.all(g <= hi + 1e-7)
            if dual is not None:
                # an exact bound on the LP optimum (the point meets the rows to 1e-9)
                bound, scale = cg.certify(dual, refine=True), max(1.0, abs(tau_cg))
                assert sense * tau_cg - 1e-9 * scale <= bound <= sense * tau_cg + 1e-6 * scale
    assert cg.rounds > 0  # rows were generated, not all of them
    assert cg.lp.n_rows < full.lp.n_rows


def test_robust_table_with_and_without_constraint_generation(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """seek_table(models=...): the same k*, minimal flags and evidence from the full LPs."""
    import servoshape.seek.table as table_mod

    loop, others = _loop(), [_variant(0.9), _variant(1.2)]
    lengths = [1.0, 3.0, 8.0, 20.0, 45.0]

    def run() -> object:
        return seek_table(loop, lengths, 0.1, energy=False, models=others, **OPTS)

    cg = run()
    monkeypatch.setattr(table_mod, "_CG_MIN_ROWS", 10**9)
    full = run()
    np.testing.assert_array_equal(cg.k_star, full.k_star)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(cg.minimal, full.minimal)  # type: ignore[attr-defined]
    assert cg.evidence == full.evidence  # type: ignore[attr-defined]
    assert cg.k_star_minimal == full.k_star_minimal  # type: ignore[attr-defined]
