"""Built-in benchmark plants (``servoshape plants`` lists them).

Each plant module registers a factory with :func:`register_plant`; its
docstring cites the source of the numbers (see ``../shared/reference``).
"""

from __future__ import annotations

import importlib

from ._base import (
    DualStage,
    Plant,
    References,
    SeekDefaults,
    TrackFollowing,
    get_plant,
    list_plants,
    register_plant,
    resolve_plant,
)

__all__ = [
    "DualStage",
    "Plant",
    "References",
    "SeekDefaults",
    "TrackFollowing",
    "get_plant",
    "list_plants",
    "register_plant",
    "resolve_plant",
]

# Modules that define plants, in listing order.
_PLANT_MODULES = ("nss", "atsumi", "diskdemo", "zhou2005", "boettcher2012")
_loaded = False


def _load_all() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    for mod in _PLANT_MODULES:
        try:
            importlib.import_module(f"{__name__}.{mod}")
        except ModuleNotFoundError as exc:  # a plant module still being written
            if exc.name != f"{__name__}.{mod}":
                raise
