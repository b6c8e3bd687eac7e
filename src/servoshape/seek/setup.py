"""One seek set-up per plant: the loops and options every front end uses.

:func:`plant_seek_setup` turns a :class:`~servoshape.plants.Plant` (built in or
from a plant file) into the closed loops and the keyword arguments of
:func:`servoshape.seek.seek`.  The ``seek`` and ``seek-table`` commands, the
sweep's ``seek`` task kind, ``compare``, the studies and the report all call
it, so one question asked through any of them gets one answer.

Rules (stated once, here):

* **Loop.**  A plant with a baseline controller is seeked in closed loop at
  the controller period ``dt``: the plant input filter (notches) in series
  with the plant, lifted to ``dt`` with the controller output held when the
  plant input runs faster (the NSS 2x multirate), and the loop closed by the
  controller (eq. 1-9).  The free references are the plant's
  ``seek_defaults.references``.  A plant without a controller is seeked in
  open loop at the plant-input period ``input_dt``: the reference *is* the
  plant input.
* **Options.**  Each option comes from the explicit argument when one is
  given, else from the plant's :class:`~servoshape.plants.SeekDefaults`,
  else the optimiser's default; :attr:`PlantSeek.sources` records which.
* **Velocity limit** (open loop only, where the plant has a rigid body): the
  rigid-body velocity ``v[k] = Ka sum_{i<k} u_i`` (output units per sample)
  is an extra output bounded by ``v_max``.
* **Variants.**  ``variant`` selects the nominal model; ``robust=True`` adds
  every other variant as a constraint model (one reference for all).
"""

from __future__ import annotations

__all__ = ["PlantSeek", "plant_seek_setup"]

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ParameterError
from ..loops.closed import ClosedLoop
from ..lti import DiscreteModel

Array = np.ndarray

# the sparse fallback of PlantSeek.run: its search stops here (a 1e5-track boettcher2012
# seek needs M = 1713); the budget is a work count (simplex iterations over every LP of
# the search), never wall seconds, so the answer does not depend on the machine's load
_SPARSE_MAX_M = 5000
_SPARSE_WORK = 400_000  # the 1e5-track seek: 19k
# the size budget of the growth towards the horizon-free bound (sparse form)
_GROW_MAX_M = 5000

if TYPE_CHECKING:  # pragma: no cover
    from ..plants import Plant
    from .problem import SeekResult

_OPTIONS = (
    "u_max",
    "du_max",
    "r_max",
    "dr_max",
    "v_max",
    "settle_band",
    "horizon",
    "control_horizon",
    "references",
)


@dataclass(frozen=True)
class PlantSeek:
    """The resolved seek set-up of one plant (see the module docstring for the rules).

    Attributes
    ----------
    plant : str
        Plant name.
    loops : tuple of ClosedLoop
        Nominal loop first, then the other variants' loops (robust only).
    variants : tuple of int
        Plant variant of each loop.
    dt : float
        Sample period of the seek in s (``plant.dt`` closed loop, ``input_dt`` open loop).
    closed_loop : bool
        The plant's baseline controller closes the loop.
    options : dict
        Resolved options (``None``: no limit / automatic).
    sources : dict
        Option -> ``"argument"``, ``"plant"`` or ``"default"``.
    units : dict
        ``{"input": ..., "output": ...}`` of the plant.
    output_bounds : dict
        Extra bounded outputs passed to :func:`seek` (the velocity limit).
    """

    plant: str
    loops: tuple[ClosedLoop, ...]
    variants: tuple[int, ...]
    dt: float
    closed_loop: bool
    options: dict[str, Any]
    sources: dict[str, str]
    units: dict[str, str] = field(default_factory=dict)
    output_bounds: dict[str, Any] = field(default_factory=dict)

    @property
    def settle_band(self) -> float | None:
        """The settle band in force (output units), or ``None`` if none was given."""
        v = self.options.get("settle_band")
        return None if v is None else float(v)

    def band(self, settle_band: Any = None) -> float:
        """The settle band a design uses: ``settle_band``, else the set-up's (output units).

        Raises
        ------
        ParameterError
            Neither is given, or the band is not finite and > 0.
        """
        from .precheck import check_settle_band

        eps = self.settle_band if settle_band is None else settle_band
        if eps is None:
            msg = (
                f"settle_band: plant {self.plant!r} has no default settle band; pass "
                "settle_band (output units, > 0)"
            )
            raise ParameterError(msg)
        return check_settle_band(eps)

    def seek_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for :func:`servoshape.seek.seek` (limits, horizons, models)."""
        kw: dict[str, Any] = {
            k: self.options[k]
            for k in ("u_max", "du_max", "r_max", "dr_max", "horizon", "control_horizon")
        }
        if self.output_bounds:
            kw["output_bounds"] = dict(self.output_bounds)
        if len(self.loops) > 1:
            kw["models"] = list(self.loops[1:])
        return kw

    def run(self, target: Any, settle_band: Any = None, **kwargs: Any) -> SeekResult:
        """Run :func:`servoshape.seek.seek` with this set-up (``kwargs`` win).

        Examples
        --------
        >>> s = plant_seek_setup("boettcher2012")
        >>> s.run(10.0).k_star
        10
        """
        from .problem import seek

        eps = self.band(settle_band)
        kw = self.seek_kwargs()
        kw.update(kwargs)
        self._precheck(target, eps, kw, self._may_go_sparse(kwargs))
        if self._horizons_free(kwargs):
            # the plant's horizons are where a minimum-time seek starts, not a limit: M
            # grows until k* meets the bound that holds for every horizon
            kw.setdefault("grow_horizons", True)
        res = seek(self.loops[0], target, eps, **kw)
        if res.feasible or res.status != "infeasible" or not self._may_go_sparse(kwargs):
            return res
        return self._sparse(target, float(eps), res)

    def _precheck(self, target: Any, eps: Any, kw: dict[str, Any], sparse: bool) -> None:
        """Proofs before any LP: the band > 0 and the target within the reach of ``u_max``.

        The horizon cap is the longest any step of :meth:`run` may pose: the
        dense seek's, or the sparse fallback's (``M <= _SPARSE_MAX_M``, ``N <= 5 M``).
        """
        from .precheck import check_reach, check_settle_band
        from .problem import _MAX_N

        check_settle_band(eps)
        if kw.get("k_star") is not None or np.ndim(target) > 0:
            return
        horizon = kw.get("horizon")
        cap = max(_MAX_N, int(horizon or 0))
        if sparse:  # the fallback's horizons: M <= _SPARSE_MAX_M, N <= sparse_N(M) <= 5 M
            cap = max(cap, 5 * _SPARSE_MAX_M)
        for loop in self.loops:
            check_reach(loop, [target], eps, kw.get("u_max"), cap)

    def _horizons_free(self, kwargs: dict[str, Any]) -> bool:
        """Minimum time with no horizon given by the caller (the plant's are a start)."""
        if any(kwargs.get(k) is not None for k in ("horizon", "control_horizon", "k_star")):
            return False
        return "argument" not in (self.sources.get("horizon"), self.sources.get("control_horizon"))

    def _may_go_sparse(self, kwargs: dict[str, Any]) -> bool:
        """A minimum-time seek on the plant's own horizons, which the sparse LP can pose."""
        from .sparse import sparse_supported

        if not self._horizons_free(kwargs):
            return False
        if len(self.loops) > 1 or self.output_bounds or not self.closed_loop:
            return False
        return sparse_supported(self.loops[0], dict(self.options)) is None

    def _sparse(self, target: Any, eps: float, dense: SeekResult) -> SeekResult:
        """The seek on the sparse formulation (horizons grown with ``k*``), or ``dense`` if none.

        The plant's default horizons are sized for its usual seeks; a longer
        one is infeasible there only for want of samples, so it is posed on
        :func:`~servoshape.seek.sparse_seek`, whose horizons follow ``k*``
        (LP point: no minimum-energy QP).  The reference is simulated on the
        closed loop over the whole horizon before it is returned.
        """
        import dataclasses
        import time

        from ..metrics import settle_index
        from .problem import bound_window, k_star_bound, with_bound
        from .sparse import SparseSeek, sparse_at_k, sparse_N, sparse_seek

        t0 = time.perf_counter()
        loop = self.loops[0]
        sp = sparse_seek(
            loop,
            float(target),
            eps,
            u_max=self.options.get("u_max"),
            du_max=self.options.get("du_max"),
            max_control_horizon=_SPARSE_MAX_M,
            work_budget=_SPARSE_WORK,
        )
        if sp.k_star is None:
            if sp.evidence == "infeasible":
                note = (
                    f"; the sparse formulation proves no k* within M={sp.control_horizon} "
                    "either: pass --horizon and --control-horizon for a longer search"
                )
                return dataclasses.replace(dense, diagnosis=(dense.diagnosis or "") + note)
            # the search stopped at its horizon cap or work budget: nothing is proven
            # beyond the plant's default horizons, so the answer is "unknown"
            why = "work limit" if sp.iterations > _SPARSE_WORK else "horizon cap"
            note = (
                f"unknown ({why} reached): the plant's default horizons are too short and "
                "the sparse formulation found no k* within its limits (control horizons "
                f"grown to M={sp.control_horizon}, at most M={_SPARSE_MAX_M} and "
                f"{_SPARSE_WORK:,} simplex iterations, {sp.iterations:,} spent); pass "
                "--horizon and --control-horizon for a longer search"
            )
            return dataclasses.replace(
                dense, status="unknown", diagnosis=note, blocking=None, suggestion=None
            )
        # the bound for every horizon, then M grown (x1.5, deterministic size budget)
        # with one fixed-k design per M: k = the bound, minimal over every horizon once
        # feasible (the bound's proof), so no search and no per-M proof is spent
        u_lim, du_lim = self.options.get("u_max"), self.options.get("du_max")
        bound = k_star_bound(
            loop, float(target), eps, window=bound_window(sp.k_star), u_max=u_lim, du_max=du_lim
        )
        M2 = sp.control_horizon
        while sp.k_star > bound.k and M2 < _GROW_MAX_M:
            M2 = min(math.ceil(1.5 * M2), _GROW_MAX_M)
            rows, info = sparse_at_k(
                loop, [float(target)], [bound.k], eps, control_horizon=M2, u_max=u_lim,
                du_max=du_lim,
            )  # fmt: skip
            status, r = rows[0]
            if status == "feasible":  # "infeasible" / "unknown" at this M: the next M
                ev = "bottom" if bound.k == 0 else "proof"
                sp = SparseSeek(bound.k, r, True, ev, sparse_N(loop, M2), M2, info["lps"])
        k_sp = sp.k_star
        assert k_sp is not None  # only a found k* replaces sp
        N, M = sp.horizon, sp.control_horizon
        r_s = np.asarray(loop.residual(np.array([float(target)])), dtype=float).reshape(-1)
        R = np.asarray(sp.r, dtype=float).reshape(M, -1)
        sim = loop.simulate(np.vstack([R, np.tile(r_s, (N - M, 1))]))
        y, u, du = sim["y"][:, 0], sim["u"][:, 0], sim["du"][:, 0]
        settle = settle_index(y, float(target), eps)
        ok = settle is not None and settle <= k_sp
        for key, sig in (("u_max", u), ("du_max", du)):
            lim = self.options.get(key)
            if lim is not None:
                ok = ok and float(np.max(np.abs(sig))) <= float(np.max(lim)) * (1.0 + 1e-6)
        res = dataclasses.replace(
            dense,
            feasible=ok,
            k_star=sp.k_star,
            r=R,
            y=y,
            u=u,
            du=du,
            energy=math.nan,
            settle_samples=settle,
            status="feasible" if ok else "tail_violation",
            solver="highs(sparse)",
            solve_ms=dense.solve_ms + (time.perf_counter() - t0) * 1e3,
            active={},
            diagnosis=None if ok else "the sparse reference leaves the band when simulated",
            blocking=None if ok else "tail",
            suggestion=None if ok else "pass a longer horizon",
            horizon=N,
            control_horizon=M,
            model_y=y[None, :],
            model_u=u[None, :],
            model_du=du[None, :],
            model_settle=(settle,),
            worst_settle_samples=settle,
            verify_samples=N,
            r_hf=None,
            overshoot=None,
            formulation="sparse",
            r_final=r_s,
            k_star_minimal=None,
            minimal_for_horizon=sp.minimal if ok else None,
        )
        return with_bound(res, bound) if ok else res

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record of the set-up (what a result reports it was designed with)."""
        return {
            "plant": self.plant,
            "variants": list(self.variants),
            "dt": self.dt,
            "closed_loop": self.closed_loop,
            "options": dict(self.options),
            "sources": dict(self.sources),
            "units": dict(self.units),
        }


def _plant_model(plant: Plant, variant: int, closed_loop: bool) -> DiscreteModel:
    """The plant the seek sees: at ``dt`` in closed loop, at ``input_dt`` in open loop."""
    if closed_loop:
        return plant.loop_plant(variant)
    G = plant.discrete(variant)  # at input_dt, input delay included
    if plant.input_filter is not None:
        G = plant.input_filter.series(G)
    return G.select(outputs=[0]) if G.n_outputs > 1 else G


def _with_velocity(G: DiscreteModel, ka: float) -> tuple[DiscreteModel, Array]:
    """Append the rigid-body velocity state ``v(k+1) = v(k) + ka u(k)``; return its C row."""
    n = G.n_states
    A = np.block([[G.A, np.zeros((n, 1))], [np.zeros((1, n)), np.ones((1, 1))]])
    B = np.vstack([G.B, np.full((1, G.n_inputs), ka)])
    C = np.hstack([G.C, np.zeros((G.n_outputs, 1))])
    row = np.zeros(n + 1)
    row[-1] = 1.0
    return DiscreteModel(A, B, C, G.D, G.dt, G.inputs, G.outputs), row


def plant_seek_setup(
    plant: str | Plant,
    *,
    variant: int = 0,
    robust: bool = False,
    u_max: float | None = None,
    du_max: float | None = None,
    r_max: float | None = None,
    dr_max: float | None = None,
    v_max: float | None = None,
    settle_band: float | None = None,
    horizon: int | None = None,
    control_horizon: int | None = None,
    references: str | None = None,
) -> PlantSeek:
    """Build the seek set-up of ``plant``: its loops and options (arguments win).

    Parameters
    ----------
    plant : str or Plant
        A built-in plant name, a plant file path, or a :class:`Plant`.
    variant : int
        Nominal variant (``0``: the plant's nominal model).
    robust : bool
        Add every other variant as a constraint model.
    u_max, du_max, r_max, dr_max, v_max, settle_band, horizon, control_horizon
        Override the plant's :class:`~servoshape.plants.SeekDefaults`.
    references : {"r1", "r2", "both"}, optional
        Free references of a closed-loop seek (default: the plant's).

    Returns
    -------
    PlantSeek

    Examples
    --------
    >>> s = plant_seek_setup("boettcher2012", control_horizon=60)
    >>> s.options["control_horizon"], s.sources["control_horizon"], s.sources["horizon"]
    (60, 'argument', 'plant')
    """
    from ..plants import resolve_plant

    p = resolve_plant(plant) if isinstance(plant, str) else plant
    p.variant(variant)  # range check with a clear message
    sd = p.seek_defaults
    given = {
        "u_max": u_max,
        "du_max": du_max,
        "r_max": r_max,
        "dr_max": dr_max,
        "v_max": v_max,
        "settle_band": settle_band,
        "horizon": horizon,
        "control_horizon": control_horizon,
        "references": references,
    }
    options: dict[str, Any] = {}
    sources: dict[str, str] = {}
    for key in _OPTIONS:
        if given[key] is not None:
            options[key], sources[key] = given[key], "argument"
        elif getattr(sd, key) is not None:
            options[key], sources[key] = getattr(sd, key), "plant"
        else:
            options[key], sources[key] = None, "default"
    refs = options["references"]
    if refs not in ("r1", "r2", "both"):
        msg = f"references must be 'r1', 'r2' or 'both'; got {refs!r}"
        raise ParameterError(msg)
    closed = p.controller is not None
    order = [int(variant)]
    if robust:
        order += [i for i in range(p.n_variants) if i != int(variant)]
    dt = p.dt if closed else p.input_dt
    loops: list[ClosedLoop] = []
    bounds: dict[str, Any] = {}
    ka = None if closed else p.accel_gain()
    if not closed and options["v_max"] is not None and ka is None:
        msg = (
            f"v_max: plant {p.name!r} has no rigid-body mode, so its velocity cannot be "
            "bounded; drop v_max"
        )
        raise ParameterError(msg)
    for i in order:
        G = _plant_model(p, i, closed)
        label = f"{p.name} variant {i}"
        if closed:
            loops.append(ClosedLoop.from_plant(G, p.controller, references=refs, label=label))
            continue
        if options["v_max"] is not None and ka is not None:
            G, row = _with_velocity(G, ka)
            vm = float(options["v_max"])
            if i == order[0]:
                bounds["velocity"] = (row, -vm, vm)
        loops.append(ClosedLoop.from_plant(G, label=label))
    if not closed:
        sources["references"] = "open loop"
        options["references"] = "r2"
    return PlantSeek(
        plant=p.name,
        loops=tuple(loops),
        variants=tuple(order),
        dt=float(dt),
        closed_loop=closed,
        options=options,
        sources=sources,
        units=dict(p.units),
        output_bounds=bounds,
    )
