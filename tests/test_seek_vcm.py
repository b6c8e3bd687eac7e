"""Seeks through a real feedback controller: an invented voice-coil drive (issue 11 item 4).

20 kHz, rigid body + three resonances of mixed-sign residues, 1.5-sample input
delay, a lead/PI controller with a 5 kHz low-pass discretised by Tustin (so
it has a zero at z = -1: set-point content at Nyquist never reaches y or u).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as ss
from numpy.testing import assert_allclose

from servoshape.budget import budget
from servoshape.errors import BudgetError, ParameterError, ServoshapeWarning
from servoshape.lti import DiscreteModel, Mode, as_discrete, c2d, modal_sum
from servoshape.seek import ClosedLoop, robust_seek, seek, seek_table
from servoshape.seek.problem import hf_rms

DT = 1 / 20000.0
K = 1e9  # um / (A s^2)
T, EPS, UMAX = 10.0, 0.005, 1.0  # um, um, A


def _plant(res_scale: float = 1.0) -> DiscreteModel:
    ms = [Mode(0.0, 0.0, 1.0)]
    for f, z, r in ((3500.0, 0.03, 0.25), (6100.0, 0.02, -0.12), (8700.0, 0.04, 0.08)):
        ms.append(Mode(f, z, r * res_scale))
    return c2d(modal_sum(K, ms, delay=1.5 * DT), DT)


def _controller() -> DiscreteModel:
    wc = 2 * np.pi * 400.0
    wz, wp, wi, wl = wc / 4, wc * 4, wc / 8, 2 * np.pi * 5000.0
    num = np.polymul([1 / wz, 1], [1, wi])
    den = np.polymul(np.polymul([1 / wp, 1], [1, 0]), [1 / wl, 1])
    kp = 1 / (K / wc**2 * abs((1 + 1j * wc / wz) / (1 + 1j * wc / wp)))
    numd, dend, _ = ss.cont2discrete((kp * num, den), DT, method="bilinear")
    return as_discrete(ss.dlti(np.ravel(numd), dend, dt=DT))


@pytest.fixture(scope="module")
def drive() -> tuple[DiscreteModel, DiscreteModel]:
    return _plant(), _controller()


def test_the_drive_is_what_the_report_describes(drive: tuple[DiscreteModel, DiscreteModel]) -> None:
    G, C = drive
    c_nyq = abs(C.freqresp([0.5 / DT])[0, 0, 0])
    c_dc_side = abs(C.freqresp([400.0])[0, 0, 0])
    assert c_nyq < 1e-9 * c_dc_side  # the Tustin zero at z = -1
    loop = ClosedLoop.from_plant(G, C)
    assert np.max(np.abs(loop.poles())) < 1.0  # the controller stabilises the drive


def test_default_design_uses_both_references_and_is_smooth(
    drive: tuple[DiscreteModel, DiscreteModel],
) -> None:
    G, C = drive
    loop = ClosedLoop.from_plant(G, C)  # default: both references
    res = seek(loop, T, EPS, u_max=UMAX)
    assert res.feasible
    assert res.status == "optimal"
    assert res.k_star_minimal
    assert res.references == ("r1[0]", "r2[0]")
    # no chatter: the content above fs/4 is a small part of the move
    assert res.r_hf is not None
    assert res.r_hf <= 0.1 * T
    assert_allclose(res.r_hf, hf_rms(res.r, loop.residual(T)), rtol=1e-12)
    assert res.overshoot is not None
    assert res.overshoot <= EPS * (1 + 1e-6) + 1e-12
    assert np.max(np.abs(res.u)) <= UMAX * (1 + 1e-6)
    d = res.to_dict()
    assert d["smoothing"] == pytest.approx(0.1)
    assert d["r_hf"] == pytest.approx(res.r_hf)
    assert len(d["smoothing_weights"]) == 2


def test_set_point_only_design_warns_about_its_overshoot(
    drive: tuple[DiscreteModel, DiscreteModel],
) -> None:
    G, C = drive
    loop = ClosedLoop.from_plant(G, C, references="r1")
    with pytest.warns(ServoshapeWarning, match=r"overshoots the target by .*references='both'"):
        res = seek(loop, T, EPS, u_max=UMAX)
    assert res.feasible
    assert res.overshoot is not None
    assert res.overshoot > EPS
    both = seek(ClosedLoop.from_plant(G, C), T, EPS, u_max=UMAX)
    assert both.k_star is not None
    assert res.k_star is not None
    # with the horizons grown to the horizon-free bound the set point alone is as fast
    assert both.k_star <= res.k_star


def test_smoothing_removes_nyquist_chatter_without_changing_k_star(
    drive: tuple[DiscreteModel, DiscreteModel],
) -> None:
    G, C = drive
    loop = ClosedLoop.from_plant(G, C, references="r1")
    kw = {"u_max": UMAX, "k_star": 100, "y_bounds": (-1.0, T + 20.0)}
    raw = seek(loop, T, EPS, smoothing=0.0, **kw)  # type: ignore[arg-type]
    smooth = seek(loop, T, EPS, **kw)  # type: ignore[arg-type]
    assert raw.feasible
    assert smooth.feasible
    assert raw.r_hf is not None
    assert smooth.r_hf is not None
    assert smooth.r_hf < 0.1 * raw.r_hf
    # the term only enters the QP: the energy changes little, k* not at all
    assert smooth.energy <= raw.energy * 1.1
    kmin = [seek(loop, T, 1.0, u_max=UMAX, smoothing=s).k_star for s in (0.0, 0.1, 10.0)]
    assert kmin[0] == kmin[1] == kmin[2]


def test_closed_loop_model_file_with_two_references(
    drive: tuple[DiscreteModel, DiscreteModel],
) -> None:
    G, C = drive
    full = ClosedLoop.from_plant(G, C)
    m = full.model
    rows = [0, 1]  # y_G, u_G: what an identified closed-loop model file holds
    T2 = DiscreteModel(m.A, m.B, m.C[rows], m.D[rows], m.dt, ("r1", "r2"), ("y", "u"))
    loop = ClosedLoop.from_model(T2, r2_inputs=[1])
    assert loop.r1 == (0,)
    assert_allclose(loop.residual(T), [T, 0.0])
    a = seek(full, T, EPS, u_max=UMAX, objective="feasible")
    b = seek(loop, T, EPS, u_max=UMAX, objective="feasible")
    assert a.k_star == b.k_star
    # only the set point: every input but r2
    only = ClosedLoop.from_model(T2, r2_inputs=[1], references="r1")
    assert only.n_r == 1
    with pytest.raises(ParameterError, match="r2_inputs must be input indices"):
        ClosedLoop.from_model(T2, r2_inputs=[5])


def test_seek_table_and_robust_seek_with_both_references(
    drive: tuple[DiscreteModel, DiscreteModel],
) -> None:
    G, C = drive
    loop = ClosedLoop.from_plant(G, C)
    kw = {"u_max": UMAX, "control_horizon": 40, "horizon": 200}
    tab = seek_table(loop, [2.0, 10.0], EPS, energy=True, **kw)  # type: ignore[arg-type]
    for t, k in zip(tab.lengths, tab.k_star):
        ref = seek(loop, float(t), EPS, objective="feasible", **kw)  # type: ignore[arg-type]
        assert ref.k_star == k
    assert all(r.shape == (40, 2) for r in tab.r)
    other = ClosedLoop.from_plant(_plant(1.3), C)
    rob = robust_seek([loop, other], T, EPS, **kw)  # type: ignore[arg-type]
    assert rob.feasible
    assert rob.r.shape[1] == 2
    assert max(s for s in rob.model_settle if s is not None) <= (rob.k_star or 0)


def test_feasible_means_the_whole_specification(
    drive: tuple[DiscreteModel, DiscreteModel],
) -> None:
    G, C = drive
    loop = ClosedLoop.from_plant(G, C)
    # rows end at N = k* + 2, the loop rings on after it: the tail leaves the band
    res = seek(loop, T, EPS, u_max=UMAX, k_star=20, control_horizon=10, horizon=22)
    assert res.status == "tail_violation"
    assert not res.feasible
    assert res.k_star_minimal is None
    assert "after it" in (res.diagnosis or "")
    assert res.to_dict()["feasible"] is False
    # the settle fields: an int past k* or None (never; was verify_samples), null in JSON
    assert res.settle_samples is None or res.settle_samples > 20
    assert res.settle_samples != res.verify_samples
    assert res.to_dict()["settle_samples"] == res.settle_samples


def test_steady_state_outside_the_limits_fails_fast_with_the_reason() -> None:
    # an identified loop without exact integral action: r -> u DC gain 0.0057 A/um
    m = DiscreteModel([[0.9]], [[0.1]], [[1.0], [0.0057]], [[0.0], [0.0]], DT)
    res = seek(ClosedLoop.from_model(m), 1000.0, 0.5, u_max=1.0)
    assert not res.feasible
    assert res.status == "infeasible"
    assert res.blocking == "u"
    assert "r -> u_G DC gain 0.0057" in (res.diagnosis or "")
    assert res.trace == ()  # decided before any LP


def test_horizon_over_the_memory_budget_is_one_line(
    drive: tuple[DiscreteModel, DiscreteModel],
) -> None:
    G, C = drive
    loop = ClosedLoop.from_plant(G, C)
    with pytest.raises(BudgetError, match=r"horizon: .*N=10000000, M=60, 3 outputs"):
        seek(loop, T, EPS, u_max=UMAX, horizon=10**7, control_horizon=60)
    with budget(memory=10**6), pytest.raises(BudgetError, match=r"horizon"):
        seek(loop, T, EPS, u_max=UMAX, horizon=400, control_horizon=100)
