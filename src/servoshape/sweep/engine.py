"""Running sweeps: serially in process, or on dask.distributed (a local cluster or a scheduler).

:func:`run_sweep` checks the store against the configuration's fingerprint
(refusing a resume with another configuration), starts the engine, then
writes the manifest and submits only the tasks not yet stored; each result
is written as its own part the moment it arrives.

**Interrupts.**  SIGINT (Ctrl-C) and SIGTERM stop a running sweep at once
(well within 1 s of the signal): results already stored stay (a part is never
half written: writes are atomic and a signal that arrives during one waits for
it), every task not yet finished is cancelled, results that workers had
finished are stored for at most ``_DRAIN_S`` (0.1 s; the rest are recomputed
by a resume), the worker processes of a local cluster are killed (they hold no
part of the store: the client writes every part) and the client and cluster
are closed with ``_CLOSE_S`` timeouts, and :class:`SweepInterrupted` (a
``KeyboardInterrupt``) is raised with the count of stored tasks; a resume
finishes the sweep.  The worker processes of a local cluster ignore both
signals (they are stopped by the client), so a Ctrl-C in a terminal prints no
worker tracebacks.  A second signal while results are being stored stops at
once (the store stays consistent: it is all-or-nothing per part).
"""

from __future__ import annotations

__all__ = ["SweepInterrupted", "SweepResult", "run_sweep", "run_task"]

import contextlib
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

from .._io import unstaged
from ..errors import ParameterError
from .config import SweepConfig, load_config
from .registry import Scalar, Task, TaskContext, TaskKind, get_kind, make_task, missing_extra
from .store import StorePlan, apply_plan, check_store_path, lock, plan_store, write_part

# ------------------------------------------------------------------ signals

#: seconds a SIGINT / SIGTERM still spends storing results that workers had finished
_DRAIN_S = 0.1
#: timeout (s) of closing the client and the cluster after a SIGINT / SIGTERM
_CLOSE_S = 0.5


class SweepInterrupted(KeyboardInterrupt):
    """A sweep stopped by SIGINT or SIGTERM; its store is consistent and a resume finishes it.

    Attributes
    ----------
    signum : int
        The signal (``signal.SIGINT`` or ``signal.SIGTERM``).
    exit_code : int
        ``128 + signum`` (130 for SIGINT, 143 for SIGTERM), what a shell reports.
    store : Path
        The store.
    n_stored, n_tasks : int
        Tasks with a stored result, tasks of the grid.
    """

    def __init__(self, signum: int, store: Path, n_stored: int, n_tasks: int) -> None:
        self.signum = int(signum)
        self.exit_code = 128 + self.signum
        self.store = store
        self.n_stored = n_stored
        self.n_tasks = n_tasks
        name = signal.Signals(self.signum).name
        super().__init__(
            f"interrupted by {name}: {n_stored} of {n_tasks} tasks stored in {store}; "
            "resume the sweep to finish it"
        )


class _Stop(BaseException):
    """Raised by the signal handler in the main thread (not an ``Exception``: tasks cannot
    catch it)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


class _Signals:
    """SIGINT / SIGTERM -> :class:`_Stop` in the main thread, deferred inside critical parts."""

    def __init__(self) -> None:
        self.pending: int | None = None
        self._depth = 0
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, old in self._old.items():
            signal.signal(s, old)
        self._old.clear()

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        if self._depth and self.pending is None:
            self.pending = signum  # finish the critical part first
            return
        raise _Stop(signum)

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """Hold a signal until the block ends (a second signal does not wait)."""
        self._depth += 1
        try:
            yield
        finally:
            self._depth -= 1
            if not self._depth and self.pending is not None:
                signum, self.pending = self.pending, None
                raise _Stop(signum)


# ------------------------------------------------------------------ tasks


def _scalar(name: str, v: Any) -> Scalar:
    import numpy as np

    if isinstance(v, bool | np.bool_):
        return bool(v)
    if isinstance(v, int | np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        return float(v)
    if isinstance(v, str):
        return v
    msg = f"task output {name!r} must be a scalar (float, int, bool, str); got {type(v).__name__}"
    raise ParameterError(msg)


def _param_value(v: Any) -> Any:
    from .registry import canonical

    # lists / tables in parameters are stored as canonical JSON text (one column)
    return canonical(v) if isinstance(v, list | dict) else v


def _execute(kind: TaskKind, task: Task, digest: str = "") -> dict[str, Any]:
    """Run one task (on a worker or in process) and return its store row."""
    started = time.time()
    t0 = time.perf_counter()
    row: dict[str, Any] = {
        "task_id": task.task_id,
        "seq": task.seq,
        "kind": task.kind,
        "status": "ok",
        "error": "",
    }
    try:
        params = kind.params.model_validate(task.params)
        out = dict(kind.func(params, TaskContext(task.task_id, task.seed)))
        missing = [k for k in kind.outputs if k not in out]
        extra = [k for k in out if k not in kind.outputs]
        if missing or extra:
            msg = (
                f"task kind {kind.name!r} returned keys {sorted(out)}; declared outputs are "
                f"{list(kind.outputs)} (missing {missing}, undeclared {extra})"
            )
            raise ParameterError(msg)
        res = {k: _scalar(k, out[k]) for k in kind.outputs}
    except Exception as exc:
        row["status"] = "error"
        row["error"] = f"{type(exc).__name__}: {exc}"[:2000]
        res = {}
    row["elapsed_s"] = time.perf_counter() - t0
    row["started_at"] = started
    row["finished_at"] = time.time()
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    row["fingerprint"] = digest
    row.update({k: _param_value(v) for k, v in task.params.items()})
    row.update(res)
    return row


def run_task(kind: str, params: Mapping[str, Any], *, seed: int = 0) -> dict[str, Any]:
    """Run one task of ``kind`` in this process and return its results.

    Parameters
    ----------
    kind : str
        Registered task kind.
    params : mapping
        Its parameters (defaults filled in).
    seed : int, optional
        Base seed (as in ``[sweep] seed``).

    Returns
    -------
    dict
        The declared outputs.

    Raises
    ------
    ServoshapeError
        Whatever the task raises (a sweep stores it instead).

    Examples
    --------
    >>> r = run_task("simulate", {"plant": "zhou2005", "variant": 1, "width": 40})
    >>> r["input_samples"], r["settled"]
    (80, True)
    """
    k = get_kind(kind)
    model = k.params.model_validate(dict(params))
    task = make_task(k, 0, model.model_dump(mode="json"), seed)
    out = dict(k.func(model, TaskContext(task.task_id, task.seed)))
    return {name: _scalar(name, out[name]) for name in k.outputs}


# ------------------------------------------------------------------ sweeps


@dataclass(frozen=True)
class SweepResult:
    """Summary of one :func:`run_sweep` call.

    Parameters
    ----------
    store : Path
        The result store.
    name, kind : str
        Sweep name and task kind.
    n_tasks : int
        Grid points.
    n_skipped : int
        Tasks already done in the store (resume) and not submitted.
    n_run : int
        Tasks run and stored by this call.
    n_failed : int
        Of those, tasks that raised (stored with ``status = "error"``).
    n_lost : int
        Tasks whose worker died (not stored; a resume runs them).
    elapsed_s : float
        Wall time of the call (s), cluster start included.
    scheduler : str
        ``"serial"``, ``"local:N"`` or the scheduler address.
    digest : str
        The configuration fingerprint's digest (in the manifest and every part).
    quarantined : tuple of str
        Damaged parts this call moved to ``STORE/quarantine/`` (and recomputed).
    notes : tuple of str
        Repairs made (e.g. a damaged manifest rewritten).
    """

    store: Path
    name: str
    kind: str
    n_tasks: int
    n_skipped: int
    n_run: int
    n_failed: int
    n_lost: int
    elapsed_s: float
    scheduler: str
    digest: str = ""
    quarantined: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()

    @property
    def complete(self) -> bool:
        """True when every task of the grid has a stored result."""
        return self.n_skipped + self.n_run == self.n_tasks

    def to_dict(self) -> dict[str, Any]:
        """Plain dictionary (the CLI's JSON keys)."""
        return {
            "store": str(self.store),
            "name": self.name,
            "kind": self.kind,
            "n_tasks": self.n_tasks,
            "n_skipped": self.n_skipped,
            "n_run": self.n_run,
            "n_failed": self.n_failed,
            "n_lost": self.n_lost,
            "complete": self.complete,
            "elapsed_s": self.elapsed_s,
            "scheduler": self.scheduler,
            "digest": self.digest,
            "quarantined": list(self.quarantined),
            "notes": list(self.notes),
        }


def _progress(enabled: bool) -> Any:
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        disable=not enabled,
        transient=False,
    )


def _store_path(cfg: SweepConfig, store: str | os.PathLike[str] | None) -> Path:
    if store is not None:
        if not str(store).strip():
            msg = "store must be a directory path; got an empty string; pass --out DIR"
            raise ParameterError(msg)
        return Path(store)
    if cfg.store is not None:
        return cfg.store
    base = Path(cfg.source).parent if cfg.source != "<dict>" else Path.cwd()
    return base / f"{cfg.name}.sweep"


def run_sweep(
    config: SweepConfig | str | os.PathLike[str],
    *,
    store: str | os.PathLike[str] | None = None,
    resume: bool = False,
    force_new: bool = False,
    scheduler: str | None = None,
    n_workers: int = 2,
    progress: bool = False,
    durable: bool = True,
    timeout: float = 20.0,
) -> SweepResult:
    """Run every task of a sweep and store each result as it finishes.

    Parameters
    ----------
    config : SweepConfig or path-like
        The sweep (a TOML path is read with :func:`load_config`).
    store : path-like, optional
        Store directory; default the config's ``store``, else
        ``<name>.sweep`` next to the config file (or in the working folder).
    resume : bool, optional
        Continue an existing store made with the same configuration (same
        fingerprint): tasks already stored with status ``ok`` are not
        submitted; damaged parts are quarantined and recomputed.  Without it
        a store holding results is an error.
    force_new : bool, optional
        Replace an existing store (atomically) and start over.
    scheduler : str, optional
        Address of a running dask scheduler (``tcp://host:port``) or a
        scheduler JSON file; default a new ``LocalCluster``.
    n_workers : int, optional
        Workers of the local cluster (processes, one thread each); ``0``
        runs the tasks serially in this process without dask.
    progress : bool, optional
        Show a rich progress bar on stderr (only if stderr is a terminal).
    durable : bool, optional
        fsync every part before renaming it (survives a power loss; costs a
        few ms per task).  ``False`` keeps the atomic rename, which is enough
        for a killed sweep (SIGKILL, OOM) to lose nothing.
    timeout : float, optional
        Seconds to wait for ``scheduler`` to answer.

    Returns
    -------
    SweepResult

    Raises
    ------
    ConfigError
        For an invalid sweep file or a damaged store that cannot be resumed.
    ParameterError
        For a store with results without ``resume`` / ``force_new``, a resume
        with another configuration (naming what differs), a store in use,
        or a scheduler that cannot be reached (the store is left as it was).
    SweepInterrupted
        On SIGINT / SIGTERM, after storing every result received.

    Examples
    --------
    >>> import tempfile
    >>> from servoshape.sweep import read_records
    >>> cfg = SweepConfig.from_dict({"sweep": {"name": "doc", "kind": "sleep"},
    ...     "grid": {"value": [1.0, 2.0, 3.0]}, "options": {"seconds": 0.0}})
    >>> with tempfile.TemporaryDirectory() as d:
    ...     r = run_sweep(cfg, store=f"{d}/s", n_workers=0)
    ...     again = run_sweep(cfg, store=f"{d}/s", n_workers=0, resume=True)
    ...     values = [row["result"] for row in read_records(f"{d}/s")]
    >>> r.n_run, again.n_skipped, again.n_run, values
    (3, 3, 0, [1.0, 2.0, 3.0])
    """
    t0 = time.perf_counter()
    cfg = config if isinstance(config, SweepConfig) else load_config(config)
    path = _store_path(cfg, store)
    if n_workers < 0 or (scheduler is None and n_workers > 64):
        msg = f"n_workers must be in 0..64 (0 = serial in this process); got {n_workers}"
        raise ParameterError(msg)
    if not timeout > 0:
        msg = f"timeout must be > 0 s; got {timeout}"
        raise ParameterError(msg)
    kind = get_kind(cfg.kind)
    tasks = cfg.tasks()
    created = check_store_path(path)
    counts = {"run": 0, "failed": 0, "lost": 0, "skipped": 0}
    info: dict[str, Any] = {"where": "none", "digest": "", "moved": [], "notes": ()}
    sig = _Signals()
    stopped: int | None = None
    with unstaged(), sig:  # every part persists at once (a resume reads them)
        try:
            try:
                path.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                msg = (
                    f"store {path}: cannot create it ({exc.strerror or exc}); choose another --out"
                )
                raise ParameterError(msg) from exc
            try:
                with lock(path):
                    plan = plan_store(
                        path, cfg, resume=resume, force_new=force_new, created=created
                    )
                    info["digest"] = plan.digest
                    counts["skipped"] = sum(t.task_id in plan.done for t in tasks)
                    _run(
                        cfg,
                        kind,
                        tasks,
                        plan,
                        sig,
                        counts,
                        info,
                        scheduler=scheduler,
                        n_workers=n_workers,
                        progress=progress,
                        durable=durable,
                        timeout=timeout,
                    )
            finally:
                if created and path.is_dir() and not any(path.iterdir()):
                    path.rmdir()  # nothing was stored: leave no trace
        except _Stop as stop:
            stopped = stop.signum
    if stopped is not None:
        raise SweepInterrupted(stopped, path, counts["skipped"] + counts["run"], len(tasks))
    return SweepResult(
        path,
        cfg.name,
        cfg.kind,
        len(tasks),
        counts["skipped"],
        counts["run"],
        counts["failed"],
        counts["lost"],
        time.perf_counter() - t0,
        info["where"],
        info["digest"],
        tuple(str(p) for p in info["moved"]),
        tuple(info["notes"]),
    )


def _run(
    cfg: SweepConfig,
    kind: TaskKind,
    tasks: list[Task],
    plan: StorePlan,
    sig: _Signals,
    counts: dict[str, int],
    info: dict[str, Any],
    *,
    scheduler: str | None,
    n_workers: int,
    progress: bool,
    durable: bool,
    timeout: float,
) -> None:
    path = plan.store
    serial = scheduler is None and n_workers == 0

    stored: set[str] = set()

    def record(row: dict[str, Any]) -> None:
        if row["task_id"] in stored:
            return
        with sig.deferred():  # a part is written whole, and counted
            write_part(path, row, durable)
            stored.add(row["task_id"])
            counts["run"] += 1
            counts["failed"] += row["status"] != "ok"

    with contextlib.ExitStack() as stack:
        client = None
        if serial:
            info["where"] = "serial"
        else:
            import logging

            # an interrupt silences dask's shutdown chatter (the cluster is closed after it,
            # so this callback, registered first, restores the level last)
            dask_log = logging.getLogger("distributed")
            stack.callback(dask_log.setLevel, dask_log.level)
            client, info["where"], cluster = _connect(stack, sig, scheduler, n_workers, timeout)
        with sig.deferred():
            info["moved"] = apply_plan(plan, cfg)
            info["notes"] = plan.notes
        todo = [t for t in tasks if t.task_id not in plan.done]
        counts["skipped"] = len(tasks) - len(todo)
        shown = progress and sys.stderr.isatty()
        with _progress(shown) as bar:
            job = bar.add_task(cfg.name, total=len(todo))
            if client is None:
                for t in todo:
                    record(_execute(kind, t, plan.digest))
                    bar.advance(job)
            else:
                try:
                    _run_dask(
                        client,
                        kind,
                        todo,
                        plan.digest,
                        record,
                        sig,
                        counts,
                        bar.advance,
                        job,
                    )
                except _Stop:
                    _shut_down(client, cluster)  # at once, before the stack closes them
                    raise


def _shut_down(client: Any, cluster: Any | None) -> None:
    """End an interrupted sweep's dask side at once (the store is not touched).

    The nannies of a local cluster are closed with their worker processes
    killed (a graceful close waits for each nanny's timeouts, seconds in all;
    a worker holds no part of the store, the client writes every part), then
    the client and the cluster are closed with ``_CLOSE_S`` timeouts; the exit
    stack's closes that follow are no-ops.
    """
    if cluster is not None:
        nannies = list((getattr(cluster, "workers", None) or {}).values())
        with contextlib.suppress(Exception):
            cluster.sync(_kill_workers, nannies, callback_timeout=2 * _CLOSE_S)
    with contextlib.suppress(Exception):
        client.close(timeout=_CLOSE_S)
    if cluster is not None:
        with contextlib.suppress(Exception):
            cluster.close(timeout=_CLOSE_S)


async def _kill_workers(nannies: list[Any]) -> None:
    """Close ``nannies`` and kill their worker processes (on the cluster's event loop)."""
    import asyncio

    closes = [asyncio.ensure_future(n.close(timeout=_CLOSE_S)) for n in nannies]
    await asyncio.sleep(0)  # each close has marked its nanny closing: no restart of a killed worker
    kill = getattr(signal, "SIGKILL", signal.SIGTERM)
    for n in nannies:
        pid = getattr(n, "pid", None)
        if isinstance(pid, int) and pid > 0 and pid != os.getpid():
            with contextlib.suppress(OSError):
                os.kill(pid, kill)
    if closes:
        await asyncio.wait(closes, timeout=2 * _CLOSE_S)


def _connect(
    stack: contextlib.ExitStack,
    sig: _Signals,
    scheduler: str | None,
    n_workers: int,
    timeout: float,
) -> tuple[Any, str, Any | None]:
    """Start a local cluster or connect to ``scheduler``; (client, description, local
    cluster or ``None``)."""
    try:
        import distributed
    except ImportError as exc:
        raise missing_extra("run_sweep on dask", exc) from exc
    import logging

    dist: Any = distributed  # untyped library: calls through Any

    if scheduler is None:
        from ._worker import QuietWorker

        with sig.deferred():  # a Ctrl-C during start-up stops once the cluster is up
            cluster = stack.enter_context(
                dist.LocalCluster(
                    n_workers=n_workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=":0",
                    worker_dashboard_address=":0",
                    silence_logs=logging.CRITICAL,
                    plugins=(QuietWorker(),),
                )
            )
            client = stack.enter_context(dist.Client(cluster))
        return client, f"local:{n_workers}", cluster
    sched_file = Path(scheduler)
    try:
        if sched_file.suffix == ".json":
            if not sched_file.is_file():
                msg = (
                    f"--scheduler {scheduler!r}: no such scheduler file; pass the file "
                    "`dask scheduler --scheduler-file` wrote, or tcp://host:port"
                )
                raise ParameterError(msg)
            client = dist.Client(scheduler_file=str(sched_file), timeout=f"{timeout}s")
        else:
            client = dist.Client(scheduler, timeout=f"{timeout}s")
    except ParameterError:
        raise
    except (OSError, ValueError, TypeError) as exc:
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        msg = (
            f"--scheduler {scheduler!r}: cannot connect within {timeout:g} s ({text}); pass "
            "the address a running `dask scheduler` prints (tcp://host:port) or its "
            "scheduler file; the store was not changed"
        )
        raise ParameterError(msg) from exc
    stack.enter_context(client)
    return client, str(getattr(client.scheduler, "address", scheduler)), None


def _run_dask(
    client: Any,
    kind: TaskKind,
    todo: list[Task],
    digest: str,
    record: Callable[[dict[str, Any]], None],
    sig: _Signals,
    counts: dict[str, int],
    advance: Callable[[Any], None],
    job: Any,
) -> None:
    import distributed

    dist: Any = distributed
    futures = [
        client.submit(
            _execute, kind, t, digest, key=f"servoshape-{kind.name}-{t.task_id}", pure=False
        )
        for t in todo
    ]
    handled: set[str] = set()
    try:
        for fut in dist.as_completed(futures):
            if fut.status == "finished":
                record(fut.result())
            else:  # the worker died or the task was cancelled: not stored, resume reruns it
                counts["lost"] += 1
            handled.add(fut.key)
            fut.release()
            advance(job)
    except _Stop:
        # every task not finished is cancelled at once; results already computed are
        # stored for at most _DRAIN_S (storing a backlog of thousands of parts would
        # keep a Ctrl-C waiting); the rest are left to a resume
        import logging

        logging.getLogger("distributed").setLevel(logging.CRITICAL + 1)
        with sig.deferred():
            done = [f for f in futures if f.key not in handled and f.status == "finished"]
            pending = [f for f in futures if f.key not in handled and f.status != "finished"]
            with contextlib.suppress(Exception):
                client.cancel(pending, force=True)
            until = time.monotonic() + _DRAIN_S
            for fut in done:
                if time.monotonic() > until:
                    break
                with contextlib.suppress(Exception):
                    record(fut.result(timeout=max(0.0, until - time.monotonic())))
            with contextlib.suppress(Exception):
                client.cancel(done, force=True)
        raise
