"""Tests of servoshape.sweep: config validation, task ids, store, resume, dask engine."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pydantic
import pytest
from numpy.testing import assert_allclose

from servoshape.errors import ConfigError, ParameterError
from servoshape.sweep import (
    SweepConfig,
    TaskContext,
    export_seek_table,
    load_config,
    load_store,
    read_records,
    register_task_kind,
    run_sweep,
    run_task,
    store_status,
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
    assert {"simulate", "profile", "sleep"} <= set(kinds)
    assert "residual_pp" in kinds["simulate"].outputs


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


# ----------------------------------------------------------------- store and resume (serial)


def test_serial_run_resume_and_store(tmp_path: Path) -> None:
    store = tmp_path / "s"
    cfg = _cfg()
    r = run_sweep(cfg, store=store, n_workers=0)
    assert (r.n_tasks, r.n_run, r.n_skipped, r.complete, r.scheduler) == (3, 3, 0, True, "serial")
    manifest = json.loads((store / "sweep.json").read_text())
    assert manifest["format"] == "servoshape-sweep/1"
    assert not (store / ".lock").exists()
    with pytest.raises(ParameterError, match=r"already holds a sweep \(3 results\); pass --resume"):
        run_sweep(cfg, store=store, n_workers=0)
    again = run_sweep(cfg, store=store, n_workers=0, resume=True)
    assert (again.n_skipped, again.n_run) == (3, 0)
    # extend the grid: only the new point runs
    bigger = _cfg(grid={"value": [1.0, 2.0, 3.0, 4.0]})
    more = run_sweep(bigger, store=store, n_workers=0, resume=True)
    assert (more.n_skipped, more.n_run) == (3, 1)
    df = load_store(store)
    assert list(df["result"]) == [1.0, 2.0, 3.0, 4.0]
    assert df["task_id"].is_unique
    assert set(df["status"]) == {"ok"}
    assert store_status(store)["complete"]


def test_failed_tasks_stored_and_retried(tmp_path: Path) -> None:
    store = tmp_path / "s"
    cfg = _cfg("boom-test", grid={"x": [1.0, -1.0, 2.0]}, options={})
    r = run_sweep(cfg, store=store, n_workers=0)
    assert (r.n_run, r.n_failed) == (3, 1)
    rows = read_records(store)
    assert [row["status"] for row in rows] == ["ok", "error", "ok"]
    assert "ParameterError: x must be >= 0; got -1.0" in rows[1]["error"]
    assert rows[2]["y"] == 4.0
    st = store_status(store)
    assert (st["n_done"], st["n_failed"], st["complete"]) == (2, 1, False)
    again = run_sweep(cfg, store=store, n_workers=0, resume=True)
    assert (again.n_skipped, again.n_run, again.n_failed) == (2, 1, 1)
    assert len(read_records(store)) == 3  # the retried task replaced its own part


def test_store_lock_live_and_stale(tmp_path: Path) -> None:
    import socket

    store = tmp_path / "s"
    store.mkdir()
    lock = store / ".lock"
    lock.write_text(f"{socket.gethostname()}:{os.getpid()}")
    with pytest.raises(ParameterError, match=r"is in use by process .*lock file"):
        run_sweep(_cfg(), store=store, n_workers=0)
    # a pid that does not exist: the lock is stale and taken over
    lock.write_text(f"{socket.gethostname()}:{2**22 + 12345}")
    assert run_sweep(_cfg(), store=store, n_workers=0).n_run == 3
    assert not lock.exists()


def test_torn_temp_files_ignored_and_cleaned(tmp_path: Path) -> None:
    store = tmp_path / "s"
    run_sweep(_cfg(), store=store, n_workers=0)
    torn = store / "parts" / ".abc.parquet.x1.tmp"
    torn.write_bytes(b"PAR1 half a file")  # what a SIGKILL mid-write leaves
    assert len(read_records(store)) == 3
    run_sweep(_cfg(), store=store, n_workers=0, resume=True)
    assert not torn.exists()


def test_not_a_store_and_kind_mismatch(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match=r"is not a sweep store \(no sweep\.json\)"):
        read_records(tmp_path)
    run_sweep(_cfg(), store=tmp_path / "s", n_workers=0)
    other = _cfg("boom-test", grid={"x": [1.0]}, options={})
    with pytest.raises(ParameterError, match=r"holds kind 'sleep' results"):
        run_sweep(other, store=tmp_path / "s", n_workers=0, resume=True)


def test_seek_table_export(tmp_path: Path) -> None:
    store = tmp_path / "st"
    cfg = _cfg(
        "profile",
        grid={"variant": [0, 1], "distance": [30.0, 10.0, 20.0]},
        options={"tail": 100, "residual_delay": 10},
    )
    run_sweep(cfg, store=store, n_workers=0, durable=False)
    csv = export_seek_table(store, tmp_path / "t.csv")
    lines = [ln for ln in csv.read_text().splitlines() if not ln.startswith("#")]
    assert lines[0] == (
        "variant,distance,samples,filter_samples,m1,n1,alpha,peak_u,peak_v,overshoot,"
        "residual,settle_samples"
    )
    assert [ln.split(",")[1] for ln in lines[1:4]] == ["10.0", "20.0", "30.0"]
    npz = np.load(export_seek_table(store, tmp_path / "t.npz", variant=1))
    assert list(npz["distance"]) == [10.0, 20.0, 30.0]
    assert list(npz["variant"]) == [1, 1, 1]
    for d, n in zip(npz["distance"], npz["samples"]):
        assert n == run_task("profile", {"distance": float(d), "tail": 100})["samples"]
    header = export_seek_table(store, tmp_path / "t.h").read_text()
    assert "plant = zhou2005; method = optimal" in header
    assert "distance" in header
    with pytest.raises(ParameterError, match=r"extension must be one of.*'\.txt'"):
        export_seek_table(store, tmp_path / "t.txt")
    with pytest.raises(ParameterError, match=r"no rows for variant 4"):
        export_seek_table(store, tmp_path / "t.csv", variant=4)
    next(iter((store / "parts").glob("*.parquet"))).unlink()
    with pytest.raises(ParameterError, match=r"is not complete \(5 of 6 tasks ok.*--resume"):
        export_seek_table(store, tmp_path / "t.csv")
    mixed = _cfg("profile", grid={"distance": [5.0], "method": ["optimal", "zhou2005"]}, options={})
    run_sweep(mixed, store=tmp_path / "mx", n_workers=0, durable=False)
    with pytest.raises(ParameterError, match=r"mixes method values \['optimal', 'zhou2005'\]"):
        export_seek_table(tmp_path / "mx", tmp_path / "m.csv")
    run_sweep(_cfg(), store=tmp_path / "sl", n_workers=0)
    with pytest.raises(ParameterError, match=r"needs a 'profile' store.*'sleep'"):
        export_seek_table(tmp_path / "sl", tmp_path / "x.csv")


def test_profile_kind_with_shaper_cuts_residual() -> None:
    plain = run_task("profile", {"distance": 500.0})
    shaped = run_task("profile", {"distance": 500.0, "shaper": "zvd:974:0.7+zv:1623:0.08"})
    assert shaped["filter_samples"] > 0
    assert shaped["samples"] == plain["samples"] + shaped["filter_samples"] - 1
    assert_allclose(shaped["final_position"], 500.0, rtol=1e-12)
    assert shaped["residual"] < plain["residual"] / 100
    with pytest.raises(ConfigError, match=r"\[options\] key 'shaper'|unknown family 'zq'"):
        _cfg("profile", grid={"distance": [1.0]}, options={"shaper": "zq:1:0"})


# ----------------------------------------------------------------- dask engine


@pytest.mark.filterwarnings("ignore:Port .* is already in use:UserWarning")
def test_local_cluster_equals_serial(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    cfg = _cfg(
        "simulate",
        grid={"variant": [0, 2, 4], "width": [15, 40]},
        options={"n_samples": 600, "noise": 0.01},
        seed=7,
    )
    r = run_sweep(cfg, store=tmp_path / "d", n_workers=2)
    assert (r.n_run, r.n_failed, r.n_lost, r.scheduler) == (6, 0, 0, "local:2")
    rows = read_records(tmp_path / "d")
    assert [row["seq"] for row in rows] == list(range(6))
    outputs = task_kinds()["simulate"].outputs
    for task, row in zip(cfg.tasks(), rows):
        assert row["task_id"] == task.task_id
        serial = run_task("simulate", task.params, seed=7)
        assert {k: row[k] for k in outputs} == serial  # bit-identical, noise included
    assert len({row["worker"] for row in rows}) >= 1


@pytest.mark.parametrize(
    "example",
    sorted((Path(__file__).parents[1] / "examples").glob("sweep_*.toml")),
    ids=lambda p: p.name,
)
def test_example_configs_validate(example: Path) -> None:
    cfg = load_config(example)
    assert cfg.n_tasks > 0
    assert cfg.store is not None
    assert cfg.store.parent == example.parent
