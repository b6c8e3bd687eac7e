"""Realization-based identification of a discrete model from sampled step responses.

The closed loop of Boettcher et al. (2012, sec. IV-B) was identified from a
10-track step on ``r1`` measured at two outputs (``y_G`` and ``y_C``) with the
generalized realization algorithm (GRA) of de Callafon et al. (2008).  This
module implements that family for one input and any number of outputs.

Method ``"gra"`` (default) works on the step data directly, without
differencing to Markov parameters (differencing doubles the noise and is only
valid from rest).  With a step ``u(k) = a`` for ``k >= 0`` the block-Hankel
matrices of the outputs

``Y0[:, j] = [y(j); ...; y(j+p-1)]``, ``Y1[:, j] = [y(j+1); ...; y(j+p)]``

are ``Y0 = Gamma X0 + c 1^T`` and ``Y1 = Gamma X1 + c 1^T`` where ``Gamma`` is
the extended observability matrix, ``X0 = [x(0), ..., x(q-1)]`` the state
sequence and ``c`` the (constant) effect of the step on the window.  The future
input Hankel matrix of a step is ``a 1 1^T``; projecting onto its null space,
``Pi = I - 1 1^T / q``, removes the input term (and any constant output
offset), so ``Y0 Pi = Gamma X0 Pi`` and, because ``X1 = A X0 + B a 1^T``,
``Y1 Pi = Gamma A X0 Pi`` (the shift invariance of Miller & de Callafon, CDC
2010).  The SVD ``Y0 Pi = U S V^T`` gives ``Gamma = U_n S_n^{1/2}``,
``C`` = its first block row and ``A = Gamma^+ Y1 Pi V_n S_n^{-1/2}``.  These
steps do not depend on the initial state or on a constant output offset.
``B`` and ``D`` then follow from one linear least-squares problem
``y(k) - offset = a (sum_{i<k} C A^i) B + a D`` (regressor built by
recurrence) with the system at rest before the step.

A non-zero initial output (the head sitting on track 1234 before a 10-track
step, say) is an ``offset``: pass it when known, or record ``pre`` samples
before the step is applied and the offset is their mean.  It cannot be taken
from the step samples alone, because a constant offset and the feed-through
``D a`` are the same constant there; likewise a free initial state is not
identifiable together with ``B`` from one step (``C A^k x0`` is collinear with
the transient of the step response), so the data must start at rest.
Each output is divided by its RMS deviation before the Hankel matrix is
formed (``scale=True``), so a position in tracks and a DAC command in
thousands of units weigh alike.

Method ``"era"`` is the classical Ho-Kalman / ERA on Markov parameters
obtained by differencing the step data (valid only from rest; kept for
comparison with python-control's ``eigensys_realization``).

Order selection (``order=None``):

* ``order_rule="bic"`` (default): for every order ``n <= max_order`` (and
  below the numerical rank of the Hankel matrix) the order-``n`` truncation
  of the realisation is completed with its least-squares ``B, D`` and scored
  by the Bayesian information criterion of its step-response residual,
  ``sum_i L log(RSS_i / L) + (n (1 + ny) + ny) log(L ny)`` (one Gaussian
  noise variance per output; ``RSS_i`` floored at ``(1e-10 ||y_i||)^2`` so
  exact data stop at their rank).  It weighs what an order adds to the fit
  against what it costs, so it neither stops at the dominant rigid-body pair
  when the noise is large nor keeps adding noise directions when the
  singular values decay without a gap: on the ``boettcher2012`` closed loop
  with 0.1 % to 3 % white noise the selected model fits the *noise-free*
  response within 1 % of the best fixed order (``tests/test_ident.py``).

The two rules below use only the singular values ``s_1 >= s_2 >= ...`` of
the projected Hankel matrix:

* ``order_rule="floor"``: the noise floor ``f`` is the median of the
  singular values beyond ``max_order`` (pure noise directions when
  ``max_order`` exceeds the true order; white noise gives a flat band of
  singular values there), and the order is the number of ``s_n``,
  ``n <= max_order``, above ``max(noise_factor * f, 1e-10 s_1)`` (``noise_factor``
  3 by default; the band of white-noise singular values is narrower than that).
  Exact data have ``f`` at round-off and give the rank.
* ``order_rule="gap"``: the largest gap in ``log10 s`` among orders
  ``1..max_order``, ``n = argmax_n (log10 s_n - log10 s_{n+1})`` (values
  clipped at ``1e-14 s_1``).  Simple, but a large gap between well-separated
  signal values (a dominant rigid-body response) can win over the gap to the
  noise floor.

Known closed-loop structure can be imposed: ``dc_gain={"u": 0.0, "y": 1.0}``
fixes the DC gain ``C_i (I - A)^{-1} B + D_i`` of the named outputs (a loop
with integral action has ``r -> u`` gain 0 and ``r -> y`` gain 1), as linear
equality constraints on the least-squares ``B, D``; a model identified with
it ends a seek at rest instead of holding a current.

The realisation is balanced (square-root method on the Gramians) when it is
stable; unstable poles are reported and, with ``stabilize="reflect"``,
reflected into the unit circle (``p -> 1/conj(p)``) before ``B``, ``D`` and
``x0`` are re-fitted.

References: R. A. de Callafon, B. Moaveni, J. P. Conte, X. He, E. Udd,
"General realization algorithm for modal identification of linear dynamic
systems", J. Eng. Mech. 134(9), 2008; D. N. Miller, R. A. de Callafon,
"Identification of Linear, Discrete-Time Filters via Realization",
IntechOpen 2012 (sec. 3.5, 4.2, 4.3); ``shared/reference/optimization-and-tools.md``
sec. 3.
"""

from __future__ import annotations

__all__ = [
    "IdentResult",
    "fit_percent",
    "identify_step",
    "plot_freqresp",
    "plot_step_fit",
    "step_response",
]

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg as sla

from ._blas import one_blas_thread
from ._io import dataclass_to_dict
from .errors import DimensionError, ParameterError, UnstableError, check_finite, check_positive
from .lti import DiscreteModel

Array = np.ndarray

_METHODS = ("gra", "era")
_RULES = ("bic", "floor", "gap")
_STABILIZE = ("reflect", "report", "error")
_SV_CLIP = 1e-14
_SV_REL = 1e-10


@dataclass(frozen=True)
class IdentResult:
    """Result of :func:`identify_step`.

    Attributes
    ----------
    model : DiscreteModel
        Identified model, one input (the step input), ``ny`` outputs, ``order``
        states (balanced when stable).
    order : int
        Model order used.
    order_rule : str
        ``"user"`` when ``order`` was given, else the selection rule
        (``"floor"`` or ``"gap"``).
    singular_values : ndarray, shape (k,)
        Singular values of the (projected, output-scaled) Hankel matrix,
        largest first.
    noise_floor : float
        Median of the singular values beyond ``max_order`` (NaN if none).
    fit_pct : ndarray, shape (ny,)
        ``100 (1 - ||y - yhat|| / ||y - mean y||)`` per output over the step
        samples, ``yhat`` the model's step response plus ``offset``.
    offset : ndarray, shape (ny,)
        Output level before the step that was removed (output units).
    step : float
        Step amplitude (input units).
    data : ndarray, shape (L, ny)
        The step samples the model was fitted to (pre-step samples dropped).
    fitted : ndarray, shape (L, ny)
        The model's response ``yhat`` on the same samples.
    method : str
        ``"gra"`` or ``"era"``.
    stable : bool
        True if every pole of ``model`` lies strictly inside the unit circle.
    max_pole : float
        Largest pole magnitude of ``model``.
    reflected : int
        Number of unstable poles reflected into the unit circle.
    balanced : bool
        True if the returned realisation is balanced.
    hankel_rows : int
        Block rows ``p`` of the Hankel matrix.
    dc_gain : ndarray, shape (ny,)
        DC gain ``C (I - A)^{-1} B + D`` of each output of ``model`` (inf with
        a pole at z = 1).
    dc_constrained : tuple of str
        Outputs whose DC gain was imposed (``dc_gain`` argument).

    Examples
    --------
    >>> G = DiscreteModel([[0.5]], [[0.5]], [[1.0]], [[0.0]], dt=1e-3)
    >>> r = identify_step(step_response(G, 40), 1e-3)
    >>> r.order, r.stable, r.summary()["order_rule"]
    (1, True, 'bic')
    """

    model: DiscreteModel
    order: int
    order_rule: str
    singular_values: Array
    noise_floor: float
    fit_pct: Array
    offset: Array
    step: float
    data: Array
    fitted: Array
    method: str
    stable: bool
    max_pole: float
    reflected: int
    balanced: bool
    hankel_rows: int
    dc_gain: Array
    dc_constrained: tuple[str, ...] = ()

    def summary(self) -> dict[str, Any]:
        """Plain-JSON summary ``{"order", "fit_pct", "singular_values", "stable", ...}``."""
        return {
            "order": self.order,
            "order_rule": self.order_rule,
            "method": self.method,
            "fit_pct": [float(v) for v in self.fit_pct],
            "singular_values": [float(v) for v in self.singular_values],
            "noise_floor": self.noise_floor,
            "stable": self.stable,
            "max_pole": self.max_pole,
            "reflected": self.reflected,
            "balanced": self.balanced,
            "dc_gain": [float(v) for v in self.dc_gain],
            "dc_constrained": list(self.dc_constrained),
        }

    def plot_freqresp(
        self,
        reference: DiscreteModel | None = None,
        *,
        freq: Any = None,
        path: str | Path | None = None,
    ) -> Any:
        """Bode comparison with ``reference``; see :func:`plot_freqresp`."""
        return plot_freqresp(self, reference, freq=freq, path=path)

    def plot_step(self, *, path: str | Path | None = None) -> Any:
        """Step data against the model's response; see :func:`plot_step_fit`."""
        return plot_step_fit(self, path=path)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`).

        ``model`` by its ``to_dict()``.
        """
        return dataclass_to_dict(self)


def fit_percent(y: Any, yhat: Any) -> Array:
    """Normalised fit ``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` per column.

    Parameters
    ----------
    y, yhat : array_like, shape (L,) or (L, ny)
        Measured and modelled signals.

    Returns
    -------
    ndarray, shape (ny,)
        Fit in percent (100 = perfect; can be negative).

    Examples
    --------
    >>> fit_percent([0.0, 1.0, 2.0], [0.0, 1.0, 2.0])
    array([100.])
    >>> fit_percent([0.0, 1.0, 2.0], [1.0, 1.0, 1.0])
    array([0.])
    """
    Y = np.asarray(y, dtype=float)
    Yh = np.asarray(yhat, dtype=float)
    Y = Y.reshape(len(Y), -1)
    Yh = Yh.reshape(len(Yh), -1)
    if Y.shape != Yh.shape:
        msg = f"fit_percent: y has shape {Y.shape} but yhat has {Yh.shape}; pass equal shapes"
        raise DimensionError(msg)
    den = np.linalg.norm(Y - Y.mean(axis=0), axis=0)
    num = np.linalg.norm(Y - Yh, axis=0)
    safe = np.where(den > 0, den, 1.0)
    out = 100.0 * (1.0 - num / safe)
    return np.where(den > 0, out, np.where(num == 0, 100.0, -np.inf))


def step_response(
    model: DiscreteModel, n: int, *, step: float = 1.0, x0: Any = None, input: int = 0
) -> Array:
    """Response of ``model`` to a step of ``step`` on input ``input`` from state ``x0``.

    Parameters
    ----------
    model : DiscreteModel
        The model.
    n : int
        Number of samples (k = 0 .. n-1; the step is applied at k = 0).
    step : float, optional
        Step amplitude (input units).
    x0 : array_like, shape (n_states,), optional
        Initial state (default zero).
    input : int, optional
        Input index.

    Returns
    -------
    ndarray, shape (n, ny)
        Output samples.

    Examples
    --------
    >>> G = DiscreteModel([[0.5]], [[0.5]], [[1.0]], [[0.0]], dt=1.0)
    >>> step_response(G, 3)[:, 0]
    array([0.  , 0.5 , 0.75])
    """
    n = int(n)
    x = np.zeros(model.n_states) if x0 is None else np.asarray(x0, dtype=float).copy()
    b = model.B[:, input] * step
    d = model.D[:, input] * step
    out = np.empty((n, model.n_outputs))
    for k in range(n):
        out[k] = model.C @ x + d
        x = model.A @ x + b
    return out


def _prepare_data(y: Any) -> Array:
    Y = check_finite("y", y)
    if Y.ndim == 1:
        Y = Y[:, None]
    if Y.ndim != 2:
        msg = (
            f"y must be an array of shape (samples, outputs); got shape {Y.shape}; "
            "pass one column per output"
        )
        raise DimensionError(msg)
    return np.ascontiguousarray(Y, dtype=float)


def _select_order(sv: Array, max_order: int, rule: str, noise_factor: float) -> tuple[int, float]:
    """Order from the singular values (see the module docstring); returns (order, floor)."""
    tail = sv[max_order:]
    floor = float(np.median(tail)) if tail.size else float("nan")
    if rule == "floor" and tail.size:
        thr = max(noise_factor * floor, _SV_REL * sv[0])
        return max(1, int(np.sum(sv[:max_order] > thr))), floor
    s = np.maximum(sv, _SV_CLIP * sv[0])
    logs = np.log10(s[: max_order + 1])
    return int(np.argmax(logs[:-1] - logs[1:])) + 1, floor


def _check_rank(s: Array, n: int) -> None:
    if s.size < n or s[n - 1] <= _SV_REL * s[0]:
        rank = int(np.sum(s > _SV_REL * s[0])) if s.size else 0
        msg = (
            f"order={n} exceeds the rank {rank} of the step data's Hankel matrix "
            f"(singular value {n} is {s[n - 1] if s.size >= n else 0.0:.3g}, "
            f"the largest {s[0] if s.size else 0.0:.3g}); "
            f"choose order <= {rank} or let the order be selected (order=None)"
        )
        raise ParameterError(msg)


def _hankel(Y: Array, p: int, q: int, start: int) -> Array:
    """Block Hankel matrix (p*ny, q): row block i, column j holds Y[start + i + j]."""
    ny = Y.shape[1]
    idx = np.arange(p)[:, None] + np.arange(q)[None, :] + start
    return np.transpose(Y[idx], (0, 2, 1)).reshape(p * ny, q)


def _shift_realize(
    H0: Array,
    H1: Array,
    ny: int,
    order: int | None,
    max_order: int,
    rule: str,
    noise_factor: float,
    Ys: Array,
) -> tuple[Array, Array, Array, Array, int, float]:
    """Balanced ``A, C`` from a Hankel matrix ``H0`` and its one-step shift ``H1``.

    Returns ``A, C, s, Vt_n (n rows, scaled by sqrt(s)), n, noise floor``.
    """
    U, s, Vt = np.linalg.svd(H0, full_matrices=False)
    _check_constant(s)
    if order is None and rule == "bic":
        floor = _select_order(s, max_order, "floor", noise_factor)[1]
        rank = int(np.sum(s > _SV_REL * s[0]))
        k = max(1, min(max_order, rank))
        sq = np.sqrt(s[:k])
        Af = (U[:, :k].T @ H1 @ Vt[:k].T) / sq[:, None] / sq[None, :]
        Cf = U[:ny, :k] * sq
        n = _bic_order(Af, Cf, Ys)
    elif order is None:
        n, floor = _select_order(s, max_order, rule, noise_factor)
    else:
        n, floor = order, _select_order(s, max_order, rule, noise_factor)[1]
    _check_rank(s, n)
    sq = np.sqrt(s[:n])
    A = (U[:, :n].T @ H1 @ Vt[:n].T) / sq[:, None] / sq[None, :]
    C = U[:ny, :n] * sq
    return A, C, s, sq[:, None] * Vt[:n], n, floor


#: the peak of |y - offset| / |step| the identification accepts (its squares, in the
#: Hankel SVD, the fit and the Gramians, stay inside the float range)
_MIN_MAGNITUDE = 1e-150
_MAX_MAGNITUDE = 1e150


def _check_constant(s: Array) -> None:
    if s.size == 0 or not s[0] > 0:
        msg = (
            "y is constant: the step data do not move (every output stays at one value), "
            "so there is no response to identify; check that the file holds the response "
            "to the step and that the right columns are read"
        )
        raise ParameterError(msg)


def _bic_order(Af: Array, Cf: Array, Ys: Array) -> int:
    """Order 1..len(Af) minimising the BIC of the step-response residual (module docstring)."""
    L, ny = Ys.shape
    rss_floor = (1e-10 * np.linalg.norm(Ys, axis=0)) ** 2 + np.finfo(float).tiny
    best, best_n = np.inf, 1
    with np.errstate(all="ignore"):
        for n in range(1, Af.shape[0] + 1):
            _, _, rss = _bd_lstsq(Af[:n, :n], Cf[:, :n], Ys)
            if not np.all(np.isfinite(rss)):
                continue
            crit = L * float(np.sum(np.log(np.maximum(rss / L, rss_floor / L))))
            crit += (n * (1 + ny) + ny) * np.log(L * ny)
            if crit < best:
                best, best_n = crit, n
    return best_n


def _gra_ac(
    Y: Array, p: int, order: int | None, max_order: int, rule: str, noise_factor: float
) -> tuple[Array, Array, Array, int, float]:
    L, ny = Y.shape
    q = L - p
    Y0 = _hankel(Y, p, q, 0)
    Y1 = _hankel(Y, p, q, 1)
    # right-multiplication by Pi = I - 1 1^T / q: remove the row means
    Y0p = Y0 - Y0.mean(axis=1, keepdims=True)
    Y1p = Y1 - Y1.mean(axis=1, keepdims=True)
    A, C, s, _, n, floor = _shift_realize(Y0p, Y1p, ny, order, max_order, rule, noise_factor, Y)
    return A, C, s, n, floor


def _era_abcd(
    Y: Array, p: int, order: int | None, max_order: int, rule: str, noise_factor: float
) -> tuple[Array, Array, Array, Array, Array, int, float]:
    """Ho-Kalman on Markov parameters h(0) = y(0), h(k) = y(k) - y(k-1) (unit step)."""
    L, ny = Y.shape
    h = np.empty_like(Y)
    h[0] = Y[0]
    h[1:] = np.diff(Y, axis=0)
    q = L - 1 - p
    H0 = _hankel(h, p, q, 1)
    H1 = _hankel(h, p, q, 2)
    A, C, s, V, n, floor = _shift_realize(H0, H1, ny, order, max_order, rule, noise_factor, Y)
    B = V[:, :1]
    D = h[0][:, None]
    return A, B, C, D, s, n, floor


def _bd_lstsq(A: Array, C: Array, Y: Array, dc: Array | None = None) -> tuple[Array, Array, Array]:
    """Least squares for B (n, 1) and D (ny, 1) from a unit-step response from rest.

    ``dc`` (ny,) holds imposed DC gains (NaN = free), equality constraints
    ``C_i (I - A)^{-1} B + D_i = dc_i``.  Returns ``B, D`` and the residual
    sum of squares per output.
    """
    L, ny = Y.shape
    n = A.shape[0]
    S = np.empty((L, ny, n))  # sum_{i<k} C A^i, by recurrence
    Ok = C.copy()
    Sk = np.zeros_like(C)
    for k in range(L):
        S[k] = Sk
        Sk = Sk + Ok
        Ok = Ok @ A
    Phi = np.hstack([S.reshape(L * ny, n), np.tile(np.eye(ny), (L, 1))])
    y = Y.reshape(L * ny)
    norms = np.linalg.norm(Phi, axis=0)
    norms[norms == 0] = 1.0
    Phs = Phi / norms
    fixed = np.zeros(0, dtype=int) if dc is None else np.flatnonzero(np.isfinite(dc))
    if fixed.size == 0:
        theta = np.linalg.lstsq(Phs, y, rcond=None)[0]
    else:
        assert dc is not None
        try:
            G = np.linalg.solve(np.eye(n) - A, np.eye(n))
        except np.linalg.LinAlgError:
            G = np.full((n, n), np.inf)
        E = np.hstack([C[fixed] @ G, np.eye(ny)[fixed]]) / norms
        if not np.all(np.isfinite(E)):
            msg = (
                "dc_gain: the identified model has a pole at z = 1 (an integrator), so its "
                "DC gain is not finite and cannot be imposed; drop dc_gain or change the order"
            )
            raise ParameterError(msg)
        g = dc[fixed]
        # theta = theta_p + N z with E theta_p = g and E N = 0 (null-space method)
        theta_p = np.linalg.lstsq(E, g, rcond=None)[0]
        _, sE, VtE = np.linalg.svd(E)
        rankE = int(np.sum(sE > 1e-12 * sE[0])) if sE.size else 0
        N = VtE[rankE:].T
        z = np.linalg.lstsq(Phs @ N, y - Phs @ theta_p, rcond=None)[0]
        theta = theta_p + N @ z
    res = (Phs @ theta - y).reshape(L, ny)
    theta = theta / norms
    return theta[:n, None], theta[n:, None], np.sum(res**2, axis=0)


def _fit_bd(A: Array, C: Array, Y: Array, dc: Array | None = None) -> tuple[Array, Array]:
    """Least squares for B (n, 1) and D (ny, 1) from a unit-step response from rest."""
    B, D, _ = _bd_lstsq(A, C, Y, dc)
    return B, D


def _dc_gain(A: Array, B: Array, C: Array, D: Array) -> Array:
    n = A.shape[0]
    try:
        return np.asarray(C @ np.linalg.solve(np.eye(n) - A, B) + D, dtype=float)[:, 0]
    except np.linalg.LinAlgError:
        return np.full(C.shape[0], np.inf)


def _resolve_dc(dc_gain: Any, names: tuple[str, ...]) -> tuple[Array, tuple[str, ...]]:
    """Imposed DC gains per output (NaN = free) from a mapping name/index -> gain or a list."""
    ny = len(names)
    out = np.full(ny, np.nan)
    if dc_gain is None:
        return out, ()
    items: list[tuple[Any, Any]]
    if isinstance(dc_gain, Mapping):
        items = list(dc_gain.items())
    else:
        vals = list(dc_gain)
        if len(vals) != ny:
            msg = (
                f"dc_gain must have one entry per output ({ny}: {list(names)}; None = free) "
                f"or be a mapping output -> gain; got {len(vals)} entries"
            )
            raise DimensionError(msg)
        items = [(i, v) for i, v in enumerate(vals) if v is not None]
    for key, val in items:
        if isinstance(key, int | np.integer) and not isinstance(key, bool):
            if not 0 <= int(key) < ny:
                msg = f"dc_gain: output index {key} is not in 0..{ny - 1} ({list(names)})"
                raise ParameterError(msg)
            i = int(key)
        elif str(key) in names:
            i = names.index(str(key))
        else:
            msg = f"dc_gain: unknown output {key!r}; the outputs are {list(names)}"
            raise ParameterError(msg)
        out[i] = float(check_finite(f"dc_gain[{key!r}]", val))
    return out, tuple(names[i] for i in np.flatnonzero(np.isfinite(out)))


def _reflect(A: Array) -> tuple[Array, int]:
    """Reflect eigenvalues on/outside the unit circle to ``1/conj(p)`` (kept real)."""
    lam, V = np.linalg.eig(A)
    bad = np.abs(lam) >= 1.0
    if not np.any(bad):
        return A, 0
    new = np.where(bad, (1.0 - 1e-9) / np.conj(lam), lam)
    return np.real(V @ np.diag(new) @ np.linalg.inv(V)), int(np.sum(bad))


def _balance(A: Array, B: Array, C: Array) -> tuple[Array, Array] | None:
    """Return (T, Tinv) of the square-root balancing transformation, or None if it fails."""
    try:
        Wc = sla.solve_discrete_lyapunov(A, B @ B.T)
        Wo = sla.solve_discrete_lyapunov(A.T, C.T @ C)
        Lc = sla.cholesky(0.5 * (Wc + Wc.T), lower=True)
        Lo = sla.cholesky(0.5 * (Wo + Wo.T), lower=True)
    except (np.linalg.LinAlgError, ValueError):
        return None
    U, s, Vt = np.linalg.svd(Lo.T @ Lc)
    if s[-1] <= 1e-13 * s[0]:
        return None
    si = 1.0 / np.sqrt(s)
    T = (Lc @ Vt.T) * si[None, :]
    Tinv = (si[:, None] * U.T) @ Lo.T
    return T, Tinv


def identify_step(
    y: Any,
    dt: float,
    *,
    step: float = 1.0,
    order: int | None = None,
    max_order: int | None = None,
    order_rule: str = "bic",
    noise_factor: float = 3.0,
    rows: int | None = None,
    method: str = "gra",
    offset: Any = None,
    pre: int = 0,
    scale: bool = True,
    stabilize: str = "reflect",
    balance: bool = True,
    inputs: Sequence[str] = ("r",),
    outputs: Sequence[str] = (),
    dc_gain: Mapping[Any, float] | Sequence[float | None] | None = None,
) -> IdentResult:
    """Identify a discrete model from sampled step responses (GRA / ERA family).

    Parameters
    ----------
    y : array_like, shape (L,) or (L, ny)
        Response samples, one column per output (output units).  The step
        ``u(k) = step`` is applied at sample ``pre`` (default 0); the system is
        at rest before it.
    dt : float
        Sample period in s.
    step : float, optional
        Step amplitude (input units, non-zero).
    order : int, optional
        Model order; ``None`` selects it with ``order_rule``.
    max_order : int, optional
        Largest order considered by the selection (default
        ``min(40, number of singular values // 2)``).
    order_rule : {"bic", "floor", "gap"}
        Order selection rule (module docstring).
    noise_factor : float, optional
        Threshold of the ``"floor"`` rule relative to the noise floor.
    rows : int, optional
        Block rows ``p`` of the Hankel matrix (default ``min(100, L // 3)``,
        raised to fit ``order``).
    method : {"gra", "era"}
        ``"gra"``: shift invariance of the projected step data (no
        differencing).  ``"era"``: Ho-Kalman on differenced Markov parameters.
    offset : array_like, shape (ny,), optional
        Known output level before the step (output units), removed before
        fitting.  Default: the mean of the ``pre`` samples, or 0 if ``pre=0``.
    pre : int, optional
        Number of samples recorded before the step is applied.
    scale : bool, optional
        Divide each output by its RMS deviation before forming the Hankel
        matrix (the model is returned in the original units).
    stabilize : {"reflect", "report", "error"}
        Poles on or outside the unit circle: reflect them inside
        (``p -> 1/conj(p)``) and re-fit ``B, D``; only report them
        (``stable=False``); or raise :class:`~servoshape.errors.UnstableError`.
    balance : bool, optional
        Return a balanced realisation (when stable).
    inputs, outputs : sequence of str, optional
        Signal names of the model (default ``("r",)`` and ``y0, y1, ...``).
    dc_gain : mapping or sequence, optional
        Known DC gains (output units per input unit) imposed on the model:
        ``{"u": 0.0, "y": 1.0}`` (by output name or index) or one entry per
        output (``None`` = free).  A closed loop with integral action has
        ``r -> u`` gain 0 and ``r -> y`` gain 1.

    Returns
    -------
    IdentResult
        Model, order, singular values, fit per output, ...

    Raises
    ------
    ParameterError
        Data too short, NaN/inf in the data, zero step, unknown option, or an
        order above what the data support.
    UnstableError
        With ``stabilize="error"`` when the model is unstable.

    Examples
    --------
    >>> G = DiscreteModel([[0.9, 0.2], [-0.2, 0.9]], [[1.0], [0.0]], [[1.0, 0.5]], [[0.0]], 1e-3)
    >>> res = identify_step(step_response(G, 60), 1e-3)
    >>> res.order, bool(res.fit_pct[0] > 99.999)
    (2, True)
    >>> bool(np.allclose(res.model.markov(6), G.markov(6)))
    True
    >>> fixed = identify_step(step_response(G, 60), 1e-3, dc_gain=[1.0])
    >>> round(float(fixed.dc_gain[0]), 12)
    1.0
    """
    dt = check_positive("dt", dt, unit="s")
    Yall = _prepare_data(y)
    step = float(check_finite("step", step))
    if step == 0.0:
        msg = "step must be non-zero (the step amplitude in input units); got 0"
        raise ParameterError(msg)
    for name, val, allowed in (
        ("method", method, _METHODS),
        ("order_rule", order_rule, _RULES),
        ("stabilize", stabilize, _STABILIZE),
    ):
        if val not in allowed:
            msg = f"{name} must be one of {list(allowed)}; got {val!r}"
            raise ParameterError(msg)
    noise_factor = check_positive("noise_factor", noise_factor)
    pre = int(pre)
    if not 0 <= pre < Yall.shape[0]:
        msg = f"pre must be in 0..{Yall.shape[0] - 1} (samples before the step); got {pre}"
        raise ParameterError(msg)
    ny = Yall.shape[1]
    names = tuple(outputs) if outputs else tuple(f"y{i}" for i in range(ny))
    if len(names) != ny:
        msg = f"outputs names {len(names)} signals but y has {ny} columns; pass one name each"
        raise DimensionError(msg)
    dc, dc_names = _resolve_dc(dc_gain, names)
    if offset is not None:
        off = np.broadcast_to(check_finite("offset", offset), (ny,)).astype(float)
    elif pre > 0:
        off = Yall[:pre].mean(axis=0)
    else:
        off = np.zeros(ny)
    Y = Yall[pre:]
    L = Y.shape[0]
    min_len = 8
    if order is not None:
        order = int(order)
        if order < 1:
            msg = f"order must be an integer >= 1; got {order}"
            raise ParameterError(msg)
        min_len = max(min_len, 2 * (-(-(order + 1) // ny)) + order + 3)
    if L < min_len:
        msg = (
            f"y has {L} step samples; at least {min_len} are needed"
            f"{' for order ' + str(order) if order else ''}; record a longer step response"
        )
        raise ParameterError(msg)
    spread = np.ptp(Y, axis=0)
    if np.all(spread <= 1e-12 * np.maximum(np.max(np.abs(Y), axis=0), 1e-300)):
        msg = (
            f"y is constant: every output stays at one value over the {L} step samples "
            f"({', '.join(f'{n} = {v:.6g}' for n, v in zip(names, Y[0]))}), so there is "
            "no response to identify; check that the data hold the response to the step"
        )
        raise ParameterError(msg)
    with np.errstate(over="ignore", invalid="ignore"):
        Yc = (Y - off[None, :]) / step
    peak_c = float(np.max(np.abs(Yc))) if np.all(np.isfinite(Yc)) else math.inf
    if not _MIN_MAGNITUDE <= peak_c <= _MAX_MAGNITUDE:
        msg = (
            f"y / step: the step response relative to its offset, divided by step = "
            f"{step:g}, peaks at {peak_c:.3g}; it must lie in [{_MIN_MAGNITUDE:g}, "
            f"{_MAX_MAGNITUDE:g}] (the fit squares it); give y in other units or the "
            "step amplitude in the input's units"
        )
        raise ParameterError(msg)
    sc = np.ones(ny)
    if scale:  # RMS about the mean, computed on data scaled to 1 (no overflow near 1e308)
        peak = np.max(np.abs(Yc), axis=0)
        peak = np.where(peak > 0, peak, 1.0)
        Z = Yc / peak[None, :]
        rms = peak * np.sqrt(np.mean((Z - Z.mean(axis=0)) ** 2, axis=0))
        sc = np.where((rms > 0) & np.isfinite(rms), rms, 1.0)
    Ys = Yc / sc[None, :]
    dcs = dc / sc if dc_names else None
    budget = L - 1 if method == "gra" else L - 2  # columns q = budget - p + 1
    if rows is None:
        p = min(100, L // 3)
        if order is not None:
            p = max(p, -(-(order + 1) // ny))
    else:
        p = int(rows)
    q = budget - p + 1
    if p < 1 or q < 3:
        msg = (
            f"rows={p} leaves {q} Hankel columns for {L} samples; "
            f"choose rows in 1..{budget - 2} or give more samples"
        )
        raise ParameterError(msg)
    cap = min(p * ny, q)  # number of singular values
    if order is not None and order > cap - 1:
        msg = (
            f"order={order} is too high for {L} samples with rows={p} "
            f"(at most {cap - 1}); lower the order or give more samples"
        )
        raise ParameterError(msg)
    kmax = min(40, cap // 2) if max_order is None else int(max_order)
    if order is not None:
        kmax = max(kmax, min(order, cap - 1))
    if not 1 <= kmax <= cap - 1:
        msg = f"max_order must be in 1..{cap - 1} for this data; got {max_order}"
        raise ParameterError(msg)

    # small dense problems: one BLAS thread is faster than many beside other work
    with one_blas_thread():
        return _identify(
            Y,
            Ys,
            sc,
            off,
            dcs,
            dc_names,
            dt,
            step,
            p,
            order,
            kmax,
            order_rule,
            noise_factor,
            method,
            stabilize,
            balance,
            tuple(inputs),
            names,
        )


def _identify(
    Y: Array,
    Ys: Array,
    sc: Array,
    off: Array,
    dcs: Array | None,
    dc_names: tuple[str, ...],
    dt: float,
    step: float,
    p: int,
    order: int | None,
    kmax: int,
    order_rule: str,
    noise_factor: float,
    method: str,
    stabilize: str,
    balance: bool,
    inputs: tuple[str, ...],
    names: tuple[str, ...],
) -> IdentResult:
    L = Y.shape[0]
    if method == "gra":
        A, C, sv, n, floor = _gra_ac(Ys, p, order, kmax, order_rule, noise_factor)
        B, D = _fit_bd(A, C, Ys, dcs)
    else:
        A, B, C, D, sv, n, floor = _era_abcd(Ys, p, order, kmax, order_rule, noise_factor)
        if dcs is not None:
            B, D = _fit_bd(A, C, Ys, dcs)

    reflected = 0
    lam_max = float(np.max(np.abs(np.linalg.eigvals(A))))
    if lam_max >= 1.0:
        if stabilize == "error":
            msg = (
                f"the identified order-{n} model is unstable (largest pole magnitude "
                f"{lam_max:.6g}); use stabilize='reflect', another order, or more data"
            )
            raise UnstableError(msg)
        if stabilize == "reflect":
            A, reflected = _reflect(A)
            B, D = _fit_bd(A, C, Ys, dcs)
    C = C * sc[:, None]
    D = D * sc[:, None]
    stable = bool(np.max(np.abs(np.linalg.eigvals(A))) < 1.0)
    balanced = False
    if balance and stable:
        tr = _balance(A, B, C)
        if tr is not None:
            T, Tinv = tr
            A, B, C = Tinv @ A @ T, Tinv @ B, C @ T
            balanced = True
    model = DiscreteModel(A, B, C, D, dt, inputs, names)
    fitted = step_response(model, L, step=step) + off[None, :]
    return IdentResult(
        model=model,
        order=n,
        order_rule="user" if order is not None else order_rule,
        singular_values=sv,
        noise_floor=floor,
        fit_pct=fit_percent(Y, fitted),
        offset=off.copy(),
        step=step,
        data=Y.copy(),
        fitted=fitted,
        method=method,
        stable=stable,
        max_pole=float(np.max(np.abs(model.poles()))),
        reflected=reflected,
        balanced=balanced,
        hankel_rows=p,
        dc_gain=_dc_gain(A, B, C, D),
        dc_constrained=dc_names,
    )


def plot_freqresp(
    result: IdentResult,
    reference: DiscreteModel | None = None,
    *,
    freq: Any = None,
    path: str | Path | None = None,
) -> Any:
    """Bode plot (magnitude dB, phase deg) of the identified model against a reference.

    Parameters
    ----------
    result : IdentResult
        The identification result.
    reference : DiscreteModel, optional
        The true / measured model with the same inputs and outputs.
    freq : array_like, optional
        Frequencies in Hz (default 300 log-spaced points up to Nyquist).
    path : str or Path, optional
        Write the figure as PNG (atomically) when given.

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> G = DiscreteModel([[0.5]], [[0.5]], [[1.0]], [[0.0]], dt=1e-3)
    >>> fig = plot_freqresp(identify_step(step_response(G, 40), 1e-3), G)
    >>> len(fig.axes)
    2
    """
    from matplotlib.figure import Figure  # no pyplot, no global backend change

    m = result.model
    f = (
        np.logspace(np.log10(m.fs / 2000.0), np.log10(0.5 * m.fs), 300)
        if freq is None
        else np.atleast_1d(check_finite("freq", freq))
    )
    H = m.freqresp(f)
    fig = Figure(figsize=(7.5, 5.5))
    ax_m, ax_p = fig.subplots(2, 1, sharex=True)
    for i, name in enumerate(m.outputs):
        h = H[:, i, 0]
        (line,) = ax_m.semilogx(f, 20 * np.log10(np.abs(h) + 1e-300), label=f"{name} identified")
        ax_p.semilogx(f, np.degrees(np.unwrap(np.angle(h))), color=line.get_color())
        if reference is not None and i < reference.n_outputs:
            hr = reference.freqresp(f)[:, i, 0]
            ax_m.semilogx(
                f,
                20 * np.log10(np.abs(hr) + 1e-300),
                "--",
                color=line.get_color(),
                label=f"{name} reference",
            )
            ax_p.semilogx(f, np.degrees(np.unwrap(np.angle(hr))), "--", color=line.get_color())
    ax_m.set_ylabel("magnitude [dB]")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [Hz]")
    ax_m.set_title(f"identified order {result.order} ({result.method})")
    ax_m.legend(fontsize=8)
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    if path is not None:
        _save(fig, path)
    return fig


def plot_step_fit(result: IdentResult, *, path: str | Path | None = None) -> Any:
    """Step data (dots) against the identified model's response (lines), one panel per output.

    Examples
    --------
    >>> G = DiscreteModel([[0.5]], [[0.5]], [[1.0]], [[0.0]], dt=1e-3)
    >>> fig = plot_step_fit(identify_step(step_response(G, 40), 1e-3))
    >>> len(fig.axes)
    1
    """
    from matplotlib.figure import Figure  # no pyplot, no global backend change

    ny = result.data.shape[1]
    fig = Figure(figsize=(7.5, 2.4 * ny + 0.6))
    axes = fig.subplots(ny, 1, sharex=True, squeeze=False)[:, 0]
    k = np.arange(result.data.shape[0])
    for i, ax in enumerate(axes):
        name = result.model.outputs[i]
        ax.plot(k, result.data[:, i], ".", ms=3, label=f"{name} data")
        ax.plot(k, result.fitted[:, i], "-", lw=1.2, label=f"model (fit {result.fit_pct[i]:.1f} %)")
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("sample k")
    fig.tight_layout()
    if path is not None:
        _save(fig, path)
    return fig


def _save(fig: Any, path: str | Path) -> None:
    from ._io import atomic_open

    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
