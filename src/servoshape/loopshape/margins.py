"""Margins (GM, PM, DM, peaks of ``|S|``, ``|T|``) of an add-on loop, before and after Q."""

from __future__ import annotations

__all__ = ["LoopshapeAnalysis", "Margins", "analyse_addon", "analyse_baseline", "loop_margins"]

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import scipy.linalg as sla

from ..errors import DimensionError, ParameterError
from ..loops.addon import AddOnLoop, InverseModel, assemble_loop
from ..lti import DiscreteModel
from .loop import RobustCheck, robust_stability
from .qdesign import QDesign, _json_float

if TYPE_CHECKING:  # pragma: no cover - typing only
    from ..loops.nss import BaselineLoop

Array = np.ndarray


@dataclass(frozen=True)
class Margins:
    """Classical margins and sensitivity peaks of one loop (the loop broken at the plant input).

    With ``Q`` the loop of Fig. 2 is the feedback ``u = -C_eff y`` with
    ``C_eff = (C + Q z^-m P_hat^-1)/(1 - z^-m Q)``, so the open loop is
    ``L = P C_eff`` and ``S = 1/(1 + L)`` is eq. (2).  Margins are read on
    ``(0, fs/2]``; a rigid-body or integrating loop (``|L| -> inf`` at DC)
    is handled like any other.

    Parameters
    ----------
    gain_margin_db : float
        Smallest gain *increase* that destabilises: ``-20 log10 |L|`` at the
        phase crossovers with ``|L| < 1`` (dB; ``inf`` if none).
    gain_margin_hz : float
        Where (Hz; NaN if none).
    gain_margin_low_db : float
        Smallest gain *decrease* that destabilises (conditionally stable
        loops): ``20 log10 |L|`` at phase crossovers with ``|L| > 1``
        (dB; ``inf`` if none).
    phase_margin_deg : float
        ``180 + arg L`` at the gain crossovers, smallest (deg; ``inf`` if none).
    crossover_hz : float
        The gain crossover of that phase margin (Hz; NaN if none).
    delay_margin_s : float
        Extra loop delay that destabilises: smallest ``PM_i / w_i`` over the
        gain crossovers (s; ``inf`` if none).
    delay_margin_samples : float
        The same in samples of ``dt``.
    peak_s_db, peak_s_hz, peak_t_db, peak_t_hz : float
        ``max |S|`` and ``max |T|`` (dB) and where (Hz).
    stable : bool
        All closed-loop poles inside the unit circle.
    """

    gain_margin_db: float
    gain_margin_hz: float
    gain_margin_low_db: float
    phase_margin_deg: float
    crossover_hz: float
    delay_margin_s: float
    delay_margin_samples: float
    peak_s_db: float
    peak_s_hz: float
    peak_t_db: float
    peak_t_hz: float
    stable: bool

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (``inf``/NaN as ``None``)."""
        return {k: _json_float(v) for k, v in dataclasses.asdict(self).items()}


def _siso_evaluator(model: DiscreteModel) -> Any:
    """``f -> H(e^{j 2 pi f dt})`` of input 0 / output 0, reduced once.

    Diagonalised when the eigenvectors are well conditioned; otherwise
    ``(zI - T) x = Z^H B`` (complex Schur form) is solved by back substitution for all points at
    once (unitary reduction: stable for defective ``A`` such as delay lines).
    """
    A, B, C, D = model.A, model.B[:, :1], model.C[:1], complex(model.D[0, 0])
    dt = model.dt
    n = A.shape[0]
    if n == 0:
        return lambda f: np.full(np.shape(f), D, complex)
    lam, V = np.linalg.eig(A)
    if np.linalg.cond(V) < 1e8:  # diagonalisable and well conditioned: one sum per point
        wv = (C @ V)[0] * np.linalg.solve(V, B)[:, 0]

        def ev_diag(f: Array) -> Array:
            z = np.exp(2j * np.pi * np.atleast_1d(np.asarray(f, float)) * dt)
            return np.asarray((1.0 / (z[:, None] - lam[None, :])) @ wv + D)

        return ev_diag
    T, Z = sla.schur(A.astype(complex), output="complex")
    cz = (C @ Z)[0]
    bz = (Z.conj().T @ B)[:, 0]
    diag = np.diag(T)

    def ev(f: Array) -> Array:
        z = np.exp(2j * np.pi * np.atleast_1d(np.asarray(f, float)) * dt)
        X = np.empty((n, z.size), complex)
        for i in range(n - 1, -1, -1):
            acc = bz[i] + T[i, i + 1 :] @ X[i + 1 :] if i < n - 1 else np.full(z.size, bz[i])
            X[i] = acc / (z - diag[i])
        return np.asarray(cz @ X + D)

    return ev


def _open_loop_fn(loop: AddOnLoop, cache: dict[int, Any] | None = None) -> Any:
    """``f -> L(f)`` with ``L = P (C + Q z^-m P_hat^-1)/(1 - z^-m Q)`` (loop broken at u).

    ``cache`` (keyed by ``id`` of the models) shares the evaluators of the
    controller and the inverse between loops on several plants.
    """
    memo: dict[int, Any] = {} if cache is None else cache

    def get(model: DiscreteModel) -> Any:
        key = id(model)
        if key not in memo:
            ev = _siso_evaluator(model)
            grid: dict[bytes, Array] = {}

            def shared(f: Array) -> Array:
                fa = np.atleast_1d(np.asarray(f, float))
                if fa.size < 64:  # bisection steps: evaluate
                    return np.asarray(ev(fa))
                k = fa.tobytes()
                if k not in grid:  # the common grid: evaluate once for all loops
                    grid[k] = np.asarray(ev(fa))
                return grid[k]

            memo[key] = (model, shared)
        return memo[key][1]

    P = _siso_evaluator(loop.plant)
    Cf = get(loop.controller)
    if loop.q is None or loop.inverse is None:
        return lambda f: P(f) * Cf(f)
    q, M = loop.q, get(loop.inverse.model)
    dt, m = loop.plant.dt, loop.q.delay

    def full(f: Array) -> Array:
        zi = np.exp(-2j * np.pi * np.asarray(f) * dt)
        Q = q._q_zi(zi)
        return np.asarray(P(f) * (Cf(f) + Q * M(f)) / (1.0 - zi**m * Q))

    return full


def _bisect(fun: Any, lo: Array, hi: Array, its: int = 32) -> Array:
    """Vectorised bisection of sign changes of ``fun`` on the brackets ``[lo, hi]``."""
    lo, hi = np.array(lo, float), np.array(hi, float)
    glo = fun(lo) > 0
    for _ in range(its):
        mid = 0.5 * (lo + hi)
        gm = fun(mid) > 0
        same = gm == glo
        lo = np.where(same, mid, lo)
        hi = np.where(same, hi, mid)
    return np.asarray(0.5 * (lo + hi))


def loop_margins(
    loop: AddOnLoop, *, n_freq: int = 6000, _cache: dict[int, Any] | None = None
) -> Margins:
    """Gain, phase and delay margins and the peaks of ``|S|``, ``|T|`` of an add-on loop.

    Parameters
    ----------
    loop : AddOnLoop
        The loop (with or without ``Q``).
    n_freq : int
        Grid points (half log-spaced from ``1e-5 fs``, half linear) on
        which crossings are located before they are refined by bisection.

    Returns
    -------
    Margins

    Examples
    --------
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> mg = loop_margins(assemble_loop(P, C))
    >>> mg.stable, round(mg.phase_margin_deg, 1) > 30
    (True, True)
    """
    fs = 1.0 / loop.plant.dt
    n = max(int(n_freq) // 2, 16)
    f = np.unique(
        np.concatenate([np.geomspace(1e-5 * fs, fs / 2, n), np.linspace(0, fs / 2, n)[1:]])
    )
    Lf = _open_loop_fn(loop, _cache)
    L = Lf(f)
    S = 1.0 / (1.0 + L)
    T = L / (1.0 + L)
    iS, iT = int(np.argmax(np.abs(S))), int(np.argmax(np.abs(T)))
    # gain crossovers: sign changes of log|L|; phase lag to -1 there: phi in [0, 360)
    pm, fc, dm = math.inf, math.nan, math.inf
    lgv = np.log(np.abs(L))
    idx = np.nonzero(np.sign(lgv[:-1]) != np.sign(lgv[1:]))[0]
    if idx.size:
        fx = _bisect(lambda x: np.log(np.abs(Lf(x))), f[idx], f[idx + 1])
        lag = (np.degrees(np.angle(Lf(fx))) + 180.0) % 360.0
        signed = np.where(lag <= 180.0, lag, lag - 360.0)  # a lead margin is negative
        j = int(np.argmin(np.abs(signed)))
        pm, fc = float(signed[j]), float(fx[j])
        dm = float(np.min(np.radians(lag) / (2 * np.pi * fx)))
    # phase crossovers: L crosses the negative real axis
    gm, fgm, gml = math.inf, math.nan, math.inf
    imv = L.imag
    idx = np.nonzero(
        (np.sign(imv[:-1]) != np.sign(imv[1:])) & ((L[:-1].real < 0) | (L[1:].real < 0))
    )[0]
    if idx.size:
        fx = _bisect(lambda x: Lf(x).imag, f[idx], f[idx + 1])
        Lx = Lf(fx)
        neg = Lx.real < 0
        mag = 20 * np.log10(np.abs(Lx[neg]))
        fneg = fx[neg]
        up = mag < 0
        if np.any(up):
            j = int(np.argmax(mag[up]))
            gm, fgm = float(-mag[up][j]), float(fneg[up][j])
        if np.any(~up):
            gml = float(np.min(mag[~up]))
    return Margins(
        gain_margin_db=gm,
        gain_margin_hz=fgm,
        gain_margin_low_db=gml,
        phase_margin_deg=pm,
        crossover_hz=fc,
        delay_margin_s=dm,
        delay_margin_samples=dm * fs,
        peak_s_db=float(20 * np.log10(np.abs(S[iS]))),
        peak_s_hz=float(f[iS]),
        peak_t_db=float(20 * np.log10(np.abs(T[iT]))),
        peak_t_hz=float(f[iT]),
        stable=loop.is_stable(),
    )


@dataclass(frozen=True)
class LoopshapeAnalysis:
    """A ``Q`` design analysed on a baseline loop and its plant cases, before and after ``Q``.

    Parameters
    ----------
    q : QDesign
        The design.
    labels : tuple of str
        One label per case (the first is the nominal plant).
    before, after : tuple of Margins
        Margins of the baseline loop and of the loop with ``Q``, per case.
    robust : RobustCheck
        Closed-loop poles and the small-gain measure of the loop with ``Q``
        on the cases.
    waterbed : dict
        :meth:`AddOnLoop.waterbed` of the nominal loop with ``Q``.
    loop : AddOnLoop
        The nominal loop with ``Q``.
    """

    q: QDesign
    labels: tuple[str, ...]
    before: tuple[Margins, ...]
    after: tuple[Margins, ...]
    robust: RobustCheck
    waterbed: dict[str, Any]
    loop: AddOnLoop = field(repr=False, compare=False)

    def plot(self, ax: Any = None, n: int = 3000) -> Any:
        """Plot the nominal ``|S|`` without and with ``Q`` in dB (matplotlib imported here)."""
        import matplotlib.pyplot as plt

        if ax is None:
            _fig, ax = plt.subplots(figsize=(7, 3.5))
        fs = 1.0 / self.loop.plant.dt
        f = np.linspace(1.0, fs / 2, n)
        base = AddOnLoop(self.loop.plant, self.loop.controller)
        for lp, lab in ((base, "baseline S_o"), (self.loop, "with Q")):
            ax.plot(f, 20 * np.log10(np.maximum(np.abs(lp.sensitivity(f)), 1e-300)), label=lab)
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel("|S| (dB)")
        ax.grid(True, alpha=0.3)
        ax.legend()
        return ax

    @property
    def stable(self) -> bool:
        """Nominal loop with ``Q`` stable."""
        return bool(self.after[0].stable)

    @property
    def robust_all_variants(self) -> bool:
        """Every case stable with ``Q``."""
        return self.robust.all_stable

    def worst(self, which: Literal["before", "after"] = "after") -> dict[str, float]:
        """Worst margins over the cases (smallest GM, PM, DM; largest peaks)."""
        rows = self.before if which == "before" else self.after
        return {
            "gain_margin_db": min(r.gain_margin_db for r in rows),
            "phase_margin_deg": min((r.phase_margin_deg for r in rows), key=abs),
            "delay_margin_samples": min(r.delay_margin_samples for r in rows),
            "peak_s_db": max(r.peak_s_db for r in rows),
            "peak_t_db": max(r.peak_t_db for r in rows),
        }

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form: per case ``before``/``after`` margins, worst values, robustness."""
        return {
            "stable": self.stable,
            "robust_all_variants": self.robust_all_variants,
            "cases": [
                {"label": lab, "before": b.to_dict(), "after": a.to_dict()}
                for lab, b, a in zip(self.labels, self.before, self.after, strict=True)
            ],
            "worst_before": {k: _json_float(v) for k, v in self.worst("before").items()},
            "worst_after": {k: _json_float(v) for k, v in self.worst("after").items()},
            "max_pole_radius": self.robust.max_pole_radius.tolist(),
            "max_delta_t": self.robust.max_delta_t.tolist(),
            "waterbed": {
                k: (_json_float(v) if isinstance(v, float) else v) for k, v in self.waterbed.items()
            },
        }


def analyse_addon(
    plant: DiscreteModel,
    controller: DiscreteModel,
    q: QDesign,
    inverse: InverseModel,
    cases: Sequence[DiscreteModel],
    labels: Sequence[str],
    *,
    n_freq: int = 6000,
) -> LoopshapeAnalysis:
    """Margins before and after ``Q`` on the nominal plant and every case, plus robustness.

    Parameters
    ----------
    plant : DiscreteModel
        Nominal plant (input 0 control, output 0 measurement).
    controller : DiscreteModel
        Baseline controller.
    q : QDesign
        The design (``q.fs`` = plant rate).
    inverse : InverseModel
        ``z^-m P_hat^-1`` with ``m = q.delay``.
    cases : sequence of DiscreteModel
        True plants to analyse besides the nominal one, shape (n,).
    labels : sequence of str
        One label per case.
    n_freq : int
        Frequency grid of :func:`loop_margins`.

    Returns
    -------
    LoopshapeAnalysis
        Cases in the order nominal, then ``cases``.

    Examples
    --------
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> from servoshape.loopshape import design_q, stable_inverse
    >>> q = design_q([100.0], 0.9, 1, 1000.0, gain=0.5)
    >>> an = analyse_addon(P, C, q, stable_inverse(P, 1), [P.scale_output(1.2)], ["+20 %"])
    >>> an.labels, an.stable, an.robust_all_variants
    (('nominal', '+20 %'), True, True)
    """
    labs = ("nominal", *labels)
    if len(labs) != len(cases) + 1:
        msg = f"labels: expected {len(cases)} labels (one per case), got {len(labels)}"
        raise DimensionError(msg)
    nominal = assemble_loop(plant, controller, q, inverse)
    before, after = [], []
    cache: dict[int, Any] = {}
    for Pv in (plant, *cases):
        before.append(loop_margins(AddOnLoop(Pv, controller), n_freq=n_freq, _cache=cache))
        after.append(
            loop_margins(AddOnLoop(Pv, controller, q, inverse), n_freq=n_freq, _cache=cache)
        )
    rc = robust_stability(nominal, list(cases), list(labels))
    return LoopshapeAnalysis(q, labs, tuple(before), tuple(after), rc, nominal.waterbed(), nominal)


def analyse_baseline(base: BaselineLoop, q: QDesign) -> LoopshapeAnalysis:
    """Margins before/after ``q`` on a baseline loop's nominal plant and every case.

    Parameters
    ----------
    base : servoshape.loops.nss.BaselineLoop
        From :func:`servoshape.loops.nss.baseline_loop` (``nss-v1`` or a plant file
        with a controller).
    q : QDesign
        Designed at the loop's sample rate.

    Raises
    ------
    ParameterError
        If ``q`` was designed for another sample rate.

    Examples
    --------
    >>> from servoshape.loops.nss import baseline_loop
    >>> from servoshape.loopshape import design_q
    >>> base = baseline_loop("nss-v1")
    >>> an = analyse_baseline(base, design_q([3000.0], 0.993, 3, base.fs, gain=0.5))
    >>> len(an.labels), an.stable
    (31, True)
    """
    if abs(q.fs - base.fs) > 1e-6 * base.fs:
        msg = f"--fs {q.fs:g}: plant {base.name} runs at {base.fs:g} Hz; pass --fs {base.fs:g}"
        raise ParameterError(msg)
    return analyse_addon(
        base.plant, base.controller, q, base.inverse(q.delay), base.cases, base.case_labels
    )
