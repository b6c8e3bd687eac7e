"""Tests of the boettcher2012 plant: model, PID margins, closed loop, calibration."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.errors import ParameterError
from servoshape.lti import c2d
from servoshape.plants import get_plant
from servoshape.plants._tables import NSS_V2_MODES
from servoshape.plants.boettcher2012 import (
    CALIBRATION,
    DAC_GAIN,
    DT,
    U_MAX,
    boettcher_closed_loop,
    boettcher_controller,
    boettcher_plant_model,
)


def test_registry_record() -> None:
    p = get_plant("boettcher2012")
    assert p.dt == pytest.approx(1 / 21600, rel=1e-15)
    assert p.input_dt == p.dt
    assert p.n_variants == 18
    assert p.limits["u_max"] == 3000.0
    assert p.units == {"input": "DAC", "output": "track"}
    assert p.extras["calibration"]["dac_gain"] == DAC_GAIN
    assert p.track_following.sectors * p.extras["rpm"] / 60 == pytest.approx(21600.0)
    assert p.controller is not None


@pytest.mark.parametrize("f", [50.0, 1000.0, 4100.0, 9000.0])
def test_plant_frequency_response_independent(f: float) -> None:
    """Nominal plant against the modal formula typed from the NSS v2 table."""
    w = 2 * np.pi * f
    s = 1j * w
    h = 1 / s**2
    for fn, z, k in NSS_V2_MODES[1:]:
        wn = 2 * np.pi * fn
        h += k / (s**2 + 2 * z * wn * s + wn**2)
    h *= DAC_GAIN * np.exp(-s * DT)
    got = boettcher_plant_model(0).freqresp([f])[0, 0, 0]
    assert_allclose(got, h, rtol=1e-10)


def test_plant_discrete_delay_and_gain() -> None:
    G = c2d(boettcher_plant_model(0), DT)
    h = G.markov(4)[:, 0, 0]
    # one sample of computation delay + ZOH: nothing before k = 2
    assert_allclose(h[:2], 0.0, atol=1e-15)
    # the rigid body alone gives K dt^2 / 2 at k = 2; the modes add their own share
    rigid = c2d(
        type(boettcher_plant_model(0))(
            np.array([[0.0, 1.0], [0.0, 0.0]]), [[0.0], [DAC_GAIN]], [[1.0, 0.0]], [[0.0]], DT
        ),
        DT,
    )
    assert_allclose(rigid.markov(3)[2, 0, 0], DAC_GAIN * DT**2 / 2, rtol=1e-12)
    assert abs(h[2] - DAC_GAIN * DT**2 / 2) < DAC_GAIN * DT**2


def test_variants_follow_nss_rows() -> None:
    p = get_plant("boettcher2012")
    # variant 7 (index 6): Fn row 2 (+1, +2.5, +0.5, ... %), hdd-models.md 1.3
    freqs = [m.freq for m in p.variant(6).modes]
    assert_allclose(freqs, [0.0, 3030.0, 4202.5, 5025.0, 7035.0, 12361.5, 16482.0])
    # gain row 2 flips modes 2 and 4 and scales mode 3 by 1.2
    res = [m.residue for m in p.variant(1).modes]
    assert_allclose(res, [1.0, 0.01, -1.2, -0.3, -1.0, 1.0, -1.0])
    with pytest.raises(ParameterError, match=r"variant must be in 0\.\.17"):
        boettcher_plant_model(18)


def _loop_numbers(variant: int) -> tuple[float, float, float, float, float]:
    G = c2d(boettcher_plant_model(variant), DT)
    C = boettcher_controller()
    f = np.logspace(1, np.log10(10799.0), 6000)
    L = G.freqresp(f)[:, 0, 0] * C.freqresp(f)[:, 0, 0]
    mag = np.abs(L)
    i = int(np.nonzero(np.diff(np.sign(mag - 1)))[0][0])
    pm = 180.0 + np.degrees(np.angle(L[i]))
    smax = float(np.max(1 / np.abs(1 + L)))
    pole = float(np.max(np.abs(boettcher_closed_loop(variant).poles())))
    return float(f[i]), float(pm), smax, pole, float(np.max(mag[f > 2000]))


@pytest.mark.parametrize("variant", range(18))
def test_pid_margins_every_variant(variant: int) -> None:
    fc, pm, smax, pole, lhf = _loop_numbers(variant)
    assert 295.0 < fc < 310.0
    assert pm > 40.0
    assert smax < 1.6
    assert pole < 1.0
    assert lhf < 0.7


def test_closed_loop_matches_seek_builder() -> None:
    from servoshape.seek import ClosedLoop

    G = c2d(boettcher_plant_model(0), DT)
    C = boettcher_controller()
    loop = ClosedLoop.from_plant(G, C, references="r1")
    T = boettcher_closed_loop(0)
    m_seek = loop.markov(60)[:, :2, 0]
    assert_allclose(T.markov(60)[:, :, 0], m_seek, rtol=1e-9, atol=1e-9 * np.max(abs(m_seek)))
    assert_allclose(T.dcgain()[:, 0], [1.0, 0.0], atol=1e-9)
    # D_C != 0: the set point reaches u_G in the same sample
    assert T.D[1, 0] == pytest.approx(float(C.D[0, 0]))
    assert T.D[1, 0] > 0


def test_calibration_headline_figures() -> None:
    """The paper's 10 and 24 samples (+-1), |u_G| <= 3000, r1 shaped, P2 = 0."""
    from servoshape.seek import ClosedLoop, seek

    p = get_plant("boettcher2012")
    loop = ClosedLoop.from_plant(p.discrete(0), p.controller, references="r1")
    kw = {
        "u_max": U_MAX,
        "horizon": p.seek_defaults.horizon,
        "control_horizon": p.seek_defaults.control_horizon,
        "objective": "feasible",
    }
    short = seek(loop, 10.0, 0.1, **kw)
    long = seek(loop, 100.0, 10.0, **kw)
    assert short.feasible
    assert long.feasible
    assert short.k_star_minimal
    assert long.k_star_minimal
    assert short.k_star == CALIBRATION["kmin_10_track"]
    assert long.k_star == CALIBRATION["kmin_100_track_loose"]
    assert abs(short.k_star - 10) <= 1
    assert abs(long.k_star - 24) <= 1
    for res, target, eps in ((short, 10.0, 0.1), (long, 100.0, 10.0)):
        assert np.max(np.abs(res.u)) <= U_MAX * (1 + 1e-6)
        assert np.all(np.abs(res.y[res.k_star :] - target) <= eps * (1 + 1e-6))
