"""Deprecated: moved to :mod:`servoshape.loops.atsumi`.

This path forwards every name there, with a DeprecationWarning, for one release.
"""

from .._moved import forward

__getattr__ = forward("servoshape.plants.atsumi_loop", "servoshape.loops.atsumi")
