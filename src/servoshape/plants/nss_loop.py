"""Deprecated: moved to :mod:`servoshape.loops.nss`.

This path forwards every name there, with a DeprecationWarning, for one release.
"""

from .._moved import forward

__getattr__ = forward("servoshape.plants.nss_loop", "servoshape.loops.nss")
