"""The per-plant seek set-up (``servoshape.seek.setup``)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.errors import ParameterError
from servoshape.metrics import in_band
from servoshape.plants import get_plant
from servoshape.seek import plant_seek_setup


def test_sources_record_where_each_option_came_from() -> None:
    s = plant_seek_setup("boettcher2012", u_max=2000.0)
    assert s.options["u_max"] == 2000.0
    assert s.sources["u_max"] == "argument"
    assert s.sources["control_horizon"] == "plant"
    assert s.sources["du_max"] == "default"
    assert s.to_dict()["closed_loop"] is True


def test_open_loop_velocity_limit_is_an_extra_output() -> None:
    s = plant_seek_setup("zhou2005")
    assert not s.closed_loop
    row, lo, hi = s.output_bounds["velocity"]
    assert (lo, hi) == (-100.0, 100.0)
    # the appended state integrates Ka u: a unit input step moves it by Kc per sample
    G = s.loops[0].model
    x = np.zeros(G.n_states)
    for _ in range(3):
        x = G.A @ x + G.B[:, 0] * 1.0
    assert_allclose(row @ x[: row.size], 3 * 1.3, rtol=1e-12)


@pytest.mark.slow
def test_hold_from_settle_ends_the_command_by_k_star() -> None:
    s = plant_seek_setup("nss-v2-seek")
    free = s.run(10.0)
    held = s.run(10.0, hold_from_settle=True)
    assert held.feasible
    assert held.k_star_minimal
    assert held.k_star >= free.k_star  # a constraint more can only delay the settle
    assert_allclose(held.r[held.k_star :], 0.0, atol=1e-12)
    assert np.all(in_band(held.y[held.k_star :], 10.0, 0.1))
    # one sample less is infeasible: the same problem at k* - 1 does not exist
    less = s.run(10.0, hold_from_settle=True, k_star=held.k_star - 1)
    assert not less.feasible


def test_multirate_and_input_filter_are_in_the_loop() -> None:
    p = get_plant("nss-v1")
    s = plant_seek_setup("nss-v1", u_max=1.0, settle_band=0.1)
    assert s.dt == p.dt
    assert p.multirate == 2
    loop = s.loops[0]
    assert np.max(np.abs(loop.poles())) < 1.0  # the baseline loop with notches, lifted
    assert loop.model.dt == p.dt


def test_bad_options_name_the_parameter() -> None:
    with pytest.raises(ParameterError, match="variant must be in"):
        plant_seek_setup("zhou2005", variant=9)
    with pytest.raises(ParameterError, match="references must be"):
        plant_seek_setup("boettcher2012", references="r3")
    with pytest.raises(ParameterError, match="settle_band: plant 'nss-v1' has no default"):
        plant_seek_setup("nss-v1").run(1.0)


def test_a_seek_beyond_the_default_horizons_goes_sparse() -> None:
    """boettcher2012's defaults (N 300, M 100) cannot hold a 300-track seek; the sparse LP can."""
    from servoshape.seek import seek, sparse_seek

    ps = plant_seek_setup("boettcher2012")
    loop, eps = ps.loops[0], ps.settle_band
    assert eps is not None
    assert not seek(loop, 300.0, eps, **ps.seek_kwargs()).feasible  # dense, plant horizons
    res = ps.run(300.0)
    assert res.formulation == "sparse"
    assert res.feasible
    assert res.k_star_minimal is True
    assert res.settle_samples is not None
    assert res.k_star is not None
    assert res.settle_samples <= res.k_star
    assert np.all(in_band(res.y[res.k_star :], 300.0, eps))
    assert float(np.max(np.abs(res.u))) <= 3000.0 * (1 + 1e-6)
    # M grown past sparse_seek's own policy until k* meets the horizon-free bound
    assert res.k_star <= sparse_seek(loop, 300.0, eps, u_max=3000.0).k_star
    assert res.k_star_bound is not None
    assert res.k_star >= res.k_star_bound
    # horizons given by the caller are kept: dense, infeasible
    assert ps.run(300.0, control_horizon=100).formulation == "dense"


def test_the_sparse_fallback_stops_at_its_cap(monkeypatch: pytest.MonkeyPatch) -> None:
    """A seek beyond the fallback's horizon cap is infeasible with a diagnosis, not a long run."""
    import servoshape.seek.setup as setup_mod

    monkeypatch.setattr(setup_mod, "_SPARSE_MAX_M", 150)
    res = plant_seek_setup("boettcher2012").run(1000.0)
    assert not res.feasible
    assert res.formulation == "dense"
    assert res.diagnosis is not None
    assert "sparse formulation found no k*" in res.diagnosis
