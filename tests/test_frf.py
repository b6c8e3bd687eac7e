"""Tests of servoshape.frf: reading FRF tables and fitting modal plants to them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape import FRF, ConfigError, FRFFit, ParameterError, fit_frf, read_frf
from servoshape.lti import Mode, modal_sum
from servoshape.plants.files import load_plant_file

DT = 5e-5
GAIN = 3.7e9


def _drive(
    n_modes: int, seed: int, *, n_points: int = 800, noise: float = 0.01
) -> tuple[FRF, dict[str, np.ndarray | float]]:
    """A random drive: rigid body + resonances of mixed sign, 0.5-2 sample delay, noisy FRF."""
    rng = np.random.default_rng(seed)
    f = np.geomspace(20.0, 9800.0, n_points)
    while True:
        fr = np.sort(rng.uniform(600.0, 0.9 * f[-1], n_modes))
        if n_modes < 2 or np.min(np.diff(np.log(fr))) > 0.08:
            break
    zeta = rng.uniform(0.008, 0.04, n_modes)
    res = rng.uniform(0.3, 1.0, n_modes) * np.resize([1.0, -1.0], n_modes)
    delay = rng.uniform(0.5, 2.0) * DT
    modes = [Mode(0.0, 0.0, 1.0)] + [Mode(*m) for m in zip(fr, zeta, res, strict=True)]
    h = modal_sum(GAIN, modes, delay=delay).freqresp(f)[:, 0, 0]
    n = (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)) / np.sqrt(2)
    return FRF(f, h * (1 + noise * n), f"seed {seed}"), {
        "freq": fr,
        "zeta": zeta,
        "residue": res,
        "delay": delay,
    }


def _resonances(fit: FRFFit) -> tuple[np.ndarray, np.ndarray]:
    v = fit.nominal
    fr = np.array([m.freq for m in v.modes if m.freq > 0])
    return fr, np.array([m.zeta for m in v.modes if m.freq > 0])


@pytest.mark.parametrize(("n_modes", "seed"), [(3, 11), (4, 12), (5, 13)])
def test_fit_meets_the_targets_on_noisy_drives(n_modes: int, seed: int) -> None:
    frf, truth = _drive(n_modes, seed)
    fit = fit_frf(frf, dt=DT, order=n_modes)
    fr, ze = _resonances(fit)
    v = fit.nominal
    assert v.rigid_body
    assert_allclose(fr, truth["freq"], rtol=0.01)
    assert_allclose(ze, truth["zeta"], rtol=0.15)
    assert v.err_db_rms <= 0.5
    assert abs(v.delay - float(truth["delay"])) <= 0.1 * DT
    # residues (relative to the rigid-body gain) carry their signs
    assert_allclose([m.residue for m in v.modes[1:]], truth["residue"], rtol=0.1)
    assert v.gain == pytest.approx(GAIN, rel=0.02)


@pytest.mark.parametrize(("n_modes", "seed"), [(2, 21), (4, 22), (6, 23)])
def test_order_auto_picks_the_true_number_of_modes(n_modes: int, seed: int) -> None:
    frf, truth = _drive(n_modes, seed)
    fit = fit_frf(frf, dt=DT)
    v = fit.nominal
    assert v.n_modes == n_modes
    assert_allclose(_resonances(fit)[0], truth["freq"], rtol=0.01)
    # the order trace holds the alternatives that lost
    assert any(n > n_modes for n, _, _ in v.orders)


def test_noise_free_fit_is_exact_and_noise_estimate_tracks_noise() -> None:
    frf, truth = _drive(3, 31, noise=0.0)
    v = fit_frf(frf, dt=DT, order=3).nominal
    assert v.err_db_max < 1e-3
    assert_allclose(_resonances(fit_frf(frf, dt=DT, order=3))[0], truth["freq"], rtol=1e-6)
    noisy, _ = _drive(3, 31, noise=0.02)
    assert fit_frf(noisy, dt=DT, order=3).nominal.noise == pytest.approx(0.02, rel=0.3)


def test_fixed_delay_and_no_rigid_body() -> None:
    f = np.geomspace(100.0, 8000.0, 500)
    G = modal_sum(1e6, [Mode(1200.0, 0.05, 1.0), Mode(3500.0, 0.02, -0.7)], delay=3e-5)
    frf = FRF(f, G.freqresp(f)[:, 0, 0])
    v = fit_frf(frf, dt=DT, delay=3e-5, order="auto").nominal
    assert not v.rigid_body
    assert v.delay == 3e-5
    assert v.n_modes == 2
    assert_allclose([m.freq for m in v.modes], [1200.0, 3500.0], rtol=1e-6)
    assert_allclose(v.response(f), frf.response, rtol=1e-6)


def test_plant_file_round_trip_with_variants_and_units(tmp_path: Path) -> None:
    a, _ = _drive(3, 41, n_points=500)
    b, _ = _drive(3, 42, n_points=500)
    fit = fit_frf([a, b], dt=DT, order=3)
    path = fit.write_plant_file(tmp_path / "drive.toml", units={"input": "A", "output": "um"})
    p = load_plant_file(path)
    assert p.n_variants == 2
    assert p.dt == DT
    assert p.units == {"input": "A", "output": "um"}
    assert p.variant_labels == ("seed 41", "seed 42")  # the drives keep their labels
    for i, frf in enumerate((a, b)):
        got = p.variant(i).freqresp(frf.freq)[:, 0, 0]
        assert_allclose(got, fit.variants[i].response(frf.freq), rtol=1e-9)
        assert p.variant(i).delay == pytest.approx(fit.variants[i].delay, rel=1e-12)
    d = fit.to_dict()
    assert len(d["variants"]) == 2
    assert {"mag_db_max", "mag_db_rms", "phase_deg_max", "phase_deg_rms"} <= set(
        d["variants"][0]["fit_error"]
    )


def _csv(tmp_path: Path, text: str | bytes, name: str = "frf.csv") -> Path:
    p = tmp_path / name
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text, encoding="utf-8")
    return p


def test_read_all_three_column_sets_and_variants(tmp_path: Path) -> None:
    f = np.array([10.0, 20.0, 40.0])
    h = np.array([-1.0 + 0.1j, -0.25 + 0.01j, 0.05 - 0.06j])
    db = 20 * np.log10(np.abs(h))
    ph = np.degrees(np.angle(h))
    rows_db = "".join(f"{a},{float(b)!r},{float(c)!r}\n" for a, b, c in zip(f, db, ph, strict=True))
    rows_mag = "".join(
        f"{a},{float(abs(x))!r},{float(c)!r}\n" for a, x, c in zip(f, h, ph, strict=True)
    )
    rows_ri = "".join(
        f"{a};{float(x.real)!r};{float(x.imag)!r}\n" for a, x in zip(f, h, strict=True)
    )
    for head, rows in (
        ("Freq_Hz,Mag_dB,Phase_deg\n", rows_db),
        ("freq_hz,mag,phase_deg\n", rows_mag),
        ("freq_hz;re;im\n", rows_ri),
    ):
        (frf,) = read_frf(_csv(tmp_path, "# a comment\n\n" + head + "# mid comment\n" + rows))
        assert_allclose(frf.freq, f)
        assert_allclose(frf.response, h, rtol=1e-12)
    text = "freq_hz,re,im,variant\n10,1,0,b\n10,2,0,a\n20,1,1,b\n20,3,0,a\n"
    b, a = read_frf(_csv(tmp_path, text))
    assert (b.label, a.label) == ("b", "a")
    assert_allclose(a.response, [2, 3])


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", r"frf\.csv: empty file"),
        ("# only comments\n", r"frf\.csv: empty file"),
        ("freq_hz,mag_db,phase_deg\n", r"frf\.csv: line 1: a header but no data"),
        ("freq_hz,mag_db\n1,2\n", r"line 1: missing response columns"),
        ("mag_db,phase_deg\n1,2\n", r"line 1: no frequency column"),
        ("freq_hz,mag_db,phase_deg,re,im\n1,2,3,4,5\n", r"line 1: ambiguous response"),
        ("freq_hz,mag_db,mag,phase_deg\n1,2,3,4\n", r"line 1: ambiguous response"),
        ("freq_hz,time_s,re,im\n1,2,3,4\n", r"line 1: unknown column 'time_s'"),
        ("freq_hz,re,re,im\n1,2,3,4\n", r"line 1: column 're' appears twice"),
        ("freq_hz,re,im\n1,2,3\n2,nan,1\n", r"line 3, column re: must be finite"),
        ("freq_hz,re,im\n1,2,3\n2,1,inf\n", r"line 3, column im: must be finite"),
        ("freq_hz,re,im\n1,2,3\n2,x,1\n", r"line 3, column re: not a number"),
        ("freq_hz,re,im\n1,2,3\n2,1\n", r"line 3: 2 fields but the header has 3"),
        ("freq_hz,re,im\n2,2,3\n1,1,1\n", r"line 3, column freq_hz: .* not increasing"),
        ("#c\nfreq_hz,re,im\n1,2,3\n1,1,1\n", r"line 4, column freq_hz: .* duplicated"),
        ("freq_hz,re,im\n0,2,3\n", r"line 2, column freq_hz: must be > 0"),
        ("freq_hz,mag,phase_deg\n1,-2,3\n", r"line 2, column mag: .* must be > 0"),
        ("freq_hz,re,im\n1,0,0\n", r"line 2, columns re,im: the response is 0"),
        (b"freq_hz,re,im\n1,2,3\n2,\xff,1\n", r"line 3: not valid UTF-8"),
    ],
)
def test_bad_csv_one_line_error_naming_file_and_line(
    tmp_path: Path, text: str | bytes, match: str
) -> None:
    with pytest.raises(ConfigError, match=match) as exc:
        read_frf(_csv(tmp_path, text))
    assert "\n" not in str(exc.value)
    assert "frf.csv" in str(exc.value)


def test_missing_file() -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        read_frf("no/such/frf.csv")


def test_too_few_points_for_the_order() -> None:
    frf, _ = _drive(3, 51, n_points=20)
    with pytest.raises(ConfigError, match=r"seed 51.*20 points are too few for order 4"):
        fit_frf(frf, dt=DT, order=4)


def test_mode_above_nyquist_is_named() -> None:
    f = np.geomspace(100.0, 20000.0, 600)
    G = modal_sum(1e9, [Mode(0.0, 0.0, 1.0), Mode(2000.0, 0.02, 0.5), Mode(9000.0, 0.02, -0.5)])
    frf = FRF(f, G.freqresp(f)[:, 0, 0], source="wide.csv")
    match = r"wide\.csv: fitted mode modes\[2\] at 9000 Hz .* Nyquist frequency 5000 Hz"
    with pytest.raises(ConfigError, match=match):
        fit_frf(frf, dt=1e-4, order=2, delay=0.0)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"dt": 0.0}, "dt must be finite and > 0"),
        ({"dt": DT, "order": -1}, "order: must be an integer >= 0"),
        ({"dt": DT, "order": 99}, "order: must be <= 16"),
        ({"dt": DT, "delay": -1.0}, "delay: must be a number of seconds >= 0"),
        ({"dt": DT, "rigid_body": "maybe"}, "rigid_body: must be True, False or 'auto'"),
        ({"dt": DT, "max_order": 0}, "max_order: must be an integer in 1..16"),
    ],
)
def test_bad_parameters(kw: dict[str, object], match: str) -> None:
    frf, _ = _drive(1, 61, n_points=100)
    with pytest.raises(ParameterError, match=match):
        fit_frf(frf, **kw)  # type: ignore[arg-type]


def test_frf_record_checks_its_arrays() -> None:
    with pytest.raises(ParameterError, match="strictly increasing"):
        FRF(np.array([2.0, 1.0]), np.array([1.0, 1.0]))
    with pytest.raises(ParameterError, match="finite"):
        FRF(np.array([1.0, 2.0]), np.array([1.0, np.nan]))


def test_residue_s_auto_keeps_constant_numerators_unless_the_data_need_them() -> None:
    plain, _ = _drive(3, 71, n_points=600)
    assert not fit_frf(plain, dt=DT, order=3).nominal.residue_s_free
    f = np.geomspace(30.0, 9000.0, 600)
    w = 2 * np.pi * 3000.0
    modes = [Mode(0.0, 0.0, 1.0), Mode(3000.0, 0.02, -0.5, 0.4 / w), Mode(6500.0, 0.02, 0.6)]
    G = modal_sum(GAIN, modes, delay=1.0 * DT)
    rng = np.random.default_rng(72)
    noise = (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)) / np.sqrt(2)
    v = fit_frf(FRF(f, G.freqresp(f)[:, 0, 0] * (1 + 0.01 * noise)), dt=DT, order=2).nominal
    assert v.residue_s_free
    assert v.modes[1].residue_s * w == pytest.approx(0.4, rel=0.1)
    assert abs(v.delay - DT) <= 0.1 * DT
    with pytest.raises(ParameterError, match="residue_s: must be True, False or 'auto'"):
        fit_frf(plain, dt=DT, residue_s="x")  # type: ignore[arg-type]
