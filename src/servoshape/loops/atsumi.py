"""The ``atsumi2022`` dual-stage closed loop and the benchmark's own evaluation.

The benchmark (``Function_simulation.m`` and its Python port, see
:mod:`servoshape.plants.atsumi`) closes **two** feedback paths on the same
sampled head position ``y_d``:

* ``e = -y_d + d_RRO`` at ``Ts`` (no computation delay, controllers with
  direct feedthrough);
* VCM path ``u_cv = F_mv H C_dv e`` and PZT path ``u_cp = F_mp H C_dp e``: each
  controller output held (``H``) into its multirate filter at ``Ts/2``, whose
  output is held into the continuous actuator;
* ``y_c = P_cv (u_cv + d_f) + P_cp u_cp + d_p`` (rotational vibration ``d_f`` on
  the VCM input, fan-induced vibration ``d_p`` on the head position).

Closing only the VCM path (what a single-stage NSS loop does with the
plant's ``controller`` and ``input_filter``) is unstable: the VCM controller
is designed to work beside the PZT path.  :func:`dual_stage_loop` builds the
exact two-path loop at ``Ts``; :func:`evaluate_atsumi` reproduces the
benchmark's evaluation (3 sigma of the continuous head position ``y_c``,
simulated at ``Ts/20``, over 1 s after 0.1 s, and the PZT stroke
``max |y_cp|``) for the nine cases with the benchmark's own random streams.

Exact and fast.  The whole benchmark loop (RV filter, VCM and PZT at
``Ts/20``, multirate filters at ``Ts/2``, controllers at ``Ts``) is lifted to
``Ts``: its inputs are the twenty RV-noise samples of the period and the
measured-output disturbance ``d_p - d_RRO`` at the sample, its outputs the
head position (without ``d_p``) and the PZT displacement at all twenty fine
steps.  That stable closed loop is run in its own modal coordinates, one
first-order recursion per pole by :func:`scipy.signal.lfilter`; ``d_p`` is
filtered once.  (Superposing the open-loop VCM response to ``d_f`` instead
is not usable: the rigid body turns rounding in the commands into nm of
drift; the loop's own coordinates keep it corrected.)
"""

from __future__ import annotations

__all__ = [
    "AtsumiDisturbances",
    "AtsumiEvaluation",
    "addon_controller",
    "atsumi_disturbances",
    "dual_stage_loop",
    "evaluate_atsumi",
    "sampled_pes",
]

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla
from scipy.signal import lfilter

from .._io import dataclass_to_dict
from .._moved import renamed
from ..budget import check_bytes, check_samples
from ..errors import DimensionError, ParameterError
from ..lti import ContinuousModel, DiscreteModel, c2d, delay_line, lift, rate_ratio
from ..metrics import sigma3
from ..plants.atsumi import (
    CASE_ORDER,
    FAN_MODES,
    MULTIRATE,
    N_SECTORS,
    TRACK_PITCH,
    TS,
    atsumi_controllers,
    atsumi_pzt,
    atsumi_rro,
    atsumi_rv_model,
    atsumi_vcm,
)

Array = np.ndarray

FINE = 20  # Mr_p: fine (continuous-time) steps per Ts in the benchmark simulation
T_SIM = 1.1  # s
T_DISCARD = 0.1  # s
SOURCES = ("rv", "fan", "rro")


def _siso(name: str, model: DiscreteModel) -> None:
    if model.n_inputs != 1 or model.n_outputs != 1:
        msg = (
            f"{name} must be SISO (1 input, 1 output); got {model.n_inputs} inputs and "
            f"{model.n_outputs} outputs; pass the single-path controller or filter"
        )
        raise DimensionError(msg)


def dual_stage_loop(
    vcm: ContinuousModel,
    pzt: ContinuousModel,
    *,
    cd_vcm: DiscreteModel,
    cd_pzt: DiscreteModel,
    fm_vcm: DiscreteModel,
    fm_pzt: DiscreteModel,
) -> DiscreteModel:
    """Exact dual-stage (VCM + PZT) closed loop of the atsumi2022 benchmark at ``Ts``.

    ``e = -(y + d)`` with ``y = P_cv u_cv + P_cp u_cp`` sampled at ``Ts``;
    ``u_cv``, ``u_cp`` are the multirate filters' outputs (period
    ``fm.dt = Ts/r``) driven by the held controller outputs ``C_dv e`` and
    ``C_dp e``; the actuators are discretised exactly (ZOH) at ``Ts/r``.

    Parameters
    ----------
    vcm, pzt : ContinuousModel
        Actuator paths (command in, head position in m out), strictly proper.
    cd_vcm, cd_pzt : DiscreteModel
        Feedback controllers at ``Ts`` (error in m in, command out).
    fm_vcm, fm_pzt : DiscreteModel
        Multirate filters at ``Ts/r`` (both the same period).

    Returns
    -------
    DiscreteModel
        Period ``Ts``; input ``d`` (m, added to the measured position; ``d =
        d_p - d_RRO`` plus any VCM-input response); outputs ``u_vcm[j]``,
        ``u_pzt[j]`` (``j = 0..r-1``, the commands of the fast sub-steps),
        ``y`` (actuator position at the sample, without ``d``) and ``e``.

    Examples
    --------
    >>> from servoshape.plants.atsumi import atsumi_controllers, atsumi_pzt, atsumi_vcm
    >>> L = dual_stage_loop(atsumi_vcm(2), atsumi_pzt(2), **atsumi_controllers())
    >>> L.n_states, L.is_stable()
    (96, True)
    """
    for name, mdl in (("cd_vcm", cd_vcm), ("cd_pzt", cd_pzt), ("fm_vcm", fm_vcm)):
        _siso(name, mdl)
    _siso("fm_pzt", fm_pzt)
    ts = cd_vcm.dt
    h = fm_vcm.dt
    if not (math.isclose(cd_pzt.dt, ts, rel_tol=1e-9) and math.isclose(fm_pzt.dt, h, rel_tol=1e-9)):
        msg = (
            f"controllers must share one period and filters another; got cd_vcm {ts:g} s, "
            f"cd_pzt {cd_pzt.dt:g} s, fm_vcm {h:g} s, fm_pzt {fm_pzt.dt:g} s"
        )
        raise ParameterError(msg)
    r = rate_ratio(ts, h, names=("Ts (cd_vcm.dt)", "fm_vcm.dt"))
    for name, p in (("vcm", vcm), ("pzt", pzt)):
        if p.n_inputs != 1 or p.n_outputs != 1 or np.any(p.D != 0.0) or p.delay != 0.0:
            msg = (
                f"{name} must be a strictly proper SISO ContinuousModel without input delay; "
                f"got {p.n_inputs} inputs, {p.n_outputs} outputs, D = {p.D.ravel().tolist()}, "
                f"delay {p.delay:g} s"
            )
            raise ParameterError(msg)
    Pv, Pp = c2d(vcm, h), c2d(pzt, h)
    fv, fp = fm_vcm, fm_pzt
    # fast model at h: state [x_fv, x_fp, x_v, x_p], held inputs [ud_v, ud_p]
    A = sla.block_diag(fv.A, fp.A, Pv.A, Pp.A)
    nfv, nfp, nv = fv.n_states, fp.n_states, Pv.n_states
    iv, ip = nfv + nfp, nfv + nfp + nv
    A[iv:ip, :nfv] = Pv.B @ fv.C
    A[ip:, nfv : nfv + nfp] = Pp.B @ fp.C
    B = np.zeros((A.shape[0], 2))
    B[:nfv, :1] = fv.B
    B[nfv : nfv + nfp, 1:] = fp.B
    B[iv:ip, :1] = Pv.B @ fv.D
    B[ip:, 1:] = Pp.B @ fp.D
    n = A.shape[0]
    C = np.zeros((3, n))
    D = np.zeros((3, 2))
    C[0, iv:ip], C[0, ip:] = Pv.C[0], Pp.C[0]  # y
    C[1, :nfv], D[1, 0] = fv.C[0], fv.D[0, 0]  # u_vcm
    C[2, nfv : nfv + nfp], D[2, 1] = fp.C[0], fp.D[0, 0]  # u_pzt
    fast = DiscreteModel(A, B, C, D, h, ("ud_vcm", "ud_pzt"), ("y", "u_vcm", "u_pzt"))
    Lf = lift(fast, r, held=[0, 1], outputs="all")
    # lifted outputs: [y[j], u_vcm[j], u_pzt[j]] for j = 0..r-1
    Cy = Lf.C[:1]
    rows_v = [3 * j + 1 for j in range(r)]
    rows_p = [3 * j + 2 for j in range(r)]
    rows_u = rows_v + rows_p
    cv, cp = cd_vcm, cd_pzt
    Ac = sla.block_diag(cv.A, cp.A)
    Bc = np.vstack([cv.B, cp.B])
    Cc = sla.block_diag(cv.C, cp.C)
    Dc = np.vstack([cv.D, cp.D])
    nl, nc = Lf.n_states, Ac.shape[0]
    # e = -Cy xl - d ; u = Cc xc + Dc e ; xl+ = Al xl + Bl u ; xc+ = Ac xc + Bc e
    Acl = np.zeros((nl + nc, nl + nc))
    Acl[:nl, :nl] = Lf.A - Lf.B @ Dc @ Cy
    Acl[:nl, nl:] = Lf.B @ Cc
    Acl[nl:, :nl] = -Bc @ Cy
    Acl[nl:, nl:] = Ac
    Bcl = np.vstack([-Lf.B @ Dc, -Bc])
    Cl_u = Lf.C[rows_u]
    Dl_u = Lf.D[rows_u]
    Ccl = np.vstack(
        [
            np.hstack([Cl_u - Dl_u @ Dc @ Cy, Dl_u @ Cc]),
            np.hstack([Cy, np.zeros((1, nc))]),
            np.hstack([-Cy, np.zeros((1, nc))]),
        ]
    )
    Dcl = np.vstack([-Dl_u @ Dc, np.zeros((1, 1)), -np.ones((1, 1))])
    outs = (*(f"u_vcm[{j}]" for j in range(r)), *(f"u_pzt[{j}]" for j in range(r)), "y", "e")
    return DiscreteModel(Acl, Bcl, Ccl, Dcl, ts, ("d",), outs)


def addon_controller(
    controller: DiscreteModel, q: DiscreteModel, inverse: DiscreteModel, delay: int
) -> DiscreteModel:
    """Fold Chen's add-on (``Q``, ``z^-m P^-1``) into one controller acting on ``e``.

    ``u = C e - v``, ``v = Q (z^-m P^-1 y_m - z^-m u)`` with the measured
    position ``y_m = -e``; i.e. ``u = (C + z^-m Q P^-1 ... ) e`` realised in
    state space (states: ``C``, the inverse, the ``m``-sample delay of ``u``,
    ``Q``).  With ``P`` the path this controller drives, the loop sensitivity
    gets the factor ``1 - z^-m Q`` where the model is exact.

    Parameters
    ----------
    controller : DiscreteModel
        Baseline controller (error in, command out).
    q : DiscreteModel
        ``Q`` (e.g. ``QDesign.to_model()``), same period.
    inverse : DiscreteModel
        ``z^-m P^-1`` (e.g. ``stable_inverse(P, m).model``), input position.
    delay : int
        ``m >= 1`` (the delay in ``inverse``).

    Returns
    -------
    DiscreteModel
        SISO, ``controller.n_states + inverse.n_states + m + q.n_states`` states.

    Examples
    --------
    >>> one = DiscreteModel([[0.0]], [[0.0]], [[0.0]], [[1.0]], 1.0)
    >>> zero = DiscreteModel([[0.0]], [[0.0]], [[0.0]], [[0.0]], 1.0)
    >>> addon_controller(one, zero, one, 1).D  # Q = 0: the baseline
    array([[1.]])
    """
    m = int(delay)
    if m != delay or m < 1:
        msg = f"delay must be an integer >= 1 (samples); got {delay!r}"
        raise ParameterError(msg)
    for name, mdl in (("controller", controller), ("q", q), ("inverse", inverse)):
        _siso(name, mdl)
        if not math.isclose(mdl.dt, controller.dt, rel_tol=1e-9):
            msg = f"{name}.dt = {mdl.dt:g} s must equal controller.dt = {controller.dt:g} s"
            raise ParameterError(msg)
    dl = delay_line(1, m, controller.dt)
    blocks = (controller, inverse, dl, q)
    A = sla.block_diag(*[b.A for b in blocks])
    offs = np.cumsum([0, *[b.n_states for b in blocks]])
    sc, si, sd, sq = (slice(int(offs[i]), int(offs[i + 1])) for i in range(4))
    n = int(offs[-1])
    # every signal as (coefficients on the states, coefficient on e)
    c_x = np.zeros(n)
    c_x[sc] = controller.C[0]
    yh_x = np.zeros(n)
    yh_x[si] = inverse.C[0]
    yh_e = -float(inverse.D[0, 0])  # the inverse sees y_m = -e
    ud_x = np.zeros(n)
    ud_x[sd] = dl.C[0]  # u delayed m samples (no feedthrough, m >= 1)
    qi_x, qi_e = yh_x - ud_x, yh_e
    dq = float(q.D[0, 0])
    v_x = dq * qi_x
    v_x[sq] += q.C[0]
    u_x, u_e = c_x - v_x, float(controller.D[0, 0]) - dq * qi_e
    B = np.zeros((n, 1))
    B[sc, 0] = controller.B[:, 0]
    B[si, 0] = -inverse.B[:, 0]
    A[sd] += np.outer(dl.B[:, 0], u_x)
    B[sd, 0] = dl.B[:, 0] * u_e
    A[sq] += np.outer(q.B[:, 0], qi_x)
    B[sq, 0] = q.B[:, 0] * qi_e
    return DiscreteModel(A, B, u_x[None, :], np.array([[u_e]]), controller.dt, ("e",), ("u",))


@dataclass(frozen=True)
class AtsumiDisturbances:
    """The benchmark's disturbances on the fine grid ``Ts/20`` (and RRO at ``Ts``).

    Attributes
    ----------
    df : ndarray, shape (N,)
        Rotational vibration at the VCM input (controller units), fine grid.
    dp : ndarray, shape (N,)
        Fan-induced vibration at the head position (m), fine grid.
    rro : ndarray, shape (N_slow,)
        ``d_RRO`` (m) at the sample instants ``Ts``.
    dt : float
        Fine step ``Ts/20`` in s.
    w_rv : ndarray, shape (N,)
        The (scaled) white noise driving the RV filter, fine grid.
    """

    df: Array
    dp: Array
    rro: Array
    dt: float
    w_rv: Array

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`)."""
        return dataclass_to_dict(self)


def _noise(stream: int, n: int, seed: int | None = None) -> Array:
    """``rand - 0.5`` of MATLAB's ``rng(stream, 'twister')`` (numpy's legacy MT19937).

    With ``seed``, an independent realisation: ``RandomState([seed, stream])``.
    """
    rs = np.random.RandomState(stream if seed is None else [int(seed), stream])
    return rs.rand(n) - 0.5


def _strictly_proper(model: DiscreteModel) -> DiscreteModel:
    # Function_simulation.m uses only (A, B, C) of the discretised disturbance filters:
    # the output is C x[n] (the RV filter's direct feedthrough is dropped).
    return DiscreteModel(model.A, model.B, model.C, np.zeros_like(model.D), model.dt)


def atsumi_disturbances(
    t_sim: float = T_SIM, *, sources: dict[str, float] | None = None, seed: int | None = None
) -> AtsumiDisturbances:
    """Generate the benchmark's disturbances exactly as ``Function_simulation.m`` does.

    Uniform white noise ``rand - 0.5`` from ``rng(k, 'twister')`` (k = 1 for RV,
    2..14 for the fan modes) at ``Ts/20`` for ``round(t_sim/(Ts/20)) + 1``
    samples, through the ZOH-discretised filters (outputs ``C x[n]``); RRO one
    ``Data_RRO.txt`` value per sample ``Ts``, repeating every revolution.

    Parameters
    ----------
    t_sim : float
        Simulated time in s (benchmark: 1.1).
    sources : dict, optional
        Scale per source ``{"rv": ..., "fan": ..., "rro": ...}`` (default 1 each).
    seed : int, optional
        ``None`` (default): the benchmark's streams.  An integer ``>= 0``: an
        independent realisation of the same processes (for designing on other
        data than the evaluation's).

    Returns
    -------
    AtsumiDisturbances

    Examples
    --------
    >>> d = atsumi_disturbances(0.01)
    >>> d.df.shape, d.rro.shape
    ((10081,), (505,))
    """
    scale = _scales(sources)
    dt = TS / FINE
    n = check_samples("t_sim", round(float(t_sim) / dt) + 1, what="atsumi2022 fine-grid samples")
    if n < 2 * FINE:
        msg = f"t_sim must cover at least two samples Ts; got t_sim = {t_sim!r} s"
        raise ParameterError(msg)
    from ..sim import simulate

    rv = _strictly_proper(c2d(atsumi_rv_model(), dt))
    if seed is not None and (int(seed) != seed or seed < 0):
        msg = f"seed must be None (the benchmark's streams) or an integer >= 0; got {seed!r}"
        raise ParameterError(msg)
    w_rv = _noise(1, n, seed) * scale["rv"]
    df = simulate(rv, w_rv)[:, 0]
    fan = _fan_model()
    W = np.column_stack([_noise(k, n, seed) for k in range(2, 2 + len(FAN_MODES))])
    dp = simulate(_strictly_proper(c2d(fan, dt)), W)[:, 0] * scale["fan"]
    n_slow = (n + FINE - 1) // FINE
    rro = np.resize(atsumi_rro(), n_slow) * scale["rro"]
    return AtsumiDisturbances(df=df, dp=dp, rro=rro, dt=dt, w_rv=w_rv)


def _scales(sources: dict[str, float] | None) -> dict[str, float]:
    out = dict.fromkeys(SOURCES, 1.0)
    for k, v in (sources or {}).items():
        if k not in out:
            msg = f"sources keys must be among {list(SOURCES)}; got {k!r}"
            raise ParameterError(msg)
        out[k] = float(v)
    return out


def _fan_model() -> ContinuousModel:
    """The 13 fan modes ``g/(s^2 + 2 zeta w s + w^2)``, one noise input each, summed."""
    blocks, Bs, Cs = [], [], []
    for f, g, z in FAN_MODES:
        w = 2 * math.pi * f
        blocks.append(np.array([[0.0, w], [-w, -2 * z * w]]))
        Bs.append(np.array([[0.0], [g / w]]))
        Cs.append([1.0, 0.0])
    A = sla.block_diag(*blocks)
    B = sla.block_diag(*Bs)
    C = np.concatenate(Cs).reshape(1, -1)
    m = len(FAN_MODES)
    return ContinuousModel(
        A, B, C, np.zeros((1, m)), 0.0, tuple(f"w{i}" for i in range(m)), ("dp",)
    )


@dataclass(frozen=True)
class AtsumiEvaluation:
    """The benchmark's evaluation of a dual-stage controller over its cases.

    Attributes
    ----------
    cases : tuple of int
        Benchmark case numbers (1..9).
    three_sigma : ndarray, shape (n_cases,)
        3 sigma of the continuous head position ``y_c`` in % of track (NaN if unstable).
    pzt_stroke : ndarray, shape (n_cases,)
        ``max |y_cp|`` in m (NaN if unstable); the limit is 50 nm.
    stable : ndarray of bool, shape (n_cases,)
    max_pole_radius : ndarray, shape (n_cases,)
    t_sim, t_discard : float
        Simulated and discarded time in s.
    status : str
        ``"ok"``, or ``"unstable"`` if some case is unstable.
    diagnostics : dict
        ``n_states``, ``fine_dt``, ``n_window`` and ``pzt_limit`` (m).
    """

    cases: tuple[int, ...]
    three_sigma: Array
    pzt_stroke: Array
    stable: Array
    max_pole_radius: Array
    t_sim: float
    t_discard: float
    status: str = "ok"
    diagnostics: dict[str, Any] = field(default_factory=dict)

    sigma3 = renamed("sigma3", "three_sigma")
    worst_sigma3 = renamed("worst_sigma3", "worst_three_sigma")

    @property
    def worst_three_sigma(self) -> float:
        """Worst 3 sigma over the cases (%TP; inf if a case is unstable)."""
        return float(np.max(self.three_sigma)) if bool(np.all(self.stable)) else math.inf

    def summary(self) -> dict[str, Any]:
        """Per-case rows and the worst case, as plain JSON types (stroke in nm)."""
        limit = float(self.diagnostics.get("pzt_limit", 50e-9))
        rows = [
            {
                "case": c,
                "three_sigma_pct": float(self.three_sigma[i]),
                "pzt_stroke_nm": float(self.pzt_stroke[i] * 1e9),
                "stable": bool(self.stable[i]),
                "max_pole_radius": float(self.max_pole_radius[i]),
            }
            for i, c in enumerate(self.cases)
        ]
        ok = bool(np.all(self.stable))
        i = int(np.argmax(self.three_sigma)) if ok else -1
        return {
            "worst": {
                "case": self.cases[i] if ok else None,
                "three_sigma_pct": self.worst_three_sigma if ok else None,
                "pzt_stroke_nm": float(np.max(self.pzt_stroke) * 1e9) if ok else None,
            },
            "all_stable": ok,
            "pzt_within_limit": ok and bool(np.all(self.pzt_stroke < limit)),
            "pzt_limit_nm": limit * 1e9,
            "t_sim": self.t_sim,
            "t_discard": self.t_discard,
            "status": self.status,
            "cases": rows,
        }

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`)."""
        return dataclass_to_dict(self)


def _discrete_parts(vcm: ContinuousModel, pzt: ContinuousModel, dt: float) -> DiscreteModel:
    """Fine-step actuators and RV filter: inputs ``[u_vcm, u_pzt, w_rv]``, outputs ``[y, y_pzt]``.

    ``x_rv+ = A x_rv + B w``, ``d_f = C x_rv`` (no feedthrough, as the benchmark),
    ``x_v+ = A_v x_v + B_v (u_vcm + d_f)``, ``x_p+ = A_p x_p + B_p u_pzt``;
    ``y = C_v x_v + C_p x_p`` (the head position without ``d_p``).
    """
    rv = c2d(atsumi_rv_model(), dt)
    Pv, Pp = c2d(vcm, dt), c2d(pzt, dt)
    nr, nv = rv.n_states, Pv.n_states
    A = sla.block_diag(rv.A, Pv.A, Pp.A)
    A[nr : nr + nv, :nr] = Pv.B @ rv.C
    B = np.zeros((A.shape[0], 3))
    B[nr : nr + nv, 0:1] = Pv.B
    B[nr + nv :, 1:2] = Pp.B
    B[:nr, 2:3] = rv.B
    C = np.zeros((2, A.shape[0]))
    C[0, nr : nr + nv] = Pv.C[0]
    C[0, nr + nv :] = Pp.C[0]
    C[1, nr + nv :] = Pp.C[0]
    names = ("u_vcm", "u_pzt", "w")
    return DiscreteModel(A, B, C, np.zeros((2, 3)), dt, names, ("y", "yp"))


@dataclass(frozen=True)
class _Lifted:
    """The full loop lifted to ``Ts``: ``X+ = A X + Bw W + Bd d``, ``Y = C X + Dw W + Dd d``.

    ``W``: the ``FINE`` noise samples of one period; ``d``: measured-output
    disturbance at the sample; ``Y``: ``y`` at the ``FINE`` fine steps, then ``y_pzt``.
    """

    A: Array
    Bw: Array
    Bd: Array
    C: Array
    Dw: Array
    Dd: Array


def _lifted_loop(
    vcm: ContinuousModel, pzt: ContinuousModel, ctl: dict[str, DiscreteModel]
) -> _Lifted:
    fv, fp = ctl["fm_vcm"], ctl["fm_pzt"]
    r = round(TS / fv.dt)
    sub = FINE // r
    G = _discrete_parts(vcm, pzt, TS / FINE)
    G1 = lift(G, sub, held=[0, 1], outputs="all")  # at Ts/r; inputs [u_v, u_p, w[0..sub-1]]
    nfv, nfp = fv.n_states, fp.n_states
    nw = sub
    # Ts/r model: states [x_fv, x_fp, x_1]; inputs [ud_v, ud_p, w[0..sub-1]]
    A = sla.block_diag(fv.A, fp.A, G1.A)
    A[nfv + nfp :, :nfv] = G1.B[:, :1] @ fv.C
    A[nfv + nfp :, nfv : nfv + nfp] = G1.B[:, 1:2] @ fp.C
    B = np.zeros((A.shape[0], 2 + nw))
    B[:nfv, :1] = fv.B
    B[nfv : nfv + nfp, 1:2] = fp.B
    B[nfv + nfp :, :1] = G1.B[:, :1] @ fv.D
    B[nfv + nfp :, 1:2] = G1.B[:, 1:2] @ fp.D
    B[nfv + nfp :, 2:] = G1.B[:, 2:]
    C = np.hstack([G1.D[:, :1] @ fv.C, G1.D[:, 1:2] @ fp.C, G1.C])
    D = np.hstack([G1.D[:, :1] @ fv.D, G1.D[:, 1:2] @ fp.D, G1.D[:, 2:]])
    M = DiscreteModel(A, B, C, D, fv.dt)
    L = lift(M, r, held=[0, 1], outputs="all")  # at Ts; inputs [ud_v, ud_p, w[0..FINE-1]]
    # output order of L: slow sub-step j2, then fast sub-step j1, then (y, yp)
    rows_y = [2 * (sub * j2 + j1) for j2 in range(r) for j1 in range(sub)]
    order = np.array(rows_y + [i + 1 for i in rows_y])
    Cl, Dl = L.C[order], L.D[order]
    if np.any(Dl[0, :2] != 0.0):
        msg = "the sampled position has a direct feedthrough from the commands; not well posed"
        raise ParameterError(msg)
    cv, cp = ctl["cd_vcm"], ctl["cd_pzt"]
    Ac = sla.block_diag(cv.A, cp.A)
    Bc = np.vstack([cv.B, cp.B])
    Cc = sla.block_diag(cv.C, cp.C)
    Dc = np.vstack([cv.D, cp.D])
    nl, nc = L.n_states, Ac.shape[0]
    Cy, Dyw = Cl[:1], Dl[:1, 2:]
    Bu, Bw = L.B[:, :2], L.B[:, 2:]
    # e = -(Cy xl + Dyw W + d); u = Cc xc + Dc e
    Acl = np.zeros((nl + nc, nl + nc))
    Acl[:nl, :nl] = L.A - Bu @ Dc @ Cy
    Acl[:nl, nl:] = Bu @ Cc
    Acl[nl:, :nl] = -Bc @ Cy
    Acl[nl:, nl:] = Ac
    Bw_cl = np.vstack([Bw - Bu @ Dc @ Dyw, -Bc @ Dyw])
    Bd_cl = np.vstack([-Bu @ Dc, -Bc])
    Du = Dl[:, :2]
    C_cl = np.hstack([Cl - Du @ Dc @ Cy, Du @ Cc])
    Dw_cl = Dl[:, 2:] - Du @ Dc @ Dyw
    Dd_cl = -Du @ Dc
    return _Lifted(Acl, Bw_cl, Bd_cl[:, 0], C_cl, Dw_cl, Dd_cl[:, 0])


_MAX_COND = 1e9  # largest accepted eigenvector condition number for the modal run


def _run_lifted(
    lp: _Lifted, W: Array, d: Array, dp: Array, fine_start: int, n_win: int
) -> tuple[float, float]:
    """Simulate one lifted loop; 3 sigma of ``y_c`` (m) and max ``|y_pzt|`` in the window."""
    Y = _simulate_lifted(lp, W, d)
    yc = (Y[:, :FINE] + dp).reshape(-1)[fine_start : fine_start + n_win]
    yp = Y[:, FINE:].reshape(-1)[fine_start : fine_start + n_win]
    # the benchmark's 3*std(yc) (MATLAB std: ddof = 1), the one 3 sigma
    return sigma3(yc), float(np.max(np.abs(yp)))


def _simulate_lifted(lp: _Lifted, W: Array, d: Array) -> Array:
    """The lifted loop's outputs per period, shape (K, 2 FINE): ``y`` then ``y_pzt`` fine steps.

    Exact: the stable closed loop is run in its own (modal) coordinates, one
    first-order recursion per pole by :func:`scipy.signal.lfilter` (no
    open-loop superposition, so the rigid body cannot drift); an ill
    conditioned eigenbasis falls back to a plain state recursion.
    """
    K = W.shape[0]
    n = lp.A.shape[0]
    check_bytes("t_sim", 16.0 * K * n, what="atsumi2022 modal state record")
    G = np.column_stack([lp.Bw, lp.Bd])
    U = np.column_stack([W, d])
    lam, V = np.linalg.eig(lp.A)
    if np.linalg.cond(V, 1) < _MAX_COND:
        # one recursion per real pole and per complex pair (the conjugate is implied)
        keep = np.flatnonzero(lam.imag >= 0.0)
        weight = np.where(lam[keep].imag > 0.0, 2.0, 1.0)
        Z = np.linalg.solve(V, G)[keep] @ U.T  # modal drive, (n_keep, K)
        for row, z in enumerate(lam[keep]):
            Z[row] = lfilter([0.0, 1.0], [1.0, -z], Z[row])
        Y = (Z.T @ ((lp.C @ V)[:, keep] * weight).T).real
    else:  # pragma: no cover - the benchmark loops are well conditioned
        X = np.empty((K, n))
        x = np.zeros(n)
        drive = U @ G.T
        for k in range(K):
            X[k] = x
            x = lp.A @ x + drive[k]
        Y = X @ lp.C.T
    Y += W @ lp.Dw.T + d[:, None] * lp.Dd[None, :]
    return np.asarray(Y)


def _window(t_sim: float, t_discard: float) -> tuple[float, float]:
    """``(t_sim, t_discard)`` as floats, checked: ``0 <= t_discard < t_sim`` (s)."""
    ts_, td = float(t_sim), float(t_discard)
    if not 0.0 <= td < ts_:
        msg = f"t_discard must lie in [0, t_sim) = [0, {ts_:g}) s; got {td!r}"
        raise ParameterError(msg)
    return ts_, td


def _period_streams(dist: AtsumiDisturbances) -> tuple[Array, Array, Array]:
    """The streams per period ``Ts``: RV noise and ``d_p`` at the ``FINE`` steps, shape
    (K, FINE) each, and the measured-output disturbance ``d_p - d_RRO`` at the sample (K,)."""
    k_slow = dist.rro.size
    pad = k_slow * FINE - dist.df.size
    W = np.concatenate([dist.w_rv, np.zeros(pad)]).reshape(k_slow, FINE)
    dpf = np.concatenate([dist.dp, np.zeros(pad)]).reshape(k_slow, FINE)
    return W, dpf, dpf[:, 0] - dist.rro


def evaluate_atsumi(
    plant: Any = None,
    *,
    cases: Sequence[int] | None = None,
    cd_vcm: DiscreteModel | None = None,
    cd_pzt: DiscreteModel | None = None,
    fm_vcm: DiscreteModel | None = None,
    fm_pzt: DiscreteModel | None = None,
    t_sim: float = T_SIM,
    t_discard: float = T_DISCARD,
    sources: dict[str, float] | None = None,
    seed: int | None = None,
) -> AtsumiEvaluation:
    """Run the atsumi2022 benchmark evaluation of a dual-stage controller.

    Simulates the exact loop (see the module docstring) at ``Ts/20`` for
    ``t_sim`` with the benchmark's random streams, drops the samples before
    ``t_discard`` (the sample whose benchmark time ``Tsc (n - 1)`` first
    reaches it, as ``Function_simulation.m``) and keeps ``(t_sim -
    t_discard)/Tsc`` samples; reports ``3 std(y_c)/Tp * 100`` and ``max
    |y_cp|`` per case.

    Parameters
    ----------
    plant : Plant, optional
        ``get_plant("atsumi2022")`` (default).
    cases : sequence of int, optional
        Benchmark case numbers, default 1..9.
    cd_vcm, cd_pzt, fm_vcm, fm_pzt : DiscreteModel, optional
        Controllers (at ``Ts``) and multirate filters (at ``Ts/2``); default the
        benchmark's examples.
    t_sim, t_discard : float
        Simulated and discarded time in s (benchmark 1.1 and 0.1).
    sources : dict, optional
        Disturbance scales ``{"rv", "fan", "rro"}`` (default all 1).
    seed : int, optional
        Another noise realisation (see :func:`atsumi_disturbances`); default the
        benchmark's streams.

    Returns
    -------
    AtsumiEvaluation

    Examples
    --------
    >>> r = evaluate_atsumi(cases=[2], t_sim=0.06, t_discard=0.01)
    >>> 8.0 < float(r.three_sigma[0]) < 20.0, bool(r.stable[0])
    (True, True)
    """
    from ..plants import get_plant

    p = get_plant("atsumi2022") if plant is None else plant
    ctrl = atsumi_controllers()
    stage2 = p.dual_stage
    ctl = {
        "cd_vcm": cd_vcm if cd_vcm is not None else p.controller or ctrl["cd_vcm"],
        "cd_pzt": cd_pzt
        if cd_pzt is not None
        else (stage2.controller if stage2 is not None else ctrl["cd_pzt"]),
        "fm_vcm": fm_vcm if fm_vcm is not None else p.input_filter or ctrl["fm_vcm"],
        "fm_pzt": fm_pzt
        if fm_pzt is not None
        else (stage2.input_filter if stage2 is not None else None) or ctrl["fm_pzt"],
    }
    numbers = tuple(int(c) for c in (range(1, 10) if cases is None else cases))
    order = tuple(p.extras.get("case_numbers", CASE_ORDER))
    for c in numbers:
        if c not in order:
            msg = f"cases must be benchmark case numbers among {sorted(order)}; got {c!r}"
            raise ParameterError(msg)
    ts_, td = _window(t_sim, t_discard)
    dist = atsumi_disturbances(ts_, sources=sources, seed=seed)
    n = dist.df.size
    dt = dist.dt
    t = dt * (np.arange(n) - 1.0)  # the benchmark's time stamps t[n] = Tsc (n - 1)
    start = int(np.argmax(t >= td))
    n_win = round((ts_ - td) / dt)
    if start + n_win > n or n_win < 2:
        n_win = n - start
    r = round(TS / ctl["fm_vcm"].dt)
    if FINE % r:
        msg = f"the multirate factor Ts/fm.dt = {r} must divide {FINE} (the fine grid Ts/{FINE})"
        raise ParameterError(msg)
    variants_v = p.variants
    variants_p = stage2.variants if stage2 is not None else None
    stable = np.zeros(len(numbers), dtype=bool)
    radius = np.zeros(len(numbers))
    loops: list[_Lifted] = []
    n_states = 0
    for i, c in enumerate(numbers):
        j = order.index(c)
        vcm = variants_v[j] if variants_v else atsumi_vcm(c)
        pzt = variants_p[j] if variants_p else atsumi_pzt(c)
        L = dual_stage_loop(vcm, pzt, **ctl)
        n_states = L.n_states
        radius[i] = float(np.max(np.abs(L.poles())))
        stable[i] = radius[i] < 1.0
        if stable[i]:
            loops.append(_lifted_loop(vcm, pzt, ctl))
    W, dpf, d = _period_streams(dist)
    sig = np.full(len(numbers), np.nan)
    stroke = np.full(len(numbers), np.nan)
    it = iter(loops)
    for idx in np.flatnonzero(stable):
        s3, mx = _run_lifted(next(it), W, d, dpf, start, n_win)
        sig[idx] = s3 / TRACK_PITCH * 100.0
        stroke[idx] = mx
    return AtsumiEvaluation(
        cases=numbers,
        three_sigma=sig,
        pzt_stroke=stroke,
        stable=stable,
        max_pole_radius=radius,
        t_sim=ts_,
        t_discard=td,
        status="ok" if bool(np.all(stable)) else "unstable",
        diagnostics={
            "n_states": n_states,
            "fine_dt": dt,
            "n_window": n_win,
            "window_start": start,
            "pzt_limit": float(p.limits.get("pzt_stroke", 50e-9)),
            "sectors": N_SECTORS,
            "multirate": MULTIRATE,
        },
    )


def sampled_pes(
    case: int = 2,
    *,
    t_sim: float = T_SIM,
    t_discard: float = T_DISCARD,
    seed: int | None = None,
) -> Array:
    """The PES ``e = -(y_d + d_p) + d_RRO`` at ``Ts`` of one case with the example controllers (m).

    The same exact lifted loop and streams as :func:`evaluate_atsumi`; the
    samples before ``t_discard`` are dropped.  Its spectrum is the baseline
    PES spectrum a ``Q`` design weights (every disturbance reaches the PES
    through ``S``).

    Parameters
    ----------
    case : int
        Benchmark case number (1..9).
    t_sim, t_discard : float
        Simulated and discarded time in s.
    seed : int, optional
        Another noise realisation (see :func:`atsumi_disturbances`).

    Returns
    -------
    numpy.ndarray
        Shape (K,), one value per ``Ts`` after ``t_discard``.

    Examples
    --------
    >>> e = sampled_pes(2, t_sim=0.03, t_discard=0.01)
    >>> e.shape, bool(np.std(e) > 0.0)
    ((1009,), True)
    """
    if case not in CASE_ORDER:
        msg = f"case must be a benchmark case number among {sorted(CASE_ORDER)}; got {case!r}"
        raise ParameterError(msg)
    ts_, td = _window(t_sim, t_discard)
    ctl = atsumi_controllers()
    dist = atsumi_disturbances(ts_, seed=seed)
    W, _dpf, d = _period_streams(dist)
    Y = _simulate_lifted(_lifted_loop(atsumi_vcm(case), atsumi_pzt(case), ctl), W, d)
    return np.asarray(-(Y[:, 0] + d))[round(td / TS) :]
