"""Benchmark: the user's drive -- a long seek and a 1..2000 table on a fitted plant file.

The drive line of ``benchmarks/robust_table.py`` (two invented drives measured
as noisy FRFs, fitted by ``servoshape plant fit``, a lead controller and a seek
set-up appended) is given to the command line as a user would:

* ``servoshape seek --plant line.toml --target 20000 --min-time`` (issue 19.3:
  <= 10 CPU s), beside the same seek with ``--control-horizon 1000`` (the
  dense formulation at a fixed long horizon, the path the issue timed);
* ``servoshape seek-table --plant line.toml --lengths 1:2000`` (<= 60 s),
  beside ``seek_table(formulation="dense")`` on the same loop and lengths.

Each cell is a fresh subprocess: wall time, CPU time (user + system of the
child) and peak RSS, with the load average beside them (CPU time is what
the machine's load does not inflate).  ``--json`` prints the rows.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import robust_table as rt
from _results import update_section

COLUMNS = ("what", "size", "ours", "anchor", "anchor result", "ratio (anchor/ours)", "check")

_DENSE_TABLE = """
import json, sys
import numpy as np
from servoshape.plants import resolve_plant
from servoshape.seek import plant_seek_setup, seek_table
p = resolve_plant(sys.argv[1])
setup = plant_seek_setup(p)
tab = seek_table(setup.loops[0], np.arange(1.0, 2001.0), p.seek_defaults.settle_band,
                 formulation="dense", **{k: v for k, v in setup.options.items() if k == "u_max"})
print(json.dumps({"k_max": int(tab.k_star.max()), "certified": int(np.sum(tab.minimal))}))
"""


def _child(argv: list[str], timeout: float) -> dict[str, Any]:
    """Run ``argv``; wall, CPU and peak RSS of the child, its JSON (last line) if any."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    try:
        p = subprocess.run(argv, capture_output=True, text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        return {"timeout": timeout}
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    out: dict[str, Any] = {"rc": p.returncode, "wall": wall, "cpu": cpu}
    out["rss_mib"] = after.ru_maxrss / 1024  # the largest child so far
    text = p.stdout.strip()
    try:
        out["json"] = (
            json.loads(text) if text.startswith("{") else json.loads(text.splitlines()[-1])
        )
    except (json.JSONDecodeError, IndexError):
        out["error"] = (p.stderr or text)[-300:]
    return out


def _cell(d: dict[str, Any]) -> str:
    if "timeout" in d:
        return f"> {d['timeout']:.0f} s (stopped)"
    if d.get("rc"):
        return f"exit {d['rc']}: {d.get('error', '')[:80]}"
    return f"{d['wall']:.1f} s wall, {d['cpu']:.1f} CPU s"


def measure(timeout: float) -> list[list[object]]:
    work = Path(tempfile.mkdtemp(prefix="user_drive_"))
    cwd = os.getcwd()
    os.chdir(work)
    try:
        rt.build_line(work)
        cli = [str(Path(sys.executable).parent / "servoshape")]
        seek = _child([*cli, "seek", "--plant", "line.toml", "--target", "20000", "--min-time",
                       "--json"], timeout)  # fmt: skip
        seek_d = _child([*cli, "seek", "--plant", "line.toml", "--target", "20000", "--min-time",
                         "--control-horizon", "1000", "--json"], timeout)  # fmt: skip
        tab = _child([*cli, "seek-table", "--plant", "line.toml", "--lengths", "1:2000",
                      "--json"], timeout)  # fmt: skip
        tab_d = _child([sys.executable, "-c", _DENSE_TABLE, "line.toml"], timeout)
    finally:
        os.chdir(cwd)
    s, sd = seek.get("json", {}), seek_d.get("json", {})
    t, td = tab.get("json", {}), tab_d.get("json", {})

    def ratio(a: dict[str, Any], b: dict[str, Any]) -> str:
        if "timeout" in b and "cpu" in a:
            return f"> {b['timeout'] / max(a['wall'], 1e-9):.1f}x (wall)"
        if "cpu" in a and "cpu" in b and not a.get("rc") and not b.get("rc"):
            return f"{b['cpu'] / a['cpu']:.2f}x (CPU)"
        return "-"

    k_t = max(t.get("k_star") or [0])
    return [
        [
            "seek 20000 tracks, fitted plant file + controller, min time (target <= 10 CPU s)",
            f"M={s.get('control_horizon')}, N={s.get('horizon')}, {s.get('formulation')}",
            _cell(seek),
            "the same seek at --control-horizon 1000 (dense, fixed long horizon)",
            _cell(seek_d) + (f", k*={sd.get('k_star')}" if sd else ""),
            ratio(seek, seek_d),
            f"k*={s.get('k_star')}, minimal {s.get('k_star_minimal')}; {s.get('claim', '')}",
        ],
        [
            "seek table 1..2000 tracks, fitted plant file + controller (target <= 60 s)",
            f"2000 lengths, M={t.get('control_horizon')}",
            _cell(tab),
            "seek_table(formulation='dense') on the same loop and lengths",
            _cell(tab_d) + (f", k*max={td.get('k_max')}" if td else ""),
            ratio(tab, tab_d),
            f"{t.get('certified')} / 2000 certified minimal, k*max={k_t}",
        ],
    ]


def main_cli() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per cell")
    a = ap.parse_args()
    load0 = os.getloadavg()[0]
    rows = measure(a.timeout)
    load1 = os.getloadavg()[0]
    if a.json:
        print(json.dumps(rows, indent=1))
        return
    from _results import table

    print(table(rows, COLUMNS))
    update_section(
        "user-drive",
        "The user's drive: a 20000-track seek and a 1..2000 table on a fitted plant file",
        rows,
        "python benchmarks/user_drive.py",
        notes=(
            "The fitted two-drive line of benchmarks/robust_table.py (plant fit of two noisy "
            "FRFs, a 400 Hz lead controller, u_max 1 A, band 0.05 track).  Each cell is a "
            "fresh subprocess; CPU = user + system time of the child.  Load average "
            f"{load0:.1f} at the start, {load1:.1f} at the end of the run (2 cores): wall "
            "times above the CPU times are the load's."
        ),
        columns=COLUMNS,
    )


if __name__ == "__main__":
    main_cli()
