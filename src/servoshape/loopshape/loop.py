"""The loop of Fig. 2 and its check against plant variants.

The add-on loop, its inverse block ``z^-m P^-1`` and their realisation live in
:mod:`servoshape.loops.addon` (the one loop kernel); they are re-exported here,
where the loop-shaping API has always named them.  :func:`robust_stability`
checks a loop on plant variants (closed-loop poles and ``|Delta T| < 1``).
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "AddOnLoop",
    "InverseModel",
    "RobustCheck",
    "assemble_loop",
    "robust_stability",
    "stable_inverse",
]

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._io import dataclass_to_dict
from ..errors import DimensionError
from ..loops.addon import AddOnLoop, InverseModel, assemble_loop, stable_inverse
from ..lti import DiscreteModel

Array = np.ndarray


@dataclass(frozen=True)
class RobustCheck:
    """Stability of an add-on loop against plant variants.

    Parameters
    ----------
    labels : tuple of str
        One label per case.
    stable : numpy.ndarray
        Closed-loop-pole stability per case, shape (n,).
    max_pole_radius : numpy.ndarray
        Largest closed-loop pole modulus per case, shape (n,).
    max_delta_t : numpy.ndarray
        ``max_w |Delta T|`` per case (the sufficient test of Sec. 2), shape (n,).
    """

    labels: tuple[str, ...]
    stable: Array
    max_pole_radius: Array
    max_delta_t: Array

    @property
    def all_stable(self) -> bool:
        """True if every case has all closed-loop poles inside the unit circle."""
        return bool(np.all(self.stable))

    @property
    def all_small_gain(self) -> bool:
        """True if ``|Delta T| < 1`` at every frequency for every case."""
        return bool(np.all(self.max_delta_t < 1.0))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`)."""
        return dataclass_to_dict(self)


def robust_stability(
    nominal: AddOnLoop,
    plants: Sequence[DiscreteModel],
    labels: Sequence[str] | None = None,
    *,
    n_freq: int = 2048,
) -> RobustCheck:
    """Check an add-on loop against plant variants (closed-loop poles and ``|Delta T| < 1``).

    For each true plant ``P~`` the loop is re-assembled with the same ``C``,
    ``Q`` and ``z^-m P^-1`` and its closed-loop poles are computed (exact);
    ``Delta = P~/P - 1`` is evaluated pointwise against the nominal loop's
    ``T`` (eq. 1), giving the small-gain margin ``max |Delta T|``.

    Parameters
    ----------
    nominal : AddOnLoop
        The loop with the nominal plant.
    plants : sequence of DiscreteModel
        True plants (same input layout as the nominal plant).
    labels : sequence of str, optional
        One label per plant.
    n_freq : int
        Frequencies in (0, fs/2] for the small-gain test.

    Returns
    -------
    RobustCheck

    Examples
    --------
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> rc = robust_stability(assemble_loop(P, C), [P.scale_output(1.1)])
    >>> rc.all_stable
    True
    """
    labs = tuple(labels) if labels is not None else tuple(f"case {i}" for i in range(len(plants)))
    if len(labs) != len(plants):
        msg = f"labels: expected {len(plants)} labels, got {len(labs)}"
        raise DimensionError(msg)
    fs = 1.0 / nominal.plant.dt
    f = np.linspace(0.0, fs / 2, n_freq + 1)[1:]
    T = nominal.complementary(f)
    P0 = nominal.plant.freqresp(f)[:, 0, 0]
    stable, rad, mdt = [], [], []
    for Pv in plants:
        loop = AddOnLoop(Pv, nominal.controller, nominal.q, nominal.inverse)
        p = loop.poles()
        r = float(np.max(np.abs(p))) if p.size else 0.0
        stable.append(r < 1.0)
        rad.append(r)
        Pt = Pv.freqresp(f)[:, 0, 0]
        mdt.append(float(np.max(np.abs((Pt / P0 - 1.0) * T))))
    return RobustCheck(labs, np.asarray(stable), np.asarray(rad), np.asarray(mdt))
