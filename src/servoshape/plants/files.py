"""Plant files: describe your own plant in TOML or JSON and load it as a :class:`Plant`.

The format is chosen by the extension (``.toml`` or ``.json``) and validated
with pydantic; every error is a :class:`~servoshape.errors.ConfigError`
naming the file and the field, e.g.
``plant.toml: modes[2].zeta: must be >= 0, got -0.1``.

Two kinds of file are accepted.

**Modal table** (has ``modes``)::

    name = "my-drive"            # optional, default: the file name
    description = "..."          # optional
    source = "..."               # optional citation
    dt = 5e-5                    # controller / measurement period, s (> 0)
    input_dt = 2.5e-5            # optional plant-input period, s (dt / integer)
    delay = 1e-5                 # optional input delay, s (0 <= delay < 100 dt)
    gain = 3.7e9                 # optional overall gain (default 1)
    loop_gains = [1.0, 1.1, 0.9] # optional loop-gain perturbations (> 0)
    units = {input = "A", output = "track"}
    limits = {u_max = 1.0}       # optional, finite numbers
    [[modes]]                    # one table per mode, at least one
    freq = 0.0                   # Hz (>= 0); freq 0 needs zeta 0 (rigid body)
    zeta = 0.0                   # damping ratio (>= 0)
    residue = 1.0                # modal residue (numerator constant)
    residue_s = 0.0              # optional numerator coefficient of s
    [[variants]]                 # optional extra models; variant 0 is the table
    label = "modes +5 %"
    freq_scale = 1.05            # a number, or a list with one factor per mode (> 0)
    zeta_scale = 1.0             # same (>= 0)
    residue_scale = 1.0          # same (finite)
    gain_scale = 1.0             # finite, != 0
    delay = 1e-5                 # optional, replaces the file's delay
    modes = [...]                # optional, replaces the mode table before scaling

The plant is ``gain * sum_i (residue_s_i s + residue_i) /
(s^2 + 2 zeta_i w_i s + w_i^2) * exp(-s delay)`` with ``w_i = 2 pi freq_i``.

**State space** (has ``A``)::

    domain = "discrete"          # or "continuous"; default "discrete"
    A = [[...], ...]             # n x n
    B = [[...], ...]             # n x 1 (single input)
    C = [[...]]                  # 1 x n (single output: position)
    D = [[0.0]]                  # 1 x 1
    dt = 5e-5
    delay = 0.0                  # optional input delay, s (same rule)

A discrete model is sampled at ``input_dt`` (default ``dt``) and is stored in
``extras["discrete_model"]``; the plant's variant is its exact zero-order-hold
continuous equivalent (a matrix logarithm), so ``Plant.discrete()`` at the
file's period gives back the file's model.  That equivalent exists only if
no pole of ``A`` lies at ``z = 0`` or on the negative real axis: give pure
delays with ``delay`` instead of delay states.  The output of
``servoshape plant export --json`` (``{"A", "B", "C", "D", "dt"}``) is a valid
state-space plant file when the exported plant has no input delay.

**A whole servo.**  Either kind of file may add the drive's feedback
controller, its seek set-up and its units::

    units = {input = "A", output = "um"}   # printed and plotted everywhere

    [controller]                 # error (r - y) in, plant input out, at dt
    dt = 5e-5                    # optional; must equal the plant's dt
    num = [0.8, -0.75]           # discrete, ascending powers of z^-1 ...
    den = [1.0, -1.0]
    # ... or A, B, C, D (discrete state space at dt), or a structure:
    # pid = {kp = 0.8, ki = 300.0, kd = 1e-4, tf = 2e-5}   # s units, filtered D
    # notches = [{freq = 4100.0, zeta_num = 0.01, zeta_den = 0.2}]
    # lowpass = {freq = 6000.0, zeta = 0.7}
    # ... or a continuous controller discretised here:
    # continuous = {num = [...], den = [...]}   # descending powers of s
    # method = "tustin"          # "zoh", "tustin", "matched"
    # prewarp = 1000.0           # Hz, optional (tustin)

    [seek]                       # the seek set-up every command uses
    u_max = 1.0                  # plant-input limit (input units)
    du_max = 0.1                 # optional rate limit per sample
    r_max = 1e4                  # optional reference limit (output units)
    dr_max = 50.0                # optional reference rate limit per sample
    v_max = 100.0                # optional velocity limit (output units / sample)
    settle_band = 0.05           # default settle band (output units)
    horizon = 300                # optional N, samples
    control_horizon = 100        # optional M, samples
    references = "both"          # "r1" (set point), "r2" (feedforward) or "both"

A controller is checked against every variant when the file is loaded: a
loop that is unstable for any variant is an error naming the variant.

**An uncertainty set** (modal tables only): the scatter of the drive line
around the nominal table, which :meth:`Plant.draw` draws drives from
(``servoshape plant fit`` writes it from the fit's uncertainty and, with
several drives, the line's spread)::

    [uncertainty]
    relative = false             # default of every entry: absolute widths
    gain = {distribution = "normal", sigma = 2.5e6}   # gain units
    delay = {distribution = "uniform", half_width = 1e-6}   # s
    [[uncertainty.modes]]        # one per entry of modes, in order (or none)
    residue = 0.01               # a bare number: normal, sigma = 0.01
    [[uncertainty.modes]]
    freq = {distribution = "normal", sigma = 0.01, relative = true}   # 1 % of freq
    zeta = {distribution = "uniform", half_width = 0.3, relative = true}
    residue = {distribution = "normal", sigma = 0.02}

``normal`` takes ``sigma``, ``uniform`` takes ``half_width`` (>= 0);
``relative = true`` makes a width a fraction of the nominal value.  The rigid
body (``freq = 0``) takes no ``freq`` or ``zeta`` scatter; a relative delay
needs a nominal delay > 0.

The delay rule: finite, ``>= 0`` and ``< 100 dt`` (a longer delay is almost
always a unit mistake, ms for s, and would add 100+ states).
"""

from __future__ import annotations

__all__ = [
    "EXAMPLE_DRIVE",
    "EXAMPLE_PLANT",
    "MAX_DELAY_SAMPLES",
    "load_plant_file",
    "modal_plant_toml",
    "write_modal_plant_file",
]

import json
import math
import os
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import pydantic
import scipy.linalg as sla
from pydantic import BaseModel, ConfigDict, Field, field_validator

from .._io import atomic_write_text, read_text
from ..errors import ConfigError, ParameterError
from ..lti import ContinuousModel, DiscreteModel, Mode, modal_sum
from ._base import Plant
from .uncertainty import ModeScatter, Scatter, UncertaintySet

EXAMPLE_PLANT = Path(__file__).with_name("examples") / "example_plant.toml"
#: a whole servo: plant, [controller], [seek] and units
EXAMPLE_DRIVE = Path(__file__).with_name("examples") / "example_drive.toml"
MAX_DELAY_SAMPLES = 100

_Finite = Annotated[float, Field(allow_inf_nan=False, strict=True)]
_NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False, strict=True)]
_Pos = Annotated[float, Field(gt=0.0, allow_inf_nan=False, strict=True)]


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class _ModeSpec(_Spec):
    freq: _NonNeg
    zeta: _NonNeg
    residue: _Finite
    residue_s: _Finite = 0.0


def _as_list(value: Any) -> Any:
    return [value] if isinstance(value, int | float) and not isinstance(value, bool) else value


class _VariantSpec(_Spec):
    label: str | None = None
    freq_scale: list[_Pos] = [1.0]
    zeta_scale: list[_NonNeg] = [1.0]
    residue_scale: list[_Finite] = [1.0]
    gain_scale: _Finite = 1.0
    delay: _NonNeg | None = None
    modes: Annotated[list[_ModeSpec], Field(min_length=1)] | None = None

    @field_validator("freq_scale", "zeta_scale", "residue_scale", mode="before")
    @classmethod
    def _wrap(cls, value: Any) -> Any:
        return _as_list(value)


class _PIDSpec(_Spec):
    kp: _Finite
    ki: _Finite = 0.0
    kd: _Finite = 0.0
    tf: _NonNeg = 0.0


class _NotchSpec(_Spec):
    freq: _Pos
    zeta_num: _NonNeg = 0.0
    zeta_den: _Pos = 0.2


class _LowpassSpec(_Spec):
    freq: _Pos
    zeta: _Pos = 0.7


class _ContinuousTF(_Spec):
    num: Annotated[list[_Finite], Field(min_length=1)]
    den: Annotated[list[_Finite], Field(min_length=1)]


class _ControllerSpec(_Spec):
    dt: _Pos | None = None
    num: Annotated[list[_Finite], Field(min_length=1)] | None = None
    den: Annotated[list[_Finite], Field(min_length=1)] | None = None
    A: list[list[_Finite]] | None = None
    B: list[list[_Finite]] | None = None
    C: list[list[_Finite]] | None = None
    D: list[list[_Finite]] | None = None
    pid: _PIDSpec | None = None
    notches: list[_NotchSpec] = []
    lowpass: _LowpassSpec | None = None
    continuous: _ContinuousTF | None = None
    method: Literal["zoh", "tustin", "matched"] = "tustin"
    prewarp: _Pos | None = None


class _SeekSpec(_Spec):
    u_max: _Pos | None = None
    du_max: _Pos | None = None
    r_max: _Pos | None = None
    dr_max: _Pos | None = None
    v_max: _Pos | None = None
    accel_gain: _Pos | None = None
    settle_band: _Pos | None = None
    horizon: Annotated[int, Field(ge=1, strict=True)] | None = None
    control_horizon: Annotated[int, Field(ge=1, strict=True)] | None = None
    references: Literal["r1", "r2", "both"] = "r1"


class _DistSpec(_Spec):
    distribution: Literal["normal", "uniform"] = "normal"
    sigma: _NonNeg | None = None
    half_width: _NonNeg | None = None
    relative: bool | None = None


def _as_dist(value: Any) -> Any:
    if isinstance(value, int | float) and not isinstance(value, bool):
        return {"sigma": value}
    return value


class _ModeUncSpec(_Spec):
    freq: _DistSpec | None = None
    zeta: _DistSpec | None = None
    residue: _DistSpec | None = None
    residue_s: _DistSpec | None = None

    @field_validator("freq", "zeta", "residue", "residue_s", mode="before")
    @classmethod
    def _number(cls, value: Any) -> Any:
        return _as_dist(value)


class _UncertaintySpec(_Spec):
    relative: bool = False
    source: str = ""
    gain: _DistSpec | None = None
    delay: _DistSpec | None = None
    modes: list[_ModeUncSpec] = []

    @field_validator("gain", "delay", mode="before")
    @classmethod
    def _number(cls, value: Any) -> Any:
        return _as_dist(value)


class _CommonSpec(_Spec):
    name: str | None = None
    nominal_label: Annotated[str, Field(min_length=1)] = "nominal"
    description: str = ""
    source: str = ""
    dt: _Pos
    input_dt: _Pos | None = None
    delay: _NonNeg = 0.0
    loop_gains: Annotated[list[_Pos], Field(min_length=1)] = [1.0]
    units: dict[str, str] = {}
    limits: dict[str, _Finite] = {}
    controller: _ControllerSpec | None = None
    seek: _SeekSpec | None = None


class _ModalSpec(_CommonSpec):
    gain: _Finite = 1.0
    modes: Annotated[list[_ModeSpec], Field(min_length=1)]
    variants: list[_VariantSpec] = []
    uncertainty: _UncertaintySpec | None = None


_Row = list[_Finite]


class _StateSpaceSpec(_CommonSpec):
    domain: Literal["discrete", "continuous"] = "discrete"
    A: list[_Row]
    B: list[_Row]
    C: list[_Row]
    D: list[_Row]


def _loc(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def _rule(err: Any, allowed: list[str]) -> str:
    kind = err["type"]
    ctx = err.get("ctx") or {}
    got = err.get("input")
    if kind == "greater_than_equal":
        return f"must be >= {ctx['ge']:g}, got {got!r}"
    if kind == "greater_than":
        return f"must be > {ctx['gt']:g}, got {got!r}"
    if kind == "finite_number":
        return f"must be finite (no NaN or inf), got {got!r}"
    if kind in ("float_type", "float_parsing", "int_type"):
        return f"must be a number, got {got!r}"
    if kind == "missing":
        return "required key is missing; add it"
    if kind == "extra_forbidden":
        return f"unknown key (allowed keys: {', '.join(allowed)}); check the spelling"
    if kind == "literal_error":
        return f"must be one of {ctx.get('expected')}, got {got!r}"
    if kind == "too_short":
        return f"must have at least {ctx.get('min_length', 1)} entry, got {got!r}"
    if kind in ("list_type", "dict_type", "string_type", "model_type"):
        want = {"list_type": "a list", "dict_type": "a table", "string_type": "a string"}
        return f"must be {want.get(kind, 'a table')}, got {got!r}"
    return f"{err['msg']}, got {got!r}"


def _validate(label: str, spec: type[_Spec], data: dict[str, Any]) -> Any:
    try:
        return spec.model_validate(data)
    except pydantic.ValidationError as exc:
        errs = exc.errors()
        first = errs[0]
        loc = tuple(first["loc"])
        if first["type"] == "extra_forbidden" and len(loc) == 1:
            allowed = sorted(spec.model_fields)
        elif first["type"] == "extra_forbidden" and loc[0] == "modes":
            allowed = sorted(_ModeSpec.model_fields)
        elif first["type"] == "extra_forbidden" and loc[0] == "variants":
            allowed = sorted(_VariantSpec.model_fields)
        elif first["type"] == "extra_forbidden" and loc[0] == "controller":
            allowed = sorted(_ControllerSpec.model_fields)
        elif first["type"] == "extra_forbidden" and loc[0] == "seek":
            allowed = sorted(_SeekSpec.model_fields)
        elif first["type"] == "extra_forbidden" and loc[0] == "uncertainty":
            by_depth: dict[int, type[_Spec]] = {
                2: _UncertaintySpec,
                3: _DistSpec,
                4: _ModeUncSpec,
                5: _DistSpec,
            }
            allowed = sorted(by_depth.get(len(loc), _DistSpec).model_fields)
        else:
            allowed = []
        more = f" (and {len(errs) - 1} more problem(s))" if len(errs) > 1 else ""
        msg = f"{label}: {_loc(loc)}: {_rule(first, allowed)}{more}"
        raise ConfigError(msg) from exc


def _read(path: Path, label: str) -> dict[str, Any]:
    ext = path.suffix.lower()
    if ext not in (".toml", ".json"):
        msg = f"{label}: a plant file must end in .toml or .json, got {ext or 'no extension'!r}"
        raise ConfigError(msg)
    if not path.is_file():
        msg = f"{label}: file does not exist; pass the path of a .toml or .json plant file"
        raise ConfigError(msg)
    text = read_text(path, what="plant file")
    try:
        data = tomllib.loads(text) if ext == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        msg = f"{label}: not valid {ext[1:].upper()} ({exc})"
        raise ConfigError(msg) from exc
    if not isinstance(data, dict):
        msg = f"{label}: the file must hold a table of keys, got a {type(data).__name__}"
        raise ConfigError(msg)
    return data


def _periods(label: str, spec: _CommonSpec) -> tuple[float, float]:
    dt = spec.dt
    input_dt = dt if spec.input_dt is None else spec.input_dt
    ratio = dt / input_dt
    if input_dt > dt * (1 + 1e-12) or abs(ratio - round(ratio)) > 1e-9 * ratio:
        msg = (
            f"{label}: input_dt: must be dt divided by an integer (dt/input_dt = {ratio:.6g}), "
            f"got {input_dt!r} with dt = {dt!r}; use e.g. input_dt = dt/2"
        )
        raise ConfigError(msg)
    return dt, input_dt


def _check_delay(label: str, field: str, delay: float, dt: float) -> None:
    limit = MAX_DELAY_SAMPLES * dt
    if delay >= limit:
        msg = (
            f"{label}: {field}: must be < {MAX_DELAY_SAMPLES}*dt = {limit:g} s, got {delay!r}; "
            "give the delay in seconds (a delay this long is usually a unit mistake)"
        )
        raise ConfigError(msg)


def _modes(label: str, prefix: str, specs: list[_ModeSpec]) -> list[Mode]:
    out = []
    for i, m in enumerate(specs):
        if m.freq == 0.0 and m.zeta != 0.0:
            msg = (
                f"{label}: {prefix}[{i}].zeta: a mode at freq 0 (rigid body) must have "
                f"zeta 0, got {m.zeta!r}"
            )
            raise ConfigError(msg)
        out.append(Mode(m.freq, m.zeta, m.residue, m.residue_s))
    return out


def _factors(label: str, field: str, values: list[float], n: int) -> list[float]:
    if len(values) == 1:
        return values * n
    if len(values) != n:
        msg = (
            f"{label}: {field}: must be one number or one factor per mode ({n}), "
            f"got {len(values)} factors"
        )
        raise ConfigError(msg)
    return list(values)


def _modal_plant(label: str, name: str, spec: _ModalSpec, path: Path) -> Plant:
    dt, input_dt = _periods(label, spec)
    _check_delay(label, "delay", spec.delay, dt)
    base = _modes(label, "modes", spec.modes)
    models = [modal_sum(spec.gain, base, delay=spec.delay)]
    labels = [spec.nominal_label]
    for j, v in enumerate(spec.variants):
        where = f"variants[{j}]"
        modes = base if v.modes is None else _modes(label, f"{where}.modes", v.modes)
        n = len(modes)
        fs = _factors(label, f"{where}.freq_scale", v.freq_scale, n)
        zs = _factors(label, f"{where}.zeta_scale", v.zeta_scale, n)
        rs = _factors(label, f"{where}.residue_scale", v.residue_scale, n)
        scaled = [m.scaled(freq=f, zeta=z, residue=r) for m, f, z, r in zip(modes, fs, zs, rs)]
        if v.gain_scale == 0.0:
            msg = f"{label}: {where}.gain_scale: must be != 0, got 0.0; a zero gain has no output"
            raise ConfigError(msg)
        delay = spec.delay if v.delay is None else v.delay
        _check_delay(label, f"{where}.delay", delay, dt)
        models.append(modal_sum(spec.gain * v.gain_scale, scaled, delay=delay))
        labels.append(v.label or f"variant {j + 1}")
    uncertainty = (
        None
        if spec.uncertainty is None
        else _uncertainty(label, spec.uncertainty, base, spec.delay)
    )
    plant = Plant(
        name=name,
        description=spec.description,
        source=spec.source or f"plant file {path}",
        dt=dt,
        input_dt=input_dt,
        variants=tuple(models),
        variant_labels=tuple(labels),
        loop_gains=tuple(spec.loop_gains),
        units=dict(spec.units),
        limits=dict(spec.limits),
        extras={"file": str(path)},
        uncertainty=uncertainty,
    )
    if uncertainty is not None:
        _check_draws(label, plant)
    return _servo(label, plant, spec)


def _scatter(label: str, key: str, d: _DistSpec | None, relative: bool) -> Scatter | None:
    """One entry of ``[uncertainty]`` (checked: the width key matches the distribution)."""
    if d is None:
        return None
    want, other = ("sigma", "half_width") if d.distribution == "normal" else ("half_width", "sigma")
    width = getattr(d, want)
    if getattr(d, other) is not None:
        msg = (
            f"{label}: {key}.{other}: distribution {d.distribution!r} takes {want}, not "
            f"{other} (got {other} = {getattr(d, other)!r}); write "
            f'{{distribution = "{d.distribution}", {want} = ...}}'
            + (
                f' or {{distribution = "{"uniform" if want == "sigma" else "normal"}", '
                f"{other} = {getattr(d, other)!r}}}"
            )
        )
        raise ConfigError(msg)
    if width is None:
        msg = (
            f"{label}: {key}: distribution {d.distribution!r} needs {want} (>= 0); write "
            f'{{distribution = "{d.distribution}", {want} = ...}}'
        )
        raise ConfigError(msg)
    return Scatter(d.distribution, float(width), relative if d.relative is None else d.relative)


def _uncertainty(
    label: str, spec: _UncertaintySpec, modes: list[Mode], delay: float
) -> UncertaintySet:
    """The file's ``[uncertainty]`` as an :class:`UncertaintySet` (checked against the table)."""
    rel = spec.relative
    if spec.modes and len(spec.modes) != len(modes):
        msg = (
            f"{label}: uncertainty.modes: {len(spec.modes)} entries for the {len(modes)} "
            "modes of the table; give one [[uncertainty.modes]] per [[modes]], in order "
            "(an empty one for a mode that does not scatter), or none"
        )
        raise ConfigError(msg)
    out = []
    for i, (ms, m) in enumerate(zip(spec.modes, modes, strict=False)):
        where = f"uncertainty.modes[{i}]"
        sc = {k: _scatter(label, f"{where}.{k}", getattr(ms, k), rel) for k in _UNC_KEYS}
        if m.freq == 0.0:
            for k in ("freq", "zeta"):
                x = sc[k]
                if x is not None and x.width != 0.0:
                    msg = (
                        f"{label}: {where}.{k}: modes[{i}] is the rigid body (freq 0), which "
                        f"takes no {k} scatter, got width {x.width!r}; remove it (scatter the "
                        "gain or the residue instead)"
                    )
                    raise ConfigError(msg)
        out.append(ModeScatter(**sc))
    dl = _scatter(label, "uncertainty.delay", spec.delay, rel)
    if dl is not None and dl.relative and delay == 0.0 and dl.width > 0:
        msg = (
            f"{label}: uncertainty.delay: relative to a nominal delay of 0 s is no scatter "
            f"(width {dl.width!r}); give it in seconds with relative = false"
        )
        raise ConfigError(msg)
    return UncertaintySet(
        modes=tuple(out),
        gain=_scatter(label, "uncertainty.gain", spec.gain, rel),
        delay=dl,
        source=spec.source,
    )


_UNC_KEYS = ("freq", "zeta", "residue", "residue_s")


def _check_draws(label: str, plant: Plant) -> None:
    """The set must give valid plants (a few draws, refused with the file named if too wide)."""
    try:
        plant.draw(64, seed=0)
    except ParameterError as exc:
        msg = f"{label}: {exc}"
        raise ConfigError(msg) from exc


def _matrix(label: str, key: str, rows: list[list[float]]) -> np.ndarray:
    if not rows:
        return np.zeros((0, 0))
    widths = {len(r) for r in rows}
    if len(widths) != 1:
        msg = f"{label}: {key}: every row must have the same length, got lengths {sorted(widths)}"
        raise ConfigError(msg)
    return np.array(rows, dtype=float).reshape(len(rows), widths.pop())


def _d2c(label: str, A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous ``(Ac, Bc)`` whose exact ZOH sampling at ``h`` is ``(A, B)``."""
    lam = np.linalg.eigvals(A)
    scale = max(1.0, float(np.max(np.abs(lam)))) if lam.size else 1.0
    bad = lam[(np.abs(lam.imag) <= 1e-9 * scale) & (lam.real <= 1e-9 * scale)]
    if bad.size:
        msg = (
            f"{label}: A: has a pole at z = {bad[0].real:.6g} (zero or negative real), so no "
            "continuous zero-order-hold equivalent exists; give pure delays with 'delay' (s) "
            "instead of delay states, or use domain = 'continuous'"
        )
        raise ConfigError(msg)
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    M[n:, n:] = np.eye(m)
    Lg = sla.logm(M)
    if np.iscomplexobj(Lg):
        if np.max(np.abs(Lg.imag)) > 1e-8 * max(1.0, float(np.max(np.abs(Lg.real)))):
            msg = f"{label}: A: the matrix logarithm is not real; no real ZOH equivalent exists"
            raise ConfigError(msg)
        Lg = Lg.real
    Ac, Bc = Lg[:n, :n] / h, Lg[:n, n:] / h
    back = sla.expm(np.block([[Ac * h, Bc * h], [np.zeros((m, n + m))]]))
    err = np.max(np.abs(back[:n] - M[:n])) / max(1.0, float(np.max(np.abs(M[:n]))))
    if not err < 1e-6:
        msg = (
            f"{label}: A: the continuous ZOH equivalent is ill conditioned (round-trip error "
            f"{err:.2g}); use domain = 'continuous' or a better-conditioned realisation"
        )
        raise ConfigError(msg)
    return Ac, Bc


def _state_space_plant(label: str, name: str, spec: _StateSpaceSpec, path: Path) -> Plant:
    dt, input_dt = _periods(label, spec)
    _check_delay(label, "delay", spec.delay, dt)
    A = _matrix(label, "A", spec.A)
    n = A.shape[0]
    if A.shape != (n, n) or n == 0:
        msg = f"{label}: A: must be a non-empty square matrix, got shape {A.shape}"
        raise ConfigError(msg)
    B, C, D = (_matrix(label, k, getattr(spec, k)) for k in ("B", "C", "D"))
    for key, mat, want in (("B", B, (n, 1)), ("C", C, (1, n)), ("D", D, (1, 1))):
        if mat.shape != want:
            msg = (
                f"{label}: {key}: must have shape {want[0]}x{want[1]} (a plant has one input "
                f"and one position output, and A is {n}x{n}), got {mat.shape[0]}x"
                f"{mat.shape[1] if mat.ndim == 2 else 0}"
            )
            raise ConfigError(msg)
    extras: dict[str, Any] = {"file": str(path), "domain": spec.domain}
    if spec.domain == "discrete":
        extras["discrete_model"] = DiscreteModel(A, B, C, D, input_dt)
        A, B = _d2c(label, A, B, input_dt)
    model = ContinuousModel(A, B, C, D, spec.delay)
    plant = Plant(
        name=name,
        description=spec.description,
        source=spec.source or f"plant file {path}",
        dt=dt,
        input_dt=input_dt,
        variants=(model,),
        variant_labels=(spec.nominal_label,),
        loop_gains=tuple(spec.loop_gains),
        units=dict(spec.units),
        limits=dict(spec.limits),
        extras=extras,
    )
    return _servo(label, plant, spec)


# ------------------------------------------------------------------ controller and seek
def _controller(label: str, spec: _ControllerSpec, dt: float) -> DiscreteModel:
    """The file's controller as a discrete model at ``dt`` (error in, plant input out)."""
    import control

    if spec.dt is not None and not math.isclose(spec.dt, dt, rel_tol=1e-9):
        msg = (
            f"{label}: controller.dt: {spec.dt!r} s disagrees with the plant's dt {dt!r} s; "
            "the controller runs at the plant file's dt (fix one of them)"
        )
        raise ConfigError(msg)
    forms = {
        "num/den": spec.num is not None or spec.den is not None,
        "A/B/C/D": any(getattr(spec, k) is not None for k in "ABCD"),
        "pid/notches/lowpass": spec.pid is not None or bool(spec.notches) or spec.lowpass,
        "continuous": spec.continuous is not None,
    }
    given = [k for k, v in forms.items() if v]
    if len(given) != 1:
        msg = (
            f"{label}: controller: give exactly one form (num/den, A/B/C/D, "
            f"pid/notches/lowpass or continuous); got {given or 'none'}"
        )
        raise ConfigError(msg)
    form = given[0]
    if form == "num/den":
        if spec.num is None or spec.den is None:
            msg = f"{label}: controller: num and den go together (ascending powers of z^-1)"
            raise ConfigError(msg)
        if spec.den[0] == 0.0:
            msg = f"{label}: controller.den[0]: must be != 0 (the z^0 coefficient), got 0.0"
            raise ConfigError(msg)
        n = max(len(spec.num), len(spec.den))
        b = list(spec.num) + [0.0] * (n - len(spec.num))
        a = list(spec.den) + [0.0] * (n - len(spec.den))
        sys = control.ss(control.tf(b, a, dt))
    elif form == "A/B/C/D":
        mats = {k: getattr(spec, k) for k in "ABCD"}
        missing = [k for k, v in mats.items() if v is None]
        if missing:
            msg = f"{label}: controller: state-space form needs A, B, C and D; missing {missing}"
            raise ConfigError(msg)
        A, B, C, D = (_matrix(label, f"controller.{k}", mats[k] or []) for k in "ABCD")
        n = A.shape[0]
        if A.shape != (n, n) or B.shape != (n, 1) or C.shape != (1, n) or D.shape != (1, 1):
            msg = (
                f"{label}: controller: A B C D must be n x n, n x 1, 1 x n, 1 x 1 (one error "
                f"input, one plant input); got {A.shape}, {B.shape}, {C.shape}, {D.shape}"
            )
            raise ConfigError(msg)
        return DiscreteModel(A, B, C, D, dt)
    elif form == "continuous":
        assert spec.continuous is not None
        if spec.continuous.den[0] == 0.0:
            msg = f"{label}: controller.continuous.den[0]: must be != 0, got 0.0"
            raise ConfigError(msg)
        if len(spec.continuous.num) > len(spec.continuous.den):
            msg = (
                f"{label}: controller.continuous: improper (num has more coefficients than "
                "den); add a roll-off pole"
            )
            raise ConfigError(msg)
        ct = control.tf(spec.continuous.num, spec.continuous.den)
        w = None if spec.prewarp is None else 2.0 * math.pi * spec.prewarp
        if w is not None and w >= math.pi / dt:
            msg = (
                f"{label}: controller.prewarp: must be below Nyquist {0.5 / dt:g} Hz, "
                f"got {spec.prewarp!r}"
            )
            raise ConfigError(msg)
        try:
            if spec.method == "tustin":
                return _tustin(label, spec.continuous.num, spec.continuous.den, dt, w)
            sys = control.ss(control.sample_system(ct, dt, method=spec.method))
        except (ValueError, np.linalg.LinAlgError) as exc:
            msg = f"{label}: controller.continuous: cannot discretise ({exc})"
            raise ConfigError(msg) from exc
    else:
        sys = control.ss(control.tf([1.0], [1.0], dt))
        if spec.pid is not None:
            sys = control.ss(_pid(spec.pid, dt))
        for i, nt in enumerate(spec.notches):
            if nt.freq >= 0.5 / dt:
                msg = (
                    f"{label}: controller.notches[{i}].freq: must be below Nyquist "
                    f"{0.5 / dt:g} Hz, got {nt.freq!r}"
                )
                raise ConfigError(msg)
            w = 2.0 * math.pi * nt.freq
            ct = control.tf([1.0, 2 * nt.zeta_num * w, w * w], [1.0, 2 * nt.zeta_den * w, w * w])
            sys = control.series(sys, control.sample_system(ct, dt, "bilinear", w))
        if spec.lowpass is not None:
            if spec.lowpass.freq >= 0.5 / dt:
                msg = (
                    f"{label}: controller.lowpass.freq: must be below Nyquist {0.5 / dt:g} Hz, "
                    f"got {spec.lowpass.freq!r}"
                )
                raise ConfigError(msg)
            w = 2.0 * math.pi * spec.lowpass.freq
            ct = control.tf([w * w], [1.0, 2 * spec.lowpass.zeta * w, w * w])
            sys = control.series(sys, control.sample_system(ct, dt, "bilinear", w))
        sys = control.ss(sys)
    A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0] if A.size else 0
    return DiscreteModel(A.reshape(n, n), B.reshape(n, 1), C.reshape(1, n), D.reshape(1, 1), dt)


def _tustin(
    label: str, num: list[float], den: list[float], dt: float, prewarp: float | None
) -> DiscreteModel:
    """Tustin (bilinear) discretisation of ``num(s)/den(s)`` on a balanced realisation.

    The companion realisation of a controller with a lead, an integrator and a
    roll-off spans many decades (entries up to ~1e13 at 20 kHz), and the
    bilinear solve ``(I - A T/2)^-1`` on it is what made scipy print its
    ``LinAlgWarning`` on every command.  The realisation is balanced first
    (a diagonal similarity, :func:`scipy.linalg.matrix_balance`), the solve is
    done on the balanced, well-conditioned matrix, and the result is checked
    against ``num/den`` at the prewarped frequencies (relative error < 1e-6).

    Parameters
    ----------
    num, den : list of float
        Descending powers of s; ``len(num) <= len(den)``.
    dt : float
        Sample period, s.
    prewarp : float, optional
        Prewarp frequency, rad/s (matched exactly); ``None``: plain Tustin.
    """
    import control

    ct = control.ss(control.tf(num, den))
    A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (ct.A, ct.B, ct.C, ct.D))
    n = A.shape[0] if A.size else 0
    if n == 0:
        return DiscreteModel(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), D, dt)
    A, B, C = A.reshape(n, n), B.reshape(n, 1), C.reshape(1, n)
    _, (scale, _perm) = sla.matrix_balance(A, permute=False, separate=True)
    A = A * scale[None, :] / scale[:, None]
    B = B / scale[:, None]
    C = C * scale[None, :]
    T = dt if prewarp is None else 2.0 * math.tan(prewarp * dt / 2.0) / prewarp
    ima = np.eye(n) - A * (T / 2.0)
    if not np.linalg.cond(ima) < 1e12:
        msg = (
            f"{label}: controller.continuous: a pole lies at s = 2/dt (the Tustin map is "
            "singular there); use method = 'zoh' or move the pole"
        )
        raise ConfigError(msg)
    Ad = np.linalg.solve(ima, np.eye(n) + A * (T / 2.0))
    Bd = np.linalg.solve(ima, B * T)
    Cd = np.linalg.solve(ima.T, C.T).T
    Dd = D + 0.5 * (C @ Bd)
    out = DiscreteModel(Ad, Bd, Cd, Dd, dt)
    # explicit accuracy check: H_d(e^{j w dt}) = H_c(j (2/T) tan(w dt / 2))
    wq = np.linspace(0.05, 0.95, 19) * math.pi / dt
    sc = 1j * (2.0 / T) * np.tan(wq * dt / 2.0)
    hc = np.polyval(num, sc) / np.polyval(den, sc)
    hd = out.freqresp(wq / (2 * math.pi))[:, 0, 0]
    err = float(np.max(np.abs(hd - hc) / np.maximum(np.abs(hc), 1e-300)))
    if not err < 1e-6:
        msg = (
            f"{label}: controller.continuous: the Tustin discretisation is inaccurate "
            f"(relative error {err:.2g} against num/den); give the controller in a "
            "better-scaled form (e.g. pid/notches/lowpass or discrete A/B/C/D)"
        )
        raise ConfigError(msg)
    return out


def _pid(pid: _PIDSpec, dt: float) -> Any:
    """Discrete PID: backward-Euler integral, derivative filtered by ``tf`` (s)."""
    import control

    z = control.tf([1.0, 0.0], [1.0], dt)
    out = control.tf([pid.kp], [1.0], dt)
    if pid.ki != 0.0:
        out = out + pid.ki * dt * z / (z - 1)
    if pid.kd != 0.0:
        # kd (1 - z^-1) / (tf (1 - z^-1) + dt): the filtered derivative, pole inside |z| < 1
        out = out + pid.kd * (z - 1) / ((pid.tf + dt) * z - pid.tf)
    return control.minreal(out, verbose=False)


def _servo(label: str, plant: Plant, spec: _CommonSpec) -> Plant:
    """Attach the file's controller and seek set-up to ``plant`` (checked)."""
    import dataclasses

    from ._base import SeekDefaults

    lim = dict(spec.limits)
    if spec.seek is not None:
        sk = spec.seek.model_dump()
        for key in ("u_max", "du_max", "v_max", "accel_gain"):
            if sk.get(key) is None and key in lim:
                sk[key] = lim[key]
        try:
            seek = SeekDefaults(**sk)
        except ConfigError:
            raise
        except ValueError as exc:
            msg = f"{label}: seek: {exc}"
            raise ConfigError(msg) from exc
    else:
        seek = plant.seek_defaults
    out = dataclasses.replace(plant, seek=seek)
    if spec.controller is None:
        return out
    ctrl = _controller(label, spec.controller, plant.dt)
    out = dataclasses.replace(out, controller=ctrl)
    _check_stable(label, out)
    return out


def _check_stable(label: str, plant: Plant) -> None:
    """Every variant's loop with the file's controller must be stable (named if not)."""
    from ..lti import feedback

    assert plant.controller is not None
    for i in range(plant.n_variants):
        for g in plant.loop_gains:
            cl = feedback(plant.loop_plant(i, g), plant.controller)
            rho = float(np.max(np.abs(cl.poles()))) if cl.n_states else 0.0
            if not rho < 1.0 - 1e-9:
                msg = (
                    f"{label}: controller: does not stabilise variant {i} "
                    f"({plant.variant_labels[i]}) at loop gain {g:g}: largest closed-loop pole "
                    f"modulus {rho:.6f}; check the controller's sign (error r - y in), its dt "
                    "and its gains"
                )
                raise ConfigError(msg)


def load_plant_file(path: str | os.PathLike[str]) -> Plant:
    """Load a plant from a TOML or JSON plant file (format in the module docstring).

    Parameters
    ----------
    path : str or path-like
        A ``.toml`` or ``.json`` file holding a modal table (``modes``) or a
        state-space model (``A``, ``B``, ``C``, ``D``).

    Returns
    -------
    Plant
        Variant 0 is the file's model, then its ``variants`` in order.

    Raises
    ------
    ConfigError
        Naming the file and the field: a missing key, a wrong type, NaN or
        inf, a negative damping, a non-positive ``dt``, an ``input_dt`` that
        does not divide ``dt``, a delay outside ``0 <= delay < 100 dt``,
        inconsistent matrix shapes, ...

    Examples
    --------
    >>> p = load_plant_file(EXAMPLE_PLANT)
    >>> p.name, p.n_variants, p.dt
    ('example-vcm', 3, 5e-05)
    """
    p = Path(path)
    label = str(p)
    data = _read(p, label)
    name = data.get("name") if isinstance(data.get("name"), str) else None
    if "modes" in data:
        spec = _validate(label, _ModalSpec, data)
        return _modal_plant(label, name or p.stem, spec, p)
    if "A" in data and "uncertainty" in data:
        msg = (
            f"{label}: uncertainty: only a modal plant file (modes) can declare an uncertainty "
            "set; give the plant as a modal table, or remove the section"
        )
        raise ConfigError(msg)
    if "A" in data:
        ss = _validate(label, _StateSpaceSpec, data)
        return _state_space_plant(label, name or p.stem, ss, p)
    msg = (
        f"{label}: (top level): needs either a 'modes' list (modal plant) or the matrices "
        "'A', 'B', 'C', 'D' (state-space plant); see servoshape.plants.files for the format"
    )
    raise ConfigError(msg)


# ---------------------------------------------------------------- writing


def _toml_str(v: str) -> str:
    return json.dumps(v, ensure_ascii=False)


def _toml_float(v: float) -> str:
    return repr(float(v))


def _mode_lines(m: Mode) -> list[str]:
    out = [
        f"freq = {_toml_float(m.freq)}",
        f"zeta = {_toml_float(m.zeta)}",
        f"residue = {_toml_float(m.residue)}",
    ]
    if m.residue_s:
        out.append(f"residue_s = {_toml_float(m.residue_s)}")
    return out


def modal_plant_toml(
    *,
    name: str,
    dt: float,
    gain: float,
    modes: tuple[Mode, ...] | list[Mode],
    delay: float = 0.0,
    description: str = "",
    source: str = "",
    units: dict[str, str] | None = None,
    variants: tuple[tuple[str, float, float, tuple[Mode, ...]], ...] = (),
    uncertainty: UncertaintySet | None = None,
    comments: tuple[str, ...] = (),
    nominal_label: str = "nominal",
) -> str:
    """A modal plant file (the format of this module) as TOML text.

    Parameters
    ----------
    name, description, source : str
        The plant's name and its one-line description and citation.
    dt : float
        Controller / measurement period, s.
    gain : float
        Overall gain.
    modes : sequence of Mode
        The nominal table (residues relative to ``gain``).
    delay : float
        Input delay, s.
    units : dict, optional
        ``{"input": ..., "output": ...}``.
    variants : tuple of (label, gain_scale, delay, modes)
        Further variants, each with its own mode table.
    uncertainty : UncertaintySet, optional
        Written as the ``[uncertainty]`` section.
    comments : tuple of str
        ``#`` lines at the top.
    nominal_label : str
        Label of variant 0 (``plant fit``: the first drive's).

    Examples
    --------
    >>> text = modal_plant_toml(name="d", dt=5e-5, gain=1e9, modes=[Mode(0.0, 0.0, 1.0)])
    >>> text.splitlines()[1]
    'dt = 5e-05'
    """
    lines = [f"# {c}" for c in comments]
    lines += [f"name = {_toml_str(name)}"]
    if nominal_label != "nominal":
        lines.append(f"nominal_label = {_toml_str(nominal_label)}")
    if description:
        lines.append(f"description = {_toml_str(description)}")
    if source:
        lines.append(f"source = {_toml_str(source)}")
    lines += [f"dt = {_toml_float(dt)}", f"delay = {_toml_float(delay)}"]
    lines.append(f"gain = {_toml_float(gain)}")
    if units:
        inner = ", ".join(f"{k} = {_toml_str(v)}" for k, v in units.items())
        lines.append(f"units = {{{inner}}}")
    for m in modes:
        lines += ["", "[[modes]]", *_mode_lines(m)]
    for label, gain_scale, vdelay, vmodes in variants:
        lines += [
            "",
            "[[variants]]",
            f"label = {_toml_str(label)}",
            f"gain_scale = {_toml_float(gain_scale)}",
            f"delay = {_toml_float(vdelay)}",
        ]
        for m in vmodes:
            lines += ["[[variants.modes]]", *_mode_lines(m)]
    if uncertainty is not None:
        lines += ["", *uncertainty.to_toml()]
    return "\n".join(lines) + "\n"


def write_modal_plant_file(path: str | os.PathLike[str], text: str) -> Path:
    """Write a plant file's text atomically after checking it loads (nothing written if not).

    The check loads the text as the file it will become, so an error names
    ``path`` (never a temporary file).

    Raises
    ------
    ParameterError
        ``path`` does not end in ``.toml``.
    ConfigError
        The text is not a valid plant file (named as ``path``).
    """
    import tempfile

    p = Path(path)
    if p.suffix.lower() != ".toml":
        msg = f"--out: a plant file must end in .toml, got {str(p)!r}"
        raise ParameterError(msg)
    with tempfile.TemporaryDirectory() as tmp:
        probe = Path(tmp) / p.name
        probe.write_text(text, encoding="utf-8")
        try:
            load_plant_file(probe)
        except ConfigError as exc:
            msg = str(exc).replace(str(probe), str(p))
            raise ConfigError(msg) from None
    return atomic_write_text(p, text)
