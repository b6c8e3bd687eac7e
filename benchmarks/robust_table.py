"""Benchmark: seek tables on the drives that were measured, not on their fitted model.

A drive line of two invented drives (rigid body + 3 resonances, 20 kHz, a
0.2-sample input delay; drive B: resonances +3 %, damping x0.8, gain +3 %) is
measured as two noisy FRFs by this script's own numpy code, fitted by
``servoshape plant fit`` (the two drives become the file's variants), given a
lead controller and a seek set-up, and tabulated by ``servoshape seek-table``
twice: nominal (variant 0 only) and ``--robust`` (every variant at once, band
tightened by 20 %).  Every row's stored reference is then played on the *true*
drives A and B by this script's own simulation (exact ZOH of the continuous
model with its fractional delay by ``scipy.linalg.expm``, the controller by
``scipy.signal.cont2discrete``, the loop closed sample by sample) and counted:
does the row settle by the k* its table claims (+1), in the full band?

Rows: per table the share of rows x true drives that settle by the claimed
k* (+1), the median and worst lateness, the mean k* (the margin's cost:
robust vs nominal) and the wall time of the command.  ``--quick`` tabulates
fewer lengths; ``--json`` prints the rows; the full run writes its section of
``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.linalg import expm
from scipy.signal import cont2discrete, tf2ss

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import update_section

from servoshape.cli import main

DT = 5e-5  # s
DELAY = 1e-5  # s
GAIN = 3.7e9  # track / (A s^2)
MODES_A = [(3000.0, 0.02, -0.3), (5500.0, 0.015, 0.5), (7800.0, 0.03, -0.2)]  # Hz, zeta, rho
WC = 2 * np.pi * 400.0  # crossover of the lead controller, rad/s
LEAD_NUM = [WC**2 / GAIN / (WC / 3), WC**2 / GAIN]  # (wc^2/g) (s/(wc/3) + 1)
LEAD_DEN = [1 / (3 * WC), 1.0]
U_MAX, BAND = 1.0, 0.05  # A, track


def drive_b() -> tuple[float, list[tuple[float, float, float]]]:
    """Drive B of the line: resonances +3 %, damping x0.8, gain +3 %."""
    return GAIN * 1.03, [(f * 1.03, z * 0.8, r) for f, z, r in MODES_A]


def frf(gain: float, modes: list[tuple[float, float, float]], f: np.ndarray) -> np.ndarray:
    """``g (1/s^2 + sum rho / (s^2 + 2 zeta w s + w^2)) e^(-s tau)`` at ``f`` (Hz)."""
    s = 2j * np.pi * f
    h = 1 / s**2
    for fr, z, r in modes:
        w = 2 * np.pi * fr
        h = h + r / (s**2 + 2 * z * w * s + w**2)
    return gain * h * np.exp(-s * DELAY)


def write_frf(path: Path, gain: float, modes: list[tuple[float, float, float]], seed: int) -> None:
    """A measured FRF: 1500 log-spaced points, 0.5 % complex noise."""
    rng = np.random.default_rng(seed)
    f = np.geomspace(20.0, 9500.0, 1500)
    h = frf(gain, modes, f)
    h = h * (1 + 0.005 * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)))
    ph = np.degrees(np.unwrap(np.angle(h)))
    rows = "\n".join(f"{a:.8g},{b:.8g},{c:.8g}" for a, b, c in zip(f, 20 * np.log10(abs(h)), ph))
    path.write_text("freq_hz,mag_db,phase_deg\n" + rows + "\n")


def true_plant(gain: float, modes: list[tuple[float, float, float]]) -> tuple[np.ndarray, ...]:
    """Exact ZOH of the continuous drive with its fractional input delay: (A, B, C)."""
    blocks = [(np.array([[0.0, 1.0], [0.0, 0.0]]), 1.0)]
    for fr, z, r in modes:
        w = 2 * np.pi * fr
        blocks.append((np.array([[0.0, 1.0], [-(w**2), -2 * z * w]]), r))
    n = 2 * len(blocks)
    Ac, Bc, Cc = np.zeros((n, n)), np.zeros((n, 1)), np.zeros((1, n))
    for i, (a, r) in enumerate(blocks):
        Ac[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = a
        Bc[2 * i + 1, 0] = 1.0
        Cc[0, 2 * i] = gain * r

    def phi_gamma(t: float) -> tuple[np.ndarray, np.ndarray]:
        big = np.zeros((n + 1, n + 1))
        big[:n, :n], big[:n, n:] = Ac, Bc
        e = expm(big * t)
        return e[:n, :n], e[:n, n:]

    phi, _ = phi_gamma(DT)
    phi_a, g_a = phi_gamma(DT - DELAY)
    _, g_tau = phi_gamma(DELAY)
    # z = [x; u(k-1)]
    A = np.zeros((n + 1, n + 1))
    A[:n, :n], A[:n, n:] = phi, phi_a @ g_tau
    B = np.zeros((n + 1, 1))
    B[:n], B[n, 0] = g_a, 1.0
    C = np.hstack([Cc, np.zeros((1, 1))])
    return A, B, C


def play(plant: tuple[np.ndarray, ...], r1: np.ndarray, lengths: np.ndarray, n: int) -> np.ndarray:
    """Outputs (rows, n) of the true loop for the set points ``r1`` (rows, M), then the length."""
    A, B, C = plant
    num, den, _ = cont2discrete((LEAD_NUM, LEAD_DEN), DT, method="bilinear")
    Ak, Bk, Ck, Dk = tf2ss(np.ravel(num), np.ravel(den))
    rows, M = r1.shape
    x = np.zeros((rows, A.shape[0]))
    xk = np.zeros((rows, Ak.shape[0]))
    y = np.empty((rows, n))
    for k in range(n):
        yk = x @ C[0]
        y[:, k] = yk
        e = (r1[:, k] if k < M else lengths) - yk
        u = xk @ Ck[0] + Dk[0, 0] * e
        xk = xk @ Ak.T + np.outer(e, Bk[:, 0])
        x = x @ A.T + np.outer(u, B[:, 0])
    return y


def settle(y: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """First sample from which every sample stays within the band (n: never)."""
    out = np.abs(y - lengths[:, None]) > BAND * (1 + 1e-9)
    last = np.where(out.any(axis=1), y.shape[1] - np.argmax(out[:, ::-1], axis=1), 0)
    return last


def run_cli(argv: list[str]) -> tuple[int, dict[str, Any], float]:
    buf = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(buf):
        rc = main([*argv, "--json"])
    return rc, json.loads(buf.getvalue() or "{}"), time.perf_counter() - t0


def build_line(work: Path) -> tuple[float, list[tuple[float, float, float]]]:
    """Measure drives A and B as FRFs, ``plant fit`` them into ``work/line.toml`` with a
    controller and a seek set-up; returns drive B's (gain, modes)."""
    gb, mb = drive_b()
    write_frf(work / "a.csv", GAIN, MODES_A, 1)
    write_frf(work / "b.csv", gb, mb, 2)
    line = work / "line.toml"
    rc, fit, _ = run_cli(["plant", "fit", str(work / "a.csv"), str(work / "b.csv"), "--dt",
                          str(DT), "--out", str(line), "--units-in", "A", "--units-out",
                          "track"])  # fmt: skip
    if rc != 0:
        raise SystemExit(f"plant fit failed: {fit}")
    with open(line, "a") as fh:
        fh.write(
            "\n[controller]\n"
            f"continuous = {{num = {LEAD_NUM!r}, den = {LEAD_DEN!r}}}\n"
            'method = "tustin"\n\n[seek]\n'
            f'u_max = {U_MAX}\nsettle_band = {BAND}\nreferences = "r1"\n'
        )
    return gb, mb


def measure(quick: bool) -> list[dict[str, Any]]:
    lengths = "1,3,10,30,100" if quick else "1,2,3,5,8,12,20,30,50,80,120,200"
    work = Path(tempfile.mkdtemp(prefix="robust_table_"))
    cwd = os.getcwd()
    os.chdir(work)
    try:
        gb, mb = build_line(work)
        truth = {"A": true_plant(GAIN, MODES_A), "B": true_plant(gb, mb)}
        rows = []
        for label, extra in (
            ("nominal (variant 0)", []),
            ("--robust (both variants)", ["--robust"]),
        ):
            out = work / f"t{len(rows)}.npz"
            argv = ["seek-table", "--plant", "line.toml", "--lengths", lengths, *extra]
            rc, tab, secs = run_cli([*argv, "--out", str(out)])
            if rc != 0 and not out.exists():  # a failed verification writes nothing: no file
                rc, tab, secs = run_cli(argv)
                rows.append(
                    {"table": label, "status": tab.get("status"), "error": tab.get("error")}
                )
                continue
            with np.load(out) as z:
                L, ks, r1 = z["length"].astype(float), z["k_star"].astype(int), z["r"]
            late = []
            for y_true in truth.values():
                st = settle(play(y_true, r1, L, 3000), L)
                late.append(st - ks)
            lateness = np.concatenate(late)
            rows.append({
                "table": label,
                "status": tab["status"],
                "rows": int(L.size),
                "by_k_star_plus_1": float(np.mean(lateness <= 1)),
                "median_late": float(np.median(np.maximum(lateness, 0))),
                "worst_late": int(np.max(lateness)),
                "mean_k_star": float(np.mean(ks)),
                "seconds": secs,
                "command": " ".join(argv),
            })  # fmt: skip
        return rows
    finally:
        os.chdir(cwd)


COLUMNS = (
    "table", "rows", "rows x true drives settled by claimed k*+1", "median / worst late (samples)",
    "mean k*", "command time",
)  # fmt: skip


def _rows(rows: list[dict[str, Any]]) -> list[list[object]]:
    out: list[list[object]] = []
    for r in rows:
        if "by_k_star_plus_1" not in r:
            out.append([r["table"], "-", f"{r['status']}: {r['error']}", "-", "-", "-"])
            continue
        out.append([
            r["table"], r["rows"], f"{100 * r['by_k_star_plus_1']:.1f} %",
            f"{r['median_late']:g} / {r['worst_late']}", f"{r['mean_k_star']:.1f}",
            f"{r['seconds']:.1f} s",
        ])  # fmt: skip
    return out


def main_cli() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    rows = measure(a.quick)
    if a.json:
        print(json.dumps(rows, indent=1))
        return
    from _results import table

    print(table(_rows(rows), COLUMNS))
    if not a.quick:
        load = os.getloadavg()[0]
        update_section(
            "robust-table",
            "Seek tables on the measured drives, not their model (issue 17.2)",
            _rows(rows),
            "python benchmarks/robust_table.py",
            notes=(
                "Two invented drives of one line (rigid body + 3 modes, 20 kHz, 0.2-sample "
                "delay; B: modes +3 %, damping x0.8, gain +3 %) measured as FRFs with 0.5 % "
                "noise by the script's own numpy code, fitted by `plant fit` (the two drives "
                "become the file's variants), a 400 Hz lead controller, u_max 1 A, band "
                '0.05 track, `references = "r1"`.  Every row\'s stored reference is played '
                "on the true drives A and B by the script's own simulation (exact ZOH with "
                "the fractional delay by scipy.linalg.expm, the controller by "
                "scipy.signal.cont2discrete) and counted in the full band.  "
                f"Commands: {rows[0].get('command', '')} [--robust].  Load average at the "
                f"end of the run: {load:.1f}."
            ),
            columns=COLUMNS,
        )


if __name__ == "__main__":
    main_cli()
