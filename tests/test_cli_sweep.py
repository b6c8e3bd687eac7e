"""Tests of ``servoshape sweep``: CLI, SIGKILL + resume, an external dask scheduler."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from servoshape.cli import main
from servoshape.sweep import load_config, read_records

pytest.importorskip("pyarrow")
pytest.importorskip("distributed")

PY = sys.executable
_MAIN = "import sys; from servoshape.cli import main; sys.exit(main(sys.argv[1:]))"


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _sleep_config(tmp_path: Path, n: int, seconds: float) -> Path:
    return _write(
        tmp_path / "sleepy.toml",
        f'[sweep]\nname = "sleepy"\nkind = "sleep"\nstore = "sleepy.sweep"\n'
        f"[grid]\nvalue = {{ start = 0, stop = {n - 1}, step = 1 }}\n"
        f'[options]\nseconds = {seconds}\ntrace_dir = "{tmp_path / "trace"}"\n',
    )


def _parts(store: Path) -> list[Path]:
    d = store / "parts"
    return sorted(d.glob("*.parquet")) if d.is_dir() else []


def test_cli_sweep_json_and_resume_rule(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = _write(
        tmp_path / "v.toml",
        '[sweep]\nname = "v"\nkind = "simulate"\n'
        "[grid]\nvariant = [0, 1]\n[options]\nwidth = 10\nn_samples = 300\n",
    )
    store = tmp_path / "out"
    argv = ["sweep", str(cfg), "--workers", "0", "--out", str(store), "--json"]
    assert main(argv) == 0
    data = json.loads(capsys.readouterr().out)
    assert (data["n_tasks"], data["n_run"], data["complete"]) == (2, 2, True)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: store ")
    assert "pass --resume" in err
    assert err.count("\n") == 1
    assert main([*argv, "--resume"]) == 0
    assert json.loads(capsys.readouterr().out)["n_skipped"] == 2
    assert main(["sweep-status", str(store), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["n_done"] == 2


def test_cli_sweep_config_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = _write(tmp_path / "bad.toml", '[sweep]\nname = "b"\nkind = "simulate"\nwidht = 3\n')
    assert main(["sweep", str(cfg), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert "bad.toml: key 'sweep.widht': Extra inputs are not permitted" in err
    assert main(["sweep", str(tmp_path / "none.toml")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["sweep", str(cfg), "--workers", "-1"]) == 2
    assert "--workers must be >= 0" in capsys.readouterr().err
    opts = _write(tmp_path / "opts.toml", "[sweep]\nworkrs = 1\n")
    assert main(["sweep", str(cfg), "--config", str(opts)]) == 2
    assert "key 'workrs'" in capsys.readouterr().err


def test_cli_seek_table_example_and_export(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    example = Path(__file__).parents[1] / "examples" / "sweep_seek_table.toml"
    assert load_config(example).n_tasks == 1000  # the shipped example validates
    text = example.read_text().replace("stop = 1000", "stop = 12")
    cfg = _write(tmp_path / "st.toml", text)
    assert main(["sweep", str(cfg), "--workers", "0", "--no-fsync", "--json"]) == 0
    capsys.readouterr()
    store = tmp_path / "seek_table.sweep"
    out = tmp_path / "table.csv"
    assert main(["sweep-export", str(store), "--out", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["rows"] == 12
    rows = [r for r in out.read_text().splitlines() if not r.startswith("#")]
    assert len(rows) == 13
    assert [r.split(",")[1] for r in rows[1:]] == [f"{d}.0" for d in range(1, 13)]


def _kill_group(proc: subprocess.Popen[bytes]) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


def test_sigkill_then_resume_loses_and_redoes_nothing(tmp_path: Path) -> None:
    n = 12
    cfg = _sleep_config(tmp_path, n, 0.4)
    store = tmp_path / "sleepy.sweep"
    log = (tmp_path / "run1.log").open("wb")
    proc = subprocess.Popen(
        [PY, "-c", _MAIN, "sweep", str(cfg), "--workers", "2", "--no-progress"],
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,  # its own process group: the kill takes the workers too
        cwd=tmp_path,
    )
    try:
        deadline = time.monotonic() + 60
        while len(_parts(store)) < 3:
            assert proc.poll() is None, (tmp_path / "run1.log").read_text()
            assert time.monotonic() < deadline, "the sweep stored nothing within 60 s"
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        _kill_group(proc)
        log.close()
    assert proc.returncode == -signal.SIGKILL
    before = {p.name: p.stat().st_mtime_ns for p in _parts(store)}
    done_before = {p.stem for p in _parts(store)}
    assert 3 <= len(done_before) < n, "kill the sweep mid-run"
    assert (store / ".lock").exists()  # the killed sweep could not clean up

    assert main(["sweep", str(cfg), "--workers", "1", "--resume", "--json", "--no-progress"]) == 0
    rows = read_records(store, dedupe=False)
    ids = [r["task_id"] for r in rows]
    assert len(ids) == n
    assert len(set(ids)) == n
    assert sorted(r["result"] for r in rows) == [float(v) for v in range(n)]
    assert {r["status"] for r in rows} == {"ok"}
    # finished tasks were neither recomputed nor rewritten
    starts = Counter(p.name.split(".")[0] for p in (tmp_path / "trace").glob("*.start"))
    assert set(starts) == set(ids)
    assert all(starts[t] == 1 for t in done_before)
    assert {p.name: p.stat().st_mtime_ns for p in _parts(store) if p.name in before} == before
    # only tasks that were running at the kill ran twice (at most one per worker)
    assert sum(c - 1 for c in starts.values()) <= 2
    assert not (store / ".lock").exists()


def test_external_scheduler_and_worker(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sched_file = tmp_path / "scheduler.json"
    bindir = Path(PY).parent
    dask = str(bindir / "dask") if (bindir / "dask").exists() else None
    base = [dask] if dask else [PY, "-m", "distributed.cli.dask_scheduler"]
    sched_cmd = [
        *([*base, "scheduler"] if dask else base),
        "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
        "--scheduler-file", str(sched_file),
    ]  # fmt: skip
    worker_cmd = [
        *([dask, "worker"] if dask else [PY, "-m", "distributed.cli.dask_worker"]),
        "--scheduler-file", str(sched_file), "--nthreads", "1", "--nworkers", "1",
        "--no-dashboard", "--local-directory", str(tmp_path / "wd"), "--name", "ext-worker",
    ]  # fmt: skip
    logs = [(tmp_path / f"{n}.log").open("wb") for n in ("sched", "worker")]
    procs: list[subprocess.Popen[bytes]] = []
    try:
        procs.append(
            subprocess.Popen(sched_cmd, stdout=logs[0], stderr=subprocess.STDOUT, cwd=tmp_path)
        )
        deadline = time.monotonic() + 60
        while not sched_file.exists():
            assert procs[0].poll() is None, (tmp_path / "sched.log").read_text()
            assert time.monotonic() < deadline, "the scheduler did not start within 60 s"
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        procs.append(
            subprocess.Popen(worker_cmd, stdout=logs[1], stderr=subprocess.STDOUT, cwd=tmp_path)
        )
        cfg = _write(
            tmp_path / "ext.toml",
            '[sweep]\nname = "ext"\nkind = "simulate"\n'
            "[grid]\nvariant = [0, 3]\nwidth = [10, 20]\n[options]\nn_samples = 400\n",
        )
        store = tmp_path / "ext.sweep"
        argv = ["sweep", str(cfg), "--scheduler", address, "--json", "--no-progress"]
        assert main([*argv, "--out", str(store)]) == 0
        data = json.loads(capsys.readouterr().out)
        assert (data["n_run"], data["scheduler"]) == (4, address)
        rows = read_records(store)
        worker_pids = {r["worker"].rsplit(":", 1)[1] for r in rows}
        assert str(os.getpid()) not in worker_pids  # computed by the external worker
        # a scheduler file works as the address too
        assert main([*argv[:3], str(sched_file), *argv[4:], "--out", str(tmp_path / "b")]) == 0
        assert json.loads(capsys.readouterr().out)["n_run"] == 4
    finally:
        for proc in reversed(procs):
            proc.terminate()
        for proc in reversed(procs):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)
        for fh in logs:
            fh.close()
