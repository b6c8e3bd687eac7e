"""Atomic writes and JSON conversion."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from servoshape._io import atomic_open, atomic_write_text, to_jsonable, write_json


def test_atomic_write_replaces_whole_file(tmp_path):
    p = tmp_path / "a" / "out.txt"
    atomic_write_text(p, "first")
    atomic_write_text(p, "second")
    assert p.read_text() == "second"
    assert [f.name for f in p.parent.iterdir()] == ["out.txt"]


def test_interrupted_write_leaves_old_file_and_no_temp(tmp_path):
    p = tmp_path / "out.json"
    write_json(p, {"ok": 1})

    def interrupted_write() -> None:
        with atomic_open(p) as fh:
            fh.write('{"half": ')
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        interrupted_write()
    assert json.loads(p.read_text()) == {"ok": 1}
    assert [f.name for f in tmp_path.iterdir()] == ["out.json"]


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (np.arange(3), [0, 1, 2]),
        (np.float32(1.5), 1.5),
        (float("inf"), None),
        (np.array([1.0, math.nan]), [1.0, None]),
        ((1, np.int64(2)), [1, 2]),
        (np.bool_(True), True),
        (1 + 2j, {"re": 1.0, "im": 2.0}),
    ],
)
def test_to_jsonable(value, expected):
    assert to_jsonable(value) == expected


def test_atomic_write_uses_umask_permissions(tmp_path):
    import os
    import stat

    mask = os.umask(0o022)
    try:
        p = atomic_write_text(tmp_path / "perm.txt", "x")
    finally:
        os.umask(mask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o644
