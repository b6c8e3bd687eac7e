"""Drive populations: designs that hold for the next thousand drives, not only the samples.

A drive line is a population.  :class:`PlantFamily` describes one around a
nominal plant (each flexible mode's frequency and damping scattered
independently and uniformly, the gain too); :func:`scenario_seek` designs one
seek reference on ``K`` drawn drives (the scenario approach: the robust
multi-model LP/QP of :func:`servoshape.seek.seek` over the draws), then
verifies it by simulation on ``n_verify`` fresh draws and reports the
fraction that settle by the designed ``k*`` beside the a-posteriori scenario
bound on the violation probability.

Scenario bound (Campi & Garatti, "Wait-and-judge scenario optimization",
Math. Programming 167, 2018, Thm. 1): with ``K`` scenarios and ``s`` support
scenarios, ``P{V > eps(s)} <= beta`` where ``eps(s) = 1 - t(s)`` and ``t(s)``
solves ``beta / (K + 1) * sum_{m=s}^{K} C(m, s) t^(m-s) = C(K, s) t^(K-s)``.
The support count is bounded above by the scenarios with an active settle
row at the design (a support scenario must be active), so the reported
``epsilon`` is conservative.

Verification runs in-process by default, or on dask.distributed (a local
cluster of ``workers`` processes, or a ``scheduler`` address) in chunks; the
CLI (``servoshape population``) and the benchmark use a local cluster.

The designed command ends by ``k*`` by default (``hold``), as
``seek(..., hold_from_settle=True)``.  ``corners`` adds the extreme drives of
the sensitive modes as fixed scenarios.  :func:`population_bound` bounds from
below the ``k*`` *any* command can reach on a fraction of the population
(tuples of drawn drives, one LP each).

Every LP is one :class:`~servoshape.seek.solvers.highs.HighsLP` with a
deterministic work limit (simplex iterations, never wall seconds), so a design
is the same on an idle and on a loaded machine; an LP stopped by the limit is
"unknown (work limit reached)", never infeasible.

The package is split by topic (each submodule imports only those above it in
this list):

* :mod:`.family` -- :class:`PlantFamily`, the drawn drives and their corners;
* :mod:`.batch` -- the batched engine (:func:`discretize_many`,
  :func:`simulate_batch`, the deprecated :func:`settle_samples`);
* :mod:`.verify` -- a command verified on fresh drives, in-process or in
  chunks on dask.distributed;
* :mod:`.scenario` -- the persistent scenario LP and its ``k*`` search;
* :mod:`.bound` -- the scenario bound (:func:`scenario_epsilon`) and the
  population lower bound (:func:`population_bound`);
* :mod:`.seek` -- :func:`scenario_seek` (cutting planes over a pool of drives);
* :mod:`.q` -- one ``Q`` for a population (:func:`scenario_q`).
"""

from __future__ import annotations

__all__ = [
    "PlantFamily",
    "PopulationBound",
    "PopulationQ",
    "PopulationSeek",
    "discretize_many",
    "population_bound",
    "scenario_epsilon",
    "scenario_q",
    "scenario_seek",
    "settle_samples",
    "simulate_batch",
]

from .batch import discretize_many, settle_samples, simulate_batch
from .bound import PopulationBound, population_bound, scenario_epsilon
from .family import PlantFamily
from .q import PopulationQ, scenario_q
from .seek import PopulationSeek, scenario_seek
