"""Verified firmware exports: seek tables checked in int16, and the add-on loop in C.

Two things a drive's firmware takes from servoshape, each checked before a
file is written:

* **Seek tables** (:func:`verify_seek_table`, :func:`export_seek_table`).
  Every row's reference ``r`` (``M`` samples, then the hold) is simulated on
  every closed loop given (the loop the table was designed for and the
  plant's other variants) in float and as the int16 values the header holds;
  the settle sample of both is reported per row.  The int16 scaling is
  chosen from per-array (one Q shift) and per-row (block floating point, one
  shift per row) so that every row settles no more than ``tolerance`` (1)
  sample after its float row on every loop; if neither does, the export
  fails naming the row and nothing is written.  The plant input ``u`` of
  every row (simulated on the design loop) is exported beside ``r``.
* **The add-on loop of Chen et al. (2013), Fig. 2** (:class:`AddOnFirmware`):
  the inverse model ``z^-m P^-1`` and ``Q / k`` as second-order sections,
  the delay ``m`` and the gain ``k``, with a C reference implementation
  ``NAME_step()`` (floating point, and int16 coefficients/signals with
  64-bit accumulators), state in a struct.  :meth:`AddOnFirmware.run` is the
  Python model of both, sample for sample.

Per sample the add-on computes, from the measured output ``y`` and the
baseline controller's command ``c``::

    uhat = (z^-m P^-1) y          (inverse model)
    w    = uhat - u(k - m)        (delay line of the past commands)
    v    = k (Q/k) w              (the Q filter)
    u    = c - v                  (the command sent to the plant)
"""

from __future__ import annotations

__all__ = [
    "AddOnFirmware",
    "SeekTableCheck",
    "addon_firmware",
    "closed_loop_run",
    "export_seek_table",
    "firmware_seek_table",
    "verify_seek_table",
    "write_addon",
]

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ._fixed import c_literal, int_shift
from ._io import atomic_write_text
from .errors import InfeasibleError, ParameterError
from .export import Scaling, c_identifier, dequantise, export_arrays, quantise_int16
from .metrics import NEVER, settle_indices, settle_json

Array = np.ndarray
ScalingChoice = Literal["auto", "array", "row"]
_GUARD_STEPS = 5  # guard-band doublings tried per scaling


# ----------------------------------------------------------------------------- seek tables


@dataclass(frozen=True)
class SeekTableCheck:
    """A seek table simulated in float and int16 on every loop, with the scaling chosen.

    Attributes
    ----------
    ok : bool
        Every row's int16 reference settles no more than ``tolerance``
        samples after its float reference on every loop.
    scaling : str
        ``"array"`` (one Q shift per array) or ``"row"`` (one shift per row);
        the one chosen (the last tried when not ``ok``).
    names : tuple of str
        Reference array names (``"r"``, or ``"r1"``/``"r2"`` with two references).
    r : ndarray, shape (L, M, n_r)
        Float references (``M`` samples; then the hold).
    u : ndarray, shape (L, M, n_u)
        Plant input of the design loop over the same samples.
    r_q, u_q : ndarray of int64
        int16 values of ``r`` and ``u`` (same shapes).
    r_shift : ndarray of int, shape (L, n_r)
        Shift per row and reference (equal over rows for ``"array"``).
    u_shift : ndarray of int, shape (L, n_u)
        Shift per row of ``u``.
    r_error, u_error : float
        ``max |x - q / 2^shift|`` over the table.
    settle_float, settle_int16 : ndarray of int, shape (n_loops, L)
        Settle samples (:func:`~servoshape.metrics.settle_indices`: after the
        last sample outside the band) of the float and the int16 reference
        on each loop; :data:`~servoshape.metrics.NEVER` when a row does not
        settle within the horizon ``N`` (formerly ``N``; ``null`` in JSON).
    tried : dict
        Scaling -> rows (indices) that failed with it.
    failed_row : int or None
        First failing row of the scaling reported (None when ``ok``).
    message : str
        One line: what failed and what to change ("" when ``ok``).
    lengths : ndarray, shape (L,)
    k_star : ndarray of int, shape (L,)
    dt : float
    settle_band : float
    tolerance : int
    horizon : int
        Samples simulated per row (``N`` of the table).
    """

    ok: bool
    scaling: str
    names: tuple[str, ...]
    r: Array
    u: Array
    r_q: Array
    u_q: Array
    r_shift: Array
    u_shift: Array
    r_error: float
    u_error: float
    settle_float: Array
    settle_int16: Array
    tried: dict[str, list[int]]
    failed_row: int | None
    message: str
    lengths: Array
    k_star: Array
    dt: float
    settle_band: float
    tolerance: int
    horizon: int

    def rows(self) -> list[dict[str, Any]]:
        """Per row: length, k*, settle samples (float, int16) per loop, shifts."""
        out = []
        for i, t in enumerate(self.lengths):
            out.append(
                {
                    "length": float(t),
                    "k_star": int(self.k_star[i]),
                    "settle_float": settle_json(self.settle_float[:, i]),
                    "settle_int16": settle_json(self.settle_int16[:, i]),
                    "r_shift": self.r_shift[i].tolist(),
                    "u_shift": self.u_shift[i].tolist(),
                }
            )
        return out

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON summary (no arrays of samples)."""
        return {
            "ok": self.ok,
            "scaling": self.scaling,
            "tolerance_samples": self.tolerance,
            "r_error": self.r_error,
            "u_error": self.u_error,
            "failed_row": self.failed_row,
            "message": self.message,
            "tried": {k: list(v) for k, v in self.tried.items()},
            "rows": self.rows(),
        }


def _batch_sim(loop: Any, R: Array) -> tuple[Array, Array]:
    """Simulate ``loop`` for a batch of references ``R`` (L, K, n_r): ``y`` (L, K), ``u``."""
    md = loop.model
    A, B, C, D = md.A, md.B, md.C, md.D
    L, K, _ = R.shape
    x = np.zeros((md.n_states, L))
    Y = np.empty((L, K, md.n_outputs))
    for k in range(K):
        rk = R[:, k, :].T
        Y[:, k, :] = (C @ x + D @ rk).T
        x = A @ x + B @ rk
    ny, nu = int(loop.n_y), int(loop.n_u)
    return Y[:, :, 0], Y[:, :, ny : ny + nu]


def _settle(y: Array, targets: Array, eps: float) -> Array:
    """Settle sample per row of ``y`` (L, K), the one rule (:func:`metrics.settle_indices`)."""
    return settle_indices(y, targets, eps)


def _full(loop: Any, r: Array, lengths: Array, n: int) -> Array:
    """References of every row over ``n`` samples: the table's ``M``, then the hold."""
    L, M, nr = r.shape
    R = np.empty((L, n, nr))
    R[:, :M] = r
    for i, t in enumerate(lengths):
        R[i, M:] = loop.residual(float(t))[None, :]
    return R


#: LSBs a reference sample may move from its shaped rounding to keep the plant input in its limit
_CLAMP_LSB = 64


def _u_limit(u_max: Any) -> tuple[float, float] | None:
    """``(lo, hi)`` of a plant-input limit given as a number or a pair (None: no limit)."""
    if u_max is None:
        return None
    if np.ndim(u_max) == 0:
        v = abs(float(u_max))
        return (-v, v)
    lo, hi = (float(v) for v in u_max)
    return (lo, hi)


def _shaped_quantise(
    loop: Any,
    r: Array,
    mode: Scaling,
    horizon: int,
    u_ref: Array | None = None,
    u_lim: tuple[float, float] | None = None,
) -> tuple[Array, Array]:
    """int16 references with the rounding error fed back through the loop (noise shaping).

    Each sample rounds down or up, whichever leaves the smaller future output
    error energy ``e^T W_o e`` of the loop's error state ``e`` (``W_o`` the
    observability Gramian of the plant output over the ``horizon`` samples
    verified): the rounding errors of a row
    then cancel in the output instead of adding up in the integrator.
    ``|q - x 2^s| < 1`` (within one LSB); the shifts are those of plain
    rounding, reduced by one where the shaped values would overflow.

    With ``u_lim`` (and the float design's plant input ``u_ref``, shape
    (L, M, n_u)) the limit is a hard clamp: where the chosen value would
    drive the plant input ``u_ref + C_u e + D_u (q 2^-s - r)`` beyond it, the
    sample moves by the fewest LSBs (up to ``_CLAMP_LSB``) that keep it
    inside, and the error feedback carries that error on.
    """
    md = loop.model
    A, B, C = md.A, md.B, md.C[:1]
    ny, nu = int(loop.n_y), int(loop.n_u)
    Cu, Du = md.C[ny : ny + nu], md.D[ny : ny + nu]
    # finite-horizon observability Gramian (the samples verified; open loops too)
    W = np.zeros((md.n_states, md.n_states))
    Ok = C.copy()
    for _ in range(int(horizon)):
        W += Ok.T @ Ok
        Ok = Ok @ A
    W = 0.5 * (W + W.T)
    L, M, nr = r.shape
    shifts = np.stack(
        [np.broadcast_to(quantise_int16(r[:, :, j], mode)[1], (L,)) for j in range(nr)], axis=1
    ).astype(int)
    shifts = shifts - np.any(np.abs(r) * 2.0 ** shifts[:, None, :] > 32766.0, axis=1)
    scale = 2.0 ** shifts.astype(float)  # (L, nr)
    q = np.empty((L, M, nr), dtype=np.int64)
    e = np.zeros((md.n_states, L))
    for k in range(M):
        x = r[:, k, :] * scale  # (L, nr)
        lo = np.floor(x)
        best = lo.copy()
        if nr == 1:
            cands = [lo, lo + 1.0]
            costs = []
            for c in cands:
                en = A @ e + B @ ((c - x) / scale).T
                costs.append(np.einsum("il,ij,jl->l", en, W, en))
            pick = np.argmin(np.stack(costs), axis=0)
            best = np.where(pick[:, None] == 1, lo + 1.0, lo)
        else:  # per reference, greedily
            for j in range(nr):
                costs = []
                for d in (0.0, 1.0):
                    c = best.copy()
                    c[:, j] = lo[:, j] + d
                    en = A @ e + B @ ((c - x) / scale).T
                    costs.append(np.einsum("il,ij,jl->l", en, W, en))
                best[:, j] = lo[:, j] + np.argmin(np.stack(costs), axis=0)
        if u_lim is not None and u_ref is not None and nu > 0:
            best = _clamp_u(best, x, scale, u_ref[:, k, :] + (Cu @ e).T, Du, u_lim)
        q[:, k, :] = best.astype(np.int64)
        e = A @ e + B @ ((best - x) / scale).T
    q = np.clip(q, -32767, 32767)
    return q, shifts


def _clamp_u(
    best: Array, x: Array, scale: Array, u0: Array, Du: Array, lim: tuple[float, float]
) -> Array:
    """Move each row's int16 sample by the fewest LSBs that keep ``u`` within ``lim``.

    ``u = u0 + (q / scale - x / scale) D_u^T`` per row; ``u0`` (L, n_u) is the
    float plant input plus the fed-back error.  Rows already inside keep ``best``.
    """
    lo, hi = lim
    tol = 1e-9 * max(1.0, abs(lo), abs(hi))
    u = u0 + ((best - x) / scale) @ Du.T
    bad = np.flatnonzero(np.any((u < lo - tol) | (u > hi + tol), axis=1))
    out = best.copy()
    for i in bad:
        xi, si, ui = x[i], scale[i], u0[i]

        def inside(c: Array, xi: Array = xi, si: Array = si, ui: Array = ui) -> bool:
            v = ui + ((c - xi) / si) @ Du.T
            return bool(np.all((v >= lo - tol) & (v <= hi + tol)))

        found = False
        for step in range(1, _CLAMP_LSB + 1):
            for j in range(best.shape[1]):
                for sgn in (1.0, -1.0):
                    c = best[i].copy()
                    c[j] += sgn * step
                    if abs(c[j]) <= 32767 and inside(c):
                        out[i], found = c, True
                        break
                if found:
                    break
            if found:
                break
    return out


def _ref_names(loop: Any) -> tuple[str, ...]:
    nr = int(loop.n_r)
    if nr == 1:
        return ("r",)
    names = []
    for j in range(nr):
        base = "r1" if j in tuple(loop.r1) else "r2"
        names.append(base)
    if len(set(names)) < nr:
        names = [f"{b}_{j}" for j, b in enumerate(names)]
    return tuple(names)


def verify_seek_table(
    table: Any,
    loops: Sequence[Any],
    settle_band: float,
    *,
    scaling: ScalingChoice = "auto",
    tolerance: int = 1,
    u_max: Any = None,
) -> SeekTableCheck:
    """Simulate a seek table in float and int16 on every loop and choose the int16 scaling.

    Parameters
    ----------
    table : SeekTable
        From :func:`servoshape.seek.seek_table` (every row feasible).
    loops : sequence of ClosedLoop
        The loop the table was designed for first, then any others to check
        (e.g. the plant's other variants); same inputs and ``dt``.
    settle_band : float
        The settle half-width the table was designed for (output units).
    scaling : {"auto", "array", "row"}
        int16 scaling: ``"auto"`` tries one shift per array, then one per row.
    tolerance : int
        Samples an int16 row may settle after its float row (default 1).
    u_max : float or (lo, hi), optional
        Plant-input limit the table was designed for (plant-input units).
        The int16 references are rounded with it as a hard clamp, the int16
        ``u`` row is clamped to it, and a row whose int16 reference drives the
        design loop's plant input beyond it (or another loop's beyond
        ``max(u_max, its float peak)``) fails the check.

    Returns
    -------
    SeekTableCheck
        ``ok`` False (with ``message`` naming the row) when no scaling tried
        keeps every row within ``tolerance`` (and ``u_max``).

    Raises
    ------
    ParameterError
        No loops, an infeasible row (``k* < 0``), loops of different sizes or
        sample periods, a bad ``scaling`` or ``tolerance``.

    Examples
    --------
    >>> from servoshape.lti import DiscreteModel
    >>> from servoshape.seek import ClosedLoop, seek_table
    >>> G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> loop = ClosedLoop.from_plant(G)
    >>> tab = seek_table(loop, [1.0, 4.0], 0.05, u_max=1.0, horizon=30, control_horizon=15,
    ...                  energy=False)
    >>> chk = verify_seek_table(tab, [loop], 0.05)
    >>> chk.ok, chk.scaling, chk.settle_float[0].tolist(), chk.settle_int16[0].tolist()
    (True, 'array', [2, 4], [2, 4])
    """
    if not loops:
        msg = "verify_seek_table: pass at least one closed loop (the design loop first)"
        raise ParameterError(msg)
    if scaling not in ("auto", "array", "row"):
        msg = f"scaling must be 'auto', 'array' or 'row'; got {scaling!r}"
        raise ParameterError(msg)
    if int(tolerance) != tolerance or tolerance < 0:
        msg = f"tolerance must be an integer >= 0 (samples); got {tolerance!r}"
        raise ParameterError(msg)
    eps = float(settle_band)
    if not (math.isfinite(eps) and eps > 0):
        msg = f"settle_band must be finite and > 0; got {settle_band!r}"
        raise ParameterError(msg)
    design = loops[0]
    for i, lp in enumerate(loops[1:], start=1):
        if lp.n_r != design.n_r or not math.isclose(lp.dt, design.dt, rel_tol=1e-9):
            msg = (
                f"loop {i} has {lp.n_r} references and dt={lp.dt:g} s; the design loop has "
                f"{design.n_r} and dt={design.dt:g} s; check the same table on like loops"
            )
            raise ParameterError(msg)
    lengths = np.asarray(table.lengths, dtype=float)
    ks = np.asarray(table.k_star, dtype=int)
    bad = np.flatnonzero(ks == NEVER)
    if bad.size:
        i = int(bad[0])
        msg = (
            f"row {i} (length {lengths[i]:g}) is infeasible (no reference settles within "
            f"+-{eps:g} inside the horizon); a firmware table needs every row"
        )
        raise ParameterError(msg)
    M, N = int(table.control_horizon), int(table.horizon)
    # rows may hold different control horizons (grown rows): each is extended to the
    # table's M with its residual r_s, which is what its design applies after its own M
    nr_ = int(design.n_r)
    rows_ = []
    for ri, t in zip(table.r, lengths):
        a = np.asarray(ri, dtype=float).reshape(-1, nr_)
        if a.shape[0] < M:
            a = np.vstack([a, np.tile(design.residual(float(t)), (M - a.shape[0], 1))])
        rows_.append(a[:M])
    r = np.stack(rows_)
    Rf = _full(design, r, lengths, N)
    _, u_full = _batch_sim(design, Rf)
    u = u_full[:, :M, :]
    ulim = _u_limit(u_max)
    sims_f = [_batch_sim(lp, _full(lp, r, lengths, N)) for lp in loops]
    sf = np.stack([_settle(y, lengths, eps) for y, _u in sims_f])
    # the float peak |u| per loop and row: the int16 rows may not exceed the limit (design
    # loop) or the larger of the limit and the float peak (other variants)
    peak_f = np.stack([np.max(np.abs(uu), axis=(1, 2)) for _y, uu in sims_f])
    names = _ref_names(design)
    order: list[Scaling] = ["array", "row"] if scaling == "auto" else [scaling]
    tried: dict[str, list[int]] = {}
    result: tuple[Any, ...] | None = None
    for mode in order:
        r_q, r_shift = _shaped_quantise(design, r, mode, N, u, ulim)
        rb = np.stack([dequantise(r_q[:, :, j], r_shift[:, j]) for j in range(r.shape[2])], 2)
        sims_q = [_batch_sim(lp, _full(lp, rb, lengths, N)) for lp in loops]
        sq = np.stack([_settle(y, lengths, eps) for y, _u in sims_q])
        over = np.zeros(lengths.size, dtype=bool)
        if ulim is not None:
            tol = 1e-9 * max(1.0, abs(ulim[0]), abs(ulim[1]))
            for v, (_y, uu) in enumerate(sims_q):
                if v == 0:
                    bad_u = np.any((uu < ulim[0] - tol) | (uu > ulim[1] + tol), axis=(1, 2))
                else:
                    cap = np.maximum(max(abs(ulim[0]), abs(ulim[1])), peak_f[v])
                    bad_u = np.max(np.abs(uu), axis=(1, 2)) > cap + tol
                over |= bad_u
        # quantisation must not break what the float design achieves: on the design
        # loop always; on another variant where the float row settles by k* (a
        # variant the float design does not hold is reported, not judged)
        held = sf <= ks[None, :] + int(tolerance)
        held[0] = True
        # on the design loop a row that never settles (float or int16) fails too
        never0 = (sq[0] == NEVER) | (sf[0] == NEVER)
        late = np.flatnonzero(np.any((sq > sf + int(tolerance)) & held, axis=0) | never0 | over)
        tried[mode] = late.tolist()
        result = (mode, r_q, r_shift, rb, sq, late, over)
        if not late.size:
            break
    assert result is not None
    mode, r_q, r_shift, rb, sq, late, over = result
    uqs, ushs = [], []
    for j in range(u.shape[2]):
        q, sh = quantise_int16(u[:, :, j], mode)
        if ulim is not None:  # the decoded u row never exceeds the limit
            s2 = np.broadcast_to(np.asarray(sh, dtype=float), (u.shape[0],))[:, None]
            q = np.clip(q, np.ceil(ulim[0] * 2.0**s2), np.floor(ulim[1] * 2.0**s2)).astype(np.int64)
        uqs.append(q)
        ushs.append(np.broadcast_to(sh, (u.shape[0],)))
    u_q = np.stack(uqs, axis=2)
    u_shift = np.stack(ushs, axis=1).astype(int)
    ub = np.stack([dequantise(u_q[:, :, j], u_shift[:, j]) for j in range(u.shape[2])], 2)
    r_err = float(np.max(np.abs(rb - r)))
    ok = not late.size
    failed = None if ok else int(late[0])
    message = ""
    if failed is not None and over[failed]:
        message = (
            f"row {failed} (length {lengths[failed]:g}): the int16 reference drives the plant "
            f"input beyond u_max {ulim} even with the limit as a clamp ({mode} scaling); "
            "lower u_max in the design (a margin for the int16 rounding) or export float only"
        )
    elif failed is not None:
        v = int(np.argmax(sq[:, failed] - sf[:, failed]))
        row_err = float(np.max(np.abs(rb[failed] - r[failed])))
        kq, kf = int(sq[v, failed]), int(sf[v, failed])
        q_at = "never settles" if kq == NEVER else f"settles at sample {kq}"
        f_at = "never" if kf == NEVER else f"at {kf}"
        message = (
            f"row {failed} (length {lengths[failed]:g}): the int16 reference {q_at} "
            f"on loop {v}, the float one {f_at} (more than {int(tolerance)} later, or never) "
            f"with {'/'.join(order)} scaling (shift "
            f"{int(r_shift[failed].min())}, max error {row_err:.2e} vs band {eps:g}, peak "
            f"|r| {float(np.max(np.abs(r[failed]))):.3g}); widen the settle band, bound the "
            "reference (r_max, dr_max) or export float only"
        )
    return SeekTableCheck(
        ok=ok,
        scaling=mode,
        names=names,
        r=r,
        u=u,
        r_q=r_q,
        u_q=u_q,
        r_shift=r_shift,
        u_shift=u_shift,
        r_error=r_err,
        u_error=float(np.max(np.abs(ub - u))),
        settle_float=sf,
        settle_int16=sq,
        tried=tried,
        failed_row=failed,
        message=message,
        lengths=lengths,
        k_star=ks,
        dt=float(design.dt),
        settle_band=eps,
        tolerance=int(tolerance),
        horizon=N,
    )


def export_seek_table(
    path: str | Path,
    check: SeekTableCheck,
    *,
    prefix: str = "seek",
    units: str = "output units",
    u_units: str = "plant-input units",
    metadata: dict[str, Any] | None = None,
    minimal: Any = None,
) -> Any:
    """Write a verified seek table (refuses one whose check failed; nothing is written).

    Arrays: ``length`` (L), ``k_star`` (L), ``settle_float``/``settle_int16``
    (settle samples on the design loop), and per reference ``r`` (L, M) and
    the plant input ``u`` (L, M).  A C header holds them in float and int16
    with the scaling of ``check`` (per-row shifts ``NAME_q_shift[L]``) and
    documents units, scaling, ``dt``, lengths and settle samples.

    Parameters
    ----------
    path : str or Path
        ``.h``, ``.npz``, ``.json`` or ``.csv`` (CSV: the 1-D columns only).
    check : SeekTableCheck
        From :func:`verify_seek_table`.
    prefix : str
        C identifier prefix (``PREFIX_r``, ``PREFIX_R_ROWS`` ...).
    units, u_units : str
        Units of the lengths/references and of the plant input (documented).
    metadata : dict, optional
        Further scalars for the file (limits, horizons).
    minimal : array_like of bool, shape (L,), optional
        ``k*`` certified minimal per row (written as ``minimal`` 0/1).

    Returns
    -------
    ExportResult

    Raises
    ------
    InfeasibleError
        A C header whose ``check.ok`` is False (the message names the row);
        the float formats hold no int16 values and are written regardless.

    Examples
    --------
    >>> import os, tempfile
    >>> from servoshape.lti import DiscreteModel
    >>> from servoshape.seek import ClosedLoop, seek_table
    >>> G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> loop = ClosedLoop.from_plant(G)
    >>> tab = seek_table(loop, [1.0, 4.0], 0.05, u_max=1.0, horizon=30, control_horizon=15,
    ...                  energy=False)
    >>> res = export_seek_table(os.path.join(tempfile.mkdtemp(), "t.h"),
    ...                         verify_seek_table(tab, [loop], 0.05), prefix="demo")
    >>> res.identifiers["r"], res.format
    ('demo_r', 'h')
    """
    fmt = Path(path).suffix.lower()
    if fmt == ".h" and not check.ok:
        raise InfeasibleError(f"seek-table export refused: {check.message}")
    arrays: dict[str, Any] = {
        "length": check.lengths,
        "k_star": check.k_star.astype(float),
        "minimal": np.asarray(minimal if minimal is not None else np.zeros(0), dtype=float),
        "settle_float": check.settle_float[0].astype(float),
        "settle_int16": check.settle_int16[0].astype(float),
    }
    scaling: dict[str, Scaling] = {}
    if minimal is None:
        del arrays["minimal"]
    if fmt != ".h":  # float formats hold no int16 values
        del arrays["settle_int16"]
    shifts: dict[str, int] = {"k_star": 0, "minimal": 0, "settle_float": 0, "settle_int16": 0}
    if fmt != ".csv":
        for j, name in enumerate(check.names):
            arrays[name] = check.r[:, :, j]
            scaling[name] = "row" if check.scaling == "row" else "array"
            if check.scaling == "array":
                shifts[name] = int(check.r_shift[0, j])
        for j in range(check.u.shape[2]):
            name = "u" if check.u.shape[2] == 1 else f"u_{j}"
            arrays[name] = check.u[:, :, j]
            scaling[name] = "row" if check.scaling == "row" else "array"
            if check.scaling == "array":
                shifts[name] = int(check.u_shift[0, j])
    L, M = check.r.shape[0], check.r.shape[1]
    meta = {"dt": check.dt, "settle_band": check.settle_band, "units": units, "u_units": u_units}
    meta.update(metadata or {})
    rows = ", ".join(
        f"{check.lengths[i]:g}: k* {int(check.k_star[i])}, settle float/int16 "
        f"{settle_json(check.settle_float[0, i])}/{settle_json(check.settle_int16[0, i])}"
        for i in range(min(L, 50))
    )
    sc = (
        "one Q shift per row: NAME_q[i][j] = round(NAME[i][j] * 2^NAME_q_shift[i])"
        if check.scaling == "row"
        else "one Q shift per array: NAME_q = round(NAME * 2^NAME_Q_SHIFT)"
    )
    doc = [
        f"Seek table: {L} lengths x {M} reference samples, dt = {check.dt:.9g} s "
        f"({1.0 / check.dt:.6g} Hz).",
        f"Units: length and {', '.join(check.names)} in {units}; u in {u_units}; "
        "k_star and settle_* in samples.",
        f"Row i: apply {', '.join(check.names)}[i][0..{M - 1}], then hold the set point at "
        f"length[i] (feed-forward 0); u[i] is the plant input the design loop expects.",
        f"Settle band +-{check.settle_band:g} {units}; int16 scaling: {sc}; the references "
        "are rounded with error feedback through the loop (|q - x 2^s| < 1 LSB).",
        f"Verified before writing: every int16 row settles within {check.tolerance} sample(s) "
        f"of its float row on {check.settle_float.shape[0]} loop(s) (max |r - r_q/2^s| "
        f"{check.r_error:.3e}, |u - u_q/2^s| {check.u_error:.3e}).",
        f"Rows (length: k*, settle float/int16): {rows}" + (" ..." if L > 50 else ""),
    ]
    quantised: dict[str, tuple[Array, Array]] = {}
    if fmt == ".h":
        for j, name in enumerate(check.names):
            quantised[name] = (check.r_q[:, :, j], check.r_shift[:, j])
        for j in range(check.u.shape[2]):
            name = "u" if check.u.shape[2] == 1 else f"u_{j}"
            quantised[name] = (check.u_q[:, :, j], check.u_shift[:, j])
    return export_arrays(
        path,
        arrays,
        metadata=meta,
        shifts=shifts,
        prefix=prefix,
        scaling=scaling,
        doc=doc,
        quantised=quantised,
    )


# ----------------------------------------------------------------------------- add-on loop
def _l1(loop: Any, n: int) -> Array:
    """``sum_k |h_j(k)|`` of the reference -> plant-output impulse responses, shape (n_r,)."""
    h = loop.markov(n)[:, 0, :]
    return np.asarray(np.sum(np.abs(h), axis=0))


def firmware_seek_table(
    loop: Any,
    lengths: Any,
    settle_band: float,
    *,
    loops: Sequence[Any] = (),
    scaling: ScalingChoice = "auto",
    tolerance: int = 1,
    **options: Any,
) -> tuple[Any, SeekTableCheck, Any]:
    """A seek table whose int16 form is verified: guard band, int16 scaling, simulation.

    A minimum-time reference rides the settle band's edge, so any rounding
    of it can push the output just outside (a 1e-4 error then costs tens of
    samples).  The int16 table is therefore designed for the band
    ``eps - delta`` with ``delta = sum_j 2^-(s_j + 1) ||h_j||_1`` (the worst
    output error of a rounding of at most half an LSB, ``h_j`` the reference
    ``j`` -> output impulse response), then verified by
    :func:`verify_seek_table` on ``[loop, *loops]`` against the band ``eps``:
    each row must settle within ``tolerance`` samples of its float row and of
    the float design for ``eps``.

    Parameters
    ----------
    loop : ClosedLoop
        The design loop.
    lengths : array_like, shape (L,)
        Seek lengths.
    settle_band : float
        Settle half-width ``eps``.
    loops : sequence of ClosedLoop
        Further loops to verify on (plant variants).
    scaling : {"auto", "array", "row"}
        int16 scaling tried (auto: per array, then per row).
    tolerance : int
        Samples an int16 row may settle after its float row.
    **options
        Passed to :func:`servoshape.seek.seek_table` (limits, horizons, energy).

    Returns
    -------
    ideal : SeekTable
        The float design for ``eps``.
    check : SeekTableCheck
        The verification of the exported (guarded) table; ``settle_float``
        row 0 is the ideal design's settle sample.
    table : SeekTable
        The table exported (designed for ``eps - delta``).

    Examples
    --------
    >>> from servoshape.lti import DiscreteModel
    >>> from servoshape.seek import ClosedLoop
    >>> G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> ideal, chk, tab = firmware_seek_table(ClosedLoop.from_plant(G), [1.0, 4.0], 0.05,
    ...     u_max=1.0, horizon=30, control_horizon=15, energy=False)
    >>> chk.ok, ideal.k_star.tolist(), chk.settle_int16[0].tolist()
    (True, [2, 4], [2, 4])
    """
    from .seek import seek_table

    eps = float(settle_band)
    ideal = seek_table(loop, lengths, eps, **options)
    bad = np.flatnonzero(ideal.k_star == NEVER)
    if bad.size:
        i = int(bad[0])
        msg = (
            f"row {i} (length {ideal.lengths[i]:g}) is infeasible: no reference settles within "
            f"+-{eps:g} inside the horizon M = {ideal.control_horizon}, N = {ideal.horizon}; "
            "widen the settle band, relax the limits or lengthen the horizon"
        )
        raise InfeasibleError(msg, suggestion="widen the settle band or lengthen the horizon")
    M = int(ideal.control_horizon)
    l1 = _l1(loop, int(ideal.horizon))
    opts = dict(options)
    # the guarded redesign keeps the float design's horizons (a key passed as None
    # would otherwise let it pick its own, and the header would describe another table)
    if opts.get("control_horizon") is None:
        opts["control_horizon"] = M
    if opts.get("horizon") is None:
        opts["horizon"] = int(ideal.horizon)
    opts["grow"] = False
    order: list[Scaling] = ["array", "row"] if scaling == "auto" else [scaling]
    last: tuple[SeekTableCheck, Any] | None = None
    tried: dict[str, list[int]] = {}
    coarse = ""
    for mode in order:
        # the guard: the output error the rounding of the float design actually causes
        # (the worst-case bound sum 2^-(s+1) ||h||_1 is ~30x larger on HDD loops), doubled
        # until the redesigned table verifies (each redesign rounds differently)
        base = verify_seek_table(ideal, [loop], eps, scaling=mode, tolerance=tolerance)
        delta = _rounding_effect(loop, ideal, base)
        # the plant input's guard: the redesign keeps the rounding's effect on u inside
        # u_max, so the clamp of the int16 rounding rarely has to act
        ulim = _u_limit(options.get("u_max"))
        du_g = _u_rounding_effect(loop, ideal, base) if ulim is not None else 0.0
        bound = float(np.max(np.sum(2.0 ** (-base.r_shift - 1.0) * l1[None, :], axis=1)))
        delta = min(max(delta, 1e-12 * eps), bound)
        for _ in range(_GUARD_STEPS):
            if delta >= 0.5 * eps:
                break
            if ulim is not None and du_g > 0 and ulim[0] + du_g < 0 < ulim[1] - du_g:
                opts["u_max"] = (ulim[0] + du_g, ulim[1] - du_g)
            tab = seek_table(loop, lengths, eps - delta, **opts) if delta > 0 else ideal
            bad = np.flatnonzero(tab.k_star == NEVER)
            if bad.size:
                i = int(bad[0])
                msg = (
                    f"row {i} (length {tab.lengths[i]:g}): infeasible with the int16 guard "
                    f"band +-{eps - delta:g} (band {eps:g} - rounding effect {delta:.3g}); "
                    "widen the band or lengthen the horizon"
                )
                raise InfeasibleError(msg)
            chk = verify_seek_table(
                tab, [loop, *loops], eps, scaling=mode, tolerance=tolerance,
                u_max=options.get("u_max"),
            )  # fmt: skip
            late = np.flatnonzero(chk.settle_int16[0] > ideal.k_star + int(tolerance))
            if chk.ok and late.size:
                i = int(late[0])
                msg = (
                    f"row {i} (length {chk.lengths[i]:g}): the int16 reference settles at "
                    f"sample {settle_json(chk.settle_int16[0, i])}, the float design at "
                    f"{int(ideal.k_star[i])} (the guard band +-{eps - delta:.3g} for {mode} "
                    f"scaling costs more than {int(tolerance)} sample); widen the settle band "
                    "or bound the reference (r_max, dr_max)"
                )
                chk = _replace(chk, ok=False, failed_row=i, message=msg)
                last = (chk, tab)
                break  # a wider guard only costs more samples
            last = (chk, tab)
            if chk.ok:
                break
            delta *= 2.0
            du_g *= 2.0
        if last is None:
            coarse = (
                f"int16 resolution too coarse: rounding the reference ({mode} scaling) moves "
                f"the output by {delta:.3g}, over half the settle band {eps:g}; widen the band "
                "or bound the reference (r_max, dr_max)"
            )
            tried[mode] = list(range(len(ideal.lengths)))
            continue
        tried[mode] = [] if last[0].ok else [int(last[0].failed_row or 0)]
        if last[0].ok:
            break
    if last is None:
        raise InfeasibleError(coarse)
    last = (_replace(last[0], tried=tried), last[1])
    assert last is not None
    return ideal, last[0], last[1]


def _rounding_effect(loop: Any, tab: Any, chk: SeekTableCheck) -> float:
    """``max |y_int16 - y_float|`` over the table's rows and samples on ``loop``."""
    N = int(tab.horizon)
    rb = np.stack(
        [dequantise(chk.r_q[:, :, j], chk.r_shift[:, j]) for j in range(chk.r.shape[2])], 2
    )
    yf = _batch_sim(loop, _full(loop, chk.r, chk.lengths, N))[0]
    yq = _batch_sim(loop, _full(loop, rb, chk.lengths, N))[0]
    return float(np.max(np.abs(yq - yf)))


def _u_rounding_effect(loop: Any, tab: Any, chk: SeekTableCheck) -> float:
    """``max |u_int16 - u_float|`` (plant input) over the table's rows and samples on ``loop``."""
    N = int(tab.horizon)
    rb = np.stack(
        [dequantise(chk.r_q[:, :, j], chk.r_shift[:, j]) for j in range(chk.r.shape[2])], 2
    )
    uf = _batch_sim(loop, _full(loop, chk.r, chk.lengths, N))[1]
    uq = _batch_sim(loop, _full(loop, rb, chk.lengths, N))[1]
    return float(np.max(np.abs(uq - uf))) if uq.size else 0.0


def _replace(chk: SeekTableCheck, **changes: Any) -> SeekTableCheck:
    import dataclasses

    return dataclasses.replace(chk, **changes)


# ----------------------------------------------------------------------------- add-on loop

_F_GUARD = 8  # internal fractional bits above the finer of the y and u formats
_K_SHIFT = 14  # the gain k in Q14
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


def _c_source(fw: AddOnFirmware) -> str:
    """The C99 header of :meth:`AddOnFirmware.c_source`."""
    P = fw.prefix
    U = P.upper()
    ni, nq = fw.inv_sos.shape[0], fw.q_sos.shape[0]
    li, lq, m = fw.inv_lag, fw.q_lag, fw.delay

    def rows_real(sos: Array) -> str:
        return ",\n".join(
            "    {" + ", ".join(c_literal(v, "double") for v in row[[0, 1, 2, 4, 5]]) + "}"
            for row in sos
        )

    def rows_int(q: Array) -> str:
        return ",\n".join("    {" + ", ".join(str(int(v)) for v in row) + "}" for row in q)

    err = fw.error
    ver = (
        f" * Verified in closed loop ({int(err['samples'])} samples): max |u_int16 - u_float| = "
        f"{err['u_max_abs_error']:.3e} (peak |u| {err['u_peak']:.3g}), max |y_int16 - y_float| "
        f"= {err['y_max_abs_error']:.3e} (peak |y| {err['y_peak']:.3g}).\n"
        if err
        else " * Not verified in a closed loop (no plant given).\n"
    )
    bands = ", ".join(f"{b:g}" for b in fw.bands_hz)
    return f"""/* Generated by servoshape.firmware: the add-on loop of Chen et al. (2013), Fig. 2.
 * Per sample, from the measured output y and the baseline controller's command c:
 *   uhat = (z^-m P^-1) y;  w = uhat - u(k - m);  v = k (Q/k) w;  u = c - v.
 * dt = {fw.dt:.9g} s ({1.0 / fw.dt:.6g} Hz); m = {m} samples; k = {fw.gain:.9g};
 * Q bands (Hz): {bands}.
 * z^-m P^-1 = z^-{li} x {ni} section(s); Q/k = z^-{lq} x {nq} section(s); sections hold
 * b0 b1 b2 a1 a2 of (b0 + b1 z^-1 + b2 z^-2)/(1 + a1 z^-1 + a2 z^-2), direct form II transposed.
 * Float: {P}_step(); {P}_real is float unless {U}_REAL is defined (e.g. -D{U}_REAL=double).
 * int16: {P}_step_q(): y_q = round(y 2^{fw.y_shift}) (|y| <= {fw.y_max:.4g}), c_q and u_q =
 * round(2^{fw.u_shift} x) (|u| <= {fw.u_max:.4g}), saturated at +-32767; int16 coefficients with
 * one shift per section, int64 signals with {fw.frac_bits} fractional bits, k in Q{_K_SHIFT};
 * assumes an arithmetic right shift of negative integers.
{ver} */
#ifndef {U}_ADDON_H
#define {U}_ADDON_H

#include <stdint.h>
#include <string.h>

#ifndef {U}_REAL
#define {U}_REAL float
#endif
typedef {U}_REAL {P}_real;

#define {U}_M {m}
#define {U}_INV_SECTIONS {ni}
#define {U}_Q_SECTIONS {nq}
#define {U}_INV_LAG {li}
#define {U}_Q_LAG {lq}
#define {U}_K {c_literal(fw.gain, "double")}
#define {U}_Y_SHIFT {fw.y_shift}
#define {U}_U_SHIFT {fw.u_shift}
#define {U}_FRAC_BITS {fw.frac_bits}
#define {U}_K_Q {fw.k_q}
#define {U}_K_SHIFT {_K_SHIFT}

static const {P}_real {P}_inv_sos[{ni}][5] = {{
{rows_real(fw.inv_sos)}
}};
static const {P}_real {P}_q_sos[{nq}][5] = {{
{rows_real(fw.q_sos)}
}};
static const int16_t {P}_inv_sos_q[{ni}][5] = {{
{rows_int(fw.inv_q)}
}};
static const int8_t {P}_inv_sos_shift[{ni}] = {{{", ".join(str(int(v)) for v in fw.inv_shift)}}};
static const int16_t {P}_q_sos_q[{nq}][5] = {{
{rows_int(fw.q_q)}
}};
static const int8_t {P}_q_sos_shift[{nq}] = {{{", ".join(str(int(v)) for v in fw.q_shift)}}};

typedef struct {{
    {P}_real si[{ni}][2];
    {P}_real sq[{nq}][2];
    {P}_real li[{max(li, 1)}];
    {P}_real lq[{max(lq, 1)}];
    {P}_real ud[{max(m, 1)}];
}} {P}_state;

typedef struct {{
    int64_t si[{ni}][2];
    int64_t sq[{nq}][2];
    int64_t li[{max(li, 1)}];
    int64_t lq[{max(lq, 1)}];
    int64_t ud[{max(m, 1)}];
}} {P}_state_q;

static inline void {P}_init({P}_state *st) {{ memset(st, 0, sizeof(*st)); }}
static inline void {P}_init_q({P}_state_q *st) {{ memset(st, 0, sizeof(*st)); }}

static inline {P}_real {P}_sos_(const {P}_real (*c)[5], {P}_real (*s)[2], int n, {P}_real x) {{
    for (int i = 0; i < n; i++) {{
        {P}_real y = c[i][0] * x + s[i][0];
        s[i][0] = c[i][1] * x - c[i][3] * y + s[i][1];
        s[i][1] = c[i][2] * x - c[i][4] * y;
        x = y;
    }}
    return x;
}}

static inline {P}_real {P}_lag_({P}_real *buf, int n, {P}_real x) {{
    if (n == 0) return x;
    {P}_real out = buf[n - 1];
    for (int j = n - 1; j > 0; j--) buf[j] = buf[j - 1];
    buf[0] = x;
    return out;
}}

/* One sample: measured output y, baseline command c -> command u for the plant. */
static inline {P}_real {P}_step({P}_state *st, {P}_real y, {P}_real c) {{
    {P}_real uhat = {P}_sos_({P}_inv_sos, st->si, {U}_INV_SECTIONS, y);
    {P}_real qo;
    uhat = {P}_lag_(st->li, {U}_INV_LAG, uhat);
    {P}_real udel = {U}_M > 0 ? st->ud[{U}_M > 0 ? {U}_M - 1 : 0] : ({P}_real)0;
    {P}_real w = uhat - udel;
    qo = {P}_lag_(st->lq, {U}_Q_LAG, {P}_sos_({P}_q_sos, st->sq, {U}_Q_SECTIONS, w));
    {P}_real v = ({P}_real){U}_K * qo;
    {P}_real u = c - v;
    (void){P}_lag_(st->ud, {U}_M, u);
    return u;
}}

static inline int64_t {P}_rsh_(int64_t a, int s) {{
    return s > 0 ? (a + ((int64_t)1 << (s - 1))) >> s : a * ((int64_t)1 << -s);
}}

static inline int64_t {P}_sos_q_(const int16_t (*c)[5], const int8_t *h, int64_t (*s)[2],
                                 int n, int64_t x) {{
    for (int i = 0; i < n; i++) {{
        int64_t y = {P}_rsh_((int64_t)c[i][0] * x + s[i][0], h[i]);
        s[i][0] = (int64_t)c[i][1] * x - (int64_t)c[i][3] * y + s[i][1];
        s[i][1] = (int64_t)c[i][2] * x - (int64_t)c[i][4] * y;
        x = y;
    }}
    return x;
}}

static inline int64_t {P}_lag_q_(int64_t *buf, int n, int64_t x) {{
    if (n == 0) return x;
    int64_t out = buf[n - 1];
    for (int j = n - 1; j > 0; j--) buf[j] = buf[j - 1];
    buf[0] = x;
    return out;
}}

/* One sample in int16: y_q, c_q in their formats -> u_q (saturated at +-32767). */
static inline int16_t {P}_step_q({P}_state_q *st, int16_t y_q, int16_t c_q) {{
    const int F = {U}_FRAC_BITS;
    int64_t x = {P}_rsh_((int64_t)y_q, {U}_Y_SHIFT - F);
    int64_t uhat = {P}_sos_q_({P}_inv_sos_q, {P}_inv_sos_shift, st->si, {U}_INV_SECTIONS, x);
    uhat = {P}_lag_q_(st->li, {U}_INV_LAG, uhat);
    int64_t udel = {U}_M > 0 ? st->ud[{U}_M > 0 ? {U}_M - 1 : 0] : 0;
    int64_t w = uhat - udel;
    int64_t qo = {P}_sos_q_({P}_q_sos_q, {P}_q_sos_shift, st->sq, {U}_Q_SECTIONS, w);
    qo = {P}_lag_q_(st->lq, {U}_Q_LAG, qo);
    int64_t v = {P}_rsh_((int64_t){U}_K_Q * qo, {U}_K_SHIFT);
    int64_t u = {P}_rsh_((int64_t)c_q, {U}_U_SHIFT - F) - v;
    int64_t uq = {P}_rsh_(u, F - {U}_U_SHIFT);
    if (uq > 32767) uq = 32767;
    if (uq < -32767) uq = -32767;
    (void){P}_lag_q_(st->ud, {U}_M, {P}_rsh_(uq, {U}_U_SHIFT - F));
    return (int16_t)uq;
}}

#endif /* {U}_ADDON_H */
"""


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
