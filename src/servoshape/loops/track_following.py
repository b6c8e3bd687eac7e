"""NSS-type closed loops on the simulation engine: the multirate benchmark loop and its evaluation.

:func:`nss_closed_loop` builds the NSS benchmark loop exactly at the
controller period ``dt``: controller output held (ZOH) into the input filter
at ``dt/r``, plant discretised exactly at ``dt/r`` with its fractional input
delay, loop gain on the plant input (``gain*(u + force)``), force
disturbance free per fast step, ``PES = y + d`` sampled at ``dt`` and
``e = -PES``; the fast part is lifted with :func:`servoshape.lti.lift`.
:func:`simulate_closed_loop` runs it for a plant's cases with the engine of
:mod:`servoshape.sim`, and :func:`evaluate_track_following` is the NSS
``evperf.m`` evaluation (disturbances from :mod:`servoshape.disturbances`,
figures from :mod:`servoshape.metrics`).

Layering: ``sim`` (engine) <- ``disturbances`` <- ``track_following``; the
engine imports neither.
"""

from __future__ import annotations

__all__ = [
    "ClosedLoopResult",
    "TrackFollowingResult",
    "closed_loop_cases",
    "evaluate_track_following",
    "nss_closed_loop",
    "simulate_closed_loop",
]

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._io import dataclass_to_dict
from .._moved import renamed
from ..disturbances import nss_disturbances
from ..errors import DimensionError, ParameterError, UnstableError, check_finite
from ..lti import ContinuousModel, DiscreteModel, c2d, lift, rate_ratio
from ..metrics import pes_metrics
from ..sim import simulate, uses_fallback

Array = np.ndarray


# --------------------------------------------------------------------------- closed loop


def nss_closed_loop(
    plant: ContinuousModel,
    controller: DiscreteModel,
    *,
    input_filter: DiscreteModel | None = None,
    loop_gain: float = 1.0,
    input_dt: float | None = None,
) -> DiscreteModel:
    """Exact closed loop of an NSS-type multirate servo at the controller period.

    Structure: ``e = -(y + d)``; controller ``C`` at ``dt``; its output held
    over ``r = dt / input_dt`` fast steps into the input filter (at
    ``input_dt``); plant input ``loop_gain*(v + f)`` with the force
    disturbance ``f`` free per fast step; plant discretised exactly at
    ``input_dt`` with its input delay; ``y`` sampled at the slow instants.

    Parameters
    ----------
    plant : ContinuousModel
        SISO plant (input delay included), e.g. current A -> position track.
    controller : DiscreteModel
        SISO controller at ``dt`` (error in, command out).
    input_filter : DiscreteModel, optional
        SISO filter at ``input_dt`` between controller and plant (notches).
    loop_gain : float
        Multiplier on the plant input.
    input_dt : float, optional
        Plant-input period in s (default: the filter's ``dt``, else ``controller.dt``).

    Returns
    -------
    DiscreteModel
        Period ``controller.dt``; inputs ``("d", "f[0]", ..., "f[r-1]")``
        (PES-side disturbance in output units, force per fast step in input
        units); outputs ``("pes", "y", "u")``.

    Examples
    --------
    >>> from servoshape.plants import get_plant
    >>> p = get_plant("nss-v1")
    >>> L = nss_closed_loop(p.nominal, p.controller, input_filter=p.input_filter)
    >>> L.n_states, L.inputs, L.is_stable()
    (25, ('d', 'f[0]', 'f[1]'), True)
    """
    dt = controller.dt
    if input_dt is None:
        input_dt = input_filter.dt if input_filter is not None else dt
    r = rate_ratio(dt, input_dt, names=("controller.dt", "input_dt"))
    if controller.n_inputs != 1 or controller.n_outputs != 1 or plant.n_inputs != 1:
        msg = (
            "nss_closed_loop handles SISO loops: controller and plant need 1 input and 1 "
            f"output; got controller {controller.n_inputs}x{controller.n_outputs}, "
            f"plant {plant.n_inputs} inputs"
        )
        raise DimensionError(msg)
    if input_filter is not None and abs(input_filter.dt - input_dt) > 1e-12 * input_dt:
        msg = f"input_filter.dt = {input_filter.dt:g} s must equal input_dt = {input_dt:g} s"
        raise ParameterError(msg)
    g = float(loop_gain)
    P = c2d(plant, input_dt)
    Pc = P.select(outputs=[0])
    if input_filter is None:
        An, Bn, Cn, Dn = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.eye(1)
    else:
        An, Bn, Cn, Dn = input_filter.A, input_filter.B, input_filter.C, input_filter.D
    nn, npl = An.shape[0], Pc.n_states
    # fast model: state [xn; xp], inputs [u, f], output y
    Af = np.block([[An, np.zeros((nn, npl))], [g * Pc.B @ Cn, Pc.A]])
    Bf = np.block([[Bn, np.zeros((nn, 1))], [g * Pc.B @ Dn, g * Pc.B]])
    Cf = np.hstack([g * Pc.D @ Cn, Pc.C])
    Df = np.hstack([g * Pc.D @ Dn, g * Pc.D])
    fast = DiscreteModel(Af, Bf, Cf, Df, input_dt, ("u", "f"), ("y",))
    L = lift(fast, r, held=[0], outputs="first")
    Cg, Dgu, Dgf = L.C, L.D[:, :1], L.D[:, 1:]
    Ac, Bc, Cc, Dc = controller.A, controller.B, controller.C, controller.D
    alg = 1.0 + float(Dc[0, 0] * Dgu[0, 0])
    if abs(alg) < 1e-12:
        msg = "the loop has an algebraic loop with 1 + D_c D_p = 0; it is not well posed"
        raise UnstableError(msg)
    # u = (Cc xc - Dc (Cg xg + Dgf f + d)) / alg
    ng, nc = L.n_states, controller.n_states
    Ku_x = np.hstack([-Dc @ Cg, Cc]) / alg  # (1, ng+nc)
    Ku_d = -Dc / alg  # (1, 1)
    Ku_f = -Dc @ Dgf / alg  # (1, r)
    Bu, Bfl = L.B[:, :1], L.B[:, 1:]
    A = np.zeros((ng + nc, ng + nc))
    A[:ng, :ng] = L.A
    A[:ng] += Bu @ Ku_x
    # e = -(y + d), y = Cg xg + Dgu u + Dgf f
    Ky_x = np.hstack([Cg, np.zeros((1, nc))]) + Dgu @ Ku_x
    Ky_d = Dgu @ Ku_d
    Ky_f = Dgf + Dgu @ Ku_f
    A[ng:, ng:] = Ac
    A[ng:] += -Bc @ Ky_x
    Bd = np.vstack([Bu @ Ku_d, -Bc @ (Ky_d + 1.0)])
    Bff = np.vstack([Bfl + Bu @ Ku_f, -Bc @ Ky_f])
    Bcl = np.hstack([Bd, Bff])
    Ccl = np.vstack([Ky_x, Ky_x, Ku_x])
    Dcl = np.vstack(
        [np.hstack([Ky_d + 1.0, Ky_f]), np.hstack([Ky_d, Ky_f]), np.hstack([Ku_d, Ku_f])]
    )
    names = ("d", *(f"f[{j}]" for j in range(r)))
    return DiscreteModel(A, Bcl, Ccl, Dcl, dt, names, ("pes", "y", "u"))


@dataclass(frozen=True)
class ClosedLoopResult:
    """Closed-loop simulation of several (variant, loop gain) cases.

    Attributes
    ----------
    pes : ndarray, shape (n_cases, N)
        Position error signal (output units, e.g. track) at ``dt``.
    u : ndarray or None, shape (n_cases, N)
        Controller output (input units) when requested.
    cases : tuple of (int, float)
        ``(variant, loop_gain)`` per row.
    stable : ndarray of bool, shape (n_cases,)
    max_pole_radius : ndarray, shape (n_cases,)
        Largest closed-loop pole modulus.
    dt : float
        Sample period in s.
    status : str
        ``"ok"``.
    diagnostics : dict
        ``n_states``, ``fallback`` (cases simulated by the slow path).
    """

    pes: Array
    u: Array | None
    cases: tuple[tuple[int, float], ...]
    stable: Array
    max_pole_radius: Array
    dt: float
    status: str = "ok"
    diagnostics: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`)."""
        return dataclass_to_dict(self)


def closed_loop_cases(
    plant: Any,
    *,
    cases: Sequence[tuple[int, float]] | None = None,
    controller: DiscreteModel | None = None,
    input_filter: DiscreteModel | None = None,
) -> list[DiscreteModel]:
    """Exact closed-loop models (see :func:`nss_closed_loop`) for a plant's cases.

    Parameters
    ----------
    plant : Plant
        A registered plant (e.g. ``get_plant("nss-v1")``).
    cases : sequence of (variant, loop_gain), optional
        Default: ``plant.cases()`` (all variants x loop gains).
    controller, input_filter : DiscreteModel, optional
        Default: the plant's baseline controller and input filter.

    Returns
    -------
    list of DiscreteModel

    Raises
    ------
    UnstableError
        If a closed loop has a pole on or outside the unit circle (names the case).

    Examples
    --------
    >>> from servoshape.plants import get_plant
    >>> len(closed_loop_cases(get_plant("nss-v1")))
    30
    """
    ctrl = controller if controller is not None else plant.controller
    filt = input_filter if input_filter is not None else plant.input_filter
    if ctrl is None:
        msg = f"plant {plant.name!r} has no baseline controller; pass controller=..."
        raise ParameterError(msg)
    cs = list(plant.cases() if cases is None else cases)
    out = []
    for v, gain in cs:
        L = nss_closed_loop(
            plant.variant(v), ctrl, input_filter=filt, loop_gain=gain, input_dt=plant.input_dt
        )
        rad = float(np.max(np.abs(L.poles())))
        if rad >= 1.0:
            label = plant.variant_labels[v] if v < len(plant.variant_labels) else str(v)
            msg = (
                f"closed loop of plant {plant.name!r} variant {v} ({label}) with loop gain "
                f"{gain:g} is unstable: largest pole modulus {rad:.6f} >= 1; redesign the "
                "controller or drop the case"
            )
            raise UnstableError(msg)
        out.append(L)
    return out


def simulate_closed_loop(
    plant: Any,
    d: Any,
    force: Any,
    *,
    cases: Sequence[tuple[int, float]] | None = None,
    controller: DiscreteModel | None = None,
    input_filter: DiscreteModel | None = None,
    with_u: bool = False,
) -> ClosedLoopResult:
    """Simulate a plant's closed loop for every case with given disturbances.

    Parameters
    ----------
    plant : Plant
        E.g. ``get_plant("nss-v1")``.
    d : array_like, shape (N,)
        Disturbance added to the measured output (sensor + flutter + RRO), track.
    force : array_like, shape (N * r,) or (N, r)
        Force disturbance at the plant-input period (``r = plant.multirate``), A.
    cases : sequence of (variant, loop_gain), optional
        Default: all of ``plant.cases()``.
    controller, input_filter : DiscreteModel, optional
        Default: the plant's baseline.
    with_u : bool
        Also return the controller output.

    Returns
    -------
    ClosedLoopResult

    Examples
    --------
    >>> from servoshape.plants import get_plant
    >>> p = get_plant("nss-v1")
    >>> res = simulate_closed_loop(p, np.ones(2000), np.zeros(4000), cases=[(0, 1.0)])
    >>> round(float(res.pes[0, -1]), 6)  # integral action removes a constant offset
    0.0
    """
    dd = check_finite("d", d).reshape(-1)
    r = plant.multirate
    ff = check_finite("force", force)
    if ff.ndim == 1:
        if ff.size != dd.size * r:
            msg = (
                f"force must have N*{r} = {dd.size * r} samples at the plant-input period "
                f"(N = {dd.size} PES samples); got {ff.size}"
            )
            raise DimensionError(msg)
        ff = ff.reshape(dd.size, r)
    if ff.shape != (dd.size, r):
        msg = f"force must have shape ({dd.size}, {r}) or ({dd.size * r},); got {ff.shape}"
        raise DimensionError(msg)
    cs = list(plant.cases() if cases is None else cases)
    models = closed_loop_cases(plant, cases=cs, controller=controller, input_filter=input_filter)
    U = np.column_stack([dd, ff])
    outs = [0, 2] if with_u else [0]
    pes, uu, fb = [], [], []
    for L in models:
        Ls = L.select(outputs=outs)
        fb.append(uses_fallback(Ls))
        Y = simulate(Ls, U)
        pes.append(Y[:, 0])
        if with_u:
            uu.append(Y[:, 1])
    rad = np.array([float(np.max(np.abs(L.poles()))) for L in models])
    return ClosedLoopResult(
        pes=np.array(pes),
        u=np.array(uu) if with_u else None,
        cases=tuple((int(v), float(g)) for v, g in cs),
        stable=rad < 1.0,
        max_pole_radius=rad,
        dt=plant.dt,
        diagnostics={"n_states": models[0].n_states, "fallback": int(sum(fb))},
    )


@dataclass(frozen=True)
class TrackFollowingResult:
    """NSS track-following evaluation over a plant's cases (figures in %TP).

    Attributes
    ----------
    cases : tuple of (int, float)
        ``(variant, loop_gain)`` per row.
    nrpe_three_sigma, rpe_pp, pes_three_sigma : ndarray, shape (n_cases,)
    stable : ndarray of bool, shape (n_cases,)
    revolutions : int
    seed : int or None
    status : str
    diagnostics : dict
        ``max_pole_radius`` per case, ``fallback`` count.
    """

    cases: tuple[tuple[int, float], ...]
    nrpe_three_sigma: Array
    rpe_pp: Array
    pes_three_sigma: Array
    stable: Array
    revolutions: int
    seed: int | None
    status: str = "ok"
    diagnostics: dict[str, Any] = field(default_factory=dict)

    nrpe_3sigma = renamed("nrpe_3sigma", "nrpe_three_sigma")
    pes_3sigma = renamed("pes_3sigma", "pes_three_sigma")

    def summary(self) -> dict[str, Any]:
        """Nominal figures, 30-case mean/worst and one row per case (plain JSON types)."""
        rows = [
            {
                "variant": v,
                "loop_gain": g,
                "nrpe_three_sigma_pct": float(self.nrpe_three_sigma[i]),
                "rpe_pp_pct": float(self.rpe_pp[i]),
                "pes_three_sigma_pct": float(self.pes_three_sigma[i]),
                "stable": bool(self.stable[i]),
            }
            for i, (v, g) in enumerate(self.cases)
        ]
        return {
            "nrpe_three_sigma_pct": float(self.nrpe_three_sigma[0]),
            "rpe_pp_pct": float(self.rpe_pp[0]),
            "pes_three_sigma_pct": float(self.pes_three_sigma[0]),
            "mean": {
                "nrpe_three_sigma_pct": float(np.mean(self.nrpe_three_sigma)),
                "rpe_pp_pct": float(np.mean(self.rpe_pp)),
            },
            "worst": {
                "nrpe_three_sigma_pct": float(np.max(self.nrpe_three_sigma)),
                "rpe_pp_pct": float(np.max(self.rpe_pp)),
            },
            "revolutions": self.revolutions,
            "seed": self.seed,
            "cases": rows,
        }

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`)."""
        return dataclass_to_dict(self)


def evaluate_track_following(
    plant: Any,
    *,
    revolutions: int = 50,
    seed: int | None = None,
    cases: Sequence[tuple[int, float]] | None = None,
    controller: DiscreteModel | None = None,
    input_filter: DiscreteModel | None = None,
    sources: dict[str, float] | None = None,
) -> TrackFollowingResult:
    """Run the NSS track-following evaluation (``evperf.m``) on every case.

    Parameters
    ----------
    plant : Plant
        ``get_plant("nss-v1")`` (or another plant with NSS-type extras).
    revolutions : int
        Revolutions simulated (220 samples each; the benchmark uses 1000).
    seed : int, optional
        Disturbance seed (see :func:`servoshape.disturbances.nss_disturbances`).
    cases : sequence of (variant, loop_gain), optional
        Default: all of ``plant.cases()``; the first case is reported as nominal.
    controller, input_filter : DiscreteModel, optional
        Default: the plant's baseline (PID + notches).
    sources : dict, optional
        Scale factors per disturbance source, e.g. ``{"rro": 0.0}``.

    Returns
    -------
    TrackFollowingResult

    Examples
    --------
    >>> from servoshape.plants import get_plant
    >>> r = evaluate_track_following(get_plant("nss-v1"), revolutions=20, cases=[(0, 1.0)])
    >>> 6.0 < float(r.nrpe_three_sigma[0]) < 11.0
    True
    """
    n_rev = int(revolutions)
    if n_rev < 3:
        msg = f"revolutions must be an integer >= 3; got {revolutions}"
        raise ParameterError(msg)
    sectors = plant.track_following.sectors
    n = n_rev * sectors
    dist = nss_disturbances(n, seed=seed, dt=plant.dt, multirate=plant.multirate, sectors=sectors)
    if sources:
        dist = dist.scaled(**sources)
    res = simulate_closed_loop(
        plant,
        dist.output,
        dist.force,
        cases=cases,
        controller=controller,
        input_filter=input_filter,
    )
    discard = plant.track_following.discard_s
    ms = [pes_metrics(row, dt=plant.dt, sectors=sectors, discard=discard) for row in res.pes]
    return TrackFollowingResult(
        cases=res.cases,
        nrpe_three_sigma=np.array([m.nrpe_three_sigma for m in ms]),
        rpe_pp=np.array([m.rpe_pp for m in ms]),
        pes_three_sigma=np.array([m.pes_three_sigma for m in ms]),
        stable=res.stable,
        revolutions=n_rev,
        seed=seed,
        diagnostics={
            "max_pole_radius": res.max_pole_radius.tolist(),
            "fallback": res.diagnostics["fallback"],
        },
    )
