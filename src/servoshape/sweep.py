"""Parameter sweeps on dask.distributed with a resumable, crash-safe result store.

A sweep is a TOML file::

    [sweep]
    name = "zhou-variants"
    kind = "simulate"          # a registered task kind (see task_kinds())
    seed = 0                   # base seed; every task gets its own derived seed
    store = "zhou.sweep"       # result store, relative to the TOML file

    [grid]                     # the Cartesian product of these lists
    variant = [0, 1, 2, 3, 4]
    width = { start = 20, stop = 60, step = 20 }    # 20, 40, 60 (stop inclusive)

    [options]                  # fixed parameters of every task
    plant = "zhou2005"

Every grid point is a task whose id is a hash of its kind, kind version,
seed and *all* its validated parameters (defaults included) as canonical
JSON, so the id does not depend on the order of the grid or on which
engineer wrote the file.

**Store.**  A directory::

    STORE/sweep.json                 manifest (name, kind, config, task count)
    STORE/parts/<task_id>.parquet    one row per finished task
    STORE/.lock                      pid of the sweep writing the store

Each part is written to a temporary file, fsync'ed and renamed over its
final name (``os.replace``), so a part is either complete or absent: a
sweep killed at any instant (SIGKILL included) loses only the tasks that
were still running and never leaves a torn record.  This is why the store
is a directory of Parquet parts rather than one JSON-lines file: an
append-only file can end in a half-written line that the reader and the
next writer would have to detect and repair, whereas a rename cannot be
half done.  The parts are typed columns that pandas, pyarrow and dask read
directly (``pandas.read_parquet(STORE / "parts")``), and naming each part
after its task id makes a duplicate row impossible: a recomputed task
would replace its own part, not add a second one.  ``resume=True`` lists
the parts whose status is ``"ok"`` and submits only the other tasks
(failed tasks are retried).

**Kinds.**  ``simulate`` (open-loop input on a plant variant), ``profile``
(time-optimal seek profile and its residual), ``seek`` (closed-loop
reference shaping with :func:`servoshape.seek.seek`: plant variants x seek
lengths x methods), ``loopshape`` (a Chen 2013 Q filter on the ``nss-v1``
baseline loop) and ``sleep`` (engine diagnostics); the parameters of each
are the fields of its ``*Params`` model.  Models a task needs (closed
loops, lifted plants, inverse models) are built once per worker process
and cached.

Results are plain scalars (float, int, bool, str) per task; a task that
raises stores ``status = "error"`` and the message, so one infeasible seek
does not stop a thousand-task sweep.

dask, distributed and pyarrow are the optional extra ``servoshape[sweep]``
and are imported only when a sweep runs on a cluster or touches the store;
``n_workers=0`` runs the tasks serially in this process without dask (the
debugging path; the store is still written).
"""

from __future__ import annotations

__all__ = [
    "SweepConfig",
    "SweepResult",
    "Task",
    "TaskContext",
    "TaskKind",
    "export_seek_table",
    "load_config",
    "load_store",
    "read_records",
    "register_task_kind",
    "run_sweep",
    "run_task",
    "store_status",
    "task_kinds",
]

import contextlib
import functools
import hashlib
import itertools
import json
import math
import os
import re
import socket
import time
import tomllib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pydantic

from ._io import atomic_open, write_json
from .errors import ConfigError, ParameterError, ServoshapeError, SolverError

Scalar = float | int | bool | str
_FORMAT = "servoshape-sweep/1"
_META = (
    "task_id",
    "seq",
    "kind",
    "status",
    "error",
    "elapsed_s",
    "started_at",
    "finished_at",
    "worker",
)
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")


def _missing_extra(what: str, exc: ImportError) -> SolverError:
    msg = (
        f"{what} needs the optional dependencies of servoshape[sweep] "
        f"(dask[distributed], pyarrow); {exc.name or exc} is not installed; "
        "install them with: pip install 'servoshape[sweep]'"
    )
    return SolverError(msg)


# --------------------------------------------------------------------------- kinds


class _Params(pydantic.BaseModel):
    """Base of every task kind's parameter model (unknown keys are errors)."""

    model_config = pydantic.ConfigDict(extra="forbid", frozen=True)


@dataclass(frozen=True)
class TaskContext:
    """What a task function knows besides its parameters.

    Parameters
    ----------
    task_id : str
        The task's stable id (hex).
    seed : int
        The task's own seed, derived from the sweep seed and the task id;
        seed ``numpy.random.default_rng(ctx.seed)`` with it.
    """

    task_id: str
    seed: int


@dataclass(frozen=True)
class TaskKind:
    """A registered task kind: validated parameters in, named scalars out.

    Parameters
    ----------
    name : str
        The ``kind`` of a sweep file.
    func : callable
        ``func(params, ctx) -> Mapping[str, scalar]`` with ``params`` an
        instance of ``params`` and ``ctx`` a :class:`TaskContext`.  It must be
        importable by reference (a module-level function) so that dask
        workers can run it.
    params : type of pydantic.BaseModel
        The parameter model (field defaults are the kind's defaults).
    outputs : tuple of str
        The result names ``func`` returns, in table order.
    version : int
        Bump it when the computation changes: it is part of every task id,
        so stored results of the old version are not reused.
    description : str
        One line for listings.
    """

    name: str
    func: Callable[[Any, TaskContext], Mapping[str, Any]]
    params: type[pydantic.BaseModel]
    outputs: tuple[str, ...]
    version: int = 1
    description: str = ""

    @property
    def param_names(self) -> tuple[str, ...]:
        """The parameter names of this kind."""
        return tuple(self.params.model_fields)


_KINDS: dict[str, TaskKind] = {}


def register_task_kind(
    name: str,
    params: type[pydantic.BaseModel],
    outputs: Sequence[str],
    *,
    version: int = 1,
    description: str = "",
) -> Callable[[Callable[[Any, TaskContext], Mapping[str, Any]]], Callable[..., Any]]:
    """Decorator registering a task function under a sweep ``kind``.

    Parameters
    ----------
    name : str
        Kind name (letters, digits, ``_ - .``).
    params : type of pydantic.BaseModel
        Parameter model; use ``extra="forbid"`` so that typos are errors.
    outputs : sequence of str
        Names of the scalar results the function returns.
    version : int, optional
        Computation version (part of every task id).
    description : str, optional
        One line for listings.

    Examples
    --------
    >>> class _P(pydantic.BaseModel):
    ...     x: float = 0.0
    >>> @register_task_kind("square-doc", _P, ["y"], description="y = x^2")
    ... def _square(p, ctx):
    ...     return {"y": p.x**2}
    >>> run_task("square-doc", {"x": 3.0})["y"]
    9.0
    """
    if not _NAME_RE.match(name):
        msg = f"task kind name must match {_NAME_RE.pattern}; got {name!r}"
        raise ParameterError(msg)
    outs = tuple(str(o) for o in outputs)
    clash = (set(outs) | set(params.model_fields)) & set(_META)
    if clash or set(outs) & set(params.model_fields):
        bad = sorted(clash | (set(outs) & set(params.model_fields)))
        msg = (
            f"task kind {name!r}: names {bad} are used twice (reserved store columns are "
            f"{list(_META)}; outputs and parameters must differ); rename them"
        )
        raise ParameterError(msg)

    def deco(
        func: Callable[[Any, TaskContext], Mapping[str, Any]],
    ) -> Callable[[Any, TaskContext], Mapping[str, Any]]:
        _KINDS[name] = TaskKind(name, func, params, outs, int(version), description)
        return func

    return deco


def task_kinds() -> dict[str, TaskKind]:
    """The registered task kinds by name.

    Examples
    --------
    >>> {"loopshape", "profile", "seek", "simulate", "sleep"} <= set(task_kinds())
    True
    """
    return dict(_KINDS)


def _kind(name: str) -> TaskKind:
    if name not in _KINDS:
        msg = f"unknown task kind {name!r}; registered kinds are {sorted(_KINDS)}"
        raise ParameterError(msg)
    return _KINDS[name]


# --------------------------------------------------------------------------- built-in kinds


@functools.lru_cache(maxsize=64)
def _plant_model(plant: str, variant: int, dt: float | None) -> Any:
    from .plants import get_plant

    return get_plant(plant).discrete(variant, dt)


def _check_plant(plant: str, variant: int) -> None:
    from .plants import get_plant

    p = get_plant(plant)  # ParameterError lists the plants
    if not 0 <= variant < p.n_variants:
        msg = f"variant must be in 0..{p.n_variants - 1} for plant {plant!r}; got {variant}"
        raise ValueError(msg)


def _simulate_siso(model: Any, u: np.ndarray, n: int) -> np.ndarray:
    """Output of a SISO discrete model from rest for ``n`` samples of ``u`` (zero-padded)."""
    A, b, c, d = model.A, model.B[:, 0], model.C[0], float(model.D[0, 0])
    x = np.zeros(A.shape[0])
    y = np.empty(n)
    m = u.size
    for k in range(n):
        uk = float(u[k]) if k < m else 0.0
        y[k] = c @ x + d * uk
        x = A @ x + b * uk
    return y


def _settle(err: np.ndarray, band: float) -> int:
    """Samples until ``|err|`` stays within ``band`` (``err.size`` if it never does)."""
    out = np.flatnonzero(np.abs(err) > band)
    return 0 if out.size == 0 else int(out[-1]) + 1


class SimulateParams(_Params):
    """Parameters of the ``simulate`` kind: an open-loop input applied to a plant variant.

    ``input``: ``"impulse"`` (one sample of ``amplitude``), ``"pulse"``
    (``width`` samples of ``amplitude``) or ``"bangbang"`` (``width`` samples
    of ``+amplitude`` then ``width`` of ``-amplitude``, a rest-to-rest move of
    a rigid body).  After the input the response tends to a line (a coasting
    rigid body, or a constant); the line is fitted to the last quarter of the
    ``n_samples`` horizon and the outputs measure the tail's deviation from
    it.  Units: ``amplitude`` in plant input units (A),
    ``settle_band`` and ``noise`` in plant output units (tracks), ``dt`` in s.
    """

    plant: str = "zhou2005"
    variant: int = 0
    input: Literal["impulse", "pulse", "bangbang"] = "bangbang"
    amplitude: float = 1.0
    width: int = pydantic.Field(default=50, ge=1)
    n_samples: int = pydantic.Field(default=2000, ge=4)
    dt: float | None = pydantic.Field(default=None, gt=0)
    settle_band: float = pydantic.Field(default=0.01, gt=0)
    noise: float = pydantic.Field(default=0.0, ge=0)

    @pydantic.model_validator(mode="after")
    def _check(self) -> SimulateParams:
        _check_plant(self.plant, self.variant)
        if not math.isfinite(self.amplitude):
            raise ValueError(f"amplitude must be finite; got {self.amplitude}")
        n_in = {"impulse": 1, "pulse": self.width, "bangbang": 2 * self.width}[self.input]
        if self.n_samples < n_in + 4:
            msg = (
                f"n_samples must exceed the input length ({n_in} samples) by >= 4 so that "
                f"there is a tail to measure; got {self.n_samples}"
            )
            raise ValueError(msg)
        return self


@register_task_kind(
    "simulate",
    SimulateParams,
    [
        "input_samples",
        "y_peak",
        "y_final",
        "v_final",
        "residual_pp",
        "residual_rms",
        "settle_samples",
        "settled",
    ],
    description="open-loop impulse / pulse / bang-bang response metrics of a plant variant",
)
def _simulate_task(p: SimulateParams, ctx: TaskContext) -> dict[str, Any]:
    """Residual vibration after an open-loop input (detrended tail of the position)."""
    model = _plant_model(p.plant, p.variant, p.dt)
    a = p.amplitude
    if p.input == "impulse":
        u = np.array([a])
    elif p.input == "pulse":
        u = np.full(p.width, a)
    else:
        u = np.concatenate([np.full(p.width, a), np.full(p.width, -a)])
    y = _simulate_siso(model, u, p.n_samples)
    if p.noise:
        y = y + np.random.default_rng(ctx.seed).normal(0.0, p.noise, y.size)
    tail = y[u.size :]
    k = np.arange(tail.size, dtype=float)
    # after the input the plant tends to a line (rigid body coasting); fit the asymptote
    # on the last quarter of the horizon and measure the tail's deviation from it
    last = max(2, tail.size // 4)
    slope, icpt = np.polyfit(k[-last:], tail[-last:], 1)
    resid = tail - (slope * k + icpt)
    settle = _settle(resid, p.settle_band)
    return {
        "input_samples": int(u.size),
        "y_peak": float(np.max(np.abs(y))),
        "y_final": float(y[-1]),
        "v_final": float(slope / model.dt),
        "residual_pp": float(np.ptp(resid)),
        "residual_rms": float(np.sqrt(np.mean(resid**2))),
        "settle_samples": settle,
        "settled": bool(settle < resid.size),
    }


class ProfileParams(_Params):
    """Parameters of the ``profile`` kind: a time-optimal seek and its residual on a plant.

    The profile is built in the plant's samples units (``dt = 1``: distance
    in tracks, ``a_max`` in A, ``v_max`` in tracks/sample, ``gain`` in
    tracks/sample^2/A; defaults from the plant's ``limits``) with
    :func:`servoshape.profiles.time_optimal_profile`, then applied to the
    plant variant (exact ZOH at the plant's input rate) followed by
    ``tail`` samples of zero input; the residual is the position error
    after the command ends: ``overshoot`` (beyond the target, tracks),
    ``settle_samples`` (after the command until ``|error| <= settle_band``
    for good) and ``residual``, the peak ``|error|`` from ``residual_delay``
    samples after the command on (the plant's low-frequency section lags the
    rigid body, so the first samples mostly measure that lag).  ``shaper``
    is a :func:`servoshape.shapers.parse_shaper_spec` string with FREQ in Hz
    (e.g. ``"zvd:974:0.7+zv:1623:0.08"``), designed at the plant's input
    sample period and convolved with the profile.
    """

    plant: str = "zhou2005"
    variant: int = 0
    distance: float
    method: Literal["optimal", "zhou2005"] = "optimal"
    a_max: float | None = pydantic.Field(default=None, gt=0)
    v_max: float | None = pydantic.Field(default=None, gt=0)
    gain: float | None = pydantic.Field(default=None, gt=0)
    tail: int = pydantic.Field(default=500, ge=2)
    settle_band: float = pydantic.Field(default=0.05, gt=0)
    residual_delay: int = pydantic.Field(default=50, ge=0)
    shaper: str | None = None

    @pydantic.model_validator(mode="after")
    def _check(self) -> ProfileParams:
        _check_plant(self.plant, self.variant)
        if not math.isfinite(self.distance):
            raise ValueError(f"distance must be finite; got {self.distance}")
        if self.residual_delay >= self.tail:
            msg = (
                f"residual_delay ({self.residual_delay} samples) must be below tail "
                f"({self.tail} samples); lengthen tail or shorten residual_delay"
            )
            raise ValueError(msg)
        from .plants import get_plant

        if self.shaper is not None:
            from .shapers import parse_shaper_spec

            try:
                parse_shaper_spec(self.shaper, get_plant(self.plant).input_dt)
            except ParameterError as exc:
                raise ValueError(str(exc)) from exc
        lim = get_plant(self.plant).limits
        for key, name in (("u_max", "a_max"), ("v_max", "v_max"), ("accel_gain", "gain")):
            if getattr(self, name) is None and key not in lim:
                msg = (
                    f"{name} is required: plant {self.plant!r} has no {key!r} in its limits; "
                    f"set {name} in [options]"
                )
                raise ValueError(msg)
        return self


@register_task_kind(
    "profile",
    ProfileParams,
    [
        "samples",
        "filter_samples",
        "m1",
        "n1",
        "alpha",
        "case",
        "final_position",
        "final_velocity",
        "peak_u",
        "peak_v",
        "overshoot",
        "residual",
        "settle_samples",
        "settled",
    ],
    description="time-optimal seek profile (servoshape.profiles) and its residual on a plant",
)
def _profile_task(p: ProfileParams, ctx: TaskContext) -> dict[str, Any]:
    """Profile metrics plus the residual position error on the plant variant."""
    from .plants import get_plant
    from .profiles import time_optimal_profile

    plant = get_plant(p.plant)
    lim = plant.limits
    a_max = p.a_max if p.a_max is not None else lim["u_max"]
    v_max = p.v_max if p.v_max is not None else lim["v_max"]
    gain = p.gain if p.gain is not None else lim["accel_gain"]
    prof = time_optimal_profile(p.distance, a_max, v_max, gain=gain, dt=1.0, method=p.method)
    u, n_filt = prof.u, 0
    final_p, final_v, peak_u, peak_v = (
        prof.final_position,
        prof.final_velocity,
        prof.peak_u,
        prof.peak_v,
    )
    if p.shaper is not None:
        from .profiles import rigid_response
        from .shapers import parse_shaper_spec

        taps = np.asarray(parse_shaper_spec(p.shaper, plant.input_dt).taps, dtype=float)
        u, n_filt = np.convolve(prof.u, taps), int(taps.size)
        pos, vel = rigid_response(u, gain=gain, dt=1.0, velocity_gain=prof.velocity_gain)
        final_p, final_v = float(pos[-1]), float(vel[-1])
        peak_u, peak_v = float(np.max(np.abs(u))), float(np.max(np.abs(vel)))
    n = int(u.size)
    model = _plant_model(p.plant, p.variant, None)
    y = _simulate_siso(model, u, n + p.tail + 1)
    err = y[n + 1 :] - p.distance  # y[N] is the first sample after the command
    settle = _settle(err, p.settle_band)
    return {
        "samples": n,
        "filter_samples": n_filt,
        "m1": -1 if prof.m1 is None else int(prof.m1),
        "n1": -1 if prof.n1 is None else int(prof.n1),
        "alpha": math.nan if prof.alpha is None else float(prof.alpha),
        "case": prof.case,
        "final_position": final_p,
        "final_velocity": final_v,
        "peak_u": peak_u,
        "peak_v": peak_v,
        "overshoot": max(0.0, float(np.max(np.sign(p.distance) * err))),
        "residual": float(np.max(np.abs(err[p.residual_delay :]))),
        "settle_samples": settle,
        "settled": bool(settle < err.size),
    }


# ---- seek: closed-loop (or open-loop) reference shaping, servoshape.seek


@functools.lru_cache(maxsize=128)
def _seek_loop(plant: str, variant: int) -> Any:
    """The :class:`~servoshape.seek.ClosedLoop` of one plant variant, built once per process.

    A plant with a baseline controller gives the closed loop of eq. (1)-(9)
    with the references ``plant.extras["seek_references"]`` (default
    ``"r1"``, the set point, as in the paper's HDD study); a plant without one
    gives the open loop (``C = 0``, the reference is the plant input).  The
    model is exact ZOH at the controller period ``plant.dt``.  This is what
    ``servoshape seek --plant`` builds.
    """
    from .plants import get_plant
    from .seek import ClosedLoop

    p = get_plant(plant)
    G = p.discrete(variant, dt=p.dt)
    if p.controller is None:
        return ClosedLoop.from_plant(G)
    refs = str(p.extras.get("seek_references", "r1"))
    return ClosedLoop.from_plant(G, p.controller, references=refs)


def _seek_loops(plant: str, variant: int, robust: bool) -> tuple[Any, list[Any]]:
    """Nominal loop and the further models (every other variant when ``robust``)."""
    from .plants import get_plant

    nominal = _seek_loop(plant, variant)
    if not robust:
        return nominal, []
    n = get_plant(plant).n_variants
    return nominal, [_seek_loop(plant, i) for i in range(n) if i != variant]


class SeekParams(_Params):
    """Parameters of the ``seek`` kind: a closed-loop seek designed by :func:`servoshape.seek.seek`.

    ``plant`` with a baseline controller (``boettcher2012``, ``nss-v1``, ...)
    is seeked in closed loop (the set point ``r1`` is shaped); a plant
    without one (``zhou2005``, ``nss-v2-seek``) in open loop (the plant input
    is the reference).  ``distance`` is the target (tracks), ``settle_band``
    the half-width ``eps`` of the settle band (tracks), ``u_max`` /
    ``du_max`` the limits on the plant input and its rate per sample (plant
    input units, e.g. DAC; ``u_max`` defaults to the plant's
    ``limits["u_max"]``).  ``k_star = None`` is the minimum-time design
    (LP bisection), an integer a fixed settle sample; both end with the
    minimum-energy QP.  ``horizon`` (N) and ``control_horizon`` (M) default
    to :func:`~servoshape.seek.seek`'s automatic choice; ``boettcher2012``
    recommends ``horizon = 300``, ``control_horizon = 100``
    (``extras["seek_horizon"]``).  ``robust = true`` constrains every plant
    variant with one reference (``variant`` is the nominal model whose
    response is reported).  Times are samples of the controller period
    ``plant.dt``.
    """

    plant: str = "boettcher2012"
    variant: int = 0
    distance: float
    settle_band: float = pydantic.Field(gt=0)
    u_max: float | None = pydantic.Field(default=None, gt=0)
    du_max: float | None = pydantic.Field(default=None, gt=0)
    k_star: int | None = pydantic.Field(default=None, ge=0)
    horizon: int | None = pydantic.Field(default=None, ge=1)
    control_horizon: int | None = pydantic.Field(default=None, ge=1)
    robust: bool = False
    solver: Literal["auto", "highs", "daqp", "piqp", "clarabel", "cvxpy"] = "auto"

    @pydantic.model_validator(mode="after")
    def _check(self) -> SeekParams:
        _check_plant(self.plant, self.variant)
        if not math.isfinite(self.distance):
            raise ValueError(f"distance must be finite (tracks); got {self.distance}")
        from .plants import get_plant

        if self.u_max is None and "u_max" not in get_plant(self.plant).limits:
            msg = (
                f"u_max is required: plant {self.plant!r} has no 'u_max' in its limits; "
                "set u_max (plant input units) in [options]"
            )
            raise ValueError(msg)
        N, M = self.horizon, self.control_horizon
        if N is not None and M is not None and N < M:
            msg = (
                f"horizon N={N} must be >= control_horizon M={M}; lengthen horizon or "
                "shorten control_horizon"
            )
            raise ValueError(msg)
        if N is not None and self.k_star is not None and self.k_star >= N:
            msg = f"k_star={self.k_star} must be below horizon N={N}; lengthen horizon"
            raise ValueError(msg)
        return self


def _int_or(v: int | None, missing: int = -1) -> int:
    return missing if v is None else int(v)


@register_task_kind(
    "seek",
    SeekParams,
    [
        "feasible",
        "k_star_used",
        "k_star_minimal",
        "settle_samples",
        "settle_ms",
        "worst_settle_samples",
        "energy",
        "peak_u",
        "solve_ms",
        "solver_used",
        "seek_status",
        "blocking",
        "horizon_used",
        "control_horizon_used",
        "n_models",
    ],
    description="closed-/open-loop seek reference by LP bisection + QP (servoshape.seek)",
)
def _seek_task(p: SeekParams, ctx: TaskContext) -> dict[str, Any]:
    """One seek; an infeasible design is a result (``feasible = False``), not an error.

    Integers that do not exist (no ``k*``, never settles) are ``-1``, floats
    ``NaN``; ``peak_u`` is the largest ``|u_G|`` over every model;
    ``blocking`` names the blocking constraint group when infeasible.
    """
    from .plants import get_plant
    from .seek import seek

    plant = get_plant(p.plant)
    loop, models = _seek_loops(p.plant, p.variant, p.robust)
    u_max = p.u_max if p.u_max is not None else plant.limits["u_max"]
    res = seek(
        loop,
        p.distance,
        p.settle_band,
        u_max=u_max,
        du_max=p.du_max,
        k_star=p.k_star,
        horizon=p.horizon,
        control_horizon=p.control_horizon,
        solver=p.solver,
        models=models or None,
    )
    settle = _int_or(res.settle_samples)
    u_all = res.model_u if res.model_u.size else res.u
    return {
        "feasible": bool(res.feasible),
        "k_star_used": _int_or(res.k_star),
        "k_star_minimal": bool(res.k_star_minimal),
        "settle_samples": settle,
        "settle_ms": settle * plant.dt * 1e3 if settle >= 0 else math.nan,
        "worst_settle_samples": _int_or(res.worst_settle_samples),
        "energy": float(res.energy) if res.feasible else math.nan,
        "peak_u": float(np.max(np.abs(u_all))) if u_all.size else math.nan,
        "solve_ms": float(res.solve_ms),
        "solver_used": res.solver,
        "seek_status": res.status,
        "blocking": res.blocking or "",
        "horizon_used": int(res.horizon),
        "control_horizon_used": int(res.control_horizon),
        "n_models": 1 + len(models),
    }


# ---- loopshape: Q filter of Chen et al. (2013) on the nss-v1 baseline loop

_ATTEN_FLOOR_DB = -400.0


@functools.lru_cache(maxsize=4)
def _ls_base(plant: str) -> tuple[Any, Any, tuple[Any, ...]]:
    """Nominal notched plant, baseline controller and the evaluation cases (built once)."""
    from .plants import get_plant
    from .plants import nss_loop as chen2013  # the nss-v1 baseline loop (was studies.chen2013)

    cases = tuple(chen2013.notched_plant(v, g) for v, g in get_plant(plant).cases())
    return chen2013.notched_plant(), chen2013.baseline_controller(), cases


@functools.lru_cache(maxsize=16)
def _ls_inverse(plant: str, delay: int) -> Any:
    """``z^-m P_hat^-1`` of the chen2013 inverse model for delay ``m`` (built once)."""
    from .plants import nss_loop as chen2013  # the nss-v1 baseline loop (was studies.chen2013)

    return chen2013.hdd_inverse(delay)


class LoopshapeParams(_Params):
    """Parameters of the ``loopshape`` kind: a Q filter (Chen et al. 2013) on a baseline loop.

    ``Q`` comes from :func:`servoshape.loopshape.design_q` with band centres
    ``bands`` (Hz), pole radius ``alpha``, delay ``delay`` (m, samples),
    fixed zeros ``b0`` (a :func:`~servoshape.loopshape.parse_b0` spec such
    as ``"1"``, ``"1+z^-1"``, ``"1-z^-2"``), optional IIR band-pass depth
    ``bandpass`` (eta) and gain ``gain`` (k), at the plant's sample rate.
    It is added to the baseline loop of :mod:`servoshape.studies.chen2013`
    (``nss-v1``: notched plant at Ts, 1.19 kHz PID, ZPETC inverse of the
    first mode, which needs ``delay >= 3``) and checked against every
    evaluation case of the plant (10 variants x 3 loop gains).  The
    defaults are the paper's Table 2 design (880 and 1600 Hz, alpha 0.945,
    m = 3, k = 0.8).
    """

    plant: Literal["nss-v1"] = "nss-v1"
    bands: tuple[float, ...] = pydantic.Field(default=(880.0, 1600.0), min_length=1)
    alpha: float = pydantic.Field(default=0.945, gt=0, lt=1)
    delay: int = pydantic.Field(default=3, ge=1)
    b0: str = "1"
    bandpass: float | None = pydantic.Field(default=None, gt=0, le=1)
    gain: float = pydantic.Field(default=0.8, gt=0, le=1)

    @pydantic.model_validator(mode="after")
    def _check(self) -> LoopshapeParams:
        try:
            _ls_design(self)
            _ls_inverse(self.plant, self.delay)
        except ServoshapeError as exc:
            raise ValueError(str(exc)) from exc
        return self


def _ls_design(p: LoopshapeParams) -> Any:
    from .loopshape import design_q
    from .plants import get_plant

    fs = 1.0 / get_plant(p.plant).dt
    return design_q(list(p.bands), p.alpha, p.delay, fs, b0=p.b0, bandpass=p.bandpass, gain=p.gain)


@register_task_kind(
    "loopshape",
    LoopshapeParams,
    [
        "attenuation_db",
        "attenuation_worst_db",
        "max_amplification_db",
        "max_s_db",
        "stable",
        "robust_all_variants",
        "worst_pole_radius",
        "max_delta_t",
        "n_cases",
    ],
    description="local loop shaping Q filter (Chen 2013) on the nss-v1 baseline loop",
)
def _loopshape_task(p: LoopshapeParams, ctx: TaskContext) -> dict[str, Any]:
    """Attenuation, waterbed and nominal / robust stability of one Q design.

    ``attenuation_db``: ``20 log10 |S / S_o|`` at each band with the nominal
    plant (dB, JSON list in band order, floored at -400 dB where it is an
    exact zero); ``attenuation_worst_db`` its maximum (the shallowest band);
    ``max_amplification_db``: the peak of ``|1 - z^-m Q|`` (dB);
    ``max_s_db``: the peak of the nominal ``|S|`` (dB); ``stable``: nominal
    closed-loop poles inside the unit circle; ``robust_all_variants``: the
    same for every case; ``worst_pole_radius`` and ``max_delta_t`` (the
    small-gain measure ``max |Delta T|``) are maxima over the cases.
    """
    from .loopshape import assemble_loop, robust_stability

    P, C, cases = _ls_base(p.plant)
    q = _ls_design(p)
    loop = assemble_loop(P, C, q, _ls_inverse(p.plant, p.delay))
    wb = loop.waterbed()
    atten = [max(float(a), _ATTEN_FLOOR_DB) for a in wb["attenuation_db_at_bands"]]
    rc = robust_stability(loop, list(cases))
    return {
        "attenuation_db": _canonical([round(a, 9) for a in atten]),
        "attenuation_worst_db": max(atten),
        "max_amplification_db": q.max_amplification_db(),
        "max_s_db": float(wb["max_s_db"]),
        "stable": loop.is_stable(),
        "robust_all_variants": rc.all_stable,
        "worst_pole_radius": float(np.max(rc.max_pole_radius)),
        "max_delta_t": float(np.max(rc.max_delta_t)),
        "n_cases": len(cases),
    }


class SleepParams(_Params):
    """Parameters of the ``sleep`` kind (engine diagnostics: scheduling, kill and resume).

    Sleeps ``seconds`` and returns ``value``; with ``trace_dir`` it first
    writes an empty marker file ``<trace_dir>/<task_id>.<pid>.<ns>.start``
    so that one can count how often each task was started.
    """

    value: float = 0.0
    seconds: float = pydantic.Field(default=0.1, ge=0, le=3600)
    trace_dir: str | None = None


@register_task_kind(
    "sleep",
    SleepParams,
    ["result", "pid"],
    description="diagnostic: sleep and echo a value (optionally trace task starts)",
)
def _sleep_task(p: SleepParams, ctx: TaskContext) -> dict[str, Any]:
    """Sleep, then echo ``value``."""
    if p.trace_dir is not None:
        d = Path(p.trace_dir)
        d.mkdir(parents=True, exist_ok=True)
        (d / f"{ctx.task_id}.{os.getpid()}.{time.time_ns()}.start").touch()
    time.sleep(p.seconds)
    return {"result": p.value, "pid": os.getpid()}


# --------------------------------------------------------------------------- config


class _Range(pydantic.BaseModel):
    model_config = pydantic.ConfigDict(extra="forbid")
    start: float
    stop: float
    step: float | None = None
    num: int | None = pydantic.Field(default=None, ge=1)
    log: bool = False


class _SweepSection(pydantic.BaseModel):
    model_config = pydantic.ConfigDict(extra="forbid")
    name: str = pydantic.Field(pattern=_NAME_RE.pattern)
    kind: str
    seed: int = 0
    store: str | None = None
    description: str = ""


class _File(pydantic.BaseModel):
    model_config = pydantic.ConfigDict(extra="forbid")
    sweep: _SweepSection
    grid: dict[str, list[Any] | _Range] = {}
    options: dict[str, Any] = {}


def _expand_range(key: str, r: _Range, where: str) -> list[float | int]:
    if (r.step is None) == (r.num is None):
        msg = (
            f"{where}: [grid] key {key!r}: a range needs exactly one of 'step' or 'num'; "
            f"got step={r.step}, num={r.num}"
        )
        raise ConfigError(msg)
    if r.log:
        if r.num is None or r.start <= 0 or r.stop <= 0:
            msg = (
                f"{where}: [grid] key {key!r}: log=true needs 'num' and start, stop > 0; "
                f"got start={r.start}, stop={r.stop}, num={r.num}"
            )
            raise ConfigError(msg)
        vals = np.asarray(np.geomspace(r.start, r.stop, r.num), dtype=float)
    elif r.num is not None:
        vals = np.linspace(r.start, r.stop, r.num)
    else:
        step = float(r.step)  # type: ignore[arg-type]
        if step == 0 or (r.stop - r.start) * step < 0:
            msg = (
                f"{where}: [grid] key {key!r}: step {step} does not go from {r.start} "
                f"to {r.stop}; use a non-zero step with the sign of stop - start"
            )
            raise ConfigError(msg)
        count = math.floor((r.stop - r.start) / step + 1e-9) + 1
        if count > 10_000_000:
            msg = f"{where}: [grid] key {key!r}: the range has {count} values (max 1e7)"
            raise ConfigError(msg)
        vals = np.asarray(r.start + step * np.arange(count), dtype=float)
    ints = all(float(v).is_integer() for v in (r.start, r.stop, r.step or 1.0)) and r.num is None
    return [round(float(v)) if ints else float(v) for v in vals]


@dataclass(frozen=True)
class Task:
    """One grid point of a sweep.

    Parameters
    ----------
    task_id : str
        Stable id: hash of kind, kind version, seed and parameters.
    seq : int
        Position in the grid (row order of the store).
    kind : str
        Task kind name.
    params : dict
        Validated parameters (defaults filled in), JSON types.
    seed : int
        The task's derived seed.
    """

    task_id: str
    seq: int
    kind: str
    params: dict[str, Any]
    seed: int


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _make_task(kind: TaskKind, seq: int, params: dict[str, Any], seed: int) -> Task:
    digest = hashlib.sha256(
        _canonical(
            {"kind": kind.name, "version": kind.version, "seed": seed, "params": params}
        ).encode()
    ).hexdigest()
    task_id = digest[:20]
    return Task(task_id, seq, kind.name, params, int(digest[20:36], 16))


@dataclass(frozen=True)
class SweepConfig:
    """A validated sweep: kind, grid, fixed options, seed and store.

    Parameters
    ----------
    name : str
        Sweep name.
    kind : str
        Registered task kind.
    grid : dict of str to tuple
        Swept parameters and their values, in file order (the last key varies
        fastest).
    options : dict
        Fixed parameters of every task.
    seed : int
        Base seed.
    store : Path or None
        Result store directory.
    source : str
        Where the config came from (file path, or ``"<dict>"``).

    Examples
    --------
    >>> cfg = SweepConfig.from_dict(
    ...     {"sweep": {"name": "demo", "kind": "sleep"},
    ...      "grid": {"value": [1.0, 2.0]}, "options": {"seconds": 0.0}})
    >>> cfg.n_tasks, cfg.tasks()[1].params["value"]
    (2, 2.0)
    """

    name: str
    kind: str
    grid: dict[str, tuple[Any, ...]]
    options: dict[str, Any]
    seed: int = 0
    store: Path | None = None
    source: str = "<dict>"
    description: str = ""
    _tasks: tuple[Task, ...] = field(default=(), repr=False, compare=False)

    @classmethod
    def from_dict(
        cls, data: Mapping[str, Any], *, source: str = "<dict>", base: Path | None = None
    ) -> SweepConfig:
        """Validate a parsed sweep file (``[sweep]``, ``[grid]``, ``[options]``).

        Every grid point is validated against the kind's parameter model
        here, so a bad value fails before any task is submitted.
        """
        where = source
        try:
            f = _File.model_validate(dict(data))
        except pydantic.ValidationError as exc:
            err = exc.errors()[0]
            loc = [str(p) for p in err["loc"]]
            key = ".".join(loc) or "?"
            if err["type"] == "extra_forbidden":
                hint = (
                    "valid sections are [sweep], [grid], [options]; [sweep] keys are "
                    f"{sorted(_SweepSection.model_fields)}"
                )
            elif loc[:1] == ["grid"]:
                hint = "a [grid] value is a list or a table {start, stop, step|num, log}"
            else:
                hint = "see the example in servoshape.sweep's docstring"
            msg = f"{where}: key {key!r}: {err['msg']} (got {err.get('input')!r}); {hint}"
            raise ConfigError(msg) from exc
        sec = f.sweep
        if sec.kind not in _KINDS:
            msg = (
                f"{where}: [sweep] key 'kind': unknown task kind {sec.kind!r}; "
                f"registered kinds are {sorted(_KINDS)}"
            )
            raise ConfigError(msg)
        kind = _KINDS[sec.kind]
        grid: dict[str, tuple[Any, ...]] = {}
        for key, val in f.grid.items():
            vals = _expand_range(key, val, where) if isinstance(val, _Range) else list(val)
            if not vals:
                msg = f"{where}: [grid] key {key!r}: the list is empty; give at least one value"
                raise ConfigError(msg)
            grid[key] = tuple(vals)
        for section, keys in (("grid", grid), ("options", f.options)):
            for key in keys:
                if key not in kind.param_names:
                    msg = (
                        f"{where}: [{section}] key {key!r}: not a parameter of kind "
                        f"{kind.name!r}; its parameters are {list(kind.param_names)}"
                    )
                    raise ConfigError(msg)
        both = sorted(set(grid) & set(f.options))
        if both:
            msg = (
                f"{where}: keys {both} are in both [grid] and [options]; "
                "a parameter is either swept or fixed"
            )
            raise ConfigError(msg)
        store = None
        if sec.store is not None:
            store = Path(sec.store)
            if base is not None and not store.is_absolute():
                store = base / store
        cfg = cls(
            sec.name,
            sec.kind,
            grid,
            dict(f.options),
            sec.seed,
            store,
            source,
            sec.description,
        )
        object.__setattr__(cfg, "_tasks", cfg._build_tasks())
        return cfg

    @property
    def n_tasks(self) -> int:
        """Number of grid points."""
        return math.prod(len(v) for v in self.grid.values())

    def tasks(self) -> list[Task]:
        """The tasks of the grid, in product order (last grid key fastest)."""
        return list(self._tasks or self._build_tasks())

    def _build_tasks(self) -> tuple[Task, ...]:
        kind = _kind(self.kind)
        keys = list(self.grid)
        out: list[Task] = []
        seen: dict[str, int] = {}
        for seq, combo in enumerate(itertools.product(*self.grid.values())):
            raw = {**self.options, **dict(zip(keys, combo))}
            try:
                model = kind.params.model_validate(raw)
            except pydantic.ValidationError as exc:
                err = exc.errors()[0]
                key = ".".join(str(p) for p in err["loc"])
                point = {k: raw[k] for k in keys}
                text = err["msg"].removeprefix("Value error, ")
                if key:
                    section = "[grid]" if key in self.grid else "[options]"
                    msg = (
                        f"{self.source}: {section} key {key!r} at grid point {point}: "
                        f"{text} (got {err.get('input')!r}); fix the value in {section}"
                    )
                else:  # a rule across parameters (model validator)
                    msg = (
                        f"{self.source}: grid point {point} with [options] {self.options}: "
                        f"{text}; fix [grid] or [options]"
                    )
                raise ConfigError(msg) from exc
            except ServoshapeError as exc:  # e.g. unknown plant, raised by a validator
                msg = f"{self.source}: grid point {dict(zip(keys, combo))}: {exc}"
                raise ConfigError(msg) from exc
            params = model.model_dump(mode="json")
            task = _make_task(kind, seq, params, self.seed)
            if task.task_id in seen:
                msg = (
                    f"{self.source}: grid points {seen[task.task_id]} and {seq} are the same "
                    f"task ({params}); remove the duplicate values from [grid]"
                )
                raise ConfigError(msg)
            seen[task.task_id] = seq
            out.append(task)
        return tuple(out)

    def to_dict(self) -> dict[str, Any]:
        """The config as plain JSON types (what the store's manifest records)."""
        return {
            "sweep": {
                "name": self.name,
                "kind": self.kind,
                "seed": self.seed,
                "description": self.description,
            },
            "grid": {k: list(v) for k, v in self.grid.items()},
            "options": dict(self.options),
        }


def load_config(path: str | os.PathLike[str]) -> SweepConfig:
    """Read and validate a sweep TOML file.

    Parameters
    ----------
    path : path-like
        The TOML file; a relative ``store`` is resolved against its folder.

    Raises
    ------
    ConfigError
        Naming the file, the key, the rule and the value received.
    """
    p = Path(path)
    if not p.is_file():
        msg = (
            f"sweep config {str(p)!r} does not exist; pass a TOML file (see examples/sweep_*.toml)"
        )
        raise ConfigError(msg)
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        msg = f"{p}: not valid TOML ({exc}); fix the syntax"
        raise ConfigError(msg) from exc
    return SweepConfig.from_dict(data, source=str(p), base=p.parent)


# --------------------------------------------------------------------------- execution


def _execute(kind: TaskKind, task: Task) -> dict[str, Any]:
    """Run one task (on a worker or in process) and return its store row."""
    started = time.time()
    t0 = time.perf_counter()
    row: dict[str, Any] = {
        "task_id": task.task_id,
        "seq": task.seq,
        "kind": task.kind,
        "status": "ok",
        "error": "",
    }
    try:
        params = kind.params.model_validate(task.params)
        out = dict(kind.func(params, TaskContext(task.task_id, task.seed)))
        missing = [k for k in kind.outputs if k not in out]
        extra = [k for k in out if k not in kind.outputs]
        if missing or extra:
            msg = (
                f"task kind {kind.name!r} returned keys {sorted(out)}; declared outputs are "
                f"{list(kind.outputs)} (missing {missing}, undeclared {extra})"
            )
            raise ParameterError(msg)
        res = {k: _scalar(k, out[k]) for k in kind.outputs}
    except Exception as exc:
        row["status"] = "error"
        row["error"] = f"{type(exc).__name__}: {exc}"[:2000]
        res = {}
    row["elapsed_s"] = time.perf_counter() - t0
    row["started_at"] = started
    row["finished_at"] = time.time()
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    row.update({k: _param_value(v) for k, v in task.params.items()})
    row.update(res)
    return row


def _scalar(name: str, v: Any) -> Scalar:
    if isinstance(v, bool | np.bool_):
        return bool(v)
    if isinstance(v, int | np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        return float(v)
    if isinstance(v, str):
        return v
    msg = f"task output {name!r} must be a scalar (float, int, bool, str); got {type(v).__name__}"
    raise ParameterError(msg)


def _param_value(v: Any) -> Any:
    # lists / tables in parameters are stored as canonical JSON text (one column)
    return _canonical(v) if isinstance(v, list | dict) else v


def run_task(kind: str, params: Mapping[str, Any], *, seed: int = 0) -> dict[str, Any]:
    """Run one task of ``kind`` in this process and return its results.

    Parameters
    ----------
    kind : str
        Registered task kind.
    params : mapping
        Its parameters (defaults filled in).
    seed : int, optional
        Base seed (as in ``[sweep] seed``).

    Returns
    -------
    dict
        The declared outputs.

    Raises
    ------
    ServoshapeError
        Whatever the task raises (a sweep stores it instead).

    Examples
    --------
    >>> r = run_task("simulate", {"plant": "zhou2005", "variant": 1, "width": 40})
    >>> r["input_samples"], r["settled"]
    (80, True)
    """
    k = _kind(kind)
    model = k.params.model_validate(dict(params))
    task = _make_task(k, 0, model.model_dump(mode="json"), seed)
    out = dict(k.func(model, TaskContext(task.task_id, task.seed)))
    return {name: _scalar(name, out[name]) for name in k.outputs}


@dataclass(frozen=True)
class SweepResult:
    """Summary of one :func:`run_sweep` call.

    Parameters
    ----------
    store : Path
        The result store.
    name, kind : str
        Sweep name and task kind.
    n_tasks : int
        Grid points.
    n_skipped : int
        Tasks already done in the store (resume) and not submitted.
    n_run : int
        Tasks run and stored by this call.
    n_failed : int
        Of those, tasks that raised (stored with ``status = "error"``).
    n_lost : int
        Tasks whose worker died (not stored; a resume runs them).
    elapsed_s : float
        Wall time of the call (s), cluster start included.
    scheduler : str
        ``"serial"``, ``"local:N"`` or the scheduler address.
    """

    store: Path
    name: str
    kind: str
    n_tasks: int
    n_skipped: int
    n_run: int
    n_failed: int
    n_lost: int
    elapsed_s: float
    scheduler: str

    @property
    def complete(self) -> bool:
        """True when every task of the grid has a stored result."""
        return self.n_skipped + self.n_run == self.n_tasks

    def to_dict(self) -> dict[str, Any]:
        """Plain dictionary (the CLI's JSON keys)."""
        return {
            "store": str(self.store),
            "name": self.name,
            "kind": self.kind,
            "n_tasks": self.n_tasks,
            "n_skipped": self.n_skipped,
            "n_run": self.n_run,
            "n_failed": self.n_failed,
            "n_lost": self.n_lost,
            "complete": self.complete,
            "elapsed_s": self.elapsed_s,
            "scheduler": self.scheduler,
        }


def _parts(store: Path) -> Path:
    return store / "parts"


@contextlib.contextmanager
def _lock(store: Path) -> Iterator[None]:
    """Hold ``STORE/.lock`` (pid + host); a lock of a dead process is taken over."""
    lock = store / ".lock"
    me = f"{socket.gethostname()}:{os.getpid()}"
    for _ in range(3):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                owner = lock.read_text().strip()
            except FileNotFoundError:
                continue
            host, _, pid = owner.rpartition(":")
            alive = True
            if host == socket.gethostname() and pid.isdigit():
                try:
                    os.kill(int(pid), 0)
                except ProcessLookupError:
                    alive = False
                except PermissionError:
                    alive = True
            if alive:
                msg = (
                    f"store {store} is in use by process {owner} (lock file {lock}); "
                    "wait for that sweep to end, or delete the lock file if it is gone"
                )
                raise ParameterError(msg) from None
            lock.unlink(missing_ok=True)  # stale: its sweep was killed
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(me)
        break
    else:  # pragma: no cover - three races in a row
        msg = f"could not take the lock {lock}; retry"
        raise ParameterError(msg)
    try:
        yield
    finally:
        with contextlib.suppress(FileNotFoundError):
            if lock.read_text().strip() == me:
                lock.unlink()


def _write_part(store: Path, row: dict[str, Any], durable: bool = True) -> None:
    """Write one row as ``parts/<task_id>.parquet``: temp file, (fsync), ``os.replace``."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise _missing_extra("the sweep store", exc) from exc
    table = pa.Table.from_pylist([row])
    target = _parts(store) / f"{row['task_id']}.parquet"
    if durable:
        with atomic_open(target, "wb") as fh:
            pq.write_table(table, fh)
        return
    # without fsync: still all-or-nothing for a killed process (the rename is atomic and
    # the data are in the kernel's page cache); only a power loss could lose the part
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _part_files(store: Path) -> list[Path]:
    d = _parts(Path(store))
    if not d.is_dir():
        return []
    return sorted(p for p in d.iterdir() if p.suffix == ".parquet" and not p.name.startswith("."))


def read_records(store: str | os.PathLike[str], *, dedupe: bool = True) -> list[dict[str, Any]]:
    """Every stored task row as a dict, in grid order.

    Parameters
    ----------
    store : path-like
        The store directory.
    dedupe : bool, optional
        Keep one row per task id (the latest ``finished_at``).  Parts are
        named by task id, so duplicates only appear if parts were copied in
        from another store under other names.

    Raises
    ------
    ServoshapeError
        If ``store`` is not a sweep store.
    """
    path = Path(store)
    if not (path / "sweep.json").is_file():
        msg = (
            f"{path} is not a sweep store (no sweep.json); pass the directory a sweep "
            "wrote (its [sweep] store or --out)"
        )
        raise ParameterError(msg)
    try:
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise _missing_extra("reading a sweep store", exc) from exc
    rows: list[dict[str, Any]] = []
    for part in _part_files(path):
        rows.extend(pq.read_table(part).to_pylist())
    if dedupe:
        best: dict[str, dict[str, Any]] = {}
        for r in rows:
            old = best.get(r["task_id"])
            if old is None or r["finished_at"] > old["finished_at"]:
                best[r["task_id"]] = r
        rows = list(best.values())
    rows.sort(key=lambda r: (r["seq"], r["finished_at"]))
    return rows


def load_store(store: str | os.PathLike[str], *, dedupe: bool = True) -> Any:
    """Read a sweep store into a pandas DataFrame, one row per task, in grid order.

    Columns: ``task_id, seq, kind, status, error, elapsed_s, started_at,
    finished_at, worker``, the task parameters and the kind's outputs
    (missing for failed tasks).

    Parameters
    ----------
    store : path-like
        The store directory.
    dedupe : bool, optional
        One row per task id (see :func:`read_records`).

    Returns
    -------
    pandas.DataFrame
    """
    try:
        import pandas as pd
    except ImportError as exc:
        raise _missing_extra("load_store (pandas)", exc) from exc
    rows = read_records(store, dedupe=dedupe)
    return pd.DataFrame(rows).reset_index(drop=True)


def _done_ids(store: Path) -> set[str]:
    return {r["task_id"] for r in read_records(store) if r["status"] == "ok"}


def store_status(store: str | os.PathLike[str]) -> dict[str, Any]:
    """Progress of a store against the grid recorded in its manifest.

    Returns
    -------
    dict
        ``name, kind, n_tasks, n_done, n_failed, n_missing, complete``.
    """
    path = Path(store)
    rows = read_records(path)
    manifest = json.loads((path / "sweep.json").read_text())
    cfg = SweepConfig.from_dict(manifest["config"], source=str(path / "sweep.json"))
    ids = {t.task_id for t in cfg.tasks()}
    ok = {r["task_id"] for r in rows if r["status"] == "ok"} & ids
    failed = {r["task_id"] for r in rows if r["status"] != "ok"} & ids
    return {
        "store": str(path),
        "name": cfg.name,
        "kind": cfg.kind,
        "n_tasks": len(ids),
        "n_done": len(ok),
        "n_failed": len(failed),
        "n_missing": len(ids) - len(ok) - len(failed),
        "complete": len(ok) == len(ids),
    }


def _prepare_store(store: Path, cfg: SweepConfig, resume: bool) -> set[str]:
    """Create or check the store, write the manifest; return the done task ids."""
    store.mkdir(parents=True, exist_ok=True)
    _parts(store).mkdir(exist_ok=True)
    for tmp in _parts(store).glob(".*.tmp"):  # temp files of a killed writer
        tmp.unlink(missing_ok=True)
    manifest = store / "sweep.json"
    n_parts = len(_part_files(store))
    if not resume and (n_parts or manifest.exists()):
        msg = (
            f"store {store} already holds a sweep ({n_parts} results); pass --resume "
            "(resume=True) to continue it, or choose another --out / [sweep] store"
        )
        raise ParameterError(msg)
    if manifest.exists():
        old = json.loads(manifest.read_text())
        if old.get("kind") != cfg.kind:
            msg = (
                f"store {store} holds kind {old.get('kind')!r} results but the sweep is kind "
                f"{cfg.kind!r}; use another --out for a different kind"
            )
            raise ParameterError(msg)
    write_json(
        manifest,
        {
            "format": _FORMAT,
            "name": cfg.name,
            "kind": cfg.kind,
            "n_tasks": cfg.n_tasks,
            "source": cfg.source,
            "config": cfg.to_dict(),
        },
    )
    return _done_ids(store) if resume else set()


def _progress(enabled: bool) -> Any:
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        disable=not enabled,
        transient=False,
    )


def run_sweep(
    config: SweepConfig | str | os.PathLike[str],
    *,
    store: str | os.PathLike[str] | None = None,
    resume: bool = False,
    scheduler: str | None = None,
    n_workers: int = 2,
    progress: bool = False,
    durable: bool = True,
) -> SweepResult:
    """Run every task of a sweep and append each result to the store as it finishes.

    Parameters
    ----------
    config : SweepConfig or path-like
        The sweep (a TOML path is read with :func:`load_config`).
    store : path-like, optional
        Store directory; default the config's ``store``, else
        ``<name>.sweep`` next to the config file (or in the working folder).
    resume : bool, optional
        Continue an existing store: tasks already stored with status ``ok``
        are not submitted.  Without it an existing store is an error.
    scheduler : str, optional
        Address of a running dask scheduler (``tcp://host:port``) or a
        scheduler JSON file; default a new ``LocalCluster``.
    n_workers : int, optional
        Workers of the local cluster (processes, one thread each); ``0``
        runs the tasks serially in this process without dask.
    progress : bool, optional
        Show a rich progress bar on stderr.
    durable : bool, optional
        fsync every part before renaming it (survives a power loss; costs a
        few ms per task).  ``False`` keeps the atomic rename, which is enough
        for a killed sweep (SIGKILL, OOM) to lose nothing.

    Returns
    -------
    SweepResult

    Raises
    ------
    ConfigError
        For an invalid sweep file.
    ServoshapeError
        For an existing store without ``resume``, a store in use, or a
        missing ``servoshape[sweep]`` extra.

    Examples
    --------
    >>> import tempfile
    >>> cfg = SweepConfig.from_dict({"sweep": {"name": "doc", "kind": "sleep"},
    ...     "grid": {"value": [1.0, 2.0, 3.0]}, "options": {"seconds": 0.0}})
    >>> with tempfile.TemporaryDirectory() as d:
    ...     r = run_sweep(cfg, store=f"{d}/s", n_workers=0)
    ...     again = run_sweep(cfg, store=f"{d}/s", n_workers=0, resume=True)
    ...     values = [row["result"] for row in read_records(f"{d}/s")]
    >>> r.n_run, again.n_skipped, again.n_run, values
    (3, 3, 0, [1.0, 2.0, 3.0])
    """
    t0 = time.perf_counter()
    cfg = config if isinstance(config, SweepConfig) else load_config(config)
    if store is not None:
        path = Path(store)
    elif cfg.store is not None:
        path = cfg.store
    else:
        base = Path(cfg.source).parent if cfg.source != "<dict>" else Path.cwd()
        path = base / f"{cfg.name}.sweep"
    if n_workers < 0 or (scheduler is None and n_workers > 64):
        msg = f"n_workers must be in 0..64 (0 = serial in this process); got {n_workers}"
        raise ParameterError(msg)
    kind = _kind(cfg.kind)
    tasks = cfg.tasks()
    path.mkdir(parents=True, exist_ok=True)
    with _lock(path):
        done = _prepare_store(path, cfg, resume)
        todo = [t for t in tasks if t.task_id not in done]
        n_skipped = len(tasks) - len(todo)
        counts = {"run": 0, "failed": 0, "lost": 0}

        def record(row: dict[str, Any]) -> None:
            _write_part(path, row, durable)
            counts["run"] += 1
            counts["failed"] += row["status"] != "ok"

        with _progress(progress) as bar:
            job = bar.add_task(cfg.name, total=len(todo))
            if not todo:
                where = "serial" if scheduler is None and n_workers == 0 else "none"
            elif scheduler is None and n_workers == 0:
                where = "serial"
                for t in todo:
                    record(_execute(kind, t))
                    bar.advance(job)
            else:
                where = _run_dask(kind, todo, scheduler, n_workers, record, bar, job, counts)
    return SweepResult(
        path,
        cfg.name,
        cfg.kind,
        len(tasks),
        n_skipped,
        counts["run"],
        counts["failed"],
        counts["lost"],
        time.perf_counter() - t0,
        where,
    )


def _run_dask(
    kind: TaskKind,
    todo: list[Task],
    scheduler: str | None,
    n_workers: int,
    record: Callable[[dict[str, Any]], None],
    bar: Any,
    job: Any,
    counts: dict[str, int],
) -> str:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError as exc:
        raise _missing_extra("run_sweep on dask", exc) from exc
    import logging

    with contextlib.ExitStack() as stack:
        if scheduler is None:
            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=n_workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=":0",
                    worker_dashboard_address=":0",
                    silence_logs=logging.CRITICAL,
                )
            )
            client = stack.enter_context(Client(cluster))
            where = f"local:{n_workers}"
        else:
            sched_file = Path(scheduler)
            try:
                if sched_file.suffix == ".json" and sched_file.is_file():
                    client = stack.enter_context(Client(scheduler_file=str(sched_file)))
                else:
                    client = stack.enter_context(Client(scheduler, timeout="20s"))
            except OSError as exc:
                msg = (
                    f"--scheduler {scheduler!r}: cannot connect ({exc}); pass the address a "
                    "running `dask scheduler` prints (tcp://host:port) or its scheduler file"
                )
                raise ParameterError(msg) from exc
            where = str(client.scheduler.address)
        futures = [
            client.submit(_execute, kind, t, key=f"servoshape-{kind.name}-{t.task_id}", pure=False)
            for t in todo
        ]
        for fut in as_completed(futures):
            if fut.status == "finished":
                record(fut.result())
            else:  # the worker died or the task was cancelled: not stored, resume reruns it
                counts["lost"] += 1
            fut.release()
            bar.advance(job)
        return where


# --------------------------------------------------------------------------- export


def export_seek_table(
    store: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    variant: int | None = None,
) -> Path:
    """Write a finished ``profile`` store as a seek table, one row per seek length.

    Columns (sorted by variant, then distance): ``variant, distance,
    samples, filter_samples, m1, n1, alpha, peak_u, peak_v, overshoot,
    residual, settle_samples`` (``m1, n1, alpha = -1`` where the method has
    none); ``plant``, ``method`` and ``shaper`` go into the
    metadata, so a table holds one of each.  Written with
    :func:`servoshape.export.export_arrays`: the suffix of ``out`` picks CSV, NPZ,
    JSON or a C header (``.h``, float and int16 fixed-point arrays).

    Parameters
    ----------
    store : path-like
        A complete store of kind ``profile``.
    out : path-like
        Output file (``.csv``, ``.npz``, ``.json`` or ``.h``), written atomically.
    variant : int, optional
        Keep only this plant variant.

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    ParameterError
        If the store is not a complete ``profile`` sweep, mixes plants,
        methods or shapers, or ``out`` has another suffix.
    """
    from .export import export_arrays

    path = Path(store)
    status = store_status(path)
    if status["kind"] != "profile":
        msg = f"export_seek_table needs a 'profile' store; {path} holds kind {status['kind']!r}"
        raise ParameterError(msg)
    if not status["complete"]:
        msg = (
            f"store {path} is not complete ({status['n_done']} of {status['n_tasks']} tasks ok, "
            f"{status['n_failed']} failed); run the sweep with --resume first"
        )
        raise ParameterError(msg)
    rows = [r for r in read_records(path) if variant is None or r["variant"] == variant]
    if not rows:
        msg = f"store {path} has no rows for variant {variant}; pick one of the swept variants"
        raise ParameterError(msg)
    meta: dict[str, Any] = {"sweep": status["name"]}
    for key in ("plant", "method", "shaper"):
        vals = sorted({str(r[key]) for r in rows})
        if len(vals) > 1:
            msg = (
                f"store {path} mixes {key} values {vals}; a seek table holds one {key}: "
                f"sweep one {key} per store"
            )
            raise ParameterError(msg)
        meta[key] = rows[0][key]
    cols = (
        "variant",
        "distance",
        "samples",
        "filter_samples",
        "m1",
        "n1",
        "alpha",
        "peak_u",
        "peak_v",
        "overshoot",
        "residual",
        "settle_samples",
    )
    rows.sort(key=lambda r: (r["variant"], r["distance"]))
    table = {c: np.asarray([r[c] for r in rows]) for c in cols}
    table["alpha"] = np.where(np.isnan(table["alpha"]), -1.0, table["alpha"])  # firmware: no NaN
    return Path(export_arrays(Path(out), table, metadata=meta).path)
