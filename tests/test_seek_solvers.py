"""Tests of the solver contract (servoshape.seek.solvers): status maps, registry, extras."""

from __future__ import annotations

import sys
from typing import Any, get_args

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoshape.errors import ParameterError, SolverError
from servoshape.lti import DiscreteModel
from servoshape.seek import ClosedLoop, plant_seek_setup, seek, seek_table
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


# ---------------------------------------------------------------------- the one LP layer


def test_highspy_is_imported_only_in_the_solver_layer() -> None:
    """Every HiGHS call goes through seek/solvers (one ladder, one status map, one limit)."""
    import ast
    from pathlib import Path

    import servoshape

    root = Path(servoshape.__file__).parent
    layer = root / "seek" / "solvers"
    offenders = []
    for path in sorted(root.rglob("*.py")):
        if layer in path.parents:
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            if any(n == "highspy" or n.startswith("highspy.") for n in names):
                offenders.append(f"{path.relative_to(root)}:{node.lineno}")
    assert offenders == []


def _random_lp(n: int = 120, seed: int = 0) -> tuple[Any, ...]:
    rng = np.random.default_rng(seed)
    G = rng.standard_normal((2 * n, n))
    return G, rng.standard_normal(n), -np.ones(2 * n), np.ones(2 * n), -10 * np.ones(n)


@pytest.mark.parametrize("ladder", [("cold",), ("warm", "cold", "ipm"), ("dual", "primal")])
def test_a_work_limit_stop_is_unknown_never_infeasible(ladder: tuple[str, ...]) -> None:
    from servoshape.seek.solvers.highs import HighsLP

    G, c, lo, hi, clo = _random_lp()
    lp = HighsLP(G, cost=c, check=False)
    res = lp.solve(lo, hi, clo, -clo, work_limit=1, ladder=ladder)  # type: ignore[arg-type]
    assert res.status is SolverStatus.MAX_ITER
    assert res.limit_reached
    assert res.state == "unknown"
    assert res.x is None
    assert res.attempts == len(ladder)
    full = lp.solve(lo, hi, clo, -clo, ladder=("cold",))
    assert full.status is SolverStatus.OPTIMAL
    assert full.iterations > 1
    with pytest.raises(ParameterError, match="work_limit must be >= 1"):
        lp.solve(work_limit=0)


def test_deleting_basic_rows_keeps_the_basis_and_the_optimum() -> None:
    """Rows whose slack is basic go without a pivot; the checks follow the rows left."""
    from servoshape.seek.solvers.highs import HighsLP

    G, c, lo, hi, clo = _random_lp(seed=3)
    lp = HighsLP(G, cost=c, check=True)
    a = lp.solve(lo, hi, clo, -clo)
    lp.add_rows(np.ones((1, G.shape[1])), np.full(1, -1e6), np.full(1, 1e6))  # slack, basic
    basic = lp.basic_rows()
    assert basic.shape == (G.shape[0] + 1,)
    drop = np.flatnonzero(basic)
    lp.delete_rows(drop)
    assert lp.n_rows == G.shape[0] + 1 - drop.size
    b = lp.solve()
    assert b.status is SolverStatus.OPTIMAL
    assert b.iterations == 0  # the basis survived
    assert_allclose(b.x, a.x, rtol=0, atol=1e-9)
    with pytest.raises(ParameterError, match="delete_rows: row indices"):
        lp.delete_rows(np.array([lp.n_rows]))


def test_the_lp_layer_is_deterministic_and_keeps_edits() -> None:
    """Same LP, same edits: same point and the same iteration count; duals on request."""
    from servoshape.seek.solvers.highs import HighsLP

    G, c, lo, hi, clo = _random_lp(seed=3)
    runs = []
    for _ in range(2):
        lp = HighsLP(G, cost=c, check=True)
        a = lp.solve(lo, hi, clo, -clo, duals=True)
        lp.set_row_bounds(0.5 * lo, 0.5 * hi)  # only bounds change: warm
        b = lp.solve(duals=True)
        lp.set_cost(-c)
        lp.add_rows(np.ones((1, G.shape[1])), np.zeros(1), np.zeros(1))
        d = lp.solve()
        runs.append((a, b, d))
    for r1, r2 in zip(*runs):
        assert r1.status is r2.status is SolverStatus.OPTIMAL
        assert r1.iterations == r2.iterations
        assert_allclose(r1.x, r2.x, rtol=0, atol=0)
    a, b, d = runs[0]
    assert a.row_dual is not None
    assert a.row_dual.shape == (G.shape[0],)
    assert a.col_dual is not None
    assert a.col_dual.shape == (G.shape[1],)
    assert abs(float(np.sum(d.x))) <= 1e-7  # the added row holds
    assert b.iterations < a.iterations  # warm from the previous basis
    state, x = a  # the tuple form of earlier releases
    assert state == "feasible"
    assert x is not None


def test_the_same_table_twice_gives_the_same_answers_and_work() -> None:
    """Deterministic limits: k*, evidence, LP and iteration counts repeat exactly."""
    from servoshape.seek.solvers.highs import WORK

    setup = plant_seek_setup("boettcher2012")
    lengths = [1.0, 3.0, 10.0, 25.0]  # short rows: the regrowth to long horizons is costly
    out = []
    for _ in range(2):
        WORK.reset()
        tab = seek_table(setup.loops[0], lengths, 0.1, u_max=3000.0, energy=False)
        out.append((tab.k_star.tolist(), tab.evidence, tab.lp_count, WORK.snapshot()))
    assert out[0] == out[1]
    assert out[0][3][1] > 0  # iterations were counted
    assert all(e in ("proof", "bottom") for e in out[0][1])


def test_a_tiny_work_limit_gives_unknown_rows_not_infeasible(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from servoshape.seek import table as T

    monkeypatch.setattr(T, "_WORK_MIN", 1)
    monkeypatch.setattr(T, "_WORK_PER_ROW", 0)
    setup = plant_seek_setup("boettcher2012")
    tab = seek_table(
        setup.loops[0], [10.0, 40.0], 0.1, u_max=3000.0, energy=False, formulation="dense"
    )
    assert "infeasible" not in tab.evidence
    assert set(tab.evidence) <= {"unknown", "proof", "bottom"}
    assert "unknown" in tab.evidence


def test_the_sparse_reach_lp_reports_a_work_limit_as_unknown() -> None:
    from servoshape.seek.sparse import SparseReachLP

    K = DiscreteModel([[0.0]], [[1.0]], [[-0.4]], [[0.5]], 1.0)
    G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    loop = ClosedLoop.from_plant(G, K, references="r1")
    lp = SparseReachLP(loop, 60, 30, 9.0, 0.05, u_max=1.0, work_limit=1)
    status, _tau, z, dual = lp.extreme(5, 1.0)
    assert status == "unknown"
    assert z is None
    assert dual is None
    assert lp.limit_hit
    ok = SparseReachLP(loop, 60, 30, 9.0, 0.05, u_max=1.0)
    assert ok.extreme(5, 1.0)[0] == "optimal"
    assert not ok.limit_hit


def test_sparse_seek_time_budget_is_deprecated() -> None:
    from servoshape.seek.sparse import sparse_seek

    K = DiscreteModel([[0.0]], [[1.0]], [[-0.4]], [[0.5]], 1.0)
    G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    loop = ClosedLoop.from_plant(G, K, references="r1")
    with pytest.warns(DeprecationWarning, match="time_budget"):
        res = sparse_seek(loop, 9.0, 0.05, u_max=1.0, horizon=60, control_horizon=30,
                          time_budget=1.0)  # fmt: skip
    assert res.k_star == 6
    assert res.iterations > 0


def test_pending_signals_go_to_the_saved_handler_once() -> None:
    import signal

    from servoshape.seek.solvers import _interrupt

    got: list[int] = []
    _interrupt.PENDING[:] = [signal.SIGTERM, signal.SIGTERM]
    try:
        # outside the main thread nothing was saved: the flag stays for the main thread
        assert _interrupt.redeliver({}) is True
        assert _interrupt.PENDING == [signal.SIGTERM, signal.SIGTERM]
        assert _interrupt.redeliver({signal.SIGTERM: lambda s, f: got.append(s)}) is True
        assert got == [signal.SIGTERM]
        assert _interrupt.PENDING == []
        assert _interrupt.redeliver({signal.SIGTERM: lambda s, f: got.append(s)}) is False
        _interrupt.PENDING[:] = [signal.SIGINT]
        with pytest.raises(KeyboardInterrupt):
            _interrupt.redeliver({signal.SIGINT: signal.SIG_DFL})
    finally:
        _interrupt.PENDING.clear()
    with _interrupt.guard() as saved:  # the main thread records instead of raising
        assert signal.getsignal(signal.SIGINT) is _interrupt._record
    assert signal.SIGINT in saved
    assert signal.getsignal(signal.SIGINT) is saved[signal.SIGINT]
