"""NSS/IEEJ HDD benchmark disturbance models: force noise, sensor noise, flutter, RRO.

Source: IEEJ/NSS "HDD Benchmark Problem" Ver.3.1, ``hdd_distparam_v1.m``,
``SetForceDist.m``, ``SetSensorNoise.m``, ``SetFlutterDist.m``, ``SetRRO.m``
and ``whitenoise.m`` (macs-lab/NSS-HDD-Benchmark, commit 11e873a), as
summarised in ``shared/reference/hdd-models.md`` section 1.4.  Our own code
and our own random numbers (numpy ``Generator``; the benchmark's MATLAB
legacy generator cannot be reproduced, so results agree statistically).

* ``whitenoise(N, T) = randn(N)/sqrt(2 T)`` and ``scl = sqrt(2 Ts)``, so a
  noise with "1 sigma = A at Ts" sampled every ``T`` has per-sample std
  ``A sqrt(Ts/T)``.
* Force noise: plant input (A), at the plant-input period ``Tu = Ts/2``.
* Sensor noise: PES (track), at ``Ts``.
* Flutter / suspension (NRRO): nine independent white noises through
  ``pk 2 zeta w^2/(s^2 + 2 zeta w s + w^2)`` (peak gain ``pk = Amp*scl``),
  discretised exactly (ZOH, as MATLAB ``lsim`` does for a held input).
* RRO: three harmonics of the 120 Hz spindle frequency with random phases
  plus a written-in runout sequence of one value per servo sector (ours:
  Gaussian, zero mean, scaled to the benchmark's std 0.0144 track; the
  original ``RROSequence.mat`` is not shipped), repeated every revolution.
"""

from __future__ import annotations

__all__ = ["NSSDisturbances", "flutter_model", "nss_disturbances", "rro_sequence"]

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._io import dataclass_to_dict
from .errors import ParameterError, check_positive
from .lti import ContinuousModel, DiscreteModel, c2d
from .plants.nss import NSS_FLUTTER, NSS_RRO_HARMONICS
from .sim import simulate

Array = np.ndarray

_TS = 60.0 / 7200.0 / 220.0
_DEFAULT_SEEDS = {"force": 1, "sensor": 2, "flutter": 3, "rro": 4}
_SOURCES = ("force", "sensor", "flutter", "rro")


@dataclass(frozen=True)
class NSSDisturbances:
    """Disturbance records for ``N`` PES samples of the NSS benchmark.

    Attributes
    ----------
    force : ndarray, shape (N * r,)
        Force (torque) noise at the plant-input period ``dt / r``, A.
    sensor : ndarray, shape (N,)
        Sensor noise at ``dt``, track.
    flutter : ndarray, shape (N,)
        Disk flutter and suspension vibration (NRRO) at ``dt``, track.
    rro : ndarray, shape (N,)
        Repeatable runout at ``dt``, track (periodic over ``sectors`` samples).
    dt : float
        PES sample period in s.
    multirate : int
        Plant-input samples per PES sample ``r``.
    seeds : dict
        Seed material used per source.
    status : str
        ``"ok"``.
    diagnostics : dict
        ``rro_sequence`` (the written-in runout, shape (sectors,)), ``rro_phases``.
    """

    force: Array
    sensor: Array
    flutter: Array
    rro: Array
    dt: float
    multirate: int
    seeds: dict[str, Any]
    status: str = "ok"
    diagnostics: dict[str, Any] = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        """Number of PES samples ``N``."""
        return int(self.sensor.size)

    @property
    def output(self) -> Array:
        """Sum of the PES-side disturbances ``sensor + flutter + rro``, shape (N,), track."""
        return np.asarray(self.sensor + self.flutter + self.rro)

    def scaled(self, **factors: float) -> NSSDisturbances:
        """Return a copy with sources multiplied, e.g. ``scaled(force=0, rro=0)``.

        Examples
        --------
        >>> d = nss_disturbances(220).scaled(force=0.0, sensor=0.0, flutter=0.0)
        >>> float(np.abs(d.sensor).max()), bool(np.abs(d.rro).max() > 0)
        (0.0, True)
        """
        bad = sorted(set(factors) - set(_SOURCES))
        if bad:
            msg = f"unknown disturbance source(s) {bad}; valid names are {list(_SOURCES)}"
            raise ParameterError(msg)
        vals = {k: getattr(self, k) * float(factors.get(k, 1.0)) for k in _SOURCES}
        return NSSDisturbances(
            vals["force"],
            vals["sensor"],
            vals["flutter"],
            vals["rro"],
            self.dt,
            self.multirate,
            self.seeds,
            self.status,
            self.diagnostics,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`)."""
        return dataclass_to_dict(self)


def _rng(seed: int | None, source: str) -> np.random.Generator:
    base = _DEFAULT_SEEDS[source]
    if seed is None:
        return np.random.default_rng(base)
    return np.random.default_rng([int(seed), base])


def flutter_model(dt: float = _TS) -> list[DiscreteModel]:
    """The nine flutter filters ``pk 2 zeta w^2/(s^2 + 2 zeta w s + w^2)``, exact ZOH at ``dt``.

    ``pk = Amp * sqrt(2 Ts)`` with the benchmark's ``Ts`` (so the filters are
    the benchmark's whatever ``dt`` the noise is generated at).

    Parameters
    ----------
    dt : float
        Sample period of the white-noise input in s.

    Returns
    -------
    list of DiscreteModel
        One 2-state model per flutter mode (input: white noise, output: track).

    Examples
    --------
    >>> G = flutter_model()
    >>> len(G), G[0].n_states
    (9, 2)
    """
    dt = check_positive("dt", dt, unit="s")
    scl = math.sqrt(2.0 * _TS)
    out = []
    for f, z, amp in NSS_FLUTTER:
        w = 2.0 * math.pi * f
        pk = amp * scl
        # scaled modal block (states: position, rate/w), as lti.modal_sum builds it
        A = np.array([[0.0, w], [-w, -2.0 * z * w]])
        B = np.array([[0.0], [1.0 / w]])
        C = np.array([[pk * 2.0 * z * w * w, 0.0]])
        out.append(c2d(ContinuousModel(A, B, C, np.zeros((1, 1))), dt))
    return out


def rro_sequence(sectors: int = 220, *, std: float = 0.0144, seed: int | None = None) -> Array:
    """A written-in runout sequence: Gaussian, zero mean, scaled to exactly ``std`` (track).

    Examples
    --------
    >>> s = rro_sequence()
    >>> s.shape, round(float(s.std()), 6), abs(float(s.mean())) < 1e-15
    ((220,), 0.0144, True)
    """
    if int(sectors) < 2:
        msg = f"sectors must be an integer >= 2; got {sectors}"
        raise ParameterError(msg)
    x = np.random.default_rng([4, 1] if seed is None else [int(seed), 4, 1]).standard_normal(
        int(sectors)
    )
    x -= x.mean()
    return np.asarray(x * (float(std) / x.std()))


def nss_disturbances(
    n_samples: int,
    *,
    seed: int | None = None,
    dt: float = _TS,
    multirate: int = 2,
    sectors: int = 220,
    force_sigma: float = 1.0e-4,
    sensor_sigma: float = 1.5e-2,
) -> NSSDisturbances:
    """Generate all NSS disturbances for ``n_samples`` PES samples, reproducibly.

    Parameters
    ----------
    n_samples : int
        Number of PES samples ``N`` (220 per revolution).
    seed : int, optional
        Seed; each source draws from its own generator (``default_rng(k)``
        with k = 1 force, 2 sensor, 3 flutter, 4 RRO when ``seed`` is None,
        else ``default_rng([seed, k])``).
    dt : float
        PES period ``Ts`` in s (default 60/7200/220).
    multirate : int
        Plant-input samples per PES sample (2: force noise at ``Ts/2``).
    sectors : int
        Servo sectors per revolution (RRO period in samples).
    force_sigma : float
        Force noise 1 sigma at ``Ts``, A.
    sensor_sigma : float
        Sensor noise 1 sigma at ``Ts``, track.

    Returns
    -------
    NSSDisturbances

    Examples
    --------
    >>> d = nss_disturbances(2200, seed=7)
    >>> d.force.shape, d.rro.shape
    ((4400,), (2200,))
    >>> bool(np.allclose(d.rro[:220], d.rro[220:440]))
    True
    """
    n = int(n_samples)
    if n < 1:
        msg = f"n_samples must be an integer >= 1; got {n_samples}"
        raise ParameterError(msg)
    r = int(multirate)
    if r < 1:
        msg = f"multirate must be an integer >= 1; got {multirate}"
        raise ParameterError(msg)
    dt = check_positive("dt", dt, unit="s")
    tu = dt / r
    # whitenoise(N, T) * A * sqrt(2 Ts) = randn * A * sqrt(Ts / T)
    force = _rng(seed, "force").standard_normal(n * r) * force_sigma * math.sqrt(dt / tu)
    sensor = _rng(seed, "sensor").standard_normal(n) * sensor_sigma
    g = _rng(seed, "flutter")
    flutter = np.zeros(n)
    for G in flutter_model(dt):
        w = g.standard_normal(n) / math.sqrt(2.0 * dt)
        flutter += simulate(G, w)[:, 0]
    rr = _rng(seed, "rro")
    phases = rr.uniform(0.0, 2.0 * math.pi, len(NSS_RRO_HARMONICS))
    seq = rro_sequence(sectors, seed=seed)
    t = np.arange(sectors) * dt
    one_rev = seq.copy()
    for (f, amp), ph in zip(NSS_RRO_HARMONICS, phases, strict=True):
        one_rev += amp * np.sin(2.0 * math.pi * f * t + ph)
    rro = np.resize(one_rev, n)
    return NSSDisturbances(
        force,
        sensor,
        flutter,
        rro,
        dt,
        r,
        {"seed": seed, **{k: _DEFAULT_SEEDS[k] for k in _SOURCES}},
        diagnostics={"rro_sequence": seq, "rro_phases": phases},
    )
