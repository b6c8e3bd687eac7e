"""Discrete time-optimal seek profiles for a rigid body under acceleration and velocity limits.

Implements section II-III of Zhou & Misawa (ACC 2005, ``shared/seeds/000_7184a60efbafe5d5.txt``)
and the true discrete minimum-time profile of the same problem.

The model is the paper's eq. (1) and (6): with command ``u[k]`` (e.g. current, A),

* velocity (eq. 1): ``v[k] = Ka u[k-1] + v[k-1]``, i.e. ``v[k] = Ka sum_{i<k} u[i]``;
* position (eq. 6): ``p[k+1] = p[k] + dt v6[k] + Kb dt^2/2 u[k]`` with the physical
  velocity ``v6[k+1] = v6[k] + Kb dt u[k]``.

``Ka`` defaults to ``Kb * dt`` so that both velocities agree; in the paper's
"samples" units (``dt = 1``, distances in tracks, velocities in tracks/sample)
``Ka = Kb = K``.  A profile of ``N`` samples is ``u[0..N-1]``; its final state
is ``(p[N], v[N])``.  With ``s[k] = sum_{i<k} u[i]`` the final position is
``p[N] = Kb dt^2 (sum_{k=1}^{N} s[k] - s[N]/2)``.
"""

from __future__ import annotations

__all__ = [
    "Profile",
    "ShapedProfile",
    "max_distance",
    "rigid_response",
    "shape_profile",
    "time_optimal_profile",
]

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from .budget import check_samples
from .errors import ParameterError, check_finite, check_positive

if TYPE_CHECKING:  # pragma: no cover
    from .shapers import ShapeFilter

Array = np.ndarray
Method = Literal["optimal", "zhou2005"]


@dataclass(frozen=True)
class Profile:
    """A rest-to-rest seek command and the rigid-body states it produces.

    Attributes
    ----------
    u : ndarray, shape (N,)
        Command samples ``u[0..N-1]`` (input units, e.g. A).
    dt : float
        Sample period (s; 1.0 in the paper's samples units).
    method : str
        ``"optimal"`` or ``"zhou2005"``.
    m1, n1 : int or None
        Zhou's acceleration and cruise sample counts (eq. 4, 13); ``None``
        where they do not apply (optimal method).
    alpha : float or None
        Fractional part of Zhou's ``n`` (eq. 12-13).
    position, velocity : ndarray, shape (N + 1,)
        ``p[k]`` and ``v[k]`` (eq. 1 velocity, ``Ka sum u``) for ``k = 0..N``.
    samples : int
        ``N``.
    distance : float
        Requested move (position units).
    final_position, final_velocity : float
        ``p[N]`` and ``v[N]``.
    peak_u, peak_v : float
        ``max |u|`` and ``max |v|``.
    gain, velocity_gain : float
        ``Kb`` and ``Ka``.
    a_max, decel_max, v_max : float
        The limits used.
    case : str
        ``"cruise"`` (velocity limit reached), ``"short"`` (bang-bang, velocity
        limit not reached) or ``"zero"`` (no move).
    status : str
        ``"ok"``.
    diagnostics : dict
        Landing errors and construction details.
    """

    u: Array
    dt: float
    method: str
    m1: int | None
    n1: int | None
    alpha: float | None
    position: Array
    velocity: Array
    samples: int
    distance: float
    final_position: float
    final_velocity: float
    peak_u: float
    peak_v: float
    gain: float
    velocity_gain: float
    a_max: float
    decel_max: float
    v_max: float
    case: str
    status: str = "ok"
    diagnostics: dict[str, Any] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        """Command length ``N dt`` (s, or samples when ``dt = 1``)."""
        return self.samples * self.dt

    def to_dict(self) -> dict[str, Any]:
        """Plain dictionary of the CLI keys (arrays as lists)."""
        return {
            "samples": self.samples,
            "u": self.u,
            "m1": self.m1,
            "n1": self.n1,
            "alpha": self.alpha,
            "final_position": self.final_position,
            "final_velocity": self.final_velocity,
            "peak_u": self.peak_u,
            "peak_v": self.peak_v,
        }


@dataclass(frozen=True)
class ShapedProfile:
    """A profile convolved with one or more shape filters.

    Attributes
    ----------
    u : ndarray, shape (M,)
        Shaped command (``M = N + sum(len(taps) - 1)``).
    dt : float
        Sample period.
    base : Profile
        The unshaped profile.
    filters : tuple of str
        Filter names.
    position, velocity : ndarray, shape (M + 1,)
        Rigid-body states.
    samples : int
        ``M``.
    final_position, final_velocity : float
        ``p[M]``, ``v[M]``.
    peak_u, peak_v : float
        ``max |u|``, ``max |v|`` of the shaped command (a negative shaper may
        exceed the base limits).
    limits_ok : bool
        True if ``peak_u`` and ``peak_v`` respect the base profile's limits
        (1e-9 relative).
    status : str
        ``"ok"`` or ``"limits exceeded"``.
    diagnostics : dict
        Filter durations and minimum taps.
    """

    u: Array
    dt: float
    base: Profile
    filters: tuple[str, ...]
    position: Array
    velocity: Array
    samples: int
    final_position: float
    final_velocity: float
    peak_u: float
    peak_v: float
    limits_ok: bool
    status: str
    diagnostics: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain dictionary of the CLI keys (m1, n1, alpha from the base profile)."""
        return {
            "samples": self.samples,
            "u": self.u,
            "m1": self.base.m1,
            "n1": self.base.n1,
            "alpha": self.base.alpha,
            "final_position": self.final_position,
            "final_velocity": self.final_velocity,
            "peak_u": self.peak_u,
            "peak_v": self.peak_v,
        }


def rigid_response(
    u: Any, *, gain: float = 1.0, dt: float = 1.0, velocity_gain: float | None = None
) -> tuple[Array, Array]:
    """Position and velocity of the rigid body (eq. 1 and 6) driven by ``u``.

    Parameters
    ----------
    u : array_like, shape (N,)
        Command samples.
    gain : float
        ``Kb`` (position gain of eq. 6).
    dt : float
        Sample period ``Ts``.
    velocity_gain : float, optional
        ``Ka`` of eq. 1 (default ``Kb * dt``).

    Returns
    -------
    position, velocity : ndarray, shape (N + 1,)
        ``p[k]`` and ``v[k] = Ka sum_{i<k} u[i]`` for ``k = 0..N``.

    Examples
    --------
    >>> p, v = rigid_response([1.0, -1.0], gain=2.0)
    >>> p.tolist(), v.tolist()
    ([0.0, 1.0, 2.0], [0.0, 2.0, 0.0])
    """
    u = np.asarray(check_finite("u", u), dtype=float).ravel()
    ka = gain * dt if velocity_gain is None else velocity_gain
    s = np.concatenate([[0.0], np.cumsum(u)])
    # p[k+1] = p[k] + Kb dt^2 (s[k] + u[k]/2)
    dp = gain * dt * dt * (s[:-1] + 0.5 * u)
    p = np.concatenate([[0.0], np.cumsum(dp)])
    return p, ka * s


def _envelope(n: int, a: float, d: float, smax: float) -> Array:
    """Upper envelope ``s[k] = min(a k, smax, d (n - k))`` for ``k = 0..n``."""
    k = np.arange(n + 1, dtype=float)
    return np.minimum(np.minimum(a * k, smax), d * (n - k))


def max_distance(
    samples: int,
    a_max: float,
    v_max: float,
    *,
    gain: float = 1.0,
    dt: float = 1.0,
    decel_max: float | None = None,
    velocity_gain: float | None = None,
) -> float:
    """Longest rest-to-rest move reachable in ``samples`` samples under the limits.

    The cumulative command ``s[k]`` of any feasible profile lies below the
    envelope ``min(a k, v_max/Ka, d (N - k))``, which is itself feasible, so the
    maximum is ``Kb dt^2 sum_k envelope[k]``.

    Examples
    --------
    >>> max_distance(4, 1.0, 100.0)
    4.0
    """
    a, d, smax, kb, _ = _limits(a_max, v_max, gain, dt, decel_max, velocity_gain)
    try:
        n = int(samples)
    except (TypeError, ValueError, OverflowError) as exc:
        msg = f"samples must be a whole number; got {samples!r}"
        raise ParameterError(msg) from exc
    if n <= 0:
        return 0.0
    check_samples("samples", n, what="max_distance envelope")
    return float(kb * dt * dt * np.sum(_envelope(n, a, d, smax)))


def _limits(
    a_max: float,
    v_max: float,
    gain: float,
    dt: float,
    decel_max: float | None,
    velocity_gain: float | None,
) -> tuple[float, float, float, float, float]:
    a = check_positive("a_max", a_max)
    d = a if decel_max is None else check_positive("decel_max", decel_max)
    v = check_positive("v_max", v_max)
    kb = check_positive("gain", gain)
    dt = check_positive("dt", dt, unit="s")
    ka = kb * dt if velocity_gain is None else check_positive("velocity_gain", velocity_gain)
    return a, d, v / ka, kb, ka


def _sample_estimate(target: float, a: float, d: float, smax: float) -> tuple[float, str]:
    """Continuous-time minimum number of samples (within 3 of the discrete one) and its driver.

    The envelope's area is ``q s_p^2`` for a triangle of peak ``s_p`` and
    ``smax N - q smax^2`` with a cruise (``q = (1/a + 1/d) / 2``); the
    parameter named is the one whose term dominates (for a budget message).
    """
    with np.errstate(over="ignore", invalid="ignore"):
        q = 0.5 * (1.0 / a + 1.0 / d)
        if target <= q * smax * smax:
            n = 2.0 * math.sqrt(q * target)
            driver = "distance" if target >= q else ("a_max" if a <= d else "decel_max")
        else:
            cruise, ramps = target / smax, q * smax
            n = cruise + ramps
            driver = "distance" if cruise >= ramps else ("a_max" if a <= d else "decel_max")
    return (n + 3.0 if math.isfinite(n) else math.inf), driver


def _min_samples(target: float, a: float, d: float, smax: float) -> int:
    """Smallest ``N`` with ``sum envelope_N >= target`` (target in ``s``-sum units)."""

    def reach(n: int) -> float:
        return float(np.sum(_envelope(n, a, d, smax)))

    # lower bound from the continuous-time bang-coast-bang, then step
    hi = 2
    while reach(hi) < target:
        hi *= 2
    lo = hi // 2 if hi > 2 else 0
    # reach(lo) < target <= reach(hi) (reach(0) = 0 < target)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if reach(mid) >= target:
            hi = mid
        else:
            lo = mid
    return hi


def _optimal(target: float, a: float, d: float, smax: float) -> tuple[Array, dict[str, Any]]:
    """Minimum-sample cumulative profile with ``sum_{k=1}^{N-1} s[k] == target`` exactly."""
    n = _min_samples(target, a, d, smax)
    e_hi = _envelope(n, a, d, smax)
    e_lo = np.concatenate([_envelope(n - 1, a, d, smax), [0.0]])
    r_hi, r_lo = float(e_hi.sum()), float(e_lo.sum())
    lam = 1.0 if r_hi == r_lo else (target - r_lo) / (r_hi - r_lo)
    lam = min(max(lam, 0.0), 1.0)
    s = lam * e_hi + (1.0 - lam) * e_lo
    u = np.clip(np.diff(s), -d, a)
    return u, {"lambda": lam, "reach_n": r_hi, "reach_n_minus_1": r_lo}


def _zhou(
    target: float, a: float, smax: float, kb: float, dt: float, ka: float
) -> tuple[Array, int | None, int | None, float | None, str, dict[str, Any]]:
    """Zhou & Misawa's construction, eq. (4), (12), (13), (15), plus the short seek."""
    m1 = math.floor(smax / a + 1e-12)  # eq. (4): floor(Vmax / (Ka Amax))
    if m1 < 1:
        msg = (
            f"method='zhou2005': v_max/(Ka*a_max) = {smax / a:.6g} < 1, so m1 = 0 and eq. (12) "
            "divides by zero; lower a_max below v_max/Ka or use method='optimal'"
        )
        raise ParameterError(msg)
    pmax = target * kb * dt * dt
    n = pmax / (kb * a * dt * dt * m1) - m1  # eq. (12)
    nf = math.floor(n)
    alpha = n - nf
    n1 = nf + 1  # eq. (13)
    diag: dict[str, Any] = {"n": n}
    if n1 >= 0:
        big_n = 2 * m1 + n1
        u = np.concatenate([np.full(m1, a), np.zeros(n1), np.full(m1, -a)])  # eq. (14)
        vr = ka * m1 * a  # eq. (5)
        if big_n > 1:
            delta = (1.0 - alpha) * vr / (ka * (big_n - 1))  # eq. (15)
            u[0] = a - delta
            u[big_n - 1] = -(a - delta)
            diag["delta"] = delta
        return u, m1, n1, alpha, "cruise", diag
    # short seek: the velocity limit is not reached; reduced-amplitude bang-bang
    m_real = math.sqrt(target / a)
    m = max(1, math.ceil(m_real - 1e-12))
    a_red = target / (m * m)
    u = np.concatenate([np.full(m, a_red), np.full(m, -a_red)])
    diag.update({"m": m, "reduced_a": a_red})
    return u, m1, n1, alpha, "short", diag


def time_optimal_profile(
    distance: float,
    a_max: float,
    v_max: float,
    *,
    gain: float = 1.0,
    dt: float = 1.0,
    decel_max: float | None = None,
    velocity_gain: float | None = None,
    method: Method = "optimal",
) -> Profile:
    """Time-optimal rest-to-rest command under ``|u| <= a_max`` and ``|v| <= v_max``.

    Parameters
    ----------
    distance : float
        Move length (position units, e.g. tracks); negative moves are mirrored.
    a_max : float
        Command limit in the direction of motion (e.g. A).
    v_max : float
        Velocity limit, in the units of eq. (1) ``v = Ka sum u`` (tracks/sample
        in samples units; position units/s with the default ``Ka = Kb dt``).
    gain : float, optional
        ``Kb``: position gain of eq. (6) (position units/s^2 per input unit; in
        samples units tracks/sample^2/A).
    dt : float, optional
        Sample period ``Ts`` (s); 1.0 for the paper's samples units.
    decel_max : float, optional
        Command limit against the motion (decelerating); default ``a_max``.
        Only ``method="optimal"`` accepts a different value.
    velocity_gain : float, optional
        ``Ka`` of eq. (1); default ``Kb * dt``.
    method : {"optimal", "zhou2005"}
        ``"optimal"``: the exact discrete minimum number of samples, landing
        exactly; ``"zhou2005"``: the paper's m1, n1, alpha and eq. (15)
        construction (and a reduced-amplitude bang-bang when ``n1 < 0``).

    Returns
    -------
    Profile
        ``u`` of ``N`` samples with ``p[N] = distance`` and ``v[N] = 0``.

    Raises
    ------
    ParameterError
        For non-positive limits, a non-finite distance, an unknown method or an
        asymmetric limit with ``method="zhou2005"``.

    Examples
    --------
    The paper's case (samples units, K = 1.3, 1 A, 100 tracks/sample, 2e4 tracks):

    >>> p = time_optimal_profile(2e4, 1.0, 100.0, gain=1.3, method="zhou2005")
    >>> p.m1, p.n1, p.samples, round(p.final_position, 6)
    (76, 127, 279, 20000.0)
    >>> time_optimal_profile(2e4, 1.0, 100.0, gain=1.3).samples
    277
    """
    dist = float(check_finite("distance", distance))
    a, d, smax, kb, ka = _limits(a_max, v_max, gain, dt, decel_max, velocity_gain)
    dt = float(dt)
    if method not in ("optimal", "zhou2005"):
        msg = f"method must be 'optimal' or 'zhou2005'; got {method!r}"
        raise ParameterError(msg)
    sign = 1.0 if dist >= 0 else -1.0
    scale = kb * dt * dt
    # required sum_{k=1}^{N-1} s[k]; an underflowing scale means an unbounded profile
    target = abs(dist) / scale if scale > 0 else (math.inf if dist else 0.0)
    if target > 0.0:
        n_est, driver = _sample_estimate(target, a, d, smax)
        check_samples(
            driver,
            n_est,
            what=f"the {method} profile",
            fix="shorten distance or raise a_max, v_max, gain or dt",
        )
    m1: int | None = None
    n1: int | None = None
    alpha: float | None = None
    diag: dict[str, Any] = {}
    if target == 0.0:
        u = np.zeros(0)
        case = "zero"
    elif method == "optimal":
        u, diag = _optimal(target, a, d, smax)
        case = "cruise" if float(np.max(np.cumsum(u))) >= smax * (1 - 1e-12) else "short"
    else:
        if decel_max is not None and not math.isclose(d, a, rel_tol=1e-12):
            msg = (
                f"method='zhou2005' is symmetric (eq. 14); decel_max={d:g} differs from "
                f"a_max={a:g}; drop decel_max or use method='optimal'"
            )
            raise ParameterError(msg)
        u, m1, n1, alpha, case, diag = _zhou(target, a, smax, kb, dt, ka)
    u = sign * u
    p, v = rigid_response(u, gain=kb, dt=dt, velocity_gain=ka)
    diag["landing_error"] = float(p[-1] - dist)
    return Profile(
        u=u,
        dt=dt,
        method=method,
        m1=m1,
        n1=n1,
        alpha=alpha,
        position=p,
        velocity=v,
        samples=int(u.size),
        distance=dist,
        final_position=float(p[-1]),
        final_velocity=float(v[-1]),
        peak_u=float(np.max(np.abs(u))) if u.size else 0.0,
        peak_v=float(np.max(np.abs(v))),
        gain=kb,
        velocity_gain=ka,
        a_max=a,
        decel_max=d,
        v_max=smax * ka,
        case=case,
        diagnostics=diag,
    )


def shape_profile(profile: Profile, *filters: ShapeFilter) -> ShapedProfile:
    """Convolve a profile with shape filters (their sampled taps, in order).

    Every filter has unit DC gain, so the shaped command still lands exactly
    on the target with zero velocity; non-negative filters keep ``|u|`` and
    ``|v|`` within the base limits; a filter with negative taps may exceed
    them (``limits_ok`` False, the new peaks reported).

    Parameters
    ----------
    profile : Profile
        The unshaped command.
    *filters : ShapeFilter
        One or more filters at the profile's sample period.

    Returns
    -------
    ShapedProfile

    Examples
    --------
    >>> from servoshape.shapers import zv
    >>> p = time_optimal_profile(2e4, 1.0, 100.0, gain=1.3, dt=1.0, method="zhou2005")
    >>> sp = shape_profile(p, zv(0.02, 0.0, dt=1.0))
    >>> sp.samples - p.samples, round(sp.final_position, 6), sp.limits_ok
    (25, 20000.0, True)
    """
    if not filters:
        msg = "shape_profile needs at least one filter; pass e.g. shapers.zv(freq, zeta, dt=...)"
        raise ParameterError(msg)
    check_samples(
        "filters",
        profile.samples + sum(f.samples - 1 for f in filters),
        what="the shaped profile",
        fix="use shorter filters or a shorter move",
    )
    u = profile.u.copy()
    names = []
    for f in filters:
        if not math.isclose(f.dt, profile.dt, rel_tol=1e-9):
            msg = (
                f"filter {f.name!r} has dt={f.dt:g} but the profile has dt={profile.dt:g}; "
                "design the filter at the profile's sample period"
            )
            raise ParameterError(msg)
        u = np.convolve(u, f.taps)
        names.append(f.name)
    if u.size and all(float(np.min(f.taps)) >= 0.0 for f in filters):
        # taps >= 0 summing to 1: each shaped sample is a convex combination of the
        # base samples (and the zeros around them), so it lies in their hull; clipping
        # to the hull only removes the round-off (~1 ulp) that could touch a limit
        lo = min(0.0, float(np.min(profile.u))) if profile.u.size else 0.0
        hi = max(0.0, float(np.max(profile.u))) if profile.u.size else 0.0
        u = np.clip(u, lo, hi)
    p, v = rigid_response(u, gain=profile.gain, dt=profile.dt, velocity_gain=profile.velocity_gain)
    peak_u = float(np.max(np.abs(u))) if u.size else 0.0
    peak_v = float(np.max(np.abs(v)))
    lim_u = max(profile.a_max, profile.decel_max)
    ok = peak_u <= lim_u * (1 + 1e-9) and peak_v <= profile.v_max * (1 + 1e-9)
    return ShapedProfile(
        u=u,
        dt=profile.dt,
        base=profile,
        filters=tuple(names),
        position=p,
        velocity=v,
        samples=int(u.size),
        final_position=float(p[-1]),
        final_velocity=float(v[-1]),
        peak_u=peak_u,
        peak_v=peak_v,
        limits_ok=bool(ok),
        status="ok" if ok else "limits exceeded",
        diagnostics={
            "filter_samples": [int(f.taps.size) for f in filters],
            "min_tap": [float(np.min(f.taps)) for f in filters],
        },
    )
