"""File input and output shared by export, studies and the CLI.

Output is atomic: :func:`atomic_open` writes a temporary file next to the
target and renames it over the target only when the write finished, and
:func:`output_set` stages *every* file of a command and commits them together
at the end, so a command that fails on its third output leaves none of them
(nor a directory it created) behind.  Inside an :func:`output_set` block,
:func:`atomic_open` (and so every writer built on it: :func:`write_json`,
``export_arrays``, firmware headers) stages its file in that set too, and a
nested :func:`output_set` joins the outer one: a command run under one set
(the CLI runs every command that way, :func:`servoshape.cli.main`) leaves no
file at all when it fails or calls its result failed.  :func:`unstaged`
opts out for files that must persist at once (a sweep store's parts).
Input goes through :func:`read_text`,
which names the file and the line of an undecodable byte, and refuses a
missing, empty or unreadable file in one line.

Every operating-system error (read-only directory, a directory where a file
should be, a missing parent that cannot be created, a full disk) becomes a
:class:`~servoshape.errors.PathError` naming the path, the reason and the fix.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import errno
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

from .errors import PathError

_CURRENT: contextvars.ContextVar[OutputSet | None] = contextvars.ContextVar(
    "servoshape_output_set", default=None
)

__all__ = [
    "OutputSet",
    "atomic_open",
    "atomic_write_bytes",
    "atomic_write_text",
    "dataclass_to_dict",
    "os_error_message",
    "output_set",
    "read_text",
    "staged_outputs",
    "to_jsonable",
    "unstaged",
    "write_json",
]

_REASONS = {
    errno.EACCES: "permission denied (read-only or not yours)",
    errno.EPERM: "operation not permitted",
    errno.EROFS: "the file system is read-only",
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EISDIR: "it is a directory, not a file",
    errno.ENOTDIR: "a parent of it is a file, not a directory",
    errno.ENOENT: "no such file or directory",
    errno.ENAMETOOLONG: "the name is too long",
    errno.EEXIST: "it already exists",
    errno.EIO: "input/output error",
}


def os_error_message(path: str | os.PathLike[str], exc: OSError, action: str = "write") -> str:
    """One-line description of an OS error on ``path``: action, path, reason and fix.

    Examples
    --------
    >>> import errno
    >>> os_error_message("/ro/a.json", OSError(errno.EACCES, "Permission denied"))
    "cannot write '/ro/a.json': permission denied (read-only or not yours); choose a writable path"
    """
    reason = _REASONS.get(exc.errno or -1, exc.strerror or type(exc).__name__)
    fix = {
        "write": "choose a writable path",
        "read": "pass a readable file",
    }.get(action, "check the path and its permissions")
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        fix = "free space or write elsewhere"
    return f"cannot {action} {str(path)!r}: {reason}; {fix}"


def _path_error(path: str | os.PathLike[str], exc: OSError, action: str = "write") -> PathError:
    return PathError(os_error_message(path, exc, action), path=str(path))


def _check_target(target: Path) -> None:
    """Refuse a target that is an existing directory (before anything is written)."""
    if target.is_dir():
        msg = (
            f"cannot write {str(target)!r}: it is an existing directory, not a file; "
            "pass a file name"
        )
        raise PathError(msg, path=str(target))


def _make_parents(target: Path) -> list[Path]:
    """Create the missing parents of ``target``; return the ones created (outermost first)."""
    missing: list[Path] = []
    parent = target.parent
    while not parent.exists():
        missing.append(parent)
        if parent.parent == parent:
            break
        parent = parent.parent
    created: list[Path] = []
    for d in reversed(missing):
        try:
            d.mkdir()
        except FileExistsError:
            continue
        except OSError as exc:
            _remove_dirs(created)
            raise _path_error(target, exc) from exc
        created.append(d)
    if not target.parent.is_dir():
        msg = (
            f"cannot write {str(target)!r}: its parent {str(target.parent)!r} is a file, "
            "not a directory; choose another path"
        )
        raise PathError(msg, path=str(target))
    return created


def _remove_dirs(created: list[Path]) -> None:
    for d in reversed(created):
        with contextlib.suppress(OSError):
            d.rmdir()  # only if still empty


def _stage(target: Path) -> tuple[int, str]:
    """A temporary file next to ``target`` (same file system, so os.replace is atomic)."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
        # mkstemp creates 0600 files; give the result the usual umask-based mode
        os.fchmod(fd, 0o666 & ~_umask())
    except OSError as exc:
        raise _path_error(target, exc) from exc
    return fd, tmp


def _is_write_error(exc: OSError, *paths: str) -> bool:
    # errors of the file object itself carry no file name (ENOSPC, EIO on write)
    return exc.filename is None or str(exc.filename) in paths


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w") -> Iterator[IO[Any]]:
    """Open a temporary file next to ``path`` and rename it over ``path`` on success.

    An interrupted or failed write leaves no partial file: either the old file
    or the complete new one exists.  Missing parent directories are created
    (and removed again if the write fails).  Inside an :func:`output_set`
    block the file is staged in that set instead (it appears when the block
    ends without an error; a second write of the same path replaces the
    staged one).

    Raises
    ------
    PathError
        ``path`` is a directory, its directory is read-only, the disk is
        full, ... (one line naming ``path``).

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "sub" / "a.txt"
    >>> with atomic_open(p) as fh:
    ...     _ = fh.write("hello")
    >>> p.read_text()
    'hello'
    """
    ambient = _CURRENT.get()
    if ambient is not None:  # inside an output_set: staged with the command's other files
        with ambient.open(path, mode, replace=True) as fh:
            yield fh
        return
    target = Path(path)
    _check_target(target)
    created = _make_parents(target)
    fd, tmp = _stage(target)
    kwargs: dict[str, Any] = {} if "b" in mode else {"encoding": "utf-8"}
    try:
        try:
            with os.fdopen(fd, mode, **kwargs) as fh:
                yield fh
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, target)
        except OSError as exc:
            if _is_write_error(exc, tmp, str(target)):
                raise _path_error(target, exc) from exc
            raise
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        _remove_dirs(created)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically and return the path."""
    with atomic_open(path, "wb") as fh:
        fh.write(text.encode("utf-8"))
    return Path(path)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically and return the path."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return Path(path)


class OutputSet:
    """The files of one command, staged as temporaries and committed together.

    Made by :func:`output_set`; each ``write_*`` call writes (and fsyncs) a
    temporary file next to its target at once, so write errors surface
    immediately, and the targets appear only when the ``with`` block ends
    without an error.  On any error (or Ctrl-C) every temporary and every
    directory the set created is removed and the old files are untouched.
    """

    def __init__(self) -> None:
        self._staged: dict[Path, str] = {}
        self._created: list[Path] = []

    @property
    def targets(self) -> list[Path]:
        """The target paths staged so far, in order."""
        return list(self._staged)

    @contextlib.contextmanager
    def open(
        self, path: str | os.PathLike[str], mode: str = "w", *, replace: bool = False
    ) -> Iterator[IO[Any]]:
        """Open the staged temporary of ``path`` for writing (text ``"w"`` or binary ``"wb"``).

        A write that fails leaves nothing staged for ``path`` (or the version
        staged before, with ``replace``).  ``replace=False`` refuses a path
        staged already (two outputs of one command on one file);
        ``replace=True`` (what :func:`atomic_open` does) stages the new
        content over the old.
        """
        target = Path(path)
        _check_target(target)
        previous = self._staged.get(target)
        if previous is not None and not replace:
            msg = f"output {str(target)!r} is written twice by this command; pass distinct paths"
            raise PathError(msg, path=str(target))
        self._created.extend(_make_parents(target))
        fd, tmp = _stage(target)
        kwargs: dict[str, Any] = {} if "b" in mode else {"encoding": "utf-8"}
        try:
            try:
                with os.fdopen(fd, mode, **kwargs) as fh:
                    yield fh
                    fh.flush()
                    os.fsync(fh.fileno())
            except OSError as exc:
                if _is_write_error(exc, tmp, str(target)):
                    raise _path_error(target, exc) from exc
                raise
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise
        if previous is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(previous)
        self._staged[target] = tmp

    def write_text(self, path: str | os.PathLike[str], text: str) -> Path:
        """Stage ``text`` (UTF-8) for ``path``."""
        with self.open(path, "wb") as fh:
            fh.write(text.encode("utf-8"))
        return Path(path)

    def write_bytes(self, path: str | os.PathLike[str], data: bytes) -> Path:
        """Stage ``data`` for ``path``."""
        with self.open(path, "wb") as fh:
            fh.write(data)
        return Path(path)

    def write_json(self, path: str | os.PathLike[str], data: Any, *, indent: int = 2) -> Path:
        """Stage ``data`` (via :func:`to_jsonable`) as JSON for ``path``."""
        return self.write_text(path, json.dumps(to_jsonable(data), indent=indent) + "\n")

    def save_figure(self, path: str | os.PathLike[str], fig: Any, *, dpi: float = 100) -> Path:
        """Stage a matplotlib figure as PNG for ``path`` (no software metadata)."""
        with self.open(path, "wb") as fh:
            fig.savefig(fh, format="png", dpi=dpi, metadata={"Software": None})
        return Path(path)

    def commit(self) -> None:
        """Rename every staged file over its target (in staging order)."""
        self._commit()

    def abort(self) -> None:
        """Remove every staged temporary and every directory the set created."""
        self._abort()

    def _commit(self) -> None:
        for target, tmp in self._staged.items():
            try:
                os.replace(tmp, target)
            except OSError as exc:
                raise _path_error(target, exc) from exc
        self._staged.clear()
        self._created.clear()

    def _abort(self) -> None:
        for tmp in self._staged.values():
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        self._staged.clear()
        _remove_dirs(self._created)
        self._created.clear()


@contextlib.contextmanager
def output_set() -> Iterator[OutputSet]:
    """Stage a command's output files and commit them all when the block succeeds.

    Inside the block every :func:`atomic_open` (``write_json``,
    ``export_arrays``, firmware headers, ...) stages its file in the set as
    well.  A nested ``output_set`` joins the outer one: its files are
    committed with the outer set, and dropped if the inner block fails.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> with output_set() as out:
    ...     _ = out.write_text(d / "a.txt", "A")
    ...     _ = out.write_json(d / "b.json", {"b": 1})
    ...     sorted(p.name for p in d.iterdir() if not p.name.startswith("."))
    []
    >>> sorted(p.name for p in d.iterdir())
    ['a.txt', 'b.json']
    >>> try:
    ...     with output_set() as out:
    ...         _ = out.write_text(d / "c.txt", "C")
    ...         raise RuntimeError("a later step failed")
    ... except RuntimeError:
    ...     pass
    >>> sorted(p.name for p in d.iterdir())
    ['a.txt', 'b.json']
    """
    outer = _CURRENT.get()
    if outer is not None:  # nested: the files are committed with the outer set
        before = set(outer._staged)
        try:
            yield outer
        except BaseException:
            for target in [t for t in outer._staged if t not in before]:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(outer._staged.pop(target))
            raise
        return
    out = OutputSet()
    token = _CURRENT.set(out)
    try:
        yield out
    except BaseException:
        _CURRENT.reset(token)
        out._abort()
        raise
    _CURRENT.reset(token)
    try:
        out._commit()
    except BaseException:
        out._abort()
        raise


@contextlib.contextmanager
def staged_outputs() -> Iterator[OutputSet]:
    """Stage every file written in the block; the caller decides with ``commit()``.

    Like :func:`output_set`, but the block's normal end does not commit:
    whatever :meth:`OutputSet.commit` did not commit by then is removed.  Used
    by :func:`servoshape.cli.main`, which commits a command's files only when
    the command succeeded (exit status 0).
    """
    out = OutputSet()
    token = _CURRENT.set(out)
    try:
        yield out
    finally:
        _CURRENT.reset(token)
        out._abort()


@contextlib.contextmanager
def unstaged() -> Iterator[None]:
    """Write files at once inside the block, even within an :func:`output_set`.

    For outputs that must persist whatever the command's end (the parts of a
    sweep store, which a resume reads after an interrupt) and for commands
    that read back what they wrote (the reports).

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> with output_set():
    ...     with unstaged():
    ...         _ = atomic_write_text(d / "now.txt", "x")
    ...     (d / "now.txt").exists()
    True
    """
    token = _CURRENT.set(None)
    try:
        yield
    finally:
        _CURRENT.reset(token)


def read_text(
    path: str | os.PathLike[str], *, what: str = "file", allow_empty: bool = False
) -> str:
    """Read a UTF-8 text file, refusing it in one line naming ``what``, the file and the line.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    what : str, optional
        What the file is, for the message (``"STEP file"``, ``"--config"``).
    allow_empty : bool, optional
        Accept a file with no non-blank character.

    Raises
    ------
    PathError
        Missing, a directory, unreadable, not UTF-8 (line and byte named) or empty.

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "bad.csv"
    >>> _ = p.write_bytes(b"y\\n1\\n\\xff2\\n")
    >>> read_text(p, what="STEP file")
    Traceback (most recent call last):
    ...
    servoshape.errors.PathError: STEP file ...bad.csv, line 3: not UTF-8 text (byte 0xff ...
    """
    p = Path(path)
    if p.is_dir():
        msg = f"{what} {str(p)!r} is a directory; pass a file"
        raise PathError(msg, path=str(p))
    if not p.exists():
        msg = f"{what} {str(p)!r} does not exist; check the path"
        raise PathError(msg, path=str(p))
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise PathError(f"{what}: " + os_error_message(p, exc, "read"), path=str(p)) from exc
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        start = 3 if raw.startswith(b"\xef\xbb\xbf") else 0
        line = raw[: exc.start + start].count(b"\n") + 1
        bad = raw[exc.start + start : exc.start + start + 1].hex()
        msg = (
            f"{what} {p}, line {line}: not UTF-8 text (byte 0x{bad} at offset "
            f"{exc.start + start}); save the file as UTF-8"
        )
        raise PathError(msg, path=str(p)) from exc
    if not allow_empty and not text.strip():
        msg = f"{what} {p} is empty; pass a file with content"
        raise PathError(msg, path=str(p))
    return text


def to_jsonable(obj: Any) -> Any:
    """Convert numpy arrays/scalars, tuples and dataclass-like objects to plain JSON types.

    Non-finite floats become ``None`` (JSON has no NaN).

    Examples
    --------
    >>> to_jsonable({"a": np.arange(2), "b": np.float64(np.nan)})
    {'a': [0, 1], 'b': None}
    """
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating | float):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, complex | np.complexfloating):
        return {"re": to_jsonable(obj.real), "im": to_jsonable(obj.imag)}
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _plain(obj: Any) -> Any:
    """:func:`to_jsonable`, plus nested records summarised by their own ``to_dict()``."""
    if not isinstance(obj, type) and callable(getattr(obj, "to_dict", None)):
        return _plain(obj.to_dict())
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | frozenset | set):
        items = sorted(obj, key=str) if isinstance(obj, frozenset | set) else obj
        return [_plain(v) for v in items]
    if isinstance(obj, str):
        return str(obj)  # a StrEnum as its value
    return to_jsonable(obj)


def dataclass_to_dict(
    obj: Any,
    *,
    skip: tuple[str, ...] = (),
    convert: Mapping[str, Callable[[Any], Any]] | None = None,
) -> dict[str, Any]:
    """A result dataclass as plain JSON types: one key per field, in field order.

    The one ``to_dict`` of the result records: arrays become (nested) lists,
    numpy scalars Python numbers, non-finite floats ``None``, paths strings, a
    ``StrEnum`` its value, sets sorted lists; a field (or an element of a
    field's dict, list or tuple) with a ``to_dict()`` of its own (a
    ``DiscreteModel``, a ``QDesign``, a ``Plant``) is summarised by it.

    Parameters
    ----------
    obj : dataclass instance
        The record.
    skip : tuple of str, optional
        Fields left out (callables, caches, ...): the caller names them in
        its docstring.
    convert : mapping of str to callable, optional
        Per field, a function applied to its value first; settle-sample
        fields pass :func:`servoshape.metrics.settle_json` here (``NEVER`` is
        ``null`` in JSON).

    Returns
    -------
    dict
        ``{field name: JSON value}``; ``json.dumps(..., allow_nan=False)``
        accepts it.

    Examples
    --------
    >>> @dataclasses.dataclass(frozen=True)
    ... class R:
    ...     x: np.ndarray
    ...     cost: float
    ...     cache: dict
    >>> dataclass_to_dict(R(np.arange(2), np.nan, {}), skip=("cache",))
    {'x': [0, 1], 'cost': None}
    """
    conv = convert or {}
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        if f.name in skip:
            continue
        value = getattr(obj, f.name)
        if f.name in conv:
            value = conv[f.name](value)
        out[f.name] = _plain(value)
    return out


def write_json(path: str | os.PathLike[str], data: Any, *, indent: int = 2) -> Path:
    """Write ``data`` (converted with :func:`to_jsonable`) as JSON, atomically."""
    return atomic_write_text(path, json.dumps(to_jsonable(data), indent=indent) + "\n")
