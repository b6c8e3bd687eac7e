"""Deprecated: moved to :mod:`servoshape.loops.closed`.

This path forwards every name there, with a DeprecationWarning, for one release.
"""

from .._moved import forward

__getattr__ = forward("servoshape.seek.closedloop", "servoshape.loops.closed")
