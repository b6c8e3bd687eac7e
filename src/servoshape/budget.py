"""Size budgets: refuse work that cannot fit before allocating it.

Every entry point that builds something whose size follows from its input
(samples of a profile or a simulation, a prediction matrix, a Q filter's
order, a sweep's task count) computes that size first and calls one of the
checks here.  A size over budget raises :class:`~servoshape.errors.BudgetError`
(a ``ParameterError``, so the CLI prints one line and exits 2) naming the
parameter, what would be built, its size, the budget and the fix.

The budgets are this machine's (24 GiB, 2 cores) with margin and can be set
per process by environment variables or per block with :func:`budget`:

========================  =================================  ==========
variable                  meaning                            default
========================  =================================  ==========
``SERVOSHAPE_MEMORY``     bytes one object may take          4 GiB
``SERVOSHAPE_SAMPLES``    samples of one time series         2**27
``SERVOSHAPE_TASKS``      tasks of one sweep                 200 000
``SERVOSHAPE_SEEK``       samples a seek may need to settle  1500
========================  =================================  ==========

The seek budget bounds the work of a search over horizons: a length whose
settle time must exceed it (by the reach bound of ``u_max``,
:func:`servoshape.seek.precheck.check_seek_budget`) is refused before any
solve.  1500 covers boettcher2012's 1e5-track seek (``k* = 1126``, about
10 s); its 1e6-track seek (``k* >= 2189``) ran for more than 25 minutes.

Values accept suffixes ``k M G`` (powers of 1000) and ``KiB MiB GiB``.

Examples
--------
>>> check_samples("distance", 1000, what="profile samples")
1000
>>> with budget(samples=100):
...     check_samples("distance", 1000, what="profile samples")
Traceback (most recent call last):
...
servoshape.errors.BudgetError: distance: profile samples would be 1000 samples, ...
"""

from __future__ import annotations

__all__ = ["Budgets", "budget", "check_bytes", "check_count", "check_samples", "current"]

import math
import os
import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace

from .errors import BudgetError

_GIB = 1024**3
_SUFFIX = {
    "": 1,
    "k": 10**3,
    "m": 10**6,
    "g": 10**9,
    "t": 10**12,
    "kib": 1024,
    "mib": 1024**2,
    "gib": 1024**3,
    "tib": 1024**4,
}


@dataclass(frozen=True)
class Budgets:
    """The size budgets in force.

    Parameters
    ----------
    memory : int
        Bytes one array or matrix may take.
    samples : int
        Samples one time series (profile, simulation, reference) may hold.
    tasks : int
        Tasks one sweep may hold.
    seek : int
        Samples a seek with automatic horizons may need to settle.
    """

    memory: int = 4 * _GIB
    samples: int = 2**27
    tasks: int = 200_000
    seek: int = 1500

    def to_dict(self) -> dict[str, int]:
        """JSON-ready record, one key per budget (``budget`` sits below ``_io``)."""
        return asdict(self)


_OVERRIDE: list[Budgets] = []


def _parse(name: str, text: str) -> int:
    m = re.fullmatch(r"\s*([0-9.eE+]+)\s*([a-zA-Z]*)\s*", text)
    unit = m.group(2).lower().rstrip("b") if m else ""
    unit = {"ki": "kib", "mi": "mib", "gi": "gib", "ti": "tib"}.get(unit, unit)
    if m is None or unit not in _SUFFIX:
        msg = (
            f"{name} must be a size such as 4GiB, 2e8 or 500k; got {text!r}; "
            "fix the environment variable"
        )
        raise BudgetError(msg)
    try:
        value = float(m.group(1)) * _SUFFIX[unit]
    except ValueError as exc:
        msg = f"{name} must be a size such as 4GiB, 2e8 or 500k; got {text!r}"
        raise BudgetError(msg) from exc
    if not math.isfinite(value) or value < 1:
        msg = f"{name} must be finite and >= 1; got {text!r}"
        raise BudgetError(msg)
    return int(value)


def current() -> Budgets:
    """The budgets in force: the innermost :func:`budget` block, else the environment.

    Examples
    --------
    >>> current().tasks >= 1
    True
    """
    if _OVERRIDE:
        return _OVERRIDE[-1]
    base = Budgets()
    env = {
        "memory": "SERVOSHAPE_MEMORY",
        "samples": "SERVOSHAPE_SAMPLES",
        "tasks": "SERVOSHAPE_TASKS",
        "seek": "SERVOSHAPE_SEEK",
    }
    values = {k: _parse(v, os.environ[v]) for k, v in env.items() if os.environ.get(v)}
    return replace(base, **values) if values else base


@contextmanager
def budget(
    *,
    memory: int | None = None,
    samples: int | None = None,
    tasks: int | None = None,
    seek: int | None = None,
) -> Iterator[Budgets]:
    """Run a block under other budgets (``None`` keeps the one in force).

    Examples
    --------
    >>> with budget(tasks=10) as b:
    ...     b.tasks
    10
    """
    cur = current()
    new = replace(
        cur,
        memory=cur.memory if memory is None else int(memory),
        samples=cur.samples if samples is None else int(samples),
        tasks=cur.tasks if tasks is None else int(tasks),
        seek=cur.seek if seek is None else int(seek),
    )
    _OVERRIDE.append(new)
    try:
        yield new
    finally:
        _OVERRIDE.pop()


def _size(n: float) -> float:
    try:
        v = float(n)
    except (TypeError, ValueError, OverflowError):
        return math.inf
    return v if math.isfinite(v) else math.inf


def check_samples(parameter: str, n: float, *, what: str, fix: str | None = None) -> int:
    """Return ``n`` as an int if a series of ``n`` samples is within budget.

    Parameters
    ----------
    parameter : str
        The input that sets the size (named in the message).
    n : float
        Number of samples (may be inf or NaN: refused).
    what : str
        What would be built (``"profile samples"``).
    fix : str, optional
        How to get under budget; default ``reduce <parameter>``.
    """
    lim = current().samples
    v = _size(n)
    if not v <= lim:
        shown = "inf" if math.isinf(v) else f"{v:.4g}"
        msg = (
            f"{parameter}: {what} would be {shown} samples, over the budget of {lim:.4g} "
            f"(SERVOSHAPE_SAMPLES); {fix or 'reduce ' + parameter} or raise the budget"
        )
        raise BudgetError(msg)
    return int(v)


def check_bytes(parameter: str, nbytes: float, *, what: str, fix: str | None = None) -> int:
    """Return ``nbytes`` as an int if one object of that size is within budget.

    Examples
    --------
    >>> check_bytes("horizon", 8 * 1000 * 1000, what="prediction matrix")
    8000000
    """
    lim = current().memory
    v = _size(nbytes)
    if not v <= lim:
        shown = "inf" if math.isinf(v) else f"{v / _GIB:.3g} GiB"
        msg = (
            f"{parameter}: {what} would take {shown}, over the memory budget of "
            f"{lim / _GIB:.3g} GiB (SERVOSHAPE_MEMORY); {fix or 'reduce ' + parameter} "
            "or raise the budget"
        )
        raise BudgetError(msg)
    return int(v)


def check_count(parameter: str, count: float, *, what: str, fix: str | None = None) -> int:
    """Return ``count`` as an int if a sweep of that many tasks is within budget.

    Examples
    --------
    >>> check_count("grid", 12, what="sweep tasks")
    12
    """
    lim = current().tasks
    v = _size(count)
    if not v <= lim:
        shown = "inf" if math.isinf(v) else f"{v:.4g}"
        msg = (
            f"{parameter}: {what} would be {shown}, over the budget of {lim:.4g} "
            f"(SERVOSHAPE_TASKS); {fix or 'reduce ' + parameter} or raise the budget"
        )
        raise BudgetError(msg)
    return int(v)
