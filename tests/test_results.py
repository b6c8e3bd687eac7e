"""Every public result / record dataclass has a ``to_dict`` that ``json.dumps`` accepts.

The introspection test walks ``servoshape.__all__`` and every subpackage's and
module's ``__all__``; the table builds one (cheap) instance of each class that
gained ``to_dict`` with :func:`servoshape._io.dataclass_to_dict` and checks its
JSON (``allow_nan=False``: NaN and inf must be ``null``; ``NEVER`` settle
samples must be ``null``).
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import math
import pkgutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import servoshape
from servoshape._io import dataclass_to_dict
from servoshape.lti import DiscreteModel, Mode, modal_sum
from servoshape.metrics import NEVER

# public dataclasses that are not results: machinery a user does not save as JSON
NOT_RESULTS = {
    # the stacked LP rows of one seek problem (mutable, rebuilt from the set-up)
    "servoshape.seek.constraints.ConstraintStack",
    # the prediction matrices of one seek problem (rebuilt from the loop and N, M)
    "servoshape.seek.prediction.Prediction",
}


def _public_dataclasses() -> dict[str, type]:
    names = ["servoshape"] + [
        m.name
        for m in pkgutil.walk_packages(servoshape.__path__, "servoshape.")
        if not m.name.rsplit(".", 1)[-1].startswith("_") or m.ispkg
    ]
    found: dict[str, type] = {}
    for name in names:
        if name.startswith("servoshape.cli.") or name in _SHIMS:
            continue
        mod = importlib.import_module(name)
        for attr in getattr(mod, "__all__", ()):
            obj = getattr(mod, attr, None)
            if isinstance(obj, type) and dataclasses.is_dataclass(obj):
                found[f"{obj.__module__}.{obj.__qualname__}"] = obj
    return found


# deprecated forwarding modules (DEVELOPING.md): importing them warns
_SHIMS = {
    "servoshape.plants.nss_loop",
    "servoshape.plants.atsumi_loop",
    "servoshape.track_following",
    "servoshape.seek.closedloop",
}


def test_every_public_result_has_to_dict() -> None:
    found = _public_dataclasses()
    assert len(found) > 60
    missing = sorted(k for k, c in found.items() if k not in NOT_RESULTS and not _has(c))
    assert missing == []
    assert NOT_RESULTS <= set(found)  # the exemptions are still public dataclasses


def _has(cls: type) -> bool:
    return callable(getattr(cls, "to_dict", None))


# ---------------------------------------------------------------------- one instance each

_G = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
_C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
_NAN = math.nan


def _continuous() -> Any:
    return modal_sum(1.0, [Mode(0.0, 0.0, 1.0, 0.0), Mode(3000.0, 0.02, 0.3, 0.0)], delay=1e-5)


def _export(tmp: Path) -> Any:
    from servoshape import export_arrays

    return export_arrays(tmp / "a.json", {"u": np.array([0.5, -0.25])})


def _disturbances(tmp: Path) -> Any:
    from servoshape.disturbances import nss_disturbances

    return nss_disturbances(64, seed=1)


def _frf(tmp: Path) -> Any:
    from servoshape.frf import FRF

    f = np.array([10.0, 100.0])
    return FRF(freq=f, response=np.array([1.0 + 2.0j, 0.5 - 0.5j]), label="d", source="t")


def _ident(tmp: Path) -> Any:
    from servoshape.ident import identify_step

    y = 1.0 - 0.8 ** np.arange(1, 41)
    return identify_step(y, 1e-3, order=1)


def _inverse(tmp: Path) -> Any:
    from servoshape.loops.addon import stable_inverse

    return stable_inverse(_G, 1)


def _addon(tmp: Path) -> Any:
    from servoshape.loops.addon import assemble_loop, stable_inverse

    return assemble_loop(_G, _C, inverse=stable_inverse(_G, 1))


def _atsumi_dist(tmp: Path) -> Any:
    from servoshape.loops.atsumi import AtsumiDisturbances

    z = np.zeros(4)
    return AtsumiDisturbances(df=z, dp=z, rro=z, dt=1e-5, w_rv=np.full(4, _NAN))


def _atsumi_eval(tmp: Path) -> Any:
    from servoshape.loops.atsumi import AtsumiEvaluation

    return AtsumiEvaluation(
        cases=(1, 2),
        three_sigma=np.array([1.0, np.inf]),
        pzt_stroke=np.array([0.1, _NAN]),
        stable=np.array([True, False]),
        max_pole_radius=np.array([0.9, 1.1]),
        t_sim=0.1,
        t_discard=0.01,
        status="unstable",
        diagnostics={"unstable_cases": [2]},
    )


def _closed(tmp: Path) -> Any:
    from servoshape.loops.closed import ClosedLoop

    loop = ClosedLoop.from_plant(_G, _C)
    loop.markov(3)  # fills the cache, which to_dict leaves out
    return loop


def _baseline(tmp: Path) -> Any:
    from servoshape.loops.nss import BaselineLoop

    return BaselineLoop(name="t", plant=_G, controller=_C, cases=(_G,), case_labels=("v0",))


def _cl_result(tmp: Path) -> Any:
    from servoshape.loops.track_following import ClosedLoopResult

    return ClosedLoopResult(
        pes=np.zeros((1, 3)),
        u=None,
        cases=((0, 1.0),),
        stable=np.array([True]),
        max_pole_radius=np.array([0.5]),
        dt=1e-4,
        status="ok",
        diagnostics={},
    )


def _tf_result(tmp: Path) -> Any:
    from servoshape.loops.track_following import TrackFollowingResult

    a = np.array([_NAN])
    return TrackFollowingResult(
        cases=((0, 1.0),),
        nrpe_three_sigma=a,
        rpe_pp=a,
        pes_three_sigma=a,
        stable=np.array([False]),
        revolutions=1,
        seed=None,
        status="unstable",
        diagnostics={"np": np.float64(1.0)},
    )


def _mv(tmp: Path) -> Any:
    from servoshape.loopshape import mv_bound_from_psd

    return mv_bound_from_psd(np.ones(16), 1)


def _dioph(tmp: Path) -> Any:
    from servoshape.loopshape import solve_diophantine

    return solve_diophantine([1.0, -1.0], [1.0, -0.5], 1)


def _b0(tmp: Path) -> Any:
    from servoshape.loopshape import parse_b0

    return parse_b0("(1+z^-1)^2")


def _robust_check(tmp: Path) -> Any:
    from servoshape.loopshape import assemble_loop, robust_stability

    return robust_stability(assemble_loop(_G, _C), [_G.scale_output(1.1)], n_freq=64)


def _robust_family(tmp: Path) -> Any:
    from servoshape.loopshape import RobustFamily

    return RobustFamily(
        alphas=(0.5,),
        gains=(1.0,),
        rhos=(0.9,),
        n1=(1,),
        n2=(2,),
        notches=(((1000.0, 0.9),),),
        etas=(None,),
    )


def _pes(tmp: Path) -> Any:
    from servoshape.metrics import pes_metrics

    rng = np.random.default_rng(0)
    return pes_metrics(rng.standard_normal(4 * 220), sectors=220, discard=0.0)


def _plant(tmp: Path) -> Any:
    from servoshape.plants import get_plant

    return get_plant("zhou2005")  # its extras hold a function, left out


def _mode_scatter(tmp: Path) -> Any:
    from servoshape.plants.uncertainty import ModeScatter, Scatter

    return ModeScatter(freq=Scatter("normal", 0.02, relative=True))


def _family(tmp: Path) -> Any:
    from servoshape.plants import get_plant
    from servoshape.population import PlantFamily

    return PlantFamily(get_plant("diskdemo"))


def _horizon(tmp: Path) -> Any:
    from servoshape.seek.problem import HorizonBound

    return HorizonBound(k=7, window=40, formulation="dense")


def _smallest(tmp: Path) -> Any:
    from servoshape.seek.search import Smallest

    return Smallest(k=None, x=np.array([_NAN, 1.0]), proven=False, tests=3)


def _qp(tmp: Path) -> Any:
    from servoshape.seek.solvers import QPResult, SolverStatus

    return QPResult(x=None, status=SolverStatus.INFEASIBLE, solver="highs", detail="", raw="x")


def _backend(tmp: Path) -> Any:
    from servoshape.seek.solvers import BackEnd

    return BackEnd(name="highs", kinds=("lp",), modules=("highspy",), extra=None, description="")


def _lp(tmp: Path) -> Any:
    from servoshape.seek.solvers import SolverStatus
    from servoshape.seek.solvers.highs import LPResult

    return LPResult(
        status=SolverStatus.OPTIMAL,
        x=np.array([1.0]),
        row_dual=None,
        col_dual=np.array([np.inf]),
        iterations=3,
        attempts=1,
        step="warm",
    )


def _sparse(tmp: Path) -> Any:
    from servoshape.seek.sparse import SparseSeek

    return SparseSeek(
        k_star=None,
        r=np.zeros((0, 1)),
        minimal=False,
        evidence="infeasible",
        horizon=10,
        control_horizon=5,
        lp_count=2,
        iterations=9,
    )


def _sparse_row(tmp: Path) -> Any:
    from servoshape.seek.sparse import SparseRow

    return SparseRow(
        length=1.0, k_star=4, r=np.ones((5, 1)), evidence="proof", horizon=10, control_horizon=5
    )


def _table(tmp: Path) -> Any:
    from servoshape.seek import SeekTable

    i = np.array([3, NEVER])
    return SeekTable(
        lengths=np.array([1.0, 2.0]),
        k_star=i,
        energy=np.array([0.5, _NAN]),
        r=[np.ones((4, 1)), np.zeros((0, 1))],
        minimal=np.array([True, False]),
        lp_count=4,
        solve_ms=1.0,
        horizon=10,
        control_horizon=4,
        horizons=np.array([10, 10]),
        control_horizons=np.array([4, 4]),
        k_star_minimal=(True, None),
        evidence=("proof", "infeasible"),
        proofs=1,
        rebuilds=1,
        reach=np.array([[0.0, 1.5], [_NAN, _NAN]]),
        reach_k=np.array([3, 4]),
        x_bound=10.0,
        formulations=("dense", "dense"),
        k_star_bound=np.array([3, 0]),
        minimal_for_horizon=np.array([True, False]),
        scaled_from=np.array([-1, -1]),
        bound_window=10,
        models=1,
    )


def _task_context(tmp: Path) -> Any:
    from servoshape.sweep import TaskContext

    return TaskContext(task_id="t0", seed=1)


def _task(tmp: Path) -> Any:
    from servoshape.sweep import Task

    return Task(task_id="t0", seq=0, kind="sleep", params={"x": np.float64(1.0)}, seed=1)


def _task_kind(tmp: Path) -> Any:
    from servoshape.sweep.registry import get_kind

    return get_kind("sleep")


def _store_plan(tmp: Path) -> Any:
    from servoshape.sweep.store import StorePlan

    return StorePlan(
        store=tmp / "s",
        fingerprint={"seed": 1},
        digest="abc",
        replace=False,
        quarantine=((tmp / "p", "damaged"),),
        done=frozenset({"b", "a"}),
    )


def _budgets(tmp: Path) -> Any:
    from servoshape.budget import Budgets

    return Budgets()


CASES: dict[str, Callable[[Path], Any]] = {
    "Budgets": _budgets,
    "NSSDisturbances": _disturbances,
    "ExportResult": _export,
    "FRF": _frf,
    "IdentResult": _ident,
    "Mode": lambda tmp: Mode(1000.0, 0.01, 0.5, 0.0),
    "ContinuousModel": lambda tmp: _continuous(),
    "PESMetrics": _pes,
    "InverseModel": _inverse,
    "AddOnLoop": _addon,
    "AtsumiDisturbances": _atsumi_dist,
    "AtsumiEvaluation": _atsumi_eval,
    "ClosedLoop": _closed,
    "BaselineLoop": _baseline,
    "ClosedLoopResult": _cl_result,
    "TrackFollowingResult": _tf_result,
    "MVBound": _mv,
    "Diophantine": _dioph,
    "FixedZeros": _b0,
    "RobustCheck": _robust_check,
    "RobustFamily": _robust_family,
    "Plant": _plant,
    "ModeScatter": _mode_scatter,
    "PlantFamily": _family,
    "HorizonBound": _horizon,
    "Smallest": _smallest,
    "QPResult": _qp,
    "BackEnd": _backend,
    "LPResult": _lp,
    "SparseSeek": _sparse,
    "SparseRow": _sparse_row,
    "SeekTable": _table,
    "TaskContext": _task_context,
    "Task": _task,
    "TaskKind": _task_kind,
    "StorePlan": _store_plan,
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_to_dict_is_plain_json(name: str, tmp_path: Path) -> None:
    obj = CASES[name](tmp_path)
    assert type(obj).__name__ == name
    d = obj.to_dict()
    text = json.dumps(d, allow_nan=False)
    assert json.loads(text) == d  # only plain JSON types inside
    skipped = {"ClosedLoop": {"_cache"}, "TaskKind": {"func", "params"}, "Plant": {"scaled_model"}}
    skipped = skipped.get(name, set())
    assert set(d) == {f.name for f in dataclasses.fields(obj)} - skipped


def test_settle_and_nan_fields_are_null() -> None:
    d = _table(Path()).to_dict()
    assert d["k_star"] == [3, None]
    assert d["energy"] == [0.5, None]
    assert d["reach"] == [[0.0, 1.5], [None, None]]
    assert d["k_star_minimal"] == [True, None]
    assert _sparse(Path()).to_dict()["k_star"] is None


def test_nested_records_use_their_to_dict() -> None:
    d = _addon(Path()).to_dict()
    assert d["plant"] == _G.to_dict()
    assert d["q"] is None
    assert d["inverse"]["delay"] == 1
    assert _frf(Path()).to_dict()["response"] == [{"re": 1.0, "im": 2.0}, {"re": 0.5, "im": -0.5}]
    assert "scaled_model" not in _plant(Path()).to_dict()["extras"]
    assert _store_plan(Path("/s")).to_dict()["done"] == ["a", "b"]
    assert _qp(Path()).to_dict()["status"] == "infeasible"


def test_dataclass_to_dict_skip_and_convert() -> None:
    @dataclasses.dataclass(frozen=True)
    class R:
        n: int
        f: Any

    assert dataclass_to_dict(R(NEVER, print), skip=("f",), convert={"n": lambda v: v + 1}) == {
        "n": NEVER + 1
    }
