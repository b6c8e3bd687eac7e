"""Reproductions of the three seeds and the cross-method comparisons.

A study is a module here with a function ``run(out: Path, *, quick: bool = False)
-> dict`` that writes its figures (PNG) and data (CSV) into ``out`` and
returns its summary (written by the caller to ``out/summary.json``).  The
summary may carry two keys the report reads:

* ``"figures"``: list of ``{"file": "name.png", "caption": "..."}``
* ``"claims"``: list of ``{"claim": ..., "paper": ..., "ours": ..., "plant": ...}``
  for the report's summary table.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..errors import ParameterError

__all__ = ["STUDIES", "get_study"]

# study name -> module (in the order ``reproduce all`` runs them)
STUDIES: dict[str, str] = {
    "zhou2005": "zhou2005",
    "boettcher2012": "boettcher2012",
    "chen2013": "chen2013",
    "atsumi2022": "atsumi2022",
    "compare": "compare",
}


def get_study(name: str) -> Callable[..., dict[str, Any]]:
    """Return the ``run(out, *, quick=False)`` function of study ``name``."""
    if name not in STUDIES:
        msg = f"unknown study {name!r}; choose one of {[*STUDIES, 'all']}"
        raise ParameterError(msg)
    mod = importlib.import_module(f"{__name__}.{STUDIES[name]}")
    run: Callable[..., dict[str, Any]] = mod.run
    return run


def _out_dir(root: Path, name: str) -> Path:
    path = Path(root) / name
    path.mkdir(parents=True, exist_ok=True)
    return path
