"""Closed loops: the one place where a plant, its controller and add-ons are connected.

Every loop is closed by :func:`servoshape.lti.interconnect` (or
:func:`servoshape.lti.feedback`), which checks that the algebraic loop is
well posed.  The modules:

* :mod:`.closed` -- :class:`ClosedLoop`, the reference-shaping loop of the
  Boettcher seed (eq. 1-9): references ``r1`` (set point), ``r2``
  (feed-forward), outputs ``y_G, u_G, du_G``;
* :mod:`.addon` -- the add-on loop of the Chen seed (Fig. 2): ``AddOnLoop``,
  its inverse block ``z^-m P^-1`` (``stable_inverse``) and their realisation;
* :mod:`.nss` -- the ``nss-v1`` baseline loop for loop shaping (notched plant,
  controller, inverse, the 30 cases), or any plant file's own loop;
* :mod:`.track_following` -- the NSS multirate closed loop and its
  track-following evaluation (NRPE / RPE);
* :mod:`.atsumi` -- the atsumi2022 dual-stage loop and the benchmark's evaluation.

Layering: ``lti`` < ``sim`` / ``metrics`` < ``plants`` < ``disturbances`` <
``loops`` < ``seek`` / ``loopshape`` / ``qopt`` (checked by
``tests/test_layers.py``).  This package never imports the design layers at
run time; the Q design appears here only as a type.
"""

from __future__ import annotations

__all__ = ["AddOnLoop", "ClosedLoop", "InverseModel", "assemble_loop", "stable_inverse"]

from .addon import AddOnLoop, InverseModel, assemble_loop, stable_inverse
from .closed import ClosedLoop
