"""Shared fixtures: a non-interactive matplotlib backend, seeded RNGs, a loop model file,
dask's default ports held by "another cluster", SIGINT's default handler."""

from __future__ import annotations

import errno
import json
import os
import signal
import socket
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

# A suite started in the background of a non-interactive shell inherits SIGINT ignored
# (POSIX: asynchronous commands), and so would every process it starts; the interrupt
# tests send SIGINT to such processes, so Python's own handler goes back in (exec turns
# it into the default action, on which a child Python installs its KeyboardInterrupt).
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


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


DASK_DEFAULT_PORTS = (8786, 8787)  # dask's scheduler and dashboard defaults


@pytest.fixture
def dask_default_ports_held() -> Iterator[tuple[int, ...]]:
    """Hold dask's default ports (8786 scheduler, 8787 dashboard) as another cluster would.

    Each port is bound on all interfaces and listened on for the test's duration; a port
    that something else on the machine already holds counts as held too.  A dask cluster
    started inside the test must therefore use ports of its own (``scheduler_port=0``,
    ``dashboard_address=":0"``); one that falls back to a default port fails the test by
    distributed's "Port ... is already in use" warning (warnings are errors) or by not
    starting.

    Yields
    ------
    tuple of int
        The ports held.
    """
    socks: list[socket.socket] = []
    try:
        for port in DASK_DEFAULT_PORTS:
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            try:
                s.bind(("0.0.0.0", port))
                s.listen(1)
            except OSError as exc:
                s.close()
                if exc.errno != errno.EADDRINUSE:
                    raise
                continue  # held by another process already: the condition we want
            socks.append(s)
        yield DASK_DEFAULT_PORTS
    finally:
        for s in socks:
            s.close()


# Property tests draw the same examples on every run (CI included): reproducible, not flaky.
try:
    from hypothesis import settings

    settings.register_profile("servoshape", derandomize=True, deadline=None)
    settings.load_profile("servoshape")
except ImportError:  # pragma: no cover - hypothesis is a test dependency
    pass


@pytest.fixture
def write_plant_frf() -> object:
    """A writer of an FRF table (``re, im``) holding every variant of a plant, times ``scale``.

    ``write_plant_frf(path, plant, scale=1.0, n=60)``; the drives are labelled
    ``drive0, drive1, ...`` in variant order (plant labels may hold commas).
    """

    def write(path: Path, plant: object, scale: complex = 1.0, n: int = 60) -> Path:
        from servoshape.plants import resolve_plant

        p = resolve_plant(plant)  # type: ignore[arg-type]
        f = np.geomspace(20.0, 9000.0, n)
        lines = ["freq_hz,re,im,variant"]
        for i in range(p.n_variants):
            h = scale * p.variant(i).freqresp(f)[:, 0, 0]
            lines += [
                f"{float(a)!r},{float(b.real)!r},{float(b.imag)!r},drive{i}"
                for a, b in zip(f, h, strict=True)
            ]
        path.write_text("\n".join(lines) + "\n")
        return path

    return write


@pytest.fixture
def line_file(tmp_path: Path) -> object:
    """A writer of the example drive with an ``[uncertainty]`` gain scatter (relative sigma).

    ``line_file(sigma) -> Path`` (``tmp_path / "line.toml"``).
    """

    def write(sigma: float) -> Path:
        from servoshape.plants.files import EXAMPLE_DRIVE

        text = EXAMPLE_DRIVE.read_text(encoding="utf-8")
        path = tmp_path / "line.toml"
        entry = f'{{distribution = "normal", sigma = {sigma!r}, relative = true}}'
        path.write_text(f"{text}\n[uncertainty]\ngain = {entry}\n")
        return path

    return write


@pytest.fixture
def compare_row_keys() -> frozenset[str]:
    """Keys of one ``compare`` row (``compare --json``, the reports' ``summary.json``).

    Written once here, independently of the code's constant: a change is a change of
    public behaviour (a key a user's script reads).
    """
    return frozenset(
        {
            "method",
            "settle_ms",
            "ratio_to_bound",
            "residual_pp",
            "peak_input",
            "energy",
            "worst_settle_ms_over_variants",
        }
    )
