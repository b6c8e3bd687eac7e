"""Tests of the plant file format (``servoshape.plants.files``)."""

from __future__ import annotations

import copy
import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from servoshape.errors import ConfigError
from servoshape.lti import ContinuousModel, Mode, c2d, modal_sum
from servoshape.plants.files import EXAMPLE_PLANT, load_plant_file

F = np.array([5.0, 100.0, 1000.0, 4100.0, 9000.0])


def _modal_eval(f: np.ndarray, gain: float, modes: list[dict[str, float]], delay: float) -> Any:
    s = 2j * np.pi * np.asarray(f, float)
    out = np.zeros_like(s)
    for m in modes:
        w = 2 * np.pi * m["freq"]
        out += (m.get("residue_s", 0.0) * s + m["residue"]) / (s**2 + 2 * m["zeta"] * w * s + w**2)
    return gain * out * np.exp(-s * delay)


def _example() -> dict[str, Any]:
    return tomllib.loads(EXAMPLE_PLANT.read_text())


def _write(tmp_path: Path, data: dict[str, Any], name: str = "plant.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


def test_example_file_loads() -> None:
    p = load_plant_file(EXAMPLE_PLANT)
    raw = _example()
    assert p.name == "example-vcm"
    assert p.n_variants == 3
    assert p.dt == 5e-5
    assert p.input_dt == 2.5e-5
    assert p.multirate == 2
    assert p.loop_gains == (1.0, 1.1, 0.9)
    assert p.units == {"input": "A", "output": "track"}
    assert p.limits == {"u_max": 1.0, "v_max": 100.0}
    assert p.variant_labels[1] == "resonances +10 %, damping -20 %"
    assert p.nominal.delay == 1e-5
    want = _modal_eval(F, raw["gain"], raw["modes"], raw["delay"])
    assert_allclose(p.nominal.freqresp(F)[:, 0, 0], want, rtol=1e-10)


def test_example_variants() -> None:
    p = load_plant_file(EXAMPLE_PLANT)
    raw = _example()
    v1 = [dict(m, freq=m["freq"] * 1.1, zeta=m["zeta"] * 0.8) for m in raw["modes"]]
    want = _modal_eval(F, raw["gain"], v1, raw["delay"])
    assert_allclose(p.variants[1].freqresp(F)[:, 0, 0], want, rtol=1e-10)
    fs, rs = [1.0, 0.9, 0.9, 0.9], [1.0, 2.0, 1.0, 1.0]
    v2 = [
        dict(m, freq=m["freq"] * f, residue=m["residue"] * r, residue_s=m.get("residue_s", 0) * r)
        for m, f, r in zip(raw["modes"], fs, rs)
    ]
    want = _modal_eval(F, raw["gain"], v2, raw["delay"])
    assert_allclose(p.variants[2].freqresp(F)[:, 0, 0], want, rtol=1e-10)


def test_json_and_toml_agree(tmp_path: Path) -> None:
    a = load_plant_file(EXAMPLE_PLANT)
    b = load_plant_file(_write(tmp_path, _example(), "same.json"))
    for va, vb in zip(a.variants, b.variants):
        assert_allclose(va.freqresp(F), vb.freqresp(F), rtol=1e-14)
    assert b.name == a.name


def test_name_defaults_to_file_stem(tmp_path: Path) -> None:
    data = _example()
    del data["name"]
    assert load_plant_file(_write(tmp_path, data, "my-drive.json")).name == "my-drive"


def _set(path: list[Any], value: Any) -> Any:
    def apply(d: dict[str, Any]) -> None:
        node: Any = d
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value

    return apply


def _del(key: str) -> Any:
    return lambda d: d.pop(key)


# (mutation of the example, regex the ConfigError must match)
ERRORS = [
    (_set(["modes", 2, "zeta"], -0.1), r"plant\.json: modes\[2\]\.zeta: must be >= 0, got -0\.1"),
    (_set(["modes", 1, "freq"], float("nan")), r"modes\[1\]\.freq: must be finite .*nan"),
    (_set(["modes", 1, "residue"], float("inf")), r"modes\[1\]\.residue: must be finite"),
    (_set(["modes", 0, "zeta"], 0.1), r"modes\[0\]\.zeta: a mode at freq 0 .* zeta 0"),
    (_set(["modes", 1, "freq"], -5.0), r"modes\[1\]\.freq: must be >= 0"),
    (_set(["dt"], 0.0), r"plant\.json: dt: must be > 0, got 0\.0"),
    (_set(["dt"], -1e-5), r"dt: must be > 0"),
    (_set(["dt"], "5e-5"), r"dt: must be a number, got '5e-5'"),
    (_set(["gain"], True), r"gain: must be a number, got True"),
    (_set(["delay"], -1e-6), r"delay: must be >= 0"),
    (_set(["delay"], 0.01), r"delay: must be < 100\*dt = 0\.005 s, got 0\.01"),
    (_set(["input_dt"], 3e-5), r"input_dt: must be dt divided by an integer"),
    (_set(["input_dt"], 1e-4), r"input_dt: must be dt divided by an integer"),
    (_del("dt"), r"plant\.json: dt: required key is missing"),
    (_set(["modes"], []), r"modes: must have at least 1 entry"),
    (_set(["modes", 0], {"freq": 0.0, "zeta": 0.0}), r"modes\[0\]\.residue: required key"),
    (_set(["dtt"], 1.0), r"dtt: unknown key \(allowed keys: .*dt.*\)"),
    (_set(["modes", 1, "frq"], 1.0), r"modes\[1\]\.frq: unknown key \(allowed keys: freq"),
    (_set(["loop_gains"], [1.0, 0.0]), r"loop_gains\[1\]: must be > 0"),
    (_set(["limits", "u_max"], float("nan")), r"limits\.u_max: must be finite"),
    (_set(["variants", 1, "freq_scale"], [1.0, 2.0]), r"variants\[1\]\.freq_scale: must be one"),
    (_set(["variants", 0, "freq_scale"], -1.0), r"variants\[0\]\.freq_scale\[0\]: must be > 0"),
    (_set(["variants", 0, "gain_scale"], 0.0), r"variants\[0\]\.gain_scale: must be != 0"),
    (_set(["variants", 0, "delay"], 1.0), r"variants\[0\]\.delay: must be < 100\*dt"),
    (_set(["variants", 0, "zeta_scale"], float("inf")), r"variants\[0\]\.zeta_scale\[0\]: must"),
]


@pytest.mark.parametrize(("mutate", "match"), ERRORS)
def test_file_errors(tmp_path: Path, mutate: Any, match: str) -> None:
    data = copy.deepcopy(_example())
    mutate(data)
    with pytest.raises(ConfigError, match=match):
        load_plant_file(_write(tmp_path, data))


def test_toml_nan_and_syntax(tmp_path: Path) -> None:
    text = EXAMPLE_PLANT.read_text().replace("zeta = 0.02\n", "zeta = nan\n", 1)
    path = tmp_path / "plant.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"plant\.toml: modes\[1\]\.zeta: must be finite"):
        load_plant_file(path)
    path.write_text("dt = = 1\n")
    with pytest.raises(ConfigError, match=r"plant\.toml: not valid TOML"):
        load_plant_file(path)


def test_file_level_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"must end in \.toml or \.json, got '\.yaml'"):
        load_plant_file(tmp_path / "p.yaml")
    with pytest.raises(ConfigError, match=r"nope\.toml: file does not exist"):
        load_plant_file(tmp_path / "nope.toml")
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(ConfigError, match=r"list\.json: the file must hold a table"):
        load_plant_file(tmp_path / "list.json")
    with pytest.raises(ConfigError, match=r"x\.json: \(top level\): needs either a 'modes'"):
        load_plant_file(_write(tmp_path, {"dt": 1e-4}, "x.json"))
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ConfigError, match=r"bad\.json: not valid JSON"):
        load_plant_file(tmp_path / "bad.json")


# ---------------------------------------------------------------------------
# state-space files


def _reference_model() -> ContinuousModel:
    return modal_sum(
        2e8, [Mode(0.0, 0.0, 1.0), Mode(3000.0, 0.03, -0.5), Mode(7000.0, 0.01, 0.2, 1e-5)]
    )


def test_discrete_state_space_round_trip(tmp_path: Path) -> None:
    dt = 5e-5
    G = c2d(_reference_model(), dt)
    data = {"A": G.A.tolist(), "B": G.B.tolist(), "C": G.C.tolist(), "D": G.D.tolist(), "dt": dt}
    p = load_plant_file(_write(tmp_path, data, "ss.json"))
    assert p.name == "ss"
    assert p.extras["domain"] == "discrete"
    f = np.array([10.0, 500.0, 3000.0, 7000.0, 9000.0])
    # the ZOH-equivalent continuous model is the original continuous plant
    assert_allclose(p.nominal.freqresp(f), _reference_model().freqresp(f), rtol=1e-7)
    # and re-sampling at the file's period gives the file's model back
    assert_allclose(p.discrete().freqresp(f), G.freqresp(f), rtol=1e-8)
    assert_allclose(p.extras["discrete_model"].A, G.A, rtol=0)


def test_continuous_state_space_with_delay(tmp_path: Path) -> None:
    P = _reference_model()
    data = {
        "domain": "continuous",
        "A": P.A.tolist(),
        "B": P.B.tolist(),
        "C": P.C.tolist(),
        "D": P.D.tolist(),
        "dt": 5e-5,
        "input_dt": 2.5e-5,
        "delay": 1.2e-5,
        "name": "cont",
    }
    p = load_plant_file(_write(tmp_path, data))
    G = c2d(P.with_delay(1.2e-5), 2.5e-5)
    f = np.array([10.0, 500.0, 3000.0, 7000.0])
    assert_allclose(p.discrete().freqresp(f), G.freqresp(f), rtol=1e-12)
    assert p.multirate == 2


SS_ERRORS = [
    ({"A": [[1.0, 0.0]]}, r"A: must be a non-empty square matrix, got shape \(1, 2\)"),
    ({"A": [[0.5, 0.0], [0.0]]}, r"A: every row must have the same length"),
    ({"B": [[1.0, 1.0], [1.0, 1.0]]}, r"B: must have shape 2x1 .* got 2x2"),
    ({"C": [[1.0, 0.0], [0.0, 1.0]]}, r"C: must have shape 1x2 .* got 2x2"),
    ({"D": [[0.0, 0.0]]}, r"D: must have shape 1x1"),
    ({"C": [[1.0, float("nan")]]}, r"C\[0\]\[1\]: must be finite"),
    ({"A": [[0.5, 0.0], [0.0, 0.0]]}, r"A: has a pole at z = 0 .* give pure delays with 'delay'"),
    ({"A": [[0.5, 0.0], [0.0, -0.3]]}, r"A: has a pole at z = -0\.3"),
    ({"domain": "hybrid"}, r"domain: must be one of 'discrete' or 'continuous', got 'hybrid'"),
    ({"delay": 1.0}, r"delay: must be < 100\*dt"),
]


@pytest.mark.parametrize(("change", "match"), SS_ERRORS)
def test_state_space_errors(tmp_path: Path, change: dict[str, Any], match: str) -> None:
    data: dict[str, Any] = {
        "A": [[0.5, 0.0], [0.0, 0.2]],
        "B": [[1.0], [1.0]],
        "C": [[1.0, 1.0]],
        "D": [[0.0]],
        "dt": 1e-3,
    }
    data.update(change)
    with pytest.raises(ConfigError, match=match):
        load_plant_file(_write(tmp_path, data))


modes_strategy = st.lists(
    st.tuples(
        st.floats(10.0, 2e4),
        # zeta >= 1e-4: an undamped mode evaluated exactly at its own frequency is a pole,
        # not a test of the file format (HDD tables have zeta >= 1e-3)
        st.floats(1e-4, 1.5),
        st.floats(-10.0, 10.0).filter(lambda x: abs(x) > 1e-3),
        st.floats(-1e-3, 1e-3),
    ),
    min_size=1,
    max_size=6,
)


@settings(max_examples=25, deadline=None)
@given(modes=modes_strategy, gain=st.floats(1e3, 1e10), delay_samples=st.floats(0.0, 3.0))
def test_random_modal_files_match_formula(
    tmp_path_factory: pytest.TempPathFactory,
    modes: list[tuple[float, float, float, float]],
    gain: float,
    delay_samples: float,
) -> None:
    dt = 2e-5
    table = [{"freq": f, "zeta": z, "residue": r, "residue_s": rs} for f, z, r, rs in modes]
    data = {"dt": dt, "gain": gain, "delay": delay_samples * dt, "modes": table}
    path = _write(tmp_path_factory.mktemp("h"), data)
    p = load_plant_file(path)
    want = _modal_eval(F, gain, table, delay_samples * dt)
    assert_allclose(
        p.nominal.freqresp(F)[:, 0, 0], want, rtol=1e-9, atol=1e-12 * np.abs(want).max()
    )
