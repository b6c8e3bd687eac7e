"""Tests for servoshape.export: CSV/NPZ/JSON round trips and a C header compiled with gcc."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.errors import ParameterError
from servoshape.export import dequantise, export_arrays, quantise_int16, to_c_header


@pytest.fixture
def data(rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {
        "u": rng.uniform(-1, 1, 37),
        "taps": rng.uniform(0, 0.2, 9),
        "big": rng.normal(0, 300, 5),
    }


def test_csv_roundtrip(tmp_path: Path, data: dict[str, np.ndarray]) -> None:
    r = export_arrays(tmp_path / "a.csv", data, metadata={"dt": 2e-5})
    assert r.format == "csv"
    lines = r.path.read_text().splitlines()
    assert lines[0] == "# dt: 2e-05"
    assert lines[1] == "u,taps,big"
    rows = [ln.split(",") for ln in lines[2:]]
    assert len(rows) == 37
    assert_allclose([float(x[0]) for x in rows], data["u"], rtol=0, atol=0)
    assert_allclose([float(x[1]) for x in rows[:9]], data["taps"], rtol=0, atol=0)
    assert rows[9][1] == ""


def test_records_csv(tmp_path: Path) -> None:
    recs = [{"distance": 10.0, "samples": 12}, {"distance": 100.0, "samples": 24}]
    r = export_arrays(tmp_path / "t.csv", recs)
    assert r.path.read_text().splitlines() == ["distance,samples", "10.0,12.0", "100.0,24.0"]


def test_npz_json(tmp_path: Path, data: dict[str, np.ndarray]) -> None:
    r = export_arrays(tmp_path / "a.npz", {**data, "mat": np.eye(3)}, metadata={"dt": 2e-5})
    with np.load(r.path) as z:
        assert_allclose(z["u"], data["u"], rtol=0)
        assert_allclose(z["mat"], np.eye(3))
        assert float(z["meta_dt"]) == 2e-5
    r = export_arrays(tmp_path / "a.json", data, metadata={"name": "x"})
    doc = json.loads(r.path.read_text())
    assert_allclose(doc["arrays"]["big"], data["big"], rtol=1e-15)
    assert doc["metadata"] == {"name": "x"}


def test_header_quantisation(data: dict[str, np.ndarray]) -> None:
    text, shifts, errs = to_c_header(data)
    for k, x in data.items():
        sh = shifts[k]
        q = np.round(x * 2.0**sh)
        assert np.max(np.abs(q)) <= 32767
        assert np.max(np.abs(np.round(x * 2.0 ** (sh + 1)))) > 32767  # largest shift that fits
        assert errs[k] <= 0.5 / 2.0**sh + 1e-18
        assert_allclose(errs[k], np.max(np.abs(x - q / 2.0**sh)), rtol=1e-12)
        assert f"max quantisation error {errs[k]:.3e}" in text
    with pytest.raises(ParameterError, match="overflows int16"):
        to_c_header({"u": [1.0]}, shifts={"u": 15})


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_header_compiles_and_prints_back(tmp_path: Path, data: dict[str, np.ndarray]) -> None:
    r = export_arrays(tmp_path / "seek-table.h", {**data, "m": np.arange(6.0).reshape(2, 3)})
    assert r.format == "h"
    prog = tmp_path / "main.c"
    body = []
    for k in (*data, "m"):
        up = k.upper()
        body.append(
            f'for (int i = 0; i < {up}_LEN; i++) printf("{k} %d %.9g %d\\n", i, '
            f"(double){k}[i], (int){k}_q[i]);"
        )
    prog.write_text(
        '#include <stdio.h>\n#include "seek-table.h"\n'
        f'int main(void) {{\n{chr(10).join(body)}\nprintf("shift %d\\n", U_Q_SHIFT);\n'
        'printf("rows %d cols %d\\n", M_ROWS, M_COLS);\nreturn 0;\n}\n'
    )
    exe = tmp_path / "main"
    subprocess.run(
        ["gcc", "-std=c99", "-Wall", "-Werror", "-o", str(exe), str(prog)],
        check=True,
        cwd=tmp_path,
        capture_output=True,
    )
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout
    got: dict[str, list[tuple[float, int]]] = {}
    for line in out.splitlines():
        parts = line.split()
        if parts[0] in ("shift", "rows"):
            continue
        got.setdefault(parts[0], []).append((float(parts[2]), int(parts[3])))
    for k, x in data.items():
        vals = np.array([v for v, _ in got[k]])
        qs = np.array([q for _, q in got[k]])
        assert_allclose(vals, x.astype(np.float32), rtol=1e-7)
        assert_allclose(qs, np.round(x * 2.0 ** r.shifts[k]), atol=0)
        assert_allclose(qs / 2.0 ** r.shifts[k], x, atol=r.quantisation_error[k] + 1e-15)
    assert f"shift {r.shifts['u']}" in out
    assert "rows 2 cols 3" in out


def test_errors(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="extension must be one of"):
        export_arrays(tmp_path / "a.txt", {"u": [1.0]})
    with pytest.raises(ParameterError, match="CSV holds 1-D columns"):
        export_arrays(tmp_path / "a.csv", {"m": np.eye(2)})
    with pytest.raises(ParameterError, match="data is empty"):
        export_arrays(tmp_path / "a.csv", {})
    with pytest.raises(ParameterError, match="non-finite"):
        export_arrays(tmp_path / "a.h", {"u": [np.nan]})
    assert not (tmp_path / "a.csv").exists()


@pytest.mark.parametrize(
    ("suffix", "data", "match"),
    [
        (".h", {"u": [1e300]}, "beyond the C float range"),
        (".h", {"u": [np.inf]}, "non-finite"),
        (".json", {"u": [np.nan]}, "non-finite"),
        (".h", {"a b": [1.0], "a_b": [2.0]}, "both map to the C identifier"),
        (".h", {"r": [1.0], "R": [2.0]}, "both map to the C identifier"),
        (".h", {"x": [1.0], "x_q": [2.0]}, "both map to the C identifier"),
        (".h", {"int": [1.0]}, "not valid"),
        (".h", {"9lives": [1.0]}, "not valid"),
        (".h", {"__x": [1.0]}, "not valid"),
        (".h", {"u": []}, "is empty"),
        (".csv", {"u": np.zeros((0,))}, "is empty"),
        (".npz", {"u": np.zeros((2, 0))}, "is empty"),
    ],
)
def test_refuses_what_cannot_compile(
    tmp_path: Path, suffix: str, data: dict[str, object], match: str
) -> None:
    dest = tmp_path / f"t{suffix}"
    with pytest.raises(ParameterError, match=match) as info:
        export_arrays(dest, data)  # type: ignore[arg-type]
    assert "\n" not in str(info.value)
    assert not dest.exists()


def test_prefix_and_bad_prefix(tmp_path: Path) -> None:
    r = export_arrays(tmp_path / "t.h", {"k star": [1.0, 2.0]}, prefix="vcm")
    text = r.path.read_text()
    assert r.identifiers == {"k star": "vcm_k_star"}
    assert "static const float vcm_k_star[2]" in text
    assert "#define VCM_K_STAR_LEN 2" in text
    with pytest.raises(ParameterError, match="prefix"):
        export_arrays(tmp_path / "b.h", {"u": [1.0]}, prefix="1x")
    assert not (tmp_path / "b.h").exists()


def test_row_scaling_block_floating_point(rng: np.random.Generator) -> None:
    x = np.vstack([rng.normal(0, 1e-3, 8), rng.normal(0, 200.0, 8)])
    q, sh = quantise_int16(x, "row")
    _qa, sha = quantise_int16(x, "array")
    assert sh.shape == (2,)
    assert sha.shape == ()
    assert sh[0] > sh[1] == int(sha)  # the small row gets a finer LSB
    assert np.all(np.abs(q) <= 32767)
    for i in range(2):
        assert_allclose(dequantise(q, sh)[i], x[i], atol=0.5 / 2.0 ** sh[i] * (1 + 1e-12))
    text, _, _ = to_c_header({"m": x}, scaling={"m": "row"}, prefix="p")
    assert f"static const int8_t p_m_q_shift[2] = {{{sh[0]}, {sh[1]}}};" in text
