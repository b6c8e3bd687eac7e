"""Shared fixtures: a non-interactive matplotlib backend, seeded RNGs, a loop model file."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator so every test is reproducible."""
    return np.random.default_rng(20261212)


@pytest.fixture
def loop_model_file(tmp_path: Path) -> Path:
    """A closed-loop model file (r -> [y, u]) of a delayed double integrator with a PD loop."""
    from servoshape.lti import DiscreteModel
    from servoshape.seek import ClosedLoop

    A = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    G = DiscreteModel(A, [[0.0], [0.0], [1.0]], [[1.0, 0.0, 0.0]], [[0.0]], 1.0)
    C = DiscreteModel([[0.0]], [[1.0]], [[-0.2]], [[0.22]], 1.0)
    loop = ClosedLoop.from_plant(G, C, references="r1")
    data = loop.model.select(outputs=[0, 1]).to_dict()
    data["inputs"], data["outputs"] = ["r"], ["y", "u"]
    path = tmp_path / "loop.json"
    path.write_text(json.dumps(data))
    return path


# Property tests draw the same examples on every run (CI included): reproducible, not flaky.
try:
    from hypothesis import settings

    settings.register_profile("servoshape", derandomize=True, deadline=None)
    settings.load_profile("servoshape")
except ImportError:  # pragma: no cover - hypothesis is a test dependency
    pass
