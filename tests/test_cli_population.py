"""Tests of the ``servoshape population`` command."""

from __future__ import annotations

import json

import pytest

from servoshape.cli import main


def test_population_json(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["population", "zhou2005", "--distance", "200", "--freq-scatter", "0.02"]
    argv += ["--damping-scatter", "0.05", "--design", "3", "--verify", "5", "--workers", "1"]
    argv += ["--margin", "0.2", "--corners", "none", "--json"]
    rc = main(argv)
    out = capsys.readouterr().out
    assert rc == 0
    data = json.loads(out)
    assert data["k_star"] >= data["nominal_k_star"]
    assert data["n_verify"] == 5
    assert data["n_design"] == 3
    assert 0.0 <= data["fraction_settled"] <= 1.0
    assert data["freq_spread"] == 0.02
    assert data["zeta_spread"] == 0.05
    assert data["n_corners"] == 0
    # the designed command is in the JSON: it moves the nominal drive into the band by k*
    import numpy as np

    from servoshape.plants import resolve_plant
    from servoshape.sim import simulate

    plant = resolve_plant("zhou2005")
    u = np.asarray(data["command"], dtype=float)
    assert data["command_dt"] == plant.input_dt
    assert u.size >= data["k_star"]
    assert np.any(u != 0.0)
    assert np.max(np.abs(u)) <= plant.seek_defaults.u_max * (1 + 1e-9)
    y = np.asarray(simulate(plant.discrete(0), np.concatenate([u, np.zeros(200)])))[:, 0]
    band = plant.seek_defaults.settle_band
    assert np.max(np.abs(y[data["k_star"] :] - 200.0)) <= band * (1 + 1e-6)


def test_population_rejects_bad_corners(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["population", "zhou2005", "--distance", "200", "--corners", "x"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "--corners" in err
