"""Tests of the fast simulation engine and the NSS closed loop."""

from __future__ import annotations

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy import signal
from scipy.linalg import block_diag as sla_block_diag

from servoshape.errors import DimensionError, ParameterError, UnstableError
from servoshape.loops.track_following import (
    closed_loop_cases,
    nss_closed_loop,
    simulate_closed_loop,
)
from servoshape.lti import DiscreteModel, delay_line
from servoshape.plants import get_plant
from servoshape.sim import (
    _clear_cache,
    _loop,
    _prepare,
    _prepared,
    simulate,
    simulate_many,
)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def _random_stable(
    rng: np.random.Generator, n: int, m: int, p: int, radius: float
) -> DiscreteModel:
    A = rng.standard_normal((n, n))
    A *= radius / np.max(np.abs(np.linalg.eigvals(A)))
    return DiscreteModel(
        A,
        rng.standard_normal((n, m)),
        rng.standard_normal((p, n)),
        rng.standard_normal((p, m)),
        1.0,
    )


@pytest.mark.parametrize(("n", "m", "p"), [(1, 1, 1), (3, 2, 1), (8, 1, 3), (25, 1, 1), (25, 3, 2)])
def test_against_forced_response(rng, n, m, p):
    G = _random_stable(rng, n, m, p, 0.97)
    u = rng.standard_normal((3000, m))
    x0 = rng.standard_normal(n)
    y = simulate(G, u, x0=x0)
    ref = control.forced_response(G.to_control(), np.arange(3000), u.T, X0=x0).outputs
    ref = np.atleast_2d(ref)
    assert y.shape == (3000, p)
    assert _rel(y.T, ref) < 1e-9


def test_against_dlsim(rng):
    G = _random_stable(rng, 12, 2, 1, 0.995)
    u = rng.standard_normal((2000, 2))
    _, yref, _ = signal.dlsim(G.to_dlti(), u)
    assert _rel(simulate(G, u), yref) < 1e-9


@pytest.mark.parametrize("name", ["nss-v1", "nss-v2-seek"])
def test_plants_open_loop(rng, name):
    """Delay state (z = 0) and the rigid-body double integrator (Jordan block at z = 1)."""
    p = get_plant(name)
    G = p.discrete(p.n_variants - 1)
    prep = _prepare(G)
    assert not prep.fallback
    u = np.r_[rng.standard_normal(200) * 1e-3, np.zeros(6000)]
    y = simulate(G, u)
    assert _rel(y.T, _loop(G, u[None], None)) < 1e-10


def test_double_integrator_exact():
    G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    y = simulate(G, np.ones(1001))[:, 0]
    k = np.arange(1001)
    assert_allclose(y, 0.5 * k**2, rtol=1e-12, atol=1e-12)


def test_repeated_complex_pair_fallback_is_correct(rng):
    blk = np.array([[0.9, 0.2], [-0.2, 0.9]])
    A = np.block([[blk, np.eye(2)], [np.zeros((2, 2)), blk]])  # defective complex pair
    G = DiscreteModel(A, rng.standard_normal((4, 1)), rng.standard_normal((1, 4)), [[0.0]], 1.0)
    u = rng.standard_normal(500)
    assert _rel(simulate(G, u).T, _loop(G, u[None], None)) < 1e-12


@settings(max_examples=25, deadline=None)
@given(
    st.integers(min_value=1, max_value=10),
    st.floats(min_value=0.2, max_value=0.999),
    st.integers(min_value=0, max_value=2**31),
)
def test_property_matches_recursion(n, radius, seed):
    rng = np.random.default_rng(seed)
    G = _random_stable(rng, n, 2, 2, radius)
    u = rng.standard_normal((300, 2))
    x0 = rng.standard_normal(n)
    assert _rel(simulate(G, u, x0=x0).T, _loop(G, u.T, x0)) < 1e-9


def test_simulate_many(rng):
    Gs = [_random_stable(rng, 4, 1, 1, 0.9) for _ in range(3)]
    u = rng.standard_normal(100)
    Y = simulate_many(Gs, u)
    assert Y.shape == (3, 100, 1)
    for G, y in zip(Gs, Y, strict=True):
        assert_allclose(y, simulate(G, u), rtol=0, atol=0)


def _similar(rng: np.random.Generator, A0: np.ndarray, m: int, p: int) -> DiscreteModel:
    """A model with the poles (and Jordan structure) of ``A0`` in a random basis."""
    n = A0.shape[0]
    S = np.eye(n) + 0.3 * rng.standard_normal((n, n))
    A = S @ A0 @ np.linalg.inv(S)
    return DiscreteModel(
        A,
        rng.standard_normal((n, m)),
        rng.standard_normal((p, n)),
        rng.standard_normal((p, m)),
        1.0,
    )


def _rotation(r: float, th: float) -> np.ndarray:
    return r * np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]])


def test_fast_path_simple_poles(rng):
    """Simple poles: one eigendecomposition, only 1x1/2x2 blocks, D folded into a section."""
    G = _random_stable(rng, 25, 3, 2, 0.98)
    prep = _prepare(G)
    assert not prep.fallback
    assert prep.folded
    assert {b.kind for b in prep.blocks} == {"pair"}
    assert max(s.den.size for s in prep.sections) <= 9
    u = rng.standard_normal((4000, 3))
    x0 = rng.standard_normal(25)
    assert _rel(simulate(G, u, x0=x0).T, _loop(G, u.T, x0)) < 1e-9


@pytest.mark.parametrize(("lam", "size"), [(0.9, 2), (1.0, 2), (-0.5, 2), (0.9, 3), (1.0, 3)])
def test_repeated_real_poles_with_simple_rest(rng, lam, size):
    """A Jordan block split off by Schur + Sylvester, the simple rest by one eig.

    Size 2 in a dense random basis; size 3 (poles split by eps^(1/3) in a dense
    basis, beyond any modal method) in an exact basis: permutation and
    power-of-two scaling.
    """
    J = lam * np.eye(size) + np.diag(np.ones(size - 1), 1)
    A0 = sla_block_diag(J, _rotation(0.95, 0.4), _rotation(0.8, 2.0), [[0.3]], [[-0.7]])
    if size == 2:
        G = _similar(rng, A0, 2, 2)
    else:
        n = A0.shape[0]
        P = np.eye(n)[rng.permutation(n)] * 2.0 ** rng.integers(-3, 4, n)
        A = P @ A0 @ np.linalg.inv(P)
        G = DiscreteModel(
            A, rng.standard_normal((n, 2)), rng.standard_normal((2, n)), np.zeros((2, 2)), 1.0
        )
    prep = _prepare(G)
    assert not prep.fallback
    assert size == 2 or "jordan" in {b.kind for b in prep.blocks}
    u = rng.standard_normal((600, 2))
    x0 = rng.standard_normal(G.n_states)
    ref = _loop(G, u.T, x0)
    assert _rel(simulate(G, u, x0=x0).T, ref) < 1e-9


def test_delay_states_at_zero(rng):
    """Delay line (nilpotent block at z = 0) in series with lightly damped modes."""
    modes = _similar(rng, sla_block_diag(_rotation(0.999, 0.05), _rotation(0.99, 1.3)), 1, 1)
    G = delay_line(1, 4, 1.0).series(modes)
    prep = _prepare(G)
    assert not prep.fallback
    assert "jordan" in {b.kind for b in prep.blocks}
    u = rng.standard_normal(3000)
    x0 = rng.standard_normal(G.n_states)
    assert _rel(simulate(G, u, x0=x0).T, _loop(G, u[None], x0)) < 1e-9


@pytest.mark.parametrize("N", [1, 2, 3, 9])
def test_short_records_with_initial_state(rng, N):
    """Records shorter than a section's order: free response and feedthrough still exact."""
    G = _random_stable(rng, 12, 2, 2, 0.95)
    u = rng.standard_normal((N, 2))
    x0 = rng.standard_normal(12)
    assert_allclose(simulate(G, u, x0=x0).T, _loop(G, u.T, x0), rtol=1e-9, atol=1e-12)


@settings(max_examples=10, deadline=None)
@given(st.integers(min_value=0, max_value=2**31), st.booleans())
def test_property_random_batch(seed, per_model):
    """simulate_many on a random batch (shared or per-model inputs, initial states)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 26))
    Gs = [_random_stable(rng, n, 3, 1, float(rng.uniform(0.3, 0.995))) for _ in range(4)]
    u = rng.standard_normal((4, 500, 3) if per_model else (500, 3))
    x0 = rng.standard_normal((4, n))
    Y = simulate_many(Gs, u, x0=x0)
    assert Y.shape == (4, 500, 1)
    for i, G in enumerate(Gs):
        ui = u[i] if per_model else u
        assert _rel(Y[i].T, _loop(G, ui.T, x0[i])) < 1e-9


def test_nss_closed_loops_use_fast_path():
    p = get_plant("nss-v1")
    for L in closed_loop_cases(p)[:6]:
        prep = _prepare(L.select(outputs=[0]))
        assert not prep.fallback
        assert {b.kind for b in prep.blocks} == {"pair"}


def test_decomposition_cache(rng):
    _clear_cache()
    G = _random_stable(rng, 6, 1, 1, 0.9)
    first = _prepared(G)
    assert _prepared(G) is first
    same = DiscreteModel(G.A.copy(), G.B.copy(), G.C.copy(), G.D.copy(), 1.0)
    assert _prepared(same) is first
    u = rng.standard_normal(200)
    y0 = simulate(G, u)
    G.A[0, 0] += 0.01  # changed in place: a new key, a new decomposition
    assert _prepared(G) is not first
    assert _rel(simulate(G, u).T, _loop(G, u[None], None)) < 1e-9
    assert np.max(np.abs(simulate(G, u) - y0)) > 0
    _clear_cache()
    assert _prepared(same) is not first


def test_input_errors(rng):
    G = _random_stable(rng, 3, 2, 1, 0.9)
    with pytest.raises(DimensionError, match=r"u must have shape \(N,\) or \(N, 2\)"):
        simulate(G, np.zeros((10, 3)))
    with pytest.raises(DimensionError, match="x0 must have 3 entries"):
        simulate(G, np.zeros((10, 2)), x0=[1.0])
    with pytest.raises(ParameterError, match="at least one DiscreteModel"):
        simulate_many([], np.zeros(3))


def _brute_force_nss(plant, variant, gain, d, force):
    """Direct multirate loop, written independently of nss_closed_loop."""
    P = plant.discrete(variant)
    C, N = plant.controller, plant.input_filter
    xp, xc, xn = np.zeros(P.n_states), np.zeros(C.n_states), np.zeros(N.n_states)
    pes = np.empty(d.size)
    for k in range(d.size):
        y = float((P.C @ xp)[0])
        pes[k] = y + d[k]
        e = -pes[k]
        u = float((C.C @ xc)[0] + C.D[0, 0] * e)
        xc = C.A @ xc + C.B[:, 0] * e
        for j in range(2):
            v = float((N.C @ xn)[0] + N.D[0, 0] * u)
            xn = N.A @ xn + N.B[:, 0] * u
            xp = P.A @ xp + P.B[:, 0] * gain * (v + force[2 * k + j])
    return pes


@pytest.mark.parametrize(("variant", "gain"), [(0, 1.0), (4, 1.1), (9, 0.9)])
def test_closed_loop_matches_brute_force(rng, variant, gain):
    p = get_plant("nss-v1")
    n = 1500
    d = rng.standard_normal(n) * 0.05
    f = rng.standard_normal(2 * n) * 1e-4
    res = simulate_closed_loop(p, d, f, cases=[(variant, gain)], with_u=True)
    ref = _brute_force_nss(p, variant, gain, d, f)
    assert _rel(res.pes[0], ref) < 1e-9
    assert res.u is not None
    assert res.u.shape == (1, n)
    assert bool(res.stable[0])


def test_closed_loop_all_stable():
    p = get_plant("nss-v1")
    Ls = closed_loop_cases(p)
    assert len(Ls) == 30
    assert all(L.is_stable() for L in Ls)
    assert all(L.n_states == 25 for L in Ls)


def test_unstable_case_is_named():
    p = get_plant("nss-v1")
    hot = DiscreteModel(
        p.controller.A, p.controller.B, 30 * p.controller.C, 30 * p.controller.D, p.dt
    )
    with pytest.raises(UnstableError, match=r"variant 0 .* loop gain 1 is unstable"):
        closed_loop_cases(p, cases=[(0, 1.0)], controller=hot)


def test_closed_loop_input_errors():
    p = get_plant("nss-v1")
    with pytest.raises(DimensionError, match="force must have N\\*2"):
        simulate_closed_loop(p, np.zeros(10), np.zeros(10), cases=[(0, 1.0)])
    with pytest.raises(ParameterError, match="input_dt must divide"):
        nss_closed_loop(p.nominal, p.controller, input_dt=p.dt / 2.5)


def test_cli_simulate_json(capsys):
    import json

    from servoshape.cli import main

    rc = main(["simulate", "nss-v1", "--revolutions", "10", "--seed", "3", "--json"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert len(data["cases"]) == 30
    assert {"nrpe_three_sigma_pct", "rpe_pp_pct", "pes_three_sigma_pct"} <= set(data)
    assert {
        "variant",
        "loop_gain",
        "nrpe_three_sigma_pct",
        "rpe_pp_pct",
        "pes_three_sigma_pct",
        "stable",
    } == set(data["cases"][0])
    assert all(c["stable"] for c in data["cases"])
    assert 6.0 < data["nrpe_three_sigma_pct"] < 11.0


def test_cli_simulate_errors(capsys):
    from servoshape.cli import main

    assert main(["simulate", "nss-v2-seek"]) == 2
    assert "no baseline controller" in capsys.readouterr().err
    assert main(["simulate", "nss-v1", "--revolutions", "1"]) == 2
    assert "--revolutions must be >= 4" in capsys.readouterr().err


def test_engine_imports_no_loop_or_disturbance_module() -> None:
    # layering: sim (engine) <- disturbances <- track_following; no cycle
    import ast
    from pathlib import Path

    import servoshape.disturbances as dist_mod
    import servoshape.sim as sim_mod

    def imported(mod: object) -> set[str]:
        tree = ast.parse(Path(mod.__file__).read_text())  # type: ignore[attr-defined]
        out: set[str] = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module:
                out.add(node.module.lstrip("."))
            elif isinstance(node, ast.Import):
                out |= {a.name for a in node.names}
        return out

    assert not {"disturbances", "track_following"} & imported(sim_mod)
    assert "track_following" not in imported(dist_mod)
