"""PIQP back end (proximal interior point, dense).

Needs ``piqp`` (a core dependency).  Status map: PIQP's ``Status`` member
names to :class:`~._base.SolverStatus`; ``PIQP_UNSOLVED`` and any name not
in the table are failures.
"""

from __future__ import annotations

__all__ = ["MODULES", "PIQP_STATUS", "piqp_status", "qp_piqp"]

from typing import Any

import numpy as np

from ._base import BIG, QPResult, SolverStatus, finite_rows, map_status

Array = np.ndarray
MODULES = ("piqp",)
S = SolverStatus

#: ``piqp.Status`` member name -> status (every member of piqp 0.4-0.6).
PIQP_STATUS: dict[str, SolverStatus] = {
    "PIQP_SOLVED": S.OPTIMAL,
    "PIQP_MAX_ITER_REACHED": S.MAX_ITER,
    "PIQP_PRIMAL_INFEASIBLE": S.INFEASIBLE,
    "PIQP_DUAL_INFEASIBLE": S.UNBOUNDED,
    "PIQP_NUMERICS": S.NUMERICAL,
    "PIQP_UNSOLVED": S.UNKNOWN,
    "PIQP_INVALID_SETTINGS": S.ERROR,
}


def piqp_status(status: Any) -> SolverStatus:
    """Map a ``piqp.Status`` (or its name) through :data:`PIQP_STATUS`.

    Examples
    --------
    >>> piqp_status("PIQP_SOLVED"), piqp_status("PIQP_UNSOLVED")
    (<SolverStatus.OPTIMAL: 'optimal'>, <SolverStatus.UNKNOWN: 'unknown'>)
    """
    name = status if isinstance(status, str) else str(getattr(status, "name", status))
    return map_status(PIQP_STATUS, name.rsplit(".", 1)[-1])


def qp_piqp(H: Array, f: Array, G: Array, lo: Array, hi: Array, clo: Array, chi: Array) -> QPResult:
    """Solve the dense QP with PIQP (proximal interior point), tight tolerances.

    Examples
    --------
    >>> r = qp_piqp(np.eye(1), np.array([-2.0]), np.ones((1, 1)), np.array([-1.0]),
    ...             np.array([1.0]), np.array([-np.inf]), np.array([np.inf]))
    >>> r.status, round(float(r.x[0]), 6)
    (<SolverStatus.OPTIMAL: 'optimal'>, 1.0)
    """
    import piqp

    Gf, lof, hif = finite_rows(G, lo, hi)
    s = piqp.DenseSolver()
    s.settings.eps_abs = 1e-10
    s.settings.eps_rel = 1e-11
    s.settings.max_iter = 500
    kw: dict[str, Any] = {}
    if np.any(np.isfinite(clo)):
        kw["x_l"] = np.where(np.isfinite(clo), clo, -np.inf)
    if np.any(np.isfinite(chi)):
        kw["x_u"] = np.where(np.isfinite(chi), chi, np.inf)
    if Gf.shape[0]:
        kw["G"] = np.asfortranarray(Gf)
        kw["h_l"] = np.where(lof <= -BIG, -np.inf, lof)
        kw["h_u"] = np.where(hif >= BIG, np.inf, hif)
    s.setup(np.asfortranarray(H), np.asarray(f, float), **kw)
    raw = s.solve()
    st = piqp_status(raw)
    name = str(getattr(raw, "name", raw))
    if st is S.OPTIMAL:
        return QPResult(np.asarray(s.result.x, float).copy(), st, "piqp", name, raw=name)
    return QPResult(None, st, "piqp", name, raw=name)
