"""Forwarding for modules that moved: the old import path works for one release, with a warning.

Each old module (``servoshape.plants.nss_loop``, ...) is a shim whose module-level
``__getattr__`` is :func:`forward`: the first use of any name warns with a
:class:`DeprecationWarning` that names the new module, then returns the name
from it.  The new module is imported by name at that moment, so the shim adds
no import edge to the layer contract (``.importlinter``).
"""

from __future__ import annotations

__all__ = ["forward", "renamed"]

import importlib
import warnings
from collections.abc import Callable
from typing import Any


def forward(old: str, new: str) -> Callable[[str], Any]:
    """Return a module ``__getattr__`` that forwards ``old.NAME`` to ``new.NAME`` with a warning.

    Examples
    --------
    >>> import warnings
    >>> get = forward("servoshape.old_place", "servoshape.metrics")
    >>> with warnings.catch_warnings(record=True) as w:
    ...     warnings.simplefilter("always")
    ...     fn = get("sigma3")
    >>> fn.__name__, w[0].category.__name__
    ('sigma3', 'DeprecationWarning')
    """

    def __getattr__(name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        target = importlib.import_module(new)
        if not hasattr(target, name):
            msg = f"module {old!r} has no attribute {name!r} (it moved to {new!r})"
            raise AttributeError(msg)
        warnings.warn(
            f"{old} moved to {new}; import {name} from {new} (the old path goes in the "
            "next release)",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(target, name)

    return __getattr__


def renamed(old: str, new: str) -> Any:
    """A read-only property ``old`` that returns attribute ``new`` with a DeprecationWarning.

    For a result field that was renamed (one name per concept): the old
    attribute keeps working for one release.

    Examples
    --------
    >>> import warnings
    >>> class R:
    ...     three_sigma = 1.5
    ...     sigma3 = renamed("sigma3", "three_sigma")
    >>> with warnings.catch_warnings(record=True) as w:
    ...     warnings.simplefilter("always")
    ...     value = R().sigma3
    >>> value, str(w[0].message)
    (1.5, 'sigma3 was renamed three_sigma; the old name goes in the next release')
    """

    def get(self: Any) -> Any:
        warnings.warn(
            f"{old} was renamed {new}; the old name goes in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(self, new)

    return property(get, doc=f"Deprecated: :attr:`{new}`.")
