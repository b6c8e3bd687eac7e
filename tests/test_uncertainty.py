"""Uncertainty is part of the plant: fit sigmas, the line's spread, ``[uncertainty]``, draws."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.errors import ConfigError, ParameterError
from servoshape.frf import FRF, fit_frf
from servoshape.lti import Mode, modal_sum
from servoshape.plants.files import EXAMPLE_PLANT, load_plant_file
from servoshape.plants.uncertainty import ModeScatter, Scatter, UncertaintySet

DT = 5e-5
TRUTH = [Mode(0.0, 0.0, 1.0), Mode(2200.0, 0.02, -0.6), Mode(5200.0, 0.015, 0.8)]
FREQ = np.geomspace(30.0, 9000.0, 300)


def _noisy(rng: np.random.Generator, level: float = 0.01, modes: list[Mode] = TRUTH) -> FRF:
    h = modal_sum(2e9, modes, delay=1.2 * DT).freqresp(FREQ)[:, 0, 0]
    n = (rng.standard_normal(FREQ.size) + 1j * rng.standard_normal(FREQ.size)) / math.sqrt(2)
    return FRF(FREQ, h * (1 + level * n))


def _params(v: Any, sig: bool = False) -> list[float]:
    src = v.uncertainty if sig else v
    out = [x for m in src.modes[1:] for x in (m.freq, m.zeta, m.residue)]
    return [*out, src.gain, src.delay]


# ---------------------------------------------------------------- the fit's sigmas


@pytest.mark.parametrize(("level", "seed"), [(0.01, 7), (0.03, 11)])
def test_jacobian_sigma_matches_monte_carlo_spread(level: float, seed: int) -> None:
    # 60 noise realisations of one modal FRF: the empirical std of every fitted parameter
    # (mode Hz, zeta, residue, gain, delay) against the median Jacobian sigma
    rng = np.random.default_rng(seed)
    fits = [fit_frf(_noisy(rng, level), dt=DT, order=2, residue_s=False).nominal for _ in range(60)]
    vals = np.array([_params(v) for v in fits])
    sig = np.array([_params(v, sig=True) for v in fits])
    ratio = vals.std(axis=0, ddof=1) / np.median(sig, axis=0)
    assert np.all((ratio > 0.6) & (ratio < 1.6)), ratio
    assert all(v.uncertainty is not None and v.uncertainty.reliable for v in fits)
    # one fit's sigma is a stable estimate: every realisation's within 30 % of the median
    assert_allclose(sig, np.broadcast_to(np.median(sig, axis=0), sig.shape), rtol=0.3)


def test_sigma_scales_with_noise_and_fixed_delay_has_none() -> None:
    rng = np.random.default_rng(3)
    a = fit_frf(_noisy(rng, 0.01), dt=DT, order=2, residue_s=False).nominal
    b = fit_frf(_noisy(rng, 0.04), dt=DT, order=2, residue_s=False).nominal
    assert a.uncertainty is not None
    assert b.uncertainty is not None
    assert_allclose(np.array(_params(b, sig=True)) / np.array(_params(a, sig=True)), 4.0, rtol=0.35)
    fixed = fit_frf(_noisy(rng), dt=DT, order=2, delay=1.2 * DT).nominal
    assert fixed.uncertainty is not None
    assert fixed.uncertainty.delay == 0.0
    assert fixed.uncertainty.covariance.shape == (len(fixed.uncertainty.names),) * 2


def test_ill_conditioned_jacobian_is_reported_unreliable() -> None:
    # two coinciding resonances: their parameters trade one for one (J has equal columns)
    from servoshape.frf import _Modal, _uncertainty

    w = 2 * np.pi * 3000.0
    model = _Modal(
        np.array([w, w * (1 + 1e-10)]),
        np.array([0.02, 0.02]),
        np.zeros(2),
        np.array([-1e9, -1e9]),
        2e9,
        0.0,
        0.0,
        True,
    )
    s = 2j * np.pi * FREQ
    h = model.response(s)
    u = _uncertainty(s, h, 1 / np.abs(h), model, fit_delay=False, free_b=False, noise=0.0)
    assert not u.reliable
    assert u.cond > 1e8
    assert "ill conditioned" in u.note
    # the plant file then gets no [uncertainty] section, and says why
    rng = np.random.default_rng(0)
    fit = fit_frf(_noisy(rng), dt=DT, order=2, residue_s=False)
    bad = dataclasses.replace(fit, variants=(dataclasses.replace(fit.nominal, uncertainty=u),))
    uset, how = bad.uncertainty_set()
    assert uset is None
    assert "ill conditioned" in how
    assert "\n[uncertainty]\n" not in bad.to_toml()
    assert "# uncertainty: no [uncertainty] section" in bad.to_toml()


def test_vf_only_fit_says_its_sigmas_are_not_at_an_optimum() -> None:
    rng = np.random.default_rng(4)
    fit = fit_frf(_noisy(rng), dt=DT, order=2, refine=False, accept_poor_fit=True)
    u = fit.nominal.uncertainty
    assert u is not None
    assert not u.reliable
    assert "not a least-squares optimum" in u.note


def test_line_spread_is_mean_and_std_over_the_drives() -> None:
    rng = np.random.default_rng(5)
    drives = [
        FRF(x.freq, x.response, label)
        for x, label in (
            (_noisy(rng, 0.005, [m.scaled(freq=s) for m in TRUTH]), f"d{s}")
            for s in (1.0, 0.97, 1.02)
        )
    ]
    fit = fit_frf(drives, dt=DT, order=2, residue_s=False)
    sp = fit.spread
    assert sp is not None
    assert sp.n_drives == 3
    f1 = np.array([v.modes[1].freq for v in fit.variants])
    assert_allclose(sp.mean[1].freq, f1.mean(), rtol=1e-12)
    assert_allclose(sp.std[1].freq, f1.std(ddof=1), rtol=1e-12)
    assert_allclose(sp.std[1].freq, np.std([2200.0, 2134.0, 2244.0], ddof=1), rtol=0.01)
    g = np.array([v.gain for v in fit.variants])
    assert_allclose(sp.gain_std, g.std(ddof=1), rtol=1e-12)
    # the written set combines the nominal's Jacobian sigma and the line's std
    uset, how = fit.uncertainty_set()
    assert uset is not None
    assert "spread of 3 drives" in how
    u = fit.nominal.uncertainty
    assert u is not None
    sc = uset.modes[1].freq
    assert sc is not None
    assert_allclose(sc.width, math.hypot(u.modes[1].freq, sp.std[1].freq), rtol=1e-12)
    assert uset.modes[0].freq is None  # the rigid body does not move
    assert fit.to_dict()["spread"]["n_drives"] == 3
    assert fit_frf(drives[:1], dt=DT, order=2).spread is None


# ---------------------------------------------------------------- the [uncertainty] section

_SECTION = """
[uncertainty]
relative = true
gain = {distribution = "normal", sigma = 0.02}
delay = {distribution = "uniform", half_width = 2e-6, relative = false}
[[uncertainty.modes]]
residue = 0.01
[[uncertainty.modes]]
freq = {distribution = "normal", sigma = 0.01}
zeta = {distribution = "uniform", half_width = 0.3}
residue = {distribution = "normal", sigma = 5.0, relative = false}
[[uncertainty.modes]]
[[uncertainty.modes]]
freq = {distribution = "uniform", half_width = 0.05}
"""


def _with_section(tmp_path: Path, section: str = _SECTION, name: str = "line.toml") -> Path:
    p = tmp_path / name
    p.write_text(EXAMPLE_PLANT.read_text() + section)
    return p


def test_draws_match_the_declared_scatter_and_are_valid(tmp_path: Path) -> None:
    plant = load_plant_file(_with_section(tmp_path))
    assert plant.uncertainty is not None
    nom = plant.nominal
    n = 2000
    drives = plant.draw(n, seed=42)
    assert len(drives) == n
    gains = np.array([d.nominal.gain for d in drives])
    delays = np.array([d.nominal.delay for d in drives])
    tab = np.array([[[m.freq, m.zeta, m.residue] for m in d.nominal.modes] for d in drives])

    def check(x: np.ndarray, centre: float, std: float, kurt: float) -> None:
        # mean within 5 standard errors; std within 5 standard errors of a std estimate
        assert abs(x.mean() - centre) < 5 * std / math.sqrt(n)
        assert abs(x.std(ddof=1) / std - 1) < 5 * math.sqrt((kurt - 1) / (4 * n))

    norm_k, unif_k = 3.0, 1.8
    check(gains, nom.gain, 0.02 * nom.gain, norm_k)
    check(delays, nom.delay, 2e-6 / math.sqrt(3), unif_k)
    check(tab[:, 0, 2], 1.0, 0.01, norm_k)
    check(tab[:, 1, 0], 4100.0, 41.0, norm_k)
    check(tab[:, 1, 1], 0.02, 0.3 * 0.02 / math.sqrt(3), unif_k)
    check(tab[:, 1, 2], -1.0, 5.0, norm_k)
    check(tab[:, 3, 0], 12300.0, 0.05 * 12300 / math.sqrt(3), unif_k)
    assert np.all(tab[:, 2] == [8200.0, 0.02, 1.0])  # a mode without entries stays put
    assert np.all(tab[:, 0, :2] == 0.0)  # the rigid body stays a rigid body
    # uniform: every draw inside the half-width
    assert np.all(np.abs(delays - nom.delay) <= 2e-6)
    # valid plants: damping > 0, resonances below the Nyquist frequency of input_dt
    assert np.all(tab[:, 1:, 1] > 0)
    assert np.all(tab[:, 1:, 0] < 0.5 / plant.input_dt)
    assert drives[7].variant_labels == ("draw 7",)
    assert drives[7].extras["draw"]["index"] == 7
    assert drives[7].controller is plant.controller
    assert drives[7].uncertainty is None


def test_draws_are_reproducible_with_the_seed(tmp_path: Path) -> None:
    plant = load_plant_file(_with_section(tmp_path))

    def table(seed: int) -> np.ndarray:
        return np.array([d.nominal.C for d in plant.draw(50, seed=seed)])

    assert_allclose(table(3), table(3), rtol=0, atol=0)
    assert not np.allclose(table(3), table(4))
    a = [d.nominal.gain for d in plant.draw(20, seed=9)]
    assert a == [d.nominal.gain for d in plant.draw(20, seed=9)]


def test_wide_damping_scatter_is_truncated_to_valid_plants() -> None:
    base = load_plant_file(EXAMPLE_PLANT)
    wide = Scatter("normal", 0.015)  # zeta 0.02 +- 0.015: about 9 % of draws would be < 0
    uset = UncertaintySet(
        modes=(ModeScatter(), ModeScatter(zeta=wide), ModeScatter(), ModeScatter())
    )
    drives = dataclasses.replace(base, uncertainty=uset).draw(500, seed=1)
    z = np.array([d.nominal.modes[1].zeta for d in drives])
    assert np.all(z > 0)
    assert z.min() < 0.003  # the truncation is at 0, not further in


def test_a_plant_without_a_set_refuses_to_draw() -> None:
    with pytest.raises(ParameterError, match=r"declares no uncertainty set.*\[uncertainty\]"):
        load_plant_file(EXAMPLE_PLANT).draw(10)


@pytest.mark.parametrize("n", [0, -3, 2.5, True])
def test_draw_count_is_checked(tmp_path: Path, n: Any) -> None:
    plant = load_plant_file(_with_section(tmp_path))
    with pytest.raises(ParameterError, match=r"n: must be an integer >= 1"):
        plant.draw(n)


@pytest.mark.parametrize(
    ("section", "match"),
    [
        (
            '[uncertainty]\ngain = {distribution = "normal", half_width = 0.1}\n',
            r"uncertainty\.gain\.half_width: distribution 'normal' takes sigma",
        ),
        (
            '[uncertainty]\ndelay = {distribution = "uniform"}\n',
            r"uncertainty\.delay: distribution 'uniform' needs half_width",
        ),
        (
            '[uncertainty]\ngain = {distribution = "gauss", sigma = 1.0}\n',
            r"uncertainty\.gain\.distribution: must be one of .*'gauss'",
        ),
        (
            "[uncertainty]\ngain = {sigmaa = 1.0}\n",
            r"uncertainty\.gain\.sigmaa: unknown key \(allowed keys: distribution, half_width",
        ),
        ("[uncertainty]\ngain = -0.1\n", r"uncertainty\.gain\.sigma: must be >= 0, got -0\.1"),
        (
            "[uncertainty]\n[[uncertainty.modes]]\nfreq = 0.1\n",
            r"uncertainty\.modes: 1 entries for the 4 modes",
        ),
        (
            "[uncertainty]\n[[uncertainty.modes]]\nfreq = 3.0\n" + "[[uncertainty.modes]]\n" * 3,
            r"uncertainty\.modes\[0\]\.freq: modes\[0\] is the rigid body",
        ),
        (
            "[uncertainty]\n[[uncertainty.modes]]\nfrq = 3.0\n",
            r"uncertainty\.modes\[0\]\.frq: unknown key \(allowed keys: freq, residue",
        ),
        (
            "[uncertainty]\nrelative = true\n"
            + "[[uncertainty.modes]]\n" * 3
            + '[[uncertainty.modes]]\nfreq = {distribution = "uniform", half_width = 3.0}\n',
            r"draws fall outside a valid plant .*too wide",
        ),
    ],
)
def test_bad_uncertainty_sections_name_the_key(tmp_path: Path, section: str, match: str) -> None:
    path = _with_section(tmp_path, "\n" + section)
    with pytest.raises(ConfigError, match=match) as info:
        load_plant_file(path)
    assert str(path) in str(info.value)


def test_relative_delay_needs_a_nominal_delay(tmp_path: Path) -> None:
    text = EXAMPLE_PLANT.read_text().replace("delay = 1e-5", "delay = 0.0")
    p = tmp_path / "nodelay.toml"
    p.write_text(text + "\n[uncertainty]\ndelay = {sigma = 0.1, relative = true}\n")
    with pytest.raises(ConfigError, match=r"uncertainty\.delay: relative to a nominal delay of 0"):
        load_plant_file(p)


def test_state_space_files_take_no_uncertainty_set(tmp_path: Path) -> None:
    p = tmp_path / "ss.json"
    data = {"A": [[0.9]], "B": [[1.0]], "C": [[1.0]], "D": [[0.0]], "dt": 1e-4}
    p.write_text(json.dumps({**data, "uncertainty": {"gain": 0.1}}))
    with pytest.raises(ConfigError, match=r"uncertainty: only a modal plant file"):
        load_plant_file(p)


def test_fitted_set_round_trips_through_the_plant_file(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    drives = [FRF(x.freq, x.response, lab) for x, lab in ((_noisy(rng), "a"), (_noisy(rng), "b"))]
    fit = fit_frf(drives, dt=DT, order=2, residue_s=False)
    path = fit.write_plant_file(tmp_path / "fitted.toml")
    plant = load_plant_file(path)
    want, _ = fit.uncertainty_set()
    assert plant.uncertainty == want
    assert "[uncertainty]" in path.read_text()
    assert len(plant.draw(5, seed=0)) == 5


# ---------------------------------------------------------------- a seek on drawn drives


def _drive_line(width: float) -> Any:
    from servoshape.plants.files import EXAMPLE_DRIVE

    sc = Scatter("normal", width, relative=True)
    uset = UncertaintySet(
        gain=sc, modes=(ModeScatter(), ModeScatter(freq=sc), ModeScatter(), ModeScatter())
    )
    return dataclasses.replace(load_plant_file(EXAMPLE_DRIVE), uncertainty=uset)


def test_seek_yield_on_an_exact_set_is_the_design_itself() -> None:
    from servoshape.drive_yield import seek_yield
    from servoshape.seek import plant_seek_setup

    line = _drive_line(0.0)
    res = plant_seek_setup(line).run(10.0, 0.05)
    y = seek_yield(line, res, 10.0, 0.05, n=8, seed=3)
    assert y.by_k_star == 1.0
    assert np.all(y.settle == res.settle_samples)
    assert y.claim == f"settles by k* = {res.k_star} on 100.0 % of 8 drawn drives"


def test_seek_yield_batch_equals_each_loops_own_simulation() -> None:
    from servoshape.drive_yield import _simulate_batch
    from servoshape.seek import ClosedLoop

    line = _drive_line(0.02)
    drives = line.draw(4, seed=5)
    loops = [
        ClosedLoop.from_plant(d.loop_plant(0), line.controller, references="r1") for d in drives
    ]
    R = np.linspace(0.0, 10.0, 30)[:, None]
    y, u = _simulate_batch(loops, R, 10.0, 200)
    for j, lp in enumerate(loops):
        full = np.vstack([R, np.broadcast_to(lp.residual(10.0), (170, 1))])
        sim = lp.simulate(full)
        assert_allclose(y[j], sim["y"], rtol=1e-10, atol=1e-10)
        assert_allclose(u[j], sim["u"], rtol=1e-10, atol=1e-12)


def test_seek_yield_counts_drives_that_miss_and_needs_a_set() -> None:
    from servoshape.drive_yield import seek_yield
    from servoshape.seek import plant_seek_setup

    line = _drive_line(0.05)  # 5 % gain and butterfly scatter: a band-edge design misses
    res = plant_seek_setup(line).run(10.0, 0.05)
    y = seek_yield(line, res, 10.0, 0.05, n=40, seed=0)
    assert y.by_k_star < 1.0
    # a drive counts when it settles by k* with its input inside u_max
    assert y.by_k_star == pytest.approx(np.mean((y.settle <= res.k_star) & ~y.over))
    assert y.u_violations == int(np.sum(y.over))
    assert y.to_dict()["n_drives"] == 40
    with pytest.raises(ParameterError, match="declares no uncertainty set"):
        seek_yield(dataclasses.replace(line, uncertainty=None), res, 10.0, 0.05, n=5)


def test_line_seek_holds_on_fresh_drives_where_the_nominal_design_fails() -> None:
    """5 % gain + butterfly scatter: the nominal design misses on most drives; the scenario
    design (tightened band, failing drives added per round) settles >= 95 % of fresh ones,
    every scenario and variant settles by its k*, and its k* is the margin's cost (>=)."""
    from servoshape.drive_yield import line_seek, seek_yield
    from servoshape.metrics import settle_indices
    from servoshape.seek import plant_seek_setup

    line = _drive_line(0.05)
    nominal = plant_seek_setup(line).run(10.0, 0.05)
    before = seek_yield(line, nominal, 10.0, 0.05, n=60, seed=11)
    sc = line_seek(line, 10.0, 0.05, scenarios=8, n_verify=60, seed=11, required_yield=0.95)
    res = sc.result
    assert before.by_k_star_plus_1 < 0.95
    assert sc.verified.by_k_star_plus_1 >= 0.95, sc.history
    assert sc.verified.seed == 11 + 1000 * (sc.rounds - 1)  # never a design round's drives
    assert res.k_star >= nominal.k_star
    assert sc.design_band == pytest.approx(0.8 * 0.05)
    # every model of the design settles in the tightened band by k* (its own claim)
    settle = settle_indices(np.asarray(res.model_y), 10.0, sc.design_band, axis=-1)
    assert np.all(settle <= res.k_star)
    assert sc.history[0][0] == 8
    assert sc.claim.startswith(f"settles by k* = {res.k_star} on ")


@pytest.mark.parametrize(
    ("yields", "refuse_round", "rounds", "pools"),
    [
        ([0.5, 0.8, 0.995], None, 3, [0, 8, 16]),  # grows 8 worst per round, stops at the yield
        ([0.5, 0.6], None, 2, [0, 8]),  # max_rounds=2 stops, the last round stands
        ([0.5, 0.6, 0.7], 1, 1, [0]),  # round 1 refused: round 0's design, its pool
        ([1.0], None, 1, [0]),  # the first round meets it
    ],
)
def test_scenario_rounds_cutting_plane(
    yields: list[float], refuse_round: int | None, rounds: int, pools: list[int]
) -> None:
    """The rounds kernel of line_seek / line_table: fresh seeds per round, the worst
    drives added, a refused round keeps the last verified design and its pool."""
    from servoshape.drive_yield import _scenario_rounds

    line = _drive_line(0.02)
    seen: list[tuple[int, int]] = []

    def design(pool: list[Any], rnd: int) -> Any:
        return None if rnd == refuse_round else ("design", rnd, len(pool))

    def verify(fresh: list[Any], d: Any, fresh_seed: int) -> Any:
        seen.append((len(fresh), fresh_seed))
        return SimpleNamespace(by_k_star_plus_1=yields[d[1]], fresh=fresh)

    def worst(v: Any) -> np.ndarray:
        return np.arange(len(v.fresh))[::-1]  # the last drives are the "worst"

    best, verified, pool, history = _scenario_rounds(
        line, [], design, verify, worst, n_verify=10, seed=7, max_rounds=len(yields),
        required_yield=0.99,
    )  # fmt: skip
    assert len(history) == rounds
    assert [k for k, _ in history] == pools[:rounds]
    assert best == ("design", rounds - 1, pools[rounds - 1])
    assert verified.by_k_star_plus_1 == yields[rounds - 1]
    assert len(pool) == pools[rounds - 1]
    assert [s for _, s in seen] == [7 + 1000 * r for r in range(len(seen))]


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"tighten": 1.0}, r"tighten must be a fraction in \[0, 1\); got 1.0"),
        ({"scenarios": -1}, r"scenarios must be an integer in 0..10000; got -1"),
        ({"n_verify": 0}, r"n_verify must be an integer in 1..100000; got 0"),
        ({"required_yield": 0.0}, r"required_yield must be a fraction in \(0, 1\]; got 0.0"),
    ],
)
def test_line_seek_names_a_bad_parameter(kw: dict[str, float], match: str) -> None:
    from servoshape.drive_yield import line_seek

    with pytest.raises(ParameterError, match=match):
        line_seek(_drive_line(0.05), 10.0, 0.05, **kw)  # type: ignore[arg-type]
