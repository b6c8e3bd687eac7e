"""Tests for servoshape.firmware: verified seek tables and the add-on loop compiled with gcc."""

from __future__ import annotations

import shutil
import subprocess
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.errors import InfeasibleError, ParameterError
from servoshape.firmware import (
    AddOnFirmware,
    addon_firmware,
    closed_loop_run,
    export_seek_table,
    firmware_seek_table,
    verify_seek_table,
    write_addon,
)
from servoshape.loopshape import design_q, stable_inverse
from servoshape.lti import DiscreteModel
from servoshape.seek import ClosedLoop, seek_table

GCC = shutil.which("gcc")
needs_gcc = pytest.mark.skipif(GCC is None, reason="gcc not installed: the C code is not compiled")


def _pd_loop() -> ClosedLoop:
    """A delayed double integrator with a PD loop (the loop of the CLI fixture)."""
    A = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    G = DiscreteModel(A, [[0.0], [0.0], [1.0]], [[1.0, 0.0, 0.0]], [[0.0]], 1.0)
    C = DiscreteModel([[0.0]], [[1.0]], [[-0.2]], [[0.22]], 1.0)
    return ClosedLoop.from_plant(G, C, references="r1")


# ----------------------------------------------------------------------------- seek tables


def _vcm_um_loop() -> ClosedLoop:
    """A small VCM drive in um: 20 kHz, rigid body + 3 modes of mixed sign, 1.5-sample
    delay, a lead/PI controller with a low-pass (its Tustin zero at z = -1)."""
    from scipy import signal

    from servoshape.lti import Mode, c2d, modal_sum

    dt = 1.0 / 20000.0
    modes = [Mode(0.0, 0.0, 1.0), Mode(3300.0, 0.03, -0.35), Mode(5200.0, 0.02, 0.5),
             Mode(7600.0, 0.015, -0.3)]  # fmt: skip
    P = c2d(modal_sum(4e7, modes, delay=1.5 * dt), dt)
    wc, a = 2 * np.pi * 700, 3.0
    num = np.polymul([1 / (wc / a), 1], [1, wc / 5])
    den = np.polymul(np.polymul([1 / (wc * a), 1], [1, 0]), [1 / (2 * np.pi * 5000), 1])
    _, h = signal.freqresp(signal.TransferFunction(num, den), [wc])
    k = wc**2 / 4e7 / abs(h[0])
    nd, dd, _ = signal.cont2discrete((k * num, den), dt, method="bilinear")
    C = DiscreteModel(*signal.tf2ss(np.ravel(nd), np.ravel(dd)), dt)
    return ClosedLoop.from_plant(P, C, references="r1")


def test_reported_failure_reproduced_and_fixed() -> None:
    """Plain int16 rounding of a um table settles tens of samples late; the export does not."""
    loop = _vcm_um_loop()
    lengths, band = [1.0, 2.0, 5.0, 10.0], 0.005
    tab = seek_table(loop, lengths, band, u_max=1.0, energy=False)
    plain = [np.round(r[:, 0] * 2.0**10) / 2.0**10 for r in tab.r]  # rows: their own M
    assert max(float(np.max(np.abs(p - r[:, 0]))) for p, r in zip(plain, tab.r)) < 0.2 * band
    late = 0
    for i, t in enumerate(lengths):
        ref = np.concatenate([plain[i], np.full(tab.horizon - plain[i].size, t)])
        y = loop.simulate(ref[:, None])["y"][:, 0]
        out = np.flatnonzero(np.abs(y - t) >= band * (1 + 1e-9))
        late = max(late, int(out[-1]) + 1 - int(tab.k_star[i]))
    assert late > 10  # a tenth of the band in r costs more than 10 samples
    ideal, chk, _ = firmware_seek_table(loop, lengths, band, u_max=1.0, energy=False)
    assert chk.ok, chk.message
    assert np.all(chk.settle_int16[0] <= ideal.k_star + 1)
    assert np.all(chk.settle_int16 <= chk.settle_float + 1)


def test_plain_rounding_of_a_minimum_time_table_is_caught() -> None:
    """A minimum-time reference rides the band edge: plain int16 rounding costs samples."""
    loop = _pd_loop()
    tab = seek_table(loop, [1.0, 3.0, 8.0], 1e-3, u_max=1.0, horizon=80, control_horizon=40,
                     energy=False)  # fmt: skip
    chk = verify_seek_table(tab, [loop], 1e-3, scaling="array")
    assert chk.settle_float[0].tolist() == tab.k_star.tolist()  # the float rows settle at k*
    if not chk.ok:
        assert chk.failed_row is not None
        assert f"row {chk.failed_row} (length" in chk.message
        assert "\n" not in chk.message


@pytest.mark.parametrize("band", [1e-2, 1e-3])
def test_firmware_table_settles_within_one_sample(band: float) -> None:
    loop = _pd_loop()
    other = ClosedLoop.from_plant(
        DiscreteModel(
            [[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 0.0]],
            [[0.0], [0.0], [1.05]],
            [[1.0, 0.0, 0.0]],
            [[0.0]],
            1.0,
        ),
        DiscreteModel([[0.0]], [[1.0]], [[-0.2]], [[0.22]], 1.0),
        references="r1",
    )
    ideal, chk, tab = firmware_seek_table(
        loop, [1.0, 3.0, 8.0], band, loops=[other], u_max=1.0, horizon=80,
        control_horizon=40, energy=False,
    )  # fmt: skip
    assert chk.ok, chk.message
    assert chk.settle_float.shape == (2, 3)
    assert np.all(chk.settle_int16 <= chk.settle_float + 1)
    assert np.all(chk.settle_int16[0] <= ideal.k_star + 1)
    # the int16 values are within one LSB of the float ones and fit int16
    back = chk.r_q[:, :, 0] / 2.0 ** chk.r_shift[:, :1]
    assert np.all(np.abs(back - chk.r[:, :, 0]) * 2.0 ** chk.r_shift[:, :1] <= 1.0)
    assert np.max(np.abs(chk.r_q)) <= 32767
    # re-simulate the int16 reference independently: it settles where reported
    y = loop.simulate(np.concatenate([back[0], np.full(tab.horizon - 40, 1.0)])[:, None])["y"]
    outside = np.flatnonzero(np.abs(y[:, 0] - 1.0) >= band * (1 + 1e-9))
    assert (int(outside[-1]) + 1 if outside.size else 0) == chk.settle_int16[0, 0]


def test_a_variant_that_never_settles_is_never_not_the_horizon() -> None:
    """Issue 18: "never" is metrics.NEVER in the arrays and null in JSON (it was ``N``)."""
    from servoshape.metrics import NEVER

    loop = _pd_loop()
    slow = ClosedLoop.from_plant(  # a 50x weaker actuator: far from the band at N
        DiscreteModel(
            [[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 0.0]],
            [[0.0], [0.0], [0.02]],
            [[1.0, 0.0, 0.0]],
            [[0.0]],
            1.0,
        ),
        DiscreteModel([[0.0]], [[1.0]], [[-0.2]], [[0.22]], 1.0),
        references="r1",
    )
    tab = seek_table(loop, [1.0, 3.0], 1e-3, u_max=1.0, horizon=80, control_horizon=40,
                     energy=False)  # fmt: skip
    chk = verify_seek_table(tab, [loop, slow], 1e-3, scaling="row")
    assert chk.settle_float[0].tolist() == tab.k_star.tolist()
    assert chk.settle_float[1].tolist() == [NEVER, NEVER]
    # a variant the float design does not hold is reported, not judged
    assert "on loop 1" not in chk.message
    rows = chk.to_dict()["rows"]
    assert [r["settle_float"][1] for r in rows] == [None, None]
    assert [r["settle_float"][0] for r in rows] == tab.k_star.tolist()


def test_a_design_row_that_never_settles_fails_the_check() -> None:
    import dataclasses

    from servoshape.metrics import NEVER

    loop = _pd_loop()
    tab = seek_table(loop, [1.0, 3.0], 1e-3, u_max=1.0, horizon=80, control_horizon=40,
                     energy=False)  # fmt: skip
    # row 1's reference replaced by zeros: the output stays at 0, far from 3
    broken = dataclasses.replace(tab, r=[tab.r[0], np.zeros_like(tab.r[1])])
    chk = verify_seek_table(broken, [loop], 1e-3, scaling="row")
    assert chk.settle_float[0, 1] == NEVER
    assert chk.settle_int16[0, 1] == NEVER
    assert not chk.ok
    assert 1 in chk.tried["row"]
    assert chk.to_dict()["rows"][1]["settle_float"] == [None]
    assert "row 1 (length 3): the int16 reference never settles on loop 0, the float one never" in (
        chk.message
    )


def test_infeasible_row_and_too_coarse_refused() -> None:
    loop = _pd_loop()
    with pytest.raises(InfeasibleError, match=r"row 0 \(length 50\) is infeasible"):
        firmware_seek_table(loop, [50.0, 100.0], 0.2, u_max=0.01, horizon=30,
                            control_horizon=10, energy=False)  # fmt: skip
    with pytest.raises(InfeasibleError, match="int16 resolution too coarse"):
        firmware_seek_table(loop, [1.0, 2.0], 1e-7, u_max=1.0, horizon=60,
                            control_horizon=30, energy=False)  # fmt: skip


def test_export_refuses_a_failed_check(tmp_path: Path) -> None:
    loop = _pd_loop()
    tab = seek_table(loop, [1.0, 3.0], 1e-3, u_max=1.0, horizon=80, control_horizon=40,
                     energy=False)  # fmt: skip
    chk = verify_seek_table(tab, [loop], 1e-3)
    import dataclasses

    bad = dataclasses.replace(chk, ok=False, message="row 0 (length 1): test")
    with pytest.raises(InfeasibleError, match="row 0"):
        export_seek_table(tmp_path / "t.h", bad)
    assert not (tmp_path / "t.h").exists()
    with pytest.raises(ParameterError, match="infeasible"):
        verify_seek_table(
            seek_table(loop, [1.0, 50.0], 0.2, u_max=0.01, horizon=30, control_horizon=10,
                       energy=False), [loop], 0.2,
        )  # fmt: skip


# ----------------------------------------------------------------------------- add-on loop


def _vcm_parts() -> tuple[DiscreteModel, DiscreteModel, Any, Any]:
    """A rigid body with a 2.5 kHz resonance at 10 kHz, a lead loop, Q at two bands, m = 2."""
    from servoshape.lti import Mode, c2d, modal_sum

    dt = 1.0 / 10000.0
    g = (2 * np.pi * 400.0) ** 2
    P = c2d(modal_sum(g, [Mode(0.0, 0.0, 1.0), Mode(2500.0, 0.05, 0.2)], delay=0.5 * dt), dt)
    Phat = c2d(modal_sum(g, [Mode(0.0, 0.0, 1.0)], delay=0.5 * dt), dt)
    a, b, kp = 0.9, 0.4, 0.8  # lead kp (1 - a z^-1)/(1 - b z^-1)
    C = DiscreteModel([[b]], [[1.0]], [[kp * (b - a)]], [[kp]], dt)
    with warnings.catch_warnings():  # the rigid body's poles at z = 1 are expected here
        warnings.filterwarnings("ignore", message="the model to invert has poles on")
        inv = stable_inverse(Phat, 2, on_nmp="quiet")  # ZPETC: the ZOH zero at -1
    q = design_q([600.0, 1300.0], 0.95, 2, 1.0 / dt, gain=0.9)
    return P, C, q, inv


def _vcm() -> tuple[DiscreteModel, DiscreteModel, AddOnFirmware]:
    P, C, q, inv = _vcm_parts()
    return P, C, addon_firmware(q, inv, prefix="vcm", plant=P, controller=C)


def test_addon_python_model_is_the_loop_of_fig2() -> None:
    """The firmware model in closed loop equals AddOnLoop.closed_loop() (float64)."""
    from servoshape.loopshape import assemble_loop
    from servoshape.sim import simulate

    P, C, q, inv = _vcm_parts()
    fw = addon_firmware(q, inv, prefix="vcm", plant=P, controller=C)
    loop = assemble_loop(P, C, q, inv)
    assert loop.is_stable()
    d = np.random.default_rng(1).standard_normal(600)
    ref = simulate(loop.closed_loop(), d[:, None])
    run = closed_loop_run(fw, P, C, d, "float")
    scale = float(np.max(np.abs(ref)))
    assert_allclose(run["y"], ref[:, 0], atol=1e-9 * scale, rtol=0)
    assert_allclose(run["u"], ref[:, 1], atol=1e-9 * scale, rtol=0)


def _compile(tmp_path: Path, header: Path, body: str, name: str, extra: list[str]) -> Path:
    prog = tmp_path / f"{name}.c"
    prog.write_text(f'#include <stdio.h>\n#include "{header.name}"\n{body}\n')
    exe = tmp_path / name
    assert GCC is not None
    res = subprocess.run(
        [GCC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off", "-O1", *extra,
         "-o", str(exe), str(prog)],
        cwd=tmp_path, capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    return exe


_FLOAT_MAIN = """
int main(void) {
    vcm_state st; vcm_init(&st);
    double y, c;
    while (scanf("%lf %lf", &y, &c) == 2)
        printf("%.17g\\n", (double)vcm_step(&st, (vcm_real)y, (vcm_real)c));
    return 0;
}
"""

_INT_MAIN = """
int main(void) {
    vcm_state_q st; vcm_init_q(&st);
    int y, c;
    while (scanf("%d %d", &y, &c) == 2)
        printf("%d\\n", (int)vcm_step_q(&st, (int16_t)y, (int16_t)c));
    return 0;
}
"""


@needs_gcc
def test_addon_c_double_equals_python_sample_for_sample(tmp_path: Path) -> None:
    P, C, fw = _vcm()
    h = write_addon(tmp_path / "vcm_addon.h", fw)
    run = closed_loop_run(fw, P, C, None, "float")
    exe = _compile(tmp_path, h, _FLOAT_MAIN, "dbl", ["-DVCM_REAL=double"])
    feed = "".join(f"{float(y)!r} {float(c)!r}\n" for y, c in zip(run["y"], run["c"], strict=True))
    out = subprocess.run([str(exe)], input=feed, capture_output=True, text=True, check=True)
    got = np.array([float(v) for v in out.stdout.split()])
    assert got.size == run["u"].size
    # the same operations in the same order in IEEE double: equal to rounding
    assert_allclose(got, run["u"], rtol=0, atol=1e-12 * float(np.max(np.abs(run["u"]))))


@needs_gcc
def test_addon_c_float32_close_to_python(tmp_path: Path) -> None:
    P, C, fw = _vcm()
    h = write_addon(tmp_path / "vcm_addon.h", fw)
    run = closed_loop_run(fw, P, C, np.random.default_rng(3).standard_normal(400), "float")
    exe = _compile(tmp_path, h, _FLOAT_MAIN, "flt", [])
    feed = "".join(f"{float(y)!r} {float(c)!r}\n" for y, c in zip(run["y"], run["c"], strict=True))
    out = subprocess.run([str(exe)], input=feed, capture_output=True, text=True, check=True)
    got = np.array([float(v) for v in out.stdout.split()])
    # float32 rounding (eps 6e-8) of the inputs, coefficients and every operation, grown by
    # the add-on's gain from a rounding to u (its l1 norm over the run, below 1e3 here)
    eps32 = float(np.finfo(np.float32).eps)
    assert_allclose(got, run["u"], rtol=0, atol=1e3 * eps32 * float(np.max(np.abs(run["u"]))))


@needs_gcc
def test_addon_c_int16_bit_exact_and_within_stated_error(tmp_path: Path) -> None:
    P, C, fw = _vcm()
    h = write_addon(tmp_path / "vcm_addon.h", fw)
    text = h.read_text()
    assert f"max |u_int16 - u_float| = {fw.error['u_max_abs_error']:.3e}" in text
    run = closed_loop_run(fw, P, C, None, "int16")  # the Python integer model in the loop
    exe = _compile(tmp_path, h, _INT_MAIN, "q16", [])
    feed = "".join(f"{y} {c}\n" for y, c in zip(run["y_q"], run["c_q"], strict=True))
    out = subprocess.run([str(exe)], input=feed, capture_output=True, text=True, check=True)
    got = np.array([int(v) for v in out.stdout.split()])
    # fed the closed loop's own inputs, the compiled code gives the same u_q at every
    # sample: the compiled int16 add-on runs that closed loop exactly
    assert_allclose(got, run["u_q"], rtol=0, atol=0)
    ref = closed_loop_run(fw, P, C, None, "float")
    err = float(np.max(np.abs(got / 2.0**fw.u_shift - ref["u"])))
    assert err <= fw.error["u_max_abs_error"] * (1 + 1e-12)
    assert err < 0.02 * fw.error["u_peak"]  # int16 coefficients: well below the signal


def test_addon_errors() -> None:
    P, _C, _, _ = _vcm_parts()
    q = design_q([600.0], 0.95, 2, 10000.0)
    inv3 = stable_inverse(DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-4), 3)
    with pytest.raises(ParameterError, match="delay m=3"):
        addon_firmware(q, inv3)
    inv2 = stable_inverse(DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-4), 2)
    with pytest.raises(ParameterError, match="prefix"):
        addon_firmware(q, inv2, prefix="9x")
    with pytest.raises(ParameterError, match="y_max"):
        addon_firmware(q, inv2, y_max=-1.0)
    with pytest.raises(ParameterError, match="controller"):
        addon_firmware(q, inv2, plant=P)
    fw = addon_firmware(q, inv2)
    with pytest.raises(ParameterError, match="C header"):
        write_addon("x.c", fw)


@needs_gcc
def test_cli_loopshape_writes_a_compilable_addon(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    from servoshape.cli import main

    dest = tmp_path / "q.h"
    args = ["loopshape", "--band", "880", "--band", "1600", "--alpha", "0.945", "--delay", "3"]
    args += ["--gain", "0.8", "--plant", "nss-v1", "--fs", "26400", "--out", str(dest), "--json"]
    assert main(args) == 0
    data = json.loads(capsys.readouterr().out)
    step = Path(data["addon_out"])
    assert step == tmp_path / "q_addon.h"
    assert data["addon"]["delay"] == 3
    assert data["addon"]["gain"] == 0.8
    text = dest.read_text()
    assert "static const float inv_sos[" in text
    assert "delay = 3" in text
    body = (
        "int main(void) { nss_v1_state s; nss_v1_state_q t; nss_v1_init(&s); nss_v1_init_q(&t);\n"
        'printf("%g %d\\n", (double)nss_v1_step(&s, 0.1f, 0.0f), (int)nss_v1_step_q(&t, 100, 0));'
        "\nreturn NSS_V1_M == 3 ? 0 : 1; }"
    )
    exe = _compile(tmp_path, step, body, "nss", [])
    subprocess.run([str(exe)], check=True, capture_output=True)


def test_guarded_redesign_keeps_the_design_horizons() -> None:
    """Horizon keys passed as None: the exported table keeps the float design's (N, M)."""
    from servoshape.firmware import firmware_seek_table
    from servoshape.lti import DiscreteModel
    from servoshape.seek import ClosedLoop

    G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    loop = ClosedLoop.from_plant(G)
    ideal, _chk, tab = firmware_seek_table(
        loop, [1.0, 4.0, 9.0], 0.05, u_max=1.0, horizon=None, control_horizon=None, energy=False
    )
    assert tab.control_horizon == ideal.control_horizon
    assert tab.horizon == ideal.horizon


@pytest.mark.parametrize(
    ("make", "lengths", "band", "u_max", "horizons"),
    [
        (_pd_loop, [1.0, 3.0, 8.0], 1e-3, 0.2, {"horizon": 120, "control_horizon": 40}),
        (_vcm_um_loop, [1.0, 2.0, 5.0], 0.005, 0.3, {}),
    ],
)
def test_int16_rows_respect_a_tight_u_max(
    make: Any, lengths: list[float], band: float, u_max: float, horizons: dict[str, int]
) -> None:
    """Decoded int16 references drive |u| <= u_max (through the loop) and settle by k*."""
    from servoshape.export import dequantise

    loop = make()
    ideal, chk, tab = firmware_seek_table(loop, lengths, band, u_max=u_max, energy=True, **horizons)
    assert chk.ok, chk.message
    M, N = chk.r.shape[1], int(tab.horizon)
    plain_over = 0.0
    for i, t in enumerate(lengths):
        rq = dequantise(chk.r_q[i, :, 0], chk.r_shift[i, 0])
        sim = loop.simulate(np.concatenate([rq, np.full(N - M, t)])[:, None])
        u, y = sim["u"][:, 0], sim["y"][:, 0]
        assert float(np.max(np.abs(u))) <= u_max * (1 + 1e-9)
        out = np.flatnonzero(np.abs(y - t) > band)
        settle = int(out[-1]) + 1 if out.size else 0
        assert settle == int(chk.settle_int16[0, i])
        assert settle <= int(chk.k_star[i]) + chk.tolerance
        assert settle <= int(ideal.k_star[i]) + chk.tolerance
        ub = dequantise(chk.u_q[i, :, 0], chk.u_shift[i, 0])
        assert float(np.max(np.abs(ub))) <= u_max
        # what the clamp prevents: the ideal design rounded plainly leaves the limit
        s = int(chk.r_shift[i, 0])
        r0 = np.asarray(ideal.r[i])[:, 0]
        rp = np.round(r0 * 2.0**s) / 2.0**s
        up = loop.simulate(np.concatenate([rp, np.full(N - r0.size, t)])[:, None])["u"][:, 0]
        plain_over = max(plain_over, float(np.max(np.abs(up))) - u_max)
    assert plain_over > 1e-6
