"""The solver contract: one status enum, one result record, one back-end record.

Every back end module (:mod:`.highs`, :mod:`.daqp`, :mod:`.piqp`,
:mod:`.conic`) maps its solver's own status codes to :class:`SolverStatus`
through an explicit table; a code that is not in the table is
:attr:`SolverStatus.UNKNOWN`, which is a failure (never optimal).
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "BIG",
    "BackEnd",
    "QPResult",
    "SolverStatus",
    "finite_rows",
    "map_status",
]

import importlib
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from ..._io import dataclass_to_dict
from ...errors import SolverError

Array = np.ndarray
BIG = 1e30


class SolverStatus(StrEnum):
    """Outcome of one solve, whatever the back end (a ``str``: ``== "optimal"`` works).

    Only :attr:`OPTIMAL` is a usable answer; :attr:`INFEASIBLE` is the back
    end's own verdict (a proof only where a module says so); every other
    value is a failure.

    Examples
    --------
    >>> SolverStatus.OPTIMAL == "optimal", SolverStatus.UNKNOWN.ok
    (True, False)
    """

    OPTIMAL = "optimal"
    INACCURATE = "inaccurate"  # converged to reduced accuracy only
    INFEASIBLE = "infeasible"
    UNBOUNDED = "unbounded"
    INFEASIBLE_OR_UNBOUNDED = "infeasible_or_unbounded"
    MAX_ITER = "max_iter"
    TIME_LIMIT = "time_limit"
    NUMERICAL = "numerical"  # factorisation / cycling / nonconvex breakdown
    INTERRUPTED = "interrupted"
    ERROR = "error"  # bad model or settings, solver crash
    UNKNOWN = "unknown"  # a status the table does not know: a failure

    @property
    def ok(self) -> bool:
        """The status is :attr:`OPTIMAL`."""
        return self is SolverStatus.OPTIMAL


def map_status(table: Mapping[str, SolverStatus], raw: str) -> SolverStatus:
    """Look up the back end's own status name; unknown names are :attr:`SolverStatus.UNKNOWN`.

    Examples
    --------
    >>> map_status({"SOLVED": SolverStatus.OPTIMAL}, "PIQP_UNSOLVED")
    <SolverStatus.UNKNOWN: 'unknown'>
    """
    return table.get(raw, SolverStatus.UNKNOWN)


@dataclass(frozen=True)
class QPResult:
    """Outcome of one QP solve.

    Attributes
    ----------
    x : ndarray or None
        The point (only when ``status`` is optimal).
    status : SolverStatus
        Mapped status.
    solver : str
        Back-end name.
    detail : str
        Free text (the raw status, an exception message).
    raw : str
        The back end's own status code, as text.
    """

    x: Array | None
    status: SolverStatus
    solver: str
    detail: str = ""
    raw: str = ""

    @property
    def optimal(self) -> bool:
        """``status`` is optimal and a point is present."""
        return self.status.ok and self.x is not None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`).

        ``status`` as its string.
        """
        return dataclass_to_dict(self)


@dataclass(frozen=True)
class BackEnd:
    """A registered solver back end: its name, what it solves and what it needs.

    Attributes
    ----------
    name : str
        The name used by ``solver=...`` (one of :data:`~.SOLVER_NAMES`).
    kinds : tuple of str
        Problems it solves: ``"lp"`` (the feasibility LPs), ``"qp"``, ``"sdp"``.
    modules : tuple of str
        Python modules it imports.
    extra : str or None
        The servoshape extra that installs them (``None``: a core dependency).
    description : str
        One line for listings.
    """

    name: str
    kinds: tuple[str, ...]
    modules: tuple[str, ...]
    extra: str | None
    description: str

    def available(self) -> bool:
        """Every module imports."""
        try:
            self.require()
        except SolverError:
            return False
        return True

    def require(self) -> None:
        """Import the modules or raise :class:`SolverError` naming the extra to install.

        Examples
        --------
        >>> BackEnd("x", ("qp",), ("no_such_module_xyz",), "conic", "").require()
        Traceback (most recent call last):
        ...
        servoshape.errors.SolverError: solver='x' needs ... pip install 'servoshape[conic]'...
        """
        missing = []
        for mod in self.modules:
            try:
                importlib.import_module(mod)
            except ImportError:
                missing.append(mod)
        if missing:
            how = (
                f"pip install 'servoshape[{self.extra}]'"
                if self.extra
                else f"pip install {' '.join(missing)} (a core dependency of servoshape)"
            )
            msg = (
                f"solver={self.name!r} needs the Python module(s) {', '.join(missing)}, "
                f"which are not installed; install them with: {how}, or choose another solver"
            )
            raise SolverError(msg)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`)."""
        return dataclass_to_dict(self)


def finite_rows(G: Array, lo: Array, hi: Array) -> tuple[Array, Array, Array]:
    """Rows with at least one finite bound; infinite bounds as ``-+BIG``."""
    keep = np.isfinite(lo) | np.isfinite(hi)
    return (
        G[keep],
        np.where(np.isfinite(lo[keep]), lo[keep], -BIG),
        np.where(np.isfinite(hi[keep]), hi[keep], BIG),
    )
