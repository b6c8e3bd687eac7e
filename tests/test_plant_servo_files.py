"""Plant files as whole servos: ``[controller]``, ``[seek]`` and units (``plants.files``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import control
import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.cli import main
from servoshape.errors import ConfigError, ParameterError
from servoshape.plants import resolve_plant
from servoshape.seek import plant_seek_setup

DT = 5e-5
# lead + PI for a 2e8 um/(A s^2) double integrator, crossover ~700 Hz (designed by hand)
NUM = [0.2887, 550.3, 1.862e5]
DEN = [1.0, 1.319e4, 0.0]


def _drive(**extra: Any) -> dict[str, Any]:
    data: dict[str, Any] = {
        "name": "test-vcm",
        "dt": DT,
        "delay": 1.5 * DT,
        "gain": 2.0e8,
        "units": {"input": "A", "output": "um"},
        "modes": [
            {"freq": 0.0, "zeta": 0.0, "residue": 1.0},
            {"freq": 3200.0, "zeta": 0.03, "residue": -0.4},
            {"freq": 5400.0, "zeta": 0.02, "residue": 0.25},
            {"freq": 7800.0, "zeta": 0.015, "residue": -0.1},
        ],
        "variants": [{"label": "modes -5 %", "freq_scale": 0.95}],
        "controller": {"continuous": {"num": NUM, "den": DEN}, "method": "tustin"},
        "seek": {"u_max": 1.0, "settle_band": 0.005, "references": "both"},
    }
    data.update(extra)
    return data


def _write(tmp_path: Path, data: dict[str, Any], name: str = "drive.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


def _freq(model: Any, f: np.ndarray) -> np.ndarray:
    z = np.exp(2j * np.pi * f * model.dt)
    return np.array(
        [
            (model.C @ np.linalg.solve(zi * np.eye(model.n_states) - model.A, model.B) + model.D)[
                0, 0
            ]
            for zi in z
        ]
    )


def test_continuous_controller_matches_python_control(tmp_path: Path) -> None:
    p = resolve_plant(_write(tmp_path, _drive()))
    ref = control.sample_system(control.tf(NUM, DEN), DT, method="bilinear")
    f = np.array([10.0, 300.0, 700.0, 3000.0, 9000.0])
    want = np.array([complex(ref(np.exp(2j * np.pi * fi * DT))) for fi in f])
    assert p.controller is not None
    assert_allclose(_freq(p.controller, f), want, rtol=1e-9)


def _rolled_off_lead_pi(wc: float, w_lp: float, gain: float) -> tuple[list[float], list[float]]:
    """Lead x PI x 2nd-order roll-off as descending polynomials (entries over ~15 decades)."""
    c = (
        control.tf([1 / (wc / 3), 1], [1 / (3 * wc), 1])
        * control.tf([1, wc / 5], [1, 0])
        * control.tf([w_lp**2], [1, 1.4 * w_lp, w_lp**2])
        * (wc**2 / gain)
    )
    return [float(v) for v in c.num[0][0]], [float(v) for v in c.den[0][0]]


@pytest.mark.parametrize(("fc", "prewarp"), [(300.0, None), (250.0, 250.0), (400.0, 2000.0)])
def test_ill_scaled_continuous_controller_loads_without_warning_and_is_exact_tustin(
    tmp_path: Path, fc: float, prewarp: float | None
) -> None:
    # scipy's companion-form bilinear solve warned (rcond ~1e-17) on this kind of controller;
    # pytest runs with warnings as errors, so loading must be silent, and the result exact
    num, den = _rolled_off_lead_pi(2 * np.pi * fc, 2 * np.pi * 6000.0, 2.0e8)
    ctrl: dict[str, Any] = {"continuous": {"num": num, "den": den}, "method": "tustin"}
    if prewarp is not None:
        ctrl["prewarp"] = prewarp
    p = resolve_plant(_write(tmp_path, _drive(controller=ctrl, delay=0.5 * DT)))
    assert p.controller is not None
    f = np.array([3.0, 80.0, 700.0, 2500.0, 6000.0, 9500.0])
    T = DT if prewarp is None else np.tan(np.pi * prewarp * DT) / (np.pi * prewarp)
    s = 1j * (2 / T) * np.tan(np.pi * f * DT)  # the Tustin map of z = exp(j 2 pi f DT)
    want = np.polyval(num, s) / np.polyval(den, s)
    assert_allclose(_freq(p.controller, f), want, rtol=1e-8)


def test_example_plant_files_load_without_warning() -> None:
    import warnings

    from servoshape.plants.files import EXAMPLE_DRIVE, EXAMPLE_PLANT, load_plant_file

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for path in (EXAMPLE_PLANT, EXAMPLE_DRIVE):
            p = load_plant_file(path)
            p.loop_plant(p.n_variants - 1)


def test_num_den_form_equals_continuous_form(tmp_path: Path) -> None:
    ref = control.sample_system(control.tf(NUM, DEN), DT, method="bilinear")
    # ascending powers of z^-1 = the z-polynomial coefficients in descending order
    num = [float(v) for v in np.asarray(ref.num[0][0])]
    den = [float(v) for v in np.asarray(ref.den[0][0])]
    a = resolve_plant(_write(tmp_path, _drive(), "a.json"))
    b = resolve_plant(
        _write(tmp_path, _drive(controller={"num": num, "den": den, "dt": DT}), "b.json")
    )
    f = np.array([1.0, 500.0, 5000.0])
    assert a.controller is not None
    assert b.controller is not None
    assert_allclose(_freq(b.controller, f), _freq(a.controller, f), rtol=1e-9)


def test_pid_form_is_a_discrete_pid(tmp_path: Path) -> None:
    # the lead + PI above written as kp + ki/s + kd s / (tf s + 1)
    kp, ki, kd, tf = 0.0407, 14.12, 1.881e-5, 7.58e-5
    pid = {"kp": kp, "ki": ki, "kd": kd, "tf": tf}
    p = resolve_plant(_write(tmp_path, _drive(controller={"pid": pid})))
    z = np.exp(2j * np.pi * np.array([50.0, 2000.0]) * DT)
    want = kp + ki * DT * z / (z - 1) + kd * (z - 1) / ((tf + DT) * z - tf)
    assert p.controller is not None
    assert_allclose(_freq(p.controller, np.array([50.0, 2000.0])), want, rtol=1e-9)


def test_seek_section_is_the_plant_seek_set_up(tmp_path: Path) -> None:
    p = resolve_plant(_write(tmp_path, _drive()))
    sd = p.seek_defaults
    assert (sd.u_max, sd.settle_band, sd.references) == (1.0, 0.005, "both")
    setup = plant_seek_setup(p)
    assert setup.closed_loop
    assert setup.loops[0].n_r == 2
    assert setup.sources["settle_band"] == "plant"
    res = setup.run(10.0)
    assert res.feasible
    assert res.k_star_minimal
    # an explicit argument wins and is recorded
    s2 = plant_seek_setup(p, settle_band=0.05)
    assert s2.sources["settle_band"] == "argument"
    assert s2.settle_band == 0.05


def test_cli_seek_on_a_plant_file_agrees_with_the_api(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _write(tmp_path, _drive())
    api = plant_seek_setup(resolve_plant(path)).run(10.0)
    rc = main(["seek", "--plant", str(path), "--target", "10", "--min-time", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert out["k_star"] == api.k_star
    assert_allclose(np.asarray(out["r"]), api.r, rtol=1e-9, atol=1e-12)
    assert out["setup"]["units"]["output"] == "um"


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"controller": {"continuous": {"num": NUM, "den": DEN}, "dt": 1e-4}}, "disagrees"),
        ({"controller": {"continuous": {"num": [-x for x in NUM], "den": DEN}}}, "stabilise"),
        ({"controller": {"num": [1.0]}}, "num and den go together"),
        ({"controller": {"pid": {"kp": 1.0}, "num": [1.0], "den": [1.0]}}, "exactly one form"),
        ({"controller": {"pid": {"kp": 1.0}, "bogus": 1}}, "controller.bogus: unknown key"),
        ({"controller": {"notches": [{"freq": 2e4}]}}, "below Nyquist"),
        ({"seek": {"u_max": -1.0}}, r"seek.u_max: must be > 0"),
        ({"seek": {"references": "r3"}}, "seek.references"),
        ({"seek": {"horizon": 1.5}}, "seek.horizon"),
    ],
)
def test_servo_file_errors_name_the_key(tmp_path: Path, change: dict[str, Any], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        resolve_plant(_write(tmp_path, _drive(**change)))


def test_unstable_controller_error_names_the_variant(tmp_path: Path) -> None:
    slow = {"continuous": {"num": [5 * x for x in NUM], "den": DEN}}
    with pytest.raises(ConfigError, match=r"variant \d"):
        resolve_plant(_write(tmp_path, _drive(controller=slow)))


def test_tables_are_not_plant_files(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="plant fit"):
        resolve_plant(str(tmp_path / "frf.csv"))
    with pytest.raises(ParameterError, match="does not exist"):
        resolve_plant(str(tmp_path / "nope.toml"))


def test_profile_and_shaper_take_a_plant_file(capsys: pytest.CaptureFixture[str]) -> None:
    from servoshape.plants.files import EXAMPLE_DRIVE

    drive = resolve_plant(EXAMPLE_DRIVE)
    rc = main(["profile", "--plant", str(EXAMPLE_DRIVE), "--distance", "5", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert out["dt"] == drive.input_dt
    assert out["peak_u"] <= 1.0 + 1e-12  # the file's [seek] u_max
    rows = out["plant"]["variants"]
    assert [r["variant"] for r in rows] == list(drive.variant_labels)
    # the +10 % gain variant ends at 5.5 open loop: it never settles (null; was the record)
    assert [r["settle_samples"] is None for r in rows] == [False, False, True]
    assert all(r["settle_samples"] >= out["samples"] for r in rows[:2])
    rc = main(["shaper", "zv:3200:0.03", "--plant", str(EXAMPLE_DRIVE), "--json"])
    assert rc == 0
    assert json.loads(capsys.readouterr().out)["dt"] == drive.input_dt


def test_profile_int16_export_is_simulated_before_it_is_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from servoshape.plants.files import EXAMPLE_DRIVE

    out = tmp_path / "prof.h"
    argv = ["profile", "--plant", str(EXAMPLE_DRIVE), "--distance", "5", "--out", str(out)]
    assert main([*argv, "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert out.is_file()
    for row in data["int16"]["variants"]:
        if row["settle_float"] is None:  # the +10 % gain variant never settles (null)
            assert row["settle_int16"] is None
        else:
            assert row["settle_int16"] <= row["settle_float"] + 1
    # error feedback: the integer command sums to zero like the float one (ends at rest)
    text = out.read_text()
    body = text.split("u_q[", 1)[1].split("{", 1)[1].split("}", 1)[0]
    q = np.array([int(v) for v in body.split(",")])
    assert int(q.sum()) == 0


def test_simulate_takes_a_plant_file(capsys: pytest.CaptureFixture[str]) -> None:
    from servoshape.plants.files import EXAMPLE_DRIVE

    rc = main(["simulate", str(EXAMPLE_DRIVE), "--revolutions", "4", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert out["plant"] == "example-drive"
    assert len(out["cases"]) == 3 * 3  # variants x loop gains of the file
    assert all(case["stable"] for case in out["cases"])
