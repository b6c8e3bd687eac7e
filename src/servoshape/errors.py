"""Exception and warning hierarchy of servoshape.

Every error raised on purpose by servoshape derives from
:class:`ServoshapeError` and also from the builtin a caller would expect
(``ValueError`` for bad input, ``RuntimeError`` for a failed computation), so
``except ValueError`` keeps working.  Messages name the parameter, the rule,
the value received and the fix; the command line prints them in one line.
"""

from __future__ import annotations

__all__ = [
    "BudgetError",
    "ConfigError",
    "ConvergenceError",
    "DimensionError",
    "InfeasibleError",
    "ParameterError",
    "PathError",
    "ServoshapeError",
    "ServoshapeWarning",
    "SolverError",
    "UnstableError",
    "check_finite",
    "check_positive",
]

from typing import Any

import numpy as np


class ServoshapeError(Exception):
    """Base class of every servoshape error."""


class ParameterError(ServoshapeError, ValueError):
    """A parameter breaks a rule (range, sign, finiteness, type)."""


class BudgetError(ParameterError):
    """What an input asks to build exceeds a size budget (see :mod:`servoshape.budget`)."""


class DimensionError(ParameterError):
    """Array or system dimensions do not fit together."""


class ConfigError(ParameterError):
    """A plant, model or configuration file is invalid (names file and field)."""


class PathError(ConfigError):
    """A file or directory cannot be read or written (names the path, the reason, the fix)."""

    def __init__(self, message: str, *, path: str | None = None) -> None:
        super().__init__(message)
        self.path = path


class UnstableError(ServoshapeError, RuntimeError):
    """A closed loop or a model that must be stable is not."""


class InfeasibleError(ServoshapeError, RuntimeError):
    """An optimisation problem has no solution; says which constraint group blocks it."""

    def __init__(
        self, message: str, *, blocking: str | None = None, suggestion: str | None = None
    ) -> None:
        super().__init__(message)
        self.blocking = blocking
        self.suggestion = suggestion


class SolverError(ServoshapeError, RuntimeError):
    """A numerical solver failed or is not installed."""


class ConvergenceError(SolverError):
    """An iterative computation did not converge."""


class ServoshapeWarning(UserWarning):
    """Warnings issued by servoshape (ill conditioning, approximations)."""


def check_finite(name: str, value: Any) -> np.ndarray:
    """Return ``value`` as a float array, raising if it holds NaN or inf.

    Examples
    --------
    >>> check_finite("dt", 1e-3)
    array(0.001)
    """
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        bad = arr[~np.isfinite(arr)].ravel()[:3]
        msg = (
            f"{name} must be finite (no NaN or inf); got {bad.tolist()} in it; "
            f"fix the input that produced {name}"
        )
        raise ParameterError(msg)
    return arr


def check_positive(name: str, value: Any, *, unit: str = "") -> float:
    """Return ``value`` as a float, raising unless it is finite and > 0.

    Examples
    --------
    >>> check_positive("dt", 2e-5, unit="s")
    2e-05
    """
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        msg = f"{name} must be a positive number{' in ' + unit if unit else ''}; got {value!r}"
        raise ParameterError(msg) from exc
    if not np.isfinite(v) or v <= 0:
        msg = (
            f"{name} must be finite and > 0{' (' + unit + ')' if unit else ''}; "
            f"got {v!r}; pass a positive value"
        )
        raise ParameterError(msg)
    return v
