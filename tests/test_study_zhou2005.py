"""Tests for the zhou2005 study (quick mode): the paper's numbers and the residual ordering."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape._io import to_jsonable
from servoshape.studies import get_study
from servoshape.studies.zhou2005 import _lp_bound, _model


@pytest.fixture(scope="module")
def summary(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("zhou2005")
    return get_study("zhou2005")(out, quick=True), out


def test_paper_numbers(summary: tuple[dict, Path]) -> None:
    s, _ = summary
    assert s["command_samples"] == 279
    assert_allclose(s["command_ms"], 5.58, rtol=1e-12)
    assert (s["m1"], s["n1"]) == (76, 127)
    assert s["optimal_samples"] == 277
    c = s["cases"]
    assert c["time_optimal"]["samples"] == 279
    # residual falls by orders of magnitude: time-optimal > mode 1 > modes 1+2
    r0, r1, r12 = (
        c[k]["residual_pp_tracks"] for k in ("time_optimal", "shaped_mode1", "shaped_modes12")
    )
    assert r0 > 10 * r1 > 0
    assert r1 > 100 * r12
    assert r12 < 0.1 / 10
    assert c["shaped_modes12"]["settle_ms"] < c["time_optimal"]["settle_ms"]
    for k in c:
        assert c[k]["peak_current"] <= 1.0 + 1e-12
        for key in ("samples", "settle_ms", "residual_pp_tracks", "peak_current"):
            assert key in c[k]


def test_outputs_written(summary: tuple[dict, Path]) -> None:
    s, out = summary
    for f in s["figures"]:
        assert (out / f["file"]).read_bytes()[:4] == b"\x89PNG"
    assert {
        "fig08_time_optimal_current.png",
        "fig11_time_optimal_near_target.png",
        "fig12_rect_mode1.png",
        "fig17_rect_modes12.png",
        "fig20_shaped_modes12_near_target.png",
    } <= {f["file"] for f in s["figures"]}
    lines = (out / "time_optimal.csv").read_text().splitlines()
    assert lines[0] == "t_ms,u,velocity,position"
    assert float(lines[1].split(",")[1]) == pytest.approx(
        s["cases"]["time_optimal"]["samples"] * 0 + 0.8439402324294432, rel=1e-9
    )
    assert {
        "method",
        "samples",
        "settle_ms",
        "ratio_to_bound",
        "residual_pp_tracks",
        "worst_settle_ms",
        "worst_residual_pp_tracks",
    } <= set(s["beyond"][0])
    assert s["claims"]
    json.dumps(to_jsonable(s))


def test_lp_bound_small_case() -> None:
    # double integrator: the settle bound is at most the rest-to-rest minimum time (the
    # command may keep moving inside the band) and the LP command really settles there
    from servoshape.lti import DiscreteModel
    from servoshape.profiles import max_distance
    from servoshape.sim import simulate

    G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    m = _model(1.0, G)
    k, u = _lp_bound(m, 50.0, u_max=1.0, v_max=4.0)
    n = next(n for n in range(1, 60) if max_distance(n, 1.0, 4.0) >= 49.9)
    assert n - 3 <= k <= n
    assert np.max(np.abs(u)) <= 1.0 + 1e-7
    y = simulate(m, np.concatenate([u, np.zeros(50)]))
    assert np.max(np.abs(y[k:, 0] - 50.0)) <= 0.1 + 1e-6
    assert np.abs(y[k - 1, 0] - 50.0) > 0.1 - 1e-6 or k == n
    assert np.max(np.abs(y[:, 1])) <= 4.0 + 1e-6
    # one sample less is infeasible: an independent LP (scipy HiGHS) on the Markov parameters
    from scipy.optimize import linprog

    M, N = 120, 240  # inputs and outputs, both far beyond k (k is 17 samples here)
    h = m.markov(N)[:, :, 0]
    idx = np.arange(N)[:, None] - np.arange(M)[None, :]
    Py = np.where(idx >= 0, h[np.maximum(idx, 0), 0], 0.0)
    Pv = np.where(idx >= 0, h[np.maximum(idx, 0), 1], 0.0)
    rows = Py[k - 1 :]
    res = linprog(
        np.zeros(M),
        A_ub=np.vstack([rows, -rows, Pv, -Pv]),
        b_ub=np.concatenate(
            [np.full(len(rows), 50.1), np.full(len(rows), -49.9), np.full(2 * N, 4.0)]
        ),
        bounds=(-1.0, 1.0),
        method="highs",
    )
    assert res.status == 2  # infeasible


def test_metrics_of_a_response_that_never_settles_are_none_and_inf() -> None:
    """Issue 18: never is None in samples and inf in ms (was the record length)."""
    import math

    import numpy as np

    from servoshape.studies.zhou2005 import _metrics

    y = np.zeros((40, 2))
    y[:, 0] = np.linspace(0.0, 2.0, 40)  # passes the target and drifts on
    m = _metrics(y, 10, 1.0, 1e-3, band=0.1)
    assert m["settle_samples"] is None
    assert m["settle_ms"] == math.inf
    y[20:, 0] = 1.0
    assert _metrics(y, 10, 1.0, 1e-3, band=0.1)["settle_samples"] == 18  # 2*18/39 = 0.92
