"""Fast exact simulation of discrete LTI models (the engine; no plant or loop specifics).

Engine.  A discrete model ``x[k+1] = A x[k] + B u[k]``, ``y = C x + D u`` is
block-diagonalised once into a real modal basis: simple real poles become 1x1
blocks, complex pole pairs 2x2 blocks, and repeated real poles (the rigid-body
double integrator, delay lines at ``z = 0``) blocks ``lam*I + N`` with ``N``
nilpotent.  When all poles are simple this is one eigendecomposition (complex
pairs made real, one inverse); otherwise the repeated-pole clusters are split
off by reordered real Schur forms and Sylvester equations and the simple rest
by one eigendecomposition.  Every block is then run as a low-order recursion
in C by :func:`scipy.signal.lfilter` over the whole record:

* a 2x2 block obeys ``x = (I + q^-1 (A - tr A I)) w / (1 - tr A q^-1 + det A q^-2)``
  with ``w[0] = x0`` and ``w[k] = B u[k-1]`` (Cayley-Hamilton; exact);
* a ``lam*I + N`` block obeys ``x = sum_j (N q^-1)^j (1 - lam q^-1)^-(j+1) w``.

The 1x1 / 2x2 blocks are grouped (poles of well separated angles) into
sections of order <= 8 that act on the outputs directly: per section and
output one ``np.convolve`` per input and one ``lfilter``; ``D u`` rides in the
fastest-decaying section (taps ``+ D den``).  The decomposition is checked
against the original Markov parameters (smaller sections are tried when a
grouping fails); when it is ill conditioned (or a repeated complex pair
appears) the simulation falls back to a plain state recursion (correct,
slower).  Prepared decompositions are kept in a small LRU cache keyed by the
bytes of ``(A, B, C, D)``, so repeated calls on one model skip preparation.

The NSS-type closed loops (multirate benchmark loop, the track-following
evaluation) are built on this engine in :mod:`servoshape.loops.track_following`.
"""

from __future__ import annotations

__all__ = ["simulate", "simulate_many", "uses_fallback"]

import cmath
import hashlib
import threading
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.linalg as sla
from scipy.signal import lfilter

from .errors import DimensionError, ParameterError, check_finite
from .lti import DiscreteModel

Array = np.ndarray

_CLUSTER_TOL = 1e-6  # relative distance below which poles are one cluster
_MAX_COND = 1e12  # largest accepted condition number of the block transformation
_CHECK_TOL = 1e-10  # relative Markov-parameter mismatch that triggers the fallback
_GROUP_SIZES = (4, 3, 2, 1)  # blocks per recursion tried in turn (order <= 2 * size)
_CACHE_SIZE = 64  # prepared decompositions kept (least recently used dropped)
_ONE = np.ones(1)


# --------------------------------------------------------------------------- engine


@dataclass(frozen=True)
class _Block:
    kind: str  # "pair" (1x1 or 2x2 via Cayley-Hamilton), "jordan" (lam I + N), "loop"
    A: Array
    B: Array  # (k, m)
    C: Array  # (p, k)
    Tinv: Array  # (k, n): block state = Tinv @ x
    lam: float = 0.0
    poles: Array | None = None  # eigenvalues of a "pair" block


@dataclass(frozen=True)
class _Section:
    """One recursion ``den(q^-1) y_o = sum_j taps_oj(q^-1) u_j`` of order <= 4."""

    den: Array  # (L,)
    taps: tuple[tuple[tuple[int, Array], ...], ...]  # per output: (input, taps (L,)), nonzero
    free: Array  # (L-1, p, n): free[t, o] @ x0 is added to output o's section input at t
    radius: float = 0.0  # largest pole modulus


@dataclass(frozen=True)
class _Prepared:
    blocks: tuple[_Block, ...]
    D: Array
    n: int
    fallback: bool
    model: DiscreteModel
    sections: tuple[_Section, ...] = ()
    folded: bool = False  # D u is computed inside one section (taps += D den)


def _close(lam: Array) -> Array:
    """Boolean matrix: eigenvalues ``i != j`` closer than the cluster tolerance."""
    mag = np.maximum(1.0, np.abs(lam))
    near = np.abs(lam[:, None] - lam[None, :]) < _CLUSTER_TOL * np.maximum(
        mag[:, None], mag[None, :]
    )
    np.fill_diagonal(near, False)
    return np.asarray(near, dtype=bool)


def _clusters(lam: Array) -> list[list[int]]:
    """Group eigenvalue indices whose mutual distance is below the cluster tolerance."""
    n = lam.size
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in zip(*np.nonzero(np.triu(_close(lam))), strict=True):
        parent[find(int(i))] = find(int(j))
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return list(groups.values())


def _eig_blocks(A: Array) -> list[tuple[Array, Array, Array]] | None:
    """Real modal blocks from one eigendecomposition when all poles are distinct.

    Returns (T_i, Tinv_i, A_i) per real pole (1x1) or complex pair (2x2,
    ``[[a, b], [-b, a]]``), or None when poles cluster or the basis is ill conditioned.
    """
    n = A.shape[0]
    lam, V = np.linalg.eig(A)
    if np.any(_close(lam)):
        return None
    cols: list[Array] = []
    mats: list[Array] = []
    for i in range(n):
        z = lam[i]
        if z.imag == 0.0:
            cols.append(V[:, i : i + 1].real)
            mats.append(np.array([[z.real]]))
        elif z.imag > 0.0:
            v = V[:, i]
            v = v * np.exp(-0.5j * np.angle(v @ v))  # Re v orthogonal to Im v
            cols.append(np.column_stack([v.real, v.imag]))
            mats.append(np.array([[z.real, z.imag], [-z.imag, z.real]]))
    if sum(c.shape[1] for c in cols) != n:
        return None
    T = np.hstack(cols)
    Tinv = np.linalg.inv(T)
    cond = float(np.linalg.norm(T, 1) * np.linalg.norm(Tinv, 1))  # 1-norm condition number
    if not np.isfinite(cond) or cond > _MAX_COND:
        return None
    out = []
    pos = 0
    for c, a in zip(cols, mats, strict=True):
        k = c.shape[1]
        out.append((c, Tinv[pos : pos + k], a))
        pos += k
    return out


def _split_clusters(A: Array, merge_simple: bool = False) -> list[tuple[Array, Array, Array]]:
    """Block-diagonalise ``A`` by eigenvalue clusters: list of (T_i, Tinv_i, A_i).

    With ``merge_simple`` the simple poles (clusters of one pole or one complex
    pair) stay together in the last part, to be split by :func:`_eig_blocks`;
    only the repeated-pole clusters are peeled off by reordered Schur forms.
    """
    n = A.shape[0]
    lam = np.linalg.eigvals(A)
    groups = _clusters(lam)
    # merge each cluster with its conjugate cluster
    reps: list[tuple[list[int], complex, float]] = []
    simple: list[int] = []
    used: set[int] = set()
    for gi, g in enumerate(groups):
        if gi in used:
            continue
        used.add(gi)
        centre = lam[g].mean()
        members = list(g)
        partner = 0
        if abs(centre.imag) > _CLUSTER_TOL * max(1.0, abs(centre)):
            for gj, h in enumerate(groups):
                if gj not in used and abs(lam[h].mean() - np.conj(centre)) < 1e-6 * max(
                    1.0, abs(centre)
                ):
                    used.add(gj)
                    members += h
                    partner = len(h)
                    break
        spread = float(np.max(np.abs(lam[g] - centre)))
        radius = max(2.0 * spread, _CLUSTER_TOL * max(1.0, abs(centre)))
        if merge_simple and len(g) == 1 and partner <= 1:
            simple += members
            continue
        reps.append((members, complex(centre), radius))
    if simple:
        reps.append((simple, 0j, 0.0))  # last: never used to select
    out: list[tuple[Array, Array, Array]] = []
    T_acc = np.eye(n)
    Arem = A.copy()
    remaining = list(range(len(reps)))
    while remaining:
        idx = remaining.pop(0)
        if not remaining:
            out.append((T_acc, np.empty((0, 0)), Arem))
            break
        _members, centre, radius = reps[idx]

        def sel(re: float, im: float, c: complex = centre, r: float = radius) -> bool:
            z = complex(re, im)
            return abs(z - c) <= r or abs(z - np.conj(c)) <= r

        T, Z, k = sla.schur(Arem, output="real", sort=sel)
        m = Arem.shape[0]
        if k == 0 or k == m:
            out.append((T_acc, np.empty((0, 0)), Arem))
            break
        X = sla.solve_sylvester(T[:k, :k], -T[k:, k:], -T[:k, k:])
        S = np.eye(m)
        S[:k, k:] = X
        T_acc_W = T_acc @ (Z @ S)  # Arem = (Z S) blockdiag(T11, T22) (Z S)^-1
        out.append((T_acc_W[:, :k], np.empty((0, 0)), T[:k, :k]))
        T_acc = T_acc_W[:, k:]
        Arem = T[k:, k:]
    # inverse rows: compute from the full transformation at once
    Tfull = np.hstack([t for t, _, _ in out])
    Tinv_full = np.linalg.inv(Tfull)
    res = []
    pos = 0
    for t, _, a in out:
        k = t.shape[1]
        res.append((t, Tinv_full[pos : pos + k], a))
        pos += k
    return res


def _pair_poles(Ac: Array) -> Array | None:
    """Poles of a 1x1 block or of a 2x2 block with a complex pair, else None."""
    k = Ac.shape[0]
    if k == 1:
        return np.array([complex(Ac[0, 0])])
    if k != 2:
        return None
    h = 0.5 * float(Ac[0, 0] + Ac[1, 1])
    disc = h * h - float(Ac[0, 0] * Ac[1, 1] - Ac[0, 1] * Ac[1, 0])
    if disc >= 0.0:
        return None
    w = float(np.sqrt(-disc))
    return np.array([complex(h, w), complex(h, -w)])


def _cluster_parts(A: Array) -> list[tuple[Array, Array, Array]]:
    """Parts (T_i, Tinv_i, A_i) for a matrix with repeated poles (Schur + Sylvester + eig)."""
    for merge in (True, False):
        parts = _split_clusters(A, merge_simple=merge)
        if merge and len(parts) == 1:
            continue  # no repeated cluster: the eigendecomposition path already covers it
        Tfull = np.hstack([t for t, _, _ in parts])
        cond = float(np.linalg.cond(Tfull))
        if not np.isfinite(cond) or cond > _MAX_COND:
            raise np.linalg.LinAlgError(f"modal transformation condition {cond:.3g}")
        out: list[tuple[Array, Array, Array]] = []
        ok = True
        for T, Tinv, Ac in parts:
            if _pair_poles(Ac) is not None:
                out.append((T, Tinv, Ac))
                continue
            sub = _eig_blocks(Ac)
            if sub is None:
                lam = np.linalg.eigvals(Ac)
                ok = ok and bool(np.all(_close(lam) | np.eye(lam.size, dtype=bool)))
                out.append((T, Tinv, Ac))
            else:
                out += [(T @ t, ti @ Tinv, a) for t, ti, a in sub]
        if ok or not merge:
            return out
    raise AssertionError("unreachable")  # pragma: no cover


def _blocks(model: DiscreteModel, parts: list[tuple[Array, Array, Array]]) -> list[_Block]:
    """Classify the parts (T_i, Tinv_i, A_i) into pair, Jordan and plain-loop blocks."""
    B, C = model.B, model.C
    blocks: list[_Block] = []
    for T, Tinv, Ac in parts:
        Bc, Cc = Tinv @ B, C @ T
        k = Ac.shape[0]
        poles = _pair_poles(Ac)
        if poles is not None:
            blocks.append(_Block("pair", Ac, Bc, Cc, Tinv, poles=poles))
            continue
        lam_c = np.linalg.eigvals(Ac)
        if np.max(np.abs(lam_c.imag)) > _CLUSTER_TOL * max(1.0, float(np.max(np.abs(lam_c)))):
            blocks.append(_Block("loop", Ac, Bc, Cc, Tinv))
            continue
        lam = float(np.trace(Ac)) / k
        Nil = Ac - lam * np.eye(k)
        P = np.linalg.matrix_power(Nil, k)
        scale = max(1.0, float(np.max(np.abs(Ac))))
        if float(np.max(np.abs(P))) > 1e-12 * scale**k:
            blocks.append(_Block("loop", Ac, Bc, Cc, Tinv))
        else:
            blocks.append(_Block("jordan", Nil, Bc, Cc, Tinv, lam))
    return blocks


def _checked(model: DiscreteModel, blocks: list[_Block], ref: Array) -> _Prepared | None:
    """Sections for the blocks that reproduce the Markov parameters ``ref``, else None."""
    D, n = model.D, model.n_states
    pairs = [b for b in blocks if b.kind == "pair"]
    tol = _CHECK_TOL * max(float(np.max(np.abs(ref))), 1e-300)
    for size in _GROUP_SIZES:
        secs = _sections(pairs, size) if pairs else []
        if secs is None:
            continue
        for fold in (True, False) if secs and np.any(D) else (False,):
            use = _fold_feedthrough(secs, D) if fold else secs
            prep = _Prepared(tuple(blocks), D, n, False, model, tuple(use), fold)
            if _impulse_error(prep, ref) <= tol:
                return prep
    return None


def _prepare(model: DiscreteModel) -> _Prepared:
    """Decompose ``model`` into blocks for :func:`_run`, with a Markov-parameter check.

    Fast path: one eigendecomposition when all poles are simple.  Otherwise (or
    when its check fails) the repeated-pole clusters (delay states at
    ``z = 0``, rigid-body poles at ``z = 1``) are split off by Schur +
    Sylvester and the rest by one eigendecomposition.  If that fails too, the
    plain state recursion is used.
    """
    n = model.n_states
    if n == 0:
        return _Prepared((), model.D, 0, False, model)
    ref = model.markov(min(2 * n + 2, 80))
    for method in (_eig_blocks, _cluster_parts):
        try:
            parts = method(model.A)
            if parts is None:
                continue
            prep = _checked(model, _blocks(model, parts), ref)
        except (np.linalg.LinAlgError, ValueError, sla.LinAlgError):
            continue
        if prep is not None:
            return prep
    return _Prepared((), model.D, n, True, model)


def _key(model: DiscreteModel) -> bytes:
    """Digest of the model's matrices (shapes and bytes): the cache key."""
    h = hashlib.blake2b(digest_size=20)
    for M in (model.A, model.B, model.C, model.D):
        a = np.ascontiguousarray(M, dtype=float)
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    return h.digest()


_CACHE: OrderedDict[bytes, _Prepared] = OrderedDict()
_CACHE_LOCK = threading.Lock()


def _prepared(model: DiscreteModel) -> _Prepared:
    """:func:`_prepare` through a small LRU cache keyed by the matrices' bytes."""
    key = _key(model)
    with _CACHE_LOCK:
        hit = _CACHE.get(key)
        if hit is not None:
            _CACHE.move_to_end(key)
            return hit
    prep = _prepare(model)
    # keep private copies: the caller may change its arrays in place later
    own = DiscreteModel(model.A.copy(), model.B.copy(), model.C.copy(), model.D.copy(), model.dt)
    prep = replace(prep, D=own.D, model=own)
    with _CACHE_LOCK:
        _CACHE[key] = prep
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    return prep


def _clear_cache() -> None:
    """Forget all prepared decompositions (benchmarks time preparation this way)."""
    with _CACHE_LOCK:
        _CACHE.clear()


def _impulse_error(prep: _Prepared, ref: Array) -> float:
    """Largest deviation of the engine's impulse responses from the Markov parameters.

    Uses the prepared sections' own coefficients (one :func:`lfilter` call per
    section for all inputs and outputs) and runs the other blocks.
    """
    nm, p, m = ref.shape
    H = np.zeros((nm, p, m))
    if not prep.folded:
        H[0] = prep.D
    for sec in prep.sections:
        X = np.zeros((p, m, nm))
        for o, taps in enumerate(sec.taps):
            for j, h in taps:
                X[o, j, : min(h.size, nm)] = h[:nm]
        H += np.asarray(lfilter(_ONE, sec.den, X, axis=-1)).transpose(2, 0, 1)
    others = [b for b in prep.blocks if b.kind != "pair"]
    for j in range(m if others else 0):
        U = np.zeros((m, nm))
        U[j, 0] = 1.0
        for blk in others:
            H[:, :, j] += _run_block(blk, U, None).T
    return float(np.max(np.abs(H - ref)))


def _delay(x: Array, d: int) -> Array:
    """Shift along the last axis by ``d`` samples (zeros in)."""
    if d == 0:
        return x
    out = np.zeros_like(x)
    if d < x.shape[-1]:
        out[..., d:] = x[..., :-d]
    return out


def _run_block(blk: _Block, U: Array, x0: Array | None) -> Array:
    """Output contribution (p, N) of one block for inputs U (m, N)."""
    k = blk.A.shape[0]
    N = U.shape[1]
    p = blk.C.shape[0]
    w = _delay(blk.B @ U, 1)  # w[j] = B u[j-1]
    z0 = blk.Tinv @ x0 if x0 is not None else None
    if z0 is not None:
        w[:, 0] += z0
    if blk.kind == "pair":
        tr = float(np.trace(blk.A))
        if k == 1:
            den = np.array([1.0, -tr])
            rows = w
        else:
            det = float(np.linalg.det(blk.A))
            den = np.array([1.0, -tr, det])
            rows = w + _delay((blk.A - tr * np.eye(2)) @ w, 1)
        if p < k:
            return np.asarray(lfilter([1.0], den, blk.C @ rows, axis=-1))
        return np.asarray(blk.C @ np.asarray(lfilter([1.0], den, rows, axis=-1)))
    if blk.kind == "jordan":
        lam = blk.lam
        small = abs(lam) < 1e-14
        r = w if small else np.asarray(lfilter([1.0], [1.0, -lam], w, axis=-1))
        total = r.copy()
        for _ in range(1, k):
            r = _delay(blk.A @ r, 1)
            if not small:
                r = np.asarray(lfilter([1.0], [1.0, -lam], r, axis=-1))
            total += r
        return np.asarray(blk.C @ total)
    # plain recursion (fallback for one awkward block)
    X = np.empty((k, N))
    x = np.zeros(k) if z0 is None else z0.copy()
    Bu = blk.B @ U
    for j in range(N):
        X[:, j] = x
        x = blk.A @ x + Bu[:, j]
    return np.asarray(blk.C @ X)


def _loop(model: DiscreteModel, U: Array, x0: Array | None) -> Array:
    """Reference state recursion (fallback), U (m, N) -> Y (p, N)."""
    A, B = model.A, model.B
    N = U.shape[1]
    X = np.empty((model.n_states, N))
    x = np.zeros(model.n_states) if x0 is None else x0.copy()
    Bu = B @ U
    for j in range(N):
        X[:, j] = x
        x = A @ x + Bu[:, j]
    return np.asarray(model.C @ X + model.D @ U)


def _group(pairs: list[_Block], size: int) -> list[list[int]]:
    """Blocks per section (``size`` of them, order <= 2 size) with well separated poles.

    Blocks are sorted by pole angle; pairs take the lowest with the highest,
    larger groups take every ``S``-th block (``S`` sections).
    """
    idx = list(range(len(pairs)))
    if size <= 1 or len(idx) < 2:
        return [[i] for i in idx]
    ang = [abs(cmath.phase(b.poles[0])) if b.poles is not None else 0.0 for b in pairs]
    order = sorted(idx, key=lambda i: ang[i])
    if size > 2:
        S = -(-len(order) // size)
        return [order[i::S] for i in range(S)]
    groups: list[list[int]] = []
    lo, hi = 0, len(order) - 1
    while lo < hi:
        groups.append([order[lo], order[hi]])
        lo, hi = lo + 1, hi - 1
    if lo == hi:
        groups.append([order[lo]])
    return groups


def _sections(pairs: list[_Block], size: int) -> list[_Section] | None:
    """Recursions of the 1x1 / 2x2 blocks, ``size`` blocks per section.

    A section with states ``A_g, B_g, C_g`` (block diagonal, order ``L - 1``)
    and denominator ``den`` (product of the blocks' ``1 - tr q^-1 + det q^-2``)
    has numerator ``den * h`` truncated to degree ``L - 1``, with its Markov
    parameters ``h[t] = C_g A_g^(t-1) B_g``, and free response ``den * (C_g A_g^t)``
    truncated to degree ``L - 2``.  Returns None if the product denominator
    loses the blocks' poles (then a smaller ``size`` is tried).
    """
    out = []
    for g in _group(pairs, size):
        blks = [pairs[i] for i in g]
        den = np.array([1.0])
        for blk in blks:
            k = blk.A.shape[0]
            A = blk.A
            tr = float(A[0, 0]) if k == 1 else float(A[0, 0] + A[1, 1])
            d = (
                np.array([1.0, -tr])
                if k == 1
                else np.array([1.0, -tr, float(A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0])])
            )
            den = np.convolve(den, d)
        L = den.size
        if len(g) > 1:
            want = np.concatenate([p for b in blks if (p := b.poles) is not None])
            got = np.roots(den)
            err = float(np.max(np.min(np.abs(got[:, None] - want[None, :]), axis=0)))
            if err > 1e-11 * max(1.0, float(np.max(np.abs(want)))):
                return None
        Ag = np.zeros((L - 1, L - 1))
        pos = 0
        for b in blks:
            k = b.A.shape[0]
            Ag[pos : pos + k, pos : pos + k] = b.A
            pos += k
        Bg = np.vstack([b.B for b in blks])
        Cg = np.hstack([b.C for b in blks])
        Tinv = np.vstack([b.Tinv for b in blks])
        p, m = Cg.shape[0], Bg.shape[1]
        # F[t] = C_g A_g^t (t = 0 .. L-2); h[t] = F[t-1] B_g (t = 1 .. L-1)
        F = np.empty((L - 1, p, Ag.shape[0]))
        F[0] = Cg
        for t in range(1, L - 1):
            F[t] = F[t - 1] @ Ag
        H = np.zeros((L, p, m))
        H[1:] = F @ Bg
        Toe = np.zeros((L, L))  # lower triangular Toeplitz: (Toe @ h)[t] = sum_i den[i] h[t-i]
        for i in range(L):
            Toe[i:, i] = den[: L - i]
        num = np.tensordot(Toe, H, axes=1)
        free = np.tensordot(Toe[: L - 1, : L - 1], F @ Tinv, axes=1)
        taps = tuple(
            tuple((j, np.ascontiguousarray(num[:, o, j])) for j in range(m) if np.any(num[:, o, j]))
            for o in range(p)
        )
        radius = max(abs(b.poles[0]) for b in blks if b.poles is not None)
        out.append(_Section(den, taps, free, radius))
    return out


def _fold_feedthrough(secs: list[_Section], D: Array) -> list[_Section]:
    """Move ``D u`` into the fastest-decaying section: its taps become ``taps + D den``.

    ``(taps + D den) / den = taps / den + D`` exactly; it saves a pass over the
    record per input, and the recursion's rounding stays at the level of that
    section's (small) noise gain.
    """
    i = min(range(len(secs)), key=lambda k: secs[k].radius)
    sec = secs[i]
    taps = []
    for o, row in enumerate(sec.taps):
        by_input = dict(row)
        for j in range(D.shape[1]):
            if D[o, j] != 0.0:
                by_input[j] = by_input.get(j, np.zeros(sec.den.size)) + D[o, j] * sec.den
        taps.append(tuple(sorted(by_input.items(), key=lambda t: t[0])))
    out = list(secs)
    out[i] = replace(sec, taps=tuple(taps))
    return out


def _mix(M: Array, U: Array) -> Array:
    """``M @ U`` for a small (p, m) matrix without BLAS threads (slow on loaded machines)."""
    Y = np.zeros((M.shape[0], U.shape[1]))
    tmp = np.empty(U.shape[1])
    for o in range(M.shape[0]):
        for j in range(M.shape[1]):
            if M[o, j] != 0.0:
                np.multiply(U[j], M[o, j], out=tmp)
                Y[o] += tmp
    return Y


def _run_sections(secs: Sequence[_Section], U: Array, x0: Array | None, Y: Array) -> None:
    """Add the sections' outputs to ``Y`` (p, N) for inputs ``U`` (m, N), in place.

    Per section and output: one ``np.convolve`` per input with non-zero taps
    (full length, summed in place), the free response folded into the first
    samples, then one :func:`scipy.signal.lfilter` with numerator ``[1]``.
    Few short-lived large temporaries (fresh pages are costly).
    """
    N = U.shape[1]
    for sec in secs:
        L = sec.den.size
        for o, taps in enumerate(sec.taps):
            v: Array | None = None
            for j, h in taps:
                c = np.convolve(U[j], h)  # (N + L - 1,)
                if v is None:
                    v = c
                else:
                    v += c
                    del c
            if x0 is not None:
                if v is None:
                    v = np.zeros(N + L - 1)
                v[: L - 1] += sec.free[:, o] @ x0
            if v is None:
                continue
            Y[o] += lfilter(_ONE, sec.den, v[:N])
            del v


def _run(prep: _Prepared, U: Array, x0: Array | None) -> Array:
    """Outputs (p, N) for inputs U (m, N)."""
    if prep.fallback:
        return _loop(prep.model, U, x0)
    Y = np.zeros((prep.D.shape[0], U.shape[1])) if prep.folded else _mix(prep.D, U)
    if U.shape[1] == 0:
        return Y
    if prep.sections:
        _run_sections(prep.sections, U, x0, Y)
    for blk in prep.blocks:
        if blk.kind != "pair":
            Y += _run_block(blk, U, x0)
    return Y


def _check_inputs(model: DiscreteModel, u: Any, x0: Any) -> tuple[Array, Array | None]:
    U = check_finite("u", u)
    if U.ndim == 1:
        U = U[:, None]
    if U.ndim != 2 or U.shape[1] != model.n_inputs:
        msg = (
            f"u must have shape (N,) or (N, {model.n_inputs}) for a model with "
            f"{model.n_inputs} inputs; got shape {np.shape(u)}"
        )
        raise DimensionError(msg)
    return np.ascontiguousarray(U.T), _check_x0(model, x0)


def _check_x0(model: DiscreteModel, x0: Any) -> Array | None:
    if x0 is None:
        return None
    X0 = check_finite("x0", x0).reshape(-1)
    if X0.size != model.n_states:
        msg = f"x0 must have {model.n_states} entries (the model's states); got {X0.size}"
        raise DimensionError(msg)
    return X0


def simulate(model: DiscreteModel, u: Any, *, x0: Any = None) -> Array:
    """Simulate a discrete model exactly and fast over a whole input record.

    Parameters
    ----------
    model : DiscreteModel
        The model (any size; stable or not, e.g. a rigid-body plant).
    u : array_like, shape (N,) or (N, nu)
        Input samples, one row per sample period ``model.dt``.
    x0 : array_like, shape (n,), optional
        Initial state (default zero).

    Returns
    -------
    ndarray, shape (N, ny)
        Outputs ``y[k] = C x[k] + D u[k]``.

    Examples
    --------
    >>> G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> simulate(G, [1.0, 1.0, 1.0, 0.0])[:, 0]
    array([0. , 0.5, 2. , 4.5])
    """
    U, X0 = _check_inputs(model, u, x0)
    return np.ascontiguousarray(_run(_prepared(model), U, X0).T)


def uses_fallback(model: DiscreteModel) -> bool:
    """Whether :func:`simulate` runs ``model`` by the plain state recursion (a diagnostic).

    The exact block-diagonal path is refused for models whose modal
    decomposition fails its impulse-response check (defective or badly
    conditioned eigenvectors); those run by the slower, always-exact loop.

    Examples
    --------
    >>> uses_fallback(DiscreteModel([[0.5]], [[1.0]], [[1.0]], [[0.0]], 1.0))
    False
    """
    return bool(_prepared(model).fallback)


def simulate_many(models: Sequence[DiscreteModel], u: Any, *, x0: Any = None) -> Array:
    """Simulate several models with the same inputs; a batched :func:`simulate`.

    Parameters
    ----------
    models : sequence of DiscreteModel
        Models with equal input and output counts (e.g. plant variants).
    u : array_like, shape (N,), (N, nu) or (n_models, N, nu)
        Inputs, shared or one record per model.
    x0 : array_like, shape (n_models, n), optional
        Initial states (models must then have equal state counts).

    Returns
    -------
    ndarray, shape (n_models, N, ny)

    Examples
    --------
    >>> Gs = [DiscreteModel([[a]], [[1.0]], [[1.0]], [[0.0]], 1.0) for a in (0.5, 1.0)]
    >>> simulate_many(Gs, [1.0, 0.0, 0.0])[:, :, 0]
    array([[0. , 1. , 0.5],
           [0. , 1. , 1. ]])
    """
    if not models:
        msg = "models must hold at least one DiscreteModel; got an empty sequence"
        raise ParameterError(msg)
    dts = sorted({float(m.dt) for m in models})
    if dts[-1] - dts[0] > 1e-9 * dts[-1]:
        msg = (
            f"models must share one sample period to be simulated on one grid; got dt "
            f"{dts} s; discretise them at one dt (lti.c2d) or simulate them separately"
        )
        raise DimensionError(msg)
    uu = np.asarray(u, dtype=float)
    per_model = uu.ndim == 3
    if per_model and uu.shape[0] != len(models):
        msg = f"u has {uu.shape[0]} records but {len(models)} models were given"
        raise DimensionError(msg)
    # shared inputs: checked and transposed once for all models
    shared = not per_model and len({m.n_inputs for m in models}) == 1
    Us = _check_inputs(models[0], uu, None)[0] if shared else None
    X0 = None if x0 is None else np.asarray(x0, dtype=float)
    outs = []
    for i, m in enumerate(models):
        xi = None if X0 is None else X0[i]
        if Us is None:
            outs.append(simulate(m, uu[i] if per_model else uu, x0=xi))
        else:
            outs.append(np.ascontiguousarray(_run(_prepared(m), Us, _check_x0(m, xi)).T))
    shapes = {o.shape for o in outs}
    if len(shapes) != 1:
        msg = f"models must have equal output counts to be batched; got shapes {sorted(shapes)}"
        raise DimensionError(msg)
    return np.stack(outs)
