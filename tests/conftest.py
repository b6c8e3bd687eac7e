"""Shared fixtures: a non-interactive matplotlib backend and seeded RNGs."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator so every test is reproducible."""
    return np.random.default_rng(20261212)


# Property tests draw the same examples on every run (CI included): reproducible, not flaky.
try:
    from hypothesis import settings

    settings.register_profile("servoshape", derandomize=True, deadline=None)
    settings.load_profile("servoshape")
except ImportError:  # pragma: no cover - hypothesis is a test dependency
    pass
