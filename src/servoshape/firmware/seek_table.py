"""Firmware seek tables: verified in int16 on every loop before they are written.

Every row's reference ``r`` (``M`` samples, then the hold) is simulated on
every closed loop given (the loop the table was designed for and the plant's
other variants) in float and as the int16 values the header holds; the settle
sample of both is reported per row.  The int16 scaling is chosen from
per-array (one Q shift) and per-row (block floating point, one shift per row)
so that every row settles no more than ``tolerance`` (1) sample after its
float row on every loop; if neither does, the export fails naming the row and
nothing is written.  The plant input ``u`` of every row (simulated on the
design loop) is exported beside ``r``.  :func:`firmware_seek_table` designs a
table whose int16 form verifies (a guard band against the rounding).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..errors import InfeasibleError, ParameterError
from ..export import Scaling, dequantise, export_arrays, quantise_int16
from ..metrics import NEVER, settle_indices, settle_json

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
    # the int16 arrays always carry one shift per row (NAME_q_shift[L]); "array" scaling
    # gives every row the same shift
    sc = "one Q shift per row" if check.scaling == "row" else "one Q shift, the same in every row"
    sc += ": NAME_q[i][j] = NAME[i][j] * 2^NAME_q_shift[i] within 1 LSB"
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


# ----------------------------------------------------------------------------- int16 design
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
    design_band: float | None = None,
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
    design_band : float, optional
        The band the rows are designed for (default ``settle_band``): a
        robust table keeps ``settle_band - design_band`` as margin for the
        drives its models do not describe; the verification is always
        against ``settle_band``.
    **options
        Passed to :func:`servoshape.seek.seek_table` (limits, horizons, energy,
        ``models`` for a table designed on every variant).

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
    from ..seek import seek_table

    eps = float(settle_band)
    eb = eps if design_band is None else float(design_band)
    if not 0.0 < eb <= eps:
        msg = f"design_band must be in (0, settle_band = {eps:g}]; got {design_band!r}"
        raise ParameterError(msg)
    ideal = seek_table(loop, lengths, eb, **options)
    bad = np.flatnonzero(ideal.k_star == NEVER)
    if bad.size:
        i = int(bad[0])
        msg = (
            f"row {i} (length {ideal.lengths[i]:g}) is infeasible: no reference settles within "
            f"+-{eb:g} inside the horizon M = {ideal.control_horizon}, N = {ideal.horizon}; "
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
        delta = min(max(delta, 1e-12 * eb), bound)
        for _ in range(_GUARD_STEPS):
            if delta >= 0.5 * eb:
                break
            if ulim is not None and du_g > 0 and ulim[0] + du_g < 0 < ulim[1] - du_g:
                opts["u_max"] = (ulim[0] + du_g, ulim[1] - du_g)
            # a design band inside the settle band already keeps a margin: the rounding
            # takes its half of it first (the other half stays for the drives)
            d = delta - 0.5 * (eps - eb)
            tab = seek_table(loop, lengths, eb - d, **opts) if d > 0 else ideal
            bad = np.flatnonzero(tab.k_star == NEVER)
            if bad.size:
                i = int(bad[0])
                msg = (
                    f"row {i} (length {tab.lengths[i]:g}): infeasible with the int16 guard "
                    f"band +-{eb - d:g} (band {eb:g} - rounding effect {delta:.3g}); "
                    "widen the band or lengthen the horizon"
                )
                raise InfeasibleError(msg)
            chk = verify_seek_table(
                tab, [loop, *loops], eps, scaling=mode, tolerance=tolerance,
                u_max=options.get("u_max"),
            )  # fmt: skip
            # the int16 rows settle within tolerance of the float design for the band
            # (with a design band: of the guarded design, whose k* the header claims --
            # the margin is the user's, the rounding's cost shows in k*)
            ref_k = ideal.k_star if eb == eps else tab.k_star
            late = np.flatnonzero(chk.settle_int16[0] > ref_k + int(tolerance))
            if chk.ok and late.size:
                i = int(late[0])
                msg = (
                    f"row {i} (length {chk.lengths[i]:g}): the int16 reference settles at "
                    f"sample {settle_json(chk.settle_int16[0, i])}, the float design at "
                    f"{int(ideal.k_star[i])} (the guard band +-{eb - max(d, 0.0):.3g} for {mode} "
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
