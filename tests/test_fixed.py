"""The fixed-point helpers and C literals: one definition used by export and firmware."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from servoshape._fixed import c_literal, int_shift

SRC = Path(__file__).resolve().parents[1] / "src" / "servoshape"


@pytest.mark.parametrize(
    ("x", "bits", "cap", "shift"),
    [
        ([1.0], 16, None, 14),
        ([0.5, -0.25], 16, None, 15),
        ([40000.0], 16, None, -1),
        ([32767.0], 16, None, 0),
        ([32767.4], 16, None, -1),  # the unrounded peak must fit too
        ([32767.6], 16, None, -1),
        ([0.0, 0.0], 16, None, 15),
        ([1e-9], 16, 15, 15),
        ([1.0], 8, None, 6),
    ],
)
def test_int_shift_is_the_largest_whose_values_fit(x, bits, cap, shift):
    assert int_shift(x, bits, cap) == shift
    a = np.asarray(x)
    top = 2 ** (bits - 1) - 1
    assert np.max(np.abs(np.round(a * 2.0**shift))) <= top
    if cap is None and np.any(a):
        assert np.max(np.abs(a * 2.0 ** (shift + 1))) > top


@pytest.mark.parametrize(
    ("v", "kind", "text"),
    [
        (1.0, "float", "1.0f"),
        (-2.5, "float", "-2.5f"),
        (1e-30, "float", "1e-30f"),
        (1.0 / 3.0, "float", "0.333333333f"),
        (1.0, "double", "1.0"),
        (1.0 / 3.0, "double", "0.3333333333333333"),
        (1e300, "double", "1e+300"),
    ],
)
def test_c_literal(v, kind, text):
    assert c_literal(v, kind) == text
    assert float(text.rstrip("f")) == pytest.approx(v, rel=1e-8)


def test_one_definition_in_export_and_firmware():
    """No module but _fixed defines a shift search or a C float formatter."""
    # the firmware package (seek_table, addon, c_emit) counts as one user
    for files in ([SRC / "export.py"], sorted((SRC / "firmware").glob("*.py"))):
        assert files
        imports = []
        for path in files:
            tree = ast.parse(path.read_text(encoding="utf-8"))
            defs = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
            banned = {"_shift_for", "_shift_for_int16", "_int_shift", "_c_float", "_c_real"}
            assert not defs & banned, path
            imports += [
                a.name
                for n in ast.walk(tree)
                if isinstance(n, ast.ImportFrom) and n.module == "_fixed"
                for a in n.names
            ]
        assert "int_shift" in imports, files
        assert "c_literal" in imports, files
