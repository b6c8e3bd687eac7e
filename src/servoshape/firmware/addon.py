"""The add-on loop of Chen et al. (2013), Fig. 2, in firmware form.

:class:`AddOnFirmware` holds the inverse model ``z^-m P^-1`` and ``Q / k`` as
second-order sections, the delay ``m`` and the gain ``k``, and the int16
formats; :func:`addon_firmware` builds it (verified in closed loop when a
plant is given); :meth:`AddOnFirmware.run` is the Python model of the C
``NAME_step()`` (float) and ``NAME_step_q()`` (int16, 64-bit accumulators),
sample for sample; :func:`write_addon` writes the C header
(:mod:`servoshape.firmware.c_emit`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from .._fixed import int_shift
from .._io import atomic_write_text
from ..errors import ParameterError
from ..export import c_identifier
from .c_emit import _K_SHIFT, _c_source

Array = np.ndarray

_F_GUARD = 8  # internal fractional bits above the finer of the y and u formats
_MAX_SECTIONS = 64


def _tf_sos(model: Any, what: str) -> tuple[Array, int]:
    """Second-order sections (scipy layout) and pure delay of a SISO discrete model.

    The transfer function comes from ``ss2tf``; poles at the origin (delay
    lines) and leading zero coefficients of the numerator (pure delay) are
    trimmed exactly before the roots are taken; the result is checked
    against the model's frequency response.
    """
    from scipy import signal

    if model.n_inputs != 1 or model.n_outputs != 1:
        msg = f"{what} must be SISO; got {model.n_outputs} outputs x {model.n_inputs} inputs"
        raise ParameterError(msg)
    if model.n_states == 0:
        return np.array([[float(model.D[0, 0]), 0.0, 0.0, 1.0, 0.0, 0.0]]), 0
    num, den = signal.ss2tf(model.A, model.B, model.C, model.D)
    b = np.asarray(num, dtype=float).ravel()  # ascending powers of z^-1 (after / z^n)
    a = np.asarray(den, dtype=float).ravel()
    tol = 1e-12 * max(float(np.max(np.abs(b))), 1e-300)
    lag = 0
    while lag < b.size - 1 and abs(b[lag]) <= tol:
        lag += 1
    b = b[lag:]
    atol = 1e-12 * float(np.max(np.abs(a)))
    while a.size > 1 and abs(a[-1]) <= atol:
        a = a[:-1]
    while b.size > 1 and abs(b[-1]) <= tol:
        b = b[:-1]
    z = np.roots(b) if b.size > 1 else np.zeros(0)
    p = np.roots(a) if a.size > 1 else np.zeros(0)
    n = max(z.size, p.size, 1)
    z = np.asarray(np.concatenate([z, np.zeros(n - z.size)]))
    p = np.asarray(np.concatenate([p, np.zeros(n - p.size)]))
    sos = np.asarray(signal.zpk2sos(z, p, float(b[0] / a[0]), pairing="nearest"))
    if sos.shape[0] > _MAX_SECTIONS:
        msg = f"{what} needs {sos.shape[0]} sections (> {_MAX_SECTIONS}); pass a lower-order model"
        raise ParameterError(msg)
    f = np.array([0.011, 0.093, 0.21, 0.37, 0.46]) / model.dt
    zi = np.exp(-2j * np.pi * f * model.dt)
    H = np.ones_like(zi) * zi**lag
    for s in sos:
        H = H * (s[0] + s[1] * zi + s[2] * zi**2) / (s[3] + s[4] * zi + s[5] * zi**2)
    ref = model.freqresp(f)[:, 0, 0]
    err = float(np.max(np.abs(H - ref)) / max(float(np.max(np.abs(ref))), 1e-300))
    if not err < 1e-7:
        msg = (
            f"{what}: its second-order sections do not reproduce the model (relative error "
            f"{err:.2e}); pass a minimal, low-order model"
        )
        raise ParameterError(msg)
    return sos / sos[:, 3:4], lag


def _rsh(a: int, s: int) -> int:
    """``a / 2^s`` rounded half up (the C helper: arithmetic right shift of ``a + 2^(s-1)``)."""
    if s <= 0:
        return a << (-s)
    return (a + (1 << (s - 1))) >> s


@dataclass(frozen=True)
class AddOnFirmware:
    """The add-on loop of Fig. 2 in firmware form: sections, delays, gain and int16 formats.

    Build it with :func:`addon_firmware`.  ``u = c - k (Q/k)(z^-m P^-1 y - z^-m u)``
    per sample (module docstring); :meth:`run` is the Python model of the C
    ``NAME_step()`` (float) and ``NAME_step_q()`` (int16) sample for sample.

    Attributes
    ----------
    prefix : str
        C identifier prefix.
    dt : float
        Sample period (s).
    delay : int
        ``m`` (samples).
    gain : float
        ``k``.
    inv_sos, q_sos : ndarray, shape (n, 6)
        Sections of ``z^-m P^-1`` and of ``Q / k`` (``b0 b1 b2 1 a1 a2``,
        ascending powers of ``z^-1``).
    inv_lag, q_lag : int
        Pure delays (samples) in front of the sections.
    y_shift, u_shift : int
        int16 formats: ``y ~ y_q / 2^y_shift``, ``c, u ~ q / 2^u_shift``.
    frac_bits : int
        Fractional bits of the int64 internal signals.
    inv_q, q_q : ndarray of int64, shape (n, 5)
        int16 coefficients ``b0 b1 b2 a1 a2`` per section.
    inv_shift, q_shift : ndarray of int, shape (n,)
        Coefficient shift per section.
    k_q : int
        ``round(k * 2^14)``.
    y_max, u_max : float
        Ranges the int16 formats cover (saturation beyond).
    bands_hz : tuple of float
        Band centres of ``Q`` (documentation, default verification disturbance).
    error : dict
        The verification run (:func:`addon_firmware` with a plant): max
        ``|u_int16 - u_float|`` and ``|y_int16 - y_float|`` in the closed
        loop, and the signal peaks; empty without a plant.
    """

    prefix: str
    dt: float
    delay: int
    gain: float
    inv_sos: Array
    inv_lag: int
    q_sos: Array
    q_lag: int
    y_shift: int
    u_shift: int
    frac_bits: int
    inv_q: Array
    inv_shift: Array
    q_q: Array
    q_shift: Array
    k_q: int
    y_max: float
    u_max: float
    error: dict[str, float] = field(default_factory=dict)
    bands_hz: tuple[float, ...] = ()

    # ------------------------------------------------------------------ python models
    def stepper(self, variant: Literal["float", "int16"] = "float") -> Any:
        """A fresh ``step(y, c) -> u`` (zero state) of the float or int16 implementation.

        The int16 stepper takes and returns integers (``y_q``, ``c_q``, ``u_q``).
        """
        if variant == "float":
            return _FloatStep(self)
        if variant == "int16":
            return _IntStep(self)
        msg = f"variant must be 'float' or 'int16'; got {variant!r}"
        raise ParameterError(msg)

    def run(self, y: Any, c: Any, variant: Literal["float", "int16"] = "float") -> Array:
        """Run the add-on over whole records ``y``, ``c`` (exogenous), shape (K,) -> ``u``.

        ``variant="int16"`` takes float ``y``, ``c``, quantises them to the
        formats, runs the integer model and returns ``u_q / 2^u_shift``.

        Examples
        --------
        >>> from servoshape.lti import DiscreteModel
        >>> from servoshape.loopshape import design_q, stable_inverse
        >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
        >>> fw = addon_firmware(design_q([100.0], 0.9, 1, 1000.0), stable_inverse(P, 1))
        >>> u = fw.run([0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0])
        >>> bool(abs(u[1]) > 0), u.shape
        (True, (4,))
        """
        yv = np.asarray(y, dtype=float).ravel()
        cv = np.asarray(c, dtype=float).ravel()
        if yv.shape != cv.shape:
            msg = f"y and c must have the same length; got {yv.size} and {cv.size}"
            raise ParameterError(msg)
        out = np.empty(yv.size)
        if variant == "int16":
            st = _IntStep(self)
            for i in range(yv.size):
                uq = st(self.quant_y(yv[i]), self.quant_u(cv[i]))
                out[i] = uq / 2.0**self.u_shift
            return out
        fs = self.stepper(variant)
        for i in range(yv.size):
            out[i] = fs(float(yv[i]), float(cv[i]))
        return out

    def quant_y(self, y: float) -> int:
        """``y`` in the int16 y format (saturated)."""
        return int(min(max(round(y * 2.0**self.y_shift), -32767), 32767))

    def quant_u(self, u: float) -> int:
        """``u`` (or ``c``) in the int16 u format (saturated)."""
        return int(min(max(round(u * 2.0**self.u_shift), -32767), 32767))

    # ------------------------------------------------------------------ C source
    def c_source(self) -> str:
        """A self-contained C99 header: coefficients, state structs, ``NAME_init``/``NAME_step``.

        ``NAME_real`` is ``float`` unless ``NAME_REAL`` is defined (e.g.
        ``-DNAME_REAL=double``).  The int16 variant ``NAME_step_q`` assumes an
        arithmetic right shift of negative integers (gcc, clang, most DSP
        compilers).
        """
        return _c_source(self)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON summary (sections, delays, gain, formats, verification)."""
        return {
            "prefix": self.prefix,
            "dt": self.dt,
            "delay": self.delay,
            "gain": self.gain,
            "inv_sos": self.inv_sos.tolist(),
            "inv_lag": self.inv_lag,
            "q_sos": self.q_sos.tolist(),
            "q_lag": self.q_lag,
            "y_shift": self.y_shift,
            "u_shift": self.u_shift,
            "frac_bits": self.frac_bits,
            "y_max": self.y_max,
            "u_max": self.u_max,
            "error": dict(self.error),
        }


class _FloatStep:
    """The float add-on, operation for operation as the C ``NAME_step``."""

    def __init__(self, fw: AddOnFirmware) -> None:
        self.fw = fw
        self.si = [[0.0, 0.0] for _ in range(fw.inv_sos.shape[0])]
        self.sq = [[0.0, 0.0] for _ in range(fw.q_sos.shape[0])]
        self.li = [0.0] * fw.inv_lag
        self.lq = [0.0] * fw.q_lag
        self.ud = [0.0] * fw.delay
        self.ci = [[float(v) for v in row] for row in fw.inv_sos]
        self.cq = [[float(v) for v in row] for row in fw.q_sos]

    @staticmethod
    def _sos(c: list[list[float]], s: list[list[float]], x: float) -> float:
        for ci, si in zip(c, s, strict=True):
            y = ci[0] * x + si[0]
            si[0] = ci[1] * x - ci[4] * y + si[1]
            si[1] = ci[2] * x - ci[5] * y
            x = y
        return x

    @staticmethod
    def _lag(buf: list[float], x: float) -> float:
        if not buf:
            return x
        out = buf[-1]
        for j in range(len(buf) - 1, 0, -1):
            buf[j] = buf[j - 1]
        buf[0] = x
        return out

    def __call__(self, y: float, c: float) -> float:
        uhat = self._lag(self.li, self._sos(self.ci, self.si, y))
        udel = self.ud[-1] if self.ud else 0.0
        w = uhat - udel
        v = self.fw.gain * self._lag(self.lq, self._sos(self.cq, self.sq, w))
        u = c - v
        self._lag(self.ud, u)
        return u


class _IntStep:
    """The int16 add-on (int16 I/O and coefficients, int64 signals), as the C ``NAME_step_q``."""

    def __init__(self, fw: AddOnFirmware) -> None:
        self.fw = fw
        self.F = fw.frac_bits
        self.si = [[0, 0] for _ in range(fw.inv_q.shape[0])]
        self.sq = [[0, 0] for _ in range(fw.q_q.shape[0])]
        self.li = [0] * fw.inv_lag
        self.lq = [0] * fw.q_lag
        self.ud = [0] * fw.delay
        self.ci = [[int(v) for v in row] for row in fw.inv_q]
        self.cq = [[int(v) for v in row] for row in fw.q_q]
        self.hi = [int(v) for v in fw.inv_shift]
        self.hq = [int(v) for v in fw.q_shift]

    @staticmethod
    def _sos(c: list[list[int]], h: list[int], s: list[list[int]], x: int) -> int:
        for ci, hi, si in zip(c, h, s, strict=True):
            y = _rsh(ci[0] * x + si[0], hi)
            si[0] = ci[1] * x - ci[3] * y + si[1]
            si[1] = ci[2] * x - ci[4] * y
            x = y
        return x

    def __call__(self, yq: int, cq: int) -> int:
        F, fw = self.F, self.fw
        x = _rsh(int(yq), fw.y_shift - F)
        uhat = _FloatStep._lag(self.li, self._sos(self.ci, self.hi, self.si, x))  # type: ignore[arg-type]
        udel = self.ud[-1] if self.ud else 0
        w = int(uhat) - udel
        qo = int(_FloatStep._lag(self.lq, self._sos(self.cq, self.hq, self.sq, w)))  # type: ignore[arg-type]
        v = _rsh(fw.k_q * qo, _K_SHIFT)
        u = _rsh(int(cq), fw.u_shift - F) - v
        uq = min(max(_rsh(u, F - fw.u_shift), -32767), 32767)
        _FloatStep._lag(self.ud, _rsh(uq, fw.u_shift - F))  # type: ignore[arg-type]
        return int(uq)


def _quant_sections(sos: Array) -> tuple[Array, Array]:
    """int16 coefficients ``b0 b1 b2 a1 a2`` and one shift per section."""
    coefs = sos[:, [0, 1, 2, 4, 5]]
    shifts = np.array([int_shift(row, cap=15) for row in coefs], dtype=int)
    q = np.round(coefs * 2.0 ** shifts[:, None]).astype(np.int64)
    return q, shifts


def addon_firmware(
    q: Any,
    inverse: Any,
    *,
    prefix: str = "addon",
    y_max: float | None = None,
    u_max: float | None = None,
    plant: Any = None,
    controller: Any = None,
    disturbance: Any = None,
) -> AddOnFirmware:
    """The add-on loop (``z^-m P^-1``, ``m``, ``Q``, ``k``) in firmware form, verified.

    Parameters
    ----------
    q : QDesign
        The Q filter (its ``delay`` is ``m``, its ``gain`` is ``k``).
    inverse : InverseModel or DiscreteModel
        ``z^-m P^-1`` (input ``y``, output the plant-input estimate).
    prefix : str
        C identifier prefix (``NAME`` of ``NAME_step``).
    y_max, u_max : float, optional
        Ranges of ``y`` and of ``c``/``u`` the int16 formats must cover.
        Default: twice the peaks of the verification run with a ``plant``,
        else 1.
    plant, controller : DiscreteModel, optional
        The true plant (input 0 the command, output 0 the measured position,
        no feedthrough) and the baseline controller (error -> command): the
        int16 add-on is then run in that closed loop beside the float one and
        the largest differences are stored in :attr:`AddOnFirmware.error`.
    disturbance : array_like, shape (K,), optional
        Output disturbance at the PES for the verification run (default: a
        unit sinusoid at every band plus white noise of 0.1 rms, 4000 samples).

    Returns
    -------
    AddOnFirmware

    Raises
    ------
    ParameterError
        Mismatched ``m`` or ``dt``, a model that is not SISO or not minimal,
        non-positive ranges, a plant with feedthrough, internal signals that
        would overflow the int64 accumulators.

    Examples
    --------
    >>> from servoshape.lti import DiscreteModel
    >>> from servoshape.loopshape import design_q, stable_inverse
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> fw = addon_firmware(design_q([100.0], 0.9, 1, 1000.0), stable_inverse(P, 1),
    ...                     plant=P, controller=C)
    >>> fw.delay, fw.inv_lag, fw.error["u_max_abs_error"] < 0.01 * fw.error["u_peak"]
    (1, 0, True)
    """
    inv_model = getattr(inverse, "model", inverse)
    m = int(q.delay)
    inv_delay = getattr(inverse, "delay", m)
    if int(inv_delay) != m:
        msg = f"the inverse model has delay m={inv_delay} but Q was designed for m={m}; use one m"
        raise ParameterError(msg)
    if not math.isclose(float(inv_model.dt) * float(q.fs), 1.0, rel_tol=1e-9):
        msg = f"the inverse model runs at dt={inv_model.dt:g} s but Q at fs={q.fs:g} Hz"
        raise ParameterError(msg)
    for name, val in (("y_max", y_max), ("u_max", u_max)):
        if val is not None and not (math.isfinite(float(val)) and float(val) > 0):
            msg = f"{name} must be finite and > 0 (the int16 range); got {val!r}"
            raise ParameterError(msg)
    c_identifier("step", prefix)
    inv_sos, inv_lag = _tf_sos(inv_model, "the inverse model z^-m P^-1")
    k = float(q.gain)
    if not (math.isfinite(k) and k != 0.0):
        msg = f"the Q gain k must be finite and non-zero; got {k!r}"
        raise ParameterError(msg)
    q_sos, q_lag = q.cascade_sos()
    q_sos = q_sos / q_sos[:, 3:4]
    q_sos[0, :3] /= k  # sections of Q / k; k multiplies in the step
    y0 = 1.0 if y_max is None else float(y_max)
    u0 = 1.0 if u_max is None else float(u_max)
    fw = _build(q, inv_sos, inv_lag, q_sos, q_lag, prefix, y0, u0, k, m)
    if plant is None:
        return fw
    if controller is None:
        msg = "addon_firmware with a plant needs the baseline controller too (controller=...)"
        raise ParameterError(msg)
    ref = closed_loop_run(fw, plant, controller, disturbance, "float")
    fw = _build(
        q, inv_sos, inv_lag, q_sos, q_lag, prefix,
        float(y_max) if y_max is not None else 2.0 * float(np.max(np.abs(ref["y"]))),
        float(u_max) if u_max is not None else 2.0 * float(np.max(np.abs(ref["u"]))),
        k, m, peak=float(ref["peak"]),
    )  # fmt: skip
    got = closed_loop_run(fw, plant, controller, disturbance, "int16")
    err = {
        "u_max_abs_error": float(np.max(np.abs(got["u"] - ref["u"]))),
        "y_max_abs_error": float(np.max(np.abs(got["y"] - ref["y"]))),
        "u_peak": float(np.max(np.abs(ref["u"]))),
        "y_peak": float(np.max(np.abs(ref["y"]))),
        "samples": float(ref["u"].size),
    }
    import dataclasses

    return dataclasses.replace(fw, error=err)


def _build(
    q: Any,
    inv_sos: Array,
    inv_lag: int,
    q_sos: Array,
    q_lag: int,
    prefix: str,
    y_max: float,
    u_max: float,
    k: float,
    m: int,
    peak: float | None = None,
) -> AddOnFirmware:
    ys = int_shift(np.array([y_max]))
    us = int_shift(np.array([u_max]))
    F = max(ys, us) + _F_GUARD
    iq, ish = _quant_sections(inv_sos)
    qq, qsh = _quant_sections(q_sos)
    kq = round(k * 2**_K_SHIFT)
    if not 0 < abs(kq) <= 32767:
        msg = f"the gain k={k:g} does not fit Q14 (|k| < 2); pass 0 < |k| < 2"
        raise ParameterError(msg)
    if peak is not None and peak * 2.0 ** (F + 16) >= 2.0**62:
        msg = (
            f"internal signals reach {peak:.3g}: with {F} fractional bits the int64 "
            "accumulators would overflow; lower y_max/u_max or rescale the signals"
        )
        raise ParameterError(msg)
    return AddOnFirmware(
        prefix=prefix,
        dt=1.0 / float(q.fs),
        delay=m,
        gain=k,
        inv_sos=inv_sos,
        inv_lag=int(inv_lag),
        q_sos=q_sos,
        q_lag=int(q_lag),
        y_shift=ys,
        u_shift=us,
        frac_bits=F,
        inv_q=iq,
        inv_shift=ish,
        q_q=qq,
        q_shift=qsh,
        k_q=int(kq),
        y_max=y_max,
        u_max=u_max,
        bands_hz=tuple(float(b) for b in getattr(q, "bands_hz", ())),
    )


def _default_disturbance(fw: AddOnFirmware, bands: Sequence[float], n: int = 4000) -> Array:
    rng = np.random.default_rng(2013)
    t = np.arange(n) * fw.dt
    d = 0.1 * rng.standard_normal(n)
    for f in bands:
        d += np.sin(2 * np.pi * float(f) * t)
    return np.asarray(d)


def closed_loop_run(
    fw: AddOnFirmware,
    plant: Any,
    controller: Any,
    disturbance: Any = None,
    variant: Literal["float", "int16"] = "float",
    step: Any = None,
) -> dict[str, Any]:
    """Run plant + baseline controller + add-on (float or int16) against an output disturbance.

    Per sample: ``y = P x + d``, ``c = C(-y)``, ``u = step(y, c)``.  ``step``
    replaces the Python model (e.g. the compiled C code through a pipe); for
    ``"int16"`` it takes and returns integers.

    Returns
    -------
    dict
        ``"y"``, ``"u"``, ``"c"`` (float, shape (K,)), ``"y_q"``, ``"c_q"``,
        ``"u_q"`` (int16 runs), ``"peak"`` (largest internal signal of a
        float run: section outputs, inverse output).
    """
    P, C = plant, controller
    if P.n_outputs < 1 or float(np.max(np.abs(P.D[0, :1]))) != 0.0:
        msg = "the plant must have no feedthrough from the command to the output (D = 0)"
        raise ParameterError(msg)
    if not math.isclose(float(P.dt), fw.dt, rel_tol=1e-9) or not math.isclose(
        float(C.dt), fw.dt, rel_tol=1e-9
    ):
        msg = f"plant dt={P.dt:g} s, controller dt={C.dt:g} s and the add-on dt={fw.dt:g} s differ"
        raise ParameterError(msg)
    if disturbance is None:
        d = _default_disturbance(fw, fw.bands_hz)
    else:
        d = np.asarray(disturbance, dtype=float).ravel()
    n = d.size
    Ap, Bp, Cp = P.A, P.B[:, :1], P.C[:1]
    Ac, Bc, Cc, Dc = C.A, C.B, C.C, C.D
    xp = np.zeros(P.n_states)
    xc = np.zeros(C.n_states)
    ys, us, cs = np.empty(n), np.empty(n), np.empty(n)
    yq, cq, uq = (
        np.zeros(n, dtype=np.int64),
        np.zeros(n, dtype=np.int64),
        np.zeros(n, dtype=np.int64),
    )
    peak = 0.0
    if step is None:
        step = fw.stepper(variant)
    for k in range(n):
        y = float((Cp @ xp)[0]) + float(d[k])
        e = -y
        c = float((Cc @ xc)[0] + Dc[0, 0] * e)
        if variant == "int16":
            yq[k], cq[k] = fw.quant_y(y), fw.quant_u(c)
            uq[k] = int(step(int(yq[k]), int(cq[k])))
            u = uq[k] / 2.0**fw.u_shift
        else:
            u = float(step(y, c))
            if isinstance(step, _FloatStep):
                peak = max(peak, *(abs(v) for s in step.si + step.sq for v in s), abs(u))
        ys[k], us[k], cs[k] = y, u, c
        xp = Ap @ xp + Bp[:, 0] * u
        xc = Ac @ xc + Bc[:, 0] * e
    return {"y": ys, "u": us, "c": cs, "y_q": yq, "c_q": cq, "u_q": uq, "peak": peak}


def write_addon(path: str | Path, fw: AddOnFirmware) -> Path:
    """Write :meth:`AddOnFirmware.c_source` to ``path`` (``.h``) atomically.

    Examples
    --------
    >>> import os, tempfile
    >>> from servoshape.lti import DiscreteModel
    >>> from servoshape.loopshape import design_q, stable_inverse
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> fw = addon_firmware(design_q([100.0], 0.9, 1, 1000.0), stable_inverse(P, 1), prefix="qa")
    >>> p = write_addon(os.path.join(tempfile.mkdtemp(), "qa.h"), fw)
    >>> "qa_step(qa_state *st" in p.read_text()
    True
    """
    p = Path(path)
    if p.suffix.lower() != ".h":
        msg = f"the add-on loop is written as a C header; got {str(p)!r}; pass FILE.h"
        raise ParameterError(msg)
    return atomic_write_text(p, fw.c_source())
