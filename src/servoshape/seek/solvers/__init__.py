"""Solver back ends of the seek LP (31), QP (32) and SDP (39): one contract, one registry.

One module per back end, each with an exact map from its solver's own
status codes to :class:`SolverStatus` and the Python modules it needs:

* :mod:`.highs` -- :class:`HighsLP`, the one LP layer (one persistent
  highspy model per LP; bound, cost and row edits keep the basis; one retry
  ladder; deterministic work limits -- a stop by the limit is "unknown",
  never infeasible; SIGINT / SIGTERM stop a run) and :func:`qp_highs`;
* :mod:`.daqp` -- :func:`qp_daqp` (condensed dense QP, dual active set) and
  :class:`DaqpFeasibility` (fast claims + phase-1 LP with checked Farkas
  certificates);
* :mod:`.piqp` -- :func:`qp_piqp` (dense proximal interior point);
* :mod:`.conic` -- :func:`sdp_cvxpy` (the SDP (39) with cvxpy + Clarabel) and
  :func:`lp_cvxpy`, :func:`qp_cvxpy` (the problems posed in cvxpy with its
  default solvers, the way the paper used CVX; a slow reference).  Extra
  ``servoshape[conic]``.

:data:`SOLVERS` is the registry (name -> :class:`BackEnd`);
:data:`SolverName` the ``Literal`` of every value ``seek(solver=...)``
accepts (``"auto"`` plus the back ends), :data:`LPSolver` and
:data:`QPSolver` the back ends of each kind.  :func:`solve_qp` dispatches a
QP by name.  All QPs are ``min 0.5 x' H x + f' x`` subject to
``lo <= G x <= hi`` and ``clo <= x <= chi``.

Examples
--------
>>> sorted(SOLVERS), SOLVERS["clarabel"].extra
(['clarabel', 'cvxpy', 'daqp', 'highs', 'piqp'], 'conic')
>>> r = solve_qp("daqp", np.eye(1), np.array([-2.0]), np.ones((1, 1)), np.array([-1.0]),
...              np.array([1.0]), np.array([-np.inf]), np.array([np.inf]))
>>> r.optimal, float(r.x[0])
(True, 1.0)
"""

from __future__ import annotations

__all__ = [
    "LP_SOLVERS",
    "QP_SOLVERS",
    "SOLVERS",
    "SOLVER_NAMES",
    "BackEnd",
    "DaqpFeasibility",
    "HighsLP",
    "LPSolver",
    "QPResult",
    "QPSolver",
    "SolverName",
    "SolverStatus",
    "check_solver",
    "lp_cvxpy",
    "qp_cvxpy",
    "qp_daqp",
    "qp_highs",
    "qp_piqp",
    "quiet_highs",
    "sdp_cvxpy",
    "solve_qp",
]

from typing import Literal, get_args

import numpy as np

from ...errors import ParameterError
from . import conic, daqp, highs, piqp
from ._base import BackEnd, QPResult, SolverStatus
from .conic import lp_cvxpy, qp_cvxpy, sdp_cvxpy
from .daqp import DaqpFeasibility, qp_daqp
from .highs import HighsLP, qp_highs, quiet_highs
from .piqp import qp_piqp

Array = np.ndarray

#: Every value of ``solver=`` in :func:`~servoshape.seek.seek`, ``seek_table``,
#: the CLI's ``--solver`` and the sweep's seek task.
SolverName = Literal["auto", "highs", "daqp", "piqp", "clarabel", "cvxpy"]
#: Back ends of the feasibility LPs (the search over ``k*``).
LPSolver = Literal["daqp", "highs", "cvxpy"]
#: Back ends of the minimum-energy QP (``"clarabel"``: the SDP (39)).
QPSolver = Literal["daqp", "piqp", "highs", "clarabel", "cvxpy"]

SOLVER_NAMES: tuple[str, ...] = get_args(SolverName)
LP_SOLVERS: tuple[str, ...] = get_args(LPSolver)
QP_SOLVERS: tuple[str, ...] = get_args(QPSolver)

#: The registry: back-end name -> what it solves and what it needs.
SOLVERS: dict[str, BackEnd] = {
    "highs": BackEnd(
        "highs", ("lp", "qp"), highs.MODULES, None, "HiGHS simplex LP / active-set QP"
    ),
    "daqp": BackEnd(
        "daqp", ("lp", "qp"), daqp.MODULES, None, "DAQP dual active set (fast claims, QP)"
    ),
    "piqp": BackEnd("piqp", ("qp",), piqp.MODULES, None, "PIQP dense proximal interior point"),
    "clarabel": BackEnd(
        "clarabel", ("sdp",), conic.CLARABEL_MODULES, "conic", "the SDP (39): cvxpy + Clarabel"
    ),
    "cvxpy": BackEnd(
        "cvxpy", ("lp", "qp"), conic.CVXPY_MODULES, "conic", "cvxpy default solvers (reference)"
    ),
}


def check_solver(solver: str) -> SolverName:
    """Return ``solver`` if it is a known name and its back end is installed.

    Raises
    ------
    ParameterError
        For an unknown name.
    SolverError
        When the back end's modules are missing (naming the extra to install).

    Examples
    --------
    >>> check_solver("daqp")
    'daqp'
    >>> check_solver("osqp")
    Traceback (most recent call last):
    ...
    servoshape.errors.ParameterError: solver must be one of ['auto', ...]; got 'osqp'
    """
    if solver not in SOLVER_NAMES:
        msg = f"solver must be one of {list(SOLVER_NAMES)}; got {solver!r}"
        raise ParameterError(msg)
    if solver != "auto":
        SOLVERS[solver].require()
    return solver  # type: ignore[return-value]


def solve_qp(
    solver: QPSolver,
    H: Array,
    f: Array,
    G: Array,
    lo: Array,
    hi: Array,
    clo: Array,
    chi: Array,
    *,
    x_start: Array | None = None,
) -> QPResult:
    """Solve ``min 0.5 x'Hx + f'x, lo <= G x <= hi, clo <= x <= chi`` with one back end.

    ``x_start`` warm-starts DAQP (ignored by the others).
    """
    if solver not in QP_SOLVERS:
        msg = f"QP solver must be one of {list(QP_SOLVERS)}; got {solver!r}"
        raise ParameterError(msg)
    SOLVERS[solver].require()
    if solver == "daqp":
        return qp_daqp(H, f, G, lo, hi, clo, chi, x_start=x_start)
    if solver == "piqp":
        return qp_piqp(H, f, G, lo, hi, clo, chi)
    if solver == "highs":
        return qp_highs(H, f, G, lo, hi, clo, chi)
    if solver == "clarabel":
        return sdp_cvxpy(H, f, G, lo, hi, clo, chi)
    return qp_cvxpy(H, f, G, lo, hi, clo, chi)
