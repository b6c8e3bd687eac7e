"""Prediction matrices Psi, Omega, Delta of Boettcher et al. (2012), eq. (10)-(13).

With control horizon ``M`` and optimisation horizon ``N`` the stacked outputs
are ``y = Psi r + Omega x(0) + Delta`` where ``r = (r(0), ..., r(M-1))`` and
the reference is held at the residual ``r_s`` for ``k >= M``.  Everything is
built from the Markov parameters ``D, CB, CAB, ...`` by the recurrence
``X <- A X``; no matrix power is formed.

Layout: the paper stacks time-major (``y(0)``, ``y(1)``, ... each a vector of
all outputs); here the arrays are kept signal-major, ``Psi[s]`` being the
``(N, M n_r)`` block of output ``s`` (row ``k`` = time ``k``), which is what
the constraint groups select.  :attr:`Prediction.psi_stacked` gives the
paper's layout.
"""

from __future__ import annotations

__all__ = ["Prediction", "prediction", "prediction_bytes", "toeplitz"]

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..budget import check_bytes
from ..errors import DimensionError, ParameterError
from ..lti import DiscreteModel

Array = np.ndarray


@dataclass(frozen=True)
class Prediction:
    """Stacked prediction ``y = Psi r + q`` over the horizon (eq. 13).

    Attributes
    ----------
    Psi : ndarray, shape (n_out, N, M * n_r)
        Block lower-triangular Toeplitz matrix of Markov parameters, per output.
    Omega : ndarray, shape (n_out, N, n)
        ``C A^k`` rows (free response to ``x(0)``), per output.
    Delta : ndarray, shape (n_out, N)
        Response to the residual reference ``r_s`` applied from ``k = M``.
    q : ndarray, shape (n_out, N)
        ``Omega x(0) + Delta``.
    N, M : int
        Optimisation and control horizons.
    r_s : ndarray, shape (n_r,)
        Residual reference.

    Examples
    --------
    >>> G = DiscreteModel([[0.5]], [[1.0]], [[1.0]], [[0.0]], dt=1.0)
    >>> P = prediction(G, 4, 2, r_s=[1.0])
    >>> P.Psi[0].tolist()
    [[0.0, 0.0], [1.0, 0.0], [0.5, 1.0], [0.25, 0.5]]
    >>> P.Delta[0].tolist()
    [0.0, 0.0, 0.0, 1.0]
    """

    Psi: Array
    Omega: Array
    Delta: Array
    q: Array
    N: int
    M: int
    r_s: Array

    @property
    def psi_stacked(self) -> Array:
        """Psi in the paper's time-major layout, shape (N n_out, M n_r) (eq. 11)."""
        n_out, N, nv = self.Psi.shape
        return self.Psi.transpose(1, 0, 2).reshape(N * n_out, nv)

    @property
    def omega_stacked(self) -> Array:
        """Omega in the paper's layout, shape (N n_out, n) (eq. 12)."""
        n_out, N, n = self.Omega.shape
        return self.Omega.transpose(1, 0, 2).reshape(N * n_out, n)

    def outputs(self, r: Any) -> Array:
        """Predicted outputs ``Psi r + q`` for ``r`` of shape (M, n_r); shape (n_out, N)."""
        v = np.asarray(r, dtype=float).reshape(-1)
        return np.asarray(self.Psi @ v + self.q)


def prediction_bytes(N: int, M: int, n: int, n_r: int, n_out: int) -> float:
    """Bytes of one :class:`Prediction` (Psi, Omega and the Toeplitz gather), as a float.

    Examples
    --------
    >>> prediction_bytes(100, 10, 4, 1, 3)
    62400.0
    """
    fN, fM = float(N), float(M)
    psi = n_out * fN * fM * n_r * 8.0
    return 2.0 * psi + n_out * fN * n * 8.0 + 2.0 * n_out * fN * 8.0


def markov_step(model: DiscreteModel, n: int) -> tuple[Array, Array]:
    """Markov parameters and their running sums (step response), shapes (n, ny, nu).

    Examples
    --------
    >>> G = DiscreteModel([[0.5]], [[1.0]], [[1.0]], [[0.0]], dt=1.0)
    >>> markov_step(G, 3)[1][:, 0, 0].tolist()
    [0.0, 1.0, 1.5]
    """
    H = model.markov(n)
    return H, np.cumsum(H, axis=0)


def toeplitz(H: Array, N: int, M: int) -> Array:
    """Block lower-triangular Toeplitz matrix of Markov parameters: ``Psi`` of eq. (13).

    ``Psi[s, k, i*nr + j] = H[k - i, s, j]`` for ``k >= i``, zero above.

    Parameters
    ----------
    H : ndarray, shape (>= N, ny, nr)
        Markov parameters ``D, CB, CAB, ...``.
    N, M : int
        Rows (samples) and block columns.

    Returns
    -------
    ndarray, shape (ny, N, M * nr)

    Examples
    --------
    >>> toeplitz(np.array([1.0, 2.0, 3.0])[:, None, None], 3, 2)[0].tolist()
    [[1.0, 0.0], [2.0, 1.0], [3.0, 2.0]]
    """
    H = np.asarray(H, dtype=float)[:N]
    _, ny, nr = H.shape
    # windows of the zero-padded sequence: W[k, s, j, m] = Hp[k + m] = H[k + m - (M - 1)],
    # so column i = M - 1 - m holds H[k - i] (zero above the diagonal); one copy, no gather
    Hp = np.concatenate([np.zeros((M - 1, ny, nr)), H, np.zeros((N - H.shape[0], ny, nr))])
    W = np.lib.stride_tricks.sliding_window_view(Hp, M, axis=0)[..., ::-1]  # (N, ny, nr, M)
    return np.ascontiguousarray(W.transpose(1, 0, 3, 2)).reshape(ny, N, M * nr)


def prediction(
    model: DiscreteModel,
    N: int,
    M: int,
    *,
    r_s: Any = None,
    x0: Any = None,
    markov: Array | None = None,
    omega: Array | None = None,
) -> Prediction:
    """Build Psi, Omega, Delta and q of eq. (10)-(13).

    Parameters
    ----------
    model : DiscreteModel
        Closed-loop model (``n`` states, ``n_r`` inputs, ``n_out`` outputs).
    N : int
        Optimisation horizon (samples, ``N >= 1``).
    M : int
        Control horizon (``1 <= M <= N``): free references ``r(0..M-1)``.
    r_s : array_like, shape (n_r,), optional
        Residual reference applied for ``k >= M`` (default 0).
    x0 : array_like, shape (n,), optional
        Initial state (default 0).
    markov : ndarray, shape (>= N, n_out, n_r), optional
        Precomputed Markov parameters (reused across calls).
    omega : ndarray, shape (n_out, >= N, n), optional
        Precomputed free-response rows ``C A^k``.

    Returns
    -------
    Prediction

    Raises
    ------
    ParameterError
        If the horizons are not ``1 <= M <= N``.

    Examples
    --------
    >>> G = DiscreteModel([[1.0]], [[1.0]], [[1.0]], [[1.0]], dt=1.0)
    >>> P = prediction(G, 3, 3, x0=[2.0])
    >>> P.q[0].tolist(), P.Psi[0].tolist()
    ([2.0, 2.0, 2.0], [[1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [1.0, 1.0, 1.0]])
    """
    N, M = int(N), int(M)
    if not 1 <= M <= N:
        msg = f"horizons must satisfy 1 <= M (control) <= N (optimisation); got M={M}, N={N}"
        raise ParameterError(msg)
    n, nr, ny = model.n_states, model.n_inputs, model.n_outputs
    check_bytes(
        "horizon",
        prediction_bytes(N, M, n, nr, ny),
        what=f"prediction matrices (N={N}, M={M}, {ny} outputs)",
        fix="shorten the horizon N / control horizon M",
    )
    rs = np.zeros(nr) if r_s is None else np.asarray(r_s, dtype=float).reshape(-1)
    if rs.shape != (nr,):
        msg = f"r_s must have {nr} entries (one per reference); got shape {rs.shape}"
        raise DimensionError(msg)
    x = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float).reshape(-1)
    if x.shape != (n,):
        msg = f"x0 must have {n} entries (closed-loop states); got shape {x.shape}"
        raise DimensionError(msg)
    H = model.markov(N) if markov is None else np.asarray(markov)[:N]
    Psi = toeplitz(H, N, M)
    # Omega: C A^k by recurrence
    if omega is None:
        Om = np.empty((N, ny, n))
        X = np.eye(n)
        for kk in range(N):
            Om[kk] = model.C @ X
            X = model.A @ X
        Omega = np.ascontiguousarray(Om.transpose(1, 0, 2))
    else:
        Omega = np.asarray(omega)[:, :N]
    # Delta(k) = sum_{j=0}^{k-M} H(j) r_s for k >= M (eq. 12)
    S = np.cumsum(H, axis=0) @ rs  # (N, ny)
    Delta = np.zeros((ny, N))
    if N > M:
        Delta[:, M:] = S[: N - M].T
    q = Omega @ x + Delta
    return Prediction(Psi, Omega, Delta, q, N, M, rs)
