"""Uncertainty sets of a modal plant: the scatter of a drive line around its nominal table.

A plant file's ``[uncertainty]`` section (see :mod:`servoshape.plants.files`)
becomes an :class:`UncertaintySet` on :attr:`Plant.uncertainty`, and
:meth:`Plant.draw` gives drives drawn from it.  Every parameter scatters
independently around the nominal (variant 0) value:

* ``normal``: ``value + sigma * N(0, 1)``;
* ``uniform``: ``value + half_width * U(-1, 1)`` (std ``half_width / sqrt(3)``);

``relative`` widths are fractions of the nominal value (``|value|``), absolute
ones are in the parameter's unit (Hz, zeta, residue, gain units, s).

A draw must be a valid plant: resonance frequencies in ``(0, Nyquist of
input_dt)``, damping ``> 0`` (and the rigid body untouched), the gain of the
nominal's sign, the delay in ``[0, 100 dt)``.  A draw outside is redrawn
(rejection, so the distributions are truncated there); if more than half of
the draws would be rejected the set is refused as too wide for the plant.
"""

from __future__ import annotations

__all__ = ["ModeScatter", "Scatter", "UncertaintySet", "draw_tables"]

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from .._io import dataclass_to_dict
from ..errors import ParameterError
from ..lti import Mode

Array = np.ndarray
Distribution = Literal["normal", "uniform"]


@dataclass(frozen=True)
class Scatter:
    """One parameter's scatter.

    Parameters
    ----------
    distribution : {"normal", "uniform"}
        ``normal``: ``width`` is the standard deviation; ``uniform``: the half-width.
    width : float
        Sigma or half-width (>= 0), a fraction of ``|nominal|`` if ``relative``.
    relative : bool
        Width relative to the nominal value (True) or in the parameter's unit.

    Examples
    --------
    >>> Scatter("uniform", 0.02, relative=True).std(100.0)
    1.1547005383792517
    """

    distribution: Distribution
    width: float
    relative: bool = False

    def __post_init__(self) -> None:
        if self.distribution not in ("normal", "uniform"):
            msg = f"distribution must be 'normal' or 'uniform', got {self.distribution!r}"
            raise ParameterError(msg)
        if not (math.isfinite(self.width) and self.width >= 0):
            msg = f"scatter width must be finite and >= 0, got {self.width!r}"
            raise ParameterError(msg)

    def scale(self, nominal: float) -> float:
        """Absolute width at ``nominal``."""
        return self.width * abs(nominal) if self.relative else self.width

    def std(self, nominal: float) -> float:
        """Standard deviation (absolute) at ``nominal``."""
        w = self.scale(nominal)
        return w if self.distribution == "normal" else w / math.sqrt(3.0)

    def sample(self, rng: np.random.Generator, nominal: float, n: int) -> Array:
        """``n`` draws around ``nominal``."""
        w = self.scale(nominal)
        if self.distribution == "normal":
            return nominal + w * rng.standard_normal(n)
        return nominal + w * rng.uniform(-1.0, 1.0, n)

    def to_toml(self) -> str:
        """Inline TOML table, e.g. ``{distribution = "normal", sigma = 0.1}``."""
        key = "sigma" if self.distribution == "normal" else "half_width"
        rel = ", relative = true" if self.relative else ""
        return f'{{distribution = "{self.distribution}", {key} = {float(self.width)!r}{rel}}}'

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        key = "sigma" if self.distribution == "normal" else "half_width"
        return {"distribution": self.distribution, key: self.width, "relative": self.relative}


@dataclass(frozen=True)
class ModeScatter:
    """One mode's scatter of ``freq`` (Hz), ``zeta``, ``residue``, ``residue_s`` (None: fixed)."""

    freq: Scatter | None = None
    zeta: Scatter | None = None
    residue: Scatter | None = None
    residue_s: Scatter | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`).

        ``None`` for a fixed parameter.
        """
        return dataclass_to_dict(self)


_KEYS = ("freq", "zeta", "residue", "residue_s")


@dataclass(frozen=True)
class UncertaintySet:
    """The scatter of a drive line around the nominal modal table.

    Parameters
    ----------
    modes : tuple of ModeScatter
        One per mode of the nominal table (in order), or empty (modes fixed).
    gain, delay : Scatter, optional
        Scatter of the overall gain and of the input delay (s).
    source : str
        Where the set came from (e.g. ``"plant fit: Jacobian + line spread"``).

    Examples
    --------
    >>> u = UncertaintySet(gain=Scatter("normal", 0.01, relative=True))
    >>> u.n_modes
    0
    """

    modes: tuple[ModeScatter, ...] = ()
    gain: Scatter | None = None
    delay: Scatter | None = None
    source: str = ""

    @property
    def n_modes(self) -> int:
        """Number of mode entries (0: the modes are fixed)."""
        return len(self.modes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""

        def sc(x: Scatter | None) -> dict[str, Any] | None:
            return None if x is None else x.to_dict()

        return {
            "gain": sc(self.gain),
            "delay": sc(self.delay),
            "modes": [{k: sc(getattr(m, k)) for k in _KEYS} for m in self.modes],
            "source": self.source,
        }

    def to_toml(self, comments: bool = True) -> list[str]:
        """The plant file's ``[uncertainty]`` section as TOML lines."""
        out = ["[uncertainty]"]
        if comments:
            out.append(
                "# the line's scatter around the nominal table; normal: sigma, "
                "uniform: half_width; absolute unless relative = true"
            )
        if self.source:
            out.append(f"source = {_toml_str(self.source)}")
        if self.gain is not None:
            out.append(f"gain = {self.gain.to_toml()}")
        if self.delay is not None:
            out.append(f"delay = {self.delay.to_toml()}      # s")
        for m in self.modes:
            out.append("[[uncertainty.modes]]")
            for k in _KEYS:
                v = getattr(m, k)
                if v is not None:
                    out.append(f"{k} = {v.to_toml()}")
        return out


def _toml_str(v: str) -> str:
    import json

    return json.dumps(v, ensure_ascii=False)


_MAX_REJECT = 0.5
_MIN_JUDGED = 32


def draw_tables(
    uset: UncertaintySet,
    gain: float,
    modes: tuple[Mode, ...],
    delay: float,
    n: int,
    rng: np.random.Generator,
    *,
    nyquist: float,
    max_delay: float,
) -> tuple[Array, Array, Array]:
    """Draw ``n`` valid modal tables from ``uset`` around a nominal table.

    Parameters
    ----------
    uset : UncertaintySet
        The scatter.
    gain, modes, delay : float, tuple of Mode, float
        The nominal table (``delay`` in s).
    n : int
        Number of draws (>= 1).
    rng : numpy.random.Generator
        The random source (reproducible with its seed).
    nyquist : float
        Every drawn resonance must lie below this frequency, Hz.
    max_delay : float
        Every drawn delay must lie below this, s.

    Returns
    -------
    gains : ndarray, shape (n,)
    tables : ndarray, shape (n, n_modes, 4)
        ``freq, zeta, residue, residue_s`` per mode.
    delays : ndarray, shape (n,)

    Raises
    ------
    ParameterError
        If more than half of the draws fall outside the valid set (named).

    Examples
    --------
    >>> u = UncertaintySet(gain=Scatter("normal", 0.01, relative=True))
    >>> g, t, d = draw_tables(u, 2.0, (Mode(0.0, 0.0, 1.0),), 0.0, 3,
    ...                       np.random.default_rng(0), nyquist=1e4, max_delay=1.0)
    >>> g.shape, t.shape
    ((3,), (3, 1, 4))
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        msg = f"n: must be an integer >= 1 (number of drives to draw), got {n!r}"
        raise ParameterError(msg)
    n = int(n)
    if uset.modes and len(uset.modes) != len(modes):
        msg = (
            f"uncertainty.modes: {len(uset.modes)} entries for a table of {len(modes)} "
            "modes; give one entry per mode (in order) or none"
        )
        raise ParameterError(msg)
    nom = np.array([[m.freq, m.zeta, m.residue, m.residue_s] for m in modes], dtype=float)
    rigid = nom[:, 0] == 0.0
    gains = np.empty(0)
    tables = np.empty((0, len(modes), 4))
    delays = np.empty(0)
    drawn = 0
    batch = n
    while gains.size < n:
        g = uset.gain.sample(rng, gain, batch) if uset.gain is not None else np.full(batch, gain)
        d = (
            uset.delay.sample(rng, delay, batch)
            if uset.delay is not None
            else np.full(batch, delay)
        )
        t = np.broadcast_to(nom, (batch, *nom.shape)).copy()
        for i, ms in enumerate(uset.modes):
            for j, k in enumerate(_KEYS):
                sc = getattr(ms, k)
                if sc is not None:
                    t[:, i, j] = sc.sample(rng, nom[i, j], batch)
        res = t[:, ~rigid, :]
        undamped = nom[~rigid, 1] == 0.0  # a nominal zeta 0 may stay 0, never below
        ok = (
            (np.sign(g) == np.sign(gain))
            & (g != 0.0)
            & (d >= 0.0)
            & (d < max_delay)
            & np.all(res[:, :, 0] > 0.0, axis=1)
            & np.all(res[:, :, 0] < nyquist, axis=1)
            & np.all((res[:, :, 1] > 0.0) | (undamped & (res[:, :, 1] == 0.0)), axis=1)
        )
        drawn += batch
        gains = np.concatenate([gains, g[ok]])
        tables = np.concatenate([tables, t[ok]])
        delays = np.concatenate([delays, d[ok]])
        if drawn >= _MIN_JUDGED and gains.size < (1 - _MAX_REJECT) * drawn:
            msg = (
                f"uncertainty: {drawn - gains.size} of {drawn} draws fall outside a valid plant "
                f"(resonances in (0, {nyquist:g}) Hz, zeta > 0, gain of the nominal's sign, "
                f"delay in [0, {max_delay:g}) s); the set is too wide: narrow its sigmas or "
                "half-widths"
            )
            raise ParameterError(msg)
        batch = max(16, n - gains.size)
    return gains[:n], tables[:n], delays[:n]
