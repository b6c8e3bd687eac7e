"""The public API: one namespace, no heavy optional imports, no shadowed modules."""

from __future__ import annotations

import subprocess
import sys
import types

import servoshape


def test_every_public_name_exists():
    missing = [n for n in servoshape.__all__ if not hasattr(servoshape, n)]
    assert missing == []
    assert sorted(dir(servoshape)) == sorted(servoshape.__all__)


def test_subpackage_names_are_not_shadowed():
    # `seek` is the subpackage; its solver entry point is servoshape.seek.seek
    assert isinstance(servoshape.seek, types.ModuleType)
    assert callable(servoshape.seek.seek)
    import servoshape.export as export_module

    assert isinstance(export_module, types.ModuleType)


def test_import_does_not_pull_plotting_or_cluster_libraries():
    code = (
        "import sys, servoshape; "
        "print(sorted(m for m in ('matplotlib', 'dask', 'distributed', 'cvxpy', 'pyarrow') "
        "if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
