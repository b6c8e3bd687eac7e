"""Collection rules for the doctests of ``src`` (the tests' fixtures are in tests/conftest.py).

A module that needs an optional extra at import time is not collected when the
extra is missing, so ``pip install -e .`` (no extras) + ``pytest`` passes with
skips only; the tests of those modules skip themselves with the extra's name.
"""

from __future__ import annotations

import importlib.util
import os

import pytest

# one BLAS thread per process: the suite runs on pytest-xdist workers (one per core), and a
# BLAS pool per worker on top oversubscribes the cores (the small dense products here gain
# nothing from it).  Set before anything imports numpy; the workers inherit it.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

# module -> the import it needs (extras: sweep = dask[distributed] + pyarrow, conic = cvxpy)
_NEEDS = {
    "src/servoshape/sweep/_worker.py": "distributed",
}

collect_ignore = [path for path, mod in _NEEDS.items() if importlib.util.find_spec(mod) is None]


# doctests that call an optional extra: skipped (with the extra's name) when it is missing
_DOCTEST_NEEDS = {
    "servoshape.seek.solvers.conic.sdp_cvxpy": ("cvxpy", "conic"),
    "servoshape.sweep.engine.run_sweep": ("pyarrow", "sweep"),
}


@pytest.hookimpl(tryfirst=True)
def pytest_cmdline_main(config: pytest.Config) -> None:
    """One pytest-xdist worker per core (a file per worker) when xdist is installed.

    Not in ``addopts``: without the plugin (``pip install -e .`` and a bare
    pytest) ``-n`` would be an unknown option; here the suite then runs in one
    process.  An explicit ``-n N`` (``-n 0``: one process) wins.
    """
    if hasattr(config, "workerinput"):  # an xdist worker: it runs tests, it starts none
        return
    opt = config.option
    if config.pluginmanager.hasplugin("xdist") and getattr(opt, "numprocesses", 0) is None:
        opt.numprocesses = "auto"
        if getattr(opt, "dist", "no") == "no":
            opt.dist = "loadfile"


def pytest_collection_modifyitems(config: object, items: list[object]) -> None:
    import pytest

    for item in items:
        need = _DOCTEST_NEEDS.get(getattr(item, "name", ""))
        if need is not None and importlib.util.find_spec(need[0]) is None:
            reason = f"needs {need[0]}: pip install servoshape[{need[1]}]"
            item.add_marker(pytest.mark.skip(reason=reason))  # type: ignore[attr-defined]
