"""The :class:`Plant` record and the registry of built-in plants."""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any, Literal

from .._io import dataclass_to_dict
from ..errors import ParameterError
from ..lti import ContinuousModel, DiscreteModel, c2d

if TYPE_CHECKING:
    from .uncertainty import UncertaintySet

__all__ = [
    "DualStage",
    "Plant",
    "References",
    "SeekDefaults",
    "TrackFollowing",
    "get_plant",
    "list_plants",
    "register_plant",
    "resolve_plant",
]

References = Literal["r1", "r2", "both"]
"""Free references of a closed-loop seek: set point ``r1``, feedforward ``r2``, or both."""


@dataclass(frozen=True)
class SeekDefaults:
    """A plant's seek set-up: what every front end uses unless an argument overrides it.

    One record per plant, read by :func:`servoshape.seek.plant_seek_setup`,
    which the ``seek`` / ``seek-table`` / ``compare`` commands, the sweep's
    ``seek`` task kind, the studies and the report all call.  ``None`` means
    "no limit" (limits) or "the optimiser's automatic choice" (horizons).

    Parameters
    ----------
    u_max, du_max : float, optional
        Plant-input limit and its rate limit per sample (input units, e.g. A, DAC).
    r_max, dr_max : float, optional
        Reference limit and reference rate limit per sample (output units).
    v_max : float, optional
        Velocity limit in output units per sample (open-loop seeks and profiles).
    accel_gain : float, optional
        Rigid-body gain in output units per sample^2 per input unit at the
        plant-input period ``input_dt`` (Zhou's ``Kc``); ``None``: from the modal
        table (see :meth:`Plant.accel_gain`).
    settle_band : float, optional
        Default half-width of the settle band (output units).
    horizon, control_horizon : int, optional
        Optimisation horizon ``N`` and control horizon ``M`` (samples).
    references : {"r1", "r2", "both"}
        Free references of a closed-loop seek (open-loop seeks shape the plant input).

    Examples
    --------
    >>> SeekDefaults(u_max=1.0, settle_band=0.1).control_horizon is None
    True
    """

    u_max: float | None = None
    du_max: float | None = None
    r_max: float | None = None
    dr_max: float | None = None
    v_max: float | None = None
    accel_gain: float | None = None
    settle_band: float | None = None
    horizon: int | None = None
    control_horizon: int | None = None
    references: References = "r1"

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "references":
                if v not in ("r1", "r2", "both"):
                    msg = f"seek references must be 'r1', 'r2' or 'both'; got {v!r}"
                    raise ParameterError(msg)
                continue
            if v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                msg = f"seek {f.name} must be a finite number or None; got {v!r}"
                raise ParameterError(msg)
            if v <= 0:
                msg = f"seek {f.name} must be > 0 (or absent for no limit); got {v!r}"
                raise ParameterError(msg)
            if f.name in ("horizon", "control_horizon") and int(v) != v:
                msg = f"seek {f.name} must be a whole number of samples; got {v!r}"
                raise ParameterError(msg)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of the set-up (JSON-ready)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class DualStage:
    """The second actuator path of a dual-stage plant (``atsumi2022``'s PZT).

    Parameters
    ----------
    variants : tuple of ContinuousModel
        The second path's model per plant variant (same order as
        :attr:`Plant.variants`), input delay included.
    controller : DiscreteModel
        Its feedback controller at the plant's ``dt`` (error in, command out).
    input_filter : DiscreteModel or None
        Filter at ``input_dt`` between that controller and the actuator.
    """

    variants: tuple[ContinuousModel, ...]
    controller: DiscreteModel
    input_filter: DiscreteModel | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record (models by their ``to_dict()``)."""
        return dataclass_to_dict(self)


@dataclass(frozen=True)
class TrackFollowing:
    """How a plant's track following is evaluated (the PES metrics of ``simulate``).

    Parameters
    ----------
    sectors : int
        Servo sectors (PES samples) per disk revolution (>= 1).
    discard_s : float
        Start-up transient left out of the PES metrics, s (>= 0).

    Examples
    --------
    >>> TrackFollowing().sectors
    220
    """

    sectors: int = 220
    discard_s: float = 0.01

    def __post_init__(self) -> None:
        if isinstance(self.sectors, bool) or not isinstance(self.sectors, int) or self.sectors < 1:
            msg = f"track_following sectors must be a whole number >= 1; got {self.sectors!r}"
            raise ParameterError(msg)
        d = self.discard_s
        if isinstance(d, bool) or not isinstance(d, int | float) or not (0.0 <= d < math.inf):
            msg = f"track_following discard_s must be a finite time >= 0 (s); got {d!r}"
            raise ParameterError(msg)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record."""
        return dataclass_to_dict(self)


# extras keys that became typed fields: key -> (field path, getter); read through
# Plant.extras for one release with a DeprecationWarning
_MOVED_EXTRAS: dict[str, tuple[str, Callable[[Plant], Any]]] = {
    "pzt_variants": ("Plant.dual_stage.variants", lambda p: p.dual_stage and p.dual_stage.variants),
    "pzt_controller": (
        "Plant.dual_stage.controller",
        lambda p: p.dual_stage and p.dual_stage.controller,
    ),
    "pzt_input_filter": (
        "Plant.dual_stage.input_filter",
        lambda p: p.dual_stage and p.dual_stage.input_filter,
    ),
    "sectors": ("Plant.track_following.sectors", lambda p: p.track_following.sectors),
    "discard_s": ("Plant.track_following.discard_s", lambda p: p.track_following.discard_s),
    "scaled_model": ("Plant.scaled_model", lambda p: p.scaled_model),
}


class _Extras(dict[str, Any]):
    """``Plant.extras``: a plain dict whose moved keys still read, with a DeprecationWarning."""

    def __init__(self, data: dict[str, Any], moved: dict[str, tuple[str, Any]]) -> None:
        super().__init__(data)
        self._moved = moved

    def _warn(self, key: str) -> Any:
        new, value = self._moved[key]
        warnings.warn(
            f"Plant.extras[{key!r}] is deprecated; read {new}", DeprecationWarning, stacklevel=3
        )
        return value

    def __getitem__(self, key: str) -> Any:
        if key in self._moved and not dict.__contains__(self, key):
            return self._warn(key)
        return super().__getitem__(key)

    def get(self, key: str, default: Any = None) -> Any:
        if key in self._moved and not dict.__contains__(self, key):
            return self._warn(key)
        return super().get(key, default)

    def __contains__(self, key: object) -> bool:
        if isinstance(key, str) and key in self._moved and not dict.__contains__(self, key):
            self._warn(key)
            return True
        return super().__contains__(key)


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
        Data a study reads (disturbance parameters, track pitch); what code
        branches on is a typed field below.
    seek : SeekDefaults
        The plant's seek set-up (limits, settle band, horizons, references);
        by default the ``u_max`` / ``v_max`` / ``du_max`` of ``limits``.
    uncertainty : UncertaintySet or None
        The line's scatter around the nominal modal table (a plant file's
        ``[uncertainty]``); :meth:`draw` gives drives from it.
    dual_stage : DualStage or None
        The second actuator path of a dual-stage plant (``None``: single stage).
    track_following : TrackFollowing
        Sectors per revolution and the transient the PES metrics leave out.
    scaled_model : callable or None
        ``scaled_model(freq_scales, zeta_scales, gain_scale) -> ContinuousModel``
        (one factor per flexible mode) for a plant that is not a modal sum
        (``zhou2005``'s product form): drive populations rebuild it from them.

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
    seek: SeekDefaults | None = None
    uncertainty: UncertaintySet | None = None
    dual_stage: DualStage | None = None
    track_following: TrackFollowing = field(default_factory=TrackFollowing)
    scaled_model: Callable[..., ContinuousModel] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        moved = {
            k: (new, get(self))
            for k, (new, get) in _MOVED_EXTRAS.items()
            if not dict.__contains__(self.extras, k) and get(self) is not None
        }
        object.__setattr__(self, "extras", _Extras(dict(self.extras), moved))
        if self.seek is None:
            lim = self.limits
            object.__setattr__(
                self,
                "seek",
                SeekDefaults(
                    u_max=lim.get("u_max"),
                    du_max=lim.get("du_max"),
                    v_max=lim.get("v_max"),
                    accel_gain=lim.get("accel_gain"),
                ),
            )

    @property
    def seek_defaults(self) -> SeekDefaults:
        """The seek set-up (never ``None``; see :class:`SeekDefaults`)."""
        assert self.seek is not None  # filled in __post_init__
        return self.seek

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

    def loop_plant(
        self, variant: int = 0, loop_gain: float = 1.0, *, model: ContinuousModel | None = None
    ) -> DiscreteModel:
        """The plant the controller sees, at ``dt``: input filter + plant, lifted.

        The input filter (notches) in series with the plant at ``input_dt``;
        when the plant input runs faster than the controller (``multirate >
        1``) the pair is lifted to ``dt`` with the controller output held.
        ``loop_gain`` scales the input; ``model`` replaces the variant's model
        (e.g. a low-order ``P_hat``).  One definition for the seek set-up, the
        stability check of plant files and local loop shaping.

        Examples
        --------
        >>> get_plant("nss-v1").loop_plant().dt == get_plant("nss-v1").dt
        True
        """
        from ..lti import lift

        G = c2d(self.variant(variant) if model is None else model, self.input_dt)
        if self.input_filter is not None:
            G = self.input_filter.series(G)
        if self.multirate > 1:
            G = lift(G, self.multirate, held=[0], outputs="first")
        if loop_gain != 1.0:
            G = DiscreteModel(G.A, G.B * loop_gain, G.C, G.D * loop_gain, G.dt, G.inputs, G.outputs)
        return G.select(outputs=[0]) if G.n_outputs > 1 else G

    def accel_gain(self) -> float | None:
        """Rigid-body gain per sample^2 per input unit at ``input_dt`` (``None``: no rigid body).

        Zhou's ``Kc`` (output units / sample^2 / input unit): the seek set-up's
        ``accel_gain`` if given, else ``gain * sum(rigid residues) * input_dt^2``
        from the modal table.

        Examples
        --------
        >>> get_plant("zhou2005").accel_gain()
        1.3
        """
        sd = self.seek_defaults
        if sd.accel_gain is not None:
            return float(sd.accel_gain)
        nom = self.nominal
        rigid = [m for m in nom.modes if m.freq == 0.0]
        if not rigid:
            return None
        return float(nom.gain * sum(m.residue for m in rigid)) * self.input_dt**2

    def draw(self, n: int, seed: int | None = 0) -> list[Plant]:
        """``n`` drives drawn from the plant's uncertainty set, each a one-variant plant.

        Every parameter of the nominal modal table (variant 0) is drawn
        independently from :attr:`uncertainty` (see
        :mod:`servoshape.plants.uncertainty`); each draw is a valid plant
        (resonances in ``(0, 0.5/input_dt)``, damping > 0, the gain's sign
        kept, delay in ``[0, 100 dt)``; draws outside are redrawn).  The
        controller, input filter, loop gains and seek set-up are the plant's.

        Parameters
        ----------
        n : int
            Number of drives (>= 1).
        seed : int, optional
            Seed of the ``numpy.random.Generator``; the same seed gives the
            same drives.

        Returns
        -------
        list of Plant
            Variant 0 of each is the drawn model (label ``"draw i"``); its
            ``extras["draw"]`` holds the drawn ``gain``, ``modes`` and ``delay``.

        Raises
        ------
        ParameterError
            The plant declares no uncertainty set (a plant without one has
            only its listed variants: add an ``[uncertainty]`` section, or
            ``servoshape plant fit`` writes one), has no modal table, or the
            set is too wide to give valid plants.

        Examples
        --------
        >>> import dataclasses
        >>> from servoshape.plants.files import EXAMPLE_PLANT, load_plant_file
        >>> from servoshape.plants.uncertainty import Scatter, UncertaintySet
        >>> spread = UncertaintySet(gain=Scatter("normal", 0.05, relative=True))
        >>> line = dataclasses.replace(load_plant_file(EXAMPLE_PLANT), uncertainty=spread)
        >>> drives = line.draw(3, seed=1)
        >>> len(drives), drives[0].variant_labels
        (3, ('draw 0',))
        """
        import dataclasses

        import numpy as np

        from ..lti import Mode, modal_sum
        from .uncertainty import draw_tables

        if self.uncertainty is None:
            msg = (
                f"plant {self.name!r} declares no uncertainty set, so there is nothing to draw "
                "drives from (its variants are a list, not a distribution); add an "
                "[uncertainty] section to the plant file (docs/own-plant.md) or fit the FRF "
                "with servoshape plant fit, which writes one"
            )
            raise ParameterError(msg)
        nom = self.nominal
        if not nom.modes:
            msg = f"plant {self.name!r}: draw needs a modal table (modes); this plant has none"
            raise ParameterError(msg)
        from .files import MAX_DELAY_SAMPLES

        rng = np.random.default_rng(seed)
        gains, tables, delays = draw_tables(
            self.uncertainty,
            nom.gain,
            nom.modes,
            nom.delay,
            n,
            rng,
            nyquist=0.5 / self.input_dt,
            max_delay=MAX_DELAY_SAMPLES * self.dt,
        )
        out = []
        for i in range(gains.size):
            modes = tuple(Mode(*(float(v) for v in row)) for row in tables[i])
            model = modal_sum(float(gains[i]), modes, delay=float(delays[i]))
            extras = {
                **self.extras,
                "draw": {
                    "index": i,
                    "seed": seed,
                    "gain": float(gains[i]),
                    "modes": modes,
                    "delay": float(delays[i]),
                },
            }
            out.append(
                dataclasses.replace(
                    self,
                    variants=(model,),
                    variant_labels=(f"draw {i}",),
                    extras=extras,
                    uncertainty=None,
                )
            )
        return out

    def cases(self) -> list[tuple[int, float]]:
        """All evaluation cases as ``(variant, loop_gain)`` pairs, gain loop inner."""
        return [(v, g) for v in range(self.n_variants) for g in self.loop_gains]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`).

        Variants, controller, filter, seek set-up, uncertainty and models in ``extras`` by their
        ``to_dict()``; functions (``scaled_model``, ``zhou2005``'s) are left out.
        """
        extras = {k: v for k, v in self.extras.items() if hasattr(v, "to_dict") or not callable(v)}
        return dataclass_to_dict(self, skip=("scaled_model",), convert={"extras": lambda _: extras})


_REGISTRY: dict[str, Callable[[], Plant]] = {}
_CACHE: dict[str, Plant] = {}


def register_plant(name: str) -> Callable[[Callable[[], Plant]], Callable[[], Plant]]:
    """Decorator registering a zero-argument plant factory under ``name``."""

    def deco(factory: Callable[[], Plant]) -> Callable[[], Plant]:
        _REGISTRY[name] = factory
        return factory

    return deco


def list_plants() -> list[str]:
    """Names of the built-in plants, in the order of their modules (whatever was imported first).

    Examples
    --------
    >>> list_plants()[:2]
    ['nss-v1', 'nss-v2-seek']
    """
    from . import _PLANT_MODULES, _load_all

    _load_all()
    rank = {f"{__package__}.{m}": i for i, m in enumerate(_PLANT_MODULES)}
    # stable sort: the module order, then the order of registration inside a module
    return sorted(_REGISTRY, key=lambda n: rank.get(_REGISTRY[n].__module__, len(rank)))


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


_FILE_CACHE: dict[tuple[str, int, int], Plant] = {}
_PLANT_SUFFIXES = (".toml", ".json")


def _plant_file_format(path: Any) -> str | None:
    """``"toml"`` or ``"json"`` when ``path`` holds a plant file's text, else None."""
    import json
    import tomllib

    try:
        raw = path.read_bytes()[: 1 << 20].decode("utf-8-sig")
    except (OSError, UnicodeDecodeError):
        return None
    try:
        data = tomllib.loads(raw)
        if isinstance(data, dict) and data:
            return "toml"
    except tomllib.TOMLDecodeError:
        pass
    try:
        if isinstance(json.loads(raw), dict):
            return "json"
    except ValueError:
        pass
    return None


def resolve_plant(spec: Any) -> Plant:
    """A plant from a built-in name, a plant file path, or a :class:`Plant` itself.

    Every front end that takes ``--plant`` calls this, so a plant file
    (``.toml`` / ``.json``, see :mod:`servoshape.plants.files`) is accepted
    wherever a built-in name is.  Files are cached by path, size and mtime.

    Raises
    ------
    ParameterError
        For an unknown name (the message lists the built-in plants) or a
        measured FRF table (fit it first with ``servoshape plant fit``).
    ConfigError
        For an invalid plant file (names the file and the key).

    Examples
    --------
    >>> resolve_plant("zhou2005").name
    'zhou2005'
    """
    import os
    from pathlib import Path

    if isinstance(spec, Plant):
        return spec
    text = os.fspath(spec) if isinstance(spec, str | os.PathLike) else None
    if text is None:
        msg = f"plant must be a built-in plant name or a plant file path; got {spec!r}"
        raise ParameterError(msg)
    from . import _load_all

    _load_all()
    if text in _REGISTRY:
        return get_plant(text)
    path = Path(text)
    suffix = path.suffix.lower()
    if suffix in (".csv", ".txt", ".tsv"):
        holds = _plant_file_format(path)
        if holds is not None:  # a plant file under a table's extension
            msg = (
                f"plant {text!r} holds a {holds.upper()} plant file but ends in {path.suffix!r}; "
                f"the extension picks the reader: rename it to {path.with_suffix('.' + holds)}"
            )
            raise ParameterError(msg)
        msg = (
            f"plant {text!r} is a table, not a plant file; fit a measured FRF first: "
            f"servoshape plant fit {text} --dt DT --out plant.toml"
        )
        raise ParameterError(msg)
    if suffix in _PLANT_SUFFIXES and not path.is_file():
        msg = (
            f"plant file {text!r} does not exist; pass an existing .toml/.json plant file or "
            f"a built-in plant {list(_REGISTRY)}"
        )
        raise ParameterError(msg)
    if suffix not in _PLANT_SUFFIXES and not path.is_file():
        msg = (
            f"unknown plant {text!r}; give a built-in plant {list(_REGISTRY)} or a plant "
            "file (.toml or .json)"
        )
        raise ParameterError(msg)
    from .files import load_plant_file

    try:
        st = path.stat()
    except OSError:
        return load_plant_file(path)  # raises the file's own clear error
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _FILE_CACHE:
        _FILE_CACHE[key] = load_plant_file(path)
    return _FILE_CACHE[key]
