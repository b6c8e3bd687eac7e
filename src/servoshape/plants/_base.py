"""The :class:`Plant` record and the registry of built-in plants."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ..errors import ParameterError
from ..lti import ContinuousModel, DiscreteModel, c2d

__all__ = ["Plant", "get_plant", "list_plants", "register_plant"]


@dataclass(frozen=True)
class Plant:
    """A benchmark plant: nominal model, variants, sampling, limits, baseline controller.

    Parameters
    ----------
    name : str
        Registry name (``nss-v1``, ``zhou2005``, ...).
    description : str
        One line for listings.
    source : str
        Citation of the numbers (paper, benchmark file).
    dt : float
        Controller / measurement sample period in s.
    input_dt : float
        Plant-input (DAC) period in s; ``dt / 2`` for the NSS benchmark's
        2x input multirate, else ``dt``.
    variants : tuple of ContinuousModel
        Mechanical variants, variant 0 the nominal model, each from plant
        input to position output, input delay included.
    variant_labels : tuple of str
        One label per variant.
    loop_gains : tuple of float
        Loop-gain perturbations evaluated with every variant (1.0 first).
    units : dict
        ``{"input": ..., "output": ...}`` (e.g. A, track).
    limits : dict
        Actuator and motion limits (e.g. ``{"u_max": 1.0, "v_max": 100.0}``).
    controller : DiscreteModel or None
        Baseline feedback controller at ``dt`` (error in, command out).
    input_filter : DiscreteModel or None
        Filter at ``input_dt`` between controller and plant (e.g. notches).
    extras : dict
        Anything else a study needs (disturbance parameters, track pitch).

    Examples
    --------
    >>> p = get_plant("zhou2005")
    >>> p.n_variants, p.dt
    (5, 2e-05)
    """

    name: str
    description: str
    source: str
    dt: float
    input_dt: float
    variants: tuple[ContinuousModel, ...]
    variant_labels: tuple[str, ...]
    loop_gains: tuple[float, ...] = (1.0,)
    units: dict[str, str] = field(default_factory=dict)
    limits: dict[str, float] = field(default_factory=dict)
    controller: DiscreteModel | None = None
    input_filter: DiscreteModel | None = None
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def nominal(self) -> ContinuousModel:
        """The nominal continuous model (variant 0)."""
        return self.variants[0]

    @property
    def n_variants(self) -> int:
        """Number of mechanical variants."""
        return len(self.variants)

    @property
    def multirate(self) -> int:
        """Plant-input steps per controller step (1 or 2)."""
        return round(self.dt / self.input_dt)

    def variant(self, index: int = 0) -> ContinuousModel:
        """Return one variant, with a clear error for a bad index."""
        if not 0 <= int(index) < self.n_variants:
            msg = (
                f"variant must be in 0..{self.n_variants - 1} for plant {self.name!r}; got {index}"
            )
            raise ParameterError(msg)
        return self.variants[int(index)]

    def discrete(self, variant: int = 0, dt: float | None = None) -> DiscreteModel:
        """Exact ZOH model of one variant at ``dt`` (default: ``input_dt``), delay included."""
        return c2d(self.variant(variant), self.input_dt if dt is None else dt)

    def cases(self) -> list[tuple[int, float]]:
        """All evaluation cases as ``(variant, loop_gain)`` pairs, gain loop inner."""
        return [(v, g) for v in range(self.n_variants) for g in self.loop_gains]


_REGISTRY: dict[str, Callable[[], Plant]] = {}
_CACHE: dict[str, Plant] = {}


def register_plant(name: str) -> Callable[[Callable[[], Plant]], Callable[[], Plant]]:
    """Decorator registering a zero-argument plant factory under ``name``."""

    def deco(factory: Callable[[], Plant]) -> Callable[[], Plant]:
        _REGISTRY[name] = factory
        return factory

    return deco


def list_plants() -> list[str]:
    """Names of the built-in plants, in registration order."""
    from . import _load_all

    _load_all()
    return list(_REGISTRY)


def get_plant(name: str) -> Plant:
    """Return the built-in plant ``name`` (built once, then cached).

    Raises
    ------
    ParameterError
        If no plant of that name exists (the message lists the names).
    """
    from . import _load_all

    _load_all()
    if name not in _REGISTRY:
        msg = f"unknown plant {name!r}; built-in plants are {list(_REGISTRY)}"
        raise ParameterError(msg)
    if name not in _CACHE:
        _CACHE[name] = _REGISTRY[name]()
    return _CACHE[name]
