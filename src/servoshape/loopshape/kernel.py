"""The loop-shaping kernel shared with :mod:`servoshape.qopt` and :mod:`servoshape.population`.

The pieces the add-on designs have in common, declared here so the other
modules import them by public names instead of reaching into a topic:

* :data:`MAX_DELAY` and :func:`check_delay` -- the add-on's delay ``m``;
* :func:`check_psd` -- a baseline PES spectrum on the full-circle grid;
* :func:`fir_model` -- an FIR polynomial in ``z^-1`` as a shift register;
* :func:`fixed_part` -- the loop of Fig. 2 with ``Q`` cut out (``v -> e_q``);
* :class:`PESModel` -- the nominal ``|S/S_o|^2`` weighting of that spectrum.

This module imports no other topic of :mod:`servoshape.loopshape`.
"""

from __future__ import annotations

__all__ = [
    "MAX_DELAY",
    "PESModel",
    "check_delay",
    "check_psd",
    "fir_model",
    "fixed_part",
]

from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ParameterError, check_finite
from ..lti import DiscreteModel, delay_line, interconnect

if TYPE_CHECKING:  # pragma: no cover - typing only
    from ..loops.addon import AddOnLoop, InverseModel
    from .qdesign import QDesign

Array = np.ndarray


MAX_DELAY = 1000
"""Longest delay ``m`` (samples) of the add-on: Chen's designs use 1-3; a delay of
thousands of samples is a unit mistake (seconds for samples) and would only build a
useless, huge delay line."""


def check_delay(delay: int) -> int:
    """The add-on's delay ``m`` checked: an integer in ``[1, MAX_DELAY]`` samples.

    Parameters
    ----------
    delay : int
        ``m`` (samples of the controller period).

    Returns
    -------
    int
        ``m``.

    Raises
    ------
    ParameterError
        If ``delay`` is not an integer, is below 1 or above :data:`MAX_DELAY`.

    Examples
    --------
    >>> check_delay(3)
    3
    """
    m = int(delay) if isinstance(delay, int | np.integer) else -1
    if m < 1:
        msg = f"delay must be an integer >= 1 (samples); got {delay!r}"
        raise ParameterError(msg)
    if m > MAX_DELAY:
        msg = (
            f"delay must be <= {MAX_DELAY} samples (the add-on's z^-m); got {m}; give m in "
            "samples of the controller period (Chen's designs use 1-3)"
        )
        raise ParameterError(msg)
    return m


def fir_model(poly: Array, dt: float) -> DiscreteModel:
    """``poly(z^-1)`` (ascending) as a shift-register state space.

    Parameters
    ----------
    poly : numpy.ndarray
        FIR coefficients, ascending powers of ``z^-1``, shape (d + 1,).
    dt : float
        Sample period (s).

    Returns
    -------
    DiscreteModel
        One input, one output, ``d`` states.

    Examples
    --------
    >>> G = fir_model(np.array([1.0, 0.5]), 1e-3)
    >>> G.n_states, complex(G.freqresp([0.0])[0, 0, 0])
    (1, (1.5+0j))
    """
    d = poly.size - 1
    if d == 0:
        return DiscreteModel(
            np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), poly.reshape(1, 1), dt
        )
    A = np.zeros((d, d))
    A[1:, :-1] = np.eye(d - 1)
    B = np.zeros((d, 1))
    B[0, 0] = 1.0
    return DiscreteModel(A, B, poly[1:].reshape(1, d), poly[:1].reshape(1, 1), dt)


def fixed_part(plant: DiscreteModel, controller: DiscreteModel, inverse: InverseModel) -> Array:
    """The loop of Fig. 2 without ``Q``: from the ``Q`` output ``v`` to its input ``e_q``.

    Parameters
    ----------
    plant : DiscreteModel
        The plant (input 0 the control, output 0 the measurement).
    controller : DiscreteModel
        The baseline controller ``C``.
    inverse : InverseModel
        ``z^-m P_hat^-1`` (:func:`servoshape.loopshape.stable_inverse`).

    Returns
    -------
    numpy.ndarray
        The stacked ``[[A, B], [C, D]]`` of ``e_q = z^-m P^-1 y - z^-m u``
        with ``u = C(-y) - v``, ``y = P u`` (disturbances zero), shape
        (n + 1, n + 1) for ``n`` states.

    Examples
    --------
    >>> from servoshape.loopshape import stable_inverse
    >>> from servoshape.lti import DiscreteModel
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> fixed_part(P, C, stable_inverse(P, 1)).shape
    (6, 6)
    """
    P = plant.select([0], [0])
    dl = delay_line(1, inverse.delay, plant.dt)
    blocks = [P, controller, inverse.model, dl]
    # block outputs Y = [y, c, uhat, udel]; block inputs U = [u, e, y_inv, u_del]
    Mx = np.zeros((4, 4))
    Nx = np.zeros((4, 1))
    Mx[0, 1], Nx[0, 0] = 1.0, -1.0  # u = c - v
    Mx[1, 0] = -1.0  # e = -y
    Mx[2, 0] = 1.0  # inverse sees y
    Mx[3, 1], Nx[3, 0] = 1.0, -1.0  # delay sees u
    Cy = np.array([[0.0, 0.0, 1.0, -1.0]])
    g = interconnect(blocks, Mx, Nx, Cy, np.zeros((1, 1)))
    return np.block([[g.A, g.B], [g.C, g.D]])


def check_psd(psd: Any) -> Array:
    """A baseline PES spectrum checked: full-circle grid ``w_k = 2 pi k / N``, N even, >= 8.

    Parameters
    ----------
    psd : array_like
        The spectrum, shape (N,), non-negative.

    Returns
    -------
    numpy.ndarray
        The spectrum as floats, shape (N,).

    Raises
    ------
    ParameterError
        If N is odd or below 8, or a value is negative.

    Examples
    --------
    >>> check_psd(np.ones(8)).shape
    (8,)
    """
    S = np.asarray(check_finite("baseline_psd", psd), float).ravel()
    if S.size < 8 or S.size % 2 or np.any(S < 0):
        msg = (
            "baseline_psd must be the baseline PES spectrum on the full-circle grid "
            f"w_k = 2 pi k / N (N even, >= 8, non-negative); got N={S.size}"
        )
        raise ParameterError(msg)
    return S


class PESModel:
    """Nominal ``|S/S_o|^2`` weighting of the baseline PES spectrum on the half grid.

    ``S/S_o = (1 - z^-m Q)/(1 + Q g)`` with ``g = S_o (z^-m P_hat^-1 P - z^-m)``
    of the nominal plant (eq. 2); the variance with ``Q`` is
    ``sum_k |S/S_o|^2 Phi_o(w_k)`` over ``[0, fs/2]`` (half-grid weights).

    Parameters
    ----------
    base : AddOnLoop
        The baseline loop (nominal plant and ``C``, no ``Q``).
    inverse : InverseModel
        ``z^-m P_hat^-1``.
    psd : numpy.ndarray
        Baseline PES spectrum on the full-circle grid (:func:`check_psd`), shape (N,).

    Examples
    --------
    >>> from servoshape.loopshape import assemble_loop, stable_inverse
    >>> from servoshape.lti import DiscreteModel
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> pes = PESModel(assemble_loop(P, C), stable_inverse(P, 1), np.ones(1024))
    >>> pes.baseline, pes.variance_of(np.zeros(pes.f.size))  # Q = 0: the baseline
    (1.0, 1.0)
    """

    def __init__(self, base: AddOnLoop, inverse: InverseModel, psd: Array) -> None:
        fs = 1.0 / base.plant.dt
        N = psd.size
        k = np.arange(N // 2 + 1)
        self.f = k * fs / N
        wts = np.full(k.size, 2.0 / N)
        wts[0] = wts[-1] = 1.0 / N
        self.wpsd = wts * psd[: N // 2 + 1]
        # DC is evaluated just above 0 Hz: an integrator in C or P has its pole at z = 1
        fe = self.f.copy()
        fe[0] = 1e-6 * fs / N
        P = base.plant.freqresp(fe)[:, 0, 0]
        Cf = base.controller.freqresp(fe)[:, 0, 0]
        self.zi = np.exp(-2j * np.pi * self.f / fs)
        self.zm = self.zi**inverse.delay
        # S / S_o = (1 - z^-m Q) / (1 + Q S_o (z^-m P^-1 P - z^-m))
        self.g = (inverse.freqresp(fe) * P - self.zm) / (1.0 + P * Cf)
        self.baseline = float(np.sum(self.wpsd))

    def coarse(self, bins: int) -> PESModel:
        """The same model on about ``bins`` points (each carrying its bin's spectral mass)."""
        n = self.f.size
        b = max(1, (n - 1) // max(int(bins), 1))
        if b == 1:
            return self
        idx = np.arange(0, n, b)
        edges = np.concatenate([[0], (idx[:-1] + idx[1:] + 1) // 2])
        out = object.__new__(PESModel)
        out.f, out.zi, out.zm, out.g = self.f[idx], self.zi[idx], self.zm[idx], self.g[idx]
        out.wpsd = np.add.reduceat(self.wpsd, edges)
        out.baseline = self.baseline
        return out

    def variance(self, q: QDesign) -> float:
        """Predicted PES variance with the design ``q`` (units of the spectrum)."""
        return self.variance_of(q._q_zi(self.zi))

    def variance_of(self, Q: Array) -> float:
        """Predicted PES variance with ``Q`` given on the grid :attr:`zi`, shape (nf,)."""
        r = (1.0 - self.zm * Q) / (1.0 + Q * self.g)
        return float(np.sum((r.real**2 + r.imag**2) * self.wpsd))
