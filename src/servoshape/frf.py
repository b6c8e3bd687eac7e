"""Measured frequency responses (FRF) to modal plant files.

:func:`read_frf` reads a dynamic-signal-analyser table (CSV), :func:`fit_frf`
fits a modal model to it and returns an :class:`FRFFit`, whose
:meth:`FRFFit.write_plant_file` writes a plant file that
:func:`servoshape.load_plant_file` and ``servoshape plant show`` accept.

**CSV format.**  A header line, then one row per frequency; ``#`` lines and
blank lines are skipped; fields are separated by ``,`` (or ``;`` or tabs, as
the header is).  Columns (case-insensitive):

* ``freq_hz`` (or ``freq``, ``frequency``, ``frequency_hz``): Hz, > 0,
  strictly increasing within each drive;
* the response, exactly one of ``mag_db, phase_deg`` / ``mag, phase_deg``
  (linear magnitude, > 0) / ``re, im``, or ``phase_rad`` (radians) in place
  of ``phase_deg``; a ``phase_deg`` column whose values all lie within
  +-pi (over more than 1 rad) is refused as radians under a degrees header,
  a ``phase_rad`` column spanning more than 10 turns as degrees;
* optional ``variant``: a label per row; each label is one drive and becomes
  one variant of the plant (the first label met is the nominal, variant 0);
* optional ``coherence`` (read and ignored).

**Model** of each drive, ``s = j 2 pi f``::

    H(s) = exp(-s tau) * [ c2/s^2 + c1/s + sum_i (b_i s + k_i)/(s^2 + 2 z_i w_i s + w_i^2) ]

The rigid-body terms ``c2/s^2 + c1/s`` are optional (``rigid_body``).  The
plant file holds it as ``gain`` and modes ``freq = w_i / 2 pi``, ``zeta = z_i``,
``residue = k_i / gain``, ``residue_s = b_i / gain`` (the rigid body is the mode
at ``freq = 0``), and ``delay = tau``.

**Algorithm** (pole-residue forms only, no polynomials): relaxed vector
fitting (Gustavsen 2006) of the delay-compensated response with
complex-conjugate pole pairs, the rigid-body double pole at ``s = 0`` kept
fixed and the weight ``1/|H|`` (relative error, i.e. dB and degrees); pairs
are added one at a time where the weighted error peaks ("greedy" starting
poles), from delays one sample apart, each trace tracking its delay by
Gauss-Newton.  The order (``order="auto"``) is the lowest Bayesian
information criterion of the weighted residual among lightly damped fits.
Finally Levenberg-Marquardt refines every parameter (``w, z, k, c2, tau``,
and ``b, c1`` if the BIC asks for them) on the same weighted error with an
analytic Jacobian; that Jacobian at the optimum gives each parameter's
standard uncertainty (:class:`FitUncertainty`), and several drives give the
line's spread (:class:`LineSpread`), which the plant file's
``[uncertainty]`` section holds.

**Checks.**  Units the data can reveal (a ``phase_deg`` column in radians and
the reverse, a frequency column in kHz or rad/s, a linear magnitude under
``mag_db``) are refused naming the file, column and line; a fit whose error
is far above the noise estimated from the data is refused unless
``accept_poor_fit``.  The measurements behind these choices are in
``benchmarks/fit.py`` and ``docs/own-plant.md``.
"""

from __future__ import annotations

__all__ = [
    "FRF",
    "FRFFit",
    "FRFVariantFit",
    "FitUncertainty",
    "LineSpread",
    "fit_frf",
    "read_frf",
]

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import scipy.linalg as sla
import scipy.optimize as so

from ._blas import one_blas_thread
from ._io import dataclass_to_dict
from .budget import check_samples
from .errors import ConfigError, ParameterError, check_positive
from .lti import ContinuousModel, Mode, modal_sum

if TYPE_CHECKING:
    from .plants.uncertainty import UncertaintySet

Array = np.ndarray

_FREQ_NAMES = ("freq_hz", "freq", "frequency", "frequency_hz")
_RESPONSE_SETS = (
    ("mag_db", "phase_deg"),
    ("mag", "phase_deg"),
    ("mag_db", "phase_rad"),
    ("mag", "phase_rad"),
    ("re", "im"),
)
_RESPONSE_HELP = "mag_db,phase_deg or mag,phase_deg (or phase_rad for radians) or re,im"
_IGNORED = ("coherence",)
_MIN_POINTS = 8
_SEARCH_POINTS = 700
_ZETA_AUTO = 0.5
_TRACK_BELOW = 0.25
_KHZ_RATIO = 100.0
_MAX_DB = 400.0
_MAX_RAD_SPAN = 20 * math.pi
_ABOVE_NYQUIST = 5.0
MAX_ORDER = 16


# ---------------------------------------------------------------- reading


@dataclass(frozen=True)
class FRF:
    """One measured frequency response (one drive).

    Parameters
    ----------
    freq : ndarray, shape (n,)
        Frequencies in Hz, > 0, strictly increasing.
    response : ndarray of complex, shape (n,)
        Output/input response at ``freq`` (plant units, e.g. track/A).
    label : str
        The drive's label (the CSV ``variant`` value, or ``"nominal"``).
    source : str
        Where it came from (file name), used in error messages.

    Examples
    --------
    >>> f = np.array([10.0, 20.0])
    >>> FRF(f, 1 / (2j * np.pi * f) ** 2).response.shape
    (2,)
    """

    freq: Array
    response: Array
    label: str = "nominal"
    source: str = "FRF"
    lines: tuple[int, ...] = ()
    freq_column: str = "freq"

    def where(self, i: int | None = None) -> str:
        """``"file (variant 'x')"``, with ``", line L"`` of point ``i`` when read from a file."""
        out = self.source + ("" if self.label == "nominal" else f" (variant {self.label!r})")
        if i is not None and self.lines:
            out += f", {self.at(i)}"
        return out

    def at(self, i: int) -> str:
        """``"line L"`` of point ``i`` in its file, or ``"point i"``."""
        return f"line {self.lines[i]}" if self.lines else f"point {i}"

    def __post_init__(self) -> None:
        f = np.asarray(self.freq, dtype=float)
        h = np.asarray(self.response, dtype=complex)
        where = f"{self.source} ({self.label})"
        if f.ndim != 1 or h.shape != f.shape:
            msg = (
                f"{where}: freq and response must be 1-D of the same length, got shapes "
                f"{f.shape} and {h.shape}; pass one response value per frequency"
            )
            raise ParameterError(msg)
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(h))):
            msg = f"{where}: freq and response must be finite (no NaN or inf); remove those points"
            raise ParameterError(msg)
        if f.size and (f[0] <= 0 or np.any(np.diff(f) <= 0)):
            msg = (
                f"{where}: freq must be > 0 and strictly increasing, got {f[:3].tolist()}...; "
                "sort the points and remove duplicates"
            )
            raise ParameterError(msg)
        if np.any(h == 0):
            msg = f"{where}: response must be non-zero (its magnitude is the fit weight)"
            raise ParameterError(msg)
        object.__setattr__(self, "freq", f)
        object.__setattr__(self, "response", h)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`).

        ``response`` as ``{"re", "im"}`` per point.
        """
        return dataclass_to_dict(self)


def _decode(raw: bytes, label: str) -> str:
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        msg = (
            f"{label}: line {line}: not valid UTF-8 (byte 0x{raw[exc.start]:02x}); "
            "save the file as UTF-8"
        )
        raise ConfigError(msg) from exc
    return text.removeprefix("\ufeff")


def _split(line: str, sep: str | None) -> list[str]:
    return [x.strip() for x in (line.split(sep) if sep else line.split())]


def _columns(names: list[str], label: str, line: int) -> tuple[int, tuple[str, str], int | None]:
    seen: dict[str, int] = {}
    for j, n in enumerate(names):
        if n in seen:
            msg = f"{label}: line {line}: column {n!r} appears twice; give each column once"
            raise ConfigError(msg)
        seen[n] = j
    allowed = {*_FREQ_NAMES, "variant", *_IGNORED, *(c for pair in _RESPONSE_SETS for c in pair)}
    for n in names:
        if n not in allowed:
            msg = (
                f"{label}: line {line}: unknown column {n!r}; the columns are freq_hz, then "
                f"{_RESPONSE_HELP}, optional variant and coherence"
            )
            raise ConfigError(msg)
    freq = [n for n in names if n in _FREQ_NAMES]
    if len(freq) != 1:
        what = "no frequency column" if not freq else f"several frequency columns {freq}"
        msg = f"{label}: line {line}: {what}; give exactly one column named freq_hz"
        raise ConfigError(msg)
    present = [pair for pair in _RESPONSE_SETS if all(c in seen for c in pair)]
    partial = list(dict.fromkeys(c for pair in _RESPONSE_SETS for c in pair if c in seen))
    used = {c for pair in present for c in pair}
    if len(present) != 1 or set(partial) != used:
        got = ", ".join(names)
        kind = "ambiguous" if len(present) > 1 or (present and set(partial) != used) else "missing"
        msg = (
            f"{label}: line {line}: {kind} response columns (header: {got}); give exactly "
            f"one of {_RESPONSE_HELP}"
        )
        raise ConfigError(msg)
    pair = present[0]
    return seen[freq[0]], pair, seen.get("variant")


def read_frf(path: str | os.PathLike[str]) -> tuple[FRF, ...]:
    """Read a measured FRF table (CSV, format in the module docstring).

    Parameters
    ----------
    path : str or path-like
        The CSV file.

    Returns
    -------
    tuple of FRF
        One per drive (``variant`` label) in order of first appearance; one
        ``"nominal"`` FRF if there is no ``variant`` column.

    Raises
    ------
    ConfigError
        One line naming the file and the line or column: not UTF-8, empty,
        missing or ambiguous columns, a row with the wrong number of fields,
        a value that is not a number, NaN or inf, a negative or zero ``mag``,
        a frequency <= 0, not increasing or duplicated, a ``phase_deg``
        column that holds radians (every value within +-pi).

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "frf.csv"
    >>> _ = p.write_text("# demo\\nfreq_hz,re,im\\n10,-2.5e-4,0\\n20,-6.3e-5,0\\n")
    >>> (frf,) = read_frf(p)
    >>> frf.freq.tolist(), frf.label
    ([10.0, 20.0], 'nominal')
    """
    p = Path(path)
    label = str(p)
    if not p.is_file():
        msg = f"{label}: file does not exist; pass the path of an FRF .csv file"
        raise ConfigError(msg)
    check_samples("FRF", p.stat().st_size / 4, what="FRF file characters/4")
    text = _decode(p.read_bytes(), label)
    rows: list[tuple[int, str]] = []
    for i, raw_line in enumerate(text.splitlines(), start=1):
        s = raw_line.strip()
        if s and not s.startswith("#"):
            rows.append((i, s))
    if not rows:
        msg = (
            f"{label}: empty file (no header and no data); write a header freq_hz,mag_db,phase_deg"
        )
        raise ConfigError(msg)
    head_line, head = rows[0]
    sep = next((c for c in (",", ";", "\t") if c in head), None)
    names = [n.lower() for n in _split(head, sep)]
    jf, (ja_name, jb_name), jv = _columns(names, label, head_line)
    ja, jb = names.index(ja_name), names.index(jb_name)
    if len(rows) == 1:
        msg = f"{label}: line {head_line}: a header but no data rows; add one row per frequency"
        raise ConfigError(msg)
    groups: dict[str, tuple[list[float], list[complex], list[int]]] = {}
    phases: list[tuple[float, int]] = []
    for line, s in rows[1:]:
        fields = _split(s, sep)
        if len(fields) != len(names):
            msg = (
                f"{label}: line {line}: {len(fields)} fields but the header has {len(names)} "
                f"({', '.join(names)})"
            )
            raise ConfigError(msg)

        def num(j: int, line: int = line, fields: list[str] = fields) -> float:
            try:
                v = float(fields[j])
            except ValueError:
                msg = f"{label}: line {line}, column {names[j]}: not a number, got {fields[j]!r}"
                raise ConfigError(msg) from None
            if not math.isfinite(v):
                msg = (
                    f"{label}: line {line}, column {names[j]}: must be finite (no NaN or inf), "
                    f"got {fields[j]!r}; remove or re-measure the point"
                )
                raise ConfigError(msg)
            return v

        f, a, b = num(jf), num(ja), num(jb)
        if f <= 0:
            msg = f"{label}: line {line}, column {names[jf]}: must be > 0 Hz, got {f!r}"
            raise ConfigError(msg)
        if ja_name == "mag" and a <= 0:
            msg = (
                f"{label}: line {line}, column mag: a linear magnitude must be > 0, got {a!r}; "
                "use mag_db for decibels or re,im for signed values"
            )
            raise ConfigError(msg)
        if ja_name == "mag_db" and abs(a) > _MAX_DB:
            msg = (
                f"{label}: line {line}, column mag_db: {a!r} dB is not a decibel value "
                f"(|mag_db| <= {_MAX_DB:g}); a linear magnitude goes in a column named mag"
            )
            raise ConfigError(msg)
        if ja_name in ("mag_db", "mag"):
            phase = math.radians(b) if jb_name == "phase_deg" else b
            phases.append((b, line))
            mag = 10 ** (a / 20) if ja_name == "mag_db" else a
            h = mag * complex(math.cos(phase), math.sin(phase))
        else:
            h = complex(a, b)
            if h == 0:
                msg = f"{label}: line {line}, columns re,im: the response is 0; remove the point"
                raise ConfigError(msg)
        key = "nominal" if jv is None else fields[jv]
        fs, hs, ls = groups.setdefault(key, ([], [], []))
        if fs and f <= fs[-1]:
            what = "duplicated" if f == fs[-1] else "not increasing"
            msg = (
                f"{label}: line {line}, column {names[jf]}: frequency {f!r} is {what} "
                f"(previous {fs[-1]!r} on line {ls[-1]}"
                + ("" if jv is None else f", variant {key!r}")
                + "); sort by frequency and remove duplicates"
            )
            raise ConfigError(msg)
        fs.append(f)
        hs.append(h)
        ls.append(line)
    if jb_name == "phase_deg":
        _check_degrees(label, phases)
    elif jb_name == "phase_rad":
        _check_radians(label, phases)
    return tuple(
        FRF(np.array(fs), np.array(hs), key, label, tuple(ls), names[jf])
        for key, (fs, hs, ls) in groups.items()
    )


def _check_radians(label: str, phases: list[tuple[float, int]]) -> None:
    """Refuse a ``phase_rad`` column spanning more than 10 turns: degrees under a radians header."""
    if len(phases) < _MIN_POINTS:
        return
    vals = np.array([p for p, _ in phases])
    lo, hi = float(np.min(vals)), float(np.max(vals))
    if hi - lo > _MAX_RAD_SPAN:
        first, last = phases[0][1], phases[-1][1]
        msg = (
            f"{label}: column phase_rad (lines {first}-{last}): the values span {hi - lo:.4g} "
            f"rad ({lo:.4g} .. {hi:.4g}), more than 10 turns, which is degrees, not radians; "
            "name the column phase_deg, or convert it to radians (x pi/180)"
        )
        raise ConfigError(msg)


def _check_degrees(label: str, phases: list[tuple[float, int]]) -> None:
    """Refuse a ``phase_deg`` column that spans only +-pi: radians under a degrees header."""
    if len(phases) < _MIN_POINTS:
        return
    vals = np.array([p for p, _ in phases])
    lo, hi = float(np.min(vals)), float(np.max(vals))
    if max(abs(lo), abs(hi)) <= math.pi * (1 + 1e-6) and hi - lo > 1.0:
        first, last = phases[0][1], phases[-1][1]
        msg = (
            f"{label}: column phase_deg (lines {first}-{last}): every value lies within "
            f"+-pi ({lo:.4g} .. {hi:.4g}), which is radians, not degrees; name the column "
            "phase_rad, or convert it to degrees (x 180/pi)"
        )
        raise ConfigError(msg)


# ---------------------------------------------------------------- the modal model


@dataclass(frozen=True)
class _Modal:
    """Resonances ``(w, z, b, k)`` (rad/s), rigid body ``c2/s^2 + c1/s``, delay (s)."""

    w: Array
    z: Array
    b: Array
    k: Array
    c2: float
    c1: float
    tau: float
    rigid: bool

    def response(self, s: Array) -> Array:
        h = np.zeros(s.shape, dtype=complex)
        if self.rigid:
            h += self.c2 / s**2 + self.c1 / s
        for w, z, b, k in zip(self.w, self.z, self.b, self.k, strict=True):
            h += (b * s + k) / (s * s + 2 * z * w * s + w * w)
        return np.asarray(h * np.exp(-s * self.tau))

    def with_tau(self, tau: float) -> _Modal:
        return _Modal(self.w, self.z, self.b, self.k, self.c2, self.c1, tau, self.rigid)


def _basis(s: Array, poles: Array) -> Array:
    """Real-coefficient partial-fraction basis (pairs given once, Im > 0).

    A real pole ``a`` gives ``1/(s-a)``; a pair ``a, a*`` gives
    ``1/(s-a) + 1/(s-a*)`` and ``j/(s-a) - j/(s-a*)``.
    """
    cols = []
    for a in poles:
        if a.imag == 0.0:
            cols.append(1.0 / (s - a.real))
        else:
            p, q = 1.0 / (s - a), 1.0 / (s - np.conj(a))
            cols.append(p + q)
            cols.append(1j * p - 1j * q)
    return np.stack(cols, axis=1) if cols else np.zeros((s.size, 0), dtype=complex)


def _realize(poles: Array) -> tuple[Array, Array]:
    """Real block-diagonal ``(A, b)`` with ``c^T (sI - A)^-1 b`` equal to the basis sum."""
    n = sum(1 if a.imag == 0.0 else 2 for a in poles)
    A = np.zeros((n, n))
    b = np.zeros(n)
    i = 0
    for a in poles:
        if a.imag == 0.0:
            A[i, i] = a.real
            b[i] = 1.0
            i += 1
        else:
            A[i : i + 2, i : i + 2] = [[a.real, a.imag], [-a.imag, a.real]]
            b[i] = 2.0
            i += 2
    return A, b


def _ri(M: Array) -> Array:
    return np.concatenate([M.real, M.imag], axis=0)


def _lstsq(M: Array, y: Array) -> Array:
    """Column-scaled least squares by the normal equations (small column count)."""
    scale = np.linalg.norm(M, axis=0)
    scale[scale == 0.0] = 1.0
    Ms = M / scale
    G = Ms.T @ Ms
    G[np.diag_indices_from(G)] *= 1.0 + 1e-12
    try:
        x = sla.cho_solve(sla.cho_factor(G, check_finite=False), Ms.T @ y, check_finite=False)
    except np.linalg.LinAlgError:
        x = np.linalg.lstsq(Ms, y, rcond=None)[0]
    return np.asarray(x / scale)


def _fixed_cols(s: Array, rigid: bool) -> Array:
    if not rigid:
        return np.zeros((s.size, 0), dtype=complex)
    return np.stack([1.0 / s**2, 1.0 / s], axis=1)


def _tidy(new: Array, wmin: float) -> Array:
    """Stable poles, pairs once (Im > 0); real poles kept in pairs (an odd one made complex)."""
    new = np.where(new.real > 0, -new.real + 1j * new.imag, new)
    tol = 1e-9 * np.maximum(np.abs(new), wmin)
    real = np.sort(new[np.abs(new.imag) <= tol].real)
    real = np.minimum(real, -1e-3 * wmin)
    out = list(new[new.imag > tol])
    if real.size % 2:
        a = float(real[-1])
        real = real[:-1]
        out.append(complex(a, 0.05 * abs(a)))
    out += [complex(r, 0.0) for r in real]
    return np.array(out, dtype=complex)


def _vector_fit(
    s: Array, h: Array, weight: Array, poles: Array, *, rigid: bool, iterations: int
) -> Array:
    """Relocate ``poles`` by relaxed vector fitting of ``h``; the rigid double pole stays."""
    if poles.size == 0:
        return poles
    wmin = float(np.min(np.abs(s)))
    fixed = _fixed_cols(s, rigid)
    n_s = s.size
    lam = float(np.linalg.norm(weight * h)) / n_s
    for _ in range(iterations):
        phi = _basis(s, poles)
        nn = phi.shape[1] + fixed.shape[1]
        wcol = weight[:, None]
        # sum c phi + fixed - h (sum ct phi + d) = 0, relaxed: d free with Re sum sigma = n_s
        M = np.concatenate(
            [wcol * phi, wcol * fixed, -(wcol * h[:, None]) * phi, -(weight * h)[:, None]], axis=1
        )
        rel = np.zeros(M.shape[1])
        rel[nn:] = np.concatenate([np.sum(phi, axis=0).real, [n_s]])
        A = np.vstack([_ri(M), lam * rel[None, :]])
        y = np.zeros(A.shape[0])
        y[-1] = lam * n_s
        x = _lstsq(A, y)
        ct, d = x[nn:-1], float(x[-1])
        if abs(d) < 1e-8:
            d = math.copysign(1e-8, d)
        Ar, br = _realize(poles)
        new = _tidy(np.linalg.eigvals(Ar - np.outer(br, ct) / d), wmin)
        same = new.size == poles.size and bool(
            np.all(np.abs(np.sort_complex(new) - np.sort_complex(poles)) <= 1e-7 * np.abs(new))
        )
        poles = new
        if same:
            break
    return poles


def _residues(s: Array, h: Array, weight: Array, poles: Array, *, rigid: bool) -> _Modal:
    """Least-squares residues for fixed poles; the modal model (delay 0)."""
    phi = np.concatenate([_basis(s, poles), _fixed_cols(s, rigid)], axis=1)
    if phi.shape[1] == 0:
        z0 = np.zeros(0)
        return _Modal(z0, z0, z0, z0, 0.0, 0.0, 0.0, rigid)
    x = _lstsq(_ri(phi * weight[:, None]), _ri((weight * h)[:, None])[:, 0])
    ws: list[float] = []
    zs: list[float] = []
    bs: list[float] = []
    ks: list[float] = []
    reals: list[tuple[float, float]] = []
    i = 0
    for a in poles:
        if a.imag == 0.0:
            reals.append((a.real, float(x[i])))
            i += 1
            continue
        r = complex(x[i], x[i + 1])
        i += 2
        w = abs(a)
        ws.append(w)
        zs.append(-a.real / w)
        # r/(s-a) + r*/(s-a*) = (2 Re(r) s - 2 Re(r a*)) / (s^2 - 2 Re(a) s + |a|^2)
        bs.append(2 * r.real)
        ks.append(-2 * (r * a.conjugate()).real)
    for j in range(0, len(reals) - 1, 2):
        (p1, r1), (p2, r2) = reals[j], reals[j + 1]
        w = math.sqrt(p1 * p2)
        ws.append(w)
        zs.append(-(p1 + p2) / (2 * w))
        bs.append(r1 + r2)
        ks.append(-(r1 * p2 + r2 * p1))
    c2, c1 = (float(x[i]), float(x[i + 1])) if rigid else (0.0, 0.0)
    o = np.argsort(ws)
    arr = [np.asarray(v, dtype=float)[o] for v in (ws, zs, bs, ks)]
    return _Modal(arr[0], arr[1], arr[2], arr[3], c2, c1, 0.0, rigid)


def _wrms(s: Array, h: Array, weight: Array, m: _Modal) -> float:
    e = weight * (m.response(s) - h)
    return float(np.sqrt(np.mean(np.abs(e) ** 2)))


def _smooth(e: Array, width: int = 5) -> Array:
    if e.size <= width:
        return e
    return np.convolve(e, np.ones(width) / width, mode="same")


def _bic(n_points: int, n_params: int, wrms: float, floor: float) -> float:
    """BIC of a fit with ``2 n_points`` real residuals of RMS ``wrms`` (floored)."""
    return 2 * n_points * math.log(wrms**2 + floor**2) + n_params * math.log(2 * n_points)


def _n_params(n_pairs: int, rigid: bool) -> int:
    return 4 * n_pairs + (2 if rigid else 0) + 1


@dataclass(frozen=True)
class _Step:
    model: _Modal
    poles: Array
    wrms: float
    bic: float


def _greedy(
    s: Array,
    h: Array,
    weight: Array,
    tau: float,
    *,
    rigid: bool,
    n_max: int,
    auto: bool,
    floor: float,
    iterations: int = 4,
    ref: Sequence[float] = (),
    track: float = 0.0,
) -> list[_Step]:
    """VF fits with 0, 1, ... pairs, each new pair started where the weighted error peaks.

    With ``auto``, stops two steps after the BIC stopped improving; stops early
    too when the error is over twice ``ref[n]`` (another delay's trace) from 3 pairs on.
    With ``track > 0``, the delay follows the fit within ``tau +- track``: after
    each step, Gauss-Newton updates of ``tau`` alternate with the (linear) residues.
    """
    lo, hi = max(0.0, tau - track), tau + track
    hd = h * np.exp(s * tau)
    w_abs = np.abs(s)
    poles = np.zeros(0, dtype=complex)
    steps: list[_Step] = []
    best = math.inf
    since = 0
    for n in range(n_max + 1):
        poles = _vector_fit(s, hd, weight, poles, rigid=rigid, iterations=iterations)
        m = _residues(s, hd, weight, poles, rigid=rigid).with_tau(tau)
        if track and _wrms(s, h, weight, m) < _TRACK_BELOW:
            # only once the model is close: Gauss-Newton on a poor model runs off
            for _ in range(3):
                hm = m.response(s)
                r = weight * (hm - h)
                J = -s * hm * weight
                tau = tau - float(np.vdot(J, r).real / np.vdot(J, J).real)
                tau = min(max(tau, lo), hi)
                hd = h * np.exp(s * tau)
                m = _residues(s, hd, weight, poles, rigid=rigid).with_tau(tau)
        e = _wrms(s, h, weight, m)
        bic = _bic(s.size, _n_params(m.w.size, rigid), e, floor)
        steps.append(_Step(m, poles, e, bic))
        if n >= 3 and n < len(ref) and e > 2.0 * ref[n]:
            break
        if auto:
            if bic < best - 1e-9:
                best, since = bic, 0
            else:
                since += 1
                if since >= 2:
                    break
        if n == n_max:
            break
        err = np.abs(weight * (m.response(s) - h))
        k = int(np.argmax(_smooth(err)))
        wk = float(w_abs[k])
        poles = np.concatenate([poles, [complex(-0.02 * wk, wk)]])
    return steps


def _below(step: _Step, nyq: float) -> bool:
    return bool(np.all(step.model.w < 2 * math.pi * nyq))


def _candidates(steps: Sequence[_Step], nyq: float, limit: int | None = None) -> list[int]:
    """Steps order auto may pick: modes below Nyquist, preferably all underdamped.

    A heavily damped pair (``zeta >= 0.5``, or two real poles) is how vector
    fitting absorbs a delay error, so steps without one are preferred when
    there are any.
    """
    idx = [i for i in range(len(steps)) if limit is None or i <= limit]
    below = [i for i in idx if _below(steps[i], nyq)]
    under = [i for i in below if np.all(steps[i].model.z < _ZETA_AUTO)]
    return under or below or idx[:1] or [0]


def _pack(m: _Modal, fit_delay: bool, free_b: bool) -> Array:
    parts = [np.log(m.w), np.log(np.maximum(m.z, 1e-6))]
    parts += [m.b, m.k] if free_b else [m.k]
    if m.rigid:
        parts.append(np.array([m.c2, m.c1]) if free_b else np.array([m.c2]))
    if fit_delay:
        parts.append(np.array([m.tau]))
    return np.concatenate(parts)


def _unpack(x: Array, n: int, rigid: bool, fit_delay: bool, free_b: bool, tau: float) -> _Modal:
    w, z = np.exp(x[:n]), np.exp(x[n : 2 * n])
    if free_b:
        b, k = x[2 * n : 3 * n], x[3 * n : 4 * n]
        i = 4 * n
    else:
        b, k = np.zeros(n), x[2 * n : 3 * n]
        i = 3 * n
    c2 = c1 = 0.0
    if rigid:
        c2 = float(x[i])
        if free_b:
            c1 = float(x[i + 1])
        i += 2 if free_b else 1
    t = float(x[i]) if fit_delay else tau
    return _Modal(w, z, b, k, c2, c1, t, rigid)


def _real_residues(s: Array, h: Array, weight: Array, m: _Modal) -> _Modal:
    """Residues ``k`` (and ``c2``) with ``b = c1 = 0`` for the poles of ``m`` (linear LS)."""
    hd = h * np.exp(s * m.tau)
    den = s[:, None] ** 2 + 2 * (m.z * m.w)[None, :] * s[:, None] + (m.w**2)[None, :]
    cols = [1.0 / den] + ([(1.0 / s**2)[:, None]] if m.rigid else [])
    M = np.concatenate(cols, axis=1) * weight[:, None]
    if M.shape[1] == 0:
        return m
    x = _lstsq(_ri(M), _ri((weight * hd)[:, None])[:, 0])
    n = m.w.size
    c2 = float(x[n]) if m.rigid else 0.0
    return _Modal(m.w, m.z, np.zeros(n), x[:n], c2, 0.0, m.tau, m.rigid)


def _polish(
    s: Array,
    h: Array,
    weight: Array,
    start: _Modal,
    *,
    fit_delay: bool,
    free_b: bool = True,
    max_nfev: int = 60,
) -> tuple[_Modal, int]:
    """Levenberg-Marquardt on the modal parameters (and the delay); analytic Jacobian.

    With ``free_b=False`` the numerators are constants (``b = c1 = 0``, the
    usual mechanical modal form) and ``start`` is re-solved to that form first.
    """
    n = start.w.size
    if not free_b:
        start = _real_residues(s, h, weight, start)
    fun, jac = _problem(s, h, weight, start, fit_delay=fit_delay, free_b=free_b)
    x0 = _pack(start, fit_delay, free_b)
    if x0.size == 0:
        return start, 0
    # a trial step on bad data may overflow (exp of a huge log w): the step is rejected
    # and the result is checked for finiteness below
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        res = so.least_squares(
            fun, x0, jac=jac, method="lm", x_scale="jac", max_nfev=max_nfev, xtol=1e-10, ftol=1e-10
        )
    out = _unpack(res.x, n, start.rigid, fit_delay, free_b, start.tau)
    if not np.all(np.isfinite(res.x)) or _wrms(s, h, weight, out) > _wrms(s, h, weight, start):
        return start, int(res.nfev)
    return out, int(res.nfev)


def _problem(
    s: Array, h: Array, weight: Array, start: _Modal, *, fit_delay: bool, free_b: bool
) -> tuple[Any, Any]:
    """Weighted residual ``[Re; Im] weight (H_model - H)`` and its analytic Jacobian in ``x``.

    ``x`` is :func:`_pack`'s vector (``log w, log z, [b], k, c2, [c1], [tau]``).
    """
    n = start.w.size
    wh = weight * h
    sc = s[:, None]

    def pieces(x: Array) -> tuple[_Modal, Array, Array, Array, Array]:
        m = _unpack(x, n, start.rigid, fit_delay, free_b, start.tau)
        e = np.exp(-s * m.tau)
        den = sc**2 + 2 * (m.z * m.w)[None, :] * sc + (m.w**2)[None, :]
        num = m.b[None, :] * sc + m.k[None, :]
        core = np.sum(num / den, axis=1)
        if m.rigid:
            core = core + m.c2 / s**2 + m.c1 / s
        return m, e, den, num, core

    def fun(x: Array) -> Array:
        _, e, _, _, core = pieces(x)
        r = weight * core * e - wh
        return np.concatenate([r.real, r.imag])

    def jac(x: Array) -> Array:
        m, e, den, num, core = pieces(x)
        we = (weight * e)[:, None]
        q = we * num / den**2
        cols = [
            -q * (2 * m.z[None, :] * sc + 2 * m.w[None, :]) * m.w[None, :],  # d/d log w
            -q * (2 * m.w[None, :] * sc) * m.z[None, :],  # d/d log z
        ]
        if free_b:
            cols.append(we * sc / den)  # d/d b
        cols.append(we / den)  # d/d k
        if m.rigid:
            cols.append(we * (1.0 / s**2)[:, None])
            if free_b:
                cols.append(we * (1.0 / s)[:, None])
        if fit_delay:
            cols.append((-s * weight * core * e)[:, None])
        J = np.concatenate(cols, axis=1)
        return np.concatenate([J.real, J.imag], axis=0)

    return fun, jac


def _polish_both(
    s: Array, h: Array, weight: Array, start: _Modal, *, fit_delay: bool, mode: bool | None
) -> tuple[_Modal, int]:
    """LM with constant numerators, with free ``b s + k`` ones, or both (BIC decides)."""
    if mode is not None:
        return _polish(s, h, weight, start, fit_delay=fit_delay, free_b=mode)
    m0, n0 = _polish(s, h, weight, start, fit_delay=fit_delay, free_b=False)
    m1, n1 = _polish(s, h, weight, start, fit_delay=fit_delay, free_b=True)
    extra = m1.w.size + (1 if m1.rigid else 0)
    n = s.size
    b0 = 2 * n * math.log(_wrms(s, h, weight, m0) ** 2 + 1e-300)
    b1 = 2 * n * math.log(_wrms(s, h, weight, m1) ** 2 + 1e-300) + extra * math.log(2 * n)
    return (m1 if b1 < b0 else m0), n0 + n1


def _noise_floor(h: Array) -> float:
    """Relative complex noise level from second differences along frequency (median, robust)."""
    if h.size < 5:
        return 0.0
    d2 = (h[:-2] - 2 * h[1:-1] + h[2:]) / np.abs(h[1:-1])
    return float(math.sqrt(float(np.median(np.abs(d2) ** 2)) / (6 * math.log(2.0))))


def _has_rigid_body(f: Array, h: Array) -> bool:
    """A log-log magnitude slope steeper than -20 dB/decade over the lowest band means 1/s^2."""
    n = max(5, f.size // 10)
    lf, lh = np.log10(f[:n]), np.log10(np.abs(h[:n]))
    if np.ptp(lf) <= 0:
        return False
    slope = float(np.polyfit(lf, lh, 1)[0])
    return slope < -1.0


def _table(m: _Modal, pick: int | None = None) -> tuple[float, list[Mode], int | None]:
    """The plant file's ``gain`` and modes of ``m``; ``pick``: the mode whose ``|k|`` is the gain.

    The gain is the rigid body's ``c2`` if there is one, else the largest
    ``|k_i|`` (mode ``pick``, found here unless given).
    """
    if m.rigid and m.c2 != 0.0:
        gain, pick = float(m.c2), None
    elif m.k.size and np.max(np.abs(m.k)) > 0:
        pick = int(np.argmax(np.abs(m.k))) if pick is None else pick
        gain = float(abs(m.k[pick]))
    else:
        gain, pick = 1.0, None
    modes: list[Mode] = []
    if m.rigid:
        modes.append(Mode(0.0, 0.0, float(m.c2 / gain), float(m.c1 / gain)))
    for w, z, b, k in zip(m.w, m.z, m.b, m.k, strict=True):
        modes.append(Mode(float(w / (2 * math.pi)), float(z), float(k / gain), float(b / gain)))
    return gain, modes, pick


def _table_vector(m: _Modal, pick: int | None) -> Array:
    gain, modes, _ = _table(m, pick)
    vals = [v for md in modes for v in (md.freq, md.zeta, md.residue, md.residue_s)]
    return np.array([*vals, gain, m.tau])


_COND_LIMIT = 1e8
_POOR_RATIO = 3.0
_POOR_FLOOR = 0.02
_POOR_CEILING = 0.25


def _uncertainty(
    s: Array,
    h: Array,
    weight: Array,
    model: _Modal,
    *,
    fit_delay: bool,
    free_b: bool,
    noise: float,
    optimum: bool = True,
) -> FitUncertainty:
    """Standard uncertainties from the Jacobian at the optimum: ``cov = s^2 (J^T J)^-1``.

    ``s^2`` is the residual variance per real component (``|r|^2 / (2N - p)``);
    the covariance of ``x`` (:func:`_pack`) is mapped to the plant file's
    parameters (Hz, zeta, residues relative to the gain, gain, delay) by the
    Jacobian of that map (central differences).  The result is marked
    unreliable, with the reason, when the column-scaled Jacobian's condition
    number exceeds ``_COND_LIMIT`` (parameters not identifiable from the
    data) or the residual is far above the noise estimated from the data
    (model error, which the formula does not cover).
    """
    fun, jac = _problem(s, h, weight, model, fit_delay=fit_delay, free_b=free_b)
    x = _pack(model, fit_delay, free_b)
    n_modes = model.w.size
    _, table, pick = _table(model)
    keys = ("freq", "zeta", "residue", "residue_s")
    names = (*(f"modes[{i}].{k}" for i in range(len(table)) for k in keys), "gain", "delay")
    r = fun(x)
    J = jac(x)
    dof = int(r.size - x.size)
    s2 = float(r @ r) / dof if dof > 0 else 0.0
    d = np.linalg.norm(J, axis=0)
    d[d == 0.0] = 1.0
    _u, sv, vt = np.linalg.svd(J / d, full_matrices=False)
    cond = float(sv[0] / sv[-1]) if sv.size and sv[-1] > 0 else math.inf
    inv = np.where(sv > 0, 1.0 / np.maximum(sv, 1e-300) ** 2, 0.0)
    cov_x = (vt.T * inv) @ vt / np.outer(d, d) * s2

    # the map x -> table parameters, by central differences
    def g(xx: Array) -> Array:
        return _table_vector(_unpack(xx, n_modes, model.rigid, fit_delay, free_b, model.tau), pick)

    G = np.zeros((len(names), x.size))
    for j in range(x.size):
        step = 1e-6 * abs(x[j]) if x[j] != 0 else 1e-6
        e = np.zeros_like(x)
        e[j] = step
        G[:, j] = (g(x + e) - g(x - e)) / (2 * step)
    cov = G @ cov_x @ G.T
    sig = np.sqrt(np.maximum(np.diag(cov), 0.0))
    notes = []
    if not cond < _COND_LIMIT:
        notes.append(
            f"the Jacobian is ill conditioned (cond {cond:.3g} >= {_COND_LIMIT:g}): some "
            "parameters trade against each other and are not identifiable from the data"
        )
    wrms = _wrms(s, h, weight, model)
    if noise > 0 and wrms > _POOR_RATIO * noise:
        notes.append(
            f"the residual ({wrms:.3g}) is {wrms / noise:.3g}x the noise estimated from the "
            "data: model error, not noise; the sigmas understate the uncertainty"
        )
    if dof <= 0:
        notes.append(f"{r.size} residuals for {x.size} parameters: no degrees of freedom")
    if not optimum:
        notes.append("the model is not a least-squares optimum (refine=False: VF only)")
    sig4 = sig[:-2].reshape(len(table), 4)
    return FitUncertainty(
        modes=tuple(Mode(*(float(v) for v in row)) for row in sig4),
        gain=float(sig[-2]),
        delay=float(sig[-1]) if fit_delay else 0.0,
        sigma_residual=math.sqrt(s2),
        dof=dof,
        cond=cond,
        reliable=not notes,
        note="; ".join(notes) or "ok",
        names=names,
        covariance=cov,
    )


# ---------------------------------------------------------------- the result


@dataclass(frozen=True)
class FitUncertainty:
    """Standard uncertainties (1 sigma) of one drive's fitted parameters.

    From the Levenberg-Marquardt Jacobian at the optimum, ``cov = s^2
    (J^T J)^-1`` with ``s^2`` the residual variance, mapped to the plant
    file's parameters.  It assumes the residual is measurement noise
    (independent between points); ``reliable`` is False, and ``note`` says
    why, when the Jacobian is ill conditioned or the residual is far above
    the noise estimated from the data.

    Attributes
    ----------
    modes : tuple of Mode
        One per fitted mode (same order as the fit's ``modes``): ``freq`` in
        Hz, ``zeta``, ``residue`` and ``residue_s`` (relative to the gain)
        hold the sigmas of those parameters.
    gain : float
        Sigma of the overall gain (plant units).
    delay : float
        Sigma of the input delay, s (0 when the delay was held fixed).
    sigma_residual : float
        ``s``: RMS of the weighted residual per real component (dof corrected).
    dof : int
        Degrees of freedom ``2N - p``.
    cond : float
        Condition number of the column-scaled Jacobian.
    reliable : bool
        Whether the sigmas can be trusted (see ``note``).
    note : str
        ``"ok"`` or the reasons they cannot.
    names : tuple of str
        Parameter names of ``covariance`` (``modes[i].freq`` ... ``gain``, ``delay``).
    covariance : ndarray, shape (p, p)
        Their covariance.
    """

    modes: tuple[Mode, ...]
    gain: float
    delay: float
    sigma_residual: float
    dof: int
    cond: float
    reliable: bool
    note: str
    names: tuple[str, ...]
    covariance: Array = field(compare=False, repr=False)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready sigmas (no covariance)."""
        return {
            "modes": [
                {"freq": m.freq, "zeta": m.zeta, "residue": m.residue, "residue_s": m.residue_s}
                for m in self.modes
            ],
            "gain": self.gain,
            "delay": self.delay,
            "sigma_residual": self.sigma_residual,
            "dof": self.dof,
            "cond": self.cond,
            "reliable": self.reliable,
            "note": self.note,
        }


@dataclass(frozen=True)
class LineSpread:
    """The spread of several drives of one line: per parameter the mean and the std (ddof 1).

    Modes are matched by their place in the table (sorted by frequency); the
    drives must have the same number of modes.

    Attributes
    ----------
    n_drives : int
        Number of drives (>= 2).
    mean, std : tuple of Mode
        Per mode the mean and the sample standard deviation over the drives
        of ``freq`` (Hz), ``zeta``, ``residue``, ``residue_s``.
    gain_mean, gain_std, delay_mean, delay_std : float
        The same for the gain and the delay (s).
    """

    n_drives: int
    mean: tuple[Mode, ...]
    std: tuple[Mode, ...]
    gain_mean: float
    gain_std: float
    delay_mean: float
    delay_std: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready means and stds per mode."""

        def md(m: Mode) -> dict[str, float]:
            return {"freq": m.freq, "zeta": m.zeta, "residue": m.residue, "residue_s": m.residue_s}

        return {
            "n_drives": self.n_drives,
            "modes": [
                {"mean": md(a), "std": md(b)} for a, b in zip(self.mean, self.std, strict=True)
            ],
            "gain": {"mean": self.gain_mean, "std": self.gain_std},
            "delay": {"mean": self.delay_mean, "std": self.delay_std},
        }


def _line_spread(variants: Sequence[FRFVariantFit]) -> LineSpread | None:
    if len(variants) < 2:
        return None
    n = {len(v.modes) for v in variants}
    if len(n) != 1 or len({v.rigid_body for v in variants}) != 1:
        return None
    P = np.array(
        [[[m.freq, m.zeta, m.residue, m.residue_s] for m in v.modes] for v in variants]
    )  # (drives, modes, 4)
    mean, std = P.mean(axis=0), P.std(axis=0, ddof=1)
    g = np.array([v.gain for v in variants])
    dl = np.array([v.delay for v in variants])
    return LineSpread(
        n_drives=len(variants),
        mean=tuple(Mode(*(float(x) for x in row)) for row in mean),
        std=tuple(Mode(*(float(x) for x in row)) for row in std),
        gain_mean=float(g.mean()),
        gain_std=float(g.std(ddof=1)),
        delay_mean=float(dl.mean()),
        delay_std=float(dl.std(ddof=1)),
    )


@dataclass(frozen=True)
class FRFVariantFit:
    """The fit of one drive (one plant variant).

    Attributes
    ----------
    label : str
        The drive's label.
    gain : float
        Overall gain of the modal table (the rigid-body ``c2`` if there is a
        rigid body, else the largest ``|k_i|``).
    modes : tuple of Mode
        The modal table relative to ``gain``; the rigid body (``freq = 0``)
        first if present, then the resonances by frequency.
    delay : float
        Input delay, s.
    rigid_body : bool
        Whether the model has the rigid-body terms ``c2/s^2 + c1/s``.
    n_modes : int
        Number of resonances (second-order sections, rigid body excluded).
    err_db_max, err_db_rms : float
        Magnitude error ``20 log10(|H_fit/H|)`` over the measured points, dB.
    err_deg_max, err_deg_rms : float
        Phase error ``angle(H_fit/H)``, degrees.
    weighted_rms : float
        RMS of the relative complex error ``|H_fit - H|/|H|``.
    noise : float
        Relative noise level estimated from the data (second differences).
    n_points : int
        Number of measured points.
    band : tuple of float
        Lowest and highest measured frequency, Hz.
    orders : tuple of (int, float, float)
        Order search trace ``(n_modes, weighted_rms, BIC)`` at the chosen delay.
    residue_s_free : bool
        Whether the numerators are ``b s + k`` (``residue_s`` fitted) or constants.
    uncertainty : FitUncertainty or None
        The parameters' standard uncertainties (from the Jacobian at the optimum).
    poor_fit : str or None
        Why the fit is poor (residual far above the noise), or ``None``.
    """

    label: str
    gain: float
    modes: tuple[Mode, ...]
    delay: float
    rigid_body: bool
    n_modes: int
    err_db_max: float
    err_db_rms: float
    err_deg_max: float
    err_deg_rms: float
    weighted_rms: float
    noise: float
    n_points: int
    band: tuple[float, float]
    orders: tuple[tuple[int, float, float], ...] = ()
    residue_s_free: bool = True
    uncertainty: FitUncertainty | None = None
    poor_fit: str | None = None

    def model(self) -> ContinuousModel:
        """The fitted plant as a :class:`ContinuousModel` (delay included)."""
        return modal_sum(self.gain, self.modes, delay=self.delay)

    def response(self, freq: Any) -> Array:
        """Fitted complex response at ``freq`` (Hz), shape (n,)."""
        return np.asarray(self.model().freqresp(freq)[:, 0, 0])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary; residues are relative to ``gain``, as in the plant file."""
        res = [m for m in self.modes if m.freq > 0]
        rb = [m for m in self.modes if m.freq == 0]
        return {
            "label": self.label,
            "gain": self.gain,
            "delay": self.delay,
            "rigid_body": (
                {"residue": rb[0].residue, "residue_s": rb[0].residue_s} if rb else None
            ),
            "modes": [
                {
                    "freq": m.freq,
                    "zeta": m.zeta,
                    "residue": m.residue,
                    "residue_s": m.residue_s,
                }
                for m in res
            ],
            "n_modes": self.n_modes,
            "residue_s_free": self.residue_s_free,
            "fit_error": {
                "mag_db_max": self.err_db_max,
                "mag_db_rms": self.err_db_rms,
                "phase_deg_max": self.err_deg_max,
                "phase_deg_rms": self.err_deg_rms,
                "relative_rms": self.weighted_rms,
            },
            "noise": self.noise,
            "n_points": self.n_points,
            "band_hz": list(self.band),
            "orders": [{"n_modes": n, "relative_rms": e, "bic": b} for n, e, b in self.orders],
            "uncertainty": None if self.uncertainty is None else self.uncertainty.to_dict(),
            "poor_fit": self.poor_fit,
        }


@dataclass(frozen=True)
class FRFFit:
    """Result of :func:`fit_frf`: one :class:`FRFVariantFit` per drive.

    Attributes
    ----------
    variants : tuple of FRFVariantFit
        Variant 0 is the first (nominal) drive.
    dt : float
        Controller sample period, s (the plant file's ``dt``).
    source : str
        The FRF file or label.
    algorithm : str
        What was run (``"vf+lm"``).
    diagnostics : dict
        Timings and delay-grid sizes.
    spread : LineSpread or None
        With several drives of the same mode count: the line's mean and std per mode.
    warnings : tuple of str
        Poor fits accepted with ``accept_poor_fit=True``.
    """

    variants: tuple[FRFVariantFit, ...]
    dt: float
    source: str
    algorithm: str = "vf+lm"
    diagnostics: dict[str, Any] = field(default_factory=dict)
    spread: LineSpread | None = None
    warnings: tuple[str, ...] = ()

    @property
    def nominal(self) -> FRFVariantFit:
        """Variant 0."""
        return self.variants[0]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary: per variant the modes, rigid body, gain, delay and fit error."""
        return {
            "source": self.source,
            "dt": self.dt,
            "algorithm": self.algorithm,
            "variants": [v.to_dict() for v in self.variants],
            "spread": None if self.spread is None else self.spread.to_dict(),
            "warnings": list(self.warnings),
            "diagnostics": dict(self.diagnostics),
        }

    def uncertainty_set(self) -> tuple[UncertaintySet | None, str]:
        """The plant file's uncertainty set from this fit, and how it was made.

        Per parameter a normal scatter with ``sigma = sqrt(s_fit^2 + s_line^2)``
        (absolute units): ``s_fit`` the nominal drive's Jacobian sigma,
        ``s_line`` the line's std over the drives (``spread``; 0 with one
        drive).  ``None`` when the Jacobian is ill conditioned (the sigmas
        mean nothing), with the reason.
        """
        from .plants.uncertainty import ModeScatter, Scatter, UncertaintySet

        nom = self.nominal
        u = nom.uncertainty
        if u is None:
            return None, "no uncertainty (the fit has no Jacobian)"
        if not u.cond < _COND_LIMIT:
            return None, f"no [uncertainty] section: {u.note}"
        sp = self.spread

        def sc(fit: float, line: float) -> Scatter | None:
            w = math.hypot(fit, line)
            return Scatter("normal", w) if w > 0 else None

        zero = Mode(0.0, 0.0, 0.0, 0.0)
        modes = []
        for i, (m, su) in enumerate(zip(nom.modes, u.modes, strict=True)):
            sl = sp.std[i] if sp is not None else zero
            rigid = m.freq == 0.0
            modes.append(
                ModeScatter(
                    freq=None if rigid else sc(su.freq, sl.freq),
                    zeta=None if rigid else sc(su.zeta, sl.zeta),
                    residue=sc(su.residue, sl.residue),
                    residue_s=sc(su.residue_s, sl.residue_s),
                )
            )
        how = "Jacobian of the nominal fit" + (
            f" + the spread of {sp.n_drives} drives" if sp is not None else ""
        )
        if len(self.variants) > 1 and sp is None:
            how += " (the drives have different mode counts: no line spread)"
        uset = UncertaintySet(
            modes=tuple(modes),
            gain=sc(u.gain, sp.gain_std if sp is not None else 0.0),
            delay=sc(u.delay, sp.delay_std if sp is not None else 0.0),
            source=f"servoshape plant fit: {how}",
        )
        return uset, how

    def to_toml(self, *, name: str | None = None, units: dict[str, str] | None = None) -> str:
        """The plant file (modal table, format of :mod:`servoshape.plants.files`) as TOML.

        Variant 0 is the nominal drive, the other drives are ``[[variants]]``,
        and ``[uncertainty]`` holds :meth:`uncertainty_set`; a poor fit
        accepted with ``accept_poor_fit`` is said in a comment.
        """
        from .plants.files import modal_plant_toml

        nom = self.nominal
        uset, how = self.uncertainty_set()
        comments = [
            f"plant fitted by servoshape plant fit from {self.source}",
            f"{len(self.variants)} drive(s); fit error (nominal): "
            f"{nom.err_db_rms:.3g} dB RMS, {nom.err_deg_rms:.3g} deg RMS",
            f"uncertainty: {how}",
        ]
        comments += [f"WARNING (accepted with --accept-poor-fit): {w}" for w in self.warnings]
        return modal_plant_toml(
            name=name or Path(self.source).stem,
            description=f"fitted to the measured FRF {Path(self.source).name}",
            source=f"servoshape plant fit {self.source}",
            dt=self.dt,
            delay=nom.delay,
            gain=nom.gain,
            units=units,
            modes=nom.modes,
            variants=tuple(
                (v.label, v.gain / nom.gain, v.delay, v.modes) for v in self.variants[1:]
            ),
            uncertainty=uset,
            comments=tuple(comments),
            nominal_label=nom.label,
        )

    def write_plant_file(
        self,
        path: str | os.PathLike[str],
        *,
        name: str | None = None,
        units: dict[str, str] | None = None,
    ) -> Path:
        """Write the plant file atomically (``.toml``) and return its path.

        Examples
        --------
        >>> import tempfile
        >>> from servoshape.plants.files import load_plant_file
        >>> f = np.geomspace(50.0, 5000.0, 400)
        >>> h = modal_sum(1e9, [Mode(0.0, 0.0, 1.0), Mode(2000.0, 0.02, -0.5)]).freqresp(f)
        >>> fit = fit_frf(FRF(f, h[:, 0, 0]), dt=1e-4, order=1, delay=0.0)
        >>> p = fit.write_plant_file(Path(tempfile.mkdtemp()) / "drive.toml")
        >>> round(load_plant_file(p).nominal.modes[1].freq, 3)
        2000.0
        """
        p = Path(path)
        if p.suffix.lower() != ".toml":
            msg = f"--out: a fitted plant file must end in .toml, got {str(p)!r}"
            raise ParameterError(msg)
        from .plants.files import write_modal_plant_file

        return write_modal_plant_file(p, self.to_toml(name=name, units=units))


# ---------------------------------------------------------------- fitting


def _fit_one(
    frf: FRF,
    *,
    dt: float,
    order: int | None,
    delay: float | None,
    rigid_body: bool | None,
    max_order: int,
    max_delay: float,
    refine: bool,
    numer: bool | None = None,
) -> tuple[FRFVariantFit, dict[str, Any]]:
    f, h = frf.freq, frf.response
    where = frf.where()
    _check_band(frf, dt)
    s = 2j * np.pi * f
    weight = 1.0 / np.abs(h)
    rigid = _has_rigid_body(f, h) if rigid_body is None else bool(rigid_body)
    n_fixed = order if order is not None else max_order
    need = max(_MIN_POINTS, _n_params(n_fixed if order is not None else 1, rigid) + 2)
    if f.size < need:
        what = f"order {order}" if order is not None else "a fit"
        msg = (
            f"{where}: {f.size} points are too few for {what} ({need} needed: "
            f"{_n_params(n_fixed if order is not None else 1, rigid)} parameters); "
            "measure more points or lower --order"
        )
        raise ConfigError(msg)
    # order auto: at most as many pairs as the points carry
    n_cap = n_fixed if order is not None else min(max_order, (f.size - 4) // 4)
    noise = _noise_floor(h)
    floor = max(noise, 1e-6) * 0.1
    nyq = 0.5 / dt
    # delay and order on at most _SEARCH_POINTS points (every k-th), the final fit on all
    k = max(1, -(-f.size // _SEARCH_POINTS))
    ss, hs, ws = s[::k], h[::k], weight[::k]
    best: list[_Step] | None = None
    best_tau = 0.0
    best_score = math.inf
    tried: set[float] = set()

    def try_tau(tau: float) -> None:
        nonlocal best, best_tau, best_score
        tau = round(tau, 15)
        if tau in tried or tau < 0:
            return
        tried.add(tau)
        steps = _greedy(
            ss,
            hs,
            ws,
            tau,
            rigid=rigid,
            n_max=n_cap,
            auto=order is None,
            floor=floor,
            ref=[st.wrms for st in best] if best is not None else (),
            track=step if delay is None else 0.0,
        )
        if order is None:
            # order auto never picks a model with a mode above Nyquist
            score = min(steps[i].bic for i in _candidates(steps, nyq))
        else:
            score = steps[-1].wrms if len(steps) == n_cap + 1 else math.inf
        if score < best_score or best is None:
            best, best_tau, best_score = steps, tau, score

    # delay: starting points every sample at most (180 deg of phase at the top of the
    # band); each greedy trace then tracks the delay by Gauss-Newton
    step = min(dt, 1.0 / (2.0 * float(f[-1])))
    if delay is None:
        for tau in np.arange(0.0, max_delay + 0.5 * step, step):
            try_tau(float(tau))
    else:
        try_tau(delay)
    assert best is not None

    def pick_of(steps: list[_Step], limit: int | None = None) -> int:
        if order is not None:
            return len(steps) - 1
        return min(_candidates(steps, nyq, limit), key=lambda i: steps[i].bic)

    def full(steps: list[_Step], limit: int | None = None) -> _Modal:
        """The picked step's poles on all points (a few VF iterations), residues on all."""
        st = steps[pick_of(steps, limit)]
        tau = st.model.tau
        hd = h * np.exp(s * tau)
        poles = st.poles
        if k > 1:
            poles = _vector_fit(s, hd, weight, poles, rigid=rigid, iterations=3)
        return _residues(s, hd, weight, poles, rigid=rigid).with_tau(tau)

    w_nyq = 2 * math.pi * nyq
    limit: int | None = None
    start = model = full(best)
    nfev = 0
    while True:
        start = full(best, limit)
        model, nfev = start, 0
        if refine:
            model, nfev = _polish_both(s, h, weight, start, fit_delay=delay is None, mode=numer)
            if np.any(model.w >= w_nyq) and np.all(start.w < w_nyq):
                model = start  # LM pushed a mode past Nyquist: keep the VF model
        n_now = pick_of(best, limit)
        if order is None and np.any(model.w >= w_nyq) and n_now > 0:
            limit = n_now - 1  # order auto: a mode above Nyquist, try fewer pairs
            continue
        break
    delay_free = delay is None and refine
    if model.tau < 0:
        model, nfev = _polish_both(s, h, weight, start, fit_delay=False, mode=numer)
        delay_free = False
    fr = model.w / (2 * math.pi)
    for i, fi in enumerate(fr):
        if fi >= nyq:
            band = ""
            if f[-1] > nyq:
                above = int(np.argmax(f > nyq))
                band = (
                    f"; the measured band (column {frf.freq_column}) passes Nyquist at "
                    f"{frf.at(above)}"
                    f" ({f[above]:.6g} Hz)"
                )
            msg = (
                f"{where}: fitted mode modes[{i + int(rigid)}] at {fi:.6g} Hz "
                f"(zeta {model.z[i]:.3g}) lies above the Nyquist frequency {nyq:.6g} Hz "
                f"of dt = {dt:g} s{band}; lower --order, check --dt and the unit of the "
                "frequency column (Hz), or trim the band"
            )
            raise ConfigError(msg)
    gain, modes, _ = _table(model)
    if not modes:
        n = max(5, f.size // 10)
        slope = 20 * float(np.polyfit(np.log10(f[:n]), np.log10(np.abs(h[:n])), 1)[0])
        msg = (
            f"{where}: the fit has no mode (no resonance, no rigid body; the magnitude falls "
            f"{-slope:.3g} dB/decade at the bottom of the band, a rigid body 40): check the "
            "magnitude column's unit (mag_db is 20 log10|H|, mag is linear), or give "
            "--order >= 1 / --rigid-body yes"
        )
        raise ConfigError(msg)
    ratio = model.response(s) / h
    db = 20 * np.log10(np.abs(ratio))
    deg = np.degrees(np.angle(ratio))
    free_b = bool(np.any(model.b != 0) or model.c1 != 0)
    unc = _uncertainty(
        s, h, weight, model, fit_delay=delay_free, free_b=free_b, noise=noise, optimum=refine
    )
    wrms = _wrms(s, h, weight, model)
    poor = None
    if wrms > min(max(_POOR_RATIO * noise, _POOR_FLOOR), _POOR_CEILING):
        # the worst point: magnitude and phase error together (1 dB ~ 6.6 deg of relative error)
        i = int(np.argmax(np.abs(db) + np.abs(deg) / 6.6))
        db_rms = float(np.sqrt(np.mean(db**2)))
        deg_rms = float(np.sqrt(np.mean(deg**2)))
        poor = (
            f"{frf.where()}: poor fit: relative RMS error {wrms:.3g} ({db_rms:.3g} dB / "
            f"{deg_rms:.3g} deg RMS) is {wrms / max(noise, 1e-300):.3g}x the noise {noise:.3g} "
            f"estimated from the data (limit {_POOR_RATIO:g}x, at least {_POOR_FLOOR:g}, at most "
            f"{_POOR_CEILING:g}); worst at {frf.at(i)} ({f[i]:.6g} Hz: {db[i]:.3g} dB, "
            f"{deg[i]:.3g} deg)"
        )
    fit = FRFVariantFit(
        label=frf.label,
        gain=float(gain),
        modes=tuple(modes),
        delay=float(model.tau),
        rigid_body=rigid,
        n_modes=int(model.w.size),
        err_db_max=float(np.max(np.abs(db))),
        err_db_rms=float(np.sqrt(np.mean(db**2))),
        err_deg_max=float(np.max(np.abs(deg))),
        err_deg_rms=float(np.sqrt(np.mean(deg**2))),
        weighted_rms=_wrms(s, h, weight, model),
        noise=noise,
        n_points=int(f.size),
        band=(float(f[0]), float(f[-1])),
        orders=tuple((st.model.w.size, st.wrms, st.bic) for st in best),
        residue_s_free=free_b,
        uncertainty=unc,
        poor_fit=poor,
    )
    return fit, {"delays_tried": len(tried), "lm_evaluations": nfev}


def _check_band(frf: FRF, dt: float) -> None:
    """Refuse a frequency column whose range cannot be Hz at this ``dt`` (kHz, rad/s, ms)."""
    f = frf.freq
    if f.size == 0:
        return
    nyq = 0.5 / dt
    col = frf.freq_column
    last = frf.where(f.size - 1)
    if f[-1] < nyq / _KHZ_RATIO:
        msg = (
            f"{last}, column {col}: the highest frequency {f[-1]:.6g} Hz is below "
            f"1/{_KHZ_RATIO:g} of the Nyquist frequency {nyq:.6g} Hz of dt = {dt:g} s, which is "
            f"what a column in kHz looks like (x 1000: {f[-1] * 1000:.6g} Hz); give {col} in Hz "
            "(multiply by 1000), or check --dt (seconds)"
        )
        raise ConfigError(msg)
    if f[-1] > _ABOVE_NYQUIST * nyq:
        i = int(np.argmax(f > nyq))
        msg = (
            f"{frf.where(i)}, column {col}: the frequencies pass the Nyquist frequency "
            f"{nyq:.6g} Hz of dt = {dt:g} s here and reach {f[-1]:.6g} Hz "
            f"({f[-1] / nyq:.3g}x Nyquist): the column is not in Hz (rad/s? x 1/(2 pi)) or "
            "dt is not in seconds; give the column in Hz and --dt in s, or trim the band"
        )
        raise ConfigError(msg)


def fit_frf(
    data: FRF | Sequence[FRF] | str | os.PathLike[str],
    *,
    dt: float,
    order: int | Literal["auto"] = "auto",
    delay: float | Literal["auto"] = "auto",
    rigid_body: bool | Literal["auto"] = "auto",
    max_order: int = 12,
    max_delay: float | None = None,
    refine: bool = True,
    residue_s: bool | Literal["auto"] = "auto",
    accept_poor_fit: bool = False,
) -> FRFFit:
    """Fit a modal model (rigid body, resonances, delay) to measured FRFs.

    Parameters
    ----------
    data : FRF, sequence of FRF, or path
        The drive(s); a path is read with :func:`read_frf`.  Each FRF becomes
        one variant (the first is the nominal).
    dt : float
        The drive's controller sample period, s (> 0).  No fitted mode may
        lie above its Nyquist frequency ``0.5/dt``.
    order : int or "auto"
        Number of resonances (second-order sections, rigid body excluded), or
        ``"auto"``: the order with the lowest BIC of the relative error.
    delay : float or "auto"
        Input delay in s (held fixed), or ``"auto"``: searched on a grid from
        0 to ``max_delay``, then refined with the other parameters.
    rigid_body : bool or "auto"
        Whether to fit ``c2/s^2 + c1/s``; ``"auto"``: yes if the magnitude
        falls faster than 20 dB/decade over the lowest tenth of the band.
    max_order : int
        Largest order tried by ``"auto"`` (1..16).
    max_delay : float, optional
        Largest delay searched by ``"auto"``, s (default ``4 dt``).
    refine : bool
        Refine every parameter by Levenberg-Marquardt after vector fitting
        (default; ``False`` stops at the VF model, for comparison).
    residue_s : bool or "auto"
        Numerators ``b_i s + k_i`` with ``b_i`` (``residue_s``) free (True),
        or constants ``k_i`` (False: the mechanical modal form, which keeps
        the delay identifiable); ``"auto"``: both, the lower BIC wins.
    accept_poor_fit : bool
        A fit whose relative RMS error exceeds ``3x`` the noise estimated
        from the data (second differences along frequency) and ``0.02``, or
        exceeds ``0.25`` (about 2 dB / 14 deg) whatever the noise, is
        refused (``ConfigError``) unless this is True; then it is returned
        with the reason in ``FRFFit.warnings``.

    Returns
    -------
    FRFFit
        Per drive the fit and its parameters' standard uncertainties
        (``FRFVariantFit.uncertainty``); with several drives the line's
        spread (``FRFFit.spread``).

    Raises
    ------
    ConfigError
        Too few points for the order, a fitted mode above Nyquist (named), a
        frequency column that cannot be Hz at this ``dt`` (top of the band
        below 1 % of Nyquist: kHz; above 5x Nyquist: rad/s or dt not in s),
        a poor fit (unless ``accept_poor_fit``).
    ParameterError
        A bad ``dt``, ``order``, ``delay`` or ``max_order``.

    Examples
    --------
    >>> f = np.geomspace(50.0, 4500.0, 300)
    >>> G = modal_sum(1e9, [Mode(0.0, 0.0, 1.0), Mode(1500.0, 0.03, 0.4)], delay=5e-5)
    >>> fit = fit_frf(FRF(f, G.freqresp(f)[:, 0, 0]), dt=1e-4)
    >>> v = fit.nominal
    >>> v.n_modes, v.rigid_body, round(v.modes[1].freq, 2), round(v.delay * 1e6, 2)
    (1, True, 1500.0, 50.0)
    """
    dt = check_positive("dt", dt, unit="s")
    if isinstance(data, FRF):
        frfs: tuple[FRF, ...] = (data,)
    elif isinstance(data, str | os.PathLike):
        frfs = read_frf(data)
    else:
        frfs = tuple(data)
    if not frfs:
        msg = "data: no FRF given; pass an FRF, a list of FRFs or a CSV path"
        raise ParameterError(msg)
    if order == "auto":
        n_order: int | None = None
    elif isinstance(order, int | np.integer) and not isinstance(order, bool) and order >= 0:
        n_order = int(order)
        if n_order > MAX_ORDER:
            msg = f"order: must be <= {MAX_ORDER} resonances, got {order}; use a lower order"
            raise ParameterError(msg)
    else:
        msg = f"order: must be an integer >= 0 or 'auto', got {order!r}"
        raise ParameterError(msg)
    if not isinstance(max_order, int) or not 1 <= max_order <= MAX_ORDER:
        msg = f"max_order: must be an integer in 1..{MAX_ORDER}, got {max_order!r}"
        raise ParameterError(msg)
    if delay == "auto":
        d: float | None = None
    else:
        try:
            d = float(delay)
        except (TypeError, ValueError):
            d = math.nan
        if not (math.isfinite(d) and d >= 0):
            msg = f"delay: must be a number of seconds >= 0 or 'auto', got {delay!r}"
            raise ParameterError(msg)
    if rigid_body == "auto":
        rb: bool | None = None
    elif isinstance(rigid_body, bool):
        rb = rigid_body
    else:
        msg = f"rigid_body: must be True, False or 'auto', got {rigid_body!r}"
        raise ParameterError(msg)
    if residue_s == "auto":
        numer: bool | None = None
    elif isinstance(residue_s, bool):
        numer = residue_s
    else:
        msg = f"residue_s: must be True, False or 'auto', got {residue_s!r}"
        raise ParameterError(msg)
    dmax = 4.0 * dt if max_delay is None else check_positive("max_delay", max_delay, unit="s")
    out: list[FRFVariantFit] = []
    diag: dict[str, Any] = {"variants": []}
    # small dense problems: one BLAS thread is fastest, and immune to a loaded machine
    with one_blas_thread():
        fits = [
            _fit_one(
                frf,
                dt=dt,
                order=n_order,
                delay=d,
                rigid_body=rb,
                max_order=max_order,
                max_delay=dmax,
                refine=refine,
                numer=numer,
            )
            for frf in frfs
        ]
    for v, dg in fits:
        out.append(v)
        diag["variants"].append(dg)
    poor = [v.poor_fit for v in out if v.poor_fit is not None]
    if poor and not accept_poor_fit:
        msg = (
            f"{poor[0]}; check the units of the columns, raise --max-order or --order, or "
            "accept it explicitly (--accept-poor-fit, accept_poor_fit=True)"
        )
        raise ConfigError(msg)
    return FRFFit(
        tuple(out),
        dt,
        frfs[0].source,
        "vf+lm" if refine else "vf",
        diag,
        spread=_line_spread(out),
        warnings=tuple(poor),
    )
