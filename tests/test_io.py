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


# ---- output_set: all of a command's files or none; OS errors name the path


def test_output_set_commits_all_at_the_end(tmp_path):
    from servoshape._io import output_set

    with output_set() as out:
        out.write_text(tmp_path / "a.txt", "A µ")
        out.write_json(tmp_path / "sub" / "b.json", {"b": np.arange(2)})
        out.write_bytes(tmp_path / "c.bin", b"\x00")
        assert not (tmp_path / "a.txt").exists()
        assert out.targets == [tmp_path / "a.txt", tmp_path / "sub" / "b.json", tmp_path / "c.bin"]
    assert (tmp_path / "a.txt").read_text(encoding="utf-8") == "A µ"
    assert json.loads((tmp_path / "sub" / "b.json").read_text()) == {"b": [0, 1]}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "c.bin", "sub"]


def test_output_set_failure_leaves_old_files_and_no_new_dirs(tmp_path):
    from servoshape._io import output_set

    atomic_write_text(tmp_path / "a.txt", "old")

    def interrupted() -> None:
        with output_set() as out:
            out.write_text(tmp_path / "a.txt", "new")
            out.write_text(tmp_path / "new" / "deep" / "b.txt", "B")
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        interrupted()
    assert (tmp_path / "a.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_output_set_refuses_writing_one_path_twice(tmp_path):
    from servoshape._io import output_set
    from servoshape.errors import PathError

    def twice() -> None:
        with output_set() as out:
            out.write_text(tmp_path / "a.txt", "1")
            out.write_text(tmp_path / "a.txt", "2")

    with pytest.raises(PathError, match="written twice"):
        twice()
    assert list(tmp_path.iterdir()) == []


def test_output_set_figure(tmp_path):
    from matplotlib.figure import Figure

    from servoshape._io import output_set

    fig = Figure()
    fig.subplots().plot([0, 1], [1, 0])
    with output_set() as out:
        out.save_figure(tmp_path / "f.png", fig)
    assert (tmp_path / "f.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("kind", ["existing_dir", "parent_is_file", "read_only", "full_disk"])
@pytest.mark.parametrize("api", ["atomic", "set"])
def test_os_errors_are_one_line_path_errors(tmp_path, monkeypatch, kind, api):
    import errno
    import os
    import tempfile

    from servoshape._io import output_set
    from servoshape.errors import PathError

    target = tmp_path / "out.json"
    match = {
        "existing_dir": "existing directory",
        "parent_is_file": "is a file, not a directory",
        "read_only": "permission denied",
        "full_disk": "no space left on the device",
    }[kind]
    if kind == "existing_dir":
        target.mkdir()
    elif kind == "parent_is_file":
        (tmp_path / "f").write_text("x")
        target = tmp_path / "f" / "out.json"
    elif kind == "read_only":

        def mkstemp(*a, **k):
            raise PermissionError(errno.EACCES, "Permission denied", str(tmp_path))

        monkeypatch.setattr(tempfile, "mkstemp", mkstemp)
    else:
        real = os.fdopen

        def fdopen(fd, *a, **k):
            fh = real(fd, *a, **k)

            def write(data):
                raise OSError(errno.ENOSPC, "No space left on device")

            fh.write = write
            return fh

        monkeypatch.setattr(os, "fdopen", fdopen)
    before = sorted(p.name for p in tmp_path.rglob("*"))

    def write() -> None:
        if api == "atomic":
            write_json(target, {"a": 1})
        else:
            with output_set() as out:
                out.write_json(target, {"a": 1})

    with pytest.raises(PathError, match=match) as info:
        write()
    msg = str(info.value)
    assert str(target) in msg
    assert "\n" not in msg
    assert info.value.path == str(target)
    assert sorted(p.name for p in tmp_path.rglob("*")) == before


def test_read_text_errors_name_file_and_line(tmp_path):
    from servoshape._io import read_text
    from servoshape.errors import PathError

    p = tmp_path / "x.csv"
    p.write_bytes(b"a\nb\n\xc3(\n")
    with pytest.raises(PathError, match=r"x.csv, line 3: not UTF-8 text \(byte 0xc3 at offset 4\)"):
        read_text(p, what="STEP file")
    p.write_bytes(b"  \n\n")
    with pytest.raises(PathError, match="is empty"):
        read_text(p)
    assert read_text(p, allow_empty=True) == "  \n\n"
    with pytest.raises(PathError, match="does not exist"):
        read_text(tmp_path / "none.csv")
    with pytest.raises(PathError, match="is a directory"):
        read_text(tmp_path)
    p.write_bytes(b"\xef\xbb\xbfy\n1\n")  # a UTF-8 byte-order mark is dropped
    assert read_text(p) == "y\n1\n"


# ---- an output_set stages every atomic write inside it; nested sets join; unstaged opts out


def test_atomic_writes_inside_an_output_set_are_staged(tmp_path):
    from servoshape._io import atomic_write_text, output_set, write_json

    with output_set():
        atomic_write_text(tmp_path / "a.txt", "A")
        write_json(tmp_path / "d" / "b.json", {"b": 1})
        atomic_write_text(tmp_path / "a.txt", "A2")  # a rewrite replaces the staged file
        assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".")) == ["d"]
    assert (tmp_path / "a.txt").read_text() == "A2"
    assert (tmp_path / "d" / "b.json").read_text().strip() == '{\n  "b": 1\n}'
    assert not [p for p in tmp_path.rglob(".*")]


def test_a_failing_output_set_drops_its_atomic_writes_and_dirs(tmp_path):
    from servoshape._io import atomic_write_text, output_set

    def command() -> None:
        with output_set():
            atomic_write_text(tmp_path / "new" / "a.txt", "A")
            raise RuntimeError("a later step failed")

    with pytest.raises(RuntimeError, match="later"):
        command()
    assert list(tmp_path.iterdir()) == []


def test_a_nested_output_set_joins_and_drops_only_its_own_files_on_failure(tmp_path):
    from servoshape._io import output_set

    with output_set() as outer:
        outer.write_text(tmp_path / "outer.txt", "o")
        with output_set() as inner:
            assert inner is outer
            inner.write_text(tmp_path / "inner.txt", "i")
        assert not (tmp_path / "inner.txt").exists()  # committed with the outer set

        def step() -> None:
            with output_set() as failing:
                failing.write_text(tmp_path / "dropped.txt", "x")
                raise ValueError("inner failed")

        with pytest.raises(ValueError, match="inner"):
            step()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["inner.txt", "outer.txt"]


def test_staged_outputs_commit_only_on_request(tmp_path):
    from servoshape._io import atomic_write_text, staged_outputs, unstaged

    with staged_outputs():
        atomic_write_text(tmp_path / "dropped.txt", "x")
        with unstaged():
            atomic_write_text(tmp_path / "now.txt", "n")  # written at once
        assert (tmp_path / "now.txt").read_text() == "n"
    with staged_outputs() as files:
        atomic_write_text(tmp_path / "kept.txt", "k")
        files.commit()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.txt", "now.txt"]


def test_a_failed_write_inside_an_output_set_stages_nothing(tmp_path):
    from servoshape._io import atomic_open, output_set

    def writer() -> None:
        with atomic_open(tmp_path / "half.txt") as fh:
            fh.write("half")
            raise KeyError("the writer failed")

    with output_set():
        with pytest.raises(KeyError):
            writer()
        # the caller went on: the half-written file must not be committed
    assert list(tmp_path.iterdir()) == []
