"""Tests of the solver contract (servoshape.seek.solvers): status maps, registry, extras."""

from __future__ import annotations

import sys
from typing import Any, get_args

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.errors import ParameterError, SolverError
from servoshape.lti import DiscreteModel
from servoshape.seek import ClosedLoop, seek
from servoshape.seek import solvers as S
from servoshape.seek.solvers import SolverStatus
from servoshape.seek.solvers.conic import CVXPY_STATUS
from servoshape.seek.solvers.daqp import DAQP_STATUS, daqp_status
from servoshape.seek.solvers.highs import HIGHS_STATUS, highs_status
from servoshape.seek.solvers.piqp import PIQP_STATUS, piqp_status

QP1 = (
    np.eye(1),
    np.array([-2.0]),
    np.ones((1, 1)),
    np.array([-1.0]),
    np.array([1.0]),
    np.array([-np.inf]),
    np.array([np.inf]),
)


def _loop() -> ClosedLoop:
    G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    return ClosedLoop.from_plant(G)


def test_names_literal_and_registry_agree() -> None:
    assert S.SOLVER_NAMES == get_args(S.SolverName)
    assert set(S.SOLVER_NAMES) == {"auto", *S.SOLVERS}
    assert set(S.LP_SOLVERS) <= set(S.SOLVERS)
    assert set(S.QP_SOLVERS) <= set(S.SOLVERS)
    for name in S.QP_SOLVERS:
        assert set(S.SOLVERS[name].kinds) & {"qp", "sdp"}
    for name in S.LP_SOLVERS:
        assert "lp" in S.SOLVERS[name].kinds


def test_every_installed_highs_status_is_mapped() -> None:
    import highspy

    names = [n for n in dir(highspy.HighsModelStatus) if n.startswith("k")]
    assert set(names) <= set(HIGHS_STATUS)
    assert highs_status(highspy.HighsModelStatus.kOptimal) is SolverStatus.OPTIMAL
    assert highs_status(highspy.HighsModelStatus.kUnknown) is SolverStatus.UNKNOWN


def test_every_installed_piqp_status_is_mapped() -> None:
    import piqp

    names = [n for n in dir(piqp) if n.startswith("PIQP_")]
    assert set(names) <= set(PIQP_STATUS)
    # only SOLVED is optimal: the substring test "SOLVED" in "PIQP_UNSOLVED" was the bug
    assert [n for n in names if piqp_status(getattr(piqp, n)).ok] == ["PIQP_SOLVED"]


@pytest.mark.parametrize(
    ("table", "lookup", "raw"),
    [
        (HIGHS_STATUS, highs_status, "kSomethingNew"),
        (PIQP_STATUS, piqp_status, "PIQP_SOLVED_MAYBE"),
        (DAQP_STATUS, daqp_status, 3),
        (CVXPY_STATUS, S.conic.cvxpy_status, "optimal_but_new"),
    ],
)
def test_unknown_statuses_are_failures(table: dict[str, Any], lookup: Any, raw: Any) -> None:
    assert str(raw) not in table
    st = lookup(raw)
    assert st is SolverStatus.UNKNOWN
    assert not st.ok


def test_only_optimal_is_ok() -> None:
    assert [s for s in SolverStatus if s.ok] == [SolverStatus.OPTIMAL]
    assert S.conic.cvxpy_status("optimal_inaccurate") is SolverStatus.INACCURATE


class _FakePiqp:
    """A PIQP dense solver whose solve() returns a status chosen by the test."""

    status: Any = None

    def __init__(self) -> None:
        self.settings = type("Settings", (), {})()
        self.result = type("Result", (), {"x": np.array([123.0])})()

    def setup(self, *args: Any, **kwargs: Any) -> None:
        self.result.x = np.full(args[0].shape[0], 123.0)

    def solve(self) -> Any:
        return type(self).status


@pytest.mark.parametrize("name", ["PIQP_UNSOLVED", "PIQP_NUMERICS", "PIQP_MAX_ITER_REACHED"])
def test_piqp_unsolved_is_not_optimal(monkeypatch: pytest.MonkeyPatch, name: str) -> None:
    import piqp

    monkeypatch.setattr(_FakePiqp, "status", getattr(piqp, name))
    monkeypatch.setattr(piqp, "DenseSolver", _FakePiqp)
    res = S.qp_piqp(*QP1)
    assert res.status is PIQP_STATUS[name]
    assert not res.optimal
    assert res.x is None
    assert res.raw == name
    # through seek(): the QP failed, so the answer is the (checked) LP point, not "optimal"
    out = seek(_loop(), 4.0, 0.05, u_max=1.0, control_horizon=10, horizon=30, solver="piqp")
    assert out.feasible
    assert out.status == "feasible"
    assert "LP point" in out.solver
    assert np.all(np.abs(out.r) < 100.0)  # the fake point (123) was not used


def test_piqp_solved_is_optimal() -> None:
    res = S.qp_piqp(*QP1)
    assert res.optimal
    assert_allclose(res.x, [1.0], atol=1e-8)


@pytest.mark.parametrize("name", ["daqp", "piqp", "highs"])
def test_solve_qp_dispatch(name: S.QPSolver) -> None:
    res = S.solve_qp(name, *QP1)
    assert res.optimal
    assert res.solver == name
    assert_allclose(res.x, [1.0], atol=1e-6)


def test_solve_qp_rejects_unknown() -> None:
    with pytest.raises(ParameterError, match=r"QP solver must be one of"):
        S.solve_qp("osqp", *QP1)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ["clarabel", "cvxpy"])
def test_missing_extra_names_it(monkeypatch: pytest.MonkeyPatch, name: str) -> None:
    monkeypatch.setitem(sys.modules, "cvxpy", None)  # import cvxpy -> ImportError
    with pytest.raises(SolverError, match=r"pip install 'servoshape\[conic\]'"):
        S.check_solver(name)
    with pytest.raises(SolverError, match=rf"solver='{name}' needs .*cvxpy"):
        seek(_loop(), 4.0, 0.05, u_max=1.0, control_horizon=10, horizon=30, solver=name)
    assert not S.SOLVERS[name].available()


def test_unknown_solver_name() -> None:
    with pytest.raises(ParameterError, match=r"solver must be one of \['auto'"):
        S.check_solver("osqp")
