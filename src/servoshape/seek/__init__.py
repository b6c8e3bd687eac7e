"""Closed-loop reference shaping by convex optimisation (Boettcher et al. 2012).

* :class:`ClosedLoop` -- the loop of eq. (1)-(9), or a closed-loop model given directly;
* :func:`prediction` -- Psi, Omega, Delta of eq. (10)-(13);
* :func:`seek` -- LP (31) + bisection (Table I) for minimum time, QP (32) /
  SDP (39) for minimum energy, robust multi-model designs, diagnostics;
* :func:`seek_table` -- minimum-time seeks for every length from the reach LPs
  (the length as an LP variable; one warm-started scan over ``k*``);
* :func:`sparse_seek` -- one long seek on the sparse (state-space) reach LP;
* :func:`robust_seek` -- one reference for several models;
* :func:`plant_seek_setup` -- a plant's loops and seek options, one set-up for every
  front end.
"""

from __future__ import annotations

from ..loops.closed import ClosedLoop
from .constraints import ConstraintStack, reference_rate_matrix
from .prediction import Prediction, prediction
from .problem import SeekResult, seek
from .robust import robust_seek
from .setup import PlantSeek, plant_seek_setup
from .solvers import LPSolver, QPSolver, SolverName, SolverStatus
from .sparse import SparseSeek, sparse_seek
from .table import SeekTable, seek_table

__all__ = [
    "ClosedLoop",
    "ConstraintStack",
    "LPSolver",
    "PlantSeek",
    "Prediction",
    "QPSolver",
    "SeekResult",
    "SeekTable",
    "SolverName",
    "SolverStatus",
    "SparseSeek",
    "plant_seek_setup",
    "prediction",
    "reference_rate_matrix",
    "robust_seek",
    "seek",
    "seek_table",
    "sparse_seek",
]
