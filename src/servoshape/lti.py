"""Linear time-invariant models: continuous modal sums, exact discretisation, interop.

The model layer every method stands on.  Two classes:

* :class:`ContinuousModel` -- a continuous state-space model with an input
  delay (s), built from a modal table (:func:`modal_sum`) or as a series of
  blocks (:func:`series`).  Each mode is its own 2x2 block, scaled so that
  the states have comparable size (no high-order polynomials anywhere).
* :class:`DiscreteModel` -- a discrete state-space model that carries its
  sample period ``dt`` (s), with frequency response, Markov parameters and
  conversions to python-control and scipy.

:func:`c2d` discretises exactly (zero-order hold) including a fractional
input delay; :func:`lift` turns a fast-rate model into a slow-rate one for
multirate loops (the NSS benchmark's plant input at dt/2 under a controller
at dt).  :func:`as_discrete` accepts python-control objects, scipy ``dlti``
and plain ``(A, B, C, D, dt)`` tuples.
"""

from __future__ import annotations

__all__ = [
    "ContinuousModel",
    "DiscreteModel",
    "Mode",
    "as_discrete",
    "c2d",
    "delay_line",
    "feedback",
    "interconnect",
    "lift",
    "modal_form",
    "modal_sum",
    "rate_ratio",
    "series",
    "well_posed",
]

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla

from ._io import dataclass_to_dict
from .errors import DimensionError, ParameterError, ServoshapeWarning, check_finite, check_positive

Array = np.ndarray


def _as_matrix(name: str, value: Any, shape: tuple[int | None, int | None]) -> Array:
    arr = check_finite(name, value)
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1:
        arr = arr.reshape(1, -1) if shape[0] == 1 else arr.reshape(-1, 1)
    if arr.ndim != 2:
        msg = f"{name} must be a 2-D matrix; got an array of shape {arr.shape}"
        raise DimensionError(msg)
    for axis, want in enumerate(shape):
        if want is not None and arr.shape[axis] != want:
            msg = (
                f"{name} must have {want} {'rows' if axis == 0 else 'columns'} "
                f"to fit the other matrices; got shape {arr.shape}"
            )
            raise DimensionError(msg)
    return np.ascontiguousarray(arr, dtype=float)


def _check_abcd(A: Any, B: Any, C: Any, D: Any) -> tuple[Array, Array, Array, Array]:
    A = check_finite("A", A)
    if A.size == 0:
        A = np.zeros((0, 0))
    A = _as_matrix("A", A, (None, None))
    n = A.shape[0]
    if A.shape[1] != n:
        msg = f"A must be square; got shape {A.shape}"
        raise DimensionError(msg)
    B = check_finite("B", B)
    B = np.zeros((n, B.shape[-1] if B.ndim == 2 else 0)) if B.size == 0 else B
    B = _as_matrix("B", B, (n, None))
    C = check_finite("C", C)
    C = np.zeros((C.shape[0] if C.ndim == 2 else 0, n)) if C.size == 0 else C
    C = _as_matrix("C", C, (None, n))
    D = _as_matrix("D", D, (C.shape[0], B.shape[1]))
    return A, B, C, D


def _names(prefix: str, given: Sequence[str], count: int) -> tuple[str, ...]:
    if not given:
        return tuple(f"{prefix}{i}" for i in range(count))
    if len(given) != count:
        msg = f"{prefix} names: expected {count} names, got {len(given)} ({list(given)})"
        raise DimensionError(msg)
    return tuple(given)


@dataclass(frozen=True)
class Mode:
    """One second-order mode of a modal-sum plant.

    The mode contributes ``(residue_s*s + residue)/(s^2 + 2*zeta*w*s + w^2)``
    with ``w = 2*pi*freq``; ``freq = 0`` and ``zeta = 0`` is the rigid body
    ``residue/s^2``.

    Parameters
    ----------
    freq : float
        Natural frequency in Hz (>= 0).
    zeta : float
        Damping ratio (>= 0).
    residue : float
        Modal residue (numerator constant, sign included).
    residue_s : float, optional
        Numerator coefficient of ``s`` (0 for most HDD tables).

    Examples
    --------
    >>> Mode(4100.0, 0.02, -1.0).omega
    25761.059759436304
    """

    freq: float
    zeta: float
    residue: float
    residue_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("freq", "zeta", "residue", "residue_s"):
            check_finite(name, getattr(self, name))
        if self.freq < 0:
            msg = f"Mode freq must be >= 0 Hz; got {self.freq}"
            raise ParameterError(msg)
        if self.zeta < 0:
            msg = f"Mode zeta must be >= 0; got {self.zeta}"
            raise ParameterError(msg)

    @property
    def omega(self) -> float:
        """Natural frequency in rad/s."""
        return 2.0 * math.pi * self.freq

    def scaled(self, *, freq: float = 1.0, zeta: float = 1.0, residue: float = 1.0) -> Mode:
        """Return the mode with its frequency, damping and residue multiplied."""
        return Mode(
            self.freq * freq, self.zeta * zeta, self.residue * residue, self.residue_s * residue
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`)."""
        return dataclass_to_dict(self)


@dataclass(frozen=True)
class ContinuousModel:
    """Continuous-time state-space model with an input delay.

    ``dx/dt = A x + B u(t - delay)``, ``y = C x + D u(t - delay)``.

    Parameters
    ----------
    A, B, C, D : array_like
        State-space matrices, shapes (n, n), (n, nu), (ny, n), (ny, nu).
    delay : float, optional
        Input delay in s (>= 0), applied to every input.
    inputs, outputs : sequence of str, optional
        Signal names.
    modes : tuple of Mode, optional
        The modal table the model was built from, if any (for display).
    gain : float, optional
        The overall gain of the modal table, if any.

    Examples
    --------
    >>> P = modal_sum(1.0, [Mode(0.0, 0.0, 1.0)])
    >>> P.n_states
    2
    """

    A: Array
    B: Array
    C: Array
    D: Array
    delay: float = 0.0
    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()
    modes: tuple[Mode, ...] = field(default=(), compare=False)
    gain: float = field(default=1.0, compare=False)

    def __post_init__(self) -> None:
        A, B, C, D = _check_abcd(self.A, self.B, self.C, self.D)
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "C", C)
        object.__setattr__(self, "D", D)
        d = float(check_finite("delay", self.delay))
        if d < 0:
            msg = f"delay must be >= 0 s; got {d}; a model cannot look ahead"
            raise ParameterError(msg)
        object.__setattr__(self, "delay", d)
        object.__setattr__(self, "inputs", _names("u", self.inputs, B.shape[1]))
        object.__setattr__(self, "outputs", _names("y", self.outputs, C.shape[0]))

    @property
    def n_states(self) -> int:
        """Number of states."""
        return int(self.A.shape[0])

    @property
    def n_inputs(self) -> int:
        """Number of inputs."""
        return int(self.B.shape[1])

    @property
    def n_outputs(self) -> int:
        """Number of outputs."""
        return int(self.C.shape[0])

    def freqresp(self, freq: Any) -> Array:
        """Frequency response at ``freq`` (Hz), shape (nf, ny, nu), delay included.

        Examples
        --------
        >>> P = modal_sum(1.0, [Mode(0.0, 0.0, 1.0)])
        >>> float(abs(P.freqresp([1.0 / (2 * np.pi)])[0, 0, 0]))
        1.0
        """
        f = np.atleast_1d(check_finite("freq", freq)).astype(float)
        s = 2j * np.pi * f
        H = _eval_ss(self.A, self.B, self.C, self.D, s)
        if self.delay:
            H = H * np.exp(-s * self.delay)[:, None, None]
        return H

    def with_delay(self, delay: float) -> ContinuousModel:
        """Return a copy with another input delay (s)."""
        return ContinuousModel(
            self.A, self.B, self.C, self.D, delay, self.inputs, self.outputs, self.modes, self.gain
        )

    def to_control(self) -> Any:
        """Return a python-control ``StateSpace`` (the delay is dropped, with a warning)."""
        import control

        if self.delay:
            import warnings

            warnings.warn(
                "python-control StateSpace has no input delay; the "
                f"{self.delay:g} s delay is dropped (discretise with c2d to keep it)",
                ServoshapeWarning,
                stacklevel=2,
            )
        return control.ss(self.A, self.B, self.C, self.D)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`).

        ``modes`` as ``Mode.to_dict()``.
        """
        return dataclass_to_dict(self)


@dataclass(frozen=True)
class DiscreteModel:
    """Discrete-time state-space model with its sample period.

    ``x[k+1] = A x[k] + B u[k]``, ``y[k] = C x[k] + D u[k]``.

    Parameters
    ----------
    A, B, C, D : array_like
        State-space matrices, shapes (n, n), (n, nu), (ny, n), (ny, nu).
    dt : float
        Sample period in s (> 0).
    inputs, outputs : sequence of str, optional
        Signal names (default ``u0, u1, ...`` and ``y0, y1, ...``).

    Examples
    --------
    >>> G = DiscreteModel([[1.0]], [[1.0]], [[1.0]], [[0.0]], dt=1e-3)
    >>> G.markov(3)[:, 0, 0]
    array([0., 1., 1.])
    """

    A: Array
    B: Array
    C: Array
    D: Array
    dt: float
    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        A, B, C, D = _check_abcd(self.A, self.B, self.C, self.D)
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "C", C)
        object.__setattr__(self, "D", D)
        object.__setattr__(self, "dt", check_positive("dt", self.dt, unit="s"))
        object.__setattr__(self, "inputs", _names("u", self.inputs, B.shape[1]))
        object.__setattr__(self, "outputs", _names("y", self.outputs, C.shape[0]))

    @property
    def n_states(self) -> int:
        """Number of states."""
        return int(self.A.shape[0])

    @property
    def n_inputs(self) -> int:
        """Number of inputs."""
        return int(self.B.shape[1])

    @property
    def n_outputs(self) -> int:
        """Number of outputs."""
        return int(self.C.shape[0])

    @property
    def fs(self) -> float:
        """Sample rate in Hz."""
        return 1.0 / self.dt

    def poles(self) -> Array:
        """Eigenvalues of A (z-plane)."""
        if self.n_states == 0:
            return np.zeros(0, dtype=complex)
        return np.asarray(np.linalg.eigvals(self.A))

    def is_stable(self, *, margin: float = 0.0) -> bool:
        """True if every pole lies strictly inside the circle of radius ``1 - margin``."""
        p = self.poles()
        return bool(p.size == 0 or np.max(np.abs(p)) < 1.0 - margin)

    def freqresp(self, freq: Any) -> Array:
        """Frequency response at ``freq`` (Hz), shape (nf, ny, nu).

        Evaluated as ``C (zI - A)^-1 B + D`` with ``z = exp(j 2 pi f dt)``.

        Examples
        --------
        >>> G = DiscreteModel([[0.5]], [[0.5]], [[1.0]], [[0.0]], dt=1.0)
        >>> complex(G.freqresp([0.0])[0, 0, 0])
        (1+0j)
        """
        f = np.atleast_1d(check_finite("freq", freq)).astype(float)
        z = np.exp(2j * np.pi * f * self.dt)
        return _eval_ss(self.A, self.B, self.C, self.D, z)

    def dcgain(self) -> Array:
        """Steady-state gain ``C (I - A)^-1 B + D``, shape (ny, nu)."""
        return np.asarray(np.real(self.freqresp([0.0])[0]), dtype=float)

    def markov(self, n: int) -> Array:
        """First ``n`` Markov parameters ``D, CB, CAB, ...``, shape (n, ny, nu).

        Built by the recurrence ``X <- A X`` (no matrix powers).
        """
        n = int(n)
        out = np.empty((n, self.n_outputs, self.n_inputs))
        if n == 0:
            return out
        out[0] = self.D
        X = self.B.copy()
        for k in range(1, n):
            out[k] = self.C @ X
            X = self.A @ X
        return out

    def select(
        self, outputs: Sequence[int | str] | None = None, inputs: Sequence[int | str] | None = None
    ) -> DiscreteModel:
        """Return the sub-model from some inputs to some outputs (indices or names)."""
        oi = self._index(outputs, self.outputs, "outputs")
        ii = self._index(inputs, self.inputs, "inputs")
        return DiscreteModel(
            self.A,
            self.B[:, ii],
            self.C[oi],
            self.D[np.ix_(oi, ii)],
            self.dt,
            tuple(self.inputs[i] for i in ii),
            tuple(self.outputs[i] for i in oi),
        )

    @staticmethod
    def _index(sel: Sequence[int | str] | None, names: tuple[str, ...], what: str) -> list[int]:
        if sel is None:
            return list(range(len(names)))
        idx = []
        for s in sel:
            if isinstance(s, str):
                if s not in names:
                    msg = f"{what}: no signal named {s!r}; the model has {list(names)}"
                    raise ParameterError(msg)
                idx.append(names.index(s))
            else:
                if not 0 <= int(s) < len(names):
                    msg = f"{what}: index {s} out of range 0..{len(names) - 1}"
                    raise ParameterError(msg)
                idx.append(int(s))
        return idx

    def series(self, other: DiscreteModel) -> DiscreteModel:
        """Return ``other`` after ``self`` (``self``'s outputs feed ``other``'s inputs)."""
        _same_dt(self, other)
        if other.n_inputs != self.n_outputs:
            msg = (
                f"series: the second model needs {other.n_inputs} inputs but the first "
                f"has {self.n_outputs} outputs"
            )
            raise DimensionError(msg)
        n1 = self.n_states
        A = np.block([[self.A, np.zeros((n1, other.n_states))], [other.B @ self.C, other.A]])
        B = np.vstack([self.B, other.B @ self.D])
        C = np.hstack([other.D @ self.C, other.C])
        D = other.D @ self.D
        return DiscreteModel(A, B, C, D, self.dt, self.inputs, other.outputs)

    def scale_output(self, gain: Any) -> DiscreteModel:
        """Return the model with each output multiplied by ``gain`` (scalar or per output)."""
        g = np.broadcast_to(np.asarray(gain, dtype=float), (self.n_outputs,))
        return DiscreteModel(
            self.A,
            self.B,
            g[:, None] * self.C,
            g[:, None] * self.D,
            self.dt,
            self.inputs,
            self.outputs,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form ``{"A", "B", "C", "D", "dt", "inputs", "outputs"}``."""
        return {
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "C": self.C.tolist(),
            "D": self.D.tolist(),
            "dt": self.dt,
            "inputs": list(self.inputs),
            "outputs": list(self.outputs),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DiscreteModel:
        """Inverse of :meth:`to_dict` (``inputs``/``outputs`` optional)."""
        missing = [k for k in ("A", "B", "C", "D", "dt") if k not in data]
        if missing:
            msg = f"model data is missing the keys {missing}; a model needs A, B, C, D and dt"
            raise ParameterError(msg)
        return cls(
            np.asarray(data["A"], float),
            np.asarray(data["B"], float),
            np.asarray(data["C"], float),
            np.asarray(data["D"], float),
            float(data["dt"]),
            tuple(data.get("inputs", ())),
            tuple(data.get("outputs", ())),
        )

    def to_control(self) -> Any:
        """Return a python-control discrete ``StateSpace``."""
        import control

        return control.ss(
            self.A,
            self.B,
            self.C,
            self.D,
            self.dt,
            inputs=list(self.inputs),
            outputs=list(self.outputs),
        )

    def to_dlti(self) -> Any:
        """Return a scipy ``dlti`` (StateSpace form)."""
        from scipy import signal

        return signal.StateSpace(self.A, self.B, self.C, self.D, dt=self.dt)


def _same_dt(a: DiscreteModel, b: DiscreteModel) -> None:
    if not math.isclose(a.dt, b.dt, rel_tol=1e-9):
        msg = (
            f"models must share one sample period to be connected; got dt={a.dt:g} s "
            f"and dt={b.dt:g} s; resample one with c2d or lift"
        )
        raise ParameterError(msg)


_EVAL_CHUNK_BYTES = 64e6


def _eval_ss(A: Array, B: Array, C: Array, D: Array, x: Array) -> Array:
    """Evaluate ``C (xI - A)^-1 B + D`` at every point of ``x``; shape (nx, ny, nu)."""
    n = A.shape[0]
    out = np.broadcast_to(D.astype(complex), (x.size, *D.shape)).copy()
    if n == 0:
        return out
    # Diagonalise when well conditioned (fast for many points); otherwise solve per point.
    lam, V = np.linalg.eig(A)
    if np.linalg.cond(V) < 1e8:
        Cv = C @ V
        Bv = np.linalg.solve(V, B)
        out += np.einsum("in,fn,nj->fij", Cv, 1.0 / (x[:, None] - lam[None, :]), Bv)
        return out
    # per point, in chunks of at most ~64 MB of stacked (xI - A) matrices
    eye = np.eye(n)
    step = max(1, int(_EVAL_CHUNK_BYTES // (16 * n * n)))
    for i in range(0, x.size, step):
        xs = x[i : i + step]
        M = xs[:, None, None] * eye[None] - A[None]
        out[i : i + step] += C[None] @ np.linalg.solve(M, np.broadcast_to(B, (xs.size, *B.shape)))
    return out


def _block(w: float, zeta: float) -> Array:
    """Scaled 2x2 block of one mode: states (position, rate/w)."""
    return np.array([[0.0, w], [-w, -2.0 * zeta * w]])


def modal_sum(
    gain: float,
    modes: Sequence[Mode],
    *,
    delay: float = 0.0,
    inputs: Sequence[str] = ("u",),
    outputs: Sequence[str] = ("y",),
) -> ContinuousModel:
    """Build ``gain * sum_i (b_i s + k_i)/(s^2 + 2 zeta_i w_i s + w_i^2) * exp(-s delay)``.

    Each mode is a 2x2 block with states scaled to comparable size
    (position and velocity/w), so the realisation stays well conditioned for
    modes from DC to tens of kHz.  A mode with ``freq = 0`` is ``1/s`` times
    ``(b s + k)/s``, the rigid body.

    Parameters
    ----------
    gain : float
        Overall gain (e.g. track/(A s^2)).
    modes : sequence of Mode
        The modal table.
    delay : float, optional
        Input delay in s.
    inputs, outputs : sequence of str, optional
        Signal names.

    Returns
    -------
    ContinuousModel
        Block-diagonal model, 2 states per mode.

    Examples
    --------
    >>> P = modal_sum(2.0, [Mode(10.0, 0.1, 1.0)])
    >>> round(float(P.freqresp([0.0])[0, 0, 0].real * (2 * np.pi * 10) ** 2), 9)
    2.0
    """
    gain = float(check_finite("gain", gain))
    if not modes:
        msg = "modal_sum needs at least one mode; got an empty table"
        raise ParameterError(msg)
    blocks_A, Bs, Cs = [], [], []
    for m in modes:
        w = m.omega
        if w == 0.0:
            if m.zeta != 0.0:
                # 1/(s^2 + 2 zeta w s) with w = 0 degenerates; treat as a pure double integrator.
                msg = f"a mode at freq 0 Hz must have zeta 0 (rigid body); got zeta={m.zeta}"
                raise ParameterError(msg)
            blocks_A.append(np.array([[0.0, 1.0], [0.0, 0.0]]))
            Bs.append([0.0, gain * m.residue])
            Cs.append([1.0, 0.0])
            if m.residue_s:
                Bs[-1] = [0.0, gain]
                Cs[-1] = [m.residue, m.residue_s]
        else:
            blocks_A.append(_block(w, m.zeta))
            # x1 = position-like, x2 = rate/w; numerator b s + k -> C = [k, b w] with B = [0, g/w]
            Bs.append([0.0, gain / w])
            Cs.append([m.residue, m.residue_s * w])
    A = sla.block_diag(*blocks_A)
    B = np.concatenate(Bs).reshape(-1, 1)
    C = np.concatenate(Cs).reshape(1, -1)
    return ContinuousModel(
        A, B, C, np.zeros((1, 1)), delay, tuple(inputs), tuple(outputs), tuple(modes), gain
    )


def series(*blocks: ContinuousModel) -> ContinuousModel:
    """Connect continuous models in series (first block first); delays add.

    Examples
    --------
    >>> g = modal_sum(1.0, [Mode(0.0, 0.0, 1.0)])
    >>> series(g, g).n_states
    4
    """
    if not blocks:
        msg = "series needs at least one block"
        raise ParameterError(msg)
    out = blocks[0]
    delay = out.delay
    A, B, C, D = out.A, out.B, out.C, out.D
    for blk in blocks[1:]:
        if blk.n_inputs != C.shape[0]:
            msg = (
                f"series: a block needs {blk.n_inputs} inputs but the previous one has "
                f"{C.shape[0]} outputs"
            )
            raise DimensionError(msg)
        n1 = A.shape[0]
        A = np.block([[A, np.zeros((n1, blk.n_states))], [blk.B @ C, blk.A]])
        B = np.vstack([B, blk.B @ D])
        C = np.hstack([blk.D @ C, blk.C])
        D = blk.D @ D
        delay += blk.delay
    return ContinuousModel(A, B, C, D, delay, blocks[0].inputs, blocks[-1].outputs)


#: ``cond(I - D M)`` above this: the loop has no well-defined algebraic solution.
ILL_POSED_COND = 1e12


def well_posed(D: Array, M: Array, *, what: str = "the loop") -> Array:
    """``(I - D M)^-1``, or a ParameterError when the algebraic loop is ill-posed.

    ``D`` is the feedthrough of the blocks, ``M`` the connection of their
    outputs back to their inputs; the loop equation ``Y = C X + D (M Y + ...)``
    has a unique solution only if ``I - D M`` is invertible (eq. 9 of the
    Boettcher seed for the plant-controller loop).

    Examples
    --------
    >>> well_posed(np.array([[0.5]]), np.array([[1.0]]))
    array([[2.]])
    """
    L = np.eye(D.shape[0]) - D @ M
    cond = float(np.linalg.cond(L)) if L.size else 1.0
    if not math.isfinite(cond) or cond > ILL_POSED_COND:
        msg = (
            f"{what} is not well defined: I - D M is singular (cond = {cond:.3g} > "
            f"{ILL_POSED_COND:g}, an algebraic loop without a unique solution); give one "
            "block a sample of delay (D = 0) or change its feedthrough"
        )
        raise ParameterError(msg)
    return np.asarray(np.linalg.inv(L))


def interconnect(
    blocks: Sequence[DiscreteModel], M: Any, N: Any, Cy: Any, Dy: Any
) -> DiscreteModel:
    """Close a loop of discrete blocks: the one loop kernel of servoshape.

    The blocks run side by side (block-diagonal ``A, B, C, D``; block outputs
    ``Y`` stacked, block inputs ``U`` stacked); the connection is
    ``U = M Y + N W`` with external inputs ``W``, and the loop's outputs are
    ``Z = Cy Y + Dy W``.

    Parameters
    ----------
    blocks : sequence of DiscreteModel
        The blocks, one sample period.
    M : array_like, shape (sum of block inputs, sum of block outputs)
        Output-to-input connections.
    N : array_like, shape (sum of block inputs, n_w)
        External inputs to block inputs.
    Cy : array_like, shape (n_z, sum of block outputs)
    Dy : array_like, shape (n_z, n_w)

    Returns
    -------
    DiscreteModel
        ``W -> Z``, states in block order.

    Raises
    ------
    ParameterError
        If the sample periods differ or the algebraic loop is ill-posed
        (``I - D M`` singular, see :func:`well_posed`).
    DimensionError
        If a connection matrix has the wrong shape.

    Examples
    --------
    >>> G = DiscreteModel([[1.0]], [[1.0]], [[1.0]], [[0.0]], dt=1.0)  # integrator
    >>> K = DiscreteModel(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[0.5]], 1.0)
    >>> cl = interconnect([G, K], [[0.0, 1.0], [-1.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]])
    >>> cl.A
    array([[0.5]])
    """
    if not blocks:
        msg = "interconnect needs at least one block; got none"
        raise ParameterError(msg)
    dt = blocks[0].dt
    for b in blocks[1:]:
        _same_dt(blocks[0], b)
    A = sla.block_diag(*[b.A for b in blocks])
    B = sla.block_diag(*[b.B for b in blocks])
    C = sla.block_diag(*[b.C for b in blocks])
    D = sla.block_diag(*[b.D for b in blocks])
    n_u, n_y = D.shape[1], D.shape[0]
    Mx = np.atleast_2d(np.asarray(M, dtype=float))
    Nx = np.asarray(N, dtype=float).reshape(n_u, -1)
    Cz = np.atleast_2d(np.asarray(Cy, dtype=float))
    Dz = np.asarray(Dy, dtype=float).reshape(Cz.shape[0], Nx.shape[1])
    if Mx.shape != (n_u, n_y) or Cz.shape[1] != n_y:
        msg = (
            f"interconnect: M must have shape ({n_u}, {n_y}) and Cy {n_y} columns (block "
            f"inputs x outputs); got M {Mx.shape}, Cy {Cz.shape}"
        )
        raise DimensionError(msg)
    Li = well_posed(D, Mx)
    Ly_x = Li @ C
    Ly_w = Li @ D @ Nx
    return DiscreteModel(A + B @ Mx @ Ly_x, B @ (Mx @ Ly_w + Nx), Cz @ Ly_x, Cz @ Ly_w + Dz, dt)


def feedback(
    G: DiscreteModel, K: DiscreteModel | None = None, *, sign: float = -1.0
) -> DiscreteModel:
    """Close ``u = K (r + sign * y)`` around ``G``: the reference-to-output loop ``r -> y``.

    With ``K = None`` the feedback is unity (``u = r + sign * y``).  The loop
    goes through :func:`interconnect` (with its ill-posedness check).

    Examples
    --------
    >>> G = DiscreteModel([[1.0]], [[1.0]], [[1.0]], [[0.0]], dt=1.0)
    >>> K = DiscreteModel(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[0.5]], 1.0)
    >>> float(feedback(G, K).dcgain()[0, 0])
    1.0
    """
    ny, nu = G.n_outputs, G.n_inputs
    if K is None:
        K = DiscreteModel(
            np.zeros((0, 0)), np.zeros((0, ny)), np.zeros((nu, 0)), np.eye(nu, ny), G.dt
        )
    if K.n_inputs != ny or K.n_outputs != nu:
        msg = (
            f"feedback: K must have {ny} inputs (G's outputs) and {nu} outputs (G's inputs); "
            f"got {K.n_inputs} inputs and {K.n_outputs} outputs"
        )
        raise DimensionError(msg)
    # block inputs [u (nu), e (ny)], outputs [y (ny), c (nu)]
    M = np.block([[np.zeros((nu, ny)), np.eye(nu)], [sign * np.eye(ny), np.zeros((ny, nu))]])
    N = np.vstack([np.zeros((nu, ny)), np.eye(ny)])
    Cy = np.hstack([np.eye(ny), np.zeros((ny, nu))])
    return interconnect([G, K], M, N, Cy, np.zeros((ny, ny)))


def _zoh_parts(A: Array, B: Array, h: float) -> tuple[Array, Array]:
    """Return ``exp(A h)`` and ``int_0^h exp(A s) ds B`` from one matrix exponential."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A * h
    M[:n, n:] = B * h
    E = sla.expm(M)
    return E[:n, :n], E[:n, n:]


def delay_line(n_inputs: int, samples: int, dt: float) -> DiscreteModel:
    """A pure delay of ``samples`` samples on each of ``n_inputs`` inputs.

    Examples
    --------
    >>> delay_line(1, 2, 1.0).markov(4)[:, 0, 0]
    array([0., 0., 1., 0.])
    """
    d = int(samples)
    if d < 0:
        msg = f"samples must be >= 0; got {samples}"
        raise ParameterError(msg)
    m = int(n_inputs)
    if d == 0:
        return DiscreteModel(np.zeros((0, 0)), np.zeros((0, m)), np.zeros((m, 0)), np.eye(m), dt)
    n = d * m
    A = np.zeros((n, n))
    A[m:, :-m] = np.eye(n - m)
    B = np.zeros((n, m))
    B[:m] = np.eye(m)
    C = np.zeros((m, n))
    C[:, -m:] = np.eye(m)
    return DiscreteModel(A, B, C, np.zeros((m, m)), dt)


def c2d(model: ContinuousModel, dt: float) -> DiscreteModel:
    """Discretise exactly with a zero-order hold, input delay included.

    A delay ``tau = d*dt + f*dt`` (integer ``d``, ``0 <= f < 1``) becomes a
    ``d``-sample delay line plus, when ``f > 0``, one extra state per input
    holding ``u[k-1]``: ``x[k+1] = Phi x[k] + Gamma1 u[k-1] + Gamma0 u[k]`` with
    ``Gamma0 = int_0^{dt - f dt} e^{A s} ds B`` and
    ``Gamma1 = e^{A (dt - f dt)} int_0^{f dt} e^{A s} ds B`` (what MATLAB's
    ``c2d`` does with ``InputDelay``).

    Parameters
    ----------
    model : ContinuousModel
        The continuous model.
    dt : float
        Sample period in s.

    Returns
    -------
    DiscreteModel
        The exact sampled model (states: plant, then the held input, then the
        delay line).

    Raises
    ------
    ParameterError
        If ``dt`` is not positive and finite.

    Examples
    --------
    >>> P = modal_sum(1.0, [Mode(0.0, 0.0, 1.0)])
    >>> G = c2d(P, 0.1)
    >>> np.round(G.markov(3)[:, 0, 0], 6)
    array([0.   , 0.005, 0.015])
    """
    dt = check_positive("dt", dt, unit="s")
    if not isinstance(model, ContinuousModel):
        msg = f"c2d expects a ContinuousModel; got {type(model).__name__}"
        raise ParameterError(msg)
    A, B, C, D = model.A, model.B, model.C, model.D
    n, m = B.shape
    ratio = model.delay / dt
    d = math.floor(ratio + 1e-12)
    frac = (ratio - d) * dt
    if frac < 1e-12 * dt:
        frac = 0.0
    if frac == 0.0:
        Phi, Gam = _zoh_parts(A, B, dt)
        core = DiscreteModel(Phi, Gam, C, D, dt, model.inputs, model.outputs)
    else:
        Phi1, G0 = _zoh_parts(A, B, dt - frac)
        Phi2, G1f = _zoh_parts(A, B, frac)
        Phi = Phi1 @ Phi2
        G1 = Phi1 @ G1f
        Aa = np.block([[Phi, G1], [np.zeros((m, n)), np.zeros((m, m))]])
        Ba = np.vstack([G0, np.eye(m)])
        # y(k dt) sees the input that was applied before the fractional delay: u[k-1].
        Ca = np.hstack([C, D])
        core = DiscreteModel(Aa, Ba, Ca, np.zeros_like(D), dt, model.inputs, model.outputs)
    if d == 0:
        return core
    out = delay_line(m, d, dt).series(core)
    return DiscreteModel(out.A, out.B, out.C, out.D, dt, model.inputs, model.outputs)


RATE_RTOL = 1e-9
"""Relative tolerance of :func:`rate_ratio`: how far ``slow/fast`` may be from an integer."""


def rate_ratio(
    slow_dt: float, fast_dt: float, *, names: tuple[str, str] = ("dt", "fast dt")
) -> int:
    """The integer ratio ``slow_dt / fast_dt`` of a multirate loop (the one divisibility check).

    Parameters
    ----------
    slow_dt, fast_dt : float
        The slow and the fast sample period in s (> 0).
    names : tuple of str
        How the two periods are called in the caller's API (for the message).

    Returns
    -------
    int
        ``round(slow_dt / fast_dt)`` (>= 1).

    Raises
    ------
    ParameterError
        The ratio is below 1 or further than ``RATE_RTOL`` (relative) from
        an integer.

    Examples
    --------
    >>> rate_ratio(1e-4, 1e-4 / 3)
    3
    """
    slow = check_positive(names[0], slow_dt, unit="s")
    fast = check_positive(names[1], fast_dt, unit="s")
    ratio = slow / fast
    r = round(ratio)
    if r < 1 or abs(ratio - r) > RATE_RTOL * r:
        msg = (
            f"{names[1]} must divide {names[0]}: {names[0]}/{names[1]} = {ratio:.9g} must be an "
            f"integer >= 1 (relative tolerance {RATE_RTOL:g}); pass {names[1]} = "
            f"{names[0]} / integer"
        )
        raise ParameterError(msg)
    return int(r)


def lift(
    model: DiscreteModel, factor: int, *, held: Sequence[int] | None = None, outputs: str = "first"
) -> DiscreteModel:
    """Lift a fast-rate model to the slow period ``factor * dt``.

    Within one slow period the fast model takes ``factor`` steps.  Inputs in
    ``held`` are held for the whole slow period (a slow controller's output
    through a ZOH); every other input is given one value per fast step and
    appears ``factor`` times in the lifted input vector (sub-step order).

    Parameters
    ----------
    model : DiscreteModel
        The model at the fast period ``dt``.
    factor : int
        Number of fast steps per slow step (>= 1).
    held : sequence of int, optional
        Input indices held over the slow period (default: all).
    outputs : {"first", "all"}
        ``"first"``: outputs at the slow instants only; ``"all"``: the outputs
        of every fast step, stacked in sub-step order.

    Returns
    -------
    DiscreteModel
        Lifted model with period ``factor * dt``; inputs ordered as the held
        inputs first, then each free input's sub-step values.

    Examples
    --------
    >>> G = DiscreteModel([[1.0]], [[1.0]], [[1.0]], [[0.0]], dt=0.5)
    >>> L = lift(G, 2)
    >>> float(L.B[0, 0]), L.dt
    (2.0, 1.0)
    """
    f = int(factor)
    if f < 1:
        msg = f"factor must be an integer >= 1; got {factor}"
        raise ParameterError(msg)
    if outputs not in ("first", "all"):
        msg = f"outputs must be 'first' or 'all'; got {outputs!r}"
        raise ParameterError(msg)
    A, B, C, D = model.A, model.B, model.C, model.D
    n, m = B.shape
    held_idx = list(range(m)) if held is None else [int(i) for i in held]
    free_idx = [i for i in range(m) if i not in held_idx]
    # powers A^0..A^f by recurrence (f is small: 2..20)
    pows = [np.eye(n)]
    for _ in range(f):
        pows.append(A @ pows[-1])
    n_in = len(held_idx) + f * len(free_idx)

    def input_map(step_B: list[Array]) -> Array:
        # step_B[i]: matrix multiplying u at sub-step i -> assemble lifted columns
        cols = [sum(Bi[:, held_idx] for Bi in step_B)] if held_idx else []
        for Bi in step_B:
            if free_idx:
                cols.append(Bi[:, free_idx])
        return np.hstack(cols) if cols else np.zeros((step_B[0].shape[0], 0))

    Bl = input_map([pows[f - 1 - i] @ B for i in range(f)])
    Al = pows[f]
    if outputs == "first":
        Cl = C
        Dl = input_map([D] + [np.zeros_like(D)] * (f - 1))
        out_names = model.outputs
    else:
        Cl = np.vstack([C @ pows[j] for j in range(f)])
        rows = []
        for j in range(f):
            step = [
                C @ pows[j - 1 - i] @ B if i < j else (D if i == j else np.zeros_like(D))
                for i in range(f)
            ]
            rows.append(input_map(step))
        Dl = np.vstack(rows)
        out_names = tuple(f"{o}[{j}]" for j in range(f) for o in model.outputs)
    in_names = [model.inputs[i] for i in held_idx]
    for j in range(f):
        in_names += [f"{model.inputs[i]}[{j}]" for i in free_idx]
    assert Bl.shape[1] == n_in
    return DiscreteModel(Al, Bl, Cl, Dl, model.dt * f, tuple(in_names), out_names)


def modal_form(model: DiscreteModel, *, max_cond: float = 1e10) -> DiscreteModel:
    """Return an equivalent real block-diagonal (modal) realisation.

    Complex pole pairs become 2x2 blocks and real poles 1x1 blocks, sorted by
    pole frequency.  Poles at z = 0 (delay lines, held inputs) are nilpotent
    and cannot be diagonalised; they are split off with a Schur/Sylvester
    decoupling and kept as one trailing block.

    Raises
    ------
    ParameterError
        If the non-zero part of A is (nearly) defective: its eigenvector
        matrix has a condition number above ``max_cond``.

    Examples
    --------
    >>> G = DiscreteModel([[0.0, 1.0], [-0.5, 1.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> M = modal_form(G)
    >>> bool(np.allclose(M.markov(5), G.markov(5)))
    True
    """
    n = model.n_states
    if n == 0:
        return model
    A = model.A
    tol = 1e-9 * max(1.0, float(np.max(np.abs(A))))
    T, Z, k = sla.schur(A, output="real", sort=lambda re, im: re * re + im * im > tol * tol)
    T11, T12, T22 = T[:k, :k], T[:k, k:], T[k:, k:]
    # decouple: [[I, X], [0, I]]^-1 T [[I, X], [0, I]] = blockdiag(T11, T22)
    X = sla.solve_sylvester(T11, -T22, -T12) if 0 < k < n else np.zeros((k, n - k))
    S = np.eye(n)
    S[:k, k:] = X
    if k:
        lam, V = sla.eig(T11)
        order = np.lexsort((-lam.imag, np.round(np.abs(np.angle(lam)), 12)))
        lam, V = lam[order], V[:, order]
        lam = np.where(np.abs(lam.imag) < 1e-12 * np.maximum(1.0, np.abs(lam)), lam.real, lam)
        _w, vr = sla.cdf2rdf(lam, V)
        cond = np.linalg.cond(vr)
        if not np.isfinite(cond) or cond > max_cond:
            msg = (
                f"modal_form: eigenvector matrix condition {cond:.3g} exceeds "
                f"max_cond={max_cond:g}; A has (nearly) repeated poles; keep the "
                "original realisation"
            )
            raise ParameterError(msg)
    else:
        vr = np.zeros((0, 0))
    W = sla.block_diag(vr, np.eye(n - k))
    Tm = Z @ S @ W
    Tinv = np.linalg.solve(W, np.linalg.solve(S, Z.T))
    Am = Tinv @ A @ Tm
    Am[np.abs(Am) < 1e-13 * max(1.0, float(np.max(np.abs(Am))))] = 0.0
    return DiscreteModel(
        Am, Tinv @ model.B, model.C @ Tm, model.D, model.dt, model.inputs, model.outputs
    )


def as_discrete(sys: Any, dt: float | None = None) -> DiscreteModel:
    """Convert a discrete system from any supported form to :class:`DiscreteModel`.

    Accepts a :class:`DiscreteModel`, a python-control ``StateSpace`` or
    ``TransferFunction`` with ``dt > 0``, a scipy ``dlti``, a plain tuple
    ``(A, B, C, D, dt)``, or a dict with those keys.  ``dt`` overrides or
    supplies the sample period.  A :class:`ContinuousModel` needs ``dt`` and
    is discretised with :func:`c2d`.

    Examples
    --------
    >>> import control
    >>> G = as_discrete(control.tf([1.0], [1.0, -0.5], 0.1))
    >>> G.dt, float(G.dcgain()[0, 0])
    (0.1, 2.0)
    """
    if isinstance(sys, DiscreteModel):
        if dt is None or math.isclose(dt, sys.dt):
            return sys
        msg = f"the model has dt={sys.dt:g} s but dt={dt:g} s was requested; resample it"
        raise ParameterError(msg)
    if isinstance(sys, ContinuousModel):
        if dt is None:
            msg = "a continuous model needs dt (s) to become discrete; pass dt=..."
            raise ParameterError(msg)
        return c2d(sys, dt)
    if isinstance(sys, dict):
        d = dict(sys)
        if dt is not None:
            d["dt"] = dt
        return DiscreteModel.from_dict(d)
    if isinstance(sys, tuple | list):
        if len(sys) == 5:
            A, B, C, D, sdt = sys
        elif len(sys) == 4 and dt is not None:
            A, B, C, D = sys
            sdt = dt
        else:
            msg = (
                "a tuple system must be (A, B, C, D, dt), or (A, B, C, D) with dt=...; "
                f"got a tuple of length {len(sys)}"
            )
            raise ParameterError(msg)
        return DiscreteModel(A, B, C, D, float(dt if dt is not None else sdt))
    try:
        import control
    except ImportError:  # pragma: no cover - control is a core dependency
        control = None
    if control is not None and isinstance(sys, control.TransferFunction | control.StateSpace):
        sdt = sys.dt
        if sdt is None or sdt is True or sdt == 0:
            if dt is None:
                msg = (
                    "the python-control system is continuous or has unspecified dt; "
                    "pass dt=... or discretise it first"
                )
                raise ParameterError(msg)
            sdt = dt if sdt is True else None
            if sdt is None:
                msg = "the python-control system is continuous; discretise it (c2d) first"
                raise ParameterError(msg)
        ss = control.ss(sys) if isinstance(sys, control.TransferFunction) else sys
        if isinstance(sys, control.TransferFunction) and ss.nstates > 10:
            import warnings

            warnings.warn(
                f"converting a transfer function of order {ss.nstates} to state "
                "space; polynomials above order ~10 lose accuracy",
                ServoshapeWarning,
                stacklevel=2,
            )
        return DiscreteModel(
            ss.A,
            ss.B,
            ss.C,
            ss.D,
            float(dt if dt is not None else sdt),
            tuple(ss.input_labels),
            tuple(ss.output_labels),
        )
    from scipy import signal

    if isinstance(sys, signal.dlti):
        ss = sys.to_ss()
        return DiscreteModel(ss.A, ss.B, ss.C, ss.D, float(dt if dt is not None else ss.dt))
    msg = (
        f"cannot use an object of type {type(sys).__name__} as a discrete system; pass a "
        "DiscreteModel, python-control StateSpace/TransferFunction, scipy dlti or "
        "(A, B, C, D, dt)"
    )
    raise ParameterError(msg)
