"""Tests of the built-in plants ``atsumi2022`` and ``diskdemo`` (and the registry)."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
import scipy.linalg as sla
from numpy.testing import assert_allclose
from scipy.optimize import brentq

from servoshape.errors import ParameterError
from servoshape.lti import ContinuousModel, DiscreteModel, c2d, lift
from servoshape.plants import Plant, get_plant, list_plants
from servoshape.plants import atsumi as at
from servoshape.plants import diskdemo as dd

# ---------------------------------------------------------------------------
# helpers (independent of the modules under test)


def _modal_eval(f: np.ndarray, gain: float, table: list[tuple[float, float, float]]) -> np.ndarray:
    """gain * sum k/(s^2 + 2 zeta w s + w^2) evaluated directly, table of (f, k, zeta)."""
    s = 2j * np.pi * np.asarray(f, float)
    out = np.zeros_like(s)
    for fi, k, z in table:
        w = 2 * np.pi * fi
        out += k / (s**2 + 2 * z * w * s + w**2)
    return gain * out


def _diskdemo_eval(f: np.ndarray, f2: float = 1, z2: float = 1, f3: float = 1, z3: float = 1):
    """G(s) of the MATLAB demo evaluated directly from its formula."""
    s = 2j * np.pi * np.asarray(f, float)
    gr = np.exp(-1e-5 * s) * 1e6 / (s * (s + 12.5))
    gf = np.zeros_like(s)
    scales = ((1, 1), (f2, z2), (f3, z3), (1, 1))
    for (a, b, z, fi), (fs, zs) in zip(dd.DISKDEMO_MODES, scales):
        w = 2 * np.pi * fi * fs
        gf += w * (a * s + b * w) / (s**2 + 2 * z * zs * w * s + w**2)
    return gr * gf


def _ctrl(p: Plant, which: str) -> DiscreteModel:
    """The plant's controller (``"C1"``: ``p.controller``) or ``p.extras[which]``."""
    c = p.controller if which == "C1" else p.extras[which]
    assert isinstance(c, DiscreteModel)
    return c


def _closed_loop_A(L: DiscreteModel) -> np.ndarray:
    """A matrix of the negative unity feedback loop around the SISO loop L."""
    return L.A - L.B @ np.linalg.solve(np.eye(1) + L.D, L.C)


def _margins(L: DiscreteModel) -> dict[str, float]:
    """Gain margin (upper), phase-crossover and gain-crossover frequencies of L.

    Dense log grid up to Nyquist, sign changes located, then refined with brentq.
    """
    nyq = 0.5 / L.dt
    f = np.geomspace(1.0, nyq * (1 - 1e-9), 60000)
    h = L.freqresp(f)[:, 0, 0]

    def im(x: float) -> float:
        return float(L.freqresp([x])[0, 0, 0].imag)

    def mag(x: float) -> float:
        return float(abs(L.freqresp([x])[0, 0, 0])) - 1.0

    gms = []
    for i in np.nonzero(np.sign(h.imag[:-1]) != np.sign(h.imag[1:]))[0]:
        if h.real[i] < 0:
            fc = brentq(im, f[i], f[i + 1], xtol=1e-9)
            g = abs(L.freqresp([fc])[0, 0, 0])
            if g < 1:
                gms.append((-20 * math.log10(g), fc))
    gm, f_pc = min(gms)
    m = np.abs(h) - 1
    i = np.nonzero(np.sign(m[:-1]) != np.sign(m[1:]))[0][0]
    f_gc = brentq(mag, f[i], f[i + 1], xtol=1e-9)
    pm = 180 + math.degrees(np.angle(L.freqresp([f_gc])[0, 0, 0]))
    peak_t = float(np.max(np.abs(h / (1 + h))))
    return {"gm": gm, "f_pc": f_pc, "f_gc": f_gc, "pm": pm, "peak_T": 20 * math.log10(peak_t)}


# ---------------------------------------------------------------------------
# registry


@pytest.mark.parametrize("name", ["atsumi2022", "diskdemo"])
def test_registered(name: str) -> None:
    assert name in list_plants()
    p = get_plant(name)
    assert p.name == name
    assert len(p.variant_labels) == p.n_variants
    assert p.variant(0) is p.nominal


# ---------------------------------------------------------------------------
# atsumi2022


def test_atsumi_sampling_and_layout() -> None:
    p = get_plant("atsumi2022")
    assert_allclose(p.dt, 1 / 50400, rtol=1e-15)
    assert_allclose(p.dt, 1.9841e-5, rtol=1e-4)
    assert_allclose(p.input_dt, p.dt / 2, rtol=1e-15)
    assert p.multirate == 2
    assert p.n_variants == 9
    assert p.extras["case_numbers"] == (2, 1, 3, 4, 5, 6, 7, 8, 9)
    assert p.variant_labels[0] == "case 2 (RT, PZT gain nom)"
    assert p.variant_labels[3] == "case 4 (LT, PZT gain +5%)"
    assert p.variant_labels[8] == "case 9 (HT, PZT gain -5%)"
    assert all(v.delay == 0.0 for v in p.variants)
    assert len(p.dual_stage.variants) == 9
    assert p.limits["pzt_stroke"] == 50e-9
    assert p.units["output"] == "m"
    assert_allclose(p.extras["track_pitch"], 5.2697e-8, rtol=0)


def test_atsumi_kp_in_tracks() -> None:
    # hdd-models.md 2.2: Kp_vcm / Tp = 7.206e14 track/s^2 [computed]
    assert_allclose(at.KP_VCM / at.TRACK_PITCH, 7.206e14, rtol=1e-4)


# (case, VCM freq factor, VCM zeta factor, PZT freq factor, PZT zeta factor, PZT gain)
ATSUMI_CASES = [
    (1, 1.04, 0.8, 1.06, 0.8, 1.0),
    (2, 1.0, 1.0, 1.0, 1.0, 1.0),
    (3, 0.96, 1.2, 0.94, 1.2, 1.0),
    (4, 1.04, 0.8, 1.06, 0.8, 1.05),
    (5, 1.0, 1.0, 1.0, 1.0, 1.05),
    (6, 0.96, 1.2, 0.94, 1.2, 1.05),
    (7, 1.04, 0.8, 1.06, 0.8, 0.95),
    (8, 1.0, 1.0, 1.0, 1.0, 0.95),
    (9, 0.96, 1.2, 0.94, 1.2, 0.95),
]
FREQS = np.array([50.0, 800.0, 5300.0, 9600.0, 21000.0, 26300.0, 40200.0, 45000.0])


@pytest.mark.parametrize(("case", "fv", "zv", "fp", "zp", "gp"), ATSUMI_CASES)
def test_atsumi_case_models(
    case: int, fv: float, zv: float, fp: float, zp: float, gp: float
) -> None:
    p = get_plant("atsumi2022")
    idx = p.extras["case_numbers"].index(case)
    assert p.variant_labels[idx].startswith(f"case {case} ")
    # VCM: Kp * sum kappa/(s^2 + 2 zeta w s + w^2), rigid body 1/s^2 first
    vcm = [(f * fv, k, z * zv) for f, k, z in at.VCM_MODES]
    want = _modal_eval(FREQS, 3.7976e7, vcm)
    assert_allclose(p.variants[idx].freqresp(FREQS)[:, 0, 0], want, rtol=1e-9)
    # PZT: DC gain normalised to 1 per temperature, then x gain factor
    pzt = [(f * fp, k, z * zp) for f, k, z in at.PZT_MODES]
    raw_dc = sum(k / (2 * np.pi * f) ** 2 for f, k, _ in pzt)
    want = _modal_eval(FREQS, gp / abs(raw_dc), pzt)
    model = p.dual_stage.variants[idx]
    assert_allclose(model.freqresp(FREQS)[:, 0, 0], want, rtol=1e-9)
    assert_allclose(model.freqresp([0.0])[0, 0, 0].real, gp, rtol=1e-12)


def test_atsumi_pzt_normalisation_reference() -> None:
    # hdd-models.md 2.3: raw DC gain 3.8112e-11, normalisation 2.6238e10 [computed]
    raw = sum(k / (2 * np.pi * f) ** 2 for f, k, _ in at.PZT_MODES)
    assert_allclose(raw, 3.8112e-11, rtol=1e-4)
    assert_allclose(1 / raw, 2.6238e10, rtol=1e-4)


def test_atsumi_bad_case() -> None:
    with pytest.raises(ParameterError, match=r"case must be one of the benchmark cases 1\.\.9"):
        at.atsumi_vcm(10)


def test_atsumi_rro() -> None:
    # hdd-models.md 2.5: std 0.511 nm, p-p 2.81 nm [computed]
    r = get_plant("atsumi2022").extras["rro"]
    assert r.shape == (420,)
    assert_allclose(r.std(), 0.511e-9, rtol=2e-3)
    assert_allclose(np.ptp(r), 2.81e-9, rtol=2e-3)
    assert_allclose(r[0], -4.55709422551563 * 0.5e-10, rtol=1e-14)
    assert_allclose(r[-1], 0.103823829651254 * 0.5e-10, rtol=1e-14)


def test_atsumi_rv_model() -> None:
    f = np.array([0.0, 3.0, 50.0, 250.0, 2000.0, 10000.0])
    s = 2j * np.pi * f
    w2, w1 = 2 * np.pi * 2000, 2 * np.pi * 250
    want = (
        3e-10
        * (s + 2 * np.pi * 50)
        / (s + 2 * np.pi * 3)
        * (s**2 + 2 * 20 * w2 * s + w2**2)
        / (s**2 + 2 * 0.1 * w1 * s + w1**2)
    )
    got = get_plant("atsumi2022").extras["rv_model"].freqresp(f)[:, 0, 0]
    assert_allclose(got, want, rtol=1e-10)


def test_atsumi_fan_table() -> None:
    fan = get_plant("atsumi2022").extras["fan_modes"]
    assert len(fan) == 13
    assert fan[9] == (5850.0, 15.0, 0.04)
    assert fan[-1] == (9200.0, 2.5, 0.07)


def test_atsumi_controllers_shapes() -> None:
    p = get_plant("atsumi2022")
    c = {
        "cd_vcm": p.controller,
        "cd_pzt": p.dual_stage.controller,
        "fm_vcm": p.input_filter,
        "fm_pzt": p.dual_stage.input_filter,
    }
    want = {"cd_vcm": (9, p.dt), "cd_pzt": (5, p.dt), "fm_vcm": (24, p.input_dt)}
    want["fm_pzt"] = (10, p.input_dt)
    for key, (n, dt) in want.items():
        assert c[key].n_states == n
        assert c[key].dt == dt
    # spot values of the published matrices (utils.py of the Python port)
    assert c["cd_vcm"].C[0, 0] == -226.7
    assert c["cd_vcm"].D[0, 0] == 4.037
    assert c["fm_vcm"].A[22, 22] == -1.632
    assert c["fm_vcm"].A[23, 22] == 1.0
    assert c["fm_vcm"].A[2, 2] == 1.739
    assert c["fm_vcm"].B[22, 0] == 0.5
    # the multirate filters pass DC (they only shape the inter-sample input)
    assert_allclose(c["fm_vcm"].dcgain()[0, 0], 1.0, atol=1e-3)
    assert_allclose(c["fm_pzt"].dcgain()[0, 0], 1.0, atol=1e-3)


def _dual_loop(p: Plant, idx: int, pzt_scale: float = 1.0) -> DiscreteModel:
    """Open loop at Ts of the dual-stage benchmark loop (both paths, multirate lifted)."""

    def slow(model: ContinuousModel, filt: DiscreteModel) -> DiscreteModel:
        return lift(filt.series(c2d(model, p.input_dt)), 2)

    assert p.input_filter is not None
    gv = slow(p.variants[idx], p.input_filter)
    gp = slow(p.dual_stage.variants[idx], p.dual_stage.input_filter)
    kv, kp = _ctrl(p, "C1"), p.dual_stage.controller.scale_output(pzt_scale)
    K = DiscreteModel(
        sla.block_diag(kv.A, kp.A),
        np.vstack([kv.B, kp.B]),
        sla.block_diag(kv.C, kp.C),
        np.vstack([kv.D, kp.D]),
        p.dt,
    )
    G = DiscreteModel(
        sla.block_diag(gv.A, gp.A),
        sla.block_diag(gv.B, gp.B),
        np.hstack([gv.C, gp.C]),
        np.hstack([gv.D, gp.D]),
        p.dt,
    )
    return K.series(G)


@pytest.mark.parametrize("idx", range(9))
def test_atsumi_baseline_closed_loop_stable(idx: int) -> None:
    p = get_plant("atsumi2022")
    rho = np.max(np.abs(np.linalg.eigvals(_closed_loop_A(_dual_loop(p, idx)))))
    assert 0.98 < rho < 0.995


def test_atsumi_closed_loop_detects_a_bad_controller() -> None:
    # Sanity of the stability test itself: 4x the PZT controller destabilises the loop.
    p = get_plant("atsumi2022")
    rho = np.max(np.abs(np.linalg.eigvals(_closed_loop_A(_dual_loop(p, 0, pzt_scale=4.0)))))
    assert rho > 1.0


# ---------------------------------------------------------------------------
# diskdemo


def test_diskdemo_layout() -> None:
    p = get_plant("diskdemo")
    assert p.dt == 7e-5
    assert p.input_dt == 7e-5
    assert p.n_variants == 17
    assert p.variant_labels[0] == "nominal"
    assert p.nominal.delay == 1e-5
    assert p.nominal.n_states == 10
    assert isinstance(p.controller, DiscreteModel)
    assert p.controller.n_states == 2
    assert p.extras["C2"].n_states == 4


F_DD = np.array([1.0, 10.0, 70.0, 100.0, 1000.0, 2200.0, 4000.0, 9000.0, 20000.0])


def test_diskdemo_model_matches_formula() -> None:
    got = dd.diskdemo_model().freqresp(F_DD)[:, 0, 0]
    assert_allclose(got, _diskdemo_eval(F_DD), rtol=1e-10)
    # G_f(0) = sum b_i = 0.99995
    assert_allclose(sum(b for _, b, _, _ in dd.DISKDEMO_MODES), 0.99995, rtol=1e-12)


# MATLAB ndgrid([.5 z2, 1.5 z2], [.9 w2, 1.1 w2], [.5 z3, 1.5 z3], [.8 w3, 1.2 w3]): z2 fastest
CORNERS = [
    (1, 0.9, 0.5, 0.8, 0.5),
    (2, 0.9, 1.5, 0.8, 0.5),
    (3, 1.1, 0.5, 0.8, 0.5),
    (5, 0.9, 0.5, 0.8, 1.5),
    (9, 0.9, 0.5, 1.2, 0.5),
    (16, 1.1, 1.5, 1.2, 1.5),
]


@pytest.mark.parametrize(("idx", "f2", "z2", "f3", "z3"), CORNERS)
def test_diskdemo_corner_variants(idx: int, f2: float, z2: float, f3: float, z3: float) -> None:
    p = get_plant("diskdemo")
    got = p.variants[idx].freqresp(F_DD)[:, 0, 0]
    assert_allclose(got, _diskdemo_eval(F_DD, f2, z2, f3, z3), rtol=1e-10)


def test_diskdemo_c1_c2_coefficients() -> None:
    p = get_plant("diskdemo")
    f = np.array([5.0, 100.0, 1000.0, 3000.0, 4000.0, 6000.0])
    zi = np.exp(-2j * np.pi * f * 7e-5)
    c1 = 50 * (1 - 0.963 * zi) ** 2 / ((1 - zi) * (1 + 0.706 * zi))
    assert_allclose(_ctrl(p, "C1").freqresp(f)[:, 0, 0], c1, rtol=1e-12)
    # hdd-models.md 3: C2(z) coefficients, printed to 4 (num) and 5 (den) decimals
    num = [32.0044, -51.0273, 35.1523, -40.0668, 24.0312]
    den = [1.0, -0.63833, -0.57513, 0.23439, -0.02093]
    tf = control.ss2tf(p.extras["C2"].to_control())  # 4th order: polynomials are fine here
    got_num = np.ravel(tf.num[0][0]) / np.ravel(tf.den[0][0])[0]
    got_den = np.ravel(tf.den[0][0]) / np.ravel(tf.den[0][0])[0]
    assert_allclose(got_num, num, atol=6e-5)
    assert_allclose(got_den, den, atol=6e-6)
    # and the frequency response away from the integrator agrees with the rounded numbers
    fz = f[1:]
    zz = zi[1:]
    h = np.polyval(num[::-1], zz) / np.polyval(den[::-1], zz)
    assert_allclose(p.extras["C2"].freqresp(fz)[:, 0, 0], h, rtol=1e-4)


def test_diskdemo_notch_matched() -> None:
    N = get_plant("diskdemo").extras["notch"]
    w0 = 2 * np.pi * 4000
    assert_allclose(N.poles(), [np.exp(-w0 * 7e-5)] * 2, rtol=1e-6)
    assert_allclose(N.dcgain()[0, 0], 1.0, rtol=1e-12)
    # zeros of the matched notch: exp(s_z Ts), s_z = w0(-0.06 +- j sqrt(1 - 0.06^2))
    qz = np.exp(w0 * 7e-5 * complex(-0.06, math.sqrt(1 - 0.06**2)))
    assert abs(N.freqresp([0.0])[0, 0, 0]) > 0.99
    z = N.A - N.B @ N.C / N.D[0, 0]  # zeros = eig(A - B C / D)
    assert_allclose(sorted(np.linalg.eigvals(z), key=np.imag), [qz.conjugate(), qz], rtol=1e-9)


@pytest.mark.parametrize(
    ("ctrl", "gain100", "gm", "f_pc", "f_gc"),
    [
        # hdd-models.md 3 [computed] and the demo text ("only 15 dB", "only 7 dB")
        ("C1", 14.8, 7.1, 2195.0, 340.0),
        ("C2", 20.8, 9.6, 1640.0, 630.0),
    ],
)
def test_diskdemo_loop_numbers(ctrl: str, gain100: float, gm: float, f_pc: float, f_gc: float):
    p = get_plant("diskdemo")
    C = _ctrl(p, ctrl)
    L = C.series(p.discrete(0))
    g100 = 20 * math.log10(abs(L.freqresp([100.0])[0, 0, 0]))
    assert_allclose(g100, gain100, atol=0.06)
    m = _margins(L)
    assert_allclose(m["gm"], gm, atol=0.06)
    assert_allclose(m["f_pc"], f_pc, rtol=2e-3)
    assert_allclose(m["f_gc"], f_gc, rtol=0.02)
    # python-control's margins agree on the gain margin and its frequency
    gm_c, _pm, _sm, wpc, _wgc, _wms = control.stability_margins(L.to_control())
    assert_allclose(20 * math.log10(gm_c), m["gm"], atol=1e-3)
    assert_allclose(wpc / (2 * math.pi), m["f_pc"], rtol=1e-4)
    # closed loop stable
    assert np.max(np.abs(np.linalg.eigvals(_closed_loop_A(L)))) < 1


def test_diskdemo_c2_peak_T() -> None:
    p = get_plant("diskdemo")
    m = _margins(p.extras["C2"].series(p.discrete(0)))
    assert_allclose(m["peak_T"], 3.1, atol=0.1)  # demo spec: about 3 dB


def _step_disturbance_peak(G: DiscreteModel, C: DiscreteModel, n: int = 600) -> float:
    """Peak |y| of feedback(G, C) for a unit step at the plant input (simulated)."""
    xg = np.zeros(G.n_states)
    xc = np.zeros(C.n_states)
    peak = 0.0
    for _ in range(n):
        y = float(G.C[0] @ xg)
        v = float(C.C[0] @ xc + C.D[0, 0] * y)
        xc = C.A @ xc + C.B[:, 0] * y
        xg = G.A @ xg + G.B[:, 0] * (1.0 - v)
        peak = max(peak, abs(y))
    return peak


@pytest.mark.parametrize(("ctrl", "lo", "hi"), [("C1", 0.40, 0.45), ("C2", 0.15, 0.20)])
def test_diskdemo_step_disturbance(ctrl: str, lo: float, hi: float) -> None:
    # demo text: C1 "45 % of track width", C2 "below 20 %"; hdd-models.md 3 says
    # 0.40 / 0.20 [computed]; we get 0.430 / 0.194 (python-control agrees below)
    p = get_plant("diskdemo")
    C = _ctrl(p, ctrl)
    peak = _step_disturbance_peak(p.discrete(0), C)
    assert lo < peak < hi
    cl = control.feedback(p.discrete(0).to_control(), C.to_control())
    _t, y = control.step_response(cl, T=np.arange(600) * 7e-5)
    assert_allclose(peak, np.max(np.abs(y)), rtol=1e-9)


def test_diskdemo_c2_robust_over_corners() -> None:
    p = get_plant("diskdemo")
    for i in range(p.n_variants):
        L = p.extras["C2"].series(p.discrete(i))
        assert np.max(np.abs(np.linalg.eigvals(_closed_loop_A(L)))) < 1, p.variant_labels[i]


def test_plant_list_order_does_not_depend_on_import_order() -> None:
    """A plant module imported first (as a study does) does not move its plant up the list."""
    import subprocess
    import sys

    code = (
        "import servoshape.plants.boettcher2012, servoshape.plants.zhou2005\n"
        "from servoshape.plants import list_plants\nprint(list_plants())"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == str(
        ["nss-v1", "nss-v2-seek", "atsumi2022", "diskdemo", "zhou2005", "boettcher2012"]
    )


@pytest.mark.parametrize(
    ("name", "key", "field"),
    [
        ("atsumi2022", "pzt_variants", ("dual_stage", "variants")),
        ("atsumi2022", "pzt_controller", ("dual_stage", "controller")),
        ("nss-v1", "sectors", ("track_following", "sectors")),
        ("boettcher2012", "sectors", ("track_following", "sectors")),
        ("nss-v1", "discard_s", ("track_following", "discard_s")),
        ("zhou2005", "scaled_model", ("scaled_model",)),
    ],
)
def test_moved_extras_keys_still_read_with_a_deprecation_warning(
    name: str, key: str, field: tuple[str, ...]
) -> None:
    """Keys that became typed fields read through ``extras`` for one release, warned."""
    p = get_plant(name)
    want = p
    for f in field:
        want = getattr(want, f)
    with pytest.warns(DeprecationWarning, match=rf"extras\['{key}'\] is deprecated; read Plant\."):
        got = p.extras[key]
    assert got is want
    with pytest.warns(DeprecationWarning, match=key):
        assert p.extras.get(key) is want
    with pytest.warns(DeprecationWarning, match=key):
        assert key in p.extras
    assert key not in p.to_dict()["extras"]


def test_typed_sub_records() -> None:
    """Single-stage plants have no second path; track following is always described."""
    from servoshape.plants import TrackFollowing

    assert get_plant("nss-v1").dual_stage is None
    assert get_plant("atsumi2022").dual_stage is not None
    assert get_plant("boettcher2012").track_following == TrackFollowing(sectors=180)
    with pytest.raises(ParameterError, match="sectors must be a whole number >= 1; got 0"):
        TrackFollowing(sectors=0)
    with pytest.raises(ParameterError, match="discard_s must be a finite time >= 0"):
        TrackFollowing(discard_s=-1.0)
    d = get_plant("atsumi2022").to_dict()
    assert len(d["dual_stage"]["variants"]) == 9
    assert d["track_following"] == {"sectors": 420, "discard_s": 0.1}
