"""Sweep files: ``[sweep]``, ``[grid]``, ``[options]`` validated with pydantic.

A sweep file is TOML::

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

The task count (the product of the grid's lengths) is computed from the
file before any value list or task is built and checked against the task
budget (:func:`servoshape.budget.check_count`, ``SERVOSHAPE_TASKS``).  Every
value must be finite; every grid point is validated against the kind's
parameter model, so a bad value fails before any task is submitted, with a
one-line :class:`~servoshape.errors.ConfigError` naming the file and key.
"""

from __future__ import annotations

__all__ = ["SweepConfig", "load_config"]

import hashlib
import itertools
import json
import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pydantic

from ..budget import check_count
from ..errors import ConfigError, ServoshapeError
from .registry import NAME_RE, Task, canonical, get_kind, make_task, task_kinds

#: Version of the fingerprint layout (part of every fingerprint).
FINGERPRINT_FORMAT = 2


class _Range(pydantic.BaseModel):
    model_config = pydantic.ConfigDict(extra="forbid", allow_inf_nan=False)
    start: float
    stop: float
    step: float | None = None
    num: int | None = pydantic.Field(default=None, ge=1)
    log: bool = False


class _SweepSection(pydantic.BaseModel):
    model_config = pydantic.ConfigDict(extra="forbid")
    name: str = pydantic.Field(pattern=NAME_RE.pattern)
    kind: str
    seed: int = 0
    store: str | None = pydantic.Field(default=None, min_length=1)
    description: str = ""


class _File(pydantic.BaseModel):
    model_config = pydantic.ConfigDict(extra="forbid")
    sweep: _SweepSection
    grid: dict[str, Any] = {}
    options: dict[str, Any] = {}


_RANGE_HINT = "a [grid] range is a table {start, stop, step|num, log} of finite numbers"


def _parse_range(key: str, val: Mapping[str, Any], where: str) -> _Range:
    try:
        return _Range.model_validate(dict(val))
    except pydantic.ValidationError as exc:
        err = exc.errors()[0]
        sub = ".".join(str(p) for p in err["loc"])
        msg = (
            f"{where}: key 'grid.{key}.{sub}': {err['msg']} (got {err.get('input')!r}); "
            f"{_RANGE_HINT}"
        )
        raise ConfigError(msg) from exc


def _range_count(key: str, r: _Range, where: str) -> float:
    """Number of values of a range, computed without building them (inf if unbounded)."""
    if (r.step is None) == (r.num is None):
        msg = (
            f"{where}: [grid] key {key!r}: a range needs exactly one of 'step' or 'num'; "
            f"got step={r.step}, num={r.num}"
        )
        raise ConfigError(msg)
    if r.log and (r.num is None or r.start <= 0 or r.stop <= 0):
        msg = (
            f"{where}: [grid] key {key!r}: log=true needs 'num' and start, stop > 0; "
            f"got start={r.start}, stop={r.stop}, num={r.num}"
        )
        raise ConfigError(msg)
    if r.num is not None:
        return float(r.num)
    step = float(r.step)  # type: ignore[arg-type]
    if step == 0 or (r.stop - r.start) * step < 0:
        msg = (
            f"{where}: [grid] key {key!r}: step {step} does not go from {r.start} "
            f"to {r.stop}; use a non-zero step with the sign of stop - start"
        )
        raise ConfigError(msg)
    q = (r.stop - r.start) / step
    return math.floor(q + 1e-9) + 1.0 if math.isfinite(q) else math.inf


def _expand_range(r: _Range, count: int) -> list[float | int]:
    if r.log:
        vals = np.asarray(np.geomspace(r.start, r.stop, count), dtype=float)
    elif r.num is not None:
        vals = np.linspace(r.start, r.stop, count)
    else:
        vals = np.asarray(r.start + float(r.step or 0.0) * np.arange(count), dtype=float)
    ints = all(float(v).is_integer() for v in (r.start, r.stop, r.step or 1.0)) and r.num is None
    return [round(float(v)) if ints else float(v) for v in vals]


def _non_finite(value: Any) -> float | None:
    """The first NaN / inf float inside ``value`` (lists and tables searched), else None."""
    if isinstance(value, float) and not math.isfinite(value):
        return value
    if isinstance(value, list | tuple):
        for v in value:
            bad = _non_finite(v)
            if bad is not None:
                return bad
    if isinstance(value, dict):
        return _non_finite(list(value.values()))
    return None


def _summary(values: Any) -> str:
    if isinstance(values, list) and len(values) > 6:
        return f"{len(values)} values {values[0]!r}..{values[-1]!r}"
    return repr(values)


@dataclass(frozen=True)
class SweepConfig:
    """A validated sweep: kind, grid, fixed options, seed and store.

    Parameters
    ----------
    name : str
        Sweep name.
    kind : str
        Registered task kind.
    grid : dict of str to tuple
        Swept parameters and their values, in file order (the last key varies
        fastest).
    options : dict
        Fixed parameters of every task.
    seed : int
        Base seed.
    store : Path or None
        Result store directory.
    source : str
        Where the config came from (file path, or ``"<dict>"``).
    description : str
        Free text.

    Examples
    --------
    >>> cfg = SweepConfig.from_dict(
    ...     {"sweep": {"name": "demo", "kind": "sleep"},
    ...      "grid": {"value": [1.0, 2.0]}, "options": {"seconds": 0.0}})
    >>> cfg.n_tasks, cfg.tasks()[1].params["value"]
    (2, 2.0)
    >>> sorted(cfg.fingerprint())
    ['format', 'grid', 'kind', 'kind_version', 'options', 'seed', 'servoshape']
    """

    name: str
    kind: str
    grid: dict[str, tuple[Any, ...]]
    options: dict[str, Any]
    seed: int = 0
    store: Path | None = None
    source: str = "<dict>"
    description: str = ""
    _tasks: tuple[Task, ...] = field(default=(), repr=False, compare=False)

    @classmethod
    def from_dict(
        cls, data: Mapping[str, Any], *, source: str = "<dict>", base: Path | None = None
    ) -> SweepConfig:
        """Validate a parsed sweep file (``[sweep]``, ``[grid]``, ``[options]``).

        The task count is checked against the task budget before any value
        list is expanded; then every grid point is validated against the
        kind's parameter model.

        Raises
        ------
        ConfigError
            Naming ``source``, the key, the rule and the value received.
        BudgetError
            If the grid holds more tasks than ``SERVOSHAPE_TASKS``.
        """
        where = source
        try:
            f = _File.model_validate(dict(data))
        except pydantic.ValidationError as exc:
            err = exc.errors()[0]
            loc = [str(p) for p in err["loc"]]
            key = ".".join(loc) or "?"
            if err["type"] == "extra_forbidden":
                hint = (
                    "valid sections are [sweep], [grid], [options]; [sweep] keys are "
                    f"{sorted(_SweepSection.model_fields)}"
                )
            else:
                hint = "see the example in servoshape.sweep's docstring"
            msg = f"{where}: key {key!r}: {err['msg']} (got {err.get('input')!r}); {hint}"
            raise ConfigError(msg) from exc
        sec = f.sweep
        kinds = task_kinds()
        if sec.kind not in kinds:
            msg = (
                f"{where}: [sweep] key 'kind': unknown task kind {sec.kind!r}; "
                f"registered kinds are {sorted(kinds)}"
            )
            raise ConfigError(msg)
        kind = kinds[sec.kind]
        for section, keys in (("grid", f.grid), ("options", f.options)):
            for key in keys:
                if key not in kind.param_names:
                    msg = (
                        f"{where}: [{section}] key {key!r}: not a parameter of kind "
                        f"{kind.name!r}; its parameters are {list(kind.param_names)}"
                    )
                    raise ConfigError(msg)
        both = sorted(set(f.grid) & set(f.options))
        if both:
            msg = (
                f"{where}: keys {both} are in both [grid] and [options]; "
                "a parameter is either swept or fixed"
            )
            raise ConfigError(msg)
        for section, table in (("grid", f.grid), ("options", f.options)):
            for key, val in table.items():
                if section == "grid" and isinstance(val, dict):
                    continue  # a range: its fields are checked by name below
                bad = _non_finite(val)
                if bad is not None:
                    msg = (
                        f"{where}: [{section}] key {key!r}: {bad} is not a finite number; "
                        "sweep values must be finite (NaN and inf are refused)"
                    )
                    raise ConfigError(msg)
        # sizes first: count every grid key without building its values
        ranges: dict[str, _Range] = {}
        counts: dict[str, float] = {}
        for key, val in f.grid.items():
            if isinstance(val, dict):
                ranges[key] = _parse_range(key, val, where)
                counts[key] = _range_count(key, ranges[key], where)
            elif isinstance(val, list):
                counts[key] = float(len(val))
            else:
                msg = (
                    f"{where}: key 'grid.{key}': got {val!r}; a [grid] value is a list or a "
                    "table {start, stop, step|num, log}"
                )
                raise ConfigError(msg)
            if counts[key] == 0:
                msg = f"{where}: [grid] key {key!r}: the list is empty; give at least one value"
                raise ConfigError(msg)
        sizes = " x ".join(f"{k} {c:.4g}" for k, c in counts.items()) or "no grid: 1"
        check_count(
            f"{where}: [grid]",
            math.prod(counts.values()),
            what=f"the task count ({sizes})",
            fix="shorten the [grid] lists or ranges",
        )
        grid: dict[str, tuple[Any, ...]] = {}
        for key, val in f.grid.items():
            vals = _expand_range(ranges[key], int(counts[key])) if key in ranges else list(val)
            grid[key] = tuple(vals)
        store = None
        if sec.store is not None:
            store = Path(sec.store)
            if base is not None and not store.is_absolute():
                store = base / store
        cfg = cls(
            sec.name,
            sec.kind,
            grid,
            dict(f.options),
            sec.seed,
            store,
            source,
            sec.description,
        )
        object.__setattr__(cfg, "_tasks", cfg._build_tasks())
        return cfg

    @property
    def n_tasks(self) -> int:
        """Number of grid points."""
        return math.prod(len(v) for v in self.grid.values())

    def tasks(self) -> list[Task]:
        """The tasks of the grid, in product order (last grid key fastest)."""
        return list(self._tasks or self._build_tasks())

    def _build_tasks(self) -> tuple[Task, ...]:
        kind = get_kind(self.kind)
        check_count(f"{self.source}: [grid]", self.n_tasks, what="the task count")
        keys = list(self.grid)
        out: list[Task] = []
        seen: dict[str, int] = {}
        for seq, combo in enumerate(itertools.product(*self.grid.values())):
            raw = {**self.options, **dict(zip(keys, combo))}
            try:
                model = kind.params.model_validate(raw)
            except pydantic.ValidationError as exc:
                err = exc.errors()[0]
                key = ".".join(str(p) for p in err["loc"])
                point = {k: raw[k] for k in keys}
                text = err["msg"].removeprefix("Value error, ")
                if key:
                    section = "[grid]" if key.split(".")[0] in self.grid else "[options]"
                    msg = (
                        f"{self.source}: {section} key {key!r} at grid point {point}: "
                        f"{text} (got {err.get('input')!r}); fix the value in {section}"
                    )
                else:  # a rule across parameters (model validator)
                    msg = (
                        f"{self.source}: grid point {point} with [options] {self.options}: "
                        f"{text}; fix [grid] or [options]"
                    )
                raise ConfigError(msg) from exc
            except ServoshapeError as exc:  # e.g. unknown plant, raised by a validator
                msg = f"{self.source}: grid point {dict(zip(keys, combo))}: {exc}"
                raise ConfigError(msg) from exc
            params = model.model_dump(mode="json")
            try:
                task = make_task(kind, seq, params, self.seed)
            except (TypeError, ValueError) as exc:  # a validated value JSON cannot hold
                msg = (
                    f"{self.source}: grid point {dict(zip(keys, combo))}: parameters "
                    f"{params} cannot be stored ({exc}); use finite numbers, strings, lists"
                )
                raise ConfigError(msg) from exc
            if task.task_id in seen:
                msg = (
                    f"{self.source}: grid points {seen[task.task_id]} and {seq} are the same "
                    f"task ({params}); remove the duplicate values from [grid]"
                )
                raise ConfigError(msg)
            seen[task.task_id] = seq
            out.append(task)
        return tuple(out)

    def to_dict(self) -> dict[str, Any]:
        """The config as plain JSON types (what the store's manifest records)."""
        return {
            "sweep": {
                "name": self.name,
                "kind": self.kind,
                "seed": self.seed,
                "description": self.description,
            },
            "grid": {k: list(v) for k, v in self.grid.items()},
            "options": dict(self.options),
        }

    def fingerprint(self) -> dict[str, Any]:
        """Everything that changes the results of this sweep, as JSON types.

        ``servoshape`` (package version), ``kind`` and ``kind_version``,
        ``seed``, ``grid`` (every swept key with its validated values, in
        grid order) and ``options`` (every other parameter of the kind with
        its validated value, defaults included, so that writing a default
        out or leaving it implicit is the same sweep).  ``name``,
        ``description`` and the store path are not part of it.
        """
        from .._version import __version__

        kind = get_kind(self.kind)
        tasks = self.tasks()
        first = tasks[0].params if tasks else {}
        grid = {
            k: [json.loads(v) for v in dict.fromkeys(canonical(t.params[k]) for t in tasks)]
            for k in self.grid
        }
        return {
            "format": FINGERPRINT_FORMAT,
            "servoshape": __version__,
            "kind": kind.name,
            "kind_version": kind.version,
            "seed": self.seed,
            "grid": grid,
            "options": {k: v for k, v in first.items() if k not in self.grid},
        }

    @property
    def digest(self) -> str:
        """Short hash of :meth:`fingerprint` (stored in the manifest and in every part)."""
        return fingerprint_digest(self.fingerprint())


def fingerprint_digest(fp: Mapping[str, Any]) -> str:
    """The 16-hex-digit hash of a fingerprint's canonical JSON."""
    return hashlib.sha256(canonical(dict(fp)).encode()).hexdigest()[:16]


def fingerprint_differences(stored: Mapping[str, Any], now: Mapping[str, Any]) -> list[str]:
    """What differs between two fingerprints, one short ``key: old -> new`` text per key.

    Examples
    --------
    >>> fingerprint_differences({"seed": 0, "options": {"a": 1}},
    ...                         {"seed": 0, "options": {"a": 2}})
    ['options.a: 1 -> 2']
    """
    out: list[str] = []
    for key in dict.fromkeys([*stored, *now]):
        a, b = stored.get(key), now.get(key)
        if a == b:
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            for sub in dict.fromkeys([*a, *b]):
                if a.get(sub, "<unset>") != b.get(sub, "<unset>"):
                    old = _summary(a[sub]) if sub in a else "<not swept>"
                    new = _summary(b[sub]) if sub in b else "<not swept>"
                    out.append(f"{key}.{sub}: {old} -> {new}")
        else:
            out.append(f"{key}: {_summary(a)} -> {_summary(b)}")
    return out


def load_config(path: str | os.PathLike[str]) -> SweepConfig:
    """Read and validate a sweep TOML file.

    Parameters
    ----------
    path : path-like
        The TOML file; a relative ``store`` is resolved against its folder.

    Raises
    ------
    ConfigError
        Naming the file, the key, the rule and the value received.
    BudgetError
        If the grid holds more tasks than the task budget.

    Examples
    --------
    >>> load_config("no-such-sweep.toml")
    Traceback (most recent call last):
    ...
    servoshape.errors.ConfigError: sweep config 'no-such-sweep.toml' does not exist; ...
    """
    p = Path(path)
    if not p.exists():
        msg = (
            f"sweep config {str(p)!r} does not exist; pass a TOML file (see examples/sweep_*.toml)"
        )
        raise ConfigError(msg)
    if not p.is_file():
        msg = f"sweep config {str(p)!r} is not a file; pass a TOML file"
        raise ConfigError(msg)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        msg = f"{p}: not UTF-8 text (byte {exc.start}); save the sweep file as UTF-8"
        raise ConfigError(msg) from exc
    except OSError as exc:
        msg = f"{p}: cannot be read ({exc.strerror or exc}); check the path and permissions"
        raise ConfigError(msg) from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = f"{p}: not valid TOML ({exc}); fix the syntax"
        raise ConfigError(msg) from exc
    return SweepConfig.from_dict(data, source=str(p), base=p.parent)
