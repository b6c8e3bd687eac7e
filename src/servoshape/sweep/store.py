"""The sweep result store: one Parquet part per task, a manifest, a configuration fingerprint.

A store is a directory::

    STORE/sweep.json                 manifest: name, kind, config, fingerprint, digest
    STORE/parts/<task_id>.parquet    one row per finished task (with the digest)
    STORE/quarantine/                damaged parts moved aside by a resume
    STORE/.lock                      host:pid of the sweep writing the store

Each part is written to a temporary file, (fsync'ed) and renamed over its
final name (``os.replace``), so a part is either complete or absent: a sweep
killed at any instant (SIGKILL included) loses only the tasks still running
and never leaves a torn record.  This is why the store is a directory of
Parquet parts rather than one JSON-lines file: an append-only file can end in
a half-written line that reader and writer would have to repair, whereas a
rename cannot be half done.  The parts are typed columns that pandas, pyarrow
and dask read directly (``pandas.read_parquet(STORE / "parts")``), and naming
each part after its task id makes a duplicate row impossible.

**Fingerprint.**  The manifest records the fingerprint of the configuration
(:meth:`SweepConfig.fingerprint`: package version, kind and kind version,
seed, validated grid values, every fixed parameter with defaults filled in)
and its digest; every part carries the digest too.  A resume with another
configuration is refused with the keys that differ; ``force_new`` replaces
the store atomically (the new directory is built beside it and exchanged
with it).  Readers use only parts with the manifest's digest, so a store
never mixes configurations.

**Damage.**  A part that cannot be read as a one-row Parquet table of the
store's digest named by its task id, or a ``sweep.json`` that is not a
manifest, is reported with its file (:class:`~servoshape.errors.ConfigError`).
A resume moves damaged parts to ``quarantine/`` and recomputes their tasks;
it rewrites a damaged manifest when every readable part proves the
configuration.
"""

from __future__ import annotations

__all__ = [
    "FORMAT",
    "StorePlan",
    "apply_plan",
    "load_store",
    "lock",
    "plan_store",
    "read_manifest",
    "read_records",
    "snapshot",
    "store_status",
    "write_part",
]

import contextlib
import ctypes
import json
import os
import shutil
import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._io import atomic_open, dataclass_to_dict, write_json
from ..errors import ConfigError, ParameterError
from .config import SweepConfig, fingerprint_differences, fingerprint_digest
from .registry import missing_extra

FORMAT = "servoshape-sweep/2"
_OLD_FORMATS = ("servoshape-sweep/1",)
_MANIFEST_KEYS = ("format", "name", "kind", "n_tasks", "fingerprint", "digest", "config")


def _parts(store: Path) -> Path:
    return store / "parts"


def _me() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


@contextlib.contextmanager
def lock(store: Path) -> Iterator[None]:
    """Hold ``STORE/.lock`` (host:pid); a lock of a dead process is taken over."""
    path = store / ".lock"
    me = _me()
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            pass
        except OSError as exc:
            msg = (
                f"store {store}: cannot create the lock file ({exc.strerror or exc}); "
                "choose a writable --out / [sweep] store"
            )
            raise ParameterError(msg) from exc
        else:
            with os.fdopen(fd, "w") as fh:
                fh.write(me)
            break
        # the lock exists: whose is it?
        try:
            owner = path.read_text().strip()
        except FileNotFoundError:
            continue
        host, _, pid = owner.rpartition(":")
        alive = True
        if host == socket.gethostname() and pid.isdigit():
            try:
                os.kill(int(pid), 0)
            except ProcessLookupError:
                alive = False
            except PermissionError:
                alive = True
        if alive:
            msg = (
                f"store {store} is in use by process {owner} (lock file {path}); "
                "wait for that sweep to end, or delete the lock file if it is gone"
            )
            raise ParameterError(msg) from None
        path.unlink(missing_ok=True)  # stale: its sweep was killed
    else:  # pragma: no cover - three races in a row
        msg = f"could not take the lock {path}; retry"
        raise ParameterError(msg)
    try:
        yield
    finally:
        with contextlib.suppress(FileNotFoundError):
            if path.read_text().strip() == me:
                path.unlink()


# --------------------------------------------------------------------------- manifest


def read_manifest(store: str | os.PathLike[str]) -> dict[str, Any]:
    """The manifest of a store, checked.

    Raises
    ------
    ConfigError
        If ``STORE/sweep.json`` is missing, damaged (not JSON, keys missing)
        or of a format without a configuration fingerprint; the message
        names the file.
    """
    path = Path(store)
    mf = path / "sweep.json"
    if not mf.is_file():
        msg = (
            f"{path} is not a sweep store (no sweep.json); pass the directory a sweep "
            "wrote (its [sweep] store or --out)"
        )
        raise ConfigError(msg)
    try:
        data = json.loads(mf.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        msg = (
            f"{mf}: damaged sweep manifest ({type(exc).__name__}: {exc}); "
            "`servoshape sweep CONFIG --resume` rewrites it from the sweep file"
        )
        raise ConfigError(msg) from exc
    except OSError as exc:
        msg = f"{mf}: cannot be read ({exc.strerror or exc}); check the permissions"
        raise ConfigError(msg) from exc
    if isinstance(data, dict) and data.get("format") in _OLD_FORMATS:
        msg = (
            f"{mf}: store format {data['format']!r} records no configuration fingerprint, "
            "so its results cannot be checked; rerun the sweep with --force-new"
        )
        raise ConfigError(msg)
    missing = [k for k in _MANIFEST_KEYS if not isinstance(data, dict) or k not in data]
    if missing or data.get("format") != FORMAT:
        what = f"keys {missing} missing" if missing else f"format {data.get('format')!r}"
        msg = (
            f"{mf}: damaged sweep manifest ({what}; expected format {FORMAT!r}); "
            "`servoshape sweep CONFIG --resume` rewrites it from the sweep file"
        )
        raise ConfigError(msg)
    return dict(data)


def _write_manifest(
    store: Path, cfg: SweepConfig, fingerprint: dict[str, Any], digest: str
) -> None:
    write_json(
        store / "sweep.json",
        {
            "format": FORMAT,
            "name": cfg.name,
            "kind": cfg.kind,
            "n_tasks": cfg.n_tasks,
            "source": cfg.source,
            "digest": digest,
            "fingerprint": fingerprint,
            "config": cfg.to_dict(),
        },
    )


# --------------------------------------------------------------------------- parts


def write_part(store: Path, row: dict[str, Any], durable: bool = True) -> None:
    """Write one row as ``parts/<task_id>.parquet``: temp file, (fsync), ``os.replace``."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise missing_extra("the sweep store", exc) from exc
    table = pa.Table.from_pylist([row])
    target = _parts(store) / f"{row['task_id']}.parquet"
    try:
        if durable:
            with atomic_open(target, "wb") as fh:
                pq.write_table(table, fh)
            return
        # without fsync: still all-or-nothing for a killed process (the rename is atomic
        # and the data are in the kernel's page cache); only a power loss could lose it
        tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
        try:
            pq.write_table(table, tmp)
            os.replace(tmp, target)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    except OSError as exc:
        msg = (
            f"store {store}: cannot write {target.name} ({exc.strerror or exc}); free disk "
            "space or fix permissions, then continue with --resume"
        )
        raise ParameterError(msg) from exc


def _part_files(store: Path) -> list[Path]:
    d = _parts(store)
    if not d.is_dir():
        return []
    return sorted(p for p in d.iterdir() if p.suffix == ".parquet" and not p.name.startswith("."))


def _read_part(path: Path) -> dict[str, Any] | str:
    """The row of a part, or why it is damaged."""
    import pyarrow.parquet as pq

    try:
        with pq.ParquetFile(path) as pf:  # ~8x faster than read_table for one small part
            table = pf.read()
    except Exception as exc:  # ArrowInvalid, OSError, ...: an unreadable file
        text = str(exc).strip().splitlines()[0][:160] if str(exc).strip() else ""
        return f"unreadable Parquet: {type(exc).__name__}: {text}"
    if table.num_rows != 1:
        return f"{table.num_rows} rows, a part holds one"
    row: dict[str, Any] = table.to_pylist()[0]
    missing = [c for c in ("task_id", "seq", "status", "fingerprint") if c not in row]
    if missing:
        return f"columns {missing} missing"
    if row["task_id"] != path.stem:
        return f"holds task {row['task_id']!r}, not the task its name says"
    return row


@dataclass(frozen=True)
class PartScan:
    """The parts of a store sorted into good rows (of one digest) and damaged files."""

    rows: dict[str, dict[str, Any]]
    damaged: tuple[tuple[Path, str], ...]


def _scan(store: Path, digest: str | None) -> PartScan:
    try:
        import pyarrow.parquet  # noqa: F401
    except ImportError as exc:
        raise missing_extra("reading a sweep store", exc) from exc
    rows: dict[str, dict[str, Any]] = {}
    damaged: list[tuple[Path, str]] = []
    for part in _part_files(store):
        got = _read_part(part)
        if isinstance(got, str):
            damaged.append((part, got))
        elif digest is not None and got["fingerprint"] != digest:
            damaged.append(
                (part, f"computed with another configuration (fingerprint {got['fingerprint']})")
            )
        else:
            rows[got["task_id"]] = got
    return PartScan(rows, tuple(damaged))


def _damage_error(store: Path, damaged: tuple[tuple[Path, str], ...]) -> ConfigError:
    part, why = damaged[0]
    more = f" (and {len(damaged) - 1} more damaged parts)" if len(damaged) > 1 else ""
    msg = (
        f"{part}: damaged sweep part ({why}){more}; `servoshape sweep CONFIG --resume` "
        "quarantines and recomputes damaged parts"
    )
    return ConfigError(msg)


def read_records(
    store: str | os.PathLike[str], *, dedupe: bool = True, damaged: str = "raise"
) -> list[dict[str, Any]]:
    """Every stored task row as a dict, in grid order.

    Parameters
    ----------
    store : path-like
        The store directory.
    dedupe : bool, optional
        Kept for compatibility: a part is named by its task id and must hold
        that task, so a store has at most one row per task.
    damaged : {"raise", "skip"}, optional
        What to do with damaged parts (unreadable, or not of this store's
        configuration): raise :class:`ConfigError` naming the first one, or
        leave them out.

    Raises
    ------
    ConfigError
        If ``store`` is not a sweep store, its manifest is damaged, or (with
        ``damaged="raise"``) a part is damaged.
    """
    del dedupe  # one row per task id by construction
    path = Path(store)
    manifest = read_manifest(path)
    scan = _scan(path, manifest["digest"])
    if scan.damaged and damaged == "raise":
        raise _damage_error(path, scan.damaged)
    return sorted(scan.rows.values(), key=lambda r: (r["seq"], r.get("finished_at", 0.0)))


def load_store(store: str | os.PathLike[str], *, dedupe: bool = True) -> Any:
    """Read a sweep store into a pandas DataFrame, one row per task, in grid order.

    Columns: ``task_id, seq, kind, status, error, elapsed_s, started_at,
    finished_at, worker, fingerprint``, the task parameters and the kind's
    outputs (missing for failed tasks).

    Parameters
    ----------
    store : path-like
        The store directory.
    dedupe : bool, optional
        See :func:`read_records`.

    Returns
    -------
    pandas.DataFrame

    Raises
    ------
    ConfigError
        If the store, its manifest or one of its parts is damaged.
    """
    try:
        import pandas as pd
    except ImportError as exc:
        raise missing_extra("load_store (pandas)", exc) from exc
    rows = read_records(store, dedupe=dedupe)
    return pd.DataFrame(rows).reset_index(drop=True)


def store_status(store: str | os.PathLike[str]) -> dict[str, Any]:
    """Progress of a store against the grid recorded in its manifest.

    Damaged parts are counted and named, not raised.

    Returns
    -------
    dict
        ``store, name, kind, digest, n_tasks, n_done, n_failed, n_missing``
        (tasks without a valid result, damaged ones included), ``n_damaged``,
        ``damaged`` (file names), ``complete``.

    Raises
    ------
    ConfigError
        If ``store`` is not a sweep store or its manifest is damaged.
    """
    return snapshot(store)[0]


def snapshot(store: str | os.PathLike[str]) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """:func:`store_status` and the valid rows in grid order, from one read of the parts."""
    path = Path(store)
    manifest = read_manifest(path)
    scan = _scan(path, manifest["digest"])
    n_tasks = int(manifest["n_tasks"])
    ok = sum(r["status"] == "ok" for r in scan.rows.values())
    failed = len(scan.rows) - ok
    status = {
        "store": str(path),
        "name": manifest["name"],
        "kind": manifest["kind"],
        "digest": manifest["digest"],
        "n_tasks": n_tasks,
        "n_done": ok,
        "n_failed": failed,
        "n_missing": max(0, n_tasks - ok - failed),
        "n_damaged": len(scan.damaged),
        "damaged": [str(p) for p, _ in scan.damaged],
        "complete": ok == n_tasks and not scan.damaged,
    }
    rows = sorted(scan.rows.values(), key=lambda r: (r["seq"], r.get("finished_at", 0.0)))
    return status, rows


# --------------------------------------------------------------------------- resume / replace


@dataclass(frozen=True)
class StorePlan:
    """What a sweep will do to its store (decided before anything is written).

    ``replace``: build a new empty store and exchange it with the old one;
    ``quarantine``: damaged parts to move aside; ``done``: task ids already
    stored with status ``ok``; ``repair_manifest``: the manifest was
    damaged and every readable part matched the configuration.
    """

    store: Path
    fingerprint: dict[str, Any]
    digest: str
    replace: bool = False
    quarantine: tuple[tuple[Path, str], ...] = ()
    done: frozenset[str] = frozenset()
    repair_manifest: bool = False
    created: bool = False
    notes: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`).

        Paths as strings, ``done`` sorted.
        """
        return dataclass_to_dict(self)


def check_store_path(path: Path) -> bool:
    """Refuse a path that is a file or a foreign non-empty folder; True if it must be created."""
    if not path.exists():
        return True
    if not path.is_dir():
        msg = f"store {path} exists and is not a directory; choose another --out / [sweep] store"
        raise ParameterError(msg)
    names = {p.name for p in path.iterdir()} - {".lock"}
    if names and not names & {"sweep.json", "parts", "quarantine"}:
        msg = (
            f"store {path} is a non-empty directory that is not a sweep store (no sweep.json, "
            "no parts/); choose another --out / [sweep] store"
        )
        raise ParameterError(msg)
    return False


def plan_store(
    path: Path, cfg: SweepConfig, *, resume: bool, force_new: bool, created: bool = False
) -> StorePlan:
    """Check the store against ``cfg`` and decide what to do; writes nothing.

    Raises
    ------
    ParameterError
        A store with results without ``resume`` / ``force_new``, or a resume
        with another configuration (the message names the differences).
    ConfigError
        A resume on a store whose manifest is damaged and whose parts do not
        prove the configuration.
    """
    fp = cfg.fingerprint()
    digest = fingerprint_digest(fp)
    base = StorePlan(path, fp, digest, created=created)
    files = _part_files(path)
    has_manifest = (path / "sweep.json").exists()
    if force_new:
        return StorePlan(path, fp, digest, replace=bool(files or has_manifest), created=created)
    if not files:  # an empty store (e.g. a sweep that never reached its scheduler): reuse
        return base
    if not resume:
        msg = (
            f"store {path} already holds a sweep ({len(files)} results); pass --resume "
            "(resume=True) to continue it, --force-new to replace it, or choose another "
            "--out / [sweep] store"
        )
        raise ParameterError(msg)
    manifest: dict[str, Any] | None
    try:
        manifest = read_manifest(path)
    except ConfigError:
        if _old_format(path):
            raise
        manifest = None  # missing or damaged: the parts may still prove the configuration
    if manifest is not None and manifest["digest"] != digest:
        diffs = fingerprint_differences(manifest["fingerprint"], fp) or [
            f"fingerprint {manifest['digest']} -> {digest}"
        ]
        msg = (
            f"store {path} was made with another configuration ({'; '.join(diffs)}); "
            "resume with the sweep file it was made with, or pass --force-new to replace it"
        )
        raise ParameterError(msg)
    scan = _scan(path, None)
    foreign = {t: r["fingerprint"] for t, r in scan.rows.items() if r["fingerprint"] != digest}
    if manifest is None and foreign:
        name = next(iter(foreign))
        msg = (
            f"{path / 'sweep.json'}: missing or damaged sweep manifest, and parts such as "
            f"{name}.parquet were computed with another configuration; resume with the sweep "
            "file the store was made with, or pass --force-new to replace it"
        )
        raise ConfigError(msg)
    damaged = list(scan.damaged) + [
        (_parts(path) / f"{t}.parquet", f"computed with another configuration (fingerprint {f})")
        for t, f in foreign.items()
    ]
    done = frozenset(t for t, r in scan.rows.items() if r["status"] == "ok" and t not in foreign)
    notes = () if manifest is not None else (f"rewrote the damaged {path / 'sweep.json'}",)
    return StorePlan(
        path,
        fp,
        digest,
        quarantine=tuple(damaged),
        done=done,
        repair_manifest=manifest is None,
        created=created,
        notes=notes,
    )


def _old_format(path: Path) -> bool:
    try:
        data = json.loads((path / "sweep.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False
    return isinstance(data, dict) and data.get("format") in _OLD_FORMATS


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two directories (Linux ``renameat2(RENAME_EXCHANGE)``); False if n/a."""
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    at_fdcwd, rename_exchange = -100, 2
    return int(fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange)) == 0


def _replace_store(path: Path) -> None:
    """Replace ``path`` by a new empty store holding this process's lock, atomically."""
    new = path.parent / f".{path.name}.new-{os.getpid()}"
    if new.exists():
        shutil.rmtree(new)
    new.mkdir()
    _parts(new).mkdir()
    (new / ".lock").write_text(_me())
    if _exchange(new, path):
        shutil.rmtree(new)  # now the old store
        return
    old = path.parent / f".{path.name}.old-{os.getpid()}"
    os.replace(path, old)
    os.replace(new, path)
    shutil.rmtree(old)


def apply_plan(plan: StorePlan, cfg: SweepConfig) -> list[Path]:
    """Carry out a :class:`StorePlan` (replace, quarantine, manifest); return quarantined files."""
    path = plan.store
    if plan.replace:
        try:
            _replace_store(path)
        except OSError as exc:
            msg = (
                f"store {path}: cannot replace it ({exc.strerror or exc}); remove it yourself "
                "or choose another --out / [sweep] store"
            )
            raise ParameterError(msg) from exc
    _parts(path).mkdir(parents=True, exist_ok=True)
    for tmp in [*_parts(path).glob(".*.tmp"), *path.glob(".sweep.json.*.tmp")]:
        tmp.unlink(missing_ok=True)  # temp files of a killed writer
    moved: list[Path] = []
    if plan.quarantine:
        qdir = path / "quarantine"
        qdir.mkdir(exist_ok=True)
        for part, _why in plan.quarantine:
            dest = qdir / f"{part.name}.{time.time_ns()}"
            os.replace(part, dest)
            moved.append(dest)
    _write_manifest(path, cfg, plan.fingerprint, plan.digest)
    return moved
