"""SIGINT / SIGTERM end a command within about a second, also while HiGHS runs.

Each test starts a subprocess, waits until it is computing (inside a HiGHS
solve), signals it and checks how it ended: the exit status, one line on
stderr, no traceback, no output file.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")

# a random LP whose dual simplex needs many seconds; the timer signals the process
# 0.5 s into the solve, so the signal can only arrive while HiGHS runs
_SCRIPT = textwrap.dedent(
    """
    import os, signal, sys, threading, time
    import numpy as np
    import scipy.sparse as sp
    from servoshape.seek.solvers.highs import HighsLP

    sig = getattr(signal, sys.argv[1])
    if sys.argv[2] == "raise":
        def handler(signum, frame):
            raise SystemExit(143)
        signal.signal(sig, handler)
    rng = np.random.default_rng(0)
    n = 4000
    G = sp.random(n, n, density=0.01, random_state=1, format="csr")
    lp = HighsLP(G, cost=-rng.random(n), lo=np.full(n, -np.inf), hi=rng.random(n),
                 clo=np.zeros(n), chi=np.full(n, 1e3), check=False,
                 options={"presolve": "off"})
    threading.Timer(0.5, os.kill, (os.getpid(), sig)).start()
    t0 = time.perf_counter()
    try:
        res = lp.solve(work_limit=10**9, ladder=("cold",))
    except KeyboardInterrupt:
        print(f"KeyboardInterrupt in solve after {time.perf_counter() - t0:.2f} s", flush=True)
        sys.exit(130)
    except SystemExit:
        print(f"SystemExit in solve after {time.perf_counter() - t0:.2f} s", flush=True)
        raise
    print("solve ended", res.status, flush=True)
    """
)


@pytest.mark.parametrize(
    ("sig", "mode", "code", "line"),
    [
        ("SIGINT", "default", 130, "KeyboardInterrupt in solve"),
        ("SIGTERM", "raise", 143, "SystemExit in solve"),
        ("SIGTERM", "default", -signal.SIGTERM, None),
    ],
)
def test_a_signal_stops_highs_and_reaches_its_handler(
    tmp_path: Path, sig: str, mode: str, code: int, line: str | None
) -> None:
    """The handler installed before the solve gets the signal as soon as HiGHS stops."""
    script = tmp_path / "lp.py"
    script.write_text(_SCRIPT)
    p = subprocess.run(
        [sys.executable, str(script), sig, mode],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert p.returncode == code, (p.stdout, p.stderr)
    assert "Traceback" not in p.stderr
    if line is not None:
        assert line in p.stdout
        seconds = float(p.stdout.split(" after ")[1].split()[0])
        assert seconds < 0.5 + 2.0  # the timer fires at 0.5 s; the solve alone takes far longer


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
@pytest.mark.parametrize(
    ("sig", "code", "word"),
    [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")],
)
def test_the_cli_exits_on_a_signal_inside_the_solver(
    tmp_path: Path, sig: int, code: int, word: str
) -> None:
    """A 1e5-track table (about 12 CPU s, mostly inside HiGHS): one line, no file."""
    out = tmp_path / "t.h"
    errf = tmp_path / "err.txt"
    with errf.open("w") as fe:
        p = subprocess.Popen(
            [sys.executable, "-c", "from servoshape.cli import run; run()",
             "seek-table", "--plant", "boettcher2012", "--lengths", "100000", "--out", str(out)],
            stdout=subprocess.DEVNULL,
            stderr=fe,
        )  # fmt: skip
    try:
        while p.poll() is None and _cpu_seconds(p.pid) < 4.0:  # imports done, solving
            time.sleep(0.05)
        assert p.poll() is None, "the command ended before the signal"
        cpu0 = _cpu_seconds(p.pid)
        p.send_signal(sig)
        t0 = time.perf_counter()
        _, status, usage = os.wait4(p.pid, 0)
        waited = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
    finally:
        if p.returncode is None:
            p.kill()
            p.wait()
    err = errf.read_text()
    assert p.returncode == code, err
    assert err.strip().splitlines() == [word], err
    # the work after the signal, in CPU seconds: the solve stops at HiGHS's next
    # callback, and the console script ends without the interpreter's teardown
    assert usage.ru_utime + usage.ru_stime - cpu0 < 1.0, (usage, cpu0)
    # wall time from the signal to the exit (about 0.2-0.3 s here, promised <= 1 s): load
    # dependent, so bounded at 3 s -- the CPU-seconds check above is the exact one
    assert waited <= 3.0, waited
    assert not out.exists()
