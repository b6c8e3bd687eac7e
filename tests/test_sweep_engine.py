"""Tests of the sweep engine on dask.distributed (local clusters, an unreachable scheduler)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest
from numpy.testing import assert_allclose

from servoshape.errors import ParameterError
from servoshape.sweep import SweepConfig, read_records, run_sweep, run_task, task_kinds

pytest.importorskip("pyarrow")
pytest.importorskip("distributed")

_SEEK = {"plant": "boettcher2012", "settle_band": 0.1, "horizon": 80, "control_horizon": 20}


def _cfg(kind: str = "sleep", grid: Any = None, options: Any = None, **sweep: Any) -> SweepConfig:
    data = {
        "sweep": {"name": "t", "kind": kind, **sweep},
        "grid": {"value": [1.0, 2.0, 3.0]} if grid is None else grid,
        "options": {"seconds": 0.0} if options is None else options,
    }
    return SweepConfig.from_dict(data, source="test.toml")


def test_local_cluster_equals_serial(tmp_path: Path, dask_default_ports_held: object) -> None:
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


@pytest.mark.filterwarnings("ignore:Port .* is already in use:UserWarning")
def test_local_cluster_seek_tasks(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    cfg = _cfg("seek", grid={"distance": [1.0, 3.0]}, options=_SEEK)
    r = run_sweep(cfg, store=tmp_path / "k", n_workers=1, durable=False)
    assert (r.n_run, r.n_failed, r.n_lost, r.scheduler) == (2, 0, 0, "local:1")
    rows = read_records(tmp_path / "k")
    assert {row["worker"].rsplit(":", 1)[1] for row in rows} != {str(os.getpid())}
    for task, row in zip(cfg.tasks(), rows):
        serial = run_task("seek", task.params)
        assert row["feasible"] is serial["feasible"] is True
        for key in ("k_star_used", "settle_samples", "worst_settle_samples", "solver_used"):
            assert row[key] == serial[key]
        assert_allclose(row["energy"], serial["energy"], rtol=1e-9)
        assert_allclose(row["peak_u"], serial["peak_u"], rtol=1e-9)


def test_unreachable_scheduler_leaves_a_store_the_retry_accepts(tmp_path: Path) -> None:
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    store = tmp_path / "s"
    address = f"tcp://127.0.0.1:{port}"
    with pytest.raises(ParameterError) as info:
        run_sweep(_cfg(), store=store, scheduler=address, timeout=1.0)
    msg = str(info.value)
    assert msg.startswith(f"--scheduler {address!r}: cannot connect within 1 s (")
    assert msg.endswith("the store was not changed")
    assert not store.exists()
    with pytest.raises(ParameterError, match=r"no such scheduler file"):
        run_sweep(_cfg(), store=store, scheduler=str(tmp_path / "nope.json"))
    # an existing store is left as it was, and the retry (serial here) accepts it
    store.mkdir()
    with pytest.raises(ParameterError, match=r"cannot connect"):
        run_sweep(_cfg(), store=store, scheduler=address, timeout=1.0)
    assert list(store.iterdir()) == []
    assert run_sweep(_cfg(), store=store, n_workers=0).n_run == 3
