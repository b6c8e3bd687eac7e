"""servoshape: vibration-free motion for precision servo systems.

The public API is defined here, and only here.  Modules (``lti``, ``plants``,
``profiles``, ``shapers``, ``seek``, ``ident``, ``loopshape``, ``sim``,
``track_following``, ``metrics``, ``studies``, ``export``, ``report``, ``sweep``) hold the
implementations.  The closed-loop optimiser keeps its own namespace:
``servoshape.seek.seek(...)`` (the subpackage ``seek`` is exported as such).
"""

from __future__ import annotations

from . import seek
from ._version import __version__
from .disturbances import NSSDisturbances, nss_disturbances
from .errors import (
    BudgetError,
    ConfigError,
    ConvergenceError,
    DimensionError,
    InfeasibleError,
    ParameterError,
    PathError,
    ServoshapeError,
    ServoshapeWarning,
    SolverError,
    UnstableError,
)
from .export import ExportResult, export_arrays, to_c_header
from .firmware import (
    AddOnFirmware,
    SeekTableCheck,
    addon_firmware,
    export_seek_table,
    firmware_seek_table,
    verify_seek_table,
)
from .frf import FRF, FRFFit, FRFVariantFit, fit_frf, read_frf
from .ident import IdentResult, fit_percent, identify_step
from .loops.atsumi import (
    AtsumiEvaluation,
    addon_controller,
    dual_stage_loop,
    evaluate_atsumi,
)
from .loops.track_following import evaluate_track_following, nss_closed_loop, simulate_closed_loop
from .loopshape import (
    AddOnLoop,
    LoopshapeAnalysis,
    Margins,
    QDesign,
    RobustDesign,
    RobustFamily,
    assemble_loop,
    design_q,
    design_q_robust,
    loop_margins,
    mv_bound_from_psd,
    mv_bound_from_signal,
    predict_pes_variance,
    robust_stability,
    solve_diophantine,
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
from .metrics import PESMetrics, overshoot, pes_metrics, residual_pp, settle_time, sigma3, spectrum
from .plants import Plant, get_plant, list_plants
from .plants.files import load_plant_file
from .population import (
    PlantFamily,
    PopulationBound,
    PopulationQ,
    PopulationSeek,
    population_bound,
    scenario_epsilon,
    scenario_q,
    scenario_seek,
)
from .profiles import Profile, ShapedProfile, shape_profile, time_optimal_profile
from .qopt import OptimisedQ, optimise_q
from .report import build_report
from .seek import ClosedLoop, SeekResult, SeekTable, robust_seek, seek_table
from .shapers import (
    ShapeFilter,
    convolve,
    ei,
    ei_hump,
    mzv,
    negative,
    oatf,
    parse_shaper_spec,
    rect,
    si,
    zv,
    zvd,
    zvd_n,
    zvdd,
)
from .sim import simulate, simulate_many
from .sweep import SweepConfig, load_store, run_sweep

__all__ = (
    "FRF",
    "AddOnFirmware",
    "AddOnLoop",
    "AtsumiEvaluation",
    "BudgetError",
    "ClosedLoop",
    "ConfigError",
    "ContinuousModel",
    "ConvergenceError",
    "DimensionError",
    "DiscreteModel",
    "ExportResult",
    "FRFFit",
    "FRFVariantFit",
    "IdentResult",
    "InfeasibleError",
    "LoopshapeAnalysis",
    "Margins",
    "Mode",
    "NSSDisturbances",
    "OptimisedQ",
    "PESMetrics",
    "ParameterError",
    "PathError",
    "Plant",
    "PlantFamily",
    "PopulationBound",
    "PopulationQ",
    "PopulationSeek",
    "Profile",
    "QDesign",
    "RobustDesign",
    "RobustFamily",
    "SeekResult",
    "SeekTable",
    "SeekTableCheck",
    "ServoshapeError",
    "ServoshapeWarning",
    "ShapeFilter",
    "ShapedProfile",
    "SolverError",
    "SweepConfig",
    "UnstableError",
    "__version__",
    "addon_controller",
    "addon_firmware",
    "as_discrete",
    "assemble_loop",
    "build_report",
    "c2d",
    "convolve",
    "delay_line",
    "design_q",
    "design_q_robust",
    "dual_stage_loop",
    "ei",
    "ei_hump",
    "evaluate_atsumi",
    "evaluate_track_following",
    "export_arrays",
    "export_seek_table",
    "firmware_seek_table",
    "fit_frf",
    "fit_percent",
    "get_plant",
    "identify_step",
    "lift",
    "list_plants",
    "load_plant_file",
    "load_store",
    "loop_margins",
    "modal_form",
    "modal_sum",
    "mv_bound_from_psd",
    "mv_bound_from_signal",
    "mzv",
    "negative",
    "nss_closed_loop",
    "nss_disturbances",
    "oatf",
    "optimise_q",
    "overshoot",
    "parse_shaper_spec",
    "pes_metrics",
    "population_bound",
    "predict_pes_variance",
    "read_frf",
    "rect",
    "residual_pp",
    "robust_seek",
    "robust_stability",
    "run_sweep",
    "scenario_epsilon",
    "scenario_q",
    "scenario_seek",
    "seek",
    "seek_table",
    "series",
    "settle_time",
    "shape_profile",
    "si",
    "sigma3",
    "simulate",
    "simulate_closed_loop",
    "simulate_many",
    "solve_diophantine",
    "spectrum",
    "time_optimal_profile",
    "to_c_header",
    "verify_seek_table",
    "zv",
    "zvd",
    "zvd_n",
    "zvdd",
)


def __dir__() -> tuple[str, ...]:
    return __all__
