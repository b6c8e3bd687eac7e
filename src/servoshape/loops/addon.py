"""The add-on loop of Chen, Oshima & Tomizuka (2013), Fig. 2: its blocks and its assembly.

The loop ``u = C(-y_m) - v``, ``v = Q(z^-m P^-1 y_m - z^-m u)``, ``y_m = P u + d``
(:class:`AddOnLoop`, :func:`assemble_loop`), the inverse block ``z^-m P^-1``
(:class:`InverseModel`, :func:`stable_inverse`: exact, or Tomizuka's ZPETC for
non-minimum-phase zeros) and the second-order-section realisation that both the
inverse and the Q filter use.  The loop is closed by :func:`servoshape.lti.interconnect`
(the one loop kernel, with its ill-posedness check).

The Q design itself (Diophantine equation, fixed zeros, band-pass) and the
analysis of the loop (margins, robustness, PES prediction) are
:mod:`servoshape.loopshape`, which re-exports these names; Q is used here only
through its interface (``delay``, ``n_bands``, ``bands_hz``, ``q(freq)``,
``to_model()``, ``fs``).
"""

from __future__ import annotations

__all__ = ["AddOnLoop", "InverseModel", "assemble_loop", "stable_inverse"]

import math
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import scipy.linalg as sla
from scipy import signal

from .._io import dataclass_to_dict
from ..budget import check_bytes
from ..errors import DimensionError, ParameterError, ServoshapeWarning, check_finite
from ..lti import DiscreteModel, delay_line, interconnect

if TYPE_CHECKING:  # pragma: no cover - typing only: the Q design sits above this layer
    from ..loopshape import QDesign

Array = np.ndarray
_RIGID_TOL = 1e-6  # poles this close to z = 1 are integrators / the rigid body (no warning)


# --------------------------------------------------------------------------- realisation


def _factor_sos(zeros: Array, poles: Array, k: float) -> Array:
    n = max(zeros.size, poles.size, 1)
    z = np.concatenate([zeros, np.zeros(n - zeros.size)])
    p = np.concatenate([poles, np.zeros(n - poles.size)])
    return np.asarray(signal.zpk2sos(z, p, k, pairing="nearest"))


def _sos_model(
    sos: Array, dt: float, inputs: tuple[str, ...], outputs: tuple[str, ...], lag: int = 0
) -> DiscreteModel:
    out: DiscreteModel | None = None
    for sec in np.atleast_2d(sos):
        b, a = sec[:3] / sec[3], sec[3:] / sec[3]
        # direct form II transposed state space of (b0 + b1 z^-1 + b2 z^-2)/(1 + a1 z^-1 + a2 z^-2)
        A = np.array([[-a[1], 1.0], [-a[2], 0.0]])
        B = np.array([[b[1] - a[1] * b[0]], [b[2] - a[2] * b[0]]])
        C = np.array([[1.0, 0.0]])
        D = np.array([[b[0]]])
        blk = DiscreteModel(A, B, C, D, dt)
        out = blk if out is None else out.series(blk)
    assert out is not None
    if lag:
        out = delay_line(1, lag, dt).series(out)
    return DiscreteModel(out.A, out.B, out.C, out.D, dt, inputs, outputs)


# --------------------------------------------------------------------------- inverse


@dataclass(frozen=True)
class InverseModel:
    """A causal stable ``z^-m P^-1`` (exact inverse or ZPETC approximation).

    Parameters
    ----------
    model : DiscreteModel
        ``z^-m P^-1`` (input plant output y, output plant-input estimate).
    delay : int
        ``m``.
    method : str
        ``"exact"`` (minimum phase) or ``"zpetc"``.
    unstable_zeros : numpy.ndarray
        Zeros of ``P`` on or outside the unit circle (not inverted).
    relative_degree : int
        ``#poles - #zeros`` of ``P``.
    """

    model: DiscreteModel
    delay: int
    method: str
    unstable_zeros: Array
    relative_degree: int

    def freqresp(self, freq: Any) -> Array:
        """Frequency response of ``z^-m P^-1`` at ``freq`` (Hz), shape (nf,)."""
        return np.asarray(self.model.freqresp(freq)[:, 0, 0])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`).

        ``model`` by its ``to_dict()``, complex zeros as ``{"re", "im"}``.
        """
        return dataclass_to_dict(self)


def _siso_zpk(model: DiscreteModel) -> tuple[Array, Array, float, int]:
    if model.n_inputs != 1 or model.n_outputs != 1:
        msg = (
            f"the model to invert must be SISO; got {model.n_outputs} outputs x "
            f"{model.n_inputs} inputs; select the control input and the measured output"
        )
        raise DimensionError(msg)
    n = model.n_states
    poles = model.poles()
    if n:
        M = np.block([[model.A, model.B], [model.C, model.D]])
        N = sla.block_diag(np.eye(n), np.zeros((1, 1)))
        ev = sla.eigvals(M, N)
        zeros = ev[np.isfinite(ev) & (np.abs(ev) < 1e8)]
    else:
        zeros = np.zeros(0, complex)
    rel = poles.size - zeros.size
    h = model.markov(rel + 1)[:, 0, 0]
    k = float(h[rel])
    if k == 0.0:
        msg = "the model to invert has a zero leading Markov parameter; it has no inverse"
        raise ParameterError(msg)
    # consistency check of the zpk description
    f = np.array([0.013, 0.17, 0.31]) / model.dt
    z = np.exp(2j * np.pi * f * model.dt)
    H = k * np.prod(z[:, None] - zeros[None], axis=1) / np.prod(z[:, None] - poles[None], axis=1)
    ref = model.freqresp(f)[:, 0, 0]
    if np.max(np.abs(H - ref) / np.maximum(np.abs(ref), 1e-300)) > 1e-6:
        msg = (
            "could not extract accurate zeros of the model to invert (it may have "
            "cancelling or ill-conditioned pole/zero pairs); pass a minimal low-order model"
        )
        raise ParameterError(msg)
    return np.asarray(zeros), np.asarray(poles), k, int(rel)


def stable_inverse(
    model: DiscreteModel,
    delay: int,
    *,
    on_nmp: Literal["warn", "quiet", "raise"] = "warn",
    zero_margin: float = 1e-6,
) -> InverseModel:
    """Return a causal, stable ``z^-m P^-1`` for a SISO discrete model ``P``.

    Zeros strictly inside the unit circle are inverted.  Zeros on or outside
    it are handled as in Tomizuka's ZPETC: ``1/P_u(z)`` is replaced by
    ``P_u(z^-1)/P_u(1)^2`` (zero phase error, exact DC gain), which needs
    ``m >= relative degree + number of such zeros``.

    Parameters
    ----------
    model : DiscreteModel
        SISO nominal model ``P`` (low order, minimal).
    delay : int
        ``m`` in samples.
    on_nmp : {"warn", "quiet", "raise"}
        What to do when ``P`` has non-minimum-phase zeros: warn
        (:class:`ServoshapeWarning`) and use ZPETC, use ZPETC silently, or raise.
    zero_margin : float
        Zeros with ``|z| >= 1 - zero_margin`` count as unstable.

    Returns
    -------
    InverseModel

    Raises
    ------
    ParameterError
        If ``m`` is too small for causality, or ``on_nmp="raise"`` and ``P`` is
        non-minimum-phase.

    Examples
    --------
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)  # 0.1 z^-1/(1 - 0.9 z^-1)
    >>> inv = stable_inverse(P, 1)
    >>> inv.method, np.round(inv.model.markov(3)[:, 0, 0], 12)
    ('exact', array([10., -9.,  0.]))
    """
    if not isinstance(model, DiscreteModel):
        msg = f"stable_inverse needs a DiscreteModel; got {type(model).__name__}"
        raise ParameterError(msg)
    m = int(delay)
    if m != delay or m < 0:
        msg = f"delay must be an integer >= 0 (samples); got {delay!r}"
        raise ParameterError(msg)
    check_bytes(
        "delay",
        8.0 * (m + model.n_states) ** 2 * 4,
        what="the state space of z^-m P^-1 (an m-sample delay line)",
    )
    zeros, poles, k, rel = _siso_zpk(model)
    # integrators and the rigid-body double integrator (poles at z = 1) are expected
    rigid = np.abs(poles - 1.0) <= _RIGID_TOL
    outside = (np.abs(poles) >= 1.0) & ~rigid
    if np.any(outside):
        warnings.warn(
            f"the model to invert has {int(np.sum(outside))} pole(s) on or outside the unit "
            f"circle other than z = 1 ({np.round(poles[outside], 4).tolist()}); z^-m P^-1 then "
            "has unstable-pole zeros, which the loop must not rely on cancelling",
            ServoshapeWarning,
            stacklevel=2,
        )
    bad = np.abs(zeros) >= 1.0 - zero_margin
    zu, zs = zeros[bad], zeros[~bad]
    if zu.size and on_nmp == "raise":
        msg = (
            f"the model has {zu.size} zero(s) on/outside the unit circle "
            f"({np.round(zu, 4).tolist()}); its exact inverse is unstable; use on_nmp='warn' "
            "for the ZPETC approximation"
        )
        raise ParameterError(msg)
    need = rel + zu.size
    if m < need:
        msg = (
            f"delay m={m} is too small: z^-m P^-1 is causal only for m >= relative degree "
            f"{rel} + {zu.size} non-minimum-phase zero(s) = {need}; pass delay >= {need}"
        )
        raise ParameterError(msg)
    if zu.size and on_nmp == "warn":
        warnings.warn(
            f"P has {zu.size} non-minimum-phase zero(s) {np.round(zu, 4).tolist()}; using "
            "the ZPETC approximate inverse (zero phase error, magnitude error "
            "|P_u(e^jw)|^2/P_u(1)^2)",
            ServoshapeWarning,
            stacklevel=2,
        )
    # factor form: z^-m P^-1 = g z^-(m - rel - n_u) prod(1 - p z^-1) prod(1 - z^-1/z_u)
    #                                                  / prod(1 - z_s z^-1)
    pu1 = float(np.real(np.prod(1.0 - zu))) if zu.size else 1.0
    gain = float(np.real(np.prod(-zu))) / (k * pu1 * pu1) if zu.size else 1.0 / k
    inv_zeros = np.concatenate([poles, 1.0 / zu]) if zu.size else poles
    sos = _factor_sos(inv_zeros, zs, gain)
    inv = _sos_model(sos, model.dt, ("y",), ("u_hat",), m - need)
    return InverseModel(
        model=inv,
        delay=m,
        method="zpetc" if zu.size else "exact",
        unstable_zeros=zu,
        relative_degree=rel,
    )


# --------------------------------------------------------------------------- the loop of Fig. 2


@dataclass(frozen=True)
class AddOnLoop:
    """The loop of Fig. 2: plant, baseline ``C``, ``z^-m P^-1``, ``z^-m`` and ``Q``.

    ``u = C(-y_m) - v``, ``v = Q(z^-m P^-1 y_m - z^-m u)``, ``y_m = P u + d``
    (``d``: output disturbance at the PES).  Without ``q`` it is the baseline.

    Parameters
    ----------
    plant : DiscreteModel
        True plant at the controller rate; input 0 is the control, further
        inputs are disturbances (e.g. force noise) passed to the closed loop;
        output 0 is the measured position.
    controller : DiscreteModel
        Baseline controller (error in, command out).
    q : QDesign or None
        The add-on filter.
    inverse : InverseModel or None
        ``z^-m P^-1`` (needed with ``q``).
    """

    plant: DiscreteModel
    controller: DiscreteModel
    q: QDesign | None = None
    inverse: InverseModel | None = None

    @property
    def delay(self) -> int:
        """``m`` (0 without Q)."""
        return 0 if self.q is None else self.q.delay

    def closed_loop(self) -> DiscreteModel:
        """Closed loop from ``[d, w_1, ...]`` to ``[pes, u]`` (``w_i``: plant inputs 1..).

        Examples
        --------
        >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
        >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
        >>> from servoshape.loopshape import design_q
        >>> loop = assemble_loop(P, C, design_q([100.0], 0.9, 1, 1000.0), stable_inverse(P, 1))
        >>> loop.is_stable()
        True
        """
        P, Cc = self.plant, self.controller
        nx = P.n_states + Cc.n_states
        if self.q is not None and self.inverse is not None:
            nx += 2 * self.q.delay + self.inverse.model.n_states + 4 * self.q.n_bands + 8
        check_bytes(
            "delay", 8.0 * nx * nx * 4, what="the closed-loop state matrix of the add-on loop"
        )
        nw = P.n_inputs - 1
        blocks: list[DiscreteModel] = [P.select([0]), Cc]
        if self.q is not None:
            if self.inverse is None:
                msg = "an AddOnLoop with Q needs the inverse model z^-m P^-1 (inverse=...)"
                raise ParameterError(msg)
            if self.inverse.delay != self.q.delay:
                msg = (
                    f"the inverse model has delay m={self.inverse.delay} but Q was designed "
                    f"for m={self.q.delay}; use one m for both"
                )
                raise ParameterError(msg)
            blocks += [self.q.to_model(), self.inverse.model, delay_line(1, self.q.delay, P.dt)]
        nb = len(blocks)
        # outputs Y = [y, c, (v, uhat, udel)]; inputs U = [u_p (1 + nw), e, (wq, y_m, u)]
        ny = nb
        nu = P.n_inputs + (nb - 1)
        Mx = np.zeros((nu, ny))
        Nx = np.zeros((nu, 1 + nw))
        # u_p[0] = c - v
        Mx[0, 1] = 1.0
        if nb > 2:
            Mx[0, 2] = -1.0
        for i in range(nw):
            Nx[1 + i, 1 + i] = 1.0
        ie = P.n_inputs
        Mx[ie, 0] = -1.0  # e = -(y + d)
        Nx[ie, 0] = -1.0
        if nb > 2:
            Mx[ie + 1, 3] = 1.0  # Q input = uhat - udel
            Mx[ie + 1, 4] = -1.0
            Mx[ie + 2, 0] = 1.0  # inverse input = y_m
            Nx[ie + 2, 0] = 1.0
            Mx[ie + 3, 1] = 1.0  # delay input = u
            Mx[ie + 3, 2] = -1.0
        Cy = np.zeros((2, ny))
        Dy = np.zeros((2, 1 + nw))
        Cy[0, 0] = 1.0
        Dy[0, 0] = 1.0
        Cy[1, 1] = 1.0
        if nb > 2:
            Cy[1, 2] = -1.0
        # reorder block inputs: plant (all inputs) first, then the rest
        full_blocks = [P, *blocks[1:]]
        cl = interconnect(full_blocks, Mx, Nx, Cy, Dy)
        names = ("d", *(f"w{i + 1}" for i in range(nw)))
        return DiscreteModel(cl.A, cl.B, cl.C, cl.D, cl.dt, names, ("pes", "u"))

    def poles(self) -> Array:
        """Closed-loop poles (z-plane)."""
        return self.closed_loop().poles()

    def is_stable(self, *, margin: float = 0.0) -> bool:
        """True if every closed-loop pole has ``|z| < 1 - margin``."""
        return self.closed_loop().is_stable(margin=margin)

    def _parts(self, freq: Any) -> tuple[Array, Array, Array, Array, Array]:
        f = np.atleast_1d(check_finite("freq", freq)).astype(float)
        P = self.plant.freqresp(f)[:, 0, 0]
        Cf = self.controller.freqresp(f)[:, 0, 0]
        zm = np.exp(-2j * np.pi * f * self.plant.dt * self.delay)
        if self.q is None:
            Q = np.zeros_like(P)
            Mi = np.zeros_like(P)
        else:
            assert self.inverse is not None
            Q = self.q.q(f)
            Mi = self.inverse.freqresp(f)
        return P, Cf, Q, Mi, zm

    def sensitivity(self, freq: Any) -> Array:
        """``S`` of eq. (2) with the true plant at ``freq`` (Hz), shape (nf,).

        ``S = (1 - z^-m Q)/(1 + P C + Q (z^-m P^-1 P - z^-m))``, pointwise.
        """
        P, Cf, Q, Mi, zm = self._parts(freq)
        return np.asarray((1.0 - zm * Q) / (1.0 + P * Cf + Q * (Mi * P - zm)))

    def complementary(self, freq: Any) -> Array:
        """``T`` of eq. (1) with the true plant at ``freq`` (Hz), shape (nf,)."""
        P, Cf, Q, Mi, zm = self._parts(freq)
        return np.asarray((P * Cf + Q * Mi * P) / (1.0 + P * Cf + Q * (Mi * P - zm)))

    def waterbed(self, n: int = 4096) -> dict[str, Any]:
        """Max ``|S|`` (dB, frequency) and ``|S|``, ``|S/S_o|`` at each band (dB)."""
        fs = 1.0 / self.plant.dt
        f = np.linspace(0.0, fs / 2, n + 1)[1:]
        S = np.abs(self.sensitivity(f))
        i = int(np.argmax(S))
        out: dict[str, Any] = {
            "max_s_db": float(20 * np.log10(S[i])),
            "max_s_freq_hz": float(f[i]),
        }
        if self.q is not None:
            bands = np.asarray(self.q.bands_hz)
            base = AddOnLoop(self.plant, self.controller)
            Sb = np.abs(self.sensitivity(bands))
            So = np.abs(base.sensitivity(bands))
            with np.errstate(divide="ignore"):
                out["s_db_at_bands"] = (20 * np.log10(Sb)).tolist()
                out["attenuation_db_at_bands"] = (20 * np.log10(Sb / So)).tolist()
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`).

        The models, ``q`` and ``inverse`` by their ``to_dict()``.
        """
        return dataclass_to_dict(self)


def assemble_loop(
    plant: DiscreteModel,
    controller: DiscreteModel,
    q: QDesign | None = None,
    inverse: InverseModel | None = None,
) -> AddOnLoop:
    """Assemble the loop of Fig. 2 (checks sample periods and SISO sizes).

    Parameters
    ----------
    plant : DiscreteModel
        True plant at the controller rate (input 0 control, output 0 position).
    controller : DiscreteModel
        Baseline controller, SISO, same ``dt``.
    q : QDesign, optional
        Add-on filter (``q.fs`` must equal ``1/dt``).
    inverse : InverseModel, optional
        ``z^-m P^-1`` with the same ``m`` as ``q``.

    Returns
    -------
    AddOnLoop

    Examples
    --------
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> loop = assemble_loop(P, C)
    >>> loop.closed_loop().n_states
    2
    """
    for name, mdl in (("plant", plant), ("controller", controller)):
        if not isinstance(mdl, DiscreteModel):
            msg = f"{name} must be a DiscreteModel; got {type(mdl).__name__}"
            raise ParameterError(msg)
    if controller.n_inputs != 1 or controller.n_outputs != 1:
        msg = f"controller must be SISO; got {controller.n_outputs}x{controller.n_inputs}"
        raise DimensionError(msg)
    if not math.isclose(plant.dt, controller.dt, rel_tol=1e-9):
        msg = f"plant dt={plant.dt:g} s and controller dt={controller.dt:g} s differ"
        raise ParameterError(msg)
    if plant.n_outputs != 1:
        msg = f"plant must have one (measured) output; got {plant.n_outputs}"
        raise DimensionError(msg)
    if q is not None and not math.isclose(q.fs * plant.dt, 1.0, rel_tol=1e-9):
        msg = f"Q was designed at fs={q.fs:g} Hz but the plant runs at {1 / plant.dt:g} Hz"
        raise ParameterError(msg)
    if q is not None and inverse is None:
        msg = "assemble_loop with q needs inverse=stable_inverse(P_hat, m)"
        raise ParameterError(msg)
    return AddOnLoop(plant, controller, q, inverse)
