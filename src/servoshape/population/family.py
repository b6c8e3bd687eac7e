"""Drive populations around a nominal plant: :class:`PlantFamily` and its drawn drives."""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._io import dataclass_to_dict
from ..budget import check_count
from ..errors import ParameterError, check_finite
from ..lti import ContinuousModel, modal_sum
from ..plants import Plant

Array = np.ndarray


@dataclass(frozen=True)
class PlantFamily:
    """A population of drives around a nominal plant.

    Parameters
    ----------
    plant : Plant
        The nominal drive (its variant 0); a modal-sum plant, or one with an
        :attr:`~servoshape.plants.Plant.scaled_model` hook (``zhou2005``'s product form).
    freq_spread : float
        Each flexible mode's frequency is scaled by ``U(1 - s, 1 + s)``.
    zeta_spread : float
        Each mode's damping is scaled by ``U(1 - s, 1 + s)``.
    gain_spread : float
        The overall gain is scaled by ``U(1 - s, 1 + s)``.

    Examples
    --------
    >>> from servoshape.plants import resolve_plant
    >>> fam = PlantFamily(resolve_plant("zhou2005"), freq_spread=0.1, zeta_spread=0.3)
    >>> len(fam.draw(3, seed=1))
    3
    """

    plant: Plant
    freq_spread: float = 0.1
    zeta_spread: float = 0.3
    gain_spread: float = 0.0

    def __post_init__(self) -> None:
        for name in ("freq_spread", "zeta_spread", "gain_spread"):
            v = float(check_finite(name, getattr(self, name)))
            if not 0.0 <= v < 1.0:
                msg = f"{name} must be in [0, 1) (a relative scatter); got {v!r}"
                raise ParameterError(msg)

    @property
    def n_modes(self) -> int:
        """Number of flexible modes scattered."""
        return len(self._flex())

    def _flex(self) -> list[int]:
        return [i for i, m in enumerate(self.plant.nominal.modes) if m.freq > 0.0]

    def _builder(self) -> Callable[[Array, Array, float], ContinuousModel]:
        nom = self.plant.nominal
        hook = self.plant.scaled_model
        flex = self._flex()
        if callable(hook):

            def build_hook(fs: Array, zs: Array, g: float) -> ContinuousModel:
                model: ContinuousModel = hook(list(fs), list(zs), g)
                return model

            return build_hook
        if not nom.modes:
            msg = (
                f"plant {self.plant.name!r} has no modal table; a population needs a modal "
                "plant (a plant file with modes) to scatter"
            )
            raise ParameterError(msg)
        probe = modal_sum(nom.gain, nom.modes, delay=nom.delay)
        f = np.array([10.0, 300.0, 3000.0])
        if not np.allclose(_freqresp(probe, f), _freqresp(nom, f), rtol=1e-6):
            msg = (
                f"plant {self.plant.name!r}: its modal table does not reproduce its model; "
                "give the plant a scaled_model hook (Plant.scaled_model)"
            )
            raise ParameterError(msg)

        def build(fs: Array, zs: Array, g: float) -> ContinuousModel:
            modes = list(nom.modes)
            for j, i in enumerate(flex):
                modes[i] = modes[i].scaled(freq=float(fs[j]), zeta=float(zs[j]))
            return modal_sum(nom.gain * g, modes, delay=nom.delay)

        return build

    def draw(self, n: int, *, seed: int | np.random.Generator = 0) -> list[ContinuousModel]:
        """``n`` drawn drives (continuous models), reproducible with ``seed``."""
        n = check_count("n", n, what="drawn drives")
        rng = np.random.default_rng(seed)
        build = self._builder()
        k = self.n_modes
        out = []
        for _ in range(n):
            fs = rng.uniform(1.0 - self.freq_spread, 1.0 + self.freq_spread, k)
            zs = rng.uniform(1.0 - self.zeta_spread, 1.0 + self.zeta_spread, k)
            g = float(rng.uniform(1.0 - self.gain_spread, 1.0 + self.gain_spread))
            out.append(build(fs, zs, g))
        return out

    def corners(self, modes: Sequence[int]) -> list[ContinuousModel]:
        """The extreme drives of ``modes``: every mode's frequency and damping at ``1 +- s``.

        ``modes`` index the flexible modes (0: the first); the other modes and
        the gain stay nominal; ``4 ** len(modes)`` drives (fewer for a zero
        spread).

        Examples
        --------
        >>> from servoshape.plants import resolve_plant
        >>> fam = PlantFamily(resolve_plant("zhou2005"), freq_spread=0.1, zeta_spread=0.3)
        >>> len(fam.corners([0, 1]))
        16
        """
        k = self.n_modes
        idx = [int(i) for i in modes]
        if any(not 0 <= i < k for i in idx) or len(set(idx)) != len(idx):
            msg = f"corner modes must be distinct flexible-mode indices in [0, {k}); got {idx}"
            raise ParameterError(msg)
        check_count("modes", 4.0 ** len(idx), what="corner drives")
        fv = sorted({1.0 - self.freq_spread, 1.0 + self.freq_spread})
        zv = sorted({1.0 - self.zeta_spread, 1.0 + self.zeta_spread})
        build = self._builder()
        out = []
        for combo in itertools.product(*[list(itertools.product(fv, zv)) for _ in idx]):
            fs, zs = np.ones(k), np.ones(k)
            for i, (f, z) in zip(idx, combo, strict=True):
                fs[i], zs[i] = f, z
            out.append(build(fs, zs, 1.0))
        return out

    def plant_with(self, models: Sequence[ContinuousModel]) -> Plant:
        """The plant with ``models`` as its variants (nominal first)."""
        labels = ("nominal", *(f"draw {i}" for i in range(len(models))))
        return dataclasses.replace(
            self.plant, variants=(self.plant.nominal, *models), variant_labels=labels
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`).

        ``plant`` by its ``to_dict()``.
        """
        return dataclass_to_dict(self)


def _freqresp(model: ContinuousModel, f: Array) -> Array:
    s = 2j * np.pi * np.asarray(f, dtype=float)
    n = model.A.shape[0]
    out = [
        (model.C @ np.linalg.solve(si * np.eye(n) - model.A, model.B) + model.D)[0, 0]
        * np.exp(-si * model.delay)
        for si in s
    ]
    return np.asarray(out)
