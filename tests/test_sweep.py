"""Tests of servoshape.sweep: config validation, sizes, fingerprints, task ids, task kinds.

The store is tested in ``test_sweep_store.py``, the dask engine in ``test_sweep_engine.py``
and the command line (signals included) in ``test_cli_sweep.py``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pydantic
import pytest
from numpy.testing import assert_allclose

from servoshape.budget import budget
from servoshape.errors import BudgetError, ConfigError, ParameterError
from servoshape.metrics import NEVER
from servoshape.sweep import (
    SweepConfig,
    TaskContext,
    load_config,
    read_records,
    register_task_kind,
    run_sweep,
    run_task,
    task_kinds,
)

pytest.importorskip("pyarrow")


def _cfg(kind: str = "sleep", grid: Any = None, options: Any = None, **sweep: Any) -> SweepConfig:
    data = {
        "sweep": {"name": "t", "kind": kind, **sweep},
        "grid": {"value": [1.0, 2.0, 3.0]} if grid is None else grid,
        "options": {"seconds": 0.0} if options is None else options,
    }
    return SweepConfig.from_dict(data, source="test.toml")


# ----------------------------------------------------------------- config validation


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"grid": {}}, r"test\.toml: key 'sweep': Field required"),
        (
            {"sweep": {"name": "a", "kind": "sleep", "colour": 1}},
            r"key 'sweep\.colour': Extra inputs are not permitted .*\[sweep\] keys are",
        ),
        ({"sweep": {"name": "a", "kind": "sleep"}, "extras": {}}, r"key 'extras'.*sections"),
        ({"sweep": {"name": "a", "kind": "nope"}}, r"\[sweep\] key 'kind': unknown task kind"),
        ({"sweep": {"name": "a b", "kind": "sleep"}}, r"key 'sweep\.name'.*pattern"),
        (
            {"sweep": {"name": "a", "kind": "sleep"}, "grid": {"valu": [1]}},
            r"\[grid\] key 'valu': not a parameter of kind 'sleep'; its parameters are",
        ),
        (
            {"sweep": {"name": "a", "kind": "sleep"}, "options": {"secs": 1}},
            r"\[options\] key 'secs': not a parameter",
        ),
        (
            {"sweep": {"name": "a", "kind": "sleep"}, "grid": {"value": []}},
            r"\[grid\] key 'value': the list is empty",
        ),
        (
            {"sweep": {"name": "a", "kind": "sleep"}, "grid": {"value": 3}},
            r"key 'grid\.value.*a \[grid\] value is a list",
        ),
        (
            {
                "sweep": {"name": "a", "kind": "sleep"},
                "grid": {"value": [1]},
                "options": {"value": 2},
            },
            r"keys \['value'\] are in both \[grid\] and \[options\]",
        ),
        (
            {"sweep": {"name": "a", "kind": "sleep"}, "grid": {"value": [1.0, "x"]}},
            r"\[grid\] key 'value' at grid point \{'value': 'x'\}.*got 'x'",
        ),
        (
            {"sweep": {"name": "a", "kind": "sleep"}, "grid": {"value": [1.0, 1]}},
            r"grid points 0 and 1 are the same task",
        ),
        (
            {"sweep": {"name": "a", "kind": "simulate"}, "grid": {"variant": [0, 7]}},
            r"test\.toml: grid point \{'variant': 7\} with \[options\] \{\}: "
            r"variant must be in 0\.\.4 for plant 'zhou2005'; got 7; fix \[grid\] or",
        ),
        (
            {"sweep": {"name": "a", "kind": "simulate"}, "options": {"plant": "nope"}},
            r"unknown plant 'nope'",
        ),
        (
            {"sweep": {"name": "a", "kind": "simulate"}, "grid": {"width": {"start": 1}}},
            r"key 'grid\.width.*stop",
        ),
        (
            {
                "sweep": {"name": "a", "kind": "simulate"},
                "grid": {"width": {"start": 1, "stop": 5, "step": 1, "num": 3}},
            },
            r"\[grid\] key 'width': a range needs exactly one of 'step' or 'num'",
        ),
        (
            {
                "sweep": {"name": "a", "kind": "simulate"},
                "grid": {"width": {"start": 5, "stop": 1, "step": 1}},
            },
            r"step 1\.0 does not go from 5\.0 to 1\.0",
        ),
    ],
)
def test_config_errors(data: dict[str, Any], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        SweepConfig.from_dict(data, source="test.toml")


_NAN = float("nan")
_INF = float("inf")


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (
            {"grid": {"value": {"start": _NAN, "stop": 3, "step": 1}}},
            r"key 'grid\.value\.start': Input should be a finite number \(got nan\)",
        ),
        (
            {"grid": {"value": {"start": 0, "stop": _INF, "step": 1}}},
            r"key 'grid\.value\.stop': Input should be a finite number \(got inf\)",
        ),
        (
            {"grid": {"value": {"start": 0, "stop": 1, "num": _NAN}}},
            r"key 'grid\.value\.num': .*\(got nan\)",
        ),
        (
            {"grid": {"value": {"start": 0, "stop": 1, "step": -_INF}}},
            r"key 'grid\.value\.step': Input should be a finite number",
        ),
        (
            {"grid": {"value": [1.0, _NAN]}},
            r"\[grid\] key 'value': nan is not a finite number; sweep values must be finite",
        ),
        ({"options": {"value": -_INF}}, r"\[options\] key 'value': -inf is not a finite number"),
        (
            {"grid": {"value": {"start": 0, "stop": 1, "stpe": 1}}},
            r"key 'grid\.value\.stpe': Extra inputs are not permitted .*\{start, stop",
        ),
        (
            {"grid": {"value": {"start": 0, "stop": 1, "step": 1, "log": "maybe"}}},
            r"key 'grid\.value\.log': Input should be a valid boolean",
        ),
        (
            {"grid": {"value": {"start": 1, "stop": 10, "step": 1, "log": True}}},
            r"\[grid\] key 'value': log=true needs 'num'",
        ),
        ({"grid": {"value": "1,2"}}, r"key 'grid\.value': got '1,2'; a \[grid\] value is a list"),
        ({"sweep": {"name": "a", "kind": "sleep", "store": ""}}, r"key 'sweep\.store'.*at least 1"),
        ({"sweep": {"name": "a", "kind": "sleep", "seed": 1.5}}, r"key 'sweep\.seed'.*integer"),
        ({"sweep": {"name": "a", "kind": 3}}, r"key 'sweep\.kind'.*valid string"),
        ({"options": {"seconds": "soon"}}, r"\[options\] key 'seconds' at grid point"),
        ({"options": {"seconds": 1e9}}, r"\[options\] key 'seconds'.*less than or equal to 3600"),
    ],
)
def test_bad_fields_are_one_line_config_errors(data: dict[str, Any], match: str) -> None:
    full = {"sweep": {"name": "a", "kind": "sleep"}, **data}
    with pytest.raises(ConfigError, match=r"^test\.toml: .*" + match) as info:
        SweepConfig.from_dict(full, source="test.toml")
    assert "\n" not in str(info.value)


def test_nan_range_in_a_file(tmp_path: Path) -> None:
    f = tmp_path / "nan.toml"
    f.write_text(
        '[sweep]\nname = "n"\nkind = "simulate"\n'
        "[grid]\nwidth = { start = nan, stop = 30, step = 10 }\n"
    )
    with pytest.raises(ConfigError, match=r"nan\.toml: key 'grid\.width\.start': .*finite"):
        load_config(f)


@pytest.mark.parametrize(
    ("grid", "count"),
    [
        ({"value": {"start": 0, "stop": 5, "step": 1e-6}}, r"5e\+06"),  # a typo'd step
        ({"value": {"start": 0, "stop": 1, "num": 10**12}}, r"1e\+12"),
        ({"value": {"start": -1e308, "stop": 1e308, "step": 1e-300}}, r"inf"),
        ({"value": list(range(1000)), "seconds": list(range(1000))}, r"1e\+06"),
    ],
)
def test_task_count_checked_before_anything_is_built(grid: dict[str, Any], count: str) -> None:
    data = {"sweep": {"name": "big", "kind": "sleep"}, "grid": grid}
    with pytest.raises(
        BudgetError,
        match=r"^big\.toml: \[grid\]: the task count .*would be "
        + count
        + r", over the budget of 2e\+05 \(SERVOSHAPE_TASKS\); shorten",
    ):
        SweepConfig.from_dict(data, source="big.toml")


def test_task_budget_is_configurable() -> None:
    data = {"sweep": {"name": "b", "kind": "sleep"}, "grid": {"value": list(range(20))}}
    with (
        budget(tasks=10),
        pytest.raises(BudgetError, match=r"\(value 20\) would be 20, over the budget of 10"),
    ):
        SweepConfig.from_dict(data, source="b.toml")
    with budget(tasks=20):
        assert SweepConfig.from_dict(data, source="b.toml").n_tasks == 20


def test_fingerprint_names_what_changes_results() -> None:
    from servoshape import __version__
    from servoshape.sweep.config import fingerprint_differences

    base = _cfg("profile", grid={"distance": [10, 20]}, options={"tail": 100})
    fp = base.fingerprint()
    assert fp["servoshape"] == __version__
    assert (fp["kind"], fp["kind_version"], fp["seed"]) == ("profile", 1, 0)
    assert fp["grid"] == {"distance": [10.0, 20.0]}
    # every fixed parameter, defaults filled in
    assert fp["options"]["tail"] == 100
    assert fp["options"]["settle_band"] == 0.05
    assert "distance" not in fp["options"]
    # spelling a default out, ints for floats, name and description: the same sweep
    same = _cfg(
        "profile",
        grid={"distance": [10.0, 20.0]},
        options={"tail": 100, "settle_band": 0.05},
        name="other",
        description="x",
    )
    assert same.digest == base.digest
    changed = _cfg(
        "profile", grid={"distance": [10, 20]}, options={"tail": 100, "settle_band": 0.5}
    )
    assert changed.digest != base.digest
    assert fingerprint_differences(fp, changed.fingerprint()) == [
        "options.settle_band: 0.05 -> 0.5"
    ]
    longer = _cfg("profile", grid={"distance": list(range(1, 11))}, options={"tail": 100})
    assert fingerprint_differences(fp, longer.fingerprint()) == [
        "grid.distance: [10.0, 20.0] -> 10 values 1.0..10.0"
    ]
    seeded = _cfg("profile", grid={"distance": [10, 20]}, options={"tail": 100}, seed=3)
    assert fingerprint_differences(fp, seeded.fingerprint()) == ["seed: 0 -> 3"]


def test_load_config_file_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"sweep config .*missing\.toml' does not exist"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[sweep\nname=1")
    with pytest.raises(ConfigError, match=r"bad\.toml: not valid TOML"):
        load_config(bad)
    typo = tmp_path / "typo.toml"
    typo.write_text('[sweep]\nname = "x"\nkind = "simulate"\n[grid]\nvariants = [0, 1]\n')
    with pytest.raises(ConfigError, match=r"typo\.toml: \[grid\] key 'variants': not a param"):
        load_config(typo)
    latin = tmp_path / "latin.toml"
    latin.write_bytes('[sweep]\nname = "caf\xe9"\n'.encode("latin-1"))
    with pytest.raises(ConfigError, match=r"latin\.toml: not UTF-8 text \(byte 19\)"):
        load_config(latin)
    with pytest.raises(ConfigError, match=r"sweep config .* is not a file"):
        load_config(tmp_path)


def test_ranges_and_store_path(tmp_path: Path) -> None:
    f = tmp_path / "s.toml"
    f.write_text(
        '[sweep]\nname = "r"\nkind = "simulate"\nstore = "out.sweep"\n'
        "[grid]\nwidth = { start = 10, stop = 30, step = 10 }\n"
        "amplitude = { start = 0.1, stop = 10.0, num = 3, log = true }\n"
    )
    cfg = load_config(f)
    assert cfg.grid["width"] == (10, 20, 30)
    assert_allclose(cfg.grid["amplitude"], [0.1, 1.0, 10.0], rtol=1e-12)
    assert cfg.store == tmp_path / "out.sweep"
    assert cfg.n_tasks == 9
    # last grid key varies fastest
    assert [t.params["width"] for t in cfg.tasks()[:4]] == [10, 10, 10, 20]


def test_task_ids_stable_and_seeded() -> None:
    a = _cfg(grid={"value": [1.0, 2.0], "seconds": [0.0, 0.5]}, options={})
    b = _cfg(grid={"seconds": [0.5, 0.0], "value": [2, 1]}, options={})  # reordered, ints
    assert {t.task_id for t in a.tasks()} == {t.task_id for t in b.tasks()}
    c = _cfg(grid={"value": [1.0, 2.0], "seconds": [0.0, 0.5]}, options={}, seed=1)
    assert not {t.task_id for t in a.tasks()} & {t.task_id for t in c.tasks()}
    assert len({t.seed for t in a.tasks()}) == 4


# ----------------------------------------------------------------- task kinds


def test_builtin_kinds_registered() -> None:
    kinds = task_kinds()
    assert {"simulate", "profile", "seek", "loopshape", "sleep"} <= set(kinds)
    assert "residual_pp" in kinds["simulate"].outputs
    assert {"feasible", "k_star_used", "settle_ms", "worst_settle_samples"} <= set(
        kinds["seek"].outputs
    )
    assert {"attenuation_db", "robust_all_variants", "worst_pole_radius"} <= set(
        kinds["loopshape"].outputs
    )


_SEEK = {"plant": "boettcher2012", "settle_band": 0.1, "horizon": 80, "control_horizon": 20}


@pytest.mark.parametrize(
    ("grid", "options", "match"),
    [
        (
            {"distnace": [1.0]},
            {"settle_band": 0.1},
            r"\[grid\] key 'distnace': not a parameter of kind 'seek'; its parameters are "
            r"\['plant', 'variant', 'distance'",
        ),
        ({"distance": [1.0]}, {}, r"\[options\] key 'settle_band' .*Field required"),
        (
            {"distance": [1.0]},
            {"settle_band": -0.1},
            r"\[options\] key 'settle_band' at grid point \{'distance': 1\.0\}: Input should "
            r"be greater than 0 \(got -0\.1\)",
        ),
        (
            {"distance": [1.0], "u_max": [3000.0, 0.0]},
            _SEEK,
            r"\[grid\] key 'u_max' at grid point .*'u_max': 0\.0.*greater than 0",
        ),
        (
            {"distance": [1.0]},
            {**_SEEK, "solver": "gurobi"},
            r"\[options\] key 'solver'.*'auto', 'highs'.*got 'gurobi'",
        ),
        (
            {"distance": [1.0]},
            {"plant": "nss-v1", "settle_band": 0.1},
            r"u_max is required: plant 'nss-v1' has no u_max in its seek set-up; set u_max",
        ),
        (
            {"distance": [1.0]},
            {**_SEEK, "horizon": 10},
            r"horizon N=10 must be >= control_horizon M=20",
        ),
        (
            {"k_star": [5, 90]},
            {**_SEEK, "distance": 1.0},
            r"grid point \{'k_star': 90\}.*k_star=90 must be below horizon N=80",
        ),
        (
            {"variant": [0, 18]},
            {**_SEEK, "distance": 1.0},
            r"variant must be in 0\.\.17 for plant 'boettcher2012'; got 18",
        ),
        (
            {"distance": [1.0, float("inf")]},
            _SEEK,
            r"\[grid\] key 'distance': inf is not a finite number",
        ),
    ],
)
def test_seek_kind_config_errors(grid: Any, options: Any, match: str) -> None:
    with pytest.raises(ConfigError, match=r"test\.toml: .*" + match):
        _cfg("seek", grid=grid, options=options)


@pytest.mark.parametrize(
    ("grid", "options", "match"),
    [
        (
            {"alpah": [0.9]},
            {},
            r"\[grid\] key 'alpah': not a parameter of kind 'loopshape'; its parameters are "
            r"\['plant', 'bands', 'alpha', 'delay', 'b0', 'bandpass', 'gain'\]",
        ),
        ({"alpha": [0.9, 1.2]}, {}, r"\[grid\] key 'alpha' at grid point .*less than 1"),
        ({"gain": [0.0]}, {}, r"\[grid\] key 'gain'.*greater than 0"),
        ({"alpha": [0.9]}, {"plant": "zhou2005"}, r"\[options\] key 'plant'.*'nss-v1'"),
        ({"alpha": [0.9]}, {"bands": []}, r"\[options\] key 'bands'.*at least 1 item"),
        (
            {"bands": [[880.0], [880.0, 20000.0]]},
            {},
            r"every band must satisfy 0 < f < fs/2 = 13200 Hz.*got 20000 Hz",
        ),
        ({"b0": ["1", "1+q"]}, {}, r"grid point \{'b0': '1\+q'\}.*b0 spec '1\+q'"),
        (
            {"delay": [3, 2]},
            {},
            r"grid point \{'delay': 2\}.*delay m=2 is too small.*pass delay >= 3",
        ),
        ({"bandpass": [0.5, 1.5]}, {}, r"\[grid\] key 'bandpass'.*less than or equal to 1"),
    ],
)
def test_loopshape_kind_config_errors(grid: Any, options: Any, match: str) -> None:
    with pytest.raises(ConfigError, match=r"test\.toml: .*" + match):
        _cfg("loopshape", grid=grid, options=options)


def _loop_of(plant: Any, i: int) -> Any:
    """Variant ``i``'s seek loop, built directly (no sweep code)."""
    from servoshape.seek import ClosedLoop

    G = plant.discrete(i, dt=plant.dt)
    if plant.controller is None:
        return ClosedLoop.from_plant(G)
    return ClosedLoop.from_plant(G, plant.controller, references="r1")


def _settle_on(loops: list[Any], res: Any, target: float, band: float) -> np.ndarray:
    """Settle sample of ``res``'s reference on each loop (scipy's dlsim): r(0..M-1), then r_s."""
    from scipy import signal

    from servoshape.metrics import settle_indices

    R = np.asarray(res.r, dtype=float).reshape(res.r.shape[0], -1)
    n = max(2000, 10 * R.shape[0])
    out = []
    for lp in loops:
        U = np.tile(lp.residual(target), (n, 1))
        U[: R.shape[0]] = R
        m = lp.model
        _, y, _ = signal.dlsim((m.A, m.B, m.C[:1], m.D[:1], m.dt), U)
        out.append(int(settle_indices(y[:, 0], target, band)))
    return np.asarray(out)


def _direct_seek(p: dict[str, Any]) -> Any:
    """The seek of a task computed with servoshape.seek directly (no sweep code)."""
    from servoshape.plants import get_plant
    from servoshape.seek import seek

    plant = get_plant(p["plant"])

    def loop(i: int) -> Any:
        return _loop_of(plant, i)

    v = p.get("variant", 0)
    models = [loop(i) for i in range(plant.n_variants) if i != v] if p.get("robust") else None
    # robust: designed in the band tightened by the task's tighten (default 0.2)
    band = p["settle_band"] * (1.0 - p.get("tighten", 0.2) if p.get("robust") else 1.0)
    return seek(
        loop(v),
        p["distance"],
        band,
        u_max=p.get("u_max", plant.limits.get("u_max")),
        du_max=p.get("du_max"),
        k_star=p.get("k_star"),
        horizon=p.get("horizon"),
        control_horizon=p.get("control_horizon"),
        models=models,
    )


@pytest.mark.parametrize(
    "params",
    [
        {
            "plant": "boettcher2012",
            "distance": 3.0,
            "settle_band": 0.1,
            "horizon": 80,
            "control_horizon": 20,
        },
        {
            "plant": "boettcher2012",
            "variant": 3,
            "distance": 3.0,
            "settle_band": 0.1,
            "horizon": 80,
            "control_horizon": 20,
            "k_star": 25,
        },
        {
            "plant": "boettcher2012",
            "distance": 2.0,
            "settle_band": 0.2,
            "horizon": 60,
            "control_horizon": 20,
            "robust": True,
            "du_max": 2000.0,
        },
        {
            "plant": "zhou2005",
            "distance": 10.0,
            "settle_band": 0.5,
            "horizon": 120,
            "control_horizon": 40,
            "robust": True,
        },
    ],
    ids=["min-time", "fixed-k-star", "robust-du-max", "open-loop-robust"],
)
def test_seek_kind_matches_library(params: dict[str, Any]) -> None:
    r = run_task("seek", params)
    ref = _direct_seek(params)
    assert ref.feasible
    assert r["feasible"]
    assert r["k_star_used"] == ref.k_star
    assert r["settle_samples"] == ref.settle_samples
    assert r["worst_settle_samples"] == ref.worst_settle_samples
    assert_allclose(r["energy"], ref.energy, rtol=1e-9)
    assert_allclose(r["peak_u"], np.max(np.abs(ref.model_u)), rtol=1e-9)
    assert r["solver_used"] == ref.solver
    assert r["n_models"] == (ref.model_u.shape[0])
    dt = 1 / 21600 if params["plant"] == "boettcher2012" else 2e-5
    assert_allclose(r["settle_ms"], ref.settle_samples * dt * 1e3, rtol=1e-12)
    assert r["blocking"] == ""
    if params.get("k_star") is not None:
        assert r["k_star_used"] == params["k_star"]
    else:  # minimal over every horizon only where k* meets the horizon-free bound
        assert ref.minimal_for_horizon
        assert r["k_star_minimal"] == (ref.k_star == ref.k_star_bound)
    if params.get("robust"):
        assert r["n_models"] > 1
        # verified on every variant in the full band, independently of the task's code
        assert (r["verified_on"], r["verified_drives"]) == ("variants", r["n_models"])
        assert_allclose(r["design_band"], 0.8 * params["settle_band"], rtol=1e-12)
        from servoshape.plants import get_plant

        plant = get_plant(params["plant"])
        ref_loops = [_loop_of(plant, i) for i in range(plant.n_variants)]
        st = _settle_on(ref_loops, ref, params["distance"], params["settle_band"])
        assert_allclose(r["verified_by_k_star"], np.mean(st <= ref.k_star), rtol=0, atol=0)
    else:
        assert (r["verified_on"], r["verified_drives"]) == ("model", 1)
        assert np.isnan(r["verified_by_k_star"])
    # u_max defaulted to the plant's limit
    assert r["peak_u"] <= (3000.0 if params["plant"] == "boettcher2012" else 1.0) * (1 + 1e-9)


def test_seek_kind_uncertainty_is_the_line_design(line_file: Any) -> None:
    """uncertainty = true: drive_yield.line_seek's design, verified on the fresh drawn drives."""
    from servoshape.drive_yield import line_seek

    path = str(line_file(0.01))
    opts = {"scenarios": 2, "drawn_drives": 40, "rounds": 1, "seed": 3}
    r = run_task("seek", {"plant": path, "distance": 2.0, "settle_band": 0.05,
                          "uncertainty": True, "control_horizon": 60, **opts})  # fmt: skip
    ref = line_seek(path, 2.0, 0.05, scenarios=2, n_verify=40, max_rounds=1, seed=3,
                    control_horizon=60, progress=False)  # fmt: skip
    assert (r["verified_on"], r["verified_drives"]) == ("drawn drives", 40)
    assert r["k_star_used"] == ref.result.k_star
    assert_allclose(r["design_band"], 0.04, rtol=1e-12)
    assert_allclose(r["verified_by_k_star_plus_1"], ref.verified.by_k_star_plus_1, rtol=0)


def test_seek_kind_uncertainty_without_a_design_is_a_result(
    line_file: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    """line_seek refusing (no reference settles the scenario drives): an infeasible row."""
    import servoshape.drive_yield as dy

    def refuse(*_a: Any, **_k: Any) -> Any:
        raise ParameterError("scenario design: no reference settles the 8 scenario drives")

    monkeypatch.setattr(dy, "line_seek", refuse)
    r = run_task("seek", {"plant": str(line_file(0.01)), "distance": 2.0, "settle_band": 0.05,
                          "uncertainty": True})  # fmt: skip
    assert (r["feasible"], r["seek_status"], r["verified_drives"]) == (False, "infeasible", 0)
    assert "no reference settles" in r["blocking"]
    assert r["k_star_used"] == NEVER


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"uncertainty": True}, r"uncertainty = true needs a plant with an \[uncertainty\] set"),
        ({"tighten": 1.0}, r"tighten"),
        ({"uncertainty": True, "k_star": 30}, r"drop k_star"),
    ],
)
def test_seek_kind_robust_options_checked(options: dict[str, Any], match: str) -> None:
    base = {"plant": "boettcher2012", "distance": 3.0, "settle_band": 0.1}
    with pytest.raises((pydantic.ValidationError, ConfigError), match=match):
        run_task("seek", {**base, **options})


def test_infeasible_seek_is_a_stored_result(tmp_path: Path) -> None:
    pd = pytest.importorskip("pandas")
    opts = {**_SEEK, "distance": 3.0, "horizon": 80}  # N=60: k*=25 is a tail_violation
    cfg = _cfg("seek", grid={"k_star": [4, 25]}, options=opts)
    r = run_sweep(cfg, store=tmp_path / "s", n_workers=0, durable=False)
    assert (r.n_run, r.n_failed) == (2, 0)
    bad, good = read_records(tmp_path / "s")
    ref = _direct_seek({**opts, "k_star": 4})
    assert not ref.feasible
    assert (bad["status"], bad["feasible"], bad["seek_status"]) == ("ok", False, ref.status)
    assert bad["blocking"] == ref.blocking == "settle"
    # missing integers are NEVER (the worst under max; was -1, which max hid)
    assert (bad["k_star_used"], bad["settle_samples"], bad["worst_settle_samples"]) == (NEVER,) * 3
    assert np.isnan([bad["energy"], bad["settle_ms"], bad["peak_u"]]).all()
    assert (good["feasible"], good["k_star_used"]) == (True, 25)
    # one schema for every part: the parts read as one Parquet dataset
    df = pd.read_parquet(tmp_path / "s" / "parts")
    assert sorted(df["k_star_used"].tolist()) == [25, NEVER]
    assert int(df["worst_settle_samples"].max()) == NEVER
    assert str(df["k_star_used"].dtype) == "int64"


def test_loopshape_kind_matches_library() -> None:
    from servoshape.loopshape import assemble_loop, design_q, robust_stability
    from servoshape.plants import get_plant
    from servoshape.studies import chen2013

    r = run_task("loopshape", {"b0": "1+z^-1", "alpha": 0.93, "gain": 0.6})
    P, C = chen2013.notched_plant(), chen2013.baseline_controller()
    q = design_q([880.0, 1600.0], 0.93, 3, 1 / P.dt, b0="1+z^-1", gain=0.6)
    loop = assemble_loop(P, C, q, chen2013.hdd_inverse(3))
    cases = [chen2013.notched_plant(v, g) for v, g in get_plant("nss-v1").cases()]
    rc = robust_stability(loop, cases)
    wb = loop.waterbed()
    assert_allclose(json.loads(r["attenuation_db"]), wb["attenuation_db_at_bands"], atol=1e-8)
    assert_allclose(r["attenuation_worst_db"], max(wb["attenuation_db_at_bands"]), rtol=1e-12)
    assert_allclose(r["max_amplification_db"], q.max_amplification_db(), rtol=1e-12)
    assert_allclose(r["max_s_db"], wb["max_s_db"], rtol=1e-12)
    assert r["stable"] is loop.is_stable()
    assert r["robust_all_variants"] is rc.all_stable
    assert_allclose(r["worst_pole_radius"], np.max(rc.max_pole_radius), rtol=1e-12)
    assert_allclose(r["max_delta_t"], np.max(rc.max_delta_t), rtol=1e-12)
    assert r["n_cases"] == 30
    # gain k = 1 stamps exact zeros at the bands: floored, finite, JSON-safe
    exact = run_task("loopshape", {"bands": [880.0], "gain": 1.0})
    assert json.loads(exact["attenuation_db"])[0] < -200
    assert exact["attenuation_worst_db"] >= -400.0


def test_simulate_kind_physics() -> None:
    # bang-bang of w samples at 1 A on a Kc = 1.3 tracks/sample^2/A rigid body: Kc w^2 tracks
    r = run_task("simulate", {"plant": "zhou2005", "width": 30, "n_samples": 1500})
    assert_allclose(r["y_final"], 1.3 * 30**2, rtol=1e-9)
    assert abs(r["v_final"]) < 1e-3
    assert r["settled"]
    assert r["residual_pp"] > 1.0  # the unshaped move rings the resonances
    # an impulse leaves the rigid body coasting at Kc tracks/sample = Kc / Ts tracks/s
    imp = run_task("simulate", {"input": "impulse", "n_samples": 1500})
    assert_allclose(imp["v_final"], 1.3 / 2e-5, rtol=1e-6)


def test_simulate_noise_reproducible_with_seed() -> None:
    p = {"width": 10, "n_samples": 400, "noise": 0.5}
    assert run_task("simulate", p, seed=3) == run_task("simulate", p, seed=3)
    assert run_task("simulate", p, seed=3) != run_task("simulate", p, seed=4)


def test_profile_kind_matches_profiles_module() -> None:
    from servoshape.profiles import time_optimal_profile

    r = run_task("profile", {"distance": 2e4, "method": "zhou2005"})
    prof = time_optimal_profile(2e4, 1.0, 100.0, gain=1.3, method="zhou2005")
    assert (r["samples"], r["m1"], r["n1"]) == (prof.samples, 76, 127)
    assert_allclose(r["final_position"], 2e4, rtol=1e-12)
    assert r["peak_v"] <= 100.0 * (1 + 1e-12)
    assert r["case"] == "cruise"
    assert r["residual"] >= 0
    assert r["overshoot"] >= 0


def test_profile_kind_requires_limits() -> None:
    with pytest.raises(ConfigError, match=r"a_max is required: plant 'diskdemo' has no 'u_max'"):
        _cfg("profile", grid={"distance": [1.0]}, options={"plant": "diskdemo"})


class _BoomParams(pydantic.BaseModel):
    model_config = pydantic.ConfigDict(extra="forbid")
    x: float = 0.0


@register_task_kind("boom-test", _BoomParams, ["y"])
def _boom(p: _BoomParams, ctx: TaskContext) -> dict[str, Any]:
    if p.x < 0:
        msg = f"x must be >= 0; got {p.x}"
        raise ParameterError(msg)
    return {"y": np.float64(2.0 * p.x)}


def test_register_kind_name_clash() -> None:
    with pytest.raises(ParameterError, match=r"names \['seq'\] are used twice"):
        register_task_kind("clash-test", _BoomParams, ["seq"])


def test_profile_kind_with_shaper_cuts_residual() -> None:
    plain = run_task("profile", {"distance": 500.0})
    shaped = run_task("profile", {"distance": 500.0, "shaper": "zvd:974:0.7+zv:1623:0.08"})
    assert shaped["filter_samples"] > 0
    assert shaped["samples"] == plain["samples"] + shaped["filter_samples"] - 1
    assert_allclose(shaped["final_position"], 500.0, rtol=1e-12)
    assert shaped["residual"] < plain["residual"] / 100
    with pytest.raises(ConfigError, match=r"\[options\] key 'shaper'|unknown family 'zq'"):
        _cfg("profile", grid={"distance": [1.0]}, options={"shaper": "zq:1:0"})


_EXAMPLES = Path(__file__).parents[1] / "examples"


@pytest.mark.parametrize("example", sorted(_EXAMPLES.glob("sweep_*.toml")), ids=lambda p: p.name)
def test_example_configs_validate(example: Path) -> None:
    cfg = load_config(example)
    assert cfg.n_tasks > 0
    assert cfg.store is not None
    assert cfg.store.parent == example.parent


@pytest.mark.parametrize(
    ("name", "kind", "n_tasks"),
    [
        ("sweep_plant_variants.toml", "simulate", 50),
        ("sweep_seek_table.toml", "profile", 1000),
        ("sweep_shaped_seek_table.toml", "profile", 200),
        ("sweep_seek_lengths.toml", "seek", 100),
        ("sweep_loopshape_alpha.toml", "loopshape", 24),
    ],
)
def test_shipped_examples(name: str, kind: str, n_tasks: int) -> None:
    cfg = load_config(_EXAMPLES / name)  # every shipped example exists and validates
    assert (cfg.kind, cfg.n_tasks) == (kind, n_tasks)
    if kind == "seek":
        assert cfg.grid["distance"] == tuple(range(1, 101))
        assert all(t.params["k_star"] is None for t in cfg.tasks())  # minimum time
        assert cfg.options["plant"] == "boettcher2012"
    if kind == "loopshape":
        assert cfg.grid == {
            "alpha": (0.9, 0.93, 0.945, 0.96),
            "gain": (0.6, 0.8, 1.0),
            "b0": ("1", "1+z^-1"),
        }
        assert cfg.options["plant"] == "nss-v1"


def test_plant_settle_is_the_one_rule_with_the_store_encoding_for_never() -> None:
    """sweep rows: the metrics rule (edge tolerance), err.size for never (no warning)."""
    import warnings

    from servoshape.metrics import SETTLE_RTOL
    from servoshape.sweep._plant import settle

    edge = np.array([1.0, 0.5, 0.1 * (1 + 0.5 * SETTLE_RTOL), 0.0])
    assert settle(edge, 0.1) == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert settle(np.array([0.0, 0.0, 1.0]), 0.1) == 3
