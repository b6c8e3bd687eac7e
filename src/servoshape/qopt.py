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

__all__ = ["OptimisedQ", "addon_closed_loop", "optimise_q", "youla_sensitivity"]

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg as sla

from .budget import check_bytes, check_samples
from .errors import (
    DimensionError,
    InfeasibleError,
    ParameterError,
    SolverError,
    check_finite,
)
from .loopshape import (
    AddOnLoop,
    FixedZeros,
    InverseModel,
    _check_psd,
    _fir_model,
    _fixed_part,
    _interconnect,
    _PESModel,
    parse_b0,
)
from .lti import DiscreteModel, delay_line

Array = np.ndarray

_DEFAULT_RADII = (0.9, 0.95, 0.98, 0.99)
_ROTATION_GAIN = 1e-4  # a rotation gaining less (relative variance) ends the refinement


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
    q = _interconnect([r_model, F], Mx, Nx, Cy, np.zeros((1, 1)))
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
    cl = _interconnect(blocks, Mx, Nx, Cy, Dy)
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


def _cutting_planes(
    c: Array,
    PhiT: Array,
    G: Array,
    rot: Array,
    dl: float,
    tol: float,
    rows_i: Array,
    rows_k: Array,
    max_rounds: int,
) -> tuple[Array, Array, Array, int]:
    """QP rounds until ``Re(rot (1 + R G)) >= delta - tol`` on the whole grid for every plant."""
    y = c.copy()
    viol = np.zeros(0)
    for n in range(1, max(max_rounds, 0) + 1):
        if rows_i.size:
            rg = rot[rows_i, rows_k]
            M = (rg[:, None] * G[rows_i, rows_k][:, None] * PhiT[rows_k]).real
            y = _qp(-c, M, dl + 10.0 * tol - rg.real)
        viol = dl - (rot * (1.0 + G * (PhiT @ y)[None, :])).real
        if float(np.max(viol, initial=-np.inf)) <= tol:
            return y, rows_i, rows_k, n
        new_i, new_k = [rows_i], [rows_k]
        for i in range(G.shape[0]):
            v = viol[i]
            ks = np.flatnonzero((v > tol) & (v >= np.roll(v, 1)) & (v >= np.roll(v, -1)))
            new_i.append(np.full(ks.size, i))
            new_k.append(ks)
        pairs = np.unique(np.column_stack([np.concatenate(new_i), np.concatenate(new_k)]), axis=0)
        rows_i, rows_k = pairs[:, 0], pairs[:, 1]
    msg = (
        f"optimise_q: the cutting planes did not settle in the rounds left "
        f"(largest violation {float(np.max(viol, initial=np.inf)):.3g}); raise max_rounds"
    )
    raise SolverError(msg)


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
) -> OptimisedQ:
    """Minimum predicted PES variance ``Q`` over a Youla basis, robust on every plant variant.

    Minimises the nominal PES variance ``sum_k Phi_o(w_k) |1 - R h_0|^2``
    (``Phi_o`` the baseline PES spectrum, ``S = S_o (1 - R h_0)`` affine in
    the basis coefficients, see the module notes) subject to
    ``Re(1 + R Delta_g_i) >= delta`` at every grid frequency for every plant
    in ``plants`` (a Nyquist certificate: each variant loop stays stable and
    its sensitivity is amplified by at most ``1/delta`` over the Youla form).
    A QP on DAQP; the robustness rows are added by cutting planes (local
    maxima of the violation over the full grid, per variant).  The result is
    verified by the closed-loop poles of the nominal loop and every variant.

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
        Most cutting-plane rounds.
    tol : float
        Accepted violation of a robustness row on the grid (the QP imposes
        the rows ``10 tol`` tighter, above DAQP's primal tolerance).
    rotations : int
        Most sequential-convex refinements: the half-plane of each row is
        turned to the phase of the previous design's ``1 + R Delta_g_i`` at
        that frequency and the QP solved again.  Each step keeps the previous
        design feasible, so the variance does not increase; a step is kept
        only if its closed loops verify stable, and the refinement stops when
        a step gains less than ``1e-4`` of the variance (0: the fixed
        half-plane ``Re(1 + R Delta_g_i) >= delta``).

    Returns
    -------
    OptimisedQ

    Raises
    ------
    InfeasibleError
        If the rows cannot be met (``delta`` too high for the basis) or the
        verified design has a closed-loop pole on or outside the unit circle.
    SolverError
        If DAQP fails or the cutting planes do not settle in ``max_rounds``.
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
    ...                 bands_hz=[100.0], radii=[0.8], n_fir=4)
    >>> oq.all_stable, oq.predicted_variance < oq.baseline_variance
    (True, True)
    """
    t0 = time.perf_counter()
    if not isinstance(base, AddOnLoop) or base.q is not None:
        msg = "base must be the baseline AddOnLoop (assemble_loop(P, C) without q)"
        raise ParameterError(msg)
    if not isinstance(inverse, InverseModel):
        msg = f"inverse must be an InverseModel (stable_inverse); got {type(inverse).__name__}"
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
    plants = list(plants)
    labs = tuple(labels) if labels is not None else tuple(f"case {i}" for i in range(len(plants)))
    if len(labs) != len(plants):
        msg = f"labels: expected {len(plants)} labels (one per plant), got {len(labs)}"
        raise DimensionError(msg)
    fz = b0 if isinstance(b0, FixedZeros) else parse_b0(b0, fs)
    psd = _check_psd(baseline_psd)
    pes = _PESModel(base, inverse, psd)
    nfreq = pes.f.size
    check_bytes("baseline_psd", 16.0 * nfreq * (nb + len(plants)) * 3, what="the design grid")

    # responses: basis, h_0 = g_0 + z^-m, Delta_g_i = g_i - g_0
    Phi = _basis_zi(pes.zi, nf_, pp, fs) * fz.response_zi(pes.zi)[:, None]
    g0 = pes.g
    h0 = g0 + pes.zm
    G = np.empty((len(plants), nfreq), complex)
    cache: dict[str, Array] = {}
    for i, Pv in enumerate(plants):
        G[i] = _loop_parts(Pv, base.controller, inverse, pes.f, cache=cache)[1] - g0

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

    bm = _basis_model(nf_, pp, dt)
    fir0 = _fir_model(fz.poly, dt)
    fixed = _siso(_fixed_part(base.plant, base.controller, inverse), dt)

    def realise(y: Array) -> tuple[DiscreteModel, DiscreteModel, float, Array]:
        """``R`` and ``Q = R (1 + F R)^-1`` (``F``: ``v -> e_q``, ``= -g_0``), pole radii."""
        th = T @ y
        rm = fir0.series(DiscreteModel(bm.A, bm.B, th[None, :] @ bm.C, th[None, :] @ bm.D, dt))
        r_m = DiscreteModel(rm.A, rm.B, rm.C, rm.D, dt, ("xi",), ("v",))
        q_m = _q_from_r(r_m, fixed)

        def radius(P: DiscreteModel) -> float:
            p = addon_closed_loop(P, base.controller, q_m, inverse).poles()
            return float(np.max(np.abs(p))) if p.size else 0.0

        return r_m, q_m, radius(base.plant), np.array([radius(Pv) for Pv in plants])

    def stable(nom: float, rad: Array) -> bool:
        return bool(nom < 1.0 and np.all(rad < 1.0))

    def variance(y: Array) -> float:
        return float(np.sum(np.abs(1.0 - (PhiT @ y) * h0) ** 2 * pes.wpsd))

    rot = np.ones((len(plants), nfreq), complex)  # e^{-j phi}: half-plane orientation
    y, rows_i, rows_k, n_rounds = _cutting_planes(
        c, PhiT, G, rot, dl, tol, np.zeros(0, int), np.zeros(0, int), max_rounds
    )
    first = variance(y)
    # sequential convex steps (see _rotation); the closed loops are verified at the
    # end, walking back to the last step that verifies
    steps = [(y, rot, int(rows_i.size))]
    while len(steps) <= int(rotations):
        nxt = _rotation(1.0 + G * (PhiT @ y)[None, :])
        try:
            y2, rows_i, rows_k, used = _cutting_planes(
                c, PhiT, G, nxt, dl, tol, rows_i, rows_k, max_rounds - n_rounds
            )
        except (SolverError, InfeasibleError):
            break
        n_rounds += used
        gain = 1.0 - variance(y2) / variance(y)
        y = y2
        steps.append((y, nxt, int(rows_i.size)))
        if gain < _ROTATION_GAIN:
            break
    for n_rot in range(len(steps) - 1, -1, -1):
        y, rot, n_rows = steps[n_rot]
        r_model, q_model, nom_r, radii_v = realise(y)
        if stable(nom_r, radii_v):
            break
    else:
        bad = [labs[i] for i in np.flatnonzero(~(radii_v < 1.0))]
        msg = (
            f"optimise_q: the design certified on the grid has closed-loop poles on or "
            f"outside the unit circle (nominal radius {nom_r:.6g}; unstable: {bad}); "
            "use a finer spectrum grid (larger N) or raise delta"
        )
        raise InfeasibleError(msg, blocking="robust stability", suggestion="finer grid")
    theta = T @ y
    R = PhiT @ y
    var = float(np.sum(np.abs(1.0 - R * h0) ** 2 * pes.wpsd))
    unc = max(total - float(c @ c), 0.0)
    cert = np.min((rot * (1.0 + G * R[None, :])).real, axis=1) if len(plants) else np.zeros(0)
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
        halfplane_variance=first,
        certificate=np.asarray(cert),
        pole_radius=radii_v,
        nominal_pole_radius=nom_r,
        labels=labs,
        n_rows=n_rows,
        n_rounds=n_rounds,
        n_rotations=n_rot,
        solve_seconds=time.perf_counter() - t0,
    )
