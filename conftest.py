"""Collection rules for the doctests of ``src`` (the tests' fixtures are in tests/conftest.py).

A module that needs an optional extra at import time is not collected when the
extra is missing, so ``pip install -e .`` (no extras) + ``pytest`` passes with
skips only; the tests of those modules skip themselves with the extra's name.
"""

from __future__ import annotations

import importlib.util

# module -> the import it needs (extras: sweep = dask[distributed] + pyarrow, conic = cvxpy)
_NEEDS = {
    "src/servoshape/sweep/_worker.py": "distributed",
}

collect_ignore = [path for path, mod in _NEEDS.items() if importlib.util.find_spec(mod) is None]
