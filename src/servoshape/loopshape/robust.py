"""Q robust to plant variants: the best robustly stable member of a structured family.

Beyond the paper: :func:`design_q_robust` ranks a :class:`RobustFamily` by
the predicted nominal PES variance (:func:`predict_pes_variance`) and returns
the first candidate whose loop keeps every variant stable.
"""

from __future__ import annotations

__all__ = ["RobustDesign", "RobustFamily", "design_q_robust", "predict_pes_variance"]

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import signal

from .._io import dataclass_to_dict
from ..errors import DimensionError, InfeasibleError, ParameterError, check_finite
from ..loops.addon import AddOnLoop, InverseModel
from ..lti import DiscreteModel
from .kernel import PESModel, check_delay, check_psd, fixed_part
from .qdesign import QDesign, design_q

Array = np.ndarray

_SCREEN_TOL = 1e-6  # pole-radius slack of the direct-form screen in design_q_robust


@dataclass(frozen=True)
class RobustFamily:
    """The structured family of ``Q`` designs searched by :func:`design_q_robust`.

    Every candidate is ``design_q(bands, alpha, m, fs, b0=B_0, bandpass=eta,
    gain=k)`` with the fixed zeros of the paper's Table 1 combined as in
    Sec. 3.2.1,

        B_0 = (1 + rho z^-1)^n1 (1 - z^-1)^n2 prod_j (1 - 2 beta_j cos(w_j) z^-1 + beta_j^2 z^-2),

    where the last product (zeros ``beta_j e^{+-j w_j}``) is one of the
    ``notches`` options, placed on the uncertain resonance regions of the
    plant variants so that ``|Q|`` is small where ``P_hat^-1 P - 1`` is large.
    The family is the Cartesian product of the tuples below (``rho`` is
    dropped when ``n1 = 0``).

    Parameters
    ----------
    alphas : tuple of float
        Pole radii ``alpha`` of ``A(alpha z^-1)``, each in (0, 1).
    gains : tuple of float
        Gains ``k``, each in (0, 1].
    rhos : tuple of float
        ``rho`` of ``(1 + rho z^-1)``, each in (0, 1] (Table 1: [0.5, 1]).
    n1 : tuple of int
        Powers of ``(1 + rho z^-1)`` (high-frequency zeros), each >= 0.
    n2 : tuple of int
        Powers of ``(1 - z^-1)`` (low-frequency zeros), each >= 0.
    notches : tuple of tuple of (float, float)
        Options for the resonance zeros: each option is a tuple of
        ``(freq_hz, beta)`` pairs (``()``: none).
    etas : tuple of float or None
        IIR band-pass depths ``eta`` (Sec. 3.2.2); ``None``: no band-pass.

    Examples
    --------
    >>> fam = RobustFamily(alphas=(0.945,), gains=(0.8,), rhos=(0.7,), n1=(0, 1), n2=(0,))
    >>> [b0 for b0, _a, _e, _k in fam.candidates()]
    ['1', '1+0.7z^-1']
    >>> fam.size
    2
    """

    alphas: tuple[float, ...] = (0.93, 0.945, 0.96)
    gains: tuple[float, ...] = (0.5, 0.6, 0.7, 0.8, 0.9)
    rhos: tuple[float, ...] = (0.5, 0.7, 0.9, 1.0)
    n1: tuple[int, ...] = (0, 1, 2)
    n2: tuple[int, ...] = (0, 1)
    notches: tuple[tuple[tuple[float, float], ...], ...] = ((),)
    etas: tuple[float | None, ...] = (None,)

    def b0_specs(self) -> list[str]:
        """The distinct ``B_0`` specifications (:func:`parse_b0` syntax), in family order."""
        specs: list[str] = []
        for n1 in self.n1:
            for rho in self.rhos if n1 else (None,):
                for n2 in self.n2:
                    for notch in self.notches:
                        parts = []
                        if n1 and rho is not None:
                            fac = f"1+{_fmt(rho)}z^-1" if rho != 1.0 else "1+z^-1"
                            parts.append(f"({fac})^{n1}" if n1 > 1 else fac)
                        if n2:
                            parts.append(f"(1-z^-1)^{n2}" if n2 > 1 else "1-z^-1")
                        parts += [f"notch:{_fmt(fp)}:{_fmt(bt)}" for fp, bt in notch]
                        spec = "*".join(parts) if parts else "1"
                        if spec not in specs:
                            specs.append(spec)
        return specs

    def candidates(self) -> list[tuple[str, float, float | None, float]]:
        """All ``(b0 spec, alpha, eta, k)`` tuples, in a fixed order."""
        return [
            (b0, float(a), None if e is None else float(e), float(k))
            for b0 in self.b0_specs()
            for a in self.alphas
            for e in self.etas
            for k in self.gains
        ]

    @property
    def size(self) -> int:
        """Number of candidates."""
        return len(self.candidates())

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`)."""
        return dataclass_to_dict(self)


def _fmt(x: float) -> str:
    return f"{float(x):g}"


@dataclass(frozen=True)
class RobustDesign:
    """Result of :func:`design_q_robust`: the best robustly stable ``Q`` of a family.

    Parameters
    ----------
    q : QDesign
        The winning design.
    b0 : str
        Its fixed zeros (:func:`parse_b0` syntax).
    label : str
        A one-line description (structure, ``alpha``, ``eta``, ``k``).
    predicted_variance : float
        Predicted nominal PES variance ``sum |S/S_o|^2 Phi_o`` (units of the
        baseline spectrum).
    baseline_variance : float
        The baseline PES variance ``mean(Phi_o)``.
    pole_radius : numpy.ndarray
        Largest closed-loop pole modulus per plant case, shape (n,).
    nominal_pole_radius : float
        Largest closed-loop pole modulus with the nominal plant.
    labels : tuple of str
        One label per plant case.
    margin : float
        Required stability margin: every radius ``<= 1 - margin``.
    n_candidates : int
        Size of the family.
    n_checked : int
        Candidates whose poles were examined (best-first, up to the winner).
    n_pole_evaluations : int
        Closed-loop eigenvalue problems solved.
    rejected : tuple of (str, float, str)
        Better-ranked candidates that failed: ``(label, predicted 3 sigma,
        first failing case)``, in ranking order.
    """

    q: QDesign
    b0: str
    label: str
    predicted_variance: float
    baseline_variance: float
    pole_radius: Array
    nominal_pole_radius: float
    labels: tuple[str, ...]
    margin: float
    n_candidates: int
    n_checked: int
    n_pole_evaluations: int
    rejected: tuple[tuple[str, float, str], ...] = ()

    @property
    def predicted_three_sigma(self) -> float:
        """``3 sqrt(predicted_variance)``."""
        return 3.0 * math.sqrt(self.predicted_variance)

    @property
    def predicted_reduction_pct(self) -> float:
        """Predicted 3-sigma reduction against the baseline (%)."""
        return 100.0 * (1.0 - math.sqrt(self.predicted_variance / self.baseline_variance))

    @property
    def worst_pole_radius(self) -> float:
        """Largest closed-loop pole modulus over all cases (and the nominal plant)."""
        return float(max(np.max(self.pole_radius), self.nominal_pole_radius))

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON summary."""
        return {
            "label": self.label,
            "b0": self.b0,
            "alpha": list(self.q.alpha),
            "eta": self.q.eta,
            "gain": self.q.gain,
            "predicted_three_sigma": self.predicted_three_sigma,
            "predicted_reduction_pct": self.predicted_reduction_pct,
            "worst_pole_radius": self.worst_pole_radius,
            "margin": self.margin,
            "n_candidates": self.n_candidates,
            "n_checked": self.n_checked,
            "n_pole_evaluations": self.n_pole_evaluations,
            "q": self.q.to_dict(),
        }


def _max_radius_with_q(fixed: Array, qss: tuple[Array, Array, Array, float]) -> float:
    """Largest closed-loop pole modulus of the fixed part ``[[A, B], [C, D]]`` closed by ``Q``."""
    n = fixed.shape[0] - 1
    Ag, Bg, Cg, Dg = fixed[:n, :n], fixed[:n, n:], fixed[n:, :n], float(fixed[n, n])
    Aq, Bq, Cq, Dq = qss
    s = 1.0 / (1.0 - Dq * Dg)
    top = np.hstack([Ag + s * Dq * (Bg @ Cg), s * (Bg @ Cq)])
    bot = np.hstack([(1.0 + Dg * s * Dq) * (Bq @ Cg), Aq + Dg * s * (Bq @ Cq)])
    ev = np.linalg.eigvals(np.vstack([top, bot]))
    return float(np.max(np.abs(ev)))


def _q_companion(q: QDesign) -> tuple[Array, Array, Array, float]:
    """A direct-form realisation of ``Q`` (cheap; used only to reject clear failures)."""
    n = max(q.q_num.size, q.q_den.size)
    b = np.zeros(n)
    a = np.zeros(n)
    b[: q.q_num.size] = q.q_num
    a[: q.q_den.size] = q.q_den
    A, B, C, D = signal.tf2ss(b, a)
    return A, B, C, float(D[0, 0])


def _q_sos(q: QDesign) -> tuple[Array, Array, Array, float]:
    qm = q.to_model()
    return qm.A, qm.B, qm.C, float(qm.D[0, 0])


def predict_pes_variance(
    base: AddOnLoop, inverse: InverseModel, q: QDesign, baseline_psd: Any
) -> float:
    """Nominal PES variance with ``Q`` from the baseline PES spectrum (frequency-domain proxy).

    With any output disturbance ``d`` and plant-input noise entering before
    the measurement, the PES is ``S (d + P_w w)``, so its spectrum is
    ``|S/S_o|^2 Phi_o`` with ``Phi_o`` the baseline PES spectrum and
    ``S/S_o = (1 - z^-m Q)/(1 + Q S_o (z^-m P^-1 P - z^-m))`` evaluated with
    the nominal plant (eq. 2).  Exact for the nominal LTI loop, up to the
    frequency grid.

    Parameters
    ----------
    base : AddOnLoop
        The baseline loop (nominal plant and ``C``, no ``Q``).
    inverse : InverseModel
        ``z^-m P^-1`` (``m`` must equal ``q.delay``).
    q : QDesign
        The filter to assess.
    baseline_psd : array_like
        Baseline PES spectrum on the full-circle grid ``w_k = 2 pi k / N``,
        normalised so that ``var = mean(psd)`` (as :func:`mv_bound_from_psd`);
        shape (N,), N even.

    Returns
    -------
    float
        Predicted PES variance (units of ``baseline_psd``).

    Examples
    --------
    >>> from servoshape.loopshape import assemble_loop, stable_inverse
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> base = assemble_loop(P, C)
    >>> q = design_q([100.0], 0.9, 1, 1000.0)
    >>> psd = np.ones(1024)  # white PES of unit variance
    >>> v = predict_pes_variance(base, stable_inverse(P, 1), q, psd)
    >>> bool(v > 1.0)  # white PES: any causal Q behind a delay only adds (waterbed)
    True
    """
    if inverse.delay != q.delay:
        msg = f"inverse has delay m={inverse.delay} but Q has m={q.delay}; use one m for both"
        raise ParameterError(msg)
    return PESModel(base, inverse, check_psd(baseline_psd)).variance(q)


def design_q_robust(
    bands_hz: float | Sequence[float],
    delay: int,
    base: AddOnLoop,
    inverse: InverseModel,
    plants: Sequence[DiscreteModel],
    baseline_psd: Any,
    *,
    family: RobustFamily | None = None,
    labels: Sequence[str] | None = None,
    margin: float = 1e-4,
    gain_margin: float = 1.0,
    max_checks: int = 2000,
    rank_bins: int = 2048,
) -> RobustDesign:
    """Best ``Q`` of a structured family that keeps every plant variant stable.

    Beyond the paper (which designs for the nominal plant): every candidate
    of ``family`` (:class:`RobustFamily`: fixed zeros of Table 1 combined,
    resonance zeros, band-pass ``eta``, ``alpha``, ``k``) is ranked by its
    predicted nominal PES variance (:func:`predict_pes_variance`, the
    baseline PES spectrum weighted by ``|S/S_o|^2``); candidates are then
    examined best-first, and the first whose add-on loop has every
    closed-loop pole inside ``|z| <= 1 - margin`` for the nominal plant and
    for every plant in ``plants`` wins.  So the result is the
    lowest-predicted-variance member of the family subject to robust
    stability.  The search is deterministic (fixed candidate order, ties
    broken by that order); the plant that rejected the last candidate is
    checked first for the next one, which changes the work, not the result.

    Parameters
    ----------
    bands_hz : float or sequence of float
        Band centres (Hz), as for :func:`design_q`.
    delay : int
        ``m`` (samples), equal to ``inverse.delay``.
    base : AddOnLoop
        The baseline loop (nominal plant, controller ``C``, no ``Q``).
    inverse : InverseModel
        ``z^-m P_hat^-1``.
    plants : sequence of DiscreteModel
        True plants to be robust against (input 0 the control, output 0 the
        measurement), shape (n,).
    baseline_psd : array_like
        Baseline PES spectrum on the full-circle grid ``w_k = 2 pi k / N``
        with ``var = mean(psd)``, shape (N,), N even.
    family : RobustFamily, optional
        The search family (default :class:`RobustFamily()`).
    labels : sequence of str, optional
        One label per plant.
    margin : float
        Stability margin on the pole radius, in [0, 1).
    gain_margin : float
        ``>= 1``: the loops must also meet the pole-radius margin with ``Q``
        scaled by this factor (a gain margin of the add-on path; 1: none).
    max_checks : int
        Most candidates whose poles are examined before giving up.
    rank_bins : int
        The ranking uses the spectrum merged into about this many bins over
        [0, fs/2] (midpoint rule; 0.1 % of the variance at 2048 on nss-v1);
        the winner's ``predicted_variance`` is re-evaluated on the full grid.

    Returns
    -------
    RobustDesign

    Raises
    ------
    InfeasibleError
        If no examined candidate is robustly stable.
    ParameterError, DimensionError
        Bad arguments.

    Examples
    --------
    >>> from servoshape.loopshape import assemble_loop, stable_inverse
    >>> P = DiscreteModel([[0.9]], [[1.0]], [[0.1]], [[0.0]], dt=1e-3)
    >>> C = DiscreteModel([[1.0]], [[1.0]], [[0.5]], [[2.0]], dt=1e-3)
    >>> base = assemble_loop(P, C)
    >>> w = 2 * np.pi * np.arange(2048) / 2048
    >>> psd = 1.0 + 50.0 / np.abs(1 - 1.6 * np.cos(0.63) * np.exp(-1j * w)
    ...                           + 0.64 * np.exp(-2j * w)) ** 2
    >>> fam = RobustFamily(alphas=(0.9,), gains=(0.5, 1.0), n1=(0,), n2=(0,))
    >>> rd = design_q_robust([100.0], 1, base, stable_inverse(P, 1),
    ...                      [P.scale_output(g) for g in (0.5, 1.5)], psd, family=fam)
    >>> rd.q.gain, rd.worst_pole_radius < 1.0, rd.predicted_reduction_pct > 0
    (1.0, True, True)
    """
    fam = RobustFamily() if family is None else family
    if not isinstance(fam, RobustFamily):
        msg = f"family must be a RobustFamily; got {type(fam).__name__}"
        raise ParameterError(msg)
    if not isinstance(base, AddOnLoop) or base.q is not None:
        msg = "base must be the baseline AddOnLoop (assemble_loop(P, C) without q)"
        raise ParameterError(msg)
    if not isinstance(inverse, InverseModel):
        msg = f"inverse must be an InverseModel (stable_inverse); got {type(inverse).__name__}"
        raise ParameterError(msg)
    m = check_delay(delay)
    if inverse.delay != m:
        msg = f"inverse has delay m={inverse.delay} but delay={m}; use one m for both"
        raise ParameterError(msg)
    mg = float(check_finite("margin", margin))
    if not 0.0 <= mg < 1.0:
        msg = f"margin must lie in [0, 1) (pole radius <= 1 - margin); got {mg:g}"
        raise ParameterError(msg)
    gm = float(check_finite("gain_margin", gain_margin))
    if gm < 1.0:
        msg = f"gain_margin must be >= 1 (Q scaled by it must stay stable); got {gm:g}"
        raise ParameterError(msg)
    scales = (1.0,) if gm == 1.0 else (gm, 1.0)
    plants = list(plants)
    labs = tuple(labels) if labels is not None else tuple(f"case {i}" for i in range(len(plants)))
    if len(labs) != len(plants):
        msg = f"labels: expected {len(plants)} labels (one per plant), got {len(labs)}"
        raise DimensionError(msg)
    fs = 1.0 / base.plant.dt
    pes = PESModel(base, inverse, check_psd(baseline_psd))
    rank = pes.coarse(rank_bins)
    fixed = [fixed_part(base.plant, base.controller, inverse)]
    fixed += [fixed_part(Pv, base.controller, inverse) for Pv in plants]
    case_names = ("nominal", *labs)

    # rank: Q is linear in k, so Q(e^-jw) is evaluated once per (B0, alpha, eta)
    cands = fam.candidates()
    ranked: list[tuple[float, int]] = []
    unit: dict[tuple[str, float, float | None], Array | None] = {}
    for i, (b0, a, eta, k) in enumerate(cands):
        key = (b0, a, eta)
        if key not in unit:
            try:  # ranking only: the examined candidates are verified below
                q1 = design_q(bands_hz, a, m, fs, b0=b0, bandpass=eta, gain=1.0, _verified=False)
            except ParameterError:
                unit[key] = None  # e.g. a resonance zero on a band: not a member
            else:
                unit[key] = q1._q_zi(rank.zi)
        Q1 = unit[key]
        if Q1 is not None:
            ranked.append((rank.variance_of(k * Q1), i))
    ranked.sort()

    # best-first: reject with the cheap direct-form realisation when a pole is clearly
    # outside (radius > 1 - margin + _SCREEN_TOL); accept only on the SOS realisation
    order = list(range(len(fixed)))
    rejected: list[tuple[str, float, str]] = []
    n_eval = 0
    for n_checked, (var, i) in enumerate(ranked[:max_checks], start=1):
        b0, a, eta, k = cands[i]
        try:
            q = design_q(bands_hz, a, m, fs, b0=b0, bandpass=eta, gain=k)
        except ParameterError:  # fails its own specification: not a member
            rejected.append(
                (f"B0={b0}, alpha={_fmt(a)}, k={_fmt(k)}", 3.0 * math.sqrt(var), "design")
            )
            continue
        bad = -1
        for real in (_q_companion, _q_sos):
            Aq, Bq, Cq, Dq = real(q)
            tol = _SCREEN_TOL if real is _q_companion else 0.0
            radii = np.full(len(fixed), np.nan)
            for g in scales:
                for j in order:
                    r = _max_radius_with_q(fixed[j], (Aq, Bq, g * Cq, g * Dq))
                    radii[j] = r if g == 1.0 else max(radii[j], r)
                    n_eval += 1
                    if not r <= 1.0 - mg + tol:
                        bad = j
                        break
                if bad >= 0:
                    break
            if bad >= 0:
                break
        if bad >= 0:
            order.remove(bad)
            order.insert(0, bad)
            rejected.append((_robust_label(q, b0), 3.0 * math.sqrt(var), case_names[bad]))
            continue
        return RobustDesign(
            q=q,
            b0=b0,
            label=_robust_label(q, b0),
            predicted_variance=pes.variance(q),
            baseline_variance=pes.baseline,
            pole_radius=radii[1:],
            nominal_pole_radius=float(radii[0]),
            labels=labs,
            margin=mg,
            n_candidates=len(cands),
            n_checked=n_checked,
            n_pole_evaluations=n_eval,
            rejected=tuple(rejected),
        )
    msg = (
        f"design_q_robust: none of the {min(len(ranked), max_checks)} best of {len(cands)} "
        f"candidates keeps all {len(plants)} plants stable with pole radius <= 1 - {mg:g}; "
        "add resonance zeros (RobustFamily.notches) where the variants move the "
        "resonances, lower the gains, or raise max_checks"
    )
    raise InfeasibleError(msg, blocking="robust stability", suggestion="RobustFamily.notches")


def _robust_label(q: QDesign, b0: str) -> str:
    parts = [f"B0={b0}", f"alpha={_fmt(q.alpha[0])}"]
    if len(set(q.alpha)) > 1:
        parts[1] = "alpha=" + "/".join(_fmt(a) for a in q.alpha)
    if q.eta is not None:
        parts.append(f"eta={_fmt(q.eta)}")
    parts.append(f"k={_fmt(q.gain)}")
    return ", ".join(parts)
