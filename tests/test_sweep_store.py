"""Tests of the sweep store: fingerprints, resume rules, damaged parts and manifests, export."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pydantic
import pytest

from servoshape.errors import ConfigError, ParameterError
from servoshape.sweep import (
    SweepConfig,
    TaskContext,
    export_seek_table,
    load_store,
    read_records,
    register_task_kind,
    run_sweep,
    run_task,
    store_status,
)

pytest.importorskip("pyarrow")


def _cfg(kind: str = "sleep", grid: Any = None, options: Any = None, **sweep: Any) -> SweepConfig:
    data = {
        "sweep": {"name": "t", "kind": kind, **sweep},
        "grid": {"value": [1.0, 2.0, 3.0]} if grid is None else grid,
        "options": {"seconds": 0.0} if options is None else options,
    }
    return SweepConfig.from_dict(data, source="test.toml")


class _BoomParams(pydantic.BaseModel):
    model_config = pydantic.ConfigDict(extra="forbid")
    x: float = 0.0


@register_task_kind("boom-store-test", _BoomParams, ["y"])
def _boom(p: _BoomParams, ctx: TaskContext) -> dict[str, Any]:
    if p.x < 0:
        msg = f"x must be >= 0; got {p.x}"
        raise ParameterError(msg)
    return {"y": np.float64(2.0 * p.x)}


def _parts(store: Path) -> list[Path]:
    return sorted((store / "parts").glob("*.parquet"))


def _profile_cfg(band: float, n: int = 6) -> SweepConfig:
    return _cfg(
        "profile",
        grid={"distance": list(range(1, n + 1))},
        options={"tail": 60, "residual_delay": 5, "settle_band": band},
        name="table",
    )


def test_serial_run_resume_and_store(tmp_path: Path) -> None:
    store = tmp_path / "s"
    cfg = _cfg()
    r = run_sweep(cfg, store=store, n_workers=0)
    assert (r.n_tasks, r.n_run, r.n_skipped, r.complete, r.scheduler) == (3, 3, 0, True, "serial")
    manifest = json.loads((store / "sweep.json").read_text())
    assert manifest["format"] == "servoshape-sweep/2"
    assert manifest["digest"] == cfg.digest == r.digest
    assert manifest["fingerprint"] == cfg.fingerprint()
    assert not (store / ".lock").exists()
    with pytest.raises(ParameterError, match=r"already holds a sweep \(3 results\); pass --resume"):
        run_sweep(cfg, store=store, n_workers=0)
    again = run_sweep(cfg, store=store, n_workers=0, resume=True)
    assert (again.n_skipped, again.n_run) == (3, 0)
    df = load_store(store)
    assert list(df["result"]) == [1.0, 2.0, 3.0]
    assert df["task_id"].is_unique
    assert set(df["status"]) == {"ok"}
    assert set(df["fingerprint"]) == {cfg.digest}
    assert store_status(store)["complete"]
    # another grid is another configuration: refused, the store untouched
    bigger = _cfg(grid={"value": [1.0, 2.0, 3.0, 4.0]})
    with pytest.raises(
        ParameterError,
        match=r"was made with another configuration \(grid\.value: \[1\.0, 2\.0, 3\.0\] -> "
        r"\[1\.0, 2\.0, 3\.0, 4\.0\]\); resume with the sweep file .* --force-new",
    ):
        run_sweep(bigger, store=store, n_workers=0, resume=True)
    assert json.loads((store / "sweep.json").read_text()) == manifest


def test_failed_tasks_stored_and_retried(tmp_path: Path) -> None:
    store = tmp_path / "s"
    cfg = _cfg("boom-store-test", grid={"x": [1.0, -1.0, 2.0]}, options={})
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
    with pytest.raises(ConfigError, match=r"is not a sweep store \(no sweep\.json\)"):
        read_records(tmp_path)
    run_sweep(_cfg(), store=tmp_path / "s", n_workers=0)
    other = _cfg("boom-store-test", grid={"x": [1.0]}, options={})
    with pytest.raises(ParameterError, match=r"another configuration \(kind: 'sleep' -> 'boom-st"):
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
    with pytest.raises(ParameterError, match=r"no finished rows for variant 4"):
        export_seek_table(store, tmp_path / "t.csv", variant=4)
    next(iter((store / "parts").glob("*.parquet"))).unlink()
    with pytest.raises(
        ParameterError, match=r"is not complete \(5 of 6 tasks ok, 0 failed, 1 missing\).*--resume"
    ):
        export_seek_table(store, tmp_path / "t.csv")
    part = export_seek_table(store, tmp_path / "p.csv", partial=True)
    assert len([ln for ln in part.read_text().splitlines() if not ln.startswith("#")]) == 1 + 5
    mixed = _cfg("profile", grid={"distance": [5.0], "method": ["optimal", "zhou2005"]}, options={})
    run_sweep(mixed, store=tmp_path / "mx", n_workers=0, durable=False)
    with pytest.raises(ParameterError, match=r"mixes method values \['optimal', 'zhou2005'\]"):
        export_seek_table(tmp_path / "mx", tmp_path / "m.csv")
    run_sweep(_cfg(), store=tmp_path / "sl", n_workers=0)
    with pytest.raises(ParameterError, match=r"needs a 'profile' store.*'sleep'"):
        export_seek_table(tmp_path / "sl", tmp_path / "x.csv")


def test_resume_with_another_option_is_refused_and_force_new_replaces(tmp_path: Path) -> None:
    store = tmp_path / "table.sweep"
    run_sweep(_profile_cfg(0.05), store=store, n_workers=0, durable=False)
    before = {p.name: p.read_bytes() for p in _parts(store)}
    manifest = (store / "sweep.json").read_bytes()
    changed = _profile_cfg(0.5)
    with pytest.raises(ParameterError) as info:
        run_sweep(changed, store=store, n_workers=0, resume=True)
    msg = str(info.value)
    assert "\n" not in msg
    assert "another configuration (options.settle_band: 0.05 -> 0.5)" in msg
    assert "--force-new" in msg
    # nothing was written: same parts, same manifest
    assert {p.name: p.read_bytes() for p in _parts(store)} == before
    assert (store / "sweep.json").read_bytes() == manifest
    r = run_sweep(changed, store=store, n_workers=0, force_new=True, durable=False)
    assert (r.n_run, r.n_skipped, r.complete) == (6, 0, True)
    assert not set(before) & {p.name for p in _parts(store)}  # the old parts are gone
    assert sorted(os.listdir(tmp_path)) == ["table.sweep"]  # no temporary siblings left
    rows = read_records(store)
    assert len(rows) == 6
    assert {row["settle_band"] for row in rows} == {0.5}
    assert {row["fingerprint"] for row in rows} == {changed.digest}
    out = export_seek_table(store, tmp_path / "t.csv")
    assert len([ln for ln in out.read_text().splitlines() if not ln.startswith("#")]) == 1 + 6


def test_package_version_is_part_of_the_fingerprint(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import servoshape._version

    store = tmp_path / "s"
    run_sweep(_cfg(), store=store, n_workers=0)
    # the one place the version is defined (servoshape.__version__ re-exports it)
    monkeypatch.setattr(servoshape._version, "__version__", "99.0")
    with pytest.raises(ParameterError, match=r"\(servoshape: '.*' -> '99\.0'\)"):
        run_sweep(_cfg(), store=store, n_workers=0, resume=True)


def test_damaged_part_detected_quarantined_and_recomputed(tmp_path: Path) -> None:
    store = tmp_path / "s"
    cfg = _cfg(grid={"value": [1.0, 2.0, 3.0, 4.0]})
    run_sweep(cfg, store=store, n_workers=0)
    victim = _parts(store)[1]
    data = victim.read_bytes()
    victim.write_bytes(data[: len(data) // 2])  # a truncated Parquet file
    with pytest.raises(ConfigError) as info:
        read_records(store)
    msg = str(info.value)
    assert msg.startswith(f"{victim}: damaged sweep part (unreadable Parquet: ")
    assert "--resume" in msg
    assert "\n" not in msg
    with pytest.raises(ConfigError, match=r"damaged sweep part"):
        load_store(store)
    st = store_status(store)
    assert (st["n_done"], st["n_damaged"], st["damaged"], st["complete"]) == (
        3,
        1,
        [str(victim)],
        False,
    )
    r = run_sweep(cfg, store=store, n_workers=0, resume=True)
    assert (r.n_skipped, r.n_run, r.complete) == (3, 1, True)
    assert len(r.quarantined) == 1
    moved = Path(r.quarantined[0])
    assert moved.parent == store / "quarantine"
    assert moved.name.startswith(victim.name)
    assert moved.read_bytes() == data[: len(data) // 2]
    assert [row["result"] for row in read_records(store)] == [1.0, 2.0, 3.0, 4.0]
    assert store_status(store)["complete"]


def test_foreign_and_wrong_parts_are_damaged(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    run_sweep(_cfg(), store=a, n_workers=0)
    other = _cfg(options={"seconds": 0.001})  # same values, another configuration
    run_sweep(other, store=b, n_workers=0)
    stray = _parts(b)[0]
    shutil.copy(stray, a / "parts" / stray.name)  # copied in from another store
    with pytest.raises(ConfigError, match=r"computed with another configuration"):
        read_records(a)
    assert len(read_records(a, damaged="skip")) == 3
    # a part renamed to another task id
    shutil.copy(_parts(a)[0], a / "parts" / "0123456789abcdef0123.parquet")
    st = store_status(a)
    assert st["n_damaged"] == 2
    r = run_sweep(_cfg(), store=a, n_workers=0, resume=True)
    assert (r.n_skipped, r.n_run, len(r.quarantined)) == (3, 0, 2)
    assert store_status(a)["complete"]


def test_damaged_manifest_reported_and_rewritten_on_resume(tmp_path: Path) -> None:
    store = tmp_path / "s"
    run_sweep(_cfg(), store=store, n_workers=0)
    (store / "sweep.json").write_text('{"format": "servoshape-sweep/2", "na')
    for call in (read_records, store_status, load_store):
        with pytest.raises(ConfigError, match=r"sweep\.json: damaged sweep manifest \(JSONDecode"):
            call(store)
    with pytest.raises(ConfigError, match=r"sweep\.json: damaged sweep manifest"):
        export_seek_table(store, tmp_path / "t.csv")
    # another configuration cannot be checked against a damaged manifest: refused
    with pytest.raises(ConfigError, match=r"parts such as .* another configuration"):
        run_sweep(_cfg(options={"seconds": 0.001}), store=store, n_workers=0, resume=True)
    r = run_sweep(_cfg(), store=store, n_workers=0, resume=True)
    assert (r.n_skipped, r.n_run) == (3, 0)
    assert r.notes == (f"rewrote the damaged {store / 'sweep.json'}",)
    assert store_status(store)["complete"]
    (store / "sweep.json").write_text("[1, 2]")
    with pytest.raises(ConfigError, match=r"damaged sweep manifest \(keys \['format'"):
        read_records(store)


def test_old_store_format_is_refused(tmp_path: Path) -> None:
    store = tmp_path / "s"
    run_sweep(_cfg(), store=store, n_workers=0)
    m = json.loads((store / "sweep.json").read_text())
    (store / "sweep.json").write_text(json.dumps({**m, "format": "servoshape-sweep/1"}))
    with pytest.raises(ConfigError, match=r"records no configuration fingerprint.*--force-new"):
        run_sweep(_cfg(), store=store, n_workers=0, resume=True)
    assert run_sweep(_cfg(), store=store, n_workers=0, force_new=True).n_run == 3


def test_store_paths_that_are_not_stores(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ParameterError, match=r"exists and is not a directory"):
        run_sweep(_cfg(), store=f, n_workers=0)
    d = tmp_path / "home"
    d.mkdir()
    (d / "notes.txt").write_text("mine")
    for force in (False, True):
        with pytest.raises(ParameterError, match=r"non-empty directory that is not a sweep store"):
            run_sweep(_cfg(), store=d, n_workers=0, force_new=force)
    assert [p.name for p in d.iterdir()] == ["notes.txt"]
    with pytest.raises(ParameterError, match=r"store must be a directory path"):
        run_sweep(_cfg(), store="", n_workers=0)


def test_store_without_results_is_reused(tmp_path: Path) -> None:
    store = tmp_path / "s"
    run_sweep(_cfg(), store=store, n_workers=0)
    for p in _parts(store):
        p.unlink()
    # a manifest but no results (e.g. a sweep stopped before its first task): not refused
    assert run_sweep(_cfg(options={"seconds": 0.001}), store=store, n_workers=0).n_run == 3
