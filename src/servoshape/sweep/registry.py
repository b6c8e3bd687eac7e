"""Task kinds and tasks: the registry every sweep module shares.

A *task kind* is a validated parameter model (pydantic), a function of those
parameters returning named scalars, and a version.  A *task* is one grid
point of a sweep: its parameters, a stable id (a hash of kind, kind
version, seed and every validated parameter) and a derived seed.
"""

from __future__ import annotations

__all__ = [
    "META_COLUMNS",
    "Task",
    "TaskContext",
    "TaskKind",
    "canonical",
    "get_kind",
    "make_task",
    "missing_extra",
    "register_task_kind",
    "task_kinds",
]

import hashlib
import json
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import pydantic

from .._io import dataclass_to_dict
from ..errors import ParameterError, SolverError

Scalar = float | int | bool | str
TaskFunc = Callable[[Any, "TaskContext"], Mapping[str, Any]]

#: Columns every stored row has besides the task's parameters and outputs.
META_COLUMNS = (
    "task_id",
    "seq",
    "kind",
    "status",
    "error",
    "elapsed_s",
    "started_at",
    "finished_at",
    "worker",
    "fingerprint",
)
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")


def missing_extra(what: str, exc: ImportError) -> SolverError:
    """The error for a missing ``servoshape[sweep]`` dependency."""
    msg = (
        f"{what} needs the optional dependencies of servoshape[sweep] "
        f"(dask[distributed], pyarrow); {exc.name or exc} is not installed; "
        "install them with: pip install 'servoshape[sweep]'"
    )
    return SolverError(msg)


class Params(pydantic.BaseModel):
    """Base of every built-in task kind's parameter model (unknown keys are errors)."""

    model_config = pydantic.ConfigDict(extra="forbid", frozen=True)


@dataclass(frozen=True)
class TaskContext:
    """What a task function knows besides its parameters.

    Parameters
    ----------
    task_id : str
        The task's stable id (hex).
    seed : int
        The task's own seed, derived from the sweep seed and the task id;
        seed ``numpy.random.default_rng(ctx.seed)`` with it.
    """

    task_id: str
    seed: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`)."""
        return dataclass_to_dict(self)


@dataclass(frozen=True)
class TaskKind:
    """A registered task kind: validated parameters in, named scalars out.

    Parameters
    ----------
    name : str
        The ``kind`` of a sweep file.
    func : callable
        ``func(params, ctx) -> Mapping[str, scalar]`` with ``params`` an
        instance of ``params`` and ``ctx`` a :class:`TaskContext`.  It must be
        importable by reference (a module-level function) so that dask
        workers can run it.
    params : type of pydantic.BaseModel
        The parameter model (field defaults are the kind's defaults).
    outputs : tuple of str
        The result names ``func`` returns, in table order.
    version : int
        Bump it when the computation changes: it is part of every task id
        and of the store's fingerprint, so stored results of the old version
        are not reused.
    description : str
        One line for listings.
    """

    name: str
    func: TaskFunc
    params: type[pydantic.BaseModel]
    outputs: tuple[str, ...]
    version: int = 1
    description: str = ""

    @property
    def param_names(self) -> tuple[str, ...]:
        """The parameter names of this kind."""
        return tuple(self.params.model_fields)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`).

        The task function and the parameter model (``func``, ``params``) left out.
        """
        return dataclass_to_dict(self, skip=("func", "params"))


_KINDS: dict[str, TaskKind] = {}


def register_task_kind(
    name: str,
    params: type[pydantic.BaseModel],
    outputs: Sequence[str],
    *,
    version: int = 1,
    description: str = "",
) -> Callable[[TaskFunc], TaskFunc]:
    """Decorator registering a task function under a sweep ``kind``.

    Parameters
    ----------
    name : str
        Kind name (letters, digits, ``_ - .``).
    params : type of pydantic.BaseModel
        Parameter model; use ``extra="forbid"`` so that typos are errors.
    outputs : sequence of str
        Names of the scalar results the function returns.
    version : int, optional
        Computation version (part of every task id).
    description : str, optional
        One line for listings.

    Examples
    --------
    >>> from servoshape.sweep import run_task
    >>> class _P(pydantic.BaseModel):
    ...     x: float = 0.0
    >>> @register_task_kind("square-doc", _P, ["y"], description="y = x^2")
    ... def _square(p, ctx):
    ...     return {"y": p.x**2}
    >>> run_task("square-doc", {"x": 3.0})["y"]
    9.0
    """
    if not NAME_RE.match(name):
        msg = f"task kind name must match {NAME_RE.pattern}; got {name!r}"
        raise ParameterError(msg)
    outs = tuple(str(o) for o in outputs)
    clash = (set(outs) | set(params.model_fields)) & set(META_COLUMNS)
    if clash or set(outs) & set(params.model_fields):
        bad = sorted(clash | (set(outs) & set(params.model_fields)))
        msg = (
            f"task kind {name!r}: names {bad} are used twice (reserved store columns are "
            f"{list(META_COLUMNS)}; outputs and parameters must differ); rename them"
        )
        raise ParameterError(msg)

    def deco(func: TaskFunc) -> TaskFunc:
        _KINDS[name] = TaskKind(name, func, params, outs, int(version), description)
        return func

    return deco


def task_kinds() -> dict[str, TaskKind]:
    """The registered task kinds by name.

    Examples
    --------
    >>> {"loopshape", "profile", "seek", "simulate", "sleep"} <= set(task_kinds())
    True
    """
    return dict(_KINDS)


def get_kind(name: str) -> TaskKind:
    """The registered kind ``name`` (``ParameterError`` listing the kinds if unknown)."""
    if name not in _KINDS:
        msg = f"unknown task kind {name!r}; registered kinds are {sorted(_KINDS)}"
        raise ParameterError(msg)
    return _KINDS[name]


@dataclass(frozen=True)
class Task:
    """One grid point of a sweep.

    Parameters
    ----------
    task_id : str
        Stable id: hash of kind, kind version, seed and parameters.
    seq : int
        Position in the grid (row order of the store).
    kind : str
        Task kind name.
    params : dict
        Validated parameters (defaults filled in), JSON types.
    seed : int
        The task's derived seed.
    """

    task_id: str
    seq: int
    kind: str
    params: dict[str, Any]
    seed: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`)."""
        return dataclass_to_dict(self)


def canonical(obj: Any) -> str:
    """Canonical JSON text (sorted keys, no spaces, no NaN): what ids and digests hash."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def make_task(kind: TaskKind, seq: int, params: dict[str, Any], seed: int) -> Task:
    """The task of ``kind`` with validated ``params`` at grid position ``seq``."""
    digest = hashlib.sha256(
        canonical(
            {"kind": kind.name, "version": kind.version, "seed": seed, "params": params}
        ).encode()
    ).hexdigest()
    return Task(digest[:20], seq, kind.name, params, int(digest[20:36], 16))
