"""Tests of ``servoshape sweep``: CLI, fingerprints, damaged stores, signals, progress, dask."""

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

import numpy as np
import pytest

from servoshape.cli import main
from servoshape.sweep import load_config, read_records, store_status

pytest.importorskip("pyarrow")
pytest.importorskip("distributed")

PY = sys.executable
_MAIN = "from servoshape.cli import run; run()"  # the console script's entry point
# a signal ends `servoshape sweep` within 1 s (wall time from the signal to the exit: about
# 0.1-0.6 s at load 4 on 2 cores).  Wall time depends on the machine's load, so the test's
# bound is 3 s: it still catches the 5-7 s of a graceful cluster close, and passes on a
# machine busier than the one measured.
_EXIT_S = 3.0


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


def _table_config(tmp_path: Path, band: float, n: int = 5) -> Path:
    return _write(
        tmp_path / "table.toml",
        '[sweep]\nname = "table"\nkind = "profile"\nstore = "table.sweep"\n'
        f"[grid]\ndistance = {{ start = 1, stop = {n}, step = 1 }}\n"
        f"[options]\ntail = 60\nresidual_delay = 5\nsettle_band = {band}\n",
    )


def _one_line(err: str) -> str:
    assert err.count("\n") == 1, err
    assert "Traceback" not in err
    return err.strip()


def test_cli_resume_with_changed_option_refused_force_new_replaces(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = ["sweep", str(_table_config(tmp_path, 0.05)), "--workers", "0", "--no-fsync", "--json"]
    assert main(run) == 0
    capsys.readouterr()
    store = tmp_path / "table.sweep"
    before = sorted(p.name for p in _parts(store))
    changed = ["sweep", str(_table_config(tmp_path, 0.5)), "--workers", "0", "--no-fsync", "--json"]
    assert main([*changed, "--resume"]) == 2
    captured = capsys.readouterr()
    err = _one_line(captured.err)
    assert captured.out == ""
    assert err.startswith(f"error: store {store} was made with another configuration")
    assert "(options.settle_band: 0.05 -> 0.5)" in err
    assert sorted(p.name for p in _parts(store)) == before  # nothing written
    assert main([*changed, "--resume", "--force-new"]) == 2
    assert "exclude each other" in _one_line(capsys.readouterr().err)
    assert main([*changed, "--force-new"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert (data["n_run"], data["complete"]) == (5, True)
    assert not set(before) & {p.name for p in _parts(store)}
    out = tmp_path / "t.csv"
    assert main(["sweep-export", str(store), "--out", str(out), "--json"]) == 0
    exported = json.loads(capsys.readouterr().out)
    assert (exported["rows"], exported["complete"]) == (5, True)
    assert len([ln for ln in out.read_text().splitlines() if not ln.startswith("#")]) == 6


def test_cli_damaged_store(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = ["sweep", str(_table_config(tmp_path, 0.05)), "--workers", "0", "--no-fsync", "--json"]
    assert main(run) == 0
    capsys.readouterr()
    store = tmp_path / "table.sweep"
    victim = _parts(store)[2]
    victim.write_bytes(victim.read_bytes()[:100])  # truncated
    assert main(["sweep-status", str(store), "--json"]) == 0
    st = json.loads(capsys.readouterr().out)
    assert (st["n_done"], st["n_damaged"], st["damaged"]) == (4, 1, [str(victim)])
    out = tmp_path / "t.csv"
    assert main(["sweep-export", str(store), "--out", str(out)]) == 2
    err = _one_line(capsys.readouterr().err)
    assert "is not complete (4 of 5 tasks ok, 0 failed, 1 missing, 1 damaged parts (first" in err
    assert str(victim) in err
    assert not out.exists()
    assert main(["sweep-export", str(store), "--out", str(out), "--partial", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["rows"] == 4
    assert main([*run, "--resume"]) == 0
    captured = capsys.readouterr()
    data = json.loads(captured.out)
    assert (data["n_skipped"], data["n_run"], data["complete"]) == (4, 1, True)
    assert [Path(q).parent for q in data["quarantined"]] == [store / "quarantine"]
    assert _one_line(captured.err).startswith("warning: 1 damaged parts moved to ")
    (store / "sweep.json").write_text("{")
    assert main(["sweep-status", str(store)]) == 2
    err = _one_line(capsys.readouterr().err)
    assert err.startswith(f"error: {store / 'sweep.json'}: damaged sweep manifest (JSONDecodeError")


def test_cli_grid_typo_over_budget(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = _write(
        tmp_path / "typo.toml",
        '[sweep]\nname = "t"\nkind = "profile"\n'
        "[grid]\ndistance = { start = 1, stop = 5000000, step = 1 }\n",  # 5e6 tasks
    )
    assert main(["sweep", str(cfg), "--workers", "0"]) == 2
    err = _one_line(capsys.readouterr().err)
    assert "typo.toml: [grid]: the task count (distance 5e+06) would be 5e+06" in err
    assert not (tmp_path / "t.sweep").exists()
    nan = _write(
        tmp_path / "nan.toml",
        '[sweep]\nname = "n"\nkind = "profile"\n'
        "[grid]\ndistance = { start = 1, stop = nan, num = 3 }\n",
    )
    assert main(["sweep", str(nan), "--workers", "0"]) == 2
    assert "nan.toml: key 'grid.distance.stop': Input should be a finite number" in _one_line(
        capsys.readouterr().err
    )


def test_progress_bar_only_on_a_terminal(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import pty

    cfg = _sleep_config(tmp_path, 3, 0.0)
    run = ["sweep", str(cfg), "--workers", "0", "--no-fsync", "--force-new"]
    # not a terminal: nothing, even with --progress
    assert main([*run, "--progress", "--json"]) == 0
    assert capsys.readouterr().err == ""
    assert main([*run, "--progress"]) == 0
    assert capsys.readouterr().err == ""
    # a terminal with --json: nothing either
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    assert main([*run, "--json"]) == 0
    assert capsys.readouterr().err == ""
    monkeypatch.undo()
    # a real terminal: the bar
    master, slave = pty.openpty()
    try:
        proc = subprocess.run(
            [PY, "-c", _MAIN, *run],
            stdout=subprocess.DEVNULL,
            stderr=slave,
            timeout=120,
            cwd=tmp_path,
            env={**os.environ, "COLUMNS": "100", "TERM": "xterm"},
        )
        os.close(slave)
        text = b""
        with contextlib.suppress(OSError):
            while chunk := os.read(master, 4096):
                text += chunk
    finally:
        os.close(master)
    assert proc.returncode == 0
    assert "sleepy" in text.decode(errors="replace")
    assert "3/3" in text.decode(errors="replace")


def _live_in_group(pgid: int) -> list[str]:
    """The processes of group ``pgid`` still running (zombies, reaped by init, excluded)."""
    live = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError):
            # pid (comm) state ppid pgrp ...: comm may hold spaces, split after its ')'
            fields = stat.read_text().rsplit(")", 1)[1].split()
            if int(fields[2]) == pgid and fields[0] not in ("Z", "X"):
                live.append(stat.parent.name)
    return live


def _signal_and_wait(
    proc: subprocess.Popen[bytes], sig: int, store: Path, n_parts: int
) -> tuple[subprocess.CompletedProcess[bytes], float]:
    """Wait for ``n_parts`` stored parts, signal the process group; (result, seconds to exit)."""
    deadline = time.monotonic() + 120
    while len(_parts(store)) < n_parts:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the sweep stored nothing within 120 s"
        time.sleep(0.01)
    t0 = time.monotonic()
    os.killpg(proc.pid, sig)  # the whole group, as a terminal's Ctrl-C does
    out, err = proc.communicate(timeout=60)
    waited = time.monotonic() - t0
    if sys.platform.startswith("linux"):  # no worker outlives the sweep (they are killed)
        until = time.monotonic() + 5  # a SIGKILLed worker is gone once the kernel reaps it
        while _live_in_group(proc.pid) and time.monotonic() < until:
            time.sleep(0.01)
        assert not _live_in_group(proc.pid)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err), waited


def _interrupt_run(
    tmp_path: Path, sig: int, workers: int, n: int, seconds: float
) -> tuple[subprocess.CompletedProcess[bytes], Path, Path, float]:
    cfg = _sleep_config(tmp_path, n, seconds)
    store = tmp_path / "sleepy.sweep"
    proc = subprocess.Popen(
        [PY, "-c", _MAIN, "sweep", str(cfg), "--workers", str(workers), "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        cwd=tmp_path,
    )
    try:
        res, waited = _signal_and_wait(proc, sig, store, 2)
    finally:
        _kill_group(proc)
    return res, cfg, store, waited


def _resume_redoes_nothing(
    tmp_path: Path, cfg: Path, store: Path, n: int, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--resume`` runs exactly the tasks not stored; every task ends stored once."""
    done = {p.stem for p in _parts(store)}
    assert main(["sweep", str(cfg), "--workers", "0", "--resume", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert (data["n_skipped"], data["n_run"], data["complete"]) == (len(done), n - len(done), True)
    rows = read_records(store, dedupe=False)
    assert sorted(r["result"] for r in rows) == [float(v) for v in range(n)]  # nothing lost
    starts = Counter(p.name.split(".")[0] for p in (tmp_path / "trace").glob("*.start"))
    assert all(starts[t] == 1 for t in done)  # nothing stored was run again


def _check_interrupted(res: subprocess.CompletedProcess[bytes], sig: int, store: Path) -> int:
    name = signal.Signals(sig).name
    assert res.returncode == 128 + sig, res.stderr
    assert res.stdout == b""
    err = _one_line(res.stderr.decode())
    stored = len(_parts(store))
    assert err.startswith(f"interrupted by {name}: {stored} of ")
    assert err.endswith("--resume` finishes it")
    assert not list((store / "parts").glob(".*"))  # no half-written part
    assert not (store / ".lock").exists()
    assert store_status(store)["n_done"] == stored
    return stored


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupt_serial_then_resume(
    tmp_path: Path, sig: int, capsys: pytest.CaptureFixture[str]
) -> None:
    res, cfg, store, waited = _interrupt_run(tmp_path, sig, 0, 8, 0.15)
    stored = _check_interrupted(res, sig, store)
    assert waited <= _EXIT_S, f"{waited:.2f} s from the signal to the exit"
    assert stored < 8
    _resume_redoes_nothing(tmp_path, cfg, store, 8, capsys)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_ctrl_c_on_a_local_cluster_prints_one_line(
    tmp_path: Path, sig: int, capsys: pytest.CaptureFixture[str], dask_default_ports_held: object
) -> None:
    # tasks of 1 s: the signal arrives while both workers are inside a task, which is
    # not waited for (the workers are killed; a resume runs it again).  Six tasks: the
    # signal comes at the second stored part, seconds before the last could be stored,
    # and the serial resume sleeps through at most four (ten took about 8 s more)
    res, cfg, store, waited = _interrupt_run(tmp_path, sig, 2, 6, 1.0)
    stored = _check_interrupted(res, sig, store)  # no worker tracebacks
    assert stored < 6
    assert waited <= _EXIT_S, f"{waited:.2f} s from the signal to the exit"
    _resume_redoes_nothing(tmp_path, cfg, store, 6, capsys)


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


def test_cli_seek_kind_serial_matches_library(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from numpy.testing import assert_allclose

    from servoshape.plants import get_plant
    from servoshape.seek import ClosedLoop, seek

    cfg = _write(
        tmp_path / "seek.toml",
        '[sweep]\nname = "sk"\nkind = "seek"\nstore = "sk.sweep"\n'
        '[grid]\nplant = ["boettcher2012", "zhou2005"]\ndistance = [1.0, 3.0]\n'
        "[options]\nsettle_band = 0.1\nhorizon = 100\ncontrol_horizon = 40\n",
    )
    argv = ["sweep", str(cfg), "--workers", "0", "--no-fsync", "--no-progress", "--json"]
    assert main(argv) == 0
    data = json.loads(capsys.readouterr().out)
    assert (data["n_run"], data["n_failed"], data["scheduler"]) == (4, 0, "serial")
    rows = read_records(tmp_path / "sk.sweep")
    assert [(r["plant"], r["distance"]) for r in rows] == [
        ("boettcher2012", 1.0),
        ("boettcher2012", 3.0),
        ("zhou2005", 1.0),
        ("zhou2005", 3.0),
    ]
    for row in rows:
        plant = get_plant(row["plant"])
        G = plant.discrete(0, dt=plant.dt)
        ctrl = plant.controller  # boettcher2012: closed loop; zhou2005: open loop
        loop = (
            ClosedLoop.from_plant(G)
            if ctrl is None
            else ClosedLoop.from_plant(G, ctrl, references="r1")
        )
        ref = seek(
            loop,
            row["distance"],
            0.1,
            u_max=plant.limits["u_max"],
            horizon=100,
            control_horizon=40,
        )
        assert row["status"] == "ok"
        assert row["feasible"] is ref.feasible is True
        assert (row["k_star_used"], row["settle_samples"]) == (ref.k_star, ref.settle_samples)
        assert row["worst_settle_samples"] == ref.worst_settle_samples
        assert_allclose(row["energy"], ref.energy, rtol=1e-9)
        assert_allclose(row["peak_u"], np.max(np.abs(ref.u)), rtol=1e-9)
        assert_allclose(row["settle_ms"], ref.settle_samples * plant.dt * 1e3, rtol=1e-12)
        assert row["solver_used"] == ref.solver
        assert (row["horizon_used"], row["control_horizon_used"]) == (100, 40)


def test_cli_loopshape_kind_serial_matches_library(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from numpy.testing import assert_allclose

    from servoshape.loopshape import assemble_loop, design_q, robust_stability
    from servoshape.plants import get_plant
    from servoshape.studies import chen2013

    cfg = _write(
        tmp_path / "ls.toml",
        '[sweep]\nname = "ls"\nkind = "loopshape"\n'
        '[grid]\nb0 = ["1", "1+z^-1"]\nbandpass = [0.945]\n'
        "[options]\nbands = [880, 1600]\nalpha = 0.945\ndelay = 3\ngain = 0.8\n",
    )
    store = tmp_path / "ls.sweep"
    argv = ["sweep", str(cfg), "--workers", "0", "--out", str(store), "--no-progress", "--json"]
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["n_run"] == 2
    rows = read_records(store)
    P, C = chen2013.notched_plant(), chen2013.baseline_controller()
    cases = [chen2013.notched_plant(v, g) for v, g in get_plant("nss-v1").cases()]
    for row in rows:
        assert row["bands"] == "[880.0,1600.0]"  # list parameters: canonical JSON text
        q = design_q([880.0, 1600.0], 0.945, 3, 1 / P.dt, b0=row["b0"], bandpass=0.945, gain=0.8)
        loop = assemble_loop(P, C, q, chen2013.hdd_inverse(3))
        rc = robust_stability(loop, cases)
        wb = loop.waterbed()
        got = json.loads(row["attenuation_db"])
        assert_allclose(got, wb["attenuation_db_at_bands"], atol=1e-8)
        assert_allclose(row["max_amplification_db"], q.max_amplification_db(), rtol=1e-12)
        assert_allclose(row["max_s_db"], wb["max_s_db"], rtol=1e-12)
        assert row["stable"] is loop.is_stable()
        assert row["robust_all_variants"] is rc.all_stable
        assert_allclose(row["worst_pole_radius"], np.max(rc.max_pole_radius), rtol=1e-12)


def test_cli_new_kind_config_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = _write(
        tmp_path / "bad_seek.toml",
        '[sweep]\nname = "b"\nkind = "seek"\n[grid]\ndistance = [1.0]\n'
        "[options]\nsettle_band = 0.1\nsettle = 3\n",
    )
    assert main(["sweep", str(bad), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert "bad_seek.toml: [options] key 'settle': not a parameter of kind 'seek'" in err
    assert err.count("\n") == 1
    ls = _write(
        tmp_path / "bad_ls.toml",
        '[sweep]\nname = "b"\nkind = "loopshape"\n[grid]\nalpha = [0.9, 1.0]\n',
    )
    assert main(["sweep", str(ls), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert "bad_ls.toml: [grid] key 'alpha' at grid point {'alpha': 1.0}" in err
    assert "less than 1" in err


def _kill_group(proc: subprocess.Popen[bytes]) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


def test_sigkill_then_resume_loses_and_redoes_nothing(tmp_path: Path) -> None:
    n = 8  # the kill comes at the third stored part of 8 (0.4 s each on two workers)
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
    # only tasks not yet stored at the kill ran again, once (how many depends on how far
    # the client, busy storing results, lagged behind the workers when it was killed)
    assert all(starts[t] <= 2 for t in set(ids) - done_before)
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


def test_ctrl_c_cancels_the_backlog_and_the_message_counts_what_is_stored(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # short tasks: the workers finish far ahead of the parts being stored, so a Ctrl-C
    # that stored the whole backlog would end with every task stored (and much later:
    # seconds for 400 parts; the signal comes at the fifth).  The serial resume stores
    # the rest (1000 tasks took about 6 s more)
    n = 400
    cfg = _write(
        tmp_path / "sleepy.toml",
        f'[sweep]\nname = "sleepy"\nkind = "sleep"\nstore = "sleepy.sweep"\n'
        f"[grid]\nvalue = {{ start = 0, stop = {n - 1}, step = 1 }}\n"
        "[options]\nseconds = 0.001\n",
    )
    store = tmp_path / "sleepy.sweep"
    proc = subprocess.Popen(
        [PY, "-c", _MAIN, "sweep", str(cfg), "--workers", "2", "--no-fsync"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        cwd=tmp_path,
    )
    try:
        res, waited = _signal_and_wait(proc, signal.SIGINT, store, 5)
    finally:
        _kill_group(proc)
    stored = _check_interrupted(res, signal.SIGINT, store)  # the count is what is stored
    assert 5 <= stored < n  # the tasks not stored by the signal were cancelled
    assert waited <= _EXIT_S, f"{waited:.2f} s from the signal to the exit"
    assert main(["sweep", str(cfg), "--workers", "0", "--resume", "--json", "--no-fsync"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert (data["n_skipped"], data["n_run"], data["complete"]) == (stored, n - stored, True)


@pytest.mark.parametrize(
    ("n_stored", "expected"),
    [
        (3, "interrupted by SIGINT: 3 of 8 tasks stored in {store}; `servoshape sweep"),
        (8, "interrupted by SIGINT: all 8 tasks stored in {store}; the sweep is complete"),
    ],
)
def test_interrupt_message_says_whether_a_resume_is_needed(
    n_stored: int,
    expected: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import servoshape.sweep as sweep_mod
    from servoshape.sweep import SweepInterrupted

    cfg = _sleep_config(tmp_path, 8, 0.0)
    store = tmp_path / "sleepy.sweep"

    def interrupted(*args: object, **kwargs: object) -> None:
        raise SweepInterrupted(signal.SIGINT, store, n_stored, 8)

    monkeypatch.setattr(sweep_mod, "run_sweep", interrupted)
    assert main(["sweep", str(cfg), "--workers", "0"]) == 130
    err = _one_line(capsys.readouterr().err)
    assert err.startswith(expected.format(store=store)), err
    assert ("--resume" in err) == (n_stored < 8)
