"""Q filters by convex optimisation: a Youla parameter of the add-on loop of Chen et al. (2013).

The add-on loop of Fig. 2 (:class:`servoshape.loopshape.AddOnLoop`) is
``u = -C y - v``, ``v = Q e_q``, ``e_q = z^-m P_hat^-1 y - z^-m u``.  With
``Q`` removed, ``v`` reaches ``e_q`` through ``e_q = -g v`` with

    g = S_o (z^-m P_hat^-1 P - z^-m),    S_o = 1/(1 + P C),

so ``Q`` closes a loop around ``g`` and ``S/S_o = (1 - z^-m Q)/(1 + Q g)``
(eq. 2): a linear-fractional, not an affine, function of ``Q`` unless the
model is perfect (``g = 0``).  With the Youla-style parameter

    R = Q / (1 + Q g_0),    Q = R / (1 - R g_0)

(``g_0`` of the nominal plant) the nominal sensitivity becomes affine in ``R``:

    S = S_o (1 - R h_0),    h_0 = g_0 + z^-m = S_o P (z^-m P_hat^-1 + z^-m C)
                                       = z^-m (1 + S_o (P/P_hat - 1))   (exact inverse),

i.e. ``S = S_o (1 - z^-m R (1 + S_o Delta))`` with ``Delta = P/P_hat - 1``;
for a perfect model ``h_0 = z^-m`` and ``R = Q``.  The nominal loop is
stable for every stable ``R`` (the baseline, ``R`` and a copy of the
baseline inside ``Q`` are its modes).  A variant plant ``P_i`` has
``S_i/S_o,i = (1 - R h_0)/(1 + R Delta_g_i)`` with ``Delta_g_i = g_i - g_0``
stable, so its loop is stable when ``1 + R Delta_g_i`` does not encircle the
origin; :func:`optimise_q` certifies it by the half-plane condition
``Re(1 + R Delta_g_i) >= delta > 0`` on the frequency grid (linear in ``R``),
which also bounds the variant's sensitivity amplification by ``1/delta``.

``R = B_0 (sum_j theta_j z^-j + sum_p (theta_p + theta'_p z^-1)/A_p)``: FIR
taps and fixed second-order poles ``A_p = 1 - 2 r cos(w_p) z^-1 + r^2 z^-2``
at the disturbance peaks, times the paper's fixed zeros ``B_0``.  The
predicted nominal PES variance ``sum_k Phi_o(w_k) |1 - R h_0|^2`` is a convex
quadratic in ``theta``; with the linear robustness rows it is a QP, solved by
DAQP after whitening (``theta = V S^-1 y``, Hessian = identity), with the
rows added by a cutting-plane loop over the full grid for every variant.
Its optimum is the best any ``Q`` of the basis can do under that
certificate on all variants (the *robust lower bound of the basis*); the
unconstrained optimum (nominal only) and the minimum-variance bound are
reported beside it.  Every design is verified after solving by the
closed-loop poles of the nominal loop and of every variant.
"""

from __future__ import annotations

__all__ = [
    "OptimisedQ",
    "achievable_bound",
    "addon_closed_loop",
    "balanced_realisation",
    "delta_g_disc",
    "optimise_q",
    "youla_sensitivity",
]

import functools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from dataclasses import field as dataclass_field
from typing import Any

import numpy as np
import scipy.linalg as sla

from .budget import check_bytes, check_samples
from .errors import (
    DimensionError,
    InfeasibleError,
    ParameterError,
    SolverError,
    UnstableError,
    check_finite,
)
from .loopshape import AddOnLoop, FixedZeros, InverseModel, mv_bound_from_psd, parse_b0
from .loopshape.kernel import PESModel, check_psd, fir_model, fixed_part
from .lti import DiscreteModel, delay_line, interconnect

Array = np.ndarray

_DEFAULT_RADII = (0.9, 0.95, 0.98, 0.99)
_ROTATION_GAIN = 1e-4  # a rotation gaining less (relative variance) ends the refinement
_BALANCE_RTOL = 1e-3  # the balanced Q is shipped if it matches Q within this (relative, max)


# --------------------------------------------------------------------------- basis


def _check_poles(
    poles: Sequence[tuple[float, float]], fs: float
) -> tuple[tuple[float, float], ...]:
    out = []
    for item in poles:
        fp, r = (float(x) for x in item)
        if not (0.0 < fp < fs / 2 and 0.0 < r < 1.0) or not (math.isfinite(fp)):
            msg = (
                f"poles: each fixed pole pair is (freq, radius) with 0 < freq < fs/2 = "
                f"{fs / 2:g} Hz and 0 < radius < 1; got ({fp:g}, {r:g})"
            )
            raise ParameterError(msg)
        out.append((fp, r))
    return tuple(out)


def _basis_zi(zi: Array, n_fir: int, poles: Sequence[tuple[float, float]], fs: float) -> Array:
    """Basis responses at ``z^-1`` values ``zi``, shape (nf, n_fir + 2 n_poles), without B0."""
    cols = [zi**j for j in range(n_fir)]
    for fp, r in poles:
        c = math.cos(2.0 * math.pi * fp / fs)
        den = 1.0 - 2.0 * r * c * zi + r * r * zi * zi
        cols += [1.0 / den, zi / den]
    return np.asarray(np.array(cols).T)


def _basis_model(n_fir: int, poles: Sequence[tuple[float, float]], dt: float) -> DiscreteModel:
    """One input, ``n_fir + 2 n_poles`` outputs: ``z^-j e`` and ``{1, z^-1} e / A_p``."""
    nd = max(n_fir - 1, 0)
    ns = nd + 2 * len(poles)
    nb = n_fir + 2 * len(poles)
    A = np.zeros((ns, ns))
    B = np.zeros((ns, 1))
    C = np.zeros((nb, ns))
    D = np.zeros((nb, 1))
    if n_fir:
        D[0, 0] = 1.0
    if nd:
        A[1:nd, : nd - 1] = np.eye(nd - 1)
        B[0, 0] = 1.0
        C[1:n_fir, :nd] = np.eye(nd)
    for i, (fp, r) in enumerate(poles):
        j = nd + 2 * i  # states s[k-1], s[k-2] of s = e / A_p
        a1, a2 = 2.0 * r * math.cos(2.0 * math.pi * fp * dt), -r * r
        A[j, j], A[j, j + 1], A[j + 1, j] = a1, a2, 1.0
        B[j, 0] = 1.0
        row = n_fir + 2 * i
        C[row, j], C[row, j + 1], D[row, 0] = a1, a2, 1.0
        C[row + 1, j] = 1.0
    return DiscreteModel(A, B, C, D, dt)


# --------------------------------------------------------------------------- loops


def _siso(stacked: Array, dt: float) -> DiscreteModel:
    n = stacked.shape[0] - 1
    return DiscreteModel(stacked[:n, :n], stacked[:n, n:], stacked[n:, :n], stacked[n:, n:], dt)


def _q_from_r(r_model: DiscreteModel, fixed: DiscreteModel) -> DiscreteModel:
    """``Q = R (1 + F R)^-1``: ``v = R xi``, ``xi = e - F v`` (``F``: ``v -> e_q``, ``= -g_0``)."""
    F = fixed
    Mx = np.array([[0.0, -1.0], [1.0, 0.0]])  # R sees -F v (+ e), F sees v
    Nx = np.array([[1.0], [0.0]])
    Cy = np.array([[1.0, 0.0]])
    q = interconnect([r_model, F], Mx, Nx, Cy, np.zeros((1, 1)))
    return DiscreteModel(q.A, q.B, q.C, q.D, r_model.dt, ("e",), ("q",))


def addon_closed_loop(
    plant: DiscreteModel, controller: DiscreteModel, q_model: DiscreteModel, inverse: InverseModel
) -> DiscreteModel:
    """The loop of Fig. 2 with any ``Q`` given in state space: ``[d, w_1, ...] -> [pes, u]``.

    The same interconnection as :meth:`servoshape.loopshape.AddOnLoop.closed_loop`
    (``u = C(-y_m) - v``, ``v = Q(z^-m P_hat^-1 y_m - z^-m u)``, ``y_m = P u + d``)
    for a ``Q`` that is not a :class:`~servoshape.loopshape.QDesign`.

    Parameters
    ----------
    plant : DiscreteModel
        True plant (input 0 control, further inputs disturbances; output 0 position).
    controller : DiscreteModel
        Baseline controller.
    q_model : DiscreteModel
        ``Q`` (SISO, same ``dt``).
    inverse : InverseModel
        ``z^-m P_hat^-1``.

    Returns
    -------
    DiscreteModel
        Inputs ``d, w1, ...``; outputs ``pes, u``.

    Examples
    --------
    >>> from servoshape.loopshape import assemble_loop, design_q, stable_inverse
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> q, inv = design_q([100.0], 0.9, 1, 1000.0), stable_inverse(P, 1)
    >>> cl = addon_closed_loop(P, C, q.to_model(), inv)
    >>> ref = assemble_loop(P, C, q, inv).closed_loop()
    >>> bool(np.allclose(cl.freqresp([50.0])[0], ref.freqresp([50.0])[0]))
    True
    """
    if q_model.n_inputs != 1 or q_model.n_outputs != 1:
        msg = f"q_model must be SISO; got {q_model.n_outputs}x{q_model.n_inputs}"
        raise DimensionError(msg)
    P = plant
    m = inverse.delay
    check_bytes(
        "q_model",
        8.0 * (P.n_states + controller.n_states + q_model.n_states + 2 * m + 20) ** 2 * 4,
        what="the closed-loop state matrix of the add-on loop",
    )
    nw = P.n_inputs - 1
    blocks = [P, controller, q_model, inverse.model, delay_line(1, m, P.dt)]
    nu = P.n_inputs + 4
    Mx = np.zeros((nu, 5))
    Nx = np.zeros((nu, 1 + nw))
    Mx[0, 1], Mx[0, 2] = 1.0, -1.0  # u = c - v
    for i in range(nw):
        Nx[1 + i, 1 + i] = 1.0
    ie = P.n_inputs
    Mx[ie, 0], Nx[ie, 0] = -1.0, -1.0  # e = -(y + d)
    Mx[ie + 1, 3], Mx[ie + 1, 4] = 1.0, -1.0  # Q input = uhat - udel
    Mx[ie + 2, 0], Nx[ie + 2, 0] = 1.0, 1.0  # inverse sees y_m
    Mx[ie + 3, 1], Mx[ie + 3, 2] = 1.0, -1.0  # delay sees u
    Cy = np.zeros((2, 5))
    Dy = np.zeros((2, 1 + nw))
    Cy[0, 0], Dy[0, 0] = 1.0, 1.0
    Cy[1, 1], Cy[1, 2] = 1.0, -1.0
    cl = interconnect(blocks, Mx, Nx, Cy, Dy)
    names = ("d", *(f"w{i + 1}" for i in range(nw)))
    return DiscreteModel(cl.A, cl.B, cl.C, cl.D, cl.dt, names, ("pes", "u"))


def _loop_parts(
    plant: DiscreteModel,
    controller: DiscreteModel,
    inverse: InverseModel,
    freq: Array,
    *,
    cache: dict[str, Array] | None = None,
) -> tuple[Array, Array]:
    """``S_o`` and ``g = S_o (z^-m P_hat^-1 P - z^-m)`` at ``freq`` (Hz; 0 evaluated just above).

    ``cache`` keeps the controller and inverse responses across plants.
    """
    fs = 1.0 / plant.dt
    fe = np.where(freq == 0.0, 1e-9 * fs, freq)
    store: dict[str, Array] = {} if cache is None else cache
    if "C" not in store:
        store["C"] = controller.freqresp(fe)[:, 0, 0]
        store["Mi"] = inverse.freqresp(fe)
    P = plant.freqresp(fe)[:, 0, 0]
    zm = np.exp(-2j * np.pi * freq / fs * inverse.delay)
    S0 = 1.0 / (1.0 + P * store["C"])
    return S0, S0 * (store["Mi"] * P - zm)


def youla_sensitivity(
    base: AddOnLoop, inverse: InverseModel, q: Any, freq: Any
) -> tuple[Array, Array]:
    """``S`` from the affine Youla form ``S_o (1 - R h_0)`` and ``R = Q/(1 + Q g_0)``.

    Parameters
    ----------
    base : AddOnLoop
        The baseline loop (its plant is the nominal ``P``).
    inverse : InverseModel
        ``z^-m P_hat^-1``.
    q : array_like
        ``Q(e^{-j w})`` at ``freq``, shape (nf,).
    freq : array_like
        Frequencies (Hz), shape (nf,).

    Returns
    -------
    S : numpy.ndarray
        ``S_o (1 - R h_0)``, shape (nf,).
    R : numpy.ndarray
        The Youla parameter, shape (nf,).

    Examples
    --------
    >>> from servoshape.loopshape import assemble_loop, design_q, stable_inverse
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> qd, inv = design_q([100.0], 0.9, 1, 1000.0), stable_inverse(P, 1)
    >>> f = np.array([20.0, 100.0, 300.0])
    >>> S, R = youla_sensitivity(assemble_loop(P, C), inv, qd.q(f), f)
    >>> bool(np.allclose(S, assemble_loop(P, C, qd, inv).sensitivity(f)))
    True
    """
    f = np.atleast_1d(check_finite("freq", freq)).astype(float)
    Q = np.asarray(q, complex).ravel()
    if Q.size != f.size:
        msg = f"q: expected one value per frequency ({f.size}); got {Q.size}"
        raise DimensionError(msg)
    S0, g0 = _loop_parts(base.plant, base.controller, inverse, f)
    zm = np.exp(-2j * np.pi * f * base.plant.dt * inverse.delay)
    R = Q / (1.0 + Q * g0)
    return np.asarray(S0 * (1.0 - R * (g0 + zm))), np.asarray(R)


# --------------------------------------------------------------------------- uncertainty


def delta_g_disc(
    plant: DiscreteModel,
    controller: DiscreteModel,
    inverse: InverseModel,
    freq: Any,
    radius: Any,
    *,
    cache: dict[str, Array] | None = None,
) -> tuple[Array, Array]:
    """The exact image of a plant disc ``|P - P_i| <= rho`` under ``P -> g(P)``, per frequency.

    ``g(P) = (M P - z^-m)/(1 + C P)`` (``M = z^-m P_hat^-1``) is a Moebius map
    of the plant response, so the disc ``|P - P_i(w)| <= rho(w)`` maps onto a
    disc: with ``w_0 = 1 + C P_i`` and ``D = |w_0|^2 - rho^2 |C|^2 > 0``
    (``-1/C`` outside the plant disc, i.e. the baseline loop itself is
    robustly stable at that frequency) its centre is
    ``g(P_i) - (z^-m C + M) rho^2 conj(C) / (w_0 D)`` and its radius
    ``|z^-m C + M| rho / D``.

    Parameters
    ----------
    plant : DiscreteModel
        The variant ``P_i`` (input 0 control, output 0 position).
    controller : DiscreteModel
        Baseline controller ``C``.
    inverse : InverseModel
        ``z^-m P_hat^-1``.
    freq : array_like
        Frequencies (Hz), shape (nf,).
    radius : array_like
        ``rho(w) >= 0`` (plant units), shape (nf,).
    cache : dict, optional
        Keeps the controller and inverse responses across plants.

    Returns
    -------
    centre : numpy.ndarray
        Disc centre of ``g``, shape (nf,).
    rad : numpy.ndarray
        Disc radius of ``g``, shape (nf,); ``inf`` where ``D <= 0``.

    Examples
    --------
    >>> from servoshape.loopshape import stable_inverse
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> inv, f = stable_inverse(P, 1), np.array([10.0, 100.0])
    >>> c, r = delta_g_disc(P, C, inv, f, 0.0 * f)
    >>> bool(np.allclose(c, _loop_parts(P, C, inv, f)[1])), bool(np.all(r == 0))
    (True, True)
    """
    f = np.atleast_1d(check_finite("freq", freq)).astype(float)
    rho = np.broadcast_to(np.asarray(check_finite("radius", radius), float), f.shape)
    if np.any(rho < 0):
        msg = f"radius must be >= 0 at every frequency (a disc radius); got min {rho.min():g}"
        raise ParameterError(msg)
    store: dict[str, Array] = {} if cache is None else cache
    fs = 1.0 / plant.dt
    fe = np.where(f == 0.0, 1e-9 * fs, f)
    _S0, g = _loop_parts(plant, controller, inverse, f, cache=store)
    Cf, Mi = store["C"], store["Mi"]
    P = plant.freqresp(fe)[:, 0, 0]
    zm = np.exp(-2j * np.pi * f / fs * inverse.delay)
    w0 = 1.0 + Cf * P
    D = np.abs(w0) ** 2 - rho**2 * np.abs(Cf) ** 2
    k = zm * Cf + Mi
    with np.errstate(divide="ignore", invalid="ignore"):
        centre = np.where(D > 0, g - k * rho**2 * np.conj(Cf) / (w0 * D), g)
        rad = np.where(D > 0, np.abs(k) * rho / D, np.inf)
    return np.asarray(centre), np.asarray(rad)


def _stein(A: Array, Q: Array) -> Array:
    """``X = A X A' + Q`` by the complex Schur form, column by column (Bartels-Stewart/Kitagawa)."""
    T, U = sla.schur(A.astype(complex), output="complex")
    Qt = U.conj().T @ Q @ U
    n = A.shape[0]
    X = np.zeros((n, n), complex)
    eye = np.eye(n)
    for j in range(n - 1, -1, -1):
        rhs = -Qt[:, j]
        if j + 1 < n:
            rhs = rhs - T @ (X[:, j + 1 :] @ np.conj(T[j, j + 1 :]))
        X[:, j] = sla.solve_triangular(np.conj(T[j, j]) * T - eye, rhs)
    Xr = (U @ X @ U.conj().T).real
    return np.asarray(0.5 * (Xr + Xr.T))


def balanced_realisation(
    model: DiscreteModel, *, rtol: float = 1e-10
) -> tuple[DiscreteModel, Array, float]:
    """Balanced realisation of a stable SISO model, states below ``rtol`` x the largest HSV dropped.

    Square-root balancing: controllability and observability Gramians from
    the discrete Lyapunov equations (complex Schur form, after a diagonal
    scaling of the states), ``T = S^-1/2 U' L'`` from the SVD of
    ``L' R`` (``Wc = R R'``, ``Wo = L L'``).  The dropped states change the
    frequency response by at most ``2 sum(dropped HSV)`` (returned).

    Parameters
    ----------
    model : DiscreteModel
        Stable model (every pole strictly inside the unit circle).
    rtol : float
        Relative Hankel-singular-value threshold.

    Returns
    -------
    balanced : DiscreteModel
    hsv : numpy.ndarray
        Hankel singular values of the kept states, shape (n_kept,).
    error_bound : float
        ``2 sum`` of the dropped Hankel singular values (H-infinity bound).

    Raises
    ------
    UnstableError
        If ``model`` has a pole on or outside the unit circle.

    Examples
    --------
    >>> m = DiscreteModel([[0.5, 0.0], [0.0, 0.2]], [[1.0], [0.0]], [[1.0, 1.0]], [[0.0]], 1.0)
    >>> b, hsv, err = balanced_realisation(m)
    >>> b.n_states, err
    (1, 0.0)
    """
    n = model.A.shape[0]
    if n == 0:
        return model, np.zeros(0), 0.0
    # diagonal similarity first (realisations built by interconnection mix scales of 1e-9
    # and 1e9): the Gramians are then computed on a well-scaled model
    _, (sc, _perm) = sla.matrix_balance(model.A, permute=False, separate=True)
    A = model.A / sc[:, None] * sc[None, :]
    B = model.B / sc[:, None]
    C = model.C * sc[None, :]
    rad = float(np.max(np.abs(np.linalg.eigvals(A))))
    if not rad < 1.0:
        msg = (
            f"balanced_realisation: model must be stable (pole radius {rad:.6g} >= 1); "
            "a balanced realisation exists only for a stable model"
        )
        raise UnstableError(msg)
    Wc = _stein(A, B @ B.T)
    Wo = _stein(A.T, C.T @ C)

    def sqrtm_psd(W: Array) -> Array:
        e, V = np.linalg.eigh(0.5 * (W + W.T))
        return np.asarray(V * np.sqrt(np.clip(e, 0.0, None)))

    Rc, Lo = sqrtm_psd(Wc), sqrtm_psd(Wo)
    U, hsv, Vt = np.linalg.svd(Lo.T @ Rc)
    keep = hsv > rtol * hsv[0] if hsv.size and hsv[0] > 0 else np.zeros(hsv.size, bool)
    r = int(np.count_nonzero(keep))
    s = np.sqrt(hsv[:r])
    T = (U[:, :r] / s).T @ Lo.T  # r x n
    Ti = Rc @ Vt[:r].T / s  # n x r
    err = float(2.0 * np.sum(hsv[r:]))
    bal = DiscreteModel(T @ A @ Ti, T @ B, C @ Ti, model.D, model.dt, model.inputs, model.outputs)
    return bal, np.asarray(hsv[:r]), err


def _minphase(logmag: Array) -> Array:
    """Minimum-phase response with ``log|H| = logmag`` on the full circle (real cepstrum)."""
    N = logmag.size
    c = np.fft.ifft(logmag).real
    fold = np.zeros(N)
    fold[0] = c[0]
    fold[1 : N // 2] = 2.0 * c[1 : N // 2]
    fold[N // 2] = c[N // 2]
    return np.asarray(np.exp(np.fft.fft(fold)))


def achievable_bound(base: AddOnLoop, inverse: InverseModel, baseline_psd: Any) -> float:
    """Least nominal PES variance of any stable causal ``Q`` with this inverse (Wiener/H2 bound).

    The add-on loop with the inverse fixed is ``S = S_o (1 - R h_0)`` for
    every stable causal Youla parameter ``R`` (module notes), so the best
    ``Q`` of *any* order solves ``min_R sum Phi_o |1 - R h_0|^2``.  With the
    spectral factor ``W`` (minimum phase, ``|W|^2 = Phi_o``) and the
    inner-outer factorisation ``h_0 = h_in h_out`` (``h_out`` minimum phase
    with ``|h_out| = |h_0|``, ``|h_in| = 1`` carrying ``z^-m`` and the
    non-minimum-phase zeros) the cost is
    ``|| conj(h_in) W - W h_out R ||^2``; ``X = W h_out R`` ranges over all
    stable causal responses, so the minimum is the energy of the strictly
    anti-causal part of ``conj(h_in) W`` (negative-time impulse response,
    computed on the FFT grid of ``baseline_psd``).  For a perfect model
    (``h_0 = z^-m``) it is the ``m``-step prediction error, the
    minimum-variance bound (:func:`servoshape.loopshape.mv_bound_from_psd`).

    Parameters
    ----------
    base : AddOnLoop
        Baseline loop (nominal plant, controller).
    inverse : InverseModel
        The chosen ``z^-m P_hat^-1``.
    baseline_psd : array_like
        Baseline PES spectrum on the full circle (``var = mean``), shape (N,), N even.

    Returns
    -------
    float
        The variance (units of ``baseline_psd``); its accuracy is that of the
        grid (refine N until it settles).

    Examples
    --------
    >>> from servoshape.loopshape import assemble_loop, mv_bound_from_psd, stable_inverse
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> w = 2 * np.pi * np.arange(4096) / 4096
    >>> psd = 1.0 / np.abs(1 - 0.8 * np.exp(-1j * w)) ** 2
    >>> b = achievable_bound(assemble_loop(P, C), stable_inverse(P, 2), psd)
    >>> bool(abs(b - mv_bound_from_psd(psd, 2).variance) < 1e-9)
    True
    """
    psd = check_psd(baseline_psd)
    N = psd.size
    fs = 1.0 / base.plant.dt
    f = np.arange(N) * fs / N
    _S0, g0 = _loop_parts(base.plant, base.controller, inverse, f)
    h0 = g0 + np.exp(-2j * np.pi * f / fs * inverse.delay)
    mag = np.abs(h0)
    if not np.all(mag > 0):
        msg = "achievable_bound: h_0 vanishes on the grid (a zero on the unit circle); change N"
        raise ParameterError(msg)
    W = _minphase(0.5 * np.log(psd))
    h_in = h0 / _minphase(np.log(mag))
    x = np.fft.ifft(np.conj(h_in) * W)
    return float(np.sum(np.abs(x[N // 2 + 1 :]) ** 2) + 0.5 * abs(x[N // 2]) ** 2)


# --------------------------------------------------------------------------- result


@dataclass(frozen=True)
class OptimisedQ:
    """A ``Q`` from :func:`optimise_q`: the Youla parameter ``R`` and its ``Q`` in state space.

    Parameters
    ----------
    theta : numpy.ndarray
        Basis coefficients, shape (n_fir + 2 n_poles,): FIR taps, then
        ``(theta_p, theta'_p)`` per fixed pole pair.
    n_fir : int
        FIR taps of the basis.
    poles : tuple of (float, float)
        Fixed pole pairs ``(freq Hz, radius)``.
    b0 : FixedZeros
        Fixed zeros of ``R`` (and of ``Q``).
    delay : int
        ``m`` (samples).
    fs : float
        Sample rate (Hz).
    delta : float
        Certified ``Re(1 + R Delta_g_i) >= delta`` on the grid.
    r_model : DiscreteModel
        ``R`` (input ``xi``, output ``v``).
    q_model : DiscreteModel
        ``Q = R (1 - g_0 R)^-1`` (input ``e_q``, output ``v``), with the
        nominal ``v -> e_q`` map inside (the baseline loop and the inverse).
    controller : DiscreteModel
        The baseline controller it was designed with.
    plant : DiscreteModel
        The nominal plant it was designed on.
    inverse : InverseModel
        ``z^-m P_hat^-1``.
    predicted_variance : float
        Nominal PES variance ``sum Phi_o |1 - R h_0|^2`` (units of the spectrum).
    baseline_variance : float
        Baseline PES variance of the spectrum.
    unconstrained_variance : float
        The basis optimum without the robustness rows (nominal plant only).
    halfplane_variance : float
        The exact optimum of the convex problem with the fixed half-plane rows
        ``Re(1 + R Delta_g_i) >= delta`` (before any rotation): the best any
        ``R`` of the basis does on all variants under that certificate.
    certificate : numpy.ndarray
        ``min_w Re(e^{-j phi_i} (1 + R Delta_g_i))`` on the grid per variant
        (``phi_i = 0`` without rotations), shape (n,).
    pole_radius : numpy.ndarray
        Largest closed-loop pole modulus per variant, shape (n,).
    nominal_pole_radius : float
        Largest closed-loop pole modulus of the nominal loop.
    labels : tuple of str
        Variant labels.
    n_rows : int
        Robustness rows in the final QP (of ``n_variants x n_freq`` on the grid).
    n_rounds : int
        Cutting-plane rounds (all QP solves).
    n_rotations : int
        Half-plane rotations applied (see ``rotations`` of :func:`optimise_q`).
    solve_seconds : float
        Wall time of the design (responses, QP rounds, verification).
    objective : str
        ``"nominal"`` or ``"worst"`` (what was minimised).
    case_variance : numpy.ndarray
        Each variant's predicted PES variance through its own ``S``,
        ``sum Phi_o,i |(1 - R h_0)/(1 + R Delta_g_i)|^2``, shape (n,).
    q_delta : float or None
        Level of the ``Re(1 - R g_0)`` rows (None: not imposed).
    q_certificate : float
        ``min_w Re(rot (1 - R g_0))`` on the grid (nan without ``q_delta``).
    q_pole_radius : float
        Largest pole modulus of ``Q`` (before balancing).
    q_balance_error : float
        Largest ``|Q_balanced - Q|`` measured on (up to) 2048 grid frequencies;
        the balanced realisation is shipped only when it is within ``1e-3`` of
        ``max |Q|`` and the closed loops verify with it (nan: the full
        interconnected realisation is shipped).
    robust_set : bool
        True if the rows certify the plant discs (``plant_radius``), not only the variants.
    n_iterations : int
        Gauss-Newton steps (``objective="worst"``).
    achievable_variance : float
        :func:`achievable_bound`: the least nominal variance of any stable
        causal ``Q`` with this inverse.
    mv_variance : float
        The minimum-variance bound (``m``-step prediction error) on the same grid.
    """

    theta: Array
    n_fir: int
    poles: tuple[tuple[float, float], ...]
    b0: FixedZeros
    delay: int
    fs: float
    delta: float
    r_model: DiscreteModel
    q_model: DiscreteModel
    controller: DiscreteModel
    plant: DiscreteModel
    inverse: InverseModel
    predicted_variance: float
    baseline_variance: float
    unconstrained_variance: float
    halfplane_variance: float
    certificate: Array
    pole_radius: Array
    nominal_pole_radius: float
    labels: tuple[str, ...]
    n_rows: int
    n_rounds: int
    n_rotations: int
    solve_seconds: float
    objective: str = "nominal"
    case_variance: Array = dataclass_field(default_factory=lambda: np.zeros(0))
    q_delta: float | None = None
    q_certificate: float = math.nan
    q_pole_radius: float = math.nan
    q_balance_error: float = math.nan
    robust_set: bool = False
    n_iterations: int = 0
    achievable_variance: float = math.nan
    mv_variance: float = math.nan

    @property
    def worst_variance(self) -> float:
        """Largest of :attr:`case_variance` (the nominal variance without variants)."""
        return (
            float(np.max(self.case_variance))
            if self.case_variance.size
            else self.predicted_variance
        )

    @property
    def worst_three_sigma(self) -> float:
        """``3 sqrt(worst_variance)``."""
        return 3.0 * math.sqrt(self.worst_variance)

    @property
    def q_stable(self) -> bool:
        """True if every pole of ``Q`` itself lies strictly inside the unit circle."""
        return bool(self.q_pole_radius < 1.0)

    @property
    def q_max_entry(self) -> float:
        """Largest entry modulus of ``Q``'s realisation (balanced when stable)."""
        m = self.q_model
        return float(max(np.max(np.abs(x), initial=0.0) for x in (m.A, m.B, m.C, m.D)))

    @property
    def predicted_three_sigma(self) -> float:
        """``3 sqrt(predicted_variance)``."""
        return 3.0 * math.sqrt(self.predicted_variance)

    @property
    def unconstrained_three_sigma(self) -> float:
        """``3 sqrt(unconstrained_variance)`` (the nominal-only optimum of the basis)."""
        return 3.0 * math.sqrt(self.unconstrained_variance)

    @property
    def all_stable(self) -> bool:
        """True if the nominal loop and every variant have all poles inside ``|z| < 1``."""
        return bool(self.nominal_pole_radius < 1.0 and np.all(self.pole_radius < 1.0))

    def r(self, freq: Any) -> Array:
        """``R(e^{-j w})`` at ``freq`` (Hz), shape (nf,), from the basis."""
        f = np.atleast_1d(check_finite("freq", freq)).astype(float)
        zi = np.exp(-2j * np.pi * f / self.fs)
        Phi = _basis_zi(zi, self.n_fir, self.poles, self.fs)
        return np.asarray((Phi @ self.theta) * self.b0.response_zi(zi))

    def q(self, freq: Any) -> Array:
        """``Q(e^{-j w})`` at ``freq`` (Hz), shape (nf,), from :attr:`q_model`."""
        return np.asarray(self.q_model.freqresp(freq)[:, 0, 0])

    def sensitivity(self, freq: Any, plant: DiscreteModel | None = None) -> Array:
        """``S`` of the add-on loop on ``plant`` (nominal if omitted) at ``freq`` (Hz), shape (nf,).

        From the Youla form ``S = S_o,i (1 - R h_0) / (1 + R Delta_g_i)``
        (module notes): exact, and without the closed loop's state space,
        whose FIR shift register makes a per-point solve necessary.

        Examples
        --------
        >>> from servoshape.loopshape import assemble_loop, stable_inverse
        >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
        >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
        >>> w = 2 * np.pi * np.arange(512) / 512
        >>> oq = optimise_q(assemble_loop(P, C), stable_inverse(P, 1),
        ...                 [P.scale_output(1.2)], 1.0 + 0.0 * w, n_fir=3)
        >>> f = np.array([10.0, 100.0])
        >>> Pv = P.scale_output(1.2)
        >>> S_ss = oq.closed_loop(Pv).freqresp(f)[:, 0, 0]
        >>> bool(np.allclose(oq.sensitivity(f, Pv), S_ss))
        True
        """
        f = np.atleast_1d(check_finite("freq", freq)).astype(float)
        P = self.plant if plant is None else plant
        cache: dict[str, Array] = {}
        _S0n, g0 = _loop_parts(self.plant, self.controller, self.inverse, f, cache=cache)
        S0, g = _loop_parts(P, self.controller, self.inverse, f, cache=cache)
        R = self.r(f)
        zm = np.exp(-2j * np.pi * f / self.fs * self.delay)
        return np.asarray(S0 * (1.0 - R * (g0 + zm)) / (1.0 + R * (g - g0)))

    def closed_loop(self, plant: DiscreteModel) -> DiscreteModel:
        """The add-on loop with ``plant`` (nominal or a variant): ``[d, w...] -> [pes, u]``."""
        return addon_closed_loop(plant, self.controller, self.q_model, self.inverse)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON summary (coefficients, figures, certificate)."""
        return {
            "theta": self.theta.tolist(),
            "n_fir": self.n_fir,
            "poles": [list(p) for p in self.poles],
            "b0": self.b0.label,
            "delay": self.delay,
            "fs": self.fs,
            "delta": self.delta,
            "r_states": self.r_model.n_states,
            "q_states": self.q_model.n_states,
            "predicted_three_sigma": self.predicted_three_sigma,
            "baseline_three_sigma": 3.0 * math.sqrt(self.baseline_variance),
            "unconstrained_three_sigma": self.unconstrained_three_sigma,
            "halfplane_three_sigma": 3.0 * math.sqrt(self.halfplane_variance),
            "min_certificate": float(np.min(self.certificate)) if self.certificate.size else None,
            "worst_pole_radius": float(np.max(self.pole_radius, initial=0.0)),
            "nominal_pole_radius": self.nominal_pole_radius,
            "all_stable": self.all_stable,
            "n_rows": self.n_rows,
            "n_rounds": self.n_rounds,
            "n_rotations": self.n_rotations,
            "solve_seconds": self.solve_seconds,
            "objective": self.objective,
            "case_three_sigma": [3.0 * math.sqrt(v) for v in self.case_variance],
            "worst_predicted_three_sigma": self.worst_three_sigma,
            "q_delta": self.q_delta,
            "q_certificate": None if math.isnan(self.q_certificate) else self.q_certificate,
            "q_pole_radius": self.q_pole_radius,
            "q_stable": self.q_stable,
            "q_max_entry": self.q_max_entry,
            "q_balance_error": None if math.isnan(self.q_balance_error) else self.q_balance_error,
            "robust_set": self.robust_set,
            "n_iterations": self.n_iterations,
            "achievable_bound_three_sigma": 3.0 * math.sqrt(self.achievable_variance),
            "mv_bound_three_sigma": 3.0 * math.sqrt(self.mv_variance),
        }


# --------------------------------------------------------------------------- design


def _qp(f: Array, A: Array, lo: Array) -> Array:
    """``min 0.5 |y|^2 + f'y`` s.t. ``A y >= lo`` (DAQP; the Hessian is the identity)."""
    import daqp

    n = f.size
    if A.shape[0] == 0:
        return np.asarray(-f)
    H = np.eye(n)
    up = np.full(A.shape[0], 1e30)
    x, _fval, flag, _info = daqp.solve(
        H, np.ascontiguousarray(f), np.ascontiguousarray(A), up, np.ascontiguousarray(lo)
    )
    if flag == -1:
        msg = (
            "optimise_q: the robustness rows are infeasible for this basis (no R with "
            "Re(1 + R Delta_g) >= delta at every grid point); lower delta"
        )
        raise InfeasibleError(msg, blocking="robust stability", suggestion="lower delta")
    if flag < 0:
        msg = f"optimise_q: DAQP failed with exit flag {flag}; lower n_fir or change the poles"
        raise SolverError(msg)
    return np.asarray(x)


class _Rows:
    """Robustness rows ``Re(rot (1 + R (G + rad u))) >= level`` for every ``|u| <= 1``.

    One *set* per variant (``G`` the centre of its ``Delta g`` disc, ``rad``
    its radius) and one for ``Q`` itself (``G = -g_0``, ``rad = 0``:
    ``Re(1 - R g_0) > 0`` keeps ``1 - R g_0`` from winding, so
    ``Q = R/(1 - R g_0)`` has no pole outside the unit circle).  The robust
    row at a grid point reads ``Re(rot (1 + R G)) - rad |R| >= level``; it is
    imposed by cutting planes, each a linear row at a fixed ``u`` (the worst
    ``u = -conj(rot R)/|R|`` of the iterate that violated it), so every row
    is implied by the robust condition and the QP stays a QP.
    """

    def __init__(self, G: Array, rad: Array, level: Array) -> None:
        self.G, self.rad, self.level = G, rad, level
        self.s = np.zeros(0, int)
        self.k = np.zeros(0, int)
        self.u = np.zeros(0, complex)

    @property
    def n(self) -> int:
        return int(self.s.size)

    def margin(self, R: Array, rot: Array) -> Array:
        """``Re(rot (1 + R G)) - rad |R|`` per set and grid point, shape (n_sets, nf)."""
        m = (rot * (1.0 + self.G * R[None, :])).real
        return np.asarray(m - self.rad * np.abs(R)[None, :])

    def matrix(self, PhiT: Array, rot: Array) -> tuple[Array, Array]:
        """Rows ``M y >= lo`` (``R = PhiT y``) of the stored cutting planes."""
        s, k = self.s, self.k
        rg = rot[s, k]
        coef = rg * (self.G[s, k] + self.rad[s, k] * self.u)
        return (coef[:, None] * PhiT[k]).real, self.level[s] - rg.real

    def add(self, viol: Array, R: Array, rot: Array, tol: float) -> None:
        """New rows at the local maxima of the violation (per set) above ``tol``."""
        ss, ks = [self.s], [self.k]
        for i in range(viol.shape[0]):
            v = viol[i]
            kk = np.flatnonzero((v > tol) & (v >= np.roll(v, 1)) & (v >= np.roll(v, -1)))
            ss.append(np.full(kk.size, i))
            ks.append(kk)
        s_new, k_new = np.concatenate(ss[1:]), np.concatenate(ks[1:])
        Rk = R[k_new] * rot[s_new, k_new]
        mag = np.abs(Rk)
        u = np.where(mag > 0, -np.conj(Rk) / np.where(mag > 0, mag, 1.0), 0.0)
        u = np.where(self.rad[s_new, k_new] > 0, u, 0.0)
        self.s = np.concatenate([self.s, s_new])
        self.k = np.concatenate([self.k, k_new])
        self.u = np.concatenate([self.u, u])
        # rows without a disc (rad = 0) are the same at any u: keep one per (set, point)
        key = self.s * (self.G.shape[1] + 1) + self.k
        disc = self.rad[self.s, self.k] > 0
        _, first = np.unique(key[~disc], return_index=True)
        idx = np.concatenate([np.flatnonzero(~disc)[first], np.flatnonzero(disc)])
        self.s, self.k, self.u = self.s[idx], self.k[idx], self.u[idx]


def _cutting_planes(
    solve: Any,
    PhiT: Array,
    rows: _Rows,
    rot: Array,
    tol: float,
    max_rounds: int,
) -> tuple[Array, int]:
    """Solve, add the violated robust rows, repeat until the grid is clean (``<= tol``)."""
    viol = np.zeros(0)
    for n in range(1, max(max_rounds, 0) + 1):
        M, lo = rows.matrix(PhiT, rot)
        y = solve(M, lo + 10.0 * tol)
        R = PhiT @ y
        viol = rows.level[:, None] - rows.margin(R, rot)
        if float(np.max(viol, initial=-np.inf)) <= tol:
            return y, n
        rows.add(viol, R, rot, tol)
    msg = (
        f"optimise_q: the cutting planes did not settle in the rounds left "
        f"(largest violation {float(np.max(viol, initial=-np.inf)):.3g}); raise max_rounds"
    )
    raise SolverError(msg)


def _socp_rows(cones: list[tuple[Array, Array, float]], n: int, M: Array, lo: Array) -> Array:
    return _socp(cones, M, lo, n)


def _qp_chol(L: Array, g: Array, M: Array, lo: Array) -> Array:
    """``min 0.5 y'LL'y + g'y`` s.t. ``M y >= lo``, whitened by ``z = L'y`` (DAQP)."""
    fz = sla.solve_triangular(L, g, lower=True)
    Mz = sla.solve_triangular(L, M.T, lower=True).T if M.size else M
    return np.asarray(sla.solve_triangular(L.T, _qp(fz, Mz, lo), lower=False))


def _socp(cones: list[tuple[Array, Array, float]], M: Array, lo: Array, n: int) -> Array:
    """``min s`` s.t. ``||[A_i y + b_i, c_i]|| <= s`` per case and ``M y >= lo`` (Clarabel)."""
    import clarabel
    import scipy.sparse as sp

    blocks_A: list[Array] = []
    blocks_b: list[Array] = []
    cone_spec: list[Any] = []
    if M.shape[0]:
        blocks_A.append(np.hstack([-M, np.zeros((M.shape[0], 1))]))
        blocks_b.append(-lo)
        cone_spec.append(clarabel.NonnegativeConeT(M.shape[0]))
    for Ai, bi, ci in cones:
        m = Ai.shape[0]
        Ak = np.zeros((m + 2, n + 1))
        Ak[0, n] = -1.0
        Ak[1 : m + 1, :n] = -Ai
        blocks_A.append(Ak)
        blocks_b.append(np.concatenate([[0.0], bi, [math.sqrt(max(ci, 0.0))]]))
        cone_spec.append(clarabel.SecondOrderConeT(m + 2))
    A = sp.csc_matrix(np.vstack(blocks_A))
    bvec = np.concatenate(blocks_b)
    q = np.zeros(n + 1)
    q[n] = 1.0
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    sol = clarabel.DefaultSolver(sp.csc_matrix((n + 1, n + 1)), q, A, bvec, cone_spec, settings)
    res = sol.solve()
    status = str(res.status)
    if "Infeasible" in status:
        msg = (
            "optimise_q: the robustness rows are infeasible for this basis (no R meets "
            "them at every grid point); lower delta, q_delta or the plant radius"
        )
        raise InfeasibleError(msg, blocking="robust stability", suggestion="lower delta")
    if "Solved" not in status:
        msg = f"optimise_q: Clarabel ended with status {status}; lower n_fir or change the poles"
        raise SolverError(msg)
    return np.asarray(res.x[:n])


def _rotation(w: Array) -> Array:
    """Half-planes turned to the phase of ``w = 1 + R G`` at each grid point (per plant).

    The next design's rows are ``Re(w_new conj(w) / |w|) >= delta``: then
    ``Re(w_new / w) > 0``, so ``w_new / w`` cannot encircle the origin and
    ``w_new`` keeps the winding of ``w`` (zero: argument principle).  The
    present design stays feasible (its rows read ``|w| >= delta``), so the
    variance does not increase.  Between grid points the argument needs the
    grid to resolve the phase of ``w``; :func:`optimise_q` therefore checks
    every rotated design by its closed-loop poles and keeps the last one that
    passes.
    """
    return np.asarray(np.exp(-1j * np.angle(w)))


def optimise_q(
    base: AddOnLoop,
    inverse: InverseModel,
    plants: Sequence[DiscreteModel],
    baseline_psd: Any,
    *,
    bands_hz: Sequence[float] = (),
    radii: Sequence[float] = _DEFAULT_RADII,
    poles: Sequence[tuple[float, float]] | None = None,
    n_fir: int = 64,
    b0: str | FixedZeros = "1",
    delta: float = 0.1,
    labels: Sequence[str] | None = None,
    max_rounds: int = 200,
    tol: float = 1e-6,
    rotations: int = 0,
    objective: str = "nominal",
    case_psd: Any = None,
    plant_radius: Any = None,
    g_radius: Any = None,
    q_delta: float | None = 0.05,
    max_iterations: int = 30,
    worst_method: str = "weights",
    balance_rtol: float = 1e-10,
) -> OptimisedQ:
    """Minimum predicted PES variance ``Q`` over a Youla basis, robust on every plant variant.

    Minimises the nominal PES variance ``sum_k Phi_o(w_k) |1 - R h_0|^2``
    (``objective="nominal"``; ``Phi_o`` the baseline PES spectrum,
    ``S = S_o (1 - R h_0)`` affine in the basis coefficients, see the module
    notes) or the worst over the variants of each variant's own predicted
    variance ``sum_k Phi_o,i |(1 - R h_0)/(1 + R Delta_g_i)|^2``
    (``objective="worst"``: Gauss-Newton steps with the variant
    sensitivities linearised at the iterate, the maximum over the variants
    by Lawson weights or an exact epigraph (``worst_method``), and a
    backtracking line search on the exact worst case; every iterate keeps
    every row) subject to
    ``Re(1 + R Delta_g_i) >= delta`` at every grid frequency for every plant
    in ``plants`` (a Nyquist certificate: each variant loop stays stable and
    its sensitivity is amplified by at most ``1/delta`` over the Youla form).
    With ``plant_radius`` the rows hold for every plant whose response lies
    within ``plant_radius[i]`` of variant ``i`` at each frequency (the exact
    image disc of ``Delta_g``, :func:`delta_g_disc`): ``Re(1 + R c_i) -
    r_i |R| >= delta``, so every such plant -- a continuous set, e.g. modes
    moved in frequency and damping -- is certified by the homotopy from
    ``P_i`` (the disc is convex and the rows never let ``1 + R Delta_g``
    reach zero).  With ``q_delta`` the rows ``Re(1 - R g_0) >= q_delta``
    make ``Q = R/(1 - R g_0)`` itself stable (its poles are the zeros of
    ``1 - R g_0``; ``R`` and ``g_0`` are stable).  The robustness rows are
    added by cutting planes (local maxima of the violation over the full
    grid, per set).  The result is verified by the poles of ``Q`` (then put
    in a balanced realisation) and the closed-loop poles of the nominal loop
    and every variant with that realisation.

    Parameters
    ----------
    base : AddOnLoop
        Baseline loop (nominal plant, controller, no ``Q``).
    inverse : InverseModel
        ``z^-m P_hat^-1`` (its ``m`` is the design's delay).
    plants : sequence of DiscreteModel
        Variant plants (input 0 control, output 0 position), shape (n,).
    baseline_psd : array_like
        Baseline PES spectrum on the full-circle grid ``w_k = 2 pi k / N``
        with ``var = mean(psd)``, shape (N,), N even (as
        :func:`servoshape.loopshape.predict_pes_variance`); the constraint
        grid is its half grid ``k = 0..N/2``.
    bands_hz : sequence of float
        Disturbance peaks (Hz): a fixed pole pair at each for each radius in ``radii``.
    radii : sequence of float
        Pole radii in (0, 1) used with ``bands_hz``.
    poles : sequence of (float, float), optional
        Explicit fixed pole pairs ``(freq Hz, radius)`` (instead of ``bands_hz`` x ``radii``).
    n_fir : int
        FIR taps ``z^0 .. z^-(n_fir-1)`` of the basis (``>= 0``).
    b0 : str or FixedZeros
        Fixed zeros of ``R`` (:func:`servoshape.loopshape.parse_b0`).
    delta : float
        Certificate level in (0, 1].
    labels : sequence of str, optional
        One label per plant.
    max_rounds : int
        Most cutting-plane rounds (per solve).
    tol : float
        Accepted violation of a robustness row on the grid (the QP imposes
        the rows ``10 tol`` tighter, above DAQP's primal tolerance).
    rotations : int
        Most sequential-convex refinements: the half-plane of each row is
        turned to the phase of the previous design's ``1 + R Delta_g_i`` at
        that frequency and the problem solved again.  Each step keeps the previous
        design feasible, so the objective does not increase; a step is kept
        only if its closed loops verify stable, and the refinement stops when
        a step gains less than ``1e-4`` of the objective (0: the fixed
        half-plane ``Re(1 + R Delta_g_i) >= delta``).
    objective : {"nominal", "worst"}
        The nominal plant's predicted variance, or the worst over ``plants``.
    case_psd : array_like, optional
        Each variant's own baseline PES spectrum (full circle, ``var = mean``),
        shape (n, N); default ``Phi_o |S_o,i / S_o|^2`` (the nominal
        disturbance seen at the output of each variant's baseline loop).
    plant_radius : array_like, optional
        Frequency-wise radius of the plant uncertainty around each variant
        on the half grid (plant units, ``>= 0``), shape (n, N/2 + 1); None:
        the certificate holds on the variants only.
    g_radius : array_like, optional
        Frequency-wise radius of ``Delta_g_i`` itself (the set of ``g`` of
        the plants around variant ``i``, e.g. from sampled perturbations),
        shape (n, N/2 + 1): the rows read ``Re(1 + R Delta_g_i) - r_i |R| >=
        delta``; use it instead of ``plant_radius`` where a plant disc would
        reach ``-1/C`` although the actual set does not.  Not with ``plant_radius``.
    q_delta : float or None
        Level of ``Re(1 - R g_0) >= q_delta`` (Q itself stable) in (0, 1];
        None: Q's own stability is not imposed (only checked).
    max_iterations : int
        Most Gauss-Newton steps of ``objective="worst"`` per solve.
    worst_method : {"weights", "socp"}
        How each step of ``objective="worst"`` treats the maximum over the
        variants: ``"weights"`` (default) minimises a weighted sum of the
        linearised case variances (one DAQP QP per cutting-plane round),
        the weights updated after each step by Lawson's rule
        ``lambda_i <- lambda_i (v_i / max v)^4`` towards the minimax;
        ``"socp"`` minimises the largest linearised case variance exactly
        (an epigraph, one second-order-cone programme on Clarabel per round;
        slower).
    balance_rtol : float
        Hankel singular values below ``balance_rtol`` x the largest are
        dropped from the balanced realisation of ``Q``
        (:func:`balanced_realisation`; the bound on the change is reported).

    Returns
    -------
    OptimisedQ

    Raises
    ------
    InfeasibleError
        If the rows cannot be met (``delta`` too high for the basis) or the
        verified design has a closed-loop pole on or outside the unit circle.
    SolverError
        If DAQP or Clarabel fails or the cutting planes do not settle in ``max_rounds``.
    ParameterError, DimensionError, BudgetError
        Bad arguments or sizes.

    Examples
    --------
    >>> from servoshape.loopshape import assemble_loop, stable_inverse
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> w = 2 * np.pi * np.arange(2048) / 2048
    >>> psd = 1.0 + 50.0 / np.abs(1 - 1.6 * np.cos(0.63) * np.exp(-1j * w)
    ...                           + 0.64 * np.exp(-2j * w)) ** 2
    >>> oq = optimise_q(assemble_loop(P, C), stable_inverse(P, 1),
    ...                 [P.scale_output(g) for g in (0.5, 1.5)], psd,
    ...                 bands_hz=[100.0], radii=[0.8], n_fir=4, objective="worst")
    >>> oq.all_stable, oq.q_stable, oq.worst_variance < oq.baseline_variance
    (True, True, True)
    """
    t0 = time.perf_counter()
    if not isinstance(base, AddOnLoop) or base.q is not None:
        msg = "base must be the baseline AddOnLoop (assemble_loop(P, C) without q)"
        raise ParameterError(msg)
    if not isinstance(inverse, InverseModel):
        msg = f"inverse must be an InverseModel (stable_inverse); got {type(inverse).__name__}"
        raise ParameterError(msg)
    if worst_method not in ("weights", "socp"):
        msg = f"worst_method must be 'weights' or 'socp'; got {worst_method!r}"
        raise ParameterError(msg)
    if objective not in ("nominal", "worst"):
        msg = f"objective must be 'nominal' or 'worst' (the minimised variance); got {objective!r}"
        raise ParameterError(msg)
    dt = base.plant.dt
    fs = 1.0 / dt
    nf_ = int(n_fir)
    if nf_ != n_fir or nf_ < 0:
        msg = f"n_fir must be an integer >= 0 (FIR taps of the basis); got {n_fir!r}"
        raise ParameterError(msg)
    if poles is None:
        pl = [(float(b), float(r)) for b in bands_hz for r in radii]
    else:
        pl = list(poles)
    pp = _check_poles(pl, fs)
    nb = nf_ + 2 * len(pp)
    if nb == 0:
        msg = "optimise_q: empty basis; give n_fir >= 1 or fixed poles (bands_hz, radii)"
        raise ParameterError(msg)
    check_samples("n_fir", nb, what="basis functions of R")
    dl = float(check_finite("delta", delta))
    if not 0.0 < dl <= 1.0:
        msg = f"delta must lie in (0, 1] (Re(1 + R Delta_g) >= delta); got {dl:g}"
        raise ParameterError(msg)
    qdl = None if q_delta is None else float(check_finite("q_delta", q_delta))
    if qdl is not None and not 0.0 < qdl <= 1.0:
        msg = f"q_delta must lie in (0, 1] (Re(1 - R g_0) >= q_delta) or be None; got {qdl:g}"
        raise ParameterError(msg)
    plants = list(plants)
    labs = tuple(labels) if labels is not None else tuple(f"case {i}" for i in range(len(plants)))
    if len(labs) != len(plants):
        msg = f"labels: expected {len(plants)} labels (one per plant), got {len(labs)}"
        raise DimensionError(msg)
    if objective == "worst" and not plants:
        msg = "objective='worst' needs at least one plant variant (the worst is over plants)"
        raise ParameterError(msg)
    fz = b0 if isinstance(b0, FixedZeros) else parse_b0(b0, fs)
    psd = check_psd(baseline_psd)
    N = psd.size
    pes = PESModel(base, inverse, psd)
    nfreq = pes.f.size
    check_bytes(
        "baseline_psd", 16.0 * nfreq * (nb + 3 * len(plants) + 2) * 3, what="the design grid"
    )
    if plant_radius is not None and g_radius is not None:
        msg = "plant_radius and g_radius: give one uncertainty description, not both"
        raise ParameterError(msg)
    grad = None
    if g_radius is not None:
        grad = np.asarray(check_finite("g_radius", g_radius), float)
        if grad.shape != (len(plants), nfreq) or np.any(grad < 0):
            msg = (
                f"g_radius: expected shape ({len(plants)}, {nfreq}) of radii >= 0 (variants x "
                f"half grid N/2 + 1); got {grad.shape}"
            )
            raise DimensionError(msg)
    rho = None
    if plant_radius is not None:
        rho = np.asarray(check_finite("plant_radius", plant_radius), float)
        if rho.shape != (len(plants), nfreq):
            msg = (
                f"plant_radius: expected shape ({len(plants)}, {nfreq}) (variants x half grid "
                f"N/2 + 1); got {rho.shape}"
            )
            raise DimensionError(msg)
        if np.any(rho < 0):
            msg = f"plant_radius must be >= 0 (a disc radius); got min {rho.min():g}"
            raise ParameterError(msg)
    wts = np.full(nfreq, 2.0 / N)
    wts[0] = wts[-1] = 1.0 / N

    # responses: basis, h_0 = g_0 + z^-m, Delta_g_i = g_i - g_0 and its uncertainty disc
    Phi = _basis_zi(pes.zi, nf_, pp, fs) * fz.response_zi(pes.zi)[:, None]
    g0 = pes.g
    h0 = g0 + pes.zm
    nv = len(plants)
    dG = np.empty((nv, nfreq), complex)
    Gc = np.empty((nv, nfreq), complex)
    Gr = np.zeros((nv, nfreq))
    S0v = np.empty((nv, nfreq), complex)
    cache: dict[str, Array] = {}
    S0n, _g = _loop_parts(base.plant, base.controller, inverse, pes.f, cache=cache)
    for i, Pv in enumerate(plants):
        S0v[i], gi = _loop_parts(Pv, base.controller, inverse, pes.f, cache=cache)
        dG[i] = gi - g0
        if rho is None:
            Gc[i] = dG[i]
            if grad is not None:
                Gr[i] = grad[i]
        else:
            ci, Gr[i] = delta_g_disc(Pv, base.controller, inverse, pes.f, rho[i], cache=cache)
            if not np.all(np.isfinite(Gr[i])):
                k = int(np.flatnonzero(~np.isfinite(Gr[i]))[0])
                msg = (
                    f"plant_radius: the disc around {labs[i]} at {pes.f[k]:.1f} Hz contains "
                    "-1/C (the baseline loop itself is not robustly stable on it); "
                    "shrink the radius"
                )
                raise InfeasibleError(msg, blocking="baseline robust stability")
            Gc[i] = ci - g0
    sets_G = [Gc]
    sets_r = [Gr]
    levels = [np.full(nv, dl)]
    if qdl is not None:
        sets_G.append(-g0[None, :])
        sets_r.append(np.zeros((1, nfreq)))
        levels.append(np.array([qdl]))
    rows = _Rows(np.vstack(sets_G), np.vstack(sets_r), np.concatenate(levels))
    n_sets = rows.G.shape[0]
    if case_psd is None:
        wcase = pes.wpsd[None, :] * np.abs(S0v / S0n[None, :]) ** 2
    else:
        cp = np.asarray(check_finite("case_psd", case_psd), float)
        if cp.shape != (nv, N) or np.any(cp < 0):
            msg = f"case_psd: expected shape ({nv}, {N}) of spectra >= 0; got {cp.shape}"
            raise DimensionError(msg)
        wcase = wts[None, :] * cp[:, : N // 2 + 1]

    # whitened least squares: |sqrt(w)(1 - h_0 Phi theta)|^2 = |U'b - y|^2 + const
    sw = np.sqrt(pes.wpsd)
    Ah = h0[:, None] * Phi
    Ar = np.vstack([sw[:, None] * Ah.real, sw[:, None] * Ah.imag])
    br = np.concatenate([sw, np.zeros_like(sw)])
    Qa, Ra = sla.qr(Ar, mode="economic")  # tall: QR first, then the small SVD
    Ur, s, Vt = sla.svd(Ra)
    U = Qa @ Ur
    keep = s > s[0] * 1e-10
    U, s, Vt = U[:, keep], s[keep], Vt[keep]
    T = Vt.T / s  # theta = T y
    c = U.T @ br
    total = float(br @ br)
    PhiT = Phi @ T  # R on the grid = PhiT @ y
    ny = PhiT.shape[1]

    def variance(y: Array) -> float:
        return float(np.sum(np.abs(1.0 - (PhiT @ y) * h0) ** 2 * pes.wpsd))

    def case_variance(y: Array) -> Array:
        R = PhiT @ y
        r = (1.0 - R * h0)[None, :] / (1.0 + R[None, :] * dG)
        return np.asarray(np.sum(np.abs(r) ** 2 * wcase, axis=1))

    def worst(y: Array) -> float:
        return float(np.max(case_variance(y)))

    def nominal_solve(M: Array, lo: Array) -> Array:
        return _qp(-c, M, lo)

    n_iter = 0

    def solve(y0: Array | None, rot: Array, rounds: int) -> tuple[Array, int]:
        """The objective's optimum under the rows (cutting planes; Gauss-Newton for the worst)."""
        nonlocal n_iter
        if objective == "nominal" or y0 is None:
            y, used = _cutting_planes(nominal_solve, PhiT, rows, rot, tol, rounds)
            if objective == "nominal":
                return y, used
        else:
            y, used = y0, 0
        J = worst(y)
        lam = np.full(nv, 1.0 / nv)
        stalls = 0
        for _ in range(int(max_iterations)):
            R = PhiT @ y
            cones = []
            for i in range(nv):
                d = 1.0 + R * dG[i]
                sc = (1.0 - R * h0) / d
                Jc = -(h0 + dG[i]) / d**2
                swi = np.sqrt(wcase[i])
                Ai = (swi * Jc)[:, None] * PhiT
                bi = swi * (sc - Jc * R)
                Ast = np.vstack([Ai.real, Ai.imag])
                bst = np.concatenate([bi.real, bi.imag])
                Qi, Ri = sla.qr(Ast, mode="economic")
                cb = Qi.T @ bst
                cones.append((Ri, cb, float(bst @ bst - cb @ cb)))
            step_solve: Any
            if worst_method == "socp":
                step_solve = functools.partial(_socp_rows, cones, ny)
            else:
                # Lawson weights on the linearised case variances: one QP per round
                H = np.sum([lam[i] * cones[i][0].T @ cones[i][0] for i in range(nv)], axis=0)
                g = np.sum([lam[i] * cones[i][0].T @ cones[i][1] for i in range(nv)], axis=0)
                L = np.linalg.cholesky(H + 1e-12 * np.trace(H) / ny * np.eye(ny))

                step_solve = functools.partial(_qp_chol, L, g)

            y_new, u2 = _cutting_planes(step_solve, PhiT, rows, rot, tol, rounds - used)
            used += u2
            n_iter += 1
            step, Jt = 1.0, math.inf
            while step >= 1.0 / 64:
                yt = y + step * (y_new - y)
                Jt = worst(yt)
                if Jt < J:
                    break
                step *= 0.5
            gain = 1.0 - Jt / J if Jt < J else 0.0
            if Jt < J:
                y, J = yt, Jt
            cv = case_variance(y)
            lam = lam * (cv / np.max(cv)) ** 4
            lam = lam / np.sum(lam)
            stalls = stalls + 1 if gain < _ROTATION_GAIN else 0
            if stalls >= (1 if worst_method == "socp" else 3):
                break
        return y, used

    def obj(y: Array) -> float:
        return worst(y) if objective == "worst" else variance(y)

    def stable(nom: float, rad: Array) -> bool:
        return bool(nom < 1.0 and np.all(rad < 1.0))

    bm = _basis_model(nf_, pp, dt)
    fir0 = fir_model(fz.poly, dt)
    fixed = _siso(fixed_part(base.plant, base.controller, inverse), dt)

    def realise(
        y: Array,
    ) -> tuple[DiscreteModel, DiscreteModel, float, float, Array, float]:
        """``R``, ``Q`` (balanced when stable), Q's pole radius, closed-loop pole radii."""
        th = T @ y
        rm = fir0.series(DiscreteModel(bm.A, bm.B, th[None, :] @ bm.C, th[None, :] @ bm.D, dt))
        r_m = DiscreteModel(rm.A, rm.B, rm.C, rm.D, dt, ("xi",), ("v",))
        q_m = _q_from_r(r_m, fixed)
        qp = np.linalg.eigvals(q_m.A) if q_m.n_states else np.zeros(0)
        q_rad = float(np.max(np.abs(qp), initial=0.0))
        err = math.nan
        q_full = q_m
        if q_rad < 1.0:
            qb, _hsv, _bound = balanced_realisation(q_m, rtol=balance_rtol)
            fchk = pes.f[:: max(1, nfreq // 2048)]
            ref = q_m.freqresp(fchk)[:, 0, 0]
            dev = float(np.max(np.abs(qb.freqresp(fchk)[:, 0, 0] - ref)))
            if dev <= _BALANCE_RTOL * float(np.max(np.abs(ref))):
                q_m, err = qb, dev

        def radius(P: DiscreteModel, q: DiscreteModel) -> float:
            p = addon_closed_loop(P, base.controller, q, inverse).poles()
            return float(np.max(np.abs(p))) if p.size else 0.0

        nom = radius(base.plant, q_m)
        rad_v = np.array([radius(Pv, q_m) for Pv in plants])
        if q_m is not q_full and not stable(nom, rad_v):  # the balanced Q failed: keep the full
            q_m, err = q_full, math.nan
            nom = radius(base.plant, q_m)
            rad_v = np.array([radius(Pv, q_m) for Pv in plants])
        return r_m, q_m, q_rad, nom, rad_v, err

    rot = np.ones((n_sets, nfreq), complex)  # e^{-j phi}: half-plane orientation
    y, n_rounds = solve(None, rot, max_rounds)
    first_nom = variance(y)
    # sequential convex steps (see _rotation); the closed loops are verified at the
    # end, walking back to the last step that verifies
    steps = [(y, rot, rows.n)]
    while len(steps) <= int(rotations):
        nxt = _rotation(1.0 + rows.G * (PhiT @ y)[None, :])
        try:
            y2, used = solve(y, nxt, max_rounds - n_rounds)
        except (SolverError, InfeasibleError):
            break
        n_rounds += used
        gain = 1.0 - obj(y2) / obj(y)
        y = y2
        steps.append((y, nxt, rows.n))
        if gain < _ROTATION_GAIN:
            break
    for n_rot in range(len(steps) - 1, -1, -1):
        y, rot, n_rows = steps[n_rot]
        r_model, q_model, q_rad, nom_r, radii_v, bal_err = realise(y)
        if stable(nom_r, radii_v) and (qdl is None or q_rad < 1.0):
            break
    else:
        bad = [labs[i] for i in np.flatnonzero(~(radii_v < 1.0))]
        msg = (
            f"optimise_q: the design certified on the grid has closed-loop poles on or "
            f"outside the unit circle (nominal radius {nom_r:.6g}; unstable: {bad}; Q's own "
            f"pole radius {q_rad:.6g}); use a finer spectrum grid (larger N) or raise delta"
        )
        raise InfeasibleError(msg, blocking="robust stability", suggestion="finer grid")
    theta = T @ y
    R = PhiT @ y
    var = float(np.sum(np.abs(1.0 - R * h0) ** 2 * pes.wpsd))
    unc = max(total - float(c @ c), 0.0)
    marg = rows.margin(R, rot)
    cert = np.min(marg[:nv], axis=1) if nv else np.zeros(0)
    q_cert = float(np.min(marg[nv])) if qdl is not None else math.nan
    cv = case_variance(y) if nv else np.zeros(0)
    mv = mv_bound_from_psd(psd, inverse.delay).variance
    return OptimisedQ(
        theta=np.asarray(theta),
        n_fir=nf_,
        poles=pp,
        b0=fz,
        delay=inverse.delay,
        fs=fs,
        delta=dl,
        r_model=r_model,
        q_model=q_model,
        controller=base.controller,
        plant=base.plant,
        inverse=inverse,
        predicted_variance=var,
        baseline_variance=pes.baseline,
        unconstrained_variance=unc,
        halfplane_variance=first_nom,
        certificate=np.asarray(cert),
        pole_radius=radii_v,
        nominal_pole_radius=nom_r,
        labels=labs,
        n_rows=n_rows,
        n_rounds=n_rounds,
        n_rotations=n_rot,
        solve_seconds=time.perf_counter() - t0,
        objective=objective,
        case_variance=np.asarray(cv),
        q_delta=qdl,
        q_certificate=q_cert,
        q_pole_radius=q_rad,
        q_balance_error=bal_err,
        robust_set=rho is not None or grad is not None,
        n_iterations=n_iter,
        achievable_variance=achievable_bound(base, inverse, psd),
        mv_variance=mv,
    )
