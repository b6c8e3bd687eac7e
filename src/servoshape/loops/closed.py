"""The closed loop of Boettcher et al. (2012), eq. (1)-(9).

A plant ``G`` (``p`` inputs, ``m`` outputs) in feedback with a controller
``C`` (``m`` inputs, ``p`` outputs), references ``r = (r1, r2)`` (``r1`` the
set point of the controller, ``r2`` a feed-forward added to the plant input)
and outputs ``y = (y_G, u_G, du_G)``; the measurement state ``x_M`` holds the
previous plant input so that the input rate ``du_G(k) = u_G(k) - u_G(k-1)``
is an output (eq. 3-5).  State order ``x = (x_C, x_G, x_M)`` as in eq. (6).
"""

from __future__ import annotations

__all__ = ["ClosedLoop"]

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .._io import dataclass_to_dict
from ..errors import DimensionError, ParameterError
from ..lti import DiscreteModel, as_discrete, well_posed

Array = np.ndarray
References = Literal["both", "r1", "r2"]


@dataclass(frozen=True)
class ClosedLoop:
    """A closed-loop model from references to ``(y_G, u_G, du_G)`` (eq. 7-8).

    Build it with :meth:`from_plant` (plant + controller, eq. 1-9) or
    :meth:`from_model` (an identified closed-loop model).

    Parameters
    ----------
    model : DiscreteModel
        ``x(k+1) = A x(k) + B r(k)``, ``y(k) = C x(k) + D r(k)`` with outputs
        ordered ``y_G`` (``n_y`` rows), ``u_G`` (``n_u``), ``du_G`` (``n_u``).
    n_y, n_u : int
        Number of plant outputs ``m`` and plant inputs ``p``.
    r1 : tuple of int
        Indices of the set-point references ``r1`` (they go to the target
        after the control horizon); the other inputs are ``r2`` (0 after it).
    plant_states : tuple of int
        Indices of the plant states ``x_G`` in the closed-loop state
        (``output_bounds`` rows of :func:`~servoshape.seek.seek` are given over
        these); for :meth:`from_model` every model state.
    label : str
        A name for listings.

    Examples
    --------
    >>> G = DiscreteModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], [[0.0]], 1.0)
    >>> K = DiscreteModel(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[0.1]], 1.0)
    >>> loop = ClosedLoop.from_plant(G, K)
    >>> loop.n_r, loop.model.n_outputs, loop.model.n_states
    (2, 3, 3)
    """

    model: DiscreteModel
    n_y: int
    n_u: int
    r1: tuple[int, ...]
    plant_states: tuple[int, ...]
    label: str = ""
    _cache: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.model.n_outputs != self.n_y + 2 * self.n_u:
            msg = (
                f"ClosedLoop: the model must have n_y + 2 n_u = {self.n_y + 2 * self.n_u} "
                f"outputs (y_G, u_G, du_G); got {self.model.n_outputs}"
            )
            raise DimensionError(msg)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_plant(
        cls, G: Any, C: Any = None, *, references: References | str = "both", label: str = ""
    ) -> ClosedLoop:
        """Close the loop of eq. (1)-(9) around plant ``G`` with controller ``C``.

        Parameters
        ----------
        G : DiscreteModel or python-control / scipy / tuple system
            Plant, ``p`` inputs (e.g. DAC units) to ``m`` outputs (e.g. tracks).
        C : DiscreteModel or system or None
            Controller, ``m`` inputs (error ``r1 - y_G``) to ``p`` outputs, same
            ``dt``.  ``None`` is the open-loop case ``C = 0``: the references
            are then only ``r2`` (the plant input) and ``r1`` is dropped.
        references : {"both", "r1", "r2"}
            Which references are free variables: both (eq. 6), only the set
            point ``r1`` (``r2 = 0``, the paper's HDD study) or only the
            feed-forward ``r2``.
        label : str, optional
            A name for listings.

        Returns
        -------
        ClosedLoop
            Inputs ``(r1, r2)`` (or ``r2``), outputs ``(y_G, u_G, du_G)``,
            states ``(x_C, x_G, x_M)``.

        Raises
        ------
        ParameterError
            If ``I + D_G D_C`` is singular (an algebraic loop without a
            solution, eq. 9) or the sample periods differ.
        DimensionError
            If the controller's inputs/outputs do not match the plant.

        Examples
        --------
        >>> G = DiscreteModel([[1.0]], [[1.0]], [[1.0]], [[0.0]], dt=1e-3)
        >>> loop = ClosedLoop.from_plant(G)
        >>> loop.n_r, loop.r1
        (1, ())
        """
        Gd = as_discrete(G)
        p, m, nG = Gd.n_inputs, Gd.n_outputs, Gd.n_states
        open_loop = C is None
        if open_loop:
            Cd = DiscreteModel(
                np.zeros((0, 0)), np.zeros((0, m)), np.zeros((p, 0)), np.zeros((p, m)), Gd.dt
            )
        else:
            Cd = as_discrete(C)
            if not np.isclose(Cd.dt, Gd.dt, rtol=1e-9):
                msg = (
                    f"controller C has dt={Cd.dt:g} s but plant G has dt={Gd.dt:g} s; the "
                    "closed loop needs one sample period; resample one of them"
                )
                raise ParameterError(msg)
        if Cd.n_inputs != m or Cd.n_outputs != p:
            msg = (
                f"controller C must have {m} inputs (plant outputs) and {p} outputs (plant "
                f"inputs); got {Cd.n_inputs} inputs and {Cd.n_outputs} outputs"
            )
            raise DimensionError(msg)
        AG, BG, CG, DG = Gd.A, Gd.B, Gd.C, Gd.D
        AC, BC, CC, DC = Cd.A, Cd.B, Cd.C, Cd.D
        nC = Cd.n_states
        # M = (I + D_G D_C)^-1 of eq. (9), through the one ill-posedness check
        Mi = well_posed(DG, -DC, what="the plant-controller loop (I + D_G D_C, eq. 9)")
        n = nC + nG + p
        nr = (0 if open_loop else m) + p
        # Signals as affine maps of (x, r): y_G = Cy x + Dy r, etc.
        Sx_C = np.zeros((nC, n))
        Sx_C[:, :nC] = np.eye(nC)
        Sx_G = np.zeros((nG, n))
        Sx_G[:, nC : nC + nG] = np.eye(nG)
        Sx_M = np.zeros((p, n))
        Sx_M[:, nC + nG :] = np.eye(p)
        R1 = np.zeros((m, nr))
        R2 = np.zeros((p, nr))
        if not open_loop:
            R1[:, :m] = np.eye(m)
        R2[:, nr - p :] = np.eye(p)
        # y_G = M (D_G C_C x_C + C_G x_G + D_G D_C r1 + D_G r2)   (row 1 of eq. 8)
        Cy = Mi @ (DG @ CC @ Sx_C + CG @ Sx_G)
        Dy = Mi @ (DG @ DC @ R1 + DG @ R2)
        # y_C = C_C x_C + D_C (r1 - y_G); u_G = y_C + r2
        Cu = CC @ Sx_C - DC @ Cy
        Du = DC @ R1 - DC @ Dy + R2
        # e = r1 - y_G feeds the controller
        Ce, De = -Cy, R1 - Dy
        A = np.vstack([AC @ Sx_C + BC @ Ce, AG @ Sx_G + BG @ Cu, Cu])
        B = np.vstack([BC @ De, BG @ Du, Du])
        Cm = np.vstack([Cy, Cu, Cu - Sx_M])
        Dm = np.vstack([Dy, Du, Du])
        names_in = ([f"r1[{i}]" for i in range(m)] if not open_loop else []) + [
            f"r2[{i}]" for i in range(p)
        ]
        names_out = (
            [f"y_G[{i}]" for i in range(m)]
            + [f"u_G[{i}]" for i in range(p)]
            + [f"du_G[{i}]" for i in range(p)]
        )
        if references not in ("both", "r1", "r2"):
            msg = f"references must be 'both', 'r1' or 'r2'; got {references!r}"
            raise ParameterError(msg)
        r1 = () if open_loop else tuple(range(m))
        keep = list(range(nr))
        if references == "r1":
            if open_loop:
                msg = "references='r1' needs a controller: the open loop (C=None) has only r2"
                raise ParameterError(msg)
            keep, r1 = list(range(m)), tuple(range(m))
        elif references == "r2" and not open_loop:
            keep, r1 = list(range(m, nr)), ()
        B, Dm = B[:, keep], Dm[:, keep]
        names_in = [names_in[i] for i in keep]
        model = DiscreteModel(A, B, Cm, Dm, Gd.dt, tuple(names_in), tuple(names_out))
        loop = cls(
            model,
            m,
            p,
            r1,
            tuple(range(nC, nC + nG)),
            label or ("open loop" if open_loop else "closed loop"),
        )
        loop._cache["plant"] = Gd  # the plant alone (seek.precheck's reach bound)
        return loop

    @classmethod
    def from_model(
        cls,
        model: Any,
        *,
        y_outputs: Sequence[int] = (0,),
        u_outputs: Sequence[int] = (1,),
        r2_inputs: Sequence[int] = (),
        references: References = "both",
        label: str = "",
    ) -> ClosedLoop:
        """Use a closed-loop model given directly (e.g. identified from step data).

        The paper's identified model maps ``r1`` to ``(y_G, y_C)`` (with
        ``r2 = 0``, ``u_G = y_C``).  A model of a loop with both references
        (set point ``r1`` and feed-forward ``r2`` added to the plant input)
        names its ``r2`` inputs in ``r2_inputs``.  The input rate ``du_G`` is
        derived by differencing through an added measurement state ``x_M``
        (eq. 3-5).

        Parameters
        ----------
        model : DiscreteModel or system
            Closed-loop model from the references to (at least) ``y_G``, ``u_G``.
        y_outputs : sequence of int
            Output indices of the plant outputs ``y_G``.
        u_outputs : sequence of int
            Output indices of the plant inputs ``u_G``.
        r2_inputs : sequence of int
            Input indices that are feed-forward references ``r2`` (0 after the
            control horizon); the others are set points ``r1`` (the target
            after it).  Default: every input is an ``r1``.
        references : {"both", "r1", "r2"}
            Which references stay free variables (the others are held at 0).
        label : str, optional
            A name for listings.

        Returns
        -------
        ClosedLoop
            States ``(x_model, x_M)``, outputs ``(y_G, u_G, du_G)``.

        Examples
        --------
        >>> T = DiscreteModel([[0.5]], [[1.0]], [[0.5], [1.0]], [[0.0], [0.0]], dt=1.0)
        >>> ClosedLoop.from_model(T).model.markov(3)[:, :, 0].tolist()
        [[0.0, 0.0, 0.0], [0.5, 1.0, 1.0], [0.25, 0.5, -0.5]]
        >>> T2 = DiscreteModel([[0.5]], [[1.0, 0.2]], [[0.5], [1.0]], np.zeros((2, 2)), dt=1.0)
        >>> loop = ClosedLoop.from_model(T2, r2_inputs=[1])
        >>> loop.r1, loop.model.inputs, loop.residual(3.0).tolist()
        ((0,), ('r1[0]', 'r2[0]'), [3.0, 0.0])
        """
        md = as_discrete(model)
        yi = DiscreteModel._index(list(y_outputs), md.outputs, "y_outputs")
        ui = DiscreteModel._index(list(u_outputs), md.outputs, "u_outputs")
        if not yi or not ui:
            msg = (
                "from_model needs at least one plant output (y_outputs) and one plant input "
                f"(u_outputs); got y_outputs={list(y_outputs)}, u_outputs={list(u_outputs)}"
            )
            raise ParameterError(msg)
        nin = md.n_inputs
        r2 = sorted({int(i) for i in r2_inputs})
        if any(not 0 <= i < nin for i in r2):
            msg = f"r2_inputs must be input indices in 0..{nin - 1}; got {list(r2_inputs)}"
            raise ParameterError(msg)
        if references not in ("both", "r1", "r2"):
            msg = f"references must be 'both', 'r1' or 'r2'; got {references!r}"
            raise ParameterError(msg)
        r1 = [i for i in range(nin) if i not in r2]
        keep = {"both": r1 + r2, "r1": r1, "r2": r2}[references]
        if not keep:
            msg = (
                f"references={references!r} leaves no free input (r1 inputs {r1}, r2 inputs "
                f"{r2}); choose references='both' or give r2_inputs"
            )
            raise ParameterError(msg)
        n, p, nr = md.n_states, len(ui), len(keep)
        Bk, Dk = md.B[:, keep], md.D[:, keep]
        Cy, Dy = md.C[yi], Dk[yi]
        Cu, Du = md.C[ui], Dk[ui]
        A = np.block([[md.A, np.zeros((n, p))], [Cu, np.zeros((p, p))]])
        B = np.vstack([Bk, Du])
        Sx_M = np.hstack([np.zeros((p, n)), np.eye(p)])
        Cx = np.hstack([Cu, np.zeros((p, p))])
        Cm = np.vstack([np.hstack([Cy, np.zeros((len(yi), p))]), Cx, Cx - Sx_M])
        Dm = np.vstack([Dy, Du, Du])
        names_out = (
            [f"y_G[{i}]" for i in range(len(yi))]
            + [f"u_G[{i}]" for i in range(p)]
            + [f"du_G[{i}]" for i in range(p)]
        )
        n1 = sum(1 for i in keep if i in r1)
        names_in = tuple(f"r1[{j}]" for j in range(n1)) + tuple(f"r2[{j}]" for j in range(nr - n1))
        full = DiscreteModel(A, B, Cm, Dm, md.dt, names_in, tuple(names_out))
        return cls(full, len(yi), p, tuple(range(n1)), tuple(range(n)), label or "model")

    # ------------------------------------------------------------------ properties
    @property
    def n_r(self) -> int:
        """Number of references ``r`` (``m + p``, or ``p`` open loop)."""
        return self.model.n_inputs

    @property
    def n_states(self) -> int:
        """Closed-loop order ``n_C + n_G + p``."""
        return self.model.n_states

    @property
    def dt(self) -> float:
        """Sample period in s."""
        return self.model.dt

    def residual(self, target: Any) -> Array:
        """The paper's residual reference ``r_s``: ``r1 = target``, ``r2 = 0``, shape (n_r,).

        Examples
        --------
        >>> G = DiscreteModel([[1.0]], [[1.0]], [[1.0]], [[0.0]], dt=1.0)
        >>> K = DiscreteModel(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[0.5]], 1.0)
        >>> ClosedLoop.from_plant(G, K).residual(3.0)
        array([3., 0.])
        """
        t = np.broadcast_to(np.asarray(target, dtype=float), (self.n_y,))
        rs = np.zeros(self.n_r)
        if self.r1:
            if len(self.r1) != self.n_y:
                msg = (
                    f"the loop has {len(self.r1)} set-point inputs but {self.n_y} plant outputs; "
                    "pass r_final=... to seek() to give the residual reference"
                )
                raise DimensionError(msg)
            rs[list(self.r1)] = t
        return rs

    def poles(self) -> Array:
        """Closed-loop poles (z-plane)."""
        if "poles" not in self._cache:
            self._cache["poles"] = self.model.poles()
        return np.asarray(self._cache["poles"])

    def markov(self, n: int) -> Array:
        """First ``n`` Markov parameters of the loop, shape (n, n_out, n_r) (cached).

        Examples
        --------
        >>> G = DiscreteModel([[1.0]], [[1.0]], [[1.0]], [[0.0]], dt=1.0)
        >>> ClosedLoop.from_plant(G).markov(3)[:, 0, 0].tolist()
        [0.0, 1.0, 1.0]
        """
        have = self._cache.get("markov")
        if have is None or have.shape[0] < n:
            have = self.model.markov(max(int(n), 2 * (0 if have is None else have.shape[0])))
            self._cache["markov"] = have
        return np.asarray(have[:n])

    def free_response(self, n: int) -> Array:
        """Rows ``C A^k`` for ``k < n``, shape (n_out, n, n_states) (cached)."""
        have = self._cache.get("omega")
        if have is None or have.shape[1] < n:
            m = max(int(n), 2 * (0 if have is None else have.shape[1]))
            Om = np.empty((m, self.model.n_outputs, self.n_states))
            X = np.eye(self.n_states)
            for k in range(m):
                Om[k] = self.model.C @ X
                X = self.model.A @ X
            have = np.ascontiguousarray(Om.transpose(1, 0, 2))
            self._cache["omega"] = have
        return np.asarray(have[:, :n])

    def simulate(self, r: Any, x0: Any = None) -> dict[str, Array]:
        """Simulate the loop by the state recurrence.

        Parameters
        ----------
        r : array_like, shape (K, n_r)
            Reference sequence.
        x0 : array_like, shape (n_states,), optional
            Initial state (default 0).

        Returns
        -------
        dict
            ``"y"`` (K, n_y), ``"u"`` (K, n_u), ``"du"`` (K, n_u), ``"x"`` (K + 1, n).

        Examples
        --------
        >>> G = DiscreteModel([[1.0]], [[1.0]], [[1.0]], [[0.0]], dt=1.0)
        >>> ClosedLoop.from_plant(G).simulate(np.ones((3, 1)))["y"][:, 0].tolist()
        [0.0, 1.0, 2.0]
        """
        R = np.asarray(r, dtype=float).reshape(-1, self.n_r)
        A, B, C, D = self.model.A, self.model.B, self.model.C, self.model.D
        x = np.zeros(self.n_states) if x0 is None else np.asarray(x0, float).reshape(-1)
        X = np.empty((R.shape[0] + 1, self.n_states))
        Y = np.empty((R.shape[0], self.model.n_outputs))
        for k in range(R.shape[0]):
            X[k] = x
            Y[k] = C @ x + D @ R[k]
            x = A @ x + B @ R[k]
        X[-1] = x
        ny, nu = self.n_y, self.n_u
        return {"y": Y[:, :ny], "u": Y[:, ny : ny + nu], "du": Y[:, ny + nu :], "x": X}

    def to_control(self) -> Any:
        """Return the closed loop as a python-control ``StateSpace``."""
        return self.model.to_control()

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`).

        ``model`` by its ``to_dict()``, the cache left out.
        """
        return dataclass_to_dict(self, skip=("_cache",))
