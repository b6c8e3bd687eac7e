"""The ``nss-v1`` baseline loop for local loop shaping: notched plant, controller, inverse.

The add-on structure of Chen, Oshima & Tomizuka (2013) (Fig. 2,
:mod:`servoshape.loopshape`) needs three pieces of the plant's loop at the
controller period ``Ts``; for ``nss-v1`` they are:

*Notched plant* :func:`notched_plant`: the four NSS notch filters at
``Ts/2`` in front of the plant, the controller output held over ``Ts``,
the force disturbance free per ``Ts/2`` step; the whole lifted to ``Ts``
(``P`` of Fig. 2; input A, output track).

*Baseline controller* :func:`baseline_controller` (ours; the paper's is not
published beyond "PID, 1.19 kHz"): ``C(z) = g/1665 [4 + 0.05 z^-1/(1 - z^-1)
+ 120 (1 - z^-1)] (1 - 0.4)/(1 - 0.4 z^-1)``, i.e. the NSS PID structure
with P = 4, D = 120 and a first-order roll-off pole at ``z = 0.4``; ``g``
is set so the open-loop gain crosses 0 dB at 1.19 kHz (phase margin about
38 deg).  A plain gain increase of the NSS PID (which crosses at 990 Hz) to
1.19 kHz destabilises some of the 30 cases; this one keeps all 30 stable.

*Inverse model* :func:`hdd_inverse`: ``P_hat`` = the first NSS mode (90 Hz,
with the 10 us delay) behind the four notches, lifted to ``Ts`` -- relative
degree 1 with two non-minimum-phase zeros (-1.163 +- 0.477j), so its ZPETC
inverse needs ``m >= 1 + 2 = 3``, the paper's ``m``.

:func:`baseline_loop` bundles them (with the 30 evaluation cases) as a
:class:`BaselineLoop`, the object the ``loopshape`` command, the sweep's
``loopshape`` task kind and the ``chen2013`` study share.
"""

from __future__ import annotations

__all__ = [
    "CROSSOVER_HZ",
    "LOOPSHAPE_PLANTS",
    "BaselineLoop",
    "baseline_controller",
    "baseline_loop",
    "hdd_inverse",
    "nominal_loop",
    "notched_model",
    "notched_plant",
]

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy import signal

from .._io import dataclass_to_dict
from ..errors import ParameterError
from ..lti import ContinuousModel, DiscreteModel, lift, modal_sum
from ..plants._base import Plant, get_plant
from .addon import AddOnLoop, InverseModel, assemble_loop, stable_inverse

if TYPE_CHECKING:  # pragma: no cover - typing only: the Q design sits above this layer
    from ..loopshape import LoopshapeAnalysis, QDesign

# baseline PID (NSS units 1/1665) and its roll-off pole
_PID = (4.0, 0.05, 120.0)
_PID_POLE = 0.4
CROSSOVER_HZ = 1190.0
_DELAY = 3  # the paper's m (relative degree 1 + two NMP zeros)
LOOPSHAPE_PLANTS = ("nss-v1",)


def _plant() -> Plant:
    return get_plant("nss-v1")


def _lifted(
    cont: ContinuousModel, plant: Plant, *, loop_gain: float = 1.0, force: bool = True
) -> DiscreteModel:
    """Notches at Ts/2 then the plant, controller output held over Ts; lifted to Ts."""
    from ..lti import c2d

    assert plant.input_filter is not None
    N = plant.input_filter
    Pd = c2d(cont, plant.input_dt)
    nn, npl = N.n_states, Pd.n_states
    A = np.block([[N.A, np.zeros((nn, npl))], [Pd.B @ N.C, Pd.A]])
    B = np.block([[N.B, np.zeros((nn, 1))], [Pd.B @ N.D, Pd.B]])
    C = np.hstack([Pd.D @ N.C, Pd.C]) * loop_gain
    D = np.hstack([Pd.D @ N.D, Pd.D]) * loop_gain
    if not force:
        B, D = B[:, :1], D[:, :1]
    fast = DiscreteModel(A, B, C, D, plant.input_dt)
    r = plant.multirate
    out = lift(fast, r, held=[0])
    names = ("u", *(f"force[{j}]" for j in range(r))) if force else ("u",)
    return DiscreteModel(out.A, out.B, out.C, out.D, out.dt, names, ("position",))


def notched_plant(variant: int = 0, loop_gain: float = 1.0, *, force: bool = True) -> DiscreteModel:
    """The notched ``nss-v1`` plant at ``Ts`` (held input), the ``P`` of Fig. 2.

    Parameters
    ----------
    variant : int
        Mechanical variant 0..9.
    loop_gain : float
        Loop-gain perturbation (1, 1.1, 0.9 in the benchmark).
    force : bool
        Keep the force-disturbance inputs (one per ``Ts/2`` step).

    Returns
    -------
    DiscreteModel
        Inputs ``u`` (A, held) and ``force[0], force[1]`` (A), output position (track).

    Examples
    --------
    >>> notched_plant().inputs
    ('u', 'force[0]', 'force[1]')
    """
    p = _plant()
    return _lifted(p.variant(variant), p, loop_gain=loop_gain, force=force)


def notched_model(model: ContinuousModel, *, force: bool = True) -> DiscreteModel:
    """Any ``nss-v1``-like drive (continuous model) as the loop sees it: notched, held, at ``Ts``.

    :func:`notched_plant` for a model that is not one of the shipped
    variants (e.g. a drawn drive of :class:`servoshape.population.PlantFamily`).

    Examples
    --------
    >>> P = notched_model(_plant().variant(0))
    >>> bool(np.allclose(P.freqresp([900.0]), notched_plant().freqresp([900.0])))
    True
    """
    return _lifted(model, _plant(), force=force)


def baseline_controller() -> DiscreteModel:
    """Our 1.19 kHz PID baseline for ``nss-v1`` (error track -> current A, at Ts).

    Examples
    --------
    >>> C = baseline_controller()
    >>> P = notched_plant(force=False)
    >>> round(float(abs(P.freqresp([1190.0])[0, 0, 0] * C.freqresp([1190.0])[0, 0, 0])), 9)
    1.0
    """
    p = _plant()
    kp, ki, kd = _PID
    a = _PID_POLE
    num = np.convolve(np.array([kp + kd, -kp - 2 * kd + ki, kd]) / 1665.0, [1.0 - a])
    den = np.convolve([1.0, -1.0], [1.0, -a])
    Ass, Bss, Css, Dss = signal.tf2ss(num, den)
    C0 = DiscreteModel(Ass, Bss, Css, Dss, p.dt)
    P = notched_plant(force=False)
    g = 1.0 / abs(P.freqresp([CROSSOVER_HZ])[0, 0, 0] * C0.freqresp([CROSSOVER_HZ])[0, 0, 0])
    return DiscreteModel(C0.A, C0.B, g * C0.C, g * C0.D, p.dt, ("error",), ("current",))


@functools.lru_cache(maxsize=16)
def _inverse(delay: int) -> InverseModel:
    p = _plant()
    nom = p.nominal
    first = modal_sum(nom.gain, [nom.modes[0]], delay=nom.delay)
    P_hat = _lifted(first, p, force=False)
    return stable_inverse(P_hat, delay, on_nmp="quiet")


def hdd_inverse(delay: int = _DELAY) -> InverseModel:
    """ZPETC ``z^-m P_hat^-1`` of the first NSS mode behind the notches (see module notes).

    Examples
    --------
    >>> inv = hdd_inverse()
    >>> inv.method, inv.unstable_zeros.size, inv.relative_degree
    ('zpetc', 2, 1)
    """
    return _inverse(int(delay))


def nominal_loop(q: QDesign | None = None, *, force: bool = True) -> AddOnLoop:
    """The nominal loop of Fig. 2 on ``nss-v1`` (baseline when ``q`` is None).

    Examples
    --------
    >>> nominal_loop().is_stable()
    True
    """
    inv = hdd_inverse(q.delay) if q is not None else None
    return assemble_loop(notched_plant(force=force), baseline_controller(), q, inv)


@dataclass(frozen=True)
class BaselineLoop:
    """A plant's baseline loop for local loop shaping, with its evaluation cases.

    Parameters
    ----------
    name : str
        Plant name.
    plant : DiscreteModel
        Nominal plant at the controller period (input 0 control).
    controller : DiscreteModel
        Baseline controller.
    cases : tuple of DiscreteModel
        The evaluation cases (variants x loop gains), ``Plant.cases()`` order.
    case_labels : tuple of str
        One label per case.
    """

    name: str
    plant: DiscreteModel
    controller: DiscreteModel
    cases: tuple[DiscreteModel, ...]
    case_labels: tuple[str, ...]
    phat: DiscreteModel | None = None

    @property
    def fs(self) -> float:
        """Controller sample rate (Hz)."""
        return 1.0 / self.plant.dt

    def inverse(self, delay: int) -> InverseModel:
        """``z^-m P_hat^-1`` for delay ``m`` (ZPETC of :attr:`phat`, or the NSS model)."""
        if self.phat is None:
            return hdd_inverse(delay)
        return stable_inverse(self.phat, int(delay), on_nmp="quiet")

    def loop(self, q: QDesign | None = None) -> AddOnLoop:
        """The nominal loop of Fig. 2 (baseline when ``q`` is None)."""
        inv = self.inverse(q.delay) if q is not None else None
        return assemble_loop(self.plant, self.controller, q, inv)

    def analyse(self, q: QDesign) -> LoopshapeAnalysis:
        """Deprecated: use :func:`servoshape.loopshape.analyse_baseline` (``base, q``).

        The analysis belongs to the loop-shaping layer above the loops; this
        method forwards to it for one release.
        """
        import warnings

        warnings.warn(
            "BaselineLoop.analyse(q) is deprecated; use "
            "servoshape.loopshape.analyse_baseline(base, q)",
            DeprecationWarning,
            stacklevel=2,
        )
        from ..loopshape import analyse_baseline  # upward, for the deprecated method only

        return analyse_baseline(self, q)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record, one key per field (:func:`~servoshape._io.dataclass_to_dict`).

        Every model by its ``to_dict()``.
        """
        return dataclass_to_dict(self)


def baseline_loop(plant: str | Plant = "nss-v1") -> BaselineLoop:
    """The baseline loop of a plant for local loop shaping, with its evaluation cases.

    ``nss-v1``: the notched plant, the baseline controller and the NSS
    inverse above.  Any other plant with a feedback controller (a plant file's
    ``[controller]``): :meth:`Plant.loop_plant` of every variant and loop
    gain, and ``P_hat`` = its rigid body (the modal table's ``freq = 0``
    modes, with the delay) -- the low-order nominal model the paper inverts
    -- or the whole nominal model if it has no rigid body.

    Raises
    ------
    ParameterError
        For a plant without a controller.

    Examples
    --------
    >>> bl = baseline_loop("nss-v1")
    >>> len(bl.cases), round(bl.fs)
    (30, 26400)
    """
    if isinstance(plant, str) and plant in LOOPSHAPE_PLANTS:
        return _nss_baseline(plant)
    from ..plants._base import resolve_plant

    p = resolve_plant(plant)
    if p.controller is None:
        msg = (
            f"--plant {p.name!r}: has no feedback controller to shape; give the plant file a "
            f"[controller] (or use {list(LOOPSHAPE_PLANTS)}); omit --plant for the Q design alone"
        )
        raise ParameterError(msg)
    nom = p.nominal
    rigid = [m for m in nom.modes if m.freq == 0.0]
    phat_c = modal_sum(nom.gain, rigid, delay=nom.delay) if rigid else nom
    cases = p.cases()
    return BaselineLoop(
        name=p.name,
        plant=p.loop_plant(0),
        controller=p.controller,
        cases=tuple(p.loop_plant(v, g) for v, g in cases),
        case_labels=tuple(f"{p.variant_labels[v]}, gain {g:g}" for v, g in cases),
        phat=p.loop_plant(0, model=phat_c),
    )


@functools.lru_cache(maxsize=4)
def _nss_baseline(name: str) -> BaselineLoop:
    p = get_plant(name)
    cases = p.cases()
    return BaselineLoop(
        name=name,
        plant=notched_plant(),
        controller=baseline_controller(),
        cases=tuple(notched_plant(v, g) for v, g in cases),
        case_labels=tuple(f"variant {v + 1}, gain {g:g}" for v, g in cases),
    )
