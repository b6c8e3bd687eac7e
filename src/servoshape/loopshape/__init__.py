"""Inverse-based local loop shaping (Chen, Oshima & Tomizuka, 2013).

The add-on structure of the paper's Fig. 2 wraps a stabilising feedback
controller ``C`` with a stable inverse model ``z^-m P^-1`` and a filter
``Q``; the sensitivity becomes (eq. 2)

    S = (1 - z^-m Q) / (1 + P C + z^-m Q (P^-1 P - 1)),

so ``1 - z^-m Q`` is stamped onto the baseline ``S_o = 1/(1 + P C)`` where the
model is good.  ``Q = B_Q / A(alpha z^-1)`` comes from the Diophantine
equation (10)

    A(z^-1) K(z^-1) + z^-m B_Q(z^-1) = A(alpha z^-1),

with ``A(gamma z^-1) = prod_i (1 - 2 gamma cos(w_i) z^-1 + gamma^2 z^-2)``,
``1 - z^-m Q = K A(z^-1)/A(alpha z^-1)`` (eq. 5) vanishing at every band.

One submodule per topic; every public name is re-exported here:

* :mod:`~servoshape.loopshape.qdesign` -- :func:`design_q`, the
  minimum-order solution for any number of bands and any delay ``m >= 1``,
  fixed zeros ``B_0`` (Table 1, any product), the IIR band-pass cascade of
  Sec. 3.2.2 and the gain ``k``; the result :class:`QDesign` evaluates ``Q``
  and ``1 - z^-m Q`` pointwise from factors and realises ``Q`` as
  second-order sections in state space.
* :mod:`~servoshape.loopshape.polynomials` (:func:`band_polynomial`),
  :mod:`~servoshape.loopshape.fixed_zeros` (:class:`FixedZeros`,
  :func:`parse_b0`), :mod:`~servoshape.loopshape.diophantine`
  (:func:`solve_diophantine`, a square Sylvester system with a conditioning
  check).
* :mod:`~servoshape.loopshape.loop` -- the loop of Fig. 2 from
  :mod:`servoshape.loops.addon`: :func:`stable_inverse` (``z^-m P^-1`` for a
  minimum-phase model, or the ZPETC approximate inverse of Tomizuka 1987),
  :func:`assemble_loop` / :class:`AddOnLoop` (closed-loop poles, simulation
  model, ``S``, ``T`` of eq. (1)-(2) with the true plant), and
  :func:`robust_stability` against plant variants (closed-loop poles and
  ``|Delta T| < 1``).
* :mod:`~servoshape.loopshape.margins` -- :func:`loop_margins` (GM, PM, DM,
  peaks of ``|S|``, ``|T|``) and :func:`analyse_addon` /
  :func:`analyse_baseline`, before and after ``Q``.
* :mod:`~servoshape.loopshape.bounds` -- :func:`mv_bound_from_signal`,
  :func:`mv_bound_from_psd`: the ``m``-step-ahead prediction-error variance,
  the minimum-variance limit of any causal ``Q`` behind an ``m``-sample delay.
* :mod:`~servoshape.loopshape.scheduled` -- :class:`ScheduledQ`, a
  single-band ``Q`` re-designed at every sample on a time-varying frequency,
  in direct form II transposed so coefficient changes carry the state (no
  bumps).
* :mod:`~servoshape.loopshape.robust` -- :func:`design_q_robust` and
  :func:`predict_pes_variance`: the best member of a :class:`RobustFamily`
  that keeps every plant variant stable.
* :mod:`~servoshape.loopshape.kernel` -- the helpers shared with
  :mod:`servoshape.qopt` and :mod:`servoshape.population` (the delay check,
  the PES model, the loop without ``Q``), by public names.

Within the package the topics import downwards only (``.importlinter``):
``kernel``, ``polynomials`` and ``diophantine`` import no other topic.

Polynomials are low order (two coefficients per band) and are stored in
ascending powers of ``z^-1``; frequency responses are evaluated from the
second-order factors, and simulation uses second-order sections.
"""

from __future__ import annotations

__all__ = [
    "AddOnLoop",
    "Diophantine",
    "FixedZeros",
    "InverseModel",
    "LoopshapeAnalysis",
    "MVBound",
    "Margins",
    "QDesign",
    "RobustCheck",
    "RobustDesign",
    "RobustFamily",
    "ScheduledQ",
    "analyse_addon",
    "analyse_baseline",
    "assemble_loop",
    "band_polynomial",
    "design_q",
    "design_q_robust",
    "loop_margins",
    "mv_bound_from_psd",
    "mv_bound_from_signal",
    "parse_b0",
    "predict_pes_variance",
    "robust_stability",
    "solve_diophantine",
    "stable_inverse",
]

from .bounds import MVBound, mv_bound_from_psd, mv_bound_from_signal
from .diophantine import Diophantine, solve_diophantine
from .fixed_zeros import FixedZeros, parse_b0
from .kernel import MAX_DELAY as MAX_DELAY
from .kernel import PESModel, check_psd, fir_model, fixed_part
from .loop import (
    AddOnLoop,
    InverseModel,
    RobustCheck,
    assemble_loop,
    robust_stability,
    stable_inverse,
)
from .margins import LoopshapeAnalysis, Margins, analyse_addon, analyse_baseline, loop_margins
from .polynomials import band_polynomial
from .qdesign import QDesign, design_q
from .robust import RobustDesign, RobustFamily, design_q_robust, predict_pes_variance
from .scheduled import ScheduledQ

# the kernel's names before it was declared (qopt, population and tests imported these)
_check_psd = check_psd
_fir_model = fir_model
_fixed_part = fixed_part
_PESModel = PESModel
