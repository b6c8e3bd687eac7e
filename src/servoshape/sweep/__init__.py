"""Parameter sweeps on dask.distributed with a resumable, crash-safe, fingerprinted store.

A sweep is a TOML file (:mod:`~servoshape.sweep.config`)::

    [sweep]
    name = "zhou-variants"
    kind = "simulate"          # a registered task kind (see task_kinds())
    seed = 0                   # base seed; every task gets its own derived seed
    store = "zhou.sweep"       # result store, relative to the TOML file

    [grid]                     # the Cartesian product of these lists
    variant = [0, 1, 2, 3, 4]
    width = { start = 20, stop = 60, step = 20 }    # 20, 40, 60 (stop inclusive)

    [options]                  # fixed parameters of every task
    plant = "zhou2005"

Every grid point is a task whose id is a hash of its kind, kind version,
seed and *all* its validated parameters (defaults included) as canonical
JSON, so the id does not depend on the order of the grid or on who wrote
the file.  The task count is checked against the task budget before any
task is built.

The package:

============  ==============================================================
module        holds
============  ==============================================================
``config``    :class:`SweepConfig`, :func:`load_config` (pydantic-validated
              TOML grids, sizes checked first, the configuration fingerprint)
``store``     the Parquet-part store: manifest, fingerprint check, damaged
              parts detected and quarantined, :func:`read_records`,
              :func:`load_store`, :func:`store_status`
``engine``    :func:`run_sweep` (serial, local dask cluster or a scheduler
              address), :func:`run_task`, clean SIGINT / SIGTERM handling
``registry``  :func:`register_task_kind`, :func:`task_kinds`, tasks and ids
``simulate``  kind ``simulate``: open-loop response metrics of a plant variant
``profile``   kind ``profile``: time-optimal (optionally shaped) seek profile
``seek``      kind ``seek``: closed-loop reference shaping (servoshape.seek)
``loopshape`` kind ``loopshape``: Chen 2013 Q filter on the nss-v1 loop
``sleep``     kind ``sleep``: engine diagnostics
``export``    :func:`export_seek_table` from a ``profile`` store
============  ==============================================================

Results are plain scalars (float, int, bool, str) per task; a task that
raises stores ``status = "error"`` and the message, so one infeasible seek
does not stop a thousand-task sweep.

dask, distributed and pyarrow are the optional extra ``servoshape[sweep]``
and are imported only when a sweep runs on a cluster or touches the store;
``n_workers=0`` runs the tasks serially in this process without dask (the
debugging path; the store is still written).

Examples
--------
>>> from servoshape.sweep import SweepConfig, task_kinds
>>> cfg = SweepConfig.from_dict({"sweep": {"name": "s", "kind": "simulate"},
...                              "grid": {"variant": [0, 1]}})
>>> cfg.n_tasks, "simulate" in task_kinds()
(2, True)
"""

from __future__ import annotations

__all__ = [
    "SweepConfig",
    "SweepInterrupted",
    "SweepResult",
    "Task",
    "TaskContext",
    "TaskKind",
    "export_seek_table",
    "load_config",
    "load_store",
    "read_records",
    "register_task_kind",
    "run_sweep",
    "run_task",
    "store_status",
    "task_kinds",
]

# the built-in kinds register themselves on import
from . import loopshape, profile, seek, simulate, sleep  # noqa: F401
from .config import SweepConfig, load_config
from .engine import SweepInterrupted, SweepResult, run_sweep, run_task
from .export import export_seek_table
from .registry import Task, TaskContext, TaskKind, register_task_kind, task_kinds
from .store import load_store, read_records, store_status
