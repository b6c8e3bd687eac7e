"""Verified firmware exports: seek tables checked in int16, and the add-on loop in C.

Two things a drive's firmware takes from servoshape, each checked before a
file is written:

* **Seek tables** (:func:`verify_seek_table`, :func:`export_seek_table`).
  Every row's reference ``r`` (``M`` samples, then the hold) is simulated on
  every closed loop given (the loop the table was designed for and the
  plant's other variants) in float and as the int16 values the header holds;
  the settle sample of both is reported per row.  The int16 scaling is
  chosen from per-array (one Q shift) and per-row (block floating point, one
  shift per row) so that every row settles no more than ``tolerance`` (1)
  sample after its float row on every loop; if neither does, the export
  fails naming the row and nothing is written.  The plant input ``u`` of
  every row (simulated on the design loop) is exported beside ``r``.
* **The add-on loop of Chen et al. (2013), Fig. 2** (:class:`AddOnFirmware`):
  the inverse model ``z^-m P^-1`` and ``Q / k`` as second-order sections,
  the delay ``m`` and the gain ``k``, with a C reference implementation
  ``NAME_step()`` (floating point, and int16 coefficients/signals with
  64-bit accumulators), state in a struct.  :meth:`AddOnFirmware.run` is the
  Python model of both, sample for sample.

Per sample the add-on computes, from the measured output ``y`` and the
baseline controller's command ``c``::

    uhat = (z^-m P^-1) y          (inverse model)
    w    = uhat - u(k - m)        (delay line of the past commands)
    v    = k (Q/k) w              (the Q filter)
    u    = c - v                  (the command sent to the plant)

The package is split by topic (each submodule imports only those above it in
this list):

* :mod:`.c_emit` -- the C99 source of the add-on loop (``NAME_step()``, ``NAME_step_q()``);
* :mod:`.addon` -- :class:`AddOnFirmware`, :func:`addon_firmware`,
  :func:`closed_loop_run`, :func:`write_addon` and the fixed-point step models;
* :mod:`.seek_table` -- :class:`SeekTableCheck`, :func:`verify_seek_table`,
  :func:`export_seek_table`, :func:`firmware_seek_table`.
"""

from __future__ import annotations

__all__ = [
    "AddOnFirmware",
    "SeekTableCheck",
    "addon_firmware",
    "closed_loop_run",
    "export_seek_table",
    "firmware_seek_table",
    "verify_seek_table",
    "write_addon",
]

from .addon import AddOnFirmware, addon_firmware, closed_loop_run, write_addon
from .seek_table import SeekTableCheck, export_seek_table, firmware_seek_table, verify_seek_table
