"""Write arrays and records to CSV, NPZ, JSON or a C header, chosen by the file extension.

Generic output for profiles, shape filters, seek tables and Q filters.  Every
file is written atomically (:mod:`servoshape._io`) and only after every check
passed: a refused export writes nothing.  A C header holds each array as
``static const float PREFIX_NAME[N]`` and, in fixed point, as
``static const int16_t PREFIX_NAME_q[N]``:

* per-array Q scaling: ``NAME_q[k] = round(x[k] * 2^SHIFT)``, one
  ``NAME_Q_SHIFT`` (the largest shift that fits int16 unless given);
* per-row scaling (block floating point, 2-D arrays): one shift per row,
  ``NAME_q[i][j] = round(x[i][j] * 2^NAME_q_shift[i])``.

What cannot compile or would lose meaning is refused with a one-line
:class:`~servoshape.errors.ParameterError`: non-finite values in a C header or
JSON, values outside the float32 range in a C header, empty arrays, names
that are not C identifiers or collide after sanitising (``a b`` and ``a_b``).
"""

from __future__ import annotations

__all__ = [
    "ExportResult",
    "c_identifier",
    "dequantise",
    "export_arrays",
    "quantise_int16",
    "to_c_header",
]

import csv
import io
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ._fixed import c_literal, int_shift
from ._io import atomic_open, atomic_write_text, dataclass_to_dict, to_jsonable
from .errors import ParameterError

Array = np.ndarray
Scaling = Literal["array", "row"]

_FORMATS = {".csv": "csv", ".npz": "npz", ".json": "json", ".h": "h"}
_FLOAT32_MAX = float(np.finfo(np.float32).max)
_INT16_MAX = 32767
_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto "
    "if inline int long register restrict return short signed sizeof static struct switch "
    "typedef union unsigned void volatile while _Bool _Complex _Imaginary bool true false "
    "int8_t int16_t int32_t int64_t uint8_t uint16_t uint32_t uint64_t".split()
)
_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class ExportResult:
    """What :func:`export_arrays` wrote.

    Attributes
    ----------
    path : Path
        The file.
    format : str
        ``"csv"``, ``"npz"``, ``"json"`` or ``"h"``.
    names : tuple of str
        Array (or column) names written (as given).
    shifts : dict
        C header only: name -> fixed-point shift of per-array scaling
        (``x ~ q / 2^shift``).
    quantisation_error : dict
        C header only: name -> ``max |x - q / 2^shift|``.
    row_shifts : dict
        C header only: name -> one shift per row (per-row scaling).
    identifiers : dict
        C header only: name -> the C identifier of its float array.
    status : str
        ``"ok"``.
    """

    path: Path
    format: str
    names: tuple[str, ...]
    shifts: dict[str, int] = field(default_factory=dict)
    quantisation_error: dict[str, float] = field(default_factory=dict)
    row_shifts: dict[str, tuple[int, ...]] = field(default_factory=dict)
    identifiers: dict[str, str] = field(default_factory=dict)
    status: str = "ok"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`)."""
        return dataclass_to_dict(self)


def c_identifier(name: str, prefix: str = "") -> str:
    """The C identifier of array ``name``: ``PREFIX_NAME`` with non-word characters -> ``_``.

    Parameters
    ----------
    name : str
        Array name (letters, digits, ``_``; other characters become ``_``).
    prefix : str
        Identifier prefix (itself a C identifier, e.g. ``"vcm"``), or ``""``.

    Returns
    -------
    str

    Raises
    ------
    ParameterError
        If the prefix is not a C identifier, or the name gives an empty
        identifier, one starting with a digit (without a prefix), a C
        keyword, or a reserved one (``__x``, ``_X``).

    Examples
    --------
    >>> c_identifier("r"), c_identifier("k star", "vcm")
    ('r', 'vcm_k_star')
    """
    if prefix and (not _IDENT.match(prefix) or prefix in _C_KEYWORDS):
        msg = (
            f"prefix {prefix!r} must be a C identifier (letters, digits, '_', not starting "
            "with a digit, not a keyword); e.g. --prefix vcm"
        )
        raise ParameterError(msg)
    ident = re.sub(r"[^0-9A-Za-z_]", "_", str(name))
    full = f"{prefix}_{ident}" if prefix else ident
    bad = (
        not ident.strip("_")
        or not _IDENT.match(full)
        or full in _C_KEYWORDS
        or full.startswith("__")
        or (full.startswith("_") and len(full) > 1 and full[1].isupper())
    )
    if bad:
        msg = (
            f"array name {name!r} gives the C identifier {full!r}, which is not valid "
            "(empty, starts with a digit, a keyword or reserved); rename it, e.g. 'r_ref'"
        )
        raise ParameterError(msg)
    return full


def _normalise(data: Mapping[str, Any] | Sequence[Mapping[str, Any]]) -> dict[str, Array]:
    """Mapping of 0/1/2-D float arrays, from a mapping of arrays or a list of records."""
    items: dict[Any, Any]
    if isinstance(data, Mapping):
        items = dict(data)
    elif isinstance(data, Sequence) and all(isinstance(r, Mapping) for r in data):
        keys: list[str] = []
        for r in data:
            keys += [k for k in r if k not in keys]
        items = {k: [r.get(k, math.nan) for r in data] for k in keys}
    else:
        msg = (
            "data must be a mapping name -> array or a list of records (dicts); "
            f"got {type(data).__name__}"
        )
        raise ParameterError(msg)
    if not items:
        msg = "data is empty; pass at least one named array"
        raise ParameterError(msg)
    out: dict[str, Array] = {}
    for k, v in items.items():
        try:
            arr = np.asarray(v, dtype=float)
        except (TypeError, ValueError) as exc:
            msg = f"array {k!r} is not numeric ({exc}); pass numbers"
            raise ParameterError(msg) from exc
        if arr.ndim > 2:
            msg = f"array {k!r} has {arr.ndim} dimensions; export handles 0-, 1- and 2-D arrays"
            raise ParameterError(msg)
        if arr.size == 0:
            msg = f"array {k!r} is empty (shape {arr.shape}); an export needs at least one value"
            raise ParameterError(msg)
        out[str(k)] = arr
    return out


def _check_values(arrays: Mapping[str, Array], fmt: str) -> None:
    """Refuse non-finite values (C header, JSON) and values beyond float32 (C header)."""
    for k, x in arrays.items():
        if fmt in ("h", "json"):
            bad = ~np.isfinite(x)
            if np.any(bad):
                i = int(np.flatnonzero(bad.ravel())[0])
                msg = (
                    f"array {k!r} holds a non-finite value ({x.ravel()[i]}) at flat index {i}; "
                    f"a {'C header' if fmt == 'h' else 'JSON file'} holds finite numbers only; "
                    "drop or replace it (CSV/NPZ keep NaN)"
                )
                raise ParameterError(msg)
        if fmt == "h":
            big = np.abs(x) > _FLOAT32_MAX
            if np.any(big):
                i = int(np.flatnonzero(big.ravel())[0])
                msg = (
                    f"array {k!r} holds {x.ravel()[i]:.6g} at flat index {i}, beyond the C "
                    f"float range (|x| <= {_FLOAT32_MAX:.6g}); rescale it (change its units)"
                )
                raise ParameterError(msg)


def quantise_int16(x: Any, scaling: Scaling = "array") -> tuple[Array, Array]:
    """Quantise ``x`` to int16 with the largest shift(s) that fit.

    Parameters
    ----------
    x : array_like, shape (n,) or (rows, n)
        Finite values.
    scaling : {"array", "row"}
        One shift for the whole array, or one per row (block floating point;
        a 1-D array is one row).

    Returns
    -------
    q : ndarray of int64, same shape as ``x``
        ``round(x * 2^shift)`` (inside +-32767).
    shifts : ndarray of int, shape () or (rows,)
        The shift(s): ``x ~ q / 2^shift``.

    Examples
    --------
    >>> q, s = quantise_int16([[0.5, -0.25], [100.0, 3.0]], "row")
    >>> q.tolist(), s.tolist()
    ([[16384, -8192], [25600, 768]], [15, 8])
    """
    a = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(a)):
        msg = "quantise_int16: x must be finite; replace NaN/inf first"
        raise ParameterError(msg)
    if scaling == "array":
        sh = np.asarray(int_shift(a.ravel()))
        return np.round(a * 2.0 ** int(sh)).astype(np.int64), sh
    if scaling != "row":
        msg = f"scaling must be 'array' or 'row'; got {scaling!r}"
        raise ParameterError(msg)
    rows = np.atleast_2d(a)
    shs = np.array([int_shift(r) for r in rows], dtype=int)
    q = np.round(rows * 2.0 ** shs[:, None]).astype(np.int64)
    return q.reshape(a.shape), shs if a.ndim == 2 else shs.reshape(())


def dequantise(q: Any, shifts: Any) -> Array:
    """``q / 2^shift`` (per array or per row), the value firmware reads back.

    Examples
    --------
    >>> dequantise([[16384, -8192], [25600, 768]], [15, 8]).tolist()
    [[0.5, -0.25], [100.0, 3.0]]
    """
    qa = np.asarray(q, dtype=float)
    sh = np.asarray(shifts, dtype=float)
    if sh.ndim == 1 and qa.ndim == 2:
        return np.asarray(qa / 2.0 ** sh[:, None])
    return np.asarray(qa / 2.0**sh)


def to_c_header(
    arrays: Mapping[str, Any],
    *,
    guard: str = "SERVOSHAPE_DATA_H",
    shifts: Mapping[str, int] | None = None,
    fixed_point: bool = True,
    comment: str = "",
    prefix: str = "",
    scaling: Mapping[str, Scaling] | None = None,
    doc: Sequence[str] = (),
) -> tuple[str, dict[str, int], dict[str, float]]:
    """Render arrays as a C header; return ``(text, shifts, quantisation errors)``.

    Parameters
    ----------
    arrays : mapping of str to array_like
        Names (made C identifiers by :func:`c_identifier`) to 1-D or 2-D
        arrays (2-D flattened row-major, with ``NAME_ROWS``/``NAME_COLS``).
    guard : str
        Include-guard macro.
    shifts : mapping, optional
        Fixed-point shift per name (per-array scaling; default: the largest
        that fits int16).
    fixed_point : bool
        Also emit the ``int16_t NAME_q`` arrays.
    comment : str
        Free text for the header comment.
    prefix : str
        C identifier prefix (``PREFIX_name``, macros ``PREFIX_NAME_LEN``).
    scaling : mapping, optional
        ``"array"`` (default) or ``"row"`` per name; per-row scaling adds
        ``static const int8_t NAME_q_shift[ROWS]``.  The shifts returned for a
        per-row array are the smallest of its rows.
    doc : sequence of str
        Lines for the header's documentation block (units, dt, ...).

    Raises
    ------
    ParameterError
        Non-finite or out-of-float-range values, invalid or colliding
        identifiers, a given shift that overflows int16.

    Examples
    --------
    >>> text, sh, err = to_c_header({"taps": [0.25, 0.5, 0.25]})
    >>> sh["taps"], err["taps"]
    (15, 0.0)
    >>> "static const int16_t taps_q[3] = {8192, 16384, 8192};" in text
    True
    """
    text, used, errs, _rows, _ids = _render_header(
        {k: np.asarray(v, dtype=float) for k, v in arrays.items()},
        guard,
        shifts,
        fixed_point,
        comment,
        prefix,
        scaling,
        doc,
    )
    return text, used, errs


def _identifiers(names: Sequence[str], prefix: str, fixed_point: bool) -> dict[str, str]:
    """C identifier per name; refuse collisions (with each other and the macros derived)."""
    ids: dict[str, str] = {}
    seen: dict[str, str] = {}
    for raw in names:
        ident = c_identifier(raw, prefix)
        derived = [ident, ident.upper() + "_LEN", ident.upper() + "_ROWS", ident.upper() + "_COLS"]
        if fixed_point:
            derived += [ident + "_q", ident + "_q_shift", ident.upper() + "_Q_SHIFT"]
        for d in derived:
            other = seen.get(d.lower())
            if other is not None and other != raw:
                msg = (
                    f"array names {other!r} and {raw!r} both map to the C identifier {d!r}; "
                    "rename one of them"
                )
                raise ParameterError(msg)
            seen[d.lower()] = raw
        ids[raw] = ident
    return ids


def _given(raw: str, x: Array, given: tuple[Any, Any]) -> tuple[Array, Array]:
    """Check precomputed int16 values: shape, range and within one LSB of ``x``."""
    q = np.asarray(given[0])
    shs = np.asarray(given[1]).astype(int)
    if q.shape != x.shape or (shs.ndim == 1 and (x.ndim != 2 or shs.size != x.shape[0])):
        msg = (
            f"quantised values for {raw!r}: q has shape {q.shape} and shifts {shs.shape}; the "
            f"array has shape {x.shape} (shifts: one, or one per row)"
        )
        raise ParameterError(msg)
    if np.any(np.abs(q) > _INT16_MAX):
        msg = f"quantised values for {raw!r} overflow int16 (max |q| {np.max(np.abs(q))})"
        raise ParameterError(msg)
    if np.any(np.abs(dequantise(q, shs) - x) * 2.0 ** (shs[:, None] if shs.ndim else shs) > 1.0):
        msg = f"quantised values for {raw!r} are more than one LSB from the float values"
        raise ParameterError(msg)
    return q, shs


def _render_header(
    arrays: Mapping[str, Array],
    guard: str,
    shifts: Mapping[str, int] | None,
    fixed_point: bool,
    comment: str,
    prefix: str,
    scaling: Mapping[str, Scaling] | None,
    doc: Sequence[str],
    quantised: Mapping[str, tuple[Any, Any]] | None = None,
) -> tuple[str, dict[str, int], dict[str, float], dict[str, tuple[int, ...]], dict[str, str]]:
    _check_values(arrays, "h")
    for raw, x in arrays.items():
        if x.size == 0:
            msg = f"array {raw!r} is empty; a C array needs at least one value"
            raise ParameterError(msg)
    ids = _identifiers(list(arrays), prefix, fixed_point)
    if not _IDENT.match(guard):
        msg = f"include guard {guard!r} is not a C identifier; pass letters, digits and '_'"
        raise ParameterError(msg)
    head = [f"/* Generated by servoshape.export. {comment}".rstrip()]
    head += [f" * {line}" for line in doc]
    lines = ["\n".join(head) + " */"]
    lines += [f"#ifndef {guard}", f"#define {guard}", "", "#include <stdint.h>", ""]
    used: dict[str, int] = {}
    errs: dict[str, float] = {}
    rows_used: dict[str, tuple[int, ...]] = {}
    for raw, x in arrays.items():
        name = ids[raw]
        up = name.upper()
        flat = x.ravel()
        n = flat.size
        lines.append(f"#define {up}_LEN {n}")
        if x.ndim == 2:
            lines.append(f"#define {up}_ROWS {x.shape[0]}")
            lines.append(f"#define {up}_COLS {x.shape[1]}")
        body = ", ".join(c_literal(float(v)) for v in flat)
        lines.append(f"static const float {name}[{n}] = {{{body}}};")
        if fixed_point:
            mode = (scaling or {}).get(raw, "array")
            given = (quantised or {}).get(raw)
            if given is not None:
                q, shs = _given(raw, x, given)
                mode = "row" if shs.ndim == 1 else "array"
                shifts = {**(shifts or {}), raw: int(shs)} if shs.ndim == 0 else shifts
            if mode == "row" and x.ndim == 2:
                if given is None:
                    q, shs = quantise_int16(x, "row")
                back = dequantise(q, shs)
                err = float(np.max(np.abs(x - back)))
                rows_used[raw] = tuple(int(s) for s in shs)
                used[raw] = int(np.min(shs))
                errs[raw] = err
                sb = ", ".join(str(int(s)) for s in shs)
                how = "round" if given is None else "within 1 LSB of"
                lines.append(
                    f"/* {name}_q[i][j] = {how}({name}[i][j] * 2^{name}_q_shift[i]) "
                    f"(one shift per row); max quantisation error {err:.3e} */"
                )
                lines.append(f"static const int8_t {name}_q_shift[{x.shape[0]}] = {{{sb}}};")
            else:
                sh = int(shifts[raw]) if shifts and raw in shifts else int_shift(flat)
                q = np.round(flat * 2.0**sh) if given is None else np.ravel(q).astype(float)
                if np.max(np.abs(q)) > _INT16_MAX:
                    msg = (
                        f"shift {sh} for {raw!r} overflows int16 (max |q| = "
                        f"{np.max(np.abs(q)):.0f}); use a shift <= {int_shift(flat)}"
                    )
                    raise ParameterError(msg)
                err = float(np.max(np.abs(flat - q / 2.0**sh)))
                used[raw], errs[raw] = sh, err
                how = "round" if given is None else "within 1 LSB of"
                lines.append(
                    f"/* {name}_q = {how}({name} * 2^{sh}); max quantisation error {err:.3e} */"
                )
                lines.append(f"#define {up}_Q_SHIFT {sh}")
            qbody = ", ".join(str(int(v)) for v in np.ravel(q))
            lines.append(f"static const int16_t {name}_q[{n}] = {{{qbody}}};")
        lines.append("")
    lines.append(f"#endif /* {guard} */")
    return "\n".join(lines) + "\n", used, errs, rows_used, ids


def export_arrays(
    path: str | Path,
    data: Mapping[str, Any] | Sequence[Mapping[str, Any]],
    *,
    metadata: Mapping[str, Any] | None = None,
    shifts: Mapping[str, int] | None = None,
    fixed_point: bool = True,
    prefix: str = "",
    scaling: Mapping[str, Scaling] | None = None,
    doc: Sequence[str] = (),
    quantised: Mapping[str, tuple[Any, Any]] | None = None,
) -> ExportResult:
    """Write named arrays (or a list of records) to ``path``; the extension picks the format.

    Nothing is written unless every check passes.

    Parameters
    ----------
    path : str or Path
        Output file: ``.csv`` (one column per array, shorter columns padded
        empty), ``.npz``, ``.json`` (arrays as lists, plus ``metadata``) or
        ``.h`` (C header, float and int16 fixed-point arrays).
    data : mapping or list of dict
        ``name -> array`` (0-, 1- or 2-D, non-empty; CSV needs 0/1-D), or records.
    metadata : mapping, optional
        Scalars stored alongside (JSON key ``"metadata"``, NPZ arrays
        ``meta_<key>``, CSV/header comment).
    shifts : mapping, optional
        C header fixed-point shifts per array (per-array scaling).
    fixed_point : bool
        C header: also write ``int16_t`` arrays.
    prefix : str
        C header: identifier prefix (``PREFIX_name``).
    scaling : mapping, optional
        C header: ``"array"`` or ``"row"`` (one shift per row) per 2-D array.
    doc : sequence of str
        C header: documentation lines (units, scaling, dt ...).
    quantised : mapping, optional
        C header: name -> ``(q, shifts)`` int16 values already chosen (e.g.
        rounded with error feedback); ``shifts`` scalar or one per row.  They
        must lie within one LSB of the float values.

    Returns
    -------
    ExportResult

    Raises
    ------
    ParameterError
        Unknown extension, empty data or arrays, a 2-D array in CSV, non-finite
        values in a header or JSON, values beyond float32 in a header, names
        that are not or collide as C identifiers.

    Examples
    --------
    >>> import tempfile, os
    >>> d = tempfile.mkdtemp()
    >>> r = export_arrays(os.path.join(d, "u.csv"), {"u": [1.0, -1.0]})
    >>> open(r.path).read().splitlines()
    ['u', '1.0', '-1.0']
    """
    p = Path(path)
    fmt = _FORMATS.get(p.suffix.lower())
    if fmt is None:
        msg = (
            f"output file {str(p)!r}: extension must be one of {sorted(_FORMATS)}; got {p.suffix!r}"
        )
        raise ParameterError(msg)
    arrays = _normalise(data)
    meta = dict(metadata or {})
    names = tuple(arrays)
    _check_values(arrays, fmt)
    if fmt == "csv":
        for k, v in arrays.items():
            if v.ndim > 1:
                msg = f"CSV holds 1-D columns; array {k!r} has shape {v.shape}; use .npz or .json"
                raise ParameterError(msg)
        cols = [np.atleast_1d(v) for v in arrays.values()]
        n = max(c.size for c in cols)
        buf = io.StringIO()
        for k, v in meta.items():
            buf.write(f"# {k}: {json.dumps(to_jsonable(v))}\n")
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(names)
        for i in range(n):
            w.writerow([repr(float(c[i])) if i < c.size else "" for c in cols])
        atomic_write_text(p, buf.getvalue())
        return ExportResult(p, fmt, names)
    if fmt == "npz":
        payload: dict[str, Any] = dict(arrays)
        for k, v in meta.items():
            payload[f"meta_{k}"] = np.asarray(v)
        with atomic_open(p, "wb") as fh:
            np.savez(fh, **payload)
        return ExportResult(p, fmt, names)
    if fmt == "json":
        doc_ = {"arrays": arrays, "metadata": meta}
        text = json.dumps(to_jsonable(doc_), indent=1, allow_nan=False)
        atomic_write_text(p, text + "\n")
        return ExportResult(p, fmt, names)
    guard = re.sub(r"[^0-9A-Za-z_]", "_", p.name).upper()
    if not guard or guard[0].isdigit():
        guard = "H_" + guard
    comment = "; ".join(f"{k} = {to_jsonable(v)}" for k, v in meta.items())
    text, used, errs, rows, ids = _render_header(
        arrays, guard, shifts, fixed_point, comment, prefix, scaling, doc, quantised
    )
    atomic_write_text(p, text)
    return ExportResult(p, fmt, names, used, errs, rows, ids)
