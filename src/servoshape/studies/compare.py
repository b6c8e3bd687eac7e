"""One benchmark, every method: the same seek on the same plant, against the physical limit.

:func:`compare` runs one rest-to-rest seek of ``distance`` tracks on a
built-in plant (``zhou2005``, ``nss-v2-seek``, ``boettcher2012``) with every
method of the toolkit and measures each the same way:

* ``step`` -- the plain step reference under the plant's baseline feedback
  controller (only ``boettcher2012`` has one), simulated with the actuator
  saturated at ``u_max``;
* ``optimal`` and ``zhou2005`` -- the time-optimal rigid-body profiles of
  :func:`servoshape.profiles.time_optimal_profile`, unshaped and shaped with
  each filter family (``+zv``, ``+zvd``, ``+ei``, ``+si``, ``+rect``; each the
  convolution of one filter per dominant mode), applied open loop to the plant
  (feedforward, as the Zhou paper and the NSS seek example do), and the
  paper's own shaped command ``zhou2005+rect(mode 1)`` (rectangle filter of
  the first mode only);
* ``lp/qp min-time`` -- the minimum-time reference: the LP bisection over the
  settle sample, then the minimum-energy QP at that sample.  On a plant with a
  controller this is :func:`servoshape.seek.seek` on the plant's own loop
  (set point ``r1`` only, as in the paper's HDD study); on an open-loop plant
  it is the open-loop LP/QP minimum-time input (the bound's design);
* ``robust lp/qp`` -- the same design imposed on every plant variant at once
  (``seek(..., models=[...])`` on the closed loop; the stacked open-loop LP/QP
  otherwise); compare its worst settle over the variants with the nominal
  design's.

The physical limit ``bound_settle_ms`` is the LP minimum-time bound for the
flexible plant: the smallest settle sample ``k*`` for which an open-loop
input with ``|u| <= u_max`` (and the command velocity limit
``|Ka sum u| <= v_max`` where the plant has one) brings the nominal plant into
``+-settle_band`` at ``k*``, keeps it there and leaves it at rest there
(final rigid-body velocity zero, final position inside the band).  On a plant
without feedback the feedforward command is the whole seek, so the seek is
over only when the head stays in the band *and* the command has ended (the
track-following servo takes over then): the bound's command ends by ``k*``
and every feedforward row's settle time is ``max(position settle, command
length)`` (``position_settle_samples`` keeps the position-only figure).  This
is the bound the issue quotes (302 samples nominal, 327 over the five
variants on ``zhou2005``); a command allowed to run on inside the band would
give 291 (``diagnostics["bound_free_command_samples"]``).  On a plant with
feedback the loop keeps acting after ``k*``, so there the bound's input may
continue inside the band and the settle time is the position's alone.  In
both cases every row's input lies in the bound's feasible set, so no row can
settle before the bound (up to rounding).

Settle time: the first sample from which ``|y - distance| <= settle_band``
for good (the last sample outside plus one; the band rule of
:func:`servoshape.metrics.in_band`, edge tolerance ``SETTLE_RTOL``; not before
the command end on plants without feedback, see above), simulated on the exact
discrete plant well past the command end (:func:`servoshape.sim.simulate`,
:func:`servoshape.metrics.settle_time`).

Plant choices (documented here, used everywhere in this module):

``zhou2005``
    ``dt = 2e-5 s``, ``u_max = 1 A``, ``v_max = 100 tracks/sample``, rigid-body
    gain ``1.3 tracks/sample^2/A`` (``limits["accel_gain"]``); shaped modes
    ``6.12e3 rad/s, zeta 0.7`` and ``1.02e4 rad/s, zeta 0.08``; five variants.
``nss-v2-seek``
    Designed at the plant-input (DAC) period ``Ts/2 = 18.9 us`` with the
    10 us delay; the benchmark has no input limit, so ``u_max = 0.03 A`` (the
    peak current of the benchmark's own frequency-shaped FSC seeks, 0.027-0.028
    A for 10 tracks, rounded up); no velocity limit (bang-bang profiles);
    rigid-body gain ``Kp * k_1 = 3.937e9 tracks/s^2/A`` from the modal table
    (mode 1 replaced by ``1/s^2``); shaped modes: the two with the largest
    static modal contribution ``|k_i| / w_i^2`` (4.1 kHz zeta 0.03 and
    7 kHz zeta 0.01); the 18 mechanical variants (loop-gain perturbations are
    not applied: open-loop feedforward cannot correct a gain error, 5 % of a
    10-track seek is 0.5 track, five times the band).
``boettcher2012``
    ``dt = 1/21600 s``, ``u_max = 3000 DAC``, rigid-body gain
    ``K_dac * k_1 = 6.5e4 tracks/s^2/DAC`` from the modal table; the same
    mode ranking as ``nss-v2-seek`` (4.1 and 7 kHz); the 18 variants; the
    baseline PID closes the loop for ``step``, ``lp/qp min-time`` and
    ``robust lp/qp`` (``N = 300``, ``M = 100`` from ``extras``), the profile
    rows are open-loop feedforward.

The EI row uses ``ei`` with ``v_tol = 0.05`` on modes with ``zeta <= 0.4``
and a ZVD on the others (the damped EI fit stops at 0.4); SI uses
``v_tol = 0.05`` over a +-10 % band, as the ``zhou2005`` study does.
"""

from __future__ import annotations

__all__ = ["PLANTS", "CompareResult", "CompareRow", "compare", "run"]

import csv
import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._io import atomic_open
from ..errors import ParameterError, SolverError, check_finite, check_positive
from ..lti import DiscreteModel, c2d
from ..metrics import in_band, settle_index, worst_settle
from ..plants import Plant
from ..profiles import Profile, shape_profile, time_optimal_profile
from ..shapers import ShapeFilter, convolve, ei, rect, si, zv, zvd
from ..sim import simulate

Array = np.ndarray

#: Plants :func:`compare` accepts, with the seek length :func:`run` uses (tracks).
PLANTS: dict[str, float] = {"zhou2005": 2e4, "nss-v2-seek": 10.0, "boettcher2012": 10.0}

NSS_U_MAX = 0.03  # A, see the module docstring
TAIL = 3000  # samples simulated after the command
_FAMILIES = ("zv", "zvd", "ei", "si", "rect")
_KEYS = (
    "method",
    "settle_ms",
    "ratio_to_bound",
    "residual_pp",
    "peak_input",
    "energy",
    "worst_settle_ms_over_variants",
)


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class CompareRow:
    """One method's seek, measured on the nominal plant and over the variants.

    Attributes
    ----------
    method : str
        ``"step"``, ``"optimal"``, ``"optimal+zv"``, ..., ``"lp/qp min-time"``,
        ``"robust lp/qp"``.
    settle_ms : float
        Settle time on the nominal plant (ms).
    ratio_to_bound : float
        ``settle_ms / bound_settle_ms``.
    residual_pp : float
        Peak-to-peak position (tracks) from the later of the command end and
        the first arrival in the band to the end of the simulation (nominal).
    peak_input : float
        ``max |u|`` of the plant input (A or DAC units).
    energy : float
        ``sum u^2 dt`` of the plant input (input units^2 s), nominal.
    worst_settle_ms_over_variants : float or None
        Worst settle time over the plant variants (ms); ``None`` without
        variants.  ``inf`` when a variant never settles in the simulation.
    settle_samples : int or None
        Nominal settle time in samples; ``None`` (JSON ``null``) when it never
        settles in the simulation (formerly ``-1``).
    worst_settle_samples : int or None
        Worst settle time over the variants in samples; ``None`` without
        variants or when a variant never settles (formerly ``-1``; tell them
        apart by ``worst_settle_ms_over_variants``: ``None`` or ``inf``).
    command_samples : int
        Length of the command (feedforward input, or reference until it is
        constant).
    position_settle_samples : int
        Nominal settle from the position alone (the last sample outside the
        band plus one), without the command-end rule; ``None`` if never
        (formerly ``-1``).
    limits_ok : bool
        The plant input (and the command velocity) stayed within the limits.
    kind : str
        ``"feedforward"`` or ``"closed loop"``.
    """

    method: str
    settle_ms: float
    ratio_to_bound: float
    residual_pp: float
    peak_input: float
    energy: float
    worst_settle_ms_over_variants: float | None
    settle_samples: int | None
    worst_settle_samples: int | None
    command_samples: int
    position_settle_samples: int | None
    limits_ok: bool
    kind: str

    def to_dict(self) -> dict[str, Any]:
        """The row's JSON keys (``method`` ... ``worst_settle_ms_over_variants``)."""
        return {k: getattr(self, k) for k in _KEYS}


@dataclass(frozen=True)
class CompareResult:
    """The comparison table of one plant and seek.

    Attributes
    ----------
    plant : str
        Plant name.
    distance : float
        Seek length (tracks).
    settle_band : float
        Half-width of the settle band (tracks).
    dt : float
        Sample period of the designs and simulations (s).
    bound_settle_samples : int
        LP minimum-time bound in samples.
    bound_settle_ms : float
        The same in ms.
    rows : tuple of CompareRow
        One per method.
    n_variants : int
        Variants evaluated (1 when ``variants=False``).
    u_max : float
        Input limit used.
    v_max : float or None
        Command velocity limit (tracks/sample) or ``None``.
    accel_gain : float
        Rigid-body gain (tracks/s^2 per input unit).
    modes : tuple of (float, float)
        Shaped modes ``(Hz, zeta)``.
    responses : dict
        Method -> nominal position (tracks), for the figure.
    diagnostics : dict
        Robust-vs-nominal numbers, horizons, filter names.
    unit : str
        Output unit of the plant (``track``, ``um``, ...), for labels.
    """

    plant: str
    distance: float
    settle_band: float
    dt: float
    bound_settle_samples: int
    bound_settle_ms: float
    rows: tuple[CompareRow, ...]
    n_variants: int
    u_max: float
    v_max: float | None
    accel_gain: float
    modes: tuple[tuple[float, float], ...]
    responses: dict[str, Array] = field(default_factory=dict, repr=False)
    diagnostics: dict[str, Any] = field(default_factory=dict)
    unit: str = "track"

    def row(self, method: str) -> CompareRow:
        """The row of ``method`` (a clear error naming the methods otherwise)."""
        for r in self.rows:
            if r.method == method:
                return r
        msg = f"no row {method!r}; methods are {[r.method for r in self.rows]}"
        raise ParameterError(msg)

    def to_dict(self) -> dict[str, Any]:
        """``{"bound_settle_ms", "rows": [...]}`` (the CLI's ``--json``)."""
        return {"bound_settle_ms": self.bound_settle_ms, "rows": [r.to_dict() for r in self.rows]}

    def summary(self) -> dict[str, Any]:
        """The JSON keys plus the plant settings and diagnostics."""
        return {
            **self.to_dict(),
            "plant": self.plant,
            "distance": self.distance,
            "settle_band": self.settle_band,
            "dt": self.dt,
            "bound_settle_samples": self.bound_settle_samples,
            "n_variants": self.n_variants,
            "u_max": self.u_max,
            "v_max": self.v_max,
            "accel_gain": self.accel_gain,
            "modes": [list(m) for m in self.modes],
            "diagnostics": self.diagnostics,
        }

    def write_csv(self, path: str | Path) -> Path:
        """Write the table (one row per method) as CSV; returns the path."""
        cols = [
            *_KEYS,
            "settle_samples",
            "worst_settle_samples",
            "command_samples",
            "position_settle_samples",
            "limits_ok",
            "kind",
        ]
        target = Path(path)
        with atomic_open(target, "w") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(["bound_settle_ms", f"{self.bound_settle_ms:.6g}"] + [""] * (len(cols) - 2))
            w.writerow(cols)
            for r in self.rows:
                w.writerow([_fmt(getattr(r, c)) for c in cols])
        return target

    def plot(self, path: str | Path | None = None) -> Any:
        """Figure: settle time per method vs the bound, and the responses near the target.

        Returns the matplotlib figure (saved as PNG when ``path`` is given).
        """
        from ..report.figures import new_figure, save_figure

        fig, (ax1, ax2) = new_figure(2, 1, figsize=(7.2, 7.4))
        names = [r.method for r in self.rows]
        y = np.arange(len(names))
        nom = [r.settle_ms for r in self.rows]
        worst = [
            r.worst_settle_ms_over_variants
            if r.worst_settle_ms_over_variants is not None
            and math.isfinite(r.worst_settle_ms_over_variants)
            else np.nan
            for r in self.rows
        ]
        ax1.barh(y - 0.2, nom, height=0.4, label="nominal")
        if self.n_variants > 1:
            ax1.barh(y + 0.2, worst, height=0.4, label=f"worst of {self.n_variants} variants")
        ax1.axvline(self.bound_settle_ms, color="k", ls="--", lw=1.0, label="LP bound")
        ax1.set_yticks(y, names)
        ax1.invert_yaxis()
        ax1.set_xlabel("settle time (ms)")
        ax1.set_title(
            f"{self.plant}: {self.distance:g} {self.unit} seek, ±{self.settle_band:g} "
            f"{self.unit}, "
            f"bound {self.bound_settle_ms:.3f} ms"
        )
        finite = [v for v in nom + worst if np.isfinite(v)]
        if finite:
            ax1.set_xlim(0.0, 1.1 * max(finite))
        ax1.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0))
        show = [m for m in _FIGURE_METHODS if m in self.responses]
        t_max = 0.0
        for m in show:
            yy = self.responses[m]
            t = np.arange(yy.size) * self.dt * 1e3
            ax2.plot(t, yy - self.distance, label=m)
            t_max = max(t_max, self.row(m).settle_ms)
        ax2.axhline(self.settle_band, color="k", lw=0.8, ls=":")
        ax2.axhline(-self.settle_band, color="k", lw=0.8, ls=":")
        ax2.axvline(self.bound_settle_ms, color="k", ls="--", lw=1.0)
        ax2.set_ylim(-5 * self.settle_band, 5 * self.settle_band)
        ax2.set_xlim(0.6 * self.bound_settle_ms, 1.25 * max(t_max, self.bound_settle_ms))
        ax2.set_xlabel("time (ms)")
        ax2.set_ylabel(f"position - target ({self.unit})")
        ax2.set_title("nominal position near the target (band dotted, bound dashed)")
        ax2.legend(loc="upper right", ncol=2)
        if path is not None:
            save_figure(fig, path)
        return fig


_FIGURE_METHODS = (
    "step",
    "zhou2005",
    "zhou2005+rect(mode 1)",
    "optimal+zvd",
    "optimal+si",
    "lp/qp min-time",
    "robust lp/qp",
)


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return f"{v:.10g}"
    return str(v)


# --------------------------------------------------------------------------- the bench
@dataclass
class _Bench:
    """Everything one plant needs for the comparison."""

    plant: Plant
    dt: float
    models: list[DiscreteModel]  # variant 0 first
    u_max: float
    v_max: float | None  # tracks/sample (eq. 1 velocity Ka sum u)
    kb: float  # tracks/s^2 per input unit
    modes: tuple[tuple[float, float], ...]
    controller: DiscreteModel | None
    variant_index: list[int] = field(default_factory=lambda: [0])


def _rigid_gain(plant: Plant) -> float:
    """Rigid-body gain in tracks/s^2 per input unit (:meth:`Plant.accel_gain` / input_dt^2)."""
    ka = plant.accel_gain()
    if ka is None:
        msg = (
            f"plant {plant.name!r}: no rigid-body mode (freq 0) in its modal table and no "
            "seek accel_gain; compare needs a rigid-body gain for the profiles"
        )
        raise ParameterError(msg)
    return ka / plant.input_dt**2


def _dominant(plant: Plant, n: int = 2) -> tuple[tuple[float, float], ...]:
    """The ``n`` flexible modes with the largest static contribution ``|k| / w^2``."""
    if plant.name == "zhou2005":
        w = plant.extras["mode_omegas"][:2]
        z = plant.extras["mode_zetas"][:2]
        return tuple((float(wi) / (2 * math.pi), float(zi)) for wi, zi in zip(w, z, strict=True))
    flex = [m for m in plant.nominal.modes if m.freq > 0.0]
    nyq = 0.5 / plant.input_dt
    flex = [m for m in flex if m.freq < nyq]
    flex.sort(key=lambda m: abs(m.residue) / m.omega**2, reverse=True)
    return tuple((float(m.freq), float(m.zeta)) for m in flex[:n])


def _bench(name: str | Plant, variants: bool, quick: bool) -> _Bench:
    from ..plants import resolve_plant
    from ..seek import plant_seek_setup

    plant = resolve_plant(name)
    setup = plant_seek_setup(plant)
    u_max = setup.options["u_max"]
    if u_max is None:
        msg = (
            f"plant {plant.name!r} has no seek set-up for compare: give it a current limit "
            "(a plant file's [seek] u_max, or limits.u_max)"
        )
        raise ParameterError(msg)
    dt = plant.input_dt
    idx = list(range(plant.n_variants)) if variants else [0]
    if quick and variants and len(idx) > 3:
        idx = _quick_variants(plant)
    models = [c2d(plant.variant(i), dt) for i in idx]
    v_max = setup.options["v_max"]
    bench = _Bench(
        plant=plant,
        dt=dt,
        models=models,
        u_max=float(u_max),
        v_max=None if v_max is None else float(v_max),
        kb=_rigid_gain(plant),
        modes=_dominant(plant),
        controller=plant.controller,
        variant_index=idx,
    )
    return bench


def _quick_variants(plant: Plant) -> list[int]:
    """Nominal plus the two variants farthest from it in mode frequency (quick runs)."""
    f0 = np.array([m.freq for m in plant.nominal.modes])
    dist = []
    for i in range(1, plant.n_variants):
        fi = np.array([m.freq for m in plant.variant(i).modes])
        dist.append((float(np.sum(fi - f0)), i))
    dist.sort()
    return [0, dist[0][1], dist[-1][1]]


# --------------------------------------------------------------------------- measurement
def _settle(y: Array, target: float, eps: float) -> int | None:
    return settle_index(y, target, eps)  # the one rule; None: never within the simulation


def _last_active(u: Array, tol: float) -> int:
    nz = np.flatnonzero(np.abs(u) > tol)
    return int(nz[-1]) + 1 if nz.size else 0


@dataclass
class _Run:
    """Simulated nominal and variant responses of one method."""

    y: list[Array]  # position per variant
    u: Array  # nominal plant input
    command: int  # command samples
    kind: str


def _measure(bench: _Bench, method: str, run: _Run, distance: float, eps: float) -> CompareRow:
    ended = bench.controller is None and run.kind == "feedforward"
    settles: list[int | None] = []
    pos0: int | None = None
    for i, y in enumerate(run.y):
        s = _settle(y, distance, eps)
        if i == 0:
            pos0 = s
        if ended and s is not None:
            s = max(s, run.command)
        settles.append(s)
    nom = settles[0]
    y0 = run.y[0]
    inside = np.flatnonzero(in_band(y0, distance, eps))
    arrival = int(inside[0]) if inside.size else y0.size - 1
    start = min(max(run.command, arrival), y0.size - 1)
    seg = y0[start:]
    ms = bench.dt * 1e3
    nominal_ms = nom * ms if nom is not None else math.inf
    worst: float | None = None
    worst_n: int | None = None
    if len(run.y) > 1:
        worst_n = worst_settle(settles)  # None: a variant never settles
        worst = worst_n * ms if worst_n is not None else math.inf
    u = run.u
    ok = bool(np.max(np.abs(u)) <= bench.u_max * (1 + 1e-6)) if u.size else True
    if ok and bench.v_max is not None and run.kind == "feedforward" and u.size:
        k = bench.kb * bench.dt**2
        ok = bool(np.max(np.abs(k * np.cumsum(u))) <= bench.v_max * (1 + 1e-6))
    return CompareRow(
        method=method,
        settle_ms=nominal_ms,
        ratio_to_bound=math.nan,
        residual_pp=float(seg.max() - seg.min()),
        peak_input=float(np.max(np.abs(u))) if u.size else 0.0,
        energy=float(np.sum(u * u) * bench.dt),
        worst_settle_ms_over_variants=worst,
        settle_samples=nom,
        worst_settle_samples=worst_n,
        command_samples=int(run.command),
        position_settle_samples=pos0,
        limits_ok=ok,
        kind=run.kind,
    )


def _feedforward(bench: _Bench, u: Array) -> _Run:
    uu = np.concatenate([np.asarray(u, dtype=float), np.zeros(TAIL)])
    ys = [simulate(m, uu)[:, 0] for m in bench.models]
    tol = 1e-9 * bench.u_max
    return _Run(ys, np.asarray(u, dtype=float), _last_active(np.asarray(u), tol), "feedforward")


# --------------------------------------------------------------------------- profiles
def _filters(bench: _Bench, quick: bool) -> dict[str, ShapeFilter]:
    dt = bench.dt
    out: dict[str, ShapeFilter] = {}
    for fam in _FAMILIES:
        if quick and fam == "si":
            continue
        parts = []
        for f, z in bench.modes:
            if fam == "zv":
                parts.append(zv(f, z, dt=dt))
            elif fam == "zvd":
                parts.append(zvd(f, z, dt=dt))
            elif fam == "ei":
                parts.append(ei(f, z, 0.05, dt=dt) if z <= 0.4 else zvd(f, z, dt=dt))
            elif fam == "si":
                parts.append(si(f, z, 0.05, 0.2, dt=dt))
            else:
                parts.append(rect(f, z, dt=dt))
        out[fam] = convolve(*parts)
    return out


def _profile(bench: _Bench, distance: float, method: str) -> Profile:
    dt, kb, a = bench.dt, bench.kb, bench.u_max
    if bench.v_max is not None:
        v = bench.v_max / dt  # tracks/s (Ka = Kb dt)
    else:  # no velocity limit: above the bang-bang peak, never reached
        v = 2.0 * math.sqrt(abs(distance) * kb * a) + 2.0 * kb * a * dt
    return time_optimal_profile(distance, a, v, gain=kb, dt=dt, method=method)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- the bound
def _bound(
    bench: _Bench, distance: float, eps: float, *, hold: bool, robust: bool = False
) -> tuple[int, Array, Any]:
    """Minimum-time open-loop seek of the flexible plant through :func:`seek.seek`.

    The plant without its controller (the physical limit: the best any input
    within ``|u| <= u_max`` -- and the velocity limit where the plant has one --
    can do), automatic horizons, ``k*`` proved minimal by ``seek``.  ``hold``:
    the command ends by ``k*`` (``hold_from_settle``).  ``robust``: one input
    for every evaluated variant.  Returns ``(k*, input, result)``.
    """
    from ..seek import plant_seek_setup

    sd = bench.plant.seek_defaults
    open_plant = dataclasses.replace(
        bench.plant,
        controller=None,
        seek=dataclasses.replace(sd, horizon=None, control_horizon=None),
    )
    setup = plant_seek_setup(open_plant, u_max=bench.u_max, robust=robust)
    extra: dict[str, Any] = {"hold_from_settle": hold}
    if robust:
        loops = [setup.loops[setup.variants.index(i)] for i in bench.variant_index]
        extra["models"] = loops[1:] or None
    res = setup.run(distance, eps, **extra)
    if not res.feasible or res.k_star is None:
        msg = (
            f"compare: the minimum-time bound for {distance:g} is infeasible: {res.diagnosis}; "
            "pass a larger settle_band or a shorter distance"
        )
        raise SolverError(msg)
    k = int(res.k_star)
    u = np.asarray(res.r, dtype=float)[:, 0]
    return k, (u[:k] if hold else u), res


# --------------------------------------------------------------------------- closed loop
def _loops(bench: _Bench) -> list[Any]:
    """The seek set-up's closed loops of the evaluated variants (nominal first)."""
    from ..seek import plant_seek_setup

    assert bench.controller is not None
    rob = plant_seek_setup(bench.plant, u_max=bench.u_max, robust=True)
    return [rob.loops[rob.variants.index(i)] for i in bench.variant_index]


def _closed_run(bench: _Bench, loops: list[Any], r: Array, r_s: Array) -> _Run:
    L = r.shape[0] + TAIL
    R = np.vstack([r, np.tile(r_s, (L - r.shape[0], 1))])
    ys, u0 = [], np.zeros(0)
    for i, lp in enumerate(loops):
        sim = lp.simulate(R)
        ys.append(sim["y"][:, 0])
        if i == 0:
            u0 = sim["u"][:, 0]
    diff = np.abs(r - r_s[None, :]).max(axis=1)
    cmd = _last_active(diff, 1e-9 * max(1.0, float(np.max(np.abs(r_s)))))
    return _Run(ys, u0, cmd, "closed loop")


def _step_run(bench: _Bench, distance: float) -> _Run:
    """Step set point under the baseline controller, input saturated at ``u_max``."""
    K = bench.controller
    assert K is not None
    L = 2 * TAIL
    ys, u0 = [], np.zeros(0)
    for i, G in enumerate(bench.models):
        if np.any(G.D):
            msg = "compare: the step simulation needs a plant with D = 0 (a delay)"
            raise ParameterError(msg)
        xg = np.zeros(G.n_states)
        xc = np.zeros(K.n_states)
        y = np.empty(L)
        u = np.empty(L)
        Cg, Ag, Bg = G.C[0], G.A, G.B[:, 0]
        Ac, Bc, Cc, Dc = K.A, K.B[:, 0], K.C[0], float(K.D[0, 0])
        for k in range(L):
            yk = float(Cg @ xg)
            e = distance - yk
            uk = min(max(float(Cc @ xc) + Dc * e, -bench.u_max), bench.u_max)
            xc = Ac @ xc + Bc * e
            xg = Ag @ xg + Bg * uk
            y[k], u[k] = yk, uk
        ys.append(y)
        if i == 0:
            u0 = u
    return _Run(ys, u0, 0, "closed loop")


# --------------------------------------------------------------------------- compare
def compare(
    plant: str | Plant,
    distance: float,
    *,
    settle_band: float | None = None,
    variants: bool = True,
    quick: bool = False,
) -> CompareResult:
    """Run the same seek with every method on one plant and compare with the LP bound.

    Parameters
    ----------
    plant : str or Plant
        A plant with a seek set-up (a current limit): ``"zhou2005"``,
        ``"nss-v2-seek"``, ``"boettcher2012"``, or a plant file / :class:`Plant`.
    distance : float
        Seek length in tracks (> 0).
    settle_band : float, optional
        Half-width of the settle band in output units (default: the plant's
        ``seek_defaults.settle_band``).
    variants : bool
        Evaluate every plant variant (worst settle) and design the robust
        multi-model reference; ``False``: nominal only, no robust row.
    quick : bool
        Faster settings for tests: at most three variants (nominal and the
        two with the lowest and highest mode frequencies), no SI filters.

    Returns
    -------
    CompareResult
        ``bound_settle_ms`` and one row per method.

    Raises
    ------
    ParameterError
        For an unsupported plant, a non-positive distance or band.
    SolverError
        If the minimum-time LP does not converge.

    Examples
    --------
    >>> res = compare("nss-v2-seek", 10.0, variants=False, quick=True)
    >>> res.row("lp/qp min-time").ratio_to_bound
    1.0
    """
    dist = float(check_finite("distance", distance))
    if dist <= 0:
        msg = f"distance must be > 0 (a seek length, output units); got {distance!r}"
        raise ParameterError(msg)
    bench = _bench(plant, variants, quick)
    if settle_band is None:
        sb = bench.plant.seek_defaults.settle_band
        if sb is None:
            msg = (
                f"settle_band: plant {bench.plant.name!r} has no default settle band; pass "
                "settle_band (output units, > 0)"
            )
            raise ParameterError(msg)
        eps = float(sb)
    else:
        eps = check_positive("settle_band", settle_band)
    if not eps < dist:
        msg = (
            f"settle_band must be smaller than the distance {dist:g} (a seek that starts "
            f"inside its band has nothing to settle); got {eps:g}; pass a smaller "
            "settle_band or a longer distance"
        )
        raise ParameterError(msg)
    dt = bench.dt
    runs: dict[str, _Run] = {}
    diag: dict[str, Any] = {}
    if bench.controller is not None:
        runs["step"] = _step_run(bench, dist)
    base = {m: _profile(bench, dist, m) for m in ("optimal", "zhou2005")}
    filters = _filters(bench, quick)
    diag["filters"] = {k: f.name for k, f in filters.items()}
    for m, prof in base.items():
        runs[m] = _feedforward(bench, prof.u)
        for fam, flt in filters.items():
            runs[f"{m}+{fam}"] = _feedforward(bench, shape_profile(prof, flt).u)
    # the paper's shaped command: Zhou's profile with the rectangle filter of mode 1 only
    f1, z1 = bench.modes[0]
    paper = shape_profile(base["zhou2005"], rect(f1, z1, dt=dt))
    runs["zhou2005+rect(mode 1)"] = _feedforward(bench, paper.u)
    ended = bench.controller is None
    # the bound: the nominal open-loop minimum-time seek, through seek() (k* proved
    # minimal); on a plant without feedback the command must end by k*
    k_bound, u_bound, bound_res = _bound(bench, dist, eps, hold=ended)
    diag["bound_design_samples"] = int(u_bound.size)
    diag["bound_k_star_minimal"] = bound_res.k_star_minimal
    if ended and not quick:
        k_free, _, _ = _bound(bench, dist, eps, hold=False)
        diag["bound_free_command_samples"] = int(k_free)
    if ended:
        runs["lp/qp min-time"] = _feedforward(bench, u_bound)
        if variants and len(bench.models) > 1:
            k_rob, u_rob, _ = _bound(bench, dist, eps, hold=True, robust=True)
            runs["robust lp/qp"] = _feedforward(bench, u_rob)
            diag["robust_k_star"] = k_rob
    else:
        from ..seek import plant_seek_setup

        nominal = plant_seek_setup(bench.plant, u_max=bench.u_max)
        res = nominal.run(dist, eps)
        if not res.feasible:
            msg = f"compare: the closed-loop minimum-time seek is infeasible: {res.diagnosis}"
            raise SolverError(msg)
        loops = _loops(bench)
        r_s = loops[0].residual(dist)
        runs["lp/qp min-time"] = _closed_run(bench, loops, res.r, r_s)
        diag["seek_k_star"] = res.k_star
        diag["seek_reference"] = np.asarray(res.r).tolist()
        diag["seek_setup"] = nominal.to_dict()
        if variants and len(loops) > 1:
            # the robust design constrains exactly the variants compare evaluates
            rres = nominal.run(dist, eps, models=loops[1:])
            if rres.feasible:
                runs["robust lp/qp"] = _closed_run(bench, loops, rres.r, r_s)
                diag["robust_k_star"] = rres.k_star
            else:
                diag["robust_infeasible"] = rres.diagnosis
    ms = dt * 1e3
    bound_ms = k_bound * ms
    rows = []
    for m, rn in runs.items():
        row = _measure(bench, m, rn, dist, eps)
        ratio = row.settle_ms / bound_ms if bound_ms > 0 else math.inf
        rows.append(dataclasses.replace(row, ratio_to_bound=ratio))
    if "robust lp/qp" in runs:
        nom_w = next(r for r in rows if r.method == "lp/qp min-time").worst_settle_ms_over_variants
        rob_w = next(r for r in rows if r.method == "robust lp/qp").worst_settle_ms_over_variants
        diag["robust_worst_settle_ms"] = rob_w
        diag["nominal_design_worst_settle_ms"] = nom_w
        diag["robust_worst_over_bound"] = (rob_w / bound_ms) if rob_w is not None else None
    diag["variants"] = len(bench.models)
    return CompareResult(
        plant=bench.plant.name,
        distance=dist,
        settle_band=eps,
        dt=dt,
        bound_settle_samples=int(k_bound),
        bound_settle_ms=bound_ms,
        rows=tuple(rows),
        n_variants=len(bench.models),
        u_max=bench.u_max,
        v_max=bench.v_max,
        accel_gain=bench.kb,
        modes=bench.modes,
        responses={m: rn.y[0] for m, rn in runs.items()},
        diagnostics=diag,
        unit=bench.plant.units.get("output", "track"),
    )


# --------------------------------------------------------------------------- study
def run(out: Path, *, quick: bool = False) -> dict[str, Any]:
    """The ``compare`` study: every method on the three seek plants, against the LP bound.

    Writes ``compare_<plant>.csv`` and ``compare_<plant>.png`` per plant into
    ``out`` and returns the summary (``"plants"``, ``"figures"``, ``"claims"``).

    Parameters
    ----------
    out : Path
        Output directory (created).
    quick : bool
        Quick settings (see :func:`compare`) and a 2e3-track zhou2005 seek.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plants: dict[str, Any] = {}
    figures: list[dict[str, str]] = []
    claims: list[dict[str, Any]] = []
    for name, d in PLANTS.items():
        dist = 2e3 if quick and name == "zhou2005" else d
        res = compare(name, dist, quick=quick)
        stem = f"compare_{name.replace('-', '_')}"
        res.write_csv(out / f"{stem}.csv")
        res.plot(out / f"{stem}.png")
        plants[name] = {
            "bound_settle_ms": res.bound_settle_ms,
            "rows": [r.to_dict() for r in res.rows],
            "distance": dist,
            "settle_band": res.settle_band,
            "bound_settle_samples": res.bound_settle_samples,
            "n_variants": res.n_variants,
            "diagnostics": res.diagnostics,
        }
        figures.append(
            {
                "file": f"{stem}.png",
                "caption": f"{name}: {dist:g}-track seek, settle time of every method vs the "
                f"LP minimum-time bound ({res.bound_settle_ms:.3f} ms), and the nominal "
                "position near the target",
            }
        )
        fastest = min(
            (r for r in res.rows if math.isfinite(r.settle_ms)), key=lambda r: r.settle_ms
        )
        claims.append(
            {
                "claim": "no method settles before the LP minimum-time bound",
                "paper": "physical limit (LP bound)",
                "ours": f"bound {res.bound_settle_ms:.3f} ms; fastest {fastest.method} "
                f"{fastest.settle_ms:.3f} ms (x{fastest.ratio_to_bound:.3f})",
                "plant": name,
            }
        )
        rob = res.diagnostics.get("robust_worst_settle_ms")
        nom = res.diagnostics.get("nominal_design_worst_settle_ms")
        if rob is not None and nom is not None:
            claims.append(
                {
                    "claim": "robust multi-model design: worst settle over the variants vs "
                    "the nominal minimum-time design's worst",
                    "paper": "robust <= nominal worst",
                    "ours": f"robust {rob:.3f} ms (x{rob / res.bound_settle_ms:.3f} of the "
                    f"bound) vs nominal design {nom:.3f} ms",
                    "plant": name,
                }
            )
    return {"plants": plants, "figures": figures, "claims": claims, "quick": quick}
