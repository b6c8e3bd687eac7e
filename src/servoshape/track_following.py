"""Deprecated: moved to :mod:`servoshape.loops.track_following`.

This path forwards every name there, with a DeprecationWarning, for one release.
"""

from ._moved import forward

__getattr__ = forward("servoshape.track_following", "servoshape.loops.track_following")
