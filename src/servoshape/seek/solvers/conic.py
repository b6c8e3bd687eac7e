"""Conic back ends through cvxpy: the SDP (39) with Clarabel, and the LP/QP in cvxpy.

Needs the extra ``servoshape[conic]`` (``cvxpy``, ``clarabel``); without it
every function here raises :class:`~servoshape.errors.SolverError` naming
the extra.  Status map: cvxpy's status strings to
:class:`~._base.SolverStatus` (``optimal_inaccurate`` is *inaccurate*, not
optimal).
"""

from __future__ import annotations

__all__ = [
    "CLARABEL_MODULES",
    "CVXPY_MODULES",
    "CVXPY_STATUS",
    "cvxpy_status",
    "lp_cvxpy",
    "qp_cvxpy",
    "sdp_cvxpy",
]

from typing import Any, Literal

import numpy as np

from ._base import BackEnd, QPResult, SolverStatus, map_status

Array = np.ndarray
CVXPY_MODULES = ("cvxpy",)
CLARABEL_MODULES = ("cvxpy", "clarabel")
S = SolverStatus

#: cvxpy ``Problem.status`` -> status (cvxpy.settings of 1.5-1.9).
CVXPY_STATUS: dict[str, SolverStatus] = {
    "optimal": S.OPTIMAL,
    "optimal_inaccurate": S.INACCURATE,
    "infeasible": S.INFEASIBLE,
    "infeasible_inaccurate": S.INACCURATE,
    "unbounded": S.UNBOUNDED,
    "unbounded_inaccurate": S.INACCURATE,
    "infeasible_or_unbounded": S.INFEASIBLE_OR_UNBOUNDED,
    "user_limit": S.MAX_ITER,
    "solver_error": S.NUMERICAL,
}


def cvxpy_status(status: Any) -> SolverStatus:
    """Map a cvxpy status string through :data:`CVXPY_STATUS` (``None``: ``UNKNOWN``).

    Examples
    --------
    >>> cvxpy_status("optimal"), cvxpy_status("optimal_inaccurate")
    (<SolverStatus.OPTIMAL: 'optimal'>, <SolverStatus.INACCURATE: 'inaccurate'>)
    >>> cvxpy_status(None)
    <SolverStatus.UNKNOWN: 'unknown'>
    """
    return map_status(CVXPY_STATUS, str(status))


def _cvxpy(name: Literal["clarabel", "cvxpy"]) -> Any:
    """Import cvxpy (and Clarabel for ``"clarabel"``) or raise SolverError naming the extra."""
    mods = CLARABEL_MODULES if name == "clarabel" else CVXPY_MODULES
    BackEnd(name, ("qp",), mods, "conic", "").require()
    import cvxpy as cp

    return cp


def sdp_cvxpy(
    H: Array, f: Array, G: Array, lo: Array, hi: Array, clo: Array, chi: Array
) -> QPResult:
    """Solve the QP as the SDP (39) with cvxpy + Clarabel.

    With ``H = 2 Theta_1`` and the Cholesky factor ``Theta_1 = L L'``, the
    cost is ``J = |L' r + w|^2 + c`` and ``gamma >= J`` is the linear matrix
    inequality ``[[gamma - c, (L' r + w)'], [L' r + w, I]] >= 0`` -- the
    Schur complement (37) after a congruence with ``diag(1, L')``, which
    avoids forming ``Theta_1^-1``.  ``M_constr`` of (38) is diagonal, so its
    PSD condition is the elementwise rows ``lo <= G r <= hi``.

    Examples
    --------
    >>> r = sdp_cvxpy(np.eye(1), np.array([-2.0]), np.ones((1, 1)), np.array([-1.0]),
    ...               np.array([1.0]), np.array([-np.inf]), np.array([np.inf]))
    >>> r.status, round(float(r.x[0]), 4)
    (<SolverStatus.OPTIMAL: 'optimal'>, 1.0)
    """
    cp = _cvxpy("clarabel")
    n = H.shape[0]
    Th = 0.5 * (H + H.T) / 2.0  # Theta_1 with J = r' Th r + f' r
    Th = Th + 1e-12 * np.trace(Th) / n * np.eye(n)
    L = np.linalg.cholesky(Th)
    w = np.linalg.solve(L, 0.5 * f)  # J = |L' r + w|^2 - |w|^2
    c = -float(w @ w)
    r = cp.Variable(n)
    gamma = cp.Variable()
    v = L.T @ r + w
    Mopt = cp.bmat(
        [
            [cp.reshape(gamma - c, (1, 1), order="C"), cp.reshape(v, (1, n), order="C")],
            [cp.reshape(v, (n, 1), order="C"), np.eye(n)],
        ]
    )
    cons = [0.5 * (Mopt + Mopt.T) >> 0, *_cvxpy_rows(cp, r, G, lo, hi, clo, chi)]
    prob = cp.Problem(cp.Minimize(gamma), cons)
    try:
        prob.solve(solver="CLARABEL", tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11)
    except cp.error.SolverError as exc:
        return QPResult(None, S.NUMERICAL, "clarabel", str(exc), raw="solver_error")
    return _result(prob.status, r.value, "clarabel")


def _cvxpy_rows(
    cp: Any, r: Any, G: Array, lo: Array, hi: Array, clo: Array, chi: Array
) -> list[Any]:
    cons = []
    fu, fl = np.isfinite(hi), np.isfinite(lo)
    if np.any(fu):
        cons.append(G[fu] @ r <= hi[fu])
    if np.any(fl):
        cons.append(G[fl] @ r >= lo[fl])
    if np.any(np.isfinite(chi)):
        m = np.isfinite(chi)
        cons.append(r[np.flatnonzero(m)] <= chi[m])
    if np.any(np.isfinite(clo)):
        m = np.isfinite(clo)
        cons.append(r[np.flatnonzero(m)] >= clo[m])
    return cons


def lp_cvxpy(
    G: Array, lo: Array, hi: Array, clo: Array, chi: Array
) -> tuple[Literal["feasible", "infeasible", "unknown"], Array | None]:
    """Feasibility LP posed in cvxpy (default solver, no warm start, pitfall P4)."""
    cp = _cvxpy("cvxpy")
    r = cp.Variable(G.shape[1])
    prob = cp.Problem(cp.Minimize(0), _cvxpy_rows(cp, r, G, lo, hi, clo, chi))
    try:
        prob.solve(warm_start=False)
    except cp.error.SolverError:
        return "unknown", None
    st = cvxpy_status(prob.status)
    if st is S.OPTIMAL and r.value is not None:
        return "feasible", np.asarray(r.value, float)
    if st is S.INFEASIBLE:
        return "infeasible", None
    return "unknown", None


def qp_cvxpy(
    H: Array, f: Array, G: Array, lo: Array, hi: Array, clo: Array, chi: Array
) -> QPResult:
    """The QP posed in cvxpy with its default solver."""
    cp = _cvxpy("cvxpy")
    n = H.shape[0]
    Hs = 0.5 * (H + H.T) + 1e-12 * np.trace(H) / n * np.eye(n)
    L = np.linalg.cholesky(Hs)
    r = cp.Variable(n)
    prob = cp.Problem(
        cp.Minimize(0.5 * cp.sum_squares(L.T @ r) + f @ r),
        _cvxpy_rows(cp, r, G, lo, hi, clo, chi),
    )
    try:
        prob.solve(warm_start=False)
    except cp.error.SolverError as exc:
        return QPResult(None, S.NUMERICAL, "cvxpy", str(exc), raw="solver_error")
    return _result(prob.status, r.value, "cvxpy")


def _result(status: Any, value: Any, name: str) -> QPResult:
    st = cvxpy_status(status)
    if st is S.OPTIMAL and value is not None:
        return QPResult(np.asarray(value, float), st, name, str(status), raw=str(status))
    return QPResult(None, st, name, str(status), raw=str(status))
