"""The one search over ``k*``: smallest ``k`` of a monotone tri-state test.

A test answers ``"feasible"`` (with a point), ``"infeasible"`` (proven) or
``"unknown"`` (a solver that stopped at its work limit, or failed).  The
search never takes ``"unknown"`` as proven: it moves the lower end of the
bracket (the point was not shown feasible) and clears :attr:`Smallest.proven`.
Used by the seek's Table I bisection (:mod:`.problem`) and by the scenario
and population LPs (:mod:`servoshape.population`).
"""

from __future__ import annotations

__all__ = ["Smallest", "smallest_feasible"]

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from .._io import dataclass_to_dict

Test = Callable[[int], tuple[str, Any]]


@dataclass(frozen=True)
class Smallest:
    """Outcome of :func:`smallest_feasible`.

    Attributes
    ----------
    k : int or None
        Smallest ``k`` shown feasible (None: none in the range).
    x : object
        The test's point at ``k``.
    proven : bool
        ``k - 1`` was proven infeasible, or is the open lower end when that
        end is virtual (``lo < 0``).
    tests : int
        Calls of the test.
    """

    k: int | None
    x: Any
    proven: bool
    tests: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`).

        ``x`` converted as far as it is arrays and numbers.
        """
        return dataclass_to_dict(self)


def smallest_feasible(
    test: Test,
    lo: int,
    hi: int,
    *,
    start: Literal["top", "bottom"] = "top",
    unknown: Literal["infeasible", "feasible"] = "infeasible",
) -> Smallest:
    """Smallest ``k`` in ``(lo, hi]`` with ``test(k)`` feasible (monotone in ``k``).

    ``start="top"`` tests ``hi`` first, then bisects (Table I);
    ``start="bottom"`` gallops up (``lo + 1``, ``lo + 2``, ``lo + 4``, ...) to
    the first feasible ``k`` and bisects the last step (cheap when the answer
    is near ``lo``).  ``unknown="feasible"`` takes an unknown answer as feasible
    (a *lower bound* must be proven: the bound stays valid); by default it is
    not shown feasible.

    Examples
    --------
    >>> def test(k):
    ...     return ("feasible", k) if k >= 7 else ("infeasible", None)
    >>> r = smallest_feasible(test, -1, 40)
    >>> r.k, r.proven
    (7, True)
    >>> smallest_feasible(test, 3, 40, start="bottom").k
    7
    >>> smallest_feasible(lambda k: ("unknown", None), -1, 9).k is None
    True
    """
    n = 0

    def run(k: int) -> tuple[str, Any]:
        nonlocal n
        n += 1
        state, x = test(k)
        if state == "unknown" and unknown == "feasible":
            return "feasible", x
        return state, x

    proven = lo < 0
    if start == "top":
        state, x = run(hi)
        if state != "feasible":
            return Smallest(None, None, False, n)
        best, best_x = hi, x
    else:
        base, step = lo, 1
        while True:
            c = min(base + step, hi)
            state, x = run(c)
            if state == "feasible":
                best, best_x = c, x
                break
            if c >= hi:
                return Smallest(None, None, False, n)
            lo, proven, step = c, state == "infeasible", 2 * step
    while best - lo > 1:
        mid = (best + lo) // 2
        state, x = run(mid)
        if state == "feasible":
            best, best_x = mid, x
        else:
            lo, proven = mid, state == "infeasible"
    return Smallest(best, best_x, proven, n)
