"""servoshape: vibration-free motion for precision servo systems.

The public API is defined here, and only here.  Modules (``lti``, ``plants``,
``profiles``, ``shapers``, ``seek``, ``ident``, ``loopshape``, ``sim``,
``metrics``, ``studies``, ``export``, ``report``) hold the implementations.
"""

from __future__ import annotations

from .errors import (
    ConfigError,
    ConvergenceError,
    DimensionError,
    InfeasibleError,
    ParameterError,
    ServoshapeError,
    ServoshapeWarning,
    SolverError,
    UnstableError,
)
from .lti import (
    ContinuousModel,
    DiscreteModel,
    Mode,
    as_discrete,
    c2d,
    delay_line,
    lift,
    modal_form,
    modal_sum,
    series,
)
from .plants import Plant, get_plant, list_plants

__version__ = "0.1.0"

__all__ = (
    "ConfigError",
    "ContinuousModel",
    "ConvergenceError",
    "DimensionError",
    "DiscreteModel",
    "InfeasibleError",
    "Mode",
    "ParameterError",
    "Plant",
    "ServoshapeError",
    "ServoshapeWarning",
    "SolverError",
    "UnstableError",
    "__version__",
    "as_discrete",
    "c2d",
    "delay_line",
    "get_plant",
    "lift",
    "list_plants",
    "modal_form",
    "modal_sum",
    "series",
)


def __dir__() -> tuple[str, ...]:
    return __all__
